"""One trial of a real task on the twin (DESIGN 9): per step, the moving part is in the gripper
at its seeded displacement from the assembled pose (the ``local`` policy of DESIGN 3.4: a
rotation of up to ``sim.twin.max_rot_deg`` about its centroid and a horizontal shift of up to
``sim.twin.max_trans`` canonical units), lifted until its lowest point is ``sim.twin.lift_m``
above the standing parts; a method predicts the correction; the arm carries the part out
from the predicted pose along the part's insertion axis (:meth:`.Task.axis`: z, or the
flower's leaning stem) until it is ``sim.twin.approach_m`` clear above, moves in along the
axis, lets go and retreats along it; the task's criterion judges the settled scene. A trial
fails at its first failed step.

A method sees the step (the task, the parts standing, the part's displaced pose as the model's
input cloud would show it; the lift is the arm's own known motion and is taken off) and
returns the correction ``C`` (4, 4): the part is to go to ``C @ displaced``. ``oracle`` is the
label (the pose assembled on the base part as it stands now); ``identity`` leaves the part
where it was displaced to; the trained models are in :mod:`.methods`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.geometry.perturb import sample_local_perturbation
from assemlm.twin.camera import depth_clouds, task_cameras
from assemlm.twin.prompts import StepPrompt
from assemlm.twin.rizon import FINGER_STROKE, solve_ik
from assemlm.twin.tasks import Outcome, Task
from assemlm.twin.trajectory import joint_move, line_waypoints, through
from assemlm.twin.world import TwinWorld


@dataclass(frozen=True)
class StepView:
    """What a method is given at one step."""

    task: Task
    step: int  # 0-based
    part: int  # the moving part's index
    displaced: np.ndarray  # (4, 4) the part's pose as observed (the lift taken off)
    base_pose: np.ndarray  # (4, 4) the base part's pose now
    fixed_cloud: np.ndarray  # (points, 3) m, task frame: the standing parts as observed (:func:`observed_clouds`)
    moving_cloud: np.ndarray  # (points, 3) m: the held part at ``displaced``
    prompt: StepPrompt | None  # the step's manuals and instruction (:mod:`.prompts`), when the trial has them
    seed: int  # the trial's


#: ``method(view) -> C`` (4, 4): the part goes to ``C @ view.displaced``.
Method = Callable[[StepView], np.ndarray]
#: The phases of a step an :class:`Observer` is told of, in order.
PHASES = ("start", "above", "inserted", "final")


class Observer:
    """Told of every simulation step, each phase of each step, and the trial's events
    (``{"event": "trial_start" | "step_start" | "step_end" | "trial_end", ...}``, the episode
    events of DESIGN 8, and ``"inputs"`` and ``"prediction"``, a step's model inputs and
    output): recording, pictures."""

    def on_step(self) -> None:
        pass

    def on_phase(self, phase: str, step: int, part: int) -> None:
        pass

    def on_event(self, event: dict) -> None:
        pass


def oracle(view: StepView) -> np.ndarray:
    return view.base_pose @ np.linalg.inv(view.displaced)


def identity(view: StepView) -> np.ndarray:
    return np.eye(4)


METHODS: dict[str, Method] = {"oracle": oracle, "identity": identity}


@dataclass
class StepResult:
    part: int
    outcome: Outcome
    target: np.ndarray  # (4, 4) the pose the arm was sent to put the part at
    reason_override: str = ""  # the arm could not execute (unreachable)

    @property
    def success(self) -> bool:
        return self.outcome.success and not self.reason_override

    @property
    def reason(self) -> str:
        return self.reason_override or self.outcome.reason


@dataclass
class TrialResult:
    task: str
    seed: int
    method: str
    expected_steps: tuple[int, ...]
    steps: list[StepResult] = field(default_factory=list)
    inference_s: float = 0.0  # spent in the method

    @property
    def success(self) -> bool:
        return len(self.steps) == len(self.expected_steps) and all(s.success for s in self.steps)


def displacement(task: Task, part: int, rng: np.random.Generator, cfg: SimConfig) -> np.ndarray:
    """(4, 4) the seeded ``local`` displacement of part ``part`` from its assembled pose."""
    mesh = task.parts[part][1]
    p = sample_local_perturbation(
        np.asarray([mesh.centroid]), rng, cfg.twin.max_rot_deg, cfg.twin.max_trans * task.size_m
    )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = p.A_m, p.b_m
    return T


def cloud_seed(seed: int, step: int) -> int:
    return 1000 * seed + 2 * step


def mesh_clouds(
    world: TwinWorld, task: Task, part: int, displaced: np.ndarray, points: int, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(fixed (points, 3), moving (points, 3))`` in the task frame (m) sampled from the
    meshes: the parts standing where they are and the moving part at ``displaced``."""

    def posed(index: int, T: np.ndarray) -> trimesh.Trimesh:
        return task.parts[index][1].copy().apply_transform(T)

    standing = trimesh.util.concatenate([posed(k, world.pose(k)) for k in world.bodies if k != part])
    fixed, _ = trimesh.sample.sample_surface(standing, points, seed=seed)
    moving, _ = trimesh.sample.sample_surface(posed(part, displaced), points, seed=seed + 1)
    return np.asarray(fixed), np.asarray(moving)


