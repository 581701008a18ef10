"""Text instructions for AssemBench steps: geometric relations, templates, a rule judge.

Everything works on one step in the **canonical frame** (DESIGN 3.1: z up, longest side of
the assembled object 1, lowest point at z = 0) with the parts *assembled*.
Direction convention: **front is -y, back is +y, left is -x, right is +x, up is +z**
(the viewer stands at -y looking towards +y).

Pipeline
--------
1. :func:`compute_relations` -> ``Relation(kind, side, target_part, margin)`` for the moving
   part against every fixed part. Kinds:

   - ``on_top_of``: moving min z at most ``tau`` above the fixed max z, >= 70 % of the
     moving points lie above the fixed top (prongs and rims may reach below it), the xy boxes
     overlap (>= half the smaller one) and they touch.
   - ``under``: the mirror image (moving max z at most ``tau`` below the fixed min z, ...).
   - ``into``: >= 80 % of the moving points fall in the horizontal convex hull of the fixed
     points at the moving part's heights, >= 30 % of them lie inside its vertical range below
     its top, the moving footprint is smaller (an insertion: peg in a hole, plug in a socket).
   - ``around``: >= 80 % of the fixed points at the moving part's heights fall in the moving
     part's horizontal convex hull and >= 30 % of the moving points lie below the fixed top
     (nut on a bolt, cap on a bottle's neck).
   - ``beside`` with ``side`` in {left, right, front, back}: the z ranges overlap, the moving
     centroid's height lies within the fixed part's, the parts touch, none of the above
     holds; the side is the dominant horizontal centroid offset.
   - ``in_front_of`` / ``behind``: y-dominant offset, z and x ranges overlap (the centroid
     height as for ``beside``), the moving part
     lies beyond the fixed one along y (contact not required).
   - ``attached_to``: min point distance < ``tau`` (0.06, the contact distance of DESIGN 3.3).

   ``margin`` in [0, 1] is a confidence (how clearly the thresholds are passed).
2. Candidate generators (:func:`generate_candidates`): three precise template families
   (``imperative`` "Place the seat on top of the four legs.", ``descriptive`` "The seat goes
   on top of the four legs.", ``goal`` "Attach the seat so that it rests on top of the four
   legs."), each built from a *computed* (true) relation, plus a ``weak`` family of
   deliberately poor candidates: pronoun-only ("Attach it.") and bare head names that may be
   ambiguous ("the leg" when there are four legs). Wrong-relation / wrong-part / wrong-side
   candidates are never generated (only tests plant them).

   **Precise** instructions name the moving part and a target fixed part by their part
   names (``leg_front_left`` is spoken "front left leg", ``bar_2`` "bar 2"; a group of
   same-head fixed parts that all carry the same relation may be named in the plural, "the
   four legs") and state the relation. Any name is a part name: one made of modifiers only
   (``top``, ``side_left``) has its first modifier as its noun, one made of digits only
   (``00``, a file stem) its digits ("Place the 00 to the right of the 02."); ingestion
   gives such parts descriptive names (:mod:`assemlm.assets.naming`). **Vague**
   instructions are category-level: they name the object category ("chair"; a leading
   ``fragment_`` is dropped, "fragment_mug" -> "mug") and no part-level relation
   ("Assemble the next part of the chair."). One exception, for the ``daily``
   macro only: when the category name is made of object words (``plug_socket`` -> "plug",
   "socket"), the moving part's name contains one of them and a fixed part with a true
   spatial relation contains another, the vague instruction may say "Put the plug into the
   socket." using the category's object words and that (true) relation.
3. :func:`judge` parses a candidate with a small rule-based parser (relation phrases,
   longest match first; part mentions from the tokens of the step's part names, plurals and
   count words) and checks every claim against the computed relations; false relations,
   wrong parts or wrong sides score 0, missing or ambiguous mentions are penalised.
   :func:`rejection_sample` draws candidates from the families with a ``numpy`` Generator,
   rejects those under ``threshold`` and keeps the best (same seed -> same output).

Optional LLM endpoint
---------------------
Off by default (``bench.instructions.llm.url: null``). With a
:class:`assemlm.bench.llm.ChatClient` passed as ``llm=`` to :func:`rejection_sample` /
:func:`rejection_sample_detail`, the OpenAI-compatible chat endpoint (a) proposes
``llm_candidates`` extra candidates from the step's part names, category and *computed*
relations, added to the pool as their own family ``llm`` (drawn like any other family), and
(b) rates every drawn candidate; the final score is ``min(rule judge, llm score)`` so the
geometry check can never be overridden (a rule score of 0 is final and the LLM is not
asked; repeated draws of one text are rated once). Drawn LLM candidates are rejected and
counted like the others. With the endpoint on, one seed for the endpoint is drawn from the
``numpy`` Generator first (so the draws differ from an offline run, reproducibly). Endpoint
failures raise :class:`assemlm.bench.llm.LLMError` (never a silent offline fallback). With
``llm=None`` nothing network-related is imported or created and the outputs for a seed are
exactly those of the offline sampler.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

if TYPE_CHECKING:  # pragma: no cover
    from assemlm.bench.llm import ChatClient

TAU = 0.06  # contact distance, canonical units (DESIGN 3.3)
EPS_Z = 0.015  # "strictly below the top" slack
THRESHOLD = 0.5  # judge scores under this are rejected
ABOVE_SHARE = 0.7  # share of the moving points above the fixed top for "on top of"

SIDES = ("left", "right", "front", "back")
MODIFIERS = frozenset(
    {
        "front",
        "back",
        "rear",
        "left",
        "right",
        "top",
        "bottom",
        "upper",
        "lower",
        "inner",
        "outer",
        "middle",
        "center",
        "centre",
        "side",
    }
)
NUMBER_WORDS = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "both": 2}
_NUM_SPOKEN = {v: k for k, v in NUMBER_WORDS.items() if k != "both"}
PRONOUNS = frozenset({"it", "this", "that", "one", "piece", "part"})

# (phrase, kind, side). Longest match wins at each position. No phrase starts with a verb
# ("sits on"): it would take the "on" of "sits on the left side of" ("rests on" and "sits on"
# read as the plain "on").
RELATION_PHRASES: list[tuple[str, str, str | None]] = [
    ("on top of", "on_top_of", None),
    ("onto", "on_top_of", None),
    ("on", "on_top_of", None),
    ("underneath", "under", None),
    ("under", "under", None),
    ("beneath", "under", None),
    ("below", "under", None),
    ("into", "into", None),
    ("inside", "into", None),
    ("in", "into", None),
    ("around", "around", None),
    ("in front of", "in_front_of", None),
    ("behind", "behind", None),
    ("at the back of", "behind", None),
    ("attached to", "attached_to", None),
    ("to", "attached_to", None),
]
for _s in SIDES:
    RELATION_PHRASES += [
        (f"to the {_s} of", "beside", _s),
        (f"on the {_s} of", "beside", _s),
        (f"on the {_s} side of", "beside", _s),
    ]
_PHRASES = sorted(((tuple(p.split()), k, s) for p, k, s in RELATION_PHRASES), key=lambda t: -len(t[0]))


# ----------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class Relation:
    kind: str
    side: str | None
    target_part: str
    margin: float


class StepGeometry:
    """One step, canonical frame, assembled: moving cloud and named fixed clouds."""

    def __init__(
        self,
        moving_name: str,
        moving: np.ndarray,
        fixed: list[tuple[str, np.ndarray]],
        category: str,
        macro_category: str,
        tau: float = TAU,
    ):
        self.moving_name = moving_name
        self.moving = np.asarray(moving, dtype=float)
        self.fixed = [(n, np.asarray(c, dtype=float)) for n, c in fixed]
        self.category = category
        self.macro_category = macro_category
        self.tau = tau

    @property
    def fixed_names(self) -> list[str]:
        return [n for n, _ in self.fixed]

    @cached_property
    def relations(self) -> list[Relation]:
        return compute_relations(self)


def _in_hull_xy(hull_pts: np.ndarray, query: np.ndarray) -> np.ndarray:
    """(M,) bool: which ``query`` points fall inside the convex hull of ``hull_pts`` seen from
    above (xy only; boundary included)."""
    xy = hull_pts[:, :2]
    q = query[:, :2]
    try:
        hull = ConvexHull(xy)
    except QhullError:  # degenerate (flat) footprint: fall back to its box
        lo, hi = xy.min(0) - 1e-9, xy.max(0) + 1e-9
        return np.all((q >= lo) & (q <= hi), axis=1)
    # Facet equations n . x + c <= 0 inside.
    return np.all(q @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9, axis=1)


def _hull_area(pts: np.ndarray) -> float:
    try:
        return float(ConvexHull(pts[:, :2]).volume)
    except QhullError:
        ext = np.ptp(pts[:, :2], axis=0)
        return float(ext[0] * ext[1])


def _interval_overlap(a0, a1, b0, b1) -> float:
    return min(a1, b1) - max(a0, b0)


def _clip01(x: float) -> float:
    return float(min(1.0, max(0.0, x)))


def pair_relations(moving: np.ndarray, fixed: np.ndarray, target: str, tau: float = TAU) -> list[Relation]:
    """All relations of the moving cloud vs one fixed cloud (see the module docstring)."""
    out: list[Relation] = []
    mlo, mhi = moving.min(0), moving.max(0)
    flo, fhi = fixed.min(0), fixed.max(0)
    box_gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(flo - mhi, mlo - fhi))))
    # The boxes' gap bounds the point distance from below: no tree when it rules contact out.
    dmin = float(cKDTree(fixed).query(moving, k=1)[0].min()) if box_gap < tau else box_gap
    touching = dmin < tau
    if touching:
        out.append(Relation("attached_to", None, target, _clip01(1 - dmin / tau)))
    ox = _interval_overlap(mlo[0], mhi[0], flo[0], fhi[0])
    oy = _interval_overlap(mlo[1], mhi[1], flo[1], fhi[1])
    area_m = max(np.ptp(moving[:, 0]) * np.ptp(moving[:, 1]), 1e-12)
    area_f = max(np.ptp(fixed[:, 0]) * np.ptp(fixed[:, 1]), 1e-12)
    xy_overlap = max(ox, 0) * max(oy, 0) / min(area_m, area_f)
    specific = False
    # on top of / under
    # Most (ABOVE_SHARE), not all, of the moving part above the fixed top, its lowest point at
    # most tau above it: a plug's prongs or a lid's rim reach below the top it rests on.
    gap_top = mlo[2] - fhi[2]
    above = float(np.mean(moving[:, 2] >= fhi[2] - EPS_Z))
    if touching and gap_top <= tau and xy_overlap >= 0.5 and above >= ABOVE_SHARE:
        out.append(Relation("on_top_of", None, target, _clip01(min(xy_overlap, 1 - abs(gap_top) / tau, above))))
        specific = True
    gap_bot = flo[2] - mhi[2]
    below = float(np.mean(moving[:, 2] <= flo[2] + EPS_Z))
    if touching and gap_bot <= tau and xy_overlap >= 0.5 and below >= ABOVE_SHARE:
        out.append(Relation("under", None, target, _clip01(min(xy_overlap, 1 - abs(gap_bot) / tau, below))))
        specific = True
    # into / around
    top = fhi[2] - EPS_Z
    if not specific and touching:
        # Footprints compared at the moving part's heights: a cap is around a bottle's neck,
        # not in the bottle, though it lies within the bottle's (wider) footprint.
        in_band = (fixed[:, 2] >= mlo[2] - EPS_Z) & (fixed[:, 2] <= mhi[2] + EPS_Z)
        if np.count_nonzero(in_band) >= 3:
            fixed = fixed[in_band]
        hull_m_in_f = float(np.mean(_in_hull_xy(fixed, moving)))
        inside_z = float(np.mean((moving[:, 2] >= flo[2] - EPS_Z) & (moving[:, 2] < top)))
        if hull_m_in_f >= 0.8 and inside_z >= 0.3 and _hull_area(moving) < 0.9 * _hull_area(fixed):
            out.append(Relation("into", None, target, _clip01(min((hull_m_in_f - 0.8) / 0.2 + 0.5, inside_z / 0.6))))
            specific = True
        else:
            hull_f_in_m = float(np.mean(_in_hull_xy(moving, fixed)))
            lower = float(np.mean(moving[:, 2] < top))
            if hull_f_in_m >= 0.8 and lower >= 0.3 and _hull_area(fixed) < 0.9 * _hull_area(moving):
                out.append(Relation("around", None, target, _clip01(min((hull_f_in_m - 0.8) / 0.2 + 0.5, lower / 0.6))))
                specific = True
    # horizontal relations
    oz = _interval_overlap(mlo[2], mhi[2], flo[2], fhi[2])
    hmin = max(min(mhi[2] - mlo[2], fhi[2] - flo[2]), 1e-9)
    centre_z = float(moving[:, 2].mean())
    if not specific and oz > 0 and oz >= 0.2 * hmin and flo[2] <= centre_z <= fhi[2]:
        d = moving.mean(0) - fixed.mean(0)
        ax, ay = abs(d[0]), abs(d[1])
        dom = (max(ax, ay) - min(ax, ay)) / max(ax + ay, 1e-12)
        if touching and ax + ay > 1e-9:
            side = ("left" if d[0] < 0 else "right") if ax >= ay else ("front" if d[1] < 0 else "back")
            out.append(Relation("beside", side, target, _clip01(dom)))
        if ay > ax and ox > 0:
            if d[1] < 0 and mhi[1] <= flo[1] + tau:
                out.append(Relation("in_front_of", None, target, _clip01(dom)))
            elif d[1] > 0 and mlo[1] >= fhi[1] - tau:
                out.append(Relation("behind", None, target, _clip01(dom)))
    return out


def compute_relations(geometry: StepGeometry) -> list[Relation]:
    """Relations of the moving part vs every fixed part, in fixed-part order."""
    rels: list[Relation] = []
    for name, cloud in geometry.fixed:
        rels += pair_relations(geometry.moving, cloud, name, geometry.tau)
    return rels


# ----------------------------------------------------------------------------- naming


def _tokens(name: str) -> list[str]:
    return [t for t in re.split(r"[^a-z0-9]+", name.lower()) if t]


def part_heads(name: str) -> list[str]:
    """The noun tokens of a part name: those that are not modifiers or digits. A name made of
    modifiers (and digits) only (``top``, ``back``, ``side_left``) has its first modifier as
    the noun; a name of digits only (``00``, ``3_1``) has its digit tokens."""
    toks = _tokens(name)
    heads = [t for t in toks if t not in MODIFIERS and not t.isdigit()]
    return heads or [t for t in toks if not t.isdigit()][:1] or toks


def spoken_name(name: str) -> str:
    """``leg_front_left`` -> ``front left leg``; ``piece_3`` -> ``piece 3``; ``side_left`` ->
    ``left side``; ``00`` -> ``00``."""
    toks = _tokens(name)
    heads = part_heads(name)
    mods = [t for t in toks if t in MODIFIERS and t not in heads]
    digits = [t for t in toks if t.isdigit() and t not in heads]
    return " ".join(mods + heads + digits) or name


def _plural(word: str) -> str:
    return word + ("es" if word.endswith(("s", "x", "ch", "sh")) else "s")


def category_words(category: str) -> list[str]:
    toks = _tokens(category)
    if toks and toks[0] == "fragment" and len(toks) > 1:
        toks = toks[1:]
    return toks


def category_spoken(category: str) -> str:
    """``fragment_wine_glass`` -> ``wine glass``: the category as the instructions say it."""
    return " ".join(category_words(category))


# ----------------------------------------------------------------------------- parser


@dataclass
class Mention:
    tokens: frozenset[str] = frozenset()
    plural: bool = False
    count: int | None = None
    pronoun: bool = False
    words: tuple[str, ...] = ()


@dataclass
class Claim:
    kind: str | None
    side: str | None
    moving: Mention
    target: Mention


def _vocab(geometry: StepGeometry) -> tuple[set[str], dict[str, str]]:
    names = [geometry.moving_name] + geometry.fixed_names
    vocab: set[str] = set()
    plurals: dict[str, str] = {}
    for n in names:
        for t in _tokens(n):
            vocab.add(t)
        for h in part_heads(n):
            plurals[_plural(h)] = h
    return vocab, plurals


def _mention(words: list[str], vocab: set[str], plurals: dict[str, str]) -> Mention:
    toks: set[str] = set()
    plural = False
    count = None
    pronoun = False
    for w in words:
        if w in vocab:
            toks.add(w)
        elif w in plurals:
            toks.add(plurals[w])
            plural = True
        elif w in NUMBER_WORDS:
            count = NUMBER_WORDS[w]
        elif w in PRONOUNS:
            pronoun = True
    return Mention(frozenset(toks), plural, count, pronoun, tuple(words))


def _name_positions(words: list[str], names: list[str]) -> set[int]:
    """Indices of ``words`` inside a part's spoken name right after "the" ("the top", "the
    left side"): never part of a relation phrase, though "top" is one in "on top of"."""
    spans = sorted({tuple(spoken_name(n).split()) for n in names}, key=len, reverse=True)
    taken: set[int] = set()
    for i, word in enumerate(words):
        if word != "the":
            continue
        for span in spans:
            if tuple(words[i + 1 : i + 1 + len(span)]) == span:
                taken.update(range(i + 1, i + 1 + len(span)))
                break
    return taken


