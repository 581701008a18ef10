"""Predicting assembly poses with a trained AssemLM: a Python API and ``assemlm predict``.

API (one contract)::

    predict_poses(model_dir_or_loaded, inputs: list[PredictInput], batch_size=16,
                  decoding=None, expected_value=None) -> list[PosePrediction]

Inputs of any mix of cloud sizes are grouped by ``(N_fixed, N_moving)`` into batches of at
most ``batch_size`` (the processor stacks clouds, so one batch needs equal sizes); the
predictions come back in input order. A :class:`PosePrediction` holds the 9D pose
(DESIGN 3.6, canonical units, in the fixed cloud's input frame), the 4x4 transform
``[[R, t], [0, 0, 0, 1]]`` (R by Gram-Schmidt of the pose's two columns; it maps the moving
cloud onto its assembled place, ``x' = R x + t``), whether the answer parsed, and the 9 pose
bins (DESIGN 4).

Readers for user files (every problem is a ``ValueError`` naming the file): point clouds
from ``.ply`` (trimesh), ``.npy`` / ``.npz`` (one array) and ``.pcd`` (ASCII or binary,
uncompressed), manual images through PIL; :func:`inputs_from_samples` reads AssemBench steps.

CLI::

    assemlm predict [--model models/sft/model] [--params params.yaml]
                    (--sample-id ID ... [--bench data/bench] [--split test]
                     | --fixed F --moving M [--before IMG --after IMG] [--instruction TEXT]
                     | --batch FILE.jsonl)
                    [--batch-size 16] [--decoding constrained|free] [--[no-]expected-value]
                    [--device auto|cpu|cuda] [--out FILE.json]

prints JSON (one object for one input, else a list) to stdout, or writes it atomically to
``--out``. A bad input or model is a message on stderr and exit code 2, with nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

# torch, the model and the geometry (torch) are imported where used: `assemlm --help` stays fast.

DEFAULT_MODEL_DIR = Path("models/sft/model")
DEFAULT_BATCH_SIZE = 16
CLOUD_SUFFIXES = (".ply", ".npy", ".npz", ".pcd")
#: Keys of one ``--batch`` JSONL line (``fixed`` and ``moving`` are required).
BATCH_KEYS = ("fixed", "moving", "before", "after", "instruction", "id")


@dataclass
class PredictInput:
    """One query: clouds ``(N, 3)`` float (canonical units, each in its own input frame),
    the manual images before/after the step (``(H, W, 3)`` uint8 arrays or PIL images;
    ``None`` for a model trained without manuals), the instruction and an optional id."""

    fixed_cloud: Any
    moving_cloud: Any
    manual_before: Any = None
    manual_after: Any = None
    instruction: str = ""
    id: Any = None


@dataclass
class PosePrediction:
    """One answer: ``pose9`` (9 floats: translation in canonical units, then R's first two
    columns), ``transform`` (4x4 nested list, ``[[R, t], [0, 0, 0, 1]]``), ``parsed`` (False:
    the free-decoded answer was not 9 pose tokens; the pose is then the identity) and
    ``tokens`` (the 9 pose bins in 0..200, ``None`` when not parsed)."""

    id: Any
    pose9: list[float]
    transform: list[list[float]]
    parsed: bool
    tokens: list[int] | None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


# ----------------------------------------------------------------------------- readers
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


def input_from_files(fixed: str | Path, moving: str | Path, before: str | Path | None = None,
                     after: str | Path | None = None, instruction: str = "", id: Any = None,
                     min_points: int = 1) -> PredictInput:
    """A :class:`PredictInput` from cloud and image files (see :func:`read_cloud`)."""
    return PredictInput(
        fixed_cloud=read_cloud(fixed, min_points), moving_cloud=read_cloud(moving, min_points),
        manual_before=None if before is None else read_image(before),
        manual_after=None if after is None else read_image(after),
        instruction=instruction, id=id,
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
        files = {k: None if entry.get(k) is None else path.parent / entry[k]
                 for k in ("fixed", "moving", "before", "after")}
        inputs.append(input_from_files(**files, instruction=str(entry.get("instruction", "")),
                                       id=entry.get("id"), min_points=min_points))
    if not inputs:
        raise ValueError(f"{path}: no inputs (empty JSONL file)")
    return inputs


def inputs_from_samples(bench_dir: str | Path, sample_ids: list[str], variant: Any = None,
                        split: str = "test") -> list[PredictInput]:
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
        raise ValueError(f"sample id(s) {unknown} not in split {split!r} of {bench_dir} "
                         f"({len(ids)} ids there, e.g. {example})")
    dataset = BenchDataset(bench_dir, split, variant or Variant())
    items = [dataset[index[s]] for s in sample_ids]
    return [PredictInput(i["fixed_cloud"].numpy(), i["moving_cloud"].numpy(), i["manual_before"],
                         i["manual_after"], i["instruction"], i["sample_id"]) for i in items]


# ----------------------------------------------------------------------------- prediction
def load_model(model_dir: str | Path, device: str = "cpu") -> tuple[Any, Any]:
    """``(model, processor)`` from a ``save_assemlm`` directory; a missing one says which
    stage makes it."""
    from assemlm.model.factory import load_assemlm

    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise ValueError(f"{model_dir}: no trained model there; run the SFT stage first "
                         f"(`assemlm sft`, or `dvc repro sft`), or pass --model DIR")
    return load_assemlm(model_dir, device=device)


def group_batches(inputs: list[PredictInput], batch_size: int) -> list[list[int]]:
    """Input indices in batches of at most ``batch_size`` with equal ``(N_fixed, N_moving)``
    (first-seen size first, input order inside a group)."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    groups: dict[tuple[int, int], list[int]] = defaultdict(list)
    for i, item in enumerate(inputs):
        groups[(len(item.fixed_cloud), len(item.moving_cloud))].append(i)
    return [g[k: k + batch_size] for g in groups.values() for k in range(0, len(g), batch_size)]


