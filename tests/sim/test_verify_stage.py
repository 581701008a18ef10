"""The ``verify`` stage on the small bench: evaluate writes every method's poses, verify checks
them in pybullet, the label passes, identity does not, a rerun repeats the numbers with the
decomposition cache warm, and the reports, plots and pictures are written."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time

import numpy as np
import psutil
import pyarrow.parquet as pq
import pytest
from PIL import Image

from assemlm.eval.evaluate import PREDICTIONS_FILE, evaluate
from assemlm.sim.convex import CACHE_DIR
from assemlm.sim.runner import WorkerDied, run_checks
from assemlm.sim.scene import canonical_placement
from assemlm.sim.verify import PLOTS_DIR, REPORT_DIR, RESULTS_FILE, run_stage, step_jobs
from tests.bench.small import small_params

METHODS = ["identity", "oracle-quantized"]


@pytest.fixture(scope="module")
def workdir(assets, bench, tmp_path_factory):
    ws = tmp_path_factory.mktemp("verify")
    (ws / "data").mkdir()
    (ws / "data" / "assets").symlink_to(assets)
    (ws / "data" / "bench").symlink_to(bench)
    evaluate(small_params(**{"eval.methods": METHODS}), bench, ws / "reports" / "eval", workdir=ws)
    return ws


def params(**extra):
    return small_params(**{"eval.methods": METHODS, "sim.workers": 1, "sim.pictures": 2} | extra)


def test_evaluate_writes_every_pose_with_its_frames(workdir):
    table = pq.read_table(workdir / "reports" / "eval" / PREDICTIONS_FILE).to_pylist()
    splits = {r["split"] for r in table}
    assert {"test", "test_so3"} <= splits
    assert {r["method"] for r in table} == set(METHODS)
    for row in table:
        if row["method"] != "identity":
            continue
        R, t = np.reshape(row["R"], (3, 3)), np.asarray(row["t"])
        np.testing.assert_array_equal(R, np.eye(3))
        np.testing.assert_array_equal(t, 0.0)
    # the rotated split's frames still map the quantized label back to (almost) the assembled pose
    for row in (r for r in table if r["method"] == "oracle-quantized"):
        Q, c = canonical_placement(
            *(
                np.reshape(row[k], (3, 3)) if k[0] in "RA" else np.asarray(row[k])
                for k in ("R", "t", "A_f", "b_f", "A_m", "b_m")
            )
        )
        np.testing.assert_allclose(Q, np.eye(3), atol=0.02)
        np.testing.assert_allclose(c, 0.0, atol=0.05)


def test_evaluate_reports_the_symmetric_rotation_error_beside_the_geodesic_one(workdir):
    tables = json.loads((workdir / "reports" / "eval" / "tables.json").read_text())
    for split, by_method in tables.items():
        for method, rows in by_method.items():
            for row in rows.values():
                assert row["symmetric_deg"] <= row["geodesic_deg"] + 1e-9, (split, method)
                assert row["symmetric_deg_median"] <= row["geodesic_deg_median"] + 1e-9, (split, method)
        assert by_method["oracle-quantized"]["All"]["symmetric_deg"] < 2.0
    assert "Sym. rot. err median" in (workdir / "reports" / "eval" / "tables.md").read_text()


@pytest.fixture(scope="module")
def verified(workdir):
    metrics = run_stage(params(), workdir)
    return metrics, pq.read_table(workdir / REPORT_DIR / RESULTS_FILE).to_pylist()


def test_label_passes_and_identity_fails(verified):
    metrics, rows = verified
    label = metrics["label"]["test"]["All"]
    assert label["checks_pass"] >= 0.9 and label["physics_sr"] == label["checks_pass"]
    assert metrics["identity"]["test"]["All"]["checks_pass"] <= 0.2
    assert metrics["identity"]["test"]["All"]["physics_sr"] == 0.0
    assert sum(metrics["identity"]["test"]["failures"].values()) >= metrics["identity"]["test"]["All"]["n"] * 0.8
    for row in rows:
        assert row["physically_valid"] == (row["geometric_success"] and row["passed"])
        assert (row["reasons"] == "") == row["passed"]


def test_reports_plots_and_pictures(verified, workdir):
    report = (workdir / REPORT_DIR / "tables.md").read_text()
    assert "Phys. SR" in report and "time step" in report and "the label's failures" in report
    tables = json.loads((workdir / REPORT_DIR / "tables.json").read_text())
    assert set(tables["test"]) == {"label", *METHODS}
    for split in ("test",):
        with Image.open(workdir / REPORT_DIR / f"scenes-{split}.png") as image:
            assert image.size[0] > 400
            pixels = np.asarray(image.convert("RGB"))
        assert pixels.std() > 10  # something drawn, not a blank canvas
        assert (workdir / PLOTS_DIR / f"{split}-physics-sr.png").is_file()
        assert (workdir / PLOTS_DIR / "physics_sr" / f"{split}-label.csv").read_text().startswith("category,physics_sr")


def test_rerun_repeats_the_numbers_from_the_warm_cache(verified, workdir):
    _, first = verified
    run_stage(params(), workdir)
    again = pq.read_table(workdir / REPORT_DIR / RESULTS_FILE).to_pylist()
    timing = ("seconds", "build_s", "decomposition_s")

    def same(v):  # NaN (a check that did not run) compares equal to itself here
        if isinstance(v, list):
            return [same(x) for x in v]
        return "nan" if isinstance(v, float) and np.isnan(v) else v

    def numbers(rows):
        return [{k: same(v) for k, v in r.items() if k not in timing} for r in rows]

    assert numbers(again) == numbers(first)
    assert all(r["decomposition_s"] == 0.0 for r in again)


def test_missing_predictions_name_the_stage_to_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="run `assemlm evaluate`"):
        step_jobs(params().sim, tmp_path, tmp_path)


def pool_workers(before: frozenset[int]) -> list[psutil.Process]:
    """This process's spawned multiprocessing workers (not its resource tracker) that were
    not among ``before`` (pids): another test's process left in this worker is not one."""
    workers = []
    for child in psutil.Process(os.getpid()).children(recursive=True):
        with contextlib.suppress(psutil.Error):  # gone meanwhile
            if child.pid not in before and "spawn_main" in " ".join(child.cmdline()):
                workers.append(child)
    return workers


