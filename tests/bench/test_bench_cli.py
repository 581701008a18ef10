"""``assemlm bench preview | stats``: counts on a bench with known contents, the preview PNG
(size, planted manual images, clouds), errors with exit status, and one real bench."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from assemlm.bench.cli import bench_stats, closest_ids, find_step
from assemlm.bench.preview import ACCENT, DEFAULT_SIZE, canonical_clouds, decode_png, preview_figure
from assemlm.bench.shards import (
    INSTRUCTION_KINDS,
    MANUAL_STATES,
    STYLES,
    instruction_column,
    manual_column,
    rows_to_table,
    shard_name,
    write_table_atomic,
)
from assemlm.cli import main
from assemlm.fileio import write_json_atomic
from assemlm.geometry.perturb import apply_rigid, pose_label, sample_so3_perturbation

from .small import SMALL

N = 64
#: A distinct solid colour per manual image (state, style), planted in every synthetic row.
PLANTED = {
    ("before", "freestyle"): (230, 25, 75),
    ("before", "non_freestyle"): (60, 180, 75),
    ("before", "lineart"): (0, 130, 200),
    ("after", "freestyle"): (145, 30, 180),
    ("after", "non_freestyle"): (70, 240, 240),
    ("after", "lineart"): (240, 50, 230),
}
#: (split, shard index, shard count, source, object_id, category, macro, steps): the synthetic
#: bench. Hand counts: train 4 steps / 2 objects (two shards), test 4 / 2, zeroshot 1 / 1;
#: ikea_manual/chair_000 and procedural/chair_000 are different objects.
OBJECTS = [
    ("train", 0, 2, "procedural", "chair_000", "chair", "furniture", 3),
    ("train", 1, 2, "procedural", "peg_000", "peg_in_hole", "daily", 1),
    ("test", 0, 1, "procedural", "box_000", "broken_box", "fragment", 2),
    ("test", 0, 1, "partnet", "chair_001", "chair", "furniture", 2),
    ("zeroshot", 0, 1, "ikea_manual", "chair_000", "chair", "furniture", 1),
]
INVALID = [{"object": "procedural/box_777", "reason": "part 2 is never connected"}]


def planted_png(rgb: tuple[int, int, int], size: int = 32) -> bytes:
    """A ``size``-pixel square of ``rgb`` crossed by a black diagonal (top left to bottom right)."""
    image = np.full((size, size, 3), rgb, dtype=np.uint8)
    image[np.arange(size), np.arange(size)] = 0
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()


def assert_manuals_drawn_exactly(png: Path, row: dict) -> None:
    """Every pixel of every manual image of ``row`` is in the preview ``png``, unchanged: the
    centre of each pixel's block in its panel (located from the same figure's axes) has the
    pixel's exact colour."""
    figure = preview_figure(row)
    figure.canvas.draw()
    pixels = np.asarray(Image.open(png).convert("RGB"))
    height = pixels.shape[0]
    for state in MANUAL_STATES:
        for style in STYLES:
            column = manual_column(state, style)
            (ax,) = [a for a in figure.axes if a.get_gid() == column]
            source = decode_png(row[column])
            h, w = source.shape[:2]
            box = ax.get_window_extent()  # display pixels, origin bottom left
            xs = (box.x0 + (np.arange(w) + 0.5) * box.width / w).astype(int)
            ys = (height - box.y1 + (np.arange(h) + 0.5) * box.height / h).astype(int)
            np.testing.assert_array_equal(pixels[np.ix_(ys, xs)], source, err_msg=column)


