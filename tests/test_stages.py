"""The stage registry, the CLI over it, and the committed dvc.yaml agree."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from assemlm.config import PROJECT_ROOT, Params
from assemlm.stages import STAGE_BY_NAME, STAGES, dvc_yaml_text, stage_order, upstream_of


def test_committed_dvc_yaml_matches_the_registry():
    committed = (PROJECT_ROOT / "dvc.yaml").read_text()
    assert committed == dvc_yaml_text(), "dvc.yaml is stale: run `assemlm dvc-yaml`"


def test_every_stage_function_imports_and_params_keys_exist():
    params = Params()
    for stage in STAGES:
        assert callable(stage.load()), stage.name
        for key in stage.params:
            params.section(key)  # raises AttributeError for a key that does not exist
        for dep in stage.deps:
            if dep.startswith("src/"):
                assert (PROJECT_ROOT / dep).exists(), dep


def test_order_puts_producers_first():
    order = stage_order()
    assert order[0] == "ingest"
    for name in order:
        for up in upstream_of(name):
            assert order.index(up) < order.index(name)


def test_cli_lists_stages_and_checks_dvc_yaml():
    out = subprocess.run(
        [sys.executable, "-m", "assemlm.cli", "stages"], capture_output=True, text=True, check=True
    ).stdout
    for name in STAGE_BY_NAME:
        assert name in out
    check = subprocess.run(
        [sys.executable, "-m", "assemlm.cli", "dvc-yaml", "--check"], cwd=PROJECT_ROOT, capture_output=True, text=True
    )
    assert check.returncode == 0, check.stderr


def test_dvc_yaml_check_fails_when_stale(tmp_path):
    stale = tmp_path / "dvc.yaml"
    stale.write_text(dvc_yaml_text().replace("assemlm evaluate", "assemlm evaluate --old"))
    check = subprocess.run(
        [sys.executable, "-m", "assemlm.cli", "dvc-yaml", "--check", "--output", str(stale)],
        capture_output=True,
        text=True,
    )
    assert check.returncode == 1 and "differs" in check.stderr


def test_readme_stage_table_lists_exactly_the_registered_stages():
    readme = (PROJECT_ROOT / "README.md").read_text()
    table = readme.split("## Stages", 1)[1].split("\n## ", 1)[0]
    listed = [line.split("|")[1].strip().strip("`") for line in table.splitlines() if line.startswith("| `")]
    assert listed == stage_order()


def stale_stages(status: dict) -> dict[str, list[str]]:
    """From ``dvc status --json``: per stage, the committed inputs (git-tracked code and data,
    params) that differ from ``dvc.lock``. Outputs and upstream outputs absent from a fresh
    clone (``deleted``) are not staleness: they are what ``dvc repro`` makes."""
    tracked = set(
        subprocess.run(["git", "ls-files"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True).stdout.split()
    )

    def committed(path: str) -> bool:
        return path in tracked or any(t.startswith(path.rstrip("/") + "/") for t in tracked)

    def holds_an_absent_output(path: str) -> bool:  # real_logs holds the twin's real_logs/sim
        outs = [o for s in STAGES for o in s.outs if o.startswith(path.rstrip("/") + "/")]
        return any(not (PROJECT_ROOT / o).exists() for o in outs)

    stale: dict[str, list[str]] = {}
    for stage, entries in status.items():
        for entry in entries:
            if not isinstance(entry, dict):
                continue
            for path, change in (entry.get("changed deps") or {}).items():
                if isinstance(change, dict):  # params.yaml: {key: modified | new | deleted}
                    stale.setdefault(stage, []).extend(f"{path}:{k} {v}" for k, v in change.items())
                elif committed(path) and not holds_an_absent_output(path):
                    stale.setdefault(stage, []).append(f"{path} {change}")
    return stale


def test_committed_lock_matches_the_committed_code_and_params():
    """``dvc status`` of the committed tree: no stage's code, committed data or params differ
    from ``dvc.lock`` (so the committed metrics are what ``dvc repro`` of this tree gives).
    After changing a stage's code: ``dvc repro`` and commit ``dvc.lock`` and ``metrics/``."""
    if not (PROJECT_ROOT / ".git").exists() or not (PROJECT_ROOT / ".dvc").exists():
        pytest.skip("not a git + DVC checkout")
    proc = subprocess.run(
        [sys.executable, "-m", "dvc", "status", "--json"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
    )
    assert stale_stages(json.loads(proc.stdout)) == {}, "run `dvc repro` and commit dvc.lock and metrics/"


def test_stale_stages_reads_dvc_status():
    status = {
        "warmup": [{"changed deps": {"data/bench": "deleted", "src/assemlm/training": "modified"}}],
        "generate": [
            {"changed deps": {"params.yaml": {"bench.points": "modified"}}},
            {"changed outs": {"data/bench": "deleted"}},
        ],
        "evaluate": [{"changed outs": {"reports/eval": "deleted"}}, "always changed"],
    }
    assert stale_stages(status) == {
        "warmup": ["src/assemlm/training modified"],
        "generate": ["params.yaml:bench.points modified"],
    }
