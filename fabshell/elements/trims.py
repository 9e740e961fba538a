"""Corner trims: where elements that meet at a node only would interpenetrate,
their vertical edges there are cut back.

Around a vertex of a mesh that is not torsion-free the side planes of the
elements there do not meet in one line, so the top corners of two elements
diagonal to each other can cross (c2-48: 24 mm; the corners of neighbours
differ by up to 80 mm at the top while their bottoms meet).  No setback of
whole side faces mends it without opening the joints along them
(docs/experiments.md); a chamfer at the corner does, as a mason would cut it.

A **trim** of ``d`` metres at corner ``j`` cuts the element by the plane
through the points ``d`` along both edges from the corner, parallel to the
element's vertical edge ``j`` (from bottom corner ``j`` to top corner ``j``).
Top and bottom edges of a side face are parallel (both lie in the side
plane and in two parallel planes), so the cut meets the bottom and the top
edges at the same distance ``d``: the chamfer is a parallelogram, and the
element stays a prism whose top and bottom are polygons of 4 + (trimmed
corners) vertices.  The trims are per mold corner (each mold vertex slot),
shared by every member, so the members stay congruent to their mold.  The
same cut parts neighbours where one's corner runs into a dart's notch
(:func:`overlap_cuts`); a reflex corner itself is never cut.

Trimmed solids are kept as 16 points per element (:func:`trimmed_points`):
for each corner ``j`` the point ``a_j`` on the edge towards ``j - 1`` and
``b_j`` on the edge towards ``j + 1``, bottom ring 0-7 then top ring 8-15
(``a_j = b_j`` = the corner where it is not trimmed), with the ten faces
:data:`TRIMMED_FACES` (bottom, top, four sides, four chamfers; a chamfer of
an untrimmed corner has no area).
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import cross

# Faces of a trimmed element, outward, as indices into its 16 points (bottom ring
# 0-7 counter-clockwise about the outward normal, so the bottom is reversed; top
# ring 8-15): bottom, top, side j (b_j, a_j+1 at the bottom, then at the top), chamfer
# j (a_j, b_j).  A hexahedron's face j of HEXA_FACES is face j here.
TRIMMED_FACES: tuple[np.ndarray, ...] = (
    np.arange(7, -1, -1),
    np.arange(8, 16),
    *(np.array([2 * j + 1, (2 * j + 2) % 8, 8 + (2 * j + 2) % 8, 8 + 2 * j + 1]) for j in range(4)),
    *(np.array([2 * j, 2 * j + 1, 8 + 2 * j + 1, 8 + 2 * j]) for j in range(4)),
)

# A chamfer is only cut at a corner whose edges turn by more than this (sin of
# the angle between the edges' directions): at a corner of almost 180 degrees it
# would cut almost nothing, and the corner would not be found again from the cut
TRIM_MIN_SIN = 0.1
# the largest trim, as a fraction of the shortest edge at the corner (top or bottom)
TRIM_MAX_FRACTION = 0.25


def edge_directions(V: np.ndarray) -> np.ndarray:
    """``(N, 4, 3)`` unit directions of bottom edge ``j -> j + 1`` of elements ``V (N, 8, 3)``
    (the top edge ``j`` is parallel to it)."""
    b = V[:, :4]
    t = np.roll(b, -1, axis=1) - b
    return t / np.linalg.norm(t, axis=2, keepdims=True)


def trimmed_points(V: np.ndarray, trims_m: np.ndarray) -> np.ndarray:
    """``(N, 16, 3)``: the points of elements ``V (N, 8, 3)`` with their corners
    trimmed by ``trims_m (N, 4)`` metres (0: not trimmed).

    ``a_j = c_j - d_j t_{j-1}``, ``b_j = c_j + d_j t_j`` at the bottom corner
    ``c_j`` and likewise at the top, ``t_j`` the direction of edge ``j``.
    """
    V = np.asarray(V, float)
    d = np.asarray(trims_m, float)[..., None]
    t = edge_directions(V)
    t_prev = np.roll(t, 1, axis=1)
    rings = []
    for level in (V[:, :4], V[:, 4:]):
        a = level - d * t_prev
        b = level + d * t
        rings.append(np.stack([a, b], axis=2).reshape(len(V), 8, 3))
    return np.concatenate(rings, axis=1)


def trimmed_volumes(P: np.ndarray) -> np.ndarray:
    """``(N,)`` volumes of trimmed elements ``P (N, 16, 3)``, m^3: the divergence
    theorem over :data:`TRIMMED_FACES`, each face fanned into triangles from its
    first point (exact for planar faces; a face without area adds nothing)."""
    total = np.zeros(len(P))
    for f in TRIMMED_FACES:
        F = P[:, f]
        a = F[:, :1]
        total += np.einsum(
            "nti,nti->n", np.broadcast_to(a, F[:, 1:-1].shape), cross(F[:, 1:-1], F[:, 2:])
        )
    return total / 6.0


def polyhedron(P: np.ndarray, tol_m: float = 1e-9) -> tuple[np.ndarray, list[np.ndarray]]:
    """One trimmed element ``P (16, 3)`` as a polyhedron: its distinct points ``(m, 3)``
    and its faces, each an index array into them (a point repeated in a row once,
    faces of fewer than 3 points left out).  An untrimmed element is its 8
    corners and the six faces of ``HEXA_FACES``."""
    P = np.asarray(P, float)
    same_as_b = np.linalg.norm(P[0::2] - P[1::2], axis=1) <= tol_m  # a_j == b_j
    keep = np.ones(16, bool)
    keep[0::2] = ~same_as_b  # an untrimmed corner is its b point
    index = np.cumsum(keep) - 1
    of = np.arange(16)
    of[0::2] = np.where(same_as_b, of[1::2], of[0::2])
    faces = []
    for f in TRIMMED_FACES:
        ids = index[of[f]]
        ids = ids[np.concatenate([[True], ids[1:] != ids[:-1]])]
        if len(ids) > 1 and ids[0] == ids[-1]:
            ids = ids[:-1]
        if len(ids) >= 3:
            faces.append(ids)
    return P[keep], faces


def nominal_corners(P: np.ndarray) -> np.ndarray:
    """``(N, 8, 3)``: the corners of the untrimmed elements, found again from trimmed
    points ``P (N, 16, 3)``: corner ``j`` where the lines of its two edges meet,
    the edge ``j - 1`` through ``b_{j-1}``, ``a_j`` and the edge ``j`` through
    ``b_j``, ``a_{j+1}`` (the closest point of the two lines; ``b_j`` itself where
    the corner is not trimmed)."""
    P = np.asarray(P, float)
    out = []
    for ring in (P[:, :8], P[:, 8:]):
        a, b = ring[:, 0::2], ring[:, 1::2]  # (N, 4, 3)
        p, u = a, a - np.roll(b, 1, axis=1)  # edge j - 1, pointing into corner j
        q, w = b, np.roll(a, -1, axis=1) - b  # edge j, pointing away from it
        # closest points p + s u, q + r w: the normal equations of the two lines
        uu, ww, uw = (np.einsum("nji,nji->nj", x, y) for x, y in ((u, u), (w, w), (u, w)))
        pq = q - p
        det = uu * ww - uw**2
        s = (
            np.einsum("nji,nji->nj", pq, u) * ww - np.einsum("nji,nji->nj", pq, w) * uw
        ) / np.where(det > 0, det, 1.0)
        r = (
            np.einsum("nji,nji->nj", pq, u) * uw - np.einsum("nji,nji->nj", pq, w) * uu
        ) / np.where(det > 0, det, 1.0)
        meet = 0.5 * (p + s[..., None] * u + q + r[..., None] * w)
        trimmed = np.linalg.norm(a - b, axis=2) > 1e-9
        out.append(np.where(trimmed[..., None], meet, b))
    return np.concatenate(out, axis=1)


def trimmed_side_faces(P: np.ndarray) -> np.ndarray:
    """``(N, 4, 4, 3)``: side j of trimmed elements ``P (N, 16, 3)``, the quad
    ``b_j, a_{j+1}`` at the bottom then at the top (as ``joints.side_faces``)."""
    return np.stack([P[:, f] for f in TRIMMED_FACES[2:6]], axis=1)


def trim_caps(V: np.ndarray) -> np.ndarray:
    """``(N, 4)``: the largest trim at each corner of elements ``V (N, 8, 3)``, m:
    :data:`TRIM_MAX_FRACTION` of the shortest of its two edges (top or bottom),
    and 0 where the edges are almost in line (:data:`TRIM_MIN_SIN`) or the corner is
    a dart's reflex one (a cut there would not be a plane cut of the element)."""
    from .joints import reflex_corners

    lengths = np.minimum(
        np.linalg.norm(np.roll(V[:, :4], -1, axis=1) - V[:, :4], axis=2),
        np.linalg.norm(np.roll(V[:, 4:], -1, axis=1) - V[:, 4:], axis=2),
    )  # (N, 4) edge j
    shortest = np.minimum(lengths, np.roll(lengths, 1, axis=1))  # at corner j
    t = edge_directions(V)
    sin = np.linalg.norm(cross(np.roll(t, 1, axis=1), t), axis=2)
    reflex = reflex_corners(V)
    at_reflex = np.arange(4)[None] == reflex[:, None]
    return np.where((sin >= TRIM_MIN_SIN) & ~at_reflex, TRIM_MAX_FRACTION * shortest, 0.0)


