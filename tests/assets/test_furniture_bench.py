"""The ``furniture_bench`` adapter: pose conventions, parsing, slots, fetch, and the real wheel."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import assemlm.assets.adapters.furniture_bench as fb
from assemlm.assets.adapters import ADAPTERS, AdapterError
from assemlm.assets.ingest import ingest
from assemlm.assets.store import read_object
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.emptiness import ALLOW_EMPTY_ENV
from tests.assets.fixtures_furniture_bench import BENCH_TABLE, WHEEL, expected_bounds, write_wheel

ADAPTER = ADAPTERS["furniture_bench"]
CACHE = Path.home() / ".cache" / "assemlm-tests" / "furniture_bench"
REAL_PARTS = {
    "cabinet": 4,
    "chair": 6,
    "desk": 5,
    "drawer": 3,
    "lamp": 3,
    "round_table": 3,
    "square_table": 5,
    "stool": 4,
}


def rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def options(root: Path, **extra):
    sha = write_wheel(root, extra.pop("modules", None))
    return ADAPTER.options({"sha256": sha, "download": False, **extra})


# ----------------------------------------------------------------------------- conventions
def test_rotation_is_the_wheels_rz_ry_rx():
    x, y, z = 0.3, -0.7, 1.1
    np.testing.assert_allclose(fb.fb_rotation([x, y, z]), rz(z) @ ry(y) @ rx(x), atol=1e-15)
    assert not np.allclose(fb.fb_rotation([x, y, z]), rx(x) @ ry(y) @ rz(z))


def test_get_mat_and_rot_mat():
    m = fb.fb_get_mat([0.1, -0.2, 0.3], [0, np.pi / 2, 0])
    np.testing.assert_allclose(m, [[0, 0, 1, 0.1], [0, 1, 0, -0.2], [-1, 0, 0, 0.3], [0, 0, 0, 1]], atol=1e-15)
    assert fb.fb_rot_mat([0, 0, 1.0], hom=True).shape == (4, 4)
    np.testing.assert_allclose(
        fb.fb_get_mat([0, 0, 0], fb.fb_rot_mat([0, 0, 1.0], hom=True)), fb.fb_rot_mat([0, 0, 1.0], hom=True)
    )


def test_upright_rotation_takes_the_axis_to_z():
    for axis in [(0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1), (1, 0, 0), (-1, 0, 0)]:
        r = fb.upright_rotation(axis)
        np.testing.assert_allclose(r @ np.array(axis, float), [0, 0, 1], atol=1e-15)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
        assert np.linalg.det(r) == pytest.approx(1.0)


# ----------------------------------------------------------------------------- fixture wheel
def test_fixture_parts_land_where_the_poses_compose(tmp_path: Path):
    opts = options(tmp_path)
    refs = ADAPTER.discover(tmp_path, opts, seed=0)
    objects = {r.object_id: ADAPTER.load(r, opts) for r in refs}
    expected = expected_bounds()
    for obj in objects.values():
        for name, mesh in obj.parts:
            np.testing.assert_allclose(mesh.bounds, expected[name], atol=1e-12, err_msg=name)
        assert (obj.up, obj.metres_per_unit, obj.macro_category, obj.license) == ("z", 1.0, "furniture", "MIT")
        assert "FurnitureBench" in obj.attribution and "RSS 2023" in obj.attribution
    table, totem = objects["bench_table"], objects["totem"]
    assert table.names == ["bench_table_top", "bench_table_leg1", "bench_table_leg2"]
    assert table.order == [0, 2, 1] and totem.order == [0, 1, 2]
    changes = "\n".join(table.changes)
    assert (
        "part 'bench_table_leg1': slot 1 of the 2 of pair (0, 1), the slot of its default_assembled_pose"
    ) in changes
    assert "part 'bench_table_leg2': slot 0 of the 2 of pair (0, 2), the first free slot" in changes
    assert "bench_table_top.urdf names '../mesh/bench_table/bench_table_top.obj', missing relative" in changes
    assert not any("URDF" in c for c in totem.changes)
    assert totem.changes[-1].startswith("turned upright: axis [0.0, -1.0, 0.0] of the base part 'totem_base'")
    assert any(f.endswith(f"{WHEEL}!furniture_bench/assets/furniture/mesh/totem/totem_cap.obj") for f in totem.files)


def test_the_fixture_tells_right_from_left_composition():
    """pose_cap = pose_bar @ slot (the wheel's inv(pose_i) @ pose_j); slot @ pose_bar lands elsewhere."""
    bar = fb.fb_get_mat([0, -0.03, 0], [0, 0, -np.pi / 2])
    slot = fb.fb_get_mat([0.03, 0, 0], [0, 0, 0])
    np.testing.assert_allclose((bar @ slot)[:3, 3], [0, -0.06, 0], atol=1e-15)
    assert np.abs((slot @ bar)[:3, 3] - [0, -0.06, 0]).max() > 0.02


def test_discover_lists_only_furniture_with_poses_of_its_own(tmp_path: Path):
    opts = options(tmp_path)
    assert [r.object_id for r in ADAPTER.discover(tmp_path, opts, 0)] == ["bench_table", "totem"]
    only = ADAPTER.options({"sha256": opts.sha256, "furniture": ["totem"]})
    assert [r.object_id for r in ADAPTER.discover(tmp_path, only, 0)] == ["totem"]
    wrong = ADAPTER.options({"sha256": opts.sha256, "furniture": ["one_piece", "sofa"]})
    available = r"no furniture \['one_piece', 'sofa'\]; the wheel has \['bench_table', 'totem'\]"
    with pytest.raises(AdapterError, match=available):
        ADAPTER.discover(tmp_path, wrong, 0)


def test_options_are_checked():
    with pytest.raises(ValueError, match="extra"):
        ADAPTER.options({"furnitures": ["chair"]})
    with pytest.raises(ValueError, match="sha256"):
        ADAPTER.options({"sha256": "abc"})
    assert ADAPTER.options({}).sha256 == fb.WHEEL_SHA256


def test_missing_wheel_without_download_says_how_to_fetch(tmp_path: Path):
    how = rf"{WHEEL}: missing; fetch it with .* -m pip download furniture-bench==0.1 --no-deps -d"
    with pytest.raises(AdapterError, match=how):
        ADAPTER.discover(tmp_path, ADAPTER.options({"download": False}), 0)


def test_wrong_hash_is_an_error_naming_the_wheel(tmp_path: Path):
    write_wheel(tmp_path)
    with pytest.raises(AdapterError, match=rf"{WHEEL}: sha256 [0-9a-f]{{64}} is not the pinned {fb.WHEEL_SHA256}"):
        ADAPTER.discover(tmp_path, ADAPTER.options({}), 0)


class FakePip:
    """Stands in for ``subprocess.run``: writes the fixture wheel into the ``-d`` folder."""

    def __init__(self, returncode: int = 0):
        self.returncode, self.calls = returncode, []

    def __call__(self, cmd, **kwargs):
        self.calls.append(cmd)
        if self.returncode == 0:
            write_wheel(Path(cmd[cmd.index("-d") + 1]))
        return subprocess.CompletedProcess(cmd, self.returncode, "", "ERROR: No matching distribution found")


def test_fetch_downloads_with_pip_and_checks_the_hash(tmp_path: Path, monkeypatch):
    sha = write_wheel(tmp_path / "reference")
    pip = FakePip()
    monkeypatch.setattr(fb.subprocess, "run", pip)
    root = tmp_path / "raw"
    refs = ADAPTER.discover(root, ADAPTER.options({"sha256": sha}), 0)  # download: true fetches
    assert [r.object_id for r in refs] == ["bench_table", "totem"]
    cmd = pip.calls[0]
    assert cmd[:4] == [sys.executable, "-m", "pip", "download"]
    assert "furniture-bench==0.1" in cmd and "--no-deps" in cmd and cmd[cmd.index("-d") + 1] == str(root)
    (root / WHEEL).unlink()
    with pytest.raises(AdapterError, match="is not the pinned"):
        ADAPTER.fetch(root, ADAPTER.options({}))
    assert not (root / WHEEL).exists()


def test_failed_download_is_a_fetch_error(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(fb.subprocess, "run", FakePip(returncode=1))
    with pytest.raises(fb.FetchError, match="No matching distribution found"):
        ADAPTER.fetch(tmp_path, ADAPTER.options({}))


def test_unsupported_pose_expression_names_module_and_line(tmp_path: Path):
    broken = BENCH_TABLE.replace("get_mat([-0.04, 0.04, 0.0], [0, 0, 0])", "get_mat(offset(), [0, 0, 0])")
    opts = options(tmp_path, modules={"broken": broken})
    with pytest.raises(AdapterError, match=r"furniture_bench/furniture/broken.py:19: cannot evaluate .*'offset\(\)'"):
        ADAPTER.discover(tmp_path, opts, 0)


def test_more_identical_parts_than_slots_is_an_error(tmp_path: Path):
    leg2 = 'Leg(furniture_conf["leg2"], 2),'
    three = BENCH_TABLE.replace(leg2, leg2 + '\n            Leg(furniture_conf["leg2"], 3),')
    three = three.replace(
        "self.should_be_assembled = [(0, 2), (0, 1)]",
        "self.assembled_rel_poses[(0, 3)] = self.assembled_rel_poses[(0, 1)]\n"
        "        self.should_be_assembled = [(0, 2), (0, 1), (0, 3)]",
    )
    opts = options(tmp_path, modules={"three_legs": three})
    ref = next(r for r in ADAPTER.discover(tmp_path, opts, 0) if r.object_id == "three_legs")
    with pytest.raises(AdapterError, match=r"three_legs.py: pair \(0, 3\): all 2 slots taken"):
        ADAPTER.load(ref, opts)


def test_erratum_applies_only_to_its_published_value():
    spec = fb.FurnitureSpec(
        "cabinet",
        "m.py",
        "cabinet",
        ["body", "door"],
        [[fb.fb_get_mat([-0.02275, -0.0375, 0.025], [0, np.pi / 2, 0])]],
        {(0, 1): 0},
        [(0, 1)],
    )
    _, poses, changes = fb.place_parts(spec, {})
    np.testing.assert_allclose(poses[1][:3, 3], [-0.0275, -0.0375, 0.025])
    assert changes[0].startswith("slot 0 of pair (0, 1): translation [-0.02275, -0.0375, 0.025] m corrected")
    spec.slots[0][0][:3, 3] = [-0.02, -0.0375, 0.025]
    _, poses, changes = fb.place_parts(spec, {})
    np.testing.assert_allclose(poses[1][:3, 3], [-0.02, -0.0375, 0.025])
    assert changes == []


# ----------------------------------------------------------------------------- the real wheel
@pytest.fixture(scope="module")
def real_wheel() -> Path:
    """The PyPI wheel in a cache shared across test runs (downloaded once)."""
    opts = ADAPTER.options({})
    wheel = CACHE / WHEEL
    if not wheel.is_file():
        try:
            ADAPTER.fetch(CACHE, opts)
        except fb.FetchError as exc:
            pytest.skip(f"furniture-bench==0.1 could not be downloaded (no network?): {exc}")
    ADAPTER.check_wheel(wheel, opts)
    return CACHE


def ingest_real(root: Path, out: Path, options: dict | None = None):
    params = load_params(
        PROJECT_ROOT / "params.yaml",
        overrides={
            "assets.procedural.categories": [],
            "assets.sources": [{"adapter": "furniture_bench", "path": str(root), "options": options or {}}],
        },
    )
    return ingest(params, out, progress=False, workdir=root.parent)


def part_z(out: Path, furniture: str) -> dict[str, tuple[float, float]]:
    record, meshes = read_object(out / "furniture_bench" / furniture)
    return {
        p.name: (float(m.vertices[:, 2].min()), float(m.vertices[:, 2].max())) for p, m in zip(record.parts, meshes)
    }


def test_real_wheel_every_furniture_is_accepted_upright(real_wheel: Path, tmp_path: Path):
    report = ingest_real(real_wheel, tmp_path)
    assert report.rejected == []
    assert {a.id: a.n_parts for a in report.accepted} == REAL_PARTS
    repairs = {(r.object_id, r.repair) for r in report.repairs}
    assert any(o == "cabinet" and "-0.02275" in r and "corrected to [-0.0275" in r for o, r in repairs)
    assert sum(o == "chair" and "corrected to" in r and "0.0815" in r for o, r in repairs) == 2
    z = {f: part_z(tmp_path, f) for f in REAL_PARTS}

    def highest(furniture: str) -> str:
        return max(z[furniture], key=lambda name: z[furniture][name][1])

    def lowest(furniture: str) -> str:
        return min(z[furniture], key=lambda name: z[furniture][name][0])

    for table, top in (("square_table", "square_table_top"), ("desk", "desk_top"), ("stool", "stool_seat")):
        assert highest(table) == top
        legs = [(lo, hi) for name, (lo, hi) in z[table].items() if name != top]
        assert all(lo < 0.01 for lo, _ in legs)  # every leg stands on the floor (meshes differ by < 1 mm)
        assert z[table][top][0] > 0.5 * max(hi for _, hi in legs)  # the top sits on the legs
    assert (lowest("round_table"), highest("round_table")) == ("round_table_base", "round_table_top")
    assert (lowest("lamp"), highest("lamp")) == ("lamp_base", "lamp_hood")
    assert highest("cabinet") == "cabinet_top" and highest("chair") == "chair_back"
    assert sum(z["drawer"]["drawer_container_top"]) > sum(z["drawer"]["drawer_container_bottom"]) + 0.5
    record, _ = read_object(tmp_path / "furniture_bench" / "square_table")
    assert record.scale_m == pytest.approx(0.1625, abs=1e-3)  # the top is 16.25 cm wide
    assert record.order == [0, 4, 3, 1, 2] and record.license == "MIT"


def test_real_wheel_without_errata_cabinet_and_chair_interpenetrate(real_wheel: Path, tmp_path: Path, monkeypatch):
    monkeypatch.setattr(fb, "ERRATA", ())
    monkeypatch.setenv(ALLOW_EMPTY_ENV, "1")  # both are rejected: the source yields nothing
    report = ingest_real(real_wheel, tmp_path, {"furniture": ["cabinet", "chair"]})
    reasons = {r.object_id: r.reason for r in report.rejected}
    assert set(reasons) == {"cabinet", "chair"}
    assert (
        "interpenetration: part 'cabinet_body' (index 0) and part 'cabinet_door_left' (index 1) overlap by 2.98%"
    ) in reasons["cabinet"]
    assert "part 'chair_seat' (index 0) and part 'chair_nut1' (index 4) overlap by 1.00%" in reasons["chair"]
