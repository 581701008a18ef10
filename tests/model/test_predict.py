"""The prediction API and ``assemlm predict``, on a real tiny AssemLM (random weights, no mocks):
pose + transform contract, batching (sizes, order, left padding), file readers and their
errors, AssemBench sample ids, and the CLI."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from assemlm.bench.loaders import BenchDataset
from assemlm.cli import main
from assemlm.config import PROJECT_ROOT, load_params
from assemlm.geometry.pose import rt_from_pose9, to_homogeneous, transform_from_pose9
from assemlm.geometry.tokenizer import PoseTokenizer
from assemlm.model.factory import build_assemlm, save_assemlm
from assemlm.predict import (
    PredictInput,
    group_batches,
    inputs_from_jsonl,
    inputs_from_samples,
    load_model,
    predict_poses,
    read_cloud,
    read_image,
)

MIN_POINTS = 11  # params.yaml: knn 10, no self loop


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    """A saved tiny AssemLM. Its new pose-token rows all start at the same mean embedding
    (every input would decode bin 0); a seeded spread makes answers depend on the input."""
    model, processor = build_assemlm(load_params(PROJECT_ROOT / "params.yaml"))
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for weight in {id(w): w for w in (model.get_input_embeddings().weight, model.vlm.lm_head.weight)}.values():
            noise = torch.randn(len(model.pose_ids), weight.shape[1], generator=generator)
            weight[model.pose_ids] += 3 * weight.std() * noise
    return save_assemlm(model, processor, tmp_path_factory.mktemp("predict") / "model")


@pytest.fixture(scope="module")
def loaded(model_dir: Path):
    return load_model(model_dir)


def _image(seed: int, size: int = 32) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (size, size, 3), dtype=np.uint8)


def _input(seed: int, n_fixed: int = 16, n_moving: int = 16, words: int = 0) -> PredictInput:
    rng = np.random.default_rng(seed)
    return PredictInput(
        rng.normal(size=(n_fixed, 3)) * 0.3,
        rng.normal(size=(n_moving, 3)) * 0.2,
        _image(seed),
        _image(seed + 100),
        "attach the part" + " firmly" * words,
        id=f"q{seed}",
    )


def _write_pcd(path: Path, points: np.ndarray, binary: bool, intensity: bool = False) -> Path:
    fields = "x y z intensity" if intensity else "x y z"
    k = 4 if intensity else 3
    table = np.concatenate([points, np.arange(len(points))[:, None]], axis=1) if intensity else points
    header = (
        f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {' '.join(['4'] * k)}\nTYPE {' '.join(['F'] * k)}\n"
        f"COUNT {' '.join(['1'] * k)}\nWIDTH {len(points)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(points)}\nDATA {'binary' if binary else 'ascii'}\n"
    )
    text = "".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in table)
    body = table.astype("<f4").tobytes() if binary else text.encode()
    path.write_bytes(header.encode() + body)
    return path


def _user_files(folder: Path, seed: int = 0) -> dict[str, Path]:
    """fixed.ply, moving.npy, before.png, after.png in ``folder``."""
    item = _input(seed)
    trimesh.PointCloud(item.fixed_cloud).export(folder / "fixed.ply")
    np.save(folder / "moving.npy", item.moving_cloud.astype(np.float32))
    Image.fromarray(item.manual_before).save(folder / "before.png")
    Image.fromarray(item.manual_after).save(folder / "after.png")
    return {
        k: folder / n
        for k, n in (("fixed", "fixed.ply"), ("moving", "moving.npy"), ("before", "before.png"), ("after", "after.png"))
    }


def _check_prediction(p) -> None:
    assert len(p.pose9) == 9 and all(isinstance(v, float) for v in p.pose9)
    T = np.array(p.transform)
    R, t = T[:3, :3], T[:3, 3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_allclose(t, p.pose9[:3], atol=1e-12)
    c1 = np.array(p.pose9[3:6])
    np.testing.assert_allclose(R[:, 0], c1 / np.linalg.norm(c1), atol=1e-9)


# ----------------------------------------------------------------------------- API
def test_predictions_hold_pose_transform_and_tokens(loaded):
    results = predict_poses(loaded, [_input(0), _input(1, 20, 14), _input(2)], progress=False)
    assert [r.id for r in results] == ["q0", "q1", "q2"]
    for r in results:
        _check_prediction(r)
        assert r.parsed and len(r.tokens) == 9 and all(0 <= b <= 200 for b in r.tokens)
        np.testing.assert_allclose(r.pose9, PoseTokenizer(1.0).decode(np.array(r.tokens)), atol=1e-12)
        json.dumps(r.to_json())


def test_pose_transform_is_gram_schmidt_and_always_a_rotation():
    rng = np.random.default_rng(0)
    for pose9 in rng.normal(size=(5, 9)):
        np.testing.assert_allclose(transform_from_pose9(pose9), to_homogeneous(*rt_from_pose9(pose9)), atol=1e-12)
    for degenerate in ([0.1] * 9, [0.2, 0, 0, 0, 0, 0, 1, 0, 0], [0, 0, 0, 1, 2, 3, -2, -4, -6]):
        R = transform_from_pose9(np.array(degenerate, dtype=float))[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_batch_size_and_left_padding_do_not_change_results(loaded):
    """Mixed cloud sizes and prompt lengths: batch size 1 vs 4 agree (expected-value poses
    within 1e-5, argmax tokens exactly) and come back in input order."""
    sizes = [(16, 16), (12, 16), (16, 16), (16, 12), (16, 16), (12, 16)]
    inputs = [_input(i, n, m, words=3 * i) for i, (n, m) in enumerate(sizes)]
    assert group_batches(inputs, 4) == [[0, 2, 4], [1, 5], [3]]
    one = predict_poses(loaded, inputs, batch_size=1, expected_value=True, progress=False)
    four = predict_poses(loaded, inputs, batch_size=4, expected_value=True, progress=False)
    assert [r.id for r in four] == [x.id for x in inputs]
    for a, b in zip(one, four):
        assert a.id == b.id and a.tokens == b.tokens
        np.testing.assert_allclose(a.pose9, b.pose9, atol=1e-5, rtol=0)
    assert len({tuple(r.tokens) for r in one}) > 1, "answers should depend on the input"


def test_free_decoding_reports_unparsed_answers_as_identity(loaded):
    (r,) = predict_poses(loaded, [_input(3)], decoding="free", progress=False)
    if not r.parsed:
        assert r.tokens is None and r.transform == np.eye(4).tolist()
    _check_prediction(r)


def test_inputs_are_checked_before_the_model_runs(loaded):
    few = _input(0)
    few.moving_cloud = few.moving_cloud[:5]
    with pytest.raises(ValueError, match=r"input 1 \(id 'q0'\): moving cloud: 5 points"):
        predict_poses(loaded, [_input(1), few], progress=False)
    no_image = _input(0)
    no_image.manual_after = None
    with pytest.raises(ValueError, match="input 0 .*manual after"):
        predict_poses(loaded, [no_image], progress=False)


def test_missing_model_directory_names_the_stage(tmp_path: Path):
    with pytest.raises(ValueError, match=r"assemlm sft.*dvc repro sft"):
        predict_poses(tmp_path / "nowhere", [_input(0)])


# ----------------------------------------------------------------------------- readers
def test_cloud_readers_round_trip(tmp_path: Path):
    points = np.random.default_rng(0).normal(size=(40, 3)).astype(np.float32)
    trimesh.PointCloud(points).export(tmp_path / "c.ply")
    np.save(tmp_path / "c.npy", points)
    np.savez(tmp_path / "c.npz", cloud=points)
    files = [
        tmp_path / "c.ply",
        tmp_path / "c.npy",
        tmp_path / "c.npz",
        _write_pcd(tmp_path / "a.pcd", points, binary=False),
        _write_pcd(tmp_path / "b.pcd", points, binary=True),
        _write_pcd(tmp_path / "ai.pcd", points, binary=False, intensity=True),
        _write_pcd(tmp_path / "bi.pcd", points, binary=True, intensity=True),
    ]
    for path in files:
        got = read_cloud(path, MIN_POINTS)
        assert got.shape == (40, 3) and got.dtype == np.float32, path
        np.testing.assert_array_equal(got, points, err_msg=str(path))


def _bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (file, expected message fragment)."""
    good = np.random.default_rng(0).normal(size=(20, 3))
    (tmp / "empty.npy").write_bytes(b"")
    (tmp / "junk.npy").write_bytes(b"not a numpy file at all")
    (tmp / "junk.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nend_header\n1 2\n")
    (tmp / "cloud.xyz").write_text("0 0 0\n")
    np.save(tmp / "flat.npy", good[:, :2])
    np.save(tmp / "none.npy", np.zeros((0, 3)))
    np.save(tmp / "nan.npy", np.where(np.arange(20)[:, None] == 3, np.nan, good))
    np.save(tmp / "inf.npy", np.where(np.arange(20)[:, None] == 3, np.inf, good))
    np.save(tmp / "few.npy", good[:5])
    np.savez(tmp / "two.npz", a=good, b=good)
    _write_pcd(tmp / "short.pcd", good, binary=True)
    (tmp / "short.pcd").write_bytes((tmp / "short.pcd").read_bytes()[:-10])
    (tmp / "packed.pcd").write_bytes(
        _write_pcd(tmp / "packed.pcd", good, True).read_bytes().replace(b"DATA binary", b"DATA binary_compressed")
    )
    (tmp / "xy.pcd").write_text(
        "FIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n"
    )
    (tmp / "ints.pcd").write_text(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE I I I\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n"
    )
    (tmp / "noheader.pcd").write_text("1 2 3\n4 5 6\n")
    return {
        "missing": (tmp / "absent.ply", "no such file"),
        "empty file": (tmp / "empty.npy", "empty file"),
        "corrupt npy": (tmp / "junk.npy", "unreadable npy"),
        "corrupt ply": (tmp / "junk.ply", "PLY"),
        "unknown format": (tmp / "cloud.xyz", "unknown point-cloud format"),
        "wrong shape": (tmp / "flat.npy", r"expected an \(N, 3\) point cloud"),
        "empty cloud": (tmp / "none.npy", "empty point cloud"),
        "nan": (tmp / "nan.npy", "NaN or infinite"),
        "inf": (tmp / "inf.npy", "NaN or infinite"),
        "too few": (tmp / "few.npy", f"5 points; the encoder needs at least {MIN_POINTS}"),
        "two arrays": (tmp / "two.npz", "one array"),
        "truncated pcd": (tmp / "short.pcd", "corrupt PCD"),
        "compressed pcd": (tmp / "packed.pcd", "binary_compressed"),
        "pcd without z": (tmp / "xy.pcd", "lack x, y, z"),
        "pcd int fields": (tmp / "ints.pcd", "must be FLOAT"),
        "pcd without header": (tmp / "noheader.pcd", "not a PCD file"),
    }


