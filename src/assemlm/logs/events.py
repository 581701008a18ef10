"""A trial's episode events (DESIGN 8): the JSON strings on ``/assemlm/episode``, or, for a
recording without them, its sidecar annotation file; both give the same validated events.

One event per trial start, step start, step end and trial end (:data:`Event`, told apart by
``event``). Unknown keys are refused (``extra="forbid"``) and values are not coerced
(``strict``: ``"seed": "3"`` is an error), so a typo in a recorder or an annotation fails where it
is read instead of vanishing from a table. The two optional fields beyond the twin's first
events are justified by their producers: ``StepStart.instruction`` (the twin adds the manual
step's text for methods that read manuals) and ``StepStart.perturbation = None`` (an annotated
real trial whose displacement was not measured).

The sidecar (``<recording>.annotations.yaml`` or ``.json`` beside the recording, e.g.
``seed_00.annotations.yaml`` beside the rosbag2 directory ``seed_00``)::

    trials:
      - task: insert_plug
        seed: 0
        method: oracle
        simulated: false
        model_run_id: null        # optional
        start_ns: 0               # optional: the first step's start
        end_ns: 9000000000        # optional: the last step's end
        steps_planned: 2          # optional: the number of steps given
        success: false            # optional: every planned step succeeded
        steps:
          - {part: plug, start_ns: 1000000000, end_ns: 4000000000, success: true, reason: ""}
          - {part: cap, start_ns: 5000000000, end_ns: 8000000000, success: false, reason: jammed,
             errors: {position_mm: 3.2}, perturbation: [[1, 0, 0, 0.01], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}

Times are nanoseconds of the recording's clock.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeInt,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from assemlm.logs.schema import EPISODE, match_topic

if TYPE_CHECKING:
    from assemlm.logs.reader import Recording

ANNOTATION_SUFFIXES = (".annotations.yaml", ".annotations.json")


def _rigid_transform(rows: list[list[float]]) -> list[list[float]]:
    if len(rows) != 4 or any(len(row) != 4 for row in rows):
        raise ValueError(f"a perturbation is a 4x4 matrix, got rows of lengths {[len(row) for row in rows]}")
    matrix = np.asarray(rows, dtype=np.float64)
    if not np.isfinite(matrix).all():
        raise ValueError("a perturbation must be finite")
    rotation = matrix[:3, :3]
    if not np.allclose(matrix[3], [0, 0, 0, 1], atol=1e-9) or not np.allclose(
        rotation.T @ rotation, np.eye(3), atol=1e-6
    ):
        raise ValueError("a perturbation must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return rows


#: A rigid transform (4, 4) as nested lists, metres.
Perturbation = Annotated[list[list[float]], AfterValidator(_rigid_transform)]


class _Event(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class TrialStart(_Event):
    event: Literal["trial_start"] = "trial_start"
    task: str
    seed: int
    method: str
    steps: NonNegativeInt  # planned
    simulated: bool
    model_run_id: str | None = None


class StepStart(_Event):
    event: Literal["step_start"] = "step_start"
    step: NonNegativeInt
    part: str
    perturbation: Perturbation | None = None  # None: not measured
    instruction: str | None = None


class StepEnd(_Event):
    event: Literal["step_end"] = "step_end"
    step: NonNegativeInt
    part: str
    success: bool
    reason: str
    errors: dict[str, float] = {}


class TrialEnd(_Event):
    event: Literal["trial_end"] = "trial_end"
    success: bool
    steps_done: NonNegativeInt  # steps that succeeded


Event = Annotated[TrialStart | StepStart | StepEnd | TrialEnd, Field(discriminator="event")]
_EVENT: TypeAdapter[Event] = TypeAdapter(Event)


def _problems(error: ValidationError) -> str:
    return "; ".join(f"{'.'.join(map(str, e['loc'])) or 'event'}: {e['msg']}" for e in error.errors())


def parse_event(text: str | bytes, where: str) -> Event:
    """One episode event from its JSON ``text``; ``where`` (e.g. ``"<file> at <stamp> ns"``) goes
    into the ValueError raised for text that is not a valid event, with the problem."""
    try:
        return _EVENT.validate_json(text)
    except ValidationError as exc:
        excerpt = text if len(text) <= 200 else text[:200] + "..."
        raise ValueError(f"{where}: invalid episode event ({_problems(exc)}): {excerpt!r}") from None


# ---------------------------------------------------------------------------- the sidecar
class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class AnnotatedStep(_Strict):
    part: str
    start_ns: NonNegativeInt
    end_ns: NonNegativeInt
    success: bool
    reason: str = ""
    errors: dict[str, float] = {}
    perturbation: Perturbation | None = None

    @model_validator(mode="after")
    def _ends_after_start(self) -> AnnotatedStep:
        if self.end_ns <= self.start_ns:
            raise ValueError(f"end_ns {self.end_ns} is not after start_ns {self.start_ns}")
        return self


class AnnotatedTrial(_Strict):
    task: str
    seed: int
    method: str
    simulated: bool
    model_run_id: str | None = None
    start_ns: NonNegativeInt | None = None
    end_ns: NonNegativeInt | None = None
    steps_planned: NonNegativeInt | None = None
    success: bool | None = None
    steps: list[AnnotatedStep]

    @model_validator(mode="after")
    def _steps_in_order_inside(self) -> AnnotatedTrial:
        times = [t for s in self.steps for t in (s.start_ns, s.end_ns)]
        if times != sorted(times):
            raise ValueError("steps overlap or are out of order")
        if self.start_ns is not None and times and self.start_ns > times[0]:
            raise ValueError(f"start_ns {self.start_ns} is after the first step's start {times[0]}")
        if self.end_ns is not None and times and self.end_ns < times[-1]:
            raise ValueError(f"end_ns {self.end_ns} is before the last step's end {times[-1]}")
        if not times and (self.start_ns is None or self.end_ns is None):
            raise ValueError("a trial without steps needs start_ns and end_ns")
        if self.steps_planned is not None and self.steps_planned < len(self.steps):
            raise ValueError(f"steps_planned {self.steps_planned} is less than the {len(self.steps)} steps given")
        return self

    def events(self) -> list[tuple[int, Event]]:
        """This trial as the events a recorder would have written, with their times (ns)."""
        planned = len(self.steps) if self.steps_planned is None else self.steps_planned
        done = sum(s.success for s in self.steps)
        start = self.steps[0].start_ns if self.start_ns is None else self.start_ns
        end = self.steps[-1].end_ns if self.end_ns is None else self.end_ns
        out: list[tuple[int, Event]] = [
            (
                start,
                TrialStart(
                    task=self.task,
                    seed=self.seed,
                    method=self.method,
                    steps=planned,
                    simulated=self.simulated,
                    model_run_id=self.model_run_id,
                ),
            )
        ]
        for k, s in enumerate(self.steps):
            out.append((s.start_ns, StepStart(step=k, part=s.part, perturbation=s.perturbation)))
            out.append((s.end_ns, StepEnd(step=k, part=s.part, success=s.success, reason=s.reason, errors=s.errors)))
        success = done == planned if self.success is None else self.success
        out.append((end, TrialEnd(success=success, steps_done=done)))
        return out


class Annotations(_Strict):
    trials: list[AnnotatedTrial]


def annotation_file(recording_path: Path) -> Path | None:
    """The sidecar beside ``recording_path`` (``<name>.annotations.yaml`` or ``.json``), if any."""
    path = Path(recording_path)
    found = [p for p in (path.with_name(path.name + s) for s in ANNOTATION_SUFFIXES) if p.is_file()]
    if len(found) > 1:
        raise ValueError(f"{path} has two annotation files: {', '.join(map(str, found))}")
    return found[0] if found else None


def _load_document(path: Path) -> Any:
    text = path.read_text()
    try:
        return json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: not valid {'JSON' if path.suffix == '.json' else 'YAML'}: {exc}") from None


def annotation_events(path: Path) -> list[tuple[int, Event]]:
    """The events of the sidecar annotation file ``path``, in time order: ``(stamp_ns, event)``.
    Raises ValueError naming the file and the place (``trials.0.steps.1``) of a problem."""
    path = Path(path)
    try:
        annotations = Annotations.model_validate(_load_document(path))
    except ValidationError as exc:
        raise ValueError(f"{path}: invalid annotations ({_problems(exc)})") from None
    events = [e for trial in annotations.trials for e in trial.events()]
    stamps = [stamp for stamp, _ in events]
    if stamps != sorted(stamps):
        raise ValueError(f"{path}: trials overlap or are out of order")
    return events


def episode_events(recording: Recording) -> list[tuple[int, Event]]:
    """A recording's events: from its episode topic, or, when it has none, from its sidecar
    (:func:`annotation_file`). Raises ValueError when it has neither or an event is invalid."""
    topics = [name for name in match_topic(EPISODE, recording.topics) if recording.topics[name].count != 0]
    if topics:
        return [
            (m.stamp_ns, parse_event(m.data.data, f"{recording.path} at {m.stamp_ns} ns"))
            for m in recording.messages(topics)
        ]
    sidecar = annotation_file(recording.path)
    if sidecar is None and recording.damage:  # the events may be past the damage: say what it is
        raise ValueError(f"unreadable recording: {recording.damage}")
    if sidecar is None:
        raise ValueError(
            f"{recording.path} has no {EPISODE} events and no annotation file "
            f"({' or '.join('<name>' + s for s in ANNOTATION_SUFFIXES)})"
        )
    return annotation_events(sidecar)