def parse(text: str, geometry: StepGeometry) -> Claim:
    """Rule-based parse: the first spatial relation phrase (else the first ``to``), the
    moving-part mention before it and the target mention after it."""
    words = re.findall(r"[a-z0-9]+", text.lower())
    names = _name_positions(words, [geometry.moving_name] + geometry.fixed_names)
    found: list[tuple[int, int, str, str | None]] = []
    i = 0
    while i < len(words):
        for ph, kind, side in _PHRASES:
            if tuple(words[i : i + len(ph)]) == ph and not names & set(range(i, i + len(ph))):
                found.append((i, i + len(ph), kind, side))
                i += len(ph)
                break
        else:
            i += 1
    vocab, plurals = _vocab(geometry)
    if not found:
        return Claim(None, None, _mention(words, vocab, plurals), Mention())
    spatial = [f for f in found if f[2] != "attached_to"]
    pick = spatial[0] if spatial else found[0]
    start, end, kind, side = pick
    nxt = [f[0] for f in found if f[0] >= end]
    stop = nxt[0] if nxt else len(words)
    return Claim(kind, side, _mention(words[:start], vocab, plurals), _mention(words[end:stop], vocab, plurals))


def match_parts(m: Mention, names: list[str]) -> list[str]:
    """Parts whose tokens contain every mention token, with at least one head token."""
    if not m.tokens:
        return []
    out = []
    for n in names:
        toks = set(_tokens(n))
        if m.tokens <= toks and m.tokens & set(part_heads(n)):
            out.append(n)
    return out


