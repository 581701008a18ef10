"""Loaders over the AssemBench shards (DESIGN 7): torch map-style and streaming datasets,
a Hugging Face ``datasets`` path, and a collate function.

The paper's "samples" are steps x manual styles x instruction kinds; a :class:`Variant`
picks one (style, kind) pair, so a loader yields one item per step. The standard training
variant is Freestyle + vague (the default). Only the columns a variant needs are read
(:func:`sample_columns`): one manual style's two PNG columns and one instruction column,
or no image column at all with ``with_images=False``.

One item (:class:`BenchSample`) is a dict; units are canonical (the frame the shards store):

- ids: ``sample_id``, ``object_id``, ``source``, ``category``, ``macro_category``,
  ``split`` (str), ``step``, ``n_steps`` (int);
- ``fixed_cloud``, ``moving_cloud``: float32 tensors (N, 3), as the model sees them;
- ``pose9``: float32 (9,) (translation, then the first two columns of R: DESIGN 3.6); ``pose_bins``: int64 (9,) tokens;
- ``label_R`` (3, 3), ``label_t`` (3,), ``A_f`` (3, 3), ``b_f`` (3,), ``A_m`` (3, 3),
  ``b_m`` (3,): float64, exactly as stored (the label and the perturbation terms);
- ``instruction``: str of the variant's kind; ``moving_part_name`` (str),
  ``fixed_part_names`` (list of str);
- ``manual_before``, ``manual_after`` (only with images): uint8 tensors (H, W, 3), RGB,
  height-width-channel (the PIL / numpy layout). Datasets keep the PNG bytes; an item's
  two images are decoded when that item is built, never a whole shard at once.
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from torch.utils.data import Dataset, IterableDataset, get_worker_info

from assemlm.bench import shards
from assemlm.bench.shards import (
    INSTRUCTION_KINDS,
    STYLES,
    checked_shards,
    clouds,
    fixed_arrays,
    instruction_column,
    manual_column,
)

#: Per-step id and name columns, returned as Python values.
VALUE_COLUMNS = (
    "sample_id",
    "object_id",
    "source",
    "category",
    "macro_category",
    "split",
    "step",
    "n_steps",
    "moving_part_name",
    "fixed_part_names",
)
#: Cloud columns -> float32 (N, 3).
CLOUD_COLUMNS = ("fixed_cloud", "moving_cloud")
#: Fixed-size columns -> (shape, dtype) of one item's tensor.
ARRAY_COLUMNS: dict[str, tuple[tuple[int, ...], type]] = {
    "pose9": ((9,), np.float32),
    "pose_bins": ((9,), np.int64),
    "label_R": ((3, 3), np.float64),
    "label_t": ((3,), np.float64),
    "A_f": ((3, 3), np.float64),
    "b_f": ((3,), np.float64),
    "A_m": ((3, 3), np.float64),
    "b_m": ((3,), np.float64),
}
#: The item keys of the variant's two manual images, in (before, after) order.
IMAGE_KEYS = ("manual_before", "manual_after")
TEXT_KEY = "instruction"


@dataclass(frozen=True)
class Variant:
    """One of the 3 x 2 benchmark variants: a manual style and an instruction kind."""

    style: str = "freestyle"
    instruction: str = "vague"

    def __post_init__(self) -> None:
        if self.style not in STYLES:
            raise ValueError(f"unknown manual style {self.style!r}; allowed: {list(STYLES)}")
        if self.instruction not in INSTRUCTION_KINDS:
            raise ValueError(f"unknown instruction kind {self.instruction!r}; allowed: {list(INSTRUCTION_KINDS)}")

    @property
    def image_columns(self) -> tuple[str, str]:
        """The shard columns of this style's (before, after) PNGs."""
        return manual_column("before", self.style), manual_column("after", self.style)

    @property
    def text_column(self) -> str:
        return instruction_column(self.instruction)

    def renames(self, with_images: bool = True) -> dict[str, str]:
        """Shard column -> item key for the variant's columns."""
        names = {self.text_column: TEXT_KEY}
        if with_images:
            names |= dict(zip(self.image_columns, IMAGE_KEYS))
        return names


#: Every variant, style-major (the paper's 6 sample kinds per step).
ALL_VARIANTS = tuple(Variant(s, k) for s in STYLES for k in INSTRUCTION_KINDS)


def variant_from_params(params: Any) -> Variant:
    """The variant ``params.sft.manual_style`` x ``params.sft.instruction`` selects."""
    return Variant(style=params.sft.manual_style, instruction=params.sft.instruction)


