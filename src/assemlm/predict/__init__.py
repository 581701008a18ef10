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

from assemlm.predict.api import (
    DEFAULT_BATCH_SIZE,
    DEFAULT_MODEL_DIR,
    PosePrediction,
    PredictInput,
    group_batches,
    load_model,
    predict_poses,
    prediction,
)
from assemlm.predict.readers import (
    BATCH_KEYS,
    CLOUD_SUFFIXES,
    input_from_files,
    inputs_from_jsonl,
    inputs_from_samples,
    read_cloud,
    read_image,
)

__all__ = [
    "BATCH_KEYS",
    "CLOUD_SUFFIXES",
    "DEFAULT_BATCH_SIZE",
    "DEFAULT_MODEL_DIR",
    "PosePrediction",
    "PredictInput",
    "group_batches",
    "input_from_files",
    "inputs_from_jsonl",
    "inputs_from_samples",
    "load_model",
    "predict_poses",
    "prediction",
    "read_cloud",
    "read_image",
]
