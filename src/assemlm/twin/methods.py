"""The twin's methods by name: ``identity`` and ``oracle`` (:mod:`.trial`) and the trained
``geometry-only`` model (``models/warmup/model``: point clouds only) and ``assemlm``
(``models/sft/model``: the clouds, the step's manuals and its instruction, :mod:`.prompts`),
and their copies fine-tuned on each task's own data, ``geometry-only-ft`` and ``assemlm-ft``
(:mod:`.finetune`).

A model sees the step as AssemBench does (DESIGN 3): both clouds in the object's canonical
frame (the assembled object's bounding box: longest side 1, centred in x and y, lowest point
at z = 0), the fixed cloud where it stands (``A_f = I``, the ``local`` policy) and the moving
cloud displaced; its pose ``(R, t)`` moves the moving cloud to its assembled place, and is
taken back to metres as the correction of :mod:`.trial`.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image

from assemlm.geometry.pose import to_homogeneous
from assemlm.twin.finetune import MODEL_DIRS, finetuned_dir
from assemlm.twin.prompts import StepPrompt
from assemlm.twin.tasks import Task
from assemlm.twin.trial import METHODS, Method, StepView

#: The fine-tuned copies (:mod:`.finetune`): one model per task.
FINETUNED = {f"{name}-ft": name for name in MODEL_DIRS}
NAMES = (*METHODS, *MODEL_DIRS, *FINETUNED)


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


def canonical_pose(C: np.ndarray, origin: np.ndarray, size: float) -> np.ndarray:
    """(4, 4) ``[[R, t], [0, 0, 0, 1]]`` in canonical units of a correction ``C`` in metres: the
    inverse of :func:`correction_in_metres`."""
    P = np.eye(4)
    P[:3, :3] = C[:3, :3]
    P[:3, 3] = (C[:3, 3] - origin + C[:3, :3] @ origin) / size
    return P


#: ``predict(fixed (N, 3), moving (N, 3), prompt, where) -> (4, 4) [[R, t], [0, 0, 0, 1]]``: a
#: trained model's pose for clouds in canonical units (``prompt``: the step's manuals and
#: instruction, or None; ``where`` names the step in errors).
Predictor = Callable[[np.ndarray, np.ndarray, StepPrompt | None, str], np.ndarray]


def warmup_predictor(model_dir: Path) -> Predictor:
    """The warm-up (geometry-only) model of ``model_dir``: point clouds only."""
    from assemlm.model.warmup import WarmupPoseModel

    if not (model_dir / "config.json").is_file():
        raise FileNotFoundError(f"{model_dir}: no trained model (run `assemlm warmup`)")
    model = WarmupPoseModel.from_pretrained(model_dir)

    def predict(fixed, moving, prompt, where) -> np.ndarray:
        R, t = model.predict(fixed[None], moving[None])
        return to_homogeneous(R[0], t[0])

    return predict


def _image(png: bytes) -> Image.Image:
    return Image.open(io.BytesIO(png)).convert("RGB")


def assemlm_predictor(model_dir: Path) -> Predictor:
    """The SFT model of ``model_dir`` (:func:`assemlm.predict.predict_poses`, constrained decoding)."""
    from assemlm.predict import PredictInput, load_model, predict_poses

    loaded = load_model(model_dir)

    def predict(fixed, moving, prompt, where) -> np.ndarray:
        if prompt is None:
            raise ValueError(f"{where}: assemlm needs the step's manuals and instruction")
        query = PredictInput(fixed, moving, _image(prompt.before_png), _image(prompt.after_png), prompt.instruction)
        return np.asarray(predict_poses(loaded, [query], progress=False)[0].transform)

    return predict


def predictor(model_dir: Path) -> Predictor:
    """:func:`assemlm_predictor` for a directory with a processor (SFT), else :func:`warmup_predictor`."""
    from assemlm.model.factory import PROCESSOR_FILES

    if any((model_dir / name).is_file() for name in PROCESSOR_FILES):
        return assemlm_predictor(model_dir)
    return warmup_predictor(model_dir)


def model_method(predict: Predictor) -> Method:
    """A twin method of a trained model: the step's clouds taken to canonical units, the pose
    taken back to a correction in metres."""

    def method(view: StepView) -> np.ndarray:
        origin, size = canonical_frame(view.task)
        P = predict(
            (view.fixed_cloud - origin) / size,
            (view.moving_cloud - origin) / size,
            view.prompt,
            f"{view.task.name}: step {view.step}",
        )
        return correction_in_metres(P[:3, :3], P[:3, 3], origin, size)

    return method


def model_dirs(name: str, workdir: Path, tasks: list[str]) -> dict[str, Path]:
    """The model directories method ``name`` reads, by task (every task the same one for a
    model that is not fine-tuned; none for identity and oracle)."""
    if name in MODEL_DIRS:
        return {task: workdir / MODEL_DIRS[name] for task in tasks}
    if name in FINETUNED:
        return {task: finetuned_dir(workdir, task, FINETUNED[name]) / "model" for task in tasks}
    return {}


def finetuned_method(name: str, workdir: Path, tasks: list[str]) -> Method:
    """The per-task fine-tuned copies of ``FINETUNED[name]``, each loaded where it is first used."""
    dirs = model_dirs(name, workdir, tasks)
    if missing := [str(d) for d in dirs.values() if not (d / "config.json").is_file()]:
        raise FileNotFoundError(
            f"{', '.join(missing)}: no fine-tuned model (add {FINETUNED[name]!r} to "
            f"sim.finetune.methods and run `assemlm finetune`)"
        )
    loaded: dict[str, Method] = {}

    def method(view: StepView) -> np.ndarray:
        task = view.task.name
        if task not in loaded:
            loaded[task] = model_method(predictor(dirs[task]))
        return loaded[task](view)

    return method


def build_method(name: str, workdir: Path, tasks: list[str] | None = None) -> Method:
    """The method ``name`` (one of :data:`NAMES`) for ``workdir``'s models (a fine-tuned one
    for ``tasks``)."""
    if name in METHODS:
        return METHODS[name]
    if name in FINETUNED:
        return finetuned_method(name, workdir, list(tasks or []))
    if name == "geometry-only":
        return model_method(warmup_predictor(workdir / MODEL_DIRS[name]))
    if name == "assemlm":
        return model_method(assemlm_predictor(workdir / MODEL_DIRS[name]))
    raise ValueError(f"sim.twin.methods: no twin method {name!r} (built: {list(NAMES)})")
