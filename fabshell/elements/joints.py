"""Joints between neighbouring elements, measured on their side faces.

For a contact (element a's side face A against element b's side face B), in
the plane of A:

* the **bearing region**: B projected onto A's plane, clipped by A (two
  planar convex quads, so a convex polygon of at most 8 vertices);
* the **gap** at a point p of that region: the distance from p along A's
  outward normal ``n_A`` to B's plane, ``t = (c_B - p) . n_B / (n_A . n_B)``;
  positive where the faces stand apart, negative where the solids overlap.
  It is linear over the region, so its smallest and largest values are at
  the region's vertices;
* the **bearing fractions**: the region's area over A's and over B's area.

The faces are given as vertex arrays, so the same code measures the NumPy
solids of a run and the faces OpenCascade reads back from a package
(:mod:`fabshell.io.inspection`), all contacts at once (vectorised clipping:
a few milliseconds for a thousand contacts), so that the search can keep
them as constraints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..core.geometry import cross


@dataclass(frozen=True)
class Joints:
    """Per contact ``(c,)``: ``gap_min_m``, ``gap_max_m`` (NaN where the faces do not
    face each other), ``bearing_a``, ``bearing_b`` (fractions of each face's area
    in the bearing region), ``bearing_area_m2``, ``depth_m`` (the bodies)."""

    gap_min_m: np.ndarray
    gap_max_m: np.ndarray
    bearing_a: np.ndarray
    bearing_b: np.ndarray
    bearing_area_m2: np.ndarray
    # (c,) how deep the two bodies interpenetrate (<= 0: apart; :func:`penetration_depths`)
    depth_m: np.ndarray | None = None
    # (p,) the same for the elements that meet at a vertex only (metrics.vertex_pairs)
    corner_depth_m: np.ndarray | None = None

    @property
    def bearing_min(self) -> np.ndarray:
        """``(c,)`` the smaller of the two faces' bearing fractions."""
        return np.minimum(self.bearing_a, self.bearing_b)

    def overlapping(self, tol_m: float) -> bool:
        """Whether any two elements overlap by more than ``tol_m``: a gap below
        ``-tol_m``, neighbours' bodies deeper than ``tol_m``, or two elements that
        meet at a node only (trimmed there) deeper than ``tol_m`` (the
        ``joints_overlap`` criterion of the package)."""
        has = ~np.isnan(self.gap_min_m)
        deep = self.depth_m is not None and bool(np.any(self.depth_m > tol_m))
        nodes = self.corner_depth_m is not None and bool(np.any(self.corner_depth_m > tol_m))
        return bool(has.any() and np.min(self.gap_min_m[has]) < -tol_m) or deep or nodes


def side_faces(V: np.ndarray) -> np.ndarray:
    """``(N, 4, 4, 3)``: side j of each element ``V (N, 8, 3)`` (bottom 0-3, top 4-7),
    the quad bottom j, bottom j+1, top j+1, top j."""
    j = np.arange(4)
    k = (j + 1) % 4
    return np.stack([V[:, j], V[:, k], V[:, 4 + k], V[:, 4 + j]], axis=2)


