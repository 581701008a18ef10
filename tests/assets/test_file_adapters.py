"""The file-based dataset adapters: errors that name the file, safe archives, units and up
axes (exact ``scale_m`` and orientation after ingestion), explicit orders and names, each
dataset's layout rules, and the real IKEA-Manuals-at-Work sample."""

from __future__ import annotations

import io
import json
import stat
import subprocess
import sys
import tarfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from assemlm.assets.adapters import ADAPTERS, AdapterError
from assemlm.assets.adapters._layouts import natural_key, safe_id
from assemlm.assets.archives import (
    MAX_LINK_BYTES,
    RATIO_FREE_BYTES,
    ArchiveError,
    archive_stem,
    extract_archive,
    is_archive,
    link_target,
    path_problem,
)
from assemlm.assets.meshio import is_mesh_file
from tests.assets import (
    fixtures_biassembly,
    fixtures_breaking_bad,
    fixtures_folder,
    fixtures_ikea_manual,
    fixtures_partnet,
    fixtures_twobytwo,
)
from tests.assets.fixtures_folder import box, ingest_source, tower, write_parts, zip_folder
from tests.bad_inputs.scale_and_bombs import tar_gz_of_zeros, zip_of_zeros
from tests.conftest import SHARED_DATA

MINE = ["biassembly", "breaking_bad", "folder", "ikea_manual", "partnet", "twobytwo"]
FIXTURES = {
    "biassembly": fixtures_biassembly,
    "breaking_bad": fixtures_breaking_bad,
    "folder": fixtures_folder,
    "ikea_manual": fixtures_ikea_manual,
    "partnet": fixtures_partnet,
    "twobytwo": fixtures_twobytwo,
}
IKEA_SAMPLE = SHARED_DATA / "ikea_manual_sample"


# ----------------------------------------------------------------------------- helpers
def discover(adapter: str, root: Path, **options):
    a = ADAPTERS[adapter]
    return a.discover(root, a.options(options), 0)


def load_all(adapter: str, root: Path, **options):
    a = ADAPTERS[adapter]
    opts = a.options(options)
    return {ref.object_id: a.load(ref, opts) for ref in a.discover(root, opts, 0)}


def load_one(adapter: str, root: Path, object_id: str, **options):
    a = ADAPTERS[adapter]
    opts = a.options(options)
    ref = next(r for r in a.discover(root, opts, 0) if r.object_id == object_id)
    return a.load(ref, opts)


def extents(meshes) -> np.ndarray:
    return np.ptp(np.concatenate([m.vertices for m in meshes]), axis=0)


def two_boxes(folder: Path, names=("a.obj", "b.obj")) -> None:
    write_parts(folder, list(names), tower([(0.2, 0.2, 0.1), (0.1, 0.1, 0.3)]))


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("adapter", MINE)
def test_missing_root_is_an_error_naming_it(adapter: str, tmp_path: Path):
    missing = tmp_path / "nowhere"
    with pytest.raises(AdapterError, match=f"{missing}: source folder not found"):
        discover(adapter, missing)
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(AdapterError, match="not a folder"):
        discover(adapter, tmp_path / "file.txt")


@pytest.mark.parametrize("adapter", MINE)
def test_empty_root_is_an_error_naming_it(adapter: str, tmp_path: Path):
    with pytest.raises(AdapterError, match=f"{tmp_path}: no objects found for adapter '{adapter}'"):
        discover(adapter, tmp_path)


@pytest.mark.parametrize("adapter", MINE)
def test_unreadable_mesh_is_an_error_naming_the_file(adapter: str, tmp_path: Path):
    spec = FIXTURES[adapter].build(tmp_path / "in")
    a = ADAPTERS[adapter]
    opts = a.options(spec["options"])
    ref = next(r for r in a.discover(tmp_path / "in", opts, 0) if not is_archive(r.path))
    used = next(Path(f) for f in a.load(ref, opts).files if is_mesh_file(Path(f)))
    used.write_bytes(b"\x00 not a mesh")
    with pytest.raises(AdapterError, match=str(used)):
        a.load(ref, opts)


def test_one_broken_object_is_a_rejection_and_the_others_are_ingested(tmp_path: Path):
    fixtures_folder.build(tmp_path / "in")
    (tmp_path / "in" / "stool" / "seat.ply").write_bytes(b"not a mesh")
    (tmp_path / "in" / "empty").mkdir()
    report, stored = ingest_source("folder", tmp_path / "in", tmp_path / "store")
    rejected = {r.object_id: r for r in report.rejected}
    assert sorted(rejected) == ["empty", "stool"]
    assert str(tmp_path / "in" / "stool" / "seat.ply") in rejected["stool"].reason
    assert rejected["empty"].reason.startswith(f"AdapterError: {tmp_path / 'in' / 'empty'}: no part meshes")
    assert sorted(stored) == ["furniture_shelf", "lamp", "vase"]


