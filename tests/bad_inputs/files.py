"""Broken inputs of the commands (not meshes): params files and overrides, point clouds,
manual images, prediction batches, AssemBench shards and manifests, model checkpoints and
robot recordings.

Each ``Refused`` builder writes its input under a fresh folder (the command's working
directory) and returns the ``assemlm`` arguments that read it: the command must exit with
``code``, print ``phrase`` and the path ``named`` (relative to that folder) in its error, and
leave the earlier outputs ``kept`` (relative paths, written by the builder) byte-identical.
"""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from safetensors.torch import save_file

from assemlm.bench.shards import STEP_SCHEMA
from assemlm.config import PROJECT_ROOT

PARAMS = PROJECT_ROOT / "params.yaml"


@dataclass(frozen=True)
class Refused:
    """One bad input of kind ``kind`` (params, clouds, images, ...), see the module docstring."""

    kind: str
    name: str
    build: Callable[[Path], list[str]]
    phrase: str
    named: str = ""
    code: int = 2
    kept: tuple[str, ...] = ()


# ----------------------------------------------------------------------------- params
def params_edited(tmp: Path, edit: Callable[[str], str]) -> list[str]:
    (tmp / "params.yaml").write_text(edit(PARAMS.read_text()))
    return ["params", "--params", "params.yaml"]


def without_section(text: str, section: str) -> str:
    lines, out, skipping = text.splitlines(keepends=True), [], False
    for line in lines:
        if line[:1].strip():  # a top-level key or comment starts a new section
            skipping = line.startswith(f"{section}:")
        if not skipping:
            out.append(line)
    return "".join(out)


PARAMS_CASES = [
    Refused("params", "params_empty_file", lambda t: params_edited(t, lambda s: ""), "settings missing", "params.yaml"),
    Refused(
        "params",
        "params_missing_section",
        lambda t: params_edited(t, lambda s: without_section(s, "sft")),
        "settings missing (sections sft:",
        "params.yaml",
    ),
    Refused(
        "params",
        "params_duplicate_key",
        lambda t: params_edited(t, lambda s: s.replace("bench:", "bench:\n  seed: 1\n  seed: 2", 1)),
        "found the key 'seed' twice",
        "params.yaml",
    ),
    Refused(
        "params",
        "params_not_yaml",
        lambda t: params_edited(t, lambda s: s + "\n: [unclosed\n"),
        "not valid YAML",
        "params.yaml",
    ),
    Refused(
        "params",
        "params_unknown_key",
        lambda t: params_edited(t, lambda s: s.replace("bench:", "bench:\n  colour: red", 1)),
        "bench.colour: unknown key",
        "params.yaml",
    ),
    Refused(
        "params",
        "params_out_of_range_override",
        lambda t: ["params", "--params", str(PARAMS), "-S", "bench.points=-1"],
        "bench.points: Input should be greater than or equal to 16 (got -1)",
    ),
    Refused(
        "params",
        "params_override_not_yaml",
        lambda t: ["params", "--params", str(PARAMS), "-S", "bench.points=[1"],
        "override 'bench.points=[1': the value is not valid YAML",
    ),
    Refused(
        "params",
        "params_unknown_profile",
        lambda t: ["params", "--params", str(PARAMS), "--profile", "huge"],
        "unknown profile 'huge'",
    ),
]


# ----------------------------------------------------------------------------- predict inputs
def good_cloud(path: Path, seed: int) -> str:
    np.save(path, np.random.default_rng(seed).normal(size=(64, 3)).astype(np.float32))
    return path.name


def good_image(path: Path) -> str:
    Image.fromarray(np.random.default_rng(0).integers(0, 256, (32, 32, 3), dtype=np.uint8)).save(path)
    return path.name


