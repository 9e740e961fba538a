"""The polish after the search keeps nlopt's point only when it narrows the widest
joint, measured on the solids; F_t's polish, which the former default kept,
widens c2-48's joints."""

from __future__ import annotations

import numpy as np
import pytest

from fabshell.elements.joints import contact_joints, joints_open
from fabshell.elements.metrics import contacts
from fabshell.io.inputs import load_case
from fabshell.params import RunParameters
from fabshell.pipeline import _polish, run_shell


@pytest.fixture(scope="module")
def c2_48():
    params = RunParameters(max_attempts=1000, max_seconds=1e5)
    held = []
    r = run_shell(load_case("c2-48"), params, search_hook=held.append)
    return r, held[0], params


def _widest_mm(search, x, a, bevels) -> float:
    """The widest joint beyond the nominal, recomputed from the solids' side faces
    (not from the metrics' record)."""
    _, ms = search.evaluator.measure(x, a, bevels)
    mesh = search.mesh.with_vertices(x)
    pairs = contacts(mesh)
    J = contact_joints(ms.elements.vertices, pairs, bodies=False)
    return float(np.nanmax(joints_open(J, pairs, a)) * 1e3)


@pytest.mark.parametrize("objective", ["F_t", "widest_joint"])
def test_the_polish_never_widens_the_joints(c2_48, objective):
    r, search, params = c2_48
    a = r.search.assignment
    x, bevels, p = _polish(search, r.search, params, None, "LD_MMA", objective, 150)
    before = p["widest_joint_before_mm"]
    assert p["evaluations"] > 0
    kept = _widest_mm(search, x, a, bevels)
    assert kept <= before + 1e-9
    assert p["accepted"] == (p["widest_joint_after_mm"] < before)
    if objective == "F_t":  # it lowers F_t and widens the joint: refused
        assert p["objective_after"] < p["objective_before"]
        assert p["widest_joint_after_mm"] > 2 * before and not p["accepted"]
    m, _ = search.evaluator.measure(x, a, bevels)
    assert m.feasible


def test_an_answer_whose_package_misses_steps_back_to_an_earlier_kept_state(c2_48):
    """The search keeps its last states; when the answer's package (set-back solids,
    OCCT distances) misses a tolerance, the pipeline gives the smallest earlier k
    whose package meets them all.  Forced here with a joint tolerance just under
    what the answer's package measures."""
    from dataclasses import replace

    from fabshell.cad.occ import OCCDesign
    from fabshell.pipeline import _final_measure, _package_meets, _step_back

    r, search, params = c2_48
    res = r.search
    assert res.earlier and [s.k for s in res.earlier] == sorted(s.k for s in res.earlier)
    assert all(s.k > res.k for s in res.earlier)
    strict = replace(params, tol_joint_open_mm=0.999 * r.metrics.joints_open_mm.value)
    occ = OCCDesign(r.design)
    x, bevels, polish = _polish(search, res, strict, None)
    final = _final_measure(r.planar, x, res.assignment, bevels, strict, search, r.design, occ)
    assert not _package_meets(final, strict) and final[2].failing() == ["joints_open"]
    back, _, measured = _step_back(
        search, res, polish, final, r.planar, strict, r.design, occ, None
    )
    # the newest earlier state (the smallest k above the answer's) meets them here
    assert back.k == res.earlier[0].k > res.k
    assert back.state is res.earlier[0] and back.assignment.k == back.k
    assert _package_meets(measured, strict) and measured[2].feasible
    assert measured[2].joints_open_mm.value <= strict.tol_joint_open_mm
    assert back.extra["stepped_back_from"] == {"k": res.k, "missed": "joints_open"}
    assert back.established.startswith(f"k = {back.k}, stepped back from the search's k = {res.k}")
    # tighter: the newest fails too, the next (of c2-48's two, the exact orbits) is taken
    assert len(res.earlier) == 2
    tighter = replace(params, tol_joint_open_mm=1e-6)
    final = _final_measure(r.planar, x, res.assignment, bevels, tighter, search, r.design, occ)
    back, _, measured = _step_back(
        search, res, polish, final, r.planar, tighter, r.design, occ, None
    )
    assert back.state is res.earlier[-1] and back.k == res.earlier[-1].k
    assert measured[2].joints_open_mm.value <= 1e-6 and _package_meets(measured, tighter)


def test_a_package_the_polish_spoils_is_given_with_the_bevels_the_search_kept(c2_48):
    """The polish's minimax bevels narrow the joints but can lower the bearing
    (their corner trims): with a bearing tolerance between the two packages'
    measures, the pipeline gives the answer's k with the bevels the search kept,
    not an earlier state."""
    from dataclasses import replace

    from fabshell.cad.occ import OCCDesign
    from fabshell.pipeline import _final_measure, _package_meets, _step_back

    r, search, params = c2_48
    res = r.search
    st = res.state
    occ = OCCDesign(r.design)
    x, bevels, polish = _polish(search, res, params, None)
    assert not np.array_equal(bevels, st.slot_bevels)  # the minimax bevels replaced them

    def package(x, bevels, p):
        return _final_measure(r.planar, x, res.assignment, bevels, p, search, r.design, occ)

    polished = package(x, bevels, params)[2].joints_bearing.value
    kept = package(st.x, st.slot_bevels, params)[2].joints_bearing.value
    assert polished < kept  # c2-48: 0.941 against 0.970
    strict = replace(params, tol_bearing=0.5 * (polished + kept))
    final = package(x, bevels, strict)
    assert final[2].failing() == ["joints_bearing"]
    back, polish_back, measured = _step_back(
        search, res, polish, final, r.planar, strict, r.design, occ, None
    )
    assert back.state is st and back.k == res.k
    assert polish_back["kept"] is False and polish_back["package_missed"] == "joints_bearing"
    assert _package_meets(measured, strict)
    # the package's solids are the kept bevels', and bear as measured: recomputed
    # from its solids and their corner trims
    optimized, ms = measured[0], measured[1]
    assert np.array_equal(ms.bevels, st.slot_bevels)
    J = contact_joints(ms.elements.vertices, contacts(optimized), trims_m=ms.element_trims())
    assert J.bearing_min.min() == pytest.approx(kept, abs=1e-9) and kept >= strict.tol_bearing
    assert back.established.startswith(f"k = {res.k}: with the polish's bevels its package misses")
