"""The problem as least squares sees it: residual rows scaled by their tolerances,
and their sparse Jacobian on a fixed pattern.

Equalities (congruence, planarity) are plain rows; the band constraints
(surface, facing, area) are hinges that vanish inside ``DEAD_ZONE`` of their
tolerance.  ``lsq_weights`` (set by :func:`fabshell.optim.solve.optimize`)
raise the blocks still violated after a round.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..core.sparse import FixedPattern
from ..params import BevelMode
from .terms import (
    Terms,
)


class ResidualRows:
    """Tolerance-scaled residual rows and their Jacobian of a :class:`~fabshell.optim.problem.CongruenceProblem` (a mixin: it reads the problem's terms and active subsets)."""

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

    def _facing_jac(self, t: Terms, scale: np.ndarray):
        """The Jacobian block of rows ``scale * rf`` over the contacts: the fold
        angles' local gradients, and with mold bevels ``-scale`` on the two bevel
        columns of each contact (``rf`` = fold - bevel sum)."""
        extra = []
        if self.bevel_mode is BevelMode.MOLD:
            for b in (self.beta_a[self.C], self.beta_b[self.C]):
                col = self.bevel_col[b]
                extra.append((self.ny + col, -scale, col >= 0))
        return (t.phi_grad, t.phi_ids, scale, extra)

    def _wall_blocks(self, t: Terms, wall: float, want_jac: bool):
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