def node_trims(
    V: np.ndarray,
    pairs: np.ndarray,
    cuts: np.ndarray,
    corner_slot: np.ndarray,
    labels: np.ndarray,
    k: int,
    tol_m: float,
    iterations: int = 40,
) -> np.ndarray:
    """``(k, 4)``: the trim of every mold corner slot, m, so that no two elements of
    ``pairs (p, 2)`` interpenetrate deeper than ``tol_m``, where trims of their
    corners ``cuts (p, 2, 4) bool`` within :func:`trim_caps` can do it.

    Each overlapping pair gets the smallest trim ``d`` that, cut at its corners
    of ``cuts``, separates its two elements (bisection on the separating-axis
    depth, :func:`body_depths_trimmed`); a mold slot's trim is the largest of its
    members' pairs.  Trimming more only takes material away, so no pair
    overlaps more for the trims of other pairs.  ``corner_slot (N, 4)``: the mold
    vertex slot of each element corner; ``labels (N,)``: each element's mold.
    """
    slots = np.zeros(4 * k)
    pairs, cuts, _, over, cap, depth_at = _overlapping(V, pairs, cuts, tol_m)
    if not over.size:
        return slots.reshape(k, 4)
    a, b = pairs[over, 0], pairs[over, 1]
    lo, hi = np.zeros(len(over)), cap.copy()
    # the target: a little inside the tolerance, so that the slot trims (at least
    # this) leave every pair within it after round-off
    target = 0.5 * tol_m
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = depth_at(mid) <= target
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    need = hi  # at the cap where even the largest trim does not separate them
    for side, el in ((0, a), (1, b)):
        rows, corner = np.nonzero(cuts[over][:, side])
        np.maximum.at(slots, labels[el[rows]] * 4 + corner_slot[el[rows], corner], need[rows])
    return slots.reshape(k, 4)


