"""Robot-log reader (``assemlm.logs.reader``) speed and memory against rosbags' own reader.

Run: ``.venv/bin/python benchmarks/bench_log_reader.py`` (a few minutes on 2 cores: it writes a
100,000-message recording and one 10x larger, about a minute per million messages) or e.g.
``--messages 20000 --formats mcap ros1`` (seconds). ``--json OUT`` also writes every figure.

The recordings are the twin's kind (``RobotLogWriter``, default format ``rosbag2-mcap``, what
the twin records): per 60 Hz tick joint states, TCP pose, wrench in the TCP frame and gripper;
every 10 s of robot time a step (episode events, the two 1024-point input clouds, the predicted
pose).

- speed: messages/s of ``open_recording(path).messages()`` (every topic, decoded) against the
  in-run baseline, rosbags' ``AnyReader`` iterating and deserializing the same file
  (``AnyReader.deserialize``; for a rosbag2 directory, its storage file, which rosbags opens
  as the directory's metadata would); each the median of ``--repeats`` full reads after one
  warm-up, the two readers taking turns. Target: reader / AnyReader >= 0.8.
- memory: peak RSS of a fresh subprocess (``timing.run_worker``) that reads a recording and
  drops each message, for the recording and for one ``--scale`` times larger: the process's
  peak during the read (``VmHWM``, reset to the current RSS just before opening through
  ``/proc/self/clear_refs``, so that the imports' peak does not hide the read's; Linux only),
  Python and the imports included, and in brackets its rise over the RSS just before opening.
  Target: the larger read's peak within 10% of the smaller's. AnyReader's peaks beside, for
  comparison (it keeps a per-message index of ROS 1 bags).

The machine is shared, so absolute figures move between runs: compare the ratios, which come
from one run.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from assemlm.logs.reader import open_recording
from assemlm.logs.schema import default_typestore
from assemlm.logs.writer import COMPRESSIONS, RobotLogWriter
from timing import run_worker

SPEED_TARGET, MEMORY_TARGET = 0.8, 0.10
TICK_NS, STEP_TICKS = 16_666_667, 600  # 60 Hz; a step every 10 s
SUFFIXES = {"mcap": ".mcap", "ros1": ".bag"}


def write_recording(path: Path, fmt: str, messages: int) -> int:
    """A twin-like recording of about ``messages`` messages at ``path``; returns the count."""
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(1024, 3)).astype(np.float32)
    written = 0
    with RobotLogWriter(path, "Rizon4s-062281", fmt) as w:
        for k in range(messages // 4 + 1):
            stamp = (k + 1) * TICK_NS
            if k % STEP_TICKS == 0:
                step = k // STEP_TICKS
                w.episode(
                    stamp - 3, {"event": "step_start", "step": step, "part": "peg", "perturbation": np.eye(4).tolist()}
                )
                w.cloud(stamp - 2, "fixed", cloud, "world")
                w.cloud(stamp - 2, "moving", cloud, "world")
                w.predicted_pose(stamp - 1, np.eye(4), "fixed_input")
                w.episode(
                    stamp - 1,
                    {"event": "step_end", "step": step, "part": "peg", "success": True, "reason": "", "errors": {}},
                )
                written += 5
            written += write_tick(w, k, stamp)
    return written


def write_tick(w: RobotLogWriter, k: int, stamp: int, robot_states: bool = False) -> int:
    """The robot's state at tick ``k``: joint states, TCP pose, wrench, gripper (and the
    driver's robot states); returns the messages written."""
    q = np.sin(0.01 * k + np.arange(7))
    w.joint_states(stamp, q, np.cos(q), 0.1 * q)
    w.tcp_pose(stamp, np.eye(4))
    w.wrench_in_tcp(stamp, q[:3], q[3:6])
    w.gripper(stamp, 0.04, 5.0)
    if robot_states:
        w.robot_states(stamp, {"q": q})
    return 4 + robot_states


