"""The 8 vertices of every element (SPEC section 7, paper eq. 15-17).

Element of face f: the bottom polygon is the face projected onto its
best-fit plane; ``n_f`` is that plane's unit normal, pointing away from
the shell's inside (the side the face's counter-clockwise order is seen
from); the top plane is parallel to the bottom at distance ``tau`` along
``n_f``; side face j passes through bottom edge j (``b_j -> b_{j+1}``) and is
tilted from the perpendicular by the bevel ``beta_j``: a positive bevel
leans the side face outward, so that the top edge overhangs the bottom
edge by ``tau tan(beta_j)``.  Its outward unit normal is

    s_j = -cos(beta_j) m_j - sin(beta_j) n,   m_j = n x t_j (inward),

``t_j`` the unit direction of edge j.  Top vertex j is the intersection of
the top plane with side planes j-1 and j.

At the contact over mesh edge e between faces f and g, the fold angle
``phi_e`` is the signed angle from ``n_f`` to ``n_g`` about the edge
(positive where the shell is convex, as on a dome).  Prism side faces
(bevel 0) then open a wedge of angle ``phi_e`` at the top; bevels
``beta_f + beta_g = phi_e`` close it, and ``beta = phi_e / 2`` on both is
the bisector plane (the ``exact`` mode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import best_fit_planes, cross, project_to_planes
from ..core.mesh import QuadMesh


@dataclass(frozen=True)
class Elements:
    """Solids of all faces: ``bottom``, ``top`` ``(N, 4, 3)`` metres, ``normal (N, 3)``,
    ``bevels (N, 4)`` radians per side (in face order), ``thickness_m``."""

    bottom: np.ndarray
    top: np.ndarray
    normal: np.ndarray
    bevels: np.ndarray
    thickness_m: float

    @property
    def vertices(self) -> np.ndarray:
        """``(N, 8, 3)``: bottom 0-3 then top 0-3."""
        return np.concatenate([self.bottom, self.top], axis=1)


def side_normals(bottom: np.ndarray, normal: np.ndarray, bevels: np.ndarray) -> np.ndarray:
    """``(N, 4, 3)`` outward unit normals of the side planes."""
    t = np.roll(bottom, -1, axis=1) - bottom
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    m = cross(normal[:, None, :], t)
    return -np.cos(bevels)[..., None] * m - np.sin(bevels)[..., None] * normal[:, None, :]


def build_elements(
    face_points: np.ndarray,
    thickness_m: float,
    bevels: np.ndarray,
    setbacks_m: np.ndarray | None = None,
) -> Elements:
    """Elements from face vertices ``(N, 4, 3)`` and bevels ``(N, 4)`` (side j = edge j -> j+1).

    ``setbacks_m (N, 4)``: each side plane moved inwards by that much along its
    normal (half the joint it makes with its neighbour); the bottom and top
    corners are then the intersections of the offset side planes with the
    bottom and top planes.  Without setbacks the bottom is the face itself.
    """
    centroid, normal = best_fit_planes(face_points)
    bottom = project_to_planes(face_points, centroid, normal)
    s = side_normals(bottom, normal, bevels)
    s_prev = np.roll(s, 1, axis=1)  # side j-1 passes through b_j too
    A = np.stack([np.broadcast_to(normal[:, None, :], s.shape), s_prev, s], axis=2)  # (N, 4, 3, 3)
    d = np.zeros(s.shape[:2]) if setbacks_m is None else np.asarray(setbacks_m, float)
    rhs = np.stack(
        [
            np.einsum("nj,nkj->nk", normal, bottom) + thickness_m,
            np.einsum("nkj,nkj->nk", s_prev, bottom) - np.roll(d, 1, axis=1),
            np.einsum("nkj,nkj->nk", s, bottom) - d,
        ],
        axis=2,
    )
    # a zero-length edge or two sides in line: no single corner point
    det = np.linalg.det(A)
    bad = np.flatnonzero(~np.all(np.abs(det) > 1e-12, axis=1))
    if bad.size:
        from ..errors import DegenerateElementsError, format_ids

        raise DegenerateElementsError(
            f"the element solids of faces {format_ids(bad)} cannot be built: at a corner two "
            "sides are in line or an edge has (nearly) zero length",
            bad,
        )
    top = np.linalg.solve(A, rhs[..., None])[..., 0]
    if setbacks_m is not None:  # the bottom corners move in with the side planes
        rhs[..., 0] -= thickness_m
        bottom = np.linalg.solve(A, rhs[..., None])[..., 0]
    return Elements(bottom, top, normal, np.asarray(bevels, float), float(thickness_m))


def fold_angles(mesh: QuadMesh, normals: np.ndarray) -> np.ndarray:
    """``(N, 4)``: the signed fold angle at each face side (NaN on the boundary), radians.

    ``phi = atan2((n_f x n_g) . t, n_f . n_g)``, ``t`` the edge direction in
    face f's order; the same value at both sides of a contact.
    """
    v = mesh.vertices
    f = mesh.faces
    nb = mesh.face_neighbors
    t = v[np.roll(f, -1, axis=1)] - v[f]
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    ng = normals[np.where(nb >= 0, nb, 0)]
    nf = np.broadcast_to(normals[:, None, :], ng.shape)
    phi = np.arctan2(np.einsum("nkj,nkj->nk", cross(nf, ng), t), np.einsum("nkj,nkj->nk", nf, ng))
    return np.where(nb >= 0, phi, np.nan)


def exact_bevels(mesh: QuadMesh, normals: np.ndarray) -> np.ndarray:
    """Bisector bevels ``phi / 2`` at contacts, 0 on the boundary."""
    return np.nan_to_num(0.5 * fold_angles(mesh, normals), nan=0.0)


def mold_frames(bottoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rigid motions taking bottom quads ``(k, 4, 3)`` to their mold frames.

    Mold frame: bottom face on XY with its normal +z, the bottom's area
    centroid at the origin, edge 0 along +x.  Returns ``R (k, 3, 3)``,
    ``t (k, 3)`` with ``x_mold = R x + t``.
    """
    from ..core.geometry import vector_area

    n = vector_area(bottoms)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    ex = bottoms[:, 1] - bottoms[:, 0]
    ex -= np.sum(ex * n, axis=1, keepdims=True) * n
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    ey = cross(n, ex)
    R = np.stack([ex, ey, n], axis=1)
    c = polygon_centroids(bottoms)
    return R, -np.einsum("kij,kj->ki", R, c)


def polygon_centroids(P: np.ndarray) -> np.ndarray:
    """Area centroids ``(k, 3)`` of planar quads ``(k, 4, 3)`` (each as two triangles)."""
    a1 = np.linalg.norm(cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)[:, None]
    a2 = np.linalg.norm(cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]), axis=1)[:, None]
    c1 = (P[:, 0] + P[:, 1] + P[:, 2]) / 3
    c2 = (P[:, 0] + P[:, 2] + P[:, 3]) / 3
    return (a1 * c1 + a2 * c2) / (a1 + a2)
