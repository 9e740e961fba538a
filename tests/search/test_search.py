"""The k search with merges tried side by side in worker processes."""

import re

import numpy as np
import pytest
from conftest import formfound, same_answer

from fabshell.elements.metrics import VertexMetrics
from fabshell.params import RunParameters
from fabshell.search import MergeSearch, Stop
from fabshell.search.tuning import SearchTuning
from fabshell.shape.surface import build_design_surface
from fabshell.shape.symmetry import detect_symmetry, symmetrize


def _search(workers: int, case: str = "c2-48", **params) -> MergeSearch:
    """A search of ``case``'s symmetrized planar shell with ``RunParameters(workers, **params)``."""
    planar = formfound(case).planar.mesh
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    return MergeSearch(
        planar, build_design_surface(planar), sym, RunParameters(workers=workers, **params)
    )


def test_side_by_side_search_is_deterministic_and_feasible():
    """Two worker processes: the first feasible merge in candidate order wins, so two runs
    give the same answer; it meets every tolerance, and it is no worse than N/g."""
    r1 = _search(2).run()
    r2 = _search(2).run()
    assert any("side by side" in rec.note for rec in r1.records)
    assert r1.feasible and r1.k <= r1.n_orbits and r1.k == r2.k
    np.testing.assert_array_equal(r1.state.orbit_label, r2.state.orbit_label)
    np.testing.assert_allclose(r1.state.x, r2.state.x, atol=0, rtol=0)
    assert r1.established.startswith("k_min =")
    # one record per attempt, also for the attempts made in the workers
    assert sum(rec.merges > 0 for rec in r1.records) == len(r1.records) - 1
    assert sum("single merges side by side" in rec.note for rec in r1.records) >= 2


def test_an_attempt_budget_stops_the_search_at_the_same_place_every_time():
    """``max_attempts``: the search reads that many optimized attempts and stops
    (with or without workers, whose attempts run ahead but are read in order),
    whatever the clock; two runs give the same sets and vertices to the last bit,
    the answer says which budget stopped it, and a budget larger than the search
    needs changes nothing."""
    full = _search(2).run()
    n_full = full.extra["final_pass"]["attempts"]
    assert n_full == len(full.records) - 1  # every record but the orbits' is an attempt
    budget = n_full // 2
    for workers in (1, 2):
        runs = [_search(workers, max_attempts=budget).run() for _ in range(2)]
        for r in runs:
            assert r.extra["final_pass"]["attempts"] == budget == len(r.records) - 1
            assert r.established.startswith(f"attempt budget of {budget} reached at k = {r.k}")
            assert r.feasible and r.k >= full.k
        np.testing.assert_array_equal(runs[0].state.orbit_label, runs[1].state.orbit_label)
        np.testing.assert_array_equal(runs[0].state.x, runs[1].state.x)
    roomy = _search(2, max_attempts=n_full + 50).run()
    assert roomy.k == full.k and roomy.established.startswith("k_min =")
    np.testing.assert_array_equal(roomy.state.orbit_label, full.state.orbit_label)
    np.testing.assert_array_equal(roomy.state.x, full.state.x)


def test_final_pass_stream_reads_results_in_order():
    """The final pass runs its attempts a few ahead in the workers and reads them in
    order: the first feasible merge wins, every failure before it is on record and
    marked failed, nothing after it is read; the winner is the one a single
    process trying them one by one keeps."""
    s2, s1 = _search(2), _search(1)
    for s in (s1, s2):
        s.deadline = Stop(float("inf"))
        s.failed, s.tries, s.missed_by, s.version = {}, {}, {}, 0
    st = s1.initial_state()
    cands = s1.candidates(st, {}, st.k - 1)
    near = s1.candidates(st, {}, 2)[0]
    far = [c for c in cands[::-1] if s1.pair_key(st, c) != s1.pair_key(st, near)][:5]
    order = far + [near] + far[:2]  # five that fail, the one that works, two more
    try:
        n0 = len(s2.records)
        won, failed = s2.attempt_stream(st, order, "test", Stop(float("inf")))
    finally:
        s2.close_workers()
    recs = s2.records[n0:]
    assert [r.feasible for r in recs] == [False] * 5 + [True] and failed == 5
    assert all(s2.failed[s2.pair_key(st, c)] == 0 for c in far)
    assert s2.version == 1 and s2.pair_key(st, near) not in s2.failed
    alone = None
    for c in order:
        alone = s1.attempt_each(st, [s1.with_mirror(st, c)], "test")
        if alone is not None:
            break
    np.testing.assert_array_equal(won.orbit_label, alone.orbit_label)
    np.testing.assert_allclose(won.x, alone.x, atol=1e-9)
    # past the stop time nothing is started
    n1 = len(s2.records)
    assert s2.attempt_stream(st, order, "test", Stop(0.0)) == (None, 0) and len(s2.records) == n1
    s2.close_workers()


def _split_in_one_and_two_processes(first_pairs: int, n_groups: int) -> dict:
    """``try_groups`` on a batch of the ``first_pairs`` nearest pairs and the least
    alike, ``n_groups`` groups, with 1 and with 2 workers: workers -> (new, ok,
    bad, records, groups)."""
    out = {}
    for workers in (1, 2):
        s = _search(workers)
        s.deadline = Stop(float("inf"))
        s.failed, s.tries, s.missed_by, s.version = {}, {}, {}, 0
        st = s.initial_state()
        order = s.candidates(st, {}, 2)[:first_pairs] + s.candidates(st, {}, st.k - 1)[::-1]
        groups = s.disjoint_groups(st, order, n_groups)
        assert len(groups) == n_groups
        n0 = len(s.records)
        try:
            new, ok, bad = s.try_groups(st, groups, "test")
        finally:
            s.close_workers()
        assert s.pending_run_ahead == 0
        out[workers] = (new, ok, bad, s.records[n0:], groups)
    return out


