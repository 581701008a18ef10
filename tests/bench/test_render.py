"""Manual renderer: styles, highlight, occlusion, camera framing, sizes, determinism (step
manuals and the visibility floor: test_manual_steps.py)."""

from __future__ import annotations

import glob
import io
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest
import trimesh
from PIL import Image

from assemlm.bench import render as R
from assemlm.config import PROJECT_ROOT


def _box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


@pytest.fixture(scope="module")
def meshes() -> list[trimesh.Trimesh]:
    """A tiny table in the canonical frame: longest side 1, centred, on the ground."""
    return [
        _box((1.0, 0.6, 0.06), (0.0, 0.0, 0.47)),  # top
        _box((0.08, 0.08, 0.44), (-0.4, -0.22, 0.22)),  # legs
        _box((0.08, 0.08, 0.44), (0.4, -0.22, 0.22)),
        _box((0.08, 0.08, 0.44), (-0.4, 0.22, 0.22)),
        _box((0.3, 0.3, 0.2), (0.0, 0.0, 0.60)),  # a block on top
    ]


@pytest.fixture(scope="module")
def camera(meshes):
    return R.camera_for(meshes)


@pytest.fixture(scope="module")
def states(meshes, camera):
    order = list(range(len(meshes)))
    return [R.render_state(meshes, order[:k], order[k - 1], camera, 96) for k in range(1, len(order) + 1)]


def test_lineart_is_black_on_white(states):
    """Black lines on white, except the new part: accent lines on a pale accent tint."""
    for r in states:
        for shown in (R.highlighted(r, None), r):
            art = R.lineart(shown)
            assert art.shape == (r.size, r.size, 3) and art.dtype == np.uint8
            off_new = ~shown.new_part_mask
            assert np.isin(art[off_new], (0, 255)).all()
            assert (art == 0).all(axis=-1).any() if shown.new_part is None else (art != 255).any()
            marked = {tuple(c) for c in art[shown.new_part_mask].tolist()}
            assert marked <= {tuple(R._rgb8(R.ACCENT_RGB)), tuple(R._rgb8(R.ACCENT_TINT_RGB))}


def test_freestyle_is_non_freestyle_plus_lines(states):
    for r in states:
        plain, lined, lines = R.non_freestyle(r), R.freestyle(r), R.feature_lines(r)
        assert lines.any()
        np.testing.assert_array_equal(lined[~lines], plain[~lines])
        assert (lined[lines] == 0).all()
        # No pure-black pixels at all without lines, in particular not on the silhouette.
        assert not (plain == 0).all(axis=-1).any()
        fg = r.segmentation >= 0
        silhouette = fg & ~np.pad(fg, 1, constant_values=False)[2:, 1:-1]  # foreground above background
        assert (lines & silhouette).sum() > 0.8 * silhouette.sum()
        # Shaded parts: more than one grey level on the parts; white background.
        assert len(np.unique(plain[fg].reshape(-1, 3), axis=0)) > 2
        assert (plain[~fg] == 255).all()


def test_lineart_lines_match_freestyle_lines(states):
    r = states[-1]
    lines = R.feature_lines(r)
    assert ((R.lineart(R.highlighted(r, None))[..., 0] == 0) == lines).all()
    art = R.lineart(r)
    drawn = (art[..., 0] == 0) | (art == R._rgb8(R.ACCENT_RGB)).all(axis=-1)
    np.testing.assert_array_equal(drawn, lines)
    styles = R.all_styles(r)
    np.testing.assert_array_equal(styles["freestyle"], R.freestyle(r))
    np.testing.assert_array_equal(styles["lineart"], R.lineart(r))


def test_new_part_is_highlighted(states):
    # A new part may be hidden entirely (here the far leg under the top): skip those.
    assert sum((r.segmentation == r.new_part).any() for r in states) >= len(states) - 1
    for r in states:
        plain = R.non_freestyle(r).astype(int)
        new = r.segmentation == r.new_part
        old = (r.segmentation >= 0) & ~new
        if not new.any():
            continue
        chroma_new = plain[new, 0] - plain[new, 2]
        assert (chroma_new > 60).all()  # orange: red well above blue
        if old.any():
            assert (np.abs(plain[old, 0] - plain[old, 2]) < 30).all()  # soft, near grey


