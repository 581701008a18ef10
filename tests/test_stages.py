"""The stage registry, the CLI over it, and the committed dvc.yaml agree."""

from __future__ import annotations

import subprocess
import sys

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
