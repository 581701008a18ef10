"""Checking steps in pybullet, spread over processes (:func:`run_checks`). Kept apart from
:mod:`assemlm.sim.verify` so that pool workers import pybullet and the asset store only, not
the evaluation's models."""

from __future__ import annotations

import itertools
import multiprocessing
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from assemlm.assets.store import object_dir, read_object
from assemlm.config import SimConfig
from assemlm.log import tqdm_disable
from assemlm.sim.checks import Tolerances, check_placement
from assemlm.sim.convex import ConvexCache
from assemlm.sim.scene import StepScene, object_scale


@dataclass(frozen=True)
class Placement:
    """One method's placement of a step's moving part: the canonical motion ``P -> P @ Q.T + c``."""

    method: str
    Q: np.ndarray
    c: np.ndarray
    geometric_success: bool


@dataclass
class StepJob:
    """A step to verify: where its parts are and every placement to check."""

    split: str
    sample_id: str
    source: str
    object_id: str
    category: str
    macro_category: str
    moving_part: int
    fixed_parts: list[int]
    fixed_part_names: list[str]
    placements: list[Placement] = field(default_factory=list)


def verify_object(jobs: list[StepJob], cfg: SimConfig, asset_dir: Path, cache_dir: Path) -> list[dict[str, Any]]:
    """Check every placement of the steps of one object; one result row per placement."""
    record, meshes = read_object(object_dir(asset_dir, jobs[0].source, jobs[0].object_id))
    scale = object_scale(record.scale_m, cfg)
    tol = Tolerances.for_object(cfg, scale, jobs[0].macro_category)
    cache = ConvexCache(cache_dir, cfg.decomposition)
    rows = []
    for job in jobs:
        start, decomposing = time.perf_counter(), cache.seconds
        with StepScene([meshes[i] for i in job.fixed_parts], meshes[job.moving_part], cache, scale, cfg) as scene:
            built = time.perf_counter()
            for placement in job.placements:
                rows.append(result_row(job, placement, check_placement(scene, placement.Q, placement.c, tol), scale))
        checking = time.perf_counter() - built
        for row in rows[-len(job.placements) :]:
            row["seconds"] = checking / len(job.placements)
            row["build_s"] = built - start - (cache.seconds - decomposing)
            row["decomposition_s"] = cache.seconds - decomposing
    return rows


def result_row(job: StepJob, placement: Placement, result, scale_m: float) -> dict[str, Any]:
    names = job.fixed_part_names
    return {
        "split": job.split,
        "sample_id": job.sample_id,
        "method": placement.method,
        "source": job.source,
        "object_id": job.object_id,
        "category": job.category,
        "macro_category": job.macro_category,
        "scale_m": scale_m,
        "geometric_success": placement.geometric_success,
        **{k: v for k, v in result.to_dict().items() if k not in ("jammed_against", "reasons")},
        "jammed_against": ", ".join(names[i] if i < len(names) else str(i) for i in result.jammed_against),
        "reasons": " ".join(result.reasons),
        "physically_valid": placement.geometric_success and result.passed,
    }


def _verify_group(args) -> list[dict[str, Any]]:
    return verify_object(*args)


class WorkerDied(RuntimeError):
    """A verification worker process ended abruptly (a crash inside pybullet)."""


def _task_name(task) -> str:
    job = task[0][0]
    return f"{job.source}/{job.object_id}"


def _pooled_rows(tasks: list, workers: int) -> Iterator[tuple[Any, list[dict[str, Any]]]]:
    """``(task, rows)`` as tasks finish, from ``workers`` spawned processes with one task per
    worker in flight, so that a worker that dies raises :class:`WorkerDied` naming the objects
    it may have been checking (a ``multiprocessing.Pool`` replaces a dead worker, loses its
    task and waits for it forever)."""
    queued = iter(tasks)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        running = {pool.submit(_verify_group, task): task for task in itertools.islice(queued, workers)}
        while running:
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                task = running.pop(future)
                try:
                    rows = future.result()
                except BrokenProcessPool:
                    names = ", ".join(sorted({_task_name(t) for t in (task, *running.values())}))
                    raise WorkerDied(
                        f"a verify worker process died (a crash inside pybullet?) while checking one of: {names}"
                    ) from None
                yield task, rows
                if (following := next(queued, None)) is not None:
                    running[pool.submit(_verify_group, following)] = following


def run_checks(jobs: list[StepJob], cfg: SimConfig, asset_dir: Path, cache_dir: Path) -> list[dict[str, Any]]:
    """Every job's rows, steps spread over ``sim.workers`` processes; rows in job order.

    One process checks an object's steps together (its meshes read once). A pool takes one
    step per task: objects differ in cost thirtyfold (the tiny run's threaded FurnitureBench
    chair 13 s, an IKEA-Manual chair 0.4 s), and whole objects leave one worker finishing the
    dearest while the other waits; reading an object again costs milliseconds."""
    pooled = cfg.workers > 1 and len(jobs) > 1
    if pooled:
        chunks = [[job] for job in jobs]
    else:
        groups: dict[tuple[str, str], list[StepJob]] = defaultdict(list)
        for job in jobs:
            groups[(job.source, job.object_id)].append(job)
        chunks = list(groups.values())
    tasks = [(chunk, cfg, asset_dir, cache_dir) for chunk in chunks]
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc="verify", unit="step", file=sys.stderr, disable=tqdm_disable())
    if pooled:
        results = _pooled_rows(tasks, min(cfg.workers, len(tasks)))
    else:
        results = ((task, _verify_group(task)) for task in tasks)
    for task, result in results:
        rows += result
        bar.update(len(task[0]))
    bar.close()
    order = {(j.split, j.sample_id): k for k, j in enumerate(jobs)}
    return sorted(rows, key=lambda r: order[(r["split"], r["sample_id"])])
