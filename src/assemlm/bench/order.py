"""Contact-based assembly order (DESIGN 3.3)."""

from __future__ import annotations

import numpy as np

from assemlm.geometry.distances import min_distance_matrix


class DisconnectedPartsError(ValueError):
    """Some parts never come within the contact distance of the assembled rest."""


def contact_matrix(part_clouds: list[np.ndarray], tau: float) -> np.ndarray:
    """(K, K) bool: parts i, j touch when their clouds come closer than ``tau`` (canonical)."""
    touching = min_distance_matrix(part_clouds, cutoff=tau) < tau
    np.fill_diagonal(touching, False)
    return touching


def assembly_order(part_clouds: list[np.ndarray], tau: float) -> list[int]:
    """Bottom-up order: the base is the part with the lowest min z, then repeatedly the
    unassembled part touching the assembled set with the lowest min z; ties go to the lower
    part index. Raises :class:`DisconnectedPartsError` naming the parts never reached."""
    touching = contact_matrix(part_clouds, tau)
    min_z = np.array([float(c[:, 2].min()) for c in part_clouds])
    k = len(part_clouds)
    order = [int(np.lexsort((np.arange(k), min_z))[0])]
    while len(order) < k:
        assembled = np.zeros(k, dtype=bool)
        assembled[order] = True
        candidates = np.flatnonzero(~assembled & touching[assembled].any(axis=0))
        if len(candidates) == 0:
            missing = sorted(set(range(k)) - set(order))
            raise DisconnectedPartsError(
                f"parts {missing} never touch the assembled parts {sorted(order)} (contact distance {tau})"
            )
        best = candidates[np.lexsort((candidates, min_z[candidates]))[0]]
        order.append(int(best))
    return order


def check_explicit_order(order: list[int], n_parts: int) -> list[int]:
    """A source-supplied order, checked to be a permutation of ``range(n_parts)``."""
    if sorted(order) != list(range(n_parts)):
        raise ValueError(f"explicit order {order} is not a permutation of 0..{n_parts - 1}")
    return list(order)
