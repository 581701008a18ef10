"""Metric tables in the paper's layout (DESIGN 6): a row per category, a row per macro
category, a row per source, and "All" (macro rows weighted by their sample counts; for
zero-shot tables the unweighted mean of the macro rows, which for a one-macro source such as
IKEA-Manual is the same step-weighted mean).

Categories of file sources are rows of their own, ``<category> (<source>)``, so real parts
never merge unnoticed into the procedural category of the same name."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

MACRO_LABELS = {"daily": "Daily Objects", "furniture": "Furniture", "fragment": "Fragments"}
#: Per-sample metrics averaged into a cell, and their column titles.
METRICS = {
    "rmse_t": "RMSE(T)",
    "scd": "SCD",
    "sr": "SR",
    "scd_r": "SCD(R)",
    "geodesic_deg": "Rot. err (deg)",
    "geodesic_deg_median": "Rot. err median",
    "symmetric_deg": "Sym. rot. err (deg)",
    "symmetric_deg_median": "Sym. rot. err median",
    "scd_shape": "SCD-shape",
    "parse_failure": "Parse fail.",
    "physics_sr": "Phys. SR",
    "checks_pass": "Checks pass",
}
#: Metrics shown in percent.
PERCENT_METRICS = ("sr", "parse_failure", "physics_sr", "checks_pass")
#: Metrics whose rows also carry the median over the row's steps (``<name>_median``).
MEDIAN_METRICS = ("geodesic_deg", "symmetric_deg")
Weighting = Literal["weighted", "unweighted"]
PROCEDURAL = "procedural"


@dataclass(frozen=True)
class SampleMetrics:
    """Per-sample values for one method on one split; ``success`` is SCD < threshold."""

    category: np.ndarray  # (B,) str
    macro: np.ndarray  # (B,) str
    values: dict[str, np.ndarray]  # metric name -> (B,), SR as 0/1 success
    source: np.ndarray | None = None  # (B,) str; None: all procedural

    @property
    def sources(self) -> np.ndarray:
        return np.full(len(self.category), PROCEDURAL) if self.source is None else np.asarray(self.source)

    @property
    def category_keys(self) -> np.ndarray:
        """(B,) the category row of each sample: the category, with ``(<source>)`` after it
        for file sources."""
        return np.array(
            [c if s == PROCEDURAL else f"{c} ({s})" for c, s in zip(self.category, self.sources)], dtype=object
        )


def _row(mask: np.ndarray, m: SampleMetrics) -> dict[str, float]:
    row = {name: float(np.mean(v[mask])) for name, v in m.values.items()}
    row |= _medians(mask, m)
    row["n"] = int(mask.sum())
    return row


def _medians(mask: np.ndarray, m: SampleMetrics) -> dict[str, float]:
    return {f"{name}_median": float(np.median(m.values[name][mask])) for name in MEDIAN_METRICS if name in m.values}


def table_rows(m: SampleMetrics, weighting: Weighting = "weighted") -> dict[str, dict[str, float]]:
    """``{"category/<c>": row, "macro/<m>": row, "source/<s>": row, "All": row}``; each row
    has every metric, the medians of :data:`MEDIAN_METRICS` and ``n``. Weighted "All" = macro
    rows weighted by their counts (= the sample mean); unweighted "All" = the plain mean of the
    macro rows (medians: over all the steps either way)."""
    rows: dict[str, dict[str, float]] = {}
    categories = m.category_keys
    for macro in [k for k in MACRO_LABELS if k in set(m.macro)]:
        for category in sorted(set(categories[m.macro == macro])):
            rows[f"category/{category}"] = _row(categories == category, m)
        rows[f"macro/{macro}"] = _row(m.macro == macro, m)
    for source in sorted(set(m.sources)):
        rows[f"source/{source}"] = _row(m.sources == source, m)
    if len(m.category) == 0:
        return rows
    macro_rows = [r for k, r in rows.items() if k.startswith("macro/")]
    total = sum(r["n"] for r in macro_rows)
    weights = [r["n"] / total if weighting == "weighted" else 1 / len(macro_rows) for r in macro_rows]
    rows["All"] = (
        {name: sum(w * r[name] for w, r in zip(weights, macro_rows)) for name in m.values}
        | _medians(np.ones(len(m.category), dtype=bool), m)
        | {"n": total}
    )
    return rows


def _label(key: str) -> str:
    kind, _, name = key.partition("/")
    if kind == "macro":
        return f"**{MACRO_LABELS[name]}**"
    if kind == "source":
        return f"*source: {name}*"
    return "**All**" if key == "All" else name


def _cell(metric: str, value: float) -> str:
    return f"{100 * value:.1f}%" if metric in PERCENT_METRICS else f"{value:.4f}"


def markdown_table(
    tables: dict[str, dict[str, dict[str, float]]], columns: tuple[str, ...] = ("rmse_t", "scd", "sr")
) -> str:
    """Methods side by side: ``tables[method][row_key][metric]`` -> a markdown table."""
    methods = list(tables)
    row_keys = list(next(iter(tables.values())))
    header = ["Category", "n"] + [f"{m} {METRICS[c]}" for m in methods for c in columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key in row_keys:
        n = tables[methods[0]][key]["n"]
        cells = [_cell(c, tables[m][key][c]) for m in methods for c in columns]
        lines.append("| " + " | ".join([_label(key), str(n), *cells]) + " |")
    return "\n".join(lines) + "\n"
