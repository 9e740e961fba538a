"""Bevels that raise the joints' bearing where it is short (mold bevels; no vertex moves).

A side face of an element is the trapezoid its side plane cuts between the
element's bottom and top planes and its two neighbouring side planes.  Two
neighbours that face each other share (within the facing tolerance) the plane
through their common bottom edge, but each face's lateral edges are where
that plane meets its own element's next side planes: on a short edge those
two pairs of lines fan apart, and one face's trapezoid reaches past the
other's.  c2-12288's orbits (a 23 mm edge under a 100 mm thickness) bear on
0.487 of such a face with the bisector bevels and the minimax bevels alike
(facing 5e-10 rad), where the facing tolerance of 0.035 rad leaves the planes
room to turn.

:func:`bearing_bevels` turns them: over the slots of the sets around the short
contacts, the bevels nearest the start (least squares, radians) under which
every contact those slots touch bears on at least the tolerance plus
:data:`BEARING_MARGIN` where it was short and on no less than it did (or than
that) elsewhere, each such contact's signed angle between its two side
planes within :data:`FACING_SHARE` of twice the facing tolerance (the facing
deviation is half that angle), by nlopt's SLSQP with forward-difference
gradients: a slot's step rebuilds only the faces of its set and measures
only their contacts, all steps in one batch of solids.  The result is a proposal: the
caller measures it like any other bevels.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.geometry import cross
from ..elements.hexahedra import build_elements, side_normals
from ..elements.joints import contact_joints, face_joints, side_faces

#: where the search stops raising the bearing: this much above the tolerance,
#: so that the setbacks of the package (a few millimetres) do not take it back
BEARING_MARGIN = 0.05
#: the facing constraint is held this far inside the tolerance
FACING_SHARE = 0.95


def bearing_bevels(
    face_points: np.ndarray,
    labels: np.ndarray,
    side_slot: np.ndarray,
    slot_bevels: np.ndarray,
    pairs: np.ndarray,
    face_neighbors: np.ndarray,
    thickness_m: float,
    tol_bearing: float,
    tol_facing_rad: float,
    reach_rad: float = 0.15,
    max_eval: int = 60,
) -> np.ndarray | None:
    """Slot bevels ``(k, 4)`` with every contact's bearing fraction raised to at
    least ``tol_bearing + BEARING_MARGIN`` where the facing tolerance allows it,
    or ``None`` when no contact is short or the bearing could not be raised.

    ``face_points (N, 4, 3)``, ``labels (N,)``, ``side_slot (N, 4)``
    (:meth:`~fabshell.core.assignment.Assignment.side_slot`), ``slot_bevels (k, 4)``
    radians, ``pairs (c, 4)`` the contacts ``(face a, side a, face b, side b)``,
    ``face_neighbors (N, 4)`` (-1: none).  Moved: the four slots of every set
    with a face in a short contact or next to one (each within ``reach_rad`` of
    its start and within the LP's +-1 rad, or its start where that is beyond);
    held: every other slot.  Returned: the nearest point SLSQP visited that
    meets every constraint (``None`` if none did) within ``max_eval``
    evaluations.

    ``min |beta - beta_0|^2`` subject to ``bearing_c(beta) >= need_c`` (the
    target where ``c`` is short, else the smaller of its start and the target)
    and ``|theta_c(beta)| <= max(2 FACING_SHARE tol_facing_rad, |theta_c(beta_0)|)``
    for every contact ``c`` with a face in a moved set, ``theta_c`` the signed
    angle from side face A's outward normal to the reverse of B's, about their
    common edge.
    """
    import nlopt

    face_points = np.asarray(face_points, float)
    fb0 = slot_bevels[labels[:, None], side_slot]
    V0 = build_elements(face_points, thickness_m, fb0).vertices
    target = tol_bearing + BEARING_MARGIN
    short = np.flatnonzero(contact_joints(V0, pairs, bodies=False).bearing_min < tol_bearing)
    if not short.size:
        return None
    faces = np.unique(pairs[short][:, [0, 2]])
    ring = np.unique(np.r_[faces, face_neighbors[faces].ravel()])
    sets = np.unique(labels[ring[ring >= 0]])
    moved = np.isin(labels, sets)
    # the contacts a moved slot changes, and the faces they need
    C = np.flatnonzero(moved[pairs[:, 0]] | moved[pairs[:, 2]])
    F, local = np.unique(pairs[C][:, [0, 2]], return_inverse=True)
    local = local.reshape(-1, 2)
    cp = np.stack([local[:, 0], pairs[C, 1], local[:, 1], pairs[C, 3]], axis=1)
    # variable index of each (face, side) of F, -1 where held
    var_of_set = np.full(slot_bevels.shape[0], -1)
    var_of_set[sets] = np.arange(len(sets))
    v = var_of_set[labels[F]]
    idx = np.where(v[:, None] >= 0, 4 * v[:, None] + side_slot[F], -1)
    z0 = slot_bevels[sets].ravel().astype(float)
    n = z0.size
    fd = _difference_layout(v, cp, len(sets))
    P = np.concatenate([face_points[F], face_points[F][fd.faces]])
    base = fb0[F]
    h = 1e-6
    c = len(C)

    def figures(z):
        """Bearing and angle ``(c,)`` at ``z``, and their forward differences ``(n, c)``:
        each variable's step rebuilds only the faces of its set (every member) and
        measures only their contacts."""
        fb = np.where(idx >= 0, z[np.maximum(idx, 0)], base)  # (|F|, 4)
        stepped = fb[fd.faces] + h * (idx[fd.faces] == fd.face_var[:, None])
        el = build_elements(P, thickness_m, np.concatenate([fb, stepped]))
        b, th = _contact_figures(el, np.concatenate([cp, fd.pairs]))
        db, dth = np.zeros((n, c)), np.zeros((n, c))
        db[fd.pair_var, fd.pair_row] = (b[c:] - b[fd.pair_row]) / h
        dth[fd.pair_var, fd.pair_row] = (th[c:] - th[fd.pair_row]) / h
        return b[:c], th[:c], db, dth

    start = figures(z0)
    b_start, th_start = start[:2]
    # the short contacts must reach the target; no other may fall below its start
    # (or the target, where it starts above it)
    need = np.where(b_start < tol_bearing, target, np.minimum(b_start, target))
    # a contact that starts nearer its facing tolerance than the share may stay
    limit = np.maximum(2.0 * FACING_SHARE * tol_facing_rad, np.abs(th_start))
    cache = {z0.tobytes(): start}  # the last point's figures (nlopt asks twice)
    best = [np.inf, None]  # the nearest point that meets every constraint

    def evaluate(z):
        key = z.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = b, th, _, _ = figures(z)
            d = float((z - z0) @ (z - z0))
            if d < best[0] and np.all(b >= need - 1e-9) and np.all(np.abs(th) <= limit + 1e-9):
                best[:] = [d, z.copy()]
        return cache[key]

    def constraints(result, z, grad):
        b, th, db, dth = evaluate(z)
        result[:c] = need - b
        result[c : 2 * c] = th - limit
        result[2 * c :] = -th - limit
        if grad.size:
            grad[:c] = -db.T
            grad[c : 2 * c] = dth.T
            grad[2 * c :] = -dth.T

    def objective(z, grad):  # the nearest bevels: the facing turned no more than needed
        d = z - z0
        if grad.size:
            grad[:] = 2.0 * d
        return float(d @ d)

    opt = nlopt.opt(nlopt.LD_SLSQP, n)
    opt.set_min_objective(objective)
    opt.add_inequality_mconstraint(constraints, np.full(3 * len(C), 1e-9))
    # within reach of the start and the LP's +-1 rad, but never excluding the start
    # (the least squares' bevels are not bounded: c2-768 has slots beyond 1 rad)
    opt.set_lower_bounds(np.minimum(z0, np.maximum(z0 - reach_rad, -1.0)))
    opt.set_upper_bounds(np.maximum(z0, np.minimum(z0 + reach_rad, 1.0)))
    opt.set_maxeval(max_eval)
    opt.set_xtol_abs(1e-7)
    try:
        opt.optimize(z0)
    # nlopt 2.11 raises its own runtime_error (not Python's RuntimeError) where SLSQP
    # fails, e.g. from an infeasible start; the best point seen is kept all the same
    except (nlopt.RoundoffLimited, RuntimeError, getattr(nlopt, "runtime_error", RuntimeError)):
        pass
    if best[1] is None:
        return None
    out = np.array(slot_bevels, float)
    out[sets] = best[1].reshape(-1, 4)
    return out


class _Layout(NamedTuple):
    """Where each variable's forward-difference step is measured: ``faces (L,)``
    and ``face_var (L,)``, the faces rebuilt (indices into the held faces) and
    the variable each copy steps; ``pairs (M, 4)``, their contacts over the
    faces followed by the copies (a copy ``i`` is element ``|F| + i``);
    ``pair_row (M,)`` the contact each is and ``pair_var (M,)`` its variable."""

    faces: np.ndarray
    face_var: np.ndarray
    pairs: np.ndarray
    pair_row: np.ndarray
    pair_var: np.ndarray


def _difference_layout(face_set: np.ndarray, cp: np.ndarray, n_sets: int) -> _Layout:
    """:class:`_Layout` of the faces ``face_set (|F|,)`` (each face's moved set, -1:
    held) and their contacts ``cp (c, 4)``: a slot's step moves every face of its
    set, so each of the set's four variables gets a copy of those faces and of
    the contacts that touch them."""
    n_faces = len(face_set)
    faces, face_var, pairs, pair_row, pair_var = [], [], [], [], []
    start = n_faces
    for s in range(n_sets):
        members = np.flatnonzero(face_set == s)
        copy_of = np.full(n_faces, -1)
        copy_of[members] = np.arange(len(members))
        rows = np.flatnonzero((copy_of[cp[:, 0]] >= 0) | (copy_of[cp[:, 2]] >= 0))
        ca, cb = copy_of[cp[rows, 0]], copy_of[cp[rows, 2]]
        for j in range(4):
            a = np.where(ca >= 0, start + ca, cp[rows, 0])
            b = np.where(cb >= 0, start + cb, cp[rows, 2])
            faces.append(members)
            face_var.append(np.full(len(members), 4 * s + j))
            pairs.append(np.stack([a, cp[rows, 1], b, cp[rows, 3]], axis=1))
            pair_row.append(rows)
            pair_var.append(np.full(len(rows), 4 * s + j))
            start += len(members)
    return _Layout(*(np.concatenate(x) for x in (faces, face_var, pairs, pair_row, pair_var)))


def _contact_figures(el, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per contact ``pairs (c, 4)`` of the elements ``el``: the smaller bearing fraction
    ``(c,)`` and the signed angle ``(c,)`` (radians) between its side planes."""
    fa, ja, fb, jb = pairs.T
    S = side_faces(el.vertices)
    _, _, _, frac_a, frac_b = face_joints(S[fa, ja], S[fb, jb])
    s = side_normals(el.bottom, el.normal, el.bevels)
    na, nb = s[fa, ja], -s[fb, jb]
    e = el.bottom[fa, (ja + 1) % 4] - el.bottom[fa, ja]
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    theta = np.arctan2(np.einsum("ij,ij->i", cross(na, nb), e), np.einsum("ij,ij->i", na, nb))
    return np.minimum(frac_a, frac_b), theta