def synthetic_row(
    index: int,
    split: str,
    source: str,
    object_id: str,
    category: str,
    macro: str,
    step: int,
    n_steps: int,
    rng: np.random.Generator,
) -> dict:
    """A full STEP_SCHEMA row: canonical clouds P_f (a box) and P_m (a small box above it),
    so3-perturbed; precise score 0.5 / 0.75 alternating (by global index), precise rejected
    index % 3; vague score 1.0, vague rejected 2."""
    P_f = rng.uniform([-0.5, -0.3, 0.0], [0.5, 0.3, 0.4], size=(N, 3))
    P_m = rng.uniform([-0.1, -0.1, 0.4], [0.1, 0.1, 0.6], size=(N, 3))
    p = sample_so3_perturbation(P_f, P_m, rng)
    R, t = pose_label(p)
    row = {
        "sample_id": f"{source}/{object_id}/{step:03d}",
        "object_id": object_id,
        "source": source,
        "category": category,
        "macro_category": macro,
        "split": split,
        "step": step,
        "n_steps": n_steps,
        "seed": 1000 + index,
        "moving_part": step,
        "fixed_parts": list(range(step)),
        "moving_part_name": f"part_{step}",
        "fixed_part_names": [f"part_{i}" for i in range(step)],
        "fixed_cloud": apply_rigid(P_f, p.A_f, p.b_f),
        "moving_cloud": apply_rigid(P_m, p.A_m, p.b_m),
        "label_R": R,
        "label_t": t,
        "pose9": np.concatenate([t, R[:, 0], R[:, 1]]),
        "pose_bins": np.arange(9),
        "A_f": p.A_f,
        "b_f": p.b_f,
        "A_m": p.A_m,
        "b_m": p.b_m,
        "canonical": (P_f, P_m),  # not a column: kept for the checks
    }
    for (state, style), rgb in PLANTED.items():
        row[manual_column(state, style)] = planted_png(rgb)
    row["manual_new_part_share"] = 0.25
    precise, vague = instruction_column("precise"), instruction_column("vague")
    row |= {
        precise: f"Place part_{step} on top of part_0 (step {step} of {object_id}).",
        f"{precise}_score": 0.5 + 0.25 * (index % 2),
        f"{precise}_rejected": index % 3,
        vague: f"Put the next piece on {object_id}.",
        f"{vague}_score": 1.0,
        f"{vague}_rejected": 2,
    }
    return row


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, dict[str, dict]]:
    """The bench of :data:`OBJECTS` (shards + manifest) and its rows by sample id."""
    bench = tmp_path_factory.mktemp("synthetic") / "bench"
    rng = np.random.default_rng(0)
    shards: dict[str, list[dict]] = {}
    rows: dict[str, dict] = {}
    index = 0
    for split, shard, count, source, object_id, category, macro, n_steps in OBJECTS:
        for step in range(1, n_steps + 1):
            row = synthetic_row(index, split, source, object_id, category, macro, step, n_steps, rng)
            shards.setdefault(shard_name(split, shard, count), []).append(row)
            rows[row["sample_id"]] = row
            index += 1
    entries = []
    for name, shard_rows in shards.items():
        digest = write_table_atomic(rows_to_table(shard_rows), bench / name)
        entries.append({"file": name, "split": name.split("-")[0], "rows": len(shard_rows), "sha256": digest})
    write_json_atomic(
        bench / "manifest.json",
        {
            "schema_version": 2,
            "params_hash": "p" * 64,
            "content_hash": "c" * 64,
            "counts": {
                "train": {"steps": 4, "objects": 2},
                "test": {"steps": 4, "objects": 2},
                "zeroshot": {"steps": 1, "objects": 1},
            },
            "rejected": {"label_out_of_range": 3, "no_instruction": 1, "invalid_objects": INVALID},
            "shards": entries,
        },
    )
    return bench, rows


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main(["bench", *argv])
    out, err = capsys.readouterr()
    return status, out, " ".join(err.split())


# ----------------------------------------------------------------------------- stats
def test_stats_equal_hand_counts(synthetic) -> None:
    bench, _ = synthetic
    stats = bench_stats(bench)
    assert stats["splits"] == {
        "train": {"steps": 4, "objects": 2, "samples": 24},
        "test": {"steps": 4, "objects": 2, "samples": 24},
        "zeroshot": {"steps": 1, "objects": 1, "samples": 6},
    }
    assert stats["total"] == {"steps": 9, "objects": 5, "samples": 54}
    assert stats["samples_per_step"] == len(STYLES) * len(INSTRUCTION_KINDS) == 6
    assert stats["macro"] == {
        "daily": {"train": 1, "test": 0, "zeroshot": 0, "all": 1},
        "fragment": {"train": 0, "test": 2, "zeroshot": 0, "all": 2},
        "furniture": {"train": 3, "test": 2, "zeroshot": 1, "all": 6},
    }
    assert stats["category"]["chair"] == {
        "macro": "furniture",
        "objects": 3,
        "steps": {"train": 3, "test": 2, "zeroshot": 1, "all": 6},
    }
    assert stats["category"]["broken_box"]["steps"]["all"] == 2
    assert stats["category"]["peg_in_hole"] == {
        "macro": "daily",
        "objects": 1,
        "steps": {"train": 1, "test": 0, "zeroshot": 0, "all": 1},
    }
    # precise: scores 0.5 (five even indices) and 0.75 (four odd), rejected 0,1,2,0,1,2,0,1,2
    precise, vague = stats["instructions"]["precise"], stats["instructions"]["vague"]
    assert precise["steps"] == precise["scored"] == 9 and precise["rejected"] == 9
    assert precise["mean_score"] == pytest.approx(5.5 / 9) and precise["min_score"] == 0.5
    assert vague["mean_score"] == 1.0 and vague["min_score"] == 1.0 and vague["rejected"] == 18
    assert stats["manifest"] == {
        "params_hash": "p" * 64,
        "content_hash": "c" * 64,
        "shards": 4,
        "rejected": {"label_out_of_range": 3, "no_instruction": 1},
        "invalid_objects": INVALID,
    }
    assert stats["warnings"] == []


