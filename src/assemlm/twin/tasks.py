"""The paper's four real tasks (DESIGN 9) for the twin: the objects (the procedural real-task
sets at the paper's dimensions, ``build(None)``), their steps, a predefined grasp per moving
part and the paper's success criteria.

Poses are 4 x 4 rigid motions of a part's assembled mesh in the task frame (metres, z up, the
assembled object standing on the table at the origin): a point ``p`` of the assembled mesh is at
``T[:3, :3] @ p + T[:3, 3]``. The assembled pose of every part is the identity. A grasp is the
TCP's pose in that frame with the part assembled (the tool's z axis down, the fingers closing
along the TCP's y axis), so that holding the part at pose ``T`` puts the TCP at ``T @ grasp``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from assemlm.assets.procedural import task_build_blocks, task_insert_flower, task_insert_plug, task_store_cans
from assemlm.geometry.frames import CanonicalTransform, canonical_transform

#: Tool z down (a half turn about x), then ``yaw`` about the world's z.
TOOL_DOWN = Rotation.from_euler("x", np.pi).as_matrix()


def grasp_at(point, yaw_deg: float = 0.0) -> np.ndarray:
    """(4, 4) a top-down grasp: the TCP at ``point`` (m), fingers closing along world y turned
    by ``yaw_deg`` about z."""
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix() @ TOOL_DOWN
    G[:3, 3] = point
    return G


def tilt_deg(T: np.ndarray) -> float:
    """Angle (degrees) between the pose's z axis and the world's z."""
    return float(np.degrees(np.arccos(np.clip(T[2, 2], -1.0, 1.0))))


@dataclass(frozen=True)
class Outcome:
    success: bool
    reason: str  # "" on success
    errors: dict[str, float]  # the measured quantities (m, degrees)


#: ``criterion(relative, base, mesh)``: a step's outcome from the moving part's end pose in the
#: base part's frame (4, 4), the base part's end pose in the task frame (4, 4) and the moving
#: part's assembled mesh (metres).
Criterion = Callable[[np.ndarray, np.ndarray, trimesh.Trimesh], Outcome]


def _offset(T: np.ndarray, point) -> tuple[float, float]:
    """Horizontal and vertical displacement (m) of ``point`` of the assembled mesh moved by ``T``."""
    offset = T[:3, :3] @ np.asarray(point) + T[:3, 3] - np.asarray(point)
    return float(np.hypot(offset[0], offset[1])), float(offset[2])


def _centre(mesh: trimesh.Trimesh) -> np.ndarray:
    return np.asarray(mesh.bounds.mean(axis=0))


# ----------------------------------------------------------------------------- criteria
#: Insert Plug: lateral error under 1 mm and the full 1.5 cm insertion (to within 1 mm).
PLUG_LATERAL_M, PLUG_DEPTH_TOL_M = 0.001, 0.001
#: Store Cans: the can's axis within its compartment's slack, its bottom on the floor, upright.
CAN_FLOOR_TOL_M, CAN_TILT_DEG = 0.005, 10.0
#: Insert Flower: the vase tilted at most this.
VASE_TIP_DEG = 10.0
#: Build Blocks: the seat's holes around the pegs (the radial clearance, plus 0.5 mm) and the
#: seat down on the base; the backrest on the seat within these.
SEAT_LATERAL_M = (task_build_blocks.HOLE_DIAMETER - task_build_blocks.PEG_DIAMETER) / 2 + 5e-4
SEAT_VERTICAL_M = 0.001
BACKREST_LATERAL_M, BACKREST_VERTICAL_M, BACKREST_TILT_DEG = 0.005, 0.002, 5.0


def plug_criterion(relative, base, mesh) -> Outcome:
    """The contacts' centre within 1 mm of the opening's laterally, and inserted the full depth."""
    lateral, vertical = _offset(relative, _centre(mesh))
    errors = {"lateral_m": lateral, "vertical_m": vertical}
    if lateral >= PLUG_LATERAL_M:
        return Outcome(False, "lateral_error", errors)
    if abs(vertical) > PLUG_DEPTH_TOL_M:
        return Outcome(False, "not_inserted", errors)
    return Outcome(True, "", errors)


def can_criterion(relative, base, mesh) -> Outcome:
    """The can upright on its compartment's floor, its axis within the compartment's slack."""
    slack = (task_store_cans.COMPARTMENT - task_store_cans.CAN_DIAMETER) / 2
    lateral, vertical = _offset(relative, _centre(mesh))
    errors = {"lateral_m": lateral, "vertical_m": vertical, "tilt_deg": tilt_deg(relative)}
    if errors["tilt_deg"] > CAN_TILT_DEG:
        return Outcome(False, "tipped", errors)
    if lateral > slack + 1e-4 or abs(vertical) > CAN_FLOOR_TOL_M:
        return Outcome(False, "outside_compartment", errors)
    return Outcome(True, "", errors)


def flower_criterion(relative, base, mesh) -> Outcome:
    """The stem in the vase: its end (the flower's lowest point) in the vase's hollow (a stem
    whose end is inside then passes through the opening: it cannot cross the wall); and the
    vase not tipped."""
    end = mesh.vertices[np.argmin(mesh.vertices[:, 2])]
    point = relative[:3, :3] @ end + relative[:3, 3]
    errors = {
        "stem_radius_m": float(np.hypot(point[0], point[1])),
        "stem_height_m": float(point[2]),
        "vase_tilt_deg": tilt_deg(base),
    }
    if errors["vase_tilt_deg"] > VASE_TIP_DEG:
        return Outcome(False, "vase_tipped", errors)
    if not task_insert_flower.inside_vase(task_insert_flower.FlowerDims(), point):
        return Outcome(False, "stem_outside", errors)
    return Outcome(True, "", errors)


def _placed_within(relative, mesh, lateral_m: float, vertical_m: float, tilt_max: float, reason: str) -> Outcome:
    lateral, vertical = _offset(relative, _centre(mesh))
    errors = {"lateral_m": lateral, "vertical_m": vertical, "tilt_deg": tilt_deg(relative)}
    ok = lateral <= lateral_m and abs(vertical) <= vertical_m and errors["tilt_deg"] <= tilt_max
    return Outcome(ok, "" if ok else reason, errors)


def seat_criterion(relative, base, mesh) -> Outcome:
    """The seat down on all four pegs: resting on the base with its holes around them."""
    return _placed_within(relative, mesh, SEAT_LATERAL_M, SEAT_VERTICAL_M, 2.0, "not_on_pegs")


def backrest_criterion(relative, base, mesh) -> Outcome:
    return _placed_within(
        relative, mesh, BACKREST_LATERAL_M, BACKREST_VERTICAL_M, BACKREST_TILT_DEG, "backrest_misplaced"
    )


@dataclass(frozen=True)
class Task:
    name: str
    parts: tuple[tuple[str, trimesh.Trimesh], ...]  # (name, assembled mesh in metres)
    steps: tuple[int, ...]  # moving part per step; part 0 (the base) stands assembled from the start
    grasps: dict[int, np.ndarray]  # moving part index -> grasp (4, 4)
    #: Each finger's opening (m) while holding the part: clear of its sides by a millimetre.
    hold_widths: dict[int, float]
    criteria: dict[int, Criterion]  # moving part index -> its step's success criterion
    #: Moving part index -> its insertion axis (3,), unit, out of the assembly: the arm brings
    #: the part in along it and retreats along it; +z where not given.
    axes: dict[int, np.ndarray] = field(default_factory=dict)

    def axis(self, part: int) -> np.ndarray:
        return np.asarray(self.axes.get(part, (0.0, 0.0, 1.0)), dtype=np.float64)

    @cached_property
    def canonical(self) -> CanonicalTransform:
        """The assembled object's canonical frame (DESIGN 3.1; the task frame is z up already)."""
        return canonical_transform(np.concatenate([m.vertices for _, m in self.parts]))

    @property
    def size_m(self) -> float:
        """The assembled object's longest bounding-box side (m): the canonical unit."""
        return 1.0 / self.canonical.scale


# ----------------------------------------------------------------------------- the tasks
FINGER_GAP_M = 0.001


def insert_plug() -> Task:
    dims = task_insert_plug.PlugDims()
    parts = tuple(task_insert_plug.build(None))
    x0, top = task_insert_plug.socket_centres(dims)[task_insert_plug.PLUG_SOCKET], dims.strip_height
    # the fingers' tips (a third of their length below the TCP) stay 6 mm above the strip
    grasp = grasp_at((x0, 0.0, top + dims.body_z - 0.002))
    return Task("insert_plug", parts, (1,), {1: grasp}, {1: dims.body_y / 2 + FINGER_GAP_M}, {1: plug_criterion})


def store_cans() -> Task:
    dims = task_store_cans.CansDims()
    parts = tuple(task_store_cans.build(None))
    grasps, widths = {}, {}
    for i, (_, sx, sy) in enumerate(task_store_cans.COMPARTMENTS, start=1):
        cx, cy = task_store_cans.compartment_centre(dims, sx, sy)
        # near the can's top, fingertips above the walls; closing along the diagonal keeps
        # the fingers clear of the cans already stored
        grasps[i] = grasp_at((cx, cy, dims.floor + dims.can_height - 0.012), 45.0)
        widths[i] = task_store_cans.CAN_DIAMETER / 2 + FINGER_GAP_M
    return Task("store_cans", parts, (1, 2, 3, 4), grasps, widths, dict.fromkeys(grasps, can_criterion))


def insert_flower() -> Task:
    dims = task_insert_flower.FlowerDims()
    parts, rest = task_insert_flower.assembled(dims)
    # on the straight stem, 4 cm above the lip when upright; the stem comes in along itself
    grasp = rest @ grasp_at((0.0, 0.0, task_insert_flower.VASE_HEIGHT + 0.04))
    return Task(
        "insert_flower",
        tuple(parts),
        (1,),
        {1: grasp},
        {1: dims.stem_radius + FINGER_GAP_M},
        {1: flower_criterion},
        {1: rest[:3, 2]},
    )


def build_blocks() -> Task:
    dims = task_build_blocks.BlocksDims()
    parts = tuple(task_build_blocks.build(None))
    seat_top = dims.base_height + dims.seat_thickness
    grasps = {
        1: grasp_at((0.0, 0.0, seat_top - 0.002)),
        2: grasp_at((0.0, dims.width / 2 - dims.backrest_depth / 2, seat_top + dims.backrest_height - 0.01)),
    }
    widths = {1: dims.width / 2 + FINGER_GAP_M, 2: dims.backrest_depth / 2 + FINGER_GAP_M}
    return Task("build_blocks", parts, (1, 2), grasps, widths, {1: seat_criterion, 2: backrest_criterion})


TASKS: dict[str, Callable[[], Task]] = {
    "insert_plug": insert_plug,
    "store_cans": store_cans,
    "insert_flower": insert_flower,
    "build_blocks": build_blocks,
}
