"""The warm-up stage on the small session bench: outputs, determinism, resume after a real
kill, restart on other settings, broken checkpoints, a 2-process ``accelerate launch``, and
the geometry-only methods in the evaluation."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from tests.bench.small import SMALL, small_params
from tests.conftest import PROJECT_ROOT, accelerate_launch, subprocess_env

from assemlm.config import write_overrides
from assemlm.eval.evaluate import evaluate
from assemlm.model.encoders import encoder_from_pretrained
from assemlm.model.warmup import WarmupPoseModel
from assemlm.training.checkpoints import list_checkpoints, read_trainer_state
from assemlm.training.warmup import HISTORY_FILE, OUT_DIR, run_fingerprint, train_warmup

#: Tiny training: 2 steps per epoch on the small bench's train split.
TRAIN = {
    "warmup.batch_size": 2,
    "warmup.epochs": 3,
    "warmup.val_fraction": 0.3,
    "warmup.val_every": 2,
    "warmup.checkpoint_every": 2,
    "warmup.log_every": 1,
    "model.encoder_width": 16,
    "model.knn": 4,
}
#: Loss curves of an interrupted-and-resumed run equal the uninterrupted one's to this.
RESUME_TOLERANCE = 1e-6


def params(**extra):
    return small_params(**(TRAIN | extra))


def history(out: Path) -> dict:
    return json.loads((out / HISTORY_FILE).read_text())


@pytest.fixture(scope="module")
def trained(bench: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("warmup")
    train_warmup(params(), bench, out, progress=False)
    return out


def test_outputs_load_and_the_encoder_is_the_models(trained: Path, bench: Path):
    model = WarmupPoseModel.from_pretrained(trained / "model").eval()
    encoder = encoder_from_pretrained(trained / "encoder").eval()
    clouds = torch.randn(2, 64, 3)
    assert torch.equal(encoder(clouds).F, model.encoder(clouds).F)
    h = history(trained)
    steps = h["metrics"]["steps"]
    assert steps > 0 and [r["step"] for r in h["history"]] == list(range(1, steps + 1))
    assert all(np.isfinite(r["loss"]) and r["loss"] > 0 for r in h["history"])
    assert h["validation"] and h["validation"][-1]["step"] == steps
    assert set(h["metrics"]["val"]) == {"rmse_t", "scd", "sr", "scd_r", "geodesic_deg", "symmetric_deg", "scd_shape"}
    assert len(list_checkpoints(trained / "checkpoints")) <= 2


def test_same_settings_give_the_same_loss_curve(trained: Path, bench: Path, tmp_path: Path):
    train_warmup(params(), bench, tmp_path, progress=False)
    assert history(tmp_path)["history"] == history(trained)["history"]


def test_a_finished_run_is_not_trained_again(trained: Path, bench: Path, tmp_path: Path):
    out = tmp_path / "w"
    shutil.copytree(trained, out)
    before = history(out)
    train_warmup(params(), bench, out, progress=False)
    assert history(out)["history"] == before["history"]
    # a retrain would give the same losses but not the same recorded wall time
    assert history(out)["metrics"]["train_time_s"] == before["metrics"]["train_time_s"]


def test_other_settings_start_over(trained: Path, bench: Path, tmp_path: Path, caplog):
    out = tmp_path / "w"
    shutil.copytree(trained, out)
    caplog.set_level(logging.INFO, logger="assemlm")
    train_warmup(params(**{"warmup.lr": 0.01}), bench, out, progress=False)
    assert "starting over" in caplog.text
    assert history(out)["history"] != history(trained)["history"]
    assert history(out)["history"][0]["lr"] == pytest.approx(0.01, rel=0.5)


def test_the_translation_loss_setting_is_the_loss_trained(trained: Path, bench: Path, tmp_path: Path):
    """Same seed, same first batch and starting weights: the first step's Euclidean
    translation loss is between sqrt(3) and 3 times the L1 run's (the per-axis mean |e_i|:
    |e|_1 / sqrt(3) <= |e|_2 <= |e|_1), and the rotation loss is the same."""
    train_warmup(params(**{"warmup.translation_loss": "euclidean"}), bench, tmp_path, progress=False)
    l1, euclidean = history(trained)["history"][0], history(tmp_path)["history"][0]
    assert 3**0.5 * l1["loss_t"] <= euclidean["loss_t"] <= 3 * l1["loss_t"]
    assert euclidean["loss_r"] == pytest.approx(l1["loss_r"], rel=1e-6)


def test_the_contact_loss_joins_the_total(trained: Path, bench: Path, tmp_path: Path):
    """With ``warmup.contact_loss_weight`` w every step's loss is the pose loss plus w times a
    positive contact loss, and the saved model has the contact head; without it (the
    default) the contact loss is 0."""
    w = 0.5
    train_warmup(params(**{"warmup.head": "points", "warmup.contact_loss_weight": w}), bench, tmp_path, progress=False)
    rows = history(tmp_path)["history"]
    assert all(r["loss_c"] > 0 for r in rows)
    for r in rows:
        assert r["loss"] == pytest.approx(r["loss_t"] + r["loss_r"] + w * r["loss_c"], rel=1e-5)
    assert all(r["loss_c"] == 0 for r in history(trained)["history"])
    assert WarmupPoseModel.from_pretrained(tmp_path / "model").config.contact


def test_a_broken_checkpoint_is_a_clear_error_and_nothing_is_removed(trained: Path, bench: Path, tmp_path: Path):
    out = tmp_path / "w"
    shutil.copytree(trained, out)
    latest = list_checkpoints(out / "checkpoints")[-1]
    for f in (latest / "state").glob("optimizer*"):
        f.write_bytes(b"truncated")
    with pytest.raises(ValueError, match=f"{latest}: cannot resume"):
        train_warmup(params(), bench, out, progress=False)
    assert latest.is_dir() and (out / "model").is_dir()
    (latest / "trainer_state.json").write_text("{not json")
    with pytest.raises(ValueError, match="trainer_state.json: not a trainer state"):
        train_warmup(params(), bench, out, progress=False)


def test_too_few_training_steps_for_a_batch_is_a_clear_error(bench: Path, tmp_path: Path):
    with pytest.raises(ValueError, match="fewer than one batch"):
        train_warmup(params(**{"warmup.batch_size": 4096}), bench, tmp_path, progress=False)


# ----------------------------------------------------------------------------- the CLI stage
def stage_workspace(root: Path, bench: Path, **extra) -> Path:
    """A folder with params.yaml (small + tiny training) and data/bench."""
    root.mkdir(parents=True)
    shutil.copy2(PROJECT_ROOT / "params.yaml", root / "params.yaml")
    write_overrides(root / "params.yaml", SMALL | TRAIN | extra)
    (root / "data").mkdir()
    shutil.copytree(bench, root / "data" / "bench")
    return root


def stage_env(root: Path) -> dict[str, str]:
    return subprocess_env(
        MLFLOW_TRACKING_URI=f"sqlite:///{root / 'mlflow.db'}", ASSEMLM_ROOT=str(root), OMP_NUM_THREADS="1"
    )


def test_kill_and_resume_continue_the_same_loss_curve(bench: Path, tmp_path: Path):
    """A real SIGKILL of the stage after its second checkpoint; the rerun resumes from the
    newest checkpoint and ends with the loss curve of an uninterrupted run of the same command
    (same environment and thread count: float32 sums split over other thread counts round
    differently, and such differences grow over the steps)."""
    long = {"warmup.epochs": 12, "warmup.checkpoint_every": 4, "warmup.keep_checkpoints": 5}
    cmd = [sys.executable, "-m", "assemlm.cli", "warmup"]
    whole_ws = stage_workspace(tmp_path / "whole", bench, **long)
    uninterrupted = subprocess.run(cmd, cwd=whole_ws, env=stage_env(whole_ws), capture_output=True, text=True)
    assert uninterrupted.returncode == 0, uninterrupted.stdout + uninterrupted.stderr
    whole = whole_ws / OUT_DIR
    ws = stage_workspace(tmp_path / "ws", bench, **long)
    proc = subprocess.Popen(
        cmd, cwd=ws, env=stage_env(ws), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    checkpoints = ws / OUT_DIR / "checkpoints"
    deadline = time.monotonic() + 300
    while len(list_checkpoints(checkpoints)) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = read_trainer_state(list_checkpoints(checkpoints)[-1]).step
    total = history(whole)["metrics"]["steps"]
    assert 0 < killed_at < total, "the kill must land mid-run"
    assert not (ws / OUT_DIR / HISTORY_FILE).exists()
    out = subprocess.run(cmd, cwd=ws, env=stage_env(ws), capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"resuming from {checkpoints}" in out.stderr
    resumed, reference = history(ws / OUT_DIR)["history"], history(whole)["history"]
    assert [r["step"] for r in resumed] == [r["step"] for r in reference]
    np.testing.assert_allclose(
        [r["loss"] for r in resumed], [r["loss"] for r in reference], rtol=0, atol=RESUME_TOLERANCE
    )
    metrics = json.loads((ws / "metrics" / "warmup.json").read_text())
    assert metrics["steps"] == total


def test_two_process_accelerate_launch(bench: Path, tmp_path: Path):
    """``accelerate launch`` with 2 CPU processes (gloo): one MLflow run, one metrics file,
    the model trained with a global batch of 2 x the per-process batch."""
    import mlflow

    ws = stage_workspace(tmp_path / "ws", bench)
    cmd = accelerate_launch("warmup", processes=2)
    out = subprocess.run(cmd, cwd=ws, env=stage_env(ws), capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    metrics = json.loads((ws / "metrics" / "warmup.json").read_text())
    assert metrics["processes"] == 2
    single = params()
    n_train = metrics["train_samples"]
    assert metrics["steps"] == single.warmup.epochs * (n_train // (2 * single.warmup.batch_size))
    WarmupPoseModel.from_pretrained(ws / OUT_DIR / "model")
    mlflow.set_tracking_uri(f"sqlite:///{ws / 'mlflow.db'}")
    runs = mlflow.search_runs(search_all_experiments=True)
    assert list(runs["tags.stage"]) == ["warmup"]
    run_id = runs["run_id"][0]
    client = mlflow.tracking.MlflowClient()
    assert len(client.get_metric_history(run_id, "train/loss")) == metrics["steps"]
    assert client.get_metric_history(run_id, "val/rmse_t")
    assert any(a.path == "warmup_model" for a in client.list_artifacts(run_id))


# ----------------------------------------------------------------------------- evaluation
def test_geometry_only_methods_join_the_tables(trained: Path, bench: Path, tmp_path: Path):
    workdir = tmp_path / "ws"
    for name in ("warmup", "warmup_dgcnn"):
        (workdir / "models").mkdir(parents=True, exist_ok=True)
        shutil.copytree(trained, workdir / "models" / name)
    p = params(**{"eval.methods": ["identity", "oracle-quantized", "geometry-only", "geometry-only-dgcnn"]})
    tables = evaluate(p, bench, tmp_path / "report", workdir=workdir)
    assert set(tables) >= {"test", "test_so3"}
    for split in ("test", "test_so3"):
        assert list(tables[split]) == p.eval.methods
        assert tables[split]["geometry-only"]["All"]["n"] == tables[split]["identity"]["All"]["n"]
    # identity's translation error is the label's norm; rotating the inputs keeps it
    assert tables["test_so3"]["identity"]["All"]["rmse_t"] == pytest.approx(tables["test"]["identity"]["All"]["rmse_t"])


def test_a_missing_model_names_the_stage_to_run(bench: Path, tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="models/warmup/model: no trained model \\(run `assemlm warmup`\\)"):
        evaluate(params(), bench, tmp_path / "report", workdir=tmp_path)


def test_init_from_starts_from_the_saved_weights(trained: Path, bench: Path, tmp_path: Path):
    """With warmup.init_from the run starts at the saved model: at a learning rate too small to
    move anything, its final parameters are the saved ones; a run from random weights ends at
    its (seeded) random start, which the saved model's six training steps have left behind
    (batch-norm statistics move with the data either way)."""

    def weights(directory: Path) -> dict[str, torch.Tensor]:
        return dict(WarmupPoseModel.from_pretrained(directory).named_parameters())

    start = weights(trained / "model")
    still = params(**{"warmup.init_from": str(trained / "model"), "warmup.lr": 1e-12})
    train_warmup(still, bench, tmp_path / "continued", progress=False, init_from=trained / "model")
    continued = weights(tmp_path / "continued" / "model")
    assert max((continued[k] - start[k]).abs().max().item() for k in start) < 1e-8
    train_warmup(params(**{"warmup.lr": 1e-12}), bench, tmp_path / "fresh", progress=False)
    fresh = weights(tmp_path / "fresh" / "model")
    assert max((fresh[k] - start[k]).abs().max().item() for k in start) > 1e-3


def test_init_from_with_other_settings_or_no_model_is_a_clear_error(trained: Path, bench: Path, tmp_path: Path):
    other = params(**{"warmup.head": "kabsch"})
    with pytest.raises(ValueError, match=r"model: warmup.init_from has other model settings than this run \(head"):
        train_warmup(other, bench, tmp_path / "a", progress=False, init_from=trained / "model")
    with pytest.raises(ValueError, match="config.json: missing"):
        train_warmup(params(), bench, tmp_path / "b", progress=False, init_from=tmp_path / "nothing")
    assert not (tmp_path / "a" / "model").exists() and not (tmp_path / "b" / "model").exists()


def test_the_starting_weights_are_part_of_the_run(trained: Path, bench: Path, tmp_path: Path):
    """A checkpoint of a run started from other weights (or from random ones) is not resumed."""
    other = tmp_path / "other"
    shutil.copytree(trained / "model", other)

    def fingerprint(init_from: Path | None) -> str:
        return run_fingerprint(params(), bench, "vn_dgcnn", 1, init_from)

    fingerprints = {fingerprint(None), fingerprint(trained / "model")}
    assert len(fingerprints) == 2
    assert fingerprint(other) == fingerprint(trained / "model")  # the same weights elsewhere
    model = WarmupPoseModel.from_pretrained(other)
    next(model.parameters()).data.add_(1.0)
    model.save_pretrained(other)
    assert fingerprint(other) not in fingerprints