def test_unknown_file_in_an_object_folder_is_an_error_naming_it(tmp_path: Path):
    two_boxes(tmp_path / "obj")
    (tmp_path / "obj" / "wheel.fbx").write_bytes(b"binary")
    (tmp_path / "obj" / "README.md").write_text("ignored")
    (tmp_path / "obj" / "a.mtl").write_text("ignored sidecar")
    (tmp_path / "obj" / ".DS_Store").write_bytes(b"ignored")
    with pytest.raises(AdapterError, match=f"{tmp_path / 'obj' / 'wheel.fbx'}: unknown file"):
        load_one("folder", tmp_path, "obj")
    (tmp_path / "obj" / "wheel.fbx").unlink()
    assert load_one("folder", tmp_path, "obj").names == ["a", "b"]


@pytest.mark.parametrize(
    ("text", "key", "problem"),
    [
        ("colour: red\n", "colour", "unknown key"),
        ("units: furlong\n", "units", "Input should be"),
        ("up: x\n", "up", "Input should be 'z' or 'y'"),
        ("macro_category: toys\n", "macro_category", "Input should be"),
        ("order: [0, 0]\n", "order", "must name each of the 2 parts once"),
        ("order: [a.obj, c.obj]\n", "order", "no part file 'c.obj'"),
        ("order: [0, 5]\n", "order", "index 5 out of range"),
        ("part_names: [one]\n", "part_names", "1 names for 2 part files"),
        ("part_names: {z.obj: zed}\n", "part_names", "no part files ['z.obj']"),
    ],
)
def test_bad_object_yaml_names_the_file_and_the_key(tmp_path: Path, text: str, key: str, problem: str):
    two_boxes(tmp_path / "obj")
    (tmp_path / "obj" / "object.yaml").write_text(text)
    with pytest.raises(AdapterError) as err:
        load_one("folder", tmp_path, "obj")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'obj' / 'object.yaml'}: key '{key}': ")
    assert problem in message


def test_object_yaml_that_is_not_a_mapping_or_not_yaml(tmp_path: Path):
    two_boxes(tmp_path / "obj")
    (tmp_path / "obj" / "object.yaml").write_text("- a\n- b\n")
    with pytest.raises(AdapterError, match="object.yaml: expected a mapping"):
        load_one("folder", tmp_path, "obj")
    (tmp_path / "obj" / "object.yaml").write_text("a: [\n")
    with pytest.raises(AdapterError, match="object.yaml: not valid YAML"):
        load_one("folder", tmp_path, "obj")


def test_options_are_validated_with_unknown_keys_refused():
    for name in MINE:
        with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
            ADAPTERS[name].options({"no_such_option": 1})
    with pytest.raises(ValidationError, match="units"):
        ADAPTERS["folder"].options({"units": -1})


def test_two_folders_with_one_id_are_an_error(tmp_path: Path):
    two_boxes(tmp_path / "a b")
    two_boxes(tmp_path / "a_b")
    with pytest.raises(AdapterError, match="both give the object id 'a_b'"):
        discover("folder", tmp_path)


# ----------------------------------------------------------------------------- archives
def zip_with(path: Path, members: dict[str, bytes], links: dict[str, str] | None = None) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
        for name, target in (links or {}).items():
            info = zipfile.ZipInfo(name)
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, target)
    return path


def tar_with(path: Path, members: dict[str, bytes], links: dict[str, str] | None = None, hard: bool = False) -> Path:
    with tarfile.open(path, "w:gz") as tf:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tf.addfile(info, io.BytesIO(data))
        for name, target in (links or {}).items():
            info = tarfile.TarInfo(name)
            info.type = tarfile.LNKTYPE if hard else tarfile.SYMTYPE
            info.linkname = target
            tf.addfile(info)
    return path


def part_bytes() -> dict[str, bytes]:
    a, b = tower([(0.2, 0.2, 0.1), (0.1, 0.1, 0.3)])
    return {"obj/a.obj": a.export(file_type="obj").encode(), "obj/b.obj": b.export(file_type="obj").encode()}


