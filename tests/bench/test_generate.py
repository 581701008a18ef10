"""The generate stage: exact labels in the shards, determinism, splits, rejections."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from assemlm.assets.store import iter_object_dirs, read_object
from assemlm.bench.generate import LEDGER_FILE, generate, part_clouds
from assemlm.bench.instructions import category_words
from assemlm.bench.render import ACCENT_RGB, MIN_NEW_PART_PIXELS
from assemlm.bench.shards import (
    STYLES,
    clouds,
    decode_png,
    fixed_arrays,
    instruction_column,
    manual_column,
    read_split,
    split_shards,
)
from assemlm.emptiness import ALLOW_EMPTY_ENV
from assemlm.geometry.perturb import apply_rigid, to_canonical

from .small import SMALL, small_params


def all_rows(bench: Path):
    import pyarrow as pa

    return pa.concat_tables([read_split(bench, s) for s in ("train", "test")])


def test_labels_reassemble_the_canonical_clouds(assets: Path, bench: Path):
    """``X_m @ R.T + t`` is the moving part assembled, in the fixed input frame; the canonical
    clouds come back from (A, b) and are the FPS clouds of the stored parts."""
    table = all_rows(bench)
    X_f, X_m = clouds(table, "fixed_cloud").astype(np.float64), clouds(table, "moving_cloud").astype(np.float64)
    R, t = fixed_arrays(table, "label_R", (3, 3)), fixed_arrays(table, "label_t", (3,))
    A_f, b_f = fixed_arrays(table, "A_f", (3, 3)), fixed_arrays(table, "b_f", (3,))
    A_m, b_m = fixed_arrays(table, "A_m", (3, 3)), fixed_arrays(table, "b_m", (3,))
    params = small_params()
    by_object = {d.name: d for d in iter_object_dirs(assets)}
    for i, row in enumerate(table.to_pylist()):
        P_m = to_canonical(X_m[i], A_m[i], b_m[i])
        np.testing.assert_allclose(apply_rigid(X_m[i], R[i], t[i]), apply_rigid(P_m, A_f[i], b_f[i]), atol=1e-5)
        record, meshes = read_object(by_object[row["object_id"]])
        _, part = part_clouds(meshes, params, record.source, record.id)
        np.testing.assert_allclose(P_m, part[row["moving_part"]], atol=1e-5)
        P_f = to_canonical(X_f[i], A_f[i], b_f[i])
        fixed_union = np.concatenate([part[j] for j in row["fixed_parts"]])
        assert np.min(np.linalg.norm(P_f[:, None] - fixed_union[None], axis=-1), axis=1).max() < 1e-5
        # so3 policy: each cloud is centred (its centroid goes to the origin).
        np.testing.assert_allclose(X_m[i].mean(axis=0), 0, atol=1e-5)


def test_steps_follow_the_order_and_cover_every_part(bench: Path):
    table = all_rows(bench).to_pylist()
    by_object: dict[str, list] = {}
    for row in table:
        by_object.setdefault(row["object_id"], []).append(row)
    for rows in by_object.values():
        rows.sort(key=lambda r: r["step"])
        assert [r["step"] for r in rows] == list(range(1, rows[0]["n_steps"] + 1))
        last = rows[-1]
        assert sorted(last["fixed_parts"] + [last["moving_part"]]) == list(range(last["n_steps"] + 1))
        for a, b in zip(rows, rows[1:]):
            assert b["fixed_parts"] == a["fixed_parts"] + [a["moving_part"]]


def test_splits_are_by_object(bench: Path):
    train = set(read_split(bench, "train").column("object_id").to_pylist())
    test = set(read_split(bench, "test").column("object_id").to_pylist())
    assert train and test and not train & test
    for split, objects in (("train", train), ("test", test)):
        shards = split_shards(bench, split)
        assert len(shards) == min(8, len(objects))
        assert all(s.name.endswith("-of-00008.parquet") for s in shards)


def test_same_params_give_byte_identical_shards(assets: Path, bench: Path, tmp_path: Path):
    again = tmp_path / "again"
    generate(small_params(**{"bench.workers": 2}), assets, again, progress=False)
    for shard in sorted(bench.glob("*.parquet")):
        assert shard.read_bytes() == (again / shard.name).read_bytes(), shard.name
    first, second = (json.loads((d / "manifest.json").read_text()) for d in (bench, again))
    assert first["content_hash"] == second["content_hash"]
    assert first["params_hash"] != second["params_hash"] or first == second  # workers are params too


def test_other_seed_changes_the_shards(assets: Path, bench: Path, tmp_path: Path):
    other = tmp_path / "other"
    generate(small_params(seed=1), assets, other, progress=False)
    a = json.loads((bench / "manifest.json").read_text())
    b = json.loads((other / "manifest.json").read_text())
    assert a["content_hash"] != b["content_hash"]


def test_out_of_range_labels_are_rejected_and_counted(
    assets: Path, bench: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    monkeypatch.setenv(ALLOW_EMPTY_ENV, "1")  # the narrow range may empty a split
    total = sum(s["rows"] for s in json.loads((bench / "manifest.json").read_text())["shards"])
    out = tmp_path / "narrow"
    manifest = generate(small_params(**{"pose.translation_range": 0.05}), assets, out, progress=False)
    kept = sum(s["rows"] for s in manifest["shards"])
    rejected = manifest["rejected"]["label_out_of_range"]
    assert rejected > 0 and kept + rejected == total
    t = np.concatenate([fixed_arrays(read_split(out, s), "label_t", (3,)) for s in ("train", "test")])
    assert len(t) == 0 or np.abs(t).max() <= 0.05


def test_manifest_counts_match_the_shards(bench: Path):
    manifest = json.loads((bench / "manifest.json").read_text())
    for split in ("train", "test"):
        table = read_split(bench, split)
        counts = manifest["counts"][split]
        assert counts["steps"] == table.num_rows
        assert counts["objects"] == len(set(table.column("object_id").to_pylist()))
        assert sum(v for k, v in counts.items() if k.startswith("macro/")) == table.num_rows


def test_empty_asset_store_is_a_clear_error(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="no objects"):
        generate(small_params(), tmp_path / "empty", tmp_path / "out", progress=False)


def test_huggingface_datasets_reads_the_shards(bench: Path):
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset("parquet", data_files={"test": [str(p) for p in split_shards(bench, "test")]})
    assert ds["test"].num_rows == read_split(bench, "test").num_rows
    assert len(ds["test"][0]["moving_cloud"]) == 64


def test_kill_and_resume_gives_identical_shards(assets: Path, bench: Path, tmp_path: Path):
    """A real SIGKILL after two finished shards, then a rerun: same bytes as one clean run."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "resumed"
    settings = json.dumps(SMALL | {"bench.workers": 1})
    code = (
        "import json, sys; from pathlib import Path\n"
        "from assemlm.bench.generate import generate\n"
        "from assemlm.config import PROJECT_ROOT, load_params\n"
        "params = load_params(PROJECT_ROOT / 'params.yaml', overrides=json.loads(sys.argv[1]))\n"
        "generate(params, Path(sys.argv[2]), Path(sys.argv[3]), progress=False)\n"
    )
    # Its own session: the kill takes the shard workers with it, as a real crash would.
    proc = subprocess.Popen([sys.executable, "-c", code, settings, str(assets), str(out)], start_new_session=True)
    progress = out / LEDGER_FILE
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if len(json.loads(progress.read_text())["shards"]) >= 2:
                break
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            pass
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists(), "the run finished before it could be killed"
    finished = json.loads(progress.read_text())["shards"]
    assert len(finished) >= 2

    manifest = generate(small_params(), assets, out, progress=False)
    assert (out / LEDGER_FILE).read_bytes() == (bench / LEDGER_FILE).read_bytes()
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in bench.iterdir())
    for shard in bench.glob("*.parquet"):
        assert shard.read_bytes() == (out / shard.name).read_bytes(), shard.name
    assert manifest["content_hash"] == json.loads((bench / "manifest.json").read_text())["content_hash"]


