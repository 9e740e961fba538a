"""The design surface's fast queries against independent references (scipy's general
B-spline evaluation, brute-force sampling, OCCT's extrema)."""

import numpy as np
import pytest
from conftest import formfound
from scipy.interpolate import make_interp_spline

from fabshell.shape.surface import (
    BoundaryCurve,
    CurvePieces,
    build_design_surface,
    fit_height_surface,
)


@pytest.fixture(scope="module")
def design():
    return build_design_surface(formfound("c2-192").planar.mesh)


def test_height_and_gradient_match_scipy(design, rng):
    S = design.surface
    x0, x1, y0, y1 = S.domain
    uv = np.column_stack([rng.uniform(x0, x1, 3000), rng.uniform(y0, y1, 3000)])
    uv[:5, 0], uv[5:10, 0], uv[10:15, 1], uv[15:20, 1] = x0, x1, y0, y1  # domain edges
    uv[20:25] = [[S.tx[5], S.ty[6]]] * 5  # on knot lines
    h, hx, hy = S.height_and_gradient(uv)
    scale = np.abs(S.coef).max()
    assert np.abs(h - S.height(uv)).max() < 1e-12 * scale
    assert np.abs(hx - S.height(uv, (1, 0))).max() < 1e-10 * scale
    assert np.abs(hy - S.height(uv, (0, 1))).max() < 1e-10 * scale
    # the second derivatives of the Newton projection, and the same h and gradient
    d = S.height_derivatives(uv)
    for got, nu, tol in zip(
        d, [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2)], [1e-12] + [1e-10] * 5, strict=True
    ):
        assert np.abs(got - S.height(uv, nu)).max() < tol * scale


def test_surface_foot_points_are_closest(design, rng):
    """The foot point is a stationary point (residual along the normal) and no sample of the
    surface near it is closer."""
    S = design.surface
    v = formfound("c2-192").planar.mesh.vertices
    P = v + rng.normal(0, 0.05, v.shape)
    foot, uv = S.closest_points(P)
    r = P - foot
    n = S.normals(uv)
    tangential = r - np.einsum("ij,ij->i", r, n)[:, None] * n
    assert np.abs(tangential).max() < 1e-9
    # Newton converges quadratically from the points' own (x, y): four steps
    # reach it (Gauss-Newton, linear at these distances, is 1e-6 m off after four)
    _, uv4 = S.closest_points(P, iterations=4)
    assert np.abs(uv4 - uv).max() < 1e-9
    d = np.linalg.norm(r, axis=1)
    for du in np.linspace(-0.05, 0.05, 5):
        for dv in np.linspace(-0.05, 0.05, 5):
            q = S.evaluate(uv + [du, dv])
            assert np.all(np.linalg.norm(P - q, axis=1) >= d - 1e-12)


def _brute_force(curve: BoundaryCurve, P: np.ndarray, n: int = 200001) -> np.ndarray:
    lo, hi = curve.t_range
    C = curve.spline(np.linspace(lo, hi, n))
    out = np.empty(len(P))
    for i, p in enumerate(P):
        out[i] = np.sqrt(((C - p) ** 2).sum(axis=1).min())
    return out


def test_curve_pieces_open_and_closed_curves(rng):
    """Several curves at once (an open cubic, a closed periodic one, a 3-point quadratic):
    the same points and derivatives as scipy, and distances as dense sampling."""
    t = np.linspace(0, 2 * np.pi, 13)
    ring = np.column_stack([3 * np.cos(t), 2 * np.sin(t), 0.3 * np.sin(3 * t)])
    ring[-1] = ring[0]
    s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))]
    closed = BoundaryCurve(
        np.arange(13), False, True, make_interp_spline(s, ring, k=3, bc_type="periodic")
    )
    arc = np.column_stack([np.linspace(0, 5, 9), np.zeros(9), np.sin(np.linspace(0, 3, 9))])
    sa = np.r_[0, np.cumsum(np.linalg.norm(np.diff(arc, axis=0), axis=1))]
    open_ = BoundaryCurve(np.arange(9), True, False, make_interp_spline(sa, arc, k=3))
    three = np.array([[0.0, 0, 0], [1, 1, 0], [2, 0, 0.5]])
    s3 = np.r_[0, np.cumsum(np.linalg.norm(np.diff(three, axis=0), axis=1))]
    quad = BoundaryCurve(np.arange(3), False, False, make_interp_spline(s3, three, k=2))
    curves = (closed, open_, quad)
    pieces = CurvePieces.from_curves(curves)
    for ci, c in enumerate(curves):
        lo, hi = c.t_range
        tt = np.r_[rng.uniform(lo, hi, 200), lo, hi, c.spline.t[c.spline.k + 1]]
        cid = np.full(len(tt), ci)
        p0, p1, p2 = pieces.evaluate(cid, tt, 2)
        assert np.abs(p0 - c.spline(tt)).max() < 1e-12
        assert np.abs(p1 - c.spline(tt, nu=1)).max() < 1e-10
        assert np.abs(p2 - c.spline(tt, nu=2)).max() < 1e-8
    # closest points for points near every curve, all in one call
    P, cid, start = [], [], []
    for ci, c in enumerate(curves):
        lo, hi = c.t_range
        tt = rng.uniform(lo, hi, 40)
        P.append(c.spline(tt) + rng.normal(0, 0.05, (40, 3)))
        cid.append(np.full(40, ci))
        start.append(c.closest_points(P[-1])[1])  # the sampled start the design surface uses
    P, cid, start = np.vstack(P), np.concatenate(cid), np.concatenate(start)
    foot, _ = pieces.closest_points(P, cid, start)
    d = np.linalg.norm(P - foot, axis=1)
    for ci, c in enumerate(curves):
        sel = cid == ci
        assert np.abs(d[sel] - _brute_force(c, P[sel])).max() < 1e-6


def test_foot_points_agree_with_occt(design, rng):
    """Distances of moved vertices to their targets (surface or boundary curve): NumPy's
    fast queries against OCCT's extrema on the exact B-rep surface and curves."""
    from fabshell.cad.occ import OCCDesign

    v = formfound("c2-192").planar.mesh.vertices
    x = v + rng.normal(0, 0.02, v.shape)
    x[design.vertex_curve >= 0, 2] = np.maximum(x[design.vertex_curve >= 0, 2], 0.0)
    d_np = design.distances(x)
    d_occ = OCCDesign(design).vertex_distances(x)
    assert np.abs(d_np - d_occ).max() < 1e-6
    # warm-started again from the cached parameters: the same answer
    assert np.abs(design.distances(x) - d_np).max() < 1e-12


def test_height_fit_on_a_known_surface(rng):
    """A paraboloid sampled densely is fitted to far below a millimetre."""
    xy = rng.uniform(-5, 5, (4000, 2))
    z = 3 - 0.1 * (xy**2).sum(axis=1)
    S = fit_height_surface(np.column_stack([xy, z]), 0.5, smoothing=1e-8)
    q = rng.uniform(-4, 4, (500, 2))
    h, hx, hy = S.height_and_gradient(q)
    assert np.abs(h - (3 - 0.1 * (q**2).sum(axis=1))).max() < 1e-4
    assert np.abs(hx + 0.2 * q[:, 0]).max() < 1e-3
