"""Midpoint subdivision of a quad mesh with tag inheritance (SPEC section 2, paper eq. 2-3).

One level adds a vertex at every edge midpoint ``v_ij = (v_i + v_j) / 2`` and
one at every face centroid, and splits every quad into four, so that
``F' = 4F`` and ``V' = V + E + F``.  The control mesh is left as it is.
"""

from __future__ import annotations

import numpy as np

from ..core.mesh import QuadMesh, VertexTag


def subdivide(mesh: QuadMesh, levels: int = 1) -> QuadMesh:
    """Subdivide ``levels`` times (``levels >= 0``); returns a new mesh.

    Vertex order: the old vertices keep their ids, then one vertex per edge
    (in ``mesh.edges`` order), then one per face.  New edge vertices are
    ``support`` when the edge is a supported boundary edge (a boundary edge
    whose two ends are supports), ``boundary`` on any other boundary edge,
    ``interior`` otherwise; face vertices are ``interior``.  Faces stay
    counter-clockwise: face ``f = (a, b, c, d)`` becomes
    ``(a, ab, m, da), (b, bc, m, ab), (c, cd, m, bc), (d, da, m, cd)`` in
    that order, at ids ``4f .. 4f + 3``.
    """
    if levels < 0:
        raise ValueError("levels must be >= 0")
    for _ in range(levels):
        mesh = _subdivide_once(mesh)
    return mesh


def _subdivide_once(mesh: QuadMesh) -> QuadMesh:
    v = mesh.vertices
    f = mesh.faces
    e = mesh.edges
    nv, ne, nf = len(v), len(e), len(f)
    edge_pts = 0.5 * (v[e[:, 0]] + v[e[:, 1]])
    face_pts = v[f].mean(axis=1)
    verts = np.concatenate([v, edge_pts, face_pts])

    tags = mesh.tags
    boundary = mesh.boundary_edge_mask
    supported = (
        boundary & (tags[e[:, 0]] == VertexTag.SUPPORT) & (tags[e[:, 1]] == VertexTag.SUPPORT)
    )
    edge_tags = np.where(
        supported, VertexTag.SUPPORT, np.where(boundary, VertexTag.BOUNDARY, VertexTag.INTERIOR)
    ).astype(np.int8)
    new_tags = np.concatenate([tags, edge_tags, np.full(nf, VertexTag.INTERIOR, np.int8)])

    ev = nv + mesh.face_edges  # (f, 4): vertex id of the midpoint of side j
    m = nv + ne + np.arange(nf)
    corners = [f[:, j] for j in range(4)]
    sides = [ev[:, j] for j in range(4)]  # side j runs corner j -> corner j+1
    new_faces = np.stack(
        [np.stack([corners[j], sides[j], m, sides[(j - 1) % 4]], axis=1) for j in range(4)],
        axis=1,
    ).reshape(-1, 4)
    return QuadMesh(verts, new_faces, new_tags, validate=False)
