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

from ..core.geometry import diagonal_distance, face_areas, face_orientation
from .joints import Joints, contact_joints
from .metrics import (
    contact_angles,
    corner_turns,
    edge_ratios,
    folded_solids,
    mold_fit,
    volumes,
)


@dataclass(frozen=True)
class FaceFigures:
    """Per face ``(N,)``: ``planarity_m`` (diagonal distance), ``orientation_rad``
    (from the design surface's normal at its centroid), ``area_ratio`` (to its
    planarized area), ``edge_ratio`` (shortest over longest edge),
    ``corner_turn`` (the smallest :func:`~fabshell.elements.metrics.corner_turns`)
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
    (:func:`~fabshell.elements.metrics.folded_solids`)."""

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
