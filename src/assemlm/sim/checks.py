"""The physical checks of one placement (DESIGN 12), each stored as its number, then
thresholded.

- **penetration**: the largest overlap (m) of the moving part with the ground or any assembled
  part (``getClosestPoints``);
- **contact**: the smallest gap (m) to the assembled parts; a part that touches nothing fails
  ``no_contact``;
- **approach**: a direction chosen from the placement and the scene alone (never the label):
  the mean normal of the part's contacts when they agree and the part can be moved out along it, else the
  free direction of the 26 of :data:`APPROACHES` (and "outward", from the assembled parts'
  centre) that is closest to that normal. Free: moved out along it, the part overlaps no assembled part
  (checked at every tenth of the approach offset). No free direction fails ``approach_blocked``.
  The ground blocks neither the approach nor the insertion: the workpiece is lifted off it for
  them, as an assembler holds a chair's seat up to screw its legs in from below;
- **settling**: the part released at the pose for ``sim.settle_time_s`` with friction
  ``sim.friction``, with gravity down, and where it slides or tips, with the workpiece turned
  as an assembler or a fixture would (gravity along minus the mean contact normal, then along
  minus the approach direction: the part pressed onto what it rests against): drift of its
  centre of mass (m) and tilt (degrees) in the steadiest of these (a part that drops on along
  gravity, a coin through its slot, has gone in: that motion is not drift, nor its tilt as it
  lands); either too large fails ``unstable``, except for the parts of
  ``sim.joined_macro_categories`` (furniture is fastened, fragments are glued: their joints
  hold them, so they are measured, not required to stand alone);
- **insertion**: the part starts at the approach offset and a force-limited fixed constraint
  drags it to the placement over ``sim.insertion_time_s`` and holds it for
  ``sim.hold_time_s``, without friction (the assets have zero clearance: the test is of the
  path's geometry, not of the fit's tightness); ending farther than the reach tolerance fails
  ``insertion_jammed`` (with the parts it is stuck against);
- **screwing**: a part that the straight path does not take in (blocked or jammed) is
  screwed in when its contact is a thread (:mod:`assemlm.sim.screw`: the contact surface
  admits one sliding motion, a screw with a real lead): swept out along the helix both ways,
  and driven in along the free one, turning at most ``sim.screw_step_deg`` per time step.
  Its approach is then ``screw`` and its lead is stored.

The dynamic checks (approach, settling, insertion) run only for a placement that passes the
static ones: a part that penetrates or floats is not simulated (the solver would only push it
out or drop it); its dynamic numbers are NaN and its insertion ``not_run``.

Tolerances are shares of the object's size (its canonical unit, ``scale_m`` metres) with a
floor in metres (:class:`Tolerances`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.sim.scene import StepScene, quaternion_xyzw, rotation_matrix
from assemlm.sim.screw import fit_screw

REASONS = ("penetration", "no_contact", "unstable", "approach_blocked", "insertion_jammed")
GRAVITY = 9.81
DOWN = np.array([0.0, 0.0, -1.0])
#: Shares of the approach offset at which the approach path is checked.
SWEEP = tuple(k / 10 for k in range(1, 11))
#: A path out of the pose: ``share -> (position m, quaternion)``, the pose at 0, the approach
#: offset at 1.
Path = Callable[[float], tuple[np.ndarray, list[float]]]


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _direction_name(v: tuple[int, int, int]) -> str:
    return "".join(f"{'+' if c > 0 else '-'}{axis}" for axis, c in zip("xyz", v) if c)


#: Approach directions tried in order: the 26 directions of the cube's faces, edges and
#: corners (world = canonical axes, z up), upward ones first (+z, then tilted), then the
#: horizontal, then the downward ones (-z first); "outward" (from the assembled parts'
#: centre to the placed part's) is inserted second.
APPROACHES: tuple[tuple[str, np.ndarray], ...] = tuple(
    (_direction_name(v), _unit(v))
    for v in sorted(
        ((x, y, z) for z in (1, 0, -1) for x in (0, 1, -1) for y in (0, 1, -1) if (x, y, z) != (0, 0, 0)),
        key=lambda v: (-v[2], abs(v[0]) + abs(v[1])),
    )
)


@dataclass(frozen=True)
class Tolerances:
    """Thresholds in metres (and degrees) for one object."""

    penetration_m: float
    penetration_floor_m: float
    contact_m: float
    drift_m: float
    tilt_deg: float
    approach_m: float
    reach_m: float
    reach_deg: float
    settling_required: bool  # False: the part is held by its joints (settling measured only)

    @classmethod
    def for_object(cls, cfg: SimConfig, scale_m: float, macro_category: str) -> Tolerances:
        def tol(share: float, floor_m: float) -> float:
            return max(share * scale_m, floor_m)

        return cls(
            penetration_m=tol(cfg.penetration_share, cfg.penetration_floor_m),
            penetration_floor_m=cfg.penetration_floor_m,
            contact_m=tol(cfg.contact_share, cfg.contact_floor_m),
            drift_m=tol(cfg.drift_share, cfg.drift_floor_m),
            tilt_deg=cfg.max_tilt_deg,
            approach_m=cfg.approach_share * scale_m,
            reach_m=tol(cfg.reach_share, cfg.reach_floor_m),
            reach_deg=cfg.reach_deg,
            settling_required=macro_category not in cfg.joined_macro_categories,
        )


@dataclass(frozen=True)
class CheckResult:
    """One placement's numbers (metres, degrees) and the reasons it fails (empty: passes)."""

    penetration_m: float
    gap_m: float
    drift_m: float
    dropped_m: float  # how far it dropped on along the settling's gravity (not drift)
    tilt_deg: float
    settle_gravity: tuple[float, float, float]  # the gravity direction of the reported settling
    approach: str  # the approach direction's name (the least bad one when blocked; "" when not run)
    approach_overlap_m: float  # the largest overlap along the chosen (or least bad) approach
    screw_lead_m: float  # the thread's lead (m per turn; negative: left-handed) when screwed, else NaN
    insertion: str  # reached | jammed | blocked | not_run
    insertion_error_m: float  # distance from the placement at the end (NaN when blocked or not run)
    insertion_error_deg: float
    jammed_against: tuple[int, ...]  # indices of the assembled parts touched at the end
    reasons: tuple[str, ...]

    @property
    def passed(self) -> bool:
        return not self.reasons

    def to_dict(self) -> dict:
        return asdict(self) | {"passed": self.passed}


