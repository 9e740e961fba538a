"""The evaluator's tests of an attempt's joints against the state it started
from (a mixin of :class:`~fabshell.search.evaluator.ShellEvaluator`): elements
meeting at a node that no corner trim parts (:meth:`JointTests.untrimmable`),
contacts the package's setbacks leave short of the bearing
(:meth:`JointTests.short_bearings`), and what a kept attempt carries to the
state it becomes (:meth:`JointTests.carry`)."""

from __future__ import annotations

import numpy as np

from ..core.assignment import Assignment
from ..elements.molds import build_molds
from . import delta
from .state import SearchState


class JointTests:
    """The joint tests of :class:`~fabshell.search.evaluator.ShellEvaluator`, which
    holds the caches they read (``_elements_of``, ``_bearings_of``,
    ``_last_elements``, ``_last_short``, ``_node_topology``)."""

    def untrimmable(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        st: SearchState,
        V: np.ndarray | None = None,
    ) -> int:
        """How many more pairs of elements of ``x`` than of the state ``st`` the
        attempt started from, among those that meet at a node (or at a dart's
        notch), interpenetrate deeper than the overlap tolerance even with every
        mold corner trimmed as far as the package could
        (:func:`fabshell.elements.trims.depths_most_trimmed`): a package with such
        a pair fails ``joints_overlap``, so the search keeps no merge that adds one.

        Relative to ``st`` because the orbits' own geometry can have such pairs
        (c2-768: 8, up to 4.2 mm with the most trim; its packages, merged
        further, have none), which every whole-shell attempt moves a little: a
        merge is refused for adding to them, not for moving them.  Only
        the pairs with an element that differs from ``st`` are measured, so a
        local merge costs what it touches (c2-3072's 6,010 node pairs: 0.6 s);
        the search's solids are not yet set back for the joints (the package's
        are), and the package is measured again.  ``V``: :meth:`elements` of ``x``,
        if built already."""
        from ..elements.trims import depths_most_trimmed

        tol = self.params.tol_overlap_um * 1e-6
        key = state_key(st)
        if self._elements_of[0] != key:
            a0 = self.assignment(st.orbit_label, st.orbit_perm)
            V0 = self._start_solids(st, a0)[0]
            # the start state's depths are computed for the pairs an attempt asks
            # about and kept (all 6,010 of c2-3072 were 0.9 s, 60 of them 0.02 s)
            self._elements_of = (key, _start_figures(V0, *self._node_pairs(V0), a0, {}))
        V0, pairs0, cuts0, a0, rows, known = self._elements_of[1]
        V = self.elements(x, a, slot_bevels) if V is None else V
        pairs, cuts = self._node_pairs(V)
        near = np.flatnonzero(np.any(V != V0, axis=(1, 2))[pairs].any(axis=1))
        d = depths_most_trimmed(V, pairs, cuts, a.corner_slot(), a.labels, a.k, near)
        row = rows(pairs[near])  # each near pair's row in the start state's, or -1
        ask = sorted(set(row[row >= 0].tolist()) - known.keys())
        if ask:
            d0 = depths_most_trimmed(V0, pairs0, cuts0, a0.corner_slot(), a0.labels, a0.k, ask)
            known.update(zip(ask, d0, strict=True))
        before = np.array([known[r] if r >= 0 else -np.inf for r in row.tolist()])
        # what the state this attempt becomes if kept starts from (see carry)
        self._last_elements = (x, (V, pairs, cuts, a, dict(zip(near.tolist(), d, strict=True))))
        return max(0, int(np.count_nonzero(d > tol)) - int(np.count_nonzero(before > tol)))

    def short_bearings(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        st: SearchState,
        V: np.ndarray | None = None,
    ) -> int:
        """How many more contacts of ``x`` than of the state ``st`` the attempt
        started from bear on less than the bearing tolerance once the molds' side
        faces are set back for their negative gaps
        (:func:`fabshell.elements.joints.first_setbacks`, the first round of the
        package's setbacks): the search's measure has no setbacks, and c2-3072's
        package after 1,000 local attempts, set back up to 2.7 mm, bore on 0.483
        of a face where the search had measured 0.505, so its k and the eight
        states before it failed ``joints_bearing``.  Relative to ``st`` as
        :meth:`untrimmable` is.  A setback is shared by every member of a mold,
        so the whole shell's setbacks are found; with ``local``, only the sets
        that changed, or whose setbacks did, are built again
        (:func:`fabshell.search.delta.set_back_from`).  ``V``: :meth:`elements`
        of ``x``."""
        tol = self.params.tolerances.bearing_min
        if tol is None:
            return 0
        key = state_key(st)
        if self._bearings_of[0] != key:
            a0 = self.assignment(st.orbit_label, st.orbit_perm)
            V0, J0 = self._start_solids(st, a0)
            self._bearings_of = (key, self._set_back(st.x, a0, st.slot_bevels, V0, J0))
        base = self._bearings_of[1]
        built, J = self._built(x, a, slot_bevels)
        V = built if V is None else V
        fig = self._set_back(x, a, slot_bevels, V, J if V is built else None, st, base)
        self._last_short = (x, fig)
        n, n0 = (int(np.count_nonzero(f.bearing < tol)) for f in (fig, base))
        return max(0, n - n0)

    def _start_solids(self, st: SearchState, a0: Assignment):
        """``(elements, their contacts' Joints or None)`` of the start state ``st``
        (sets ``a0``): with ``local``, its :meth:`reference`'s, else built."""
        if self.local:
            ref = self.reference(st)
            return ref.V, ref.contacts.joints
        return self._built(st.x, a0, st.slot_bevels)

    def _set_back(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        V: np.ndarray,
        J=None,
        st: SearchState | None = None,
        base: delta.SetBack | None = None,
    ) -> delta.SetBack:
        """:class:`~fabshell.search.delta.SetBack` of ``x``, whose solids are ``V``
        and their contacts' joints ``J`` (None: measured here); with ``local`` and
        the start state ``st``'s ``base``, only what changed is built again."""
        from ..elements.joints import contact_joints, first_setbacks

        if J is None:
            J = contact_joints(V, self._pairs, bodies=False)
        joint_m = self.params.joint_mm * 1e-3
        sb = first_setbacks(x[self.mesh.faces], a, self._pairs, J, joint_m)
        if sb is None:
            return delta.SetBack(None, None, J.bearing_min)
        t = self.params.thickness_m
        if self.local and st is not None and base is not None:
            args = (self.mesh, x, a, slot_bevels, sb, t, self.mode, self._pairs)
            out = delta.set_back_from(self.reference(st), base, *args)
            if out is not None:
                return out
        ms = build_molds(self.mesh.with_vertices(x), x, a, slot_bevels, t, self.mode, sb)
        Vs = ms.elements.vertices
        return delta.SetBack(sb, Vs, contact_joints(Vs, self._pairs, bodies=False).bearing_min)

    def carry(self, new: SearchState) -> None:
        """The attempt just measured is kept as ``new``: what :meth:`untrimmable` and
        :meth:`short_bearings` computed of its vertices is what they start from when
        an attempt starts from ``new`` (the same vertices, sets and bevels), so the
        next attempt does not build and measure them again; with ``local``, so do
        the figures its measure built (:meth:`reference`).  They are the figures
        a measure of ``new`` from scratch gives, to the bit (tests/search/test_delta.py)."""
        key = state_key(new)
        _, fig = self._last_built
        if (
            self.local
            and fig is not None
            and np.array_equal(fig.x, new.x)
            and np.array_equal(fig.slot_bevels, new.slot_bevels)
        ):
            a = self.assignment(new.orbit_label, new.orbit_perm)
            if np.array_equal(a.labels, fig.labels) and np.array_equal(a.perm, fig.perm):
                self._reference_of = (key, fig)
        if self._last_elements[0] is new.x:
            self._elements_of = (key, _start_figures(*self._last_elements[1]))
        if self._last_short[0] is new.x:
            self._bearings_of = (key, self._last_short[1])

    def _node_pairs(self, V: np.ndarray):
        """:func:`~fabshell.elements.trims.overlap_cuts` of elements ``V``."""
        from ..elements.metrics import vertex_pairs
        from ..elements.trims import overlap_cuts

        if self._node_topology is None:
            self._node_topology = (vertex_pairs(self.mesh), self._pairs)
        return overlap_cuts(V, *self._node_topology)


