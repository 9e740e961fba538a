"""Which merges the search offers, in which order (a mixin of :class:`~fabshell.search.merge.MergeSearch`).

Each set with its nearest sets in shape (the distance of eq. 12 between the
sets' mean shapes), as :class:`~fabshell.search.state.Candidate` tuples sorted
by distance (perturbed on later paths); pairs keyed by their orbits so a
pair failed under one labelling is known under another; disjoint groups
for the batches; a merge's mirror image joined to it.
"""

from __future__ import annotations

import zlib

import numpy as np
from scipy.spatial import cKDTree

from .state import (
    Candidate,
    SearchState,
)


class CandidateOrder:
    """The candidate merges of a state and their keys."""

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
        m = min((neighbors or self.tuning.candidates_per_set) + 1, k)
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
            ordered.sort(
                key=lambda c: c.distance * (1.0 + self.tuning.order_noise * self._noise(st, c))
            )
        cands, seen = [], set()
        for c in ordered:
            key = self.pair_key(st, c)
            if key in failed or key in seen:  # failed, or the mirror image of one listed
                continue
            seen.add(key)
            cands.append(c)
        return cands

    def _noise(self, st: SearchState, c) -> float:
        """``u`` in [0, 1) of the pair ``c`` of sets in ``st`` for :attr:`order_noise`:
        a hash of the pair's orbits (the same for its mirror image), the seed and the path."""
        key = sorted(min(orbits) for orbits in self.pair_key(st, c))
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

    def disjoint_groups(self, st: SearchState, cands, n: int) -> list:
        """The first ``n`` candidates, each with its mirror image, sharing no set."""
        groups, used = [], set()
        for c in cands:
            group = self.with_mirror(st, c)
            sets = {int(st.orbit_label[x]) for g in group for x in (g.orbit_a, g.orbit_b)}
            if sets & used:
                continue
            groups.append(group)
            used |= sets
            if len(groups) >= n:
                break
        return groups

    def with_mirror(self, st: SearchState, c) -> list:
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

    def pair_key(self, st: SearchState, c) -> frozenset:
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
        """:meth:`pair_key` of the sets with orbits ``ma`` and ``mb``."""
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
