"""Plug-in discovery: the modules of a package that define a registered object."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Iterable, Iterator
from types import ModuleType


def plugin_modules(package_path: Iterable[str], package_name: str, skip: set[str]) -> Iterator[ModuleType]:
    """The package's modules sorted by name (so registries do not depend on import order),
    leaving out ``skip`` and private modules (a leading ``_``)."""
    for info in sorted(pkgutil.iter_modules(package_path), key=lambda m: m.name):
        if info.name not in skip and not info.name.startswith("_"):
            yield importlib.import_module(f"{package_name}.{info.name}")
