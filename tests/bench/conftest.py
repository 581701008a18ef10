"""The hand-built instruction scenes (canonical frame, assembled). The small asset store
and bench the bench tests share (``assets``, ``bench``) live in ``tests/conftest.py``."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.bench.instructions import StepGeometry

from .scenes import box, disk_ring, tube


# ------------------------------------------------------------------ instruction scenes
@pytest.fixture
def stacked():
    """A lid box resting on a base box, plus a far-away post."""
    base = box([-0.3, -0.3, 0.0], [0.3, 0.3, 0.3])
    lid = box([-0.2, -0.2, 0.3], [0.2, 0.2, 0.45])
    post = box([0.8, 0.8, 0.0], [0.9, 0.9, 0.2])
    return StepGeometry("lid", lid, [("post", post), ("base", base)], "storage_box", "daily")


@pytest.fixture
def chair():
    legs = []
    for fb, y in (("front", -0.27), ("back", 0.27)):
        for lr, x in (("left", -0.27), ("right", 0.27)):
            legs.append((f"leg_{fb}_{lr}", box([x - 0.03, y - 0.03, 0.0], [x + 0.03, y + 0.03, 0.4], 8)))
    seat = box([-0.3, -0.3, 0.4], [0.3, 0.3, 0.46])
    return StepGeometry("seat", seat, legs, "chair", "furniture")


@pytest.fixture
def peg_socket():
    """A plug (peg) pushed into the hole of a socket block."""
    frame = np.concatenate(
        [
            box([-0.3, -0.3, 0.0], [-0.1, 0.3, 0.3]),
            box([0.1, -0.3, 0.0], [0.3, 0.3, 0.3]),
            box([-0.1, -0.3, 0.0], [0.1, -0.1, 0.3]),
            box([-0.1, 0.1, 0.0], [0.1, 0.3, 0.3]),
        ]
    )
    peg = box([-0.08, -0.08, 0.05], [0.08, 0.08, 0.5])
    return StepGeometry("plug", peg, [("socket", frame)], "plug_socket", "daily")


@pytest.fixture
def ring_post():
    post = np.concatenate([tube(0.1, 0.0, 0.8), disk_ring(0.0, 0.1, 0.8)])
    ring = np.concatenate(
        [tube(0.13, 0.3, 0.4), tube(0.2, 0.3, 0.4), disk_ring(0.13, 0.2, 0.3), disk_ring(0.13, 0.2, 0.4)]
    )
    return StepGeometry("nut", ring, [("bolt", post)], "nut_bolt", "daily")


@pytest.fixture
def side_by_side():
    tower = box([0.0, -0.2, 0.0], [0.4, 0.2, 0.5])
    cube = box([-0.3, -0.15, 0.0], [-0.02, 0.15, 0.3])
    return StepGeometry("cube", cube, [("tower", tower)], "toy_blocks", "daily")
