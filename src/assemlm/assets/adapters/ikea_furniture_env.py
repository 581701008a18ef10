"""IKEA Furniture Assembly Environment (Lee et al., ICRA 2021): its MuJoCo furniture models.

Layout of the repository's ``furniture/env/models/assets/objects/`` folder; the source root is
that folder or its parent::

    objects/<name>.xml            one MuJoCo model per object: id <name>
    objects/<name>/<part>.stl     its part meshes (a model may use another model's folder)

Only the XML files directly in ``objects/`` are models (natural order); subfolders, such as
the repository's ``incomplete/`` drafts, are not searched. A model without mesh parts (the
environment's ``block.xml`` and ``three_blocks*.xml`` test scenes) is a rejection.

What a model gives (read with :mod:`xml.etree.ElementTree`; errors name the file and line):

- ``<asset><mesh name file scale>``: the mesh file, relative to the XML's folder (or to the
  ``<compiler>``'s ``meshdir``, else ``assetdir``), scaled per axis by ``scale`` (default
  ``1 1 1``; a negative scale, a mirror in MuJoCo, is refused); its default name is the file
  stem, as in MuJoCo.
- Every ``<body>`` under ``<worldbody>``, nested ones included, that holds a mesh geom
  (``type="mesh"``, or a ``mesh`` and no ``type``) is one part: the union of its mesh geoms
  (mesh geoms directly in ``<worldbody>`` form a part too). A vertex ``v`` of a geom's file
  is placed at ``T_outermost ... T_body T_geom (scale * v)``, where each ``T`` is the
  element's ``pos`` (default 0) and ``quat`` (w, x, y, z, normalized as MuJoCo does; default
  identity). MuJoCo recentres a mesh when it compiles the model and offsets the geom frame
  to compensate, so this is where the simulator shows the file's vertices. ``euler``,
  ``axisangle``, ``xyaxes`` and ``zaxis`` orientations are refused: their angle unit and
  sequence come from the ``<compiler>`` of the scene that includes the model. So are what
  would move parts unseen: ``<include>``, ``<frame>``, ``<replicate>``, ``<attach>``, geom and
  mesh defaults, ``class``/``childclass`` and ``<compiler coordinate="global">``.
- Ignored: primitive geoms (the ``noviz_collision`` boxes and cylinders), sites
  (``conn_site`` connection points), bodies without a mesh geom, welds, materials, colours
  (``desk_mikael_1064``'s top is drawn with alpha 0, yet it is a welded part) and the
  ``<custom>`` initial poses of the environment's scenes.
- Frame: z up; metres after the mesh scale (the simulator's unit), so ``metres_per_unit`` is
  always 1 and there is no ``units`` option.

Part names: the stem of the part's mesh file (``leg1``, ``table``, ``0``); a body with several
mesh geoms joins its stems with ``+`` in geom order. A file placed by several bodies (the five
boxes of ``shelf_ivar_0678``) gives parts of the same name.

Assembled check: the body poses as written are the layout the model starts in; in some models
the parts lie apart (a partial or exploded layout). A part whose nearest other part is farther
than :data:`ASSEMBLED_GAP` of the longest side of the object's bounding box (the canonical
unit, DESIGN 3.1) is a rejection naming it. Distances are between point sets of each part
(its vertices and :data:`GAP_SAMPLES` area-weighted surface samples); points lie on the
surfaces, so a measured gap is never smaller than the true one and no part farther than the
limit passes. Measured so, every model of the shared snapshot that has its meshes is
assembled (largest gap 0.2% of the longest side); a sparser point set (every k-th vertex,
about 3,000 per part) overstates the gaps of large flat parts and counts 45 of the 64 models
assembled, as the shared data's README does.

Category: the longest ``_``-token prefix of the model name in :data:`CATEGORY_OF_PREFIX`
(``swivel_chair_0700`` -> chair, ``bookcase_billy_0190`` -> shelf); a name without a known
prefix is a rejection. Product: the IKEA product name, the token after that prefix in names
of the form ``<prefix>_<product>[_<words>]_<number>`` (``table_billsta_round_0189`` ->
``billsta``); ``None`` for the environment's generic models (``swivel_chair_0700``,
``tvunit_0406``, ``toy_table``). No explicit order: the welds pair parts but give no sequence,
so contacts decide (DESIGN 3.3).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from xml.etree import ElementTree
from xml.parsers import expat

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field

from assemlm.assets.adapters._layouts import (
    load_part,
    no_objects,
    require_dir,
    safe_id,
    select_categories,
    union,
    unique_refs,
    visible,
)
from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, RawObject
from assemlm.geometry.distances import min_distance_matrix
from assemlm.geometry.rotations import quaternion_to_matrix
from assemlm.geometry.sampling import sample_surface

LICENSE = "MIT"
ATTRIBUTION = "CLVR lab, USC (IKEA Furniture Assembly Environment, Lee et al., ICRA 2021)"
LAYOUT = "objects/<name>.xml with objects/<name>/*.stl (root: objects/ or its parent)"
OBJECTS_DIR = "objects"

Category = Literal["bed", "bench", "box", "cabinet", "chair", "desk", "shelf", "table", "tvunit"]
#: Model name prefix (one or two ``_`` tokens) -> category. Bookcases are shelves (as in
#: IKEA-Manual); the swivel chair and the toy table keep their kind.
CATEGORY_OF_PREFIX: dict[str, Category] = {
    "bed": "bed",
    "bench": "bench",
    "bookcase": "shelf",
    "box": "box",
    "cabinet": "cabinet",
    "chair": "chair",
    "desk": "desk",
    "shelf": "shelf",
    "swivel_chair": "chair",
    "table": "table",
    "toy_table": "table",
    "tvunit": "tvunit",
}
#: Largest allowed gap from a part to its nearest other part, as a share of the longest side
#: of the object's bounding box.
ASSEMBLED_GAP = 0.02
#: Surface samples per part (beside its vertices) for the assembled check.
GAP_SAMPLES = 2048
#: Orientation attributes refused (see the module docstring).
UNSUPPORTED_ORIENTATIONS = ("euler", "axisangle", "xyaxes", "zaxis")
#: Elements refused (path from the root -> what it brings), as they would move or add parts
#: unseen.
UNSUPPORTED_ELEMENTS = {
    ".//include": "an included file",
    ".//frame": "a pose frame",
    ".//replicate": "replicated bodies",
    ".//attach": "an attached model",
    ".//default//geom": "geom defaults",
    ".//default//mesh": "mesh defaults",
    ".//*[@class]": "a default class",
    ".//*[@childclass]": "a default class",
    "compiler[@coordinate='global']": "global coordinates",
}
#: The category of a model whose name has no known prefix (it is rejected when loaded).
UNKNOWN_CATEGORY = "unknown"
_NUMBER = re.compile(r"\d+")


class Options(BaseModel):
    """``categories``: the categories to ingest (empty: all). No ``units``: the models are in
    metres."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    categories: list[Category] = Field(default=[], description="Categories to ingest (empty: all).")


