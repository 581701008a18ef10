"""Every stage killed mid-run on the reproduced end-to-end workspace (a copy): nothing left
running, and a rerun gives the same outputs."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest

from assemlm.stages import STAGE_BY_NAME

from .conftest import DVC, PREFECT_API_URL, file_bytes, run, subprocess_env

pytestmark = pytest.mark.slow


#: (stage, how it is killed, the window in seconds after its start that the kill lands in,
#: the outputs that the rerun must give again; none: the stage's own test kills and resumes
#: it, here its outputs are only put back). Loss curves: the same steps, losses within
#: float32 rounding of a resume (tests/training/test_*_stage.py check it exactly).
KILLS = (
    ("ingest", "kill -9 supervisor", (2.0, 4.0), ("data/assets",)),  # 6.5 s alone, writing from 4.5 s
    ("generate", "kill -9 stage", (3.0, 8.0), ()),  # tests/bench/test_generate.py
    ("warmup", "SIGTERM supervisor", (4.0, 9.0), ()),  # tests/training/test_warmup_stage.py
    ("sft", "SIGINT supervisor", (6.0, 14.0), ()),  # tests/training/test_sft_stage.py
    ("evaluate", "kill -9 supervisor", (4.0, 10.0), ("reports/eval/tables.json",)),
    ("verify", "kill -9 stage", (4.0, 10.0), ("reports/verify/tables.json",)),
    ("twin", "SIGTERM supervisor", (4.0, 12.0), ()),  # tests/twin/test_stage.py
)


def without_wall_times(table):
    if isinstance(table, dict):
        return {k: without_wall_times(v) for k, v in table.items() if k != "wall_s"}
    return table


def same_outputs(out: str, before: Path, after: Path) -> None:
    if out.endswith("history.json"):
        first, second = (json.loads(p.read_text())["history"] for p in (before, after))
        assert [r["step"] for r in first] == [r["step"] for r in second], out
        assert max(abs(a["loss"] - b["loss"]) for a, b in zip(first, second)) <= 1e-5, out
        return
    if out.endswith(".json"):  # a table: the same but for the wall times it records
        assert without_wall_times(json.loads(before.read_text())) == without_wall_times(json.loads(after.read_text()))
        return
    first, second = file_bytes(before), file_bytes(after)
    assert sorted(first) == sorted(second), out
    assert [k for k in first if first[k] != second[k]] == [], f"{out}: these differ after the kill and rerun"


@pytest.mark.parametrize("stage, how, window, compared", KILLS, ids=[k[0] for k in KILLS])
def test_a_killed_stage_leaves_no_process_and_its_rerun_gives_the_same_outputs(
    reproduced: Path, tmp_path: Path, stage: str, how: str, window: tuple[float, float], compared: tuple[str, ...]
):
    """The real CLI (``assemlm <stage>``, as dvc.yaml calls it) with its outputs moved aside,
    killed at a random point of its run: nothing it started is left running, and a rerun
    gives again what the uninterrupted ``dvc repro`` gave."""
    from assemlm.supervise import descendants

    from .test_supervise import marked, wait_until

    reference = tmp_path / "reference"
    for out in STAGE_BY_NAME[stage].outs:
        if (reproduced / out).exists():
            (reference / out).parent.mkdir(parents=True, exist_ok=True)
            (reproduced / out).rename(reference / out)
    token = uuid.uuid4().hex
    env = subprocess_env(ASSEMLM_KILL_TEST=token)
    env.pop(PREFECT_API_URL, None)  # generate starts (and must take down) its temporary server
    proc = subprocess.Popen(
        ["assemlm", stage], cwd=reproduced, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    delay = random.Random(f"kill-{stage}").uniform(*window)
    time.sleep(delay)
    assert proc.poll() is None, f"{stage} ended within {delay:.1f} s: the kill window is too late"
    sig = {"kill": signal.SIGKILL, "SIGTERM": signal.SIGTERM, "SIGINT": signal.SIGINT}[how.split()[0]]
    target = proc.pid
    if how.endswith("stage"):
        target = next(pid for pid in descendants(proc.pid) if os.getpgid(pid) == pid)
    os.kill(target, sig)
    assert proc.wait(timeout=60) != 0
    assert wait_until(lambda: not marked(token), 20), f"{stage}: left running: {marked(token)}"
    if not compared:
        for out in STAGE_BY_NAME[stage].outs:
            shutil.rmtree(reproduced / out, ignore_errors=True)
            if (reference / out).exists():
                (reference / out).rename(reproduced / out)
        return
    run(["assemlm", stage], reproduced)
    for out in compared:
        same_outputs(out, reference / out, reproduced / out)
    run([*DVC, "commit", "-f", stage], reproduced)  # the workspace's lock follows the rerun