def test_later_state_covers_earlier(states):
    for before, after in zip(states, states[1:]):
        fg_before = before.segmentation >= 0
        assert ((after.segmentation >= 0) | ~fg_before).all()
        # Only the new part can take a pixel over; everything else is unchanged.
        changed = after.segmentation != before.segmentation
        assert (after.segmentation[changed] == after.new_part).all()
        keep = ~changed & fg_before
        np.testing.assert_allclose(after.depth[keep], before.depth[keep])
        assert (after.depth <= before.depth).all()


def test_camera_fixed_and_frames_object(meshes, camera, states):
    assert all(r.camera == camera for r in states)
    assert R.camera_for(meshes) == camera
    # Three-quarter view from the front right (front is -y) and above.
    eye, target = np.array(camera.eye), np.array(camera.target)
    d = eye - target
    elevation = np.degrees(np.arcsin(d[2] / np.linalg.norm(d)))
    azimuth = np.degrees(np.arctan2(d[1], d[0]))
    assert 25 <= elevation <= 35 and -60 <= azimuth <= -40
    size = states[-1].size
    for m in meshes:
        uv = camera.project(m.vertices, size)
        assert (uv >= 0).all() and (uv <= size).all()
    # The projection agrees with the rendered pixels and leaves a margin.
    full = states[-1].segmentation >= 0
    rows, cols = np.nonzero(full)
    uv = camera.project(np.concatenate([m.vertices for m in meshes]), size)
    assert cols.min() >= np.floor(uv[:, 0].min()) - 1 and cols.max() <= np.ceil(uv[:, 0].max()) + 1
    assert rows.min() >= np.floor(uv[:, 1].min()) - 1 and rows.max() <= np.ceil(uv[:, 1].max()) + 1
    assert not (full[0].any() or full[-1].any() or full[:, 0].any() or full[:, -1].any())
    assert full.mean() > 0.1  # framed, not tiny


@pytest.mark.parametrize("size", [32, 64, 576])
def test_size(meshes, camera, size):
    r = R.render_state(meshes, [0, 1, 2], 2, camera, size)
    assert r.rgb.shape == (size, size, 3) and r.segmentation.shape == (size, size)
    assert r.depth.shape == (size, size)
    for style in (R.freestyle, R.non_freestyle, R.lineart):
        image = style(r)
        assert image.shape == (size, size, 3) and image.dtype == np.uint8
        decoded = np.asarray(Image.open(io.BytesIO(R.encode_png(image))).convert("RGB"))
        np.testing.assert_array_equal(decoded, image)


def test_deterministic(meshes, camera):
    def pngs():
        r = R.render_state(meshes, [0, 1, 4], 4, camera, 64)
        return [R.encode_png(im) for im in R.all_styles(r).values()]

    first = pngs()
    R.render_state(meshes[:2], [0, 1], None, R.camera_for(meshes[:2]), 48)  # another object between
    assert pngs() == first


def test_new_part_must_be_present(meshes, camera):
    with pytest.raises(ValueError):
        R.render_state(meshes, [0, 1], 3, camera, 32)


def test_manual_camera_shows_every_new_part():
    """A cube behind a wall as seen from the front right: the manual camera turns to the
    next view in which every step's new part is seen, still from the front and above."""
    wall = trimesh.creation.box(extents=(1.0, 0.05, 0.8))
    wall.apply_transform(trimesh.transformations.rotation_matrix(np.radians(40.0), (0, 0, 1)))
    wall.apply_translation((0.0, 0.0, 0.4))  # long side across the front-right line of sight
    cube = _box((0.1, 0.1, 0.1), (-0.16, 0.19, 0.05))  # behind it, on the ground
    meshes, order = [wall, cube], [0, 1]
    front_right = R.camera_for(meshes)
    assert R.new_part_visibility(meshes, order, front_right) == [0.0]
    camera = R.manual_camera(meshes, order)
    assert camera != front_right
    assert min(R.new_part_visibility(meshes, order, camera)) >= R.MIN_VISIBLE_SHARE
    d = np.array(camera.eye) - np.array(camera.target)
    assert d[1] < 0 and d[2] > 0  # from the front (-y), above
    # Where every new part shows from the front right, that view is kept.
    assert R.manual_camera(meshes, [1, 0]) == front_right


