"""Source adapters: ``ADAPTERS`` maps an adapter name to its instance.

Every module of this package that defines ``ADAPTER`` is registered (sorted by module
name, so the registry does not depend on import order). See :mod:`.base` for the contract.
"""

from __future__ import annotations

from assemlm.assets.adapters.base import (
    Adapter,
    AdapterError,
    NoOptions,
    ObjectRef,
    RawObject,
)
from assemlm.registry import plugin_modules

_NOT_ADAPTERS = {"base"}


def _discover() -> dict[str, Adapter]:
    found: dict[str, Adapter] = {}
    for module in plugin_modules(__path__, __name__, _NOT_ADAPTERS):
        adapter = getattr(module, "ADAPTER", None)
        if adapter is None:
            continue
        if adapter.name in found:
            raise RuntimeError(f"adapter {adapter.name!r} registered twice ({module.__name__})")
        found[adapter.name] = adapter
    return found


ADAPTERS: dict[str, Adapter] = _discover()

__all__ = ["ADAPTERS", "Adapter", "AdapterError", "NoOptions", "ObjectRef", "RawObject"]
