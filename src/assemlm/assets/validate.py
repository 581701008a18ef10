"""Checks run on every object before it enters the store.

- Part checks (any frame): at least 2 parts; no empty, non-finite or malformed mesh; no
  zero-area part; no part that is no solid (fewer than ``MIN_FACES`` triangles, or flat); no
  mixed scales (two parts whose sizes differ more than ``MAX_PART_RATIO`` times; reported
  first, since the smaller part of such a pair can be below the zero-area tolerance once the
  object is normalized). Safe repairs, each recorded: drop degenerate and duplicate faces,
  merge duplicate vertices, drop unreferenced vertices, make the winding consistent and closed
  meshes outward-facing. Repairs never move a vertex.
- Object size (when the source gives its unit): the assembled object's longest box side in
  metres (``scale_m``) within ``SIZE_RANGE_M``.
- Object checks (canonical frame, DESIGN 3.1/3.3): the meshes are in the canonical frame, the
  contact graph (min distance between surface samples < ``contact_tau``, canonical units)
  reaches every part from the base (the part with the lowest min z), and no two closed
  parts overlap by more than ``PENETRATION_TOL`` of the smaller one's volume. Watertight
  pairs: exact boolean intersection with manifold3d. Closed parts that are no manifold (edges
  shared by four faces, overlapping components: manifold3d refuses them): the share of
  ``OVERLAP_SAMPLES`` uniform points in the two bounding boxes' intersection inside both, by
  generalised winding numbers (``geometry.containment``). Open parts have no inside and are
  not checked for overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.sparse.csgraph import breadth_first_order

from assemlm.geometry.containment import inside, is_closed
from assemlm.geometry.distances import min_distance_matrix
from assemlm.geometry.sampling import sample_surface

#: Area-weighted surface samples per part for the contact test.
CONTACT_SAMPLES = 2048
#: Tolerance (canonical units) of the canonical-frame check.
FRAME_TOL = 1e-6
#: A part with less surface than this (squared mesh units) counts as zero-area.
MIN_AREA = 1e-12
#: Largest allowed overlap of two parts, as a share of the smaller part's volume.
PENETRATION_TOL = 0.01
#: Uniform points per overlap estimate of two closed parts that are no manifold (and per
#: volume estimate of such a part): the standard error is at most 0.5 / sqrt(n) of the box.
OVERLAP_SAMPLES = 1024
#: Fewest triangles of a solid part (a tetrahedron, the simplest closed solid, has 4).
MIN_FACES = 4
#: A part is flat (no volume) when the RMS distance of its vertices from their best-fit plane
#: is below this share of their RMS spread along the main axis (real IKEA panels: >= 2e-3).
FLAT_TOL = 1e-6
#: Plausible sizes (metres) of an assembled object, its longest box side: from a 1 mm part
#: set to a 100 m structure. Outside, the unit is wrong (mm read as m is 1000x) or the mesh is
#: no object a robot assembles.
SIZE_RANGE_M = (1e-3, 100.0)
#: Largest ratio between the sizes (longest box side) of two parts of one object: a 0.1 mm
#: part in a 1 m object (real IKEA objects: at most 236, a 2 mm part of a 0.5 m desk).
MAX_PART_RATIO = 1e4


@dataclass
class ValidationResult:
    """``ok`` when ``reasons`` is empty; ``meshes`` are the (repaired) part meshes."""

    reasons: list[str] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)
    meshes: list[trimesh.Trimesh] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.reasons


def _label(names: list[str], index: int) -> str:
    return f"part {names[index]!r} (index {index})"


def default_names(count: int) -> list[str]:
    return [f"part_{i}" for i in range(count)]


# ----------------------------------------------------------------------------- parts
def part_problems(mesh: trimesh.Trimesh) -> list[str]:
    """What makes one raw mesh unusable: empty, non-finite, malformed faces."""
    vertices = np.asarray(mesh.vertices)
    faces = np.asarray(mesh.faces)
    if len(vertices) == 0 or len(faces) == 0:
        return [f"empty mesh ({len(vertices)} vertices, {len(faces)} faces)"]
    problems = []
    bad = int((~np.isfinite(vertices)).any(axis=1).sum())
    if bad:
        problems.append(f"non-finite vertex coordinates (NaN/inf) in {bad} vertices")
    if faces.ndim != 2 or faces.shape[1] != 3:
        problems.append(f"faces are not triangles (shape {faces.shape})")
    elif faces.min() < 0 or faces.max() >= len(vertices):
        problems.append(f"face indices out of range for {len(vertices)} vertices")
    return problems


def repair_part(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, list[str]]:
    """A copy of a finite, well-formed mesh with degenerate/duplicate faces and duplicate/
    unreferenced vertices removed, plus a description of each repair made. Vertex
    coordinates are never changed; an intact mesh comes back unchanged."""
    mesh = mesh.copy()
    repairs: list[str] = []
    degenerate = ~mesh.nondegenerate_faces()
    if degenerate.any():
        mesh.update_faces(~degenerate)
        repairs.append(f"removed {int(degenerate.sum())} degenerate faces")
    n_before = len(mesh.vertices)
    if len(np.unique(mesh.vertices, axis=0)) < n_before:
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
        repairs.append(f"merged {n_before - len(mesh.vertices)} duplicate vertices")
    duplicate = ~mesh.unique_faces()
    if duplicate.any():
        mesh.update_faces(~duplicate)
        repairs.append(f"removed {int(duplicate.sum())} duplicate faces")
    referenced = np.zeros(len(mesh.vertices), dtype=bool)
    referenced[mesh.faces.ravel()] = True
    if not referenced.all():
        mesh.remove_unreferenced_vertices()
        repairs.append(f"removed {int((~referenced).sum())} unreferenced vertices")
    repairs += _repair_orientation(mesh)
    return mesh, repairs


def _repair_orientation(mesh: trimesh.Trimesh) -> list[str]:
    """Make the face winding consistent (e.g. after dropping one copy of each face of a
    double-sided mesh) and point a closed mesh's normals outwards, in place."""
    repairs = []
    if len(mesh.faces) and not mesh.is_winding_consistent:
        before = mesh.faces.copy()
        trimesh.repair.fix_winding(mesh)
        flipped = int((mesh.faces != before).any(axis=1).sum())
        if flipped:
            repairs.append(f"flipped {flipped} faces to a consistent winding")
    if mesh.is_watertight and mesh.is_winding_consistent and mesh.volume < 0:
        mesh.invert()
        repairs.append("inverted all faces (normals pointed inwards)")
    return repairs