# ----------------------------------------------------------------------------- judge


@dataclass(frozen=True)
class Candidate:
    text: str
    kind: str = "precise"  # "precise" | "vague"
    family: str = "imperative"


def _holds(rels: list[Relation], kind: str, side: str | None, target: str) -> Relation | None:
    for r in rels:
        if r.target_part != target:
            continue
        if r.kind == kind and (kind != "beside" or r.side == side):
            return r
        # front/back contact counts as in front of / behind and vice versa
        if kind == "in_front_of" and r.kind == "beside" and r.side == "front":
            return r
        if kind == "behind" and r.kind == "beside" and r.side == "back":
            return r
        if kind == "beside" and side == "front" and r.kind == "in_front_of":
            return r
        if kind == "beside" and side == "back" and r.kind == "behind":
            return r
    return None


def _check_relation(claim: Claim, targets: list[str], rels: list[Relation]) -> float:
    """0 if the relation is false for any named target, else a confidence factor."""
    factor = 1.0
    for t in targets:
        r = _holds(rels, claim.kind, claim.side, t)
        if r is None:
            return 0.0
        factor = min(factor, 0.6 + 0.4 * r.margin)
        if claim.kind == "attached_to" and any(x.target_part == t and x.kind != "attached_to" for x in rels):
            factor = min(factor, 0.8)  # true but less informative than what is known
    return factor