def _angle_deg(q1, q2) -> float:
    R = rotation_matrix(q1).T @ rotation_matrix(q2)
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def overlap(scene: StepScene, search_m: float) -> tuple[float, float]:
    """``(penetration, gap)`` of the part where it is now (m): the largest overlap with the
    ground or the assembled parts (>= 0), and the smallest distance to the assembled parts
    (``inf`` beyond ``search_m``)."""
    ground, fixed = scene.distances(search_m)
    return max(0.0, -ground, -fixed), fixed


@dataclass(frozen=True)
class Settling:
    """The part released under gravity along ``down``: drift of its centre (m, less what it
    moved on along ``down``: a coin dropping on through its slot is inserted, not unstable),
    how far it dropped on along ``down`` (m) and its tilt (degrees); NaN when the simulation
    diverged."""

    drift_m: float
    dropped_m: float
    tilt_deg: float
    down: np.ndarray

    def steady(self, tol: Tolerances) -> bool:
        """Drift and tilt within the tolerances (False for NaN). A part that dropped on by more
        than the drift tolerance has gone in, and its tilt as it lands (the coin on the box's
        floor) is not counted."""
        dropped_in = self.dropped_m > tol.drift_m
        return bool(self.drift_m <= tol.drift_m and (dropped_in or self.tilt_deg <= tol.tilt_deg))


