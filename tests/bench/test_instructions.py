"""Instruction relations, templates, judge and rejection sampling on hand-built clouds."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assemlm.assets.naming import descriptive_names
from assemlm.bench.instructions import (
    Candidate,
    StepGeometry,
    compute_relations,
    generate_candidates,
    judge,
    parse,
    part_heads,
    rejection_sample,
    rejection_sample_detail,
    spoken_name,
    vague_candidates,
)
from assemlm.bench.order import assembly_order
from assemlm.geometry.sampling import sample_surface

from .scenes import box, disk_ring, tube


def kinds(rels, target=None):
    return {(r.kind, r.side) for r in rels if target is None or r.target_part == target}


# ------------------------------------------------------------------ relations


def test_on_top_of(stacked):
    rels = compute_relations(stacked)
    assert ("on_top_of", None) in kinds(rels, "base")
    assert ("attached_to", None) in kinds(rels, "base")
    assert kinds(rels, "post") == set()
    assert not {k for k, _ in kinds(rels, "base")} & {"into", "around", "under", "beside"}
    assert all(0.0 <= r.margin <= 1.0 for r in rels)


def test_under_is_mirror(stacked):
    g = StepGeometry("base", stacked.fixed[1][1], [("lid", stacked.moving)], "storage_box", "daily")
    assert ("under", None) in kinds(compute_relations(g), "lid")


def test_into(peg_socket):
    ks = kinds(compute_relations(peg_socket), "socket")
    assert ("into", None) in ks and ("on_top_of", None) not in ks


def test_around(ring_post):
    ks = kinds(compute_relations(ring_post), "bolt")
    assert ("around", None) in ks and ("into", None) not in ks


def test_sides(side_by_side):
    assert ("beside", "left") in kinds(compute_relations(side_by_side), "tower")
    mirrored = side_by_side.moving * [-1, 1, 1]
    tower = side_by_side.fixed[0][1] * [-1, 1, 1]
    g = StepGeometry("cube", mirrored, [("tower", tower)], "toy_blocks", "daily")
    assert ("beside", "right") in kinds(compute_relations(g))
    # front is -y: swap x and y
    front = side_by_side.moving[:, [1, 0, 2]]
    tower_y = side_by_side.fixed[0][1][:, [1, 0, 2]]
    g = StepGeometry("cube", front, [("tower", tower_y)], "toy_blocks", "daily")
    ks = kinds(compute_relations(g))
    assert ("beside", "front") in ks and ("in_front_of", None) in ks


def test_chair_seat_on_each_leg(chair):
    rels = compute_relations(chair)
    for name in chair.fixed_names:
        assert ("on_top_of", None) in kinds(rels, name)


# ------------------------------------------------------------------ generation


def test_precise_candidates_name_both_parts(stacked):
    cands = [c for c in generate_candidates(stacked) if c.family != "weak"]
    fams = {c.family for c in cands}
    assert {"imperative", "descriptive", "goal"} <= fams
    assert all("lid" in c.text and "base" in c.text and "post" not in c.text for c in cands)
    assert any("on top of" in c.text for c in cands)
    assert all(judge(c, stacked) >= 0.5 for c in cands)


def test_spoken_name():
    assert spoken_name("leg_front_left") == "front left leg"
    assert spoken_name("piece_3") == "piece 3"


def test_parse(chair):
    c = parse("Attach the seat so that it rests on top of the four legs.", chair)
    assert c.kind == "on_top_of" and c.target.plural and c.target.count == 4
    assert "seat" in c.moving.tokens


# ------------------------------------------------------------------ judge


def test_judge_true_and_planted_false(stacked, peg_socket, ring_post, side_by_side):
    assert judge("Place the lid on top of the base.", stacked) >= 0.5
    assert judge("The lid goes under the base.", stacked) == 0.0  # wrong relation
    assert judge("Place the lid on top of the post.", stacked) == 0.0  # wrong part
    assert judge("Place the base on top of the lid.", stacked) == 0.0  # wrong moving part
    assert judge("Insert the plug into the socket.", peg_socket) >= 0.5
    assert judge("Place the plug on top of the socket.", peg_socket) == 0.0
    assert judge("Fit the nut around the bolt.", ring_post) >= 0.5
    assert judge("Insert the nut into the bolt.", ring_post) == 0.0
    assert judge("Place the cube to the left of the tower.", side_by_side) >= 0.5
    assert judge("Place the cube to the right of the tower.", side_by_side) == 0.0  # wrong side
    assert judge("Place the cube behind the tower.", side_by_side) == 0.0


def test_judge_ambiguity(chair, stacked):
    assert judge("Place the seat on top of the leg.", chair) < 0.5  # four legs
    assert judge("Place the seat on top of the front left leg.", chair) >= 0.5
    assert judge("Place the seat on top of the four legs.", chair) >= 0.5
    assert judge("Place the seat on top of the three legs.", chair) == 0.0
    assert judge("Attach it.", stacked) < 0.5
    assert judge("Place it on top of the base.", stacked) < 0.5
    assert judge("Put the lid down.", stacked) < 0.5  # no relation


# ------------------------------------------------------------------ rejection sampling


@pytest.mark.parametrize("scene", ["stacked", "chair", "peg_socket", "ring_post", "side_by_side"])
def test_rejection_sampling(scene, request):
    g = request.getfixturevalue(scene)
    a = rejection_sample(g, np.random.default_rng(7), 24)
    b = rejection_sample(g, np.random.default_rng(7), 24)
    assert a == b
    text, score, n_rej = a
    assert text is not None and score >= 0.5 and judge(text, g) == pytest.approx(score)
    detail = rejection_sample_detail(g, np.random.default_rng(7), 24)
    assert n_rej == sum(s < 0.5 for _, s in detail.scored) == detail.n_rejected
    assert n_rej > 0  # weak family got drawn and rejected
    assert spoken_name(g.moving_name) in text


def test_vague(chair, peg_socket, stacked):
    for g, cat in ((chair, "chair"), (stacked, "storage box")):
        vs = vague_candidates(g)
        assert vs and all(cat in c.text for c in vs)
        assert all(judge(c, g) >= 0.5 for c in vs)
        for c in vs:  # no part-level relation claimed
            assert not parse(c.text, g).target.tokens
    vs = [c.text for c in vague_candidates(peg_socket)]
    assert "Put the plug into the socket." in vs
    assert judge(Candidate("Put the plug on top of the socket.", "vague"), peg_socket) == 0.0
    assert judge(Candidate("Assemble the next part.", "vague"), chair) < 0.5
    frag = StepGeometry("piece_1", stacked.moving, [("piece_0", stacked.fixed[1][1])], "fragment_mug", "fragment")
    text, score, _ = rejection_sample(frag, np.random.default_rng(0), 6, kind="vague")
    assert "mug" in text and score >= 0.5


def test_category_name_with_a_relation_word_is_not_a_claim():
    """``peg_in_hole`` is spoken "peg in hole": its "in" must not read as an unverifiable
    category-level "into" claim that sinks every vague candidate."""
    block = np.random.default_rng(0).uniform([-0.5, -0.5, 0.0], [0.5, 0.5, 0.5], (400, 3))
    peg = np.random.default_rng(1).uniform([-0.05, -0.05, 0.1], [0.05, 0.05, 0.7], (200, 3))
    geometry = StepGeometry("peg", peg, [("block", block)], "peg_in_hole", "daily")
    text, score, _ = rejection_sample(geometry, np.random.default_rng(0), kind="vague")
    assert text is not None and "peg in hole" in text
    assert score == 1.0


def test_plug_with_prongs_rests_on_top_not_beside():
    """A plug body on a power strip with a prong deep (more than tau) in a hole: most of the
    plug is above the strip's top, so it is on top of it, never "beside" or "in front of"."""
    strip = box([-0.5, -0.1, 0.0], [0.5, 0.1, 0.15])
    body = box([0.0, -0.12, 0.15], [0.12, 0.0, 0.27])
    prong = box([0.05, -0.07, 0.05], [0.06, -0.06, 0.15], n=6)
    plug = np.concatenate([body, prong])
    assert 0.7 <= np.mean(plug[:, 2] >= 0.15 - 0.015) < 0.9
    kinds = {(r.kind, r.side) for r in compute_relations(StepGeometry("plug", plug, [("strip", strip)], "p", "daily"))}
    assert ("on_top_of", None) in kinds
    assert not {k for k, _ in kinds} & {"beside", "in_front_of", "behind"}


