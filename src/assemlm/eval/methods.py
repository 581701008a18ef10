"""The registry of evaluated methods: each maps a batch of steps to predicted poses.

``predict(batch, params, workdir)``: ``workdir`` is the workspace whose stage outputs
(trained models under ``models/``) a method reads. Registered: ``identity``,
``oracle-quantized``, ``symmetry-floor`` (the label less the translation the fixed cloud's
rotational symmetries hide: the least RMSE(T) of any rotation-equivariant geometry-only
method on SO(3)-rotated inputs), ``mirror-symmetry-floor`` (the same with its mirror
symmetries too: the floor of methods also equivariant to reflections, such as the warm-up
``points`` head on Vector Neuron features), ``nearest-neighbours`` (no training: the offset of the most
similar training steps, in the fixed cloud's principal frame), ``slot-ambiguity`` (an oracle
that knows the finished object but not which of the remaining parts of the moving part's
shape comes next), ``geometry-only`` (the
warm-up model: the SE(3)-Assembly / TwoByTwo family, point clouds only), ``geometry-only-dgcnn`` (the same with the non-equivariant
DGCNN encoder, the "w/o equivariant" ablation), ``assemlm`` (the SFT model, decoding as
``model.decoding`` / ``model.expected_value_decoding``), ``assemlm-expected`` and
``assemlm-free`` (the same model with expected-value and free decoding), and one
``assemlm-<ablation>`` per SFT ablation (``models/sft_ablations/<ablation>``). A method
whose model is missing fails with the stage to run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from assemlm.config import SFT_ABLATIONS, Params
from assemlm.geometry.pose import pose9_from_rt, rotations_from_pose9, rt_from_pose9
from assemlm.geometry.tokenizer import PoseTokenizer
from assemlm.registry import unknown_names
from assemlm.steps import StepBatch, StepSource

#: ``predict(batch, params, workdir) -> (R_hat (B, 3, 3), t_hat (B, 3))``, or with a third
#: ``parsed (B,)`` bool array for methods whose answers can fail to parse (free decoding).
PredictFunction = Callable[[StepBatch, Params, Path], tuple[np.ndarray, ...]]


@dataclass(frozen=True)
class Method:
    name: str
    description: str
    predict: PredictFunction


METHODS: dict[str, Method] = {}


def setting_problems(names: list[str], key: str = "eval.methods") -> list[str]:
    """``key: problem`` lines for ``names`` that are not registered methods (empty: none)."""
    return unknown_names(key, names, METHODS, "methods")


def register(name: str, description: str) -> Callable[[PredictFunction], PredictFunction]:
    def add(fn: PredictFunction) -> PredictFunction:
        if name in METHODS:
            raise ValueError(f"method {name!r} registered twice")
        METHODS[name] = Method(name, description, fn)
        return fn

    return add


def _identity_rotations(b: int) -> np.ndarray:
    """``(b, 3, 3)`` identity rotations (a writable array)."""
    return np.broadcast_to(np.eye(3), (b, 3, 3)).copy()


@register("identity", "No motion: R = I, t = 0 (the floor any method must beat).")
def predict_identity(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    b = len(batch.label_t)
    return _identity_rotations(b), np.zeros((b, 3))


@register("oracle-quantized", "The label through the 201-bin pose tokenizer (quantization floor).")
def predict_oracle_quantized(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    tokenizer = PoseTokenizer(params.pose.translation_range)
    return rt_from_pose9(tokenizer.quantize(pose9_from_rt(batch.label_R, batch.label_t)))


@register(
    "symmetry-floor",
    "The label with the translation the fixed cloud's rotational symmetries hide removed "
    "(the least RMSE(T) of any rotation-equivariant geometry-only method, so3 inputs).",
)
def predict_symmetry_floor(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    return _label_less_symmetries(batch, improper=False)


@register(
    "mirror-symmetry-floor",
    "As symmetry-floor with the fixed cloud's mirror symmetries too (the least RMSE(T) "
    "of a method also equivariant to reflections, e.g. the warm-up points head).",
)
def predict_mirror_symmetry_floor(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    return _label_less_symmetries(batch, improper=True)


def _label_less_symmetries(batch: StepBatch, improper: bool) -> tuple[np.ndarray, np.ndarray]:
    """The label's rotation, and its translation less what the fixed cloud's symmetries hide."""
    from assemlm.geometry.symmetry import projected_translation

    t_hat = projected_translation(
        batch.fixed_cloud, batch.moving_cloud, batch.label_R, batch.label_t, improper=improper
    )
    return np.asarray(batch.label_R, dtype=np.float64).copy(), t_hat


#: Training steps averaged by ``nearest-neighbours``.
NEIGHBOURS = 5


@lru_cache(maxsize=4)
def _neighbour_table(bench_dir: Path, manifest_mtime_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Per training step of ``bench_dir``: the descriptors of both clouds ``(S, 32)`` and the
    labelled offset of the moving centroid from the fixed one in the fixed cloud's signed
    principal frame ``(S, 3)``."""
    from assemlm.bench.shards import read_pose_arrays
    from assemlm.geometry.descriptors import shape_descriptor, signed_principal_frame

    train = read_pose_arrays(bench_dir, "train")
    descriptors, offsets = [], []
    for X_f, X_m, R, t in zip(train["fixed_cloud"], train["moving_cloud"], train["label_R"], train["label_t"]):
        frame = signed_principal_frame(X_f)
        descriptors.append(np.concatenate([shape_descriptor(X_f, frame), shape_descriptor(X_m)]))
        offset = R @ X_m.mean(axis=0) + t - X_f.mean(axis=0)
        offsets.append(frame.T @ offset)
    return np.asarray(descriptors).reshape(-1, 32), np.asarray(offsets).reshape(-1, 3)