# ----------------------------------------------------------------------------- names
def category_prefix(name: str) -> str | None:
    """The longest ``_``-token prefix of the model ``name`` in :data:`CATEGORY_OF_PREFIX`."""
    tokens = name.lower().split("_")
    for size in (2, 1):
        prefix = "_".join(tokens[:size])
        if len(tokens) >= size and prefix in CATEGORY_OF_PREFIX:
            return prefix
    return None


def product_of(name: str) -> str | None:
    """The IKEA product in the model ``name`` (lower case), or ``None`` (see the module docstring)."""
    prefix = category_prefix(name)
    if prefix is None:
        return None
    rest = name.lower().split("_")[prefix.count("_") + 1 :]
    if len(rest) < 2 or not _NUMBER.fullmatch(rest[-1]) or not rest[0].isalpha():
        return None
    return rest[0]


# ----------------------------------------------------------------------------- XML
@dataclass(frozen=True)
class Model:
    """A parsed model file: its root element and the line of every element."""

    path: Path
    root: ElementTree.Element
    lines: dict[ElementTree.Element, int]

    def at(self, element: ElementTree.Element) -> str:
        """``<file>:<line>`` of ``element``, for messages."""
        return f"{self.path}:{self.lines.get(element, '?')}"


def read_model(path: Path) -> Model:
    """The MuJoCo model in ``path``; malformed XML or another root raises :class:`AdapterError`
    naming the file and the line."""
    builder = ElementTree.TreeBuilder()
    parser = expat.ParserCreate()
    lines: dict[ElementTree.Element, int] = {}

    def start(tag: str, attrs: dict[str, str]) -> None:
        lines[builder.start(tag, attrs)] = parser.CurrentLineNumber

    parser.StartElementHandler = start
    parser.EndElementHandler = builder.end
    try:
        parser.Parse(Path(path).read_bytes(), True)
    except expat.ExpatError as exc:
        raise AdapterError(
            f"{path}:{exc.lineno}: malformed XML ({expat.ErrorString(exc.code)}, column {exc.offset + 1})"
        ) from None
    root = builder.close()
    if root.tag != "mujoco":
        raise AdapterError(f"{path}:{lines[root]}: root element <{root.tag}>, expected <mujoco> (a MuJoCo model)")
    model = Model(Path(path), root, lines)
    refuse_unsupported(model)
    return model