@pytest.mark.parametrize(
    ("make", "member", "problem"),
    [
        (lambda p: zip_with(p / "x.zip", {**part_bytes(), "../evil.obj": b"x"}), "../evil.obj", "path with '..'"),
        (lambda p: zip_with(p / "x.zip", {**part_bytes(), "obj/../../evil.obj": b"x"}), "obj/../../evil.obj", "'..'"),
        (lambda p: tar_with(p / "x.tar.gz", {**part_bytes(), f"{p.parent}/evil.obj": b"x"}), "{}/evil.obj", "absolute"),
        (lambda p: zip_with(p / "x.zip", {**part_bytes(), "C:\\evil.obj": b"x"}), "C:\\evil.obj", "absolute path"),
        (lambda p: tar_with(p / "x.tar.gz", part_bytes(), {"obj/c.obj": "/etc/passwd"}), "obj/c.obj", "points outside"),
        (lambda p: tar_with(p / "x.tar.gz", part_bytes(), {"obj/c.obj": "../../c.obj"}), "obj/c.obj", "points outside"),
        (lambda p: tar_with(p / "x.tar.gz", part_bytes(), {"obj/c.obj": "../x"}, hard=True), "obj/c.obj", "hard link"),
        (lambda p: zip_with(p / "x.zip", part_bytes(), {"obj/c.obj": "../../../etc/passwd"}), "obj/c.obj", "symlink"),
    ],
)
def test_unsafe_archive_members_are_refused_naming_archive_and_member(tmp_path: Path, make, member: str, problem: str):
    sources = tmp_path / "src"
    sources.mkdir()
    archive = make(sources)
    member = member.format(tmp_path)
    with pytest.raises(AdapterError) as err:
        load_one("folder", sources, archive_stem(archive))
    assert str(err.value).startswith(f"{archive}: member {member!r}: ")
    assert problem in str(err.value)
    assert not (tmp_path / "evil.obj").exists()
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(ArchiveError):
        extract_archive(archive, out)
    assert list(out.iterdir()) == []  # nothing written before the checks passed


def test_archive_links_inside_are_copies_and_chained_links_cannot_escape(tmp_path: Path):
    archive = tar_with(tmp_path / "ok.tar.gz", part_bytes(), {"obj/c.obj": "b.obj"})
    out = tmp_path / "out"
    out.mkdir()
    extract_archive(archive, out)
    copy = out / "obj" / "c.obj"
    assert copy.is_file() and not copy.is_symlink()
    assert copy.read_bytes() == (out / "obj" / "b.obj").read_bytes()
    # obj/up -> obj itself; obj/up/x -> ../../.. leaves by its name (and would on disk too)
    chained = tar_with(tmp_path / "chain.tar.gz", part_bytes(), {"obj/up": ".", "obj/up/x": "../../.."})
    out2 = tmp_path / "out2"
    out2.mkdir()
    with pytest.raises(ArchiveError, match="member 'obj/up/x': symlink to '../../..' points outside"):
        extract_archive(chained, out2)
    # links are never created on disk, and a link to a folder is refused
    to_dir = tar_with(tmp_path / "dir.tar.gz", part_bytes(), {"obj/up": "."})
    with pytest.raises(ArchiveError, match="member 'obj/up': link to 'obj', which is not a regular file"):
        extract_archive(to_dir, out2)
    assert not any(p.is_symlink() for p in out2.rglob("*"))


def test_archive_limits_and_unreadable_archives(tmp_path: Path):
    archive = zip_with(tmp_path / "big.zip", part_bytes())
    with pytest.raises(ArchiveError, match="bytes of content, more than the limit of 10"):
        extract_archive(archive, tmp_path, max_bytes=10)
    with pytest.raises(ArchiveError, match="2 members, more than the limit of 1"):
        extract_archive(archive, tmp_path, max_members=1)
    (tmp_path / "bad.zip").write_bytes(b"PK nonsense")
    with pytest.raises(ArchiveError, match=f"{tmp_path / 'bad.zip'}: unreadable .zip archive"):
        extract_archive(tmp_path / "bad.zip", tmp_path)


MIB = 2**20
#: Lists both bombs in a child process; prints its peak RSS before and after, and the errors.
LIST_BOMBS = """
import json, resource, sys
from pathlib import Path
from assemlm.assets.archives import ArchiveError, extract_archive
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
errors = []
for archive, dest in zip(sys.argv[1::2], sys.argv[2::2]):
    try:
        extract_archive(Path(archive), Path(dest))
        errors.append(None)
    except ArchiveError as exc:
        errors.append(str(exc))
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"base_kib": base, "peak_kib": peak, "errors": errors}))
"""


@pytest.fixture(scope="module")
def bombs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """1 GiB of zeros each, a few MB on disk: a zip of one member, a .tar.gz of 16 x 64 MiB."""
    base = tmp_path_factory.mktemp("bombs")
    zip_bomb = zip_of_zeros(base / "bomb.zip", {"bomb/b.obj": 2**30}, level=1)
    tar_bomb = tar_gz_of_zeros(base / "bomb.tar.gz", {f"bomb/part_{i:02d}.obj": 64 * MIB for i in range(16)}, level=1)
    return zip_bomb, tar_bomb