def test_every_bad_cloud_file_is_a_value_error_naming_it(tmp_path: Path):
    for name, (path, fragment) in _bad_files(tmp_path).items():
        with pytest.raises(ValueError) as info:
            read_cloud(path, MIN_POINTS)
        message = str(info.value)
        assert str(path) in message, f"{name}: {message}"
        assert re.search(fragment, message), f"{name}: {message}"


def test_bad_images_are_value_errors_naming_them(tmp_path: Path):
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    for path, fragment in ((tmp_path / "broken.png", "unreadable image"), (tmp_path / "gone.jpg", "no such file")):
        with pytest.raises(ValueError, match=fragment) as info:
            read_image(path)
        assert str(path) in str(info.value)
    Image.fromarray(_image(0)).save(tmp_path / "ok.jpg")
    assert read_image(tmp_path / "ok.jpg").size == (32, 32)


def test_jsonl_paths_are_relative_to_the_file(tmp_path: Path):
    files = _user_files(tmp_path)
    (tmp_path / "b.jsonl").write_text(
        json.dumps(
            {
                "fixed": "fixed.ply",
                "moving": "moving.npy",
                "before": "before.png",
                "after": "after.png",
                "instruction": "put it on",
                "id": "a",
            }
        )
        + "\n\n"
        + json.dumps({"fixed": "moving.npy", "moving": "fixed.ply", "id": "b"})
        + "\n"
    )
    first, second = inputs_from_jsonl(tmp_path / "b.jsonl", MIN_POINTS)
    np.testing.assert_array_equal(first.fixed_cloud, read_cloud(files["fixed"]))
    assert (first.id, first.instruction, second.id, second.manual_before) == ("a", "put it on", "b", None)
    (tmp_path / "bad.jsonl").write_text('{"fixed": "fixed.ply"}\n')
    with pytest.raises(ValueError, match=r"bad.jsonl line 1: missing keys \['moving'\]"):
        inputs_from_jsonl(tmp_path / "bad.jsonl")


