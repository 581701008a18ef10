"""The twin's methods by name: ``identity`` and ``oracle`` (:mod:`.trial`) and the trained
``geometry-only`` model (``models/warmup/model``: point clouds only).

A model sees the step as AssemBench does (DESIGN 3): both clouds in the object's canonical
frame (the assembled object's bounding box: longest side 1, centred in x and y, lowest point
at z = 0), the fixed cloud where it stands (``A_f = I``, the ``local`` policy) and the moving
cloud displaced; its pose ``(R, t)`` moves the moving cloud to its assembled place, and is
taken back to metres as the correction of :mod:`.trial`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from assemlm.config import Params
from assemlm.twin.tasks import Task
from assemlm.twin.trial import METHODS, Method, StepView

MODEL_DIRS = {"geometry-only": "models/warmup/model"}
NAMES = (*METHODS, *MODEL_DIRS)


def canonical_frame(task: Task) -> tuple[np.ndarray, float]:
    """``(origin (3,), size)`` of :attr:`Task.canonical`: canonical points are
    ``(p - origin) / size`` (p in metres)."""
    frame = task.canonical
    return -frame.offset / frame.scale, 1.0 / frame.scale


def correction_in_metres(R: np.ndarray, t: np.ndarray, origin: np.ndarray, size: float) -> np.ndarray:
    """(4, 4) the map ``p -> size * (R (p - origin) / size + t) + origin`` of points in metres."""
    C = np.eye(4)
    C[:3, :3] = R
    C[:3, 3] = size * np.asarray(t) + origin - R @ origin
    return C


def geometry_only(model_dir: Path, points: int) -> Method:
    from assemlm.model.warmup import WarmupPoseModel

    if not (model_dir / "config.json").is_file():
        raise FileNotFoundError(f"{model_dir}: no trained model (run `assemlm warmup`)")
    model = WarmupPoseModel.from_pretrained(model_dir)

    def predict(view: StepView) -> np.ndarray:
        origin, size = canonical_frame(view.task)
        fixed, moving = (((c - origin) / size)[None] for c in view.clouds(points))
        R, t = model.predict(fixed, moving)
        return correction_in_metres(R[0], t[0], origin, size)

    return predict


def build_method(name: str, params: Params, workdir: Path) -> Method:
    """The method ``name`` (one of :data:`NAMES`) for ``workdir``'s models."""
    if name in METHODS:
        return METHODS[name]
    if name == "geometry-only":
        return geometry_only(workdir / MODEL_DIRS[name], params.bench.points)
    raise ValueError(f"sim.twin.methods: no twin method {name!r} (built: {list(NAMES)})")