def test_bombs_are_refused_from_the_listing_with_flat_memory(bombs, tmp_path: Path):
    zip_bomb, tar_bomb = bombs
    dests = [tmp_path / "zip", tmp_path / "tar"]
    for d in dests:
        d.mkdir()
    argv = [str(p) for pair in zip(bombs, dests) for p in pair]
    run = subprocess.run([sys.executable, "-c", LIST_BOMBS, *argv], capture_output=True, text=True, check=True)
    out = json.loads(run.stdout)
    zip_size, tar_size = zip_bomb.stat().st_size, tar_bomb.stat().st_size
    assert out["errors"][0] == (
        f"{zip_bomb}: compression ratio {2**30 / zip_size:.1f}, more than the limit of 100 (a decompression "
        f"bomb?): the members up to 'bomb/b.obj' declare {2**30} bytes of content in {zip_size} bytes on disk"
    )
    crossing = 100 * tar_size // (64 * MIB) + 1  # members read, header by header, until the ratio is passed
    assert crossing < 16  # refused before the last header
    assert out["errors"][1] == (
        f"{tar_bomb}: compression ratio {crossing * 64 * MIB / tar_size:.1f}, more than the limit of 100 (a "
        f"decompression bomb?): the members up to 'bomb/part_{crossing - 1:02d}.obj' declare "
        f"{crossing * 64 * MIB} bytes of content in {tar_size} bytes on disk"
    )
    assert out["peak_kib"] - out["base_kib"] < 100 * 1024  # flat: under 100 MiB above the baseline
    assert [list(d.iterdir()) for d in dests] == [[], []]  # nothing written


def test_compression_ratio_limit_is_exact(tmp_path: Path):
    archive = zip_of_zeros(tmp_path / "z.zip", {"bomb/b.obj": 2 * MIB}, level=9)
    ratio = 2 * MIB / archive.stat().st_size  # about 1000: zeros deflate that well
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(ArchiveError, match=rf"compression ratio {ratio:.1f}, more than the limit of 100 "):
        extract_archive(archive, out)
    assert list(out.iterdir()) == []
    with pytest.raises(ArchiveError, match=f"more than the limit of {ratio * (1 - 1e-9):g}"):
        extract_archive(archive, out, max_ratio=ratio * (1 - 1e-9))
    extract_archive(archive, out, max_ratio=ratio * (1 + 1e-9))
    assert (out / "bomb" / "b.obj").stat().st_size == 2 * MIB
    # at most RATIO_FREE_BYTES of content is never a bomb, whatever its ratio
    assert RATIO_FREE_BYTES == MIB
    extract_archive(zip_of_zeros(tmp_path / "free.zip", {"a.obj": MIB}), tmp_path / "out")
    with pytest.raises(ArchiveError, match="compression ratio"):
        extract_archive(zip_of_zeros(tmp_path / "over.zip", {"a.obj": MIB + 1}), tmp_path / "out")


def test_zip_symlink_member_is_read_only_when_small(tmp_path: Path):
    archive = zip_with(tmp_path / "l.zip", part_bytes(), {"obj/c.obj": "b" * (MAX_LINK_BYTES + 1)})
    with pytest.raises(ArchiveError, match=f"member 'obj/c.obj': symlink of {MAX_LINK_BYTES + 1} bytes"):
        extract_archive(archive, tmp_path)


def test_archive_names_and_member_path_rules():
    assert [archive_stem(Path(n)) for n in ("a.zip", "b.tar.gz", "c.TGZ", "d.tar")] == ["a", "b", "c", "d"]
    assert not is_archive(Path("a.obj")) and not is_archive(Path(".zip"))
    assert path_problem("obj/a.obj") is None and path_problem("./a..b.obj") is None
    assert "absolute" in path_problem("/a") and "absolute" in path_problem("D:/a")
    assert "'..'" in path_problem("a/../../b") and "'..'" in path_problem("a\\..\\..\\b")
    assert link_target("obj/c", "b", True) == "obj/b"
    assert link_target("obj/c", "../b", True) == "b"
    assert link_target("obj/c", "../../b", True) is None and link_target("c", "/b", True) is None
    assert link_target("obj/c", "obj/b", False) == "obj/b"


def test_tar_archive_object_loads_like_its_folder(tmp_path: Path):
    fixture = tmp_path / "plain"
    two_boxes(fixture / "thing")
    (fixture / "thing" / "object.yaml").write_text("category: blocks\nunits: mm\n")
    src = tmp_path / "src"
    src.mkdir()
    with tarfile.open(src / "thing.tar.gz", "w:gz") as tf:
        tf.add(fixture / "thing", arcname="thing")
    zip_folder(fixture / "thing", src / "flat.zip", ".")
    folder = load_one("folder", fixture, "thing")
    for object_id in ("thing", "flat"):
        packed = load_one("folder", src, object_id)
        assert packed.names == folder.names and packed.category == "blocks"
        assert packed.metres_per_unit == 0.001
        for (_, a), (_, b) in zip(packed.parts, folder.parts):
            assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert load_one("folder", src, "thing").files[0] == f"{src / 'thing.tar.gz'}!thing/a.obj"