def test_stats_json_and_tables(synthetic, capsys) -> None:
    bench, _ = synthetic
    status, out, _ = run(capsys, "stats", "--bench", str(bench), "--json")
    assert status == 0
    assert json.loads(out) == json.loads(json.dumps(bench_stats(bench)))
    status, out, _ = run(capsys, "stats", "--bench", str(bench))
    assert status == 0
    cells = {tuple(c.strip() for c in line.split("│")[1:-1]) for line in out.splitlines() if line.startswith("│")}
    assert ("train", "2", "4", "24") in cells and ("zeroshot", "1", "1", "6") in cells
    assert ("all", "5", "9", "54") in cells  # the splits table's total row
    assert ("chair", "furniture", "3", "3", "2", "1", "6") in cells
    assert ("precise", "9", "0.611", "0.500", "9") in cells
    assert ("rejected steps: label out of range", "3") in cells
    assert ("rejected steps: no instruction", "1") in cells
    assert ("rejected: invalid objects", "1") in cells
    assert any(c[0] == "procedural/box_777" for c in cells)


def test_stats_warn_when_the_manifest_disagrees(synthetic, tmp_path: Path) -> None:
    bench, _ = synthetic
    copy = tmp_path / "bench"
    copy.mkdir()
    for f in bench.glob("*.parquet"):
        (copy / f.name).write_bytes(f.read_bytes())
    assert bench_stats(copy)["manifest"] is None
    assert any("manifest.json is missing" in w for w in bench_stats(copy)["warnings"])
    manifest = json.loads((bench / "manifest.json").read_text())
    manifest["counts"]["train"]["steps"] = 5
    (copy / "manifest.json").write_text(json.dumps(manifest))
    assert bench_stats(copy)["warnings"] == ["manifest.json records 5 steps in train, the shards hold 4"]


# ----------------------------------------------------------------------------- preview
def test_find_step_reads_the_one_row(synthetic) -> None:
    bench, rows = synthetic
    row = find_step(bench, "partnet/chair_001/002")
    assert row["sample_id"] == "partnet/chair_001/002" and row["split"] == "test"
    assert row[instruction_column("vague")] == rows["partnet/chair_001/002"][instruction_column("vague")]
    assert find_step(bench, "partnet__chair_001__002")["sample_id"] == "partnet/chair_001/002"
    P_f, P_m = canonical_clouds(row)  # the assembled clouds come back from (A, b)
    np.testing.assert_allclose(P_f, rows["partnet/chair_001/002"]["canonical"][0], atol=1e-5)
    np.testing.assert_allclose(P_m, rows["partnet/chair_001/002"]["canonical"][1], atol=1e-5)


