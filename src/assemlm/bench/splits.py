"""Object-level splits (DESIGN 7): never by step."""

from __future__ import annotations

from typing import Literal

from assemlm.seeding import stable_fraction

Split = Literal["train", "test", "zeroshot"]
SPLITS: tuple[Split, ...] = ("train", "test", "zeroshot")
#: Sources evaluated zero-shot only: never in train or test.
ZERO_SHOT_SOURCES = frozenset({"ikea_manual"})


def split_of(source: str, object_id: str, test_fraction: float, official: Split | None = None) -> Split:
    """The source's ``official`` split when it has one; ``zeroshot`` for zero-shot sources;
    else ``test`` for a stable ``test_fraction`` of objects (hash of source and id), else
    ``train``."""
    if official is not None:
        return official
    if source in ZERO_SHOT_SOURCES:
        return "zeroshot"
    return "test" if stable_fraction("split", source, object_id) < test_fraction else "train"
