"""The ``twin`` stage (DESIGN 9): every method of ``sim.twin.methods`` on every task of
``sim.tasks`` over seeds ``0 .. sim.trials - 1``, with k/n tables beside the paper's figures.

Every trial is recorded in the log schema of DESIGN 8 under ``real_logs/sim/`` (:mod:`.record`).
Each finished trial is one JSON line of ``reports/sim/trials.jsonl`` (written and flushed as it
ends), after a first line holding the fingerprint of the settings that decide outcomes; a run
that is killed resumes with its finished trials kept, and a run with other settings starts
over. Outputs: ``trials.jsonl``, ``tables.json`` and ``tables.md`` (k/n per task and method,
Store Cans cumulative per step, the paper's figures labelled as the paper's, wall time), per
task a strip of frames of one success and one failure and a GIF (:mod:`.pictures`), and the
stage's metrics. Decompositions are cached under ``data/twin/convex``.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from assemlm.config import TWIN_SETTINGS, Params, TwinConfig, params_hash
from assemlm.fileio import file_sha256, write_json_atomic, write_text_atomic
from assemlm.log import tqdm_disable
from assemlm.model.pretrained import WEIGHTS_FILE
from assemlm.sim.convex import ConvexCache
from assemlm.twin.methods import build_method, model_dirs
from assemlm.twin.pictures import task_pictures
from assemlm.twin.prompts import task_prompts
from assemlm.twin.record import Recorder, trial_log_path
from assemlm.twin.tables import markdown, success_tables, wall_times
from assemlm.twin.tasks import TASKS
from assemlm.twin.trial import TrialResult, run_trial
from assemlm.twin.world import TwinWorld

REPORT_DIR = "reports/sim"
CACHE_DIR = "data/twin/convex"
URDF_DIR = "data/twin"
TRIALS_FILE = "trials.jsonl"
#: What a trial's outcome depends on (the fingerprint of the finished trials): not how many
#: seeds, tasks or methods are run.
OUTCOME_SETTINGS = (
    *(k for k in TWIN_SETTINGS if k not in ("sim.trials", "sim.tasks", "sim.twin")),
    *(f"sim.twin.{name}" for name in TwinConfig.model_fields if name != "methods"),
)


# ----------------------------------------------------------------------------- trials
def model_id(method: str, workdir: Path, tasks: list[str]) -> str:
    """sha256 (16 hex digits) of the weights a model method reads ("" for a method without a
    model)."""
    dirs = sorted(set(model_dirs(method, workdir, tasks).values()))
    if not dirs:
        return ""
    if len(dirs) == 1:
        return file_sha256(dirs[0] / WEIGHTS_FILE)[:16]
    return hashlib.sha256("".join(file_sha256(d / WEIGHTS_FILE) for d in dirs).encode()).hexdigest()[:16]


#: The code a trial's outcome depends on (the stage's code deps), as package folders.
OUTCOME_CODE = ("twin", "sim", "geometry", "assets/procedural", "bench")


def code_hash() -> str:
    """sha256 (16 hex digits) of the ``.py`` files of :data:`OUTCOME_CODE`: changed code starts
    the trials over, as changed settings do."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for folder in OUTCOME_CODE:
        for path in sorted((package / folder).rglob("*.py")):
            digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def trial_row(result: TrialResult, seconds: float, record_s: float) -> dict[str, Any]:
    """A finished trial; ``seconds`` its wall time, split into the method's (``inference_s``),
    the recorder's (``record_s``) and the rest (``sim_s``: scenes, simulation, IK)."""
    return {
        "task": result.task,
        "method": result.method,
        "seed": result.seed,
        "success": result.success,
        # a trial stops at its first failed step: the successes are the steps done
        "steps_done": sum(s.success for s in result.steps),
        "steps": len(result.expected_steps),
        "outcomes": [
            {"part": s.part, "success": s.success, "reason": s.reason, "errors": s.outcome.errors} for s in result.steps
        ],
        "wall_s": round(seconds, 3),
        "inference_s": round(result.inference_s, 3),
        "record_s": round(record_s, 3),
        "sim_s": round(seconds - result.inference_s - record_s, 3),
    }


def read_finished(path: Path, fingerprint: str) -> list[dict[str, Any]]:
    """The finished trials of ``path`` when it was written under ``fingerprint``, else none
    (the file is then started over). A last line cut off by a kill is dropped."""
    if not path.is_file():
        return []
    lines = path.read_text().splitlines()
    try:
        header = json.loads(lines[0]) if lines else {}
    except json.JSONDecodeError:
        header = {}
    if header.get("fingerprint") != fingerprint:
        return []
    rows = []
    for line in lines[1:]:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # the trial being written when the run was killed
    return rows


