"""Contact-based assembly order on hand-built cases (DESIGN 3.3)."""

from __future__ import annotations

import numpy as np
import pytest

from assemlm.bench.order import DisconnectedPartsError, assembly_order, check_explicit_order


def box_cloud(lo, hi, n=6):
    """Points on a regular grid filling the box [lo, hi] (canonical units)."""
    axes = [np.linspace(a, b, n) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def test_table_order_is_legs_by_index_then_top():
    legs = [box_cloud((x, y, 0), (x + 0.1, y + 0.1, 0.5)) for x, y in [(0.8, 0.8), (0, 0), (0.8, 0), (0, 0.8)]]
    top = box_cloud((0, 0, 0.5), (0.9, 0.9, 0.55))
    # Part 0 is the top; the legs (parts 1..4) all start at z = 0, so the base is leg 1 (tie: lower
    # index); legs touch only the top, so the top comes next, then the other legs by index.
    assert assembly_order([top, *legs], tau=0.06) == [1, 0, 2, 3, 4]


def test_stack_is_bottom_up_whatever_the_indices():
    blocks = [box_cloud((0, 0, z), (1, 1, z + 0.2)) for z in (0.4, 0.0, 0.2)]
    assert assembly_order(blocks, tau=0.06) == [1, 2, 0]


def test_only_parts_touching_the_assembled_set_are_candidates():
    # Part 2 is lowest after the base but touches nothing assembled until part 1 is in.
    base = box_cloud((0, 0, 0), (1, 0.3, 0.1))
    bridge = box_cloud((0.9, 0, 0.1), (1.5, 0.3, 0.3))
    far_low = box_cloud((1.52, 0, 0.05), (2.0, 0.3, 0.2))
    assert assembly_order([base, far_low, bridge], tau=0.06) == [0, 2, 1]


def test_disconnected_part_names_the_part():
    a = box_cloud((0, 0, 0), (1, 1, 0.1))
    b = box_cloud((0, 0, 0.1), (1, 1, 0.2))
    lonely = box_cloud((5, 5, 0), (6, 6, 1))
    with pytest.raises(DisconnectedPartsError, match=r"parts \[2\] never touch"):
        assembly_order([a, b, lonely], tau=0.06)


def test_tau_is_strict():
    a = box_cloud((0, 0, 0), (1, 1, 0.1))
    b = box_cloud((0, 0, 0.16), (1, 1, 0.3))  # gap exactly 0.06
    with pytest.raises(DisconnectedPartsError):
        assembly_order([a, b], tau=0.06)
    assert assembly_order([a, b], tau=0.0600001) == [0, 1]


def test_explicit_order_must_be_a_permutation():
    assert check_explicit_order([2, 0, 1], 3) == [2, 0, 1]
    with pytest.raises(ValueError, match="not a permutation"):
        check_explicit_order([0, 0, 1], 3)
