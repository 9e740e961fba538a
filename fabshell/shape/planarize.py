"""Planarization: the closest mesh whose quads are planar (SPEC section 4, paper eq. 9).

Solves ``min |x - x0|^2  s.t.  c_f(x) = 0`` for every face, ``c_f`` the
signed distance between the face's diagonals (the planarity of SPEC
section 4), by Gauss-Newton projection: each step moves to the point
closest to the relaxed mesh ``x0`` on the linearised constraint set,

    delta = -r + J^T lam,   (J J^T) lam = J r - c,   r = x - x0,

with ``J J^T`` (faces x faces, sparse SPD) factorised in a nested-dissection
order.  Vertex freedom keeps the supports and the boundary in place:

* support vertices do not move (they stay on z = 0 and on their support line);
* boundary vertices move in z only, so in plan they stay exactly on their
  boundary (the vertical surface through the plan boundary);
* interior vertices move freely.

``planarize`` is ~100 lines: the Newton projection and the slide back
towards the relaxed mesh share the constraint Jacobian and its factorisation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..core.geometry import diagonal_distance, diagonal_distance_grad
from ..core.mesh import QuadMesh, VertexTag
from ..core.sparse import SPDFactor, nested_dissection


@dataclass(frozen=True)
class PlanarizeResult:
    """``max_planarity_m``: largest |diagonal distance| at the end;
    ``max_move_m``: largest vertex move from the input mesh."""

    mesh: QuadMesh
    converged: bool
    iterations: int
    max_planarity_m: float
    max_move_m: float
    seconds: float

    def to_dict(self) -> dict:
        return {
            "converged": self.converged,
            "iterations": self.iterations,
            "max_planarity_mm": self.max_planarity_m * 1e3,
            "max_move_m": self.max_move_m,
            "seconds": self.seconds,
        }


def free_mask(mesh: QuadMesh) -> np.ndarray:
    """``(n, 3) bool``: which coordinates planarization may move."""
    free = np.ones((mesh.n_vertices, 3), bool)
    free[mesh.tags == VertexTag.SUPPORT] = False
    free[mesh.tags == VertexTag.BOUNDARY, :2] = False
    return free


def planarize(
    mesh: QuadMesh,
    tol_m: float = 1e-8,
    max_iterations: int = 50,
    refine_iterations: int = 5,
    free: np.ndarray | None = None,
    progress=None,
) -> PlanarizeResult:
    """Planarize every face of ``mesh`` to ``|c_f| <= tol_m`` (default 1e-8 m, far below
    the 0.5 mm tolerance, so later stages start from exactly planar faces).

    ``free`` overrides :func:`free_mask`.  The input mesh is not modified.
    """
    t0 = time.perf_counter()
    free = free_mask(mesh) if free is None else np.asarray(free, bool)
    x0 = mesh.vertices.copy()
    x = x0.copy()
    faces = mesh.faces
    nf = mesh.n_faces
    flat = free.reshape(-1)
    pos = np.full(flat.size, -1, np.int64)
    pos[np.flatnonzero(flat)] = np.arange(int(flat.sum()))
    n_free = int(flat.sum())
    # Jacobian pattern: row f, columns = free coordinates of its 4 vertices
    cols_all = (3 * faces[:, :, None] + np.arange(3)[None, None, :]).reshape(nf, 12)
    col = pos[cols_all]
    keep = col >= 0
    rows = np.repeat(np.arange(nf), 12).reshape(nf, 12)[keep]
    cols = col[keep]
    fi = np.flatnonzero(flat)
    state = {"order": None}

    def jacobian(xc):
        cc, G = diagonal_distance_grad(xc[faces])
        J = sp.csr_matrix((G.reshape(nf, 12)[keep], (rows, cols)), shape=(nf, n_free))
        A = (J @ J.T).tocsc()
        # faces with no free coordinate have an empty row; keep A definite
        A = A + sp.diags(np.where(A.diagonal() > 0, 0.0, 1.0) + 1e-14 * A.diagonal().max())
        if state["order"] is None:  # faces couple through shared vertices: order on A's graph
            state["order"] = nested_dissection(mesh.face_points().mean(axis=1), A)
        return cc, J, SPDFactor(A, state["order"])

    def project(xc, budget):
        """Minimum-norm Newton steps onto {c = 0}; the factor of J J^T is reused
        (chord steps) while it still cuts the planarity tenfold per step."""
        n_it = 0
        cc = diagonal_distance(xc[faces])
        J = F = None
        while float(np.max(np.abs(cc))) > tol_m and n_it < budget:
            n_it += 1
            if F is None:
                cc, J, F = jacobian(xc)
            step = J.T @ F.solve(-cc)
            t = 1.0
            m0 = float(np.sum(cc**2))
            while True:
                xn = xc.copy()
                xn.reshape(-1)[fi] += t * step
                cn = diagonal_distance(xn[faces])
                if float(np.sum(cn**2)) <= (1 - 0.5 * t) * m0 or t < 1e-4:
                    break
                t *= 0.5
            if t < 1.0 or np.max(np.abs(cn)) > 0.1 * np.max(np.abs(cc)):
                F = None  # refactorise at the new point
            xc, cc = xn, cn
            if progress:
                progress(
                    f"planarization: iteration {n_it}, max planarity {np.max(np.abs(cc)) * 1e3:.3g} mm"
                )
        return xc, cc, n_it

    x, c, it = project(x, max_iterations)
    # Then slide along the planar set back towards the relaxed mesh: a step
    # of -r projected on the constraints' tangent space, re-projected; kept
    # when the distance to x0 drops.
    for _ in range(refine_iterations if np.max(np.abs(c)) <= tol_m else 0):
        cc, J, F = jacobian(x)
        r = (x - x0).reshape(-1)[flat]
        tangent = -(r - J.T @ F.solve(J @ r))
        if np.linalg.norm(tangent) <= 1e-6 * max(np.linalg.norm(r), 1e-300):
            break
        xt = x.copy()
        xt.reshape(-1)[fi] += tangent
        xt, ct, k = project(xt, 10)
        it += k + 1
        if np.max(np.abs(ct)) <= tol_m and np.linalg.norm(xt - x0) < np.linalg.norm(x - x0):
            x, c = xt, ct
        else:
            break
    converged = bool(np.max(np.abs(c)) <= tol_m)
    out = mesh.with_vertices(x)
    return PlanarizeResult(
        mesh=out,
        converged=converged,
        iterations=it,
        max_planarity_m=float(np.max(np.abs(c))),
        max_move_m=float(np.max(np.linalg.norm(x - x0, axis=1))),
        seconds=time.perf_counter() - t0,
    )