def _validated(item: PredictInput, label: str, processor: Any) -> PredictInput:
    """``item`` with its clouds as float32 ``(N, 3)`` tensors and its images as PIL (when the
    model uses manuals); ``ValueError`` naming ``label`` otherwise."""
    from assemlm.model.processor import as_cloud, as_pil

    fixed = as_cloud(item.fixed_cloud, f"{label}: fixed cloud", processor.min_points)
    moving = as_cloud(item.moving_cloud, f"{label}: moving cloud", processor.min_points)
    before, after = item.manual_before, item.manual_after
    if processor.use_manual:
        before, after = as_pil(before, f"{label}: manual before"), as_pil(after, f"{label}: manual after")
    return PredictInput(fixed, moving, before, after, str(item.instruction or ""), item.id)


def prediction(pose9: np.ndarray, parsed: bool, bins: np.ndarray, id: Any) -> PosePrediction:
    """A :class:`PosePrediction` from one decoded ``(9,)`` pose and its ``(9,)`` bins."""
    from assemlm.geometry.pose import transform_from_pose9

    return PosePrediction(
        id=id, pose9=[float(v) for v in pose9], transform=transform_from_pose9(pose9).tolist(),
        parsed=bool(parsed), tokens=[int(b) for b in bins] if parsed else None,
    )


def _predict_batch(model: Any, processor: Any, items: list[PredictInput], decoding: str,
                   expected_value: bool) -> list[PosePrediction]:
    from assemlm.model.decoding import predict_samples
    from assemlm.model.processor import PoseSample

    samples = [PoseSample(i.fixed_cloud, i.moving_cloud, i.manual_before, i.manual_after, i.instruction)
               for i in items]
    out = predict_samples(model, processor, samples, decoding, expected_value, model.config.translation_range,
                          batch_size=len(samples))
    return [prediction(p, ok, b, i.id) for p, ok, b, i in zip(out.pose9, out.parsed, out.bins, items)]


def predict_poses(model_dir_or_loaded: str | Path | tuple[Any, Any], inputs: list[PredictInput],
                  batch_size: int = DEFAULT_BATCH_SIZE, decoding: str | None = None,
                  expected_value: bool | None = None, progress: bool | None = None) -> list[PosePrediction]:
    """One :class:`PosePrediction` per input, in input order.

    ``model_dir_or_loaded``: a ``save_assemlm`` directory (loaded on CPU) or ``(model,
    processor)``; ``decoding``: ``constrained`` (default) or ``free``; ``expected_value``:
    softmax-weighted mean bins instead of argmax (default False). Every input is checked
    before the model runs (``ValueError`` naming the input's id or position). ``progress``:
    a tqdm bar on stderr (default: when there is more than one batch)."""
    from tqdm import tqdm

    model, processor = load_model(model_dir_or_loaded) if isinstance(model_dir_or_loaded, (str, Path)) \
        else model_dir_or_loaded
    decoding = decoding or "constrained"
    items = [_validated(x, f"input {i}" + (f" (id {x.id!r})" if x.id is not None else ""), processor)
             for i, x in enumerate(inputs)]
    batches = group_batches(items, batch_size)
    results: list[PosePrediction | None] = [None] * len(items)
    show = len(batches) > 1 if progress is None else progress
    with tqdm(total=len(items), desc="predict", unit="input", disable=not show, file=sys.stderr) as bar:
        for indices in batches:
            for i, result in zip(indices, _predict_batch(model, processor, [items[i] for i in indices],
                                                          decoding, bool(expected_value))):
                results[i] = result
            bar.update(len(indices))
    return results  # type: ignore[return-value]