def test_a_failed_small_batch_reads_its_groups_run_ahead():
    """A failed batch of two groups goes on with one of them alone from the same
    geometry; with workers, both were started alone while the batch was optimized,
    and the one the split needs is read instead of optimized again: the same
    attempts, outcomes and state as one process making them in turn."""
    # the nearest pair (it works alone) and the least alike (it fails)
    out = _split_in_one_and_two_processes(1, 2)
    (new1, ok1, bad1, recs1, _), (new2, ok2, bad2, recs2, _) = out[1], out[2]
    assert (ok1, bad1) == (ok2, bad2) and ok1 >= 1 and bad1 >= 1
    assert [(r.k, r.feasible, r.merges) for r in recs1] == [
        (r.k, r.feasible, r.merges) for r in recs2
    ]
    assert len(recs2) >= 2 and not recs2[0].feasible  # the batch failed, then the split
    # the notes say where each attempt stands in the split, as one process's do
    assert any(", run ahead" in r.note for r in recs2)
    assert [r.note.split(" (")[0] for r in recs1] == [
        r.note.split(" (")[0].replace(", run ahead", "") for r in recs2
    ]
    np.testing.assert_array_equal(new1.orbit_label, new2.orbit_label)
    np.testing.assert_allclose(new1.x, new2.x, atol=1e-9)


def test_a_failed_large_batch_reads_its_first_half_run_ahead():
    """A failed batch of four groups goes on with its first half from the same
    geometry; with workers that half was optimized as a batch in a worker while
    the whole was, and is read (with the violations its split needs) instead of
    optimized again: the same attempts, outcomes and state as one process."""
    # the two nearest pairs, then the least alike: 4 groups, 7 merges, too many
    out = _split_in_one_and_two_processes(2, 4)
    groups = out[2][4]
    (new1, ok1, bad1, recs1, _), (new2, ok2, bad2, recs2, _) = out[1], out[2]
    assert (ok1, bad1) == (ok2, bad2) and ok1 >= 1 and bad1 >= 1
    assert [(r.k, r.feasible, r.merges) for r in recs1] == [
        (r.k, r.feasible, r.merges) for r in recs2
    ]
    assert not recs2[0].feasible and recs2[0].merges == sum(len(g) for g in groups)
    first_half = recs2[1]  # a batch of two groups, read from the worker
    assert first_half.note.startswith("test, first half, run ahead") and first_half.merges >= 2
    assert [r.note.split(" (")[0] for r in recs1] == [
        r.note.split(" (")[0].replace(", run ahead", "") for r in recs2
    ]
    np.testing.assert_array_equal(new1.orbit_label, new2.orbit_label)
    np.testing.assert_allclose(new1.x, new2.x, atol=1e-9)


def test_one_worker_has_no_pool(monkeypatch):
    """With one worker the search forks no worker processes at all."""
    import concurrent.futures

    made = []
    real = concurrent.futures.ProcessPoolExecutor

    def counting(*args, **kwargs):
        made.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", counting)
    s = _search(1)
    r = s.run()
    assert r.feasible and not any("side by side" in rec.note for rec in r.records)
    assert made == [] and s.pending_run_ahead == 0


def test_search_with_time_left_tries_every_pair_of_sets():
    """c2-48 finishes well inside its budget, so the final pass widens to every pair
    of sets: the count of pairs it reports is checked against the sets themselves
    (pairs that are mirror images of each other count once), and every one of them
    has an infeasible attempt on record."""
    s = _search(1)
    r = s.run()
    fp = r.extra["final_pass"]
    assert r.feasible and fp["reach"] == "all" and "every pair of sets" in r.established
    lab = r.state.orbit_label
    mo = s.sym.mirror_orbit
    sets = [frozenset(np.flatnonzero(lab == i).tolist()) for i in range(r.k)]
    index = {m: i for i, m in enumerate(sets)}
    mirror = [index[frozenset(mo[list(m)].tolist())] for m in sets]
    pairs = {
        min(frozenset((a, b)), frozenset((mirror[a], mirror[b])), key=sorted)
        for a in range(r.k)
        for b in range(a + 1, r.k)
    }
    assert fp["candidates"] == fp["tried_infeasible"] == len(pairs)
    last = max(i for i, rec in enumerate(r.records) if rec.feasible)
    assert r.records[last].k == r.k
    after = r.records[last + 1 :]  # every attempt after the last merge kept fails
    assert any(rec.note.startswith("final pass") for rec in after)
    assert not any(rec.feasible for rec in after)
    # the passes at the final k widened 2 -> 4 -> ... -> every pair; each was complete
    # after its own attempts and before the next one's first, the last after all
    done = fp["complete_at_s"]
    assert list(done)[0] == "2" and list(done)[-1] == "all"
    assert list(done.values()) == sorted(done.values())

    # then, time left, the last stage: the 2-nearest merges once more with the guarded
    # least squares, after every pair was tried, each failed (c2-48 stays at 9)
    last_stage = [rec for rec in after if "guarded least squares" in rec.note]
    passes = [rec for rec in after if rec not in last_stage]

    def times(reach):
        return [rec.at_s for rec in passes if rec.note.startswith(f"final pass ({reach} nearest)")]

    for reach, t in done.items():
        if reach != "all":
            nxt = times(min(2 * int(reach), r.k - 1))
            assert max(times(reach), default=0.0) <= t < min(nxt, default=float("inf"))
    assert max(rec.at_s for rec in passes) <= done["all"] <= r.seconds
    # (the record keeps the time to 1 ms, the text to 0.1 s: 0.65 may read "0.6")
    said = re.search(r"each set with its 2 nearest was complete ([0-9.]+) s", r.established)
    assert said and abs(float(said.group(1)) - done["2"]) <= 0.05 + 1e-9
    n2 = len(s.candidates(r.state, {}, 2))
    assert len(last_stage) == fp["other_least_squares_infeasible"] == n2 > 0
    assert all(rec.note.startswith("final pass (2 nearest)") for rec in last_stage)
    assert min(rec.at_s for rec in last_stage) >= done["all"]
    assert f"then the {n2} merges of each set with its 2 nearest once more" in r.established


