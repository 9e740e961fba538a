"""Merges optimized over the region they touch (``local_merges``, issue 29)."""

import numpy as np
from conftest import merge_search


def test_a_local_merge_moves_only_its_region_and_its_result_is_measured_whole():
    """A kept local merge moves no vertex outside the region of the merged sets'
    faces and the faces next to them; the whole shell measured on its own (not by
    the search) meets every tolerance with its bevels."""
    s = merge_search("c2-192", local_merges=True, workers=1)
    st = s.initial_state()
    for c in s.candidates(st, set(), 2):
        new, metrics, (prob, res, a) = s.attempt(st, [c], "test", give_up=True)
        if new is not None:
            break
    assert new is not None and prob.local and prob.ny < 3 * s.mesh.n_vertices // 4
    moved = np.any(new.x != st.x, axis=1)
    assert moved.any() and not np.any(moved & ~prob.moving)
    m, _ = s.evaluator.measure(new.x, a, new.slot_bevels)
    assert m.feasible


def test_local_merges_end_with_the_whole_shell_stage_and_do_not_depend_on_workers():
    """c2-192 with ``local_merges``: every merge is first tried over its region;
    once every local attempt of a pass has failed, the 2-nearest merges are tried
    over the whole shell, and the search establishes k_min only after that stage
    (named in its text); with an attempt budget, 1 worker and 2 give the same
    answer to the bit."""
    r = merge_search("c2-192", local_merges=True, workers=2).run()
    assert r.feasible and r.established.startswith("k_min =")
    assert "optimized over the whole shell" in r.established
    assert r.extra["final_pass"]["whole_shell_infeasible"] > 0
    assert any("whole shell" in rec.note for rec in r.records)
    budget = 200
    one = merge_search("c2-192", local_merges=True, workers=1, max_attempts=budget).run()
    two = merge_search("c2-192", local_merges=True, workers=2, max_attempts=budget).run()
    assert one.k == two.k and one.extra["final_pass"]["attempts"] == budget
    np.testing.assert_array_equal(one.state.orbit_label, two.state.orbit_label)
    np.testing.assert_array_equal(one.state.x, two.state.x)
    np.testing.assert_array_equal(one.state.slot_bevels, two.state.slot_bevels)


def test_what_the_joint_tests_carry_from_a_kept_attempt_is_what_a_fresh_measure_gives():
    """The node and bearing tests of an attempt compare it with the state it starts
    from; a kept attempt's own figures are carried as that state's, and a state is
    known by its content (a worker receives it pickled anew).  From a state a kept
    merge made, the start state's depths most trimmed that candidates ask for, and
    their counts, are those an evaluator measuring that state afresh gives."""
    import pickle

    from fabshell.optim import optimize

    s = merge_search("c2-192", local_merges=True, workers=1)
    st = s.initial_state()
    for c in s.candidates(st, set(), 2):
        new, _, _ = s.attempt(st, [c], "test", give_up=True)
        if new is not None:
            break
    assert new is not None
    carried = s.evaluator
    assert carried._elements_of[1][5]  # depths of the kept attempt's changed pairs
    fresh = pickle.loads(pickle.dumps(carried))
    fresh._elements_of, fresh._bearings_of = (None, None), (None, None)
    fresh._reference_of = (None, None)
    as_sent = pickle.loads(pickle.dumps(new))
    for c in s.candidates(new, set(), 2)[:8]:
        lab, perm = s.merged_state(new, [c])
        a = s.evaluator.assignment(lab, perm)
        res = optimize(p := s.problem(a, new, lab, {int(lab[c.orbit_a])}), p.initial_z())
        counts = [
            (
                ev.untrimmable(res.vertices, a, res.bevels, state),
                ev.short_bearings(res.vertices, a, res.bevels, state),
            )
            for ev, state in ((carried, as_sent), (fresh, new))
        ]
        assert counts[0] == counts[1]
    depths_carried, depths_fresh = carried._elements_of[1][5], fresh._elements_of[1][5]
    common = sorted(set(depths_carried) & set(depths_fresh))
    assert len(common) > 20  # the pairs the candidates asked about, measured both ways
    assert [depths_carried[r] for r in common] == [depths_fresh[r] for r in common]
    (key_c, set_back_c), (key_f, set_back_f) = carried._bearings_of, fresh._bearings_of
    assert key_c == key_f
    for name in ("setbacks", "V", "bearing"):
        np.testing.assert_array_equal(getattr(set_back_c, name), getattr(set_back_f, name))
    # the figures the kept attempt's measure built are those of measuring it afresh
    (key_c, ref_c), (key_f, ref_f) = carried._reference_of, fresh._reference_of
    assert key_c == key_f
    np.testing.assert_array_equal(ref_c.V, ref_f.V)
    np.testing.assert_array_equal(ref_c.contacts.angle_rad, ref_f.contacts.angle_rad)
    np.testing.assert_array_equal(ref_c.elements.congruence_m, ref_f.elements.congruence_m)
    np.testing.assert_array_equal(ref_c.vertex.distance_m, ref_f.vertex.distance_m)