def kill_a_worker_once_it_runs(before: frozenset[int], timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not (workers := pool_workers(before)):
        time.sleep(0.05)
    time.sleep(0.5)
    workers[0].send_signal(signal.SIGKILL)  # as a segmentation fault inside pybullet ends it


def test_a_worker_that_dies_stops_the_run_naming_its_objects(workdir):
    """A worker killed mid-run (as a crash inside pybullet kills it) stops the run with an
    error that names the objects in flight, and leaves no process behind; a
    ``multiprocessing.Pool`` replaced the worker and waited for its lost task forever."""
    cfg = params(**{"sim.workers": 2}).sim
    jobs = step_jobs(cfg, workdir / "data" / "bench", workdir / "reports" / "eval")
    objects = {f"{j.source}/{j.object_id}" for j in jobs}
    outcome: dict[str, Exception] = {}

    def check_everything():
        try:
            run_checks(jobs * 20, cfg, workdir / "data" / "assets", workdir / CACHE_DIR)
        except Exception as exc:
            outcome["error"] = exc

    before = frozenset(p.pid for p in psutil.Process(os.getpid()).children(recursive=True))
    killer = threading.Thread(target=kill_a_worker_once_it_runs, args=(before,), daemon=True)
    run = threading.Thread(target=check_everything, daemon=True)
    killer.start()
    run.start()
    run.join(120)
    assert not run.is_alive(), "the run still waits for the dead worker's objects"
    error = outcome.get("error")
    assert isinstance(error, WorkerDied) and "while checking one of: " in str(error), error
    named = str(error).rsplit(": ", 1)[1].split(", ")
    assert 1 <= len(named) <= 2 and set(named) <= objects
    deadline = time.monotonic() + 10
    while pool_workers(before) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not pool_workers(before)