def _target_score(claim: Claim, fixed: list[str]) -> tuple[float, list[str]]:
    """(factor, matched parts) for the target mention; factor 0 for a wrong part."""
    m = claim.target
    if not m.tokens:
        return 0.3, []  # nothing named
    matched = match_parts(m, fixed)
    if not matched:
        return 0.0, []  # names something that is not a fixed part
    if len(matched) > 1 and not m.plural:
        return 0.4, matched  # "the leg" with four legs
    if m.plural and m.count is not None and m.count != len(matched):
        return 0.0, matched
    return 1.0, matched


def judge(candidate: Candidate | str, geometry: StepGeometry) -> float:
    """Score in [0, 1]; under :data:`THRESHOLD` means rejected."""
    if isinstance(candidate, str):
        candidate = Candidate(candidate)
    rels = geometry.relations
    text = candidate.text
    if candidate.kind == "vague":
        # The category's own name is not a claim ("peg in hole" holds no "into").
        text = re.sub(rf"\b{re.escape(category_spoken(geometry.category))}\b", "object", text, flags=re.I)
    claim = parse(text, geometry)
    fixed = geometry.fixed_names
    all_names = [geometry.moving_name] + fixed
    if candidate.kind == "vague":
        text_words = set(re.findall(r"[a-z0-9]+", candidate.text.lower()))
        cat = set(category_words(geometry.category))
        score = 1.0 if cat <= text_words else 0.2
        if claim.target.tokens:  # a part-level claim: it must be true
            tf, matched = _target_score(claim, fixed)
            if tf == 0.0 or claim.kind is None:
                return 0.0
            if claim.moving.tokens and geometry.moving_name not in match_parts(claim.moving, all_names):
                return 0.0
            return score * min(1.0, tf) * (1.0 if _check_relation(claim, matched, rels) > 0 else 0.0)
        if claim.kind is not None and claim.kind != "attached_to":
            return score * 0.4  # unverifiable category-level spatial claim
        if claim.kind == "attached_to" and not any(r.kind == "attached_to" for r in rels):
            return 0.0
        return score
    # precise
    if claim.kind is None:
        return 0.1
    score = 1.0
    if not claim.moving.tokens:
        score *= 0.3  # "Attach it."
    else:
        mm = match_parts(claim.moving, all_names)
        if geometry.moving_name not in mm:
            return 0.0  # names another part as the moving one
        if len(mm) > 1:
            score *= 0.85
    tf, matched = _target_score(claim, fixed)
    if tf == 0.0:
        return 0.0
    score *= tf
    if matched:
        score *= _check_relation(claim, matched, rels)
    return float(_clip01(score))


