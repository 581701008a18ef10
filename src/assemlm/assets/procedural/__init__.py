"""Procedural asset library: ``GENERATORS`` maps a category name to its seeded generator.

Adding a category: write one module defining ``build(rng) -> [(part name, mesh), ...]``
(watertight meshes in metres, z up, assembled) and ``GENERATOR = ProceduralGenerator(...)``,
then add it to :data:`_MODULES` below.
"""

from __future__ import annotations

from assemlm.assets.procedural import broken_box, four_leg_table, peg_in_hole
from assemlm.assets.procedural.base import (
    GeneratorError,
    ProceduralGenerator,
    ProceduralObject,
)

_MODULES = (
    peg_in_hole,
    four_leg_table,
    broken_box,
)

GENERATORS: dict[str, ProceduralGenerator] = {m.GENERATOR.name: m.GENERATOR for m in _MODULES}

__all__ = ["GENERATORS", "GeneratorError", "ProceduralGenerator", "ProceduralObject"]