# ----------------------------------------------------------------------------- folder
def test_folder_layout_ids_categories_names_and_order(tmp_path: Path):
    fixtures_folder.build(tmp_path / "in")
    refs = discover("folder", tmp_path / "in", category="misc")
    assert [(r.object_id, r.category) for r in refs] == [
        ("furniture_shelf", "furniture"),
        ("lamp", "misc"),
        ("stool", "misc"),
        ("vase", "misc"),
    ]
    objects = load_all("folder", tmp_path / "in", category="misc", macro_category="furniture")
    shelf, lamp, stool, vase = (objects[k] for k in ("furniture_shelf", "lamp", "stool", "vase"))
    assert shelf.names == ["side panel", "b_board"] and shelf.order == [1, 0]
    assert (shelf.category, shelf.macro_category, shelf.up, shelf.metres_per_unit) == ("shelf", "furniture", "y", 0.01)
    assert (shelf.license, shelf.attribution) == ("CC0-1.0", "fixture")
    assert (lamp.category, lamp.metres_per_unit, lamp.up) == ("lamp", 1.0, "z")
    assert (stool.category, stool.macro_category, stool.up, stool.metres_per_unit) == ("misc", "furniture", "z", None)
    assert (stool.license, stool.attribution, stool.order, stool.split) == ("unknown", "", None, None)
    assert vase.up == "y"  # every part glTF: 'auto' -> y


def test_folder_units_and_up_give_exact_scale_and_z_up(tmp_path: Path):
    fixtures_folder.build(tmp_path / "in")
    report, stored = ingest_source("folder", tmp_path / "in", tmp_path / "store", units="inch")
    assert not report.rejected
    shelf, meshes = stored["furniture_shelf"]  # cm, y-up, 62 cm tall along y
    assert shelf.scale_m == pytest.approx(0.01 * 62, rel=1e-12) and shelf.original_up == "y"
    assert np.argmax(extents(meshes)) == 2 and extents(meshes)[2] == pytest.approx(1.0, abs=1e-9)
    assert shelf.order == [1, 0] and [p.name for p in shelf.parts] == ["side panel", "b_board"]
    stool, _ = stored["stool"]  # no object.yaml: the 'inch' option; 0.45 inch tall (PLY: float32)
    assert stool.scale_m == pytest.approx(0.0254 * float(np.float32(0.45)), rel=1e-12)
    lamp, _ = stored["lamp"]  # object.yaml units m wins over the option
    assert lamp.scale_m == pytest.approx(0.52, rel=1e-12)
    vase, meshes = stored["vase"]
    assert vase.original_up == "y" and np.argmax(extents(meshes)) == 2


def test_folder_units_number_none_and_mixed_gltf(tmp_path: Path):
    two_boxes(tmp_path / "obj")
    (tmp_path / "obj" / "object.yaml").write_text("units: 0.5\n")
    assert load_one("folder", tmp_path, "obj", units="cm").metres_per_unit == 0.5
    (tmp_path / "obj" / "object.yaml").write_text("units: none\n")
    assert load_one("folder", tmp_path, "obj", units="cm").metres_per_unit is None
    (tmp_path / "obj" / "object.yaml").write_text("units: null\n")
    assert load_one("folder", tmp_path, "obj", units="cm").metres_per_unit is None
    (tmp_path / "obj" / "object.yaml").write_text("category: x\n")
    assert load_one("folder", tmp_path, "obj", units="cm").metres_per_unit == 0.01
    write_parts(tmp_path / "mixed", ["a.obj", "b.glb"], tower([(0.2, 0.2, 0.1), (0.1, 0.1, 0.3)]))
    with pytest.raises(AdapterError, match="glTF/GLB parts mixed with other formats"):
        load_one("folder", tmp_path, "mixed")
    assert load_one("folder", tmp_path, "mixed", up="y").up == "y"


def test_folder_parts_in_natural_file_order(tmp_path: Path):
    names = ["part_10.obj", "part_2.obj", "part_1.obj"]
    write_parts(tmp_path / "obj", names, tower([(0.2, 0.2, 0.1)] * 3))
    (tmp_path / "obj" / "object.yaml").write_text("order: [part_10.obj, 1, part_1.obj]\n")
    obj = load_one("folder", tmp_path, "obj")
    assert obj.names == ["part_1", "part_2", "part_10"] and obj.order == [2, 1, 0]
    assert sorted(["b10", "b2", "a", "b1"], key=natural_key) == ["a", "b1", "b2", "b10"]
    assert safe_id("Cat", "my chair (2)") == "Cat_my_chair__2_"


