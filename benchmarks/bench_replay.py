"""Replay (``assemlm.replay``) speed and memory against rosbags' own reader on the same file.

Run: ``.venv/bin/python benchmarks/bench_replay.py`` (a few minutes on 2 cores) or e.g.
``--messages 20000`` (seconds).

The recording is the twin's kind, in trials (``RobotLogWriter``, rosbag2 with MCAP storage): a
trial every 30 s of robot time, its start and end events, a step every 10 s (events, the two
1024-point input clouds, the predicted pose) and per 60 Hz tick joint states, robot states, TCP
pose, wrench and gripper.

- speed: the recording's messages over the seconds of replaying it (:func:`assemlm.replay.stage.replay_recording`:
  the streaming pass, episodes, FK checks and the episode JSON; no figures, no re-inference)
  against the in-run baseline, rosbags' ``AnyReader`` iterating and deserializing the same file;
  each the median of ``--repeats`` runs after one warm-up, taking turns. Target: >= 0.8.
- memory: peak RSS of a fresh process replaying the recording and one ``--scale`` times larger
  (as many more trials). Target: within 10%.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from assemlm.config import LogsConfig
from assemlm.logs.writer import RobotLogWriter
from assemlm.replay.stage import replay_recording
from bench_log_reader import alternating_medians, read_with_rosbags, rss_kib, write_tick
from timing import run_worker

SPEED_TARGET, MEMORY_TARGET = 0.8, 0.10
TICK_NS, STEP_TICKS, TRIAL_STEPS = 16_666_667, 600, 3
CONFIG = LogsConfig(reinfer_model=None, plots=False)


def write_trials(path: Path, messages: int) -> int:
    """A twin-like recording of about ``messages`` messages in trials; returns the count."""
    cloud = np.random.default_rng(0).normal(size=(1024, 3)).astype(np.float32)
    written, trial = 0, -1
    with RobotLogWriter(path, "Rizon4s-062281") as w:
        for k in range(messages // 5 + 1):
            stamp = (k + 1) * TICK_NS
            if k % STEP_TICKS == 0:
                step = (k // STEP_TICKS) % TRIAL_STEPS
                if k:  # the step before ends, and with it a trial
                    w.episode(
                        stamp - 6,
                        {
                            "event": "step_end",
                            "step": (step - 1) % TRIAL_STEPS,
                            "part": "can",
                            "success": True,
                            "reason": "",
                            "errors": {},
                        },
                    )
                    written += 1
                if step == 0:
                    if k:
                        w.episode(stamp - 5, {"event": "trial_end", "success": True, "steps_done": TRIAL_STEPS})
                        written += 1
                    trial += 1
                    w.episode(
                        stamp - 4,
                        {
                            "event": "trial_start",
                            "task": "store_cans",
                            "seed": trial,
                            "method": "oracle",
                            "steps": TRIAL_STEPS,
                            "simulated": True,
                        },
                    )
                    written += 1
                w.episode(
                    stamp - 3, {"event": "step_start", "step": step, "part": "can", "perturbation": np.eye(4).tolist()}
                )
                w.cloud(stamp - 2, "fixed", cloud, "canonical")
                w.cloud(stamp - 2, "moving", cloud, "canonical")
                w.predicted_pose(stamp - 2, np.eye(4), "canonical")
                written += 4
            written += write_tick(w, k, stamp, robot_states=True)
    return written


def replay_once(path: Path) -> int:
    """Replay ``path`` into a throw-away folder; the episodes found."""
    with tempfile.TemporaryDirectory() as out:
        found, _, _ = replay_recording(path, path.name, CONFIG, None, Path(out))
    return len(found)


RUNS = {"replay": replay_once, "rosbags": read_with_rosbags}


def trials(messages: int) -> int:
    """The trials :func:`write_trials` writes for ``messages``."""
    ticks = messages // 5 + 1
    return -(-ticks // (STEP_TICKS * TRIAL_STEPS))


def worker(args: argparse.Namespace) -> None:
    Path("/proc/self/clear_refs").write_text("5")  # the peak back to the current RSS
    before, _ = rss_kib()
    count = RUNS[args.run](Path(args.path))
    print(json.dumps({"messages": count, "peak_kib": rss_kib()[1], "before_kib": before}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--scale", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--run", choices=list(RUNS), help=argparse.SUPPRESS)
    parser.add_argument("--path", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    with tempfile.TemporaryDirectory() as tmp:
        small, large = Path(tmp) / "small", Path(tmp) / "large"
        counts = write_trials(small, args.messages), write_trials(large, args.messages * args.scale)
        assert read_with_rosbags(small) == counts[0] and replay_once(small) == trials(args.messages)
        seconds = alternating_medians(small, args.repeats, RUNS)
        rates = {name: counts[0] / s for name, s in seconds.items()}
        peaks = [
            run_worker(__file__, ["--run", "replay", "--path", str(p)], f"replay of {p}")["peak_kib"]
            for p in (small, large)
        ]
    ratio, growth = rates["replay"] / rates["rosbags"], peaks[1] / peaks[0] - 1
    print(
        f"{counts[0]:,} and {counts[1]:,} messages; replay {rates['replay']:,.0f} msg/s, rosbags AnyReader "
        f"{rates['rosbags']:,.0f} msg/s: ratio {ratio:.2f} (target >= {SPEED_TARGET}) -> "
        f"{'met' if ratio >= SPEED_TARGET else 'NOT met'}"
    )
    print(
        f"replay peak RSS {peaks[0] / 1024:.0f} MiB, x{args.scale}: {peaks[1] / 1024:.0f} MiB ({growth:+.1%}; "
        f"target within {MEMORY_TARGET:.0%}) -> {'met' if abs(growth) <= MEMORY_TARGET else 'NOT met'}"
    )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