def refuse_unsupported(model: Model) -> None:
    """:class:`AdapterError` at the first of :data:`UNSUPPORTED_ELEMENTS` the model holds."""
    for where, what in UNSUPPORTED_ELEMENTS.items():
        element = model.root.find(where)
        if element is not None:
            raise AdapterError(
                f"{model.at(element)}: <{element.tag}> ({what}) is not supported by adapter 'ikea_furniture_env'"
            )


def numbers(model: Model, element: ElementTree.Element, attribute: str, default: str, size: int) -> np.ndarray:
    """The ``size`` numbers of ``attribute`` (``default`` when absent) -> ``(size,)`` float64."""
    text = element.get(attribute, default)
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        values = np.array([])
    if values.shape != (size,) or not np.isfinite(values).all():
        raise AdapterError(f"{model.at(element)}: <{element.tag}> {attribute}={text!r} is not {size} finite numbers")
    return values


def local_pose(model: Model, element: ElementTree.Element) -> np.ndarray:
    """(4, 4) pose of a body or geom in its parent's frame, from ``pos`` and w-first ``quat``."""
    refused = [a for a in UNSUPPORTED_ORIENTATIONS if a in element.attrib]
    if refused:
        raise AdapterError(
            f"{model.at(element)}: <{element.tag} {element.get('name', '')}> sets "
            f"{refused[0]!r}; only pos and quat orientations are supported"
        )
    quat = numbers(model, element, "quat", "1 0 0 0", 4)
    if np.linalg.norm(quat) < 1e-12:
        raise AdapterError(f"{model.at(element)}: <{element.tag}> quat {element.get('quat')!r} is zero")
    pose = np.eye(4)
    pose[:3, :3] = quaternion_to_matrix(quat)
    pose[:3, 3] = numbers(model, element, "pos", "0 0 0", 3)
    return pose


@dataclass(frozen=True)
class MeshAsset:
    """An ``<asset><mesh>``: its file and per-axis ``scale`` (3,)."""

    name: str
    file: Path
    scale: np.ndarray


@dataclass(frozen=True)
class PartSpec:
    """One mesh body: its name and ``(mesh, (4, 4) model-frame pose of the geom)`` per mesh geom."""

    body: str
    geoms: list[tuple[MeshAsset, np.ndarray]]

    @property
    def name(self) -> str:
        return "+".join(mesh.file.stem for mesh, _ in self.geoms)


def mesh_folder(model: Model) -> Path:
    """The folder mesh files are relative to: the XML's, joined with the compiler's
    ``meshdir`` (else ``assetdir``) when set."""
    compiler = model.root.find("compiler")
    subfolder = "" if compiler is None else compiler.get("meshdir") or compiler.get("assetdir") or ""
    return model.path.parent / subfolder


