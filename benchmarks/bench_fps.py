"""Farthest point sampling speed: 10,240 points -> 1,024 (DESIGN 3.2), fpsample vs plain numpy.

Run: ``.venv/bin/python benchmarks/bench_fps.py``. Prints the median wall time of each and the
ratio. For context it also times fpsample's vanilla ``fps_sampling`` (the exact fallback).
"""

from __future__ import annotations

import argparse

import fpsample
import numpy as np

from assemlm.geometry.sampling import farthest_point_sampling, farthest_point_sampling_reference
from timing import median_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=10_240)
    parser.add_argument("--samples", type=int, default=1_024)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()

    points = np.random.default_rng(0).standard_normal((args.points, 3))
    fast = farthest_point_sampling(points, args.samples)
    same = np.array_equal(fast, farthest_point_sampling_reference(points, args.samples))

    t_fast = median_seconds(lambda: farthest_point_sampling(points, args.samples), args.repeats)
    t_vanilla = median_seconds(lambda: fpsample.fps_sampling(points, args.samples, start_idx=0), args.repeats)
    t_ref = median_seconds(lambda: farthest_point_sampling_reference(points, args.samples), max(1, args.repeats // 2))
    print(f"FPS {args.points} -> {args.samples} points (median of {args.repeats})")
    print(f"  farthest_point_sampling (fpsample kdline): {t_fast * 1e3:8.2f} ms")
    print(f"  fpsample.fps_sampling (vanilla, fallback): {t_vanilla * 1e3:8.2f} ms")
    print(f"  farthest_point_sampling_reference (numpy): {t_ref * 1e3:8.2f} ms")
    print(f"  speed-up over the reference: {t_ref / t_fast:6.1f}x")
    print(f"  speed-up over vanilla fpsample: {t_vanilla / t_fast:6.1f}x")
    print(f"  same indices as the reference: {same}")


if __name__ == "__main__":
    main()
