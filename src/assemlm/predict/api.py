"""The prediction API: :func:`predict_poses` over :class:`PredictInput` queries, answering
:class:`PosePrediction` s (the contract is in :mod:`assemlm.predict`)."""

from __future__ import annotations

import sys
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

# torch, the model and the geometry (torch) are imported where used: `assemlm --help` stays fast.

DEFAULT_MODEL_DIR = Path("models/sft/model")
DEFAULT_BATCH_SIZE = 16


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


def load_model(model_dir: str | Path, device: str = "cpu") -> tuple[Any, Any]:
    """``(model, processor)`` from a ``save_assemlm`` directory; a missing one says which
    stage makes it."""
    from assemlm.model.factory import load_assemlm

    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise ValueError(
            f"{model_dir}: no trained model there; run the SFT stage first "
            f"(`assemlm sft`, or `dvc repro sft`), or pass --model DIR"
        )
    return load_assemlm(model_dir, device=device)


def group_batches(inputs: list[PredictInput], batch_size: int) -> list[list[int]]:
    """Input indices in batches of at most ``batch_size`` with equal ``(N_fixed, N_moving)``
    (first-seen size first, input order inside a group)."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    groups: dict[tuple[int, int], list[int]] = defaultdict(list)
    for i, item in enumerate(inputs):
        groups[(len(item.fixed_cloud), len(item.moving_cloud))].append(i)
    return [g[k : k + batch_size] for g in groups.values() for k in range(0, len(g), batch_size)]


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
        id=id,
        pose9=[float(v) for v in pose9],
        transform=transform_from_pose9(pose9).tolist(),
        parsed=bool(parsed),
        tokens=[int(b) for b in bins] if parsed else None,
    )


def _predict_batch(
    model: Any, processor: Any, items: list[PredictInput], decoding: str, expected_value: bool
) -> list[PosePrediction]:
    from assemlm.model.decoding import predict_samples
    from assemlm.model.processor import PoseSample

    samples = [PoseSample(i.fixed_cloud, i.moving_cloud, i.manual_before, i.manual_after, i.instruction) for i in items]
    out = predict_samples(
        model, processor, samples, decoding, expected_value, model.config.translation_range, batch_size=len(samples)
    )
    return [prediction(p, ok, b, i.id) for p, ok, b, i in zip(out.pose9, out.parsed, out.bins, items)]


def predict_poses(
    model_dir_or_loaded: str | Path | tuple[Any, Any],
    inputs: list[PredictInput],
    batch_size: int = DEFAULT_BATCH_SIZE,
    decoding: str | None = None,
    expected_value: bool | None = None,
    progress: bool | None = None,
) -> list[PosePrediction]:
    """One :class:`PosePrediction` per input, in input order.

    ``model_dir_or_loaded``: a ``save_assemlm`` directory (loaded on CPU) or ``(model,
    processor)``; ``decoding``: ``constrained`` (default) or ``free``; ``expected_value``:
    softmax-weighted mean bins instead of argmax (default False). Every input is checked
    before the model runs (``ValueError`` naming the input's id or position). ``progress``:
    a tqdm bar on stderr (default: when there is more than one batch)."""
    from tqdm import tqdm

    model, processor = (
        load_model(model_dir_or_loaded) if isinstance(model_dir_or_loaded, (str, Path)) else model_dir_or_loaded
    )
    decoding = decoding or "constrained"
    items = [
        _validated(x, f"input {i}" + (f" (id {x.id!r})" if x.id is not None else ""), processor)
        for i, x in enumerate(inputs)
    ]
    batches = group_batches(items, batch_size)
    results: list[PosePrediction | None] = [None] * len(items)
    show = len(batches) > 1 if progress is None else progress
    with tqdm(total=len(items), desc="predict", unit="input", disable=not show, file=sys.stderr) as bar:
        for indices in batches:
            for i, result in zip(
                indices, _predict_batch(model, processor, [items[i] for i in indices], decoding, bool(expected_value))
            ):
                results[i] = result
            bar.update(len(indices))
    return results  # type: ignore[return-value]
