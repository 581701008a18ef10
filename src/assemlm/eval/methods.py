"""The registry of evaluated methods: each maps a batch of steps to predicted poses.

Methods that need no training live here now; trained models and baselines register in
later stages through :func:`register`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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


#: ``predict(batch, params) -> (R_hat (B, 3, 3), t_hat (B, 3))``
PredictFunction = Callable[[StepBatch, Params], tuple[np.ndarray, np.ndarray]]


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
def predict_identity(batch: StepBatch, params: Params) -> tuple[np.ndarray, np.ndarray]:
    b = len(batch.label_t)
    return np.broadcast_to(np.eye(3), (b, 3, 3)).copy(), np.zeros((b, 3))


@register("oracle-quantized", "The label through the 201-bin pose tokenizer (quantization floor).")
def predict_oracle_quantized(batch: StepBatch, params: Params) -> tuple[np.ndarray, np.ndarray]:
    tokenizer = PoseTokenizer(params.pose.translation_range)
    return rt_from_pose9(tokenizer.quantize(pose9_from_rt(batch.label_R, batch.label_t)))