def _open_log(path: Path, fingerprint: str, rows: list[dict[str, Any]]):
    """``path`` rewritten with the header and the kept ``rows``, open for appending."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, "".join(json.dumps(r) + "\n" for r in [{"fingerprint": fingerprint}, *rows]))
    return path.open("a")


def run_trials(
    params: Params, workdir: Path, tasks: dict | None = None, methods: dict | None = None, prompts: dict | None = None
) -> list[dict[str, Any]]:
    """Every (task, method, seed) trial, resuming from ``trials.jsonl``; rows in that order.
    ``tasks``, ``methods`` and the tasks' ``prompts`` by name: built from the settings when not
    given."""
    cfg = params.sim
    tasks = tasks or {name: TASKS[name]() for name in cfg.tasks}
    methods = methods or {name: build_method(name, workdir, cfg.tasks) for name in cfg.twin.methods}
    prompts = prompts or {name: task_prompts(task, params) for name, task in tasks.items()}
    models = {name: model_id(name, workdir, cfg.tasks) for name in methods}
    fingerprint = f"{params_hash(params, OUTCOME_SETTINGS)}-{code_hash()}"
    path = workdir / REPORT_DIR / TRIALS_FILE
    # a trial of a model method is kept only if that model's weights are the same
    done = {
        (r["task"], r["method"], r["seed"]): r
        for r in read_finished(path, fingerprint)
        if r["method"] in models and r.get("model") == models[r["method"]]
    }
    wanted = [(t, m, s) for t in cfg.tasks for m in cfg.twin.methods for s in range(cfg.trials)]
    kept = [done[k] for k in wanted if k in done]
    cache = ConvexCache(workdir / CACHE_DIR, cfg.decomposition)
    bar = tqdm(total=len(wanted), initial=len(kept), desc="twin", unit="trial", file=sys.stderr, disable=tqdm_disable())
    with _open_log(path, fingerprint, kept) as log:
        for task_name, method, seed in wanted:
            if (task_name, method, seed) in done:
                continue
            task = tasks[task_name]
            start = time.perf_counter()
            log_path = trial_log_path(workdir, task_name, method, seed)
            with (
                TwinWorld([m for _, m in task.parts], cache, cfg, workdir / URDF_DIR) as world,
                Recorder(log_path, world, task, cfg.time_step_s, models[method]) as recorder,
            ):
                result = run_trial(
                    task, seed, method, methods[method], world, cfg, params.bench.points, recorder, prompts[task_name]
                )
            row = trial_row(result, time.perf_counter() - start, recorder.seconds)
            row |= {"log": str(log_path.relative_to(workdir)), "model": models[method]}
            log.write(json.dumps(row) + "\n")
            log.flush()
            os.fsync(log.fileno())
            done[(task_name, method, seed)] = row
            bar.update(1)
    bar.close()
    return [done[k] for k in wanted]


TITLE = "The real tasks on the simulated Rizon 4s"


def tables(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """:func:`.tables.success_tables` and the wall times."""
    return success_tables(rows) | {"wall_s": wall_times(rows)}


def run_stage(params: Params, workdir: Path) -> dict[str, Any]:
    """DVC stage entry: run (or resume) the trials, write the tables, return k/n as metrics."""
    tasks = {name: TASKS[name]() for name in params.sim.tasks}
    methods = {name: build_method(name, workdir, params.sim.tasks) for name in params.sim.twin.methods}
    prompts = {name: task_prompts(task, params) for name, task in tasks.items()}
    rows = run_trials(params, workdir, tasks, methods, prompts)
    table = tables(rows)
    report_dir = workdir / REPORT_DIR
    cache = ConvexCache(workdir / CACHE_DIR, params.sim.decomposition)
    for name, task in tasks.items():
        task_pictures(
            task,
            [r for r in rows if r["task"] == name],
            methods,
            prompts[name],
            params.sim,
            params.bench.points,
            cache,
            workdir / URDF_DIR,
            report_dir,
        )
    write_json_atomic(report_dir / "tables.json", table)
    text = markdown(table, list(params.sim.tasks), TITLE)
    write_text_atomic(report_dir / "tables.md", text)
    print(text)
    from assemlm.sim.report import log_artifacts

    log_artifacts(report_dir)
    return {
        method: {task: {"successes": k, "trials": n, "rate": k / n} for task, (k, n) in per_task.items()}
        for method, per_task in table["success"].items()
    }
