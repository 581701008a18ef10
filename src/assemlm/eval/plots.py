"""Evaluation plots: per-category bars of RMSE(T) and SCD per method (as in the paper's
ablation figure), their data as CSVs for ``dvc plots show``, and prediction pictures.

Written into ``reports/plots/`` (outside the stage's cached ``reports/eval`` output, so DVC
can treat them as uncached plots):

- ``<metric>/<split>-<method>.csv``: ``category,<metric>`` rows (categories, macro rows,
  All); ``dvc.yaml``'s top-level ``plots`` draws each metric folder as one bar chart, a
  series per file;
- ``<split>-<metric>.png``: the same as grouped horizontal bars, one colour per method;
- ``<split>-predictions.png``: a fixed sample of steps (rows) by method (columns): the fixed
  cloud grey, the moving part placed by the label green, by the prediction red.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from assemlm.eval.tables import MACRO_LABELS, METRICS
from assemlm.fileio import temporary_sibling, write_text_atomic

PLOTS_DIR = "reports/plots"
#: Metrics drawn per category.
BAR_METRICS = ("rmse_t", "scd")
#: Steps in the prediction picture.
PREDICTION_SAMPLES = 6
COLOURS = {"fixed": "#9e9e9e", "label": "#2ca02c", "prediction": "#d62728"}


def row_label(key: str) -> str:
    """``category/chair`` -> ``chair``; ``macro/daily`` -> ``Daily Objects``; ``All``."""
    kind, _, name = key.partition("/")
    if kind == "macro":
        return MACRO_LABELS.get(name, name)
    return name or key


def category_values(rows: dict[str, dict[str, float]], metric: str) -> list[tuple[str, float]]:
    """(label, value) of every category row, then the macro rows, then All, in table order."""
    ordered = [k for k in rows if k.startswith("category/")] + [k for k in rows if k.startswith("macro/")]
    ordered += [k for k in rows if k == "All"]
    return [(row_label(k), float(rows[k][metric])) for k in ordered]


def write_plot_csvs(tables: dict[str, dict[str, Any]], plots_dir: Path) -> list[Path]:
    """One ``category,<metric>`` CSV per metric, split and method; returns the paths."""
    written = []
    for metric in BAR_METRICS:
        for split, by_method in tables.items():
            for method, rows in by_method.items():
                out = io.StringIO()
                writer = csv.writer(out, lineterminator="\n")
                writer.writerow(["category", metric])
                writer.writerows(category_values(rows, metric))
                path = plots_dir / metric / f"{split}-{method}.csv"
                path.parent.mkdir(parents=True, exist_ok=True)
                write_text_atomic(path, out.getvalue())
                written.append(path)
    return written


def save_figure(fig: Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    FigureCanvasAgg(fig)
    fig.savefig(tmp, format="png", dpi=100)
    tmp.replace(path)


def method_colors(count: int) -> list[tuple[float, float, float, float]]:
    """``count`` distinct RGBA colours, one per method: tab10, or tab20 (up to 20) and then
    evenly spaced hues where more methods share one plot (the default cycle repeats after 10)."""
    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    if count <= 20:
        return [colormaps["tab20"](i) for i in range(count)]
    return [colormaps["hsv"](i / count) for i in range(count)]


def bar_figure(by_method: dict[str, dict[str, dict[str, float]]], metric: str, title: str) -> Figure:
    """Grouped horizontal bars: a group per category/macro/All row, a bar per method."""
    methods = list(by_method)
    labels = [label for label, _ in category_values(by_method[methods[0]], metric)]
    height = 0.8 / len(methods)
    fig = Figure(figsize=(8, 0.3 * len(labels) * max(1, len(methods) / 2) + 1.5), layout="constrained")
    ax = fig.add_subplot()
    y = np.arange(len(labels))
    for i, (method, color) in enumerate(zip(methods, method_colors(len(methods)))):
        values = dict(category_values(by_method[method], metric))
        ax.barh(y + i * height, [values.get(label, np.nan) for label in labels], height, label=method, color=color)
    ax.set_yticks(y + height * (len(methods) - 1) / 2, labels)
    ax.invert_yaxis()
    ax.set_xlabel(METRICS[metric])
    ax.set_title(title)
    fig.legend(loc="outside lower center", ncol=min(4, len(methods)), frameon=False)
    ax.grid(axis="x", alpha=0.3)
    return fig


def write_bar_pngs(tables: dict[str, dict[str, Any]], plots_dir: Path) -> list[Path]:
    written = []
    for split, by_method in tables.items():
        for metric in BAR_METRICS:
            path = plots_dir / f"{split}-{metric}.png"
            save_figure(bar_figure(by_method, metric, f"{METRICS[metric]} per category, {split} split"), path)
            written.append(path)
    return written


def prediction_sample(sample_ids: np.ndarray, count: int = PREDICTION_SAMPLES) -> np.ndarray:
    """Indices of ``count`` steps spread evenly over the sorted sample ids (the same steps
    for every method and run)."""
    order = np.argsort(sample_ids, kind="stable")
    picks = np.linspace(0, len(order) - 1, num=min(count, len(order))).round().astype(int)
    return order[np.unique(picks)]


def prediction_figure(
    fixed: np.ndarray,
    moving: np.ndarray,
    labels: tuple[np.ndarray, np.ndarray],
    predictions: dict[str, tuple[np.ndarray, np.ndarray]],
    sample_ids: list[str],
) -> Figure:
    """Rows: steps; columns: methods. ``fixed``/``moving`` ``(S, N, 3)`` as the model sees
    them; ``labels`` and each prediction ``(R (S, 3, 3), t (S, 3))``."""
    methods = list(predictions)
    rows, cols = len(sample_ids), len(methods)
    fig = Figure(figsize=(3.2 * cols, 3.0 * rows))
    R, t = labels
    for i, sample_id in enumerate(sample_ids):
        placed = moving[i] @ R[i].T + t[i]
        for j, method in enumerate(methods):
            R_hat, t_hat = predictions[method]
            guess = moving[i] @ R_hat[i].T + t_hat[i]
            ax = fig.add_subplot(rows, cols, i * cols + j + 1, projection="3d")
            for cloud, colour in (
                (fixed[i], COLOURS["fixed"]),
                (placed, COLOURS["label"]),
                (guess, COLOURS["prediction"]),
            ):
                ax.scatter(*cloud.T, s=1.5, c=colour, depthshade=False)
            every = np.concatenate([fixed[i], placed, guess])
            centre, half = every.mean(axis=0), np.abs(every - every.mean(axis=0)).max()
            for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
                setter(c - half, c + half)
            ax.set_axis_off()
            if i == 0:
                ax.set_title(method, fontsize=10)
            if j == 0:
                ax.text2D(0.0, 0.95, sample_id, transform=ax.transAxes, fontsize=7)
    fig.suptitle("fixed (grey), label (green), prediction (red)", fontsize=11)
    return fig


def write_prediction_png(path: Path, fixed, moving, labels, predictions, sample_ids) -> Path:
    save_figure(prediction_figure(fixed, moving, labels, predictions, sample_ids), path)
    return path