def _cuttable(V: np.ndarray, pairs, cuts):
    """``(pairs (p, 2), cuts (p, 2, 4), caps (N, 4))``: the corners of ``cuts`` a trim
    may cut (a corner that cannot be trimmed, :func:`trim_caps` 0, is not)."""
    pairs = np.asarray(pairs).reshape(-1, 2)
    caps = trim_caps(V)
    return pairs, np.asarray(cuts, bool).reshape(-1, 2, 4) & (caps[pairs] > 0), caps


def _overlapping(V: np.ndarray, pairs, cuts, tol_m: float):
    """The pairs of ``pairs`` that overlap deeper than ``tol_m`` untrimmed:
    ``(pairs (p, 2), cuts (p, 2, 4) where a trim may cut, depths (p,), the overlapping
    pairs with a corner to cut (q,), their largest uniform trim (q,), depth_at)``;
    ``depth_at(d (q,))`` their depths with trim ``d`` at each of their cut corners."""
    pairs, cuts, caps = _cuttable(V, pairs, cuts)
    zero = np.zeros((len(V), 4))
    depth = body_depths_trimmed(V, zero, pairs[:, 0], pairs[:, 1]) if len(pairs) else np.zeros(0)
    over = np.flatnonzero((depth > tol_m) & cuts.any(axis=(1, 2)))
    cut = cuts[over].astype(float)  # (q, 2, 4)
    cap = np.where(cuts[over], caps[pairs[over]], np.inf).min(axis=(1, 2))
    Vq = np.concatenate([V[pairs[over, 0]], V[pairs[over, 1]]])
    q = np.arange(len(over))

    def depth_at(d):
        T = np.concatenate([d[:, None] * cut[:, 0], d[:, None] * cut[:, 1]])
        return body_depths_trimmed(Vq, T, q, len(q) + q)

    return pairs, cuts, depth, over, cap, depth_at


