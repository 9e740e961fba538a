"""The quantities the congruence problem constrains, with their local gradients.

Per face (slot order of its set): the 4 edge lengths and 2 diagonals
(:func:`quad_features`), the diagonal distance and the area; per contact the
fold angle (:func:`contact_folds`); per target vertex its distance to the
design surface.  :class:`Terms` holds them for one ``z``; the helpers
aggregate (Kreisselmeier-Steinhauser) and scatter gradients onto vertices.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.geometry import cross
from ..shape.symmetry import Symmetry

if TYPE_CHECKING:  # the problem's own modules import this one
    from .problem import CongruenceProblem


def half_fold_means(slot: np.ndarray, phi: np.ndarray, count: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` the bisector bevel of every slot: ``phi / 2`` averaged over the contact
    sides ``slot`` of that slot (each counted ``count`` times); 0 for an unused slot."""
    uses = np.bincount(slot, count, n)
    return np.bincount(slot, count * phi / 2, n) / np.maximum(uses, 1)


def keeps_rotations(sym: Symmetry, x: np.ndarray, tol_rel: float = 1e-9) -> bool:
    """Whether the vertices ``x (n, 3)`` are mapped onto each other by every rotation of
    ``sym`` (to ``tol_rel`` of their span): the condition for evaluating a problem by
    orbits (a start that is not symmetric is evaluated on the whole shell)."""
    tol = tol_rel * max(float(np.ptp(x, axis=0).max()), 1.0)
    return all(
        np.abs(op.apply(x, sym.centre) - x[op.vertex_perm]).max() <= tol
        for op in sym.ops
        if op.proper
    )


def ks_aggregate(g: np.ndarray, rho: float, count: np.ndarray | None = None):
    """Kreisselmeier-Steinhauser aggregate of ``g`` and its weights d KS / d g.

    ``count``: how many items each entry stands for (orbits of the rotations):
    the aggregate of the items with every entry repeated ``count`` times.
    """
    gmax = float(np.max(g))
    e = np.exp(rho * (g - gmax))
    if count is not None:
        e = e * count
    s = float(e.sum())
    return gmax + np.log(s) / rho, e / s


def scatter_to_vertices(
    local: np.ndarray, ids: np.ndarray, weights: np.ndarray, n: int
) -> np.ndarray:
    """``sum_i w_i * grad r_i`` on the vertices: ``local (m, p, 3)``, ``ids (m, p)``, ``w (m,)``."""
    g = (weights[:, None, None] * local).reshape(-1, 3)
    flat = ids.reshape(-1)
    out = np.empty((n, 3))
    for c in range(3):
        out[:, c] = np.bincount(flat, g[:, c], n)
    return out


def unit_normal_pullback(A, B, u, g_n):
    """For ``n = u / |u|``, ``u = A x B``: gradients w.r.t. A and B given ``dF/dn = g_n``."""
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    n = u / un
    g_u = (g_n - np.sum(g_n * n, axis=-1, keepdims=True) * n) / un
    return cross(B, g_u), cross(g_u, A)


@dataclass
class Terms:
    """Residual quantities on the active items, with their local gradients.

    Rows follow the problem's active subsets: faces ``F``, contacts ``C``,
    target vertices ``T``.
    """

    x: np.ndarray
    feat: np.ndarray  # (nF, 6): l0..l3, D0 = |Q2-Q0|, D1 = |Q3-Q1|
    feat_grad: np.ndarray  # (nF, 6, 4, 3) w.r.t. Q (slot order)
    rfeat: np.ndarray  # (nF, 6) feat - L*
    c: np.ndarray  # (nF,) diagonal distance
    c_grad: np.ndarray  # (nF, 4, 3)
    rc: np.ndarray  # (nF,) c - its set's mean
    area: np.ndarray  # (nF,)
    area_grad: np.ndarray  # (nF, 4, 3)
    amean: np.ndarray  # (nF,) mean area of each face's set
    dvec: np.ndarray  # (nT, 3) vertex - its target's foot point
    phi: np.ndarray  # (nC,)
    phi_grad: np.ndarray  # (nC, 10, 3)
    phi_ids: np.ndarray  # (nC, 10)
    rf: np.ndarray  # (nC,) the facing residual


