"""Bevels turned for the joints' bearing (fabshell.optim.bearing), measured by OCCT."""

from __future__ import annotations

import numpy as np
from conftest import formfound

from fabshell.elements.figures import contact_angles, folded_solids
from fabshell.elements.hexahedra import build_elements
from fabshell.elements.joints import side_faces
from fabshell.elements.metrics import contacts
from fabshell.optim.bearing import (
    BEARING_MARGIN,
    _contact_figures,
    _difference_layout,
    bearing_bevels,
)
from fabshell.params import RunParameters
from fabshell.search import MergeSearch
from fabshell.shape.surface import build_design_surface
from fabshell.shape.symmetry import detect_symmetry, symmetrize


def _search(case: str, **params) -> MergeSearch:
    m = formfound(case).planar.mesh
    sym = detect_symmetry(m)
    m = symmetrize(m, sym)
    return MergeSearch(m, build_design_surface(m), sym, RunParameters(workers=1, **params))


def _occt_bearing(A: np.ndarray, B: np.ndarray) -> float:
    """The smaller fraction of side faces ``A`` and ``B`` ``(4, 3)`` in their common, by
    OCCT: B projected onto A's plane, the boolean common of the two faces, its area."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeFace, BRepBuilderAPI_MakePolygon
    from OCP.BRepGProp import BRepGProp
    from OCP.gp import gp_Pnt
    from OCP.GProp import GProp_GProps

    n = np.cross(A[2] - A[0], A[3] - A[1])
    n /= np.linalg.norm(n)
    Bp = B - np.outer((B - A.mean(axis=0)) @ n, n)

    def face(P):
        poly = BRepBuilderAPI_MakePolygon()
        for p in P:
            poly.Add(gp_Pnt(*map(float, p)))
        poly.Close()
        return BRepBuilderAPI_MakeFace(poly.Wire(), True).Face()

    def area(shape):
        g = GProp_GProps()
        BRepGProp.SurfaceProperties_s(shape, g)
        return g.Mass()

    fa, fb = face(A), face(Bp)
    op = BRepAlgoAPI_Common(fa, fb)
    op.Build()
    common = area(op.Shape())
    return min(common / area(fa), common / area(fb))


def test_bevels_turned_for_the_bearing_meet_it_within_the_facing_tolerance():
    """c2-768's orbits with a bearing tolerance of 0.8: the bisectors (the minimax
    bevels, facing 0) bear on 0.739 of a side face.  The bevels turned for it bear
    on at least 0.8 + the margin everywhere, as OCCT measures the side faces'
    common, with the facing deviation within its tolerance and no folded solid;
    the search starts from them and meets every tolerance; nothing is turned where
    no contact is short."""
    s = _search("c2-768", tol_bearing=0.8)
    ev = s.evaluator
    st = s.initial_state()
    a = ev.assignment(st.orbit_label, st.orbit_perm)
    prob = s.problem(a, st, st.orbit_label)
    bisectors = prob.slot_bevels(prob.initial_z())
    pairs = contacts(ev.mesh)
    before, ms0 = ev.measure(st.x, a, bisectors)
    assert before.failing() == ["joints_bearing"] and before.joints_bearing.value < 0.75

    b = bearing_bevels(
        st.x[ev.mesh.faces],
        a.labels,
        a.side_slot(),
        bisectors,
        pairs,
        ev.mesh.face_neighbors,
        ev.params.thickness_m,
        0.8,
        ev.params.tolerances.facing_rad,
    )
    assert b is not None and not np.array_equal(b, bisectors)
    # the start state is the bearing rescue of the bisectors
    np.testing.assert_array_equal(st.slot_bevels, b)
    after, ms = ev.measure(st.x, a, b)
    assert after.feasible, after.failing()
    V = ms.elements.vertices
    assert not folded_solids(V).any()
    assert contact_angles(V, pairs).max() / 2 <= ev.params.tolerances.facing_rad
    # OCCT's bearing of every contact that was short, and of a sample of the rest
    S, S0 = side_faces(V), side_faces(ms0.elements.vertices)
    was = np.array([_occt_bearing(S0[p[0], p[1]], S0[p[2], p[3]]) for p in pairs])
    short = np.flatnonzero(was < 0.8)
    assert short.size
    rest = np.flatnonzero(was >= 0.8)[::7]
    now = np.array([_occt_bearing(S[p[0], p[1]], S[p[2], p[3]]) for p in pairs[short]])
    assert now.min() >= 0.8 + BEARING_MARGIN - 1e-6
    others = np.array([_occt_bearing(S[p[0], p[1]], S[p[2], p[3]]) for p in pairs[rest]])
    assert np.all(others >= np.minimum(was[rest], 0.8 + BEARING_MARGIN) - 1e-6)
    # the vertices are the same, so only the joints' metrics change
    assert after.surface_deviation_m.value == before.surface_deviation_m.value
    # nothing short: nothing turned
    kw = dict(thickness_m=ev.params.thickness_m, tol_facing_rad=ev.params.tolerances.facing_rad)
    args = (st.x[ev.mesh.faces], a.labels, a.side_slot(), b, pairs, ev.mesh.face_neighbors)
    assert bearing_bevels(*args, tol_bearing=0.8, **kw) is None
    # a start beyond the LP's +-1 rad (the least squares' bevels are not bounded) is
    # within the bounds it starts from (nlopt refused lower > upper: a c2-768 search)
    wide = bisectors.copy()
    wide[a.labels[pairs[short[0], 0]]] = 1.2
    args = (st.x[ev.mesh.faces], a.labels, a.side_slot(), wide, pairs, ev.mesh.face_neighbors)
    out = bearing_bevels(*args, tol_bearing=0.8, **kw)
    assert out is None or np.isfinite(out).all()


def test_a_search_whose_orbits_bear_short_finds_merges_with_the_turned_bevels():
    """Without the turned bevels c2-768 at a bearing tolerance of 0.8 has no k that meets
    every tolerance (its orbits bear 0.739); with them the search merges and its
    answer meets every tolerance when measured again."""
    s = _search("c2-768", tol_bearing=0.8, max_attempts=40, max_seconds=1e5)
    r = s.run()
    assert r.feasible and r.k < r.n_orbits
    ev = s.evaluator
    a = ev.assignment(r.state.orbit_label, r.state.orbit_perm)
    m, _ = ev.measure(r.state.x, a, r.state.slot_bevels)
    assert m.feasible and m.joints_bearing.value >= 0.8


def test_each_steps_differences_rebuild_only_its_sets_faces_and_match_rebuilding_all():
    """The forward differences of the bearing and the side planes' angle, one step per
    slot of a few sets of c2-768's orbits, measured on the copies of the stepped
    set's faces only, equal those of rebuilding every face."""
    s = _search("c2-768")
    ev = s.evaluator
    st = s.initial_state()
    a = ev.assignment(st.orbit_label, st.orbit_perm)
    pairs = contacts(ev.mesh)
    sets = np.array([3, 17, 40])
    moved = np.isin(a.labels, sets)
    C = np.flatnonzero(moved[pairs[:, 0]] | moved[pairs[:, 2]])
    F, local = np.unique(pairs[C][:, [0, 2]], return_inverse=True)
    local = local.reshape(-1, 2)
    cp = np.stack([local[:, 0], pairs[C, 1], local[:, 1], pairs[C, 3]], axis=1)
    var = np.full(a.k, -1)
    var[sets] = np.arange(len(sets))
    face_set = var[a.labels[F]]
    fd = _difference_layout(face_set, cp, len(sets))
    assert len(fd.faces) == 4 * np.count_nonzero(face_set >= 0)
    P = st.x[ev.mesh.faces][F]
    side = a.side_slot()[F]
    h, t = 1e-6, ev.params.thickness_m

    def bevels(B):
        return B[a.labels[F][:, None], side]

    fb = bevels(st.slot_bevels)
    slot = np.where(face_set[:, None] >= 0, 4 * face_set[:, None] + side, -1)
    stepped = fb[fd.faces] + h * (slot[fd.faces] == fd.face_var[:, None])
    el = build_elements(np.concatenate([P, P[fd.faces]]), t, np.concatenate([fb, stepped]))
    b, th = _contact_figures(el, np.concatenate([cp, fd.pairs]))
    c = len(cp)
    for i in range(4 * len(sets)):
        B = st.slot_bevels.copy()
        B[sets[i // 4], i % 4] += h
        b_all, th_all = _contact_figures(build_elements(P, t, bevels(B)), cp)
        rows = fd.pair_row[fd.pair_var == i]
        np.testing.assert_array_equal(b[c:][fd.pair_var == i], b_all[rows])
        np.testing.assert_array_equal(th[c:][fd.pair_var == i], th_all[rows])
        # the contacts no copy measures are those the step does not change
        rest = np.setdiff1d(np.arange(c), rows)
        np.testing.assert_array_equal(b_all[rest], b[:c][rest])
        np.testing.assert_array_equal(th_all[rest], th[:c][rest])
