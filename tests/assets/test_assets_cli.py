"""``assemlm assets list | preview | fetch``: output, the PNG, and errors with exit status."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from assemlm.assets.cli import category_rows, find_object, stored_objects
from assemlm.assets.ingest import ingest
from assemlm.assets.preview import PALETTE, exploded_offsets, part_colours
from assemlm.assets.store import read_object
from assemlm.cli import main
from assemlm.config import validate

CATEGORIES = ["peg_in_hole", "broken_box", "store_cans"]
# validate.overlap_fraction takes the volume of an empty intersection (trimesh warns 0/0)
pytestmark = pytest.mark.filterwarnings("ignore:.*encountered in divide:RuntimeWarning")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("store")
    params = validate({"seed": 0, "assets": {"procedural": {"categories": CATEGORIES, "instances_per_category": 2}}})
    report = ingest(params, root, progress=False)
    assert len(report.accepted) == 6
    return root


def words(text: str) -> str:
    """Rich wraps long lines; compare with single spaces."""
    return " ".join(text.split())


def run(capsys: pytest.CaptureFixture, *argv: str) -> tuple[int, str, str]:
    status = main(["assets", *argv])
    out, err = capsys.readouterr()
    return status, out, words(err)


# ----------------------------------------------------------------------------- list
def test_list_table_by_source_and_category(store: Path, capsys) -> None:
    status, out, _ = run(capsys, "list", "--store", str(store))
    assert status == 0
    rows = {
        line.split("│")[2].strip(): [c.strip() for c in line.split("│")[1:-1]]
        for line in out.splitlines()
        if line.startswith("│")
    }
    assert rows["peg_in_hole"] == ["procedural", "peg_in_hole", "daily", "2", "4"]
    assert rows["broken_box"][2:4] == ["fragment", "2"]
    assert rows["store_cans"] == ["procedural", "store_cans", "daily", "2", "10"]
    assert rows["3 categories"][3] == "6"  # the total row


def test_category_rows_count_objects_and_parts(store: Path) -> None:
    rows = category_rows(stored_objects(store))
    assert [(r.category, r.macro_category, r.objects) for r in rows] == [
        ("broken_box", "fragment", 2),
        ("peg_in_hole", "daily", 2),
        ("store_cans", "daily", 2),
    ]
    assert rows[1].parts == 4 and rows[2].parts == 10


# ----------------------------------------------------------------------------- preview
def test_preview_png_size_colours_and_legend(store: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cans.png"
    status, stdout, _ = run(
        capsys, "preview", "store_cans_00001", "--out", str(out), "--size", "480x320", "--store", str(store)
    )
    assert status == 0 and f"wrote {out}" in stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = Image.open(out)
    assert image.format == "PNG" and image.size == (480, 320)
    pixels = np.asarray(image.convert("RGB")).reshape(-1, 3)
    colours = {tuple(p) for p in pixels}
    assert len(colours) > 200  # Lambert shading of five coloured parts
    for hex_colour in PALETTE[:5]:  # every part's legend swatch is drawn in its exact colour
        rgb = tuple(int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
        assert rgb in colours, hex_colour


def test_part_colours_distinct_beyond_the_palette() -> None:
    colours = part_colours(40)
    assert colours.shape == (40, 3) and len({tuple(np.round(c, 6)) for c in colours}) == 40
    assert np.all((colours >= 0) & (colours <= 1))


def test_exploded_view_moves_parts_off_the_base(store: Path) -> None:
    _, meshes = read_object(store / "procedural" / "peg_in_hole_00000")
    offsets = exploded_offsets(meshes)
    block, peg = meshes
    assert np.array_equal(offsets[0], np.zeros(3))  # the base stays
    assert peg.vertices[:, 2].min() + offsets[1][2] > block.vertices[:, 2].max()  # out of the hole


# ----------------------------------------------------------------------------- errors
def test_unknown_object_lists_closest_ids(store: Path, capsys) -> None:
    status, _, err = run(capsys, "preview", "peg_in_hole_0001", "--store", str(store))
    assert status == 1
    assert "unknown object 'peg_in_hole_0001'; closest: peg_in_hole_00001, peg_in_hole_00000" in err


def test_unknown_object_in_source(store: Path) -> None:
    with pytest.raises(ValueError, match="unknown object 'peg_in_hole_00000' in source 'ikea'"):
        find_object(stored_objects(store), "peg_in_hole_00000", "ikea")


def test_missing_store_says_run_ingest(tmp_path: Path, capsys) -> None:
    for argv in (["list"], ["preview", "x"]):
        status, _, err = run(capsys, *argv, "--store", str(tmp_path / "nope"))
        assert status == 1 and f"no asset store at {tmp_path / 'nope'}: run `assemlm ingest`" in err
    (tmp_path / "empty").mkdir()
    status, _, err = run(capsys, "list", "--store", str(tmp_path / "empty"))
    assert status == 1 and "holds no objects" in err


def test_fetch_errors(tmp_path: Path, capsys) -> None:
    status, _, err = run(capsys, "fetch", "procedural", "--path", str(tmp_path))
    assert status == 1 and "adapter 'procedural' has nothing to fetch" in err
    status, _, err = run(capsys, "fetch", "no_such_adapter")
    assert status == 1 and "unknown adapter 'no_such_adapter'; registered:" in err and "procedural" in err


def test_bad_size_is_a_usage_error(store: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["assets", "preview", "peg_in_hole_00000", "--size", "big", "--store", str(store)])
    assert exit_info.value.code == 2
    assert "expected WIDTHxHEIGHT" in capsys.readouterr().err
