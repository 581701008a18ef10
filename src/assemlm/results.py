"""``docs/results.md``: the results page, generated from the committed stage metrics
(``metrics/*.json``, written by ``dvc repro``) and the released models' ``release.json``
files, never edited by hand (``assemlm results``; ``--check`` compares, as CI does).

Sections: the evaluation (every method, per split, "All" rows), the physical verification,
the twin's real tasks, the replayed recordings, and the released models with their cards.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from assemlm.fileio import read_json_object

RESULTS_FILE = "docs/results.md"
METRICS_DIR = "metrics"
RELEASED_DIR = "models/released"
PIPELINE_RELEASE_DIR = "models/release"
TASKS = ("insert_plug", "store_cans", "insert_flower", "build_blocks")


def read_metrics(root: Path, stage: str) -> dict[str, Any]:
    """``metrics/<stage>.json`` under ``root``; a missing or unreadable file names itself."""
    return read_json_object(
        root / METRICS_DIR / f"{stage}.json", "metrics file", f"no metrics (run `dvc repro {stage}`)"
    )


def _num(value: Any, digits: int = 4) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _pct(value: Any) -> str:
    return "—" if value is None else f"{100 * value:.1f}%"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header), *("| " + " | ".join(r) + " |" for r in rows)]


def _splits(by_method: dict[str, dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(split for splits in by_method.values() for split in splits))


def eval_section(metrics: dict[str, dict[str, Any]]) -> list[str]:
    """Per split: every method's "All" row (DESIGN 6 metrics, rotation errors in degrees)."""
    lines = ["## Evaluation (`metrics/eval.json`)", ""]
    header = ["Method", "n", "RMSE(T)", "SCD", "SR", "Rot. err. median (°)", "Sym. rot. err. median (°)"]
    for split in _splits(metrics):
        rows = []
        for method, splits in metrics.items():
            if split in splits:
                r = splits[split]["All"]
                rows.append(
                    [
                        method,
                        str(r["n"]),
                        _num(r["rmse_t"]),
                        _num(r["scd"]),
                        _pct(r["sr"]),
                        _num(r.get("geodesic_deg_median"), 1),
                        _num(r.get("symmetric_deg_median"), 1),
                    ]
                )
        lines += [f"### {split}", "", *_table(header, rows), ""]
    return lines


def verify_section(metrics: dict[str, dict[str, Any]]) -> list[str]:
    """Per split: geometric SR, physically valid SR, the checks alone and failure counts."""
    lines = ["## Physical verification (`metrics/verify.json`)", ""]
    for split in _splits(metrics):
        reasons = list(dict.fromkeys(k for s in metrics.values() if split in s for k in s[split]["failures"]))
        rows = []
        for method, splits in metrics.items():
            if split in splits:
                r, failures = splits[split]["All"], splits[split]["failures"]
                rows.append(
                    [
                        method,
                        str(r["n"]),
                        _pct(r["sr"]),
                        _pct(r["physics_sr"]),
                        _pct(r["checks_pass"]),
                        *(str(failures.get(k, 0)) for k in reasons),
                    ]
                )
        lines += [f"### {split}", "", *_table(["Method", "n", "SR", "Phys. SR", "Checks pass", *reasons], rows), ""]
    return lines


def twin_section(metrics: dict[str, dict[str, Any]]) -> list[str]:
    """Successes / trials per real task and method on the simulated Rizon 4s."""
    tasks = [t for t in TASKS if any(t in m for m in metrics.values())]
    rows = [
        [method, *(f"{m[t]['successes']}/{m[t]['trials']}" if t in m else "—" for t in tasks)]
        for method, m in metrics.items()
    ]
    return ["## Real tasks on the simulated Rizon 4s (`metrics/twin.json`)", "", *_table(["Method", *tasks], rows), ""]


def replay_section(metrics: dict[str, Any]) -> list[str]:
    """The recordings replayed, and ``logs.reinfer_model`` re-inferred on each recording's logged
    inputs against the pose the recorded method logged."""
    counts = ", ".join(
        f"{k.replace('_', ' ')} {metrics[k]}"
        for k in ("recordings", "episodes", "damaged", "kinematics_mismatch", "not_replayed")
        if k in metrics
    )
    rows = [
        [method, str(r["steps"]), _num(r["mean_rmse_t"]), _num(r["max_rotation_deg"], 1)]
        for method, r in metrics.get("reinference", {}).items()
    ]
    header = ["Recorded method", "Steps", "Re-inferred vs logged: mean RMSE(T)", "max rotation (°)"]
    return [
        "## Replayed recordings (`metrics/replay.json`)",
        "",
        counts + "; the re-inference model (`logs.reinfer_model`) "
        "on each recording's logged inputs against the pose the recorded method logged:",
        "",
        *_table(header, rows),
        "",
    ]


def released_section(root: Path, pipeline: dict[str, dict[str, Any]]) -> list[str]:
    """The models this profile's ``release`` stage wrote, and those kept in git, with their cards."""
    rows = [
        [
            f"`{PIPELINE_RELEASE_DIR}/{name}` ([card](../{PIPELINE_RELEASE_DIR}/{name}/README.md), after `dvc repro`)",
            r["profile"],
            str(r["test"]["n"]),
            _num(r["test"]["rmse_t"]),
            _num(r["test"]["scd"]),
            _pct(r["test"]["sr"]),
        ]
        for name, r in pipeline.items()
    ]
    for path in sorted((root / RELEASED_DIR).glob("*/release.json")):
        r = read_json_object(path, "release record", "no such file")
        test = r["test"]
        rows.append(
            [
                f"`{RELEASED_DIR}/{r['name']}` ([card](../{RELEASED_DIR}/README.md))",
                r["profile"],
                str(r["data"]["test_steps"]),
                _num(test["rmse_t"]),
                _num(test["scd"]),
                _pct(test["sr"]),
            ]
        )
    header = ["Model", "Profile", "Test steps", "RMSE(T)", "SCD", "SR"]
    return ["## Released models", "", *_table(header, rows), ""]


def results_markdown(root: Path) -> str:
    """The page for the workspace at ``root`` (its links are relative to ``docs/``)."""
    release = read_metrics(root, "release")
    profile = next(iter(release.values()))["profile"] if release else "?"
    lines = [
        "# Results",
        "",
        f"Generated by `assemlm results` from `metrics/*.json` (the `{profile}` profile's `dvc repro`) and "
        f"`{RELEASED_DIR}/*/release.json`; do not edit. SR: SCD below the success threshold; rotation errors "
        "are medians over the steps (the symmetric one against the nearest rotation the moving part's "
        "self-symmetries allow).",
        "",
        *eval_section(read_metrics(root, "eval")),
        *verify_section(read_metrics(root, "verify")),
        *twin_section(read_metrics(root, "twin")),
        *replay_section(read_metrics(root, "replay")),
        *released_section(root, release),
    ]
    return "\n".join(lines)


def write_results(root: Path, check: bool = False) -> tuple[bool, Path]:
    """Write ``docs/results.md`` (or with ``check`` only compare): ``(up to date, path)``."""
    path = root / RESULTS_FILE
    text = results_markdown(root)
    if check:
        return path.is_file() and path.read_text() == text, path
    path.write_text(text)
    return True, path
