"""nlopt after the least squares: the constrained phase of :func:`fabshell.optim.solve.optimize`.

Minimises ``F_t`` under the aggregated constraints (:mod:`fabshell.optim.smooth`)
with the algorithm of ``OptimizeOptions.algorithm`` (MMA by default), each
vertex move bounded by ``move_bound_factor`` x the mean edge length.
"""

from __future__ import annotations

import time

import numpy as np

from .problem import CongruenceProblem


def nlopt_phase(p: CongruenceProblem, z0: np.ndarray, elapsed: float, progress=None):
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
    # nlopt 2.11 raises its own runtime_error, not Python's RuntimeError
    except (RuntimeError, ValueError, getattr(nlopt, "runtime_error", RuntimeError)) as exc:
        status = f"error {exc.__class__.__name__}"
    return best["z"], best["n"], status