def settle(scene: StepScene, position, quaternion, down: np.ndarray, cfg: SimConfig) -> Settling:
    """Release the part at the pose for ``sim.settle_time_s`` with gravity along ``down``."""
    scene.reset()
    scene.set_gravity(down)
    scene.put(position, quaternion)
    scene.step(round(cfg.settle_time_s / cfg.time_step_s))
    end_position, end_quaternion = scene.pose()
    scene.set_gravity(DOWN)
    moved = end_position - np.asarray(position)
    dropped = max(0.0, float(moved @ down))
    drift = float(np.linalg.norm(moved - dropped * np.asarray(down)))
    return Settling(drift, dropped, _angle_deg(quaternion, end_quaternion), np.asarray(down, dtype=np.float64))


def steadiest(
    scene: StepScene, position, quaternion, downs: list[np.ndarray], tol: Tolerances, cfg: SimConfig
) -> Settling:
    """Settle under each gravity direction of ``downs`` (in order, distinct ones only) until
    the part stays: the first settling that is steady, else the one of least drift."""
    best = None
    tried: list[np.ndarray] = []
    for down in downs:
        if any(float(down @ d) > 0.999 for d in tried):
            continue
        tried.append(down)
        settling = settle(scene, position, quaternion, down, cfg)
        if settling.steady(tol):
            return settling
        if best is None or not settling.drift_m >= best.drift_m:  # NaN (diverged) only when nothing else
            best = settling
    return best


def outward(scene: StepScene, position: np.ndarray) -> np.ndarray | None:
    """Unit vector from the assembled parts' centre (their AABBs') to ``position``."""
    boxes = np.array([scene.call(pb.getAABB, b) for b in scene.static]).reshape(-1, 3)
    v = position - 0.5 * (boxes.min(0) + boxes.max(0))
    return v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-9 else None


def straight_path(position, quaternion, u: np.ndarray, offset_m: float) -> Path:
    """Out along the unit vector ``u``, not turning."""
    position = np.asarray(position, dtype=np.float64)
    return lambda share: (position + share * offset_m * u, list(quaternion))


def _sweep_overlap(scene: StepScene, path: Path, free_m: float) -> float:
    """The largest overlap (m) with the assembled parts of the part moved out along ``path``
    (stops above ``free_m``; the ground does not count)."""
    worst = 0.0
    for share in SWEEP:
        scene.put(*path(share))
        worst = max(worst, -scene.fixed_distance(free_m))
        if worst > free_m:
            break
    return worst


def free_overlap(scene: StepScene, tol: Tolerances, penetration: float) -> float:
    """The most a free path may overlap the assembled parts (m): the pose's own overlap plus
    the solver's contact slop (``sim.contact_slop_m``, the overlap it leaves unresolved:
    within it, a deeper contact along the path is the hulls' facets, not an obstacle) or the
    penetration floor, whichever is larger, capped at the penetration tolerance: a path the
    drive would have to force is not free."""
    return min(max(penetration + scene.cfg.contact_slop_m, tol.penetration_floor_m), tol.penetration_m)


def approach(
    scene: StepScene, position, quaternion, tol: Tolerances, penetration: float, normal: np.ndarray | None
) -> tuple[str, np.ndarray, float, bool]:
    """The straight approach direction: ``(name, unit vector, worst overlap along it, free)``;
    when none is free, the least bad one with ``free`` False. ``penetration`` and ``normal``
    are the pose's own overlap and mean contact normal; a path is free when its overlap stays
    within :func:`free_overlap`."""
    free_m = free_overlap(scene, tol, penetration)
    candidates = list(APPROACHES)
    out = outward(scene, np.asarray(position))
    if out is not None:
        candidates.insert(1, ("outward", out))
    if normal is not None:
        candidates.sort(key=lambda c: -float(c[1] @ normal))  # stable: ties keep the listed order
        candidates.insert(0, ("contact", normal))
    best = ("", candidates[0][1], np.inf)
    for name, u in candidates:
        worst = _sweep_overlap(scene, straight_path(position, quaternion, u, tol.approach_m), free_m)
        if worst <= free_m:
            return name, u, worst, True
        if worst < best[2]:
            best = (name, u, worst)
    return best[0], best[1], best[2], False