# ----------------------------------------------------------------------------- IKEA
def test_ikea_layouts_ids_categories_and_metadata(tmp_path: Path):
    fixtures_ikea_manual.build(tmp_path / "in")
    refs = discover("ikea_manual", tmp_path / "in")
    assert [(r.object_id, r.category) for r in refs] == [("table_lack_fixture", "Table"), ("bench_fixture", "Bench")]
    bench = load_one("ikea_manual", tmp_path / "in", "bench_fixture")
    assert (bench.up, bench.metres_per_unit, bench.split, bench.order) == ("y", None, "zeroshot", None)
    assert (bench.macro_category, bench.license, bench.names) == ("furniture", "CC-BY-4.0", ["00", "01"])
    assert bench.attribution.startswith("Yunong Liu, Cristobal Eyzaguirre") and "NeurIPS 2024 D&B" in bench.attribution
    assert load_one("ikea_manual", tmp_path / "in", "bench_fixture", units="cm").metres_per_unit == 0.01
    assert load_one("ikea_manual", tmp_path / "in", "bench_fixture", category="Misc").category == "Misc"


def test_ikea_unknown_category_name_rejects_that_piece_only(tmp_path: Path):
    fixtures_ikea_manual.build(tmp_path / "in")
    two_boxes(tmp_path / "in" / "sofa_ektorp", ("00.obj", "01.obj"))
    with pytest.raises(AdapterError, match=f"{tmp_path / 'in' / 'sofa_ektorp'}: category name 'sofa' is not in"):
        load_one("ikea_manual", tmp_path / "in", "sofa_ektorp")
    assert load_one("ikea_manual", tmp_path / "in", "sofa_ektorp", category_map={"sofa": "Sofa"}).category == "Sofa"


def test_ikea_y_up_fixture_ends_tallest_in_z(tmp_path: Path):
    fixtures_ikea_manual.build(tmp_path / "in")
    _, stored = ingest_source("ikea_manual", tmp_path / "in", tmp_path / "store", units="m")
    record, meshes = stored["table_lack_fixture"]
    assert record.original_up == "y" and record.split == "zeroshot"
    assert np.argmax(extents(meshes)) == 2 and record.scale_m == pytest.approx(0.85, rel=1e-12)


def test_ikea_real_sample_is_ingested(tmp_path: Path):
    if not IKEA_SAMPLE.is_dir():
        pytest.skip(f"IKEA-Manuals-at-Work sample absent: {IKEA_SAMPLE} does not exist")
    start = time.perf_counter()
    report, stored = ingest_source("ikea_manual", IKEA_SAMPLE, tmp_path / "store")
    elapsed = time.perf_counter() - start
    assert report.rejected == []
    assert {a.id: (a.category, a.n_parts) for a in report.accepted} == {
        "bench_sjalland": ("Bench", 4),
        "chair_jokkmokk": ("Chair", 8),
        "table_lack": ("Table", 6),
    }
    for object_id, (record, _meshes) in stored.items():
        assert (record.original_up, record.split, record.scale_m) == ("y", "zeroshot", None), object_id
        assert record.license == "CC-BY-4.0" and record.macro_category == "furniture"
        assert record.product == object_id.split("_", 1)[1]
        names = [p.name for p in record.parts]  # from the geometry: the files are named 00, 01, ...
        assert len(set(names)) == len(names) and not any(n.isdigit() for n in names)
    assert [p.name for p in stored["table_lack"][0].parts] == [
        "panel_upper",
        "panel_lower",
        "leg_front_left",
        "leg_front_right",
        "leg_back_right",
        "leg_back_left",
    ]
    chair = extents(stored["chair_jokkmokk"][1])
    assert np.argmax(chair) == 2  # the chair stands: its height (source y) is now z
    # every repair is a duplicate-geometry clean-up (the files store each face twice, with
    # opposite windings) or the re-orientation of what is left
    assert report.repairs and all(
        any(
            k in r.repair
            for k in (
                "duplicate vertices",
                "duplicate faces",
                "degenerate faces",
                "consistent winding",
                "inverted all faces",
                "(from its geometry)",
            )
        )
        for r in report.repairs
    )
    assert sum("(from its geometry)" in r.repair for r in report.repairs) == 4 + 8 + 6
    assert any("consistent winding" in r.repair for r in report.repairs)
    assert elapsed < 30