def depths_most_trimmed(
    V: np.ndarray,
    pairs,
    cuts,
    corner_slot: np.ndarray,
    labels: np.ndarray,
    k: int,
    check=None,
) -> np.ndarray:
    """``(m,)``: how deep the pairs ``check`` (indices into ``pairs (p, 2)``; default
    all) of elements ``V (N, 8, 3)`` interpenetrate (m; <= 0 apart) with every
    mold corner slot trimmed as far as any pair of ``pairs`` could ask of it
    (each pair's cap, :func:`trim_caps`, at each corner of ``cuts`` it may cut):
    :func:`node_trims` never trims more, so a pair deeper than the overlap
    tolerance here overlaps in the package whatever it trims (``joints_overlap``
    fails).  ``corner_slot``, ``labels``, ``k``: as for :func:`node_trims`."""
    pairs, cuts, caps = _cuttable(V, pairs, cuts)
    check = np.arange(len(pairs)) if check is None else np.asarray(check, np.int64)
    if not check.size:
        return np.zeros(0)
    cap = np.where(cuts, caps[pairs], np.inf).min(axis=(1, 2))
    slots = np.zeros(4 * k)
    for side in (0, 1):
        rows, corner = np.nonzero(cuts[:, side])
        el = pairs[rows, side]
        np.maximum.at(slots, labels[el] * 4 + corner_slot[el, corner], cap[rows])
    most = element_trims(slots.reshape(k, 4), corner_slot, labels)
    return body_depths_trimmed(V, most, pairs[check, 0], pairs[check, 1])


def overlap_cuts(V: np.ndarray, corner_pairs: np.ndarray, contacts: np.ndarray):
    """The pairs :func:`node_trims` parts and the corners it may cut: ``(pairs (p, 2),
    cuts (p, 2, 4))``.

    Elements that meet at a vertex only (``corner_pairs (c, 4)``: ``a, corner a,
    b, corner b``) at their corners there; neighbours (``contacts (n, 4)``: ``a,
    side a, b, side b``) where one is a dart whose reflex corner is at an end of
    their common edge: the other's corner there, which its neighbours' side
    planes let run into the dart's notch (c1-912: 16 such contacts, 16 mm deep).
    """
    from .joints import reflex_corners

    cp = np.asarray(corner_pairs).reshape(-1, 4)
    ct = np.asarray(contacts).reshape(-1, 4)
    reflex = reflex_corners(V)
    node_cuts = np.zeros((len(cp), 2, 4), bool)
    node_cuts[np.arange(len(cp)), 0, cp[:, 1]] = True
    node_cuts[np.arange(len(cp)), 1, cp[:, 3]] = True
    a, sa, b, sb = ct.T
    # a's corner sa is b's corner sb + 1, a's corner sa + 1 is b's corner sb
    ends = [(sa, (sb + 1) % 4), ((sa + 1) % 4, sb)]
    edge_cuts = np.zeros((len(ct), 2, 4), bool)
    rows = np.arange(len(ct))
    for ca, cb in ends:
        edge_cuts[rows, 1, cb] |= (reflex[a] == ca) & (reflex[b] != cb)
        edge_cuts[rows, 0, ca] |= (reflex[b] == cb) & (reflex[a] != ca)
    keep = edge_cuts.any(axis=(1, 2))
    pairs = np.concatenate([cp[:, [0, 2]], ct[keep][:, [0, 2]]])
    return pairs, np.concatenate([node_cuts, edge_cuts[keep]])


def element_trims(
    slot_trims: np.ndarray, corner_slot: np.ndarray, labels: np.ndarray
) -> np.ndarray:
    """``(N, 4)``: each element corner's trim from its mold slot's ``slot_trims (k, 4)``."""
    return np.take_along_axis(np.asarray(slot_trims)[labels], corner_slot, axis=1)