def part_size(mesh: trimesh.Trimesh) -> float:
    """The longest bounding-box side of a well-formed mesh's face vertices (mesh units)."""
    return float(np.ptp(np.asarray(mesh.vertices)[np.asarray(mesh.faces).ravel()], axis=0).max())


def solid_problem(mesh: trimesh.Trimesh) -> str | None:
    """Why a repaired part with surface is no solid (too few triangles, or flat); ``None``
    when it may be one."""
    n = len(mesh.faces)
    if n == 1:
        return "a single triangle, not a solid part"
    if n < MIN_FACES:
        return f"only {n} triangles, not a solid part (a closed solid has at least {MIN_FACES})"
    spread = np.linalg.eigvalsh(np.cov(np.asarray(mesh.vertices).T))  # ascending variances
    if spread[0] <= FLAT_TOL**2 * spread[-1]:
        return "flat (every vertex in one plane, no volume), not a solid part"
    return None


def mixed_scale_problems(sizes: dict[int, float], names: list[str], metres_per_unit: float | None = None) -> list[str]:
    """One reason when the largest and smallest of ``sizes`` (part index -> :func:`part_size`,
    mesh units) differ more than ``MAX_PART_RATIO`` times, in metres when the unit is known."""
    if len(sizes) < 2:
        return []
    big, small = max(sizes, key=sizes.get), min(sizes, key=sizes.get)
    if sizes[big] <= MAX_PART_RATIO * sizes[small]:
        return []
    unit, factor = ("m", metres_per_unit) if metres_per_unit else ("units", 1.0)
    ratio = sizes[big] / sizes[small] if sizes[small] > 0 else float("inf")
    return [
        f"mixed scales: {_label(names, big)} is {sizes[big] * factor:.4g} {unit} across, "
        f"{_label(names, small)} is {sizes[small] * factor:.4g} {unit} across "
        f"(ratio {ratio:.3g}; at most {MAX_PART_RATIO:g} within one object)"
    ]


