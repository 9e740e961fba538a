"""The bevels of a sets mold edges: the minimax LP over the fold angles of its contacts."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from ..params import BevelMode
from .terms import (
    contact_folds,
    half_fold_means,
)

if TYPE_CHECKING:  # the problem's own modules import this one
    from .problem import CongruenceProblem


def _fold_guard_rows(
    p: CongruenceProblem, x: np.ndarray, thickness_m: float, keep: float, faces=slice(None)
):
    """Linear rows ``G beta <= h`` that keep every top edge of every element pointing the
    way its bottom edge does, at least ``keep`` of its length.

    The top face of an element is its bottom face moved by tau along the normal with
    edge i offset outward by ``delta_i = tau tan(beta_i)``, so the signed length of top
    edge j along bottom edge j is exactly linear in ``delta``: ``s_j = L_j + A_ji delta_i``.
    With ``tan(beta) ~ beta`` (|beta| well below 1 rad here), ``s_j >= keep L_j`` is
    ``-tau A_ji beta_slot(i) <= (1 - keep) L_j``.  Returns ``(G (4N, 4k) csr, h (4N,))``
    over the elements ``faces`` (default all N).
    """
    from ..elements.hexahedra import build_elements

    P = x[p.faces[faces]]
    N = len(P)
    d0 = 1e-3  # metres of offset; the top is linear in it, so any size gives A exactly

    def signed_top(bev):
        el = build_elements(P, thickness_m, bev)
        u = np.roll(el.bottom, -1, axis=1) - el.bottom
        L = np.linalg.norm(u, axis=2)
        u = u / L[..., None]
        return np.einsum("njc,njc->nj", np.roll(el.top, -1, axis=1) - el.top, u), L

    s0, L = signed_top(np.zeros((N, 4)))
    A = np.empty((N, 4, 4))  # A[f, j, i] = d s_j / d delta_i
    for i in range(4):
        bev = np.zeros((N, 4))
        bev[:, i] = np.arctan(d0 / thickness_m)
        A[:, :, i] = (signed_top(bev)[0] - s0) / d0
    slot = p.assignment.side_slot()[faces]  # (N, 4) slot of each face side
    cols = (p.labels[faces][:, None] * 4 + slot)[:, None, :].repeat(4, axis=1)  # (N, 4 j, 4 i)
    rows = np.arange(4 * N).reshape(N, 4)[:, :, None].repeat(4, axis=2)
    G = sp.csr_matrix(
        ((-thickness_m * A).ravel(), (rows.ravel(), cols.ravel())), shape=(4 * N, 4 * p.k)
    )
    h = (s0 - keep * L).ravel()  # s0 = L for the parallel top plane
    return G, h


def minimax_bevels(
    p: CongruenceProblem, x: np.ndarray, thickness_m: float | None = None, keep: float = 0.3
) -> tuple[np.ndarray, float]:
    """Cluster slot bevels that minimise the largest facing residual for the geometry ``x``.

    A small linear program (HiGHS): minimise ``t`` subject to
    ``|phi_e - beta_a - beta_b| <= t`` over every contact; with ``thickness_m``,
    also no element's top edge shorter than ``keep`` of its bottom edge (no folded
    solids, :func:`_fold_guard_rows`).  Returns the ``(k, 4)`` bevels and the
    largest facing deviation ``t / 2`` (radians).  Only for ``mold`` bevels.

    Over every contact and element of the shell; for a problem ``by_orbits``,
    one per orbit of the rotations (the others repeat their rows exactly).
    """
    from scipy.optimize import linprog

    k = p.k
    if p.by_orbits:
        C, count, faces = p.C, p.wC, p.F
    else:
        C, count, faces = np.arange(len(p.pairs)), np.ones(len(p.pairs)), slice(None)
    if p.bevel_mode is not BevelMode.MOLD or not len(C):
        return np.zeros((k, 4)), 0.0
    phi = contact_folds(p, x, C)[0]
    c = len(phi)
    nb = 4 * k
    rows = np.r_[np.arange(c), np.arange(c)]
    beta_a, beta_b = p.beta_a[C], p.beta_b[C]
    cols = np.r_[beta_a, beta_b]
    Bm = sp.csr_matrix((np.ones(2 * c), (rows, cols)), shape=(c, nb))
    ones = sp.csr_matrix(np.ones((c, 1)))
    if thickness_m is not None:
        G, h = _fold_guard_rows(p, x, thickness_m, keep, faces)
    else:
        G, h = sp.csr_matrix((0, nb)), np.zeros(0)
    # phi - B beta <= t  ->  -B beta - t <= -phi ;  B beta - phi <= t  ->  B beta - t <= phi
    A = sp.vstack(
        [
            sp.hstack([-Bm, -ones]),
            sp.hstack([Bm, -ones]),
            sp.hstack([G, sp.csr_matrix((G.shape[0], 1))]),
        ]
    ).tocsr()
    b = np.r_[-phi, phi, h]
    cost = np.zeros(nb + 1)
    cost[-1] = 1.0
    bounds = [(-1.0, 1.0)] * nb + [(0.0, None)]
    res = linprog(cost, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if not res.success:
        return None, float("inf")
    t_star = float(res.x[-1])
    # The minimax bevels are not unique: along a chain of contacts, +d on one set's
    # slot and -d on the next leaves every sum beta_a + beta_b as it is, and the
    # LP's vertex solution sits on the bounds (+-1 rad: sheared, even folded,
    # solids).  Second stage: among the minimax solutions, the bevels nearest
    # the bisectors (phi / 2 averaged over each slot's contacts), in the 1-norm.
    ref = half_fold_means(cols, np.r_[phi, phi], np.r_[count, count], nb)
    t1 = t_star * (1 + 1e-6) + 1e-9
    eye = sp.identity(nb, format="csr")
    zeros = sp.csr_matrix((c, nb))
    # |phi - B beta| <= t1 ;  s >= beta - ref ;  s >= ref - beta ; fold guard
    A2 = sp.vstack(
        [
            sp.hstack([-Bm, zeros]),
            sp.hstack([Bm, zeros]),
            sp.hstack([eye, -eye]),
            sp.hstack([-eye, -eye]),
            sp.hstack([G, sp.csr_matrix(G.shape)]),
        ]
    ).tocsr()
    b2 = np.r_[t1 - phi, t1 + phi, ref, -ref, h]
    cost2 = np.r_[np.zeros(nb), np.ones(nb)]
    res2 = linprog(
        cost2, A_ub=A2, b_ub=b2, bounds=[(-1.0, 1.0)] * nb + [(0.0, None)] * nb, method="highs"
    )
    beta = res2.x[:nb] if res2.success else res.x[:nb]
    dev = float(np.max(np.abs(phi - beta[beta_a] - beta[beta_b]))) / 2
    return beta.reshape(k, 4), dev
