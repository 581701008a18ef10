"""``assemlm replay``'s own arguments (imported when the CLI is built: kept light)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "paths",
        nargs="*",
        type=Path,
        help="recordings or folders of them (default: logs.dir, as the DVC stage: "
        "reports/replay, metrics/replay.json and an MLflow run)",
    )
    parser.add_argument(
        "--out", type=Path, default=Path("replay"), help="where the tables and episodes of PATHs go (default: ./replay)"
    )
    parser.add_argument(
        "--model",
        type=Path,
        default=None,
        help="re-infer this trained model (models/sft/model, models/warmup/model) on the logged inputs",
    )
