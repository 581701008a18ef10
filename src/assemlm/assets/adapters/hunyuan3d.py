"""Hunyuan3D reconstructions of a user's real parts, one task folder per object.

Layout: ``<root>/<task>/manifest.yaml`` (:class:`Manifest`) and one GLB per part as Hunyuan3D
emits it: glTF y-up, normalized into a unit box around the origin, textured, often with
floating fragments and holes. The object id is the task folder's name. Example manifest::

    category: plug_socket
    macro_category: daily
    parts:
      - file: socket.glb
        name: socket
        size_cm: [8.0, 4.0, 3.0]       # measured box extents x, y, z (part frame), or the longest side
        pose: {position_cm: [0, 0, 1.5]}
      - file: plug.glb
        name: plug
        size_cm: 4.2
        pose: {position_cm: [0, 0, 4.1], rpy_deg: [0, 0, 90]}   # or quaternion_wxyz: [w, x, y, z]
    order: [0, 1]                      # optional explicit assembly order

Each part: read (:func:`~assemlm.assets.meshio.load_mesh`), textures dropped (the store keeps
geometry), cleaned (:func:`~assemlm.assets.cleaning.clean_mesh`), turned from y-up to z-up (its
own frame: GLB +y becomes +z), centred on its bounding box, scaled to ``size_cm`` (three extents:
one factor per axis; one number: the longest side, one factor), then placed by ``pose``: the
part frame's origin (its box centre) at ``position_cm`` in the z-up object frame, rotated by
the quaternion (w, x, y, z) or by roll, pitch, yaw in degrees about the fixed x, y, z axes
(``Rz(yaw) @ Ry(pitch) @ Rx(roll)``). The assembled object is in metres, z up. Every change is
listed in ``RawObject.changes``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import trimesh
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from scipy.spatial.transform import Rotation

from assemlm.assets.adapters.base import Adapter, AdapterError, ObjectRef, Part, RawObject
from assemlm.assets.cleaning import clean_mesh
from assemlm.assets.meshio import MeshReadError, load_mesh
from assemlm.assets.store import MacroCategory
from assemlm.config import ParamsError, format_validation_error, read_yaml
from assemlm.geometry.frames import up_rotation
from assemlm.geometry.rotations import quaternion_to_matrix

MANIFEST = "manifest.yaml"
GLTF_SUFFIXES = (".glb", ".gltf")
CM = 0.01
#: Aspect changes below this are float32 rounding of the GLB, reported as a uniform scale.
ASPECT_NOISE = 1e-4
#: Largest allowed deviation of a quaternion's norm from 1 (catches typos, allows rounding).
QUATERNION_NORM_TOL = 0.01

Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PartPose(_Strict):
    """Where the part's frame (origin: its box centre; axes: the GLB's, turned z-up) sits in
    the z-up object frame: ``position_cm`` and at most one rotation (none: identity)."""

    position_cm: tuple[Finite, Finite, Finite]
    quaternion_wxyz: tuple[Finite, Finite, Finite, Finite] | None = None
    rpy_deg: tuple[Finite, Finite, Finite] | None = None

    @model_validator(mode="after")
    def _one_rotation(self) -> PartPose:
        if self.quaternion_wxyz is not None and self.rpy_deg is not None:
            raise ValueError("give quaternion_wxyz or rpy_deg, not both")
        if self.quaternion_wxyz is not None:
            norm = float(np.linalg.norm(self.quaternion_wxyz))
            if abs(norm - 1) > QUATERNION_NORM_TOL:
                raise ValueError(f"quaternion_wxyz has norm {norm:.4g}, expected 1")
        return self

    def matrix(self) -> np.ndarray:
        """(4, 4) pose in metres."""
        pose = np.eye(4)
        if self.quaternion_wxyz is not None:
            pose[:3, :3] = quaternion_to_matrix(np.array(self.quaternion_wxyz))
        elif self.rpy_deg is not None:
            pose[:3, :3] = Rotation.from_euler("xyz", self.rpy_deg, degrees=True).as_matrix()
        pose[:3, 3] = np.array(self.position_cm) * CM
        return pose


class PartSpec(_Strict):
    """One part: its GLB (relative to the task folder), name, measured size and pose."""

    file: str = Field(min_length=1)
    name: str = Field(min_length=1)
    size_cm: float | tuple[float, float, float] = Field(
        description="Measured box extents [x, y, z] in the part's z-up frame, or its longest side."
    )
    pose: PartPose

    @field_validator("size_cm", mode="before")
    @classmethod
    def _positive_size(cls, value: Any) -> Any:
        values = list(value) if isinstance(value, (list, tuple)) else [value]
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        if (
            len(values) != (3 if isinstance(value, (list, tuple)) else 1)
            or not numbers
            or not all(math.isfinite(v) and v > 0 for v in values)
        ):
            raise ValueError("must be a positive number (the longest side) or three positive numbers [x, y, z]")
        return value

    @model_validator(mode="after")
    def _gltf(self) -> PartSpec:
        if not self.file.lower().endswith(GLTF_SUFFIXES):
            raise ValueError(f"file {self.file!r} is not a GLB/glTF file")
        return self


class Manifest(_Strict):
    """A task's ``manifest.yaml``."""

    category: str = Field(min_length=1)
    macro_category: MacroCategory
    parts: list[PartSpec] = Field(min_length=2)
    order: list[int] | None = None
    license: str = Field(default="unspecified", min_length=1)
    attribution: str = Field(default="Hunyuan3D reconstruction of user-captured parts", min_length=1)

    @model_validator(mode="after")
    def _consistent(self) -> Manifest:
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"part names are not unique: {names}")
        if self.order is not None and sorted(self.order) != list(range(len(self.parts))):
            raise ValueError(f"order must be a permutation of 0..{len(self.parts) - 1}, got {self.order}")
        return self


