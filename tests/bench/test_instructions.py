"""Instruction relations, templates, judge and rejection sampling on hand-built clouds."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.bench.instructions import (
    Candidate,
    StepGeometry,
    compute_relations,
    generate_candidates,
    judge,
    parse,
    rejection_sample,
    rejection_sample_detail,
    spoken_name,
    vague_candidates,
)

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
    frag = StepGeometry("piece_1", stacked.moving, [("piece_0", stacked.fixed[1][1])],
                        "fragment_mug", "fragment")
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
