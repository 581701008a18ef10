"""AssemLM (the tiny profile's model) on CPU: prediction latency, SFT training throughput and
peak memory, with the decoding's KV cache measured against decoding without it.

Run: ``.venv/bin/python benchmarks/bench_assemlm.py`` (about 2 minutes on 2 idle cores, several times that
on a loaded machine) or
``.venv/bin/python benchmarks/bench_assemlm.py --quick`` (well under a minute);
``--json OUT`` also writes every figure to ``OUT``.

The model is ``build_assemlm(params)`` for ``params.yaml`` (random tiny Qwen3-VL + random point
encoder: speed does not depend on the weights), float32, ``torch.set_num_threads(--threads)``.
Inputs are synthetic by default: clouds of ``--points`` (default ``params.bench.points``)
Gaussian points, random uint8 ``params.bench.manual_size`` RGB manuals, instructions of a few
lengths (so batches are left-padded as real ones are) and random pose bins in 0..200;
``--source bench`` takes the first samples of ``data/bench``'s train split instead (its
clouds, manuals, vague instructions and labels; ``--points`` does not apply).

Rows (each a fresh subprocess, so each peak memory is that measurement's alone):

- ``predict (KV cache)``: ``processor(samples)`` + ``decode_poses(model, batch, "constrained")``
  (eval mode, no_grad): one prompt forward, then 8 cached steps, 9 pose tokens;
- ``predict (no cache)``: the in-run baseline: the processor, then 9 full forwards
  ``model(**batch, logits_to_keep=1)`` on the growing sequence (each new token appended to
  ``input_ids``, ``attention_mask`` with 1, ``mm_token_type_ids`` with 0), so the vision tower,
  the point encoder and the whole prompt are recomputed for every token; the same pose-token
  constraint, argmax and expected-value softmax per step as ``decode_poses``. Its tokens are
  checked against the cached ones (``tokens agree``);
- ``SFT train``: ``zero_grad`` + forward with labels (cross-entropy on the 9 pose tokens) +
  ``backward`` + the trainer's fused ``AdamW.step`` on ``model.parameters()`` (lr
  ``params.sft.lr``), the batch collated once beforehand (collation is the data loader's work,
  not timed here), at ``params.sft.batch_size`` and at 8;
- ``SFT train (per-tensor AdamW)``: the in-run baseline of the fused update: the same at
  ``params.sft.batch_size`` with torch's default CPU AdamW (a loop over the parameters);
- ``SFT train (malloc's default)``: the in-run baseline of the trainer's allocator setting
  (``training.loop.keep_freed_memory``, which every other training row applies): the same at
  ``params.sft.batch_size`` with glibc's default thresholds.

Latency = median wall time (``timing.median_seconds``: one warm-up call, then ``--repeats``;
``--baseline-repeats`` for the slow no-cache baseline) / batch, in ms/sample; throughput =
batch / median. Peak = ``ru_maxrss`` of the subprocess after the timed calls (whole process:
Python + torch + model + the run's peak; in brackets the rise over the RSS just before the
first model call; glibc's allocator counts in it too). The machine is shared, so absolute timings
move between runs: compare the ratios printed below the table, which come from one run (each
row is still its own subprocess, run one after the other, so a load change between rows moves
them too).

What to expect at the tiny sizes: the text model is 3 layers of width 64, but the tied
embedding / LM head has 151,936 rows (~9.7M of the ~10M parameters), so each decoding step's
cost is mostly the vocabulary-wide head and the per-call overhead, not attention over the
prompt; the KV cache then gains little at batch 1 and much more at batch 16, where the
baseline re-runs the vision tower and the point encoder for 16 samples on every token.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
from pathlib import Path

import numpy as np
import torch

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry.tokenizer import NUM_POSE_BINS, POSE_LENGTH
from assemlm.model.decoding import PoseTokenConstraint, decode_poses
from assemlm.model.factory import build_assemlm
from assemlm.model.processor import PoseSample
from assemlm.training.loop import adamw, keep_freed_memory
from timing import median_seconds, run_worker

INSTRUCTIONS = (
    "Put the lid on.",
    "Attach this part to the rest.",
    "Insert the small piece into the matching hole of the assembly.",
    "Place the part where the manual shows it, on top of the fixed assembly, aligned with the slot.",
)

#: name -> (kind, batch key); the batches come from the command line / params.
ROWS = (
    "predict_cache_b1",
    "predict_cache_b16",
    "predict_nocache_b1",
    "predict_nocache_b16",
    "train_sft",
    "train_b8",
    "train_sft_pertensor",
    "train_sft_unkept",
)


# ----------------------------------------------------------------------------- worker side
def make_samples(params, args: argparse.Namespace, count: int) -> list[PoseSample]:
    """``count`` training samples (with ``pose_bins``): synthetic or from ``data/bench``."""
    if args.source == "bench":
        from assemlm.bench.loaders import BenchDataset

        dataset = BenchDataset(PROJECT_ROOT / "data" / "bench", "train")
        items = [dataset[i % len(dataset)] for i in range(count)]
        return [
            PoseSample(
                it["fixed_cloud"],
                it["moving_cloud"],
                it["manual_before"],
                it["manual_after"],
                it["instruction"],
                it["pose_bins"],
            )
            for it in items
        ]
    rng = np.random.default_rng(0)
    side = params.bench.manual_size

    def image() -> np.ndarray:
        return rng.integers(0, 256, (side, side, 3), dtype=np.uint8)

    return [
        PoseSample(
            rng.standard_normal((args.points, 3)).astype(np.float32),
            rng.standard_normal((args.points, 3)).astype(np.float32),
            image(),
            image(),
            INSTRUCTIONS[i % len(INSTRUCTIONS)],
            rng.integers(0, NUM_POSE_BINS, POSE_LENGTH),
        )
        for i in range(count)
    ]


def prompt_only(samples: list[PoseSample]) -> list[PoseSample]:
    return [PoseSample(s.fixed_cloud, s.moving_cloud, s.manual_before, s.manual_after, s.instruction) for s in samples]


@torch.no_grad()
def decode_without_cache(model, batch: dict[str, torch.Tensor]) -> np.ndarray:
    """The baseline: 9 greedy constrained tokens, each from a full forward of the whole
    (growing) sequence; ``(B, 9)`` token ids."""
    pose_ids = model.pose_ids
    constraint = PoseTokenConstraint(pose_ids)
    bins = torch.arange(NUM_POSE_BINS, dtype=torch.float32)
    inputs = {k: v for k, v in batch.items() if k != "labels"}
    tokens = []
    for k in range(POSE_LENGTH):
        logits = model(**inputs, logits_to_keep=1).logits[:, -1].float()
        torch.softmax(logits[:, pose_ids], dim=-1) @ bins  # expected value, as decode_poses does
        token = constraint(None, logits).argmax(dim=-1)
        tokens.append(token)
        if k + 1 < POSE_LENGTH:
            ones = inputs["attention_mask"].new_ones(len(token), 1)
            inputs["input_ids"] = torch.cat([inputs["input_ids"], token[:, None]], dim=1)
            inputs["attention_mask"] = torch.cat([inputs["attention_mask"], ones], dim=1)
            inputs["mm_token_type_ids"] = torch.cat([inputs["mm_token_type_ids"], 0 * ones], dim=1)
    return torch.stack(tokens, dim=1).numpy()


def worker(args: argparse.Namespace) -> None:
    """One measurement (``--row``, ``--batch``); prints a JSON line."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    params = load_params(PROJECT_ROOT / "params.yaml")
    model, processor = build_assemlm(params)
    samples = make_samples(params, args, args.batch)
    result: dict = {"params": sum(p.numel() for p in model.parameters())}

    if args.row.startswith("predict"):
        model.eval()
        prompts = prompt_only(samples)
        batch = processor(prompts)
        result["prompt_len"] = int(batch["input_ids"].shape[1])
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # before the first model call
        cached = decode_poses(model, batch, mode="constrained").tokens
        if "nocache" in args.row:
            result["tokens_agree"] = float((decode_without_cache(model, batch) == cached).mean())

            def step() -> None:
                decode_without_cache(model, processor(prompts))
        else:

            def step() -> None:
                decode_poses(model, processor(prompts), mode="constrained")

        result["processor_seconds"] = median_seconds(lambda: processor(prompts), args.repeats)
    else:
        model.train()
        batch = processor(samples)
        result["prompt_len"] = int(batch["input_ids"].shape[1])
        if args.row != "train_sft_unkept":
            keep_freed_memory()
        if args.row == "train_sft_pertensor":
            optimizer = torch.optim.AdamW(model.parameters(), lr=params.sft.lr, weight_decay=0.0, foreach=False)
        else:
            optimizer = adamw(model.parameters(), params.sft.lr, weight_decay=0.0)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

        def step() -> None:
            optimizer.zero_grad(set_to_none=True)
            loss = model(**batch).loss
            loss.backward()
            optimizer.step()

    result["seconds"] = median_seconds(step, args.repeats)
    result["peak_kib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    result["before_kib"] = before
    print(json.dumps(result))


# ----------------------------------------------------------------------------- driver side
def measure(args: argparse.Namespace, row: str, batch: int, repeats: int) -> dict:
    out = run_worker(__file__, [
        "--row", row, "--batch", str(batch),
        "--repeats", str(repeats), "--points", str(args.points), "--threads", str(args.threads),
        "--source", args.source,
    ], f"{row} (batch {batch})")  # fmt: skip
    return out | {
        "row": row,
        "batch": batch,
        "repeats": repeats,
        "ms_per_sample": 1000 * out["seconds"] / batch,
        "samples_per_s": batch / out["seconds"],
        "peak_mb": out["peak_kib"] / 1024,
        "rise_mb": (out["peak_kib"] - out["before_kib"]) / 1024,
    }


def main() -> None:
    params = load_params(PROJECT_ROOT / "params.yaml")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7, help="timed calls per measurement (median)")
    parser.add_argument("--baseline-repeats", type=int, default=3, help="for the slow no-cache baseline")
    parser.add_argument("--points", type=int, default=params.bench.points, help="N per cloud (synthetic inputs)")
    parser.add_argument("--quick", action="store_true", help="few repeats (3, baseline 2): a smoke run")
    parser.add_argument(
        "--source",
        choices=["synthetic", "bench"],
        default="synthetic",
        help="synthetic inputs or the first samples of data/bench's train split",
    )
    parser.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the figures as JSON to OUT")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--row", choices=ROWS, help=argparse.SUPPRESS)
    parser.add_argument("--batch", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    if args.quick:
        args.repeats, args.baseline_repeats = min(args.repeats, 3), min(args.baseline_repeats, 2)

    sft_batch = params.sft.batch_size
    plan = [
        ("predict_cache_b1", "predict (KV cache)", 1, args.repeats),
        ("predict_cache_b16", "predict (KV cache)", 16, args.repeats),
        ("predict_nocache_b1", "predict (no cache, baseline)", 1, args.baseline_repeats),
        ("predict_nocache_b16", "predict (no cache, baseline)", 16, args.baseline_repeats),
        ("train_sft", "SFT train (sft.batch_size)", sft_batch, args.repeats),
        ("train_b8", "SFT train", 8, args.repeats),
        ("train_sft_pertensor", "SFT train (per-tensor AdamW)", sft_batch, args.repeats),
        ("train_sft_unkept", "SFT train (malloc's default)", sft_batch, args.repeats),
    ]
    m = params.model
    points = "data/bench clouds" if args.source == "bench" else f"N = {args.points}"
    print(
        f"AssemLM tiny on CPU ({args.source} inputs, {points}, {params.bench.manual_size} px manuals, "
        f"{m.tokens_per_cloud} point tokens per cloud, encoder {m.encoder} f = {m.encoder_width} k = {m.knn}); "
        f"torch {torch.__version__}, float32, torch.set_num_threads({args.threads}) (os.cpu_count() = {os.cpu_count()})"
    )
    print(
        f"median of {args.repeats} timed calls after one warm-up ({args.baseline_repeats} for the no-cache "
        f"baseline); peak = ru_maxrss of a fresh subprocess per row (in brackets: rise during the run)"
    )
    header = (
        f"{'measurement':30s} {'batch':>5s} {'seq':>4s} {'ms/sample':>10s} {'samples/s':>10s} "
        f"{'proc ms/smp':>11s} {'peak MB':>15s}"
    )
    print(header)
    print("-" * len(header))
    rows: dict[str, dict] = {}
    for key, label, batch, repeats in plan:
        r = measure(args, key, batch, repeats)
        r["label"] = label
        rows[key] = r
        proc_ms = f"{1000 * r['processor_seconds'] / batch:11.2f}" if "processor_seconds" in r else f"{'':11s}"
        print(
            f"{label:30s} {batch:5d} {r['prompt_len']:4d} {r['ms_per_sample']:10.2f} {r['samples_per_s']:10.2f} "
            f"{proc_ms} {r['peak_mb']:7.0f} [{r['rise_mb']:5.0f}]",
            flush=True,
        )

    def per_sample(key: str) -> float:
        return rows[key]["ms_per_sample"]

    ratios = {
        "kv_speedup_b1": per_sample("predict_nocache_b1") / per_sample("predict_cache_b1"),
        "kv_speedup_b16": per_sample("predict_nocache_b16") / per_sample("predict_cache_b16"),
        "b16_vs_b1_per_sample": per_sample("predict_cache_b16") / per_sample("predict_cache_b1"),
        "b16_vs_b1_per_sample_nocache": per_sample("predict_nocache_b16") / per_sample("predict_nocache_b1"),
        "train_b8_vs_sft_per_sample": per_sample("train_b8") / per_sample("train_sft"),
        "fused_adamw_speedup": per_sample("train_sft_pertensor") / per_sample("train_sft"),
        "kept_memory_speedup": per_sample("train_sft_unkept") / per_sample("train_sft"),
    }
    agree = {k: rows[k]["tokens_agree"] for k in ("predict_nocache_b1", "predict_nocache_b16")}
    print()
    print(
        f"KV-cache speed-up (no-cache time / cached time, per sample): batch 1 {ratios['kv_speedup_b1']:.2f}x, "
        f"batch 16 {ratios['kv_speedup_b16']:.2f}x  (tokens agree with the cached decoding: "
        f"{agree['predict_nocache_b1']:.0%} / {agree['predict_nocache_b16']:.0%})"
    )
    print(
        f"batch 16 / batch 1 time per sample: {ratios['b16_vs_b1_per_sample']:.2f} with the KV cache "
        f"({1 / ratios['b16_vs_b1_per_sample']:.2f}x throughput), "
        f"{ratios['b16_vs_b1_per_sample_nocache']:.2f} without"
    )
    print(
        f"SFT train batch 8 / batch {sft_batch} time per sample: {ratios['train_b8_vs_sft_per_sample']:.2f} "
        f"({1 / ratios['train_b8_vs_sft_per_sample']:.2f}x throughput)"
    )
    print(
        f"SFT train step with the fused AdamW: {ratios['fused_adamw_speedup']:.2f}x faster than with the "
        f"per-tensor one (batch {sft_batch})"
    )
    print(
        f"SFT train step with freed memory kept (keep_freed_memory): {ratios['kept_memory_speedup']:.2f}x faster "
        f"than with malloc's default (batch {sft_batch})"
    )
    print(f"model parameters: {rows['predict_cache_b1']['params']:,}")

    if args.json:
        report = {
            "settings": {
                "source": args.source,
                "points": args.points,
                "manual_size": params.bench.manual_size,
                "repeats": args.repeats,
                "baseline_repeats": args.baseline_repeats,
                "threads": args.threads,
                "cpu_count": os.cpu_count(),
                "torch": torch.__version__,
                "python": platform.python_version(),
                "sft_batch_size": sft_batch,
            },
            "rows": rows,
            "ratios": ratios,
            "tokens_agree": agree,
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
        print(f"figures written to {args.json}")


if __name__ == "__main__":
    main()
