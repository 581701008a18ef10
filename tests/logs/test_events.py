"""Episode events: the twin's dicts validate, bad ones fail naming where and what, and a
recording annotated by a sidecar gives the same events as one that carries them."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import yaml

from assemlm.logs.events import (
    StepEnd,
    StepStart,
    TrialEnd,
    TrialStart,
    annotation_events,
    annotation_file,
    episode_events,
    parse_event,
)
from assemlm.logs.reader import open_recording
from assemlm.logs.writer import RobotLogWriter
from tests.logs import PERIOD_NS, SERIAL, TRIAL_START, pose, write_trial

#: The events the twin emits (assemlm.twin.trial), as JSON dicts.
TWIN_EVENTS = [
    TRIAL_START,
    {"event": "step_start", "step": 0, "part": "plug", "perturbation": np.round(pose(3), 9).tolist()},
    {
        "event": "step_start",
        "step": 1,
        "part": "cap",
        "perturbation": np.eye(4).tolist(),
        "instruction": "Put the cap on the plug.",
    },
    {"event": "step_end", "step": 0, "part": "plug", "success": True, "reason": "", "errors": {"position_mm": 0.2}},
    {"event": "step_end", "step": 1, "part": "cap", "success": False, "reason": "unreachable", "errors": {}},
    {"event": "trial_end", "success": False, "steps_done": 1},
]


@pytest.mark.parametrize("event", TWIN_EVENTS, ids=lambda e: e["event"])
def test_the_twins_events_validate(event):
    parsed = parse_event(json.dumps(event, sort_keys=True), "trial.mcap at 0 ns")
    assert (
        type(parsed)
        is {"trial_start": TrialStart, "step_start": StepStart, "step_end": StepEnd, "trial_end": TrialEnd}[
            event["event"]
        ]
    )
    assert {k: v for k, v in parsed.model_dump().items() if k in event} == event


def test_the_trial_start_may_name_the_model_run():
    event = parse_event(json.dumps(TRIAL_START | {"model_run_id": "8f1c"}), "here")
    assert event.model_run_id == "8f1c" and parse_event(json.dumps(TRIAL_START), "here").model_run_id is None


@pytest.mark.parametrize(
    "event,problem",
    [
        (TRIAL_START | {"seed": "3"}, "trial_start.seed: Input should be a valid integer"),
        ({k: v for k, v in TRIAL_START.items() if k != "simulated"}, "trial_start.simulated: Field required"),
        (TRIAL_START | {"operator": "me"}, "trial_start.operator: Extra inputs are not permitted"),
        ({"event": "step_done", "step": 0}, "does not match any of the expected tags"),
        ({"step": 0}, "Unable to extract tag"),
        (
            {"event": "step_start", "step": -1, "part": "p"},
            "step_start.step: Input should be greater than or equal to 0",
        ),
        (
            {"event": "step_start", "step": 0, "part": "p", "perturbation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
            "a perturbation is a 4x4 matrix",
        ),
        ({"event": "step_start", "step": 0, "part": "p", "perturbation": (2 * np.eye(4)).tolist()}, "rigid transform"),
        ({"event": "step_end", "step": 0, "part": "p", "success": 1, "reason": ""}, "step_end.success"),
        ({"event": "trial_end", "success": True}, "trial_end.steps_done: Field required"),
    ],
)
def test_a_bad_event_names_where_and_what(event, problem):
    with pytest.raises(ValueError) as error:
        parse_event(json.dumps(event), "/logs/trial.mcap at 1500 ns")
    assert str(error.value).startswith("/logs/trial.mcap at 1500 ns: invalid episode event")
    assert problem in str(error.value)


def test_text_that_is_not_json_names_where():
    with pytest.raises(ValueError, match=r"^rec at 7 ns: invalid episode event \(event: Invalid JSON"):
        parse_event("trial started", "rec at 7 ns")


ANNOTATION = {
    "trials": [
        {
            "task": "insert_plug",
            "seed": 3,
            "method": "oracle",
            "simulated": True,
            "start_ns": 0,
            "steps": [
                {
                    "part": "plug",
                    "start_ns": 1,
                    "end_ns": 31 * PERIOD_NS + 1,
                    "success": True,
                    "reason": "",
                    "errors": {"position_mm": 0.4},
                    "perturbation": pose(1).tolist(),
                }
            ],
            "end_ns": 31 * PERIOD_NS + 2,
        }
    ]
}


def test_an_annotated_recording_gives_the_events_of_an_evented_one(tmp_path):
    evented, annotated = tmp_path / "evented.mcap", tmp_path / "annotated.mcap"
    write_trial(evented, "mcap")
    with RobotLogWriter(annotated, SERIAL, "mcap") as w:  # the same robot topics, no episode events
        w.tcp_pose(PERIOD_NS, pose(0))
    (tmp_path / "annotated.mcap.annotations.yaml").write_text(yaml.safe_dump(ANNOTATION))
    with open_recording(evented) as a, open_recording(annotated) as b:
        from_events, from_sidecar = episode_events(a), episode_events(b)
    assert [type(e) for _, e in from_events] == [TrialStart, StepStart, StepEnd, TrialEnd]
    assert from_sidecar == from_events


def test_annotations_in_json_with_defaults(tmp_path):
    path = tmp_path / "rec.annotations.json"
    trial = {
        "task": "t",
        "seed": 0,
        "method": "human",
        "simulated": False,
        "model_run_id": "r1",
        "steps_planned": 2,
        "steps": [
            {"part": "a", "start_ns": 10, "end_ns": 20, "success": True},
            {"part": "b", "start_ns": 30, "end_ns": 40, "success": False, "reason": "jammed"},
        ],
    }
    path.write_text(
        json.dumps(
            {
                "trials": [
                    trial,
                    trial
                    | {
                        "seed": 1,
                        "steps": [{"part": "a", "start_ns": 50, "end_ns": 60, "success": True}],
                        "steps_planned": 1,
                    },
                ]
            }
        )
    )
    events = annotation_events(path)
    assert [stamp for stamp, _ in events] == [10, 10, 20, 30, 40, 40, 50, 50, 60, 60]
    first, last = events[0][1], events[5][1]
    assert first == TrialStart(task="t", seed=0, method="human", steps=2, simulated=False, model_run_id="r1")
    assert events[1][1].perturbation is None and last == TrialEnd(success=False, steps_done=1)
    assert events[-1][1] == TrialEnd(success=True, steps_done=1)
    assert annotation_file(tmp_path / "rec") == path


@pytest.mark.parametrize(
    "change,problem",
    [
        (lambda t: t["steps"][0].update(end_ns=0), "trials.0.steps.0: Value error, end_ns 0 is not after start_ns 1"),
        (lambda t: t["steps"].append(dict(t["steps"][0])), "trials.0: Value error, steps overlap or are out of order"),
        (lambda t: t.update(start_ns=5), "trials.0: Value error, start_ns 5 is after the first step's start 1"),
        (lambda t: t.update(colour="red"), "trials.0.colour: Extra inputs are not permitted"),
        (lambda t: t.pop("simulated"), "trials.0.simulated: Field required"),
        (lambda t: t["steps"][0].update(success="yes"), "trials.0.steps.0.success: Input should be a valid boolean"),
    ],
)
def test_a_bad_annotation_names_the_file_and_the_place(tmp_path, change, problem):
    document = json.loads(json.dumps(ANNOTATION))
    change(document["trials"][0])
    path = tmp_path / "rec.annotations.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ValueError) as error:
        annotation_events(path)
    assert str(error.value).startswith(f"{path}: invalid annotations") and problem in str(error.value)


def test_overlapping_trials_and_broken_files(tmp_path):
    path = tmp_path / "rec.annotations.yaml"
    path.write_text(yaml.safe_dump({"trials": ANNOTATION["trials"] * 2}))
    with pytest.raises(ValueError, match="trials overlap or are out of order"):
        annotation_events(path)
    path.write_text("trials:\n  - task: [unclosed\n")
    with pytest.raises(ValueError, match=rf"(?s)^{re.escape(str(path))}: not valid YAML: .*line 2"):
        annotation_events(path)
    (tmp_path / "rec.annotations.json").write_text("{}")
    with pytest.raises(ValueError, match="two annotation files"):
        annotation_file(tmp_path / "rec")


def test_a_recording_without_events_or_sidecar_is_an_error(tmp_path):
    path = tmp_path / "rec.bag"
    with RobotLogWriter(path, SERIAL, "ros1") as w:
        w.tcp_pose(1, pose(0))
    expected = f"{re.escape(str(path))} has no /assemlm/episode events"
    with open_recording(path) as recording, pytest.raises(ValueError, match=expected):
        episode_events(recording)


def test_an_invalid_event_in_a_recording_names_file_and_time(tmp_path):
    path = tmp_path / "rec.mcap"
    with RobotLogWriter(path, SERIAL, "mcap") as w:
        w.episode(42, {"event": "trial_start", "task": "t"})
    expected = f"^{re.escape(str(path))} at 42 ns: invalid episode"
    with open_recording(path) as recording, pytest.raises(ValueError, match=expected):
        episode_events(recording)
