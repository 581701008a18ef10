"""Descriptive part names from geometry: which names are meaningful, shape words, position
modifiers and ordinals on synthetic boxes, and the real IKEA-Manuals-at-Work sample (named
parts, then every step of every piece gets a precise and a vague instruction)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from assemlm.assets.ingest import canonicalize
from assemlm.assets.naming import AXIS_WORDS, descriptive_names, is_meaningful_name
from assemlm.bench.generate import part_clouds, step_instructions
from assemlm.bench.instructions import MODIFIERS, StepGeometry, spoken_name
from assemlm.bench.order import assembly_order
from assemlm.config import PROJECT_ROOT, load_params
from tests.conftest import SHARED_DATA

IKEA_SAMPLE = SHARED_DATA / "ikea_manual_sample"
PIECES = ("bench_sjalland", "chair_jokkmokk", "table_lack")


def box(lo, hi) -> trimesh.Trimesh:
    """An axis-aligned box mesh from corner ``lo`` to ``hi`` (canonical units)."""
    return trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))


def table() -> dict[str, trimesh.Trimesh]:
    """A four-leg table (1 x 0.6 x 0.5) by the names its parts should get, legs listed in
    an order unrelated to their positions."""
    legs = {}
    for (fb, y), (lr, x) in [
        (("back", 0.25), ("right", 0.45)),
        (("front", -0.3), ("left", -0.5)),
        (("back", 0.25), ("left", -0.5)),
        (("front", -0.3), ("right", 0.45)),
    ]:
        legs[f"leg_{fb}_{lr}"] = box([x, y, 0.0], [x + 0.05, y + 0.05, 0.45])
    return {**legs, "panel": box([-0.5, -0.3, 0.45], [0.5, 0.3, 0.5])}


def ambiguous_pairs(names: list[str]) -> list[tuple[str, str]]:
    """Pairs (a, b) where every word of ``a`` is a word of ``b``: "the a" would name both."""
    words = {n: set(n.split("_")) for n in names}
    return [(a, b) for a in names for b in names if a != b and words[a] <= words[b]]


def load_piece(piece: str) -> list[trimesh.Trimesh]:
    """The piece's part meshes in the canonical frame, as ingestion puts them (y-up source)."""
    files = sorted((IKEA_SAMPLE / piece).glob("*.obj"))
    meshes, _ = canonicalize([trimesh.load(f, force="mesh") for f in files], "y")
    return meshes


@pytest.fixture
def ikea_sample() -> Path:
    if not IKEA_SAMPLE.is_dir():
        pytest.skip(f"IKEA-Manuals-at-Work sample absent: {IKEA_SAMPLE} does not exist")
    return IKEA_SAMPLE


# ----------------------------------------------------------------------------- meaningful
@pytest.mark.parametrize(
    "name",
    [
        "00",
        "3",
        "",
        "_",
        "part_01",
        "part3",
        "mesh_2",
        "piece_4",
        "obj12",
        "geometry_0",
        "Object001",
        "component 7",
        "Mesh.001",
        "g1",
        "3fa85f64-5717-4562-b3fc-2c963f66afa6",
        "a1b2c3d4e5",
        "part_a",
    ],
)
def test_names_that_say_nothing(name: str):
    assert not is_meaningful_name(name)


@pytest.mark.parametrize(
    "name",
    [
        "leg1",
        "seat",
        "table",
        "leg_front_left",
        "backrest",
        "screw",
        "LegFrontLeft",
        "top",
        "side_left",
        "Cube.001",
        "bar_2",
    ],
)
def test_names_a_person_would_say(name: str):
    assert is_meaningful_name(name)


# ----------------------------------------------------------------------------- synthetic
def test_modifier_words_are_the_judges():
    assert {w for levels in AXIS_WORDS.values() for words in levels.values() for w in words} <= MODIFIERS


def test_four_leg_table_legs_by_position_and_a_panel_on_top():
    parts = table()
    names, changes = descriptive_names(list(parts.values()), [f"{i:02d}" for i in range(len(parts))])
    assert names == list(parts)
    assert changes[0] == "part 0 '00' named 'leg_back_right' (from its geometry)"
    assert len(changes) == 5
    assert spoken_name(names[1]) == "front left leg"
    assert descriptive_names(list(parts.values()), [f"{i:02d}" for i in range(5)]) == (names, changes)


def test_meaningful_names_are_kept():
    seat, leg = box([-0.5, -0.5, 0.5], [0.5, 0.5, 0.55]), box([-0.05, -0.05, 0.0], [0.05, 0.05, 0.5])
    assert descriptive_names([seat, leg], ["seat", "leg1"]) == (["seat", "leg1"], [])
    names, changes = descriptive_names([seat, leg], ["seat", "00"])
    assert names == ["seat", "leg"] and changes == ["part 1 '00' named 'leg' (from its geometry)"]
    # a kept name using the word: its synonym, so that "the leg" still names one part
    assert descriptive_names([seat, leg], ["leg", "00"])[0] == ["leg", "post"]


