"""No stage exits 0 having produced nothing from non-empty input.

A stage that ends with an empty output (a source whose every object was rejected, a split
with no steps) raises :class:`EmptyOutputError` naming the cause, after writing its report so
the cause can be read. The rare run where that is intended sets ``ASSEMLM_ALLOW_EMPTY=1``
(the stage commands' ``--allow-empty`` flag sets it; it also passes through ``dvc repro``).
"""

from __future__ import annotations

import os

ALLOW_EMPTY_ENV = "ASSEMLM_ALLOW_EMPTY"


class EmptyOutputError(ValueError):
    """A stage produced nothing (or an empty part) from non-empty input; the message says why."""


def empty_allowed() -> bool:
    """True when ``ASSEMLM_ALLOW_EMPTY`` is set to a true value (1, true, yes)."""
    return os.environ.get(ALLOW_EMPTY_ENV, "").strip().lower() in ("1", "true", "yes")


def require_output(problems: list[str], hint: str) -> list[str]:
    """Raise :class:`EmptyOutputError` listing ``problems`` (one line each) and ``hint``
    unless there are none or empty outputs are allowed; returns ``problems`` (for warnings)."""
    if problems and not empty_allowed():
        lines = "\n  ".join(problems)
        raise EmptyOutputError(
            f"empty output:\n  {lines}\n{hint} (set {ALLOW_EMPTY_ENV}=1 or pass --allow-empty if this is intended)"
        )
    return problems