def test_changed_settings_do_not_reuse_interrupted_shards(assets: Path, bench: Path, tmp_path: Path):
    out = tmp_path / "out"
    shutil.copytree(bench, out)  # a finished run of the first settings ...
    (out / "manifest.json").unlink()  # ... as if interrupted before its manifest
    (out / "stale-00000-of-00008.parquet").write_bytes(b"left over")
    manifest = generate(small_params(seed=1), assets, out, progress=False)
    assert not (out / "stale-00000-of-00008.parquet").exists()
    assert {p.name for p in out.iterdir()} == {"manifest.json", LEDGER_FILE} | {s["file"] for s in manifest["shards"]}


def _accent_pixels(png: bytes) -> int:
    image = decode_png(png).astype(float)
    hue = image / np.maximum(image.max(axis=-1, keepdims=True), 1)  # shading-free colour
    accent = np.array(ACCENT_RGB) / max(ACCENT_RGB)
    return int(np.count_nonzero(np.abs(hue - accent).max(axis=-1) < 0.12))


def test_the_after_image_marks_the_new_part_and_the_before_image_nothing(bench: Path):
    """In every style: the after image shows the new part in the accent colour (at least the
    visibility floor's pixels); the before image shows the assembled parts unmarked; the share
    recorded is the new part's share before the floor."""
    for row in all_rows(bench).to_pylist():
        for style in STYLES:
            assert _accent_pixels(row[manual_column("before", style)]) == 0, (row["sample_id"], style)
            assert _accent_pixels(row[manual_column("after", style)]) >= MIN_NEW_PART_PIXELS, (row["sample_id"], style)
        painted = _accent_pixels(row[manual_column("after", "non_freestyle")]) / small_params().bench.manual_size ** 2
        assert 0 <= row["manual_new_part_share"] <= painted + 0.02