def test_find_step_across_row_groups_and_batches(synthetic, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    _, rows = synthetic
    template = rows["procedural/box_000/001"]
    many = [template | {"sample_id": f"procedural/box_000/{k:03d}", "step": k, "seed": k} for k in range(1, 301)]
    bench = tmp_path / "bench"
    bench.mkdir()
    pq.write_table(rows_to_table(many), bench / shard_name("test", 0, 1), row_group_size=100)
    assert pq.ParquetFile(bench / shard_name("test", 0, 1)).num_row_groups == 3
    for k in (1, 64, 65, 100, 101, 199, 250, 300):
        row = find_step(bench, f"procedural/box_000/{k:03d}")
        assert (row["sample_id"], row["step"], row["seed"]) == (f"procedural/box_000/{k:03d}", k, k)


def test_preview_png_holds_the_planted_manuals(synthetic, tmp_path: Path, capsys) -> None:
    bench, _ = synthetic
    out = tmp_path / "deep" / "er" / "step.png"
    status, stdout, _ = run(capsys, "preview", "procedural/chair_000/002", "--bench", str(bench), "--out", str(out))
    assert status == 0 and f"wrote {out}" in stdout
    assert [p.name for p in out.parent.iterdir()] == ["step.png"]  # no temporary left
    image = Image.open(out)
    assert image.format == "PNG" and image.size == DEFAULT_SIZE
    pixels = np.asarray(image.convert("RGB"))
    grey = pixels.astype(int).sum(axis=-1) // 3
    assert (grey < 250).mean() > 0.3 and (grey < 60).sum() > 2000  # not blank: images, text
    centres = {}
    for key, rgb in PLANTED.items():
        ys, xs = np.nonzero(np.all(pixels == rgb, axis=-1))
        assert len(ys) > 200 * 200, (key, len(ys))  # drawn unscaled in colour, ~280 px a side
        assert xs.max() < DEFAULT_SIZE[0] * 0.62  # in the manual grid on the left
        centres[key] = (xs.mean(), ys.mean())
    for style in STYLES:  # rows: before above after
        assert centres[("before", style)][1] < centres[("after", style)][1]
    for state in MANUAL_STATES:  # columns: Freestyle, Non-Freestyle, Lineart
        xs = [centres[(state, style)][0] for style in STYLES]
        assert xs == sorted(xs)
    # the moving cloud's accent colour is on the right (the 3D panels), nowhere in the grid
    assert_manuals_drawn_exactly(out, find_step(bench, "procedural/chair_000/002"))
    accent = tuple(int(ACCENT[i : i + 2], 16) for i in (1, 3, 5))
    near = np.nonzero(np.abs(pixels.astype(int) - accent).max(axis=-1) <= 8)[1]
    assert len(near) > 50 and near.min() > DEFAULT_SIZE[0] * 0.6


def test_preview_default_path(synthetic, tmp_path: Path, monkeypatch, capsys) -> None:
    bench, _ = synthetic
    monkeypatch.chdir(tmp_path)
    status, _, _ = run(capsys, "preview", "ikea_manual/chair_000/001", "--bench", str(bench))
    assert status == 0
    assert Image.open(tmp_path / "reports/bench_preview/ikea_manual__chair_000__001.png").size == DEFAULT_SIZE


def test_unknown_sample_lists_close_ids(synthetic, tmp_path: Path, capsys) -> None:
    bench, _ = synthetic
    status, _, err = run(
        capsys, "preview", "procedural/chair_000/007", "--bench", str(bench), "--out", str(tmp_path / "x.png")
    )
    assert status == 1 and not (tmp_path / "x.png").exists()
    assert "unknown sample 'procedural/chair_000/007'" in err
    assert "closest: procedural/chair_000/" in err
    status, _, err = run(capsys, "preview", "procedural/chiar_000/001", "--bench", str(bench))
    assert status == 1 and "procedural/chair_000/001" in err
    ids = [f"{s}/{o}/{k:03d}" for s, o in (("a", "x"), ("b", "y")) for k in range(1, 9)]
    assert closest_ids("a/x/009", ids) == closest_ids("a/x/009", ids)[:5] and len(closest_ids("a/x/009", ids)) == 5
    assert all(i.startswith("a/x/") for i in closest_ids("a/x/009", ids))


def test_missing_bench_or_no_shards(tmp_path: Path, capsys) -> None:
    missing = tmp_path / "nowhere"
    for argv in (["preview", "procedural/chair_000/001"], ["stats"]):
        status, _, err = run(capsys, *argv, "--bench", str(missing))
        assert status == 1 and str(missing) in err and "assemlm generate" in err
    (tmp_path / "empty").mkdir()
    status, _, err = run(capsys, "stats", "--bench", str(tmp_path / "empty"))
    assert status == 1 and "holds no AssemBench shards" in err and "assemlm generate" in err


# ----------------------------------------------------------------------------- a real bench
def test_preview_and_stats_of_a_generated_bench(bench: Path, tmp_path: Path, capsys) -> None:
    from assemlm.bench.shards import read_split

    stats = bench_stats(bench)
    manifest = json.loads((bench / "manifest.json").read_text())
    assert stats["warnings"] == []  # the shards agree with the manifest
    assert stats["total"]["steps"] == sum(c["steps"] for c in manifest["counts"].values()) > 0
    assert set(stats["category"]) <= set(SMALL["assets.procedural.categories"])
    assert stats["manifest"]["rejected"]["label_out_of_range"] == manifest["rejected"]["label_out_of_range"]
    for kind in INSTRUCTION_KINDS:
        assert stats["instructions"][kind]["scored"] == stats["total"]["steps"]
        assert 0 < stats["instructions"][kind]["min_score"] <= stats["instructions"][kind]["mean_score"] <= 1

    split = next(iter(stats["splits"]))
    table = read_split(bench, split, columns=["sample_id", "step"]).to_pylist()
    sample_id = max(table, key=lambda r: r["step"])["sample_id"]  # a step with several fixed parts
    out = tmp_path / "real.png"
    status, stdout, _ = run(capsys, "preview", sample_id, "--bench", str(bench), "--out", str(out))
    assert status == 0 and f"wrote {out}" in stdout
    assert Image.open(out).size == DEFAULT_SIZE
    row = find_step(bench, sample_id)
    assert_manuals_drawn_exactly(out, row)
    fixed, moving = canonical_clouds(row)  # back in the canonical frame: z up from 0, |x|, |y| <= 1/2
    for cloud in (fixed, moving):
        assert cloud[:, 2].min() > -1e-4 and cloud[:, 2].max() < 1 + 1e-4
        assert np.abs(cloud[:, :2]).max() < 0.5 + 1e-4
