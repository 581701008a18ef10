"""AssemBench Parquet shards: the step-row schema, atomic writes, and readers (DESIGN 7).

A shard is ``<split>-<index:05d>-of-<count:05d>.parquet`` (the naming Hugging Face
``datasets`` maps to splits). One row per assembly step; clouds are float32 (N, 3) as the
model sees them; the label and the four perturbation terms are float64. Manual images are
PNG bytes, before and after the step in each of :data:`STYLES` (before: the assembled parts
unmarked; after: the same render with the new part marked, :mod:`assemlm.bench.render`), with
the share of the after image's pixels where the new part is seen before the visibility floor
(``manual_new_part_share``); instructions are text with the judge's score and the number of
candidates rejected.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from assemlm.fileio import file_sha256, read_json_object, temporary_sibling

SCHEMA_VERSION = 2
_CLOUD = pa.list_(pa.list_(pa.float32(), 3))
#: Manual styles (DESIGN 7), in storage order; the paper's training default is Freestyle.
STYLES = ("freestyle", "non_freestyle", "lineart")
#: Instruction kinds; the paper's training default is vague.
INSTRUCTION_KINDS = ("precise", "vague")
MANUAL_STATES = ("before", "after")


def manual_column(state: str, style: str) -> str:
    """The PNG column of one manual image, e.g. ``manual_column("after", "lineart")``
    -> ``"manual_after_lineart"``."""
    if state not in MANUAL_STATES or style not in STYLES:
        raise ValueError(
            f"no manual column for state {state!r} and style {style!r}: states {MANUAL_STATES}, styles {STYLES}"
        )
    return f"manual_{state}_{style}"


def instruction_column(kind: str) -> str:
    """The text column of one instruction kind, e.g. ``"instruction_vague"``; its judge
    score is ``<column>_score`` and its rejected-candidate count ``<column>_rejected``."""
    if kind not in INSTRUCTION_KINDS:
        raise ValueError(f"no instruction kind {kind!r}: kinds {INSTRUCTION_KINDS}")
    return f"instruction_{kind}"


def _manual_fields() -> list[tuple[str, pa.DataType]]:
    return [(manual_column(state, style), pa.binary()) for state in MANUAL_STATES for style in STYLES]


def _instruction_fields() -> list[tuple[str, pa.DataType]]:
    out = []
    for kind in INSTRUCTION_KINDS:
        col = instruction_column(kind)
        out += [(col, pa.string()), (f"{col}_score", pa.float32()), (f"{col}_rejected", pa.int32())]
    return out


STEP_SCHEMA = pa.schema(
    [
        ("sample_id", pa.string()),
        ("object_id", pa.string()),
        ("source", pa.string()),
        ("category", pa.string()),
        ("macro_category", pa.string()),
        ("split", pa.string()),
        ("step", pa.int32()),
        ("n_steps", pa.int32()),
        ("seed", pa.int64()),
        ("moving_part", pa.int32()),
        ("fixed_parts", pa.list_(pa.int32())),
        ("moving_part_name", pa.string()),
        ("fixed_part_names", pa.list_(pa.string())),
        ("fixed_cloud", _CLOUD),
        ("moving_cloud", _CLOUD),
        ("label_R", pa.list_(pa.float64(), 9)),
        ("label_t", pa.list_(pa.float64(), 3)),
        ("pose9", pa.list_(pa.float64(), 9)),
        ("pose_bins", pa.list_(pa.int16(), 9)),
        ("A_f", pa.list_(pa.float64(), 9)),
        ("b_f", pa.list_(pa.float64(), 3)),
        ("A_m", pa.list_(pa.float64(), 9)),
        ("b_m", pa.list_(pa.float64(), 3)),
        *_manual_fields(),
        ("manual_new_part_share", pa.float32()),
        *_instruction_fields(),
    ],
    metadata={"assemlm_schema_version": str(SCHEMA_VERSION)},
)


def shard_name(split: str, index: int, count: int) -> str:
    return f"{split}-{index:05d}-of-{count:05d}.parquet"


def _cloud_array(values: list[np.ndarray]) -> pa.Array:
    points = [np.asarray(v, dtype=np.float32).reshape(-1, 3) for v in values]
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in points])]).astype(np.int32)
    flat = np.concatenate(points).ravel() if points else np.zeros(0, np.float32)
    xyz = pa.FixedSizeListArray.from_arrays(pa.array(flat, pa.float32()), 3)
    return pa.ListArray.from_arrays(pa.array(offsets), xyz)


def _fixed_array(values: list[Any], field: pa.Field) -> pa.Array:
    size = field.type.list_size
    flat = np.concatenate([np.asarray(v).ravel() for v in values]) if values else []
    return pa.FixedSizeListArray.from_arrays(pa.array(flat, field.type.value_type), size)


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Step rows (dicts; numpy arrays for clouds, matrices and vectors) -> a table in
    :data:`STEP_SCHEMA`."""
    arrays = []
    for field in STEP_SCHEMA:
        values = [row[field.name] for row in rows]
        if field.type == _CLOUD:
            arrays.append(_cloud_array(values))
        elif pa.types.is_fixed_size_list(field.type):
            arrays.append(_fixed_array(values, field))
        else:
            arrays.append(pa.array(values, field.type))
    return pa.Table.from_arrays(arrays, schema=STEP_SCHEMA)