@pytest.mark.parametrize("workers", [1, 2])
def test_final_pass_tries_its_near_misses_again_with_a_heavier_damping(workers):
    """c2-192 (in this process, and in two workers): at the final k every merge
    measured and failed on the final geometry (a near miss, not given up) was tried
    a second time with the heavier damping and failed; no other merge was; the
    package's count says so.  (Without the last stage, the other least squares: its
    success here would leave a final geometry with no near misses to test.)"""
    s = _search(workers, "c2-192")
    s.tuning = SearchTuning(other_stage=False)
    r = s.run()
    assert (workers > 1) == any("side by side" in rec.note for rec in r.records)
    assert r.feasible and r.extra["final_pass"]["reach"] == "all"
    last = max(i for i, rec in enumerate(r.records) if rec.feasible)
    after = r.records[last + 1 :]
    heavy = [rec for rec in after if "heavier damping" in rec.note]
    assert heavy and all(rec.note.startswith("final pass") for rec in heavy)
    assert not any(rec.feasible for rec in after)
    # the near misses of this geometry (single merges measured and failed, in the
    # rounds or the final pass) are the merges the heavier damping tried, once each
    # (and, first, any earlier geometry's near misses the pass began with)
    now = {key for key, v in s.near_miss.items() if v == s.version}
    tried_heavy = {key for key, v in s.heavy_failed.items() if v == s.version}
    carried = [rec for rec in after if "earlier near misses first" in rec.note]
    assert now <= tried_heavy and len(tried_heavy - now) <= len(carried)
    assert len(tried_heavy) == len(heavy)
    assert len(now) == r.extra["final_pass"]["near_misses_retried_infeasible"]
    measured = [rec for rec in after if rec.metrics and "heavier damping" not in rec.note]
    final = [rec for rec in measured if rec.note.startswith("final pass")]
    assert len(final) <= len(now) <= len(measured)
    misses = "the one near miss" if len(now) == 1 else f"the {len(now)} near misses"
    assert f"{misses} among them a second time, with a heavier damping" in r.established


def test_after_a_merge_of_the_heavier_damping_the_next_pass_begins_with_earlier_near_misses():
    """Once the heavier damping has found a merge, the pass on the new geometry first
    tries, with that damping, the next few merges in its order that were near misses
    on an earlier geometry and have not failed that damping since (not those
    already tried on this geometry, nor its own near misses), once per geometry;
    a merge kept by the default damping turns that off again.  c2-192 from its
    orbits, one process, with the bookkeeping of a search whose last merge the
    heavier damping made."""
    s = _search(1, "c2-192")
    st = s.initial_state()
    s.deadline = Stop(float("inf"))
    s.failed, s.tries, s.missed_by, s.near_miss, s.heavy_failed = {}, {}, {}, {}, {}
    s.pass_complete, s.pass_complete_k, s.reach = {}, -1, s.tuning.verify_neighbors
    s.version, s.carried_version, s.heavy_found_last = 3, -1, True
    cands = s.candidates(st, {}, s.reach)
    keys = [s.pair_key(st, c) for c in cands[:9]]
    for key in keys[5:]:
        s.near_miss[key] = 1
    s.near_miss[keys[0]], s.heavy_failed[keys[0]] = 2, 1  # a near miss again since
    s.near_miss[keys[1]], s.heavy_failed[keys[1]] = 1, 1  # the heavier damping failed it
    s.near_miss[keys[2]] = 0
    s.near_miss[keys[3]], s.failed[keys[3]] = 2, 3  # already tried on this geometry
    s.near_miss[keys[4]] = 3  # a near miss of this geometry: for the pass's end
    carried = [s.pair_key(st, c) for c in s.carried_near_misses(st, cands)]
    assert s.tuning.carried_per_pass == 3 and carried == [keys[0], keys[2], keys[5]]

    tried = []  # (version, pair key, first damping) of every attempt, in order
    attempt = s.attempt

    def spy(state, pairs, note, **kw):
        tried.append((s.version, s.pair_key(state, pairs[0]), kw.get("mu0"), note))
        return attempt(state, pairs, note, **kw)

    s.attempt = spy
    n0 = len(s.records)
    s.merge_loop(st, None, first_pass_only=True, verifying=True)
    recs = s.records[n0:]
    assert len(recs) == len(tried)
    first = [t for t in tried if "earlier near misses first" in t[3]]
    here = [t[1] for t in first if t[0] == 3]
    assert here == carried[: len(here)]
    assert first and first[0] == tried[0] and first[0][1] == carried[0]
    assert all(t[2] == s.tuning.near_miss_mu0 for t in first)
    # at most one carried stream per geometry, and only after a heavier damping's merge
    per_version: dict = {}
    for t in first:
        per_version[t[0]] = per_version.get(t[0], 0) + 1
    assert all(n <= s.tuning.carried_per_pass for n in per_version.values())
    heavy_found = True
    for t, rec in zip(tried, recs, strict=True):
        if "earlier near misses first" in t[3]:
            assert heavy_found
        if rec.feasible:
            heavy_found = "heavier damping" in rec.note
    assert s.pass_complete  # the pass was complete all the same


