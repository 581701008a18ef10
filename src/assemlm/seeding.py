"""Stable seeds: every random choice derives from ``params.seed`` and stable ids (DESIGN 10)."""

from __future__ import annotations

import hashlib


def stable_seed(*parts: object) -> int:
    """A 63-bit seed from the parts' string forms (independent of Python's hash salt)."""
    key = "\x1f".join(str(p) for p in parts).encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:8], "little") >> 1


def stable_fraction(*parts: object) -> float:
    """A number in [0, 1) fixed by the parts, for hash-based splits."""
    return stable_seed(*parts) / 2**63
