"""Loaders over the shards: variant selection, lazy image decoding, streaming across
workers and ranks, deterministic shuffles, the Hugging Face path and clear errors.

Two benches: a real one (``ingest`` + ``generate`` with small settings) and a synthetic one
written with ``rows_to_table`` whose exact values (pixels, texts) the tests control.
"""

from __future__ import annotations

import io
import os
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from PIL import Image
from torch.utils.data import DataLoader

from assemlm.bench.loaders import (
    ALL_VARIANTS,
    BenchDataset,
    BenchIterableDataset,
    Variant,
    collate_samples,
    dataset_from_params,
    decode_png,
    hf_dataset,
    sample_columns,
    variant_from_params,
)
from assemlm.bench.shards import (
    INSTRUCTION_KINDS,
    MANUAL_STATES,
    STYLES,
    clouds,
    fixed_arrays,
    instruction_column,
    manual_column,
    read_split,
    rows_to_table,
    shard_name,
    write_table_atomic,
)

from .small import small_params

#: The synthetic bench: rows per shard per split (train first: rows 0-11, test 12-13), and
#: points per cloud.
SHARD_ROWS = {"train": [5, 4, 3], "test": [2]}
N_POINTS = 16


def pixels(row: int, style: str, state: str) -> np.ndarray:
    """A distinct small RGB image per (row, style, state); widths differ across rows."""
    img = np.zeros((5, 4 + row % 3, 3), np.uint8)
    img[..., 0] = row
    img[..., 1] = 10 * STYLES.index(style) + MANUAL_STATES.index(state)
    img[..., 2] = np.arange(img.shape[1], dtype=np.uint8)
    return img