def test_a_merge_is_kept_on_the_measured_tolerances_not_the_internal_targets():
    """The rule that keeps an attempt reads the metrics measured from its element
    vertices (and the collapse guard), not the optimizer's internal targets, which
    lie inside the reported tolerances; every attempt of a search follows it."""
    s = _search(1)
    s.deadline = Stop(float("inf"))
    st = s.initial_state()
    groups = s.disjoint_groups(st, s.candidates(st, {}), 6)
    # one merge alone, and all of them at once (12 sets to at most 6: too many)
    results = [s.attempt(st, groups[0], "test"), s.attempt(st, sum(groups, []), "test")]
    good = [(m, res) for new, m, (_, res, _) in results if new is not None]
    bad = [m for new, m, _ in results if new is None and m is not None]
    assert good and bad
    m, res = good[0]
    assert m.feasible and s.evaluator.keeps(m, res.worst)
    # the same point, as if it had missed an internal target by a margin: still kept
    missed = dict(res.worst) | {"surface": 1.05, "congruence": 1.6}
    assert s.evaluator.keeps(m, missed)
    assert not s.evaluator.keeps(m, dict(res.worst) | {"area": 1.01})  # collapsing faces: never
    assert not any(s.evaluator.keeps(mb, res.worst) for mb in bad)  # a failed measure: never
    # every attempt of a whole search: feasible on record only when its measured
    # values meet the reported tolerances, infeasible only for a measured reason
    t = s.params.tolerances
    limits = {
        "volume_spread": t.volume_spread,
        "congruence_error_mm": t.congruence_mm,
        "facing_deviation_rad": t.facing_rad,
        "surface_deviation_m": t.surface_m,
        "planarity_mm": t.planar_mm,
    }
    r = _search(1).run()
    assert len(r.records) > 10
    give_up = dict(s.opt.give_up_limits)
    for rec in r.records[1:]:
        if "not measured" in rec.note:  # given up: the optimizer's point, far outside
            assert not rec.feasible and rec.metrics == {} and "gave up" in rec.note
            over = {b: rec.optimizer_worst[b] / lim for b, lim in give_up.items()}
            assert max(over.values()) > 1.0 and rec.binding == max(over, key=over.get)
            continue
        if "solids not built" in rec.note:  # failed on its vertices alone
            assert not rec.feasible and "volume_spread" not in rec.metrics
            on_vertices = {n: limits[n] for n in ("surface_deviation_m", "planarity_mm")}
            ratio = {n: rec.metrics[n] / tol for n, tol in on_vertices.items()}
            degenerate = rec.metrics["orientation_max_rad"] > 0.5 or (
                rec.metrics["area_ratio_min"] < 0.5
            )
            assert max(ratio.values()) > 1.0 or degenerate
            assert rec.binding == (
                max(ratio, key=ratio.get) if max(ratio.values()) > 1.0 else "degenerate faces"
            )
            continue
        within = all(rec.metrics[name] <= tol for name, tol in limits.items())
        guard = rec.optimizer_worst.get("area", 0.0) <= 1.0
        if rec.feasible:
            assert within and guard and rec.binding is None
        else:
            assert not within or not guard or "degenerate" in rec.note
            if not within:  # what failed it: the measured metric missed by the most
                ratio = {n: rec.metrics[n] / tol for n, tol in limits.items()}
                assert rec.binding == max(ratio, key=ratio.get)


def test_an_attempt_whose_vertices_fail_is_not_built_and_its_solids_would_fail():
    """An attempt whose optimized vertices already miss a tolerance no bevel changes
    (surface, planarity, degenerate faces) is recorded infeasible without its
    solids; measured on its solids all the same (and with the minimax bevels),
    it fails there too, with the same vertex-only values."""
    s = _search(1)
    s.deadline = Stop(float("inf"))
    st = s.initial_state()
    groups = s.disjoint_groups(st, s.candidates(st, {}), 6)
    new, vm, (prob, res, a) = s.attempt(st, sum(groups, []), "test")  # 12 sets to 6
    rec = s.records[-1]
    assert new is None and isinstance(vm, VertexMetrics) and vm.failing()
    assert (
        "solids not built" in rec.note and not rec.feasible and not s.evaluator.keeps(vm, res.worst)
    )
    assert set(rec.metrics) == set(vm.values())
    for bevels in (res.bevels, s.evaluator.minimax_rescue(prob, res.vertices, a)[1]):
        m, _ = s.evaluator.measure(res.vertices, a, bevels)
        assert not m.feasible and set(vm.failing()) <= set(m.failing())
        for name in ("surface_deviation_m", "planarity_mm", "orientation_rad"):
            assert np.isclose(getattr(m, name).value, getattr(vm, name).value, rtol=1e-9)


