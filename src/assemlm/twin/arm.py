"""The Rizon 4s and its gripper as a pybullet body: joint position control along a trajectory
within the joint efforts, the fingers' width, and a grasp that holds a part rigidly in the
gripper (a fixed constraint at the part's pose relative to the TCP when the fingers close on
it: the twin tests where the arm puts a part, not whether friction holds it).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from assemlm.bullet import pb
from assemlm.sim.scene import quaternion_xyzw
from assemlm.twin.rizon import FINGER_FORCE, FINGER_STROKE, HOME_Q, JOINTS, urdf_text

#: Position gain of the joints' position control (pybullet's default is 0.1).
POSITION_GAIN = 0.3


def write_urdf(directory: Path) -> Path:
    """``directory/rizon4s.urdf`` (rewritten when it differs from :func:`urdf_text`)."""
    path = Path(directory) / "rizon4s.urdf"
    text = urdf_text()
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return path


class Arm:
    """The arm in pybullet client ``client``, its base at ``base_position`` (m)."""

    def __init__(self, client: int, urdf: Path, base_position=(0.0, 0.0, 0.0)):
        self.client = client
        self.base = np.eye(4)
        self.base[:3, 3] = base_position
        self.body = self.call(
            pb.loadURDF,
            str(urdf),
            basePosition=list(base_position),
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE,
        )
        links = {
            self.call(pb.getJointInfo, self.body, i)[12].decode(): i
            for i in range(self.call(pb.getNumJoints, self.body))
        }
        self.joints = [links[f"link{k}"] for k in range(1, 8)]
        self.fingers = [links["finger_left"], links["finger_right"]]
        self.gripper_links = [links["gripper_body"], *self.fingers]
        self.call(pb.enableJointForceTorqueSensor, self.body, links["gripper_body"], True)
        self.tcp_link, self.flange_link = links["tcp"], links["flange"]
        self.efforts = [j.effort for j in JOINTS]
        self.grasp_constraint: int | None = None
        self.reset(HOME_Q, FINGER_STROKE)

    def call(self, fn, *args, **kwargs):
        return fn(*args, **kwargs, physicsClientId=self.client)

    def reset(self, q, width: float) -> None:
        """Joints at ``q`` (7,), each finger ``width`` (m) open, held there by the motors."""
        for joint, angle in zip(self.joints, q):
            self.call(pb.resetJointState, self.body, joint, float(angle))
        for finger in self.fingers:
            self.call(pb.resetJointState, self.body, finger, float(width))
        self.command(q)
        self.command_gripper(width)

    def local(self, T: np.ndarray) -> np.ndarray:
        """(4, 4) world pose ``T`` in the arm's base frame (the frame of :mod:`.rizon`'s kinematics)."""
        return np.linalg.inv(self.base) @ T

    def q(self) -> np.ndarray:
        return np.array([s[0] for s in self.call(pb.getJointStates, self.body, self.joints)])

    def joint_states(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q rad, dq rad/s, tau Nm), each (7,)."""
        states = self.call(pb.getJointStates, self.body, self.joints)
        return tuple(np.array([s[k] for s in states]) for k in (0, 1, 3))

    def width(self) -> float:
        """The fingers' mean opening (m, each finger's travel from closed)."""
        return float(np.mean([s[0] for s in self.call(pb.getJointStates, self.body, self.fingers)]))

    def flange_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """(force N (3,), torque Nm (3,)): the reaction the gripper puts on the flange (its own
        weight and what it holds or pushes included), in the flange's frame."""
        reaction = np.asarray(self.call(pb.getJointState, self.body, self.gripper_links[0])[2])
        return reaction[:3], reaction[3:]

    def gripper_force(self) -> float:
        """The fingers' mean motor force (N)."""
        return float(np.mean([abs(s[3]) for s in self.call(pb.getJointStates, self.body, self.fingers)]))

    def tcp(self) -> np.ndarray:
        """(4, 4) world pose of the TCP."""
        return self._link_pose(self.tcp_link)

    def flange(self) -> np.ndarray:
        """(4, 4) world pose of the flange."""
        return self._link_pose(self.flange_link)

    def _link_pose(self, link: int) -> np.ndarray:
        state = self.call(pb.getLinkState, self.body, link, computeForwardKinematics=True)
        T = np.eye(4)
        T[:3, :3] = np.reshape(self.call(pb.getMatrixFromQuaternion, state[5]), (3, 3))
        T[:3, 3] = state[4]
        return T

    def command(self, q) -> None:
        self.call(
            pb.setJointMotorControlArray,
            self.body,
            self.joints,
            pb.POSITION_CONTROL,
            targetPositions=[float(a) for a in q],
            forces=self.efforts,
            positionGains=[POSITION_GAIN] * len(self.joints),
        )

    def command_gripper(self, width: float) -> None:
        self.call(
            pb.setJointMotorControlArray,
            self.body,
            self.fingers,
            pb.POSITION_CONTROL,
            targetPositions=[float(width)] * 2,
            forces=[FINGER_FORCE] * 2,
        )

    def follow(self, path: np.ndarray, on_step: Callable[[], None] | None = None, settle_steps: int = 0) -> None:
        """Command each row of ``path`` (N, 7) for one simulation step, then hold the last for
        ``settle_steps``; ``on_step`` runs after every step (recording)."""
        for row in list(path) + [path[-1]] * settle_steps:
            self.command(row)
            self.call(pb.stepSimulation)
            if on_step is not None:
                on_step()

    def grasp(self, part: int) -> None:
        """Hold body ``part`` rigidly at its present pose relative to the TCP."""
        self.release()
        tcp = self.tcp()
        position, quaternion = self.call(pb.getBasePositionAndOrientation, part)
        inverse = self.call(pb.invertTransform, tcp[:3, 3].tolist(), quaternion_xyzw(tcp[:3, :3]))
        local_position, local_quaternion = self.call(pb.multiplyTransforms, *inverse, position, quaternion)
        self.grasp_constraint = self.call(
            pb.createConstraint,
            self.body,
            self.tcp_link,
            part,
            -1,
            pb.JOINT_FIXED,
            [0, 0, 0],
            local_position,
            [0, 0, 0],
            local_quaternion,
        )
        self.call(pb.changeConstraint, self.grasp_constraint, maxForce=500.0)

    def limit_grasp(self, force_n: float) -> None:
        """The grasp holds with at most ``force_n``: a part pressed harder slips in the hand."""
        if self.grasp_constraint is not None:
            self.call(pb.changeConstraint, self.grasp_constraint, maxForce=force_n)

    def release(self) -> None:
        if self.grasp_constraint is not None:
            self.call(pb.removeConstraint, self.grasp_constraint)
            self.grasp_constraint = None