def predict_with(tmp: Path, model: str = "no-model", **files: str) -> list[str]:
    """``assemlm predict`` on good inputs but ``files`` (option -> file name), writing
    ``out.json``, which holds an earlier answer (it must survive the refusal)."""
    inputs = {
        "fixed": good_cloud(tmp / "fixed.npy", 0),
        "moving": good_cloud(tmp / "moving.npy", 1),
        "before": good_image(tmp / "before.png"),
        "after": good_image(tmp / "after.png"),
    } | files
    (tmp / "out.json").write_text('{"earlier": "answer"}\n')
    args = ["predict", "--model", model, "--instruction", "attach the part", "--device", "cpu", "--out", "out.json"]
    return args + [a for option, name in inputs.items() for a in (f"--{option}", name)]


def cloud_file(name: str, points: np.ndarray | bytes) -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        if isinstance(points, bytes):
            (tmp / name).write_bytes(points)
        else:
            np.save(tmp / name, points)
        return predict_with(tmp, moving=name)

    return build


def image_file(name: str, content: Callable[[], bytes]) -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        (tmp / name).write_bytes(content())
        return predict_with(tmp, before=name)

    return build


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_bomb() -> bytes:
    """A PNG header declaring 30000 x 30000 pixels (900 M, past PIL's decompression-bomb
    limit): refused at open, before any pixel is decoded."""
    header = struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + png_chunk(b"IHDR", header)
        + png_chunk(b"IDAT", zlib.compress(b""))
        + png_chunk(b"IEND", b"")
    )


