"""The quad mesh every stage passes along: vertices, faces, a tag per vertex.

A :class:`QuadMesh` is immutable: its arrays are private read-only copies,
derived topology (edges, edge -> faces, neighbours across each side,
boundary chains) is computed once on first use and cached.  Stages return a
new mesh (:meth:`QuadMesh.with_vertices`) instead of changing one.

Conventions (SPEC section 2):

* ``vertices``: ``(n, 3) float64``, metres.
* ``faces``: ``(f, 4) int64``; side ``j`` of face ``f`` runs from
  ``faces[f, j]`` to ``faces[f, (j + 1) % 4]``; faces are counter-clockwise
  seen from outside the shell (from +z for a plan).
* ``tags``: ``(n,) int8`` of :class:`VertexTag`.

``validate_mesh`` is ~85 lines: one check per way a mesh can be wrong, each with
its message naming the faces or vertices, in the order a reader expects them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import InputError, format_ids


class VertexTag(IntEnum):
    """What a vertex may do (SPEC section 2)."""

    INTERIOR = 0  #: free
    BOUNDARY = 1  #: on a free edge: x, y fixed in form finding, z free
    SUPPORT = 2  #: fixed: the shell's foundations


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class QuadMesh:
    """A validated, consistently oriented, connected, manifold quad mesh.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (f, 4) int
    tags : (n,) int, optional
        :class:`VertexTag` values.  Default: every boundary vertex
        ``BOUNDARY``, every other vertex ``INTERIOR`` (no supports).
    validate : bool
        Run :func:`validate_mesh` (default).  Internal callers that build a
        mesh from one already validated (same faces) pass ``False``.
    """

    vertices: np.ndarray
    faces: np.ndarray
    tags: np.ndarray | None = None
    validate: bool = True

    def __post_init__(self):
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces)
        if v.ndim != 2 or v.shape[1] != 3:
            raise InputError(f"vertices must have shape (n, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 4:
            raise InputError(f"faces must have shape (f, 4) (quads only), got {f.shape}")
        if f.size and not np.issubdtype(f.dtype, np.integer):
            if not np.all(np.equal(np.mod(f, 1), 0)):
                raise InputError("face indices must be integers")
        f = f.astype(np.int64)
        object.__setattr__(self, "vertices", _readonly(v))
        object.__setattr__(self, "faces", _readonly(f))
        if self.validate:
            validate_mesh(self.vertices, self.faces)
        if self.tags is None:
            t = np.where(self.boundary_vertex_mask, VertexTag.BOUNDARY, VertexTag.INTERIOR)
        else:
            t = np.asarray(self.tags)
            if t.shape != (len(v),):
                raise InputError(f"tags must have shape ({len(v)},), got {t.shape}")
            bad = np.flatnonzero(~np.isin(t, [int(x) for x in VertexTag]))
            if bad.size:
                raise InputError(f"vertices {format_ids(bad)} have unknown tags")
        object.__setattr__(self, "tags", _readonly(np.asarray(t, dtype=np.int8)))
        if self.validate:
            bad = np.flatnonzero((self.tags == VertexTag.BOUNDARY) & ~self.boundary_vertex_mask)
            if bad.size:
                raise InputError(
                    f"vertices {format_ids(bad)} are tagged 'boundary' but lie on no boundary edge"
                )
            bad = np.flatnonzero((self.tags == VertexTag.INTERIOR) & self.boundary_vertex_mask)
            if bad.size:
                raise InputError(
                    f"vertices {format_ids(bad)} lie on a boundary edge but are tagged "
                    "'interior' (use 'boundary' or 'support')"
                )

    # ------------------------------------------------------------------ basics
    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    def with_vertices(self, vertices: np.ndarray) -> QuadMesh:
        """A new mesh with the same faces and tags and other vertex positions."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != self.vertices.shape:
            raise InputError(f"vertices must have shape {self.vertices.shape}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            bad = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
            raise InputError(f"vertices {format_ids(bad)} have NaN or infinite coordinates")
        m = QuadMesh(v, self.faces, self.tags, validate=False)
        # topology depends on faces only: share the cache
        for name in _TOPOLOGY_CACHE:
            if name in self.__dict__:
                m.__dict__[name] = self.__dict__[name]
        return m

    def with_tags(self, tags: np.ndarray) -> QuadMesh:
        """A new mesh with other tags (validated against the boundary)."""
        m = QuadMesh(self.vertices, self.faces, tags, validate=False)
        for name in _TOPOLOGY_CACHE:
            if name in self.__dict__:
                m.__dict__[name] = self.__dict__[name]
        bad = np.flatnonzero((m.tags == VertexTag.BOUNDARY) & ~m.boundary_vertex_mask)
        if bad.size:
            raise InputError(
                f"vertices {format_ids(bad)} are tagged 'boundary' but lie on no boundary edge"
            )
        bad = np.flatnonzero((m.tags == VertexTag.INTERIOR) & m.boundary_vertex_mask)
        if bad.size:
            raise InputError(
                f"vertices {format_ids(bad)} lie on a boundary edge but are tagged 'interior'"
            )
        return m

    # ---------------------------------------------------------------- topology
    @cached_property
    def _half_edges(self) -> tuple[np.ndarray, np.ndarray]:
        a = self.faces.reshape(-1)
        b = np.roll(self.faces, -1, axis=1).reshape(-1)
        return a, b

    @cached_property
    def _edge_index(self) -> tuple[np.ndarray, np.ndarray]:
        a, b = self._half_edges
        key = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)
        edges, inverse = np.unique(key, axis=0, return_inverse=True)
        return edges, inverse.reshape(-1)

    @cached_property
    def edges(self) -> np.ndarray:
        """``(e, 2) int``: every edge once, ``edges[:, 0] < edges[:, 1]``."""
        return _readonly(self._edge_index[0])

    @cached_property
    def face_edges(self) -> np.ndarray:
        """``(f, 4) int``: edge id of side ``j`` of each face."""
        return _readonly(self._edge_index[1].reshape(-1, 4))

    @cached_property
    def edge_faces(self) -> np.ndarray:
        """``(e, 2) int``: the faces on each edge, ``-1`` where there is none (boundary)."""
        ef, _ = self._edge_faces_sides
        return ef

    @cached_property
    def edge_sides(self) -> np.ndarray:
        """``(e, 2) int``: the side index of the edge in each of ``edge_faces``; ``-1``."""
        _, es = self._edge_faces_sides
        return es

    @cached_property
    def _edge_faces_sides(self) -> tuple[np.ndarray, np.ndarray]:
        inv = self._edge_index[1]
        ne = len(self.edges)
        face_of = np.repeat(np.arange(self.n_faces), 4)
        side_of = np.tile(np.arange(4), self.n_faces)
        order = np.argsort(inv, kind="stable")
        inv_sorted = inv[order]
        first = np.ones(len(order), bool)
        first[1:] = inv_sorted[1:] != inv_sorted[:-1]
        ef = np.full((ne, 2), -1, np.int64)
        es = np.full((ne, 2), -1, np.int64)
        slot = np.where(first, 0, 1)
        ef[inv_sorted, slot] = face_of[order]
        es[inv_sorted, slot] = side_of[order]
        return _readonly(ef), _readonly(es)

    @cached_property
    def face_neighbors(self) -> np.ndarray:
        """``(f, 4) int``: the face across side ``j``, ``-1`` on the boundary."""
        return self._neighbors[0]

    @cached_property
    def neighbor_sides(self) -> np.ndarray:
        """``(f, 4) int``: which side of ``face_neighbors[f, j]`` is the shared edge."""
        return self._neighbors[1]

    @cached_property
    def _neighbors(self) -> tuple[np.ndarray, np.ndarray]:
        fe = self.face_edges
        ef, es = self.edge_faces, self.edge_sides
        f_idx = np.arange(self.n_faces)[:, None]
        other = np.where(ef[fe, 0] == f_idx, 1, 0)
        nb = np.take_along_axis(ef[fe], other[..., None], axis=2)[..., 0]
        ns = np.take_along_axis(es[fe], other[..., None], axis=2)[..., 0]
        return _readonly(nb), _readonly(ns)

    @cached_property
    def boundary_edge_mask(self) -> np.ndarray:
        """``(e,) bool``: edges with one face."""
        return _readonly(self.edge_faces[:, 1] < 0)

    @cached_property
    def boundary_vertex_mask(self) -> np.ndarray:
        """``(n,) bool``: vertices on a boundary edge."""
        m = np.zeros(self.n_vertices, bool)
        m[self.edges[self.boundary_edge_mask].reshape(-1)] = True
        return _readonly(m)

    @cached_property
    def valence(self) -> np.ndarray:
        """``(n,) int``: number of edges at each vertex."""
        return _readonly(np.bincount(self.edges.reshape(-1), minlength=self.n_vertices))

    @cached_property
    def boundary_loops(self) -> tuple[np.ndarray, ...]:
        """Closed boundary loops as vertex ids in order (the shell's inside on the left).

        Each loop follows the boundary half-edges of the faces, so the
        loop runs counter-clockwise around the shell seen from outside.
        """
        a, b = self._half_edges
        inv = self._edge_index[1]
        on_boundary = self.boundary_edge_mask[inv]
        nxt = {int(s): int(t) for s, t in zip(a[on_boundary], b[on_boundary], strict=True)}
        loops = []
        seen: set[int] = set()
        for start in sorted(nxt):
            if start in seen:
                continue
            loop = [start]
            seen.add(start)
            cur = nxt[start]
            while cur != start:
                loop.append(cur)
                seen.add(cur)
                cur = nxt[cur]
            loops.append(_readonly(np.array(loop, np.int64)))
        return tuple(loops)

    @cached_property
    def boundary_chains(self) -> tuple[BoundaryChain, ...]:
        """The boundary cut into maximal runs of supported or of free edges.

        An edge is *supported* when both its ends are supports (SPEC section
        2).  A loop of one kind only is one closed chain.
        """
        chains: list[BoundaryChain] = []
        sup = self.tags == VertexTag.SUPPORT
        for loop in self.boundary_loops:
            kinds = sup[loop] & sup[np.roll(loop, -1)]  # kind of edge loop[i] -> loop[i+1]
            if np.all(kinds == kinds[0]):
                chains.append(
                    BoundaryChain(_readonly(np.append(loop, loop[0])), bool(kinds[0]), True)
                )
                continue
            # rotate so a run starts at index 0
            start = int(np.flatnonzero(kinds != np.roll(kinds, 1))[0])
            loop = np.roll(loop, -start)
            kinds = np.roll(kinds, -start)
            run_start = 0
            n = len(loop)
            for i in range(1, n + 1):
                if i == n or kinds[i] != kinds[run_start]:
                    ids = np.append(loop[run_start:i], loop[i % n])
                    chains.append(BoundaryChain(_readonly(ids), bool(kinds[run_start]), False))
                    run_start = i
        return tuple(chains)

    # --------------------------------------------------------------- geometry
    def mean_edge_length(self) -> float:
        e = self.edges
        return float(np.linalg.norm(self.vertices[e[:, 0]] - self.vertices[e[:, 1]], axis=1).mean())

    def span(self) -> float:
        """Largest extent of the bounding box, metres."""
        v = self.vertices
        return float(np.max(v.max(axis=0) - v.min(axis=0)))

    def face_points(self) -> np.ndarray:
        """``(f, 4, 3)``: the vertices of every face."""
        return self.vertices[self.faces]

    def tag_counts(self) -> dict[str, int]:
        return {t.name.lower(): int(np.sum(self.tags == t)) for t in VertexTag}


