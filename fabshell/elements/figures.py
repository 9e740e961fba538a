"""The measure of SPEC section 7 item by item: each element's, contact's and face's
figures, which :mod:`fabshell.elements.metrics` reduces to the reported metrics.

A search attempt changes a few sets of a large shell; its figures are its
start state's with those of the items it changed computed again
(:mod:`fabshell.search.delta`).  Every function here computes each row from
that row's inputs alone, so the figures of some rows are, to the bit, those
the whole shell gives for them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from ..core.geometry import (
    apply_rigid,
    cross,
    diagonal_distance,
    face_areas,
    face_orientation,
    kabsch,
)
from .joints import Joints, contact_joints


def corner_turns(P: np.ndarray) -> np.ndarray:
    """``(f, 4)``: at each corner j of the planar quads ``P (f, 4, 3)`` the sine of the
    turn from edge j-1 to edge j, signed by the face's vector area: positive at
    a convex corner, 0 at a straight one, negative at a reflex one."""
    e = np.roll(P, -1, axis=1) - P
    e /= np.maximum(np.linalg.norm(e, axis=2, keepdims=True), 1e-300)
    a = cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)
    return np.einsum("fjc,fc->fj", cross(np.roll(e, 1, axis=1), e), a)


def edge_ratios(P: np.ndarray) -> np.ndarray:
    """``(f,)``: shortest over longest edge of each face, ``P`` ``(f, 4, 3)``."""
    e = np.linalg.norm(P - np.roll(P, -1, axis=1), axis=2)
    return e.min(axis=1) / np.maximum(e.max(axis=1), 1e-300)


def vertex_gap_ratios(P: np.ndarray) -> np.ndarray:
    """``(f,)``: the shortest distance between two of a face's four vertices (its
    edges and its diagonals) over its longest edge, ``P`` ``(f, 4, 3)``.  Under
    :data:`MIN_EDGE_RATIO` the quad is a triangle (two vertices nearly one) or
    a sliver folded onto a diagonal."""
    e = np.linalg.norm(P - np.roll(P, -1, axis=1), axis=2)
    d = np.linalg.norm(P[:, :2] - P[:, 2:], axis=2)
    return np.minimum(e.min(axis=1), d.min(axis=1)) / np.maximum(e.max(axis=1), 1e-300)


# Faces of an element, outward, as vertex indices into its 8 vertices
# (bottom 0-3, top 4-7; the bottom runs counter-clockwise about the outward
# normal n, so the bottom face is reversed).
HEXA_FACES = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
)


def volumes(V: np.ndarray) -> np.ndarray:
    """``(N,)`` volumes of solids with 8 vertices ``(N, 8, 3)`` and planar faces, m^3.

    Divergence theorem over the six faces (each split into two triangles),
    exact for planar faces.
    """
    F = V[:, HEXA_FACES]  # (N, 6, 4, 3)
    a, b, c, d = F[:, :, 0], F[:, :, 1], F[:, :, 2], F[:, :, 3]
    t1 = np.einsum("nfi,nfi->nf", a, cross(b, c))
    t2 = np.einsum("nfi,nfi->nf", a, cross(c, d))
    return (t1 + t2).sum(axis=1) / 6.0


def side_face_normals(V: np.ndarray) -> np.ndarray:
    """``(N, 4, 3)`` outward unit normals of the side faces (b_j, b_j+1, t_j+1, t_j)."""
    b, t = V[:, :4], V[:, 4:]
    b1, t1 = np.roll(b, -1, axis=1), np.roll(t, -1, axis=1)
    n = cross(t1 - b, t - b1)
    return n / np.linalg.norm(n, axis=2, keepdims=True)


def face_planarity_of_solids(V: np.ndarray) -> np.ndarray:
    """``(N,)`` largest diagonal distance over the six faces of each solid, metres."""
    F = V[:, HEXA_FACES].reshape(-1, 4, 3)
    return np.abs(diagonal_distance(F)).reshape(len(V), 6).max(axis=1)


def folded_solids(V: np.ndarray) -> np.ndarray:
    """``(N,) bool``: solids with a self-intersecting or inside-out face.

    A face (in its outward vertex order) is self-intersecting -- a bow-tie --
    when two or more of its corners turn against its vector area
    (``(e_j x e_j+1) . a <= 0``); one such corner is a simple non-convex quad,
    which is a valid face.  It is inside out when its vector area points into the
    solid (judged against the element's normal, not its centroid, which a
    non-convex element can put on the wrong side).  Large bevels on a panel with a short edge make the top edge turn
    round: the side face through it becomes a bow-tie and the top face may turn
    inside out.  Such a solid can still have a positive divergence-theorem
    volume, but OCCT's checker rejects it.
    """
    F = V[:, HEXA_FACES]  # (N, 6, 4, 3)
    e = np.roll(F, -1, axis=2) - F  # edge j: v_j -> v_j+1
    a = cross(F[:, :, 2] - F[:, :, 0], F[:, :, 3] - F[:, :, 1])  # 2 x vector area
    turn = np.einsum("nfjc,nfc->nfj", cross(e, np.roll(e, -1, axis=2)), a)
    scale = np.einsum("nfc,nfc->nf", a, a)[..., None]
    bow_tie = np.sum(turn <= 1e-9 * scale, axis=2) >= 2
    # the direction each face must face: -n (bottom), +n (top), and for side j the
    # outward in-plane normal of bottom edge j, t_j x n (bevels stay below 90 degrees)
    b = V[:, :4]
    n = cross(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1])
    t = np.roll(b, -1, axis=1) - b
    want = np.concatenate([-n[:, None], n[:, None], cross(t, n[:, None, :])], axis=1)
    inside_out = np.einsum("nfc,nfc->nf", a, want) <= 0
    return np.any(bow_tie | inside_out, axis=1)


def contact_angles(V: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``(c,)`` angle between the two contacting side faces of each contact, radians."""
    s = side_face_normals(V)
    sa = s[pairs[:, 0], pairs[:, 1]]
    sb = s[pairs[:, 2], pairs[:, 3]]
    cos = np.clip(-np.einsum("ij,ij->i", sa, sb), -1.0, 1.0)
    # arccos loses precision near 0: use the cross product's length as well
    sin = np.linalg.norm(cross(sa, -sb), axis=1)
    return np.arctan2(sin, cos)