class Hunyuan3DOptions(_Strict):
    """``floater_share``: bodies below this share of a part's surface area are dropped;
    ``fill_holes``: close holes; ``max_faces``: decimate parts above this face count;
    ``max_aspect_change``: how far measured extents may change a GLB's aspect ratio (larger
    means the size or axes in the manifest do not fit the reconstruction: an error)."""

    floater_share: float = Field(default=0.01, ge=0, lt=1)
    fill_holes: bool = True
    max_faces: int | None = Field(default=None, ge=4)
    max_aspect_change: float = Field(default=0.25, ge=0)


def read_manifest(path: Path) -> Manifest:
    """The validated manifest; :class:`AdapterError` naming the file and each bad key."""
    try:
        return Manifest.model_validate(read_yaml(path))
    except ParamsError as exc:
        raise AdapterError(str(exc)) from None
    except ValidationError as err:
        raise AdapterError(
            format_validation_error(err, str(path)).replace("invalid settings", "invalid manifest")
        ) from None


def scale_factors(extents: np.ndarray, size_cm: float | tuple[float, float, float]) -> np.ndarray:
    """(3,) metres per mesh unit along x, y, z taking box ``extents`` (3,) to the measured size."""
    if isinstance(size_cm, tuple):
        return np.array(size_cm) * CM / extents
    return np.full(3, size_cm * CM / extents.max())


def aspect_change(factors: np.ndarray) -> float:
    """How much per-axis factors distort the shape: max / min - 1 (0 for a uniform scale)."""
    return float(factors.max() / factors.min() - 1)


def glb_mesh(path: Path) -> trimesh.Trimesh:
    """The GLB's triangles as a plain mesh (vertices and faces only)."""
    mesh = load_mesh(path)
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices, np.float64), faces=np.asarray(mesh.faces), process=False)


