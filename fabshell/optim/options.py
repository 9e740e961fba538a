"""What the optimizer aims at and how it runs: its tolerances, options and result.

``InternalTolerances`` are the targets (inside the reported tolerances);
``OptimizeOptions`` the runs settings; ``OptimizeResult`` what
:func:`fabshell.optim.solve.optimize` returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.mesh import QuadMesh, VertexTag
from ..elements.metrics import MIN_AREA_RATIO


def optimization_free_mask(mesh: QuadMesh) -> np.ndarray:
    """``(n, 3) bool``: interior and boundary vertices move freely; supports in plan
    only (z = 0; their boundary curve keeps them on the support line); interior
    (point) supports do not move."""
    free = np.ones((mesh.n_vertices, 3), bool)
    sup = mesh.tags == VertexTag.SUPPORT
    free[sup, 2] = False
    free[sup & ~mesh.boundary_vertex_mask] = False
    return free


# How far inside the measure's collapse guard the optimizer keeps every face's area.
AREA_RATIO_MARGIN = 0.05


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
    # the collapse guard the measure applies (metrics.MIN_AREA_RATIO), aimed inside by
    # AREA_RATIO_MARGIN so that a converged point is not measured at the guard itself
    min_area_ratio: float = MIN_AREA_RATIO + AREA_RATIO_MARGIN
    nominal_feature_m: float = 1e-3


@dataclass(frozen=True)
class OptimizeOptions:
    """``algorithm``: the nlopt algorithm of the constrained phase (``LD_MMA``,
    ``LD_CCSAQ``, ``LD_SLSQP``, or ``none`` to skip it); ``polish``: run that
    phase even when the least-squares phase already met every tolerance."""

    algorithm: str = "LD_MMA"
    max_evaluations: int = 300
    max_seconds: float = 120.0  # checked after each least-squares step
    # an absolute time.perf_counter() at which the least squares stops, checked
    # between a step's trial dampings too (the search's deadline; None: none)
    deadline_s: float | None = None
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
    # what the constrained phase minimises: "F_t" (paper eq. 19) or "widest_joint"
    # (the largest facing residual, a smooth max: how far the widest joint opens
    # across the thickness, tau * |residual|, under every tolerance as a constraint)
    objective: str = "F_t"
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