def _unit_normals(P: np.ndarray) -> np.ndarray:
    """``(c, 3)`` unit normals of planar polygons ``P (c, p, 3)`` (Newell), by winding."""
    n = cross(P, np.roll(P, -1, axis=1)).sum(axis=1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _areas2(Q: np.ndarray, count: np.ndarray | None = None) -> np.ndarray:
    """``(c,)`` signed areas of 2D polygons ``Q (c, p, 2)`` (counter-clockwise positive),
    each of its first ``count`` vertices (all without)."""
    idx = np.arange(Q.shape[1])
    if count is None:
        nxt = np.roll(Q, -1, axis=1)
        valid = np.ones(Q.shape[:2], bool)
    else:
        j = np.where(idx[None] + 1 < count[:, None], idx[None] + 1, 0)
        nxt = np.take_along_axis(Q, j[..., None], axis=1)
        valid = idx[None] < count[:, None]
    term = Q[..., 0] * nxt[..., 1] - Q[..., 1] * nxt[..., 0]
    return 0.5 * np.where(valid, term, 0.0).sum(axis=1)


_MAX_CLIPPED = 8  # a convex quad clipped by a convex quad has at most 8 vertices


def _clip_quads(subject: np.ndarray, clip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sutherland-Hodgman, vectorised: the 2D quads ``subject (c, 4, 2)`` inside the
    convex counter-clockwise quads ``clip (c, 4, 2)``: ``(vertices (c, 8, 2), count
    (c,))``, the first ``count`` vertices of each row in order."""
    c, m = len(subject), _MAX_CLIPPED
    pts = np.zeros((c, m, 2))
    pts[:, :4] = subject
    count = np.full(c, 4)
    idx = np.arange(m)[None]
    for i in range(4):
        a, b = clip[:, i], clip[:, (i + 1) % 4]
        edge = b - a
        side = edge[:, None, 0] * (pts[..., 1] - a[:, None, 1]) - edge[:, None, 1] * (
            pts[..., 0] - a[:, None, 0]
        )  # > 0: inside
        valid = idx < count[:, None]
        j = np.where(idx + 1 < count[:, None], idx + 1, 0)
        q = np.take_along_axis(pts, j[..., None], axis=1)
        sq = np.take_along_axis(side, j, axis=1)
        inside, inside_q = side >= 0, sq >= 0
        keep = valid & inside
        crosses = valid & (inside != inside_q)
        denom = np.where(crosses, side - sq, 1.0)
        hit = pts + (q - pts) * (side / denom)[..., None]
        cand = np.stack([pts, hit], axis=2).reshape(c, 2 * m, 2)
        mask = np.stack([keep, crosses], axis=2).reshape(c, 2 * m)
        order = np.argsort(~mask, axis=1, kind="stable")[:, :m]
        pts = np.take_along_axis(cand, order[..., None], axis=1)
        count = np.minimum(mask.sum(axis=1), m)
    return pts, count


def face_joints(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, ...]:
    """The joints between the planar faces ``A`` and ``B`` ``(c, 4, 3)``, each wound so
    that its normal points out of its own solid: ``(gap_min_m, gap_max_m, bearing
    area m^2, fraction of A, fraction of B)``, each ``(c,)``; the gaps are NaN
    where the faces do not face each other."""
    n_a, n_b = _unit_normals(A), _unit_normals(B)
    u = A[:, 1] - A[:, 0]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = cross(n_a, u)
    o = A.mean(axis=1)

    def plane2(P):
        d = P - o[:, None]
        return np.stack([np.einsum("cpk,ck->cp", d, u), np.einsum("cpk,ck->cp", d, w)], axis=2)

    A2, B2 = plane2(A), plane2(B)
    A2 = np.where((_areas2(A2) < 0)[:, None, None], A2[:, ::-1], A2)
    B2 = np.where((_areas2(B2) < 0)[:, None, None], B2[:, ::-1], B2)
    region, count = _clip_quads(B2, A2)
    area = np.where(count >= 3, np.abs(_areas2(region, count)), 0.0)
    area_a, area_b = np.abs(_areas2(A2)), np.abs(_areas2(B2))
    bears = area > 1e-12 * np.maximum(area_a, 1e-300)
    P = o[:, None] + region[..., :1] * u[:, None] + region[..., 1:] * w[:, None]
    cos = np.einsum("ck,ck->c", n_a, n_b)
    t = (
        np.einsum("cpk,ck->cp", B.mean(axis=1)[:, None] - P, n_b)
        / np.where(bears, cos, 1.0)[:, None]
    )
    valid = np.arange(_MAX_CLIPPED)[None] < count[:, None]
    gap_min = np.where(bears, np.where(valid, t, np.inf).min(axis=1), np.nan)
    gap_max = np.where(bears, np.where(valid, t, -np.inf).max(axis=1), np.nan)
    area = np.where(bears, area, 0.0)
    # B's fraction: the region and B are both foreshortened by n_a . n_b in A's plane,
    # so the ratio of their projections is the ratio on B itself
    return gap_min, gap_max, area, area / area_a, area / np.maximum(area_b, 1e-300)


def contact_joints(
    V: np.ndarray,
    pairs: np.ndarray,
    corner_pairs: np.ndarray | None = None,
    bodies: bool = True,
    trims_m: np.ndarray | None = None,
) -> Joints:
    """The joints of the contacts ``pairs (c, 4)`` ``(element a, side a, element b,
    side b)`` between the elements ``V (N, 8, 3)`` (bottom counter-clockwise about
    the outward normal, so every side face's winding points out of its solid),
    and how deep the elements of ``corner_pairs (p, 4)`` ``(element a, corner a,
    element b, corner b)``, which meet at a vertex only, interpenetrate.
    ``bodies=False``: the side faces only (no ``depth_m``, a tenth of the time).
    ``trims_m (N, 4)``: the elements' corner trims (:mod:`fabshell.elements.trims`):
    side faces and bodies measured as trimmed."""
    from .trims import body_depths_trimmed, trimmed_points, trimmed_side_faces

    V = np.asarray(V, float)
    pairs = np.asarray(pairs).reshape(-1, 4)
    S = side_faces(V) if trims_m is None else trimmed_side_faces(trimmed_points(V, trims_m))
    g0, g1, area, frac_a, frac_b = face_joints(
        S[pairs[:, 0], pairs[:, 1]], S[pairs[:, 2], pairs[:, 3]]
    )
    cp = np.zeros((0, 4), np.int64) if corner_pairs is None else np.asarray(corner_pairs)
    if trims_m is None:
        depth = body_depths(V, pairs[:, 0], pairs[:, 2]) if len(pairs) and bodies else None
        corner = body_depths(V, cp[:, 0], cp[:, 2]) if len(cp) else np.zeros(0)
    else:
        depth = (
            body_depths_trimmed(V, trims_m, pairs[:, 0], pairs[:, 2])
            if len(pairs) and bodies
            else None
        )
        corner = body_depths_trimmed(V, trims_m, cp[:, 0], cp[:, 2]) if len(cp) else np.zeros(0)
    return Joints(g0, g1, frac_a, frac_b, area, depth, corner)


def _contact_slots(a, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(c,)`` each: the mold edge slot (``label * 4 + slot``) of each contact's side
    a and side b, for the assignment ``a``."""
    slot = a.side_slot()
    return (
        a.labels[pairs[:, 0]] * 4 + slot[pairs[:, 0], pairs[:, 1]],
        a.labels[pairs[:, 2]] * 4 + slot[pairs[:, 2], pairs[:, 3]],
    )


def joints_open(J: Joints, pairs: np.ndarray, assignment, built_m: float = 0.0) -> np.ndarray:
    """``(c,)``: how wide each contact's joint opens beyond the nominal joint once its
    negative gaps are set back, m (NaN: no bearing).

    ``gap_max - built_m + d_a + d_b``, ``d`` a mold edge slot's setback: half the
    largest deficit (negative smallest gap) of the contacts it is in, as the
    first round of :func:`set_back` gives it.  On solids already set back
    (``built_m`` their nominal joint) the deficits are nil and this is the
    widest gap beyond the nominal joint itself.
    """
    a = assignment
    sa, sb = _contact_slots(a, pairs)
    deficit = np.where(np.isnan(J.gap_min_m), 0.0, np.maximum(0.0, -J.gap_min_m))
    mend = np.zeros(4 * a.k)
    np.maximum.at(mend, sa, 0.5 * deficit)
    np.maximum.at(mend, sb, 0.5 * deficit)
    return J.gap_max_m - built_m + mend[sa] + mend[sb]


def set_back(
    mesh,
    x: np.ndarray,
    assignment,
    slot_bevels: np.ndarray,
    thickness_m: float,
    bevel_mode,
    joint_m: float,
    tol_m: float = 1e-6,
    max_rounds: int = 8,
    max_mend_m: float = 5e-3,
):
    """Set the molds' side faces back so that no joint is negative.

    Every mold edge slot starts ``joint_m / 2`` in from its design edge; where a
    contact's smallest gap is still below zero (the two side faces are not
    parallel, or their outlines differ from the mold's), each of its two slots
    is set back by half the deficit more, and the solids are built again, until
    every gap is at least ``-tol_m``, each slot at most ``max_mend_m`` beyond the
    half joint (bodies overlapping deeper fail ``joints_overlap`` instead).  At
    every mold corner the two edges' setbacks are kept within ``sin(alpha) *
    max_mend_m`` of each other (:func:`even_corners`).  A slot's setback is
    shared by every member of its mold, so the members stay congruent to it.

    Elements that meet at a vertex only are measured (``Joints.corner_depth_m``)
    and not mended: their overlap is at the top corners, where the side faces
    around a node lean into each other, and setting whole side faces back by
    centimetres would open every joint along them.

    Returns ``(slot setbacks (k, 4) m, the MoldSet built with them, their Joints)``.
    """
    from .metrics import contacts, vertex_pairs
    from .molds import build_molds

    a = assignment
    pairs = contacts(mesh)
    corner_pairs = vertex_pairs(mesh)
    sa, sb = _contact_slots(a, pairs)
    setbacks = np.full(4 * a.k, 0.5 * float(joint_m))
    corners = _corner_links(x[mesh.faces], a)
    for round_ in range(max_rounds):
        ms = build_molds(mesh, x, a, slot_bevels, thickness_m, bevel_mode, setbacks.reshape(a.k, 4))
        J = contact_joints(ms.elements.vertices, pairs)
        deficit = np.where(np.isnan(J.gap_min_m), 0.0, np.maximum(0.0, -J.gap_min_m))
        # bodies that overlap beyond the facing side faces (at a contact's ends): a
        # small overlap is set back like a negative gap; a deep one (an element's
        # corner inside its neighbour) no setback mends, and is left to fail
        body = np.where(J.depth_m <= max_mend_m, np.maximum(J.depth_m, 0.0), 0.0)
        deficit = np.maximum(deficit, body)
        if deficit.max(initial=0.0) <= tol_m or round_ == max_rounds - 1:
            break  # (after the last round the setbacks are those ms was built with)
        setbacks = _raised(setbacks, deficit, sa, sb, corners, joint_m, tol_m, max_mend_m)
    V = ms.elements.vertices
    J = replace(J, corner_depth_m=body_depths(V, corner_pairs[:, 0], corner_pairs[:, 2]))
    return setbacks.reshape(a.k, 4), ms, J


def _raised(setbacks, deficit, sa, sb, corners, joint_m, tol_m, max_mend_m) -> np.ndarray:
    """One round of :func:`set_back`: the slots' setbacks ``(4 k,)`` raised by half
    the ``deficit (c,)`` of every contact ``sa``/``sb`` is in, corners evened."""
    more = np.zeros_like(setbacks)
    # half the deficit on each side, and a margin of tol_m so that round-off
    # does not leave it just below zero
    np.maximum.at(more, sa, 0.5 * deficit + tol_m)
    np.maximum.at(more, sb, 0.5 * deficit + tol_m)
    # never more than max_mend_m beyond the nominal half joint in all: a larger
    # setback would eat small elements away instead of closing a joint
    setbacks = np.minimum(
        setbacks + np.where(more > tol_m, more, 0.0), 0.5 * float(joint_m) + max_mend_m
    )
    return even_corners(setbacks, *corners, max_mend_m)


def bearing_set_back(
    mesh,
    x: np.ndarray,
    assignment,
    slot_bevels: np.ndarray,
    thickness_m: float,
    bevel_mode,
    joint_m: float,
    J: Joints,
    tol_m: float = 1e-6,
    max_mend_m: float = 5e-3,
) -> np.ndarray:
    """``(c,)``: each contact's bearing fraction (``Joints.bearing_min``) once the
    first round of :func:`set_back` has set the molds' side faces back for the
    negative gaps of ``J``, the joints of the solids built without setbacks
    (``joint_m``: the nominal joint, which opens each gap by about as much).

    A setback moves a short side face along its neighbour's and can leave it
    bearing on too little of it: c2-3072 after 1,000 local attempts bore 0.505
    without setbacks, 0.483 with the first round, and the package's eight rounds
    changed nothing more.  Only the gaps are mended, not the bodies'
    overlap, which a tenth of the cost measures and which did not exceed a gap's
    deficit at any of its 6,000 contacts."""
    from .metrics import contacts
    from .molds import build_molds

    pairs = contacts(mesh)
    setbacks = first_setbacks(x[mesh.faces], assignment, pairs, J, joint_m, tol_m, max_mend_m)
    if setbacks is None:
        return J.bearing_min
    ms = build_molds(mesh, x, assignment, slot_bevels, thickness_m, bevel_mode, setbacks)
    return contact_joints(ms.elements.vertices, pairs, bodies=False).bearing_min


def first_setbacks(
    face_points: np.ndarray,
    assignment,
    pairs: np.ndarray,
    J: Joints,
    joint_m: float,
    tol_m: float = 1e-6,
    max_mend_m: float = 5e-3,
) -> np.ndarray | None:
    """``(k, 4)``: the slots' setbacks of :func:`set_back`'s first round for the
    negative gaps of ``J`` (the contacts ``pairs``' joints of the solids built
    without setbacks), or None when there is none and no nominal joint
    (nothing is set back); arguments as for :func:`bearing_set_back`."""
    a = assignment
    sa, sb = _contact_slots(a, pairs)
    # the nominal joint opens every gap by about joint_m (both side faces set back
    # by half of it), so the first round's deficits are those beyond it
    gap = J.gap_min_m + float(joint_m)
    deficit = np.where(np.isnan(gap), 0.0, np.maximum(0.0, -gap))
    if deficit.max(initial=0.0) <= tol_m and joint_m == 0.0:
        return None
    setbacks = np.full(4 * a.k, 0.5 * float(joint_m))
    corners = _corner_links(face_points, a)
    setbacks = _raised(setbacks, deficit, sa, sb, corners, joint_m, tol_m, max_mend_m)
    return setbacks.reshape(a.k, 4)


def _corner_links(face_points: np.ndarray, a) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The corners of every mold: ``(slot p, slot q, sin alpha)``, each ``(4 k,)``, the
    two mold edge slots (as ``label * 4 + slot``) meeting at the corner and the
    sine of the angle between their directions (0: the two edges in line), the
    smallest over the mold's members."""
    t = np.roll(face_points, -1, axis=1) - face_points
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    sin_alpha = np.linalg.norm(cross(np.roll(t, 1, axis=1), t), axis=2)  # at vertex j
    slot = a.side_slot()
    p = a.labels[:, None] * 4 + np.roll(slot, 1, axis=1)  # side j - 1
    q = a.labels[:, None] * 4 + slot  # side j
    # key each corner by its mold vertex: the later of the two consecutive slots
    later = np.where((np.roll(slot, 1, axis=1) + 1) % 4 == slot, q, p)
    s = np.ones(4 * a.k)
    np.minimum.at(s, later.ravel(), sin_alpha.ravel())
    pp = np.empty(4 * a.k, np.int64)
    qq = np.empty(4 * a.k, np.int64)
    pp[later.ravel()] = np.minimum(p, q).ravel()
    qq[later.ravel()] = np.maximum(p, q).ravel()
    return pp, qq, s


def even_corners(
    setbacks: np.ndarray, p: np.ndarray, q: np.ndarray, sin_alpha: np.ndarray, move_m: float
) -> np.ndarray:
    """Setbacks ``(4 k,)`` raised so that at every mold corner the two edges' setbacks
    differ by at most ``sin_alpha * move_m``.

    The corner of two side planes set back by ``d_p`` and ``d_q`` moves by about
    ``|d_p - d_q| / sin(alpha)`` along the edges: where the edges are nearly in
    line (a corner of almost 180 degrees, as on the faces next to a shell's
    corner), unequal setbacks throw the corner metres away.  Raising the
    smaller setback only widens a joint, so it never makes one negative.
    """
    d = setbacks.copy()
    slack = sin_alpha * move_m
    for _ in range(4):  # a mold's four corners: the raise goes round at most once
        np.maximum.at(d, p, d[q] - slack)  # (a slot is in two corners: .at, not d[p] =)
        np.maximum.at(d, q, d[p] - slack)
    return d


_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)
_FACES = np.array(
    [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
)


def penetration_depths(VA: np.ndarray, VB: np.ndarray, chunk: int = 512) -> np.ndarray:
    """``(m,)``: how deep each pair of convex hexahedra ``VA``, ``VB`` ``(m, 8, 3)``
    interpenetrates (m; <= 0: apart, by at least that much).

    The separating-axis test: along every face normal of either solid and every
    cross product of an edge of one with an edge of the other (6 + 6 + 144
    axes), the overlap of the two solids' projections; the smallest of them is
    the depth (the shortest move that separates them).  Unlike the joints'
    gaps, which look only at the two facing side faces, this sees any overlap
    of the two bodies (at the ends of a contact, or across a corner).
    """
    VA = np.asarray(VA, float)
    VB = np.asarray(VB, float)
    out = np.empty(len(VA))
    for s in range(0, len(VA), chunk):
        A, B = VA[s : s + chunk], VB[s : s + chunk]
        fa = A[:, _FACES]
        fb = B[:, _FACES]
        na = cross(fa[:, :, 2] - fa[:, :, 0], fa[:, :, 3] - fa[:, :, 1])  # (c, 6, 3)
        nb = cross(fb[:, :, 2] - fb[:, :, 0], fb[:, :, 3] - fb[:, :, 1])
        ea = A[:, _EDGES[:, 1]] - A[:, _EDGES[:, 0]]  # (c, 12, 3)
        eb = B[:, _EDGES[:, 1]] - B[:, _EDGES[:, 0]]
        ee = cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(len(A), -1, 3)
        out[s : s + chunk] = _axis_overlap(np.concatenate([na, nb, ee], axis=1), A, B)
    return out


def reflex_corners(V: np.ndarray) -> np.ndarray:
    """``(N,)``: the bottom corner (0-3) where each element ``V (N, 8, 3)`` is not
    convex (its bottom quad turns the other way there: a dart), -1 where it is
    convex.  A planar quad has at most one such corner."""
    b = V[:, :4]
    e = np.roll(b, -1, axis=1) - b
    area = cross(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])
    turn = np.einsum("nkc,nc->nk", cross(np.roll(e, 1, axis=1), e), area)  # at vertex k
    reflex = turn < 0
    return np.where(reflex.any(axis=1), np.argmax(reflex, axis=1), -1)


# a triangular prism (bottom 0-2, top 3-5): its triangles (each quad side by both
# diagonals, so that a twisted side's hull faces are among them) and its edges
# (with the sides' diagonals)
_PRISM_TRIS = np.array(
    [[0, 1, 2], [3, 4, 5]]
    + [
        t
        for q in ([0, 1, 4, 3], [1, 2, 5, 4], [2, 0, 3, 5])
        for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]], [q[0], q[1], q[3]], [q[1], q[2], q[3]])
    ]
)
_PRISM_EDGES = np.array(
    [[0, 1], [1, 2], [2, 0], [3, 4], [4, 5], [5, 3], [0, 3], [1, 4], [2, 5]]
    + [[0, 4], [1, 3], [1, 5], [2, 4], [2, 3], [0, 5]]
)