@register(
    "nearest-neighbours",
    f"No training: the mean offset of the {NEIGHBOURS} training steps with the most similar "
    "clouds, in the fixed cloud's principal frame; R = I.",
)
def predict_nearest_neighbours(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    from assemlm.geometry.descriptors import shape_descriptor, signed_principal_frame

    if batch.source is None:
        raise ValueError("nearest-neighbours needs the training split: the batch has no StepSource")
    bench_dir = batch.source.bench_dir.resolve()
    table, offsets = _neighbour_table(bench_dir, (bench_dir / "manifest.json").stat().st_mtime_ns)
    if len(table) == 0:
        raise ValueError(f"{bench_dir}: no training steps for nearest-neighbours")
    mean, scale = table.mean(axis=0), table.std(axis=0) + 1e-12
    reference = (table - mean) / scale
    t_hat = np.zeros((len(batch.label_t), 3))
    for i, (X_f, X_m) in enumerate(zip(batch.fixed_cloud, batch.moving_cloud)):
        frame = signed_principal_frame(X_f)
        query = (np.concatenate([shape_descriptor(X_f, frame), shape_descriptor(X_m)]) - mean) / scale
        nearest = np.argsort(((reference - query) ** 2).sum(axis=1), kind="stable")[:NEIGHBOURS]
        t_hat[i] = X_f.mean(axis=0) + frame @ offsets[nearest].mean(axis=0) - X_m.mean(axis=0)
    return _identity_rotations(len(t_hat)), t_hat


#: ``slot-ambiguity``: two parts have the same shape when their spreads and radial quantiles
#: (:func:`~assemlm.geometry.descriptors.shape_descriptor` without the third moments, which
#: are noisy for the symmetric parts that come in identical sets) differ by at most this share
#: of the moving part's.
SAME_SHAPE_TOLERANCE = 0.05


@lru_cache(maxsize=8)
def _slot_table(bench_dir: Path, split: str, manifest_mtime_ns: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per step of ``split``: ``sample_id -> (fixed cloud (N, 3), shift (3,))``, both in the
    step's stored fixed input frame; ``shift`` moves the labelled centroid of the moving part
    to the mean assembled centroid of the parts not yet assembled that have its shape (the
    moving part included; "shape" up to rotation and reflection). Parts' assembled clouds come
    from the split itself: each part's from the step that moves it, the first part's from the
    step it is alone in."""
    from assemlm.bench.shards import clouds, fixed_arrays, read_split
    from assemlm.geometry.descriptors import THIRD_MOMENTS, shape_descriptor

    table = read_split(
        bench_dir,
        split,
        columns=[
            "sample_id",
            "object_id",
            "moving_part",
            "fixed_parts",
            "fixed_cloud",
            "moving_cloud",
            "A_f",
            "b_f",
            "A_m",
            "b_m",
        ],
    )
    X_f, X_m = clouds(table, "fixed_cloud").astype(np.float64), clouds(table, "moving_cloud").astype(np.float64)
    A_f, b_f = fixed_arrays(table, "A_f", (3, 3)), fixed_arrays(table, "b_f", (3,))
    A_m, b_m = fixed_arrays(table, "A_m", (3, 3)), fixed_arrays(table, "b_m", (3,))
    ids, objects, moving, fixed = (
        table.column(c).to_pylist() for c in ("sample_id", "object_id", "moving_part", "fixed_parts")
    )
    assembled: dict[str, dict[int, np.ndarray]] = {}  # object -> part -> canonical assembled cloud
    for i, obj in enumerate(objects):
        parts = assembled.setdefault(obj, {})
        parts[moving[i]] = (X_m[i] - b_m[i]) @ A_m[i]
        if len(fixed[i]) == 1:
            parts[fixed[i][0]] = (X_f[i] - b_f[i]) @ A_f[i]
    centroids = {obj: {p: c.mean(axis=0) for p, c in parts.items()} for obj, parts in assembled.items()}
    shapes = {
        obj: {p: np.delete(shape_descriptor(c), THIRD_MOMENTS) for p, c in parts.items()}
        for obj, parts in assembled.items()
    }
    out = {}
    for i, obj in enumerate(objects):
        own = shapes[obj][moving[i]]
        alike = [
            p
            for p in centroids[obj]
            if p not in fixed[i] and np.linalg.norm(shapes[obj][p] - own) <= SAME_SHAPE_TOLERANCE * np.linalg.norm(own)
        ]
        shift = np.mean([centroids[obj][p] for p in alike], axis=0) - centroids[obj][moving[i]]
        out[ids[i]] = (X_f[i], A_f[i] @ shift)
    return out


@register(
    "slot-ambiguity",
    "Knows the finished object: the label's rotation, the moving centroid at the mean assembled "
    "centroid of the parts not yet assembled that have the moving part's shape (what not knowing "
    "which of identical parts comes next costs).",
)
def predict_slot_ambiguity(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    if batch.source is None:
        raise ValueError("slot-ambiguity needs the split's other steps: the batch has no StepSource")
    bench_dir = batch.source.bench_dir.resolve()
    table = _slot_table(bench_dir, batch.source.split, (bench_dir / "manifest.json").stat().st_mtime_ns)
    t_hat = np.asarray(batch.label_t, dtype=np.float64).copy()
    for i, sample_id in enumerate(batch.source.sample_ids):
        stored_fixed, shift = table[str(sample_id)]
        # The batch's fixed cloud is the stored one moved rigidly (e.g. test_so3), point for
        # point: the least-squares affine map between them carries the shift over exactly.
        design = np.hstack([stored_fixed, np.ones((len(stored_fixed), 1))])
        linear = np.linalg.lstsq(design, np.asarray(batch.fixed_cloud[i], dtype=np.float64), rcond=None)[0][:3]
        t_hat[i] += linear.T @ shift
    return np.asarray(batch.label_R, dtype=np.float64).copy(), t_hat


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


# ----------------------------------------------------------------------------- AssemLM
@lru_cache(maxsize=8)
def _load_assemlm(model_dir: Path, weights_mtime_ns: int):
    from assemlm.model.factory import load_assemlm

    return load_assemlm(model_dir)


@lru_cache(maxsize=4)
def _split_columns(bench_dir: Path, split: str, columns: tuple[str, ...], manifest_mtime_ns: int) -> dict[str, list]:
    """Columns of one split, read once per evaluation (every AssemLM method and the rotated
    test share them; a regenerated bench has a new manifest, hence a new key)."""
    from assemlm.bench.shards import read_split

    return read_split(bench_dir, split, list(columns)).to_pydict()


def _variant_inputs(
    source: StepSource, params: Params, with_images: bool
) -> list[tuple[bytes | None, bytes | None, str]]:
    """``(before PNG, after PNG, instruction)`` of each step of ``source``, in its order, for
    the variant ``sft.manual_style`` x ``sft.instruction``."""
    from assemlm.bench.loaders import variant_from_params

    variant = variant_from_params(params)
    columns = ("sample_id", variant.text_column, *(variant.image_columns if with_images else ()))
    manifest = source.bench_dir / "manifest.json"
    table = _split_columns(source.bench_dir.resolve(), source.split, columns, manifest.stat().st_mtime_ns)
    rows = {sid: i for i, sid in enumerate(table["sample_id"])}
    missing = [s for s in source.sample_ids if s not in rows]
    if missing:
        raise ValueError(f"{source.bench_dir} ({source.split}): {len(missing)} steps not found, e.g. {missing[0]!r}")
    before, after = (table[c] if with_images else [None] * len(rows) for c in variant.image_columns)
    return [(before[rows[s]], after[rows[s]], table[variant.text_column][rows[s]]) for s in source.sample_ids]


def _assemlm_predict(
    batch: StepBatch, params: Params, model_dir: Path, stage: str, mode: str, expected_value: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from assemlm.bench.shards import decode_png
    from assemlm.model.decoding import predict_samples
    from assemlm.model.processor import PoseSample

    weights = model_dir / "model.safetensors"
    if not weights.is_file():
        raise FileNotFoundError(f"{model_dir}: no trained AssemLM (run `assemlm {stage}`)")
    if batch.source is None:
        raise ValueError("AssemLM needs the steps' manuals and instructions: the batch has no StepSource")
    model, processor = _load_assemlm(model_dir.resolve(), weights.stat().st_mtime_ns)
    inputs = _variant_inputs(batch.source, params, processor.use_manual)
    samples = [
        PoseSample(f, m, decode_png(b) if b is not None else None, decode_png(a) if a is not None else None, text)
        for f, m, (b, a, text) in zip(batch.fixed_cloud, batch.moving_cloud, inputs)
    ]
    pose9, parsed, _ = predict_samples(model, processor, samples, mode, expected_value, params.pose.translation_range)
    return (*rotations_from_pose9(pose9), parsed)


def _register_assemlm(
    name: str, description: str, model_dir: str, stage: str, mode: str | None, expected_value: bool | None
) -> None:
    def predict(batch: StepBatch, params: Params, workdir: Path) -> tuple[np.ndarray, ...]:
        return _assemlm_predict(
            batch,
            params,
            workdir / model_dir,
            stage,
            mode or params.model.decoding,
            params.model.expected_value_decoding if expected_value is None else expected_value,
        )

    register(name, description)(predict)


_register_assemlm("assemlm", "AssemLM (models/sft), decoding as model.decoding.", "models/sft/model", "sft", None, None)
_register_assemlm(
    "assemlm-expected", "AssemLM, constrained, expected-value decoding.", "models/sft/model", "sft", "constrained", True
)
_register_assemlm(
    "assemlm-free", "AssemLM, free (unconstrained) greedy decoding.", "models/sft/model", "sft", "free", False
)
for _ablation in SFT_ABLATIONS:
    _register_assemlm(
        f"assemlm-{_ablation.replace('_', '-')}",
        f"AssemLM ablation {_ablation} (sft_ablations).",
        f"models/sft_ablations/{_ablation}/model",
        "sft_ablations",
        None,
        None,
    )
