"""Real parts end to end: declared splits, products kept out of training, missing parts,
empty outputs as errors, and incremental generation (shards of unchanged objects untouched)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from assemlm.assets.ingest import ingest
from assemlm.assets.store import iter_object_dirs, read_record
from assemlm.bench.generate import generate, plan_shards
from assemlm.bench.shards import read_split
from assemlm.emptiness import ALLOW_EMPTY_ENV, EmptyOutputError
from tests.assets.fixtures_folder import box, tower, write_parts
from tests.conftest import SHARED_DATA

from .small import small_params

STOOL = [(0.1, 0.1, 0.4), (0.3, 0.3, 0.05)]


def write_object(folder: Path, sizes=STOOL, yaml_text: str | None = None) -> None:
    write_parts(folder, [f"{name}.obj" for name in ("leg", "seat", "back", "arm")[: len(sizes)]], tower(sizes))
    if yaml_text is not None:
        (folder / "object.yaml").write_text(yaml_text)


def folder_source(path: Path, source: str, **extra) -> dict:
    return {
        "adapter": "folder",
        "path": str(path),
        "source": source,
        "options": {"macro_category": "furniture"},
    } | extra


def ingest_sources(sources: list[dict], out: Path, categories: list[str] | None = None, **extra):
    params = small_params(**{"assets.sources": sources, "assets.procedural.categories": categories or []} | extra)
    return params, ingest(params, out, progress=False)


# ----------------------------------------------------------------------------- splits
def test_a_source_declares_its_split_and_object_yaml_its_own(tmp_path: Path):
    write_object(tmp_path / "real" / "stool_a")
    write_object(tmp_path / "real" / "stool_b", yaml_text="split: train\n")
    write_object(tmp_path / "mixed" / "stool_c", yaml_text="split: zeroshot\nproduct: LACK\n")
    write_object(tmp_path / "mixed" / "stool_d")
    _, report = ingest_sources(
        [folder_source(tmp_path / "real", "real", split="zeroshot"), folder_source(tmp_path / "mixed", "mixed")],
        tmp_path / "store",
    )
    assert len(report.accepted) == 4
    records = {d.name: read_record(d) for d in iter_object_dirs(tmp_path / "store")}
    assert records["stool_a"].split == records["stool_b"].split == "zeroshot"  # the source entry wins
    assert (records["stool_c"].split, records["stool_c"].product) == ("zeroshot", "lack")
    assert records["stool_d"].split is None  # by hash


def test_hash_split_overrides_the_adapters_zeroshot(tmp_path: Path):
    write_parts(tmp_path / "ikea" / "chair_fixture", ["00.obj", "01.obj"], tower(STOOL, up="y"))
    _, report = ingest_sources(
        [{"adapter": "ikea_manual", "path": str(tmp_path / "ikea"), "split": "hash"}], tmp_path / "store"
    )
    (record,) = [read_record(d) for d in iter_object_dirs(tmp_path / "store")]
    assert record.split is None and record.product == "fixture"


def test_a_product_held_zeroshot_is_kept_out_of_training(tmp_path: Path):
    write_object(tmp_path / "zs" / "table_lack", yaml_text="product: lack\n")
    write_object(tmp_path / "train" / "lack_copy", yaml_text="product: lack\nsplit: train\n")
    write_object(tmp_path / "train" / "other", yaml_text="product: agam\nsplit: train\n")
    params, _ = ingest_sources(
        [folder_source(tmp_path / "zs", "zs", split="zeroshot"), folder_source(tmp_path / "train", "furn")],
        tmp_path / "store",
    )
    plan = plan_shards(iter_object_dirs(tmp_path / "store"), params)
    assert plan.excluded == [{"object": "furn/lack_copy", "product": "lack"}]
    planned = {d.name for shards in plan.shards.values() for shard in shards for d in shard}
    assert planned == {"table_lack", "other"}


# ----------------------------------------------------------------------------- rejections
def test_a_piece_with_a_missing_part_file_is_rejected_with_its_reason(tmp_path: Path):
    parts = tower([(0.3, 0.1, 0.3), (0.3, 0.1, 0.3), (0.3, 0.1, 0.3)], up="y")
    write_parts(tmp_path / "ikea" / "chair_gap", ["00.obj", "01.obj", "03.obj"], parts)
    write_parts(tmp_path / "ikea" / "chair_short", ["00.obj", "01.obj", "02.obj"], parts)
    write_parts(tmp_path / "ikea" / "chair_whole", ["00.obj", "01.obj", "02.obj"], parts)
    source = {
        "adapter": "ikea_manual",
        "path": str(tmp_path / "ikea"),
        "options": {"expected_parts": {"chair_short": 4}},
    }
    _, report = ingest_sources([source], tmp_path / "store")
    assert [a.id for a in report.accepted] == ["chair_whole"]
    reasons = {r.object_id: r.reason for r in report.rejected}
    assert "missing part files ['02.obj']" in reasons["chair_gap"]
    assert "missing part files ['03.obj']" in reasons["chair_short"]


def disconnected(folder: Path) -> None:
    write_parts(folder, ["a.obj", "b.obj"], [box((0.2, 0.2, 0.2), (0, 0, 0.1)), box((0.2, 0.2, 0.2), (3, 0, 0.1))])


def test_a_source_whose_every_object_is_rejected_is_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    disconnected(tmp_path / "bad" / "one")
    disconnected(tmp_path / "bad" / "two")
    store = tmp_path / "store"
    with pytest.raises(EmptyOutputError, match=r"source 'bad': all 2 objects rejected: .*disconnected.* \(x2\)"):
        ingest_sources([folder_source(tmp_path / "bad", "bad")], store, categories=["peg_in_hole"])
    assert "disconnected" in (store / "report.md").read_text()  # the cause is there to read
    monkeypatch.setenv(ALLOW_EMPTY_ENV, "1")
    _, report = ingest_sources([folder_source(tmp_path / "bad", "bad")], store, categories=["peg_in_hole"])
    assert len(report.rejected) == 2 and report.accepted


def test_cli_exits_non_zero_for_an_all_rejected_source(tmp_path: Path):
    """In a subprocess: a stage run sets up MLflow tracking, which must not leak into the
    other tests' process."""
    import subprocess
    import sys

    from assemlm.config import PROJECT_ROOT, write_overrides
    from tests.conftest import subprocess_env

    disconnected(tmp_path / "data" / "raw" / "bad" / "one")
    shutil.copy(PROJECT_ROOT / "params.yaml", tmp_path / "params.yaml")
    write_overrides(
        tmp_path / "params.yaml",
        {
            "assets.procedural.categories": [],
            "assets.workers": 1,
            "assets.sources": [{"adapter": "folder", "path": "data/raw/bad", "source": "bad"}],
        },
    )
    proc = subprocess.run(
        [sys.executable, "-m", "assemlm.cli", "ingest", "--params", str(tmp_path / "params.yaml")],
        cwd=tmp_path,
        env=subprocess_env(),
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 1, proc.stderr
    assert "source 'bad': all 1 objects rejected" in proc.stderr


def test_a_split_left_without_steps_is_an_error_naming_the_rejections(
    assets: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    params = small_params(**{"pose.translation_range": 0.001})
    with pytest.raises(
        EmptyOutputError, match=r"split 'train': \d+ objects gave no steps \(rejected steps: [1-9]\d* label"
    ):
        generate(params, assets, tmp_path / "out", progress=False)
    assert (tmp_path / "out" / "manifest.json").is_file()
    monkeypatch.setenv(ALLOW_EMPTY_ENV, "1")
    assert generate(params, assets, tmp_path / "out", progress=False)["shards"] == []


# ----------------------------------------------------------------------------- incremental
def shard_stats(bench: Path) -> dict[str, tuple[int, int, bytes]]:
    """file -> (inode, mtime, bytes): a rewritten shard gets a new inode (atomic rename)."""
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns, p.read_bytes()) for p in bench.glob("*.parquet")}


