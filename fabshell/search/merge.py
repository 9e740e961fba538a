"""The merge search (:class:`MergeSearch`): its strategy is in :mod:`fabshell.search`
and docs/search.md.

Why one module of ~1,390 lines: the split of issue 25 is under way (the
evaluator, state, bookkeeping, candidates and workers already left); what
remains is one loop whose stages share the path's bookkeeping: the rounds of
batches, the final pass, the paths, and the streaming of attempts through
the workers.  Each is to become a module of its own, every step checked by
``tests/guard_search.py`` to give the same answer to the bit.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from ..core.assignment import Assignment
from ..core.mesh import QuadMesh
from ..core.progress import call
from ..elements.hexahedra import BevelMode
from ..elements.metrics import Metrics, VertexMetrics
from ..errors import InputError, format_ids
from ..optim import (
    CongruenceProblem,
    OptimizeOptions,
    excess,
    minimax_bevels,
    optimize,
)
from ..params import RunParameters
from ..shape.surface import DesignSurface
from ..shape.symmetry import Symmetry
from . import workers
from .evaluator import ShellEvaluator
from .state import (
    Candidate,
    InBook,
    PathBook,
    SearchRecord,
    SearchResult,
    SearchState,
    Stop,
    WarmStart,
)
from .targets import give_up_limits, internal_tolerances
from .workers import _attempt_in_worker, _batch_in_worker


class MergeSearch:
    """Runs the search on a planarized, exactly symmetric mesh."""

    def __init__(
        self,
        mesh: QuadMesh,
        design: DesignSurface,
        sym: Symmetry,
        params: RunParameters,
        progress=None,
        options: OptimizeOptions | None = None,
        candidates_per_set: int = 3,
        mirror_symmetric: bool | None = None,
        local: bool = False,
    ):
        self.mesh = mesh
        self.design = design
        self.sym = sym
        self.params = params
        self.progress = progress
        self.tol = internal_tolerances(params)
        self.opt = options or OptimizeOptions(
            algorithm="none",
            lm_iterations=15,
            lsq_rounds=6,
            max_seconds=60.0,
            w_similarity=params.w_similarity,
            w_approximation=params.w_approximation,
            w_facing=params.w_facing,
            give_up_limits=give_up_limits(params, self.tol),
            give_up_schedule=self.give_up_schedule,
        )
        self.candidates_per_set = candidates_per_set
        has_mirror = bool(sym.mirror_orbit.size and sym.mirror_orbit[0] >= 0)
        # Keep the shell mirror-symmetric: merges go in mirror pairs, and the
        # optimizer moves vertices only in the fully symmetric subspace.
        self.mirror = has_mirror if mirror_symmetric is None else (mirror_symmetric and has_mirror)
        self.evaluator = ShellEvaluator(mesh, design, sym, params, self.tol, self.mirror, local)
        self.records: list[SearchRecord] = []
        self.workers = params.search_workers
        self._pool = None
        self._fork_starts = ({}, None)  # projection warm starts at the workers' fork
        # groups -> (state, note, future): attempts run ahead (_run_ahead), not yet read
        self._ahead: dict = {}
        self._orbit_sets_of = None  # (orbit labels, orbits of each set) of the last state
        self._set_shapes_of = None  # (state, its set shapes): the last state's
        self._pair_keys_of = (None, {})  # (orbit labels, (set a, set b) -> pair key)
        # (seed, path): candidate orders perturbed for the search's later paths; None: shape order
        self.order_noise: tuple[int, int] | None = None
        # the path's bookkeeping (single merges with the guarded least squares, the
        # final pass's reach, failed pairs, ...); each path starts its own (_merge)
        self.book = PathBook(bool(params.guarded_merges), self.verify_neighbors)
        self.t0 = time.perf_counter()
        self.deadline = Stop(float("inf"))
        # optimized attempts whose results this process has read (its own and its
        # workers'): what ``max_attempts`` counts
        self.attempts_read = 0
        e = mesh.edges
        mid = 0.5 * (mesh.vertices[e[:, 0]] + mesh.vertices[e[:, 1]])
        self._chord_points = len(mid)
        del mid

    # ----------------------------------------------------------- plumbing
    def problem(
        self, a: Assignment, st: SearchState, lab: np.ndarray, merged_sets=None
    ) -> CongruenceProblem:
        """The evaluator's problem with this search's optimizer options."""
        return self.evaluator.problem(a, st, lab, self.opt, merged_sets)

    def _record(
        self,
        k,
        feasible,
        metrics: Metrics | VertexMetrics | None,
        t,
        merges,
        note,
        worst=None,
        missed_most=None,
    ):
        """Append an attempt's record; ``missed_most`` only without ``metrics``
        (an attempt not measured), else the measured metric missed by the most."""
        self.records.append(
            SearchRecord(
                int(k),
                bool(feasible),
                metrics.values() if metrics else {},
                float(t),
                int(merges),
                note,
                {key: float(v) for key, v in (worst or {}).items()},
                time.perf_counter() - self.t0,
                metrics.most_missed() if metrics else missed_most,
            )
        )

    # --------------------------------------------------------- candidates
    def _set_shapes(self, st: SearchState) -> np.ndarray:
        """``(k, 4, 3)``: one member face per set, in slot order (all members congruent);
        cached for the last state asked about (every pair resolved from a state asks)."""
        cached = self._set_shapes_of
        if cached is not None and cached[0] is st:
            return cached[1]
        a = self.evaluator.assignment(st.orbit_label, st.orbit_perm)
        k = a.k
        first = np.zeros(k, np.int64)
        first[a.labels[::-1]] = np.arange(len(a.labels))[::-1]
        Q = st.x[np.take_along_axis(self.mesh.faces, a.perm, axis=1)]
        shapes = Q[first]
        shapes.setflags(write=False)
        self._set_shapes_of = (st, shapes)
        return shapes

    def candidates(self, st: SearchState, failed, neighbors: int | None = None) -> list[Candidate]:
        """Candidate merges (:class:`Candidate`), nearest first.

        A pair names its two sets by one orbit of each (orbits keep their
        identity as sets merge); in ``st``, set b's slot ``(j + s) % 4`` (or
        ``(s - j) % 4`` flipped) matches set a's slot j.
        """
        C = self._set_shapes(st)
        k = len(C)
        if k < 2:
            return []
        E = np.linalg.norm(np.roll(C, -1, axis=1) - C, axis=2)  # (k, 4)
        D = np.stack(
            [np.linalg.norm(C[:, 2] - C[:, 0], axis=1), np.linalg.norm(C[:, 3] - C[:, 1], axis=1)],
            1,
        )

        def desc(s, flip):
            if not flip:
                e = np.roll(E, -s, axis=1)
                d = np.roll(D, -s, axis=1) if s % 2 else D
            else:  # vertex order (s - j): edges reversed
                idx = [(s - j - 1) % 4 for j in range(4)]
                e = E[:, idx]
                d = D[:, [(s) % 2, (s + 1) % 2]]
            return np.column_stack([e, d])

        base = desc(0, False)
        tree = cKDTree(base)
        m = min((neighbors or self.candidates_per_set) + 1, k)
        out = {}
        flips = (False, True) if self.params.allow_flip else (False,)
        labels_members = None
        for flip in flips:
            for s in range(4):
                q = desc(s, flip)  # descriptor of every set b under order s
                dist, idx = tree.query(q, k=m)
                dist = np.atleast_2d(dist)
                idx = np.atleast_2d(idx)
                for b in range(k):
                    for dd, a in zip(dist[b], idx[b], strict=True):
                        if a == b:
                            continue
                        key = (min(a, b), max(a, b))
                        if key not in out or dd < out[key][0]:
                            # set b under order s matches set a
                            out[key] = Candidate(float(dd), int(a), int(b), s, flip)
        del labels_members
        first = np.full(k, -1, np.int64)
        first[st.orbit_label[::-1]] = np.arange(len(st.orbit_label))[::-1]
        out = {
            key: Candidate(d, int(first[a]), int(first[b]), s, fl)
            for key, (d, a, b, s, fl) in out.items()
        }
        ordered = sorted(out.values())
        if self.order_noise is not None:
            ordered.sort(key=lambda c: c.distance * (1.0 + self.ORDER_NOISE * self._noise(st, c)))
        cands, seen = [], set()
        for c in ordered:
            key = self._pair_key(st, c)
            if key in failed or key in seen:  # failed, or the mirror image of one listed
                continue
            seen.add(key)
            cands.append(c)
        return cands

    # A later path's order: each pair's shape distance times 1 + ORDER_NOISE * u, u in
    # [0, 1) fixed per pair of sets, seed and path.  Measured (one process, 1.0): c2-192
    # k = 27 on four of six such paths against 28 in shape order, c2-768 95 on one
    # of three against 100, c1-384 59-65 against 48 (docs/decisions.md)
    ORDER_NOISE = 1.0

    def _noise(self, st: SearchState, c) -> float:
        """``u`` in [0, 1) of the pair ``c`` of sets in ``st`` for :attr:`order_noise`:
        a hash of the pair's orbits (the same for its mirror image), the seed and the path."""
        key = sorted(min(orbits) for orbits in self._pair_key(st, c))
        seed, path = self.order_noise
        return zlib.crc32(f"{seed}:{path}:{key}".encode()) / 2.0**32

    def merged_state(self, st: SearchState, pairs) -> tuple[np.ndarray, np.ndarray]:
        """Orbit labels and correspondences after merging each ``(d, a, b, s, flip)``: b into a.

        a's slot j matches b's slot ``c[j]`` (``c = (j + s) % 4``, or ``(s - j) % 4``
        flipped), so an orbit of b now has slot j at its old slot ``c[j]``.
        """
        lab = st.orbit_label.copy()
        perm = st.orbit_perm.copy()
        j = np.arange(4)
        for _, oa, ob, s, flip in pairs:
            a, b = lab[oa], lab[ob]
            c = (s - j) % 4 if flip else (j + s) % 4
            ob_all = np.flatnonzero(lab == b)
            perm[ob_all] = perm[ob_all][:, c]
            lab[ob_all] = a
        lab = np.unique(lab, return_inverse=True)[1]
        return lab, perm

    # ----------------------------------------------------------- attempts
    def attempt(
        self,
        st: SearchState,
        pairs,
        note: str,
        thorough: bool = False,
        give_up: bool = False,
        mu0: float | None = None,
        guarded: bool | None = None,
    ):
        """Merge ``pairs`` and optimize from ``st``; returns (new state or None, metrics, result).

        ``thorough``: a larger least-squares budget and no early give-up.
        ``give_up``: stop the least squares early on a point far from every
        tolerance (``give_up_schedule``); for single merges only: a failed batch
        is split where its optimized point has violations (:meth:`implicated`),
        which needs the point optimized to the end (on c2-3072, batches given up
        after three steps had violations everywhere, and the split kept one merge
        where the full optimization let it keep 42).

        ``mu0``: the least squares' first damping, if not the options' (the
        heavier damping of the final pass's second try of its near misses).

        ``guarded`` (default: the path's :attr:`guarded`): a single merge
        (``give_up``) is optimized with the guarded least squares: steep rows
        beyond the surface, planarity and facing targets
        (``OptimizeOptions.lsq_wall`` = :attr:`GUARD_WALL`), and the point of
        least excess within the reported tolerances returned when the last one
        misses them (``return_within``).  Whether it is kept is decided by the
        measure of its solids, as always.

        The metrics returned: None for an attempt given up (not measured) or
        with degenerate elements, the :class:`VertexMetrics` for one whose
        vertices already fail (its solids are not built), else the
        :class:`Metrics` of its solids.
        """
        self.attempts_read += 1
        t = time.perf_counter()
        lab, perm = self.merged_state(st, pairs)
        a = self.evaluator.assignment(lab, perm)
        merged = {int(lab[c.orbit_a]) for c in pairs}
        prob = self.problem(a, st, lab, None if thorough else merged)
        if thorough:
            prob.opt = replace(
                self.opt,
                lm_iterations=40,
                lsq_rounds=10,
                stall_iterations=4,
                give_up_schedule=(),
            )
        elif not give_up:
            prob.opt = replace(self.opt, give_up_schedule=())
        elif self.guarded if guarded is None else guarded:
            prob.opt = replace(prob.opt, lsq_wall=self.GUARD_WALL, return_within=True)
        if mu0 is not None:
            prob.opt = replace(prob.opt, lm_mu0=mu0, lm_carry_mu=True)
        z0 = prob.initial_z()
        prefix = f"k search: k = {a.k} ({note.strip() or 'attempt'}): "
        res = optimize(
            prob, z0, None if self.progress is None else (lambda m: self.progress(prefix + m))
        )
        if res.gave_up:
            # Given up: every point the least squares reached missed a reported
            # tolerance by more than the schedule allows, so the attempt is
            # infeasible without building and measuring its solids (a measure
            # was half the time of an attempt given up after 3 steps, c2-768);
            # of 532 given-up attempts measured in the seventh round none was
            # kept, the minimax bevels included.
            limits = dict(self.opt.give_up_limits)
            over = {b: res.worst[b] / lim for b, lim in limits.items() if b in res.worst}
            self._record(
                a.k,
                False,
                None,
                time.perf_counter() - t,
                len(pairs),
                note + f" ({res.gave_up}; not measured)",
                res.worst,
                max(over, key=over.get) if over else None,
            )
            return None, None, (prob, res, a)
        if res.returned_within:
            note += " (guarded: its point within the tolerances)"
        bevels = res.bevels
        vm, vertex_part = self.evaluator.measure_vertices(res.vertices)
        if vm.failing():
            # Fails a tolerance on the vertices alone (surface, planarity, or
            # degenerate faces), which no bevel changes: infeasible without
            # building its solids (the solids, the second set of them with the
            # minimax bevels of unfolding, and the LP were 0.5 s of a 1.1 s
            # attempt at c2-3072).  The record keeps the vertex metrics.
            why = vm.failing() + [f"optimizer {k}" for k, v in res.worst.items() if v > 1.0]
            self._record(
                a.k,
                False,
                vm,
                time.perf_counter() - t,
                len(pairs),
                note + f" (fails: {', '.join(why)}; solids not built)",
                res.worst,
            )
            return None, vm, (prob, res, a)
        try:
            metrics, bevels = self.evaluator.measure_unfolded(
                prob, res.vertices, a, bevels, vertex_part
            )
        except np.linalg.LinAlgError:  # the failed geometry has degenerate elements
            metrics = None
        ok = ShellEvaluator.keeps(metrics, res.worst)
        if not ok and metrics is not None and self.evaluator.bevels_may_rescue(metrics, res.worst):
            m_lp, b_lp = self.evaluator.minimax_rescue(prob, res.vertices, a, vertex_part)
            if m_lp is not None and ShellEvaluator.keeps(m_lp, res.worst):
                metrics, bevels, ok = m_lp, b_lp, True
                note += " (minimax bevels)"
        if metrics is None:
            self.records.append(
                SearchRecord(
                    a.k,
                    False,
                    {f"optimizer_worst_{k}": v for k, v in res.worst.items()},
                    time.perf_counter() - t,
                    len(pairs),
                    note + " (degenerate elements)",
                    at_s=time.perf_counter() - self.t0,
                )
            )
        else:
            why = (
                ""
                if ok
                else " (fails: "
                + ", ".join(
                    metrics.failing() + [f"optimizer {k}" for k, v in res.worst.items() if v > 1.0]
                )
                + ")"
            )
            self._record(
                a.k, ok, metrics, time.perf_counter() - t, len(pairs), note + why, res.worst
            )
        if ok:
            return SearchState(lab, perm, res.vertices, bevels), metrics, (prob, res, a)
        return None, metrics, (prob, res, a)

    def implicated(
        self, st: SearchState, prob: CongruenceProblem, res, a: Assignment, pairs
    ) -> set[int]:
        """Indices into ``pairs`` whose merged set holds (or touches) a violation."""
        viol = prob.scaled_violations(res.z)
        bad_faces = np.zeros(prob.N, bool)
        F = prob.F
        if "congruence" in viol:
            bad_faces[F[viol["congruence"].reshape(len(F), 6).max(axis=1) > 1]] = True
        for key in ("planarity", "volume", "area"):
            if key in viol:
                bad_faces[F[viol[key] > 1]] = True
        if "facing" in viol and len(prob.C):
            cb = prob.C[viol["facing"] > 1]
            bad_faces[prob.pairs[cb, 0]] = True
            bad_faces[prob.pairs[cb, 2]] = True
        if "surface" in viol:
            vb = np.zeros(prob.n, bool)
            vb[prob.T[viol["surface"] > 1]] = True
            bad_faces |= vb[self.mesh.faces].any(axis=1)
        bad_sets = set(np.unique(a.labels[bad_faces]).tolist())
        # the merged set of pair i carries a's new label: map through the face labels
        out = set()
        for i, (_, oa, _, _, _) in enumerate(pairs):
            f = self.sym.orbit_rep[oa]
            if int(a.labels[f]) in bad_sets:
                out.add(i)
        return out

    # --------------------------------------------------------------- run
    def state_from_warm_start(self, w: WarmStart) -> SearchState:
        """The search state of a face-level answer; :class:`InputError` naming the start
        and what does not fit.

        Every set must be a union of symmetry orbits with one correspondence per
        orbit (the answers of this search are), and the mesh must be this one.
        """
        s, mesh = self.sym, self.mesh

        def refuse(why: str) -> InputError:
            return InputError(f"cannot start the search from {w.source}: {why}")

        if w.vertices.shape != mesh.vertices.shape or len(w.labels) != mesh.n_faces:
            raise refuse(
                f"it has {len(w.labels)} faces and {len(w.vertices)} vertices, this shell "
                f"{mesh.n_faces} and {mesh.n_vertices}"
            )
        if w.faces is not None and not np.array_equal(w.faces, mesh.faces):
            raise refuse("it was made on another mesh (its faces differ from this shell's)")
        labels = np.unique(w.labels, return_inverse=True)[1]
        k = int(labels.max()) + 1
        if w.slot_bevels.shape != (k, 4):
            raise refuse(f"{k} sets but bevels for {len(w.slot_bevels)}")
        rep = s.orbit_rep
        lab = labels[rep]
        perm = (w.perm[rep] - s.face_shift[rep][:, None]) % 4
        a = self.evaluator.assignment(lab, perm)
        bad = np.flatnonzero((a.labels != labels) | np.any(a.perm != w.perm, axis=1))
        if bad.size:
            raise refuse(
                f"faces {format_ids(bad)} are not in the set (or not in the vertex order) of "
                "their symmetry orbit; a warm start needs an answer of this search"
            )
        x = np.asarray(w.vertices, float).copy()
        return SearchState(lab, perm, x, np.asarray(w.slot_bevels, float).copy())

    def initial_state(self) -> SearchState:
        n = self.sym.n_orbits
        lab = np.arange(n)
        perm = np.tile(np.arange(4), (n, 1))
        a = self.evaluator.assignment(lab, perm)
        st0 = SearchState(lab, perm, self.mesh.vertices.copy(), np.zeros((n, 4)))
        prob = self.problem(a, st0, lab)
        z = prob.initial_z()
        bevels = prob.slot_bevels(z).copy()  # the bisectors: facing 0 on exact orbits
        if self.mode is BevelMode.MOLD:
            m0, _ = self.evaluator.measure(self.mesh.vertices, a, bevels)
            if m0.folded_solids:  # a short edge between inward-leaning sides folds a top
                b_lp, _ = minimax_bevels(prob, self.mesh.vertices, self.params.thickness_m)
                if b_lp is not None:
                    bevels = b_lp
        return SearchState(lab, perm, self.mesh.vertices.copy(), bevels)

    def run(self, max_seconds: float | None = None, start: WarmStart | None = None) -> SearchResult:
        try:
            return self._run(max_seconds, start)
        finally:
            if self._pool is not None:
                self._pool.shutdown(cancel_futures=True)
                self._pool = None

    def _run(self, max_seconds: float | None, start: WarmStart | None) -> SearchResult:
        """The search within ``max_seconds`` (default: the parameters' budget).

        ``start``: an earlier answer (e.g. the package of a run at stricter
        tolerances).  When it meets these tolerances the search is a portfolio
        of two: it merges from the orbits for half the budget (a looser
        tolerance often allows a quite different, much smaller partition:
        c1-512 gets 17 sets at 10 mm from the orbits but only 32 merging on
        from its 3 mm answer), then goes on from whichever is smaller, the
        orbits' search so far or the start; so it never ends above the start's k.
        """
        budget = self.params.max_seconds if max_seconds is None else max_seconds
        max_attempts = int(self.params.max_attempts) or None
        # perf_counter is the system's monotonic clock: worker processes share it
        t_start = self.t0 = time.perf_counter()
        self.deadline = Stop(t_start + budget, max_attempts)
        self.attempts_read = 0
        st = self.initial_state()
        t = time.perf_counter()
        a0 = self.evaluator.assignment(st.orbit_label, st.orbit_perm)
        m0, _ = self.evaluator.measure(st.x, a0, st.slot_bevels)
        self._record(st.k, m0.feasible, m0, time.perf_counter() - t, 0, "symmetry orbits")
        call(self.progress, f"k search: {st.k} symmetry orbits, feasible={m0.feasible}")
        if not m0.feasible:  # cannot happen for an exactly symmetric mesh; try to repair
            new, _, _ = self.attempt(st, [], "orbits optimized")
            st = new if new is not None else st
        self.warm_start = None
        warm = None
        if start is not None:
            t = time.perf_counter()
            ws = self.state_from_warm_start(start)
            aw = self.evaluator.assignment(ws.orbit_label, ws.orbit_perm)
            mw, _ = self.evaluator.measure(ws.x, aw, ws.slot_bevels)
            note = f"warm start from {start.source}"
            if not mw.feasible:
                note += f" (fails: {', '.join(mw.failing())}; merging from the orbits only)"
            self._record(ws.k, mw.feasible, mw, time.perf_counter() - t, 0, note)
            call(self.progress, f"k search: {note}, k = {ws.k}")
            if mw.feasible and ws.k < st.k:
                warm, warm_metrics = ws, mw
                self.warm_start = {"source": start.source, "k": ws.k, "used": False}
        origin = f"the {self.sym.n_orbits} symmetry orbits (k = N/g)"
        orbits_state = st
        # with several paths each stops at its first final pass; the best one's
        # passes widen once the paths are done (_later_paths)
        first_only = self.params.search_paths > 1
        if warm is None:
            st, rounds, out_of_time = self._merge(st, first_pass_only=first_only)
        else:
            switch_at = Stop(
                t_start + 0.5 * budget, None if max_attempts is None else max_attempts // 2
            )
            st, rounds, out_of_time = self._merge(
                st, switch=(switch_at, warm.k), first_pass_only=first_only
            )
            if st.k > warm.k:
                orbits_k = st.k
                self._record(
                    warm.k,
                    True,
                    warm_metrics,
                    0.0,
                    0,
                    f"continuing from the warm start (the search from the orbits stood at "
                    f"k = {orbits_k})",
                )
                call(self.progress, f"k search: continuing from the warm start, k = {warm.k}")
                st, more, out_of_time = self._merge(warm, first_pass_only=first_only)
                rounds += more
                self.warm_start.update(used=True, orbits_k=orbits_k)
                origin = (
                    f"the warm start ({start.source}, k = {warm.k}; the search from the orbits "
                    f"had reached k = {orbits_k})"
                )
        st, rounds, out_of_time, paths = self._later_paths(
            orbits_state, st, rounds, out_of_time, t_start
        )
        final = self.candidates(st, {}, self.reach)
        n_cand = len(final)
        n_final = sum(
            1 for c in final if self.failed.get(self._pair_key(st, c), -1) == self.version
        )
        # this geometry's near misses tried again with the heavier damping (a merge
        # tried so first, as an earlier geometry's near miss, counts when it is one here)
        n_heavy = sum(
            1
            for c in final
            if self.heavy_failed.get(key := self._pair_key(st, c), -1)
            == self.near_miss.get(key, -2)
            == self.version
        )
        misses = "the one near miss" if n_heavy == 1 else f"the {n_heavy} near misses"
        retries = [f"{misses} among them a second time, with a heavier damping"] if n_heavy else []
        # the last stage: the 2-nearest merges once more with the other least squares
        n_other = sum(
            1
            for c in self.candidates(st, {}, self.verify_neighbors)
            if self.other_failed.get(self._pair_key(st, c), -1) == self.version
        )
        if n_other:
            retries.append(
                f"then the {n_other} merges of each set with its {self.verify_neighbors} "
                f"nearest once more, with the {self._other_lsq} least squares"
            )
        again = f" ({'; '.join(retries)})" if retries else ""
        every_pair = self.reach >= st.k - 1
        reach = (
            "every pair of sets"
            if every_pair
            else f"each set with its {self.reach} nearest sets in shape"
        )
        a = self.evaluator.assignment(st.orbit_label, st.orbit_perm)
        metrics, ms = self.evaluator.measure(st.x, a, st.slot_bevels, chord=True)
        # seconds since the search began at which the final geometry's pass was
        # complete, per reach (the first: the time the search established k_min)
        passes = self.pass_complete if self.pass_complete_k == st.k else {}
        when = ""
        if passes:
            r0 = min(passes)
            scope = "every pair of sets" if r0 >= st.k - 1 else f"each set with its {r0} nearest"
            when = f"the pass of {scope} was complete {passes[r0]:.1f} s into the search"
        if not metrics.feasible:
            est = (
                f"no k met every tolerance: even one set per symmetry orbit (k = N/g = "
                f"{self.sym.n_orbits}, exactly congruent) fails {', '.join(metrics.failing())}"
                if not self.records[0].feasible
                else f"no k met every tolerance at the end (k = {st.k} fails "
                f"{', '.join(metrics.failing())})"
            )
        elif out_of_time:
            spent = (
                f"attempt budget of {max_attempts} reached"
                if self.deadline.attempts_reached(self.attempts_read)
                else f"time budget of {budget:.0f} s reached"
            )
            est = (
                f"{spent} at k = {st.k} (feasible): k_min <= {st.k}; "
                f"{n_final} of the {n_cand} candidate merges to k = {st.k - 1} ({reach}) were "
                f"tried from the final geometry{again}, all infeasible; the rest were not tried"
                + (f" ({when}, none of its merges met every tolerance)" if when else "")
            )
            if self.warm_start and self.warm_start["used"]:
                est += f" (merged on from {origin})"
        elif st.k == 1:
            est = (
                f"k_min = 1 (one mold for every element, the least possible), reached by merging "
                f"from {origin} in {rounds} rounds"
            )
        else:
            est = (
                f"k_min = {st.k}, reached by merging from {origin} "
                f"in {rounds} rounds; at k = {st.k} every one of the {n_final} candidate "
                f"merges to k = {st.k - 1} ({reach}) was tried from the final geometry{again} and "
                f"none met every tolerance ({when}; the smallest k of this search: "
                + ("no merge of two of its sets works from this geometry; " if every_pair else "")
                + "other partitions into fewer sets are not ruled out)"
            )
        if len(paths) > 1:
            best = next(p for p in paths if p["best"])
            est += (
                f"; this is path {best['path']} of the {len(paths)} search paths run (the first "
                f"in order of shape, the second in order of shape with the other least squares, "
                f"the others in perturbed orders with either in turn, each from the orbits), "
                f"k per path: {', '.join(str(p['k']) for p in paths)}"
            )
        final_pass = {
            "reach": "all" if every_pair else self.reach,
            "candidates": n_cand,
            "tried_infeasible": n_final,
            "attempts": self.attempts_read,
            "near_misses_retried_infeasible": n_heavy,
            "other_least_squares_infeasible": n_other,
            "complete_at_s": {
                ("all" if r >= st.k - 1 else str(r)): round(t, 3) for r, t in passes.items()
            },
        }
        return SearchResult(
            state=st,
            assignment=a,
            molds=ms,
            metrics=metrics,
            records=list(self.records),
            established=est,
            feasible=metrics.feasible,
            seconds=time.perf_counter() - t_start,
            n_orbits=self.sym.n_orbits,
            rounds=rounds,
            extra={"final_pass": final_pass}
            | ({"warm_start": self.warm_start} if self.warm_start else {})
            | ({"paths": paths} if len(paths) > 1 else {}),
        )

    @property
    def mode(self) -> BevelMode:
        return self.evaluator.mode

    @property
    def ref_area(self) -> np.ndarray:
        """``(f,)`` the planar faces' areas, m^2 (the collapse guard's reference)."""
        return self.evaluator.ref_area

    # the current path's bookkeeping, read and written as attributes (PathBook)
    failed = InBook("failed")
    tries = InBook("tries")
    missed_by = InBook("missed_by")
    near_miss = InBook("near_miss")
    heavy_failed = InBook("heavy_failed")
    other_failed = InBook("other_failed")
    version = InBook("version")
    pass_complete = InBook("pass_complete")
    pass_complete_k = InBook("pass_complete_k")
    reach = InBook("reach")
    _carried_version = InBook("carried_version")
    _heavy_found_last = InBook("heavy_found_last")
    guarded = InBook("guarded")

    def _later_paths(
        self, orbits: SearchState, st: SearchState, rounds: int, out_of_time: bool, t_start: float
    ):
        """The search's later paths (``search_paths`` > 1).  The first path (``st``)
        and each later one stop at their first final pass (each set with its 2
        nearest); while the budget lasts, each later path merges again from the
        orbits with the candidate orders perturbed (:attr:`ORDER_NOISE`).  Then,
        with time left, the final passes of the path with the smallest k (the
        first of equals) widen as a single path's do.  Returns that path's
        ``(state, rounds, out_of_time)`` (its final-pass bookkeeping restored)
        and a summary of every path (``[]`` with one path)."""
        n_paths = int(self.params.search_paths)
        if n_paths <= 1:
            return st, rounds, out_of_time, []

        def summary(path, s, t_begin, oot):
            return {
                "path": path,
                "k": s.k,
                "began_s": round(t_begin - t_start, 3),
                "ended_s": round(time.perf_counter() - t_start, 3),
                "ended": "budget" if oot else "first final pass",
                "least_squares": "guarded" if self.guarded else "default",
                "best": False,
            }

        paths = [summary(1, st, t_start, out_of_time)]
        best = (0, st, rounds, out_of_time, self.book)
        feasible = any(r.feasible for r in self.records)  # else nothing to improve on
        for path in range(2, n_paths + 1):
            if out_of_time or not feasible or self.deadline.reached(self.attempts_read):
                break
            t_begin = time.perf_counter()
            n_rec = len(self.records)
            # even paths take the other least squares for single merges; path 2 in
            # the order of shape, the later ones in perturbed orders
            guarded = bool(self.params.guarded_merges) != (path % 2 == 0)
            self.order_noise = (int(self.params.seed), path) if path >= 3 else None
            call(
                self.progress,
                f"k search: path {path} of {n_paths}, from the orbits "
                + ("in a perturbed order" if path >= 3 else "in the order of shape")
                + (", guarded least squares" if guarded else "")
                + f" (the best so far: k = {best[1].k})",
            )
            try:
                st_p, rp, out_of_time = self._merge(orbits, first_pass_only=True, guarded=guarded)
            finally:
                self.order_noise = None
            self._label_path(n_rec, path)
            paths.append(summary(path, st_p, t_begin, out_of_time))
            # a path cut by the budget counts only if it got below the best
            if st_p.k < best[1].k:
                best = (len(paths) - 1, st_p, rp, out_of_time, self.book)
        i, st, rounds, oot_best, self.book = best
        paths[i]["best"] = True
        if not oot_best and not self.deadline.reached(self.attempts_read) and feasible:
            # time left: the best path's final passes widen (4, 8, ... nearest, every
            # pair); a success there resumes its batches
            n_rec = len(self.records)
            st, more, oot_best = self._merge_loop(st, None, False, verifying=True)
            rounds += more
            self._label_path(n_rec, i + 1)
            paths[i]["widened"] = {
                "k": st.k,
                "reach": "all" if self.reach >= st.k - 1 else self.reach,
                "ended_s": round(time.perf_counter() - t_start, 3),
            }
        return st, rounds, oot_best, paths

    def _label_path(self, first_record: int, path: int) -> None:
        """Prefix the notes of the records from ``first_record`` on with ``path N:``
        (from the second path on; the report tells the paths apart by it)."""
        if path > 1:
            self.records[first_record:] = [
                replace(r, note=f"path {path}: {r.note}") for r in self.records[first_record:]
            ]

    def _merge(
        self,
        st: SearchState,
        switch: tuple[float, int] | None = None,
        first_pass_only: bool = False,
        guarded: bool | None = None,
    ):
        """Merge from ``st`` until no candidate is left or the deadline; returns
        ``(state, rounds, out_of_time)``.  ``switch = (time, k)``: stop early once
        ``time`` has passed with the state still above ``k``.  ``first_pass_only``:
        stop once a final pass (each set with its 2 nearest) is complete (each
        path of several).  ``guarded``: the path's least squares for single
        merges (default: the current path's)."""
        # a fresh bookkeeping for this path (an ended path keeps its own book);
        # the rounds skip every pair that has failed once (``candidates(st,
        # self.failed)``), so their ``max_tries`` filter never binds; the final
        # pass retries a pair on each newer geometry (PathBook)
        self.book = PathBook(self.guarded if guarded is None else guarded, self.verify_neighbors)
        return self._merge_loop(st, switch, first_pass_only, verifying=False)

    def _merge_loop(self, st: SearchState, switch, first_pass_only: bool, verifying: bool):
        """:meth:`_merge`'s rounds and final passes, on the bookkeeping as it is
        (:attr:`book`).  ``verifying``: begin with the final passes (to
        widen those of a search that stopped at ``st``)."""
        batch = max(2, st.k // 8)
        rounds = 0
        streak = 0  # failed attempts since the last success
        out_of_time = False
        while True:
            if self.deadline.reached(self.attempts_read):
                out_of_time = True
                break
            if switch is not None and switch[0].reached(self.attempts_read) and st.k > switch[1]:
                break
            if verifying:
                # every set with its nearest sets, alone, on this geometry: the
                # test that establishes k_min (a success continues it from the new
                # geometry)
                cands = self.candidates(st, {}, self.reach)
                carried = []
                if self._heavy_found_last and self._carried_version != self.version:
                    self._carried_version = self.version  # once per geometry
                    carried = self._carried_near_misses(st, cands)
                other = False  # the last stage: the path's other least squares
                if carried:
                    todo, heavy = carried, True
                else:
                    todo = self._final_pass_order(
                        st,
                        [
                            c
                            for c in cands
                            if self.failed.get(self._pair_key(st, c), -1) != self.version
                        ],
                    )
                    heavy = not todo
                    if heavy:
                        # the near misses once more with a heavier damping, whose shorter
                        # first steps stay nearer the start (c2-3072 at k = 380: of 100
                        # final-pass merges, 95 near misses; 18 of them kept this way,
                        # none of the five others, docs/optimizer.md)
                        todo = [
                            c
                            for c in cands
                            if self.near_miss.get(key := self._pair_key(st, c), -1) == self.version
                            and self.heavy_failed.get(key, -1) != self.version
                        ]
                if not todo:
                    # when this geometry's pass at this reach was complete (seconds since
                    # the search began): at the end, the time k_min was established
                    if self.pass_complete_k != st.k:
                        self.pass_complete_k, self.pass_complete = st.k, {}
                    self.pass_complete.setdefault(self.reach, time.perf_counter() - self.t0)
                    if first_pass_only:
                        break
                    if self.reach >= st.k - 1:
                        # every pair tried, time left: the 2-nearest merges once more
                        # with the path's other least squares (the guarded one keeps
                        # merges the default loses, docs/optimizer.md); a success
                        # continues the pass
                        todo = self._other_stage(st) if self.other_stage else []
                        if not todo:
                            break
                        other, heavy = True, False
                    else:
                        # time is left: widen the test, up to every pair of sets
                        self.reach = min(2 * self.reach, st.k - 1)
                        call(
                            self.progress,
                            f"k search: k = {st.k}, final pass widened to each set with its "
                            f"{self.reach} nearest",
                        )
                        continue
                stop = self.deadline
                if switch is not None and st.k > switch[1]:  # not yet switch[0] (loop top)
                    stop = stop.earlier(switch[0])
                new, _ = self._attempt_stream(
                    st,
                    todo,
                    f"final pass ({self.verify_neighbors if other else self.reach} nearest)"
                    + (", earlier near misses first" if carried else "")
                    + (", heavier damping" if heavy else "")
                    + (f", {self._other_lsq} least squares" if other else ""),
                    stop,
                    mu0=self.near_miss_mu0 if heavy else None,
                    guarded=(not self.guarded) if other else None,
                )
                if new is None:
                    continue
                self._heavy_found_last = heavy
                # a success continues the pass from the new geometry (not the batches:
                # chain_final_pass)
                st, verifying, streak, batch = new, self.chain_final_pass, 0, 2
                self.reach = self.verify_neighbors
                continue
            cands = [
                c
                for c in self.candidates(st, self.failed)
                if self.tries.get(self._pair_key(st, c), 0) < self.max_tries
            ]
            if not cands:
                verifying = True
                continue
            rounds += 1
            groups = self._disjoint_groups(st, cands, batch)
            n = sum(len(g) for g in groups)
            call(self.progress, f"k search: k = {st.k}, round {rounds}: {n} merges")
            if len(groups) == 1 and self.workers > 1:
                # single merges: stream the next candidates through the workers,
                # up to the first feasible one or the end of the streak
                new, bad = self._attempt_stream(
                    st,
                    cands[: self.max_streak - streak],
                    f"round {rounds}, single merges side by side",
                    self.deadline,
                    resolve=True,
                    ahead=self.workers,
                )
                st, ok, bad = (st, 0, bad) if new is None else (new, 1, 0)
            else:
                st, ok, bad = self._try_groups(st, groups, f"round {rounds}")
            if ok == 0 and bad == 0:  # nothing could be tried: do not offer these again
                for grp in groups:
                    self._fail(st, grp[0])
                bad = len(groups)
            if ok:
                self._heavy_found_last = False
            streak = 0 if ok else streak + bad
            batch = min(2 * batch, max(2, st.k // 2)) if bad == 0 else max(1, ok)
            if streak >= self.max_streak:
                verifying = True
        return st, rounds, out_of_time

    max_tries = 3
    max_streak = 12
    # the least squares' first damping (x the diagonal of J^T J; the options' is
    # 1e-3) in the final pass's second try of its near misses
    near_miss_mu0 = 1.0
    # The weight of the guarded least squares' steep rows beyond the surface,
    # planarity and facing targets (OptimizeOptions.lsq_wall).  Measured on 40
    # final-pass merges from one c2-3072 geometry (k = 413, fifteenth round): 5
    # kept with the default least squares, 27 returning the point within the
    # tolerances alone, 34 / 38 / 37 with it and walls of 3 / 10 / 30; the walls
    # alone kept 3 (docs/optimizer.md).
    GUARD_WALL = 10.0
    # the final pass's last stage: every candidate once more with the path's other
    # least squares (measured, docs/optimizer.md)
    other_stage = True
    # A final-pass merge kept continues the pass from its geometry, with every
    # 2-nearest merge untried there, instead of resuming the rounds of batches.
    # Measured (sixteenth round, 120 s, two workers, one run each against the
    # fifteenth round's benchmark): c2-3072 396 against 411 (its first pass began
    # at k = 446, 29 s; then 318 single merges, 33 kept, where the batches of the
    # rounds had cost 1-2 s each and mostly failed), c1-912 187 against 191,
    # c2-768 100 with its 2-nearest pass complete at 24.2 s against 28.1 s,
    # c1-768 118 (at 63.4 s against 71.4 s), c1-384 47, c2-192 27, c2-48 9,
    # c1-512 72 against 71 (docs/optimizer.md).
    chain_final_pass = True
    verify_neighbors = 2
    # A single merge's attempt is given up when, after 2 least-squares steps,
    # every point so far missed some reported tolerance more than 3.5 times, after
    # 3 steps more than 4, after 6 more than 2, after 9 more than 1.6.  The
    # 3-step stage was read off whole searches of c2-768, c1-768, c1-912 and
    # c2-3072 (sixth round), the 6- and 9-step stages off the trajectories of
    # 594 single-merge attempts of the same cases (seventh round,
    # docs/optimizer.md): none of the 49 kept attempts had been that far (the
    # nearest 1.25 times inside a limit), and those two stages cut 6-14 % of
    # the time of the single-merge attempts.  The 2-step stage (ninth round):
    # of the 66 kept attempts among 1,013 trajectories, none had missed more
    # than 2.76 times after 2 steps (2.2 times inside 6); in the ninth round's
    # c2-768 final passes four in five attempts gave up after 3 steps, most of
    # them beyond 6 times (docs/optimizer.md).  At 3.5 since the twelfth round:
    # in 3,117 single-merge trajectories of c2-768 and c1-768 the 33 kept ones
    # were within 2.32 and 2.48 times after 2 steps; the tighter stage stops 380
    # more failures a step or more earlier (9-16 % of the single merges' time).
    give_up_schedule = ((2, 3.5), (3, 4.0), (6, 2.0), (9, 1.6))

    # After the heavier damping found a merge, the next pass begins with the next
    # ``carried_per_pass`` (per worker) earlier near misses in its order, with that
    # damping.  Measured on c2-3072 (900 s, two workers, fourteenth round): five
    # times in a row a whole default pass (~1,300 attempts, ~180 s) had kept
    # nothing and the heavier damping then kept a merge within 1-3 attempts; so
    # begun, two of four passes kept a merge at their first attempt, and the
    # search stood at k = 369 at 900 s against 372 (docs/optimizer.md).  It never
    # runs before a complete pass: c2-192, c1-384, c1-512 and c2-768 (120 s) give
    # the same k and the same records as without it.
    carried_per_pass = 3

    @property
    def _other_lsq(self) -> str:
        """The name of the least squares the path's single merges do not use."""
        return "default" if self.guarded else "guarded"

    def _other_stage(self, st: SearchState) -> list:
        """The final pass's last stage on ``st``, once every pair of sets has been
        tried: the candidates of the 2-nearest pass, in its order of shape, that
        the path's other least squares has not yet failed on this geometry."""
        return [
            c
            for c in self.candidates(st, {}, self.verify_neighbors)
            if self.other_failed.get(self._pair_key(st, c), -1) != self.version
        ]

    def _carried_near_misses(self, st: SearchState, cands: list) -> list:
        """The final pass's first tries on a new geometry after the heavier damping found
        the last merge: the next few candidates (in order) that were near misses on an
        earlier geometry (measured and failed with the default damping) and have
        not failed the heavier damping since, nor been tried on this geometry."""
        out = []
        for c in cands:
            key = self._pair_key(st, c)
            miss = self.near_miss.get(key, -1)
            if (
                0 <= miss != self.version
                and self.heavy_failed.get(key, -1) < miss
                and self.failed.get(key, -1) != self.version
            ):
                out.append(c)
                if len(out) == self.carried_per_pass * max(1, self.workers):
                    break
        return out

    def _final_pass_order(self, st: SearchState, cands: list) -> list:
        """The final pass's order of its candidate merges: those never tried alone
        first, in their order of shape, then the others by how far their last
        attempt missed, nearest first (a stable sort; ``missed_by``).

        Only the order: the pass still tries every candidate before it widens.
        Measured on c2-768 (one process, 150 s): of four final-pass sweeps that
        ended in a success, three succeeded with a merge never tried alone,
        after 23, 48 and 70 failures in order of shape (6, 40 and 67 of them
        already tried), and one with a merge that had missed by 1.2 times on an
        earlier geometry, after 42 failures: third by this order.  On whole
        120 s searches no clear effect either way (docs/decisions.md).
        """
        return sorted(cands, key=lambda c: self.missed_by.get(self._pair_key(st, c), -1.0))

    def _missed(self, new: SearchState | None, rec: SearchRecord) -> float:
        """How far an attempt missed (``missed_by``): 0 kept, else its largest optimizer
        violation in units of the reported tolerances; degenerate elements last."""
        if new is not None:
            return 0.0
        if not rec.optimizer_worst:
            return float("inf")
        return excess(rec.optimizer_worst, dict(self.opt.give_up_limits))

    def _fail(self, st: SearchState, c) -> None:
        key = self._pair_key(st, c)
        self.failed[key] = self.version
        self.tries[key] = self.tries.get(key, 0) + 1

    def _disjoint_groups(self, st: SearchState, cands, n: int) -> list:
        """The first ``n`` candidates, each with its mirror image, sharing no set."""
        groups, used = [], set()
        for c in cands:
            group = self._with_mirror(st, c)
            sets = {int(st.orbit_label[x]) for g in group for x in (g.orbit_a, g.orbit_b)}
            if sets & used:
                continue
            groups.append(group)
            used |= sets
            if len(groups) >= n:
                break
        return groups

    def _attempt_each(
        self,
        st: SearchState,
        groups: list,
        note: str,
        mu0: float | None = None,
        guarded: bool | None = None,
    ) -> SearchState | None:
        """Try each merge group (a pair and its mirror image) alone from ``st`` in this
        process, in order, up to the first feasible one; the infeasible ones are
        marked failed.  (Several processes: :meth:`_attempt_stream`.)"""
        for grp in groups:
            new, _, _ = self.attempt(st, grp, note, give_up=True, mu0=mu0, guarded=guarded)
            self._outcome(st, grp, new, self.records[-1], mu0, guarded)
            if new is not None:
                self.version += 1
                call(self.progress, f"k search: k = {new.k} feasible")
                return new
        return None

    def _outcome(
        self, st: SearchState, grp: list, new, rec: SearchRecord, mu0, guarded=None
    ) -> None:
        """Book a single merge's attempt from ``st``: how far it missed, and when it
        failed, that it did (with the default damping; a near miss, measured and
        failed, is offered to the heavier damping's pass), or, with ``mu0``, that the
        heavier damping failed too, or, with ``guarded`` other than the path's, that
        the other least squares failed too."""
        key = self._pair_key(st, grp[0])
        if guarded is not None and guarded != self.guarded:
            if new is None:
                self.other_failed[key] = self.version
            return
        if mu0 is not None:
            if new is None:
                self.heavy_failed[key] = self.version
            return
        self.missed_by[key] = self._missed(new, rec)
        if new is None:
            self._fail(st, grp[0])
            if "surface_deviation_m" in rec.metrics:  # measured: not given up
                self.near_miss[key] = self.version

    def _attempt_stream(
        self,
        st: SearchState,
        cands: list,
        note: str,
        stop: Stop,
        resolve: bool = False,
        ahead: int | None = None,
        mu0: float | None = None,
        guarded: bool | None = None,
    ) -> tuple[SearchState | None, int]:
        """Try each candidate merge (with its mirror image) alone from ``st``, in order,
        until one is feasible or ``stop`` is reached; returns that state (or
        None) and how many failed before it.  ``resolve``: recompute each pair's
        correspondence for ``st`` first (as a round does); ``ahead``: attempts in
        flight (default three per worker); ``mu0``: the attempts' first damping
        (:meth:`attempt`; the near misses' pass); ``guarded``: their least squares
        (default: the path's; the other one in the final pass's last stage).

        The final pass, and a round's single merges: in the worker processes, a
        few attempts ahead of the one whose result is read next, so that a
        worker that finishes starts the next attempt at once (two at a time
        with a wait for the slower of each two left the cores idle a third of
        the time on c2-768).  Deterministic all the same: results are read in
        order, the first feasible one wins, the failures before it are marked
        failed, and the attempts after it are dropped unread (they would be
        tried again from the new geometry)."""

        def group(c) -> list:
            grp = self._with_mirror(st, c)
            return (self._resolve_groups(st, [grp]) or [grp])[0] if resolve else grp

        failed = 0
        if self.workers <= 1:
            for c in cands:
                if stop.reached(self.attempts_read):
                    break
                new = self._attempt_each(st, [group(c)], note, mu0, guarded)
                if new is not None:
                    return new, failed
                failed += 1
            return None, failed
        from collections import deque

        pool = self._worker_pool()
        call(self.progress, f"k search: k = {st.k}, {len(cands)} single merges, {note}")
        todo = iter(cands)
        pending: deque = deque()
        ahead = 3 * self.workers if ahead is None else ahead
        lsq = self.guarded if guarded is None else guarded

        def submit() -> None:
            while len(pending) < ahead and not stop.reached(self.attempts_read + len(pending)):
                c = next(todo, None)
                if c is None:
                    return
                grp = group(c)
                pending.append((grp, pool.submit(_attempt_in_worker, st, grp, note, mu0, lsq)))

        submit()
        winner = None
        while pending:
            if stop.attempts_reached(self.attempts_read):
                break  # the attempts after the budget are not read (the clock's are)
            grp, future = pending.popleft()
            new, recs = future.result()
            self.attempts_read += 1
            self.records.extend(recs)
            self._outcome(st, grp, new, recs[-1], mu0, guarded)
            if new is not None:
                winner = new
                break
            failed += 1
            submit()
        for _, future in pending:  # not read: cancelled, or left to finish unread
            future.cancel()
        if winner is not None:
            self.version += 1
            call(self.progress, f"k search: k = {winner.k} feasible")
        return winner, failed

    def _worker_pool(self):
        """The worker processes (forked on first use: they inherit this search)."""
        if self._pool is None:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            workers.WORKER_SEARCH = self
            self._fork_starts = (
                {key: dict(c) for key, c in self.design._cache.items()},
                self.evaluator.centroid_uv,
            )
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("fork"))
        return self._pool

    def restore_projection_starts(self) -> None:
        """In a worker: the closest-point queries' warm starts as they were when the
        workers were forked.  An attempt's last bits depend on where its
        projections start (the iterations converge to round-off from anywhere
        near); which worker runs which attempt depends on the clock, so each
        starts from the same state, and a search gives the same vertices to the
        last bit every time."""
        cache, centroid_uv = self._fork_starts
        self.design._cache.clear()
        self.design._cache.update({key: dict(c) for key, c in cache.items()})
        self.evaluator.centroid_uv = centroid_uv

    def _try_groups(self, st: SearchState, groups: list, note: str):
        """Merge ``groups`` (each a pair and its mirror image); on failure drop the groups
        with violations, else bisect.  Returns ``(state, accepted, failed)`` counts."""
        try:
            return self._try_groups_from(st, groups, note)
        finally:
            for *_, future in self._ahead.values():  # not needed: dropped unread
                future.cancel()
            self._ahead = {}

    def _try_groups_from(self, st: SearchState, groups: list, note: str):
        groups = self._resolve_groups(st, groups)
        if not groups or self.deadline.reached(self.attempts_read):
            return st, 0, 0
        flat = [g for grp in groups for g in grp]
        ahead = self._ahead_of(st, groups)
        bad_flat = None
        if ahead is not None:
            # tried in a worker while the batch it came from was optimized
            ahead_note, future = ahead
            new, recs, *more = future.result()
            self.attempts_read += 1
            bad_flat = more[0] if more else None
            self.records.extend(
                replace(rec, note=rec.note.replace(ahead_note, note + ", run ahead", 1))
                for rec in recs
            )
        else:
            if self.workers > 1 and len(groups) in (2, 3):
                h = len(groups) // 2
                for half in (groups[:h], groups[h:]):
                    if len(half) == 1:
                        self._run_ahead(st, half, note)
            elif self.workers > 1 and len(groups) >= 4 and not self._ahead:
                # the first half of its bisection, on the core the batch leaves idle
                self._run_ahead(st, groups[: len(groups) // 2], note)
            new, _, info = self.attempt(st, flat, note, give_up=len(groups) == 1)
        if new is not None:
            self.version += 1
            call(self.progress, f"k search: k = {new.k} feasible")
            return new, len(groups), 0
        if len(groups) == 1:
            self._outcome(st, groups[0], None, self.records[-1], None)
            return st, 0, 1
        if bad_flat is None:
            prob, res, a = info
            bad_flat = self.implicated(st, prob, res, a, flat)
        starts = np.cumsum([0] + [len(g) for g in groups])
        bad = [
            i
            for i in range(len(groups))
            if any(j in bad_flat for j in range(starts[i], starts[i + 1]))
        ]
        if 0 < len(bad) < len(groups):
            keep = [g for i, g in enumerate(groups) if i not in bad]
            st2, ok, nf = self._try_groups_from(st, keep, note + ", without the violated sets")
            for i in bad:  # try them again once on the new geometry
                self._fail(st, groups[i][0])
            return st2, ok, nf + len(bad)
        h = len(groups) // 2
        st1, ok1, f1 = self._try_groups_from(st, groups[:h], note + ", first half")
        st2, ok2, f2 = self._try_groups_from(st1, groups[h:], note + ", second half")
        return st2, ok1 + ok2, f1 + f2

    def _run_ahead(self, st: SearchState, groups: list, note: str) -> None:
        """Start the attempt of ``groups`` (one group, or a batch of them) from ``st``
        in a worker, ahead of need.

        A failed batch goes on with part of itself from the same geometry (the
        first half of its bisection, or the groups without violations), which
        the parent would otherwise optimize after the batch while the workers
        wait.  A batch of two or three groups runs each single group of its
        halves ahead; a larger one its first half, unless an earlier run-ahead
        of the same round is still unread (the parent and one worker keep both
        cores busy; an attempt cannot be stopped once started).  That condition
        is on the search's own state, not on the clock (whether a worker is
        still busy), so which attempts are read from a worker, and so the
        result to the last bit, does not depend on timing.  The same attempt, so the same
        path: :meth:`_try_groups_from` reads it where it would have made it,
        and drops it unread where the path goes elsewhere."""
        key = repr(groups)
        if key not in self._ahead:
            ahead_note = f"{note}, ahead"
            pool = self._worker_pool()
            if len(groups) == 1:
                future = pool.submit(
                    _attempt_in_worker, st, groups[0], ahead_note, None, self.guarded
                )
            else:
                future = pool.submit(_batch_in_worker, st, groups, ahead_note)
            self._ahead[key] = (st, ahead_note, future)

    def _ahead_of(self, st: SearchState, groups: list):
        """``(note, future)`` of the attempt of ``groups`` from this very ``st`` run
        ahead (no longer unread once asked for), or None."""
        entry = self._ahead.get(repr(groups))
        if entry is None or entry[0] is not st:
            return None
        del self._ahead[repr(groups)]
        return entry[1:]

    def _with_mirror(self, st: SearchState, c) -> list:
        """The pair ``c`` and, keeping the shell mirror-symmetric, its mirror image."""
        if not self.mirror:
            return [c]
        mo = self.sym.mirror_orbit
        la, lb = st.orbit_label[c.orbit_a], st.orbit_label[c.orbit_b]
        ma, mb = st.orbit_label[mo[c.orbit_a]], st.orbit_label[mo[c.orbit_b]]
        if {ma, mb} == {la, lb}:
            return [c]
        mirror = Candidate(c.distance, int(mo[c.orbit_a]), int(mo[c.orbit_b]), 0, False)
        return [c, self._resolve(st, mirror)]

    def _resolve(self, st: SearchState, c):
        """The pair with the best correspondence between its two sets in ``st``."""
        from ..elements.similarity import best_alignment

        C = self._set_shapes(st)
        a, b = st.orbit_label[c.orbit_a], st.orbit_label[c.orbit_b]
        _, order, _, _ = best_alignment(C[[b]], C[[a]], self.params.allow_flip)
        o = int(order[0])
        return Candidate(c.distance, c.orbit_a, c.orbit_b, o % 4, o >= 4)

    def _resolve_groups(self, st: SearchState, groups: list) -> list:
        """Groups re-expressed for ``st``: correspondences recomputed, merged or clashing ones dropped."""
        out, used = [], set()
        for grp in groups:
            sets = [(int(st.orbit_label[c.orbit_a]), int(st.orbit_label[c.orbit_b])) for c in grp]
            flat = {x for pair in sets for x in pair}
            # within a group a set may take part twice (A with B and with B's
            # mirror image); groups must not share sets
            if any(a == b for a, b in sets) or used & flat:
                continue
            out.append([self._resolve(st, c) for c in grp])
            used |= flat
        return out

    def _pair_key(self, st: SearchState, c) -> frozenset:
        """A pair of sets as orbit sets, the same for its mirror image (which behaves the same)."""
        sa, sb = int(st.orbit_label[c.orbit_a]), int(st.orbit_label[c.orbit_b])
        keys = self._pair_keys_of
        if keys[0] is not st.orbit_label:  # the cache holds one state's pairs
            keys = self._pair_keys_of = (st.orbit_label, {})
        key = keys[1].get((sa, sb))
        if key is None:
            sets = self._orbit_sets(st)
            key = keys[1][(sa, sb)] = self._orbit_pair_key(sets[sa], sets[sb])
        return key

    def _orbit_pair_key(self, ma: frozenset, mb: frozenset) -> frozenset:
        """:meth:`_pair_key` of the sets with orbits ``ma`` and ``mb``."""
        key = frozenset((ma, mb))
        mo = self.sym.mirror_orbit
        if self.mirror:
            mirrored = frozenset(
                (frozenset(mo[list(ma)].tolist()), frozenset(mo[list(mb)].tolist()))
            )
            key = min(key, mirrored, key=lambda kk: sorted(sorted(s) for s in kk))
        return key

    def _orbit_sets(self, st: SearchState) -> list[frozenset]:
        """The orbits of each set of ``st`` (cached for the last state asked about)."""
        cached = self._orbit_sets_of
        if cached is not None and cached[0] is st.orbit_label:
            return cached[1]
        order = np.argsort(st.orbit_label, kind="stable")
        bounds = np.searchsorted(st.orbit_label[order], np.arange(st.k + 1))
        sets = [frozenset(order[bounds[i] : bounds[i + 1]].tolist()) for i in range(st.k)]
        self._orbit_sets_of = (st.orbit_label, sets)
        return sets