def test_shape_words():
    ring = trimesh.util.concatenate(
        [
            box([-0.5, 0, 0], [0.5, 0.05, 0.05]),
            box([-0.5, 0, 0.95], [0.5, 0.05, 1.0]),
            box([-0.5, 0, 0], [-0.45, 0.05, 1.0]),
            box([0.45, 0, 0], [0.5, 0.05, 1.0]),
        ]
    )
    meshes = [
        ring,
        box([-0.4, 0.1, 0.3], [0.4, 0.3, 0.32]),  # long and thin
        box([-0.4, -0.4, 0.5], [0.4, 0.4, 0.52]),  # thin
        box([0.0, -0.3, 0.6], [0.1, -0.22, 0.61]),  # small and thin
        box([-0.4, -0.3, 0.7], [0.4, -0.25, 0.75]),  # long, horizontal
        box([0.1, 0.1, 0.55], [0.12, 0.12, 0.65]),  # small and long, vertical, off the ground
        box([0.2, 0.2, 0.0], [0.4, 0.4, 0.2]),
    ]  # none of these
    names, _ = descriptive_names(meshes, [f"part_{i}" for i in range(len(meshes))])
    assert names == ["frame", "board", "panel", "plate", "bar", "pin", "block"]


def test_levels_then_ordinals():
    """Three panels stacked get lower/middle/upper; six bars at six heights (more levels than
    there are words) get ordinals by height."""
    panels = [box([-0.5, -0.5, z], [0.5, 0.5, z + 0.02]) for z in (0.6, 0.0, 0.3)]
    assert descriptive_names(panels, ["0", "1", "2"])[0] == ["panel_upper", "panel_lower", "panel_middle"]
    bars = [box([-0.5, 0.0, z], [0.5, 0.05, z + 0.05]) for z in (0.5, 0.1, 0.3, 0.0, 0.2, 0.4)]
    names, _ = descriptive_names(bars, [f"{i}" for i in range(6)])
    assert names == ["bar_6", "bar_2", "bar_4", "bar_1", "bar_3", "bar_5"]
    assert spoken_name("bar_2") == "bar 2"


def test_groups_split_where_they_differ():
    """Five bars: one at the front, four at the back at four heights (a chair's rails)."""
    front = box([-0.2, -0.3, 0.4], [0.2, -0.27, 0.45])
    backs = [box([-0.2, 0.27, z], [0.2, 0.3, z + 0.05]) for z in (0.4, 0.6, 0.8, 0.95)]
    names, _ = descriptive_names([front, *backs], ["a1", "a2", "a3", "a4", "a5"])
    assert names == ["bar_front", "bar_bottom_back", "bar_lower_back", "bar_upper_back", "bar_top_back"]
    assert not ambiguous_pairs(names)


# ----------------------------------------------------------------------------- IKEA sample
EXPECTED = {
    "bench_sjalland": ["board", "frame_left", "bar", "frame_right"],
    "chair_jokkmokk": [
        "bar_upper_back",
        "frame_right",
        "bar_lower_back",
        "bar_top_back",
        "frame_left",
        "bar_bottom_back",
        "bar_front",
        "panel",
    ],
    "table_lack": [
        "panel_upper",
        "panel_lower",
        "leg_front_left",
        "leg_front_right",
        "leg_back_right",
        "leg_back_left",
    ],
}


@pytest.mark.shared_data
@pytest.mark.parametrize("piece", PIECES)
def test_ikea_pieces_get_descriptive_names(piece: str, ikea_sample: Path):
    meshes = load_piece(piece)
    stems = [f"{i:02d}" for i in range(len(meshes))]
    names, changes = descriptive_names(meshes, stems)
    assert names == EXPECTED[piece]
    assert len(set(names)) == len(names) and not ambiguous_pairs(names)
    assert len(changes) == len(meshes)


@pytest.mark.shared_data
@pytest.mark.parametrize("piece", PIECES)
def test_every_ikea_step_gets_a_precise_and_a_vague_instruction(piece: str, ikea_sample: Path):
    """The steps as ``generate`` builds them (its samples, contact order, clouds, seeds and
    candidate settings), with the descriptive names."""
    params = load_params(PROJECT_ROOT / "params.yaml")
    meshes = load_piece(piece)
    names, _ = descriptive_names(meshes, [f"{i:02d}" for i in range(len(meshes))])
    dense, clouds = part_clouds(meshes, params, "ikea_manual", piece)
    order = assembly_order(dense, params.assets.contact_tau)
    category = piece.split("_")[0].capitalize()
    for k in range(1, len(order)):
        geometry = StepGeometry(
            names[order[k]],
            clouds[order[k]],
            [(names[i], clouds[i]) for i in order[:k]],
            category,
            "furniture",
            tau=params.assets.contact_tau,
        )
        columns = step_instructions(geometry, params, ("ikea_manual", piece, k))
        assert columns is not None, f"{piece} step {k} ({names[order[k]]}): every candidate rejected"
        assert spoken_name(names[order[k]]) in columns["instruction_precise"]
        assert category.lower() in columns["instruction_vague"]
        assert min(columns["instruction_precise_score"], columns["instruction_vague_score"]) >= 0.5