def quad_features(Q: np.ndarray):
    """Edge lengths and diagonals of quads in slot order ``(N, 4, 3)`` and their gradients."""
    N = len(Q)
    E = np.roll(Q, -1, axis=1) - Q
    L = np.linalg.norm(E, axis=2)
    D0v, D1v = Q[:, 2] - Q[:, 0], Q[:, 3] - Q[:, 1]
    D0, D1 = np.linalg.norm(D0v, axis=1), np.linalg.norm(D1v, axis=1)
    feat = np.column_stack([L, D0, D1])
    G = np.zeros((N, 6, 4, 3))
    u = E / L[..., None]
    for j in range(4):
        G[:, j, (j + 1) % 4] += u[:, j]
        G[:, j, j] -= u[:, j]
    G[:, 4, 2] += D0v / D0[:, None]
    G[:, 4, 0] -= D0v / D0[:, None]
    G[:, 5, 3] += D1v / D1[:, None]
    G[:, 5, 1] -= D1v / D1[:, None]
    return feat, G


def contact_folds(p: CongruenceProblem, x: np.ndarray, C: np.ndarray, with_grad: bool = False):
    """Fold angles at the contacts ``C`` and (optionally) their local gradients ``(nC, 10, 3)``.

    ``phi = atan2((n_a x n_b) . t, n_a . n_b)``; ``n`` from the cross product of
    the diagonals, ``t`` the unit edge direction in face a's order.
    """
    if not len(C):
        z = np.zeros(0)
        return (z, np.zeros((0, 10, 3)), np.zeros((0, 10), np.int64)) if with_grad else (z,)
    pa, ja, pb, _ = p.pairs[C].T
    fa, fb = p.faces[pa], p.faces[pb]
    Fa, Fb = x[fa], x[fb]
    Aa, Ba = Fa[:, 2] - Fa[:, 0], Fa[:, 3] - Fa[:, 1]
    Ab, Bb = Fb[:, 2] - Fb[:, 0], Fb[:, 3] - Fb[:, 1]
    ua, ub = cross(Aa, Ba), cross(Ab, Bb)
    na = ua / np.linalg.norm(ua, axis=1, keepdims=True)
    nb = ub / np.linalg.norm(ub, axis=1, keepdims=True)
    rows = np.arange(len(pa))
    v0 = fa[rows, ja]
    v1 = fa[rows, (ja + 1) % 4]
    e = x[v1] - x[v0]
    el = np.linalg.norm(e, axis=1, keepdims=True)
    t = e / el
    a = np.einsum("ij,ij->i", na, nb)
    b = np.einsum("ij,ij->i", na, cross(nb, t))
    phi = np.arctan2(b, a)
    if not with_grad:
        return (phi,)
    den = a * a + b * b
    da = (-b / den)[:, None]
    db = (a / den)[:, None]
    g_na = da * nb + db * cross(nb, t)
    g_nb = da * na + db * cross(t, na)
    g_t = db * cross(na, nb)
    g_e = (g_t - np.sum(g_t * t, axis=1, keepdims=True) * t) / el
    gA, gB = unit_normal_pullback(Aa, Ba, ua, g_na)
    hA, hB = unit_normal_pullback(Ab, Bb, ub, g_nb)
    local = np.stack([-gA, -gB, gA, gB, -hA, -hB, hA, hB, -g_e, g_e], axis=1)
    ids = np.column_stack(
        [fa[:, 0], fa[:, 1], fa[:, 2], fa[:, 3], fb[:, 0], fb[:, 1], fb[:, 2], fb[:, 3], v0, v1]
    )
    return phi, local, ids