def mold_fit(target: np.ndarray, cluster: np.ndarray, molds: np.ndarray, points=slice(None)):
    """Best proper rigid motion of each element's mold onto the element.

    ``target (N, 8, 3)``: element vertices in mold order; ``points``: which of
    the 8 to fit and measure (all for solids; the bottom 4 for outlines).
    Returns ``(R (N, 3, 3), t (N, 3), error (N,))``: ``error`` is the largest
    distance between corresponding vertices after the fit, metres.
    """
    target = target[:, points]
    M = molds[cluster][:, points]
    R, t = kabsch(M, target)
    err = np.linalg.norm(apply_rigid(R, t, M) - target, axis=2).max(axis=1)
    return R, t, err


@dataclass(frozen=True)
class FaceFigures:
    """Per face ``(N,)``: ``planarity_m`` (diagonal distance), ``orientation_rad``
    (from the design surface's normal at its centroid), ``area_ratio`` (to its
    planarized area), ``edge_ratio`` (shortest over longest edge),
    ``corner_turn`` (the smallest :func:`corner_turns`)
    and ``dart_made`` (a dart, or a more reflex one, than after planarization)."""

    planarity_m: np.ndarray
    orientation_rad: np.ndarray
    area_ratio: np.ndarray
    edge_ratio: np.ndarray
    corner_turn: np.ndarray
    dart_made: np.ndarray


@dataclass(frozen=True)
class ElementFigures:
    """Per element ``(N,)``: ``volume_m3``, ``congruence_m`` (the largest distance
    between its vertices and its mold's placed on it) and ``folded``
    (:func:`folded_solids`)."""

    volume_m3: np.ndarray
    congruence_m: np.ndarray
    folded: np.ndarray


@dataclass(frozen=True)
class ContactFigures:
    """Per contact ``(c,)``: ``angle_rad`` between its two side faces, and its
    ``joints`` (side faces only: no bodies' depths)."""

    angle_rad: np.ndarray
    joints: Joints


def face_figures(
    P: np.ndarray,
    normals: np.ndarray,
    reference_areas: np.ndarray,
    reference_turns: np.ndarray | None = None,
) -> FaceFigures:
    """:class:`FaceFigures` of the faces ``P (m, 4, 3)``; ``normals (m, 3)``: the
    design surface's at their centroids; ``reference_areas``, ``reference_turns
    (m,)``: their area and smallest corner turn after planarization (None: every
    face convex)."""
    from .metrics import MIN_CORNER_TURN

    turn = corner_turns(P).min(axis=1)
    ref = np.zeros(len(P)) if reference_turns is None else np.minimum(reference_turns, 0.0)
    return FaceFigures(
        planarity_m=np.abs(diagonal_distance(P)),
        orientation_rad=face_orientation(P, normals),
        area_ratio=face_areas(P) / reference_areas,
        edge_ratio=edge_ratios(P),
        corner_turn=turn,
        dart_made=turn < ref + MIN_CORNER_TURN,
    )


def element_figures(
    V: np.ndarray,
    assignment,
    mold_vertices: np.ndarray,
    outline_only: bool = False,
    trims_m: np.ndarray | None = None,
) -> ElementFigures:
    """:class:`ElementFigures` of the elements ``V (m, 8, 3)`` of ``assignment``
    (over these elements), whose molds are ``mold_vertices (k, 8, 3)``;
    ``outline_only``: the congruence of the bottom four vertices;
    ``trims_m (m, 4)``: the volumes of the solids as trimmed."""
    if trims_m is None:
        vol = volumes(V)
    else:
        from .trims import solid_volumes

        vol = solid_volumes(V, trims_m)
    pts = slice(0, 4) if outline_only else slice(None)
    _, _, cong = mold_fit(assignment.to_mold_order(V), assignment.labels, mold_vertices, pts)
    return ElementFigures(vol, cong, folded_solids(V))


def contact_figures(
    V: np.ndarray, pairs: np.ndarray, trims_m: np.ndarray | None = None
) -> ContactFigures:
    """:class:`ContactFigures` of the contacts ``pairs (c, 4)`` between the
    elements ``V (N, 8, 3)`` (``trims_m (N, 4)``: side faces as trimmed)."""
    ang = contact_angles(V, pairs) if len(pairs) else np.zeros(0)
    return ContactFigures(ang, contact_joints(V, pairs, bodies=False, trims_m=trims_m))


def rows_replaced(whole, rows: np.ndarray, part):
    """A copy of the figures ``whole`` (a dataclass of per-row arrays, or one
    holding :class:`~fabshell.elements.joints.Joints`) with ``rows`` taken from
    ``part``, the figures of those rows alone.  Fields that are None in
    ``whole`` stay None; Joints' ``corner_depth_m`` (not per contact) is kept."""
    out = {}
    for f in fields(whole):
        w, p = getattr(whole, f.name), getattr(part, f.name)
        if isinstance(w, Joints):
            out[f.name] = rows_replaced(w, rows, p)
        elif w is None or f.name == "corner_depth_m":
            out[f.name] = w
        else:
            a = np.array(w, copy=True)
            a[rows] = p
            out[f.name] = a
    return replace(whole, **out)