# ----------------------------------------------------------------------------- CLI
def _device(name: str) -> str:
    import torch

    return ("cuda" if torch.cuda.is_available() else "cpu") if name == "auto" else name


def _decoding_defaults(args: argparse.Namespace) -> tuple[str, bool]:
    """``--decoding`` / ``--expected-value``, else ``model.*`` of ``--params`` when that file
    exists, else constrained / argmax."""
    decoding, expected = args.decoding, args.expected_value
    if (decoding is None or expected is None) and Path(args.params).is_file():
        from assemlm.config import load_params

        model_params = load_params(Path(args.params)).model
        decoding = decoding or model_params.decoding
        expected = model_params.expected_value_decoding if expected is None else expected
    return decoding or "constrained", bool(expected)


def _check_input_mode(args: argparse.Namespace) -> None:
    modes = [bool(args.sample_id), args.fixed is not None or args.moving is not None, args.batch is not None]
    if sum(modes) != 1:
        raise ValueError("give exactly one input: --sample-id ID ..., --fixed F --moving M, or --batch FILE.jsonl")
    if modes[1] and (args.fixed is None or args.moving is None):
        raise ValueError("--fixed and --moving go together")


def _cli_inputs(args: argparse.Namespace, min_points: int) -> list[PredictInput]:
    if args.sample_id:
        variant = None
        if Path(args.params).is_file():
            from assemlm.bench.loaders import variant_from_params
            from assemlm.config import load_params

            variant = variant_from_params(load_params(Path(args.params)))
        return inputs_from_samples(Path(args.bench), args.sample_id, variant, args.split)
    if args.batch is not None:
        return inputs_from_jsonl(Path(args.batch), min_points)
    return [input_from_files(args.fixed, args.moving, args.before, args.after, args.instruction or "",
                             args.id, min_points)]


def cmd_predict(args: argparse.Namespace) -> int:
    from rich.console import Console

    from assemlm.config import ParamsError
    from assemlm.fileio import write_json_atomic

    def fail(message: str) -> int:
        Console(stderr=True).print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
        return 2

    try:
        _check_input_mode(args)
        decoding, expected = _decoding_defaults(args)
        model, processor = load_model(args.model, _device(args.device))
        inputs = _cli_inputs(args, processor.min_points)
        results = predict_poses((model, processor), inputs, args.batch_size, decoding, expected)
    except (ParamsError, FileNotFoundError, ValueError) as exc:
        return fail(str(exc))
    data: Any = [r.to_json() for r in results]
    data = data[0] if len(data) == 1 else data
    if args.out:
        try:
            write_json_atomic(Path(args.out), data)
        except OSError as exc:
            return fail(f"cannot write {args.out}: {exc}")
    else:
        print(json.dumps(data, indent=2, sort_keys=True))
    return 0


def add_predict_command(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default=str(DEFAULT_MODEL_DIR),
                        help="a save_assemlm directory (default: %(default)s)")
    parser.add_argument("--params", default="params.yaml", help="decoding defaults and the bench variant, if present")
    parser.add_argument("--sample-id", nargs="+", default=[], metavar="ID", help="AssemBench steps to predict")
    parser.add_argument("--bench", default="data/bench", help="shard directory for --sample-id")
    parser.add_argument("--split", default="test", help="split for --sample-id (default: test)")
    parser.add_argument("--fixed", help="fixed-part point cloud (.ply, .npy, .npz, .pcd)")
    parser.add_argument("--moving", help="moving-part point cloud (.ply, .npy, .npz, .pcd)")
    parser.add_argument("--before", help="manual image before the step (png/jpg)")
    parser.add_argument("--after", help="manual image after the step (png/jpg)")
    parser.add_argument("--instruction", help="the step's instruction text")
    parser.add_argument("--id", help="id to report for --fixed/--moving")
    parser.add_argument("--batch", metavar="FILE.jsonl", help="one JSON object per line: " + ", ".join(BATCH_KEYS))
    parser.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE)
    parser.add_argument("--decoding", choices=("constrained", "free"), help="default: params model.decoding")
    parser.add_argument("--expected-value", action=argparse.BooleanOptionalAction, default=None,
                        help="expected-value decoding (default: params model.expected_value_decoding)")
    parser.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda")
    parser.add_argument("--out", help="write the JSON here (atomically) instead of stdout")
    parser.set_defaults(func=cmd_predict)