def observed_clouds(
    world: TwinWorld, task: Task, part: int, displaced: np.ndarray, cfg: SimConfig, points: int, seed: int, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """The model's input clouds ``(fixed, moving)`` (points, 3) m in the task frame, with the
    held part lifted in the gripper: ``sim.twin.clouds`` ``depth`` (:mod:`.camera`; the moving
    cloud moved by the arm's own lift back to ``displaced``) or ``mesh`` (sampled at
    ``displaced``)."""
    twin = cfg.twin
    if twin.clouds == "mesh":
        return mesh_clouds(world, task, part, displaced, points, seed)
    fixed, moving = depth_clouds(world, part, task_cameras(task, twin), twin.depth_noise_m, points, seed, where)
    back = displaced @ np.linalg.inv(world.pose(part))
    return fixed, moving @ back[:3, :3].T + back[:3, 3]


def _lifted(T: np.ndarray, distance: float, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) the pose ``T`` moved ``distance`` m along the unit ``axis`` (3,), world frame."""
    out = T.copy()
    out[:3, 3] += distance * np.asarray(axis, dtype=np.float64)
    return out


def clearance_lift(world: TwinWorld, part: int, mesh, T: np.ndarray, margin_m: float) -> float:
    """How far (m) to raise part ``part`` (assembled ``mesh``) at pose ``T`` so that its lowest
    point is ``margin_m`` above every other part in ``world``."""
    top = max(world.call(pb.getAABB, body)[1][2] for k, body in world.bodies.items() if k != part)
    bottom = float(np.min(np.asarray(mesh.vertices) @ T[:3, :3].T[:, 2] + T[2, 3]))
    return max(top - bottom, 0.0) + margin_m


def run_trial(
    task: Task,
    seed: int,
    method_name: str,
    method: Method,
    world: TwinWorld,
    cfg: SimConfig,
    points: int,
    observer: Observer | None = None,
    prompts: list[StepPrompt] | None = None,
) -> TrialResult:
    """The trial of ``seed`` in ``world`` (the task's base part not yet added); ``points``: per
    input cloud; ``prompts``: per step (:func:`.prompts.task_prompts`), for the methods that read
    manuals and the recording."""
    twin, dt = cfg.twin, cfg.time_step_s
    observer = observer or Observer()
    observer.on_event(
        {
            "event": "trial_start",
            "task": task.name,
            "seed": seed,
            "method": method_name,
            "steps": len(task.steps),
            "simulated": True,
        }
    )
    rng = np.random.default_rng(seed)
    result = TrialResult(task.name, seed, method_name, task.steps)
    world.add(0)
    arm = world.arm
    arm.follow(arm.q()[None], observer.on_step, settle_steps=round(0.2 / dt))  # the base settles on the table
    for step, part in enumerate(task.steps):
        displaced = displacement(task, part, rng, cfg)
        mesh, grasp = task.parts[part][1], task.grasps[part]
        _hand_over(world, task, part, displaced, seed, step, cfg, observer.on_step)
        observer.on_phase("start", step, part)
        prompt = prompts[step] if prompts else None
        observer.on_event(
            {
                "event": "step_start",
                "step": step,
                "part": task.parts[part][0],
                "perturbation": displaced.round(9).tolist(),
            }
            | ({"instruction": prompt.instruction} if prompt else {})
        )
        fixed, moving = observed_clouds(
            world, task, part, displaced, cfg, points, cloud_seed(seed, step), f"{task.name}: seed {seed}, step {step}"
        )
        observer.on_event({"event": "inputs", "step": step, "fixed": fixed, "moving": moving, "prompt": prompt})
        view = StepView(task, step, part, displaced, world.pose(0), fixed, moving, prompt, seed)
        started = time.perf_counter()
        correction = method(view)
        result.inference_s += time.perf_counter() - started
        observer.on_event({"event": "prediction", "step": step, "pose": correction})
        target = correction @ displaced
        axis = task.axis(part)  # pointing up and out: this far along it clears the parts standing
        out_m = clearance_lift(world, part, mesh, target, twin.approach_m) / axis[2]
        reached = _execute(
            world,
            part,
            target @ grasp,
            out_m,
            axis,
            cfg,
            lambda phase: observer.on_phase(phase, step, part),
            observer.on_step,
        )
        arm.follow(arm.q()[None], observer.on_step, settle_steps=round(twin.settle_s / dt))
        observer.on_phase("final", step, part)
        base = world.pose(0)
        outcome = task.criteria[part](np.linalg.inv(base) @ world.pose(part), base, task.parts[part][1])
        result.steps.append(StepResult(part, outcome, target, "" if reached else "unreachable"))
        done = result.steps[-1]
        observer.on_event(
            {
                "event": "step_end",
                "step": step,
                "part": task.parts[part][0],
                "success": done.success,
                "reason": done.reason,
                "errors": outcome.errors,
            }
        )
        if not done.success:
            break
    observer.on_event(
        {"event": "trial_end", "success": result.success, "steps_done": sum(s.success for s in result.steps)}
    )
    return result


def _hand_over(
    world: TwinWorld,
    task: Task,
    part: int,
    displaced: np.ndarray,
    seed: int,
    step: int,
    cfg: SimConfig,
    on_step: Callable[[], None],
) -> None:
    """The arm takes part ``part`` in its grasp at its displaced pose, lifted clear of the
    standing parts (the first step starts there; later ones move there empty-handed)."""
    twin, dt, arm = cfg.twin, cfg.time_step_s, world.arm
    held = _lifted(displaced, clearance_lift(world, part, task.parts[part][1], displaced, twin.lift_m))
    q_start = solve_ik(arm.local(held @ task.grasps[part]), q0=arm.q())
    if q_start is None:
        raise ValueError(f"{task.name}: seed {seed}, step {step}: the start pose is out of the arm's reach")
    if step == 0:
        arm.reset(q_start, FINGER_STROKE)
    else:
        arm.follow(joint_move(arm.q(), q_start, dt, twin.speed), on_step, settle_steps=round(0.2 / dt))
    world.add(part, held)
    world.hold(part, True)
    arm.command_gripper(task.hold_widths[part])
    arm.grasp(world.bodies[part])


def _execute(
    world: TwinWorld,
    part: int,
    tcp_target: np.ndarray,
    distance: float,
    axis: np.ndarray,
    cfg: SimConfig,
    on_phase: Callable[[str], None],
    on_step: Callable[[], None],
) -> bool:
    """Carry the held part ``distance`` m out along the insertion ``axis`` (3,) from
    ``tcp_target``'s pose, move in along it, release, retreat along it; False (the part let go
    where it is) when a pose is out of reach."""
    twin, dt, arm = cfg.twin, cfg.time_step_s, world.arm
    target = arm.local(tcp_target)
    above = arm.local(_lifted(tcp_target, distance, axis))
    q_above = solve_ik(above, q0=arm.q())
    descent = None if q_above is None else line_waypoints(q_above, above, target)
    if descent is not None:
        arm.follow(joint_move(arm.q(), q_above, dt, twin.speed), on_step, settle_steps=round(0.1 / dt))
        on_phase("above")
        arm.limit_grasp(twin.grasp_force_n)
        steps_per_leg = max(1, round(distance / len(descent) / twin.descent_speed_m_s / dt))
        legs = [np.linspace(a, b, steps_per_leg, endpoint=False) for a, b in zip(descent[:-1], descent[1:])]
        arm.follow(np.concatenate([*legs, descent[-1:]]), on_step, settle_steps=round(0.1 / dt))
        on_phase("inserted")
    arm.release()
    arm.command_gripper(FINGER_STROKE)
    arm.follow(np.array([arm.q()]), on_step, settle_steps=round(0.1 / dt))
    if descent is not None:
        tcp = arm.tcp()
        back = line_waypoints(arm.q(), arm.local(tcp), arm.local(_lifted(tcp, distance, axis)))
        if back is not None:
            arm.follow(through(back, dt, twin.speed), on_step)
    world.hold(part, False)
    return descent is not None
