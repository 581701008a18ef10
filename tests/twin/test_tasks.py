"""The four tasks' success criteria on hand-built end states, and trials on the twin: the
oracle inserts the plug, identity does not, a seed gives the same outcome twice."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from assemlm.config import SimConfig
from assemlm.sim.convex import ConvexCache
from assemlm.twin.tasks import TASKS
from assemlm.twin.trial import METHODS, run_trial
from assemlm.twin.world import TwinWorld

I4 = np.eye(4)


def moved(dx=0.0, dy=0.0, dz=0.0, tilt_deg=0.0, about=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 4) a shift, after a tilt about x through the point ``about``."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("x", tilt_deg, degrees=True).as_matrix()
    T[:3, 3] = np.asarray(about) - T[:3, :3] @ np.asarray(about) + (dx, dy, dz)
    return T


def judge(task_name: str, part: int, relative: np.ndarray, base: np.ndarray = I4):
    task = TASKS[task_name]()
    return task.criteria[part](relative, base, task.parts[part][1])


@pytest.mark.parametrize(
    "relative, reason",
    [
        (I4, ""),
        (moved(dx=0.0009), ""),
        (moved(dy=0.0011), "lateral_error"),
        (moved(dz=0.003), "not_inserted"),
    ],
)
def test_plug_criterion(relative, reason):
    assert judge("insert_plug", 1, relative).reason == reason


@pytest.mark.parametrize(
    "relative, reason",
    [
        (I4, ""),
        (moved(dx=0.002), ""),
        (moved(dx=0.004), "outside_compartment"),
        (moved(dz=0.02), "outside_compartment"),
        (moved(tilt_deg=30.0), "tipped"),
    ],
)
def test_can_criterion(relative, reason):
    for part in (1, 2, 3, 4):
        assert judge("store_cans", part, relative).reason == reason


@pytest.mark.parametrize(
    "relative, base, reason",
    [
        (I4, I4, ""),
        (moved(dx=0.03), I4, ""),  # the foot from the corner at -x across the floor
        (moved(dx=0.03, dz=0.1), I4, ""),  # up in the belly
        (moved(dx=0.1), I4, "stem_outside"),
        (moved(dz=0.25), I4, "stem_outside"),
        # on the shoulder outside the neck: 4.5 cm from the axis, 12.5 cm up (inside there: 4 cm)
        (moved(dx=0.0745, dz=0.115), I4, "stem_outside"),
        (I4, moved(tilt_deg=15.0), "vase_tipped"),
    ],
)
def test_flower_criterion(relative, base, reason):
    outcome = judge("insert_flower", 1, relative, base)
    assert outcome.reason == reason and outcome.success == (reason == "")


@pytest.mark.parametrize(
    "part, relative, reason",
    [
        (1, I4, ""),
        (1, moved(dx=0.0009), ""),
        (1, moved(dx=0.002), "not_on_pegs"),
        (1, moved(dz=0.008), "not_on_pegs"),  # resting on the pegs' tops
        (2, moved(dy=0.004), ""),
        (2, moved(dy=0.008), "backrest_misplaced"),
        (2, moved(tilt_deg=10.0, about=(0.0, 0.032, 0.052)), "backrest_misplaced"),
    ],
)
def test_blocks_criteria(part, relative, reason):
    assert judge("build_blocks", part, relative).reason == reason


def trial(tmp_path, task_name: str, seed: int, method: str):
    cfg = SimConfig()
    task = TASKS[task_name]()
    cache = ConvexCache(tmp_path / "convex", cfg.decomposition)
    with TwinWorld([m for _, m in task.parts], cache, cfg, tmp_path / "urdf") as world:
        return run_trial(task, seed, method, METHODS[method], world, cfg, 256)


def test_the_oracle_inserts_the_plug_and_identity_does_not(tmp_path):
    for seed in range(3):
        assert trial(tmp_path, "insert_plug", seed, "oracle").success
        result = trial(tmp_path, "insert_plug", seed, "identity")
        assert not result.success and result.steps[0].reason in ("lateral_error", "not_inserted")


def test_the_oracle_brings_the_flower_in_along_its_leaning_stem(tmp_path):
    task = TASKS["insert_flower"]()
    axis = task.axis(1)
    assert axis[0] > 0.2 and np.isclose(np.linalg.norm(axis), 1.0)  # leaning towards +x
    assert np.array_equal(TASKS["insert_plug"]().axis(1), [0.0, 0.0, 1.0])
    assert trial(tmp_path, "insert_flower", 0, "oracle").success


def test_a_seed_gives_the_same_outcome_twice(tmp_path):
    first, second = (trial(tmp_path, "store_cans", 4, "oracle") for _ in range(2))
    assert [s.outcome for s in first.steps] == [s.outcome for s in second.steps]
    assert all(np.array_equal(a.target, b.target) for a, b in zip(first.steps, second.steps))