def png(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def text(row: int, kind: str) -> str:
    return f"{kind} instruction of row {row}"


def synthetic_row(row: int, split: str, rng: np.random.Generator) -> dict:
    out = {
        "sample_id": f"synthetic/obj{row // 2:02d}/{row:03d}",
        "object_id": f"obj{row // 2:02d}",
        "source": "synthetic",
        "category": "peg_in_hole",
        "macro_category": "daily",
        "split": split,
        "step": 1 + row % 2,
        "n_steps": 3,
        "seed": row,
        "moving_part": 1 + row % 2,
        "fixed_parts": [0],
        "moving_part_name": f"part{row}",
        "fixed_part_names": ["base", f"x{row}"][: 1 + row % 2],
        "fixed_cloud": rng.normal(size=(N_POINTS, 3)),
        "moving_cloud": rng.normal(size=(N_POINTS, 3)),
        "label_R": rng.normal(size=(3, 3)),
        "label_t": rng.normal(size=3),
        "pose9": rng.normal(size=9),
        "pose_bins": rng.integers(0, 256, size=9),
        "A_f": rng.normal(size=(3, 3)),
        "b_f": rng.normal(size=3),
        "A_m": rng.normal(size=(3, 3)),
        "b_m": rng.normal(size=3),
    }
    for state in MANUAL_STATES:
        for style in STYLES:
            out[manual_column(state, style)] = png(pixels(row, style, state))
    out["manual_new_part_share"] = 0.25
    for kind in INSTRUCTION_KINDS:
        col = instruction_column(kind)
        out |= {col: text(row, kind), f"{col}_score": 0.9, f"{col}_rejected": row}
    return out


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synthetic")
    rng = np.random.default_rng(0)
    row = 0
    for split, sizes in SHARD_ROWS.items():
        for index, size in enumerate(sizes):
            rows = [synthetic_row(row + k, split, rng) for k in range(size)]
            row += size
            write_table_atomic(rows_to_table(rows), out / shard_name(split, index, len(sizes)))
    return out


class CountingDecoder:
    """decode_png, counting its calls (to see when images are decoded)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, data: bytes) -> torch.Tensor:
        self.calls += 1
        return decode_png(data)


def ids(items) -> list[str]:
    """The sample ids of items, or of collated batches, in order."""
    out: list[str] = []
    for item in items:
        sid = item["sample_id"]
        out += sid if isinstance(sid, list) else [sid]
    return out


def png_pixels(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


# ----------------------------------------------------------------------------- variants
def test_variant_validation_and_params():
    assert Variant() == Variant("freestyle", "vague")  # the paper's training default
    assert len(set(ALL_VARIANTS)) == len(STYLES) * len(INSTRUCTION_KINDS) == 6
    with pytest.raises(ValueError, match=r"unknown manual style 'sketch'.*freestyle.*lineart"):
        Variant(style="sketch")
    with pytest.raises(ValueError, match=r"unknown instruction kind 'verbose'.*precise.*vague"):
        Variant(instruction="verbose")
    params = small_params(**{"sft.manual_style": "lineart", "sft.instruction": "precise"})
    assert variant_from_params(params) == Variant("lineart", "precise")
    assert variant_from_params(small_params()) == Variant()
    cols = sample_columns(Variant("lineart", "precise"))
    assert [c for c in cols if c.startswith(("manual_", "instruction_"))] == [
        "instruction_precise",
        "manual_before_lineart",
        "manual_after_lineart",
    ]


@pytest.mark.parametrize("variant", ALL_VARIANTS, ids=str)
def test_synthetic_items_carry_the_variant(synthetic: Path, variant: Variant):
    """Every value comes back exactly; the text and pixels are those of the variant."""
    ds = BenchDataset(synthetic, "train", variant)
    assert len(ds) == sum(SHARD_ROWS["train"])
    rng = np.random.default_rng(0)
    for row in range(len(ds)):
        want, item = synthetic_row(row, "train", rng), ds[row]
        assert item["sample_id"] == want["sample_id"] and item["fixed_part_names"] == want["fixed_part_names"]
        assert item["instruction"] == text(row, variant.instruction)
        for key, state in (("manual_before", "before"), ("manual_after", "after")):
            assert item[key].dtype == torch.uint8
            np.testing.assert_array_equal(item[key].numpy(), pixels(row, variant.style, state))
        assert item["fixed_cloud"].dtype == torch.float32 and item["fixed_cloud"].shape == (N_POINTS, 3)
        np.testing.assert_array_equal(item["moving_cloud"], want["moving_cloud"].astype(np.float32))
        np.testing.assert_array_equal(item["label_R"], want["label_R"])  # float64, exact
        assert item["A_m"].dtype == torch.float64 and item["A_m"].shape == (3, 3)
        assert item["pose9"].dtype == torch.float32 and item["pose_bins"].dtype == torch.int64
        np.testing.assert_array_equal(item["pose_bins"], want["pose_bins"])


def test_items_equal_the_parquet_rows(bench: Path):
    for split in ("train", "test"):
        table = read_split(bench, split)
        ds = BenchDataset(bench, split)
        assert len(ds) == table.num_rows > 0
        items = [ds[i] for i in range(len(ds))]
        assert [it["sample_id"] for it in items] == table.column("sample_id").to_pylist()
        for name in ("fixed_cloud", "moving_cloud"):
            np.testing.assert_array_equal(torch.stack([it[name] for it in items]), clouds(table, name))
        shapes = {"label_R": (3, 3), "label_t": (3,), "A_f": (3, 3), "b_m": (3,), "pose_bins": (9,)}
        for name, shape in shapes.items():
            np.testing.assert_array_equal(torch.stack([it[name] for it in items]), fixed_arrays(table, name, shape))
        rows = table.select(["instruction_vague", "manual_after_freestyle", "moving_part_name"]).to_pylist()
        for it, row in zip(items, rows):
            assert it["instruction"] == row["instruction_vague"] and it["moving_part_name"] == row["moving_part_name"]
            np.testing.assert_array_equal(it["manual_after"], png_pixels(row["manual_after_freestyle"]))
            assert it["manual_before"].shape == (32, 32, 3)


# ----------------------------------------------------------------------------- laziness, columns
def test_images_stay_bytes_until_an_item_is_built(synthetic: Path):
    decoder = CountingDecoder()
    ds = BenchDataset(synthetic, "train", decoder=decoder)
    raw = ds.raw(3)
    assert isinstance(raw["manual_before"], bytes) and decoder.calls == 0
    item = ds[3]
    assert decoder.calls == 2
    np.testing.assert_array_equal(item["manual_before"], decode_png(raw["manual_before"]))
    stream = BenchIterableDataset(synthetic, "train", shuffle=True, buffer_size=8, decoder=decoder)
    next(iter(stream))  # the buffer holds 8 undecoded items; one leaves it decoded
    assert decoder.calls == 4


def test_without_images_no_image_column_is_read(synthetic: Path, tmp_path: Path):
    """A bench whose shards lack every image column still loads with ``with_images=False``."""
    for f in synthetic.glob("train-*.parquet"):
        table = pq.read_table(f)
        images = [c for c in table.column_names if c.startswith("manual_")]
        pq.write_table(table.drop_columns(images), tmp_path / f.name)
    assert not any(c.startswith("manual_") for c in sample_columns(Variant(), with_images=False))
    decoder = CountingDecoder()
    ds = BenchDataset(tmp_path, "train", with_images=False, decoder=decoder)
    item = ds[0]
    assert "manual_before" not in item and item["instruction"] == text(0, "vague")
    streamed = list(BenchIterableDataset(tmp_path, "train", with_images=False, decoder=decoder))
    assert ids(streamed) == [ds[i]["sample_id"] for i in range(len(ds))] and decoder.calls == 0
    with pytest.raises(ValueError, match=r"train-00000-of-00003\.parquet.*lacks columns.*manual_before_freestyle"):
        BenchDataset(tmp_path, "train")


# ----------------------------------------------------------------------------- streaming
def test_stream_in_order_equals_the_map_style_dataset(bench: Path):
    ds = BenchDataset(bench, "train", Variant("non_freestyle", "precise"))
    stream = BenchIterableDataset(bench, "train", Variant("non_freestyle", "precise"), read_batch=3)
    assert stream.num_rows == len(ds)
    for a, b in zip(stream, (ds[i] for i in range(len(ds))), strict=True):
        assert a["sample_id"] == b["sample_id"] and a["instruction"] == b["instruction"]
        torch.testing.assert_close(a["moving_cloud"], b["moving_cloud"], rtol=0, atol=0)
        torch.testing.assert_close(a["manual_after"], b["manual_after"], rtol=0, atol=0)


@pytest.mark.parametrize("world_size", [1, 2], ids=["1rank", "2ranks"])
def test_two_workers_per_rank_cover_every_step_once(synthetic: Path, world_size: int):
    """2 workers x 1 rank split by shard (3 shards); 2 x 2 = 4 consumers > 3 shards split by
    row, which also balances the ranks (12 rows: 6 each)."""
    want = sorted(BenchDataset(synthetic, "train", with_images=False)[i]["sample_id"] for i in range(12))
    per_rank = []
    for rank in range(world_size):
        stream = BenchIterableDataset(synthetic, "train", shuffle=True, seed=3, rank=rank, world_size=world_size)
        loader = DataLoader(stream, batch_size=2, num_workers=2, collate_fn=collate_samples)
        per_rank.append(ids(loader))
    assert sorted(sum(per_rank, [])) == want
    assert [len(p) for p in per_rank] == [12 // world_size] * world_size


def test_ranks_split_the_real_bench_without_overlap(bench: Path):
    all_ids = Counter(read_split(bench, "train", ["sample_id"]).column("sample_id").to_pylist())
    parts = [ids(BenchIterableDataset(bench, "train", with_images=False, rank=r, world_size=2)) for r in range(2)]
    assert not set(parts[0]) & set(parts[1]) and all(parts)
    assert Counter(parts[0] + parts[1]) == all_ids
    with pytest.raises(ValueError, match="rank"):
        BenchIterableDataset(bench, "train", rank=2, world_size=2)


def test_shuffle_is_deterministic_per_seed_and_epoch(synthetic: Path):
    def order(seed: int, epoch: int) -> list[str]:
        stream = BenchIterableDataset(synthetic, "train", with_images=False, shuffle=True, seed=seed, buffer_size=4)
        stream.set_epoch(epoch)
        return ids(stream)

    plain = ids(BenchIterableDataset(synthetic, "train", with_images=False))
    assert order(7, 0) == order(7, 0)
    assert sorted(order(7, 0)) == sorted(order(7, 1)) == sorted(plain)
    assert order(7, 0) != order(7, 1) and order(7, 0) != order(8, 0) and order(7, 0) != plain


# ----------------------------------------------------------------------------- collate, factory
def test_collate_stacks_tensors_and_keeps_lists(synthetic: Path):
    ds = BenchDataset(synthetic, "train")
    batch = collate_samples([ds[0], ds[1], ds[3]])  # widths 4, 5, 4: images stay a list
    assert batch["fixed_cloud"].shape == (3, N_POINTS, 3) and batch["label_R"].shape == (3, 3, 3)
    assert batch["pose_bins"].dtype == torch.int64 and batch["step"].tolist() == [1, 2, 2]
    assert isinstance(batch["manual_before"], list) and [im.shape[1] for im in batch["manual_before"]] == [4, 5, 4]
    assert batch["instruction"] == [text(i, "vague") for i in (0, 1, 3)]
    assert batch["fixed_part_names"] == [ds[i]["fixed_part_names"] for i in (0, 1, 3)]
    same = collate_samples([ds[0], ds[3]])  # equal sizes: stacked (B, H, W, 3)
    assert same["manual_after"].shape == (2, 5, 4, 3)
    loader = DataLoader(ds, batch_size=5, collate_fn=collate_samples)
    assert [len(b["sample_id"]) for b in loader] == [5, 5, 2]


def test_dataset_from_params(synthetic: Path):
    params = small_params(**{"sft.manual_style": "non_freestyle"})
    ds = dataset_from_params(params, synthetic, "test")
    assert isinstance(ds, BenchDataset) and ds.variant == Variant("non_freestyle", "vague")
    np.testing.assert_array_equal(ds[0]["manual_before"], pixels(12, "non_freestyle", "before"))
    stream = dataset_from_params(params, synthetic, "test", streaming=True, with_images=False, shuffle=True)
    assert isinstance(stream, BenchIterableDataset) and stream.shuffle
    assert sorted(ids(stream)) == sorted(ds[i]["sample_id"] for i in range(len(ds)))


# ----------------------------------------------------------------------------- Hugging Face
@pytest.fixture(scope="module")
def hf_cache(tmp_path_factory):
    cache = tmp_path_factory.mktemp("hf_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HF_DATASETS_OFFLINE", "1")
        mp.setenv("HF_HUB_OFFLINE", "1")
        mp.setenv("HF_HOME", str(cache / "home"))
        yield cache


@pytest.mark.parametrize("streaming", [False, True], ids=["dataset", "streaming"])
def test_hf_dataset_matches_the_torch_dataset(bench: Path, hf_cache: Path, streaming: bool):
    variant = Variant("lineart", "precise")
    ds = BenchDataset(bench, "test", variant)
    hf = hf_dataset(bench, "test", variant, streaming=streaming, cache_dir=hf_cache / "datasets")
    items = list(hf)
    renamed = variant.renames()  # the variant's columns, under the item keys; no other style/kind
    assert set(items[0]) == set(sample_columns(variant)) - set(renamed) | set(renamed.values())
    assert [it["sample_id"] for it in items] == [ds[i]["sample_id"] for i in range(len(ds))]
    assert [it["instruction"] for it in items] == [ds[i]["instruction"] for i in range(len(ds))]
    for i in (0, len(ds) - 1):
        assert isinstance(items[i]["manual_before"], Image.Image)  # decoded on access
        np.testing.assert_array_equal(np.asarray(items[i]["manual_before"].convert("RGB")), ds[i]["manual_before"])
    if not streaming:
        assert hf.features["manual_after"].decode  # stored as bytes, decoded per item
        np.testing.assert_array_equal(np.asarray(hf[0]["fixed_cloud"], np.float32), ds[0]["fixed_cloud"])


# ----------------------------------------------------------------------------- errors
def test_clear_errors(synthetic: Path, tmp_path: Path, hf_cache: Path):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        BenchDataset(tmp_path / "nowhere", "train")
    with pytest.raises(ValueError, match=rf"split 'val' in {synthetic}.*\['test', 'train'\]"):
        BenchIterableDataset(synthetic, "val")
    ds = BenchDataset(synthetic, "test")
    assert ds[-1]["sample_id"] == ds[len(ds) - 1]["sample_id"]
    with pytest.raises(IndexError, match="index 2 out of range for 2 steps"):
        ds[2]
    broken = tmp_path / "broken"
    shutil.copytree(synthetic, broken)
    bad = broken / shard_name("train", 1, 3)
    bad.write_bytes(os.urandom(256))
    for load in (
        lambda: BenchDataset(broken, "train"),
        lambda: BenchIterableDataset(broken, "train"),
        lambda: hf_dataset(broken, "train", cache_dir=hf_cache / "broken"),
    ):
        with pytest.raises(ValueError, match=r"train-00001-of-00003\.parquet: not a readable Parquet shard"):
            load()
    assert len(BenchDataset(broken, "test")) == 2  # other splits still load
