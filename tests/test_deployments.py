"""prefect.yaml (what ``make serve`` deploys) is valid: each deployment's entrypoint is a
flow of the project, its parameters are the flow's, its profile and stages exist."""

from __future__ import annotations

import importlib.util
import inspect

import pytest
import yaml

from assemlm.config import PROJECT_ROOT
from assemlm.stages import STAGE_BY_NAME

DEPLOYMENTS = yaml.safe_load((PROJECT_ROOT / "prefect.yaml").read_text())["deployments"]


def flow_of(entrypoint: str):
    path, _, name = entrypoint.partition(":")
    spec = importlib.util.spec_from_file_location(f"deployed_{name}", PROJECT_ROOT / path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, name)


@pytest.mark.parametrize("deployment", DEPLOYMENTS, ids=[d["name"] for d in DEPLOYMENTS])
def test_deployment_matches_its_flow(deployment: dict):
    flow = flow_of(deployment["entrypoint"])
    accepted = inspect.signature(flow.fn).parameters
    parameters = deployment.get("parameters", {})
    assert set(parameters) <= set(accepted), f"{deployment['name']}: {set(parameters) - set(accepted)}"
    profile = parameters.get("profile", "tiny")
    assert profile == "tiny" or (PROJECT_ROOT / "profiles" / f"{profile}.yaml").is_file()
    assert all(s in STAGE_BY_NAME for s in parameters.get("stages") or [])
    assert deployment["work_pool"]["name"] == "assemlm-process" and deployment["description"]