def test_flat_obj_round_trip(tmp_path):
    """The OBJ the renderer loads holds the mesh's exact vertices and faces, and each face's
    normal at its three corners."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    path = tmp_path / "sphere.obj"
    R.write_flat_obj(mesh, path)
    lines = path.read_text().splitlines()
    vertices = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    normals = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("vn ")])
    corners = np.array([[c.split("//") for c in ln.split()[1:]] for ln in lines if ln.startswith("f ")], dtype=int)
    np.testing.assert_array_equal(vertices, mesh.vertices)
    np.testing.assert_array_equal(normals, mesh.face_normals)
    np.testing.assert_array_equal(corners[..., 0] - 1, mesh.faces)
    np.testing.assert_array_equal(corners[..., 1] - 1, np.repeat(np.arange(len(mesh.faces))[:, None], 3, axis=1))


def _spheres(count: int, subdivisions: int) -> list[list[trimesh.Trimesh]]:
    """``count`` different one-part objects (shifted icospheres)."""
    return [[trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.3 + 0.001 * i)] for i in range(count)]


def _connected_clients() -> int:
    import pybullet as p

    return sum(p.getConnectionInfo(client)["isConnected"] for client in range(64))


def _render_dirs() -> set[str]:
    return set(glob.glob(os.path.join(tempfile.gettempdir(), "assemlm-render-*")))


def test_new_object_gets_a_fresh_client_and_the_old_one_is_freed():
    first, second = _spheres(2, 1)
    dirs = _render_dirs()
    R.render_state(first, [0], None, R.camera_for(first), 32)
    renderer = R._renderer()
    client, shapes, connected = renderer.client, dict(renderer.shapes), _connected_clients()
    R.render_state(first, [0], 0, R.camera_for(first), 32)
    assert (renderer.client, renderer.shapes) == (client, shapes)  # same object: shapes reused
    R.render_state(second, [0], None, R.camera_for(second), 32)
    assert _connected_clients() == connected  # the first object's client was disconnected
    assert _render_dirs() == dirs  # each mesh file is deleted once pybullet has read it
    renderer.close()
    assert _connected_clients() == connected - 1 and renderer.client is None


def _rss_mib() -> float:
    with open("/proc/self/status") as status:
        return next(int(ln.split()[1]) for ln in status if ln.startswith("VmRSS")) / 1024


def render_growth() -> dict[str, float]:
    """Render 31 spheres of 20,480 faces, one object after another; returns the growth of
    Python allocations (bytes, tracemalloc, over the last 30) and of resident memory (MiB,
    over the last 20, after the allocator's first growth)."""
    import tracemalloc

    objects = _spheres(31, 5)
    for (mesh,) in objects:
        _ = mesh.face_normals  # trimesh caches these on the mesh: not the renderer's memory
    camera = R.camera_for(objects[0])
    R.render_state(objects[0], [0], None, camera, 32)
    tracemalloc.start()
    before_py = tracemalloc.get_traced_memory()[0]
    for obj in objects[1:11]:
        R.render_state(obj, [0], None, camera, 32)
    warm_rss = _rss_mib()
    for obj in objects[11:]:
        R.render_state(obj, [0], None, camera, 32)
    grown = {"python_bytes": tracemalloc.get_traced_memory()[0] - before_py, "rss_mib": _rss_mib() - warm_rss}
    tracemalloc.stop()
    return grown


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_rendering_many_objects_does_not_grow_memory():
    """Each object's meshes are freed when the next one is shown. With one long-lived client
    fed Python lists (before), 30 objects left 635 MiB of Python allocations behind: pybullet
    keeps a reference to every list passed to ``createVisualShape``. Measured in a fresh
    interpreter (in the test session's large heap, resident memory grows by more, and
    unevenly). pybullet's file cache, which outlives ``disconnect``, still keeps about 1.2 MiB
    per object of this size (25 MiB over the 20; every part file is new). It cannot be
    turned off here: without it (``enableFileCaching=0``) the tiny renderer draws nothing.
    The bound allows that much."""
    code = "import json; from tests.bench.test_render import render_growth; print(json.dumps(render_growth()))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    grown = json.loads(proc.stdout.strip().splitlines()[-1])
    assert grown["python_bytes"] < 2**20, f"Python allocations grew by {grown['python_bytes'] / 2**20:.1f} MiB"
    assert grown["rss_mib"] < 40, f"resident memory grew by {grown['rss_mib']:.0f} MiB over 20 objects"
