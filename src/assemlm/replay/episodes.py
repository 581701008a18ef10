"""Episodes from a recording's events (:func:`assemlm.logs.events.episode_events`): one per
trial, with its task, seed, method, steps and their outcomes, perturbations and times.

A recording may hold several trials in a row. A trial the recording ends inside (no
``trial_end``) is kept, counted a failure with the reason ``unfinished``; events out of order
(a step that ends without starting, a trial started inside another) are a ``ValueError``
naming the recording and the event's time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from assemlm.logs.events import Event, StepEnd, StepStart, TrialEnd, TrialStart

UNFINISHED = "unfinished"


@dataclass
class StepRecord:
    step: int
    part: str
    start_ns: int
    perturbation: list[list[float]] | None = None
    instruction: str | None = None
    end_ns: int | None = None
    success: bool = False
    reason: str = UNFINISHED
    errors: dict[str, float] = field(default_factory=dict)


@dataclass
class Episode:
    recording: str
    task: str
    seed: int
    method: str
    simulated: bool
    model_run_id: str | None
    steps_planned: int
    start_ns: int
    steps: list[StepRecord] = field(default_factory=list)
    end_ns: int | None = None
    success: bool = False
    finished: bool = False

    @property
    def steps_done(self) -> int:
        return sum(s.success for s in self.steps)

    def row(self) -> dict[str, Any]:
        """The trial in the twin's row layout (:func:`assemlm.twin.tables.success_tables`)."""
        outcomes = [{"part": s.part, "success": s.success, "reason": s.reason, "errors": s.errors} for s in self.steps]
        if not self.finished and all(o["success"] for o in outcomes):
            outcomes.append({"part": "", "success": False, "reason": UNFINISHED, "errors": {}})
        return {
            "task": self.task,
            "method": self.method,
            "seed": self.seed,
            "success": self.success,
            "steps_done": self.steps_done,
            "steps": self.steps_planned,
            "outcomes": outcomes,
        }

    def to_json(self) -> dict[str, Any]:
        return asdict(self) | {"steps_done": self.steps_done}


class EpisodeBuilder:
    """Episodes from events fed one at a time in time order; ``where`` names the recording in
    errors and in each episode."""

    def __init__(self, where: str):
        self.where = where
        self.open: Episode | None = None  # the trial started and not ended

    def add(self, stamp: int, event: Event) -> Episode | None:
        """Take one event; the episode it ends, if it is a ``trial_end``."""
        at = f"{self.where} at {stamp} ns"
        current = self.open
        if isinstance(event, TrialStart):
            if current is not None:
                raise ValueError(f"{at}: trial_start inside the trial started at {current.start_ns} ns")
            self.open = Episode(
                self.where,
                event.task,
                event.seed,
                event.method,
                event.simulated,
                event.model_run_id,
                event.steps,
                stamp,
            )
            return None
        if current is None:
            raise ValueError(f"{at}: {event.event} outside a trial")
        if isinstance(event, StepStart):
            if current.steps and current.steps[-1].end_ns is None:
                raise ValueError(f"{at}: step {event.step} starts before step {current.steps[-1].step} ended")
            current.steps.append(StepRecord(event.step, event.part, stamp, event.perturbation, event.instruction))
        elif isinstance(event, StepEnd):
            step = current.steps[-1] if current.steps else None
            if step is None or step.end_ns is not None or step.step != event.step:
                raise ValueError(f"{at}: step {event.step} ends without starting")
            step.end_ns, step.success, step.reason, step.errors = stamp, event.success, event.reason, event.errors
        elif isinstance(event, TrialEnd):
            current.end_ns, current.success, current.finished = stamp, event.success, True
            self.open = None
            return current
        return None


def episodes(events: list[tuple[int, Event]], where: str) -> list[Episode]:
    """The episodes of one recording's ``(stamp_ns, event)`` list (time order), the one the
    events end inside last."""
    builder = EpisodeBuilder(where)
    found = [e for e in (builder.add(stamp, event) for stamp, event in events) if e is not None]
    return found + ([builder.open] if builder.open is not None else [])
