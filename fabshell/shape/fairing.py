"""Fairing: take creases out of a planarized shell whose faces tilt off the design
surface (SPEC section 6: every face's normal within 0.5 rad of the surface's).

At fine subdivision levels the spring network's equilibrium can hold sharp
creases (on c2-12288 the slope of the relaxed shell jumps from 15 to 45 degrees
within one 0.2 m face).  The design surface, fitted at half an edge length,
follows the crease, so faces across it tilt up to 0.61 rad from the surface at
their centroids and no k meets the non-degeneracy rule.  Fairing fits a
coarser, smoother height field to the planarized vertices (knots
``factor`` x the mean plan edge length apart) to the form-found (not yet
planar) vertices, moves every vertex but the supports vertically onto it
(boundary vertices stay on their plan outline, as in planarization), and
planarizes again; coarser fits are tried until no face tilts by more than
``target_rad``.

It runs only when some face tilts by more than ``trigger_rad`` (0.35 rad, 70 %
of the rule); every built-in case below level 4 is far from it (the largest
tilt among the eight cases is 0.33 rad on c2-3072), so their shells are not
touched.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..core.geometry import face_orientation
from ..core.mesh import QuadMesh, VertexTag
from ..core.progress import call
from ..errors import InputError
from .planarize import planarize
from .surface import build_design_surface, fit_height_surface

TRIGGER_RAD = 0.35
TARGET_RAD = 0.35
SPACING_FACTORS = (1.0, 2.0, 4.0, 8.0)


@dataclass(frozen=True)
class FairingResult:
    """``mesh``: the planar mesh to go on with (the input planar mesh when nothing
    was needed or nothing helped).

    ``orientation_before_rad`` / ``after``: the largest face tilt from the design
    surface; ``spacing_factor``: the knot spacing of the fit used (x mean plan
    edge); ``max_move_m``: the largest vertex move from the input planar mesh.
    """

    mesh: QuadMesh
    applied: bool
    orientation_before_rad: float
    orientation_after_rad: float
    faces_over_trigger: int
    spacing_factor: float | None
    max_move_m: float
    seconds: float
    trigger_rad: float = TRIGGER_RAD
    disabled: bool = False  # fairing = false: measured, not applied

    def to_dict(self) -> dict:
        return {
            "applied": self.applied,
            "disabled": self.disabled,
            "orientation_before_rad": self.orientation_before_rad,
            "orientation_after_rad": self.orientation_after_rad,
            "faces_over_trigger": self.faces_over_trigger,
            "trigger_rad": self.trigger_rad,
            "spacing_factor": self.spacing_factor,
            "max_move_m": self.max_move_m,
            "seconds": self.seconds,
        }


def orientations(mesh: QuadMesh) -> np.ndarray:
    """``(N,)`` tilt, rad, of every face from the design surface fitted to ``mesh``."""
    design = build_design_surface(mesh)
    P = mesh.face_points()
    _, uv = design.surface.closest_points(P.mean(axis=1))
    return face_orientation(P, design.surface.normals(uv))


def fair(
    relaxed: QuadMesh,
    planar: QuadMesh,
    trigger_rad: float = TRIGGER_RAD,
    target_rad: float = TARGET_RAD,
    factors: tuple[float, ...] = SPACING_FACTORS,
    enabled: bool = True,
    progress=None,
) -> FairingResult:
    """Fair the form-found shell if a face of its planarization ``planar`` tilts more
    than ``trigger_rad``: ``relaxed`` (the mesh before planarization) is moved
    vertically onto a smoother fit of itself and planarized again (see module).

    Fairing the form-found mesh, not the planar one, matters: vertical moves of a
    planar-quad mesh break the conjugate layout its faces need to be planar, and
    re-planarizing it moved vertices by metres on a creased c2-768.

    ``enabled=False`` (``fairing = false``): the tilt is measured and reported,
    the shell is kept as it is (``applied`` false, ``disabled`` true).
    """
    t0 = time.perf_counter()
    before = orientations(planar)
    worst0 = float(before.max())
    over = int(np.sum(before > trigger_rad))

    def kept() -> FairingResult:  # the shell as it was
        seconds = time.perf_counter() - t0
        return FairingResult(
            planar, False, worst0, worst0, over, None, 0.0, seconds, trigger_rad, not enabled
        )

    if worst0 <= trigger_rad or not enabled:
        return kept()
    call(progress, f"fairing: {over} faces tilt more than {trigger_rad} rad (worst {worst0:.2f})")
    x0 = relaxed.vertices
    e = relaxed.edges
    l_plan = float(np.linalg.norm(x0[e[:, 0], :2] - x0[e[:, 1], :2], axis=1).mean())
    movable = relaxed.tags != VertexTag.SUPPORT
    best = None
    for factor in factors:
        smooth = fit_height_surface(x0, factor * l_plan, smoothing=1e-3)
        x = x0.copy()
        x[movable, 2] = smooth.height_and_gradient(x0[movable, :2])[0]
        faired = planarize(relaxed.with_vertices(x)).mesh
        try:
            worst = float(orientations(faired).max())
        except InputError:  # folded over in plan: not a candidate
            worst = float("inf")
        call(progress, f"fairing: knots {factor:g} x edge apart, worst tilt {worst:.2f} rad")
        if best is None or worst < best[1]:
            best = (faired, worst, factor)
        if worst <= target_rad:
            break
    faired, worst, factor = best
    if worst >= worst0:  # nothing better: keep the shell as it was
        return kept()
    move = float(np.max(np.linalg.norm(faired.vertices - planar.vertices, axis=1)))
    seconds = time.perf_counter() - t0
    return FairingResult(faired, True, worst0, worst, over, factor, move, seconds, trigger_rad)
