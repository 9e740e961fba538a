"""An attempt's measure from its start state's: only what it changed is built and
measured again.

A merge in a large shell changes a few sets: the merged ones and those whose
faces a local problem moves.  The rest keeps its vertices, its sets and its
bevels, so its solids, its molds and their figures are the start state's.
What changed is found by comparing the arrays (:func:`changed_sets`), not by
trusting the problem's active vertices; the changed sets' molds and solids are
built (:func:`~fabshell.elements.molds.molds_of_faces`), and their elements,
the contacts they are in and the faces that moved are measured
(:mod:`fabshell.elements.figures`).  Each row of those figures is computed
from its own inputs, so an attempt's figures are to the bit those of
measuring its whole shell (tests/search/test_delta.py).

c2-12288 (12,288 faces): the whole-shell measure of a local attempt was
0.5 s of its 0.6 s; the measure of what it changed (a few hundred faces)
is what this module computes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.assignment import Assignment
from ..elements.figures import (
    ContactFigures,
    ElementFigures,
    FaceFigures,
    contact_figures,
    element_figures,
    face_figures,
    rows_replaced,
)
from ..elements.joints import contact_joints
from ..elements.molds import face_bevels, molds_of_faces
from ..params import BevelMode

# Above this share of the faces changed (a whole-shell attempt), the whole shell
# is measured: the same figures, without the bookkeeping of the rows.
WHOLE_SHARE = 0.5


@dataclass(frozen=True)
class VertexPart:
    """What no bevel changes of a geometry ``x``: each vertex's distance to its
    target ``distance_m (n,)``, the design surface's closest points ``foot (N, 3)``
    to the faces' centroids and its ``normals (N, 3)`` there, the faces' figures,
    and the start state's figures it was measured from (None: measured whole)."""

    distance_m: np.ndarray
    foot: np.ndarray
    normals: np.ndarray
    faces: FaceFigures
    reference: StateFigures | None = None


@dataclass(frozen=True)
class StateFigures:
    """A search state's measure, item by item: its vertices ``x (n, 3)``, its
    face-level sets (``labels``, ``perm``, ``flipped`` of its
    :class:`~fabshell.core.assignment.Assignment`), its ``slot_bevels (k, 4)``,
    its solids ``V (N, 8, 3)`` and molds ``molds (k, 8, 3)``, its
    :class:`VertexPart` and its elements' and contacts' figures."""

    x: np.ndarray
    labels: np.ndarray
    perm: np.ndarray
    flipped: np.ndarray
    slot_bevels: np.ndarray
    V: np.ndarray
    molds: np.ndarray
    vertex: VertexPart
    elements: ElementFigures
    contacts: ContactFigures


def changed_vertices(ref: StateFigures, x: np.ndarray, faces: np.ndarray):
    """``(moved (n,), faces moved (N,))``: the vertices of ``x`` not equal to the
    start state's, and the faces with one of them."""
    moved = np.any(x != ref.x, axis=1)
    return moved, moved[faces].any(axis=1)


