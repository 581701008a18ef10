"""What a procedural generator is and what it returns.

A generator is a seeded function ``build(rng) -> [(part name, mesh), ...]`` with every mesh
watertight, in METRES, z up, in the assembled configuration. :meth:`ProceduralGenerator.generate`
wraps it and checks those promises. Ingestion puts the object in the canonical frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from assemlm.assets.store import MacroCategory

Part = tuple[str, trimesh.Trimesh]
BuildFn = Callable[[np.random.Generator], list[Part]]
OrderFn = Callable[[list[str]], list[int]]


class GeneratorError(RuntimeError):
    """A generator broke its contract (e.g. a non-watertight part)."""


@dataclass(frozen=True)
class ProceduralObject:
    """One generated object: parts in metres, z up, assembled.

    ``order`` is an explicit assembly order (part indices) or ``None`` (the usual case: the
    order then comes from contacts, DESIGN 3.3).
    """

    category: str
    macro_category: MacroCategory
    parts: list[Part]
    order: list[int] | None = None

    @property
    def names(self) -> list[str]:
        return [name for name, _ in self.parts]

    @property
    def meshes(self) -> list[trimesh.Trimesh]:
        return [mesh for _, mesh in self.parts]


@dataclass(frozen=True)
class ProceduralGenerator:
    """A registered category: ``name``, its macro category and the seeded ``build`` function.

    ``order``, when set, maps the generated part names to an explicit assembly order.
    """

    name: str
    macro_category: MacroCategory
    build: BuildFn
    order: OrderFn | None = None
    #: ``build(None)`` gives a fixed reference object (e.g. a real-task set at the paper's
    #: dimensions), which instance 0 then is; other instances are drawn from their seeds.
    exact_first_instance: bool = False

    @property
    def source_file(self) -> str:
        """The module defining ``build``, as a package-relative path (for reports)."""
        return self.build.__module__.replace(".", "/") + ".py"

    def generate(self, rng: np.random.Generator | None) -> ProceduralObject:
        """Build one object from ``rng`` (``None``: the reference object, only where
        ``exact_first_instance``); raises :class:`GeneratorError` if a part is empty,
        not watertight, or names repeat."""
        if rng is None and not self.exact_first_instance:
            raise GeneratorError(f"{self.name}: has no reference object; give a seeded rng")
        parts = self.build(rng)
        names = [name for name, _ in parts]
        if len(set(names)) != len(names):
            raise GeneratorError(f"{self.name}: part names repeat: {names}")
        for name, mesh in parts:
            if len(mesh.faces) == 0 or not mesh.is_watertight:
                raise GeneratorError(f"{self.name}: part {name!r} is empty or not watertight")
        order = self.order(names) if self.order is not None else None
        return ProceduralObject(self.name, self.macro_category, parts, order)
