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
  ``insertion_jammed`` (with the parts it is stuck against).

The dynamic checks (approach, settling, insertion) run only for a placement that passes the
static ones: a part that penetrates or floats is not simulated (the solver would only push it
out or drop it); its dynamic numbers are NaN and its insertion ``not_run``.

Tolerances are shares of the object's size (its canonical unit, ``scale_m`` metres) with a
floor in metres (:class:`Tolerances`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from assemlm.bullet import pb
from assemlm.config import SimConfig
from assemlm.sim.scene import StepScene, rotation_matrix

REASONS = ("penetration", "no_contact", "unstable", "approach_blocked", "insertion_jammed")
GRAVITY = 9.81
DOWN = np.array([0.0, 0.0, -1.0])
#: Shares of the approach offset at which the approach path is checked.
SWEEP = tuple(k / 10 for k in range(1, 11))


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


def _sweep_overlap(scene: StepScene, position, quaternion, u: np.ndarray, tol: Tolerances, free_m: float) -> float:
    """The largest overlap (m) with the assembled parts of the part moved out along ``u``
    (stops above ``free_m``; the ground does not count)."""
    worst = 0.0
    for share in SWEEP:
        scene.put(np.asarray(position) + share * tol.approach_m * u, quaternion)
        worst = max(worst, -scene.fixed_distance(free_m))
        if worst > free_m:
            break
    return worst


def approach(
    scene: StepScene, position, quaternion, tol: Tolerances, penetration: float, normal: np.ndarray | None
) -> tuple[str, np.ndarray, float, bool]:
    """The approach direction: ``(name, unit vector, worst overlap along it, free)``; when
    none is free, the least bad one with ``free`` False. ``penetration`` and ``normal`` are
    the pose's own overlap and mean contact normal. A path is free when its overlap with the
    assembled parts exceeds neither the pose's own overlap plus the solver's contact slop
    (``sim.contact_slop_m``, the overlap it leaves unresolved: within it, a deeper contact
    along the path is the hulls' facets, not an obstacle) or the penetration floor,
    whichever is larger, nor the penetration tolerance: a path the drive would have to force
    is not free."""
    slop = scene.cfg.contact_slop_m
    free_m = min(max(penetration + slop, tol.penetration_floor_m), tol.penetration_m)
    candidates = list(APPROACHES)
    out = outward(scene, np.asarray(position))
    if out is not None:
        candidates.insert(1, ("outward", out))
    if normal is not None:
        candidates.sort(key=lambda c: -float(c[1] @ normal))  # stable: ties keep the listed order
        candidates.insert(0, ("contact", normal))
    best = ("", candidates[0][1], np.inf)
    for name, u in candidates:
        worst = _sweep_overlap(scene, position, quaternion, u, tol, free_m)
        if worst <= free_m:
            return name, u, worst, True
        if worst < best[2]:
            best = (name, u, worst)
    return best[0], best[1], best[2], False


def insert(
    scene: StepScene, position, quaternion, u: np.ndarray, tol: Tolerances, cfg: SimConfig
) -> tuple[float, float, tuple[int, ...]]:
    """Drag the part from ``position + offset * u`` to the pose by a force-limited fixed
    constraint, frictionless, gravity along ``-u``: ``(position error m, angle error deg,
    parts touched)`` at the end. The ground is lifted away (no collision with it)."""
    target = np.asarray(position, dtype=np.float64)
    start = target + tol.approach_m * u
    scene.reset()
    scene.set_gravity(-u)
    scene.set_friction(0.0)
    scene.collide_with_ground(False)
    scene.put(start, quaternion)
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
        start.tolist(),
        childFrameOrientation=quaternion,
    )
    drive = max(1, round(cfg.insertion_time_s / cfg.time_step_s))
    hold = round(cfg.hold_time_s / cfg.time_step_s)
    try:
        for k in range(1, drive + hold + 1):
            pivot = start + (target - start) * min(1.0, k / drive)
            scene.call(
                pb.changeConstraint,
                constraint,
                jointChildPivot=pivot.tolist(),
                jointChildFrameOrientation=quaternion,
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
    return float(np.linalg.norm(end_position - target)), _angle_deg(quaternion, end_quaternion), touched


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
            insertion="not_run",
            insertion_error_m=nan,
            insertion_error_deg=nan,
            jammed_against=(),
            reasons=static_failures,
        )
    normal = scene.contact_normal(tol.contact_m)
    name, u, worst, free = approach(scene, position, quaternion, tol, penetration, normal)
    downs = [DOWN] + ([-normal] if normal is not None else []) + [-u]
    settling = steadiest(scene, position, quaternion, downs, tol, cfg)
    if free:
        error_m, error_deg, touched = insert(scene, position, quaternion, u, tol, cfg)
        reached = error_m <= tol.reach_m and error_deg <= tol.reach_deg
        insertion = "reached" if reached else "jammed"
    else:
        error_m, error_deg, touched, insertion = float("nan"), float("nan"), (), "blocked"
    reasons = [
        reason
        for reason, failed in (
            ("unstable", tol.settling_required and not settling.steady(tol)),
            ("approach_blocked", insertion == "blocked"),
            ("insertion_jammed", insertion == "jammed"),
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
        approach=name,
        approach_overlap_m=float(worst),
        insertion=insertion,
        insertion_error_m=error_m,
        insertion_error_deg=error_deg,
        jammed_against=touched if insertion == "jammed" else (),
        reasons=tuple(reasons),
    )
