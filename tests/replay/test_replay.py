"""Replay: the twin's recordings give exactly the twin's tables; episodes from events and from
sidecar annotations; FK tells the joint-7 generation; re-inference of the recorded model gives
back its logged poses; damaged and empty recordings are reported, never silently dropped."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from assemlm.cli import main
from assemlm.config import PROJECT_ROOT, LogsConfig, Params, write_overrides
from assemlm.logs.events import parse_event
from assemlm.logs.writer import RobotLogWriter
from assemlm.model.encoders import EncoderConfig
from assemlm.model.warmup import WarmupPoseConfig, WarmupPoseModel
from assemlm.replay.episodes import UNFINISHED, episodes
from assemlm.replay.kinematics import check_generation
from assemlm.replay.series import EpisodeStream
from assemlm.replay.stage import find_recordings, replay
from assemlm.twin.methods import predictor
from assemlm.twin.rizon import HOME_Q, LOWER, UPPER, flange_pose, tcp_pose
from assemlm.twin.stage import REPORT_DIR, run_trials, tables

NO_MODEL = LogsConfig(reinfer_model=None, plots=False)


def twin_params(methods, tasks=("insert_plug", "store_cans"), trials=2) -> Params:
    data = Params().model_dump()
    data["sim"].update(trials=trials, tasks=list(tasks))
    data["sim"]["twin"]["methods"] = list(methods)
    data["bench"]["points"] = 64
    return Params.model_validate(data)


def test_replaying_the_twins_recordings_gives_the_twins_tables(tmp_path):
    rows = run_trials(twin_params(["identity", "oracle"]), tmp_path)
    metrics = replay([tmp_path / "real_logs"], tmp_path, LogsConfig(reinfer_model=None), None, tmp_path / "out")
    replayed = json.loads((tmp_path / "out/tables.json").read_text())
    twin = tables(rows)
    assert {k: replayed["simulated"][k] for k in ("success", "cumulative", "reasons")} == {
        k: twin[k] for k in ("success", "cumulative", "reasons")
    }
    assert replayed["real"]["success"] == {}
    assert metrics["episodes"] == 8 and metrics["kinematics_mismatch"] == 0
    episode = json.loads((tmp_path / "out/episodes/real_logs__sim__store_cans__oracle__seed_01-0.json").read_text())
    assert episode["kinematics"]["generation"] == "current" and episode["kinematics"]["source"] == "robot_states"
    assert episode["steps_done"] == 4 and len(episode["steps"][0]["perturbation"]) == 4
    assert (tmp_path / "out/episodes/real_logs__sim__store_cans__oracle__seed_01-0.png").stat().st_size > 10_000


def test_reinference_of_the_recorded_model_gives_its_logged_poses(tmp_path):
    encoder = EncoderConfig(width=16, knn=6, channels=6)
    model_dir = tmp_path / "models/warmup/model"
    WarmupPoseModel(WarmupPoseConfig(encoder=encoder, hidden=16)).save_pretrained(model_dir)
    run_trials(twin_params(["identity", "geometry-only"], ["insert_plug"], 1), tmp_path)
    metrics = replay([tmp_path / "real_logs"], tmp_path, NO_MODEL, predictor(model_dir), tmp_path / "out")
    same, other = metrics["reinference"]["geometry-only"], metrics["reinference"]["identity"]
    assert same["steps"] == other["steps"] == 1
    # the logged clouds are float32: the model sees what it saw, to float32's precision
    assert same["max_rotation_deg"] < 1e-2 and same["mean_rmse_t"] < 1e-4
    assert other["mean_rmse_t"] > 1e-3  # identity logged no motion; the model makes one


def events(*dicts):
    return [(1000 * k, parse_event(json.dumps(d), "here")) for k, d in enumerate(dicts)]


START = {"event": "trial_start", "task": "insert_plug", "seed": 0, "method": "m", "steps": 1, "simulated": False}
STEP = {"event": "step_start", "step": 0, "part": "plug"}


def test_episodes_follow_the_events_and_refuse_them_out_of_order():
    found = episodes(
        events(
            START,
            STEP,
            {"event": "step_end", "step": 0, "part": "plug", "success": True, "reason": ""},
            {"event": "trial_end", "success": True, "steps_done": 1},
            START,
            STEP,
        ),
        "rec",
    )
    assert [e.success for e in found] == [True, False] and found[0].steps[0].end_ns == 2000
    assert found[1].row()["outcomes"][-1]["reason"] == UNFINISHED  # the recording ended inside it
    with pytest.raises(ValueError, match="rec at 1000 ns: step 0 ends without starting"):
        episodes(events(START, {"event": "step_end", "step": 0, "part": "plug", "success": True, "reason": ""}), "rec")
    with pytest.raises(ValueError, match="rec at 0 ns: step_start outside a trial"):
        episodes(events(STEP), "rec")
    with pytest.raises(ValueError, match="rec at 1000 ns: trial_start inside the trial"):
        episodes(events(START, START), "rec")


def random_q(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return HOME_Q + rng.uniform(-0.6, 0.6, size=(n, 7)).clip(LOWER - HOME_Q, UPPER - HOME_Q)


def test_forward_kinematics_tells_the_joint7_generation():
    q = random_q(50, 0)
    for generation in ("current", "older"):
        flanges = np.stack([flange_pose(a, generation) for a in q])
        check = check_generation(q, flanges, "robot_states", 0.005)
        assert check.generation == generation and not check.ambiguous
        assert check.residual_m[generation] < 1e-9 and min(check.residual_m.values()) < 1e-9
    # TCP poses only: a fitted tool offset absorbs the 4 cm along joint 7's axis; 3 mm across it are left
    tcps = np.stack([tcp_pose(a) for a in q])
    check = check_generation(q, tcps, "tcp_pose", 0.005)
    assert check.generation == "current" and check.residual_m["current"] < 1e-9 and check.ambiguous
    assert 0.001 < check.residual_m["older"] < 0.005
    assert not check_generation(q, tcps, "tcp_pose", 0.0005).ambiguous
    shifted = np.stack([flange_pose(a) for a in random_q(50, 1)])  # poses of other joint angles
    assert check_generation(q, shifted, "robot_states", 0.005).mismatch


def write_untagged(path, fmt: str) -> None:
    """A recording of joint states and TCP poses only (no episode events), in ``fmt``."""
    with RobotLogWriter(path, "Rizon4s-123456", fmt) as writer:
        for k, q in enumerate(random_q(30, 2)):
            stamp = 10**9 + k * 10**8
            writer.joint_states(stamp, q, np.zeros(7), np.zeros(7))
            writer.tcp_pose(stamp, tcp_pose(q))


ANNOTATIONS = """trials:
  - task: insert_plug
    seed: 4
    method: assemlm
    simulated: false
    steps:
      - {part: charger_plug, start_ns: 1000000000, end_ns: 3000000000, success: true}