def test_adding_a_source_regenerates_only_the_shards_it_lands_in(assets: Path, bench: Path, tmp_path: Path):
    store, out = tmp_path / "store", tmp_path / "bench"
    shutil.copytree(assets, store)
    shutil.copytree(bench, out)
    before = shard_stats(out)
    write_object(tmp_path / "real" / "stool_new")
    params = small_params(**{"assets.sources": [folder_source(tmp_path / "real", "real", split="test")]})
    ingest(params, store, progress=False)
    manifest = generate(params, store, out, progress=False)
    after = shard_stats(out)
    landed = {
        s["file"]
        for s in manifest["shards"]
        if "stool_new" in pq.read_table(out / s["file"], columns=["object_id"]).column(0).to_pylist()
    }
    changed = {f for f, (_, _, data) in after.items() if f not in before or before[f][2] != data}
    assert len(landed) == 1 and changed == landed  # only the test shard that holds the new object
    for name in set(before) - changed:
        assert after[name] == before[name], f"{name} was rewritten"
    assert manifest["counts"]["test"]["source/real"] == 1
    assert read_split(out, "test").num_rows == read_split(bench, "test").num_rows + 1


# ----------------------------------------------------------------------------- the shared sample
IKEA_SAMPLE = SHARED_DATA / "ikea_manual_sample"


@pytest.mark.shared_data
def test_the_shared_ikea_manual_sample_gives_zero_shot_steps_with_both_instructions(tmp_path: Path):
    if not IKEA_SAMPLE.is_dir():
        pytest.skip(f"IKEA-Manuals-at-Work sample absent: {IKEA_SAMPLE} does not exist")
    params, report = ingest_sources(
        [{"adapter": "ikea_manual", "path": str(IKEA_SAMPLE)}],
        tmp_path / "store",
        **{"bench.manual_size": 64, "bench.points": 128},
    )
    assert len(report.accepted) == 3
    manifest = generate(params, tmp_path / "store", tmp_path / "bench", progress=False)
    assert set(manifest["counts"]) == {"zeroshot"}
    assert manifest["rejected"]["no_instruction"] == 0
    steps = read_split(tmp_path / "bench", "zeroshot").to_pylist()
    assert len(steps) == (4 - 1) + (8 - 1) + (6 - 1) == manifest["counts"]["zeroshot"]["steps"]
    threshold = params.bench.instructions.threshold
    for row in steps:
        assert row["instruction_precise_score"] >= threshold and row["instruction_vague_score"] >= threshold
        assert row["moving_part_name"].split("_")[0] in row["instruction_precise"].lower()