class BenchSample(TypedDict, total=False):
    """One item (see the module docstring for shapes, dtypes and units)."""

    sample_id: str
    object_id: str
    source: str
    category: str
    macro_category: str
    split: str
    step: int
    n_steps: int
    moving_part_name: str
    fixed_part_names: list[str]
    fixed_cloud: torch.Tensor
    moving_cloud: torch.Tensor
    pose9: torch.Tensor
    pose_bins: torch.Tensor
    label_R: torch.Tensor
    label_t: torch.Tensor
    A_f: torch.Tensor
    b_f: torch.Tensor
    A_m: torch.Tensor
    b_m: torch.Tensor
    instruction: str
    manual_before: Any  # uint8 (H, W, 3) tensor; PNG bytes from ``raw``
    manual_after: Any


def sample_columns(variant: Variant, with_images: bool = True) -> list[str]:
    """The shard columns one variant reads (no other style's or kind's column)."""
    return [*VALUE_COLUMNS, *CLOUD_COLUMNS, *ARRAY_COLUMNS, *variant.renames(with_images)]


def decode_png(data: bytes) -> torch.Tensor:
    """PNG bytes -> uint8 tensor (H, W, 3), RGB (:func:`~assemlm.bench.shards.decode_png`)."""
    return torch.from_numpy(shards.decode_png(data).copy())


# ----------------------------------------------------------------------------- shard reading
def required_split_shards(bench_dir: Path, split: str) -> list[Path]:
    """:func:`~assemlm.bench.shards.checked_shards`, or a clear error for a missing dir or a
    split without shards."""
    bench_dir = Path(bench_dir)
    if not bench_dir.is_dir():
        raise FileNotFoundError(f"bench dir {bench_dir} does not exist (run the generate stage)")
    files = checked_shards(bench_dir, split)
    if not files:
        present = sorted({p.name.split("-")[0] for p in bench_dir.glob("*-*-of-*.parquet")})
        raise ValueError(f"no shards for split {split!r} in {bench_dir}; splits present: {present}")
    return files


@contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn Arrow/IO errors while reading ``path`` into a ValueError naming the file."""
    try:
        yield
    except (pa.ArrowException, OSError) as exc:
        raise ValueError(f"{path}: not a readable Parquet shard: {exc}") from None


def shard_rows(path: Path, columns: list[str]) -> int:
    """The row count from ``path``'s footer, after checking it has ``columns`` (loader-side
    helper: reads the footer only)."""
    with _reading(path):
        meta = pq.read_metadata(path)
    names = set(meta.schema.to_arrow_schema().names)
    missing = [c for c in columns if c not in names]
    if missing:
        version = (meta.metadata or {}).get(b"assemlm_schema_version", b"?").decode()
        raise ValueError(f"{path}: shard (schema version {version}) lacks columns {missing}; regenerate the bench")
    return meta.num_rows


class _Rows:
    """The item arrays of one table (a shard or a record batch): numpy for clouds and
    fixed-size columns, Arrow arrays for values, text and PNG bytes (never decoded here)."""

    def __init__(self, table: pa.Table, variant: Variant, with_images: bool) -> None:
        self.num_rows = table.num_rows
        self.tensors = {c: clouds(table, c) for c in CLOUD_COLUMNS}
        self.tensors |= {
            c: fixed_arrays(table, c, shape).astype(dtype, copy=False) for c, (shape, dtype) in ARRAY_COLUMNS.items()
        }
        self.values = {c: table.column(c).combine_chunks() for c in VALUE_COLUMNS}
        self.values |= {key: table.column(c).combine_chunks() for c, key in variant.renames(with_images).items()}

    def raw(self, i: int) -> BenchSample:
        """Item ``i`` with its images as PNG bytes."""
        item = {k: v[i].as_py() for k, v in self.values.items()}
        item |= {k: torch.from_numpy(np.array(v[i])) for k, v in self.tensors.items()}
        return item  # type: ignore[return-value]


def _decoded(item: BenchSample, decoder: Callable[[bytes], Any]) -> BenchSample:
    for key in IMAGE_KEYS:
        if key in item:
            item[key] = decoder(item[key])
    return item


# ----------------------------------------------------------------------------- map-style
class BenchDataset(Dataset):
    """Map-style dataset over one split's shards, one item per step for ``variant``.

    Each shard's needed columns are read once (memory-mapped file, column-selected; the
    other styles' and kinds' columns are never read, nor any image column with
    ``with_images=False``); PNG bytes stay in Arrow buffers until ``__getitem__`` decodes
    that item's two images with ``decoder`` (default :func:`decode_png`). For splits larger
    than memory use :class:`BenchIterableDataset`; under DDP use a ``DistributedSampler``.
    """

    def __init__(
        self,
        bench_dir: Path,
        split: str,
        variant: Variant = Variant(),
        *,
        with_images: bool = True,
        decoder: Callable[[bytes], Any] = decode_png,
    ) -> None:
        self.bench_dir, self.split, self.variant = Path(bench_dir), split, variant
        self.with_images, self.decoder = with_images, decoder
        self.files = required_split_shards(self.bench_dir, split)
        self.columns = sample_columns(variant, with_images)
        self._shards = [self._read(f) for f in self.files]
        self._starts = np.cumsum([0] + [s.num_rows for s in self._shards])

    def _read(self, path: Path) -> _Rows:
        shard_rows(path, self.columns)
        with _reading(path):
            table = pq.read_table(path, columns=self.columns, memory_map=True)
            return _Rows(table, self.variant, self.with_images)

    def __len__(self) -> int:
        return int(self._starts[-1])

    def raw(self, index: int) -> BenchSample:
        """Item ``index`` with ``manual_before``/``manual_after`` as undecoded PNG bytes."""
        n, i = len(self), operator.index(index)
        i = i + n if i < 0 else i
        if not 0 <= i < n:
            raise IndexError(f"index {index} out of range for {n} steps of split {self.split!r}")
        shard = int(np.searchsorted(self._starts, i, side="right")) - 1
        return self._shards[shard].raw(i - int(self._starts[shard]))

    def __getitem__(self, index: int) -> BenchSample:
        return _decoded(self.raw(index), self.decoder)

    def __repr__(self) -> str:
        return (
            f"BenchDataset({str(self.bench_dir)!r}, split={self.split!r}, {self.variant}, "
            f"steps={len(self)}, with_images={self.with_images})"
        )


# ----------------------------------------------------------------------------- streaming
def _distributed() -> tuple[int, int]:
    """(rank, world_size) of an initialised torch.distributed group, else (0, 1)."""
    dist = torch.distributed
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _buffer_shuffled(items: Iterator[BenchSample], size: int, rng: np.random.Generator) -> Iterator[BenchSample]:
    """A shuffle within a buffer of ``size`` items (each item leaves at a random slot)."""
    buffer: list[BenchSample] = []
    for item in items:
        if len(buffer) < size:
            buffer.append(item)
            continue
        j = int(rng.integers(size))
        yield buffer[j]
        buffer[j] = item
    rng.shuffle(buffer)
    yield from buffer


class BenchIterableDataset(IterableDataset):
    """Streaming dataset over one split's shards, for splits larger than memory.

    Reads one shard at a time with ``ParquetFile.iter_batches`` (``read_batch`` rows per
    batch, only the variant's columns). Consumers are the DataLoader workers of every rank:
    consumer ``rank * num_workers + worker_id`` of ``world_size * num_workers`` takes every
    that-many-th shard; with fewer shards than consumers every consumer reads all shards
    and keeps every that-many-th row. Either way each step is yielded exactly once per
    epoch over all consumers (balanced across ranks only when the shard count is a
    multiple of the consumer count). ``rank``/``world_size`` default to torch.distributed's
    at construction (so construct after ``init_process_group``), else 0/1.

    ``shuffle=True``: the shard order is permuted by ``(seed, epoch)`` (the same on every
    consumer) and items are shuffled in a buffer of ``buffer_size`` items seeded by
    ``(seed, epoch, consumer)``; call :meth:`set_epoch` before each epoch (not seen by
    ``persistent_workers``). Images are decoded as items leave the buffer.
    """

    def __init__(
        self,
        bench_dir: Path,
        split: str,
        variant: Variant = Variant(),
        *,
        with_images: bool = True,
        shuffle: bool = False,
        seed: int = 0,
        epoch: int = 0,
        buffer_size: int = 256,
        read_batch: int = 64,
        rank: int | None = None,
        world_size: int | None = None,
        decoder: Callable[[bytes], Any] = decode_png,
    ) -> None:
        if buffer_size < 1 or read_batch < 1:
            raise ValueError(f"buffer_size and read_batch must be >= 1, got {buffer_size}, {read_batch}")
        default_rank, default_world = _distributed()
        rank = default_rank if rank is None else rank
        world_size = default_world if world_size is None else world_size
        if not 0 <= rank < world_size:
            raise ValueError(f"need 0 <= rank < world_size, got rank={rank}, world_size={world_size}")
        self.bench_dir, self.split, self.variant = Path(bench_dir), split, variant
        self.with_images, self.decoder = with_images, decoder
        self.shuffle, self.seed, self.epoch = shuffle, seed, epoch
        self.buffer_size, self.read_batch = buffer_size, read_batch
        self.rank, self.world_size = rank, world_size
        self.files = required_split_shards(self.bench_dir, split)
        self.columns = sample_columns(variant, with_images)
        self.num_rows = sum(shard_rows(f, self.columns) for f in self.files)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def consumer(self) -> tuple[int, int]:
        """(this consumer's index, the number of consumers) over ranks x workers."""
        info = get_worker_info()
        workers, worker = (1, 0) if info is None else (info.num_workers, info.id)
        return self.rank * workers + worker, self.world_size * workers

    def shard_order(self) -> list[Path]:
        """The epoch's shard order (the same on every consumer)."""
        if not self.shuffle:
            return list(self.files)
        perm = np.random.default_rng([self.seed, self.epoch]).permutation(len(self.files))
        return [self.files[i] for i in perm]

    def _batches(self, path: Path) -> Iterator[_Rows]:
        with _reading(path), pq.ParquetFile(path, memory_map=True) as shard:
            for batch in shard.iter_batches(batch_size=self.read_batch, columns=self.columns):
                yield _Rows(pa.Table.from_batches([batch]), self.variant, self.with_images)

    def _items(self, index: int, count: int) -> Iterator[BenchSample]:
        order = self.shard_order()
        by_shard = len(order) >= count
        seen = 0
        for path in order[index::count] if by_shard else order:
            for rows in self._batches(path):
                for i in range(rows.num_rows):
                    if by_shard or (seen + i) % count == index:
                        yield rows.raw(i)
                seen += rows.num_rows

    def __iter__(self) -> Iterator[BenchSample]:
        index, count = self.consumer()
        items = self._items(index, count)
        if self.shuffle:
            items = _buffer_shuffled(items, self.buffer_size, np.random.default_rng([self.seed, self.epoch, index]))
        for item in items:
            yield _decoded(item, self.decoder)


# ----------------------------------------------------------------------------- collate
def _collated(values: list[Any]) -> Any:
    first = values[0]
    if isinstance(first, torch.Tensor) and all(v.shape == first.shape for v in values):
        return torch.stack(values)
    if isinstance(first, int) and not isinstance(first, bool):
        return torch.tensor(values, dtype=torch.int64)
    return values


def collate_samples(batch: list[BenchSample]) -> dict[str, Any]:
    """Items -> a batch dict: same-shape tensors stacked (B, ...), ints as an int64 (B,)
    tensor, everything else (strings, name lists, images of differing sizes) as lists."""
    if not batch:
        raise ValueError("cannot collate an empty batch")
    return {key: _collated([item[key] for item in batch]) for key in batch[0]}


# ----------------------------------------------------------------------------- Hugging Face
def hf_dataset(
    bench_dir: Path,
    split: str,
    variant: Variant = Variant(),
    *,
    streaming: bool = False,
    with_images: bool = True,
    cache_dir: str | Path | None = None,
) -> Any:
    """The split as a Hugging Face ``datasets.Dataset`` (``IterableDataset`` with
    ``streaming=True``) over the shard files, reading only the variant's columns, renamed to
    ``instruction``, ``manual_before``, ``manual_after``. The images are ``datasets.Image()``
    features: stored as PNG bytes, decoded to ``PIL.Image`` when an item is accessed
    (``with_format("torch")`` gives uint8 (3, H, W) there, channels first). Other columns
    keep their Arrow types (lists until a format is set)."""
    import datasets  # slow import: only here

    files = required_split_shards(Path(bench_dir), split)
    columns = sample_columns(variant, with_images)
    for f in files:
        shard_rows(f, columns)
    ds = datasets.load_dataset(
        "parquet",
        data_files={split: [str(f) for f in files]},
        split=split,
        columns=columns,
        streaming=streaming,
        cache_dir=None if cache_dir is None else str(cache_dir),
    )
    ds = ds.rename_columns(variant.renames(with_images))
    for key in IMAGE_KEYS if with_images else ():
        ds = ds.cast_column(key, datasets.Image())
    return ds


# ----------------------------------------------------------------------------- factory
def dataset_from_params(
    params: Any, bench_dir: Path, split: str, streaming: bool = False, with_images: bool = True, **kwargs: Any
) -> BenchDataset | BenchIterableDataset:
    """The torch dataset of ``split`` for the params' variant (``sft.manual_style`` x
    ``sft.instruction``): :class:`BenchIterableDataset` when ``streaming`` (``kwargs`` such
    as ``shuffle``, ``seed`` go to it), else :class:`BenchDataset`."""
    variant = variant_from_params(params)
    cls = BenchIterableDataset if streaming else BenchDataset
    return cls(bench_dir, split, variant, with_images=with_images, **kwargs)
