"""The small settings every bench test generates with (3 categories, 2 instances each)."""

from __future__ import annotations

from assemlm.config import PROJECT_ROOT, Params, load_params

SMALL = {
    "assets.procedural.categories": ["peg_in_hole", "four_leg_table", "broken_box"],
    "assets.sources": [],
    "assets.procedural.instances_per_category": 2,
    "bench.points": 64,
    "bench.surface_samples": 1024,
    "bench.test_fraction": 0.5,
    "bench.workers": 1,
    "bench.manual_size": 32,
}


def small_params(**extra) -> Params:
    """params.yaml with :data:`SMALL` and ``extra`` (dotted keys) applied."""
    return load_params(PROJECT_ROOT / "params.yaml", overrides=SMALL | extra)
