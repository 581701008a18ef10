"""Source adapters: ``ADAPTERS`` maps an adapter name to its instance.

Every module of this package that defines ``ADAPTER`` is registered (sorted by module
name, so the registry does not depend on import order). See :mod:`.base` for the contract.
"""

from __future__ import annotations

import importlib
import pkgutil

from assemlm.assets.adapters.base import (
    Adapter,
    AdapterError,
    NoOptions,
    ObjectRef,
    RawObject,
)

_NOT_ADAPTERS = {"base"}


def _discover() -> dict[str, Adapter]:
    found: dict[str, Adapter] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name in _NOT_ADAPTERS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        adapter = getattr(module, "ADAPTER", None)
        if adapter is None:
            continue
        if adapter.name in found:
            raise RuntimeError(f"adapter {adapter.name!r} registered twice ({info.name})")
        found[adapter.name] = adapter
    return found


ADAPTERS: dict[str, Adapter] = _discover()

__all__ = ["ADAPTERS", "Adapter", "AdapterError", "NoOptions", "ObjectRef", "RawObject"]