def changed_sets(
    ref: StateFigures, faces_moved: np.ndarray, a: Assignment, slot_bevels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(changed (k,), old (k,))`` over the sets of ``a``: a set is unchanged when
    its members are those of one start set ``old`` (none moved, each with the
    same vertex correspondence) and its bevels are that set's; ``old`` of a
    changed set is meaningless."""
    n_faces = len(a.labels)
    first = np.zeros(a.k, np.int64)
    first[a.labels[::-1]] = np.arange(n_faces)[::-1]
    old = ref.labels[first]
    bad = (
        faces_moved
        | (ref.labels != old[a.labels])
        | np.any(a.perm != ref.perm, axis=1)
        | (a.flipped != ref.flipped)
    )
    k0 = len(ref.slot_bevels)
    changed = np.bincount(a.labels, bad, a.k) > 0
    changed |= np.bincount(a.labels, minlength=a.k) != np.bincount(ref.labels, minlength=k0)[old]
    changed |= np.any(slot_bevels != ref.slot_bevels[old], axis=1)
    return changed, old


def sub_assignment(a: Assignment, sets: np.ndarray) -> tuple[np.ndarray, Assignment]:
    """``(faces (m,), assignment over them)``: the faces of the sets ``sets (k,)
    bool`` of ``a``, ascending, in those sets renumbered in order."""
    S = np.flatnonzero(sets[a.labels])
    remap = np.cumsum(sets) - 1
    flip = None if a.flip is None else a.flip[S]
    return S, Assignment(remap[a.labels[S]], a.perm[S], int(sets.sum()), flip)


def vertex_part_from(
    ref: StateFigures,
    x: np.ndarray,
    moved: np.ndarray,
    faces_moved: np.ndarray,
    faces: np.ndarray,
    design,
    surface_vertices: np.ndarray,
    reference_areas: np.ndarray,
    reference_turns: np.ndarray,
) -> VertexPart:
    """The :class:`VertexPart` of ``x``: the start state's, with the moved
    vertices' distances and the moved faces' closest points, normals and
    figures computed again.  The closest-point queries start afresh for each
    point (:meth:`~fabshell.shape.surface.HeightSurface.closest_points`), so
    each answer is the one the whole shell's query gives."""
    rv = ref.vertex
    d = rv.distance_m.copy()
    T = surface_vertices[moved[surface_vertices]]
    if len(T):
        d[T] = np.linalg.norm(x[T] - design.foot_points(x[T], T), axis=1)
    F = np.flatnonzero(faces_moved)
    P = x[faces[F]]
    foot_F, uv = design.surface.closest_points(P.mean(axis=1))
    normals_F = design.surface.normals(uv)
    foot, normals = rv.foot.copy(), rv.normals.copy()
    foot[F], normals[F] = foot_F, normals_F
    ff = face_figures(P, normals_F, reference_areas[F], reference_turns[F])
    return VertexPart(d, foot, normals, rows_replaced(rv.faces, F, ff), ref)


def solids_from(
    ref: StateFigures,
    mesh,
    x: np.ndarray,
    a: Assignment,
    slot_bevels: np.ndarray,
    changed: np.ndarray,
    old: np.ndarray,
    thickness_m: float,
    mode: BevelMode,
    pairs: np.ndarray,
    outline_only: bool,
) -> tuple[np.ndarray, np.ndarray, ElementFigures, ContactFigures]:
    """``(V (N, 8, 3), molds (k, 8, 3), element figures, contact figures)`` of ``x``
    with sets ``a`` and ``slot_bevels``: the start state's, with the ``changed``
    sets' molds and members built and measured again, and every contact one of
    those members is in (``old``, ``changed``: :func:`changed_sets`; bevel modes
    whose face bevels are their set's: mold and prism)."""
    S, sub = sub_assignment(a, changed)
    fb = face_bevels(mesh, a, slot_bevels, mode)[S]
    ms = molds_of_faces(x[mesh.faces[S]], fb, sub, slot_bevels[changed], thickness_m, mode)
    V = ref.V.copy()
    VS = ms.elements.vertices
    V[S] = VS
    molds = ref.molds[old]
    molds[changed] = ms.molds
    ef = rows_replaced(ref.elements, S, element_figures(VS, sub, ms.molds, outline_only))
    C = contacts_of(S, pairs, len(V))
    cf = rows_replaced(ref.contacts, C, contact_figures(V, pairs[C]))
    return V, molds, ef, cf


def contacts_of(faces: np.ndarray, pairs: np.ndarray, n_faces: int) -> np.ndarray:
    """``(m,)`` ascending: the contacts ``pairs (c, 4)`` one of ``faces`` is in."""
    touched = np.zeros(n_faces, bool)
    touched[faces] = True
    return np.flatnonzero(touched[pairs[:, 0]] | touched[pairs[:, 2]])


@dataclass(frozen=True)
class SetBack:
    """A state's solids set back by the first round of the package's setbacks
    (:func:`~fabshell.elements.joints.first_setbacks`): the slots' ``setbacks (k,
    4)`` and the solids ``V (N, 8, 3)`` (None: nothing set back, the solids as
    built), and each contact's ``bearing (c,)`` fraction."""

    setbacks: np.ndarray | None
    V: np.ndarray | None
    bearing: np.ndarray


def set_back_from(
    ref: StateFigures,
    base: SetBack,
    mesh,
    x: np.ndarray,
    a: Assignment,
    slot_bevels: np.ndarray,
    setbacks: np.ndarray,
    thickness_m: float,
    mode: BevelMode,
    pairs: np.ndarray,
) -> SetBack | None:
    """The :class:`SetBack` of ``x`` with sets ``a``, ``slot_bevels`` and
    ``setbacks (k, 4)``: the start state's (``ref``, ``base``), with the sets
    that changed or whose setbacks did built again, and the bearing of every
    contact one of their members is in; None when ``base`` set nothing back or
    more than :data:`WHOLE_SHARE` of the faces would be built."""
    if base.setbacks is None:
        return None
    _, faces_moved = changed_vertices(ref, x, mesh.faces)
    changed, old = changed_sets(ref, faces_moved, a, slot_bevels)
    changed |= np.any(setbacks != base.setbacks[old], axis=1)
    if np.mean(changed[a.labels]) > WHOLE_SHARE:
        return None
    S, sub = sub_assignment(a, changed)
    fb = face_bevels(mesh, a, slot_bevels, mode)[S]
    ms = molds_of_faces(
        x[mesh.faces[S]], fb, sub, slot_bevels[changed], thickness_m, mode, setbacks[changed]
    )
    V = base.V.copy()
    V[S] = ms.elements.vertices
    C = contacts_of(S, pairs, len(V))
    bearing = base.bearing.copy()
    bearing[C] = contact_joints(V, pairs[C], bodies=False).bearing_min
    return SetBack(setbacks, V, bearing)
