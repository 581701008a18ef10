"""A twin trial's recording reads back (rosbags) with the DESIGN 8 topics, and its episode
events give the trial's outcome."""

from __future__ import annotations

import json

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from assemlm.config import PROJECT_ROOT, SimConfig, load_params
from assemlm.sim.convex import ConvexCache
from assemlm.twin.prompts import task_prompts
from assemlm.twin.record import Recorder, trial_log_path
from assemlm.twin.rizon import flange_pose
from assemlm.twin.tasks import TASKS
from assemlm.twin.trial import METHODS, run_trial
from assemlm.twin.world import TwinWorld


def test_a_recorded_trial_reads_back_with_its_outcome_and_inputs(tmp_path):
    cfg, task = SimConfig(), TASKS["insert_plug"]()
    prompts = task_prompts(task, load_params(PROJECT_ROOT / "params.yaml"))
    path = trial_log_path(tmp_path, task.name, "identity", 1)
    with (
        TwinWorld(
            [m for _, m in task.parts], ConvexCache(tmp_path / "convex", cfg.decomposition), cfg, tmp_path / "urdf"
        ) as world,
        Recorder(path, world, task, cfg.time_step_s, "ab12") as recorder,
    ):
        result = run_trial(task, 1, "identity", METHODS["identity"], world, cfg, 1024, recorder, prompts)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/joint_states"] == "sensor_msgs/msg/JointState"
        assert topics["/Rizon4s_SIM0001/tcp_pose"] == "geometry_msgs/msg/PoseStamped"
        assert topics["/Rizon4s_SIM0001/external_wrench_in_tcp"] == "geometry_msgs/msg/WrenchStamped"
        assert topics["/Rizon4s_SIM0001/flexiv_robot_states"] == "flexiv_msgs/msg/RobotStates"
        assert {
            "/flexiv_gripper_node/gripper_joint_states",
            "/assemlm/episode",
            "/assemlm/predicted_pose",
            "/assemlm/fixed_cloud",
            "/assemlm/moving_cloud",
            "/assemlm/manual/before",
            "/assemlm/manual/after",
        } <= set(topics)
        messages = {t: [] for t in topics}
        for connection, stamp, raw in reader.messages():
            messages[connection.topic].append((stamp, reader.deserialize(raw, connection.msgtype)))
    events = [json.loads(m.data) for _, m in messages["/assemlm/episode"]]
    assert [e["event"] for e in events] == ["trial_start", "step_start", "step_end", "trial_end"]
    assert events[0]["simulated"] is True and events[0]["seed"] == 1 and events[0]["model_run_id"] == "sha256:ab12"
    assert events[1]["instruction"] == prompts[0].instruction
    assert events[-1]["success"] == result.success and events[2]["reason"] == result.steps[0].reason
    joints = messages["/joint_states"]
    assert list(joints[0][1].name) == [f"joint{k}" for k in range(1, 8)]
    period = np.diff([s for s, _ in joints])
    assert np.allclose(period, 1e9 / 60, rtol=0.02)  # 60 Hz of simulated time
    cloud = messages["/assemlm/moving_cloud"][0][1]
    assert cloud.width == 1024 and cloud.point_step == 12 and cloud.header.frame_id == "canonical"
    moving = np.frombuffer(cloud.data.tobytes(), dtype="<f4").reshape(-1, 3)
    assert np.ptp(moving, axis=0).max() < 1.0  # canonical units: the object's longest side is 1
    manual = messages["/assemlm/manual/after"][0][1]
    assert manual.format == "png" and manual.data.tobytes() == prompts[0].after_png
    predicted = messages["/assemlm/predicted_pose"][0][1]
    assert predicted.header.frame_id == "canonical" and predicted.pose.orientation.w == 1.0  # identity
    states = messages["/Rizon4s_SIM0001/flexiv_robot_states"]
    q = np.asarray(states[-1][1].q)
    flange = states[-1][1].flange_pose.pose.position
    np.testing.assert_allclose([flange.x, flange.y, flange.z], flange_pose(q)[:3, 3], atol=1e-6)