def test_bevels_that_miss_only_facing_are_replaced_by_the_minimax_bevels():
    """A result whose geometry admits bevels within the facing tolerance but whose
    bevels miss it is rescued by the minimax LP: measured again on the solids, it
    meets every tolerance, with a facing deviation no larger than the kept one's."""
    s = _search(1)
    s.deadline = Stop(float("inf"))
    st = s.initial_state()
    groups = s.disjoint_groups(st, s.candidates(st, {}), 1)
    new, m, (prob, res, a) = s.attempt(st, groups[0], "test")
    assert new is not None and m.feasible
    # every bevel 0.06 rad steeper: each contact's two side faces 0.12 rad apart,
    # a facing deviation (half of it) of 0.06 rad against the tolerance of 0.035
    tilted = new.slot_bevels + 0.06
    m_bad, _ = s.evaluator.measure(new.x, a, tilted)
    # (the side faces 0.12 rad apart open the joints too: tau * 0.12 = 12 mm)
    assert m_bad.failing() == ["facing_deviation_rad", "joints_open"]
    assert m_bad.facing_deviation_rad.value > s.params.tolerances.facing_rad
    assert s.evaluator.bevels_may_rescue(m_bad, res.worst)
    m_lp, b_lp = s.evaluator.minimax_rescue(prob, new.x, a)
    assert m_lp.feasible and s.evaluator.keeps(m_lp, res.worst)
    assert m_lp.facing_deviation_rad.value <= m.facing_deviation_rad.value + 1e-9
    assert b_lp.shape == new.slot_bevels.shape
    # a result failing something bevels cannot change is not offered to the LP
    assert not s.evaluator.bevels_may_rescue(m_bad, dict(res.worst) | {"area": 1.5})


def test_an_attempt_far_from_every_tolerance_is_given_up_early():
    """Merging every candidate pair of c2-48 at once (12 sets to 6) stays far outside
    the tolerances: asked to give up (as single merges are), the attempt gives up
    after two or three least-squares steps and says why; the same attempt optimized to
    the end (as batches are) still fails its measure, so giving up lost nothing.
    A merge that works is not given up."""
    from dataclasses import replace

    from fabshell.search import give_up_limits

    s = _search(1)
    s.deadline = Stop(float("inf"))
    t = s.params.tolerances
    # each limit: the optimizer's scaled violation at the reported tolerance
    internal = {
        "congruence": (s.tol.feature_m, t.congruence_mm * 1e-3),
        "planarity": (s.tol.planar_m, t.planar_mm * 1e-3),
        "surface": (s.tol.surface_m, t.surface_m),
        "facing": (s.tol.facing_rad, t.facing_rad),
        "volume": (s.tol.area_spread, t.volume_spread),
    }
    limits = dict(give_up_limits(s.params, s.tol))
    assert limits.keys() == internal.keys()
    for name, (target, reported) in internal.items():
        assert np.isclose(limits[name] * target, reported)
    schedule = dict(s.opt.give_up_schedule)
    assert schedule == {2: 3.5, 3: 4.0, 6: 2.0, 9: 1.6}
    st = s.initial_state()
    groups = s.disjoint_groups(st, s.candidates(st, {}), 6)
    everything = sum(groups, [])
    # a batch is optimized to the end (its split needs the final violations)
    _, _, (_, res_batch, _) = s.attempt(st, everything, "test")
    assert res_batch.gave_up is None and res_batch.lm_iterations > 3
    new, m, (_, res, a) = s.attempt(st, everything, "test", give_up=True)
    steps = res.lm_iterations
    assert new is None and res.gave_up and steps in (2, 3)
    # given up: infeasible without a measure of its solids, and recorded so
    rec = s.records[-1]
    assert m is None and rec.metrics == {} and not rec.feasible
    assert f"gave up after {steps} steps" in rec.note and "not measured" in rec.note
    # the point it stopped at is that far from a tolerance: some block beyond
    # the stage's multiple of it
    assert any(res.worst[b] > schedule[steps] * lim for b, lim in limits.items())
    over = {b: res.worst[b] / lim for b, lim in limits.items()}
    assert rec.binding == max(over, key=over.get)
    # and the independent measure of that point agrees: some reported tolerance missed
    m_given_up, _ = s.evaluator.measure(res.vertices, a, res.bevels)
    assert not m_given_up.feasible
    s.opt = replace(s.opt, give_up_schedule=())
    new_full, m_full, (_, res_full, _) = s.attempt(st, everything, "test", give_up=True)
    assert res_full.gave_up is None and res_full.lm_iterations > 3
    assert new_full is None and not s.evaluator.keeps(m_full, res_full.worst)
    s.opt = replace(s.opt, give_up_schedule=SearchTuning().give_up_schedule)  # the search's own
    new_one, _, (_, res_one, _) = s.attempt(st, groups[0], "test", give_up=True)
    assert new_one is not None and res_one.gave_up is None


