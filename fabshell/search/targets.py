"""The optimizer's targets and give-up limits the search derives from the run's
tolerances: targets inside the reported tolerances, so that a point the
optimizer calls converged is measured within them."""

from __future__ import annotations

from ..optim import InternalTolerances
from ..params import RunParameters

# The optimizer aims inside each reported tolerance by these factors, because
# its aggregates bound the largest violation only approximately and the
# metrics are measured afterwards on the solids, where they must pass.  The
# congruence target is on the molds' edge lengths and diagonals, whose errors
# add up in a vertex's (the reported congruence is a vertex distance).
CONGRUENCE_MARGIN = 0.5
PLANARITY_MARGIN = 0.8
SURFACE_MARGIN = 0.9
FACING_MARGIN = 0.9
VOLUME_MARGIN = 0.8


def internal_tolerances(params: RunParameters) -> InternalTolerances:
    """The optimizer's targets, inside the reported tolerances (:class:`~fabshell.optim.options.InternalTolerances`)."""
    t = params.tolerances
    return InternalTolerances(
        feature_m=None if t.congruence_mm is None else CONGRUENCE_MARGIN * t.congruence_mm * 1e-3,
        planar_m=None if t.planar_mm is None else PLANARITY_MARGIN * t.planar_mm * 1e-3,
        surface_m=None if t.surface_m is None else SURFACE_MARGIN * t.surface_m,
        facing_rad=None if t.facing_rad is None else FACING_MARGIN * t.facing_rad,
        area_spread=None if t.volume_spread is None else VOLUME_MARGIN * t.volume_spread,
    )


def give_up_limits(params: RunParameters, tol: InternalTolerances) -> tuple[tuple[str, float], ...]:
    """Per tolerance block, the optimizer's worst scaled violation (relative to the
    internal target ``tol``) at which a point just meets the *reported*
    tolerance: ``reported / internal``.  Only tolerances that are reported
    (the collapse guard is not one)."""
    t = params.tolerances
    pairs = [
        ("congruence", t.congruence_mm, tol.feature_m, 1e-3),
        ("planarity", t.planar_mm, tol.planar_m, 1e-3),
        ("surface", t.surface_m, tol.surface_m, 1.0),
        ("facing", t.facing_rad, tol.facing_rad, 1.0),
        ("volume", t.volume_spread, tol.area_spread, 1.0),
    ]
    return tuple(
        (name, reported * unit / internal)
        for name, reported, internal, unit in pairs
        if reported is not None and internal
    )
