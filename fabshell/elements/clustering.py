"""Similarity clustering of faces into k sets (SPEC section 5, paper section 2.2, eq. 13).

Items are stacks of quads (faces, or one representative face per symmetry
orbit, with the orbit's size as weight).  Farthest-point seeding: the first
seed is item ``seed % n``; each next seed is the item farthest from every
centroid so far.  Then a k-means-like update: each item aligned to its
centroid (best correspondence and rigid motion), centroid = weighted mean
of the aligned vertices (eq. 13), every item reassigned to its nearest
centroid, until stable.  Deterministic for a seed; O(n k) work per
iteration, no n x n matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import apply_rigid, kabsch
from .similarity import best_alignment, correspondences, distances_to_centroids


@dataclass(frozen=True)
class Clustering:
    """``labels (n,)`` in 0..k-1; ``order (n,)`` the correspondence of each item to
    its centroid (row of :func:`~fabshell.elements.similarity.correspondences`); ``centroids
    (k, 4, 3)``; ``distance (n,)`` to the centroid; ``iterations``."""

    labels: np.ndarray
    order: np.ndarray
    centroids: np.ndarray
    distance: np.ndarray
    iterations: int

    @property
    def k(self) -> int:
        return len(self.centroids)


def _update_centroids(P, w, labels, order, k, allow_flip, C_prev):
    orders = correspondences(allow_flip)
    C = C_prev.copy()
    for _ in range(3):  # a few rounds of align-to-centroid, average (generalised Procrustes)
        Po = np.take_along_axis(P, orders[order][..., None], axis=1)
        R, t = kabsch(Po, C[labels])
        A = apply_rigid(R, t, Po)
        Cn = np.zeros_like(C)
        np.add.at(Cn, labels, w[:, None, None] * A)
        wsum = np.bincount(labels, w, k)
        keep = wsum > 0
        Cn[keep] /= wsum[keep, None, None]
        Cn[~keep] = C[~keep]
        C = Cn
    return C


def cluster(
    P: np.ndarray,
    k: int,
    weights: np.ndarray | None = None,
    seed: int = 0,
    allow_flip: bool = False,
    max_iterations: int = 30,
    init_labels: np.ndarray | None = None,
) -> Clustering:
    """Cluster the quads ``P (n, 4, 3)`` into ``k`` sets.

    ``init_labels`` starts the k-means update from a given partition
    (nested clustering of an earlier result) instead of seeding.
    """
    P = np.asarray(P, float)
    n = len(P)
    k = int(min(max(k, 1), n))
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    if init_labels is None:
        seeds = [int(seed) % n]
        dmin, _ = distances_to_centroids(P, P[seeds[-1]][None], allow_flip)
        dmin = dmin[:, 0]
        while len(seeds) < k:
            nxt = int(np.argmax(dmin))
            seeds.append(nxt)
            dn, _ = distances_to_centroids(P, P[nxt][None], allow_flip)
            dmin = np.minimum(dmin, dn[:, 0])
        C = P[seeds].copy()
        d, o = distances_to_centroids(P, C, allow_flip)
        labels = np.argmin(d, axis=1)
        labels[seeds] = np.arange(k)
    else:
        labels = np.unique(np.asarray(init_labels), return_inverse=True)[1]
        k = int(labels.max()) + 1
        # centroid start: the heaviest member of each set
        C = np.empty((k, 4, 3))
        for c in range(k):
            members = np.flatnonzero(labels == c)
            C[c] = P[members[np.argmax(w[members])]]
    it = 0
    for _ in range(max_iterations):
        it += 1
        d, o = distances_to_centroids(P, C, allow_flip)
        order = o[np.arange(n), labels]
        C = _update_centroids(P, w, labels, order, k, allow_flip, C)
        d, o = distances_to_centroids(P, C, allow_flip)
        new = np.argmin(d, axis=1)
        # keep every set non-empty: a set that would empty keeps its closest item
        counts = np.bincount(new, minlength=k)
        for c in np.flatnonzero(counts == 0):
            cand = np.flatnonzero(np.bincount(new, minlength=k)[new] > 1)
            best = cand[np.argmin(d[cand, c])]
            new[best] = c
        if np.array_equal(new, labels):
            break
        labels = new
    d, o = distances_to_centroids(P, C, allow_flip)
    order = o[np.arange(n), labels]
    dist = d[np.arange(n), labels]
    return Clustering(labels, order, C, dist, it)


def align_items(P: np.ndarray, centroids: np.ndarray, labels: np.ndarray, allow_flip: bool = False):
    """Best correspondence of each item to its own centroid: ``(d (n,), order (n,))``."""
    d, o, _, _ = best_alignment(P, centroids[labels], allow_flip)
    return d, o