def insert(
    scene: StepScene, path: Path, u: np.ndarray, drive_steps: int, cfg: SimConfig
) -> tuple[float, float, tuple[int, ...]]:
    """Drag the part along ``path`` from the approach offset (share 1) to the pose (share 0)
    over ``drive_steps`` time steps by a force-limited fixed constraint, frictionless, gravity
    along ``-u`` (the way in), then hold it for ``sim.hold_time_s``: ``(position error m, angle
    error deg, parts touched)`` at the end. The ground is lifted away (no collision with it)."""
    target, target_quaternion = path(0.0)
    start, start_quaternion = path(1.0)
    scene.reset()
    scene.set_gravity(-u)
    scene.set_friction(0.0)
    scene.collide_with_ground(False)
    scene.put(start, start_quaternion)
    max_force = max(cfg.insertion_force_n, cfg.insertion_force_weights * scene.mass * GRAVITY)
    constraint = scene.call(
        pb.createConstraint,
        scene.moving,
        -1,
        -1,
        -1,
        pb.JOINT_FIXED,
        [0, 0, 0],
        [0, 0, 0],
        np.asarray(start).tolist(),
        childFrameOrientation=start_quaternion,
    )
    hold = round(cfg.hold_time_s / cfg.time_step_s)
    try:
        for k in range(1, drive_steps + hold + 1):
            pivot, orientation = path(1.0 - min(1.0, k / drive_steps))
            scene.call(
                pb.changeConstraint,
                constraint,
                jointChildPivot=np.asarray(pivot).tolist(),
                jointChildFrameOrientation=orientation,
                maxForce=max_force,
            )
            scene.step(1)
        end_position, end_quaternion = scene.pose()
        touched = tuple(scene.touching())
    finally:
        scene.call(pb.removeConstraint, constraint)
        scene.collide_with_ground(True)
        scene.set_friction(cfg.friction)
        scene.set_gravity(DOWN)
    error_m = float(np.linalg.norm(end_position - np.asarray(target)))
    return error_m, _angle_deg(target_quaternion, end_quaternion), touched


def drive_steps(cfg: SimConfig) -> int:
    """Time steps of a straight insertion's drive (``sim.insertion_time_s``)."""
    return max(1, round(cfg.insertion_time_s / cfg.time_step_s))


@dataclass(frozen=True)
class Insertion:
    """How the part went in: the approach's name, the largest overlap on its way (m), the
    outcome (reached | jammed | blocked), the end's errors (m, degrees; NaN when blocked), the
    parts touched at the end, and the thread's lead (m) when screwed."""

    approach: str
    overlap_m: float
    outcome: str
    error_m: float
    error_deg: float
    touched: tuple[int, ...]
    screw_lead_m: float = float("nan")


def insert_straight(scene: StepScene, position, quaternion, tol: Tolerances, name, u, worst, free) -> Insertion:
    """The straight drive along :func:`approach`'s ``(name, u, worst, free)``: blocked when
    that way out is not free."""
    if not free:
        return Insertion(name, worst, "blocked", float("nan"), float("nan"), ())
    path = straight_path(position, quaternion, u, tol.approach_m)
    error_m, error_deg, touched = insert(scene, path, u, drive_steps(scene.cfg), scene.cfg)
    return Insertion(name, worst, _outcome(error_m, error_deg, tol), error_m, error_deg, touched)


def _outcome(error_m: float, error_deg: float, tol: Tolerances) -> str:
    return "reached" if error_m <= tol.reach_m and error_deg <= tol.reach_deg else "jammed"


