"""The two-phase optimization of a congruence problem (SPEC section 6).

:func:`optimize`: rounds of sparse Levenberg-Marquardt on the
tolerance-scaled residuals (:mod:`fabshell.optim.rows`) until every internal
tolerance holds, the give-up schedule says stop or the rounds run out; then,
when asked (``algorithm`` not ``none`` and ``polish`` or still infeasible),
nlopt on ``F_t`` under the aggregated constraints
(:mod:`fabshell.optim.nlopt_phase`).

``optimize`` is ~135 lines: the rounds of least squares with their
reweighting, give-up and least-excess bookkeeping, then the nlopt phase;
the phases share the point, its measures and the timing.
"""

from __future__ import annotations

import time

import numpy as np

from ..core.sparse import PatternLDL
from .lsq import levenberg_marquardt
from .nlopt_phase import nlopt_phase
from .options import OptimizeResult
from .problem import CongruenceProblem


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
            deadline=p.opt.deadline_s,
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
        now = time.perf_counter()
        late = p.opt.deadline_s is not None and now > p.opt.deadline_s
        if not bad or now - t0 > p.opt.max_seconds or late:
            break
        if w < 0.97 * best_worst:
            best_worst, stalled_rounds = w, 0
        else:
            stalled_rounds += 1
            if stalled_rounds >= 2:
                break
        for b in bad:  # weigh the blocks still violated more, and go on
            p.lsq_weights[b] = p.lsq_weights.get(b, 1.0) * 3.0
    # (lsq_rounds = 0: no least squares, nlopt alone from z0)
    stopped = lm.stopped if p.opt.lsq_rounds > 0 else "not run"
    feasible = p.feasible(z)
    evals = 0
    status = f"least squares: {stopped}" + (f" ({gave_up})" if gave_up else "")
    worst_now = max(p.worst(z).values())
    if (
        p.opt.algorithm != "none"
        and gave_up is None
        and (p.opt.polish or (not feasible and worst_now < 5.0))
    ):
        z2, evals, st2 = nlopt_phase(p, z, time.perf_counter() - t0, progress)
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
