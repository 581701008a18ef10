"""The overfit ladders' longer rungs, on generated data: how far memorising goes as the set
of steps grows, and where it stops.

Warm-up rungs (the profile's warm-up model and settings; every rung a fresh model; metrics on
the rung's own steps with both clouds in fresh uniform orientations, beside identity's
RMSE(T) on the same steps):

1. ``pair``: one step whose fixed and moving parts are both asymmetric (one rotation class
   member each), as 8 copies with their own augmentations;
2. ``category``: every train step of one category (many instances);
3. ``asymmetric``: every train step whose moving part has no self-symmetry;
4. ``everything``: every train step.

Rungs 2 to 4 run with the geodesic and with the symmetric rotation loss. SFT rungs (the tiny
backbone): ``sft-steps``, the first train steps of the bench with their manuals and
instructions, memorised to exact answers; ``sft-manual``, steps with identical clouds and
instructions that only their after-images tell apart.

Run: ``.venv/bin/python benchmarks/bench_ladder.py --bench data/bench --profile small``
(about 40 min on 2 cores with the defaults; ``--rungs pair category`` for a part).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import yaml

from assemlm.bench.shards import read_pose_arrays
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry import metrics as gm
from assemlm.geometry.symmetry import self_symmetries
from assemlm.geometry.tokenizer import NUM_POSE_BINS, POSE_LENGTH
from assemlm.model.factory import build_assemlm
from assemlm.model.processor import PoseSample
from assemlm.model.warmup import WarmupPoseConfig
from assemlm.training.overfit import overfit_sft, overfit_warmup
from assemlm.training.warmup import PosePairs

WARMUP_RUNGS = ("pair", "category", "asymmetric", "everything")
SFT_RUNGS = ("sft-steps", "sft-manual")


def rung_pairs(pairs: PosePairs, categories: np.ndarray, rung: str, category: str) -> PosePairs:
    """The steps of one warm-up rung."""
    if rung == "category":
        return pairs.subset(np.flatnonzero(categories == category))
    if rung == "everything":
        return pairs
    asymmetric = np.array([len(self_symmetries(m)) == 1 for m in pairs.moving.astype(np.float64)])
    if rung == "asymmetric":
        return pairs.subset(np.flatnonzero(asymmetric))
    both = next(i for i in np.flatnonzero(asymmetric) if len(self_symmetries(pairs.fixed[i].astype(np.float64))) == 1)
    return pairs.subset(np.full(8, both))


def identity_rmse(pairs: PosePairs) -> float:
    """Identity's RMSE(T) on the steps, ``|t| / sqrt(3)``: the same in every orientation of
    the inputs (a rotation of the fixed cloud rotates ``t``)."""
    return float(np.mean(gm.rmse_translation(pairs.t, np.zeros_like(pairs.t))))


def warmup_rung(params, pairs: PosePairs, rung: str, loss: str, steps: int, lr: float) -> dict:
    cfg = params.warmup.model_copy(update={"rotation_loss": loss, "lr": lr, "warmup_steps": min(100, steps // 10)})
    config = WarmupPoseConfig.from_params(params)
    _, result = overfit_warmup(pairs, config, cfg, steps, seed=params.seed)
    return {
        "rung": rung,
        "loss": loss,
        "n": len(pairs.t),
        "steps": steps,
        "seconds": round(result.seconds, 1),
        "identity_rmse_t": identity_rmse(pairs),
    } | result.metrics


def sft_rung(rung: str, bench: Path, n: int, steps: int, lr: float) -> dict:
    from assemlm.bench.loaders import BenchDataset, variant_from_params
    from assemlm.training.sft import to_pose_sample

    params = load_params(PROJECT_ROOT / "params.yaml", overrides={"bench.manual_size": 64})
    model, processor = build_assemlm(params)
    rng = np.random.default_rng(0)
    if rung == "sft-steps":
        data = BenchDataset(bench, "train", variant_from_params(params), with_images=True)
        samples = [to_pose_sample(data[i]) for i in range(min(n, len(data)))]
    else:
        fixed, moving = (rng.normal(size=(params.bench.points, 3)).astype(np.float32) for _ in range(2))
        before = rng.integers(0, 255, (64, 64, 3), dtype=np.uint8)
        samples = [
            PoseSample(
                fixed,
                moving,
                before,
                rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                "Put the part in place.",
                rng.integers(0, NUM_POSE_BINS, POSE_LENGTH),
            )
            for _ in range(n)
        ]
    result = overfit_sft(model, processor, samples, steps, lr=lr)
    return {
        "rung": rung,
        "n": len(samples),
        "steps": steps,
        "seconds": round(result.seconds, 1),
        "final_loss": result.final_loss,
    } | result.metrics


def setting(item: str) -> tuple[str, object]:
    """``KEY=VALUE`` as ``(KEY, VALUE parsed as YAML)``."""
    key, sep, value = item.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"{item!r}: expected KEY=VALUE")
    return key, yaml.safe_load(value)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bench", type=Path, default=Path("data/bench"))
    parser.add_argument("--profile", default="small", help="warm-up model and settings (its head, encoder, batch)")
    parser.add_argument("--rungs", nargs="+", default=[*WARMUP_RUNGS, *SFT_RUNGS], choices=[*WARMUP_RUNGS, *SFT_RUNGS])
    parser.add_argument("--category", default="table")
    parser.add_argument("--first", type=int, help="rungs 2-4: only their first N steps (where memorising breaks)")
    parser.add_argument("--steps", type=int, default=1500, help="optimizer steps of rungs 2-4")
    parser.add_argument("--pair-steps", type=int, default=600)
    parser.add_argument("--lr", type=float, default=2e-3)
    parser.add_argument(
        "--losses",
        nargs="+",
        default=["geodesic", "symmetric"],
        choices=["geodesic", "symmetric"],
        help="rotation losses of rungs 2-4",
    )
    parser.add_argument("--sft-steps", type=int, default=600)
    parser.add_argument("--sft-samples", type=int, default=32)
    parser.add_argument(
        "--set",
        nargs="+",
        default=[],
        type=setting,
        metavar="KEY=VALUE",
        help="dotted settings over the profile (YAML values), e.g. model.encoder_batch_statistics=false",
    )
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args()
    if args.first is not None and args.first < 1:
        parser.error(f"--first must be at least 1, got {args.first}")
    torch.set_num_threads(args.threads)
    params = load_params(PROJECT_ROOT / "params.yaml", profile=args.profile, overrides=dict(args.set))
    categories = read_pose_arrays(args.bench, "train", ("category",))["category"]
    pairs = PosePairs.read(args.bench, "train")
    rows = []

    def keep(row: dict) -> None:
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1))

    for rung in args.rungs:
        if rung in SFT_RUNGS:
            keep(sft_rung(rung, args.bench, args.sft_samples, args.sft_steps, 5e-3))
            continue
        steps = args.pair_steps if rung == "pair" else args.steps
        subset = rung_pairs(pairs, categories, rung, args.category)
        if args.first is not None and rung != "pair":
            subset = subset.subset(np.arange(min(args.first, len(subset.t))))
        for loss in ("geodesic",) if rung == "pair" else args.losses:
            keep(warmup_rung(params, subset, rung, loss, steps, args.lr))
    print(
        "\n| rung | loss | steps in set | optimizer steps | s | rot. err mean / median | sym. rot. err mean / median "
        "| RMSE(T) | identity RMSE(T) | SR | exact answers |\n|" + "---|" * 11
    )
    for r in rows:
        if "exact" in r:
            print(
                f"| {r['rung']} | token CE | {r['n']} | {r['steps']} | {r['seconds']} | | | | | | "
                f"{100 * r['exact']:.1f}% |"
            )
        else:
            print(
                f"| {r['rung']} | {r['loss']} | {r['n']} | {r['steps']} | {r['seconds']} | {r['geodesic_deg']:.1f} / "
                f"{r['geodesic_deg_median']:.1f} | {r['symmetric_deg']:.1f} / {r['symmetric_deg_median']:.1f} | "
                f"{r['rmse_t']:.4f} | {r['identity_rmse_t']:.4f} | {100 * r['sr']:.1f}% | |"
            )


if __name__ == "__main__":
    main()
