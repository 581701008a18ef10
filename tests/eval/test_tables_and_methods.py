"""Metric tables (hand-computed aggregation) and the training-free methods."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.config import PROJECT_ROOT, load_params
from assemlm.eval.methods import METHODS
from assemlm.eval.tables import SampleMetrics, markdown_table, table_rows
from assemlm.geometry.rotations import random_rotations
from assemlm.steps import StepBatch, sample_metrics


def three_category_metrics() -> SampleMetrics:
    # daily: cat a (2 samples), furniture: cat b (1) and c (1)
    return SampleMetrics(
        category=np.array(["a", "a", "b", "c"]),
        macro=np.array(["daily", "daily", "furniture", "furniture"]),
        values={"scd": np.array([0.0, 0.2, 0.4, 0.8]), "sr": np.array([1.0, 0.0, 0.0, 1.0])},
    )


def test_weighted_all_is_weighted_by_macro_counts():
    rows = table_rows(three_category_metrics(), "weighted")
    assert list(rows) == [
        "category/a",
        "macro/daily",
        "category/b",
        "category/c",
        "macro/furniture",
        "source/procedural",
        "All",
    ]
    assert rows["macro/daily"]["scd"] == pytest.approx(0.1)
    assert rows["macro/furniture"]["scd"] == pytest.approx(0.6)
    assert rows["All"]["scd"] == pytest.approx((0.1 * 2 + 0.6 * 2) / 4)
    assert rows["All"]["sr"] == pytest.approx(0.5) and rows["All"]["n"] == 4


def test_unweighted_all_averages_the_macro_rows():
    rows = table_rows(three_category_metrics(), "unweighted")
    assert rows["All"]["scd"] == pytest.approx((0.1 + 0.6) / 2)
    assert rows["All"]["sr"] == pytest.approx((0.5 + 0.5) / 2)


def test_zero_shot_all_of_one_macro_is_the_step_weighted_mean():
    """IKEA-Manual: one macro (furniture), categories of unequal size; All is the mean over
    steps (= the Furniture row), not the mean of the category rows."""
    m = SampleMetrics(
        category=np.array(["Chair", "Chair", "Chair", "Table"]),
        macro=np.array(["furniture"] * 4),
        values={"scd": np.array([0.0, 0.0, 0.3, 0.9])},
        source=np.array(["ikea_manual"] * 4),
    )
    rows = table_rows(m, "unweighted")
    assert rows["All"]["scd"] == pytest.approx(1.2 / 4) == rows["macro/furniture"]["scd"]
    assert rows["category/Chair (ikea_manual)"]["scd"] == pytest.approx(0.1)


def test_rotation_error_rows_carry_medians_over_their_steps():
    m = SampleMetrics(
        category=np.array(["a", "a", "a", "b"]),
        macro=np.array(["daily", "daily", "daily", "furniture"]),
        values={
            "geodesic_deg": np.array([10.0, 170.0, 20.0, 90.0]),
            "symmetric_deg": np.array([10.0, 10.0, 20.0, 0.0]),
        },
    )
    rows = table_rows(m, "unweighted")
    assert rows["category/a"]["geodesic_deg_median"] == 20.0 and rows["category/a"]["symmetric_deg_median"] == 10.0
    # All: the median over every step (not a mean of the macro rows' medians)
    assert rows["All"]["geodesic_deg_median"] == pytest.approx(55.0) and rows["All"]["symmetric_deg_median"] == 10.0
    assert rows["All"]["geodesic_deg"] == pytest.approx((200 / 3 + 90) / 2)
    assert "scd_median" not in table_rows(three_category_metrics())["All"]


def test_file_source_categories_do_not_merge_into_procedural_ones():
    m = SampleMetrics(
        category=np.array(["chair", "chair", "chair"]),
        macro=np.array(["furniture"] * 3),
        values={"scd": np.array([0.1, 0.2, 0.6])},
        source=np.array(["procedural", "procedural", "furniture_bench"]),
    )
    rows = table_rows(m)
    assert rows["category/chair"]["n"] == 2 and rows["category/chair"]["scd"] == pytest.approx(0.15)
    assert rows["category/chair (furniture_bench)"]["scd"] == pytest.approx(0.6)
    assert rows["source/furniture_bench"]["n"] == 1 and rows["source/procedural"]["n"] == 2
    assert "| *source: furniture_bench* | 1 |" in markdown_table({"m": rows}, columns=("scd",))


def test_markdown_puts_methods_side_by_side():
    rows = table_rows(three_category_metrics())
    text = markdown_table({"m1": rows, "m2": rows}, columns=("scd", "sr"))
    assert text.splitlines()[0] == "| Category | n | m1 SCD | m1 SR | m2 SCD | m2 SR |"
    assert "| **Daily Objects** | 2 | 0.1000 | 50.0% | 0.1000 | 50.0% |" in text
    assert "| **All** | 4 |" in text


def random_batch(b: int = 16, n: int = 64, seed: int = 0) -> StepBatch:
    rng = np.random.default_rng(seed)
    return StepBatch(
        fixed_cloud=rng.uniform(-0.5, 0.5, (b, n, 3)),
        moving_cloud=rng.uniform(-0.3, 0.3, (b, n, 3)),
        label_R=random_rotations(rng, b),
        label_t=rng.uniform(-0.5, 0.5, (b, 3)),
    )


def test_identity_metrics_match_hand_computation(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch = random_batch()
    R_hat, t_hat = METHODS["identity"].predict(batch, params, tmp_path)
    values = sample_metrics(batch, R_hat, t_hat, threshold=0.02)
    np.testing.assert_allclose(values["rmse_t"], np.linalg.norm(batch.label_t, axis=1) / np.sqrt(3))
    assert values["sr"].mean() < 0.2


def test_oracle_quantized_is_the_quantization_floor(tmp_path):
    params = load_params(PROJECT_ROOT / "params.yaml")
    batch = random_batch(b=64)
    R_hat, t_hat = METHODS["oracle-quantized"].predict(batch, params, tmp_path)
    values = sample_metrics(batch, R_hat, t_hat, threshold=0.02)
    assert values["sr"].mean() == 1.0
    assert values["rmse_t"].max() <= 0.005 + 1e-12
    assert values["geodesic_deg"].max() < 2.0


def test_the_mirror_floor_hides_what_a_mirror_symmetry_hides(tmp_path):
    """A fixed cloud symmetric under the reflection across its own z = 0 plane only (rotated
    into each step's frame): symmetry-floor returns the label, mirror-symmetry-floor removes
    the offset's component along the mirror's normal."""
    params = load_params(PROJECT_ROOT / "params.yaml")
    rng = np.random.default_rng(7)
    half = rng.normal(size=(40, 3)) * [0.5, 0.3, 0.2] + [0.0, 0.0, 0.3]
    cloud = np.concatenate([half, half * [1.0, 1.0, -1.0]])
    frames = random_rotations(rng, 4)
    batch = StepBatch(
        fixed_cloud=np.einsum("nj,bij->bni", cloud, frames),
        moving_cloud=rng.normal(size=(4, 30, 3)) * 0.05,
        label_R=random_rotations(rng, 4),
        label_t=rng.uniform(-0.5, 0.5, (4, 3)),
    )
    for name, hidden in (("symmetry-floor", 0.0), ("mirror-symmetry-floor", 1.0)):
        R_hat, t_hat = METHODS[name].predict(batch, params, tmp_path)
        np.testing.assert_array_equal(R_hat, batch.label_R)
        normal = frames[:, :, 2]  # the mirror's normal in each step's frame
        c_m = batch.moving_cloud.mean(axis=1)
        v = np.einsum("bij,bj->bi", batch.label_R, c_m) + batch.label_t - batch.fixed_cloud.mean(axis=1)
        along = np.sum(v * normal, axis=1, keepdims=True) * normal
        np.testing.assert_allclose(t_hat, batch.label_t - hidden * along, atol=1e-9)
