"""Form finding: equilibrium of a spring network under an upward load (SPEC section 3).

Total potential energy (paper eq. 4, load pointing up so the shell rises
above its supports, the inverted hanging form)::

    Pi(V) = 1/2 sum_{(i,j) in E} k_ij (|v_i - v_j| - l_ij)^2 - sum_i m_i g z_i

with ``k_ij`` uniform stiffness, ``l_ij`` = ``rest_length_factor`` x the
plan length, ``m_i`` the tributary plan area (a quarter of each adjacent
face's area) and ``g`` the load scale.  Supports are fixed; boundary
vertices move in z only; interior vertices are free.

Two solvers minimise the same energy:

* ``"dr"`` -- the paper's explicit relaxation (eq. 7-8):
  ``v <- v - a dt^2 grad Pi`` with a stable step, stopped when the largest
  vertex move per iteration is below ``eps x`` mean edge length.
* ``"newton"`` (default) -- Newton's method with a positive semi-definite
  spring Hessian (compressed springs lose their negative geometric
  stiffness), sparse factorisation and an Armijo line search, stopped on
  the residual ``max |grad Pi|``.

``rise_m`` scales ``g`` (secant iteration on ``log g``) until the highest
vertex is at that height.

Why one module of ~525 lines: the spring energy, its gradient and Hessian,
the Newton solver, the paper's dynamic relaxation and the rise iteration
are one model; split, each piece would import all the others.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from enum import Enum

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..core.mesh import QuadMesh, VertexTag
from ..core.sparse import ChordSolver, dof_order, nested_dissection
from ..errors import ConvergenceError, InputError


class Solver(str, Enum):
    """Form-finding solver."""

    NEWTON = "newton"
    DR = "dr"


@dataclass(frozen=True)
class FormFindOptions:
    """Parameters of form finding (SPEC section 3).

    ``rise_m``: target height of the highest vertex, metres (``None``: use
    ``load_scale`` as given).  ``load_scale``: g, used as given when
    ``rise_m`` is None, else the starting guess.  ``stiffness``: k, uniform.
    ``rest_length_factor``: l_ij / plan length.  ``dr_eps``: the paper's
    epsilon (eq. 8), as a fraction of the mean edge length.  ``dr_damping``:
    a, as a fraction of the largest stable step.  ``tol_residual``:
    Newton's stop, max |grad Pi| relative to the largest nodal load.
    ``rise_rtol``: accepted relative error of the rise.
    """

    solver: Solver = Solver.NEWTON
    rise_m: float | None = None
    load_scale: float = 1.0
    stiffness: float = 1.0
    rest_length_factor: float = 1.0
    dr_eps: float = 1e-4
    dr_damping: float = 1.0
    dr_max_iterations: int = 2_000_000
    tol_residual: float = 1e-10
    max_newton_iterations: int = 200
    rise_rtol: float = 1e-9
    max_rise_iterations: int = 60

    def __post_init__(self):
        object.__setattr__(self, "solver", Solver(self.solver))
        if self.rise_m is not None and not (np.isfinite(self.rise_m) and self.rise_m > 0):
            raise InputError(f"rise must be a positive number of metres, got {self.rise_m!r}")
        for name in ("load_scale", "stiffness", "dr_eps", "dr_damping", "tol_residual"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0):
                raise InputError(f"{name} must be > 0, got {val!r}")
        if not (0 < self.rest_length_factor <= 2):
            raise InputError(
                f"rest_length_factor must be in (0, 2], got {self.rest_length_factor!r}"
            )
        if self.dr_damping >= 2:
            raise InputError(f"dr_damping must be < 2 (stability), got {self.dr_damping!r}")


@dataclass(frozen=True)
class FormFindResult:
    """Equilibrium shape and how it was reached.

    ``residual``: max |grad Pi| over free coordinates at the end (force
    units of k x metres).  ``iterations``: solver iterations summed over the
    rise search.  ``load_scale``: the g that was used.
    """

    mesh: QuadMesh
    converged: bool
    iterations: int
    residual: float
    load_scale: float
    rise_m: float
    solver: str
    seconds: float

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("mesh")
        return d


@dataclass(frozen=True)
class SpringSystem:
    """The arrays of Pi for one mesh: edges, k, l, nodal loads per unit g, free mask."""

    edges: np.ndarray  # (e, 2)
    k: np.ndarray  # (e,)
    rest: np.ndarray  # (e,)
    mass: np.ndarray  # (n,)
    free: np.ndarray  # (n, 3) bool

    def energy(self, x: np.ndarray, g: float) -> float:
        d = x[self.edges[:, 0]] - x[self.edges[:, 1]]
        L = np.linalg.norm(d, axis=1)
        return float(0.5 * np.sum(self.k * (L - self.rest) ** 2) - g * np.sum(self.mass * x[:, 2]))

    def gradient(self, x: np.ndarray, g: float) -> np.ndarray:
        """``(n, 3)``: grad Pi (paper eq. 6), zero on fixed coordinates."""
        i, j = self.edges[:, 0], self.edges[:, 1]
        d = x[i] - x[j]
        L = np.linalg.norm(d, axis=1)
        f = (self.k * (L - self.rest) / L)[:, None] * d
        n = len(x)
        grad = np.empty((n, 3))
        for c in range(3):
            grad[:, c] = np.bincount(i, f[:, c], n) - np.bincount(j, f[:, c], n)
        grad[:, 2] -= g * self.mass
        grad[~self.free] = 0.0
        return grad

    def hessian_blocks(self, x: np.ndarray, exact: bool = False) -> np.ndarray:
        """``(e, 3, 3)``: the spring Hessian block of each edge.

        ``k [(1 - l/L) I + (l/L) u u^T]``.  Unless ``exact``, the isotropic
        (geometric) part of compressed springs is clamped to a small positive
        value, so that the assembled matrix is positive definite far from
        equilibrium; near it the exact Hessian gives quadratic convergence.
        """
        d = x[self.edges[:, 0]] - x[self.edges[:, 1]]
        L = np.linalg.norm(d, axis=1)
        u = d / L[:, None]
        a = self.k * (1.0 - self.rest / L)
        if not exact:
            a = np.maximum(a, 1e-3 * self.k)
        b = self.k * self.rest / L
        blk = b[:, None, None] * u[:, :, None] * u[:, None, :]
        blk[:, [0, 1, 2], [0, 1, 2]] += a[:, None]
        return blk


class HessianAssembler:
    """Assembles the free-coordinate Hessian of a :class:`SpringSystem` in CSC form.

    The sparsity pattern and the scatter map are computed once; each
    :meth:`assemble` is one ``bincount``.
    """

    def __init__(self, s: SpringSystem):
        n = len(s.mass)
        i, j = s.edges[:, 0], s.edges[:, 1]
        r3 = np.arange(3)
        ri = (3 * i[:, None, None] + r3[None, :, None]).repeat(3, axis=2)
        ci = (3 * i[:, None, None] + r3[None, None, :]).repeat(3, axis=1)
        rj = (3 * j[:, None, None] + r3[None, :, None]).repeat(3, axis=2)
        cj = (3 * j[:, None, None] + r3[None, None, :]).repeat(3, axis=1)
        rows = np.concatenate([ri, rj, ri, rj]).reshape(-1)
        cols = np.concatenate([ci, cj, cj, ci]).reshape(-1)
        self.sign = np.concatenate([np.ones(2 * 9 * len(i)), -np.ones(2 * 9 * len(i))])
        flat = s.free.reshape(-1)
        pos = np.full(3 * n, -1, np.int64)
        self.n_free = int(flat.sum())
        pos[np.flatnonzero(flat)] = np.arange(self.n_free)
        pr, pc = pos[rows], pos[cols]
        self.keep = np.flatnonzero((pr >= 0) & (pc >= 0))
        key = pc[self.keep] * self.n_free + pr[self.keep]
        ukey, self.inverse = np.unique(key, return_inverse=True)
        self.indices = (ukey % self.n_free).astype(np.int32)
        colnum = ukey // self.n_free
        self.indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(colnum, minlength=self.n_free))]
        ).astype(np.int32)
        self.nnz = len(ukey)
        self.system = s

    def assemble(self, x: np.ndarray, exact: bool = False) -> sp.csc_matrix:
        blk = self.system.hessian_blocks(x, exact).reshape(-1)
        vals = (np.tile(blk, 4) * self.sign)[self.keep]
        data = np.bincount(self.inverse, vals, minlength=self.nnz)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))


def spring_system(mesh: QuadMesh, options: FormFindOptions) -> SpringSystem:
    """Build the energy's arrays from the input (plan) mesh."""
    e = mesh.edges
    v = mesh.vertices
    plan_len = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    p = mesh.face_points()
    area = 0.5 * np.linalg.norm(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]), axis=1)
    mass = np.bincount(mesh.faces.reshape(-1), np.repeat(area / 4.0, 4), mesh.n_vertices)
    free = np.ones((mesh.n_vertices, 3), bool)
    free[mesh.tags == VertexTag.SUPPORT] = False
    free[mesh.tags == VertexTag.BOUNDARY, :2] = False
    return SpringSystem(
        edges=e,
        k=np.full(len(e), options.stiffness),
        rest=options.rest_length_factor * plan_len,
        mass=mass,
        free=free,
    )


