"""The registry of evaluated methods: each maps a batch of steps to predicted poses.

``predict(batch, params, workdir)``: ``workdir`` is the workspace whose stage outputs
(trained models under ``models/``) a method reads. Registered: ``identity``,
``oracle-quantized``, ``geometry-only`` (the warm-up model: the SE(3)-Assembly / TwoByTwo
family, point clouds only) and ``geometry-only-dgcnn`` (the same with the non-equivariant
DGCNN encoder, the "w/o equivariant" ablation). A method whose model is missing fails with
the stage to run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from assemlm.config import Params
from assemlm.geometry.pose import pose9_from_rt, rt_from_pose9
from assemlm.geometry.tokenizer import PoseTokenizer


@dataclass(frozen=True)
class StepBatch:
    """B steps as the model sees them, with their labels (canonical units, fixed input frame)."""

    fixed_cloud: np.ndarray  # (B, N, 3)
    moving_cloud: np.ndarray  # (B, N, 3)
    label_R: np.ndarray  # (B, 3, 3)
    label_t: np.ndarray  # (B, 3)


#: ``predict(batch, params, workdir) -> (R_hat (B, 3, 3), t_hat (B, 3))``
PredictFunction = Callable[[StepBatch, Params, Path], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    predict: PredictFunction


METHODS: dict[str, Method] = {}


def register(name: str, description: str) -> Callable[[PredictFunction], PredictFunction]:
    def add(fn: PredictFunction) -> PredictFunction:
        if name in METHODS:
            raise ValueError(f"method {name!r} registered twice")
        METHODS[name] = Method(name, description, fn)
        return fn

    return add


@register("identity", "No motion: R = I, t = 0 (the floor any method must beat).")
def predict_identity(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    b = len(batch.label_t)
    return np.broadcast_to(np.eye(3), (b, 3, 3)).copy(), np.zeros((b, 3))


@register("oracle-quantized", "The label through the 201-bin pose tokenizer (quantization floor).")
def predict_oracle_quantized(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    tokenizer = PoseTokenizer(params.pose.translation_range)
    return rt_from_pose9(tokenizer.quantize(pose9_from_rt(batch.label_R, batch.label_t)))


@lru_cache(maxsize=8)
def _load_warmup_model(model_dir: Path, weights_mtime_ns: int):
    """One load per model and weights file version (the splits of one evaluation share it)."""
    from assemlm.model.warmup import WarmupPoseModel

    return WarmupPoseModel.from_pretrained(model_dir)


def _warmup_model_predict(batch: StepBatch, model_dir: Path, stage: str) -> tuple[np.ndarray, np.ndarray]:
    from assemlm.model.pretrained import WEIGHTS_FILE

    weights = model_dir / WEIGHTS_FILE
    if not weights.is_file():
        raise FileNotFoundError(f"{model_dir}: no trained model (run `assemlm {stage}`)")
    model = _load_warmup_model(model_dir.resolve(), weights.stat().st_mtime_ns)
    return model.predict(batch.fixed_cloud, batch.moving_cloud)


@register("geometry-only", "The warm-up model (encoder + pose head), point clouds only.")
def predict_geometry_only(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    return _warmup_model_predict(batch, workdir / "models/warmup/model", "warmup")


@register("geometry-only-dgcnn", "The same with the plain DGCNN encoder (w/o equivariance).")
def predict_geometry_only_dgcnn(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    return _warmup_model_predict(batch, workdir / "models/warmup_dgcnn/model", "warmup_dgcnn")