# ----------------------------------------------------------------------------- generators

_TEMPLATES: dict[str, dict[str, list[str]]] = {
    "imperative": {
        "on_top_of": ["Place the {m} on top of the {t}.", "Set the {m} onto the {t}."],
        "under": ["Place the {m} under the {t}.", "Fit the {m} beneath the {t}."],
        "into": ["Insert the {m} into the {t}.", "Push the {m} into the {t}."],
        "around": ["Fit the {m} around the {t}.", "Slide the {m} around the {t}."],
        "beside": ["Place the {m} to the {s} of the {t}.", "Put the {m} on the {s} side of the {t}."],
        "in_front_of": ["Place the {m} in front of the {t}."],
        "behind": ["Place the {m} behind the {t}."],
        "attached_to": ["Attach the {m} to the {t}.", "Connect the {m} to the {t}."],
    },
    "descriptive": {
        "on_top_of": ["The {m} goes on top of the {t}.", "The {m} sits on the {t}."],
        "under": ["The {m} goes under the {t}.", "The {m} sits below the {t}."],
        "into": ["The {m} goes into the {t}.", "The {m} fits inside the {t}."],
        "around": ["The {m} goes around the {t}."],
        "beside": ["The {m} goes to the {s} of the {t}."],
        "in_front_of": ["The {m} goes in front of the {t}."],
        "behind": ["The {m} goes behind the {t}."],
        "attached_to": ["The {m} is attached to the {t}."],
    },
    "goal": {
        "on_top_of": ["Attach the {m} so that it rests on top of the {t}."],
        "under": ["Attach the {m} so that it sits underneath the {t}."],
        "into": ["Attach the {m} so that it fits into the {t}."],
        "around": ["Attach the {m} so that it wraps around the {t}."],
        "beside": ["Attach the {m} so that it sits on the {s} side of the {t}."],
        "in_front_of": ["Attach the {m} so that it stands in front of the {t}."],
        "behind": ["Attach the {m} so that it stands behind the {t}."],
        "attached_to": ["Join the {m} to the {t} so that they touch."],
    },
}
PRECISE_FAMILIES = tuple(_TEMPLATES)
WEAK_TEMPLATES = [
    "Attach it.",
    "Put this part on.",
    "Place it {rel} the {t}.",
    "Attach the {m} to the {tb}.",
    "Place the {mb} {rel} the {tb}.",
]
_REL_WORD = {
    "on_top_of": "on top of",
    "under": "under",
    "into": "into",
    "around": "around",
    "in_front_of": "in front of",
    "behind": "behind",
    "attached_to": "next to",
}
VAGUE_TEMPLATES = [
    "Assemble the next part of the {c}.",
    "Add the next piece to the {c}.",
    "Continue building the {c}.",
    "Attach the next component of the {c}.",
]
FRAGMENT_TEMPLATES = ["Fit the next fragment to the broken {c}.", "Restore the next fragment of the {c}."]