def _dart_piece_rings() -> np.ndarray:
    """``(4, 2, 5)``: for a dart whose reflex corner is ``r``, the bottom-ring indices
    of its two convex pieces, cut along the diagonal from the reflex corner to the
    opposite corner's nearer cut point: ``b_r ... b_o`` (5 points) and
    ``b_o ... a_r`` (4, the last repeated; ``a_r = b_r``, a reflex corner is never
    trimmed).  The diagonal from a dart's reflex corner lies inside it, so both
    pieces are convex and their union is the dart."""
    rings = np.empty((4, 2, 5), np.int64)
    for reflex in range(4):
        r, o = 2 * reflex, 2 * ((reflex + 2) % 4)
        rings[reflex, 0] = np.arange(r + 1, r + 6) % 8
        rings[reflex, 1] = np.r_[np.arange(o + 1, o + 5), o + 4] % 8
    return rings


_DART_PIECE_RINGS = _dart_piece_rings()


def _pieces(P: np.ndarray, reflex: int) -> list[np.ndarray]:
    """A trimmed element ``P (16, 3)`` as convex pieces: itself when convex
    (``reflex`` -1), else its two pieces (:data:`_DART_PIECE_RINGS`), 10 points each,
    bottom ring then top ring."""
    if reflex < 0:
        return [P]
    return [P[np.r_[ring, ring + 8]] for ring in _DART_PIECE_RINGS[reflex]]


def _piece_features() -> dict[int, tuple[list[np.ndarray], np.ndarray, np.ndarray]]:
    """For a piece of ``p`` points (16: a convex trimmed element; 10: a dart's piece,
    :func:`_pieces`), indices into its points: ``(planar faces, triangles (t, 3),
    segments (e, 2))``, a superset of its hull's faces and edge directions.

    Every face of a trimmed element is planar (its bottom is a best-fit plane,
    its top parallel, its sides and chamfers planes), and each top edge is
    parallel to the bottom edge below it, so a convex element needs its ten faces
    and twelve edges.  A dart's piece adds the cut
    along its diagonal, between two vertical lines that are in general skew:
    that face is given by the four triangles of both its splits, its top edge
    and both its diagonals, whichever way the hull would triangulate it."""
    ring8 = np.arange(8)
    convex = (
        [np.asarray(f) for f in TRIMMED_FACES],
        np.zeros((0, 3), np.int64),
        np.r_[np.c_[ring8, (ring8 + 1) % 8], np.c_[ring8[::2], ring8[::2] + 8]],
    )
    i = np.arange(4)
    b, c, d, e = 4, 0, 5, 9  # the cut: bottom b_o -> b_r (or a_r -> b_o), then its top
    piece = (
        [np.arange(5), np.arange(5, 10)] + [np.array([j, j + 1, j + 6, j + 5]) for j in i],
        np.array([[b, c, d], [b, d, e], [b, c, e], [c, d, e]]),
        np.r_[
            np.c_[i, i + 1], [[b, c], [e, d], [b, d], [c, e]], np.c_[np.arange(5), np.arange(5) + 5]
        ],
    )
    return {16: convex, 10: piece}


_PIECE_FEATURES = _piece_features()


def _hull_depths(A: np.ndarray, B: np.ndarray, chunk: int = 256) -> np.ndarray:
    """``(m,)``: the separating-axis depth of convex pieces ``A (m, p, 3)``,
    ``B (m, p', 3)`` (p, p' in 16, 10; :func:`_piece_features`): the normals of
    their faces and the cross products of their edges."""
    from .joints import _axis_overlap

    out = np.empty(len(A))
    for s in range(0, len(A), chunk):
        a, b = A[s : s + chunk], B[s : s + chunk]
        axes, edges = [], []
        for P in (a, b):
            faces, tris, segs = _PIECE_FEATURES[P.shape[1]]
            for f in faces:  # Newell's normal of a planar polygon
                F = P[:, f]
                axes.append(cross(F, np.roll(F, -1, axis=1)).sum(axis=1)[:, None])
            T = P[:, tris]
            axes.append(cross(T[:, :, 1] - T[:, :, 0], T[:, :, 2] - T[:, :, 0]))
            edges.append(P[:, segs[:, 1]] - P[:, segs[:, 0]])
        axes.append(cross(edges[0][:, :, None], edges[1][:, None]).reshape(len(a), -1, 3))
        out[s : s + chunk] = _axis_overlap(np.concatenate(axes, axis=1), a, b)
    return out