def size_problems(scale_m: float | None) -> list[str]:
    """The object's size ``scale_m`` (metres per canonical unit, i.e. its longest box side in
    metres; ``None``: unit unknown, not checked) outside ``SIZE_RANGE_M``."""
    lo, hi = SIZE_RANGE_M
    if scale_m is None or lo <= scale_m <= hi:
        return []
    return [f"implausible size: the object is {scale_m:.4g} m across (plausible: {lo:g} m to {hi:g} m; a wrong unit?)"]


def check_parts(
    meshes: list[trimesh.Trimesh], names: list[str] | None = None, metres_per_unit: float | None = None
) -> ValidationResult:
    """Part checks and safe repairs (works in any frame and unit; ``metres_per_unit`` only
    words the mixed-scales reason in metres)."""
    names = names or default_names(len(meshes))
    result = ValidationResult()
    if len(meshes) < 2:
        result.reasons.append(f"fewer than 2 parts ({len(meshes)})")
    part_reasons: list[str] = []
    sizes: dict[int, float] = {}
    for i, mesh in enumerate(meshes):
        problems = part_problems(mesh)
        if problems:
            part_reasons += [f"{_label(names, i)}: {p}" for p in problems]
            result.meshes.append(mesh)
            continue
        sizes[i] = part_size(mesh)  # before repairs, which can merge a tiny part away
        repaired, repairs = repair_part(mesh)
        result.repairs += [f"{_label(names, i)}: {r}" for r in repairs]
        result.meshes.append(repaired)
        if len(repaired.faces) == 0 or repaired.area < MIN_AREA:
            part_reasons.append(f"{_label(names, i)}: zero surface area")
        elif problem := solid_problem(repaired):
            part_reasons.append(f"{_label(names, i)}: {problem}")
    result.reasons += mixed_scale_problems(sizes, names, metres_per_unit) + part_reasons
    return result


# ----------------------------------------------------------------------------- object
def canonical_frame_problems(meshes: list[trimesh.Trimesh], tol: float = FRAME_TOL) -> list[str]:
    """Deviations from DESIGN 3.1 of the assembled meshes (canonical units)."""
    vertices = np.concatenate([np.asarray(m.vertices) for m in meshes])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    problems = []
    longest = float((hi - lo).max())
    if abs(longest - 1.0) > tol:
        problems.append(f"not in the canonical frame: longest box side {longest:.9g}, expected 1")
    centre = (lo[:2] + hi[:2]) / 2
    if np.abs(centre).max() > tol:
        problems.append(f"not in the canonical frame: box centre xy {centre.tolist()}, expected 0")
    if abs(lo[2]) > tol:
        problems.append(f"not in the canonical frame: lowest z {lo[2]:.9g}, expected 0")
    return problems


def part_seed(seed: int, index: int) -> int:
    """The sampling seed of part ``index`` of an object whose seed is ``seed``."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def base_part(meshes: list[trimesh.Trimesh]) -> int:
    """DESIGN 3.3 step 0: the part with the lowest min z (ties: lower index)."""
    return int(np.argmin([float(np.asarray(m.vertices)[:, 2].min()) for m in meshes]))


def contact_problems(
    meshes: list[trimesh.Trimesh],
    names: list[str],
    contact_tau: float,
    samples: int = CONTACT_SAMPLES,
    seed: int = 0,
) -> list[str]:
    """One reason naming every part the contact graph never reaches from the base part.

    Contact (DESIGN 3.3): min distance between the parts' surface samples < ``contact_tau``
    (canonical units; the meshes must be in the canonical frame).
    """
    clouds = [sample_surface(m, samples, part_seed(seed, i)) for i, m in enumerate(meshes)]
    distances = min_distance_matrix(clouds)
    adjacency = (distances < contact_tau) & ~np.eye(len(meshes), dtype=bool)
    base = base_part(meshes)
    reached = breadth_first_order(adjacency.astype(np.int8), base, directed=False, return_predecessors=False)
    missing = sorted(set(range(len(meshes))) - {int(i) for i in reached})
    if not missing:
        return []
    gaps = []
    for i in missing:
        others = [j for j in range(len(meshes)) if j != i]
        gaps.append(f"{_label(names, i)} (nearest part {distances[i, others].min():.4g} away)")
    return [
        f"disconnected: {', '.join(gaps)} not in contact with the assembly grown from "
        f"{_label(names, base)} (contact_tau {contact_tau:g} canonical units)"
    ]


def _boxes_overlap(a: trimesh.Trimesh, b: trimesh.Trimesh) -> bool:
    (alo, ahi), (blo, bhi) = a.bounds, b.bounds
    return bool(np.all(alo < bhi) and np.all(blo < ahi))


def _box_samples(lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(lo, hi, (OVERLAP_SAMPLES, 3))


def solid_volume(mesh: trimesh.Trimesh, seed: int = 0) -> float:
    """Volume (cubed mesh units) of a closed ``mesh``: exact for a watertight one, else the
    share of box samples inside it (winding numbers) times its bounding box's volume."""
    if mesh.is_watertight:
        return float(abs(mesh.volume))
    lo, hi = mesh.bounds
    return float(inside(mesh, _box_samples(lo, hi, seed)).mean() * np.prod(hi - lo))