def mesh_assets(model: Model) -> dict[str, MeshAsset]:
    """Every ``<asset><mesh>`` of the model by name."""
    folder = mesh_folder(model)
    assets: dict[str, MeshAsset] = {}
    for element in model.root.iterfind("asset/mesh"):
        file = element.get("file")
        if not file:
            raise AdapterError(f"{model.at(element)}: <mesh> without a file")
        name = element.get("name") or Path(file).stem
        if name in assets:
            raise AdapterError(f"{model.at(element)}: a second <mesh> named {name!r}")
        scale = numbers(model, element, "scale", "1 1 1", 3)
        if not (scale > 0).all():
            raise AdapterError(f"{model.at(element)}: <mesh {name}> scale {element.get('scale')!r} is not positive")
        assets[name] = MeshAsset(name, folder / file, scale)
    return assets


def is_mesh_geom(geom: ElementTree.Element) -> bool:
    return geom.get("type") == "mesh" or (geom.get("type") is None and geom.get("mesh") is not None)


def mesh_bodies(
    model: Model, element: ElementTree.Element, parent: np.ndarray
) -> Iterator[tuple[ElementTree.Element, np.ndarray]]:
    """``(body, (4, 4) model-frame pose)`` of ``element``'s child bodies and theirs, depth first."""
    for body in element.iterfind("body"):
        pose = parent @ local_pose(model, body)
        yield body, pose
        yield from mesh_bodies(model, body, pose)


def part_specs(model: Model, assets: dict[str, MeshAsset]) -> list[PartSpec]:
    """One spec per body holding a mesh geom (the world body first), in document order."""
    worldbody = model.root.find("worldbody")
    if worldbody is None:
        return []
    specs = []
    for body, pose in [(worldbody, np.eye(4)), *mesh_bodies(model, worldbody, np.eye(4))]:
        geoms = [g for g in body.iterfind("geom") if is_mesh_geom(g)]
        if geoms:
            specs.append(
                PartSpec(
                    body.get("name", body.tag),
                    [(mesh_of(model, g, assets, body), pose @ local_pose(model, g)) for g in geoms],
                )
            )
    return specs


def mesh_of(
    model: Model, geom: ElementTree.Element, assets: dict[str, MeshAsset], body: ElementTree.Element
) -> MeshAsset:
    name = geom.get("mesh")
    if name not in assets:
        raise AdapterError(
            f"{model.at(geom)}: geom {geom.get('name', '')!r} of body {body.get('name', '')!r} "
            f"names mesh {name!r}, not in <asset> (meshes: {sorted(assets)})"
        )
    return assets[name]


# ----------------------------------------------------------------------------- geometry
def placed_mesh(model: Model, mesh: MeshAsset, pose: np.ndarray) -> trimesh.Trimesh:
    """The file of ``mesh`` scaled per axis, then moved by ``pose`` (4, 4): metres, model frame."""
    try:
        loaded = load_part(mesh.file)
    except AdapterError as exc:
        raise AdapterError(f"{model.path}: mesh {mesh.name!r}: {exc}") from None
    loaded.apply_transform(pose @ np.diag([*mesh.scale, 1.0]))
    return loaded


def require_files(model: Model, specs: list[PartSpec]) -> None:
    """Every mesh file the parts use exists; else :class:`AdapterError` naming the missing ones."""
    missing = sorted({str(m.file) for spec in specs for m, _ in spec.geoms if not m.file.is_file()})
    if missing:
        raise AdapterError(f"{model.path}: mesh file{'s' if len(missing) > 1 else ''} missing: {', '.join(missing)}")


def part_points(mesh: trimesh.Trimesh, seed: int) -> np.ndarray:
    """(N, 3) finite points of a part: its vertices and, when it has area, surface samples."""
    points = np.asarray(mesh.vertices, dtype=np.float64)
    if np.isfinite(mesh.area) and mesh.area > 0:
        points = np.concatenate([points, sample_surface(mesh, GAP_SAMPLES, seed)])
    return points[np.isfinite(points).all(axis=1)]