def truncated_png() -> bytes:
    from io import BytesIO

    buffer = BytesIO()
    Image.fromarray(np.zeros((64, 64, 3), dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()[:40]


def batch_file(lines: list[str]) -> Callable[[Path], list[str]]:
    def build(tmp: Path) -> list[str]:
        predict_with(tmp)  # the good inputs the lines name
        (tmp / "batch.jsonl").write_text("\n".join(lines) + "\n")
        return ["predict", "--model", "no-model", "--batch", "batch.jsonl", "--device", "cpu", "--out", "out.json"]

    return build


GOOD_LINE = json.dumps({"fixed": "fixed.npy", "moving": "moving.npy", "before": "before.png", "after": "after.png"})
POINTS = np.random.default_rng(2).normal(size=(64, 3))
KEPT_ANSWER = ("out.json",)

PREDICT_CASES = [
    Refused(
        "clouds",
        "cloud_nan",
        cloud_file("nan.npy", np.where(np.arange(64)[:, None] == 3, np.nan, POINTS)),
        "1 points are NaN or infinite",
        "nan.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_wrong_shape",
        cloud_file("flat.npy", POINTS[:, :2]),
        "expected an (N, 3) point cloud",
        "flat.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_empty",
        cloud_file("none.npy", np.zeros((0, 3))),
        "empty point cloud",
        "none.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_corrupt_npy",
        cloud_file("junk.npy", b"not a numpy file at all"),
        "unreadable npy",
        "junk.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_unknown_format",
        cloud_file("cloud.xyz", b"0 0 0\n"),
        "unknown point-cloud format",
        "cloud.xyz",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_implausible_scale",
        cloud_file("huge.npy", 1e30 * POINTS),
        "implausible scale: a coordinate of",
        "huge.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "clouds",
        "cloud_in_millimetres",
        cloud_file("millimetres.npy", 500.0 * POINTS),
        "more than 100 (the canonical frame spans about 1 unit",
        "millimetres.npy",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "images",
        "image_truncated",
        image_file("cut.png", truncated_png),
        "unreadable image",
        "cut.png",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "images",
        "image_not_an_image",
        image_file("text.png", lambda: b"this is text, not a picture\n"),
        "unreadable image",
        "text.png",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "images", "image_empty_file", image_file("empty.jpg", lambda: b""), "empty file", "empty.jpg", kept=KEPT_ANSWER
    ),
    Refused(
        "images",
        "image_decompression_bomb",
        image_file("bomb.png", png_bomb),
        "DecompressionBombError",
        "bomb.png",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "batches",
        "batch_line_not_json",
        batch_file([GOOD_LINE, '{"fixed": "fixed.npy", "moving": ']),
        "line 2: not valid JSON",
        "batch.jsonl",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "batches",
        "batch_missing_key",
        batch_file(['{"fixed": "fixed.npy"}']),
        "line 1: missing keys ['moving']",
        "batch.jsonl",
        kept=KEPT_ANSWER,
    ),
]


# ----------------------------------------------------------------------------- checkpoints
def checkpoint(damage: Callable[[Path], None]) -> Callable[[Path], list[str]]:
    """A model folder with every file save_assemlm writes (the weights a real safetensors
    file), then ``damage``; predicted on good inputs."""

    def build(tmp: Path) -> list[str]:
        model = tmp / "model"
        model.mkdir()
        save_file({"weight": torch.zeros(256, 256)}, model / "model.safetensors")
        (model / "config.json").write_text('{"model_type": "assemlm"}\n')
        for name in ("tokenizer.json", "tokenizer_config.json", "preprocessor_config.json", "chat_template.jinja"):
            (model / name).write_text("{}\n")
        damage(model)
        return predict_with(tmp, model="model")

    return build


def truncate(path: Path, fraction: float) -> None:
    path.write_bytes(path.read_bytes()[: int(path.stat().st_size * fraction)])


CHECKPOINT_CASES = [
    Refused(
        "checkpoints",
        "checkpoint_without_config",
        checkpoint(lambda m: (m / "config.json").unlink()),
        "not an AssemLM checkpoint (missing config.json)",
        "model",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "checkpoints",
        "checkpoint_config_not_json",
        checkpoint(lambda m: (m / "config.json").write_text('{"model_type": ')),
        "cannot load the AssemLM model",
        "model",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "checkpoints",
        "checkpoint_weights_header_garbage",
        checkpoint(lambda m: (m / "model.safetensors").write_bytes(b"\xff" * 64)),
        "unreadable weights",
        "model/model.safetensors",
        kept=KEPT_ANSWER,
    ),
    Refused(
        "checkpoints",
        "checkpoint_weights_truncated",
        checkpoint(lambda m: truncate(m / "model.safetensors", 0.9)),
        "unreadable weights (Error while deserializing header: incomplete metadata, file not fully covered)",
        "model/model.safetensors",
        kept=KEPT_ANSWER,
    ),
]


# ----------------------------------------------------------------------------- shards and manifests
SHARD = "test-00000-of-00001.parquet"


def bench(edit: Callable[[Path, dict], None], command: str = "predict") -> Callable[[Path], list[str]]:
    """A bench folder of one (empty) test shard and its manifest, then ``edit(folder,
    manifest)`` (the manifest is written after the edit unless the edit removes it)."""

    def build(tmp: Path) -> list[str]:
        import pyarrow.parquet as pq

        folder = tmp / "bench"
        folder.mkdir()
        pq.write_table(STEP_SCHEMA.empty_table(), folder / SHARD)
        manifest = {"shards": [{"file": SHARD, "split": "test", "rows": 0, "sha256": None}], "counts": {}}
        edit(folder, manifest)
        if manifest:
            (folder / "manifest.json").write_text(json.dumps(manifest))
        if command == "stats":
            return ["bench", "stats", "--bench", "bench"]
        predict_with(tmp)
        return ["predict", "--model", "no-model", "--bench", "bench", "--sample-id", "s0", "--device", "cpu"]

    return build


def manifest_text(content: str | bytes) -> Callable[[Path, dict], None]:
    def edit(folder: Path, manifest: dict) -> None:
        manifest.clear()
        (folder / "manifest.json").write_bytes(content.encode() if isinstance(content, str) else content)

    return edit


SHARD_CASES = [
    Refused(
        "shards",
        "shard_not_parquet",
        bench(lambda f, m: (f / SHARD).write_bytes(b"PAR1 torn"), "stats"),
        "not a readable Parquet shard",
        f"bench/{SHARD}",
        code=1,
    ),
    Refused(
        "shards",
        "shard_listed_but_missing",
        bench(lambda f, m: (f / SHARD).unlink()),
        "listed in manifest.json but absent",
        f"bench/{SHARD}",
    ),
    Refused(
        "shards",
        "shard_not_listed",
        bench(lambda f, m: (f / "test-00001-of-00002.parquet").write_bytes((f / SHARD).read_bytes())),
        "a shard manifest.json does not list",
        "bench/test-00001-of-00002.parquet",
    ),
    Refused(
        "shards",
        "shard_rows_differ_from_manifest",
        bench(lambda f, m: m["shards"][0].update(rows=12)),
        "0 rows, manifest.json records 12",
        f"bench/{SHARD}",
    ),
    Refused(
        "manifests",
        "manifest_not_json",
        bench(manifest_text('{"shards": ['), "stats"),
        "not a valid manifest (not JSON",
        "bench/manifest.json",
        code=1,
    ),
    Refused(
        "manifests",
        "manifest_not_an_object",
        bench(manifest_text("[1, 2]"), "stats"),
        "not a valid manifest (a JSON list, not an object)",
        "bench/manifest.json",
        code=1,
    ),
    Refused(
        "manifests",
        "manifest_not_utf8",
        bench(manifest_text(b'{"shards": "\xff\xfe"}'), "stats"),
        "not a valid manifest (not JSON: 'utf-8' codec can't decode",
        "bench/manifest.json",
        code=1,
    ),
    Refused(
        "manifests",
        "manifest_entry_without_rows",
        bench(lambda f, m: m["shards"][0].pop("rows")),
        "a shard entry lacks file, split or rows",
        "bench/manifest.json",
    ),
]


# ----------------------------------------------------------------------------- robot recordings
def recording(files: dict[str, bytes | str]) -> Callable[[Path], list[str]]:
    """``files`` (relative path -> content) under ``logs/``, replayed into ``replay/``, which
    holds the tables and an episode of an earlier replay (they must survive the refusal)."""

    def build(tmp: Path) -> list[str]:
        for name, content in files.items():
            path = tmp / "logs" / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content.encode() if isinstance(content, str) else content)
        (tmp / "replay" / "episodes").mkdir(parents=True)
        (tmp / "replay" / "tables.md").write_text("earlier tables\n")
        (tmp / "replay" / "episodes" / "earlier-0.json").write_text("{}\n")
        return ["replay", "logs", "--out", "replay", "--params", str(PARAMS)]

    return build


KEPT_REPLAY = ("replay/tables.md", "replay/episodes/earlier-0.json")
METADATA = """rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths: [run_0.mcap]
  duration: {nanoseconds: 0}
  starting_time: {nanoseconds_since_epoch: 0}
  message_count: 0
  topics_with_message_count: []
"""
GARBAGE = np.random.default_rng(3).bytes(3000)

RECORDING_CASES = [
    Refused(
        "robot logs",
        "mcap_garbage",
        recording({"run.mcap": GARBAGE}),
        "not an MCAP file (bad magic",
        "logs/run.mcap",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "mcap_cut_after_magic",
        recording({"run.mcap": b"\x89MCAP0\r\n"}),
        "truncated: the header record needs 9 bytes at offset 8",
        "logs/run.mcap",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "ros1_bag_empty",
        recording({"run.bag": b""}),
        "the file is empty (0 bytes)",
        "logs/run.bag",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "ros1_bag_garbage",
        recording({"run.bag": GARBAGE}),
        "not a ROS 1 v2.0 bag (bad magic",
        "logs/run.bag",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "rosbag2_storage_file_missing",
        recording({"run/metadata.yaml": METADATA}),
        "listed in logs/run/metadata.yaml but missing",
        "logs/run/run_0.mcap",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "annotations_invalid",
        recording({"run.mcap": GARBAGE, "run.mcap.annotations.yaml": "trials: [{task: 3}]\n"}),
        "invalid annotations (trials.0.task: Input should be a valid string",
        "logs/run.mcap.annotations.yaml",
        code=1,
        kept=KEPT_REPLAY,
    ),
    Refused(
        "robot logs",
        "no_recordings",
        recording({"notes.txt": "the recorder never started\n"}),
        "no recordings under logs",
        "logs",
        code=1,
        kept=KEPT_REPLAY,
    ),
]

CASES = PARAMS_CASES + PREDICT_CASES + CHECKPOINT_CASES + SHARD_CASES + RECORDING_CASES
