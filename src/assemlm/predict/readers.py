"""Readers of user files into :class:`~assemlm.predict.api.PredictInput` s: point clouds from
``.ply`` (trimesh), ``.npy`` / ``.npz`` (one array) and ``.pcd`` (ASCII or binary,
uncompressed), manual images through PIL, ``--batch`` JSONL files and AssemBench steps.
Every problem is a ``ValueError`` naming the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from assemlm.predict.api import PredictInput

CLOUD_SUFFIXES = (".ply", ".npy", ".npz", ".pcd")
#: Keys of one ``--batch`` JSONL line (``fixed`` and ``moving`` are required).
BATCH_KEYS = ("fixed", "moving", "before", "after", "instruction", "id")


def _check_file(path: Path) -> None:
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file (0 bytes)")


def _read_ply(path: Path) -> np.ndarray:
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many kinds for a broken file
        raise ValueError(f"{path}: unreadable PLY file ({type(exc).__name__}: {exc})") from None
    if not hasattr(loaded, "vertices"):
        raise ValueError(f"{path}: holds {type(loaded).__name__}, not a point cloud or mesh")
    return np.asarray(loaded.vertices)


def _read_numpy(path: Path) -> np.ndarray:
    try:
        loaded = np.load(path, allow_pickle=False)
    except Exception as exc:  # ValueError (pickled), EOFError, OSError, zipfile errors ...
        raise ValueError(f"{path}: unreadable {path.suffix[1:]} file ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, np.lib.npyio.NpzFile):
        with loaded:
            if len(loaded.files) != 1:
                raise ValueError(f"{path}: expected one array in the .npz, found {loaded.files}")
            return loaded[loaded.files[0]]
    return loaded


_PCD_TYPES = {"F": "f", "I": "i", "U": "u"}


def _pcd_header(raw: bytes, path: Path) -> tuple[dict[str, list[str]], int]:
    """The PCD header fields (``FIELDS``, ``SIZE``, ...) and the byte offset of the data."""
    header: dict[str, list[str]] = {}
    offset = 0
    while offset < len(raw):
        end = raw.find(b"\n", offset)
        end = len(raw) if end < 0 else end
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        header[key.upper()] = values
        if key.upper() == "DATA":
            return header, offset
    raise ValueError(f"{path}: not a PCD file (no DATA line in the header)")


def _pcd_dtype(header: dict[str, list[str]], path: Path) -> np.dtype:
    fields, sizes, types = header.get("FIELDS", []), header.get("SIZE", []), header.get("TYPE", [])
    counts = header.get("COUNT", ["1"] * len(fields))
    if not fields or not len(fields) == len(sizes) == len(types) == len(counts):
        raise ValueError(f"{path}: PCD header has inconsistent FIELDS/SIZE/TYPE/COUNT")
    if not {"x", "y", "z"} <= set(fields):
        raise ValueError(f"{path}: PCD fields {fields} lack x, y, z")
    dtype = []
    for name, size, kind, count in zip(fields, sizes, types, counts):
        if kind not in _PCD_TYPES or size not in ("1", "2", "4", "8"):
            raise ValueError(f"{path}: PCD field {name!r} has unsupported TYPE {kind} SIZE {size}")
        if name in "xyz" and (kind != "F" or size not in ("4", "8") or count != "1"):
            raise ValueError(f"{path}: PCD field {name!r} must be FLOAT of 4 or 8 bytes, got TYPE {kind} SIZE {size}")
        dtype.append((name, f"<{_PCD_TYPES[kind]}{size}", (int(count),)))
    return np.dtype(dtype)


def _read_pcd(path: Path) -> np.ndarray:
    """x, y, z of an ASCII or binary (uncompressed) PCD file; other encodings are errors."""
    raw = path.read_bytes()
    header, offset = _pcd_header(raw, path)
    dtype = _pcd_dtype(header, path)
    encoding = (header["DATA"] or ["?"])[0].lower()
    if encoding not in ("ascii", "binary"):
        raise ValueError(f"{path}: PCD DATA {encoding!r} is not supported (use ascii or binary)")
    try:
        n = int(header["POINTS"][0]) if "POINTS" in header else int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
        if encoding == "binary":
            data = np.frombuffer(raw, dtype=dtype, count=n, offset=offset)
            return np.stack([data[c][:, 0] for c in "xyz"], axis=1)
        width = sum(dtype[name].shape[0] for name in dtype.names)
        values = np.array(raw[offset:].decode("ascii").split(), dtype=np.float64)
        table = values.reshape(-1, width)
    except (KeyError, IndexError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: corrupt PCD file ({type(exc).__name__}: {exc})") from None
    if len(table) != n:
        raise ValueError(f"{path}: corrupt PCD file (header says {n} points, the data holds {len(table)})")
    starts = np.cumsum([0] + [dtype[name].shape[0] for name in dtype.names])
    return table[:, [starts[dtype.names.index(c)] for c in "xyz"]]


def read_cloud(path: str | Path, min_points: int = 1) -> np.ndarray:
    """The ``(N, 3)`` float32 points of a ``.ply`` / ``.npy`` / ``.npz`` / ``.pcd`` file (file
    units, taken as canonical units). ``ValueError`` naming the file for an unknown format, an
    unreadable or corrupt file, a wrong shape, an empty cloud, NaN/inf points, or fewer than
    ``min_points`` points (the encoder's ``knn + 1``)."""
    from assemlm.model.processor import as_cloud

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in CLOUD_SUFFIXES:
        raise ValueError(f"{path}: unknown point-cloud format {suffix!r}; allowed: {', '.join(CLOUD_SUFFIXES)}")
    _check_file(path)
    points = {".ply": _read_ply, ".pcd": _read_pcd}.get(suffix, _read_numpy)(path)
    if not np.issubdtype(points.dtype, np.number):
        raise ValueError(f"{path}: expected numeric points, got dtype {points.dtype}")
    if points.ndim == 2 and points.shape[1] == 3 and len(points) == 0:
        raise ValueError(f"{path}: empty point cloud (0 points)")
    return as_cloud(points, str(path), min_points).numpy()


def read_image(path: str | Path) -> Image.Image:
    """An RGB PIL image from a PNG/JPEG/... file; ``ValueError`` naming an unreadable one."""
    path = Path(path)
    _check_file(path)
    try:
        with Image.open(path) as image:
            return image.convert("RGB")
    except Exception as exc:  # PIL raises UnidentifiedImageError, OSError, SyntaxError ...
        raise ValueError(f"{path}: unreadable image ({type(exc).__name__}: {exc})") from None


def input_from_files(
    fixed: str | Path,
    moving: str | Path,
    before: str | Path | None = None,
    after: str | Path | None = None,
    instruction: str = "",
    id: Any = None,
    min_points: int = 1,
) -> PredictInput:
    """A :class:`PredictInput` from cloud and image files (see :func:`read_cloud`)."""
    return PredictInput(
        fixed_cloud=read_cloud(fixed, min_points),
        moving_cloud=read_cloud(moving, min_points),
        manual_before=None if before is None else read_image(before),
        manual_after=None if after is None else read_image(after),
        instruction=instruction,
        id=id,
    )


def _batch_line(line: str, where: str) -> dict[str, Any]:
    try:
        entry = json.loads(line)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(entry).__name__}")
    unknown = sorted(set(entry) - set(BATCH_KEYS))
    missing = [k for k in ("fixed", "moving") if k not in entry]
    if unknown or missing:
        raise ValueError(f"{where}: missing keys {missing}, unknown keys {unknown}; allowed: {list(BATCH_KEYS)}")
    return entry