def test_final_pass_tries_untried_merges_first_then_the_nearest_misses():
    """The final pass's order: merges never tried alone keep their order of shape at
    the front, then the tried ones by how far their last attempt missed (recorded
    by the attempts themselves, in units of the reported tolerances)."""
    s = _search(1)
    s.deadline = Stop(float("inf"))
    s.failed, s.tries, s.missed_by, s.version = {}, {}, {}, 0
    st = s.initial_state()
    cands = s.candidates(st, {}, 2)
    assert len(cands) >= 5
    # real attempts record how far they missed: the merge least alike in shape
    # (it fails) and the nearest (it works), alone one after the other
    far = s.candidates(st, {}, st.k - 1)[-1]
    groups = [s.with_mirror(st, far), s.with_mirror(st, cands[0])]
    n0 = len(s.records)
    assert s.attempt_each(st, groups, "test") is not None
    recs = s.records[n0:]
    assert [r.feasible for r in recs] == [False, True]
    far_miss = s.missed_by[s.pair_key(st, far)]
    assert far_miss > 1.0  # beyond some reported tolerance
    limits = dict(s.opt.give_up_limits)
    assert np.isclose(far_miss, max(recs[0].optimizer_worst[b] / v for b, v in limits.items()))
    assert s.missed_by[s.pair_key(st, cands[0])] == 0.0
    # the order, from chosen misses
    s.missed_by = {
        s.pair_key(st, cands[0]): 3.0,
        s.pair_key(st, cands[1]): 1.2,
        s.pair_key(st, cands[2]): float("inf"),
    }
    order = s.final_pass_order(st, cands)
    untried = [c for c in cands[3:] if s.pair_key(st, c) not in s.missed_by]
    assert order[: len(untried)] == untried
    assert order[len(untried) :] == [cands[1], cands[0], cands[2]]


def test_later_search_paths_keep_the_smallest_k_and_say_which_path_it_is():
    """``search_paths`` = 4 on c2-192 (one process, a budget it does not reach, so
    deterministic): the first path is the one-path search (shape order), the others
    merge again from the orbits in perturbed orders; the answer is the path with the
    smallest k, here below the first path's, re-measured feasible, with that path's
    final pass and its records labelled."""
    from fabshell.errors import InputError

    with pytest.raises(InputError, match="search_paths"):
        RunParameters(search_paths=0)
    s = _search(1, "c2-192", max_seconds=600.0, search_paths=4)
    r = s.run()
    paths = r.extra["paths"]
    assert [p["path"] for p in paths] == [1, 2, 3, 4]
    # every path stopped at its first final pass (each set with its 2 nearest)
    assert {p["ended"] for p in paths} == {"first final pass"}
    best = [p for p in paths if p["best"]]
    assert len(best) == 1 and best[0]["k"] == r.k == min(p["k"] for p in paths)
    assert best[0]["path"] == min(p["path"] for p in paths if p["k"] == r.k)
    assert r.k < paths[0]["k"]  # c2-192: 27 against 28 in shape order
    assert f"this is path {best[0]['path']} of the 4 search paths" in r.established
    # then, with time left, the best path's passes widened to every pair of sets
    assert best[0]["widened"]["reach"] == "all" and best[0]["widened"]["k"] == r.k
    assert best[0]["widened"]["ended_s"] >= max(p["ended_s"] for p in paths)
    # records of the later paths are labelled; the orders differ from the first's
    later = [rec for rec in r.records if rec.note.startswith("path ")]
    assert {rec.note.split(":")[0] for rec in later} == {"path 2", "path 3", "path 4"}
    first = [rec.merges for rec in r.records if not rec.note.startswith("path ")]
    second = [rec.merges for rec in later if rec.note.startswith("path 2:")]
    assert first[1 : len(second) + 1] != second[: len(first) - 1]
    # the final pass reported is the best path's: every pair tried at its k
    fp = r.extra["final_pass"]
    assert fp["reach"] == "all" and fp["candidates"] == fp["tried_infeasible"] > 0
    done = fp["complete_at_s"]
    assert best[0]["began_s"] <= done["2"] <= best[0]["ended_s"] + 1e-3
    assert done["all"] <= best[0]["widened"]["ended_s"] + 1e-3
    a = s.evaluator.assignment(r.state.orbit_label, r.state.orbit_perm)
    m, _ = s.evaluator.measure(r.state.x, a, r.state.slot_bevels)
    assert m.feasible and a.k == r.k


def _walked_c2_192(steps: int, **params):
    """A c2-192 search (one process, ``RunParameters(**params)``) and the geometry its
    first ``steps`` kept single merges reach (each the first of the 2-nearest
    candidates that is kept)."""
    s = _search(1, "c2-192", **params)
    s.deadline = Stop(float("inf"))
    st = s.initial_state()
    for _ in range(steps):
        for c in s.candidates(st, {}, 2):
            new, _, _ = s.attempt(st, s.with_mirror(st, c), "walk", give_up=True)
            if new is not None:
                st = new
                break
    return s, st


def test_the_guarded_least_squares_keeps_merges_the_default_loses():
    """From one c2-192 geometry (k = 36), the first 14 single merges of the final
    pass, each optimized with the default and with the guarded least squares: the
    guarded one keeps every merge the default keeps and some it loses; every kept
    result meets every tolerance when its solids are measured again.  Where the
    guarded least squares returns its point within the tolerances, that point meets
    the reported limits in the optimizer's terms, and the same least squares without
    the fallback ends at a point that misses them."""
    from dataclasses import replace

    from fabshell.optim import excess, optimize

    # the joints may open as wide as they like here: the merge the guarded least
    # squares alone keeps opens one 11.7 mm, beyond the default 10 mm (what is
    # compared is the least squares)
    s, st = _walked_c2_192(12, tol_joint_open_mm=1000.0)
    assert st.k == 36
    cands = s.candidates(st, {}, 2)[:21]
    kept = {}
    for i, c in enumerate(cands):
        grp = s.with_mirror(st, c)
        for guarded in (False, True):
            new, _, (prob, res, a) = s.attempt(st, grp, "test", give_up=True, guarded=guarded)
            kept[i, guarded] = new is not None
            if new is not None:
                m, _ = s.evaluator.measure(new.x, a, new.slot_bevels)
                assert m.feasible
            if guarded and res.returned_within:
                limits = dict(s.opt.give_up_limits)
                assert excess(res.worst, limits) <= 1.0 and res.worst["area"] <= 1.0
                assert "returned the point within" in res.status
                prob.opt = replace(prob.opt, return_within=False)
                plain = optimize(prob, prob.initial_z())
                assert excess(plain.worst, limits) > 1.0 and not plain.returned_within
                kept["within", i] = True
    default = {i for i in range(len(cands)) if kept[i, False]}
    guarded = {i for i in range(len(cands)) if kept[i, True]}
    assert default <= guarded and len(guarded) > len(default)
    assert any(k[0] == "within" for k in kept)  # the fallback ran at least once


