"""Fragment generators (macro ``fragment``), one per base shape: ``fragment_bowl``,
``fragment_cookie``, ``fragment_mirror``, ``fragment_mug``, ``fragment_plate``,
``fragment_ring``, ``fragment_spoon``, ``fragment_statue``, ``fragment_teacup``,
``fragment_teapot``, ``fragment_vase``, ``fragment_wine_glass``.

Each draws its base shape (dimensions in metres in the shape's docstring in
:mod:`assemlm.assets.procedural._fracture`), then breaks it into 2-8 connected pieces
``piece_0`` .. ``piece_{n-1}`` that partition it exactly, by plane cuts or Voronoi cells
(:func:`assemlm.assets.procedural._fracture.fracture`). The shape is drawn first from the
same rng, so ``make_shape(name, rng)`` with a fresh rng of the same seed rebuilds it.
"""

from __future__ import annotations

import numpy as np

from assemlm.assets.procedural._fracture import BASE_SHAPES, fracture, make_shape
from assemlm.assets.procedural.base import BuildFn, Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import to_trimesh


def _builder(shape: str) -> BuildFn:
    def build(rng: np.random.Generator) -> list[Part]:
        pieces = fracture(make_shape(shape, rng), rng)
        return [(f"piece_{i}", to_trimesh(piece)) for i, piece in enumerate(pieces)]

    build.__name__ = build.__qualname__ = f"build_{shape}"
    build.__doc__ = f"Pieces ``piece_0`` .. of a broken {shape.replace('_', ' ')}, in metres."
    return build


GENERATORS = tuple(
    ProceduralGenerator(name=f"fragment_{shape}", macro_category="fragment", build=_builder(shape))
    for shape in sorted(BASE_SHAPES)
)
