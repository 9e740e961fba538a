"""Congruence and facing-angle optimization (SPEC section 6, paper eq. 14-19).

Variables ``z = [y, beta, L*]``:

* ``y``: vertex displacements in the subspace that keeps the proper
  symmetries (:class:`~fabshell.shape.symmetry.SymmetricParam`; supports stay on
  z = 0, interior supports do not move);
* ``beta``: in ``mold`` bevel mode, one bevel per cluster edge slot (4k);
* ``L*``: per cluster the 4 edge lengths and 2 diagonals of its mold (6k).

Objective (paper eq. 19), ``F_t = w_s F_s + w_a F_a + w_f F_f``:

* ``F_s`` (eq. 14): per face and slot, in the order of the face's
  correspondence to its cluster, squared differences of the edge lengths
  ``l_j``, of the angle edges ``l'_j`` (the virtual edge v_{j-1} - v_{j+1}:
  the two diagonals, each counted twice) and of the signed heights ``h_j``
  (for a quad ``h_j = (-1)^j c / 2`` to the plane midway between the
  diagonals, ``c`` the diagonal distance) from the cluster's values.  With
  ``L*`` free, its optimum is the cluster mean, as in the paper.
* ``F_a`` (eq. 15): squared distances of vertices to the design surface
  (interior vertices) or to their boundary curve (boundary and supports).
* ``F_f`` (eq. 18): ``sum (phi_e - beta_a - beta_b)^2`` over contacts,
  ``phi_e`` the fold angle between the panels, ``beta`` the two bevels.

Tolerances are constraints.  For nlopt each tolerance is one smooth
constraint, the Kreisselmeier-Steinhauser aggregate (a smooth upper bound
of the max) of the squared scaled violations, so nlopt sees a handful of
constraints with gradients of n entries (SPEC: one vector constraint per
vertex would cost a dense m x n Jacobian):

* congruence: every edge and diagonal within ``feature_m`` of ``L*``;
* planarity: every diagonal distance within ``planar_m``;
* surface: every vertex within ``surface_m`` of its target;
* facing: every ``|phi_e - beta_a - beta_b| / 2`` within ``facing_rad``;
* volume: every face area within ``area_spread`` of its cluster's mean;
* no degeneration: every face keeps ``min_area_ratio`` of its area.

:func:`optimize` runs two phases: a sparse Levenberg-Marquardt on the
tolerance-scaled residuals of the same quantities finds a feasible point
fast when there is one (measured on a c2-768 merge step: 4 iterations,
0.1 s; nlopt's MMA and CCSAQ alone still missed the congruence tolerance by
a factor of 9 after 1,000 evaluations, and SLSQP managed 2 evaluations in
114 s; see ``docs/optimizer.md``), then nlopt (MMA) minimises ``F_t`` under
the constraints from there.  Every gradient is analytic and checked against
finite differences in the tests.  Feasibility of a result is decided by
:mod:`fabshell.elements.metrics` on the solids, not here.

Why one module of ~1,260 lines: not yet split.  The cut issue 25 plans is an
``optim/`` package: the problem and its terms with their Jacobians
(``CongruenceProblem``, ~600 lines), the least-squares driver, the bevels
(minimax LP) and the one module that imports nlopt.  Every step must keep
``tests/guard_search.py`` the same to the bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..core.assignment import Assignment
from ..core.geometry import cross, diagonal_distance_grad
from ..core.mesh import QuadMesh, VertexTag
from ..core.sparse import FixedPattern, PatternLDL, SPDFactor
from ..elements.hexahedra import BevelMode
from ..elements.metrics import contacts
from ..shape.surface import DesignSurface
from ..shape.symmetry import SymmetricParam, Symmetry, contact_orbits, param_matrix
from .lsq import levenberg_marquardt


def optimization_free_mask(mesh: QuadMesh) -> np.ndarray:
    """``(n, 3) bool``: interior and boundary vertices move freely; supports in plan
    only (z = 0; their boundary curve keeps them on the support line); interior
    (point) supports do not move."""
    free = np.ones((mesh.n_vertices, 3), bool)
    sup = mesh.tags == VertexTag.SUPPORT
    free[sup, 2] = False
    free[sup & ~mesh.boundary_vertex_mask] = False
    return free


@dataclass(frozen=True)
class InternalTolerances:
    """What the optimizer aims at, SI units (``None``: not constrained).

    Kept inside the reported tolerances because the aggregates bound the max
    only approximately and the metrics are measured on the solids.
    ``nominal_feature_m`` scales the congruence residuals when congruence is
    not a constraint (the paper's criteria).
    """

    feature_m: float | None
    planar_m: float | None
    surface_m: float | None
    facing_rad: float | None
    area_spread: float | None
    min_area_ratio: float = 0.55
    nominal_feature_m: float = 1e-3


@dataclass(frozen=True)
class OptimizeOptions:
    """``algorithm``: the nlopt algorithm of the constrained phase (``LD_MMA``,
    ``LD_CCSAQ``, ``LD_SLSQP``, or ``none`` to skip it); ``polish``: run that
    phase even when the least-squares phase already met every tolerance."""

    algorithm: str = "LD_MMA"
    max_evaluations: int = 300
    max_seconds: float = 120.0
    lm_iterations: int = 40
    lsq_rounds: int = 6
    stall_iterations: int = (
        2  # a round ends when the worst violation has not fallen for this many steps
    )
    lsq_surface_pull: float = 0.3  # weight of d / tol_surface in least squares (the role of F_a)
    lm_mu0: float = 1e-3  # the first round's damping (x the diagonal of J^T J)
    lsq_wall: float = 0.0  # weight of the rows beyond the band / planarity targets (0: none)
    # return the least squares' point of least excess within the reported
    # tolerances (``give_up_limits``) when the last point misses them
    return_within: bool = False
    lm_carry_mu: bool = False  # a round starts at the damping the round before ended at
    ks_rho: float = 60.0
    w_similarity: float = 1.0
    w_approximation: float = 0.5
    w_facing: float = 1.0
    polish: bool = False
    move_bound_factor: float = 0.5  # |displacement| bound in nlopt, x mean edge length
    # Give up on a point that stays far from feasible.  ``give_up_limits``: per
    # block, the worst scaled violation (units of CongruenceProblem.worst) at
    # which the point just meets its *reported* tolerance; ``give_up_schedule``:
    # ``(steps, times)``: once the least-squares phase has taken ``steps``
    # steps, it stops if every point so far missed some reported tolerance by
    # more than ``times`` (empty: never).  The search's attempts use it: most
    # of them fail, and the hopeless ones are plain after a few steps.
    give_up_limits: tuple[tuple[str, float], ...] = ()
    give_up_schedule: tuple[tuple[int, float], ...] = ()


@dataclass(frozen=True)
class OptimizeResult:
    vertices: np.ndarray  # (n, 3)
    bevels: np.ndarray  # (k, 4) cluster slot bevels (mold mode), zeros otherwise
    mold_features: np.ndarray  # (k, 6)
    feasible: bool  # every internal tolerance met (max, not aggregate)
    worst: dict  # largest scaled violation per tolerance (<= 1: met)
    objective: float
    lm_iterations: int
    nlopt_evaluations: int
    seconds: float
    status: str
    z: np.ndarray = field(repr=False, default=None)
    gave_up: str | None = None  # why the least squares gave up early (None: they did not)
    # with a give-up schedule: (step, how many times the least infeasible point so far
    # missed a reported tolerance) after each least-squares step (the schedule's measure)
    least_excess: tuple[tuple[int, float], ...] = ()
    # ``return_within``: the point returned is the least squares' point of least
    # excess within the reported tolerances, not its last one
    returned_within: bool = False


def _half_fold_means(slot: np.ndarray, phi: np.ndarray, count: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` the bisector bevel of every slot: ``phi / 2`` averaged over the contact
    sides ``slot`` of that slot (each counted ``count`` times); 0 for an unused slot."""
    uses = np.bincount(slot, count, n)
    return np.bincount(slot, count * phi / 2, n) / np.maximum(uses, 1)


def _keeps_rotations(sym: Symmetry, x: np.ndarray, tol_rel: float = 1e-9) -> bool:
    """Whether the vertices ``x (n, 3)`` are mapped onto each other by every rotation of
    ``sym`` (to ``tol_rel`` of their span): the condition for evaluating a problem by
    orbits (a start that is not symmetric is evaluated on the whole shell)."""
    tol = tol_rel * max(float(np.ptp(x, axis=0).max()), 1.0)
    return all(
        np.abs(op.apply(x, sym.centre) - x[op.vertex_perm]).max() <= tol
        for op in sym.ops
        if op.proper
    )


def _ks(g: np.ndarray, rho: float, count: np.ndarray | None = None):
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


def _scatter(local: np.ndarray, ids: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """``sum_i w_i * grad r_i`` on the vertices: ``local (m, p, 3)``, ``ids (m, p)``, ``w (m,)``."""
    g = (weights[:, None, None] * local).reshape(-1, 3)
    flat = ids.reshape(-1)
    out = np.empty((n, 3))
    for c in range(3):
        out[:, c] = np.bincount(flat, g[:, c], n)
    return out


def _unit_normal_pullback(A, B, u, g_n):
    """For ``n = u / |u|``, ``u = A x B``: gradients w.r.t. A and B given ``dF/dn = g_n``."""
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    n = u / un
    g_u = (g_n - np.sum(g_n * n, axis=-1, keepdims=True) * n) / un
    return cross(B, g_u), cross(g_u, A)


@dataclass
class _Terms:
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


class CongruenceProblem:
    """Objective, aggregated constraints and least-squares residuals over ``z``.

    A *local* problem (``active_vertices`` given) moves only those vertices
    (and their symmetric images) and evaluates only what they touch: the
    faces around them, the contacts of those faces and of the sets whose
    bevels may change, their target distances.  The rest of the shell keeps
    its geometry, its sets their mold features and bevels, so a local
    feasible point is a feasible point of the whole shell.
    """

    def __init__(
        self,
        mesh: QuadMesh,
        design: DesignSurface,
        sym: Symmetry,
        assignment: Assignment,
        tol: InternalTolerances,
        bevel_mode: BevelMode,
        options: OptimizeOptions,
        reference_areas: np.ndarray,
        start: np.ndarray | None = None,
        mirror_symmetric: bool = False,
        active_vertices: np.ndarray | None = None,
        free_sets: np.ndarray | None = None,
        fixed_bevels: np.ndarray | None = None,
        param: SymmetricParam | None = None,
        by_orbits: bool = False,
    ):
        """``active_vertices (n,) bool``: only these vertices move (a local problem
        around a merge).  ``free_sets (k,) bool``: the sets whose mold features
        ``L*`` are variables (all their faces must be active); the others keep the
        means they have in ``start``.  ``fixed_bevels (k, 4)``: the bevels of sets
        untouched by a local problem.  ``param``: a prebuilt symmetric
        parametrisation (its matrix cached on it) shared between problems.

        ``by_orbits``: evaluate one face, contact and target vertex per orbit
        of the rotations, each counted as many times as its orbit has items.
        The vertices keep the rotations (the parametrisation), so every item
        of an orbit has the residual of its representative (the design
        surface is symmetric to round-off): the objective, the aggregated
        constraints, the maxima and the normal equations of least squares are
        those of the whole shell, for 1/g of the work.  Not with a local
        problem."""
        self.mesh = mesh
        self.design = design
        self.assignment = assignment
        self.tol = tol
        self.bevel_mode = BevelMode(bevel_mode)
        self.opt = options
        self.faces = mesh.faces
        self.N = mesh.n_faces
        self.n = mesh.n_vertices
        self.k = k = assignment.k
        self.x0 = mesh.vertices.copy() if start is None else np.asarray(start, float).copy()
        if param is None:
            param = SymmetricParam(
                sym, optimization_free_mask(mesh), proper_only=not mirror_symmetric
            )
        self.param = param
        if getattr(param, "matrix", None) is None:
            param.matrix = param_matrix(param).tocsc()
        B = param.matrix
        self.local = active_vertices is not None
        if self.local:
            col_rep = np.flatnonzero(param.active) // 3  # rep block of each column
            reps = np.unique(param.rep_of[np.asarray(active_vertices, bool)])
            B = B[:, np.isin(col_rep, reps)]
        self.B = B.tocsr()
        self.ny = self.B.shape[1]
        self.moving = (np.diff(self.B.indptr) > 0).reshape(-1, 3).any(axis=1)  # (n,)
        self.labels = labels = assignment.labels
        self.counts = np.bincount(labels, minlength=k).astype(float)
        self.Qidx = assignment.slot_vertices(self.faces)
        self.pairs = contacts(mesh)
        slot = assignment.side_slot()
        if len(self.pairs):
            pa, ja, pb, jb = self.pairs.T
            self.beta_a = labels[pa] * 4 + slot[pa, ja]
            self.beta_b = labels[pb] * 4 + slot[pb, jb]
        else:
            self.beta_a = self.beta_b = np.zeros(0, np.int64)
        self.has_target = ~((mesh.tags == VertexTag.SUPPORT) & ~mesh.boundary_vertex_mask)
        # ---- active subsets
        if self.local:
            self.F = np.flatnonzero(self.moving[self.faces].any(axis=1))
        else:
            self.F = np.arange(self.N)
        touched = np.zeros(k, bool)
        touched[labels[self.F]] = True
        self.free_sets = touched.copy() if free_sets is None else np.asarray(free_sets, bool)
        if self.local and free_sets is None:
            self.free_sets = np.zeros(k, bool)
        in_F = np.zeros(self.N, bool)
        in_F[self.F] = True
        bad = self.free_sets & (np.bincount(labels[in_F], minlength=k) < self.counts)
        if bad.any():
            raise ValueError("a free set has faces outside the active region")
        self.T = np.flatnonzero(self.has_target & (self.moving if self.local else True))
        # how many items of the whole shell each active face, contact and target stands for
        self.wF, self.wT = np.ones(len(self.F)), np.ones(len(self.T))
        self.by_orbits = (
            by_orbits and not self.local and sym.g > 1 and _keeps_rotations(sym, self.x0)
        )
        if self.by_orbits:  # every face, target and contact is active: take their orbits
            self.F, self.wF = sym.orbit_rep, sym.orbit_sizes.astype(float)
            self.T, sizes = np.unique(sym.vertex_rep[self.T], return_counts=True)
            self.wT = sizes.astype(float)
        self.fixed_bevels = (
            np.zeros((k, 4)) if fixed_bevels is None else np.asarray(fixed_bevels, float)
        )
        mold = self.bevel_mode is BevelMode.MOLD
        self.bevel_sets = touched if (mold and self.local) else np.full(k, mold)
        self.bevel_col = np.full(4 * k, -1, np.int64)
        free_slots = np.repeat(self.bevel_sets, 4)
        self.nbeta = int(free_slots.sum())
        self.bevel_col[free_slots] = np.arange(self.nbeta)
        if len(self.pairs):
            cmask = in_F[self.pairs[:, 0]] | in_F[self.pairs[:, 2]]
            cmask |= free_slots[self.beta_a] | free_slots[self.beta_b]
            self.C = np.flatnonzero(cmask)
        else:
            self.C = np.zeros(0, np.int64)
        self.wC = np.ones(len(self.C))
        if self.by_orbits and len(self.C):
            self.C, sizes = contact_orbits(sym, mesh)
            self.wC = sizes.astype(float)
        self.nL = 6 * int(self.free_sets.sum())
        self.nz = self.ny + self.nbeta + self.nL
        self.L_col = np.full(k, -1, np.int64)
        self.L_col[self.free_sets] = np.arange(int(self.free_sets.sum()))
        # means of the sets at the start (kept for fixed sets)
        Q0 = self.x0[self.Qidx]
        f0 = _features(Q0)[0]
        self.mean0 = np.stack(
            [np.bincount(labels, f0[:, c], k) / self.counts for c in range(6)], axis=1
        )
        from ..core.geometry import diagonal_distance, face_areas

        self.cmean0 = np.bincount(labels, diagonal_distance(Q0), k) / self.counts
        self.amean0 = np.bincount(labels, face_areas(Q0), k) / self.counts
        self.ref_area = reference_areas
        self.l_mean = mesh.mean_edge_length()
        self.f_scale = max(self.N, 1) * 1e-6  # F_t in units of 1 mm^2 per face
        self.feat_weight = np.array([1, 1, 1, 1, 2, 2], float)  # diagonals count twice in F_s
        self._key = None
        self._terms = None
        self._jac_pattern: FixedPattern | None = None

    # ------------------------------------------------------------ unpacking
    def vertices(self, z) -> np.ndarray:
        return self.x0 + (self.B @ z[: self.ny]).reshape(-1, 3)

    def slot_bevels(self, z) -> np.ndarray:
        """``(k, 4)`` bevels of every set slot (free ones from ``z``)."""
        if self.bevel_mode is not BevelMode.MOLD:
            return np.zeros((self.k, 4))
        b = self.fixed_bevels.reshape(-1).copy()
        sel = self.bevel_col >= 0
        b[sel] = z[self.ny + self.bevel_col[sel]]
        return b.reshape(self.k, 4)

    def mold_features(self, z) -> np.ndarray:
        L = self.mean0.copy()
        L[self.free_sets] = z[self.ny + self.nbeta :].reshape(-1, 6)
        return L

    def initial_z(self) -> np.ndarray:
        """No displacement, least-squares bevels for the free slots, the sets' mean features."""
        return np.concatenate(
            [np.zeros(self.ny), self._lsq_bevels(self.x0), self.mean0[self.free_sets].reshape(-1)]
        )

    def _lsq_bevels(self, x) -> np.ndarray:
        """Free slot bevels minimising ``sum (phi - b_a - b_b)^2`` over the active contacts,
        nearest the bisectors (``phi / 2`` averaged over each slot's contacts).

        The sums fix the bevels only up to ``+d`` on one set's slot and ``-d`` on
        the next along chains of contacts; that null space is taken from the
        bisectors, not from the bevels of the last state.  Anchored on the last
        state, a search carried what each attempt left in it from merge to
        merge: bevels drifted to 1.5 rad and more (c2-3072, k = 541), well
        inside the facing model (linear in the bevels) but folding solids on
        the next attempt, after which every merge failed its measure.
        """
        if self.nbeta == 0:
            return np.zeros(0)
        phi = _fold(self, x, self.C)[0]
        if not len(phi):
            return np.zeros(self.nbeta)
        slots = np.r_[self.beta_a[self.C], self.beta_b[self.C]]  # both sides of every contact
        rows = np.tile(np.arange(len(phi)), 2)
        col = self.bevel_col[slots]
        free = col >= 0
        # fixed slots go to the right-hand side
        rhs = phi - np.bincount(rows[~free], self.fixed_bevels.reshape(-1)[slots[~free]], len(phi))
        A = sp.csr_matrix(
            (np.ones(int(free.sum())), (rows[free], col[free])), shape=(len(phi), self.nbeta)
        )
        # the bisector of every free slot: the least-norm correction from it
        x0 = _half_fold_means(
            col[free], np.r_[phi, phi][free], np.tile(self.wC, 2)[free], self.nbeta
        )
        # the correction of least norm: normal equations with a tiny ridge (their
        # null space gets no component from A^T r); a direct solve, 10x faster
        # than LSQR here (c2-768: 1.3 ms against 13 ms) and within 1e-6 rad of it
        W = sp.diags(self.wC)
        M = A.T @ W @ A + 1e-10 * sp.identity(self.nbeta)
        return x0 + SPDFactor(M, None).solve(A.T @ (self.wC * (rhs - A @ x0)))

    # -------------------------------------------------------------- terms
    def _set_means(self, values: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """Per-set means: fixed ones from the start, free ones from the active faces."""
        lab = self.labels[self.F]
        m = fixed.copy()
        free = self.free_sets
        if free.any():
            sums = np.bincount(lab, self.wF * values, self.k)
            m[free] = sums[free] / self.counts[free]
        return m

    def terms(self, z) -> _Terms:
        key = z.tobytes()
        if key == self._key:
            return self._terms
        x = self.vertices(z)
        F = self.F
        lab = self.labels[F]
        Q = x[self.Qidx[F]]
        feat, feat_grad = _features(Q)
        rfeat = feat - self.mold_features(z)[lab]
        c, c_grad = diagonal_distance_grad(Q)
        rc = c - self._set_means(c, self.cmean0)[lab]
        D0, D1 = Q[:, 2] - Q[:, 0], Q[:, 3] - Q[:, 1]
        Av = 0.5 * cross(D0, D1)
        area = np.linalg.norm(Av, axis=1)
        nA = Av / area[:, None]
        gD0 = 0.5 * cross(D1, nA)
        gD1 = 0.5 * cross(nA, D0)
        area_grad = np.zeros((len(F), 4, 3))
        area_grad[:, 2] += gD0
        area_grad[:, 0] -= gD0
        area_grad[:, 3] += gD1
        area_grad[:, 1] -= gD1
        amean = self._set_means(area, self.amean0)[lab]
        xt = x[self.T]
        dvec = xt - self.design.foot_points(xt, self.T)
        phi, phi_grad, phi_ids = _fold(self, x, self.C, with_grad=True)
        beta = self.slot_bevels(z).reshape(-1)
        if self.bevel_mode is BevelMode.MOLD:
            rf = phi - beta[self.beta_a[self.C]] - beta[self.beta_b[self.C]]
        elif self.bevel_mode is BevelMode.PRISM:
            rf = phi.copy()
        else:
            rf = np.zeros_like(phi)
        t = _Terms(
            x,
            feat,
            feat_grad,
            rfeat,
            c,
            c_grad,
            rc,
            area,
            area_grad,
            amean,
            dvec,
            phi,
            phi_grad,
            phi_ids,
            rf,
        )
        self._key, self._terms = key, t
        return t

    def _pack(self, Gx, g_rf=None, gL=None) -> np.ndarray:
        """Gradient w.r.t. z from a vertex gradient ``(n, 3)``, the gradient w.r.t.
        the facing residuals ``rf`` (for the bevels) and a ``(k, 6)`` feature gradient."""
        out = [self.B.T @ Gx.reshape(-1)]
        if self.nbeta:
            gb = np.zeros(self.nbeta)
            if g_rf is not None:
                for b in (self.beta_a[self.C], self.beta_b[self.C]):
                    col = self.bevel_col[b]
                    free = col >= 0
                    gb -= np.bincount(col[free], g_rf[free], self.nbeta)
            out.append(gb)
        if gL is None:
            out.append(np.zeros(self.nL))
        else:
            out.append(np.asarray(gL).reshape(self.k, 6)[self.free_sets].reshape(-1))
        return np.concatenate(out)

    def _feat_grads(self, t: _Terms, w: np.ndarray):
        """Vertex gradient and ``(k, 6)`` L* gradient of ``sum w * rfeat`` (``w (nF, 6)``)."""
        GQ = np.einsum("nf,nfij->nij", w, t.feat_grad)
        Gx = _scatter(GQ, self.Qidx[self.F], np.ones(len(self.F)), self.n)
        lab = self.labels[self.F]
        gL = -np.stack([np.bincount(lab, w[:, c], self.k) for c in range(6)], axis=1)
        return Gx, gL

    # ------------------------------------------------------------- objective
    def objective(self, z, grad=None) -> float:
        """F_t over the active items (for a local problem: F_t minus a constant)."""
        t = self.terms(z)
        o = self.opt
        wF, wT, wC = self.wF, self.wT, self.wC
        Fs = float(wF @ (t.rfeat**2 @ self.feat_weight) + wF @ t.rc**2)
        Fa = float(wT @ np.sum(t.dvec**2, axis=1))
        Ff = float(wC @ t.rf**2) if self.bevel_mode is BevelMode.MOLD else 0.0
        F = (o.w_similarity * Fs + o.w_approximation * Fa + o.w_facing * Ff) / self.f_scale
        if grad is not None and grad.size:
            s = 1.0 / self.f_scale
            Gx, gL = self._feat_grads(
                t, o.w_similarity * s * 2 * wF[:, None] * self.feat_weight * t.rfeat
            )
            # h-term: sum (c_f - cbar)^2; the mean's own derivative cancels
            Gx += _scatter(t.c_grad, self.Qidx[self.F], o.w_similarity * s * 2 * wF * t.rc, self.n)
            Gx[self.T] += o.w_approximation * s * 2 * wT[:, None] * t.dvec
            g_rf = None
            if self.bevel_mode is BevelMode.MOLD and len(t.rf):
                g_rf = o.w_facing * s * 2 * wC * t.rf
                Gx += _scatter(t.phi_grad, t.phi_ids, g_rf, self.n)
            grad[:] = self._pack(Gx, g_rf, gL)
        return F

    # ----------------------------------------------------------- constraints
    def constraint_names(self) -> list[str]:
        tl = self.tol
        names = []
        if tl.feature_m is not None:
            names.append("congruence")
        if tl.planar_m is not None:
            names.append("planarity")
        if tl.surface_m is not None and len(self.T):
            names.append("surface")
        if tl.facing_rad is not None and self.bevel_mode is not BevelMode.EXACT and len(self.C):
            names.append("facing")
        if tl.area_spread is not None:
            names.append("volume")
        names.append("area")
        return names

    def scaled_violations(self, z) -> dict[str, np.ndarray]:
        """Per tolerance, the ratio |quantity| / tolerance of every active item (<= 1: met)."""
        t = self.terms(z)
        tl = self.tol
        out = {}
        if tl.feature_m is not None:
            out["congruence"] = np.abs(t.rfeat).reshape(-1) / tl.feature_m
        if tl.planar_m is not None:
            out["planarity"] = np.abs(t.c) / tl.planar_m
        if tl.surface_m is not None:
            out["surface"] = np.linalg.norm(t.dvec, axis=1) / tl.surface_m
        if tl.facing_rad is not None and self.bevel_mode is not BevelMode.EXACT:
            out["facing"] = np.abs(t.rf) / (2 * tl.facing_rad)
        if tl.area_spread is not None:
            out["volume"] = np.abs(t.area / t.amean - 1) / tl.area_spread
        out["area"] = tl.min_area_ratio / (t.area / self.ref_area[self.F])
        return out

    def worst(self, z) -> dict[str, float]:
        return {k: float(v.max()) if v.size else 0.0 for k, v in self.scaled_violations(z).items()}

    def feasible(self, z) -> bool:
        return all(v <= 1.0 for v in self.worst(z).values())

    def constraints(self, result, z, grad=None):
        """nlopt vector constraint: ``result[i] <= 0`` for each of :meth:`constraint_names`."""
        t = self.terms(z)
        rho = self.opt.ks_rho
        want = grad is not None and grad.size > 0
        QF = self.Qidx[self.F]
        for i, name in enumerate(self.constraint_names()):
            gx = g_rf = gL = None
            if name == "congruence":
                tol2 = self.tol.feature_m**2
                val, w = _ks((t.rfeat**2 / tol2).reshape(-1) - 1, rho, np.repeat(self.wF, 6))
                if want:
                    gx, gL = self._feat_grads(t, w.reshape(-1, 6) * 2 * t.rfeat / tol2)
            elif name == "planarity":
                tol2 = self.tol.planar_m**2
                val, w = _ks(t.c**2 / tol2 - 1, rho, self.wF)
                if want:
                    gx = _scatter(t.c_grad, QF, w * 2 * t.c / tol2, self.n)
            elif name == "surface":
                tol2 = self.tol.surface_m**2
                val, w = _ks(np.sum(t.dvec**2, axis=1) / tol2 - 1, rho, self.wT)
                if want:
                    gx = np.zeros((self.n, 3))
                    gx[self.T] = (w * 2 / tol2)[:, None] * t.dvec
            elif name == "facing":
                tol2 = (2 * self.tol.facing_rad) ** 2
                val, w = _ks(t.rf**2 / tol2 - 1, rho, self.wC)
                if want:
                    g_rf = w * 2 * t.rf / tol2
                    gx = _scatter(t.phi_grad, t.phi_ids, g_rf, self.n)
                    if self.bevel_mode is not BevelMode.MOLD:
                        g_rf = None
            elif name == "volume":
                ts = self.tol.area_spread
                q = t.area / t.amean - 1
                val, w = _ks((q / ts) ** 2 - 1, rho, self.wF)
                if want:
                    wq = w * 2 * q / ts**2
                    lab = self.labels[self.F]
                    # free sets: dq_f/dA_g = delta_fg / Abar - A_f / (Abar^2 n_c) for g in f's
                    # set (each active face g standing for wF_g faces of the set)
                    amean_set = self._set_means(t.area, self.amean0)
                    corr = np.bincount(lab, wq * t.area, self.k) / (amean_set**2 * self.counts)
                    corr = np.where(self.free_sets, corr, 0.0)
                    gx = _scatter(t.area_grad, QF, wq / t.amean - self.wF * corr[lab], self.n)
            else:  # area: keep min_area_ratio of the reference area
                m = self.tol.min_area_ratio
                ref = self.ref_area[self.F]
                val, w = _ks((m - t.area / ref) / m, rho, self.wF)
                if want:
                    gx = _scatter(t.area_grad, QF, -w / (m * ref), self.n)
            result[i] = val
            if want:
                grad[i, :] = self._pack(gx, g_rf, gL)
        return result

    # ------------------------------------------------------- least squares
    # Residual blocks of the feasibility phase, each scaled by its tolerance.
    # Equalities (congruence, planarity) are plain; the band constraints
    # (surface, facing, area) are hinges that vanish inside ``DEAD_ZONE`` of
    # their tolerance, so that least squares spends no effort on them there.
    # ``lsq_weights`` are raised on blocks still violated after a round
    # (iteratively reweighted least squares towards the min-max).
    DEAD_ZONE = 0.6

    def lsq_block_names(self) -> list[str]:
        tl = self.tol
        names = ["congruence"]
        if tl.planar_m is not None:
            names.append("planarity")
        if tl.facing_rad is not None and self.bevel_mode is not BevelMode.EXACT and len(self.C):
            names.append("facing")
        if tl.surface_m is not None and len(self.T):
            names.append("surface")
        if tl.area_spread is not None and tl.feature_m is None:
            names.append("volume")
        names.append("area")
        return names

    def _blocks(self, z, want_jac: bool):
        """Per block: ``(name, values (m,), (local grads, vertex ids, row scale, z-columns))``."""
        t = self.terms(z)
        tl = self.tol
        w = getattr(self, "lsq_weights", {})
        out = []
        dz = self.DEAD_ZONE
        F = self.F
        QF = self.Qidx[F]
        nF = len(F)
        # rows of an orbit's representative stand for the orbit: sqrt of its size
        rF, rT, rC = np.sqrt(self.wF), np.sqrt(self.wT), np.sqrt(self.wC)

        def hinge(v):
            a = np.abs(v)
            return np.sign(v) * np.maximum(a - dz, 0.0), (a > dz).astype(float)

        for name in self.lsq_block_names():
            wt = float(w.get(name, 1.0))
            jac = None
            if name == "congruence":
                ft = tl.feature_m if tl.feature_m is not None else tl.nominal_feature_m
                sw = np.tile(np.sqrt(self.feat_weight), nF) * np.repeat(rF, 6) * wt / ft
                vals = t.rfeat.reshape(-1) * sw
                if want_jac:
                    col = self.L_col[self.labels[F]]
                    free = np.repeat(col >= 0, 6)
                    cols = self.ny + self.nbeta + (col[:, None] * 6 + np.arange(6)).reshape(-1)
                    jac = (
                        t.feat_grad.reshape(nF * 6, 4, 3),
                        np.repeat(QF, 6, axis=0),
                        sw,
                        [(cols, -sw, free)],
                    )
            elif name == "planarity":
                sc = rF * wt / tl.planar_m
                vals = t.c * sc
                if want_jac:
                    jac = (t.c_grad, QF, sc, [])
            elif name == "facing":
                h, d = hinge(t.rf / (2 * tl.facing_rad))
                vals = rC * wt * h
                if want_jac:
                    jac = self._facing_jac(t, rC * wt * d / (2 * tl.facing_rad))
            elif name == "surface":
                # the band's hinge, plus a weak pull towards the surface (the role
                # of F_a) so that vertices do not use up the band needlessly
                dist = np.linalg.norm(t.dvec, axis=1)
                h, d = hinge(dist / tl.surface_m)
                pull = self.opt.lsq_surface_pull
                m = len(dist)
                vals = np.tile(rT, 2) * np.concatenate([wt * h, pull * dist / tl.surface_m])
                if want_jac:
                    unit = t.dvec / np.maximum(dist, 1e-300)[:, None]
                    local = np.concatenate([unit, unit])[:, None, :]
                    ids = np.concatenate([self.T, self.T])[:, None]
                    scale = np.tile(rT, 2) * np.concatenate(
                        [wt * d / tl.surface_m, np.full(m, pull / tl.surface_m)]
                    )
                    jac = (local, ids, scale, [])
            elif name == "volume":
                h, d = hinge((t.area / t.amean - 1) / tl.area_spread)
                vals = rF * wt * h
                if want_jac:
                    jac = (t.area_grad, QF, rF * wt * d / (t.amean * tl.area_spread), [])
            else:  # area: at least min_area_ratio of the reference area
                m = tl.min_area_ratio
                ref = self.ref_area[F]
                viol = (
                    np.maximum((m + 0.05) - t.area / ref, 0.0) / 0.05
                )  # starts 5 % above the limit
                vals = rF * wt * viol
                if want_jac:
                    jac = (t.area_grad, QF, -rF * wt * (viol > 0) / (0.05 * ref), [])
            out.append((name, vals, jac))
        wall = self.opt.lsq_wall
        if wall > 0:
            out.extend(self._wall_blocks(t, wall, want_jac))
        return out

    def _facing_jac(self, t: _Terms, scale: np.ndarray):
        """The Jacobian block of rows ``scale * rf`` over the contacts: the fold
        angles' local gradients, and with mold bevels ``-scale`` on the two bevel
        columns of each contact (``rf`` = fold - bevel sum)."""
        extra = []
        if self.bevel_mode is BevelMode.MOLD:
            for b in (self.beta_a[self.C], self.beta_b[self.C]):
                col = self.bevel_col[b]
                extra.append((self.ny + col, -scale, col >= 0))
        return (t.phi_grad, t.phi_ids, scale, extra)

    def _wall_blocks(self, t: _Terms, wall: float, want_jac: bool):
        """Steep rows ``wall * (|v| - 1)+`` beyond the internal target of the band
        and planarity tolerances (``v`` their scaled violations): least squares
        then does not buy congruence with a vertex pushed off the surface or a
        face bent out of plane beyond its target."""
        tl = self.tol
        QF = self.Qidx[self.F]
        rF, rT, rC = np.sqrt(self.wF), np.sqrt(self.wT), np.sqrt(self.wC)
        out = []

        def rows(v, dv_scale, r):
            a = np.abs(v)
            on = a > 1.0
            return wall * r * np.sign(v) * np.maximum(a - 1.0, 0.0), wall * r * on * dv_scale

        if tl.planar_m is not None:
            vals, sc = rows(t.c / tl.planar_m, 1.0 / tl.planar_m, rF)
            out.append(("planarity wall", vals, (t.c_grad, QF, sc, []) if want_jac else None))
        names = self.lsq_block_names()
        if "facing" in names:
            vals, sc = rows(t.rf / (2 * tl.facing_rad), 1.0 / (2 * tl.facing_rad), rC)
            out.append(("facing wall", vals, self._facing_jac(t, sc) if want_jac else None))
        if "surface" in names:
            dist = np.linalg.norm(t.dvec, axis=1)
            vals, sc = rows(dist / tl.surface_m, 1.0 / tl.surface_m, rT)
            jac = None
            if want_jac:
                unit = t.dvec / np.maximum(dist, 1e-300)[:, None]
                jac = (unit[:, None, :], self.T[:, None], sc, [])
            out.append(("surface wall", vals, jac))
        return out

    def residuals(self, z) -> np.ndarray:
        return np.concatenate([v for _, v, _ in self._blocks(z, False)])

    def jacobian(self, z) -> sp.csr_matrix:
        """Sparse Jacobian of :meth:`residuals` w.r.t. ``z`` (its pattern is fixed for
        the problem and assembled once, :class:`fabshell.core.sparse.FixedPattern`)."""
        blocks = self._blocks(z, True)
        vals_x, vals_z = [], []
        for _, _, (local, _, scale, extra) in blocks:
            vals_x.append((scale[:, None, None] * local).reshape(-1))
            vals_z.extend(v[keep] for _, v, keep in extra)
        if self._jac_pattern is None:
            self._jac_pattern = self._pattern(blocks)
        return self._jac_pattern.matrix(
            np.concatenate(vals_x), np.concatenate(vals_z) if vals_z else np.zeros(0)
        )

    def _pattern(self, blocks) -> FixedPattern:
        rows_x, cols_x, rows_z, cols_z = [], [], [], []
        r0 = 0
        for _, vals, (_, ids, _, extra) in blocks:
            m, p = ids.shape
            rows_x.append(np.repeat(r0 + np.arange(m), p * 3))
            cols_x.append((3 * ids[:, :, None] + np.arange(3)).reshape(-1))
            for cols, _, keep in extra:
                rows_z.append((r0 + np.arange(m))[keep])
                cols_z.append(cols[keep])
            r0 += len(vals)
        empty = np.zeros(0, np.int64)
        return FixedPattern(
            np.concatenate(rows_x),
            np.concatenate(cols_x),
            self.B,
            np.concatenate(rows_z) if rows_z else empty,
            np.concatenate(cols_z) if cols_z else empty,
            (r0, self.nz),
        )


def _features(Q: np.ndarray):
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


def _fold(p: CongruenceProblem, x: np.ndarray, C: np.ndarray, with_grad: bool = False):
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
    gA, gB = _unit_normal_pullback(Aa, Ba, ua, g_na)
    hA, hB = _unit_normal_pullback(Ab, Bb, ub, g_nb)
    local = np.stack([-gA, -gB, gA, gB, -hA, -hB, hA, hB, -g_e, g_e], axis=1)
    ids = np.column_stack(
        [fa[:, 0], fa[:, 1], fa[:, 2], fa[:, 3], fb[:, 0], fb[:, 1], fb[:, 2], fb[:, 3], v0, v1]
    )
    return phi, local, ids


def optimize(
    problem: CongruenceProblem, z0: np.ndarray | None = None, progress=None
) -> OptimizeResult:
    """Least squares to a feasible point, then nlopt on ``F_t`` under the constraints.

    The nlopt phase runs when the least-squares phase did not meet every
    tolerance (it may still get there: the aggregates target the max, least
    squares the sum), or always with ``options.polish``.  The best point
    seen (feasible with the lowest ``F_t``, else the least infeasible) is
    returned; with ``options.return_within``, when that point misses a
    reported tolerance (``give_up_limits``) and a least-squares point met
    them all, that point (of least excess) instead (``returned_within``).
    """
    p = problem
    t0 = time.perf_counter()
    z = p.initial_z() if z0 is None else np.asarray(z0, float).copy()
    p.lsq_weights = {}
    lm_iterations = 0
    w0 = p.worst(z)
    best_worst = max(w0.values())
    stalled_rounds = 0
    limits = dict(p.opt.give_up_limits) if p.opt.give_up_schedule else {}
    # the least, over the points so far, of the largest worst / limit: how many
    # times the least infeasible point missed a reported tolerance
    least_excess, least_worst = excess(w0, limits), w0
    excess_steps: list[tuple[int, float]] = []
    # The point of least excess over the *reported* tolerances among those the
    # least squares reached.  The rounds aim at the internal targets, inside those
    # tolerances, and a reweighted round can leave a point that met them for one
    # that misses them (c2-3072: 23 of 40 final-pass merges); that point is
    # returned instead of the last one when only it meets them.
    within = _Within(dict(p.opt.give_up_limits) if p.opt.return_within else {})
    within.offer(z, w0)
    gave_up = None
    # one factorisation object for every round: the pattern of J^T J changes
    # only where hinges switch on, so most steps are numeric refactorisations
    ldl = PatternLDL()
    mu0 = p.opt.lm_mu0
    # Rounds of least squares.  A round ends when the largest scaled violation
    # stops falling (least squares minimises the sum, not the max); then the
    # blocks still violated weigh three times more (reweighted least squares
    # towards the min-max).  Two rounds without progress end the phase.
    for _round in range(p.opt.lsq_rounds):
        history: list[float] = []

        def stalled(it, zz, history=history, done_before=lm_iterations):
            nonlocal gave_up, least_excess, least_worst
            w = p.worst(zz)
            within.offer(zz, w)
            history.append(max(w.values()))
            if limits:
                e = excess(w, limits)
                if e < least_excess:
                    least_excess, least_worst = e, w
                steps = done_before + it
                excess_steps.append((steps, least_excess))
                for after, times in p.opt.give_up_schedule:
                    if steps >= after and least_excess > times:
                        gave_up = _give_up_reason(steps, times, least_worst, limits)
                        return True
            n = p.opt.stall_iterations
            return len(history) > n and history[-1] > 0.98 * min(history[:-n])

        lm = levenberg_marquardt(
            p.residuals,
            p.jacobian,
            z,
            done=lambda zz, rr: p.feasible(zz),
            ldl=ldl,
            give_up=stalled,
            mu0=mu0,
            max_iterations=p.opt.lm_iterations,
            max_seconds=max(p.opt.max_seconds - (time.perf_counter() - t0), 1.0),
            progress=progress,
        )
        z = lm.z
        lm_iterations += lm.iterations
        if p.opt.lm_carry_mu:
            mu0 = max(lm.mu, p.opt.lm_mu0)
        if gave_up is not None:
            break
        worst = p.worst(z)
        w = max(worst.values())
        bad = [b for b in p.lsq_block_names() if worst.get(b, 0.0) > 1.0]
        if not bad or time.perf_counter() - t0 > p.opt.max_seconds:
            break
        if w < 0.97 * best_worst:
            best_worst, stalled_rounds = w, 0
        else:
            stalled_rounds += 1
            if stalled_rounds >= 2:
                break
        for b in bad:  # weigh the blocks still violated more, and go on
            p.lsq_weights[b] = p.lsq_weights.get(b, 1.0) * 3.0
    z = lm.z
    feasible = p.feasible(z)
    evals = 0
    status = f"least squares: {lm.stopped}" + (f" ({gave_up})" if gave_up else "")
    worst_now = max(p.worst(z).values())
    if (
        p.opt.algorithm != "none"
        and gave_up is None
        and (p.opt.polish or (not feasible and worst_now < 5.0))
    ):
        z2, evals, st2 = _nlopt_phase(p, z, time.perf_counter() - t0, progress)
        f2 = p.feasible(z2)
        if f2 or not feasible:
            if f2 or max(p.worst(z2).values()) < worst_now:
                z, feasible = z2, f2
        status += f"; nlopt {p.opt.algorithm}: {st2}"
    returned_within = (
        p.opt.return_within
        and gave_up is None
        and within.z is not None
        and not within.meets(p.worst(z))
    )
    if returned_within:
        z = within.z
        feasible = p.feasible(z)
        status += "; returned the point within the reported tolerances (the last one misses them)"
    return OptimizeResult(
        vertices=p.vertices(z),
        bevels=p.slot_bevels(z).copy(),
        mold_features=p.mold_features(z).copy(),
        feasible=bool(feasible),
        worst=p.worst(z),
        objective=float(p.objective(z)),
        lm_iterations=lm_iterations,
        nlopt_evaluations=evals,
        seconds=time.perf_counter() - t0,
        status=status,
        z=z,
        gave_up=gave_up,
        least_excess=tuple(excess_steps),
        returned_within=bool(returned_within),
    )


class _Within:
    """The first point offered that meets every reported tolerance in the
    optimizer's terms (``worst[b] <= reported[b]`` for each reported block, and
    the collapse guard ``area <= 1``), then any with a smaller excess.  Whether
    it is a result is decided by the measure of its solids, not here."""

    def __init__(self, reported: dict[str, float]):
        self.reported = reported
        self.z: np.ndarray | None = None
        self.excess = np.inf

    def meets(self, worst: dict[str, float]) -> bool:
        return (
            bool(self.reported)
            and excess(worst, self.reported) <= 1.0
            and worst.get("area", 0.0) <= 1.0
        )

    def offer(self, z: np.ndarray, worst: dict[str, float]) -> None:
        if self.meets(worst):
            e = excess(worst, self.reported)
            if e < self.excess:
                self.z, self.excess = np.array(z, copy=True), e


def excess(worst: dict[str, float], limits: dict[str, float]) -> float:
    """The largest ``worst[b] / limits[b]`` over the limited blocks (0 with none)."""
    return max((worst[b] / lim for b, lim in limits.items() if b in worst), default=0.0)


def _give_up_reason(
    steps: int, times: float, worst: dict[str, float], limits: dict[str, float]
) -> str:
    over = sorted(
        (b for b, lim in limits.items() if worst.get(b, 0.0) > times * lim),
        key=lambda b: -worst[b] / limits[b],
    )
    return (
        f"gave up after {steps} steps: the least infeasible point missed "
        + ", ".join(f"{b} {worst[b] / limits[b]:.3g} times" for b in over)
        + f" (more than {times:g} times its tolerance)"
    )


def _nlopt_phase(p: CongruenceProblem, z0: np.ndarray, elapsed: float, progress=None):
    import nlopt

    names = p.constraint_names()
    bound = p.opt.move_bound_factor * p.l_mean
    lb = np.concatenate([np.full(p.ny, -bound), np.full(p.nbeta, -1.0), np.full(p.nL, 0.0)])
    ub = np.concatenate(
        [np.full(p.ny, bound), np.full(p.nbeta, 1.0), np.full(p.nL, 10 * p.l_mean + 1)]
    )
    z0 = np.clip(z0, lb, ub)
    o = nlopt.opt(getattr(nlopt, p.opt.algorithm), p.nz)
    o.set_lower_bounds(lb)
    o.set_upper_bounds(ub)
    best = {
        "z": z0.copy(),
        "feasible": p.feasible(z0),
        "f": p.objective(z0),
        "worst": max(p.worst(z0).values()),
        "n": 0,
    }
    t0 = time.perf_counter()

    def obj(z, grad):
        f = p.objective(z, grad)
        best["n"] += 1
        w = max(p.worst(z).values())
        feas = w <= 1.0
        if (feas and (not best["feasible"] or f < best["f"])) or (
            not best["feasible"] and not feas and w < best["worst"]
        ):
            best.update(z=z.copy(), feasible=feas, f=f, worst=w)
        if progress and best["n"] % 20 == 0:
            progress(f"nlopt {p.opt.algorithm}: evaluation {best['n']}, worst {w:.3f}, F {f:.4g}")
        if feas and not p.opt.polish:
            raise nlopt.ForcedStop
        if time.perf_counter() - t0 + elapsed > p.opt.max_seconds:
            raise nlopt.ForcedStop
        return f

    o.set_min_objective(obj)
    o.add_inequality_mconstraint(lambda r, z, g: p.constraints(r, z, g), np.full(len(names), 1e-9))
    o.set_maxeval(p.opt.max_evaluations)
    o.set_ftol_rel(1e-9)
    if p.opt.algorithm in ("LD_MMA", "LD_CCSAQ"):
        o.set_param("dual_ftol_rel", 1e-8)
    try:
        o.optimize(z0)
        status = str(o.last_optimize_result())
    except nlopt.ForcedStop:
        status = "stopped"
    except (RuntimeError, ValueError) as exc:
        status = f"error {exc.__class__.__name__}"
    return best["z"], best["n"], status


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
    phi = _fold(p, x, C)[0]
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
    ref = _half_fold_means(cols, np.r_[phi, phi], np.r_[count, count], nb)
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
