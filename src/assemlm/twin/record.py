"""Every twin trial recorded in the log schema of DESIGN 8 (:mod:`assemlm.logs.writer`), under
``real_logs/sim/<task>/<method>/seed_<NN>/`` (a rosbag2 directory, MCAP storage), marked
simulated in its episode events, so that offline replay recomputes the twin's tables.

The robot's state is written every ``1 / record_hz`` s of simulated time: joint states, the
TCP pose in the base frame, the wrench the gripper puts on the flange moved to the TCP (as
pybullet reports the joint's reaction: the gripper's weight included; a simulated stand-in for
the driver's external wrench), the fingers' opening and force, and the driver's robot states
(current generation: q, dq, tau, TCP and flange poses in the base frame; its other fields zero). Per step
the model's inputs and output as a model sees them, in the object's canonical units (DESIGN 3):
the clouds (``bench.points`` each), the manuals before and after (PNG) with the instruction in
the step's start event, and the predicted pose ``(R, t)`` (frame ``canonical``; for every
method, the correction it made). ``model_run_id`` in the trial's start event: a model method's
weights (``sha256:`` and 16 hex digits).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from assemlm.logs.writer import RobotLogWriter
from assemlm.twin.methods import canonical_frame, canonical_pose
from assemlm.twin.rizon import TCP_OFFSET
from assemlm.twin.tasks import Task
from assemlm.twin.trial import Observer
from assemlm.twin.world import TwinWorld

LOG_DIR = "real_logs/sim"
#: The simulated robot's serial number (its topics are ``/Rizon4s_SIM0001/...``).
SERIAL = "Rizon4s-SIM0001"
RECORD_HZ = 60.0


def trial_log_path(root: Path, task: str, method: str, seed: int) -> Path:
    return root / LOG_DIR / task / method / f"seed_{seed:02d}"


class Recorder(Observer):
    """Writes one trial to ``path`` (replaced if there)."""

    def __init__(self, path: Path, world: TwinWorld, task: Task, time_step_s: float, model_id: str = ""):
        if path.exists():
            shutil.rmtree(path)  # a trial cut off by a kill
        self.writer = RobotLogWriter(path, SERIAL)
        self.world, self.dt = world, time_step_s
        self.origin, self.size = canonical_frame(task)
        self.model_run_id = f"sha256:{model_id}" if model_id else None
        self.every = max(1, round(1.0 / (RECORD_HZ * time_step_s)))
        self.steps = 0
        self.seconds = 0.0  # spent recording

    def __enter__(self) -> Recorder:
        self.writer.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.writer.__exit__(*exc)

    @property
    def stamp_ns(self) -> int:
        return round(self.steps * self.dt * 1e9)

    def on_step(self) -> None:
        self.steps += 1
        if self.steps % self.every:
            return
        started = time.perf_counter()
        self._robot_state()
        self.seconds += time.perf_counter() - started

    def _robot_state(self) -> None:
        arm, t = self.world.arm, self.stamp_ns
        q, dq, tau = arm.joint_states()
        tcp = arm.local(arm.tcp())
        self.writer.joint_states(t, q, dq, tau)
        self.writer.tcp_pose(t, tcp)
        force, torque = arm.flange_wrench()
        self.writer.wrench_in_tcp(t, force, torque + np.cross([0.0, 0.0, -TCP_OFFSET], force))
        self.writer.gripper(t, 2 * arm.width(), arm.gripper_force())
        self.writer.robot_states(
            t, {"q": q, "dq": dq, "tau": tau, "tcp_pose": tcp, "flange_pose": arm.local(arm.flange())}
        )

    def on_event(self, event: dict) -> None:
        started = time.perf_counter()
        self._event(event)
        self.seconds += time.perf_counter() - started

    def _event(self, event: dict) -> None:
        t = self.stamp_ns
        if event["event"] == "prediction":
            self.writer.predicted_pose(t, canonical_pose(event["pose"], self.origin, self.size), "canonical")
        elif event["event"] == "inputs":
            for which in ("fixed", "moving"):
                self.writer.cloud(t, which, (event[which] - self.origin) / self.size, "canonical")
            if event["prompt"] is not None:
                self.writer.manual_image(t, "before", event["prompt"].before_png)
                self.writer.manual_image(t, "after", event["prompt"].after_png)
        elif event["event"] == "trial_start":
            self.writer.episode(t, event | {"model_run_id": self.model_run_id})
        else:
            self.writer.episode(t, event)