def test_the_last_stage_tries_the_2_nearest_merges_with_the_guarded_least_squares():
    """c2-192, one process, with time left: once every pair of sets has been tried,
    the 2-nearest merges are tried once more with the guarded least squares; here one
    is kept, re-measured feasible, and the search goes on from it to a smaller k than
    the same search without that stage; the final geometry's stage failed on every
    2-nearest merge."""
    results = {}
    for stage in (False, True):
        s = _search(1, "c2-192")
        s.tuning = SearchTuning(other_stage=stage)
        results[stage] = (s, s.run())
    (_, r0), (s1, r1) = results[False], results[True]
    assert not any("guarded least squares" in rec.note for rec in r0.records)
    kept = [rec for rec in r1.records if rec.feasible and "guarded least squares" in rec.note]
    assert kept and all(rec.note.startswith("final pass (2 nearest)") for rec in kept)
    assert r1.k < r0.k and r1.feasible and r1.extra["final_pass"]["reach"] == "all"
    a = s1.evaluator.assignment(r1.state.orbit_label, r1.state.orbit_perm)
    m, _ = s1.evaluator.measure(r1.state.x, a, r1.state.slot_bevels)
    assert m.feasible and a.k == r1.k
    n2 = len(s1.candidates(r1.state, {}, 2))
    assert r1.extra["final_pass"]["other_least_squares_infeasible"] == n2


def test_a_final_pass_merge_continues_the_pass_from_its_geometry():
    """c2-192, one process: once the first final pass has begun, a merge it keeps is
    followed by the pass on the new geometry (single merges, every 2-nearest merge
    untried there), not by rounds of batches as with ``chain_final_pass`` off; the
    answer is re-measured feasible and no pair failed on the final geometry is
    offered again."""
    runs = {}
    for chain in (True, False):
        s = _search(1, "c2-192")
        s.tuning = SearchTuning(chain_final_pass=chain)
        runs[chain] = (s, s.run())

    def after_first_pass(r):
        first = next(i for i, rec in enumerate(r.records) if rec.note.startswith("final pass"))
        return r.records[first:]

    (s, r), (_, r_off) = runs[True], runs[False]
    after = after_first_pass(r)
    kept = [i for i, rec in enumerate(after) if rec.feasible]
    assert kept and all(after[i].note.startswith("final pass") for i in kept)
    assert all(rec.note.startswith("final pass") for rec in after)
    # the record after each kept merge is the pass on its geometry: one k lower
    for i in kept:
        if i + 1 < len(after):
            assert after[i + 1].k == after[i].k - 1 or after[i + 1].merges > 1
    off = after_first_pass(r_off)
    first_kept = next(i for i, rec in enumerate(off) if rec.feasible)
    assert any(rec.note.startswith("round") for rec in off[first_kept:])
    assert r.feasible and r.extra["final_pass"]["reach"] == "all"
    a = s.evaluator.assignment(r.state.orbit_label, r.state.orbit_perm)
    m, _ = s.evaluator.measure(r.state.x, a, r.state.slot_bevels)
    assert m.feasible and a.k == r.k
    assert not s.candidates(r.state, {k for k, v in s.failed.items() if v == s.version}, 2)


def test_one_worker_and_two_give_the_same_answer_to_the_bit():
    """The same attempt budget with 1 and 2 workers: the same k, sets,
    correspondences, vertices and bevels, to the last bit (issue 29: the answer
    must not depend on the number of workers)."""
    budget = 25  # c2-48's search reads 39 attempts to its end: cut in its final pass
    one = _search(1, max_attempts=budget).run()
    two = _search(2, max_attempts=budget).run()
    assert one.extra["final_pass"]["attempts"] == two.extra["final_pass"]["attempts"] == budget
    assert one.k < one.n_orbits
    same_answer(one, two)
    # the same attempts, in the same order (the notes say what ran in a worker)
    notes = [
        [r.note.replace(", run ahead", "").replace(" side by side", "") for r in res.records]
        for res in (one, two)
    ]
    assert notes[0] == notes[1]