# ----------------------------------------------------------------------------- PartNet
def test_partnet_parts_are_unions_at_the_chosen_level(tmp_path: Path):
    fixtures_partnet.build(tmp_path / "in")
    refs = discover("partnet", tmp_path / "in")
    assert [(r.object_id, r.category) for r in refs] == [("1001", "Chair"), ("2002", "Mug")]
    chair = load_one("partnet", tmp_path / "in", "1001")
    assert chair.names == ["chair_base", "chair_seat"] and [len(m.faces) for m in chair.meshes] == [24, 12]
    assert (chair.macro_category, chair.up, chair.metres_per_unit) == ("furniture", "y", None)
    assert chair.changes == ["merged 3 leaf obj files into 2 parts at hierarchy level 1"]
    deep = load_one("partnet", tmp_path / "in", "1001", level=2)
    assert deep.names == ["leg", "leg", "chair_seat"] and deep.changes == []
    mug = load_one("partnet", tmp_path / "in", "2002", level=3)  # leaves end above level 3
    assert mug.names == ["body", "handle"] and mug.macro_category == "daily"
    assert load_one("partnet", tmp_path / "in", "2002", macro_map={"Mug": "furniture"}).macro_category == "furniture"
    assert [r.object_id for r in discover("partnet", tmp_path / "in", categories=["Mug"])] == ["2002"]


def test_partnet_errors_name_result_json_and_missing_objs(tmp_path: Path):
    fixtures_partnet.build(tmp_path / "in")
    result = tmp_path / "in" / "1001" / "result.json"
    tree = json.loads(result.read_text())
    tree[0]["children"][1]["objs"] = ["original-1"]  # the seat claims a leg's obj too
    result.write_text(json.dumps(tree))
    with pytest.raises(AdapterError, match=f"{result}: obj 'original-1' belongs to two parts"):
        load_one("partnet", tmp_path / "in", "1001")
    tree[0]["children"][1]["objs"] = ["missing-9"]
    result.write_text(json.dumps(tree))
    with pytest.raises(AdapterError, match=f"{tmp_path / 'in' / '1001' / 'objs' / 'missing-9.obj'}: no such file"):
        load_one("partnet", tmp_path / "in", "1001")
    (tmp_path / "in" / "2002" / "meta.json").write_text("{not json")
    refs = discover("partnet", tmp_path / "in", categories=["Chair"])  # the broken one is kept
    assert [r.object_id for r in refs] == ["1001", "2002"]
    with pytest.raises(AdapterError, match=f"{tmp_path / 'in' / '2002' / 'meta.json'}: not valid JSON"):
        load_one("partnet", tmp_path / "in", "2002")


def test_partnet_y_up_ends_tallest_in_z(tmp_path: Path):
    fixtures_partnet.build(tmp_path / "in")
    _, stored = ingest_source("partnet", tmp_path / "in", tmp_path / "store", units="m")
    record, meshes = stored["1001"]  # source extents x 0.5, y (up) 0.45, z 0.4
    assert np.allclose(extents(meshes), np.array([0.5, 0.4, 0.45]) / 0.5, atol=1e-9)
    assert record.scale_m == pytest.approx(0.5, rel=1e-12) and record.original_up == "y"


# ----------------------------------------------------------------------------- Breaking Bad
def test_breaking_bad_ids_kinds_and_limits(tmp_path: Path):
    fixtures_breaking_bad.build(tmp_path / "in")
    fixtures_breaking_bad.write_fracture(tmp_path / "in" / "Bowl" / "abc123" / "fractured_10", 2)
    fixtures_breaking_bad.write_fracture(tmp_path / "in" / "Bowl" / "abc123" / "fracture_2", 2)
    (tmp_path / "in" / "Bowl" / "abc123" / "compressed_notes").mkdir()
    ids = [r.object_id for r in discover("breaking_bad", tmp_path / "in")]
    assert ids == ["Bowl_abc123_0", "Bowl_abc123_2", "Bowl_abc123_10", "Bowl_abc123_mode_1", "Mug_1_3"]  # k order
    assert [r.object_id for r in discover("breaking_bad", tmp_path / "in", kinds=["mode"])] == ["Bowl_abc123_mode_1"]
    limited = discover("breaking_bad", tmp_path / "in", max_per_object=1)
    assert [r.object_id for r in limited] == ["Bowl_abc123_0", "Bowl_abc123_mode_1", "Mug_1_3"]
    assert [r.object_id for r in discover("breaking_bad", tmp_path / "in", categories=["Mug"])] == ["Mug_1_3"]
    bowl = load_one("breaking_bad", tmp_path / "in", "Bowl_abc123_0")
    assert bowl.names == ["piece_0", "piece_1", "piece_2"]
    assert (bowl.macro_category, bowl.up, bowl.metres_per_unit, bowl.category) == ("fragment", "y", None, "Bowl")