def state_key(st: SearchState) -> bytes:
    """A digest of a state's sets, vertices and bevels: the start states an
    evaluator has measured are known by their content, so that a worker process,
    which receives each attempt's state pickled anew, measures each one once."""
    import hashlib

    h = hashlib.sha1()
    for arr in (st.orbit_label, st.orbit_perm, st.x, st.slot_bevels):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.digest()


def _start_figures(V, pairs, cuts, a, known: dict) -> tuple:
    """What :meth:`ShellEvaluator.untrimmable` keeps of a start state: its elements,
    node pairs, cuts and assignment, its :class:`_PairRows`, and the depths most
    trimmed ``known`` so far (row -> m)."""
    return V, pairs, cuts, a, _PairRows(pairs, len(V)), known


class _PairRows:
    """The rows of pairs of elements among a state's node pairs ``(p, 2)`` of
    ``n`` elements: called with pairs ``(m, 2)``, each one's row, or -1."""

    def __init__(self, pairs: np.ndarray, n: int):
        self.n = max(n, 1)
        code = self._code(pairs)
        self.order = np.argsort(code, kind="stable")
        self.sorted_code = code[self.order]

    def _code(self, p: np.ndarray) -> np.ndarray:
        return p[:, 0].astype(np.int64) * self.n + p[:, 1]

    def __call__(self, p: np.ndarray) -> np.ndarray:
        c = self._code(p)
        if not len(self.sorted_code):
            return np.full(len(c), -1)
        i = np.minimum(np.searchsorted(self.sorted_code, c), len(self.sorted_code) - 1)
        return np.where(self.sorted_code[i] == c, self.order[i], -1)
