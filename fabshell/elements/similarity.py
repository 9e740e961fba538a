"""Shape similarity of quad faces (SPEC section 5, paper eq. 12).

``d(P, Q)``: for each of the 4 cyclic vertex correspondences of P onto Q
(8 with ``allow_flip``, adding the reversed orders), the best proper rigid
motion (Kabsch/Horn, no reflection), then the RMS distance between
corresponding vertices; d is the minimum over correspondences.  Everything
is batched: ``P`` and ``Q`` are stacks of faces.
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import apply_rigid, kabsch

CYCLIC = np.array([[(j + s) % 4 for j in range(4)] for s in range(4)])
FLIPPED = np.array([[(s - j) % 4 for j in range(4)] for s in range(4)])


def correspondences(allow_flip: bool = False) -> np.ndarray:
    """``(4 or 8, 4)``: vertex orders of P tried against Q's order 0..3.

    Row ``s < 4`` maps Q's vertex j to P's vertex ``(j + s) % 4``; rows 4..7
    (flips) to ``(s - j) % 4``.
    """
    return np.vstack([CYCLIC, FLIPPED]) if allow_flip else CYCLIC


def best_alignment(P: np.ndarray, Q: np.ndarray, allow_flip: bool = False):
    """Best correspondence and proper rigid motion of each ``P (m, 4, 3)`` onto ``Q (m, 4, 3)``.

    Returns ``(d (m,), order (m,), R (m, 3, 3), t (m, 3))``: ``d`` the RMS
    distance (paper eq. 12), ``order`` the row of :func:`correspondences`.
    """
    orders = correspondences(allow_flip)
    m = len(P)
    best_d = np.full(m, np.inf)
    best_o = np.zeros(m, np.int64)
    best_R = np.zeros((m, 3, 3))
    best_t = np.zeros((m, 3))
    for o, order in enumerate(orders):
        Po = P[:, order]
        R, t = kabsch(Po, Q)
        d = np.sqrt(np.mean(np.sum((apply_rigid(R, t, Po) - Q) ** 2, axis=2), axis=1))
        better = d < best_d - 1e-15
        best_d[better] = d[better]
        best_o[better] = o
        best_R[better] = R[better]
        best_t[better] = t[better]
    return best_d, best_o, best_R, best_t


def similarity(P: np.ndarray, Q: np.ndarray, allow_flip: bool = False) -> np.ndarray:
    """``(m,)``: d(P_i, Q_i) for stacks of faces ``(m, 4, 3)`` (or single faces ``(4, 3)``)."""
    P = np.asarray(P, float)
    Q = np.asarray(Q, float)
    single = P.ndim == 2
    if single:
        P, Q = P[None], Q[None]
    d = best_alignment(P, Q, allow_flip)[0]
    return d[0] if single else d


def distances_to_centroids(P: np.ndarray, C: np.ndarray, allow_flip: bool = False):
    """d of every face ``P (n, 4, 3)`` to every centroid ``C (k, 4, 3)``: ``(d (n, k), order (n, k))``.

    Work and memory are O(n k), done in blocks; no n x n matrix.
    """
    n, k = len(P), len(C)
    d = np.empty((n, k))
    o = np.empty((n, k), np.int64)
    block = max(1, 200_000 // max(k, 1))
    for s in range(0, n, block):
        Pb = P[s : s + block]
        b = len(Pb)
        PP = np.repeat(Pb, k, axis=0)
        CC = np.tile(C, (b, 1, 1))
        dd, oo, _, _ = best_alignment(PP, CC, allow_flip)
        d[s : s + b] = dd.reshape(b, k)
        o[s : s + b] = oo.reshape(b, k)
    return d, o