def test_cap_goes_around_a_bottle_neck_not_into_the_bottle():
    """The cap lies within the bottle's wide footprint, but at the cap's heights there is only
    the neck, which the cap encloses."""
    bottle = np.concatenate([tube(0.3, 0.0, 0.5), disk_ring(0.08, 0.3, 0.5), tube(0.06, 0.5, 0.75)])
    cap = np.concatenate([tube(0.075, 0.6, 0.8), disk_ring(0.0, 0.075, 0.8)])
    kinds = {r.kind for r in compute_relations(StepGeometry("cap", cap, [("bottle", bottle)], "bottle_cap", "daily"))}
    assert "around" in kinds and "into" not in kinds


@pytest.mark.parametrize("moving, fixed", [("top", "leg_front_left"), ("back", "side_left")])
def test_part_names_that_are_relation_words(moving, fixed):
    """A desk's "top" on a leg, a shelf's "back" on a "side_left": names made of modifier or
    relation words are still parts ("the top", "the left side"), so true candidates pass and
    the step gets a precise instruction naming both."""
    lower = box([-0.3, -0.3, 0.0], [0.3, 0.3, 0.3])
    upper = box([-0.2, -0.2, 0.3], [0.2, 0.2, 0.4])
    geometry = StepGeometry(moving, upper, [(fixed, lower)], "desk", "furniture")
    assert spoken_name("side_left") == "left side"
    text, score, _ = rejection_sample(geometry, np.random.default_rng(0), kind="precise")
    assert text is not None and score >= 0.5
    assert spoken_name(moving) in text.lower() and spoken_name(fixed) in text.lower()
    assert judge(Candidate(f"Place the {spoken_name(moving)} under the {spoken_name(fixed)}."), geometry) == 0.0


