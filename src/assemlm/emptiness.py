"""No stage exits 0 having produced nothing from non-empty input.

A stage that ends with an empty output (a source whose every object was rejected, a split
with no steps) raises :class:`EmptyOutputError` naming the cause, after writing its report so
the cause can be read. The rare run where that is intended sets ``ASSEMLM_ALLOW_EMPTY=1``
(the stage commands' ``--allow-empty`` flag sets it; it also passes through ``dvc repro``).
Likewise a stage whose rejections pass ``ASSEMLM_MAX_REJECTED`` (``--max-rejected``) fails
after its report is written.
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


#: The most rejections a stage accepts before it fails: ``N`` (a count) or ``P%`` (of its
#: input); unset: no limit (the stage commands' ``--max-rejected`` sets it).
MAX_REJECTED_ENV = "ASSEMLM_MAX_REJECTED"


class TooManyRejectedError(ValueError):
    """More of a stage's input was rejected than ``ASSEMLM_MAX_REJECTED`` allows."""


def rejection_limit(total: int) -> int | None:
    """The most rejections allowed out of ``total`` inputs, or None for no limit."""
    text = os.environ.get(MAX_REJECTED_ENV, "").strip()
    if not text:
        return None
    try:
        if text.endswith("%"):
            percent = float(text[:-1])
            if not 0 <= percent <= 100:
                raise ValueError
            return int(total * percent / 100)
        count = int(text)
        if count < 0:
            raise ValueError
        return count
    except ValueError:
        raise TooManyRejectedError(
            f"{MAX_REJECTED_ENV} / --max-rejected {text!r}: expected a count (10) or a percentage (5%)"
        ) from None


def check_rejections(rejected: int, total: int, what: str, hint: str) -> None:
    """Raise :class:`TooManyRejectedError` when ``rejected`` of ``total`` ``what`` pass the limit."""
    limit = rejection_limit(total)
    if limit is not None and rejected > limit:
        raise TooManyRejectedError(
            f"{rejected} of {total} {what} rejected, more than the {limit} allowed "
            f"(--max-rejected {os.environ[MAX_REJECTED_ENV]}); {hint}"
        )