def _target_options(geometry: StepGeometry) -> list[tuple[Relation, str]]:
    """(relation, spoken target) pairs from true relations: the part's own name, plus a
    plural group name when every fixed part sharing its head word carries the relation."""
    rels = geometry.relations
    opts: list[tuple[Relation, str]] = []
    by_target: dict[str, list[Relation]] = {}
    for r in rels:
        by_target.setdefault(r.target_part, []).append(r)
    for t, rs in by_target.items():
        specific = [r for r in rs if r.kind != "attached_to"]
        for r in specific or rs:
            opts.append((r, spoken_name(t)))
    # plural groups
    groups: dict[str, list[str]] = {}
    for n in geometry.fixed_names:
        hs = part_heads(n)
        if hs and not hs[-1].isdigit():  # "the two 00s" names nothing
            groups.setdefault(hs[-1], []).append(n)
    for head, members in groups.items():
        if len(members) < 2:
            continue
        kinds = None
        for n in members:
            ks = {(r.kind, r.side) for r in by_target.get(n, []) if r.kind != "attached_to"}
            kinds = ks if kinds is None else kinds & ks
        for kind, side in sorted(kinds or set(), key=lambda x: (x[0], x[1] or "")):
            num = _NUM_SPOKEN.get(len(members))
            spoken = f"{num} {_plural(head)}" if num else _plural(head)
            margin = min(r.margin for n in members for r in by_target[n] if r.kind == kind and r.side == side)
            opts.append((Relation(kind, side, members[0], margin), spoken))
    return opts


