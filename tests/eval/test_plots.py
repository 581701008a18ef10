"""Evaluation plots: row order and labels, the CSVs' exact content, the fixed prediction sample,
and figures that render."""

from __future__ import annotations

import csv

import numpy as np
from PIL import Image

from assemlm.eval import plots

ROWS = {
    "category/chair": {"rmse_t": 0.2, "scd": 0.3, "n": 2},
    "macro/furniture": {"rmse_t": 0.2, "scd": 0.3, "n": 2},
    "category/cup": {"rmse_t": 0.1, "scd": 0.05, "n": 1},
    "macro/daily": {"rmse_t": 0.1, "scd": 0.05, "n": 1},
    "All": {"rmse_t": 0.5 / 3, "scd": 0.65 / 3, "n": 3},
}


def test_category_values_order_and_labels():
    assert plots.category_values(ROWS, "scd") == [
        ("chair", 0.3),
        ("cup", 0.05),
        ("Furniture", 0.3),
        ("Daily Objects", 0.05),
        ("All", 0.65 / 3),
    ]


def test_csvs_and_pngs(tmp_path):
    tables = {"test": {"identity": ROWS, "oracle": {k: v | {"rmse_t": 0.0} for k, v in ROWS.items()}}}
    written = plots.write_plot_csvs(tables, tmp_path)
    assert sorted(p.relative_to(tmp_path).as_posix() for p in written) == [
        "rmse_t/test-identity.csv",
        "rmse_t/test-oracle.csv",
        "scd/test-identity.csv",
        "scd/test-oracle.csv",
    ]
    with open(tmp_path / "rmse_t/test-oracle.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["category"] for r in rows] == ["chair", "cup", "Furniture", "Daily Objects", "All"]
    assert {float(r["rmse_t"]) for r in rows} == {0.0}
    for png in plots.write_bar_pngs(tables, tmp_path):
        image = np.asarray(Image.open(png).convert("RGB"))
        assert image.shape[0] > 100 and len(np.unique(image.reshape(-1, 3), axis=0)) > 10


def test_every_method_gets_its_own_bar_colour():
    """The default colour cycle repeats after 10: with the default 11 methods two would share one."""
    for count in (3, 11, 20, 25):
        assert len(set(plots.method_colors(count))) == count
    figure = plots.bar_figure({f"m{i}": ROWS for i in range(11)}, "rmse_t", "t")
    colours = {tuple(bar.get_facecolor()) for bar in figure.axes[0].patches}
    assert len(colours) == 11


def test_prediction_sample_is_fixed_and_spread():
    ids = np.array([f"s/{i:03d}" for i in (5, 3, 9, 1, 7, 0, 2, 8, 6, 4)])
    picked = plots.prediction_sample(ids, 4)
    assert list(ids[picked]) == ["s/000", "s/003", "s/006", "s/009"]
    assert list(plots.prediction_sample(ids[::-1], 4)) != [] and len(plots.prediction_sample(ids[:2], 6)) == 2


def test_prediction_picture_renders(tmp_path):
    rng = np.random.default_rng(0)
    fixed, moving = rng.normal(size=(2, 50, 3)), rng.normal(size=(2, 30, 3))
    eye = np.broadcast_to(np.eye(3), (2, 3, 3))
    labels = (eye, np.zeros((2, 3)))
    path = plots.write_prediction_png(
        tmp_path / "p.png",
        fixed,
        moving,
        labels,
        {"identity": labels, "shifted": (eye, np.ones((2, 3)))},
        ["a/001", "b/002"],
    )
    image = np.asarray(Image.open(path).convert("RGB")).reshape(-1, 3)
    for colour in ("label", "prediction", "fixed"):
        rgb = np.array([int(plots.COLOURS[colour][i : i + 2], 16) for i in (1, 3, 5)])
        assert (np.abs(image.astype(int) - rgb).sum(axis=1) < 30).any(), colour
