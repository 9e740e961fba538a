"""A sparse Levenberg-Marquardt solver for ``min |r(z)|^2`` (feasibility phase).

Each step solves ``(J^T J + mu D) dz = -J^T r`` (``D`` the diagonal of
``J^T J``, Marquardt's scaling) with a sparse LDL^T factorisation, refactorised
on one pattern from step to step; ``mu`` starts at ``mu0``, shrinks (/3) after
a successful step and grows (x4) after a rejected one; the result says where
it ended.  On a problem whose
residuals can all reach zero it converges quadratically, which is what the
congruence equations of a merge are when the merge is possible.

``levenberg_marquardt`` is ~85 lines: one loop whose damping, trial step and
acceptance share their state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..core.sparse import PatternLDL


@dataclass(frozen=True)
class LMResult:
    z: np.ndarray
    cost: float  # 0.5 |r|^2
    iterations: int
    evaluations: int
    stopped: str
    seconds: float
    mu: float = 0.0  # the damping at the end (a next run on the same problem may start there)


def levenberg_marquardt(
    fun,
    jac,
    z0: np.ndarray,
    done=None,
    give_up=None,
    max_iterations: int = 60,
    max_seconds: float = 60.0,
    deadline: float | None = None,
    mu0: float = 1e-3,
    progress=None,
    ldl: PatternLDL | None = None,
) -> LMResult:
    """Minimise ``0.5 |fun(z)|^2``.

    ``jac(z)`` returns the sparse Jacobian; ``done(z, r)`` may end the run
    early (e.g. once every tolerance holds), ``give_up(iteration, z)`` too
    (e.g. when the point is still far from feasible after a few steps).  Stops on ``done``, on a
    relative cost decrease below 1e-6 over three accepted steps, or on the
    limits: ``max_seconds`` after a step, ``deadline`` (an absolute
    ``time.perf_counter()``) between a step's trial dampings too.  ``ldl``:
    the :class:`~fabshell.core.sparse.PatternLDL` to refactorise (one
    problem's calls share it: their matrices keep nearly one pattern); by
    default a new one.
    """
    t0 = time.perf_counter()

    def past_deadline() -> bool:
        return deadline is not None and time.perf_counter() > deadline

    z = np.asarray(z0, float).copy()
    r = fun(z)
    cost = 0.5 * float(r @ r)
    mu = mu0
    evals = 1
    stall = 0
    it = 0
    ldl = PatternLDL() if ldl is None else ldl
    stopped = "max iterations"
    for it in range(1, max_iterations + 1):
        if done is not None and done(z, r):
            stopped = "tolerances met"
            break
        J = jac(z).tocsr()
        g = J.T @ r
        # J^T J in CSC, its indices in the product's order (PatternLDL reads them
        # unsorted); each damping is the same matrix with another diagonal, which
        # the factorisation writes into its pattern (always holding the diagonal,
        # also where an unknown has no residual and J^T J no diagonal entry)
        A = (J.T @ J).tocsc()
        h = A.diagonal()
        d = np.where(h > 0, h, 1.0)
        floor = 1e-12 * d.max()
        accepted = False
        for _ in range(12):
            late = past_deadline()
            if late:
                # each rejected trial costs a factorization (minutes for a batch of a
                # 49,152-face shell): a deadline is checked between trials, so that
                # one step cannot overrun it many times over
                break
            try:
                step = -ldl.factor(A, diagonal=h + mu * d + floor).solve(g)
            except RuntimeError:
                mu *= 10
                continue
            zn = z + step
            rn = fun(zn)
            evals += 1
            cn = 0.5 * float(rn @ rn)
            if np.isfinite(cn) and cn < cost:
                rel = (cost - cn) / max(cost, 1e-300)
                z, r, cost = zn, rn, cn
                mu = max(mu / 3.0, 1e-12)
                accepted = True
                stall = stall + 1 if rel < 1e-6 else 0
                break
            mu *= 4.0
        if progress:
            progress(f"least squares step {it}, misfit {cost:.3g}")
        if not accepted:
            stopped = "time" if late else "no decrease"
            break
        if give_up is not None and give_up(it, z):
            stopped = "gave up"
            break
        if stall >= 3:
            stopped = "converged"
            break
        if time.perf_counter() - t0 > max_seconds or past_deadline():
            stopped = "time"
            break
    else:
        if done is not None and done(z, r):
            stopped = "tolerances met"
    return LMResult(z, cost, it, evals, stopped, time.perf_counter() - t0, mu)