# ------------------------------------------------------------------ any part name


def test_heads_and_spoken_names_of_any_name():
    assert part_heads("00") == ["00"] and spoken_name("00") == "00"
    assert part_heads("bar_2") == ["bar"] and spoken_name("bar_2") == "bar 2"
    assert part_heads("side_left") == ["side"] and part_heads("top") == ["top"]
    assert part_heads("leg_front_left") == ["leg"] and spoken_name("panel_upper") == "upper panel"


@pytest.fixture
def numbered(side_by_side):
    """The side-by-side scene with parts named by file stem: the cube "00" left of the tower
    "02", a far-away post "01"."""
    post = box([0.8, 0.8, 0.0], [0.9, 0.9, 0.2])
    return StepGeometry(
        "00", side_by_side.moving, [("01", post), ("02", side_by_side.fixed[0][1])], "toy_blocks", "daily"
    )


def test_digit_names_are_judged_on_their_geometry(numbered):
    assert judge("Place the 00 to the left of the 02.", numbered) >= 0.5
    assert judge("Place the 00 to the right of the 02.", numbered) == 0.0  # wrong side
    assert judge("Place the 00 to the left of the 01.", numbered) == 0.0  # wrong part
    assert judge("Place the 02 to the left of the 00.", numbered) == 0.0  # wrong moving part
    assert judge("Place the 00 to the left of the 03.", numbered) < 0.5  # names no part
    text, score, _ = rejection_sample(numbered, np.random.default_rng(0), kind="precise")
    assert text is not None and score >= 0.5 and "00" in text and "02" in text
    text, score, _ = rejection_sample(numbered, np.random.default_rng(0), kind="vague")
    assert text is not None and score >= 0.5


def table_clouds() -> dict[str, np.ndarray]:
    """A table as descriptive naming names it: four legs, a front and a back apron ("bar_1",
    "bar_2"), a shelf ("panel_lower") and its top ("panel_upper")."""
    legs = {
        f"leg_{fb}_{lr}": box([x, y, 0.0], [x + 0.05, y + 0.05, 0.45], 8)
        for fb, y in (("front", -0.3), ("back", 0.25))
        for lr, x in (("left", -0.5), ("right", 0.45))
    }
    return {
        **legs,
        "bar_1": box([-0.45, -0.3, 0.38], [0.45, -0.27, 0.45]),
        "bar_2": box([-0.45, 0.27, 0.38], [0.45, 0.3, 0.45]),
        "panel_lower": box([-0.45, -0.25, 0.15], [0.45, 0.25, 0.17]),
        "panel_upper": box([-0.5, -0.3, 0.45], [0.5, 0.3, 0.5]),
    }