def screw_in(scene: StepScene, Q, c, position, quaternion, tol: Tolerances, penetration: float) -> Insertion | None:
    """The threaded part screwed in, or None when its contact names no thread (:func:`fit_screw`
    on the exact meshes' contact surface), the thread would take more than ``sim.screw_max_turns``
    over the approach offset, or neither way out along it is free. The drive turns at most
    ``sim.screw_step_deg`` per time step (never faster than the straight drive)."""
    cfg = scene.cfg
    screw = fit_screw(*scene.contact_surface(Q, c, tol.contact_m), cfg.screw_isolation)
    if screw is None:
        return None
    turn_deg = abs(screw.turn_deg(tol.approach_m))
    if turn_deg > 360.0 * cfg.screw_max_turns:
        return None
    free_m = free_overlap(scene, tol, penetration)
    rotation = rotation_matrix(quaternion)
    for sense in (1.0, -1.0):

        def path(share: float, out_m=sense * tol.approach_m) -> tuple[np.ndarray, list[float]]:
            moved, turned = screw.moved(position, rotation, share * out_m)
            return moved, quaternion_xyzw(turned)

        worst = _sweep_overlap(scene, path, free_m)
        if worst <= free_m:
            steps = max(drive_steps(cfg), math.ceil(turn_deg / cfg.screw_step_deg))
            error_m, error_deg, touched = insert(scene, path, sense * screw.axis, steps, cfg)
            outcome = _outcome(error_m, error_deg, tol)
            return Insertion("screw", worst, outcome, error_m, error_deg, touched, screw.lead_m)
    return None


def check_placement(scene: StepScene, Q: np.ndarray, c: np.ndarray, tol: Tolerances) -> CheckResult:
    """Every check of the moving part placed by ``P -> P @ Q.T + c`` (canonical)."""
    cfg = scene.cfg
    position, quaternion = scene.placement(Q, c)
    scene.reset()
    scene.put(position, quaternion)
    penetration, gap = overlap(scene, max(tol.contact_m, tol.penetration_m) * 4)
    static_failures = tuple(
        reason
        for reason, failed in (("penetration", penetration > tol.penetration_m), ("no_contact", gap > tol.contact_m))
        if failed
    )
    if static_failures:
        nan = float("nan")
        return CheckResult(
            penetration_m=float(penetration),
            gap_m=float(gap),
            drift_m=nan,
            dropped_m=nan,
            tilt_deg=nan,
            settle_gravity=(nan,) * 3,
            approach="",
            approach_overlap_m=nan,
            screw_lead_m=nan,
            insertion="not_run",
            insertion_error_m=nan,
            insertion_error_deg=nan,
            jammed_against=(),
            reasons=static_failures,
        )
    normal = scene.contact_normal(tol.contact_m)
    straight = approach(scene, position, quaternion, tol, penetration, normal)
    downs = [DOWN] + ([-normal] if normal is not None else []) + [-straight[1]]
    settling = steadiest(scene, position, quaternion, downs, tol, cfg)
    went_in = insert_straight(scene, position, quaternion, tol, *straight)
    if went_in.outcome != "reached":
        went_in = screw_in(scene, Q, c, position, quaternion, tol, penetration) or went_in
    reasons = [
        reason
        for reason, failed in (
            ("unstable", tol.settling_required and not settling.steady(tol)),
            ("approach_blocked", went_in.outcome == "blocked"),
            ("insertion_jammed", went_in.outcome == "jammed"),
        )
        if failed
    ]
    return CheckResult(
        penetration_m=float(penetration),
        gap_m=float(gap),
        drift_m=settling.drift_m,
        dropped_m=settling.dropped_m,
        tilt_deg=settling.tilt_deg,
        settle_gravity=tuple(float(x) for x in settling.down),
        approach=went_in.approach,
        approach_overlap_m=float(went_in.overlap_m),
        screw_lead_m=went_in.screw_lead_m,
        insertion=went_in.outcome,
        insertion_error_m=went_in.error_m,
        insertion_error_deg=went_in.error_deg,
        jammed_against=went_in.touched if went_in.outcome == "jammed" else (),
        reasons=tuple(reasons),
    )
