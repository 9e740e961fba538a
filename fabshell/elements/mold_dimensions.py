"""What a mold shop builds a mold from: each master solid's dimensions, its side
faces unfolded flat, and which molds are mirror images of each other.

A master solid ``M (8, 3)`` is in its own frame (:mod:`fabshell.elements.molds`):
bottom 0-3 on z = 0, counter-clockwise seen from +z, top 4-7 above them; side
j runs from bottom vertex j to j + 1.  Every figure here comes from those
vertices alone:

* edge lengths ``|b_{j+1} - b_j|`` (bottom) and ``|t_{j+1} - t_j|`` (top), m;
* diagonals ``|b_2 - b_0|``, ``|b_3 - b_1|`` (and the top's), m;
* corner angles of the bottom and top outlines, degrees (the top's in its own
  plane);
* the bevel of side j: the angle between its side face and the vertical
  plane through its bottom edge, degrees, positive where the face leans out
  (``atan(outward offset of the top edge / height)``, the sense of the
  manifest's ``bevels_rad``);
* side j's template: the side face turned flat about its bottom edge, bottom
  edge on the x axis from (0, 0) to (L, 0), the top edge above it, m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import cross


@dataclass(frozen=True)
class MoldDimensions:
    """Per mold ``(k, ...)``, metres and degrees (see the module docstring)."""

    bottom_edges_m: np.ndarray  # (k, 4)
    top_edges_m: np.ndarray  # (k, 4)
    bottom_diagonals_m: np.ndarray  # (k, 2)
    top_diagonals_m: np.ndarray  # (k, 2)
    bottom_angles_deg: np.ndarray  # (k, 4) at bottom vertex j
    top_angles_deg: np.ndarray  # (k, 4)
    bevels_deg: np.ndarray  # (k, 4) of side j
    height_m: np.ndarray  # (k,) the top's largest height above the bottom
    templates_m: np.ndarray  # (k, 4, 4, 2): side j flat, (b_j, b_j+1, t_j+1, t_j)
    bottom_shape_m: np.ndarray  # (k, 4, 2): the bottom in true shape (vertex 0 at 0, edge 0 on +x)
    top_shape_m: np.ndarray  # (k, 4, 2): the top in true shape, the same way


def _corner_angles(P: np.ndarray) -> np.ndarray:
    """``(k, 4)`` interior angles (degrees) of the quads ``P (k, 4, 3)`` at each vertex."""
    a = np.roll(P, 1, axis=1) - P
    b = np.roll(P, -1, axis=1) - P
    cos = np.einsum("kjc,kjc->kj", a, b) / (np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _true_shapes(P: np.ndarray) -> np.ndarray:
    """``(k, 4, 2)`` the planar quads ``P (k, 4, 3)`` in their own planes: vertex 0 at
    the origin, edge 0 along +x, counter-clockwise as seen from above (+z)."""
    u = P[:, 1] - P[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    n = cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= np.where(n[:, 2:] < 0, -1.0, 1.0)
    v = cross(n, u)
    rel = P - P[:, :1]
    return np.stack([np.einsum("kpc,kc->kp", rel, u), np.einsum("kpc,kc->kp", rel, v)], axis=2)


def mold_dimensions(M: np.ndarray) -> MoldDimensions:
    """The dimensions of the master solids ``M (k, 8, 3)`` (their own frames)."""
    M = np.asarray(M, float).reshape(-1, 8, 3)
    B, T = M[:, :4], M[:, 4:]
    nxt = np.roll(np.arange(4), -1)
    be = np.linalg.norm(B[:, nxt] - B, axis=2)
    te = np.linalg.norm(T[:, nxt] - T, axis=2)
    bd = np.stack(
        [np.linalg.norm(B[:, 2] - B[:, 0], axis=1), np.linalg.norm(B[:, 3] - B[:, 1], axis=1)], 1
    )
    td = np.stack(
        [np.linalg.norm(T[:, 2] - T[:, 0], axis=1), np.linalg.norm(T[:, 3] - T[:, 1], axis=1)], 1
    )
    # side j: u along its bottom edge, n its outward horizontal normal (bottom ccw from +z)
    u = (B[:, nxt] - B) / be[..., None]
    up = np.array([0.0, 0.0, 1.0])
    n = cross(u, np.broadcast_to(up, u.shape))
    mid_top = 0.5 * (T + T[:, nxt])
    mid_bot = 0.5 * (B + B[:, nxt])
    d = mid_top - mid_bot
    bevel = np.degrees(np.arctan2(np.einsum("kjc,kjc->kj", d, n), d[..., 2]))
    # templates: the side face's own plane, x along the bottom edge, y up the face
    S = np.stack([B, B[:, nxt], T[:, nxt], T], axis=2)  # (k, 4, 4, 3)
    rel = S - S[:, :, :1]
    x = np.einsum("kjpc,kjc->kjp", rel, u)
    w = rel - x[..., None] * u[:, :, None]
    y = np.linalg.norm(w, axis=3)  # the points above the bottom edge, in the face's plane
    templates = np.stack([x, y], axis=3)
    return MoldDimensions(
        be,
        te,
        bd,
        td,
        _corner_angles(B),
        _corner_angles(T),
        bevel,
        T[..., 2].max(axis=1) - B[..., 2].min(axis=1),
        templates,
        _true_shapes(B),
        _true_shapes(T),
    )


def _rigid_errors(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(n,)``: for each pair of ``A, B (n, 8, 3)``, the largest vertex distance after
    the best rotation and translation of A onto B (Kabsch)."""
    a = A - A.mean(axis=1, keepdims=True)
    b = B - B.mean(axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(np.einsum("nvi,nvj->nij", a, b))
    V = np.swapaxes(Vt, 1, 2)
    d = np.sign(np.linalg.det(V @ np.swapaxes(U, 1, 2)))
    V[:, :, 2] *= d[:, None]  # a rotation, not a reflection
    R = V @ np.swapaxes(U, 1, 2)
    return np.linalg.norm(np.einsum("nij,nvj->nvi", R, a) - b, axis=2).max(axis=1)


# the vertex orders of a mold read mirrored: bottom and top reversed, each start
_MIRROR_ORDERS = [
    np.r_[np.roll(np.arange(4)[::-1], s), 4 + np.roll(np.arange(4)[::-1], s)] for s in range(4)
]
# ... and read rotated: each start, the same direction
_ROTATED_ORDERS = [np.r_[np.roll(np.arange(4), s), 4 + np.roll(np.arange(4), s)] for s in range(4)]


# how many molds nearest in shape each mold's mirror image is compared with: a
# shell of many nearly equal molds (a 49,152-face vault) had every pair's edge
# lengths within the tolerance, and listing the pairs took 24 GB
MIRROR_CANDIDATES = 16


def _pair_distances(M: np.ndarray) -> np.ndarray:
    """``(k, 28)``: the distances between every two of each mold's eight vertices."""
    i, j = np.triu_indices(8, 1)
    return np.linalg.norm(M[:, i] - M[:, j], axis=2)


def mirror_pairs(M: np.ndarray, tol_m: float) -> list[tuple[int, int, float]]:
    """Pairs ``(i, j, error m)``, ``i < j``, of molds where j is the mirror image of i
    within ``tol_m`` (the largest vertex distance of i reflected onto j, over the
    four starting vertices of the reversed order) and not congruent to i by a
    rotation (then it would be one mold); ``M (k, 8, 3)``.

    Candidates: a reflection keeps the distances between the vertices, so j can
    be i's mirror image in order ``o`` only if its 28 vertex distances are within
    ``2 tol_m`` of those of i read in order ``o``; of those, the
    :data:`MIRROR_CANDIDATES` nearest (a k-d tree, so memory and time grow as
    k, not k^2)."""
    M = np.asarray(M, float).reshape(-1, 8, 3)
    k = len(M)
    if k < 2:
        return []
    from scipy.spatial import cKDTree

    tree = cKDTree(_pair_distances(M))
    near = min(MIRROR_CANDIDATES + 1, k)  # (+1: a mold can find itself)
    candidates = set()
    for o in _MIRROR_ORDERS:
        dist, idx = tree.query(
            _pair_distances(M[:, o]), k=near, distance_upper_bound=2 * tol_m, p=np.inf
        )
        rows, cols = np.nonzero(np.isfinite(dist.reshape(k, -1)))
        js = idx.reshape(k, -1)[rows, cols]
        candidates.update(
            (min(a, b), max(a, b))
            for a, b in zip(rows.tolist(), js.tolist(), strict=True)
            if a != b
        )
    if not candidates:
        return []
    ij = np.array(sorted(candidates))
    out = []
    for chunk in np.array_split(ij, -(-len(ij) // 50_000)):  # (50,000 pairs: ~100 MB)
        A, B = M[chunk[:, 0]], M[chunk[:, 1]]
        mirrored = A * np.array([1.0, -1.0, 1.0])
        err = np.min([_rigid_errors(mirrored[:, o], B) for o in _MIRROR_ORDERS], axis=0)
        same = np.min([_rigid_errors(A[:, o], B) for o in _ROTATED_ORDERS], axis=0)
        keep = (err <= tol_m) & (same > tol_m)
        out += [
            (int(a), int(b), float(e)) for (a, b), e in zip(chunk[keep], err[keep], strict=True)
        ]
    return out
