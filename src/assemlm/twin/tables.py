"""Success tables of the real tasks (DESIGN 9) from trial rows, the one layout the twin and the
replay of recordings share: k/n per task and method, Store Cans cumulative per step, failure
reasons, beside the paper's real-robot figures (labelled as the paper's).

A row: ``{"task", "method", "seed", "success", "steps_done", "steps", "outcomes": [{"success",
"reason", ...} per step tried]}``, and ``"wall_s"`` where the trial's wall time is known.
"""

from __future__ import annotations

from typing import Any

#: The paper's real-robot results (30 trials each; DESIGN 9), for the tables' comparison.
PAPER = {
    "AssemLM (paper)": {"insert_plug": 13, "store_cans": 19, "insert_flower": 20, "build_blocks": 9},
    "TwoByTwo (paper)": {"insert_plug": 6, "store_cans": 0, "insert_flower": 19, "build_blocks": 4},
}
PAPER_CANS_CUMULATIVE = {"AssemLM (paper)": (25, 23, 20, 19)}
PAPER_TRIALS = 30


def success_tables(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``{"success": {method: {task: [k, n]}}, "cumulative": {method: {task: [k per step]}},
    "reasons": {method: {task: {reason: count}}}}`` (a trial's first failed step's reason)."""
    out: dict[str, Any] = {"success": {}, "cumulative": {}, "reasons": {}}
    for row in rows:
        m, t = row["method"], row["task"]
        k, n = out["success"].setdefault(m, {}).get(t, [0, 0])
        out["success"][m][t] = [k + int(row["success"]), n + 1]
        cumulative = out["cumulative"].setdefault(m, {}).setdefault(t, [0] * row["steps"])
        for i in range(row["steps_done"]):
            cumulative[i] += 1
        failed = [o["reason"] for o in row["outcomes"] if not o["success"]]
        if failed:
            reasons = out["reasons"].setdefault(m, {}).setdefault(t, {})
            reasons[failed[0]] = reasons.get(failed[0], 0) + 1
    return out


def wall_times(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """``{method: {task: seconds}}``: the rows' wall times summed."""
    out: dict[str, dict[str, float]] = {}
    for row in rows:
        per_task = out.setdefault(row["method"], {})
        per_task[row["task"]] = round(per_task.get(row["task"], 0.0) + row["wall_s"], 2)
    return out


def markdown(table: dict[str, Any], task_names: list[str], title: str) -> str:
    """The tables as markdown; a wall time column where ``table`` has ``"wall_s"``."""
    trials = sorted({n for per_task in table["success"].values() for _, n in per_task.values()})
    counted = f"{trials[0]} seeds" if len(trials) == 1 else "trials"
    wall = "wall_s" in table
    lines = [
        f"# {title}",
        "",
        f"Successes out of {counted} per task; the paper's real-robot figures (out of {PAPER_TRIALS}) "
        f"are the paper's, not measured here.",
        "",
        "| Method | " + " | ".join(task_names) + (" | wall time (s) |" if wall else " |"),
        "|---" * (len(task_names) + 1 + wall) + "|",
    ]
    for method, per_task in table["success"].items():
        cells = [f"{per_task[t][0]}/{per_task[t][1]}" if t in per_task else "" for t in task_names]
        seconds = f" {sum(table['wall_s'][method].values()):.0f} |" if wall else ""
        lines.append(f"| {method} | " + " | ".join(cells) + " |" + seconds)
    for name, figures in PAPER.items():
        lines.append(
            f"| {name} | " + " | ".join(f"{figures[t]}/{PAPER_TRIALS}" for t in task_names) + (" | |" if wall else " |")
        )
    if "store_cans" in task_names:
        lines += [
            "",
            "## Store Cans: trials with at least k cans stored",
            "",
            "| Method | 1 | 2 | 3 | 4 |",
            "|---|---|---|---|---|",
        ]
        for method, per_task in table["cumulative"].items():
            lines.append(f"| {method} | " + " | ".join(str(c) for c in per_task.get("store_cans", [])) + " |")
        for name, figures in PAPER_CANS_CUMULATIVE.items():
            lines.append(f"| {name} | " + " | ".join(str(c) for c in figures) + " |")
    lines += ["", "## Failure reasons (a trial's first failed step)", ""]
    for method, per_task in table["reasons"].items():
        for task, reasons in per_task.items():
            lines.append(f"- {method}, {task}: " + ", ".join(f"{r} {c}" for r, c in sorted(reasons.items())))
    return "\n".join(lines) + "\n"