def write_table_atomic(table: pa.Table, path: Path) -> str:
    """Write ``table`` to ``path`` (zstd Parquet) through a temporary file and a rename, so a
    kill never leaves a partial shard. Returns the file's sha256."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    pq.write_table(table, tmp, compression="zstd")
    digest = file_sha256(tmp)
    tmp.replace(path)
    return digest


def decode_png(data: bytes) -> np.ndarray:
    """A manual PNG column's bytes -> (H, W, 3) uint8 RGB (Lineart's grey PNGs too)."""
    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image.convert("RGB"), dtype=np.uint8)


MANIFEST_FILE = "manifest.json"


def read_manifest(bench_dir: Path) -> dict[str, Any]:
    """``manifest.json`` of ``bench_dir``; a missing, unreadable or non-JSON file is an error
    naming it (``FileNotFoundError``, else ``ValueError``)."""
    return read_json_object(
        Path(bench_dir) / MANIFEST_FILE, "manifest", "no AssemBench manifest (run `assemlm generate`)"
    )


def split_shards(bench_dir: Path, split: str) -> list[Path]:
    """The shard files of one split, in index order."""
    return sorted(bench_dir.glob(f"{split}-*-of-*.parquet"))


def listed_shards(bench_dir: Path, split: str) -> dict[str, int] | None:
    """``{file name: rows}`` of the split's shards as ``manifest.json`` lists them (None when
    the folder has no manifest, as benches written by hand or by tests)."""
    path = Path(bench_dir) / MANIFEST_FILE
    if not path.is_file():
        return None
    entries = read_manifest(bench_dir).get("shards", [])
    try:
        return {e["file"]: int(e["rows"]) for e in entries if e["split"] == split}
    except (TypeError, KeyError, ValueError) as exc:
        raise ValueError(f"{path}: not a valid manifest (a shard entry lacks file, split or rows: {exc!r})") from None


def _check_listed(bench_dir: Path, shards: list[Path], listed: dict[str, int]) -> None:
    present = {s.name for s in shards}
    if missing := sorted(set(listed) - present):
        raise FileNotFoundError(
            f"{Path(bench_dir) / missing[0]}: listed in {MANIFEST_FILE} but absent "
            f"({len(missing)} of the split's {len(listed)} shards missing; rerun `assemlm generate`)"
        )
    if unlisted := sorted(present - set(listed)):
        raise ValueError(f"{Path(bench_dir) / unlisted[0]}: a shard {MANIFEST_FILE} does not list (of another run?)")


def _footer_rows(shard: Path) -> int:
    try:
        return pq.ParquetFile(shard).metadata.num_rows
    except (pa.ArrowInvalid, OSError) as exc:
        raise ValueError(f"{shard}: not a readable Parquet shard: {exc}") from None


def checked_shards(bench_dir: Path, split: str) -> list[Path]:
    """:func:`split_shards`, checked against ``manifest.json`` where the folder has one: the
    files it lists for the split, each with the rows it records (read from the Parquet footer)."""
    shards = split_shards(bench_dir, split)
    listed = listed_shards(bench_dir, split)
    if listed is None:
        return shards
    _check_listed(bench_dir, shards, listed)
    for shard in shards:
        if (rows := _footer_rows(shard)) != listed[shard.name]:
            raise ValueError(f"{shard}: {rows} rows, {MANIFEST_FILE} records {listed[shard.name]}")
    return shards


def read_split(bench_dir: Path, split: str, columns: list[str] | None = None) -> pa.Table:
    """All rows of one split (empty table with the schema when the split has none), from the
    shards :func:`checked_shards` gives."""
    shards = checked_shards(bench_dir, split)
    if not shards:
        return STEP_SCHEMA.empty_table() if columns is None else STEP_SCHEMA.empty_table().select(columns)
    tables = []
    for shard in shards:
        try:
            tables.append(pq.read_table(shard, columns=columns))
        except (pa.ArrowInvalid, OSError) as exc:
            raise ValueError(f"{shard}: not a readable Parquet shard: {exc}") from None
    return pa.concat_tables(tables)


def clouds(table: pa.Table, column: str) -> np.ndarray:
    """(B, N, 3) float32 from a cloud column (every row has the same N)."""
    col = table.column(column).combine_chunks()
    if len(col) == 0:
        return np.zeros((0, 0, 3), dtype=np.float32)
    flat = col.flatten().flatten().to_numpy()
    return flat.reshape(len(col), -1, 3)


def fixed_arrays(table: pa.Table, column: str, shape: tuple[int, ...]) -> np.ndarray:
    """(B, *shape) from a fixed-size list column, e.g. ``label_R`` -> (B, 3, 3)."""
    col = table.column(column).combine_chunks()
    return col.flatten().to_numpy().reshape(len(col), *shape)


def read_pose_arrays(bench_dir: Path, split: str, id_columns: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """What pose models and metrics need of one split, as arrays: ``fixed_cloud``,
    ``moving_cloud`` (B, N, 3) float32 as the model sees them, ``label_R`` (B, 3, 3),
    ``label_t`` (B, 3) float64, and each of ``id_columns`` (B,) (e.g. ``sample_id``)."""
    table = read_split(bench_dir, split, columns=[*id_columns, "fixed_cloud", "moving_cloud", "label_R", "label_t"])
    arrays = {c: np.asarray(table.column(c).to_pylist()) for c in id_columns}
    arrays |= {c: clouds(table, c) for c in ("fixed_cloud", "moving_cloud")}
    return arrays | {"label_R": fixed_arrays(table, "label_R", (3, 3)), "label_t": fixed_arrays(table, "label_t", (3,))}