def test_manual_images_have_the_three_styles(bench: Path):
    """Lineart: black lines on white (the after image also marks the new part); Non-Freestyle:
    shading, no black line pixels; Freestyle: Non-Freestyle with the line pixels painted black.
    Sizes follow ``bench.manual_size``."""
    size = small_params().bench.manual_size
    for row in all_rows(bench).to_pylist():
        for state in ("before", "after"):
            free, plain, line = (decode_png(row[manual_column(state, s)]) for s in STYLES)
            assert free.shape == plain.shape == line.shape == (size, size, 3)
            assert (line == 0).all(axis=-1).any()
            if state == "before":
                assert set(np.unique(line)) <= {0, 255}
            assert not (plain == 0).all(axis=-1).any() and len(np.unique(plain)) > 2  # white + shades
            black = (free == 0).all(axis=-1)
            assert black.any()
            assert np.array_equal(free[~black], plain[~black])


def test_instructions_name_the_step_and_pass_the_judge(bench: Path):
    threshold = small_params().bench.instructions.threshold
    for row in all_rows(bench).to_pylist():
        precise, vague = row[instruction_column("precise")], row[instruction_column("vague")]
        heads = [t for t in row["moving_part_name"].split("_") if not t.isdigit()]
        assert any(h in precise.lower() for h in heads), (precise, row["moving_part_name"])
        assert all(w in vague.lower() for w in category_words(row["category"])), (vague, row["category"])
        for kind in ("precise", "vague"):
            assert row[f"{instruction_column(kind)}_score"] >= threshold
            assert 0 <= row[f"{instruction_column(kind)}_rejected"] <= small_params().bench.instructions.candidates


def test_dask_cluster_gives_the_same_shards_as_the_process_pool(assets: Path, bench: Path, tmp_path: Path):
    """The fan-out on a 2-worker local Dask cluster (by its scheduler address in params)
    writes the same bytes as the process pool."""
    from distributed import LocalCluster

    out = tmp_path / "dask"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        manifest = generate(
            small_params(**{"bench.dask_address": cluster.scheduler_address}), assets, out, progress=False
        )
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in bench.iterdir())
    for shard in bench.glob("*.parquet"):
        assert shard.read_bytes() == (out / shard.name).read_bytes(), shard.name
    assert manifest["content_hash"] == json.loads((bench / "manifest.json").read_text())["content_hash"]
