"""Repairs of what other programs export, before a mesh is validated (no I/O).

What COMPAS, trimesh and Rhino users expect a mesh tool to do by itself:

* :func:`weld` -- vertices closer than a tolerance become one (Rhino exports
  meshes unwelded: every face with vertices of its own); unused vertices go.
* :func:`unify_winding` -- faces wound against their neighbours are turned
  round, breadth-first across shared edges from the first face of each
  piece; only a mesh that no turning makes consistent (non-orientable, or
  an edge shared by more than two faces) is left for the validator to refuse.

Each returns what it changed, so the caller can report it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Repairs:
    """What :func:`repair` changed: vertices merged by welding, vertices no face
    used (dropped), faces turned round (ids in the repaired mesh)."""

    welded_vertices: int
    unused_vertices: int
    flipped_faces: np.ndarray
    weld_tolerance_m: float
    vertex_map: np.ndarray  # (n_file,) new id of each vertex of the file, -1: dropped

    def lines(self) -> list[str]:
        out = []
        if self.welded_vertices:
            out.append(
                f"welded {self.welded_vertices} vertices closer than {self.weld_tolerance_m:.3g} m"
            )
        if self.unused_vertices:
            out.append(f"dropped {self.unused_vertices} vertices no face uses")
        if self.flipped_faces.size:
            from ..errors import format_ids

            out.append(
                f"turned {self.flipped_faces.size} faces round to match their neighbours "
                f"(faces {format_ids(self.flipped_faces)})"
            )
        return out

    def to_dict(self) -> dict:
        return {
            "welded_vertices": self.welded_vertices,
            "unused_vertices": self.unused_vertices,
            "flipped_faces": [int(f) for f in self.flipped_faces],
            "weld_tolerance_m": self.weld_tolerance_m,
        }


def weld(vertices: np.ndarray, faces: np.ndarray, tol_m: float):
    """Merge vertices within ``tol_m`` of each other (transitively) and drop unused ones.

    Returns ``(vertices, faces, merged, unused, vertex_map)``; a merged vertex
    sits at the first of its group in file order, so a welded mesh keeps its
    coordinates; ``vertex_map[i]`` is the new id of input vertex ``i`` (-1: dropped).
    """
    n = len(vertices)
    pairs = (
        cKDTree(vertices).query_pairs(tol_m, output_type="ndarray") if n else np.zeros((0, 2), int)
    )
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    # representative of each group: its lowest id
    rep = np.full(label.max() + 1 if n else 0, n, np.int64)
    np.minimum.at(rep, label, np.arange(n))
    root = rep[label]
    merged = int(n - np.unique(root).size)
    faces = root[faces]
    used = np.zeros(n, bool)
    used[faces.reshape(-1)] = True
    unused = int(np.sum(~used & (root == np.arange(n))))
    keep = np.flatnonzero(used)
    new_id = np.full(n, -1, np.int64)
    new_id[keep] = np.arange(keep.size)
    return vertices[keep], new_id[faces], merged, unused, new_id[root]


def unify_winding(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Turn faces round so that every shared edge is run in opposite directions.

    Breadth-first over faces from face 0 of each connected piece (that face
    keeps its winding).  Returns ``(faces, flipped ids)``.  Edges shared by
    more than two faces are skipped (the validator names them).
    """
    faces = np.array(faces, copy=True)
    nf = len(faces)
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    key = np.minimum(a, b) * (int(faces.max()) + 1 if nf else 1) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.r_[True, ks[1:] != ks[:-1]]
    starts = np.flatnonzero(first)
    counts = np.diff(np.r_[starts, len(ks)])
    pairs = starts[counts == 2]
    he0, he1 = order[pairs], order[pairs + 1]  # half-edges sharing an edge
    f0, f1 = he0 // 4, he1 // 4
    # same direction on both sides <=> the faces disagree
    same = a[he0] == a[he1]
    nbrs: list[list[tuple[int, bool]]] = [[] for _ in range(nf)]
    for p, q, s in zip(f0.tolist(), f1.tolist(), same.tolist(), strict=True):
        nbrs[p].append((q, s))
        nbrs[q].append((p, s))
    flip = np.zeros(nf, bool)
    seen = np.zeros(nf, bool)
    for start in range(nf):
        if seen[start]:
            continue
        seen[start] = True
        queue = deque([start])
        while queue:
            f = queue.popleft()
            for g, s in nbrs[f]:
                if not seen[g]:
                    seen[g] = True
                    flip[g] = flip[f] ^ s
                    queue.append(g)
    flipped = np.flatnonzero(flip)
    # the larger part keeps its winding: flip the other way if most faces turned
    if flipped.size > nf / 2:
        flip = ~flip
        flipped = np.flatnonzero(flip)
    faces[flip] = faces[flip, ::-1]
    return faces, flipped


def repair(
    vertices: np.ndarray, faces: np.ndarray, weld_tol_m: float
) -> tuple[np.ndarray, np.ndarray, Repairs]:
    """:func:`weld` then :func:`unify_winding`; returns the repaired arrays and a :class:`Repairs`."""
    v, f, merged, unused, vmap = weld(
        np.asarray(vertices, float), np.asarray(faces, np.int64), weld_tol_m
    )
    f, flipped = unify_winding(f)
    return v, f, Repairs(merged, unused, flipped, float(weld_tol_m), vmap)