def test_no_merge_is_kept_whose_contacts_the_setbacks_leave_short_of_the_bearing():
    """The search measures its solids without the package's setbacks, which move
    short side faces along their neighbours: a merge is refused when, set back as
    the package's first round sets them, more contacts bear on less than the
    tolerance than before it.  c2-192 with a bearing tolerance of 0.95 has such a
    merge in 300 attempts; its answer's solids, set back by the package's own
    :func:`set_back` (every round), bear on at least 0.95 at every contact."""
    from fabshell.elements.joints import bearing_set_back, contact_joints, set_back
    from fabshell.elements.metrics import contacts

    s = _search(1, "c2-192", max_attempts=300, max_seconds=1e5, tol_bearing=0.95)
    r = s.run()
    short = [rec for rec in r.records if "contacts short once set back" in rec.note]
    assert short and not any(rec.feasible for rec in short)
    # what the search measures without the setbacks met the tolerance
    assert all(rec.metrics["joints_bearing"] >= 0.95 for rec in short)
    st, a = r.state, r.assignment
    mesh = s.mesh.with_vertices(st.x)
    pairs = contacts(mesh)
    built = (s.params.thickness_m, s.mode, s.params.joint_mm * 1e-3)
    setbacks, ms, _ = set_back(mesh, st.x, a, st.slot_bevels, *built)
    assert setbacks.max() > 1e-3  # the answer's negative gaps are set back
    bearing = contact_joints(ms.elements.vertices, pairs, bodies=False).bearing_min
    assert bearing.min() >= 0.95
    # the search's estimate is the package's first round, to round-off
    V = s.evaluator.elements(st.x, a, st.slot_bevels)
    J = contact_joints(V, pairs, bodies=False)
    first = bearing_set_back(mesh, st.x, a, st.slot_bevels, *built, J)
    _, ms2, _ = set_back(mesh, st.x, a, st.slot_bevels, *built, max_rounds=2)
    two = contact_joints(ms2.elements.vertices, pairs, bodies=False).bearing_min
    np.testing.assert_allclose(first, two, rtol=0, atol=1e-12)


def test_the_orbits_repair_is_stopped_by_the_search_deadline_only():
    """A shell that is not exactly symmetric has orbits that miss a tolerance; the
    search optimizes them once ("orbits optimized") and merges from there.  That
    repair is stopped only by the search's deadline, not by a single attempt's
    safety limit (60 s), whose cut left a 49,152-face vault's orbits unconverged
    on a slower machine and every later merge failing; a merge keeps the limit."""
    planar = formfound("c2-48").planar.mesh
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    # one interior vertex and its images 3 mm up: their faces are no longer planar
    x = planar.vertices.copy()
    v = int(np.flatnonzero(~planar.boundary_vertex_mask)[0])
    x[sym.vertex_rep == sym.vertex_rep[v], 2] += 0.003
    bent = planar.with_vertices(x)
    s = MergeSearch(bent, build_design_surface(planar), sym, RunParameters(workers=1))
    r = s.run()
    orbits, repair = r.records[0], r.records[1]
    assert orbits.note == "symmetry orbits" and not orbits.feasible
    assert repair.note.startswith("orbits optimized") and repair.feasible
    assert r.feasible and r.k < sym.n_orbits
    # the rule itself: the repair has no limit of its own, a merge keeps it
    st = s.initial_state()
    s.deadline = Stop(s.t0 + 1e6)
    *_, (prob, _, _) = s.attempt(st, [], "orbits optimized", deadline_s=s.deadline.clock_s)
    assert prob.opt.max_seconds == float("inf") and prob.opt.deadline_s == s.deadline.clock_s
    c = s.candidates(st, set(), 2)[0]
    *_, (prob, _, _) = s.attempt(st, [c], "a merge", give_up=True, deadline_s=s.deadline.clock_s)
    assert prob.opt.max_seconds == s.opt.max_seconds < float("inf")


def test_with_an_attempt_budget_no_single_attempt_is_cut_by_a_clock():
    """With ``max_attempts`` the answer must not depend on the machine's speed, so
    the single attempt's safety limit (60 s, which one least-squares step of a
    49,152-face batch exceeded) does not apply: a search whose limit is made far
    too short gives the same answer as with the default; with a time budget the
    same limit cuts every attempt and the answer differs."""
    from dataclasses import replace

    planar = formfound("c2-48").planar.mesh
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    design = build_design_surface(planar)

    def search(short_limit: bool, **params):
        p = RunParameters(workers=1, **params)
        s = MergeSearch(planar, design, sym, p)
        if short_limit:
            s = MergeSearch(planar, design, sym, p, options=replace(s.opt, max_seconds=1e-9))
        return s.run()

    budget = {"max_attempts": 40, "max_seconds": 1e6}
    same_answer(search(False, **budget), search(True, **budget))
    timed, cut = search(False, max_seconds=60.0), search(True, max_seconds=60.0)
    assert cut.k > timed.k or len(cut.records) != len(timed.records)


def test_the_solids_a_measure_built_are_the_ones_the_attempts_tests_get():
    """After a measure, the node and bearing tests of an attempt ask for the same
    solids: they are those the measure built, equal to building them again; other
    bevels (or the same array changed since) are built anew."""
    from fabshell.elements.molds import build_molds

    s = _search(1)
    ev = s.evaluator
    st = s.initial_state()
    a = ev.assignment(st.orbit_label, st.orbit_perm)

    def built(b):
        mesh = ev.mesh.with_vertices(st.x)
        return build_molds(mesh, st.x, a, b, ev.params.thickness_m, ev.mode).elements.vertices

    bevels = st.slot_bevels.copy()
    _, ms = ev.measure(st.x, a, bevels)
    V = ev.elements(st.x, a, bevels)
    assert ev.elements(st.x, a, bevels) is V  # not built again
    np.testing.assert_array_equal(V, ms.elements.vertices)
    np.testing.assert_array_equal(V, built(bevels))
    bevels[0, 0] += 0.01  # changed in place: not the solids measured
    V2 = ev.elements(st.x, a, bevels)
    assert V2 is not V
    np.testing.assert_array_equal(V2, built(bevels))
    x = st.x.copy()
    x[0, 2] += 0.01
    assert ev.elements(x, a, bevels) is not V2  # other vertices: built anew
