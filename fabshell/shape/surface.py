"""The design surface and boundary curves, in NumPy/SciPy (SPEC section 4, paper eq. 10-11).

* :class:`HeightSurface` -- a clamped cubic tensor-product B-spline height
  field ``S(u, v) = (u, v, h(u, v))`` over the plan's bounding rectangle,
  fitted by least squares to the planarized vertices, with a small
  thin-plate penalty on the control net that keeps it tame where there are
  no vertices (outside a disk's plan, say).  ``x = u`` and ``y = v`` are
  themselves B-splines (control points at the Greville abscissae), so the
  surface is exactly an OpenCascade ``Geom_BSplineSurface``
  (:mod:`fabshell.cad.occ` builds it and measures every reported deviation on
  it).  A height field holds singular vertices of any valence; it needs the
  shell to be a graph over its plan, which every dome-like shell is
  (checked).
* :class:`BoundaryCurve` -- a cubic B-spline curve through the vertices of
  one boundary chain (supported or free).
* Closest points for thousands of points at once (Gauss-Newton on the
  parameters, vectorised): what the optimizer uses for ``F_a``.

Why one module of ~530 lines: the height field, the boundary curves and
their vectorised closest points share the power-form patches they are
evaluated on; :class:`DesignSurface` is their one user.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import BSpline, NdBSpline, make_interp_spline

from ..core.mesh import QuadMesh, VertexTag, signed_plan_areas
from ..errors import InputError, format_ids

DEGREE = 3


def clamped_knots(lo: float, hi: float, spans: int, k: int = DEGREE) -> np.ndarray:
    inner = np.linspace(lo, hi, spans + 1)
    return np.r_[[lo] * k, inner, [hi] * k]


def greville(t: np.ndarray, k: int = DEGREE) -> np.ndarray:
    n = len(t) - k - 1
    return np.array([t[i + 1 : i + k + 1].mean() for i in range(n)])


@dataclass(frozen=True)
class HeightSurface:
    """``z = h(x, y)``: knots ``tx``, ``ty``, coefficients ``coef (nx, ny)``, metres."""

    tx: np.ndarray
    ty: np.ndarray
    coef: np.ndarray

    @property
    def _spline(self) -> NdBSpline:
        return NdBSpline((self.tx, self.ty), self.coef, DEGREE)

    @property
    def domain(self) -> tuple[float, float, float, float]:
        return float(self.tx[0]), float(self.tx[-1]), float(self.ty[0]), float(self.ty[-1])

    def height(self, xy: np.ndarray, nu=(0, 0)) -> np.ndarray:
        x0, x1, y0, y1 = self.domain
        q = np.column_stack([np.clip(xy[:, 0], x0, x1), np.clip(xy[:, 1], y0, y1)])
        return self._spline(q, nu=nu)

    def evaluate(self, uv: np.ndarray) -> np.ndarray:
        """``(m, 3)`` surface points at parameters ``uv (m, 2)``."""
        return np.column_stack([uv, self.height(uv)])

    @cached_property
    def _patches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Power-basis form of the spline: breakpoints in x and y and, for every knot
        span ``(i, j)``, ``P[i, j] (4, 4)`` with ``h = sum_ab P[a, b] s^a t^b``
        (``s``, ``t`` measured from the span's lower corner).  Evaluating it is a
        gather and two small products, far cheaper than a general de Boor call
        for the thousands of small queries the optimizer makes."""
        bx, Mx, ox = _span_polynomials(self.tx)
        by, My, oy = _span_polynomials(self.ty)
        ix = ox[:, None] + np.arange(DEGREE + 1)  # (sx, 4) coefficient rows of span i
        iy = oy[:, None] + np.arange(DEGREE + 1)
        C = self.coef[ix[:, None, :, None], iy[None, :, None, :]]  # (sx, sy, 4, 4)
        P = np.einsum("iap,ijab,jbq->ijpq", Mx, C, My)
        return bx, by, P

    def _spans(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For ``uv (m, 2)``, clamped to the domain: the power-basis coefficients
        ``(m, 4, 4)`` of each point's knot span and its offsets ``s, t (m,)`` from
        the span's lower corner."""
        bx, by, P = self._patches
        x0, x1, y0, y1 = self.domain
        u = np.clip(uv[:, 0], x0, x1)
        v = np.clip(uv[:, 1], y0, y1)
        i = np.clip(np.searchsorted(bx, u, "right") - 1, 0, len(bx) - 2)
        j = np.clip(np.searchsorted(by, v, "right") - 1, 0, len(by) - 2)
        return P[i, j], u - bx[i], v - by[j]

    def height_and_gradient(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``h, dh/dx, dh/dy`` at ``uv (m, 2)`` (clamped to the domain), each ``(m,)``."""
        Pij, s, t = self._spans(uv)
        one, zero = np.ones_like(s), np.zeros_like(s)
        S = np.stack([one, s, s * s, s * s * s], 1)
        dS = np.stack([zero, one, 2 * s, 3 * s * s], 1)
        T = np.stack([one, t, t * t, t * t * t], 1)
        dT = np.stack([zero, one, 2 * t, 3 * t * t], 1)
        PT = np.einsum("mab,mb->ma", Pij, T)
        h = np.einsum("ma,ma->m", S, PT)
        hx = np.einsum("ma,ma->m", dS, PT)
        hy = np.einsum("ma,mab,mb->m", S, Pij, dT)
        return h, hx, hy

    def height_derivatives(self, uv: np.ndarray) -> tuple[np.ndarray, ...]:
        """``h, h_x, h_y, h_xx, h_xy, h_yy`` at ``uv (m, 2)`` (clamped), each ``(m,)``."""
        Pij, s, t = self._spans(uv)
        one, zero = np.ones_like(s), np.zeros_like(s)
        # rows: the power basis in s (resp. t), its first and second derivatives
        S = np.stack(
            [one, s, s * s, s * s * s, zero, one, 2 * s, 3 * s * s, zero, zero, 2 * one, 6 * s], 1
        ).reshape(-1, 3, 4)
        T = np.stack(
            [one, t, t * t, t * t * t, zero, one, 2 * t, 3 * t * t, zero, zero, 2 * one, 6 * t], 1
        ).reshape(-1, 3, 4)
        D = np.einsum("mia,mab,mjb->mij", S, Pij, T)  # D[i, j] = d^(i+j) h / ds^i dt^j
        return D[:, 0, 0], D[:, 1, 0], D[:, 0, 1], D[:, 2, 0], D[:, 1, 1], D[:, 0, 2]

    def normals(self, uv: np.ndarray) -> np.ndarray:
        """``(m, 3)`` unit upward normals."""
        _, hx, hy = self.height_and_gradient(uv)
        n = np.column_stack([-hx, -hy, np.ones_like(hx)])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def closest_points(
        self, P: np.ndarray, iterations: int = 8, start: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface points to ``P (m, 3)``: ``(foot points (m, 3), uv (m, 2))``.

        Newton on ``|S(u, v) - p|^2`` from ``(u, v) = (x, y)`` (or ``start``),
        clamped to the domain, with ``S = (u, v, h(u, v))``: the Gauss-Newton
        matrix ``J^T J`` plus the curvature term ``(h - p_z) * hess(h)``, which
        makes the convergence quadratic for points off the surface (Gauss-Newton
        alone converges linearly there, at a rate of about distance times
        curvature: 6-8 steps for the optimizer's queries on c2-768 against 3-4).
        Where that matrix is not safely positive definite (points far off a
        strongly curved surface) the step is the Gauss-Newton one.
        """
        x0, x1, y0, y1 = self.domain
        src = P[:, :2] if start is None else start
        uv = np.column_stack([np.clip(src[:, 0], x0, x1), np.clip(src[:, 1], y0, y1)])
        lo, hi = np.array([x0, y0]), np.array([x1, y1])
        step_tol = 1e-9 * (x1 - x0)
        act = np.arange(len(uv))  # points still moving: only those are iterated
        for _ in range(iterations):
            if not len(act):
                break
            q, Pa = uv[act], P[act]
            ha, hx, hy, hxx, hxy, hyy = self.height_derivatives(q)
            r0, r1, r2 = q[:, 0] - Pa[:, 0], q[:, 1] - Pa[:, 1], ha - Pa[:, 2]
            # J = [[1, 0], [0, 1], [hx, hy]];  (J^T J + r_z hess h) d = -J^T r
            a, b, c = 1 + hx * hx, hx * hy, 1 + hy * hy
            an, bn, cn = a + r2 * hxx, b + r2 * hxy, c + r2 * hyy
            det, detn = a * c - b * b, an * cn - bn * bn
            newton = (an > 0) & (detn > 0.25 * det)
            a, b, c = np.where(newton, an, a), np.where(newton, bn, b), np.where(newton, cn, c)
            det = np.where(newton, detn, det)
            g0, g1 = r0 + hx * r2, r1 + hy * r2
            d = np.column_stack([-(c * g0 - b * g1) / det, -(a * g1 - b * g0) / det])
            uv[act] = np.clip(q + d, lo, hi)
            act = act[np.abs(d).max(axis=1) >= step_tol]
        h = self.height_and_gradient(uv)[0]
        return np.column_stack([uv, h]), uv


def _span_polynomials(t: np.ndarray, k: int = DEGREE) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cubic B-spline basis of knot vector ``t`` in power form, span by span.

    Returns the breakpoints ``b (s + 1,)``, ``M (s, 4, 4)`` with basis function
    ``first[i] + a`` on span i equal to ``sum_p M[i, a, p] (x - b[i])^p``, and
    ``first (s,)``.  Exact up to round-off: each span's four basis functions are
    cubics, sampled at four points and solved for.
    """
    b = np.unique(t[k : len(t) - k])
    s = len(b) - 1
    h = np.diff(b)
    q = np.array([0.0, 1 / 3, 2 / 3, 1.0])
    X = b[:-1, None] + h[:, None] * q  # (s, 4) sample points
    X[:, -1] = np.nextafter(b[1:], b[:-1])  # stay inside the span
    D = BSpline.design_matrix(X.ravel(), t, k).toarray().reshape(s, 4, -1)
    first = np.clip(np.searchsorted(t, b[:-1], "right") - 1 - k, 0, D.shape[2] - k - 1)
    vals = D[
        np.arange(s)[:, None, None],
        np.arange(4)[None, :, None],
        first[:, None, None] + np.arange(4),
    ]
    loc = X - b[:-1, None]
    V = loc[:, :, None] ** np.arange(4)  # (s, 4 samples, 4 powers)
    M = np.linalg.solve(V, vals).transpose(0, 2, 1)  # (s, 4 basis, 4 powers)
    return b, M, first


@dataclass(frozen=True)
class BoundaryCurve:
    """A cubic (or lower) B-spline curve through the vertices of one boundary chain.

    ``vertex_ids``: the chain (closed chains repeat the first id at the end);
    ``spline``: chord-length parametrised, 3D.
    """

    vertex_ids: np.ndarray
    supported: bool
    closed: bool
    spline: BSpline

    @property
    def t_range(self) -> tuple[float, float]:
        t = self.spline.t
        k = self.spline.k
        return float(t[k]), float(t[-k - 1])

    @cached_property
    def _pieces(self) -> CurvePieces:
        return CurvePieces.from_curves((self,))

    def sample_parameters(self, P: np.ndarray, samples: int = 0) -> np.ndarray:
        """``(m,)`` parameter of the nearest of ``samples`` points spread along the curve
        (default 16 per chain vertex, at least 64): the start of the Newton iteration."""
        lo, hi = self.t_range
        ts = np.linspace(lo, hi, samples or max(64, 16 * len(self.vertex_ids)))
        C = self.spline(ts)
        return ts[np.argmin(((P[:, None, :] - C[None, :, :]) ** 2).sum(axis=2), axis=1)]

    def closest_points(
        self, P: np.ndarray, samples: int = 0, start: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Closest curve points to ``P (m, 3)``: ``(foot points, parameters)``.

        A dense sampling (or ``start`` parameters, e.g. the last answer) gives
        the start; Newton on ``|C(t) - p|^2`` (:meth:`CurvePieces.closest_points`)
        refines it.
        """
        t = self.sample_parameters(P, samples) if start is None else start
        return self._pieces.closest_points(P, np.zeros(len(P), np.int64), t)


@dataclass(frozen=True)
class CurvePieces:
    """Every boundary curve in power form, concatenated: one Newton loop projects points
    onto many curves at once (the optimizer asks for a few points per curve, and a
    loop over curves with general B-spline calls cost more than the arithmetic).

    Curve ``c`` holds segments ``first[c] .. last[c]``; segment ``g`` is
    ``C(t) = sum_p coef[g, p] (t - left[g])^p`` from ``left[g]`` to the next
    segment's left end (the last one to ``hi[c]``).
    """

    left: np.ndarray  # (G,)
    coef: np.ndarray  # (G, 4, 3) ascending powers
    first: np.ndarray  # (c,)
    last: np.ndarray  # (c,)
    lo: np.ndarray  # (c,) parameter range of each curve
    hi: np.ndarray
    closed: np.ndarray  # (c,) bool

    @classmethod
    def from_curves(cls, curves) -> CurvePieces:
        left, coef, first, last, lo, hi, closed = [], [], [], [], [], [], []
        n = 0
        for c in curves:
            a, b = c.t_range
            x = np.unique(c.spline.t[(c.spline.t >= a) & (c.spline.t <= b)])
            # Taylor coefficients at each piece's left end (the piece to its right)
            cc = np.zeros((len(x) - 1, 4, 3))
            for p in range(c.spline.k + 1):
                cc[:, p] = c.spline(x[:-1], nu=p) / math.factorial(p)
            left.append(x[:-1])
            coef.append(cc)
            first.append(n)
            n += len(x) - 1
            last.append(n - 1)
            lo.append(a)
            hi.append(b)
            closed.append(c.closed)
        return cls(
            np.concatenate(left) if left else np.zeros(0),
            np.concatenate(coef) if coef else np.zeros((0, 4, 3)),
            np.array(first, np.int64),
            np.array(last, np.int64),
            np.array(lo),
            np.array(hi),
            np.array(closed, bool),
        )

    @cached_property
    def _line(self) -> tuple[np.ndarray, np.ndarray]:
        """Every curve's segment lefts shifted onto one increasing line, and the shifts."""
        off = np.r_[0.0, np.cumsum(self.hi - self.lo + 1.0)][:-1] - self.lo
        owner = np.repeat(np.arange(len(self.first)), self.last - self.first + 1)
        return self.left + off[owner], off

    def _segments(self, cid: np.ndarray, t: np.ndarray) -> np.ndarray:
        line, off = self._line
        g = np.searchsorted(line, t + off[cid], "right") - 1
        return np.clip(g, self.first[cid], self.last[cid])

    def evaluate(self, cid: np.ndarray, t: np.ndarray, derivatives: int = 0):
        """Points (and up to 2 derivatives) of curves ``cid (m,)`` at ``t (m,)``."""
        g = self._segments(cid, t)
        s = (t - self.left[g])[:, None]
        c = self.coef[g]
        out = [((c[:, 3] * s + c[:, 2]) * s + c[:, 1]) * s + c[:, 0]]
        if derivatives >= 1:
            out.append((3 * c[:, 3] * s + 2 * c[:, 2]) * s + c[:, 1])
        if derivatives >= 2:
            out.append(6 * c[:, 3] * s + 2 * c[:, 2])
        return out

    def closest_points(
        self, P: np.ndarray, cid: np.ndarray, start: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Newton on ``|C(t) - p|^2`` from ``start`` for points ``P (m, 3)`` on curves
        ``cid (m,)``: ``(foot points (m, 3), parameters (m,))``.  Each point stops when
        its own step does, so its answer does not depend on the others asked with it."""
        t = np.asarray(start, float).copy()
        act = np.arange(len(t))  # points still moving: only those are iterated
        for _ in range(20):
            if not len(act):
                break
            ca, ta = cid[act], t[act]
            lo, hi, closed = self.lo[ca], self.hi[ca], self.closed[ca]
            c, dc, d2c = self.evaluate(ca, ta, 2)
            r = c - P[act]
            g = np.einsum("ij,ij->i", r, dc)
            h0 = np.einsum("ij,ij->i", dc, dc)
            h = h0 + np.einsum("ij,ij->i", r, d2c)
            h = np.where(h > 1e-12, h, h0)
            step = -g / h
            t[act] = np.where(
                closed, lo + np.mod(ta + step - lo, hi - lo), np.clip(ta + step, lo, hi)
            )
            # Newton converges quadratically: a step of 1e-10 of the range leaves
            # an error far below it (1e-13 was never reached, round-off)
            act = act[np.abs(step) / (hi - lo) >= 1e-10]
        return self.evaluate(cid, t)[0], t


def fit_boundary_curve(
    points: np.ndarray, vertex_ids: np.ndarray, supported: bool, closed: bool
) -> BoundaryCurve:
    """Interpolate a chain's points with a chord-length cubic (degree <= n - 1) B-spline."""
    P = points[vertex_ids]
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    t = np.r_[0.0, np.cumsum(seg)]
    if closed:
        spl = (
            make_interp_spline(t, P, k=3, bc_type="periodic")
            if len(P) >= 5
            else make_interp_spline(t, P, k=1)
        )
    else:
        k = int(min(3, len(P) - 1))
        spl = make_interp_spline(t, P, k=k)
    return BoundaryCurve(np.asarray(vertex_ids), supported, closed, spl)


def fit_height_surface(
    points: np.ndarray, spacing_m: float, smoothing: float = 1e-6, margin_rel: float = 0.01
) -> HeightSurface:
    """Least-squares height-field B-spline through ``points (m, 3)``.

    Knot spans about ``spacing_m`` apart over the bounding rectangle of the
    points (plus ``margin_rel`` of its size); ``smoothing`` weighs a
    thin-plate penalty (second differences of the control net), relative to
    the data term.
    """
    lo = points[:, :2].min(axis=0)
    hi = points[:, :2].max(axis=0)
    pad = margin_rel * float(np.max(hi - lo))
    lo, hi = lo - pad, hi + pad
    spans = np.clip(np.ceil((hi - lo) / spacing_m).astype(int), 2, 200)
    tx = clamped_knots(lo[0], hi[0], int(spans[0]))
    ty = clamped_knots(lo[1], hi[1], int(spans[1]))
    nx, ny = len(tx) - DEGREE - 1, len(ty) - DEGREE - 1
    A = _tensor_design(points[:, 0], points[:, 1], tx, ty)
    D = _thin_plate(nx, ny, tx, ty)
    lam = smoothing * len(points) / max(D.shape[0], 1)
    M = (A.T @ A + lam * (D.T @ D)).tocsc()
    rhs = A.T @ points[:, 2]
    coef = spla.spsolve(M, rhs).reshape(nx, ny)
    return HeightSurface(tx, ty, coef)


def _tensor_design(x: np.ndarray, y: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> sp.csr_matrix:
    """Design matrix of the tensor-product basis: ``A[i, a * ny + b] = B_a(x_i) B_b(y_i)``."""
    k1 = DEGREE + 1
    Bx = BSpline.design_matrix(x, tx, DEGREE).tocsr()
    By = BSpline.design_matrix(y, ty, DEGREE).tocsr()
    ny = By.shape[1]
    m = len(x)
    # each row of a clamped cubic design matrix holds exactly 4 entries
    ix, vx = Bx.indices.reshape(m, k1), Bx.data.reshape(m, k1)
    iy, vy = By.indices.reshape(m, k1), By.data.reshape(m, k1)
    cols = (ix[:, :, None] * ny + iy[:, None, :]).reshape(m, -1)
    vals = (vx[:, :, None] * vy[:, None, :]).reshape(m, -1)
    rows = np.repeat(np.arange(m), k1 * k1)
    return sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(m, Bx.shape[1] * ny))


def _thin_plate(nx: int, ny: int, tx, ty) -> sp.csr_matrix:
    """Second differences of the control net in u, v and mixed (scaled by the spacing)."""
    hx = (tx[-1] - tx[0]) / max(nx - 1, 1)
    hy = (ty[-1] - ty[0]) / max(ny - 1, 1)
    Ix, Iy = sp.identity(nx), sp.identity(ny)
    D2x = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(nx - 2, nx)) / hx**2
    D2y = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(ny - 2, ny)) / hy**2
    D1x = sp.diags([-1.0, 1.0], [0, 1], shape=(nx - 1, nx)) / hx
    D1y = sp.diags([-1.0, 1.0], [0, 1], shape=(ny - 1, ny)) / hy
    scale = hx * hy
    return (
        sp.vstack([sp.kron(D2x, Iy), sp.kron(Ix, D2y), np.sqrt(2) * sp.kron(D1x, D1y)]).tocsr()
        * scale
    )


@dataclass(frozen=True)
class DesignSurface:
    """The design surface, the boundary curves, and which target each vertex has.

    ``vertex_curve (n,)``: index into ``curves`` for boundary and support
    vertices (their ``F_a`` target), ``-1`` for interior vertices (target:
    the surface).  ``fit_max_deviation_m``: largest distance from the
    vertices it was fitted to (NumPy; OCCT's measure is reported by
    :mod:`fabshell.cad.occ`).
    """

    surface: HeightSurface
    curves: tuple[BoundaryCurve, ...]
    vertex_curve: np.ndarray
    fit_max_deviation_m: float
    curve_fit_max_deviation_m: float
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def warm_starts(self) -> dict:
        """A copy of the closest-point queries' warm starts (see :meth:`foot_points`)."""
        return {key: dict(c) for key, c in self._cache.items()}

    def restore_warm_starts(self, starts: dict) -> None:
        """The warm starts as :meth:`warm_starts` returned them: the next queries
        start where those did, to the last bit."""
        self._cache.clear()
        self._cache.update({key: dict(c) for key, c in starts.items()})

    def foot_points(self, x: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Each vertex's closest point on its target (surface or curve).

        ``x``: all vertices ``(n, 3)``, or with ``ids`` the positions of those
        vertices only.  The last parameters found for the same vertices are
        kept and used as the next start, since the optimizer asks again and
        again for nearby positions.
        """
        vc = self.vertex_curve if ids is None else self.vertex_curve[ids]
        key = None if ids is None else hash(np.asarray(ids).tobytes())
        foot = np.empty_like(x)
        inner = vc < 0
        if key not in self._cache and len(self._cache) >= 64:
            self._cache.pop(next(iter(self._cache)))
        cache = self._cache.setdefault(key, {})
        if inner.any():
            start = cache.get("uv")
            start = start if start is not None and len(start) == int(inner.sum()) else None
            foot[inner], uv = self.surface.closest_points(x[inner], start=start)
            cache["uv"] = uv
        on_curve = ~inner
        if on_curve.any():
            cid = vc[on_curve]
            start = cache.get("t")
            if start is None or len(start) != len(cid):
                start = np.empty(len(cid))
                for ci in np.unique(cid):  # first call: sample each curve for a start
                    sel = cid == ci
                    start[sel] = self.curves[ci].sample_parameters(x[on_curve][sel])
            foot[on_curve], t = self.pieces.closest_points(x[on_curve], cid, start)
            cache["t"] = t
        return foot

    @cached_property
    def pieces(self) -> CurvePieces:
        return CurvePieces.from_curves(self.curves)

    def distances(self, x: np.ndarray) -> np.ndarray:
        """``(n,)``: distance of every vertex to its target (the d_s and d_b of F_a)."""
        return np.linalg.norm(x - self.foot_points(x), axis=1)

    def surface_distances(self, P: np.ndarray) -> np.ndarray:
        """Distance of any points ``(m, 3)`` to the surface."""
        foot, _ = self.surface.closest_points(P)
        return np.linalg.norm(P - foot, axis=1)


def build_design_surface(
    mesh: QuadMesh, spacing_factor: float = 0.5, smoothing: float = 1e-3
) -> DesignSurface:
    """Fit the design surface and boundary curves to a planar-quad mesh.

    Knot spacing = ``spacing_factor`` x the mean edge length in plan.  Each
    boundary vertex is assigned the curve of the chain it lies inside; a
    vertex where chains meet (the end of a support arc) takes the supported
    chain's curve.
    """
    areas = signed_plan_areas(mesh)
    bad = np.flatnonzero(areas <= 0)
    if bad.size:
        raise InputError(
            f"the shell is not a height field over its plan: faces {format_ids(bad)} fold over "
            "(face the other way seen from above); fabshell's design surface needs z = h(x, y)"
        )
    v = mesh.vertices
    e = mesh.edges
    l_plan = float(np.linalg.norm(v[e[:, 0], :2] - v[e[:, 1], :2], axis=1).mean())
    surf = fit_height_surface(v, spacing_factor * l_plan, smoothing)
    foot, _ = surf.closest_points(v)
    fit_dev = float(np.max(np.linalg.norm(v - foot, axis=1)))
    curves = []
    vc = np.full(mesh.n_vertices, -1, np.int64)
    for chain in mesh.boundary_chains:
        ci = len(curves)
        curves.append(fit_boundary_curve(v, chain.vertex_ids, chain.supported, chain.closed))
        ids = chain.vertex_ids if chain.closed else chain.vertex_ids[1:-1]
        vc[ids] = ci
    for ci, chain in enumerate(mesh.boundary_chains):
        if chain.closed:
            continue
        for end in (chain.vertex_ids[0], chain.vertex_ids[-1]):
            if vc[end] < 0 or chain.supported:
                vc[end] = ci
    # interior supports (point supports) have no curve: they stay put (see optimize)
    vc[(mesh.tags == VertexTag.SUPPORT) & ~mesh.boundary_vertex_mask] = -1
    ds = DesignSurface(surf, tuple(curves), vc, fit_dev, 0.0)
    cdev = float(np.max(ds.distances(v)[vc >= 0])) if np.any(vc >= 0) else 0.0
    return DesignSurface(surf, tuple(curves), vc, fit_dev, cdev)