def convex_pieces(V: np.ndarray) -> np.ndarray:
    """``(N, 2, 6, 3)``: each element ``V (N, 8, 3)`` as two triangular prisms, cut
    along the bottom and top diagonal from its reflex corner (from corner 0 where
    it is convex).  The diagonal from a dart's reflex corner lies inside it, so
    both prisms are convex and their union is the element."""
    r = np.maximum(reflex_corners(V), 0)
    j = (r[:, None, None] + np.array([[0, 1, 2], [2, 3, 0]])[None]) % 4  # (N, 2, 3)
    idx = np.concatenate([j, j + 4], axis=2)  # (N, 2, 6)
    return np.take_along_axis(V[:, None], idx[..., None], axis=2)


def _prism_depths(PA: np.ndarray, PB: np.ndarray) -> np.ndarray:
    """The separating-axis depth (as :func:`penetration_depths`) of pairs of convex
    prisms ``(m, 6, 3)``: every triangle normal of either and every cross
    product of their edges."""
    ta, tb = PA[:, _PRISM_TRIS], PB[:, _PRISM_TRIS]  # (m, 14, 3, 3)
    na = cross(ta[:, :, 1] - ta[:, :, 0], ta[:, :, 2] - ta[:, :, 0])
    nb = cross(tb[:, :, 1] - tb[:, :, 0], tb[:, :, 2] - tb[:, :, 0])
    ea = PA[:, _PRISM_EDGES[:, 1]] - PA[:, _PRISM_EDGES[:, 0]]
    eb = PB[:, _PRISM_EDGES[:, 1]] - PB[:, _PRISM_EDGES[:, 0]]
    ee = cross(ea[:, :, None, :], eb[:, None, :, :]).reshape(len(PA), -1, 3)
    return _axis_overlap(np.concatenate([na, nb, ee], axis=1), PA, PB)