def layout_gaps(meshes: list[trimesh.Trimesh]) -> tuple[np.ndarray, float]:
    """``(K,)`` distance from each part to its nearest other part (``inf`` beyond the allowed
    gap) and the allowed gap (:data:`ASSEMBLED_GAP` of the longest bounding-box side), metres."""
    clouds = [part_points(m, seed) for seed, m in enumerate(meshes)]
    everything = np.concatenate(clouds)
    allowed = ASSEMBLED_GAP * float(np.ptp(everything, axis=0).max())
    distances = min_distance_matrix(clouds, cutoff=allowed)
    np.fill_diagonal(distances, np.inf)
    return distances.min(axis=1), allowed


def require_assembled(model: Model, specs: list[PartSpec], meshes: list[trimesh.Trimesh]) -> None:
    """Every part within the allowed gap of another; else :class:`AdapterError` naming the
    parts that are apart (a partial or exploded layout) and their bodies."""
    if len(meshes) < 2:
        return
    gaps, allowed = layout_gaps(meshes)
    apart = [f"{spec.name!r} (index {i}, body {spec.body!r})" for i, spec in enumerate(specs) if gaps[i] > allowed]
    if apart:
        raise AdapterError(
            f"{model.path}: not assembled (a partial or exploded layout): part{'s' if len(apart) > 1 else ''} "
            f"{', '.join(apart)} farther than {allowed:.4g} m ({ASSEMBLED_GAP:.0%} of the object's longest "
            "side) from every other part"
        )


# ----------------------------------------------------------------------------- adapter
def objects_dir(root: Path) -> Path:
    """``root`` when it holds model files, else its ``objects/`` folder when that exists."""
    if not model_files(root) and (root / OBJECTS_DIR).is_dir():
        return root / OBJECTS_DIR
    return root


def model_files(folder: Path) -> list[Path]:
    return [p for p in visible(folder) if p.is_file() and p.suffix.lower() == ".xml"]


class IkeaFurnitureEnvAdapter(Adapter):
    name = "ikea_furniture_env"
    Options = Options

    def discover(self, root: Path, options: Options, seed: int) -> list[ObjectRef]:
        root = require_dir(root, self.name)
        refs = []
        for path in model_files(objects_dir(root)):
            prefix = category_prefix(path.stem)
            category = CATEGORY_OF_PREFIX[prefix] if prefix else UNKNOWN_CATEGORY
            refs.append(ObjectRef(safe_id(path.stem), category, path))
        if not refs:
            raise no_objects(root, self.name, LAYOUT)
        return select_categories(unique_refs(refs, root), options.categories)

    def load(self, ref: ObjectRef, options: Options) -> RawObject:
        model = read_model(ref.path)
        specs = part_specs(model, mesh_assets(model))
        if not specs:
            raise AdapterError(f"{ref.path}: no mesh parts (no <body> under <worldbody> holds a mesh geom)")
        if category_prefix(ref.path.stem) is None:
            raise AdapterError(
                f"{ref.path}: the model name {ref.path.stem!r} starts with no known category "
                f"prefix ({sorted(CATEGORY_OF_PREFIX)})"
            )
        require_files(model, specs)
        meshes = [union([placed_mesh(model, mesh, pose) for mesh, pose in spec.geoms]) for spec in specs]
        require_assembled(model, specs, meshes)
        files = dict.fromkeys(str(mesh.file) for spec in specs for mesh, _ in spec.geoms)
        return RawObject(
            object_id=ref.object_id,
            category=ref.category,
            macro_category="furniture",
            parts=[(spec.name, mesh) for spec, mesh in zip(specs, meshes, strict=True)],
            up="z",
            metres_per_unit=1.0,
            license=LICENSE,
            attribution=ATTRIBUTION,
            files=[str(ref.path), *files],
            product=product_of(ref.path.stem),
        )


ADAPTER = IkeaFurnitureEnvAdapter()
