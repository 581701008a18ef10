"""Manual renderer speed on one core: render time per assembly state (576 px and 64 px), the
per-image time of each style incl. PNG encoding against the paper's Blender figures
(Freestyle 8.59 s, Non-Freestyle 3.35 s, Lineart 0.22 s per image), and all three styles of
one state PNG-encoded in total (target <= 0.05 s at 576 px; printed, not asserted).

Run: ``.venv/bin/python benchmarks/bench_render.py``. Object: the seed-0 procedural chair in
the canonical frame.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from assemlm.assets.ingest import canonicalize
from assemlm.assets.procedural import GENERATORS
from assemlm.bench import render as R
from timing import median_seconds

BLENDER_SECONDS = {"freestyle": 8.59, "non_freestyle": 3.35, "lineart": 0.22}
TARGET_TOTAL_S = 0.05


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[576, 64])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {0})
    meshes, _ = canonicalize(GENERATORS["chair"].generate(np.random.default_rng(0)).meshes, "z")
    camera = R.camera_for(meshes)
    n = len(meshes)
    print(f"chair: {n} parts, {sum(len(m.faces) for m in meshes)} triangles; one core")
    for size in args.sizes:
        run(meshes, camera, size, args.repeats)


def run(meshes, camera, size: int, repeats: int) -> None:
    n = len(meshes)
    order = list(range(n))

    def render_all_states():
        return [R.render_state(meshes, order[:k], order[k - 1], camera, size) for k in range(1, n + 1)]

    per_state = median_seconds(render_all_states, repeats) / n
    r = R.render_state(meshes, order, order[-1], camera, size)
    lines_s = median_seconds(lambda: R.feature_lines(r), repeats)
    print(f"\n{size} px: render per state {per_state * 1e3:.1f} ms (colour + depth + segmentation)")
    print(f"  feature lines (shared by freestyle and lineart) {lines_s * 1e3:.1f} ms")
    styles = {"freestyle": R.freestyle, "non_freestyle": R.non_freestyle, "lineart": R.lineart}
    for name, style in styles.items():
        # Per image from scratch: render + style (own line pass) + PNG.
        t = median_seconds(lambda: R.encode_png(style(R.render_state(meshes, order, order[-1], camera, size))), repeats)
        ratio = BLENDER_SECONDS[name] / t
        png_kb = len(R.encode_png(style(r))) / 1024
        print(
            f"  {name:13s} {t * 1e3:7.1f} ms/image incl. render+PNG ({png_kb:.0f} KiB) = "
            f"{t / BLENDER_SECONDS[name]:.5f} x Blender {BLENDER_SECONDS[name]} s ({ratio:.0f}x faster)"
        )

    def three_styles():
        rr = R.render_state(meshes, order, order[-1], camera, size)
        return [R.encode_png(im) for im in R.all_styles(rr).values()]

    total = median_seconds(three_styles, repeats)
    styles_only = median_seconds(lambda: [R.encode_png(im) for im in R.all_styles(r).values()], repeats)
    verdict = "meets" if total <= TARGET_TOTAL_S else "misses"
    print(
        f"  all three styles of one state, PNG-encoded: {total * 1e3:.1f} ms incl. render "
        f"({styles_only * 1e3:.1f} ms styles+PNG from a render); target {TARGET_TOTAL_S * 1e3:.0f} ms at 576 px: {verdict}"
    )


if __name__ == "__main__":
    main()
