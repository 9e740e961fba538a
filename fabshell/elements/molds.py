"""Elements of an optimized mesh, the master solid (mold) of each cluster, and the
rigid motion that places a mold onto each of its elements.

The mold of a cluster is built the same way as an element (:mod:`fabshell.elements.hexahedra`)
from the cluster's mean panel: the generalised-Procrustes mean of its members'
bottom quads in slot order, projected onto its best-fit plane so that it is
exactly planar, with the cluster's slot bevels.  It is stored in its own frame
(bottom face on XY, normal +z, the bottom's area centroid at the origin, edge
0 along +x).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.assignment import Assignment
from ..core.geometry import apply_rigid, best_fit_planes, kabsch, project_to_planes, rigid_matrix
from ..core.mesh import QuadMesh
from ..params import BevelMode
from .hexahedra import Elements, build_elements, exact_bevels, mold_frames


@dataclass(frozen=True)
class MoldSet:
    """``molds (k, 8, 3)`` in their frames; ``bevels (k, 4)`` per slot;
    ``transforms (N, 4, 4)`` mapping each element's mold (in mold vertex order)
    onto the element; ``elements`` the solids of all faces."""

    elements: Elements
    molds: np.ndarray
    bevels: np.ndarray
    transforms: np.ndarray
    assignment: Assignment
    bevel_mode: BevelMode
    corner_trims_m: np.ndarray | None = None

    def element_vertices_in_mold_order(self) -> np.ndarray:
        return self.assignment.to_mold_order(self.elements.vertices)

    def element_trims(self) -> np.ndarray:
        """``(N, 4)`` the trim of each element corner (face order), m."""
        from .trims import element_trims

        a = self.assignment
        if self.corner_trims_m is None:
            return np.zeros((len(a.labels), 4))
        return element_trims(self.corner_trims_m, a.corner_slot(), a.labels)


def face_bevels(
    mesh: QuadMesh, a: Assignment, slot_bevels: np.ndarray, mode: BevelMode, x=None
) -> np.ndarray:
    """``(N, 4)`` bevel of each face side (face order) for a bevel mode."""
    mode = BevelMode(mode)
    if mode is BevelMode.PRISM:
        return np.zeros((len(a.labels), 4))
    if mode is BevelMode.EXACT:
        m = mesh if x is None else mesh.with_vertices(x)
        _, n = best_fit_planes(m.face_points())
        return exact_bevels(m, n)
    return slot_bevels[a.labels[:, None], a.side_slot()]


def procrustes_means(P: np.ndarray, labels: np.ndarray, k: int, iterations: int = 8) -> np.ndarray:
    """Mean shape ``(k, p, 3)`` of the point sets ``P (m, p, 3)`` of each label (generalised
    Procrustes, all labels at once): align every set to its label's mean, average, repeat.

    Each label stops when its own mean moves less than 1e-12 m, so its mean depends
    on its own members alone, in their order: the means of some of the labels
    are those of all of them (:func:`molds_of_faces` of a subset of the sets)."""
    first = np.zeros(k, np.int64)
    first[labels[::-1]] = np.arange(len(labels))[::-1]
    mean = P[first].copy()
    counts = np.bincount(labels, minlength=k).astype(float)
    moving = np.ones(k, bool)
    for _ in range(iterations):
        R, t = kabsch(P, mean[labels])
        A = apply_rigid(R, t, P)
        new = np.zeros_like(mean)
        np.add.at(new, labels, A)
        new /= counts[:, None, None]
        step = np.max(np.abs(new - mean), axis=(1, 2))
        mean = np.where(moving[:, None, None], new, mean)
        moving &= step >= 1e-12
        if not moving.any():
            break
    return mean


def build_molds(
    mesh: QuadMesh,
    x: np.ndarray,
    a: Assignment,
    slot_bevels: np.ndarray,
    thickness_m: float,
    bevel_mode: BevelMode,
    slot_setbacks_m: np.ndarray | None = None,
) -> MoldSet:
    """Elements of the mesh with vertices ``x``, molds of the clusters, and placements.

    ``slot_setbacks_m (k, 4)``: how far each mold edge slot's side face is set back
    (the joints, :mod:`fabshell.elements.joints`); the mold and every member get
    the same, so the members stay congruent to their mold.
    """
    bevel_mode = BevelMode(bevel_mode)
    fb = face_bevels(mesh, a, slot_bevels, bevel_mode, x)
    return molds_of_faces(
        x[mesh.faces], fb, a, slot_bevels, thickness_m, bevel_mode, slot_setbacks_m
    )


def molds_of_faces(
    P: np.ndarray,
    face_bevels_rad: np.ndarray,
    a: Assignment,
    slot_bevels: np.ndarray,
    thickness_m: float,
    bevel_mode: BevelMode,
    slot_setbacks_m: np.ndarray | None = None,
) -> MoldSet:
    """:func:`build_molds` of the faces ``P (m, 4, 3)``, with bevels
    ``face_bevels_rad (m, 4)`` (:func:`face_bevels`), in the sets of ``a`` (over
    these faces).  Every result of a set depends on its own members alone, so
    the faces of some of a shell's sets give to the bit what the whole shell
    gives for them (an attempt's measure builds only the sets it changed)."""
    bevel_mode = BevelMode(bevel_mode)
    fb = face_bevels_rad
    elements = build_elements(P, thickness_m, fb)
    k = a.k
    # mean panel per cluster in slot order; flipped members (prism only) are
    # mirror-ordered copies turned over, still congruent as planar outlines
    bottoms = np.take_along_axis(elements.bottom, a.perm[..., None], axis=1)
    mean = procrustes_means(bottoms, a.labels, k)
    cen, nrm = best_fit_planes(mean)
    mean = project_to_planes(mean, cen, nrm)
    mold_bevels = slot_bevels if bevel_mode is BevelMode.MOLD else np.zeros((k, 4))
    solid = build_elements(mean, thickness_m, mold_bevels, slot_setbacks_m)
    if slot_setbacks_m is not None:  # the mean above is of the faces, before the setbacks
        face_setbacks = np.asarray(slot_setbacks_m)[a.labels[:, None], a.side_slot()]
        elements = build_elements(P, thickness_m, fb, face_setbacks)
    R, t = mold_frames(solid.bottom)
    molds = np.einsum("kij,kpj->kpi", R, solid.vertices) + t[:, None, :]
    target = a.to_mold_order(elements.vertices)
    R, t = kabsch(molds[a.labels], target)
    transforms = rigid_matrix(R, t)
    return MoldSet(elements, molds, mold_bevels, transforms, a, bevel_mode)
