"""Settings: params.yaml and every profile validate; bad values name the key."""

from __future__ import annotations

from pathlib import Path
from typing import get_args

import pytest
import yaml

from assemlm import cli
from assemlm.config import (
    PROJECT_ROOT,
    Params,
    ParamsError,
    WarmupConfig,
    available_profiles,
    flatten,
    load_params,
    params_hash,
    unflatten,
    write_overrides,
)
from assemlm.geometry.losses import TRANSLATION_LOSSES
from assemlm.stages import load_stage_params

PARAMS = PROJECT_ROOT / "params.yaml"


def test_params_yaml_is_the_tiny_default():
    params = load_params(PARAMS)
    assert params == Params.model_validate(yaml.safe_load(PARAMS.read_text()))
    assert params.bench.points == 256
    assert params.eval.methods == [
        "identity",
        "oracle-quantized",
        "symmetry-floor",
        "mirror-symmetry-floor",
        "slot-ambiguity",
        "nearest-neighbours",
        "geometry-only",
        "geometry-only-dgcnn",
        "assemlm",
        "assemlm-expected",
        "assemlm-free",
    ]


def test_params_yaml_sets_every_setting_explicitly():
    """params.yaml is the single source: every field of every section appears in it."""
    written = set(flatten(yaml.safe_load(PARAMS.read_text())))
    every = set(flatten(Params().model_dump()))
    assert every - written == set()


@pytest.mark.parametrize("profile", [p for p in available_profiles() if p != "tiny"])
def test_profiles_validate(profile):
    params = load_params(PARAMS, profile=profile)
    assert params != load_params(PARAMS)


def test_paper_profile_has_the_paper_sizes():
    p = load_params(PARAMS, profile="paper")
    assert (p.bench.points, p.bench.manual_size, p.sft.epochs, p.sft.batch_size) == (1024, 576, 12, 4)
    assert p.model.backbone == "Qwen/Qwen3-VL-2B-Instruct"
    assert (p.model.encoder_width, p.model.knn, p.model.tokens_per_cloud) == (1024, 20, 256)
    assert p.bench.num_shards % 8 == 0


def test_paper_profile_evaluates_every_ablation_it_trains():
    from assemlm.eval.methods import METHODS

    p = load_params(PARAMS, profile="paper")
    assert set(p.eval.methods) <= set(METHODS)
    assert {f"assemlm-{a.replace('_', '-')}" for a in p.sft.ablations} <= set(p.eval.methods)
    assert {"geometry-only", "geometry-only-dgcnn", "assemlm"} <= set(p.eval.methods)


@pytest.mark.parametrize(
    ("override", "key", "hint"),
    [
        ({"bench.points": -3}, "bench.points", "greater than or equal to 16"),
        ({"bench.perturbation": "big"}, "bench.perturbation", "'so3' or 'local'"),
        ({"bench.num_shards": 12}, "bench.num_shards", "multiple of 8"),
        ({"bench.pointz": 3}, "bench.pointz", "unknown key"),
        ({"warmup.lr": "fast"}, "warmup.lr", "valid number"),
        ({"bench.surface_samples": 100}, "bench", "must be >= points"),
        ({"warmup.contact_loss_weight": 1.0}, "warmup", "needs head: points"),
        ({"warmup.contact_radius": 0}, "warmup.contact_radius", "greater than 0"),
        ({"warmup.rotation_loss": "chamfer"}, "warmup.rotation_loss", "'geodesic' or 'symmetric'"),
    ],
)
def test_bad_values_name_the_key(override, key, hint):
    with pytest.raises(ParamsError) as info:
        load_params(PARAMS, overrides=override)
    message = str(info.value)
    assert f"  {key}" in message and hint in message, message


@pytest.mark.parametrize(
    ("override", "key", "hint"),
    [
        ({"eval.methods": ["nope"]}, "eval.methods", "unknown methods ['nope']; allowed: ["),
        ({"eval.methods": ["identity", "identity"]}, "eval.methods", "listed twice"),
        ({"warmup.head": "cnn"}, "warmup.head", "unknown head ['cnn']; allowed: ['frames', 'kabsch', 'mlp', 'points']"),
        ({"assets.procedural.categories": ["sofa"]}, "assets.procedural.categories", "allowed: ["),
        ({"assets.sources": [{"adapter": "nope", "path": "x"}]}, "assets.sources.0.adapter", "unknown adapter"),
        (
            {"assets.sources": [{"adapter": "procedural", "path": "x", "source": "p"}]},
            "assets.sources.0.adapter",
            "unknown adapter",
        ),
        (
            {"assets.sources": [{"adapter": "ikea_manual", "path": "x", "options": {"bogus": 1}}]},
            "assets.sources.0.options",
            "bogus: unknown key",
        ),
    ],
)
def test_unregistered_names_name_the_key(override, key, hint):
    """Names looked up in the stages' registries are checked by the stages (config imports no
    plug-in), all at once when the pipeline's params are loaded."""
    load_params(PARAMS, overrides=override)  # the schema alone does not know the registries
    with pytest.raises(ParamsError) as info:
        load_stage_params(PARAMS, overrides=override)
    message = str(info.value)
    assert message.startswith(f"{PARAMS}: invalid settings") and f"  {key}" in message and hint in message, message


