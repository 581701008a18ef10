"""Chamfer speed: batched torch ``chamfer_sq`` against a per-sample loop, B = 64, N = M = 1024
(the paper's N) and N = M = 256 (the tiny profile's).

Run: ``.venv/bin/python benchmarks/bench_metrics.py``. Prints the median wall time of each, the
ratio, and the largest difference between the two (they must agree).
"""

from __future__ import annotations

import argparse

import torch

from assemlm.geometry.metrics import MAX_PAIRS_PER_CHUNK, chamfer_sq
from timing import median_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--points", type=int, nargs="+", default=[1_024, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    args = parser.parse_args()

    for points in args.points:
        run(args.batch, points, getattr(torch, args.dtype), args.repeats)


def run(batch: int, points: int, dtype: torch.dtype, repeats: int) -> None:
    generator = torch.Generator().manual_seed(0)
    A = torch.rand(batch, points, 3, generator=generator, dtype=dtype)
    B = torch.rand(batch, points, 3, generator=generator, dtype=dtype)

    def looped() -> torch.Tensor:
        return torch.stack([chamfer_sq(A[i], B[i]) for i in range(batch)])

    with torch.no_grad():
        difference = (chamfer_sq(A, B) - looped()).abs().max().item()
        t_batched = median_seconds(lambda: chamfer_sq(A, B), repeats)
        t_loop = median_seconds(looped, repeats)
    per_chunk = max(1, MAX_PAIRS_PER_CHUNK // (points * points))
    print(
        f"chamfer_sq B={batch}, N=M={points}, {dtype}, {torch.get_num_threads()} threads, "
        f"{min(per_chunk, batch)} samples per chunk (median of {repeats})"
    )
    print(f"  batched:         {t_batched * 1e3:9.1f} ms ({t_batched / batch * 1e3:.2f} ms per sample)")
    print(f"  per-sample loop: {t_loop * 1e3:9.1f} ms ({t_loop / batch * 1e3:.2f} ms per sample)")
    print(f"  speed-up of batched over loop: {t_loop / t_batched:5.2f}x")
    print(f"  max |batched - loop|: {difference:.3g}")


if __name__ == "__main__":
    main()
