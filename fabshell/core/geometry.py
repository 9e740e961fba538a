"""Vectorised geometry of quad faces: planarity, planes, areas, rigid fits.

Every function takes stacked faces ``P (f, 4, 3)`` (metres) and works on
all faces at once.
"""

from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` over the last axis (length 3), broadcast like ``np.cross``.

    The same products as ``np.cross``, without its axis handling: 2-3 times
    faster on the optimizer's arrays of a few hundred vectors, where
    ``np.cross`` was a tenth of an attempt's time (c2-768).
    """
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def diagonal_distance(P: np.ndarray) -> np.ndarray:
    """``(f,)`` signed distance between the diagonals v0-v2 and v1-v3 (SPEC section 4), metres.

    ``c = ((v2 - v0) x (v3 - v1)) . (v1 - v0) / |(v2 - v0) x (v3 - v1)|``;
    ``|c|`` is the planarity of the face.
    """
    a = P[:, 2] - P[:, 0]
    b = P[:, 3] - P[:, 1]
    w = P[:, 1] - P[:, 0]
    n = cross(a, b)
    return np.einsum("ij,ij->i", n, w) / np.linalg.norm(n, axis=1)


def diagonal_distance_grad(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The signed diagonal distance ``(f,)`` and its gradient ``(f, 4, 3)`` w.r.t. the vertices."""
    a = P[:, 2] - P[:, 0]
    b = P[:, 3] - P[:, 1]
    w = P[:, 1] - P[:, 0]
    n = cross(a, b)
    N = np.linalg.norm(n, axis=1)[:, None]
    nh = n / N
    s = np.einsum("ij,ij->i", n, w)[:, None]
    c = s[:, 0] / N[:, 0]
    dc_da = cross(b, w) / N - s * cross(b, nh) / N**2
    dc_db = cross(w, a) / N - s * cross(nh, a) / N**2
    dc_dw = nh
    G = np.empty_like(P)
    G[:, 0] = -dc_da - dc_dw
    G[:, 1] = -dc_db + dc_dw
    G[:, 2] = dc_da
    G[:, 3] = dc_db
    return c, G


def vector_area(P: np.ndarray) -> np.ndarray:
    """``(f, 3)``: half the cross product of the diagonals (area times unit normal for planar faces)."""
    return 0.5 * cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])


def face_areas(P: np.ndarray) -> np.ndarray:
    """``(f,)`` area of the (projected) quads, square metres."""
    return np.linalg.norm(vector_area(P), axis=1)


def face_orientation(P: np.ndarray, surface_normals: np.ndarray) -> np.ndarray:
    """``(f,)`` angle, rad, between each quad's normal (the diagonals' cross product) and
    the design surface's normal at its centroid ``surface_normals (f, 3)`` (SPEC section 6:
    a face keeps its orientation when this is at most 0.5 rad)."""
    n = vector_area(P)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    return np.arccos(np.clip(np.einsum("ij,ij->i", n, surface_normals), -1, 1))


def best_fit_planes(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane of each face: ``centroid (f, 3)``, unit ``normal (f, 3)``.

    The normal is the right singular vector of the centred vertices with the
    smallest singular value, oriented like the face's vector area (so it
    follows the face's vertex order, counter-clockwise seen from its tip).
    """
    c = P.mean(axis=1)
    Q = P - c[:, None, :]
    _, _, vt = np.linalg.svd(Q)
    n = vt[:, 2, :]
    flip = np.einsum("ij,ij->i", n, vector_area(P)) < 0
    n[flip] *= -1
    return c, n


def project_to_planes(P: np.ndarray, centroid: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``(f, 4, 3)``: each face's vertices projected onto its plane."""
    d = np.einsum("fkj,fj->fk", P - centroid[:, None, :], normal)
    return P - d[..., None] * normal[:, None, :]


def kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best proper rigid motions mapping point sets ``A (m, p, 3)`` onto ``B (m, p, 3)``.

    Returns ``R (m, 3, 3)`` with det +1 and ``t (m, 3)`` minimising
    ``sum_p |R a_p + t - b_p|^2`` (Kabsch/Horn; reflections excluded).
    """
    ca = A.mean(axis=1)
    cb = B.mean(axis=1)
    H = np.einsum("mpi,mpj->mij", A - ca[:, None], B - cb[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("mij,mjk->mik", U, Vt)))
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("mji,mjk,mlk->mil", Vt, D, U)  # V D U^T
    t = cb - np.einsum("mij,mj->mi", R, ca)
    return R, t


def apply_rigid(R: np.ndarray, t: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``R a + t`` for stacked ``R (m, 3, 3)``, ``t (m, 3)``, ``A (m, p, 3)``."""
    return np.einsum("mij,mpj->mpi", R, A) + t[:, None, :]


def rigid_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(m, 4, 4)`` homogeneous matrices from ``R (m, 3, 3)`` and ``t (m, 3)``."""
    M = np.zeros((len(R), 4, 4))
    M[:, :3, :3] = R
    M[:, :3, 3] = t
    M[:, 3, 3] = 1.0
    return M