def form_find(
    mesh: QuadMesh,
    options: FormFindOptions | None = None,
    progress=None,
    start: np.ndarray | None = None,
    start_load_scale: float | None = None,
) -> FormFindResult:
    """Find the equilibrium shape of ``mesh`` (a plan, or any start shape).

    Parameters
    ----------
    mesh : QuadMesh
        Start geometry (for a plan, z = 0); rest lengths and masses come
        from it.  It is not modified.
    options : FormFindOptions
    progress : callable(str), optional
        Called with a short status line now and then.
    start, start_load_scale : optional
        A start geometry ``(n, 3)`` near the equilibrium (e.g. a coarser
        level's result, subdivided) and its load scale; the energy is still
        that of ``mesh`` (rest lengths and masses from its vertices), and
        fixed coordinates keep their values from ``mesh``.

    Returns
    -------
    FormFindResult
        ``mesh`` has the same faces and tags and the equilibrium vertices.

    Raises
    ------
    InputError
        No support vertices (no equilibrium exists), or a vertex is not
        connected to any fixed coordinate.
    """
    options = options or FormFindOptions()
    t0 = time.perf_counter()
    n_sup = int(np.sum(mesh.tags == VertexTag.SUPPORT))
    if n_sup == 0:
        raise InputError(
            "the mesh has no support vertices: under load no equilibrium exists "
            "(give supports, e.g. --supports boundary)"
        )
    system = spring_system(mesh, options)
    if not system.free.any():
        raise InputError("every vertex is a support: there is nothing to form-find")
    x0 = mesh.vertices.copy()
    z_base = float(np.max(x0[:, 2]))
    g = options.load_scale
    target = options.rise_m
    if start is not None:
        x = np.where(system.free, np.asarray(start, float), x0)
        g = float(start_load_scale) if start_load_scale is not None else g
    else:
        # A linear network (zero-length springs) lifts the mesh so that Newton's
        # Hessian is not singular at the flat plan; with a rise it is scaled to
        # that height and g to match (exact for the linear network).
        x = _lifted_start(mesh, system, g)
        if target is not None:
            height = max(float(np.max(x[:, 2])) - z_base, 1e-12)
            g *= target / height
            x = x0 + (x - x0) * (target / height)
    if options.solver is Solver.NEWTON:
        x, g, total_iter, conv = _NewtonSolver(system, mesh).solve(x, g, options, z_base, progress)
    elif target is None:
        x, total_iter, conv = _relax(system, x, g, options)
    else:
        x, g, total_iter, conv = _relax_to_rise(system, x, g, options, z_base, progress)
    residual = float(np.max(np.abs(system.gradient(x, g))))
    out = mesh.with_vertices(x)
    return FormFindResult(
        mesh=out,
        converged=bool(conv),
        iterations=int(total_iter),
        residual=residual,
        load_scale=float(g),
        rise_m=float(np.max(x[:, 2]) - np.max(x0[:, 2])),
        solver=options.solver.value,
        seconds=time.perf_counter() - t0,
    )


