"""The twin stage: finished trials survive a kill, other settings start over, the tables count."""

from __future__ import annotations

import json

from assemlm.config import Params
from assemlm.twin.stage import REPORT_DIR, TRIALS_FILE, run_trials, tables
from assemlm.twin.tables import markdown


def plug_params(**twin) -> Params:
    data = Params().model_dump()
    data["sim"].update(trials=2, tasks=["insert_plug"])
    data["sim"]["twin"].update({"methods": ["identity", "oracle"]} | twin)
    return Params.model_validate(data)


def test_a_killed_run_resumes_with_its_finished_trials_kept(tmp_path):
    params = plug_params()
    first = run_trials(params, tmp_path)
    assert [(r["method"], r["seed"]) for r in first] == [("identity", 0), ("identity", 1), ("oracle", 0), ("oracle", 1)]
    log = tmp_path / REPORT_DIR / TRIALS_FILE
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:3]) + "\n" + lines[3][:20])  # two trials done, the third cut off by the kill
    second = run_trials(params, tmp_path)
    assert second[:2] == first[:2]  # kept as written (their wall times too), not rerun
    assert [r["success"] for r in second] == [r["success"] for r in first]
    assert second[2]["wall_s"] != first[2]["wall_s"] or second[3]["wall_s"] != first[3]["wall_s"]  # rerun
    assert len(log.read_text().splitlines()) == 5


def test_other_settings_start_over_and_more_seeds_extend(tmp_path):
    run_trials(plug_params(), tmp_path)
    log = tmp_path / REPORT_DIR / TRIALS_FILE
    header = json.loads(log.read_text().splitlines()[0])
    rows = run_trials(plug_params(max_trans=0.05), tmp_path)
    assert json.loads(log.read_text().splitlines()[0]) != header and len(rows) == 4


def test_tables_count_successes_and_the_cans_steps():
    rows = [
        {
            "task": "store_cans",
            "method": "m",
            "seed": s,
            "success": d == 4,
            "steps_done": d,
            "steps": 4,
            "outcomes": [{"success": True, "reason": ""}] * d
            + ([{"success": False, "reason": "tipped"}] if d < 4 else []),
            "wall_s": 1.0,
        }
        for s, d in enumerate((4, 2, 0))
    ]
    table = tables(rows)
    assert table["success"]["m"]["store_cans"] == [1, 3]
    assert table["cumulative"]["m"]["store_cans"] == [2, 2, 1, 1]
    assert table["reasons"]["m"]["store_cans"] == {"tipped": 2}
    text = markdown(table, ["store_cans"], "title")
    assert "| m | 1/3 | 3 |" in text and "| AssemLM (paper) | 19/30 |" in text and "| m | 2 | 2 | 1 | 1 |" in text