def inputs_from_jsonl(path: str | Path, min_points: int = 1) -> list[PredictInput]:
    """One :class:`PredictInput` per non-empty line of ``path`` (keys :data:`BATCH_KEYS`; file
    paths relative to the JSONL file's folder)."""
    path = Path(path)
    _check_file(path)
    inputs = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        entry = _batch_line(line, f"{path} line {number}")
        files = {
            k: None if entry.get(k) is None else path.parent / entry[k] for k in ("fixed", "moving", "before", "after")
        }
        inputs.append(
            input_from_files(
                **files, instruction=str(entry.get("instruction", "")), id=entry.get("id"), min_points=min_points
            )
        )
    if not inputs:
        raise ValueError(f"{path}: no inputs (empty JSONL file)")
    return inputs


def inputs_from_samples(
    bench_dir: str | Path, sample_ids: list[str], variant: Any = None, split: str = "test"
) -> list[PredictInput]:
    """The AssemBench steps ``sample_ids`` of ``split`` (clouds, the variant's manuals and
    instruction; ``variant``: a :class:`~assemlm.bench.loaders.Variant`, default Freestyle +
    vague) as inputs whose id is the sample id; an unknown id is a ``ValueError``."""
    from assemlm.bench.loaders import BenchDataset, Variant, required_split_shards
    from assemlm.bench.shards import read_split

    bench_dir = Path(bench_dir)
    required_split_shards(bench_dir, split)
    ids = read_split(bench_dir, split, columns=["sample_id"]).column("sample_id").to_pylist()
    index = {sid: i for i, sid in enumerate(ids)}
    unknown = [s for s in sample_ids if s not in index]
    if unknown:
        example = repr(ids[0]) if ids else "none"
        raise ValueError(
            f"sample id(s) {unknown} not in split {split!r} of {bench_dir} ({len(ids)} ids there, e.g. {example})"
        )
    dataset = BenchDataset(bench_dir, split, variant or Variant())
    items = [dataset[index[s]] for s in sample_ids]
    return [
        PredictInput(
            i["fixed_cloud"].numpy(),
            i["moving_cloud"].numpy(),
            i["manual_before"],
            i["manual_after"],
            i["instruction"],
            i["sample_id"],
        )
        for i in items
    ]
