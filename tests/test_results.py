"""docs/results.md: generated from the committed metrics, equal to its regeneration."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from assemlm import cli
from assemlm.config import PROJECT_ROOT
from assemlm.results import RESULTS_FILE, results_markdown, write_results

ROW = {"n": 4, "rmse_t": 0.25, "scd": 0.125, "sr": 0.5, "geodesic_deg_median": 90.0, "symmetric_deg_median": 12.25}
METRICS = {
    "eval": {"identity": {"test": {"All": ROW}}, "oracle": {"test": {"All": ROW | {"sr": 1.0}}}},
    "verify": {
        "label": {
            "test": {
                "All": {"n": 4, "sr": 1.0, "physics_sr": 0.75, "checks_pass": 0.75},
                "failures": {"penetration": 0, "unstable": 1},
            }
        }
    },
    "twin": {"oracle": {"insert_plug": {"successes": 29, "trials": 30, "rate": 29 / 30}}},
    "replay": {
        "recordings": 2,
        "episodes": 2,
        "reinference": {"oracle": {"steps": 3, "mean_rmse_t": 0.0, "max_rotation_deg": 1.25}},
    },
    "release": {"assemlm": {"profile": "tiny", "test": ROW}},
}


def workspace(root: Path) -> Path:
    (root / "metrics").mkdir(parents=True)
    (root / "docs").mkdir()
    (root / "params.yaml").write_text("{}\n")
    for stage, metrics in METRICS.items():
        (root / "metrics" / f"{stage}.json").write_text(json.dumps(metrics))
    return root


def test_committed_page_is_the_generated_one():
    page = PROJECT_ROOT / RESULTS_FILE
    assert page.read_text() == results_markdown(PROJECT_ROOT), "run `assemlm results` after `dvc repro`"


def test_rows_by_hand(tmp_path: Path):
    text = results_markdown(workspace(tmp_path))
    assert "| identity | 4 | 0.2500 | 0.1250 | 50.0% | 90.0 | 12.2 |" in text
    assert "| oracle | 4 | 0.2500 | 0.1250 | 100.0% | 90.0 | 12.2 |" in text
    assert "| label | 4 | 100.0% | 75.0% | 75.0% | 0 | 1 |" in text
    assert "| oracle | 29/30 |" in text and "| Method | insert_plug |" in text
    assert "recordings 2, episodes 2" in text and "| oracle | 3 | 0.0000 | 1.2 |" in text
    assert "[card](../models/release/assemlm/README.md)" in text and "the `tiny` profile" in text


def test_missing_metrics_name_the_file_and_check_fails_on_a_stale_page(tmp_path: Path, monkeypatch, capsys):
    root = workspace(tmp_path)
    monkeypatch.chdir(root)
    monkeypatch.delenv("ASSEMLM_ROOT", raising=False)
    monkeypatch.delenv("DVC_ROOT", raising=False)
    assert cli.main(["results", "--check"]) == 1  # no page yet
    assert cli.main(["results"]) == 0 and cli.main(["results", "--check"]) == 0
    twin_metrics = root / "metrics" / "twin.json"
    twin_metrics.write_text(json.dumps({"oracle": {"insert_plug": {"successes": 30, "trials": 30}}}))
    assert cli.main(["results", "--check"]) == 1
    assert "differs from the committed metrics" in capsys.readouterr().err
    twin_metrics.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"metrics/twin.json: not a valid metrics file \(a JSON list, not an object\)"):
        write_results(root)
    twin_metrics.unlink()
    with pytest.raises(FileNotFoundError, match=r"metrics/twin.json: no metrics \(run `dvc repro twin`\)"):
        write_results(root)
    assert (root / RESULTS_FILE).is_file()  # the page written before is kept


def test_released_models_in_git_are_listed(tmp_path: Path):
    root = workspace(tmp_path)
    shutil.copytree(PROJECT_ROOT / "models" / "released", root / "models" / "released")
    text = results_markdown(root)
    for path in sorted((root / "models" / "released").glob("*/release.json")):
        name = json.loads(path.read_text())["name"]
        assert f"`models/released/{name}` ([card](../models/released/README.md))" in text