_TOPOLOGY_CACHE = (
    "_half_edges",
    "_edge_index",
    "edges",
    "face_edges",
    "_edge_faces_sides",
    "edge_faces",
    "edge_sides",
    "_neighbors",
    "face_neighbors",
    "neighbor_sides",
    "boundary_edge_mask",
    "boundary_vertex_mask",
    "valence",
    "boundary_loops",
)


@dataclass(frozen=True)
class BoundaryChain:
    """A run of boundary edges of one kind.

    ``vertex_ids`` lists the chain's vertices in order; a closed chain
    repeats its first vertex at the end.
    """

    vertex_ids: np.ndarray
    supported: bool
    closed: bool


# ---------------------------------------------------------------- validation
def validate_mesh(vertices: np.ndarray, faces: np.ndarray) -> None:
    """Raise :class:`InputError` naming the faces/vertices of the first problem found.

    Checks (SPEC section 10): finite coordinates; indices in range; no
    repeated vertex in a face; no zero-area face; no duplicate faces; every
    vertex used; edges shared by at most two faces; consistent orientation;
    manifold vertices (one fan of faces each); one connected piece.
    """
    n = len(vertices)
    if len(faces) == 0:
        raise InputError("the mesh has no faces")
    bad = np.flatnonzero(~np.all(np.isfinite(vertices), axis=1))
    if bad.size:
        raise InputError(f"vertices {format_ids(bad)} have NaN or infinite coordinates")
    bad = np.flatnonzero(np.any((faces < 0) | (faces >= n), axis=1))
    if bad.size:
        raise InputError(
            f"faces {format_ids(bad)} refer to vertices that do not exist (mesh has {n} vertices)"
        )
    s = np.sort(faces, axis=1)
    bad = np.flatnonzero(np.any(s[:, 1:] == s[:, :-1], axis=1))
    if bad.size:
        raise InputError(f"faces {format_ids(bad)} are degenerate: a vertex repeats in the face")
    p = vertices[faces]
    area_vec = 0.5 * np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    area = np.linalg.norm(area_vec, axis=1)
    diag = np.maximum(
        np.linalg.norm(p[:, 2] - p[:, 0], axis=1), np.linalg.norm(p[:, 3] - p[:, 1], axis=1)
    )
    bad = np.flatnonzero(area <= 1e-9 * np.maximum(diag, 1e-300) ** 2)
    if bad.size:
        raise InputError(f"faces {format_ids(bad)} are degenerate: zero area")
    _, first, counts = np.unique(s, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup_keys = s[first[counts > 1]]
        bad = np.flatnonzero((s[:, None, :] == dup_keys[None]).all(axis=2).any(axis=1))
        raise InputError(f"faces {format_ids(bad)} are duplicates (same four vertices)")
    used = np.zeros(n, bool)
    used[faces.reshape(-1)] = True
    bad = np.flatnonzero(~used)
    if bad.size:
        raise InputError(f"vertices {format_ids(bad)} are not used by any face")
    a = faces.reshape(-1)
    b = np.roll(faces, -1, axis=1).reshape(-1)
    face_of = np.repeat(np.arange(len(faces)), 4)
    key = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    over = np.flatnonzero(counts > 2)
    if over.size:
        bad = np.unique(face_of[np.isin(inv, over)])
        e = key[np.isin(inv, over)][0]
        raise InputError(
            f"non-manifold edges: edge ({e[0]}, {e[1]}) and others are shared by more than two "
            f"faces (faces {format_ids(bad)})"
        )
    directed = np.stack([a, b], axis=1)
    _, dcounts = np.unique(directed, axis=0, return_counts=True)
    if np.any(dcounts > 1):
        _, dinv, dcounts = np.unique(directed, axis=0, return_inverse=True, return_counts=True)
        bad = np.unique(face_of[dcounts[dinv.reshape(-1)] > 1])
        raise InputError(
            f"faces {format_ids(bad)} cannot be oriented consistently with their neighbours "
            "(an edge is traversed in the same direction by two faces)"
        )
    # manifold vertices: around each vertex the faces form one fan
    _check_vertex_fans(faces, n)
    # connectivity through shared edges
    pair = np.flatnonzero(counts == 2)
    order = np.argsort(inv, kind="stable")
    inv_sorted = inv[order]
    starts = np.searchsorted(inv_sorted, pair)
    f0 = face_of[order[starts]]
    f1 = face_of[order[starts + 1]]
    nf = len(faces)
    adj = sp.coo_matrix((np.ones(len(f0)), (f0, f1)), shape=(nf, nf))
    ncomp, labels = connected_components(adj, directed=False)
    if ncomp > 1:
        sizes = np.bincount(labels)
        main = int(np.argmax(sizes))
        bad = np.flatnonzero(labels != main)
        raise InputError(
            f"the mesh has {ncomp} disconnected pieces (face counts {sorted(sizes.tolist(), reverse=True)}); "
            f"faces {format_ids(bad)} are not connected to the largest piece"
        )


def _check_vertex_fans(faces: np.ndarray, n: int) -> None:
    """Each vertex's faces must be connected through edges at that vertex."""
    nf = len(faces)
    # corner c of face f is vertex faces[f, c]; corners (f, c) and (g, d) at the
    # same vertex are linked when the faces share an edge through that vertex.
    prev_v = np.roll(faces, 1, axis=1)
    next_v = np.roll(faces, -1, axis=1)
    corner = np.arange(nf * 4)
    vert = faces.reshape(-1)
    # Corner (f, c) at vertex v leaves along v -> next.  The face across that
    # edge runs next -> v, so its corner at v has previous vertex == next.
    out_key = vert * n + next_v.reshape(-1)
    in_key_rev = vert * n + prev_v.reshape(-1)
    order = np.argsort(in_key_rev)
    pos = np.searchsorted(in_key_rev[order], out_key)
    pos = np.clip(pos, 0, len(order) - 1)
    match = in_key_rev[order[pos]] == out_key
    a = corner[match]
    b = order[pos[match]]
    g = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(nf * 4, nf * 4))
    _, lab = connected_components(g, directed=False)
    fans_per_vertex = np.zeros(n, np.int64)
    # number of distinct fan labels per vertex
    pairs = np.unique(np.stack([vert, lab], axis=1), axis=0)
    np.add.at(fans_per_vertex, pairs[:, 0], 1)
    bad = np.flatnonzero(fans_per_vertex > 1)
    if bad.size:
        raise InputError(
            f"non-manifold vertices {format_ids(bad)}: faces meet there only at the vertex "
            "(split the mesh or join the fans)"
        )


