"""Point-encoder speed and memory on CPU: VN-DGCNN (fast path), its plain formulation, and
the DGCNN ablation, against the public reference VN-DGCNN's figures.

Run: ``.venv/bin/python benchmarks/bench_encoder.py`` (paper sizes: batch 8, N = 1024,
k = 20, f = 1024; a few minutes on 2 cores) or e.g.
``.venv/bin/python benchmarks/bench_encoder.py --width 64 --points 256 --knn 10`` (seconds).

Every figure comes from a fresh subprocess (one per encoder and mode), so the peak memory is
that process's alone: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` after the timed calls,
printed as the whole process (Python + torch + model + the run's peak) and as the rise over
the process's RSS just before the first call (the run's own peak). glibc's allocator
counts in it too (freed memory is not always returned at once).

- forward: ``model.eval()`` under ``torch.no_grad()`` (the encoder inside the VLM);
- forward+backward: ``model.train()``, ``(F.sum() + G.sum()).backward()`` (a warm-up step).

Throughput = batch / median wall time (``timing.median_seconds``: one warm-up call, then
``--repeats``). The reference figures (public TwoByTwo VN-DGCNN code on this machine kind,
same sizes, quoted in the issue): 2.6 clouds/s forward, 1.0 clouds/s forward+backward, 2.9 GB
peak for forward+backward. ``vn_dgcnn (public layout)`` is the like-for-like one: its last
layer has f/2 channels and F is ``[mean, mean]`` as in that code; the default layout has f
distinct channels (twice the last layer's work). ``plain`` is the same network written like
the public code (edge features materialized, plain autograd), timed here as a local baseline.
The machine is shared, so timings move by up to ~30% between runs: compare ratios within a
run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource

import torch

from assemlm.model import EncoderConfig, build_encoder
from timing import median_seconds, run_worker

REFERENCE = {"forward": 2.6, "train": 1.0}  # clouds/s, public VN-DGCNN, paper sizes
REFERENCE_PEAK_GB = 2.9  # forward+backward, batch 8

#: name -> (EncoderConfig overrides, use forward_unfused)
VARIANTS: dict[str, tuple[dict, bool]] = {
    "vn_dgcnn": ({"kind": "vn_dgcnn"}, False),
    "vn_dgcnn (public layout)": ({"kind": "vn_dgcnn", "concat_global_mean": True}, False),
    "vn_dgcnn (static graph)": ({"kind": "vn_dgcnn", "graph": "static"}, False),
    "dgcnn": ({"kind": "dgcnn"}, False),
    "vn_dgcnn plain (local baseline)": ({"kind": "vn_dgcnn", "concat_global_mean": True}, True),
}


def worker(args: argparse.Namespace) -> None:
    """One measurement; prints a JSON line."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    overrides, plain = VARIANTS[args.variant]
    config = EncoderConfig(width=args.width, knn=args.knn, **overrides)
    model = build_encoder(config)
    forward = model.forward_unfused if plain else model.forward
    points = torch.randn(args.batch, args.points, 3)

    if args.mode == "forward":
        model.eval()

        def step() -> None:
            with torch.no_grad():
                forward(points)
    else:
        model.train()

        def step() -> None:
            model.zero_grad(set_to_none=True)
            F, G = forward(points)
            (F.sum() + G.sum()).backward()

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    seconds = median_seconds(step, args.repeats)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    params = sum(p.numel() for p in model.parameters())
    print(json.dumps({"seconds": seconds, "peak_kib": peak, "before_kib": before, "params": params}))


def measure(args: argparse.Namespace, variant: str, mode: str, repeats: int) -> dict:
    return run_worker(__file__, [
        "--variant", variant, "--mode", mode,
        "--width", str(args.width), "--points", str(args.points), "--knn", str(args.knn),
        "--batch", str(args.batch), "--repeats", str(repeats), "--threads", str(args.threads),
    ], f"{variant} {mode}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--width", type=int, default=1024, help="f (paper: 1024)")
    parser.add_argument("--points", type=int, default=1024, help="N (paper: 1024)")
    parser.add_argument("--knn", type=int, default=20, help="k (paper: 20)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per measurement (median)")
    parser.add_argument("--baseline-repeats", type=int, default=2, help="for the slow plain baseline")
    parser.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), metavar="NAME")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--variant", choices=list(VARIANTS), help=argparse.SUPPRESS)
    parser.add_argument("--mode", choices=["forward", "train"], help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return

    paper = (args.width, args.points, args.knn, args.batch) == (1024, 1024, 20, 8)
    print(
        f"Point encoders on CPU: batch {args.batch}, N = {args.points}, k = {args.knn}, f = {args.width}; "
        f"torch {torch.__version__}, torch.set_num_threads({args.threads}) (os.cpu_count() = {os.cpu_count()})"
    )
    print(f"median of {args.repeats} timed calls after one warm-up ({args.baseline_repeats} for the plain baseline);")
    print("peak = ru_maxrss of a fresh subprocess per row (whole process; in brackets: rise during the run)")
    if not paper:
        print("(not the paper sizes: the reference ratios below do not apply)")
    header = f"{'encoder':34s} {'params':>9s} {'fwd cl/s':>9s} {'train cl/s':>10s} {'fwd peak MB':>16s} {'train peak MB':>16s}"
    print(header)
    rows = {}
    for variant in args.variants:
        repeats = args.baseline_repeats if VARIANTS[variant][1] else args.repeats
        fwd = measure(args, variant, "forward", repeats)
        train = measure(args, variant, "train", repeats)
        rows[variant] = (fwd, train)

        def mem(m: dict) -> str:
            return f"{m['peak_kib'] / 1024:7.0f} [{(m['peak_kib'] - m['before_kib']) / 1024:6.0f}]"

        print(
            f"{variant:34s} {fwd['params']:9d} {args.batch / fwd['seconds']:9.2f} "
            f"{args.batch / train['seconds']:10.2f} {mem(fwd):>16s} {mem(train):>16s}",
            flush=True,
        )

    def rate(variant: str, mode: int) -> float:
        return args.batch / rows[variant][mode]["seconds"]

    print()
    base = "vn_dgcnn plain (local baseline)"
    for variant in rows:
        fwd_rate, train_rate = rate(variant, 0), rate(variant, 1)
        parts = []
        if paper:
            peak_gb = rows[variant][1]["peak_kib"] / 2**20
            parts.append(
                f"vs reference: forward {fwd_rate / REFERENCE['forward']:5.2f}x, "
                f"forward+backward {train_rate / REFERENCE['train']:5.2f}x, "
                f"train peak {peak_gb:4.2f} GB vs {REFERENCE_PEAK_GB} GB"
            )
        if base in rows and variant != base:
            parts.append(
                f"vs plain: forward {fwd_rate / rate(base, 0):5.2f}x, forward+backward {train_rate / rate(base, 1):5.2f}x"
            )
        if parts:
            print(f"{variant:34s} " + "; ".join(parts))
    if "vn_dgcnn" in rows and "dgcnn" in rows:
        print(
            f"vn_dgcnn / dgcnn throughput: forward {rate('vn_dgcnn', 0) / rate('dgcnn', 0):.2f}, "
            f"forward+backward {rate('vn_dgcnn', 1) / rate('dgcnn', 1):.2f}"
        )


if __name__ == "__main__":
    main()
