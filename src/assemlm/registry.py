"""Plug-in discovery (the modules of a package that define a registered object) and the
check of configured names against a registry."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Iterable, Iterator, Mapping
from types import ModuleType
from typing import Any


def plugin_modules(package_path: Iterable[str], package_name: str, skip: set[str]) -> Iterator[ModuleType]:
    """The package's modules sorted by name (so registries do not depend on import order),
    leaving out ``skip`` and private modules (a leading ``_``)."""
    for info in sorted(pkgutil.iter_modules(package_path), key=lambda m: m.name):
        if info.name not in skip and not info.name.startswith("_"):
            yield importlib.import_module(f"{package_name}.{info.name}")


def unknown_names(key: str, names: list[str], registry: Mapping[str, Any], what: str) -> list[str]:
    """Problems with ``names`` (the setting at dotted ``key``) as registry keys, one line each
    in the ``key: problem`` form of :func:`assemlm.config.format_validation_error`; empty
    when each is registered once."""
    problems = []
    unknown = [n for n in names if n not in registry]
    if unknown:
        problems.append(f"{key}: unknown {what} {unknown}; allowed: {sorted(registry)}")
    if len(set(names)) != len(names):
        problems.append(f"{key}: {what} listed twice: {names}")
    return problems