def table_step(moving: str, fixed: list[str]) -> StepGeometry:
    clouds = table_clouds()
    return StepGeometry(moving, clouds[moving], [(n, clouds[n]) for n in fixed], "table", "furniture")


LEGS = ["leg_front_left", "leg_front_right", "leg_back_left", "leg_back_right"]


def test_descriptive_names_on_a_table_step():
    top = table_step("panel_upper", LEGS + ["panel_lower", "bar_1", "bar_2"])
    for text in (
        "Place the upper panel on top of the four legs.",
        "The upper panel sits on the two bars.",
        "Set the upper panel onto the bar 2.",
        "Place the upper panel on top of the back right leg.",
    ):
        assert judge(text, top) >= 0.5, text
    assert judge("Place the upper panel on top of the lower panel.", top) == 0.0  # they do not touch
    assert judge("Place the upper panel under the bar 1.", top) == 0.0
    assert judge("Place the lower panel on top of the four legs.", top) == 0.0  # wrong moving part
    assert judge("Place the upper panel on top of the bar.", top) < 0.5  # which bar?
    spoken = {c.text for c in generate_candidates(top)}
    assert "Place the upper panel on top of the two bars." in spoken
    assert "Place the upper panel on top of the four legs." in spoken
    apron = table_step("bar_2", LEGS + ["bar_1"])
    assert judge("Place the bar 2 behind the bar 1.", apron) >= 0.5
    assert judge("Place the bar 2 in front of the bar 1.", apron) == 0.0
    assert judge("Place the bar 1 behind the bar 2.", apron) == 0.0
    for g in (top, apron, table_step("leg_back_right", LEGS[:3] + ["panel_lower"])):
        text, score, _ = rejection_sample(g, np.random.default_rng(3), kind="precise")
        assert text is not None and score >= 0.5 and spoken_name(g.moving_name) in text
        text, score, _ = rejection_sample(g, np.random.default_rng(3), kind="vague")
        assert text is not None and score >= 0.5 and "table" in text


def test_names_from_descriptive_names_give_instructions():
    """The table as meshes named "00".."06" by :func:`assemlm.assets.naming.descriptive_names`
    (no shelf), sampled: every step of the bottom-up order gets a precise instruction naming
    its part."""
    clouds = table_clouds()
    del clouds["panel_lower"]
    meshes = [trimesh.creation.box(bounds=np.array([c.min(0), c.max(0)])) for c in clouds.values()]
    names, _ = descriptive_names(meshes, [f"{i:02d}" for i in range(len(meshes))])
    assert names == LEGS + ["bar_front", "bar_back", "panel"]
    samples = [sample_surface(m, 2048, seed=i) for i, m in enumerate(meshes)]
    order = assembly_order(samples, 0.06)
    for k in range(1, len(order)):
        g = StepGeometry(
            names[order[k]], samples[order[k]], [(names[i], samples[i]) for i in order[:k]], "table", "furniture"
        )
        text, score, _ = rejection_sample(g, np.random.default_rng(k), kind="precise")
        assert text is not None and score >= 0.5 and spoken_name(g.moving_name) in text, (k, g.moving_name)


def test_sits_on_the_side_of_is_beside_not_on_top(side_by_side):
    """The goal template "... so that it sits on the left side of ...": "sits on" must not be
    read as "on top of" before "on the left side of" is seen."""
    text = "Attach the cube so that it sits on the left side of the tower."
    claim = parse(text, side_by_side)
    assert (claim.kind, claim.side) == ("beside", "left") and "tower" in claim.target.tokens
    assert judge(text, side_by_side) >= 0.5
    assert parse("The lid sits on the base.", side_by_side).kind == "on_top_of"
    beside = [c for c in generate_candidates(side_by_side) if c.family != "weak"]
    assert beside and all(judge(c, side_by_side) >= 0.5 for c in beside)