# ----------------------------------------------------------------------------- bench samples
def test_inputs_from_samples(bench: Path):
    ds = BenchDataset(bench, "test")
    wanted = [ds[1]["sample_id"], ds[0]["sample_id"]]
    inputs = inputs_from_samples(bench, wanted)
    assert [x.id for x in inputs] == wanted
    np.testing.assert_array_equal(inputs[0].moving_cloud, ds[1]["moving_cloud"].numpy())
    assert inputs[1].instruction == ds[0]["instruction"]
    with pytest.raises(ValueError, match=rf"\['nope'\] not in split 'test'.*\({len(ds)} ids there, e\.g\. "):
        inputs_from_samples(bench, [wanted[0], "nope"])


def test_cli_sample_id(bench: Path, model_dir: Path, tmp_path: Path, capsys):
    sample_id = BenchDataset(bench, "test")[0]["sample_id"]
    rc = main(
        [
            "predict",
            "--model",
            str(model_dir),
            "--bench",
            str(bench),
            "--sample-id",
            sample_id,
            "--params",
            str(tmp_path / "none.yaml"),
            "--device",
            "cpu",
        ]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["id"] == sample_id and len(result["pose9"]) == 9


# ----------------------------------------------------------------------------- CLI
def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "assemlm.cli", "predict", "--device", "cpu", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_user_files_print_one_json_object(model_dir: Path, tmp_path: Path):
    files = _user_files(tmp_path)
    proc = _cli(
        "--model",
        str(model_dir),
        "--fixed",
        str(files["fixed"]),
        "--moving",
        str(files["moving"]),
        "--before",
        str(files["before"]),
        "--after",
        str(files["after"]),
        "--instruction",
        "put it on",
        "--id",
        "one",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert set(result) == {"id", "pose9", "transform", "parsed", "tokens"} and result["id"] == "one"
    T = np.array(result["transform"])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)


def test_cli_bad_file_exits_2_naming_it_and_writes_nothing(model_dir: Path, tmp_path: Path):
    files = _user_files(tmp_path)
    np.save(tmp_path / "nan.npy", np.full((20, 3), np.nan))
    out = tmp_path / "out.json"
    proc = _cli(
        "--model",
        str(model_dir),
        "--fixed",
        str(files["fixed"]),
        "--moving",
        str(tmp_path / "nan.npy"),
        "--before",
        str(files["before"]),
        "--after",
        str(files["after"]),
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert str(tmp_path / "nan.npy") in proc.stderr.replace("\n", "") and "NaN" in proc.stderr
    assert not out.exists() and proc.stdout == ""


def test_cli_batch_writes_a_list_atomically(model_dir: Path, tmp_path: Path, capsys):
    _user_files(tmp_path)
    line = {"fixed": "fixed.ply", "moving": "moving.npy", "before": "before.png", "after": "after.png"}
    (tmp_path / "b.jsonl").write_text(json.dumps(line | {"id": "x"}) + "\n" + json.dumps(line | {"id": "y"}) + "\n")
    out = tmp_path / "sub" / "out.json"
    rc = main(
        [
            "predict",
            "--model",
            str(model_dir),
            "--batch",
            str(tmp_path / "b.jsonl"),
            "--out",
            str(out),
            "--batch-size",
            "1",
            "--params",
            str(tmp_path / "none.yaml"),
            "--device",
            "cpu",
        ]
    )
    assert rc == 0 and capsys.readouterr().out == ""
    results = json.loads(out.read_text())
    assert [r["id"] for r in results] == ["x", "y"] and results[0]["pose9"] == results[1]["pose9"]
    assert not list(out.parent.glob(".*tmp*"))


def test_cli_argument_errors_exit_2(tmp_path: Path, model_dir: Path, capsys):
    for name in ("a.npy", "b.npy"):
        np.save(tmp_path / name, np.zeros((20, 3), dtype=np.float32))
    a, b = str(tmp_path / "a.npy"), str(tmp_path / "b.npy")
    assert main(["predict", "--model", str(tmp_path / "missing"), "--fixed", a, "--moving", b]) == 2
    assert "assemlm sft" in capsys.readouterr().err
    # The input files are checked before any model loads.
    assert main(["predict", "--model", str(tmp_path / "missing"), "--fixed", a, "--moving", "absent.npy"]) == 2
    err = capsys.readouterr().err
    assert "absent.npy: no such file" in err and "assemlm sft" not in err
    assert (
        main(
            [
                "predict",
                "--model",
                str(model_dir),
                "--fixed",
                "a.npy",
                "--sample-id",
                "s",
                "--params",
                str(tmp_path / "none.yaml"),
                "--device",
                "cpu",
            ]
        )
        == 2
    )
    assert "exactly one input" in capsys.readouterr().err


def test_rotations_from_pose9_are_rotations_and_match_the_transform():
    from assemlm.geometry.pose import rotations_from_pose9

    poses = np.array([[0.1, 0.2, 0.3, 1, 0, 0, 0, 1, 0], [0.5] * 9, [0.0] * 9])
    R, t = rotations_from_pose9(poses)
    np.testing.assert_allclose(np.einsum("bji,bjk->bik", R, R), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(t, poses[:, :3])
    for i, pose in enumerate(poses):
        np.testing.assert_allclose(transform_from_pose9(pose)[:3, :3], R[i])
