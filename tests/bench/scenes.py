"""Hand-built point clouds for the instruction tests (canonical units, z up)."""

from __future__ import annotations

import numpy as np


def box(lo, hi, n=12):
    """Surface grid of an axis-aligned box (faces sampled on an n x n grid): (M, 3)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    u = np.linspace(0, 1, n)
    a, b = np.meshgrid(u, u, indexing="ij")
    a, b = a.ravel(), b.ravel()
    pts = []
    for ax in range(3):
        o = [i for i in range(3) if i != ax]
        for v in (lo[ax], hi[ax]):
            p = np.empty((a.size, 3))
            p[:, ax] = v
            p[:, o[0]] = lo[o[0]] + a * (hi[o[0]] - lo[o[0]])
            p[:, o[1]] = lo[o[1]] + b * (hi[o[1]] - lo[o[1]])
            pts.append(p)
    return np.unique(np.concatenate(pts), axis=0)


def tube(r, z0, z1, n=48, m=12):
    """Side surface of a vertical cylinder of radius r from z0 to z1: (n * m, 3)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(z0, z1, m)
    tt, zz = np.meshgrid(t, z, indexing="ij")
    return np.stack([r * np.cos(tt.ravel()), r * np.sin(tt.ravel()), zz.ravel()], axis=1)


def disk_ring(r0, r1, z, n=48, m=4):
    """A flat annulus (r0..r1) at height z: (n * m, 3)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rr = np.linspace(r0, r1, m)
    tt, r = np.meshgrid(t, rr, indexing="ij")
    return np.stack([r.ravel() * np.cos(tt.ravel()), r.ravel() * np.sin(tt.ravel()), np.full(tt.size, z)], axis=1)