class Hunyuan3DAdapter(Adapter):
    name = "hunyuan3d"
    Options = Hunyuan3DOptions

    def discover(self, root: Path, options: Hunyuan3DOptions, seed: int) -> list[ObjectRef]:
        root = Path(root)
        if not root.is_dir():
            raise AdapterError(f"{root}: no such folder (expected <task>/{MANIFEST} folders)")
        manifests = sorted(p for p in root.glob(f"*/{MANIFEST}") if p.is_file())
        if not manifests:
            raise AdapterError(f"{root}: no <task>/{MANIFEST} found")
        return [ObjectRef(m.parent.name, _category(m), m) for m in manifests]

    def load(self, ref: ObjectRef, options: Hunyuan3DOptions) -> RawObject:
        manifest = read_manifest(ref.path)
        parts: list[Part] = []
        changes: list[str] = []
        for index, spec in enumerate(manifest.parts):
            mesh, notes = self.load_part(ref.path, index, spec, options)
            parts.append((spec.name, mesh))
            changes += [f"part {spec.name!r}: {note}" for note in notes]
        return RawObject(
            object_id=ref.object_id,
            category=manifest.category,
            macro_category=manifest.macro_category,
            parts=parts,
            up="z",
            metres_per_unit=1.0,
            license=manifest.license,
            attribution=manifest.attribution,
            files=[str(ref.path), *(str(ref.path.parent / p.file) for p in manifest.parts)],
            order=manifest.order,
            changes=changes,
        )

    @staticmethod
    def load_part(
        manifest: Path, index: int, spec: PartSpec, options: Hunyuan3DOptions
    ) -> tuple[trimesh.Trimesh, list[str]]:
        """One part in metres, placed in the z-up object frame, and what was changed."""
        path = manifest.parent / spec.file
        if not path.is_file():
            raise AdapterError(f"{manifest}: parts.{index}.file: no such file {path}")
        try:
            mesh = glb_mesh(path)
        except MeshReadError as exc:
            raise AdapterError(f"{manifest}: parts.{index}.file: {exc}") from None
        mesh, notes = clean_mesh(mesh, options.floater_share, options.fill_holes, options.max_faces)
        upright = np.eye(4)
        upright[:3, :3] = up_rotation("y")
        mesh.apply_transform(upright)
        notes.append("turned from glTF y-up to z-up")
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        if isinstance(spec.size_cm, tuple) and (mesh.extents <= 0).any():
            raise AdapterError(
                f"{manifest}: parts.{index}.size_cm: three extents for a flat mesh "
                f"(extents {mesh.extents.tolist()}); give the longest side only"
            )
        factors = scale_factors(mesh.extents, spec.size_cm)
        distortion = aspect_change(factors)
        if distortion > options.max_aspect_change:
            raise AdapterError(
                f"{manifest}: parts.{index}.size_cm: {np.atleast_1d(spec.size_cm).tolist()} cm changes the "
                f"reconstruction's aspect ratio by {100 * distortion:.1f}% (extents "
                f"{np.round(mesh.extents, 4).tolist()} GLB units; allowed {100 * options.max_aspect_change:g}%): "
                f"check the size and its axis order (x, y, z of the z-up part frame)"
            )
        mesh.apply_transform(np.diag([*factors, 1.0]))
        size = " x ".join(f"{e / CM:.4g}" for e in mesh.extents)
        how = (
            f"{factors.mean():.4g} m per GLB unit"
            if distortion < ASPECT_NOISE
            else (
                f"{' / '.join(f'{f:.4g}' for f in factors)} m per GLB unit along x / y / z, aspect changed by "
                f"{100 * distortion:.2g}%"
            )
        )
        notes.append(f"scaled to {size} cm ({how})")
        mesh.apply_transform(spec.pose.matrix())
        return mesh, notes


def _category(manifest: Path) -> str:
    """The manifest's category for listing (``unknown`` when it cannot be read; load reports why)."""
    try:
        category = read_yaml(manifest).get("category")
    except ParamsError:
        return "unknown"
    return category if isinstance(category, str) and category else "unknown"


ADAPTER = Hunyuan3DAdapter()
