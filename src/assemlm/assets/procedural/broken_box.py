"""``broken_box`` (fragment): a closed box broken into 3-5 convex pieces by random planes.

The largest piece is split again until the piece count is reached; a cut that leaves a piece
under :data:`MIN_VOLUME_FRACTION` of the box is redrawn. Pieces share their cut faces, so the
assembled pieces touch. Lengths in metres, z up.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from assemlm.assets.procedural.base import GeneratorError, Part, ProceduralGenerator
from assemlm.assets.procedural.shapes import box, to_trimesh

MIN_VOLUME_FRACTION = 0.06
MAX_CUT_TRIES = 100


def _random_cut(piece: Manifold, rng: np.random.Generator, min_volume: float) -> tuple[Manifold, Manifold] | None:
    """Split ``piece`` by a random plane near its centre; ``None`` if a half is too small."""
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    bounds = np.asarray(piece.bounding_box(), dtype=np.float64)
    lo, hi = bounds[:3], bounds[3:]
    point = (lo + hi) / 2 + rng.uniform(-0.2, 0.2, size=3) * (hi - lo)
    first, second = piece.split_by_plane(tuple(normal), float(normal @ point))
    if min(first.volume(), second.volume()) < min_volume:
        return None
    return first, second


def build(rng: np.random.Generator) -> list[Part]:
    """Parts ``piece_0`` .. ``piece_{k-1}`` (k in 3..5) of a box with sides 5-30 cm, metres."""
    size = rng.uniform(0.05, 0.3, size=3)
    n_pieces = int(rng.integers(3, 6))
    sx, sy, sz = size
    pieces = [box((-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, sz))]
    min_volume = MIN_VOLUME_FRACTION * float(np.prod(size))
    while len(pieces) < n_pieces:
        largest = int(np.argmax([p.volume() for p in pieces]))
        for _ in range(MAX_CUT_TRIES):
            halves = _random_cut(pieces[largest], rng, min_volume)
            if halves is not None:
                break
        else:
            raise GeneratorError(f"broken_box: no valid cut in {MAX_CUT_TRIES} tries")
        pieces[largest : largest + 1] = list(halves)
    return [(f"piece_{i}", to_trimesh(p)) for i, p in enumerate(pieces)]


GENERATOR = ProceduralGenerator(name="broken_box", macro_category="fragment", build=build)
