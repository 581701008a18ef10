"""The Flexiv Rizon 4s (DESIGN 8) and a parallel two-finger gripper: the kinematic table,
forward kinematics in numpy, and a URDF written from the same table.

Frames: each joint's origin is ``xyz`` then fixed ``rpy`` (roll, pitch, yaw about fixed x, y,
z: ``R = Rz(yaw) Ry(pitch) Rx(roll)``, URDF's convention) in its parent link's frame, then a
rotation by ``q`` about the joint's axis. Metres, radians, z up, the base at the world origin.
Link geometry is primitive (a cylinder from each joint to the next, about the real arm's
thickness, not Flexiv's meshes); masses are Flexiv's, inertias those of the cylinders. The
gripper (not Flexiv's: an illustrative two-finger parallel gripper) is a box on the flange
with two prismatic fingers closing along the flange's y axis; its TCP lies between the
fingertips, ``TCP_OFFSET`` beyond the flange along its z axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

PI = np.pi


@dataclass(frozen=True)
class Joint:
    """One revolute joint of the arm (DESIGN 8's table)."""

    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: int  # 1: y, 2: z (of the joint's frame)
    lower: float  # rad
    upper: float  # rad
    velocity: float  # rad/s
    effort: float  # Nm


JOINTS: tuple[Joint, ...] = (
    Joint((0, 0, 0.155), (0, 0, -PI), 2, -2.8798, 2.8798, 2.0944, 123),
    Joint((0, 0.03, 0.21), (0, 0, 0), 1, -2.3562, 2.3562, 2.0944, 123),
    Joint((0, 0.035, 0.205), (0, 0, 0), 2, -3.0543, 3.0543, 2.4435, 64),
    Joint((-0.02, -0.03, 0.19), (0, 0, -PI), 1, -1.9548, 2.7751, 2.4435, 64),
    Joint((-0.02, 0.025, 0.195), (0, 0, -PI), 2, -3.0543, 3.0543, 4.8869, 39),
    Joint((0, 0.03, 0.19), (0, 0, 0), 1, -1.4835, 4.6251, 4.8869, 39),
    Joint((-0.015, 0.073, 0.11), (0, -PI / 2, 0), 2, -3.0543, 3.0543, 4.8869, 39),
)
FLANGE_XYZ, FLANGE_RPY = (0.0, 0.0, 0.124), (0.0, 0.0, -PI)
#: Joint 7's origin (m) on current hardware (:data:`JOINTS`) and on older hardware (DESIGN 8):
#: about 4 cm apart at the flange.
JOINT7_XYZ = {"current": JOINTS[6].xyz, "older": (-0.055, 0.070, 0.11)}
#: base, link1 .. link7 (kg).
LINK_MASSES = (3.8, 3.6, 2.7, 2.4, 2.4, 2.3, 2.2, 1.4)
HOME_Q = np.array([0.0, -0.69813, 0.0, 1.570796, 0.0, 0.69813, 0.0])
LOWER = np.array([j.lower for j in JOINTS])
UPPER = np.array([j.upper for j in JOINTS])
VELOCITY = np.array([j.velocity for j in JOINTS])

#: Gripper (m, kg, N): body on the flange, fingers closing along the flange's y axis.
GRIPPER_BODY = (0.06, 0.12, 0.06)  # x, y, z extents
GRIPPER_MASS = 0.6
FINGER_SIZE = (0.02, 0.012, 0.06)  # x, y (thickness), z (length)
FINGER_MASS = 0.05
FINGER_STROKE = 0.05  # each finger travels 0 (closed) .. 0.05 (open)
FINGER_FORCE = 40.0
#: TCP beyond the flange along its z: body height plus 2/3 of the finger length.
TCP_OFFSET = GRIPPER_BODY[2] + FINGER_SIZE[2] * 2 / 3
ARM_RADIUS = 0.055


def rpy_matrix(rpy) -> np.ndarray:
    """(3, 3) ``Rz(yaw) Ry(pitch) Rx(roll)`` (scipy's extrinsic "xyz")."""
    return Rotation.from_euler("xyz", rpy).as_matrix()


def _transform(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _axis_rotation(axis: int, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(np.eye(3)[axis] * angle).as_matrix()


def joint_frames(q, generation: str = "current") -> np.ndarray:
    """(8, 4, 4): the world frames of link1 .. link7 and of the flange at joint angles ``q`` (7,),
    with joint 7 where ``generation`` (:data:`JOINT7_XYZ`) has it."""
    q = np.asarray(q, dtype=np.float64)
    T, frames = np.eye(4), []
    for k, (joint, angle) in enumerate(zip(JOINTS, q)):
        xyz = JOINT7_XYZ[generation] if k == 6 else joint.xyz
        T = T @ _transform(rpy_matrix(joint.rpy), xyz) @ _transform(_axis_rotation(joint.axis, angle), (0, 0, 0))
        frames.append(T)
    frames.append(T @ _transform(rpy_matrix(FLANGE_RPY), FLANGE_XYZ))
    return np.stack(frames)


def flange_pose(q, generation: str = "current") -> np.ndarray:
    """(4, 4) world pose of the flange."""
    return joint_frames(q, generation)[-1]


def tcp_pose(q) -> np.ndarray:
    """(4, 4) world pose of the gripper's TCP (the flange moved ``TCP_OFFSET`` along its z)."""
    return flange_pose(q) @ _transform(np.eye(3), (0, 0, TCP_OFFSET))


def within_limits(q, margin: float = 0.0) -> bool:
    q = np.asarray(q)
    return bool(np.all(q >= LOWER + margin) and np.all(q <= UPPER - margin))


def jacobian(q) -> np.ndarray:
    """(6, 7) geometric Jacobian of the TCP: linear (m/rad) over angular (rad/rad) rows, world axes."""
    frames = joint_frames(q)
    tcp = (frames[-1] @ _transform(np.eye(3), (0, 0, TCP_OFFSET)))[:3, 3]
    J = np.zeros((6, 7))
    for i, joint in enumerate(JOINTS):
        axis, origin = frames[i][:3, joint.axis], frames[i][:3, 3]
        J[:3, i], J[3:, i] = np.cross(axis, tcp - origin), axis
    return J


def pose_error(T: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(6,) from pose ``T`` to ``target`` (4, 4): position (m) and rotation vector (rad), world axes."""
    rotation = Rotation.from_matrix(target[:3, :3] @ T[:3, :3].T).as_rotvec()
    return np.concatenate([target[:3, 3] - T[:3, 3], rotation])


def solve_ik(
    target: np.ndarray,
    q0=None,
    tol_m: float = 1e-4,
    tol_rad: float = 1e-3,
    restarts: int = 16,
    iterations: int = 200,
    seed: int = 0,
) -> np.ndarray | None:
    """Joint angles (7,) within the limits whose TCP pose is ``target`` (4, 4) to ``tol_m`` and
    ``tol_rad`` (checked by forward kinematics), or None. Damped least squares from ``q0``
    (default: home), then from ``restarts`` seeded random configurations."""
    rng = np.random.default_rng(seed)
    starts = [HOME_Q if q0 is None else np.asarray(q0, dtype=np.float64)]
    starts += [rng.uniform(LOWER, UPPER) for _ in range(restarts)]
    for q in starts:
        q = np.clip(q, LOWER, UPPER)
        for _ in range(iterations):
            error = pose_error(tcp_pose(q), target)
            if np.linalg.norm(error[:3]) < tol_m and np.linalg.norm(error[3:]) < tol_rad:
                return q
            J = jacobian(q)
            step = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), error)
            q = np.clip(q + np.clip(step, -0.3, 0.3), LOWER, UPPER)
    return None


# ----------------------------------------------------------------------------- URDF
def _origin(xyz, rpy=(0.0, 0.0, 0.0)) -> str:
    return f'<origin xyz="{" ".join(repr(float(v)) for v in xyz)}" rpy="{" ".join(repr(float(v)) for v in rpy)}"/>'


def _cylinder_link(name: str, mass: float, to_next, radius: float, rgba: str) -> str:
    """A link drawn as a cylinder from its origin to ``to_next`` (the next joint's origin, m);
    the inertia is the cylinder's about its centre, in its own (rotated) frame."""
    v = np.asarray(to_next, dtype=np.float64)
    length = max(float(np.linalg.norm(v)), 2 * radius)
    axis = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-9 else np.array([0.0, 0.0, 1.0])
    rotation = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0]
    origin = _origin(v / 2, rotation.as_euler("xyz"))
    ixx = mass * (3 * radius**2 + length**2) / 12
    izz = mass * radius**2 / 2
    shape = f'<geometry><cylinder radius="{radius}" length="{length!r}"/></geometry>'
    return (
        f'<link name="{name}"><inertial>{origin}<mass value="{mass}"/>'
        f'<inertia ixx="{ixx!r}" iyy="{ixx!r}" izz="{izz!r}" ixy="0" ixz="0" iyz="0"/></inertial>'
        f'<visual>{origin}{shape}<material name="{name}_colour"><color rgba="{rgba}"/></material></visual>'
        f"<collision>{origin}{shape}</collision></link>"
    )


def _box_link(name: str, mass: float, size, centre, rgba: str) -> str:
    sx, sy, sz = size
    inertia = [mass * (b * b + c * c) / 12 for b, c in ((sy, sz), (sx, sz), (sx, sy))]
    origin = _origin(centre)
    shape = f'<geometry><box size="{sx!r} {sy!r} {sz!r}"/></geometry>'
    return (
        f'<link name="{name}"><inertial>{origin}<mass value="{mass}"/>'
        f'<inertia ixx="{inertia[0]!r}" iyy="{inertia[1]!r}" izz="{inertia[2]!r}" ixy="0" ixz="0" iyz="0"/>'
        f'</inertial><visual>{origin}{shape}<material name="{name}_colour"><color rgba="{rgba}"/></material>'
        f"</visual><collision>{origin}{shape}</collision></link>"
    )


def _frame_link(name: str) -> str:
    """A link that only names a frame (a token mass: pybullet gives links without one 1 kg)."""
    return (
        f'<link name="{name}"><inertial><mass value="0.001"/>'
        '<inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def _joint(name: str, kind: str, parent: str, child: str, xyz, rpy, axis=None, limits: str = "") -> str:
    axis_tag = "" if axis is None else f'<axis xyz="{" ".join(str(float(a)) for a in axis)}"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f"{_origin(xyz, rpy)}{axis_tag}{limits}</joint>"
    )


def urdf_text(gripper: bool = True) -> str:
    """The Rizon 4s URDF (links ``base_link``, ``link1`` .. ``link7``, ``flange``; joints
    ``joint1`` .. ``joint7``, ``flange_joint``) from :data:`JOINTS`, with the gripper
    (``gripper_body``, ``finger_left``/``finger_right`` on prismatic ``finger_left_joint``/
    ``finger_right_joint``, and a massless ``tcp`` link) when ``gripper``."""
    white, grey = "0.93 0.93 0.93 1", "0.35 0.35 0.38 1"
    nexts = [j.xyz for j in JOINTS[1:]] + [FLANGE_XYZ]
    parts = [_cylinder_link("base_link", LINK_MASSES[0], JOINTS[0].xyz, ARM_RADIUS + 0.01, grey)]
    for k, (joint, to_next) in enumerate(zip(JOINTS, nexts), start=1):
        parts.append(_cylinder_link(f"link{k}", LINK_MASSES[k], to_next, ARM_RADIUS * (1 - 0.04 * k), white))
        limits = (
            f'<limit lower="{joint.lower}" upper="{joint.upper}" velocity="{joint.velocity}" effort="{joint.effort}"/>'
        )
        parent = "base_link" if k == 1 else f"link{k - 1}"
        parts.append(
            _joint(f"joint{k}", "revolute", parent, f"link{k}", joint.xyz, joint.rpy, np.eye(3)[joint.axis], limits)
        )
    parts.append(_frame_link("flange"))
    parts.append(_joint("flange_joint", "fixed", "link7", "flange", FLANGE_XYZ, FLANGE_RPY))
    if gripper:
        bx, by, bz = GRIPPER_BODY
        parts.append(_box_link("gripper_body", GRIPPER_MASS, GRIPPER_BODY, (0, 0, bz / 2), grey))
        parts.append(_joint("gripper_joint", "fixed", "flange", "gripper_body", (0, 0, 0), (0, 0, 0)))
        fx, fy, fz = FINGER_SIZE
        limits = f'<limit lower="0" upper="{FINGER_STROKE}" velocity="0.1" effort="{FINGER_FORCE}"/>'
        for side, sign in (("left", 1.0), ("right", -1.0)):
            parts.append(_box_link(f"finger_{side}", FINGER_MASS, FINGER_SIZE, (0, sign * fy / 2, fz / 2), grey))
            parts.append(
                _joint(
                    f"finger_{side}_joint",
                    "prismatic",
                    "gripper_body",
                    f"finger_{side}",
                    (0, 0, bz),
                    (0, 0, 0),
                    (0, sign, 0),
                    limits,
                )
            )
        parts.append(_frame_link("tcp"))
        parts.append(_joint("tcp_joint", "fixed", "flange", "tcp", (0, 0, TCP_OFFSET), (0, 0, 0)))
    return '<?xml version="1.0"?>\n<robot name="rizon4s">\n' + "\n".join(parts) + "\n</robot>\n"
