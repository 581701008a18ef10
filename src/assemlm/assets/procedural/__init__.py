"""Procedural asset library: ``GENERATORS`` maps a category name to its seeded generator.

Adding a category: one module in this package defining ``build(rng) -> [(part name, mesh),
...]`` (watertight meshes in metres, z up, assembled) and ``GENERATOR =
ProceduralGenerator(...)`` (or ``GENERATORS = (...)`` for a module defining several). Every
such module is registered, sorted by module name; helper modules start with ``_`` or are
``base`` / ``shapes``.
"""

from __future__ import annotations

from assemlm.assets.procedural.base import (
    GeneratorError,
    ProceduralGenerator,
    ProceduralObject,
)
from assemlm.registry import plugin_modules

_NOT_GENERATORS = {"base", "shapes"}


def _discover() -> dict[str, ProceduralGenerator]:
    found: dict[str, ProceduralGenerator] = {}
    for module in plugin_modules(__path__, __name__, _NOT_GENERATORS):
        generators = getattr(module, "GENERATORS", None) or (getattr(module, "GENERATOR", None),)
        for generator in generators:
            if generator is None:
                continue
            if generator.name in found:
                raise RuntimeError(f"procedural category {generator.name!r} registered twice")
            found[generator.name] = generator
    return found


GENERATORS: dict[str, ProceduralGenerator] = _discover()

__all__ = ["GENERATORS", "GeneratorError", "ProceduralGenerator", "ProceduralObject"]