def tags_from_supports(mesh: QuadMesh, support: np.ndarray) -> np.ndarray:
    """Tags: ``support`` where given, ``boundary`` on other boundary vertices, else ``interior``."""
    t = np.where(mesh.boundary_vertex_mask, VertexTag.BOUNDARY, VertexTag.INTERIOR)
    t[support] = VertexTag.SUPPORT
    return t.astype(np.int8)


def signed_plan_areas(mesh_or_points) -> np.ndarray:
    """``(f,)`` signed area of each face projected on the xy plane (> 0: counter-clockwise)."""
    p = mesh_or_points.face_points() if isinstance(mesh_or_points, QuadMesh) else mesh_or_points
    x, y = p[..., 0], p[..., 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)


def orient_plan(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces of a plan, reordered counter-clockwise seen from +z (SPEC section 2).

    A plan whose faces are all clockwise (as some tools write them) is
    reversed; a plan with faces of both orientations is folded and rejected.
    Returns a new ``(f, 4)`` array.
    """
    p = vertices[faces]
    area = signed_plan_areas(p)
    scale = np.max(np.abs(area)) if area.size else 1.0
    flat = np.flatnonzero(np.abs(area) <= 1e-12 * max(scale, 1e-300))
    if flat.size:
        raise InputError(f"faces {format_ids(flat)} have zero area in plan (seen from +z)")
    if np.all(area < 0):
        return faces[:, ::-1].copy()
    bad = np.flatnonzero(area < 0)
    if bad.size:
        raise InputError(
            f"faces {format_ids(bad)} are clockwise in plan while the others are "
            "counter-clockwise: the plan folds over itself there"
        )
    return np.array(faces, copy=True)