def _piece_depths(P: np.ndarray, reflex: np.ndarray, ia: np.ndarray, ib: np.ndarray):
    """``(m,)``: the depths of pairs ``ia, ib`` of trimmed elements ``P (N, 16, 3)``
    (``reflex (N,)`` each one's reflex corner, -1 none): piece by piece
    (:func:`_pieces`), the deepest two pieces' depth; a convex element is one piece."""

    def pieces(el) -> list[np.ndarray]:
        """Each element's pieces, ``(m, 10 or 16, 3)`` each: one if none is a dart."""
        r = reflex[el]
        if (r < 0).all():
            return [P[el]]
        ring = _DART_PIECE_RINGS[r]  # (m, 2, 5)
        idx = np.concatenate([ring, ring + 8], axis=2)
        return [np.take_along_axis(P[el], idx[:, i, :, None], axis=1) for i in (0, 1)]

    out = np.full(len(ia), -np.inf)
    dart_a, dart_b = reflex[ia] >= 0, reflex[ib] >= 0
    for a_dart in (False, True):
        for b_dart in (False, True):
            rows = np.flatnonzero((dart_a == a_dart) & (dart_b == b_dart))
            if not rows.size:
                continue
            for A in pieces(ia[rows]):
                for B in pieces(ib[rows]):
                    out[rows] = np.maximum(out[rows], _hull_depths(A, B))
    return out


def body_depths_trimmed(V: np.ndarray, trims_m: np.ndarray, ia, ib) -> np.ndarray:
    """``(m,)``: how deep elements ``V[ia]``, ``V[ib]`` interpenetrate with their corner
    trims ``trims_m (N, 4)`` (m; <= 0: apart), by the separating-axis test of the
    trimmed prisms; a pair with a dart piece by piece (:func:`_piece_depths`), the
    deepest pieces' depth."""
    from .joints import reflex_corners

    ia, ib = np.asarray(ia, np.int64), np.asarray(ib, np.int64)
    return _piece_depths(trimmed_points(V, trims_m), reflex_corners(V), ia, ib)


def solid_faces(V: np.ndarray, trims_m=None) -> tuple[np.ndarray, list[np.ndarray]]:
    """One element ``V (8, 3)`` with its corner trims ``trims_m (4,)`` m (None or
    zeros: none) as its points and outward faces (index arrays): the 8 corners
    and ``HEXA_FACES`` when untrimmed, else :func:`polyhedron`."""
    from .figures import HEXA_FACES

    V = np.asarray(V, float)
    if trims_m is None or not np.any(np.asarray(trims_m) > 0):
        return V, list(HEXA_FACES)
    return polyhedron(trimmed_points(V[None], np.asarray(trims_m, float)[None])[0])


def solid_volumes(V: np.ndarray, trims_m=None) -> np.ndarray:
    """``(N,)`` volumes of elements ``V (N, 8, 3)`` with their trims ``(N, 4)`` m, m^3."""
    from .figures import volumes

    if trims_m is None:
        return volumes(V)
    return trimmed_volumes(trimmed_points(V, trims_m))


def element_trims_m(element: dict) -> np.ndarray | None:
    """A manifest element's corner trims ``(4,)`` m (``trims_mm``), None when it has none
    (a package written before trims, or an element not trimmed)."""
    t = element.get("trims_mm")
    return None if not t or not any(v > 0 for v in t) else np.asarray(t, float) * 1e-3


def mold_trims_m(cluster: dict) -> np.ndarray | None:
    """A manifest mold's corner trims ``(4,)`` m per mold vertex slot (``corner_trims_mm``)."""
    return element_trims_m({"trims_mm": cluster.get("corner_trims_mm")})


def bottom_area(V: np.ndarray, trims_m=None) -> float:
    """The area of an element's ``V (8, 3)`` bottom face with its corners trimmed, m^2."""
    T = np.zeros((1, 4)) if trims_m is None else np.asarray(trims_m, float)[None]
    B = trimmed_points(np.asarray(V, float)[None], T)[0, :8]
    return float(0.5 * np.linalg.norm(cross(B, np.roll(B, -1, axis=0)).sum(axis=0)))


def element_volume_m3(element: dict) -> float:
    """A manifest element's volume (its 8 corners, its corners trimmed), m^3."""
    V = np.vstack([element["bottom"], element["top"]])[None]
    t = element_trims_m(element)
    return float(solid_volumes(V, None if t is None else t[None])[0])