def _lifted_start(mesh: QuadMesh, s: SpringSystem, g: float) -> np.ndarray:
    """z of the linear network (zero-length springs) under the load; x, y as given."""
    x = mesh.vertices.copy()
    n = mesh.n_vertices
    i, j = s.edges[:, 0], s.edges[:, 1]
    L = sp.coo_matrix((np.r_[s.k, s.k], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    Lap = sp.diags(np.asarray(L.sum(axis=1)).ravel()) - L
    free = np.flatnonzero(s.free[:, 2])
    fixed = np.flatnonzero(~s.free[:, 2])
    A = Lap[free][:, free].tocsc()
    rhs = g * s.mass[free] - Lap[free][:, fixed] @ x[fixed, 2]
    try:
        z = spla.spsolve(A, rhs)
    except RuntimeError as exc:  # singular: a piece with no fixed vertex
        raise InputError("a part of the mesh is not connected to any support") from exc
    if not np.all(np.isfinite(z)):
        raise InputError("a part of the mesh is not connected to any support")
    x[free, 2] = z
    return x


class _NewtonSolver:
    """Damped Newton on Pi with a reused factorisation (see :mod:`fabshell.core.sparse`).

    With a rise target, g is updated in every iteration from the linearised
    height of the top vertex (sensitivity ``dx/dg = H^-1 m e_z``), so that
    equilibrium and rise are reached together; the step is then the Newton
    step of Pi at the new g, a descent direction for its line search.
    """

    def __init__(self, s: SpringSystem, mesh: QuadMesh):
        self.s = s
        self.asm = HessianAssembler(s)
        self.idx = np.flatnonzero(s.free.reshape(-1))
        n = mesh.n_vertices
        e = s.edges
        adj = sp.coo_matrix(
            (np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)
        ).tocsr()
        order = nested_dissection(mesh.vertices, adj)
        self.linear = ChordSolver(dof_order(order, s.free))
        # d(grad Pi)/dg on the free coordinates: -m e_z
        load = np.zeros((n, 3))
        load[:, 2] = s.mass
        self.load = load.reshape(-1)[self.idx]
        zpos = np.full(3 * n, -1, np.int64)
        zpos[self.idx] = np.arange(len(self.idx))
        self.zpos = zpos.reshape(n, 3)[:, 2]

    def solve(self, x, g, opt: FormFindOptions, z_base: float, progress=None):
        """Returns ``(x, g, iterations, converged)``."""
        s, idx = self.s, self.idx
        x = x.copy()
        target = opt.rise_m
        it = 0
        exact = False  # switched on once full Newton steps are accepted
        refresh = True  # factorise the Hessian anew (else reuse: chord step)
        # the residual cannot go below round-off of the spring forces
        floor = 1e-12 * float(np.max(s.k)) * float(np.mean(s.rest))
        for it in range(1, opt.max_newton_iterations + 1):
            grad = s.gradient(x, g).reshape(-1)[idx]
            tol = max(opt.tol_residual * g * float(np.max(s.mass)), floor)
            gnorm = float(np.max(np.abs(grad)))
            top = int(np.argmax(x[:, 2]))
            h = float(x[top, 2]) - z_base
            rise_ok = target is None or abs(h - target) <= opt.rise_rtol * target
            if gnorm <= tol and rise_ok:
                return x, g, it - 1, True
            if refresh or self.linear.factor is None:
                self.linear.refresh(self.asm.assemble(x, exact))
            step = self.linear.solve(-grad)
            g_new = g
            if target is not None and self.zpos[top] >= 0:
                sens = self.linear.solve(self.load)
                dh_dg = float(sens[self.zpos[top]])
                if dh_dg > 0:
                    dg = (target - h - float(step[self.zpos[top]])) / dh_dg
                    dg = float(np.clip(dg, -0.5 * g, 1.0 * g))
                    g_new = g + dg
                    step = step + dg * sens
            grad_new = grad - (g_new - g) * self.load  # gradient of Pi(., g_new) at x
            slope = float(step @ grad_new)
            if not np.all(np.isfinite(step)) or slope >= 0:
                if exact or not refresh:  # stale or indefinite matrix: refactorise, clamped
                    exact, refresh = False, True
                    continue
                step, slope = -grad_new, -float(grad_new @ grad_new)
            energy = s.energy(x, g_new)
            gn_ref = float(np.max(np.abs(grad_new)))
            t = 1.0
            while True:
                xn = x.copy()
                xn.reshape(-1)[idx] += t * step
                en = s.energy(xn, g_new)
                if en <= energy + 1e-4 * t * slope:
                    break
                # Near the minimum the energy change drowns in round-off:
                # accept a step that lowers the residual instead.
                if abs(en - energy) <= 1e-12 * max(abs(energy), 1e-300) and (
                    np.max(np.abs(s.gradient(xn, g_new).reshape(-1)[idx])) < gn_ref
                ):
                    break
                if t < 1e-10:
                    break
                t *= 0.5
            gn_new = float(np.max(np.abs(s.gradient(xn, g_new).reshape(-1)[idx])))
            # keep the factor while it still cuts the residual tenfold per step
            refresh = t < 1.0 or gn_new > 0.1 * gnorm
            exact = t == 1.0
            x, g = xn, g_new
            if progress and target is not None and it % 5 == 0:
                progress(f"form finding: iteration {it}, residual {gnorm:.2e}, rise {h:.4f} m")
        grad = s.gradient(x, g).reshape(-1)[idx]
        h = float(np.max(x[:, 2])) - z_base
        tol = max(opt.tol_residual * g * float(np.max(s.mass)), floor)
        ok = float(np.max(np.abs(grad))) <= tol and (
            target is None or abs(h - target) <= opt.rise_rtol * target
        )
        return x, g, it, ok


def _relax_to_rise(s: SpringSystem, x, g, opt: FormFindOptions, z_base: float, progress=None):
    """Secant iteration on log g around :func:`_relax`, each start the last equilibrium."""
    target = opt.rise_m
    log_g: list[float] = []
    errs: list[float] = []
    total = 0
    for k in range(opt.max_rise_iterations):
        x, it, conv = _relax(s, x, g, opt)
        total += it
        h = float(np.max(x[:, 2])) - z_base
        if progress:
            progress(f"form finding (dr): rise {h:.4f} m (target {target:.4f} m), step {k + 1}")
        # the relaxation's answer is only as exact as its stop (eq. 8)
        if abs(h - target) <= max(opt.rise_rtol, 100 * opt.dr_eps) * target:
            return x, g, total, conv
        log_g.append(float(np.log(g)))
        errs.append(float(np.log(h / target)))
        slope = 1.0 / 3.0  # an unstressed net: height ~ g^(1/3)
        if len(errs) >= 2 and log_g[-1] != log_g[-2]:
            est = (errs[-1] - errs[-2]) / (log_g[-1] - log_g[-2])
            if np.isfinite(est) and est > 1e-3:
                slope = est
        new = float(np.clip(log_g[-1] - errs[-1] / slope, log_g[-1] - 2.0, log_g[-1] + 2.0))
        g = float(np.exp(new))
    return x, g, total, False


def _relax(s: SpringSystem, x: np.ndarray, g: float, opt: FormFindOptions):
    """Paper eq. 7-8: explicit steps ``v <- v - a dt^2 grad Pi`` until moves < eps x l_mean."""
    x = x.copy()
    free = s.free
    i, j = s.edges[:, 0], s.edges[:, 1]
    n = len(x)
    ksum = np.bincount(i, s.k, n) + np.bincount(j, s.k, n)
    it = 0
    for it in range(1, opt.dr_max_iterations + 1):
        d = x[i] - x[j]
        L = np.linalg.norm(d, axis=1)
        if it == 1 or it % 64 == 0:
            # Gershgorin bound on the Hessian's largest eigenvalue: 2 x (vertex row sum)
            w = s.k * np.maximum(1.0, np.abs(1.0 - s.rest / L) + s.rest / L)
            lam = 2.0 * float(np.max(np.bincount(i, w, n) + np.bincount(j, w, n)))
            lam = max(lam, float(np.max(ksum)))
            step = opt.dr_damping / lam
            l_mean = float(L.mean())
        grad = s.gradient(x, g)
        move = step * grad
        x -= move
        move[~free] = 0.0
        if np.sqrt(np.max(np.einsum("ij,ij->i", move, move))) < opt.dr_eps * l_mean:
            return x, it, True
    return x, it, False


def require_converged(result: FormFindResult) -> FormFindResult:
    """Raise :class:`ConvergenceError` unless ``result.converged``."""
    if not result.converged:
        raise ConvergenceError(
            f"form finding ({result.solver}) did not converge in {result.iterations} iterations "
            f"(residual {result.residual:.3g})"
        )
    return result


def form_find_levels(
    base: QuadMesh, levels: int, options: FormFindOptions | None = None, progress=None
) -> FormFindResult:
    """Form-find ``subdivide(base, levels)``, each level started from the last one's result.

    The energy and the answer are those of the finest plan; the coarser
    levels only give Newton (or relaxation) a start close to equilibrium,
    so that the finest level needs a few iterations.  Iterations and
    seconds are summed over the levels.
    """
    from .subdivision import subdivide

    options = options or FormFindOptions()
    t0 = time.perf_counter()
    plan = base
    result = form_find(plan, options, progress)
    iterations = result.iterations
    for level in range(1, levels + 1):
        plan = subdivide(plan, 1)
        start = subdivide(result.mesh, 1).vertices
        if progress:
            progress(f"form finding: level {level} of {levels}, {plan.n_faces} faces")
        result = form_find(plan, options, progress, start=start, start_load_scale=result.load_scale)
        iterations += result.iterations
    return FormFindResult(
        mesh=result.mesh,
        converged=result.converged,
        iterations=iterations,
        residual=result.residual,
        load_scale=result.load_scale,
        rise_m=result.rise_m,
        solver=result.solver,
        seconds=time.perf_counter() - t0,
    )
