"""An attempt measured from its start state's figures (fabshell.search.delta) is,
to the bit, its whole shell measured."""

import numpy as np
import pytest
from conftest import merge_search

from fabshell.elements.molds import build_molds


def _same(m1, m2) -> None:
    d1, d2 = m1.to_dict(), m2.to_dict()
    d1.pop("chord_deviation_m"), d2.pop("chord_deviation_m")
    assert d1 == d2
    np.testing.assert_array_equal(m1.per_element_congruence_mm, m2.per_element_congruence_mm)
    np.testing.assert_array_equal(m1.per_cluster_volume_spread, m2.per_cluster_volume_spread)


def test_a_local_attempt_measured_from_its_start_is_its_whole_shell_measured():
    """c2-768's local merges from its orbits, kept or not: the metrics, per-element
    congruence, per-set volume spread, solids and vertex figures measured from
    the start state's figures equal those of measuring the whole shell, and
    only a small share of the sets was built again; so are its solids set back
    for the bearing test and their bearing; bevels changed on one set
    (no vertex moved) are measured from the start as well."""
    from fabshell.search import delta

    s = merge_search("c2-768", local_merges=True, workers=1)
    ev = s.evaluator
    st = s.initial_state()
    ref = ev.reference(st)
    tried = rebuilt = 0
    for c in s.candidates(st, set(), 2)[:12]:
        lab, perm = s.merged_state(st, [c])
        a = ev.assignment(lab, perm)
        merged = {int(lab[c.orbit_a])}
        prob = s.problem(a, st, lab, merged)
        from fabshell.optim import optimize

        res = optimize(prob, prob.initial_z())
        if res.gave_up:
            continue
        x, b = res.vertices, res.bevels
        vm, vp = ev.measure_vertices(x, st)
        assert vp.reference is ref
        whole_vm, whole_vp = ev.measure_vertices(x)
        assert whole_vp.reference is None
        assert vm.values() == whole_vm.values()
        np.testing.assert_array_equal(vp.distance_m, whole_vp.distance_m)
        np.testing.assert_array_equal(vp.normals, whole_vp.normals)
        for name in ("planarity_m", "orientation_rad", "area_ratio", "corner_turn"):
            np.testing.assert_array_equal(getattr(vp.faces, name), getattr(whole_vp.faces, name))
        m = ev.measured(x, a, b, vp)
        V = ev.elements(x, a, b)
        m_whole, ms = ev.measure(x, a, b, vertex_part=whole_vp)
        _same(m, m_whole)
        np.testing.assert_array_equal(V, ms.elements.vertices)
        # the bearing once set back: the sets whose setbacks changed built again
        ev.short_bearings(x, a, b, st)
        _, set_back = ev._last_short
        whole = ev._set_back(x, a, b, V)
        assert set_back.setbacks is not None and set_back.V is not whole.V
        for name in ("setbacks", "V", "bearing"):
            np.testing.assert_array_equal(getattr(set_back, name), getattr(whole, name))
        _, faces_moved = delta.changed_vertices(ref, x, ev.mesh.faces)
        changed, _ = delta.changed_sets(ref, faces_moved, a, b)
        assert 0 < changed.sum() < a.k / 4
        tried += 1
        rebuilt += int(changed.sum())
    assert tried >= 6

    a0 = ev.assignment(st.orbit_label, st.orbit_perm)
    b = st.slot_bevels.copy()
    b[3] += 0.002
    _, vp = ev.measure_vertices(st.x, st)
    _same(ev.measured(st.x, a0, b, vp), ev.measure(st.x, a0, b)[0])
    changed, _ = delta.changed_sets(ref, np.zeros(len(a0.labels), bool), a0, b)
    assert np.flatnonzero(changed).tolist() == [3]
    mesh = ev.mesh.with_vertices(st.x)
    V0 = build_molds(mesh, st.x, a0, b, ev.params.thickness_m, ev.mode).elements.vertices
    np.testing.assert_array_equal(ev.elements(st.x, a0, b), V0)


@pytest.mark.parametrize(
    "params",
    [{}, {"bevel_mode": "prism", "allow_flip": True}, {"bevel_mode": "exact"}],
    ids=["mold", "prism-flips", "exact"],
)
def test_any_change_measured_from_a_start_is_the_whole_shell_measured(params):
    """c2-192, from its orbits: random vertices moved, random sets' bevels turned
    and two sets merged, in every combination: measured from the start state's
    figures, the metrics, solids and vertex figures are those of the whole
    shell measured (exact bevels, which depend on the neighbours' planes, are
    measured whole)."""
    from fabshell.search import delta

    s = merge_search("c2-192", local_merges=True, workers=1, **params)
    ev = s.evaluator
    st = s.initial_state()
    ref = ev.reference(st)
    rng = np.random.default_rng(7)
    cands = s.candidates(st, set(), 2)
    for trial in range(9):
        move, turn, merge = trial % 3 != 0, trial % 3 != 1, trial >= 3
        lab, perm = s.merged_state(st, [cands[trial]]) if merge else (st.orbit_label, st.orbit_perm)
        a = ev.assignment(lab, perm)
        x = st.x.copy()
        if move:
            v = rng.choice(len(x), 4, replace=False)
            x[v] += rng.normal(0.0, 2e-3, (4, 3))
        b = np.zeros((a.k, 4))
        b[lab] = st.slot_bevels[st.orbit_label]
        if turn and ev.mode.value == "mold":
            b[rng.choice(a.k, 2, replace=False)] += rng.normal(0.0, 0.01, (2, 4))
        vm, vp = ev.measure_vertices(x, st)
        whole_vm, whole_vp = ev.measure_vertices(x)
        assert vm.values() == whole_vm.values()
        np.testing.assert_array_equal(vp.distance_m, whole_vp.distance_m)
        m = ev.measured(x, a, b, vp)
        m_whole, ms = ev.measure(x, a, b, vertex_part=whole_vp)
        _same(m, m_whole)
        np.testing.assert_array_equal(ev.elements(x, a, b), ms.elements.vertices)
        if ev.mode.value != "exact" and (move or merge):
            _, faces_moved = delta.changed_vertices(ref, x, ev.mesh.faces)
            changed, _ = delta.changed_sets(ref, faces_moved, a, b)
            assert changed.any()
