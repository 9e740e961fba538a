"""Everything that talks to OpenCascade (OCP), in one module.

The names that differ between OCP 7.9 (CadQuery's) and 8.0 (build123d's) come
from :mod:`fabshell.cad.ocp`.  Importing OCP
costs about a second, so this module is imported only where needed.

Geometry: the NumPy design surface and boundary curves as exact
``Geom_BSplineSurface`` / ``Geom_BSplineCurve``, and distances measured on
them with OCCT's local extrema search (seeded with the NumPy parameters:
14 microseconds a point, equal to the NumPy answer to 1e-13 m here).
"""

from __future__ import annotations

import numpy as np
from OCP.Extrema import Extrema_GenLocateExtPS, Extrema_LocateExtPC
from OCP.Geom import Geom_BSplineCurve, Geom_BSplineSurface
from OCP.GeomAdaptor import GeomAdaptor_Curve, GeomAdaptor_Surface
from OCP.gp import gp_Pnt

from ..shape.surface import DEGREE, BoundaryCurve, DesignSurface, HeightSurface, greville
from .ocp import Array1_double, Array1_gp_Pnt, Array1_int, Array2_gp_Pnt


def quiet_occt() -> None:
    """Silence OCCT's own messages on stdout (the IGES reader reports its entity count)."""
    from OCP.Message import Message

    messenger = Message.DefaultMessenger_s()
    for printer in list(messenger.Printers()):
        messenger.RemovePrinter(printer)


quiet_occt()


def _knots_mults(flat: np.ndarray) -> tuple[Array1_double, Array1_int]:
    u, m = np.unique(np.asarray(flat, float), return_counts=True)
    K = Array1_double(1, len(u))
    M = Array1_int(1, len(u))
    for i, (a, b) in enumerate(zip(u, m, strict=True)):
        K.SetValue(i + 1, float(a))
        M.SetValue(i + 1, int(b))
    return K, M


def occ_surface(s: HeightSurface) -> Geom_BSplineSurface:
    """The height field as an exact B-spline surface: poles (x_i, y_j, c_ij), x and y at
    the Greville abscissae (so that x = u, y = v exactly)."""
    gx, gy = greville(s.tx), greville(s.ty)
    nx, ny = s.coef.shape
    P = Array2_gp_Pnt(1, nx, 1, ny)
    for i in range(nx):
        for j in range(ny):
            P.SetValue(i + 1, j + 1, gp_Pnt(float(gx[i]), float(gy[j]), float(s.coef[i, j])))
    Ku, Mu = _knots_mults(s.tx)
    Kv, Mv = _knots_mults(s.ty)
    return Geom_BSplineSurface(P, Ku, Kv, Mu, Mv, DEGREE, DEGREE, False, False)


def occ_curve(c: BoundaryCurve) -> Geom_BSplineCurve:
    """A boundary curve as a B-spline curve with the same knots and poles."""
    spl = c.spline
    coef = np.asarray(spl.c)
    n = len(spl.t) - spl.k - 1
    P = Array1_gp_Pnt(1, n)
    for i in range(n):
        P.SetValue(i + 1, gp_Pnt(*map(float, coef[i])))
    K, M = _knots_mults(spl.t)
    return Geom_BSplineCurve(P, K, M, int(spl.k), False)


class OCCDesign:
    """The design surface and boundary curves as OCCT geometry, with exact distances."""

    def __init__(self, design: DesignSurface):
        self.design = design
        self.surface = occ_surface(design.surface)
        self.curves = [occ_curve(c) for c in design.curves]
        self._sa = GeomAdaptor_Surface(self.surface)
        self._ca = [GeomAdaptor_Curve(c) for c in self.curves]

    def surface_distances(self, P: np.ndarray, uv_seed: np.ndarray | None = None) -> np.ndarray:
        """``(m,)`` distances of points to the surface, by OCCT's local extrema search
        from ``uv_seed`` (default: the NumPy closest-point parameters)."""
        if uv_seed is None:
            _, uv_seed = self.design.surface.closest_points(P)
        ext = Extrema_GenLocateExtPS(self._sa, 1e-12, 1e-12)
        out = np.empty(len(P))
        for i, (p, (u, v)) in enumerate(zip(P, uv_seed, strict=True)):
            q = gp_Pnt(float(p[0]), float(p[1]), float(p[2]))
            ext.Perform(q, float(u), float(v))
            out[i] = np.sqrt(ext.SquareDistance()) if ext.IsDone() else np.nan
        if np.isnan(out).any():  # fall back to evaluating at the NumPy foot point
            bad = np.isnan(out)
            foot = np.array([[*self._point(u, v)] for u, v in uv_seed[bad]])
            out[bad] = np.linalg.norm(P[bad] - foot, axis=1)
        return out

    def _point(self, u, v):
        q = self.surface.Value(float(u), float(v))
        return q.X(), q.Y(), q.Z()

    def curve_distances(
        self, ci: int, P: np.ndarray, t_seed: np.ndarray | None = None
    ) -> np.ndarray:
        """Distances of points to boundary curve ``ci`` (local extrema search from ``t_seed``)."""
        if t_seed is None:
            _, t_seed = self.design.curves[ci].closest_points(P)
        ca = self._ca[ci]
        out = np.empty(len(P))
        for i, (p, t) in enumerate(zip(P, t_seed, strict=True)):
            q = gp_Pnt(float(p[0]), float(p[1]), float(p[2]))
            ext = Extrema_LocateExtPC(q, ca, float(t), 1e-12)
            if ext.IsDone():
                out[i] = np.sqrt(ext.SquareDistance())
            else:
                c = self.curves[ci].Value(float(t))
                out[i] = q.Distance(c)
        return out

    def vertex_distances(self, x: np.ndarray) -> np.ndarray:
        """``(n,)``: every vertex's distance to its target (surface, or its boundary curve),
        measured on the OCCT geometry; 0 for interior supports (no target)."""
        vc = self.design.vertex_curve
        out = np.zeros(len(x))
        inner = vc < 0
        if inner.any():
            out[inner] = self.surface_distances(x[inner])
        for ci in np.unique(vc[vc >= 0]):
            sel = vc == ci
            out[sel] = self.curve_distances(int(ci), x[sel])
        return out