def test_bad_yaml_and_missing_file_name_the_file(tmp_path: Path):
    bad = tmp_path / "params.yaml"
    bad.write_text("seed: [1, 2\n")
    with pytest.raises(ParamsError, match=str(bad)):
        load_params(bad)
    with pytest.raises(ParamsError, match="not found"):
        load_params(tmp_path / "missing.yaml")
    with pytest.raises(ParamsError, match="unknown profile 'huge'"):
        load_params(PARAMS, profile="huge")


def test_a_key_given_twice_is_an_error_naming_it_and_its_line(tmp_path: Path):
    twice = tmp_path / "params.yaml"
    twice.write_text(PARAMS.read_text().replace("  epochs: 3\n", "  epochs: 3\n  epochs: 9\n", 1))
    with pytest.raises(ParamsError, match=r"found the key 'epochs' twice") as err:
        load_params(twice)
    assert str(twice) in str(err.value) and f"line {PARAMS.read_text().split(chr(10)).index('  epochs: 3') + 2}" in str(
        err.value
    )
    profile = tmp_path / "mine.yaml"
    profile.write_text("bench:\n  points: 128\nbench:\n  points: 64\n")
    with pytest.raises(ParamsError, match="found the key 'bench' twice"):
        load_params(PARAMS, profile=str(profile))


@pytest.mark.parametrize("text, missing", [("", "profile"), ("seed: 1\n", "sft"), (None, "sft.lr")])
def test_a_params_file_without_every_setting_is_an_error(tmp_path: Path, text, missing):
    """The file is the defaults: a missing section, key or an empty file is refused by name
    (the code's field defaults, which differ, never fill the gap)."""
    path = tmp_path / "params.yaml"
    without_sft_lr = PARAMS.read_text().replace(
        "  lr: 0.001                 # AdamW peak, cosine decay (tiny", "  # (tiny", 1
    )
    path.write_text(without_sft_lr if text is None else text)
    with pytest.raises(ParamsError, match=r"settings missing") as err:
        load_params(path)
    assert str(path) in str(err.value) and missing in str(err.value)
    assert cli.main(["params", "--params", str(path)]) == 2


def test_cli_exits_non_zero_naming_the_key(tmp_path: Path, capsys):
    bad = tmp_path / "params.yaml"
    bad.write_text(PARAMS.read_text().replace("points: 256", "points: -3"))
    assert cli.main(["params", "--params", str(bad)]) == 2
    assert "bench.points" in capsys.readouterr().err
    assert cli.main(["generate", "--params", str(bad)]) == 2


def test_flatten_unflatten_round_trip():
    nested = Params().model_dump(mode="json")
    assert unflatten(flatten(nested)) == nested


def test_params_hash_is_stable_and_sensitive():
    a = load_params(PARAMS)
    assert params_hash(a) == params_hash(load_params(PARAMS))
    b = load_params(PARAMS, overrides={"seed": 1})
    assert params_hash(a) != params_hash(b)
    assert params_hash(a, ("bench",)) == params_hash(b, ("bench",))


def test_write_overrides_keeps_comments(tmp_path: Path):
    path = tmp_path / "params.yaml"
    path.write_text(PARAMS.read_text())
    write_overrides(path, {"sft.lr": 1e-4, "bench.points": 128})
    text = path.read_text()
    assert "# N per cloud after FPS" in text
    params = load_params(path)
    assert (params.sft.lr, params.bench.points) == (1e-4, 128)


def test_tiny_profile_ingests_every_registered_generator():
    from assemlm.assets.procedural import GENERATORS

    assert sorted(load_params(PARAMS).assets.procedural.categories) == sorted(GENERATORS)


def test_dvc_args_parse_back_to_the_profile_with_hydra(capsys):
    """`dvc exp run -S` reads values in Hydra's override grammar: ours must parse back exactly."""
    import shlex

    from hydra.core.override_parser.overrides_parser import OverridesParser

    from assemlm.config import profile_overrides

    assert cli.main(["params", "--profile", "paper", "--dvc-args"]) == 0
    words = shlex.split(capsys.readouterr().out)
    assert words[::2] == ["-S"] * (len(words) // 2)
    parsed = {o.key_or_group: o.value() for o in OverridesParser.create().parse_overrides(words[1::2])}
    assert parsed == profile_overrides("paper")


def test_every_translation_loss_setting_names_a_loss():
    assert get_args(WarmupConfig.model_fields["translation_loss"].annotation) == tuple(TRANSLATION_LOSSES)


def test_profile_works_from_any_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys):
    """From a repository subfolder and from a workspace of its own (a params.yaml copy, no
    profiles/ beside it), ``--profile medium`` finds the project's profile."""
    medium = load_params(PARAMS, profile="medium")
    monkeypatch.chdir(PROJECT_ROOT / "src")
    assert cli.main(["params", "--profile", "medium"]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == medium.model_dump(mode="json")
    workspace = tmp_path / "workspace"
    (workspace / "nested").mkdir(parents=True)
    (workspace / "params.yaml").write_text(PARAMS.read_text())
    monkeypatch.chdir(workspace / "nested")
    assert cli.main(["params", "--profile", "medium"]) == 0
    assert yaml.safe_load(capsys.readouterr().out) == medium.model_dump(mode="json")
    assert cli.main(["params", "--profile", "no_such_profile"]) == 2
    assert "unknown profile 'no_such_profile'" in capsys.readouterr().err


def test_a_profile_can_be_a_yaml_file(tmp_path: Path):
    own = tmp_path / "mine.yaml"
    own.write_text("bench:\n  points: 128\n")
    assert load_params(PARAMS, profile=str(own)).bench.points == 128