def storage_of(path: Path) -> Path:
    """What AnyReader is given: the file, or a rosbag2 directory's storage file."""
    return path if path.is_file() else next(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def read_with_reader(path: Path) -> int:
    with open_recording(path) as recording:
        return sum(1 for _ in recording.messages())


def read_with_rosbags(path: Path) -> int:
    from rosbags.highlevel import AnyReader

    with AnyReader([storage_of(path)], default_typestore=default_typestore(2)) as reader:
        count = 0
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            count += 1
        return count


READERS = {"reader": read_with_reader, "rosbags": read_with_rosbags}


def rss_kib() -> tuple[int, int]:
    """(current, peak) RSS of this process in KiB: ``/proc/self/status`` VmRSS and VmHWM.
    (``ru_maxrss`` will not do here: a process started by a large one inherits its peak.)"""
    status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    return int(status["VmRSS"].split()[0]), int(status["VmHWM"].split()[0])


def worker(args: argparse.Namespace) -> None:
    """One read in this fresh process; prints a JSON line."""
    Path("/proc/self/clear_refs").write_text("5")  # the peak back to the current RSS: the read's own peak
    before, _ = rss_kib()
    start = time.perf_counter()
    count = READERS[args.reader](Path(args.path))
    seconds = time.perf_counter() - start
    print(json.dumps({"messages": count, "seconds": seconds, "peak_kib": rss_kib()[1], "before_kib": before}))


def peak(path: Path, reader: str) -> dict:
    return run_worker(__file__, ["--reader", reader, "--path", str(path)], f"{reader} reading {path}")


def alternating_medians(path: Path, repeats: int, readers: dict | None = None) -> dict[str, float]:
    """Median seconds of each of ``readers`` (default :data:`READERS`) reading ``path``, after
    one warm-up read each, the readers taking turns (so that a change in the machine's load
    hits both)."""
    readers = readers or READERS
    times: dict[str, list[float]] = {name: [] for name in readers}
    for turn in range(repeats + 1):
        for name, read in readers.items():
            start = time.perf_counter()
            read(path)
            if turn:
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def measure(fmt: str, messages: int, scale: int, repeats: int, workdir: Path) -> dict:
    small, large = (workdir / f"{fmt}_{n}{SUFFIXES.get(fmt, '')}" for n in (1, scale))
    started = time.perf_counter()
    counts = write_recording(small, fmt, messages), write_recording(large, fmt, messages * scale)
    figures = {"messages": counts, "write_s": time.perf_counter() - started}
    for name, read in READERS.items():
        assert read(small) == counts[0], name
    for name, seconds in alternating_medians(small, repeats).items():
        figures[f"{name}_msg_per_s"] = counts[0] / seconds
        figures[f"{name}_peaks"] = [peak(path, name) for path in (small, large)]
    return figures


def mib(p: dict) -> str:
    return f"{p['peak_kib'] / 1024:6.0f} [{(p['peak_kib'] - p['before_kib']) / 1024:5.0f}]"


def report(fmt: str, f: dict, scale: int) -> dict:
    ratio = f["reader_msg_per_s"] / f["rosbags_msg_per_s"]
    growth = [b["peak_kib"] / a["peak_kib"] - 1 for a, b in (f["reader_peaks"], f["rosbags_peaks"])]
    print(
        f"{fmt:16s} {f['reader_msg_per_s']:10.0f} {f['rosbags_msg_per_s']:10.0f} {ratio:6.2f} "
        f"{mib(f['reader_peaks'][0])} {mib(f['reader_peaks'][1])} {growth[0]:+7.1%} "
        f"{mib(f['rosbags_peaks'][0])} {mib(f['rosbags_peaks'][1])} {growth[1]:+7.1%}",
        flush=True,
    )
    return {"speed_ratio": ratio, "reader_peak_growth": growth[0], "rosbags_peak_growth": growth[1]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=100_000, help="messages in the smaller recording")
    parser.add_argument("--scale", type=int, default=10, help="the larger recording's size over the smaller's")
    parser.add_argument("--formats", nargs="+", default=["rosbag2-mcap"], choices=list(COMPRESSIONS))
    parser.add_argument("--repeats", type=int, default=5, help="timed reads per reader (median)")
    parser.add_argument("--json")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--reader", choices=list(READERS), help=argparse.SUPPRESS)
    parser.add_argument("--path", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args)
        return
    print(
        f"recordings of ~{args.messages:,} and ~{args.messages * args.scale:,} twin-like messages; speed: median of "
        f"{args.repeats} reads of the smaller; peak RSS MiB of a fresh process [rise during the read]"
    )
    print(
        f"{'format':16s} {'reader/s':>10s} {'rosbags/s':>10s} {'ratio':>6s} {'reader peak':>13s} "
        f"{'x' + str(args.scale):>13s} {'growth':>7s} {'rosbags peak':>13s} {'x' + str(args.scale):>13s} "
        f"{'growth':>7s}"
    )
    figures = {}
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in args.formats:
            figures[fmt] = measure(fmt, args.messages, args.scale, args.repeats, Path(tmp))
            figures[fmt] |= report(fmt, figures[fmt], args.scale)
    print()
    for fmt, f in figures.items():
        speed, memory = f["speed_ratio"] >= SPEED_TARGET, abs(f["reader_peak_growth"]) <= MEMORY_TARGET
        print(
            f"{fmt}: speed {f['speed_ratio']:.2f}x AnyReader (target >= {SPEED_TARGET}) -> "
            f"{'met' if speed else 'NOT met'}; peak memory x{args.scale} messages {f['reader_peak_growth']:+.1%} "
            f"(target within {MEMORY_TARGET:.0%}) -> {'met' if memory else 'NOT met'}"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
