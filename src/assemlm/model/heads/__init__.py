"""Warm-up pose heads, a registry: ``HEADS`` maps ``warmup.head`` names to
:class:`~assemlm.model.heads.base.PoseHead` classes.

A head is a module here that defines ``HEADS = {"name": HeadClass, ...}``; it is found by
name (no list to edit). Registered: ``mlp`` (:mod:`.mlp`), ``kabsch`` and ``frames``
(:mod:`.vectors`), ``points`` (:mod:`.points`); the module docstring of
:mod:`assemlm.model.warmup` says what each reads and which are equivariant.
"""

from __future__ import annotations

from assemlm.model.heads.base import HeadOutput, PoseHead
from assemlm.registry import plugin_modules

_NOT_HEADS = {"base"}


def _discover() -> dict[str, type[PoseHead]]:
    found: dict[str, type[PoseHead]] = {}
    for module in plugin_modules(__path__, __name__, _NOT_HEADS):
        for name, head in getattr(module, "HEADS", {}).items():
            if name in found:
                raise ValueError(f"pose head {name!r} registered twice ({module.__name__})")
            found[name] = head
    return found


HEADS: dict[str, type[PoseHead]] = _discover()

__all__ = ["HEADS", "HeadOutput", "PoseHead"]