def _axis_overlap(axes: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``(m,)``: the smallest overlap of the projections of the point sets ``A``, ``B``
    ``(m, p, 3)`` on the axes ``(m, q, 3)`` (unnormalised; near-zero ones unused)."""
    norm = np.sqrt(np.einsum("cak,cak->ca", axes, axes))
    scale = np.maximum(norm.max(axis=1, keepdims=True), 1e-300)
    usable = norm > 1e-9 * scale  # parallel edges give no axis
    # projections on the unnormalised axes (batched matrix products: 2.4x faster
    # than einsum here), each overlap then divided by its axis' length
    pa = axes @ A.transpose(0, 2, 1)
    pb = axes @ B.transpose(0, 2, 1)
    overlap = np.minimum(pa.max(axis=2), pb.max(axis=2)) - np.maximum(
        pa.min(axis=2), pb.min(axis=2)
    )
    return np.where(usable, overlap / np.where(usable, norm, 1.0), np.inf).min(axis=1)


def body_depths(V: np.ndarray, ia: np.ndarray, ib: np.ndarray) -> np.ndarray:
    """``(m,)``: how deep elements ``V[ia]`` and ``V[ib]`` (``V (N, 8, 3)``) interpenetrate.

    Convex pairs: :func:`penetration_depths`.  A pair with a non-convex element
    (a dart, whose reflex corner the separating-axis test of its hull would
    fill in) is tested piece by piece (:func:`convex_pieces`): the bodies
    overlap exactly when two pieces do, and the depth is the deepest pieces'
    (a lower bound of the bodies' depth)."""
    ia, ib = np.asarray(ia), np.asarray(ib)
    depth = penetration_depths(V[ia], V[ib])
    concave = reflex_corners(V) >= 0
    mixed = np.flatnonzero(concave[ia] | concave[ib])
    if mixed.size:
        pieces = convex_pieces(V)
        PA, PB = pieces[ia[mixed]], pieces[ib[mixed]]
        d = np.stack(
            [_prism_depths(PA[:, i], PB[:, j]) for i in range(2) for j in range(2)], axis=1
        )
        depth[mixed] = d.max(axis=1)
    return depth