def precise_candidates(geometry: StepGeometry) -> list[Candidate]:
    """Every precise candidate (all families, wordings, true relations), in a fixed order."""
    m = spoken_name(geometry.moving_name)
    out = []
    for fam, table in _TEMPLATES.items():
        for rel, tname in _target_options(geometry):
            for tpl in table[rel.kind]:
                out.append(Candidate(tpl.format(m=m, t=tname, s=rel.side or ""), "precise", fam))
    return out


def weak_candidates(geometry: StepGeometry) -> list[Candidate]:
    """Deliberately weak candidates: pronoun-only and bare head names (maybe ambiguous)."""
    mb = " ".join(part_heads(geometry.moving_name)) or spoken_name(geometry.moving_name)
    m = spoken_name(geometry.moving_name)
    out = [Candidate("Attach it.", "precise", "weak"), Candidate("Put this part on.", "precise", "weak")]
    for rel, tname in _target_options(geometry):
        if rel.kind == "beside":
            continue
        tb = " ".join(part_heads(rel.target_part)) or tname
        for tpl in WEAK_TEMPLATES[2:]:
            out.append(Candidate(tpl.format(m=m, mb=mb, t=tname, tb=tb, rel=_REL_WORD[rel.kind]), "precise", "weak"))
    return out


def vague_candidates(geometry: StepGeometry) -> list[Candidate]:
    """Category-level candidates (see the module docstring for the daily object-word case)."""
    c = category_spoken(geometry.category)
    tpls = FRAGMENT_TEMPLATES if geometry.macro_category == "fragment" else VAGUE_TEMPLATES
    out = [Candidate(t.format(c=c), "vague", "category") for t in tpls]
    words = category_words(geometry.category)
    if geometry.macro_category == "daily" and len(words) >= 2:
        mw = [w for w in words if w in _tokens(geometry.moving_name)]
        for r in geometry.relations:
            if r.kind in ("attached_to", "beside") or not mw:
                continue
            tw = [w for w in words if w in _tokens(r.target_part) and w not in mw]
            if tw:
                txt = f"Put the {mw[0]} {_REL_WORD[r.kind]} the {tw[0]}."
                cand = Candidate(txt, "vague", "object_words")
                if cand not in out:
                    out.append(cand)
    return out


