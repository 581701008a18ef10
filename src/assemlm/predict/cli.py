"""``assemlm predict``: the prediction API (:mod:`assemlm.predict.api`) on files or
AssemBench steps (:mod:`assemlm.predict.readers`); JSON to stdout or ``--out``. A bad input
or model is a message on stderr and exit code 2, with nothing written."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from assemlm.predict.api import DEFAULT_BATCH_SIZE, DEFAULT_MODEL_DIR, PredictInput, load_model, predict_poses
from assemlm.predict.readers import BATCH_KEYS, input_from_files, inputs_from_jsonl, inputs_from_samples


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
    return [
        input_from_files(args.fixed, args.moving, args.before, args.after, args.instruction or "", args.id, min_points)
    ]


def cmd_predict(args: argparse.Namespace) -> int:
    from assemlm.config import ParamsError
    from assemlm.fileio import write_json_atomic
    from assemlm.log import print_error

    def fail(message: str) -> int:
        print_error(message)
        return 2

    try:
        _check_input_mode(args)
        decoding, expected = _decoding_defaults(args)
        # The files first (seconds before the model loads); the model's own minimum cloud
        # size is checked by predict_poses.
        inputs = _cli_inputs(args, min_points=1)
        model, processor = load_model(args.model, _device(args.device))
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
    parser.add_argument(
        "--model", default=str(DEFAULT_MODEL_DIR), help="a save_assemlm directory (default: %(default)s)"
    )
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
    parser.add_argument(
        "--expected-value",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="expected-value decoding (default: params model.expected_value_decoding)",
    )
    parser.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda")
    parser.add_argument("--out", help="write the JSON here (atomically) instead of stdout")
    parser.set_defaults(func=cmd_predict)