"""


def test_a_real_recording_with_a_sidecar_is_replayed_from_its_annotations(tmp_path):
    logs = tmp_path / "real_logs"
    write_untagged(logs / "plug.bag", "ros1")
    write_untagged(logs / "plug2.mcap", "mcap")
    (logs / "plug.bag.annotations.yaml").write_text(ANNOTATIONS)
    (logs / "plug2.mcap.annotations.yaml").write_text(ANNOTATIONS.replace("true", "false"))
    assert find_recordings(logs) == [logs / "plug.bag", logs / "plug2.mcap"]
    metrics = replay([logs], tmp_path, NO_MODEL, None, tmp_path / "out")
    table = json.loads((tmp_path / "out/tables.json").read_text())
    assert table["real"]["success"] == {"assemlm": {"insert_plug": [1, 2]}}
    assert metrics["kinematics_mismatch"] == 0
    episode = json.loads((tmp_path / "out/episodes/real_logs__plug.bag-0.json").read_text())
    assert episode["kinematics"]["source"] == "tcp_pose" and episode["kinematics"]["generation"] == "current"


def test_damaged_and_unannotated_recordings_are_listed_and_all_bad_is_an_error(tmp_path):
    logs = tmp_path / "real_logs"
    write_untagged(logs / "good.mcap", "mcap")
    (logs / "good.mcap.annotations.yaml").write_text(ANNOTATIONS)
    write_untagged(logs / "no_events.mcap", "mcap")
    (logs / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    metrics = replay([logs], tmp_path, NO_MODEL, None, tmp_path / "out")
    assert metrics["episodes"] == 1 and metrics["not_replayed"] == 2
    failed = json.loads((tmp_path / "out/recordings.json").read_text())["failed"]
    assert {f["recording"] for f in failed} == {"real_logs/no_events.mcap", "real_logs/broken.bag"}
    assert "no /assemlm/episode events and no annotation file" in " ".join(f["error"] for f in failed)
    assert "real_logs/no_events.mcap" in (tmp_path / "out/tables.md").read_text()
    (logs / "good.mcap.annotations.yaml").unlink()
    with pytest.raises(ValueError, match="no episode in any recording"):
        replay([logs], tmp_path, NO_MODEL, None, tmp_path / "out")
    with pytest.raises(ValueError, match="no recordings under"):
        replay([tmp_path / "empty"], tmp_path, NO_MODEL, None, tmp_path / "out")


def test_the_cli_replays_paths_into_a_folder(tmp_path, monkeypatch):
    logs = tmp_path / "real_logs"
    write_untagged(logs / "plug.mcap", "mcap")
    (logs / "plug.mcap.annotations.yaml").write_text(ANNOTATIONS)
    shutil.copy(PROJECT_ROOT / "params.yaml", tmp_path / "params.yaml")
    write_overrides(tmp_path / "params.yaml", {"logs.plots": False})
    monkeypatch.chdir(tmp_path)
    assert main(["replay", "real_logs/plug.mcap", "--out", "here", "--params", "params.yaml"]) == 0
    assert json.loads((tmp_path / "here/tables.json").read_text())["real"]["success"]["assemlm"] == {
        "insert_plug": [1, 1]
    }
    assert not (tmp_path / REPORT_DIR).exists() and not (tmp_path / "metrics").exists()


def test_a_recording_of_several_trials_streams_each_with_its_own_series(tmp_path):
    path = tmp_path / "three.mcap"
    with RobotLogWriter(path, "Rizon4s-123456", "mcap") as writer:
        for trial in range(3):
            start = trial * 10**10
            writer.episode(start, START | {"seed": trial})
            writer.episode(start + 1, STEP)
            for k, q in enumerate(random_q(5, trial)):
                writer.joint_states(start + 2 + k, q, np.zeros(7), np.zeros(7))
            writer.episode(
                start + 10,
                {
                    "event": "step_end",
                    "step": 0,
                    "part": "plug",
                    "success": trial != 1,
                    "reason": "" if trial != 1 else "jammed",
                },
            )
            writer.episode(start + 11, {"event": "trial_end", "success": trial != 1, "steps_done": int(trial != 1)})
            writer.joint_states(start + 100, HOME_Q, np.zeros(7), np.zeros(7))  # between trials: not kept
    stream = EpisodeStream(path, "three")
    found = list(stream)
    assert [e.seed for e, _ in found] == [0, 1, 2] and [e.success for e, _ in found] == [True, False, True]
    for episode, series in found:
        stamps = series.joints[0]
        assert len(stamps) == 5 and episode.start_ns < min(stamps) and max(stamps) < episode.end_ns
    assert stream.report.counts and stream.report.error is None