def overlap_volume(a: trimesh.Trimesh, b: trimesh.Trimesh, seed: int = 0) -> float:
    """Volume (cubed mesh units) of closed ``a`` ∩ ``b``: exact when both are watertight,
    else the share of samples in the bounding boxes' intersection inside both (seeded)."""
    if not _boxes_overlap(a, b):
        return 0.0
    if a.is_watertight and b.is_watertight:
        shared = trimesh.boolean.intersection([a, b], engine="manifold")
        return float(abs(shared.volume)) if len(shared.faces) else 0.0
    lo, hi = np.maximum(a.bounds[0], b.bounds[0]), np.minimum(a.bounds[1], b.bounds[1])
    first, second = sorted((a, b), key=lambda m: len(m.faces))  # the cheaper test first
    points = _box_samples(lo, hi, seed)
    in_first = points[inside(first, points)]
    return float(inside(second, in_first).sum() / len(points) * np.prod(hi - lo))


def overlap_fraction(a: trimesh.Trimesh, b: trimesh.Trimesh, seed: int = 0, smaller: float | None = None) -> float:
    """:func:`overlap_volume` over the smaller :func:`solid_volume` (0 for disjoint boxes);
    ``smaller``: that volume where the caller knows it."""
    if not _boxes_overlap(a, b):
        return 0.0
    if smaller is None:
        smaller = min(solid_volume(a, seed), solid_volume(b, seed))
    return overlap_volume(a, b, seed) / smaller if smaller > 0 else 0.0


def penetration_problems(
    meshes: list[trimesh.Trimesh], names: list[str], tol: float = PENETRATION_TOL, seed: int = 0
) -> list[str]:
    """One reason per pair of closed parts overlapping by more than ``tol`` of the smaller
    part's volume."""
    closed = [i for i, m in enumerate(meshes) if is_closed(m)]
    volumes: dict[int, float] = {}

    def volume(i: int) -> float:  # sampled for parts that are no manifold: once per part
        if i not in volumes:
            volumes[i] = solid_volume(meshes[i], seed)
        return volumes[i]

    problems = []
    for k, i in enumerate(closed):
        for j in closed[k + 1 :]:
            if not _boxes_overlap(meshes[i], meshes[j]):
                continue
            fraction = overlap_fraction(meshes[i], meshes[j], seed, min(volume(i), volume(j)))
            if fraction > tol:
                problems.append(
                    f"interpenetration: {_label(names, i)} and {_label(names, j)} overlap by "
                    f"{100 * fraction:.2f}% of the smaller volume (tolerance {100 * tol:g}%)"
                )
    return problems


def validate_object(
    meshes: list[trimesh.Trimesh],
    names: list[str] | None,
    contact_tau: float,
    samples: int = CONTACT_SAMPLES,
    seed: int = 0,
    scale_m: float | None = None,
) -> ValidationResult:
    """All checks of an object whose parts ``meshes`` are in the canonical frame (assembled);
    ``scale_m``: metres per canonical unit (``None``: unknown, the size is not checked).

    The frame and contact checks run only when every part passes the part checks.
    """
    names = names or default_names(len(meshes))
    if len(names) != len(meshes):
        raise ValueError(f"{len(names)} names for {len(meshes)} meshes")
    result = check_parts(meshes, names, scale_m)
    result.reasons += size_problems(scale_m)
    if result.ok:
        result.reasons += canonical_frame_problems(result.meshes)
    if result.ok:
        result.reasons += contact_problems(result.meshes, names, contact_tau, samples, seed)
    if result.ok:
        result.reasons += penetration_problems(result.meshes, names, seed=seed)
    return result