def test_breaking_bad_flat_subset_and_official_splits(tmp_path: Path):
    root = tmp_path / "data" / "artifact"
    fixtures_breaking_bad.write_fracture(root / "39084_sf" / "fractured_0", 2)
    fixtures_breaking_bad.write_fracture(root / "39084_sf" / "fractured_1", 2)
    fixtures_breaking_bad.write_fracture(root / "39085_sf" / "fractured_0", 2)
    splits = tmp_path / "data" / "data_split"
    splits.mkdir()
    (splits / "artifact.train.txt").write_text("artifact/39084_sf/fractured_0\nartifact/39085_sf\n")
    (splits / "artifact.val.txt").write_text("artifact/39084_sf/fractured_1\n")
    refs = discover(
        "breaking_bad",
        root,
        split_files={"../data_split/artifact.train.txt": "train", "../data_split/artifact.val.txt": "test"},
    )
    assert [(r.object_id, r.category, r.key) for r in refs] == [
        ("artifact_39084_sf_0", "artifact", "train"),
        ("artifact_39084_sf_1", "artifact", "test"),
        ("artifact_39085_sf_0", "artifact", "train"),
    ]
    assert discover("breaking_bad", root, category="Artifact")[0].object_id == "Artifact_39084_sf_0"
    (splits / "artifact.val.txt").write_text("artifact/39084_sf/fractured_0\n")
    with pytest.raises(AdapterError, match="artifact.val.txt:1: 'artifact/39084_sf/fractured_0' is also listed"):
        discover(
            "breaking_bad",
            root,
            split_files={"../data_split/artifact.train.txt": "train", "../data_split/artifact.val.txt": "test"},
        )
    with pytest.raises(AdapterError, match="nope.txt: split list not found"):
        discover("breaking_bad", root, split_files={"nope.txt": "train"})


def test_breaking_bad_split_reaches_the_store_and_y_up_becomes_z(tmp_path: Path):
    fixtures_breaking_bad.build(tmp_path / "in")
    (tmp_path / "everyday.val.txt").write_text("everyday/Mug/1/fractured_3\n")
    _, stored = ingest_source(
        "breaking_bad", tmp_path / "in", tmp_path / "store", split_files={"../everyday.val.txt": "test"}
    )
    assert stored["Mug_1_3"][0].split == "test" and stored["Bowl_abc123_0"][0].split is None
    assert np.argmax(extents(stored["Mug_1_3"][1])) == 2


# ----------------------------------------------------------------------------- pairs
def test_twobytwo_prefers_new_meshes_and_skips_proxies(tmp_path: Path):
    fixtures_twobytwo.build(tmp_path / "in")
    refs = discover("twobytwo", tmp_path / "in")
    assert [(r.object_id, r.category) for r in refs] == [
        ("insert_flower_1", "insert_flower"),
        ("plug_socket_7", "plug_socket"),
    ]
    flower = load_one("twobytwo", tmp_path / "in", "insert_flower_1")
    assert flower.names == ["partA", "partB"] and flower.files[0].endswith("partA_new.obj")
    assert flower.changes == ["part 'partA': used partA_new.obj (corrected release) instead of partA.obj"]
    assert (flower.up, flower.macro_category, flower.metres_per_unit) == ("z", "daily", None)
    assert [r.object_id for r in discover("twobytwo", tmp_path / "in", categories=["plug_socket"])] == ["plug_socket_7"]


def test_twobytwo_pair_without_two_parts_is_rejected(tmp_path: Path):
    fixtures_twobytwo.build(tmp_path / "in")
    pair = tmp_path / "in" / "plug_socket" / "7"
    write_parts(pair, ["partC.obj"], [box((0.01, 0.01, 0.01), (0, 0, 0.1))])
    with pytest.raises(AdapterError, match=f"{pair}: 3 part meshes .* expected exactly 2"):
        load_one("twobytwo", tmp_path / "in", "plug_socket_7")


def test_biassembly_split_file_and_piece_count(tmp_path: Path):
    spec = fixtures_biassembly.build(tmp_path / "in")
    refs = discover("biassembly", tmp_path / "in", **spec["options"])
    assert [(r.object_id, r.category, r.key) for r in refs] == [
        ("Mug_5b0c679e_fractured_0", "Mug", "test"),
        ("Vase_1_mode_2", "Vase", "train"),
    ]
    assert [r.key for r in discover("biassembly", tmp_path / "in")] == [None, None]
    mug = load_one("biassembly", tmp_path / "in", "Mug_5b0c679e_fractured_0", **spec["options"])
    assert mug.names == ["piece_0", "piece_1"] and (mug.macro_category, mug.split, mug.up) == ("fragment", "test", "y")
    fixtures_breaking_bad.write_fracture(tmp_path / "in" / "Vase" / "1" / "mode_2", 3)
    with pytest.raises(AdapterError, match="mode_2: 3 piece meshes, expected exactly 2"):
        load_one("biassembly", tmp_path / "in", "Vase_1_mode_2")
    with pytest.raises(AdapterError, match="missing.json: split file not found"):
        discover("biassembly", tmp_path / "in", split_file="missing.json")
