"""Fixture in the assumed TwoByTwo (2BY2) layout (2 objects, z-up)::

    insert_flower/1/partA.obj, partA_new.obj, partB.obj, vhacd_partA_new.obj, partA.urdf
    plug_socket/7/partA.ply, partB.stl

``partA_new.obj`` (the flower, standing in the vase) supersedes ``partA.obj`` (a stale copy
placed away from the vase, which would be disconnected).
"""

from __future__ import annotations

from pathlib import Path

from tests.assets.fixtures_folder import box, tower, write_mesh, write_parts


def build(root: Path) -> dict:
    pair = root / "insert_flower" / "1"
    vase, flower = tower([(0.1, 0.1, 0.23), (0.02, 0.02, 0.45)])
    write_parts(pair, ["partB.obj", "partA_new.obj", "vhacd_partA_new.obj"], [vase, flower, flower])
    write_mesh(pair / "partA.obj", box((0.02, 0.02, 0.45), (2.0, 0.0, 0.5)))
    (pair / "partA.urdf").write_text("<robot name='partA'/>\n")
    write_parts(root / "plug_socket" / "7", ["partA.ply", "partB.stl"], tower([(0.1, 0.05, 0.03), (0.02, 0.01, 0.04)]))
    return {"options": {}, "objects": 2}
