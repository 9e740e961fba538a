"""Analytic gradients against finite differences, and one optimization checked independently."""

import functools

import numpy as np
import pytest
from conftest import formfound

from fabshell.core.assignment import Assignment
from fabshell.core.geometry import face_areas
from fabshell.elements.clustering import cluster
from fabshell.optim import (
    CongruenceProblem,
    InternalTolerances,
    OptimizeOptions,
    minimax_bevels,
    optimize,
)
from fabshell.params import BevelMode
from fabshell.shape.surface import build_design_surface
from fabshell.shape.symmetry import detect_symmetry, symmetrize

TOL = InternalTolerances(
    feature_m=0.5e-3, planar_m=0.4e-3, surface_m=0.045, facing_rad=0.03, area_spread=0.004
)


@functools.cache
def shell(name):
    m = formfound(name).planar.mesh
    sym = detect_symmetry(m)
    m = symmetrize(m, sym)
    return m, sym, build_design_surface(m)


def problem(name, k, mode="mold", mirror=False, **kw):
    """The problem of case ``name`` clustered into ``k`` sets; ``kw`` go to
    :class:`CongruenceProblem` (a local problem, fixed bevels)."""
    m, sym, ds = shell(name)
    cl = cluster(m.face_points()[sym.orbit_rep], k, weights=sym.orbit_sizes)
    o = sym.face_orbit
    a = Assignment.from_shifts(cl.labels[o], (cl.order[o] + sym.face_shift) % 4, cl.k)
    return CongruenceProblem(
        m,
        ds,
        sym,
        a,
        TOL,
        BevelMode(mode),
        OptimizeOptions(),
        face_areas(m.face_points()),
        mirror_symmetric=mirror,
        **kw,
    )


def fd_directional(f, z, dirs, eps=1e-7):
    """Central differences of ``f`` along each row of ``dirs``."""
    return np.array([(f(z + eps * d) - f(z - eps * d)) / (2 * eps) for d in dirs])


