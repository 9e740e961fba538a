"""The congruence problem: its variables, active items and measures (SPEC section 6,
paper eq. 14-19).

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

:func:`fabshell.optim.solve.optimize` runs two phases: a sparse Levenberg-Marquardt on the
tolerance-scaled residuals of the same quantities finds a feasible point
fast when there is one (measured on a c2-768 merge step: 4 iterations,
0.1 s; nlopt's MMA and CCSAQ alone still missed the congruence tolerance by
a factor of 9 after 1,000 evaluations, and SLSQP managed 2 evaluations in
114 s; see ``docs/optimizer.md``), then nlopt (MMA) minimises ``F_t`` under
the constraints from there.  Every gradient is analytic and checked against
finite differences in the tests.  Feasibility of a result is decided by
:mod:`fabshell.elements.metrics` on the solids, not here.

``CongruenceProblem.__init__`` is ~140 lines: it sets up the active subsets
(faces, contacts, targets, free sets, bevel columns) that every term and
row reads, in the order they depend on each other; cut into helpers it
would pass a dozen arrays between them.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..core.assignment import Assignment
from ..core.geometry import cross, diagonal_distance_grad
from ..core.mesh import QuadMesh, VertexTag
from ..core.sparse import FixedPattern, SPDFactor
from ..elements.metrics import contacts
from ..params import BevelMode
from ..shape.surface import DesignSurface
from ..shape.symmetry import SymmetricParam, Symmetry, contact_orbits, param_matrix
from .options import InternalTolerances, OptimizeOptions, optimization_free_mask
from .rows import ResidualRows
from .smooth import SmoothFunctions
from .terms import (
    Terms,
    contact_folds,
    half_fold_means,
    keeps_rotations,
    quad_features,
    scatter_to_vertices,
)


class CongruenceProblem(ResidualRows, SmoothFunctions):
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
        free_touched: bool = False,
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
        problem.

        ``free_touched`` (a local problem): every set with a moving face gets
        free mold features (``free_sets`` is then ignored); its faces that do not
        move are held but evaluated, so its mold stays congruent to all of its
        faces."""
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
        in_F = self.moving[self.faces].any(axis=1) if self.local else np.ones(self.N, bool)
        touched = np.zeros(k, bool)
        touched[labels[in_F]] = True
        if self.local and free_touched:
            self.free_sets = touched.copy()
            # a free set's faces that do not move stay in the problem, held: its
            # mold must stay congruent to them (and its means include them)
            in_F |= self.free_sets[labels]
        elif self.local:
            self.free_sets = np.zeros(k, bool) if free_sets is None else np.asarray(free_sets, bool)
        else:
            self.free_sets = touched.copy() if free_sets is None else np.asarray(free_sets, bool)
        self.F = np.flatnonzero(in_F)
        bad = self.free_sets & (np.bincount(labels[in_F], minlength=k) < self.counts)
        if bad.any():
            raise ValueError("a free set has faces outside the active region")
        self.T = np.flatnonzero(self.has_target & (self.moving if self.local else True))
        # how many items of the whole shell each active face, contact and target stands for
        self.wF, self.wT = np.ones(len(self.F)), np.ones(len(self.T))
        self.by_orbits = (
            by_orbits and not self.local and sym.g > 1 and keeps_rotations(sym, self.x0)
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
        f0 = quad_features(Q0)[0]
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
        phi = contact_folds(self, x, self.C)[0]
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
        x0 = half_fold_means(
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

    def terms(self, z) -> Terms:
        key = z.tobytes()
        if key == self._key:
            return self._terms
        x = self.vertices(z)
        F = self.F
        lab = self.labels[F]
        Q = x[self.Qidx[F]]
        feat, feat_grad = quad_features(Q)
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
        phi, phi_grad, phi_ids = contact_folds(self, x, self.C, with_grad=True)
        beta = self.slot_bevels(z).reshape(-1)
        if self.bevel_mode is BevelMode.MOLD:
            rf = phi - beta[self.beta_a[self.C]] - beta[self.beta_b[self.C]]
        elif self.bevel_mode is BevelMode.PRISM:
            rf = phi.copy()
        else:
            rf = np.zeros_like(phi)
        t = Terms(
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

    def _feat_grads(self, t: Terms, w: np.ndarray):
        """Vertex gradient and ``(k, 6)`` L* gradient of ``sum w * rfeat`` (``w (nF, 6)``)."""
        GQ = np.einsum("nf,nfij->nij", w, t.feat_grad)
        Gx = scatter_to_vertices(GQ, self.Qidx[self.F], np.ones(len(self.F)), self.n)
        lab = self.labels[self.F]
        gL = -np.stack([np.bincount(lab, w[:, c], self.k) for c in range(6)], axis=1)
        return Gx, gL

    # ------------------------------------------------------------- measures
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
