"""Metric tables in the paper's layout (DESIGN 6): a row per category, a row per macro
category, and "All" (macro rows weighted by their sample counts; unweighted over categories
for zero-shot tables)."""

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
    "scd_shape": "SCD-shape",
    "parse_failure": "Parse fail.",
}
#: Metrics shown in percent.
PERCENT_METRICS = ("sr", "parse_failure")
Weighting = Literal["weighted", "unweighted"]


@dataclass(frozen=True)
class SampleMetrics:
    """Per-sample values for one method on one split; ``success`` is SCD < threshold."""

    category: np.ndarray  # (B,) str
    macro: np.ndarray  # (B,) str
    values: dict[str, np.ndarray]  # metric name -> (B,), SR as 0/1 success


def _row(mask: np.ndarray, m: SampleMetrics) -> dict[str, float]:
    row = {name: float(np.mean(v[mask])) for name, v in m.values.items()}
    row["n"] = int(mask.sum())
    return row


def table_rows(m: SampleMetrics, weighting: Weighting = "weighted") -> dict[str, dict[str, float]]:
    """``{"category/<c>": row, "macro/<m>": row, "All": row}``; each row has every metric
    and ``n``. Weighted "All" = macro rows weighted by their counts (= the sample mean);
    unweighted "All" = the plain mean of the category rows."""
    rows: dict[str, dict[str, float]] = {}
    for macro in [k for k in MACRO_LABELS if k in set(m.macro)]:
        for category in sorted(set(m.category[m.macro == macro])):
            rows[f"category/{category}"] = _row(m.category == category, m)
        rows[f"macro/{macro}"] = _row(m.macro == macro, m)
    if len(m.category) == 0:
        return rows
    if weighting == "weighted":
        macro_rows = [r for k, r in rows.items() if k.startswith("macro/")]
        total = sum(r["n"] for r in macro_rows)
        rows["All"] = {
            name: sum(r[name] * r["n"] for r in macro_rows) / total for name in m.values
        } | {"n": total}
    else:
        cat_rows = [r for k, r in rows.items() if k.startswith("category/")]
        rows["All"] = {name: float(np.mean([r[name] for r in cat_rows])) for name in m.values} | {
            "n": sum(r["n"] for r in cat_rows)
        }
    return rows


def _label(key: str) -> str:
    kind, _, name = key.partition("/")
    if kind == "macro":
        return f"**{MACRO_LABELS[name]}**"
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