def directions(rng, n, count=24):
    """Some coordinate directions (of every kind of variable) and some random ones."""
    coords = np.eye(n)[np.unique(np.r_[0, n - 1, rng.integers(0, n, count // 2)])]
    return np.vstack([coords, rng.normal(size=(count // 2, n))])


def objective_gradient_checked(p, rng):
    """Check ``p.objective``'s gradient against central differences at a random point
    near the start: ``(that point, the directions checked)``."""
    z = p.initial_z() + rng.normal(scale=0.01, size=p.nz)
    D = directions(rng, p.nz)
    g = np.zeros(p.nz)
    p.objective(z, g)
    fd = fd_directional(lambda zz: p.objective(zz), z, D)
    assert np.abs(fd - D @ g).max() <= 1e-6 * np.abs(D @ g).max()
    return z, D


@pytest.mark.parametrize("mode, mirror", [("mold", False), ("prism", True), ("exact", False)])
def test_gradients_match_finite_differences(rng, mode, mirror):
    p = problem("c2-48", 9, mode, mirror)
    z, D = objective_gradient_checked(p, rng)
    names = p.constraint_names()
    G = np.zeros((len(names), p.nz))
    p.constraints(np.zeros(len(names)), z, G)
    FD = fd_directional(
        lambda zz: p.constraints(np.zeros(len(names)), zz).copy(), z, D
    )  # (dirs, cons)
    for i, name in enumerate(names):
        ref = D @ G[i]
        assert np.abs(FD[:, i] - ref).max() <= 1e-6 * max(np.abs(ref).max(), 1e-12), name
    J = p.jacobian(z)
    JF = fd_directional(p.residuals, z, D)  # (dirs, residuals)
    ref = (J @ D.T).T
    assert np.abs(JF - ref).max() <= 1e-6 * np.abs(ref).max()


@pytest.mark.parametrize("mode", ["mold", "exact"])
def test_widest_joint_objective_gradient_matches_finite_differences(rng, mode):
    """The polish's objective (the smooth max of the facing residuals): its gradient
    over vertices and bevels against central differences."""
    from dataclasses import replace

    p = problem("c2-48", 9, mode)
    p.opt = replace(p.opt, objective="widest_joint")
    z, _ = objective_gradient_checked(p, rng)
    # and it bounds the largest squared facing residual from above (scaled)
    t = p.terms(z)
    assert p.objective(z) >= (t.rf**2).max() / (2 * p.tol.facing_rad) ** 2


def test_local_problem_gradients(rng):
    p0 = problem("c2-48", 9)
    m, sym, ds = shell("c2-48")
    act = np.zeros(m.n_vertices, bool)
    act[m.faces[p0.labels == 0].ravel()] = True
    free = np.zeros(p0.k, bool)
    free[0] = True
    p = problem("c2-48", 9, active_vertices=act, free_sets=free)
    assert p.ny < p0.ny and p.nL == 6
    z = p.initial_z() + rng.normal(scale=0.01, size=p.nz)
    D = directions(rng, p.nz)
    ref = (p.jacobian(z) @ D.T).T
    assert np.abs(fd_directional(p.residuals, z, D) - ref).max() <= 1e-6 * np.abs(ref).max()


def test_local_problem_with_the_touched_sets_free(rng):
    """``free_touched``: every set with a moving face gets free mold features and all
    its faces are evaluated, the ones that do not move held; its residual rows and
    Jacobian agree with finite differences, the held faces' rows do not change with
    z, and its scaled violations of those faces are the whole problem's at the
    same point."""
    p0 = problem("c2-192", 20)
    m, sym, ds = shell("c2-192")
    act = np.zeros(m.n_vertices, bool)
    act[m.faces[p0.labels == 0].ravel()] = True
    p = problem("c2-192", 20, active_vertices=act, free_touched=True)
    moving = p.moving[m.faces].any(axis=1)
    free = np.unique(p0.labels[moving])
    assert np.array_equal(np.flatnonzero(p.free_sets), free) and len(free) < p.k
    assert np.array_equal(p.F, np.flatnonzero(np.isin(p0.labels, free) | moving))
    held = np.isin(p.F, np.flatnonzero(~moving))
    assert held.any()  # free sets with faces outside the region
    z = (
        p.initial_z()
        + rng.normal(scale=0.01, size=p.nz) * np.r_[np.ones(p.ny + p.nbeta), np.zeros(p.nL)]
    )
    D = directions(rng, p.nz)
    ref = (p.jacobian(z) @ D.T).T
    assert np.abs(fd_directional(p.residuals, z, D) - ref).max() <= 1e-6 * np.abs(ref).max()
    # the held faces' planarity does not move, and is the whole shell's
    c = p.scaled_violations(z)["planarity"]
    c0 = p.scaled_violations(p.initial_z())["planarity"]
    assert np.array_equal(c[held], c0[held])
    whole = problem("c2-192", 20, start=p.vertices(z))
    cw = whole.scaled_violations(whole.initial_z())["planarity"]
    assert np.allclose(cw[p.F], c, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "name, k, mode, mirror", [("c2-48", 9, "mold", False), ("c2-192", 20, "prism", True)]
)
def test_problem_by_orbits_is_the_whole_problem(rng, name, k, mode, mirror):
    """One item per orbit of the rotations, weighted by the orbit's size, gives the
    whole shell's problem: residual norm, normal equations, maxima, objective,
    aggregated constraints and their gradients, and the optimizer's path (equal to
    round-off and the closest-point iteration's precision)."""
    whole = problem(name, k, mode, mirror)
    reduced = problem(name, k, mode, mirror, by_orbits=True)
    g = detect_symmetry(shell(name)[0]).g
    assert g == 4
    assert len(reduced.F) * g == len(whole.F)
    assert len(reduced.C) * g == len(whole.C)
    assert reduced.wT.sum() == len(whole.T) and len(reduced.T) < len(whole.T)
    assert np.allclose(reduced.initial_z(), whole.initial_z(), atol=1e-9)
    z = whole.initial_z() + rng.normal(scale=0.003, size=whole.nz)
    rw, rr = whole.residuals(z), reduced.residuals(z)
    assert np.isclose(rw @ rw, rr @ rr, rtol=1e-9)
    Jw, Jr = whole.jacobian(z), reduced.jacobian(z)
    Hw, Hr = (Jw.T @ Jw).toarray(), (Jr.T @ Jr).toarray()
    assert np.abs(Hw - Hr).max() <= 1e-9 * np.abs(Hw).max()
    assert np.allclose(Jw.T @ rw, Jr.T @ rr, rtol=0, atol=1e-9 * np.abs(Jw.T @ rw).max())
    ww, wr = whole.worst(z), reduced.worst(z)
    assert ww.keys() == wr.keys() and all(np.isclose(ww[b], wr[b], rtol=1e-9) for b in ww)
    gw, gr = np.zeros(whole.nz), np.zeros(whole.nz)
    assert np.isclose(whole.objective(z, gw), reduced.objective(z, gr), rtol=1e-9)
    assert np.allclose(gw, gr, rtol=0, atol=1e-9 * np.abs(gw).max())
    n = len(whole.constraint_names())
    Gw, Gr = np.zeros((n, whole.nz)), np.zeros((n, whole.nz))
    cw = whole.constraints(np.zeros(n), z, Gw).copy()
    cr = reduced.constraints(np.zeros(n), z, Gr).copy()
    assert np.allclose(cw, cr, rtol=0, atol=1e-7)
    assert np.allclose(Gw, Gr, rtol=0, atol=1e-9 * np.abs(Gw).max())
    # the minimax bevels: the same linear program without its repeated rows
    x = whole.vertices(z)
    (bw, dw), (br, dr) = minimax_bevels(whole, x, 0.1), minimax_bevels(reduced, x, 0.1)
    assert np.isclose(dw, dr, rtol=1e-9)
    assert np.abs(bw - br).max() <= 1e-6
    # a start that does not keep the rotations is evaluated on the whole shell
    x_bent = whole.x0.copy()
    x_bent[0] += 1e-4
    assert not problem(name, k, mode, mirror, by_orbits=True, start=x_bent).by_orbits
    # the same least-squares steps from the same start, to the conditioning of the
    # damped normal equations (their 1e-12 round-off becomes ~1e-4 of a step, and
    # the closest-point iteration's warm starts differ between the two: on an
    # Intel Xeon the squared residual norms after 4 steps differed by 1.9e-4, on
    # an AMD EPYC by less than 1e-4; the vertices agree to 4e-5 of the move)
    opts = OptimizeOptions(algorithm="none", lm_iterations=4, lsq_rounds=1)
    whole.opt = reduced.opt = opts
    a, b = optimize(whole), optimize(reduced)
    assert a.lm_iterations == b.lm_iterations == 4
    ra, rb = whole.residuals(a.z), whole.residuals(b.z)
    assert np.isclose(ra @ ra, rb @ rb, rtol=1e-3)
    moved = np.abs(a.vertices - whole.x0).max()
    assert np.abs(a.vertices - b.vertices).max() <= 1e-3 * moved


def test_one_merge_is_optimized_to_feasibility():
    p = problem("c2-48", 11)  # one merge below the 12 orbits
    start = p.initial_z()
    assert not p.feasible(start)
    res = optimize(p)
    assert res.feasible
    assert all(v <= 1.0 for v in res.worst.values())
    # the minimax bevels never do worse than the optimizer's own
    b, dev = minimax_bevels(p, res.vertices, 0.1)
    assert dev <= 0.035


def test_nlopt_phase_keeps_feasibility():
    from dataclasses import replace

    p = problem("c2-48", 11)
    res = optimize(p)
    p.opt = replace(
        p.opt, algorithm="LD_MMA", polish=True, max_evaluations=40, lm_iterations=1, lsq_rounds=1
    )
    res2 = optimize(p, res.z)
    assert res2.feasible and res2.objective <= res.objective + 1e-9


def test_minimax_bevels_stay_near_the_bisectors():
    """The minimax LP has a null space (+d, -d along chains of contacts); its answer
    must be the one nearest the bisectors, never bevels driven to the bounds."""
    from fabshell.elements.figures import folded_solids
    from fabshell.elements.molds import build_molds
    from fabshell.optim.terms import contact_folds

    for name, k in (("c2-48", 11), ("c1-384", 100)):
        p = problem(name, k)
        res = optimize(p)
        b, dev = minimax_bevels(p, res.vertices, 0.1)
        phi = contact_folds(p, res.vertices, np.arange(len(p.pairs)))[0]
        assert np.abs(b).max() <= np.abs(phi).max() + 1e-9, name
        # the same minimax value as the LP's first stage allows
        assert dev <= 0.035
        ms = build_molds(p.mesh, res.vertices, p.assignment, b, 0.1, BevelMode.MOLD)
        assert not folded_solids(ms.elements.vertices).any(), name


def test_start_bevels_are_the_least_squares_fit_nearest_the_bisectors():
    """The starting bevels of a problem fit the fold angles in least squares (the same
    residual as a dense minimum-norm solve) and take the null space of the sums from
    the bisectors, whatever bevels the last state carried: a state whose bevels had
    drifted to +-1.2 rad starts the next problem within the fold angles."""
    from fabshell.optim.terms import contact_folds

    p0 = problem("c1-384", 100)
    rng = np.random.default_rng(3)
    drifted = rng.choice([-1.2, 1.2], size=(p0.k, 4))
    p = problem("c1-384", 100, fixed_bevels=drifted)
    beta = p.slot_bevels(p.initial_z()).reshape(-1)
    phi = contact_folds(p, p.x0, p.C)[0]
    ours = phi - beta[p.beta_a[p.C]] - beta[p.beta_b[p.C]]
    # independent: the dense least-squares fit of the sums
    A = np.zeros((len(phi), 4 * p.k))
    np.add.at(A, (np.arange(len(phi)), p.beta_a[p.C]), 1.0)
    np.add.at(A, (np.arange(len(phi)), p.beta_b[p.C]), 1.0)
    best, *_ = np.linalg.lstsq(A, phi, rcond=None)
    assert np.linalg.norm(ours) <= np.linalg.norm(phi - A @ best) * (1 + 1e-6) + 1e-12
    # nearest the bisectors: nothing of the drifted start is left
    assert np.abs(beta).max() <= np.abs(phi).max() + 1e-9
    assert np.abs(beta - drifted.reshape(-1)).min() > 0.5


def test_fold_guard_keeps_the_orbit_start_valid():
    """c1-512 has a planarized face with a 0.13 m edge between inward-leaning sides:
    its bisector bevels fold the top face (OCCT rejects the solid).  The search's
    start must use bevels that fold nothing and still meet the facing tolerance."""
    from fabshell.elements.figures import folded_solids
    from fabshell.params import RunParameters
    from fabshell.search import MergeSearch

    m, sym, ds = shell("c1-512")
    s = MergeSearch(m, ds, sym, RunParameters())
    st0 = s.initial_state()
    a = s.evaluator.assignment(st0.orbit_label, st0.orbit_perm)
    met, ms = s.evaluator.measure(st0.x, a, st0.slot_bevels)
    assert met.folded_solids == 0 and not folded_solids(ms.elements.vertices).any()
    assert met.feasible, met.failing()
    # the bisector bevels alone would fold elements here (the reason for the guard)
    from fabshell.search import SearchState

    bare = SearchState(st0.orbit_label, st0.orbit_perm, st0.x, np.zeros_like(st0.slot_bevels))
    prob = s.problem(a, bare, st0.orbit_label)
    bis, _ = s.evaluator.measure(st0.x, a, prob.slot_bevels(prob.initial_z()))
    assert bis.folded_solids > 0


def test_jacobian_pattern_is_reused_across_points_and_weights(rng):
    """The pattern is built at the first point; later points (other hinges active,
    other weights) must still give the exact Jacobian."""
    p = problem("c2-48", 9)
    z0 = p.initial_z()
    p.jacobian(z0)
    z = z0 + rng.normal(scale=0.02, size=p.nz)
    p.lsq_weights = {"congruence": 3.0, "facing": 9.0}
    D = directions(rng, p.nz)
    ref = (p.jacobian(z) @ D.T).T
    assert np.abs(fd_directional(p.residuals, z, D) - ref).max() <= 1e-6 * np.abs(ref).max()


def test_fixed_pattern_matches_direct_assembly(rng):
    import scipy.sparse as sp

    from fabshell.core.sparse import FixedPattern

    m, n3, ny, nz = 40, 30, 12, 20
    B = sp.random(n3, ny, density=0.15, random_state=1, format="csr")
    rows_x, cols_x = rng.integers(0, m, 300), rng.integers(0, n3, 300)  # duplicates included
    rows_z, cols_z = rng.integers(0, m, 50), rng.integers(ny, nz, 50)
    pat = FixedPattern(rows_x, cols_x, B, rows_z, cols_z, (m, nz))
    for _ in range(2):
        vx, vz = rng.normal(size=300), rng.normal(size=50)
        vx[:100] = 0.0  # entries switched off keep the pattern valid
        Jx = sp.csr_matrix((vx, (rows_x, cols_x)), shape=(m, n3))
        ref = sp.hstack([Jx @ B, sp.csr_matrix((m, nz - ny))]) + sp.csr_matrix(
            (vz, (rows_z, cols_z)), shape=(m, nz)
        )
        J = pat.matrix(vx, vz)
        assert J.has_canonical_format
        assert np.allclose(J.toarray(), ref.toarray(), atol=1e-14)


def test_pattern_ldl_solves_like_a_dense_solve_and_refactorises_on_one_pattern(rng):
    """The Levenberg-Marquardt factorisation: exact solves of the damped normal
    matrices of a real problem, one symbolic factorisation while the pattern
    stays inside the union seen, a wider one when new entries appear."""
    import scipy.sparse as sp

    from fabshell.core.sparse import PatternLDL

    p = problem("c2-48", 9)
    z = p.initial_z()
    ldl = PatternLDL()
    mats = []
    for scale in (0.0, 0.02, 0.05):
        J = p.jacobian(z + rng.normal(scale=scale, size=p.nz)).tocsr()
        H = (J.T @ J).tocsc()
        mats.append((H + sp.diags(1e-3 * H.diagonal() + 1e-9)).tocsc())
    A0 = mats[0]
    for A in [A0, 2.0 * A0, *mats[1:]]:
        b = rng.normal(size=A.shape[0])
        x = ldl.factor(A).solve(b)
        assert np.allclose(x, np.linalg.solve(A.toarray(), b), rtol=1e-8, atol=1e-12)
    assert ldl.factorizations == 4
    # the same pattern with other values is a numeric refactorisation only
    assert 1 <= ldl.symbolic <= 3
    n_sym = ldl.symbolic
    sub = A0.copy()
    sub.data[np.abs(sub.data) < np.median(np.abs(sub.data))] = 0.0  # fewer entries: inside
    sub = sub + sp.diags(np.abs(A0).sum(axis=1).A1)  # kept SPD by diagonal dominance
    sub.eliminate_zeros()
    b = rng.normal(size=sub.shape[0])
    assert np.allclose(ldl.factor(sub).solve(b), np.linalg.solve(sub.toarray(), b), rtol=1e-8)
    assert ldl.symbolic == n_sym
    # an entry outside the union widens it
    n = A0.shape[0]
    far = sp.csc_matrix(([0.1, 0.1], ([0, n - 1], [n - 1, 0])), shape=(n, n))
    assert sub[0, n - 1] == 0.0  # the first and last unknowns are not coupled
    wide = (sub + far).tocsc()
    assert np.allclose(ldl.factor(wide).solve(b), np.linalg.solve(wide.toarray(), b), rtol=1e-8)
    assert ldl.symbolic == n_sym + 1


def test_pattern_ldl_recognises_the_matrix_whose_diagonal_was_rewritten(rng):
    """The Levenberg-Marquardt loop rewrites the diagonal of one CSC matrix for each
    damping: the second and later calls skip the pattern lookup (until 2026-12-14
    they never did: the arrays remembered were those of an internal copy), and
    every solve is still exact."""
    import scipy.sparse as sp

    from fabshell.core.sparse import PatternLDL

    p = problem("c2-48", 9)
    J = p.jacobian(p.initial_z()).tocsr()
    A = ((J.T @ J) + sp.identity(J.shape[1])).tocsc()
    A.sort_indices()
    h = A.diagonal() - 1.0
    diag = np.flatnonzero(A.indices == np.repeat(np.arange(len(h)), np.diff(A.indptr)))
    ldl = PatternLDL()
    for mu in (1e-3, 4e-3, 1.6e-2):
        A.data[diag] = h * (1 + mu) + 1e-9
        b = rng.normal(size=len(h))
        assert np.allclose(ldl.factor(A).solve(b), np.linalg.solve(A.toarray(), b), rtol=1e-8)
    assert (ldl.pattern_maps, ldl.factorizations, ldl.symbolic) == (1, 3, 1)
    # another matrix object with the same pattern is looked up again
    B = sp.csc_matrix((A.data.copy(), A.indices.copy(), A.indptr.copy()), shape=A.shape)
    ldl.factor(B)
    assert ldl.pattern_maps == 2 and ldl.symbolic == 1


def test_pattern_ldl_writes_a_given_diagonal_into_an_unsorted_matrix(rng):
    """The Levenberg-Marquardt call: ``J^T J`` straight from SciPy's product (indices
    unsorted, no diagonal entry where an unknown has no residual) with the damped
    diagonal given apart: each solve is that of the matrix with its diagonal
    replaced, one pattern lookup and one symbolic factorisation for all dampings."""
    import scipy.sparse as sp

    from fabshell.core.sparse import PatternLDL

    p = problem("c2-48", 9)
    J = p.jacobian(p.initial_z()).tocsr()
    A = (J.T @ J).tocsc()
    h = A.diagonal()
    assert (h == 0).any()  # unknowns no residual depends on: no diagonal entry
    cols = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
    stored = A.indices == cols
    assert stored.sum() < A.shape[0]
    # the product's own order is not sorted within columns; make sure of it here
    A.indices, A.data = A.indices.copy(), A.data.copy()
    for c in range(A.shape[0]):
        lo, hi = A.indptr[c], A.indptr[c + 1]
        A.indices[lo:hi] = A.indices[lo:hi][::-1].copy()
        A.data[lo:hi] = A.data[lo:hi][::-1].copy()
    A.has_sorted_indices = False
    d = np.where(h > 0, h, 1.0)
    ldl = PatternLDL()
    for mu in (1e-3, 4e-3, 1.6e-2):
        diag = h + mu * d + 1e-9
        dense = A.toarray()
        dense[np.diag_indices_from(dense)] = diag
        b = rng.normal(size=len(h))
        x = ldl.factor(A, diagonal=diag).solve(b)
        assert np.allclose(x, np.linalg.solve(dense, b), rtol=1e-8, atol=1e-12)
    assert (ldl.pattern_maps, ldl.factorizations, ldl.symbolic) == (1, 3, 1)
    # the matrix itself is left as it was (its values are read, not rewritten)
    assert np.array_equal(A.diagonal(), h)
    # without a diagonal the stored entries are used: the same as a sorted copy
    full = (A + sp.diags(1e-2 * d + 1e-9)).tocsc()
    other = PatternLDL()
    b = rng.normal(size=len(h))
    assert np.allclose(
        other.factor(full).solve(b), np.linalg.solve(full.toarray(), b), rtol=1e-8, atol=1e-12
    )


def test_levenberg_marquardt_with_an_unknown_no_residual_depends_on():
    """An unknown without residuals has no diagonal entry in J^T J: the damped
    matrix's pattern holds the diagonal all the same; the others converge as usual."""
    import scipy.sparse as sp

    from fabshell.optim.lsq import levenberg_marquardt

    target = np.array([1.0, -2.0, 0.0, 3.0])

    def fun(z):
        return np.r_[z[[0, 1, 3]] - target[[0, 1, 3]], 0.1 * (z[0] * z[1] + 2.0)]

    def jac(z):
        rows = [0, 1, 2, 3, 3]
        cols = [0, 1, 3, 0, 1]
        vals = [1.0, 1.0, 1.0, 0.1 * z[1], 0.1 * z[0]]
        return sp.csr_matrix((vals, (rows, cols)), shape=(4, 4))

    res = levenberg_marquardt(fun, jac, np.array([0.0, 0.0, 7.0, 0.0]), max_iterations=50)
    assert res.cost < 1e-20
    assert np.allclose(res.z[[0, 1, 3]], target[[0, 1, 3]], atol=1e-9)
    assert res.z[2] == 7.0  # nothing moves it


def test_levenberg_marquardt_checks_its_deadline_between_trial_steps():
    """A step whose trials are all rejected tries 12 dampings, each a factorization
    (minutes for a 49,152-face shell's batch): past its deadline it stops before
    the next trial, not only after the step; ``max_seconds`` is checked after a step."""
    import time

    import scipy.sparse as sp

    from fabshell.optim.lsq import levenberg_marquardt

    def fun(z):  # a kink at 0: every step along the (false) gradient goes uphill
        return np.array([1.0 + 1e6 * abs(z[0])])

    def jac(z):
        return sp.csr_matrix(np.array([[1.0]]))

    free = levenberg_marquardt(fun, jac, np.zeros(1), max_iterations=5, max_seconds=0.0)
    assert (free.stopped, free.evaluations) == ("no decrease", 13)
    late = levenberg_marquardt(
        fun, jac, np.zeros(1), max_iterations=5, deadline=time.perf_counter()
    )
    assert (late.stopped, late.evaluations) == ("time", 1)


def _coupled_grid(rng, m: int = 30, n_sets: int = 60, per: int = 30):
    """A grid Laplacian's normal matrix with ``n_sets`` extra unknowns, each tied to
    ``per`` scattered grid unknowns (as a big batch ties the mold features of
    large sets to their members all over the shell): heavy fill-in."""
    import scipy.sparse as sp

    n_grid = m * m
    eye, tri = sp.identity(m), sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
    lap = sp.kron(eye, tri) + sp.kron(tri, eye)
    rows = np.repeat(np.arange(n_sets), per)
    cols = rng.integers(0, n_grid, n_sets * per)
    tie = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_sets, n_grid))
    J = sp.vstack(
        [
            sp.hstack([lap, sp.csr_matrix((n_grid, n_sets))]),
            sp.hstack([tie, -float(per) * sp.identity(n_sets)]),
        ]
    ).tocsr()
    return (J.T @ J + 1e-3 * sp.identity(n_grid + n_sets)).tocsc(), lap.tocsc()


def test_pattern_ldl_hands_heavily_filled_factors_to_cholmod(rng):
    """Beyond SUPERNODAL_FILL_PER_COLUMN nonzeros per column of its factor, the
    sequence is refactorised with CHOLMOD's supernodal Cholesky: the same
    solutions as a dense solve (and as QDLDL), on refactorisations and on a
    widened pattern; a mesh-like matrix stays with QDLDL; a matrix that is not
    positive definite fails as QDLDL's failures do (RuntimeError)."""
    import scipy.sparse as sp

    from fabshell.core.sparse import SUPERNODAL_FILL_PER_COLUMN, PatternLDL, cholmod_module

    assert cholmod_module() is not None, "scikit-sparse (the dev extra) is not installed"
    heavy, lap = _coupled_grid(rng)
    n = heavy.shape[0]
    only_qdldl = PatternLDL(supernodal=False)
    ldl = PatternLDL()
    b = rng.normal(size=n)
    x = ldl.factor(heavy).solve(b)  # the first factor, QDLDL's, shows the fill
    assert ldl.backend == "qdldl" and ldl._heavy
    assert only_qdldl.factor(heavy)._solver.factors()[0].nnz > SUPERNODAL_FILL_PER_COLUMN * n
    assert np.allclose(x, np.linalg.solve(heavy.toarray(), b), rtol=1e-8, atol=1e-12)
    sym = ldl.symbolic
    for A in (2.0 * heavy, heavy + sp.diags(rng.uniform(0.1, 1.0, n))):
        x = ldl.factor(A).solve(b)
        assert ldl.backend == "cholmod" and ldl.symbolic == sym + 1  # one analysis
        dense = np.linalg.solve(A.toarray(), b)
        assert np.allclose(x, dense, rtol=1e-8, atol=1e-12)
        assert np.allclose(only_qdldl.factor(A).solve(b), dense, rtol=1e-8, atol=1e-12)
        assert only_qdldl.backend == "qdldl"
    far = sp.csc_matrix(([0.1, 0.1], ([0, n - 2], [n - 2, 0])), shape=(n, n))
    assert heavy[0, n - 2] == 0.0
    wide = (heavy + far).tocsc()
    x = ldl.factor(wide).solve(b)
    assert ldl.backend == "cholmod" and ldl.symbolic == sym + 2
    assert np.allclose(x, np.linalg.solve(wide.toarray(), b), rtol=1e-8, atol=1e-12)
    with pytest.raises(RuntimeError, match="CHOLMOD"):
        ldl.factor(-heavy)
    with pytest.raises(RuntimeError, match="failed factorisation"):
        ldl.solve(b)  # nothing stale is solved with
    assert np.allclose(ldl.factor(heavy).solve(b), np.linalg.solve(heavy.toarray(), b))
    # a mesh-like matrix fills in little: QDLDL throughout
    light = PatternLDL()
    for A in (lap, 3.0 * lap):
        bl = rng.normal(size=A.shape[0])
        assert np.allclose(light.factor(A).solve(bl), np.linalg.solve(A.toarray(), bl))
        assert light.backend == "qdldl" and not light._heavy


def test_guard_rows_match_finite_differences_and_act_only_beyond_the_targets(rng):
    """The guarded least squares' steep rows (``lsq_wall``): one per surface,
    planarity and facing item, zero while the item is inside its internal target,
    ``wall`` times the excess beyond it (times the root of its orbit's count), and
    their Jacobian matches finite differences."""
    from dataclasses import replace

    p = problem("c2-48", 9)
    z0 = p.initial_z()
    n0 = len(p.residuals(z0))
    p.opt = replace(p.opt, lsq_wall=10.0)
    p._jac_pattern = None  # the rows are part of the pattern
    blocks = ("planarity", "facing", "surface")
    for scale in (0.0, 0.01, 0.03):
        z = z0 + rng.normal(scale=scale, size=p.nz)
        v = p.scaled_violations(z)
        walls = p.residuals(z)[n0:]
        assert len(walls) == sum(len(v[b]) for b in blocks)
        beyond = np.concatenate([v[b] for b in blocks]) - 1.0
        assert np.array_equal(walls != 0.0, beyond > 0.0)
        lo = 10.0 * np.maximum(beyond, 0.0)  # orbit counts >= 1
        assert np.all(np.abs(walls) >= lo - 1e-9)
    assert np.count_nonzero(walls) > 0
    D = directions(rng, p.nz)
    ref = (p.jacobian(z) @ D.T).T
    assert np.abs(fd_directional(p.residuals, z, D) - ref).max() <= 1e-6 * np.abs(ref).max()


def test_workers_forked_after_cholmod_factorise_with_cholmod():
    """A process that has refactorised a heavy sequence with CHOLMOD (OpenMP
    regions) and then forks, as the search forks its workers, leaves the
    worker able to do the same: GNU libgomp's pool stays with the helper
    thread (:func:`fabshell.core.sparse.off_main_thread`), not with the forking
    thread (it hung in ``cholmod_super_numeric``: the second plan run in one
    Python process)."""
    import multiprocessing as mp

    import scipy.sparse as sp

    from fabshell.core.sparse import PatternLDL, cholmod_module

    assert cholmod_module() is not None, "scikit-sparse (the dev extra) is not installed"
    m = 20  # a 3-D grid Laplacian: supernodes large enough for OpenMP regions
    eye = sp.identity(m)
    d = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
    lap = sp.kron(sp.kron(d, eye), eye) + sp.kron(sp.kron(eye, d), eye)
    A = (lap + sp.kron(sp.kron(eye, eye), d) + 0.1 * sp.identity(m**3)).tocsc()
    parent = PatternLDL()
    parent.factor(A)
    parent.factor(A)
    assert parent.backend == "cholmod"
    worker = mp.get_context("fork").Process(target=_factor_twice_with_cholmod, args=(A,))
    worker.start()
    worker.join(120)
    hung = worker.is_alive()
    if hung:
        worker.kill()
    assert not hung, "the forked worker hung in its CHOLMOD factorisation"
    assert worker.exitcode == 0


def _factor_twice_with_cholmod(A) -> None:
    from fabshell.core.sparse import PatternLDL

    ldl = PatternLDL()
    ldl.factor(A)
    ldl.factor(A)
    b = np.ones(A.shape[0])
    assert ldl.backend == "cholmod" and np.allclose(A @ ldl.solve(b), b)


def test_pattern_ldl_sends_a_large_matrix_to_cholmod_from_its_first_factor(rng):
    """A matrix of more than SUPERNODAL_MIN_UNKNOWNS unknowns is factorised by CHOLMOD
    from the first (QDLDL's factorisation to show the fill took minutes on the
    49,152-face vault's batches), and solves as QDLDL does; a smaller one starts
    with QDLDL."""
    import scipy.sparse as sp

    from fabshell.core.sparse import SUPERNODAL_MIN_UNKNOWNS, PatternLDL

    side = int(np.sqrt(SUPERNODAL_MIN_UNKNOWNS)) + 2
    line = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(side, side))
    lap = (sp.kronsum(line, line) + 1e-2 * sp.identity(side * side)).tocsc()
    assert lap.shape[0] > SUPERNODAL_MIN_UNKNOWNS
    b = rng.normal(size=lap.shape[0])
    ldl = PatternLDL()
    x = ldl.factor(lap).solve(b)
    assert ldl.backend == "cholmod" and ldl.symbolic == 1
    assert np.allclose(x, PatternLDL(supernodal=False).factor(lap).solve(b), rtol=1e-9)
    assert np.linalg.norm(lap @ x - b) <= 1e-9 * np.linalg.norm(b)
    x2 = ldl.factor(2.0 * lap).solve(b)  # refactorised on the same analysis
    assert ldl.backend == "cholmod" and ldl.symbolic == 1
    assert np.allclose(x2, 0.5 * x, rtol=1e-9)
    small = lap[:1000, :1000].tocsc()
    assert PatternLDL().factor(small).backend == "qdldl"