def generate_candidates(geometry: StepGeometry, kind: str = "precise") -> list[Candidate]:
    if kind == "vague":
        return vague_candidates(geometry)
    return precise_candidates(geometry) + weak_candidates(geometry)


@dataclass
class SampleResult:
    best: Candidate | None
    score: float
    n_rejected: int
    scored: list[tuple[Candidate, float]] = field(default_factory=list)
    # only with an LLM: its rating per (text, kind) asked (final score = min(rule, rating))
    llm_scores: dict[tuple[str, str], float] = field(default_factory=dict)


def rejection_sample_detail(
    geometry: StepGeometry,
    rng: np.random.Generator,
    n_candidates: int = 8,
    kind: str = "precise",
    threshold: float = THRESHOLD,
    *,
    llm: ChatClient | None = None,
    llm_candidates: int = 2,
) -> SampleResult:
    """Draw ``n_candidates``: a family uniformly (precise: the three families + weak, plus
    ``llm`` when an endpoint is given), then a candidate of that family uniformly; score,
    reject under ``threshold``, keep the best (ties: the earliest drawn). With ``llm`` the
    score is ``min(judge, llm.score)`` (see the module docstring)."""
    pool = generate_candidates(geometry, kind)
    seed = None
    if llm is not None:
        seed = int(rng.integers(2**31 - 1))
        pool = pool + list(llm.propose(geometry, kind, llm_candidates, seed=seed))
    fams: dict[str, list[Candidate]] = {}
    for c in pool:
        fams.setdefault(c.family, []).append(c)
    names = list(fams)
    res = SampleResult(None, 0.0, 0)
    for _ in range(n_candidates):
        fam = fams[names[int(rng.integers(len(names)))]]
        cand = fam[int(rng.integers(len(fam)))]
        s = judge(cand, geometry)
        if llm is not None and s > 0.0:
            key = (cand.text, cand.kind)
            if key not in res.llm_scores:
                res.llm_scores[key] = float(llm.score(cand.text, geometry, kind=cand.kind, seed=seed))
            s = min(s, res.llm_scores[key])
        res.scored.append((cand, s))
        if s < threshold:
            res.n_rejected += 1
        elif s > res.score:
            res.best, res.score = cand, s
    return res


def rejection_sample(
    geometry: StepGeometry,
    rng: np.random.Generator,
    n_candidates: int = 8,
    kind: str = "precise",
    threshold: float = THRESHOLD,
    *,
    llm: ChatClient | None = None,
    llm_candidates: int = 2,
) -> tuple[str | None, float, int]:
    """(best instruction text or None when all were rejected, its score, number rejected)."""
    r = rejection_sample_detail(geometry, rng, n_candidates, kind, threshold, llm=llm, llm_candidates=llm_candidates)
    return (r.best.text if r.best else None), r.score, r.n_rejected
