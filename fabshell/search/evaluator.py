"""The shell evaluator: what a search state's shell is (its assignment, its
optimization problem) and how it measures (SPEC section 7), for the search,
the pipeline's final polish and the benchmarks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.assignment import Assignment
from ..core.geometry import face_areas
from ..core.mesh import QuadMesh
from ..elements.figures import contact_figures, corner_turns, element_figures, face_figures
from ..elements.metrics import Metrics, VertexMetrics, contacts, metrics_of, vertex_metrics_of
from ..elements.molds import MoldSet, build_molds
from ..optim import CongruenceProblem, InternalTolerances, OptimizeOptions, minimax_bevels
from ..params import BevelMode, RunParameters
from ..shape.surface import DesignSurface
from ..shape.symmetry import Symmetry
from . import delta
from .delta import StateFigures, VertexPart
from .state import SearchState


class ShellEvaluator:
    """Assignments, optimization problems and measures of one planarized, exactly
    symmetric shell on its design surface.

    ``tol``: the optimizer's internal targets (:func:`~fabshell.search.internal_tolerances`);
    ``mirror``: merges keep the shell mirror-symmetric (the problem moves vertices
    only in the fully symmetric subspace); ``local``: a single merge's problem moves
    only the vertices of the merged sets' faces and their neighbours
    (:meth:`problem`).

    Its measures start their closest-point queries afresh (on the height field,
    from each point's own x, y), so that a measure's last bits depend on the
    point measured, not on what was measured before it (see
    :meth:`MergeSearch.fresh_projection_starts`)."""

    def __init__(
        self,
        mesh: QuadMesh,
        design: DesignSurface,
        sym: Symmetry,
        params: RunParameters,
        tol: InternalTolerances,
        mirror: bool,
        local: bool = False,
    ):
        self.mesh = mesh
        self.design = design
        self.sym = sym
        self.params = params
        self.tol = tol
        self.mode = BevelMode(params.bevel_mode)
        self.mirror = mirror
        self.local = local
        self.ref_area = face_areas(mesh.face_points())
        # each face's smallest corner turn after planarization: no face may become a
        # dart, or a more reflex one, than it was (metrics.MIN_CORNER_TURN)
        self.ref_turns = corner_turns(mesh.face_points()).min(axis=1)
        # the vertices measured against the surface: all but the interior supports
        self._surface_vertices = np.flatnonzero(~((mesh.tags == 2) & ~mesh.boundary_vertex_mask))
        self._symmetric_param = None
        # (state key, (its elements, node pairs, cuts, assignment, pair -> row, row ->
        # depth most trimmed)): the start state last asked about
        self._elements_of = (None, None)
        self._node_topology = None  # (pairs meeting at a vertex, contacts) of the mesh
        self._bearings_of = (None, None)  # (state key, its delta.SetBack)
        # (x, (elements, node pairs, cuts, assignment, row -> depth)): what
        # untrimmable measured of the last attempt it was asked about
        self._last_elements = (None, None)
        self._last_short = (None, None)  # (x, its delta.SetBack)
        # (a, StateFigures) of the last measure: the solids and figures it built
        self._last_built = (None, None)
        self._reference_of = (None, None)  # (state key, its StateFigures)
        self._pairs = contacts(mesh)

    def __getstate__(self) -> dict:
        """Pickled (to a Dask worker) without the solids and figures it last built."""
        state = self.__dict__.copy()
        state["_last_built"] = (None, None)
        state["_reference_of"] = (None, None)
        return state

    def assignment(self, label, orbit_perm) -> Assignment:
        """Face-level assignment from set labels and correspondences of the orbits."""
        s = self.sym
        fo = s.face_orbit
        labels = np.unique(label, return_inverse=True)[1]
        k = int(labels.max()) + 1
        # rep vertex r goes to face vertex (r + face_shift) % 4 under the orbit's rotation
        perm = (orbit_perm[fo] + s.face_shift[:, None]) % 4
        flip = perm[:, 1] == (perm[:, 0] - 1) % 4
        return Assignment(labels[fo], perm, k, flip if flip.any() else None)

    def measure_vertices(
        self, x: np.ndarray, start: SearchState | None = None
    ) -> tuple[VertexMetrics, VertexPart]:
        """The metrics of ``x (n, 3)`` that no bevel changes (surface deviation,
        planarity, the faces' orientation and area), before any solid is built,
        and what :meth:`measure` and :meth:`measured` take of them.

        ``start``: the state ``x`` was optimized from; then only what moved is
        measured again (:mod:`fabshell.search.delta`), and :meth:`measured` of
        the result builds only the sets that changed."""
        self.design.restore_warm_starts({})  # the measure of x alone, whatever came before
        tol = self.params.tolerances
        if start is not None:
            ref = self.reference(start)
            moved, faces_moved = delta.changed_vertices(ref, x, self.mesh.faces)
            if faces_moved.mean() <= delta.WHOLE_SHARE:
                vp = delta.vertex_part_from(
                    ref,
                    x,
                    moved,
                    faces_moved,
                    self.mesh.faces,
                    self.design,
                    self._surface_vertices,
                    self.ref_area,
                    self.ref_turns,
                )
                return vertex_metrics_of(vp.faces, vp.distance_m, tol), vp
        vp = self._whole_vertex_part(x)
        return vertex_metrics_of(vp.faces, vp.distance_m, tol), vp

    def _whole_vertex_part(self, x: np.ndarray) -> VertexPart:
        """The :class:`~fabshell.search.delta.VertexPart` of ``x``, every vertex and face."""
        self.design.restore_warm_starts({})
        d = np.zeros(self.mesh.n_vertices)
        T = self._surface_vertices
        d[T] = np.linalg.norm(x[T] - self.design.foot_points(x[T], T), axis=1)
        P = x[self.mesh.faces]
        foot, uv = self.design.surface.closest_points(P.mean(axis=1))
        normals = self.design.surface.normals(uv)
        return VertexPart(d, foot, normals, face_figures(P, normals, self.ref_area, self.ref_turns))

    def reference(self, st: SearchState) -> StateFigures:
        """The figures of the state ``st`` (its whole shell measured, once per state):
        what the measures of the attempts from it start from."""
        key = _key(st)
        if self._reference_of[0] != key:
            a = self.assignment(st.orbit_label, st.orbit_perm)
            vp = self._whole_vertex_part(st.x)
            mesh = self.mesh.with_vertices(st.x)
            ms = build_molds(mesh, st.x, a, st.slot_bevels, self.params.thickness_m, self.mode)
            V = ms.elements.vertices
            ef = element_figures(V, a, ms.molds, self.mode is BevelMode.EXACT)
            ref = StateFigures(
                st.x.copy(),
                a.labels,
                a.perm,
                a.flipped,
                st.slot_bevels.copy(),
                V,
                ms.molds,
                vp,
                ef,
                contact_figures(V, self._pairs),
            )
            self._reference_of = (key, ref)
        return self._reference_of[1]

    def measure(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        chord: bool = False,
        vertex_part: VertexPart | None = None,
    ) -> tuple[Metrics, MoldSet]:
        """Metrics of a candidate result, on its solids (NumPy distances to the design
        surface; the final figures are re-measured on the OCCT surface), and its
        solids and molds, the whole shell built.  The chord deviation has no
        tolerance and is only computed with ``chord``; ``vertex_part``: the
        second value of :meth:`measure_vertices` for this ``x``."""
        mesh = self.mesh.with_vertices(x)
        ms = build_molds(mesh, x, a, slot_bevels, self.params.thickness_m, self.mode)
        V = ms.elements.vertices
        vp = self._whole_vertex_part(x) if vertex_part is None else vertex_part
        if chord:
            e = mesh.edges
            mid = 0.5 * (x[e[:, 0]] + x[e[:, 1]])
            cen = x[mesh.faces].mean(axis=1)
            chord_d = np.r_[
                self.design.surface_distances(mid), np.linalg.norm(cen - vp.foot, axis=1)
            ]
        else:
            chord_d = np.full(1, np.nan)
        ef = element_figures(V, a, ms.molds, self.mode is BevelMode.EXACT)
        cf = contact_figures(V, self._pairs)
        self._keep_built(x, a, slot_bevels, V, ms.molds, vp, ef, cf)
        return self._metrics(ef, cf, vp, a, chord_d), ms

    def measured(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        vertex_part: VertexPart | None = None,
    ) -> Metrics:
        """:meth:`measure`'s metrics; with the ``vertex_part`` of an attempt from a
        start state (:meth:`measure_vertices` ``start``), the start state's solids
        and figures with only the sets the attempt changed built and measured
        again (the same figures to the bit: :mod:`fabshell.search.delta`)."""
        vp = vertex_part
        ref = None if vp is None else vp.reference
        if ref is not None and self.mode is not BevelMode.EXACT:
            _, faces_moved = delta.changed_vertices(ref, x, self.mesh.faces)
            changed, old = delta.changed_sets(ref, faces_moved, a, slot_bevels)
            if np.mean(changed[a.labels]) <= delta.WHOLE_SHARE:
                V, molds, ef, cf = delta.solids_from(
                    ref,
                    self.mesh,
                    x,
                    a,
                    slot_bevels,
                    changed,
                    old,
                    self.params.thickness_m,
                    self.mode,
                    self._pairs,
                    False,
                )
                self._keep_built(x, a, slot_bevels, V, molds, vp, ef, cf)
                return self._metrics(ef, cf, vp, a, np.full(1, np.nan))
        return self.measure(x, a, slot_bevels, vertex_part=vp)[0]

    def _keep_built(self, x, a: Assignment, slot_bevels, V, molds, vp, ef, cf) -> None:
        """What a measure built and measured, for :meth:`elements`, the joint tests
        and :meth:`carry` (copies: an array changed in place since is not what
        these solids are of)."""
        # (not linked to the state it was measured from: no chain of states kept)
        vp = replace(vp, reference=None)
        fig = StateFigures(
            x.copy(), a.labels, a.perm, a.flipped, slot_bevels.copy(), V, molds, vp, ef, cf
        )
        self._last_built = (a, fig)

    def _metrics(self, ef, cf, vp: VertexPart, a: Assignment, chord_d: np.ndarray) -> Metrics:
        """:func:`~fabshell.elements.metrics.metrics_of` of these figures."""
        tol = self.params.tolerances
        vm = vertex_metrics_of(vp.faces, vp.distance_m, tol)
        return metrics_of(ef, cf, vm, chord_d, a, self._pairs, tol, self.params.thickness_m)

    def measure_unfolded(
        self,
        prob: CongruenceProblem,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        vertex_part: VertexPart | None = None,
    ) -> tuple[Metrics, np.ndarray]:
        """Metrics of ``x`` with ``slot_bevels``, and the bevels to keep.

        Optimized bevels can drift along the null space of the facing sums (+d, -d
        along chains of contacts) and fold small elements; then the minimax bevels
        nearest the bisectors (same facing, fold-guarded) replace them if they fold
        fewer solids.  ``vertex_part``: as for :meth:`measure`.
        """
        metrics = self.measured(x, a, slot_bevels, vertex_part)
        if metrics.folded_solids and self.mode is BevelMode.MOLD:
            m_lp, b_lp = self.minimax_rescue(prob, x, a, vertex_part)
            if m_lp is not None and m_lp.folded_solids < metrics.folded_solids:
                return m_lp, b_lp
        return metrics, slot_bevels

    def problem(
        self,
        a: Assignment,
        st: SearchState,
        lab: np.ndarray,
        options: OptimizeOptions,
        merged_sets=None,
    ) -> CongruenceProblem:
        """The optimization problem for assignment ``a`` (orbit labels ``lab``) from
        state ``st``, with the optimizer ``options``.

        ``merged_sets``: the sets just formed by merging; then, with ``local``,
        the problem is local: only the vertices of their faces and of the faces
        next to them move; every set with a face that moves has free mold
        features, its faces that do not move held but evaluated; every other set
        keeps its shape and bevels (a local feasible point is a feasible point
        of the whole shell, which the measure confirms).
        """
        if self._symmetric_param is None:
            from ..optim import optimization_free_mask
            from ..shape.symmetry import SymmetricParam

            self._symmetric_param = SymmetricParam(
                self.sym, optimization_free_mask(self.mesh), proper_only=not self.mirror
            )
        # bevels of the old sets under the new labels (a merged set's entry is not
        # used: its bevels are variables, started from the bisectors)
        fixed = np.zeros((a.k, 4))
        fixed[lab] = st.slot_bevels[st.orbit_label]
        kw = {"fixed_bevels": fixed}
        if merged_sets and self.local:
            faces = np.isin(a.labels, list(merged_sets))
            ring = np.unique(np.r_[np.flatnonzero(faces), self.mesh.face_neighbors[faces].ravel()])
            ring = ring[ring >= 0]
            active = np.zeros(self.mesh.n_vertices, bool)
            active[self.mesh.faces[ring].ravel()] = True
            kw.update(active_vertices=active, free_touched=True)
        else:
            # one item per orbit of the rotations: the same problem for 1/g of the work
            kw.update(by_orbits=True)
        return CongruenceProblem(
            self.mesh,
            self.design,
            self.sym,
            a,
            self.tol,
            self.mode,
            options,
            self.ref_area,
            start=st.x,
            mirror_symmetric=self.mirror,
            param=self._symmetric_param,
            **kw,
        )

    def bevels_may_rescue(self, metrics: Metrics, worst: dict[str, float]) -> bool:
        """Whether facing and the joints are all a result misses, so that better
        bevels alone could make it a result (mold bevels: the bevels move no
        vertex).  The bearing is among them: where facing is met, the plane two
        neighbours share may still turn about their common bottom edge, and the
        bisectors' choice of it can leave a short side face bearing on too little
        of its neighbour (c2-3072's orbits: 0.456 with the bisectors, 0.512 with
        the minimax bevels, facing 2e-9 rad with both)."""
        failing = set(metrics.failing())
        return (
            self.mode is BevelMode.MOLD
            and bool(failing)
            and failing <= {"facing_deviation_rad", "joints_open", "joints_bearing"}
            and worst.get("area", 0.0) <= 1.0
        )

    def minimax_rescue(
        self,
        prob: CongruenceProblem,
        x: np.ndarray,
        a: Assignment,
        vertex_part: VertexPart | None = None,
    ) -> tuple[Metrics | None, np.ndarray | None]:
        """Metrics of ``x`` with the bevels that minimise its largest facing deviation,
        and those bevels: the minimax LP (:func:`fabshell.optim.bevels.minimax_bevels`,
        fold-guarded, nearest the bisectors), ~0.1 s at N = 768.

        The fallback for bevels that fold solids (:meth:`measure_unfolded`) and for
        results that miss only facing: the least squares weigh every contact's
        facing residual in a sum, so a point whose geometry admits bevels within
        the facing tolerance can end just above it.  ``(None, None)`` when the LP
        fails.  ``vertex_part``: as for :meth:`measure`.
        """
        b_lp, _ = minimax_bevels(prob, x, self.params.thickness_m)
        if b_lp is None:
            return None, None
        m_lp = self.measured(x, a, b_lp, vertex_part)
        return m_lp, b_lp

    def start_bevels(
        self, prob: CongruenceProblem, x: np.ndarray, a: Assignment, bisectors: np.ndarray
    ) -> np.ndarray:
        """The bevels the exact orbits ``a`` of ``x`` start the search with: the
        ``bisectors`` (facing 0), unless they fold a solid or miss only facing and
        the joints (:meth:`bevels_may_rescue`: a short edge between inward-leaning
        sides folds a top; or they meet facing but not the bearing); then the
        minimax bevels if they fold none or meet every tolerance, and where the
        bearing is still short, :meth:`bearing_rescue`'s if they meet every one."""
        if self.mode is not BevelMode.MOLD:
            return bisectors
        bevels = bisectors
        m, _ = self.measure(x, a, bevels)
        if not (m.folded_solids or self.bevels_may_rescue(m, {})):
            return bevels
        b_lp, _ = minimax_bevels(prob, x, self.params.thickness_m)
        if b_lp is not None:
            m_lp, _ = self.measure(x, a, b_lp)
            if m.folded_solids or m_lp.feasible:
                bevels, m = b_lp, m_lp
        if "joints_bearing" in m.failing() and self.bevels_may_rescue(m, {}):
            m_b, b_b = self.bearing_rescue(x, a, bevels)
            if m_b is not None and m_b.feasible:
                bevels = b_b
        return bevels

    def bearing_rescue(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        vertex_part: VertexPart | None = None,
    ) -> tuple[Metrics | None, np.ndarray | None]:
        """Metrics of ``x`` with the bevels nearest ``slot_bevels`` under which every
        contact bears on at least the bearing tolerance (plus
        :data:`~fabshell.optim.bearing.BEARING_MARGIN`) within the facing tolerance,
        and those bevels (:func:`fabshell.optim.bearing.bearing_bevels`); ``(None,
        None)`` when no contact is short, or none could be raised.  For results the
        minimax bevels do not rescue either: the LP minimises the facing and keeps
        nearest the bisectors, which on a short edge leave its side faces' corners
        fanned apart (c2-12288's orbits: 0.487 with both, 0.55 with these, facing
        0.005 rad).  ``vertex_part``: as for :meth:`measure`."""
        from ..elements.metrics import contacts
        from ..optim.bearing import bearing_bevels

        tol = self.params.tolerances
        if self.mode is not BevelMode.MOLD or tol.bearing_min is None or tol.facing_rad is None:
            return None, None
        b = bearing_bevels(
            x[self.mesh.faces],
            a.labels,
            a.side_slot(),
            slot_bevels,
            contacts(self.mesh),
            self.mesh.face_neighbors,
            self.params.thickness_m,
            tol.bearing_min,
            tol.facing_rad,
        )
        if b is None:
            return None, None
        m = self.measured(x, a, b, vertex_part)
        return m, b

    def elements(self, x: np.ndarray, a: Assignment, slot_bevels: np.ndarray) -> np.ndarray:
        """``(N, 8, 3)``: the element solids' corners of ``x`` with ``slot_bevels``; those
        the last measure built when it was given these arrays (an attempt's
        node and bearing tests after its measure: 0.2 s at c2-12288)."""
        return self._built(x, a, slot_bevels)[0]

    def _built(self, x: np.ndarray, a: Assignment, slot_bevels: np.ndarray):
        """``(elements (N, 8, 3), their contacts' Joints or None)`` of ``x`` with
        ``slot_bevels``: the last measure's when it was of these arrays, else the
        solids built (and no joints)."""
        ba, fig = self._last_built
        if ba is a and np.array_equal(fig.x, x) and np.array_equal(fig.slot_bevels, slot_bevels):
            return fig.V, fig.contacts.joints
        mesh = self.mesh.with_vertices(x)
        ms = build_molds(mesh, x, a, slot_bevels, self.params.thickness_m, self.mode)
        return ms.elements.vertices, None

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
        key = _key(st)
        if self._elements_of[0] != key:
            a0 = self.assignment(st.orbit_label, st.orbit_perm)
            V0 = self.elements(st.x, a0, st.slot_bevels)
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
        key = _key(st)
        if self._bearings_of[0] != key:
            a0 = self.assignment(st.orbit_label, st.orbit_perm)
            if self.local:
                ref = self.reference(st)
                V0, J0 = ref.V, ref.contacts.joints
            else:
                V0, J0 = self._built(st.x, a0, st.slot_bevels)
            self._bearings_of = (key, self._set_back(st.x, a0, st.slot_bevels, V0, J0))
        base = self._bearings_of[1]
        built, J = self._built(x, a, slot_bevels)
        V = built if V is None else V
        fig = self._set_back(x, a, slot_bevels, V, J if V is built else None, st, base)
        self._last_short = (x, fig)
        n, n0 = (int(np.count_nonzero(f.bearing < tol)) for f in (fig, base))
        return max(0, n - n0)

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
        key = _key(new)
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
        from ..elements.metrics import contacts, vertex_pairs
        from ..elements.trims import overlap_cuts

        if self._node_topology is None:
            self._node_topology = (vertex_pairs(self.mesh), contacts(self.mesh))
        return overlap_cuts(V, *self._node_topology)

    @staticmethod
    def keeps(metrics: Metrics | VertexMetrics | None, worst: dict[str, float]) -> bool:
        """Whether an attempt's result is kept: on the independent measure of its
        element vertices against the reported tolerances (SPEC §7), not on the
        optimizer's internal targets (``worst``, scaled violations), which lie
        inside those tolerances, so a point that misses a margin but meets every
        tolerance is a result.  The collapse guard ("area": each face keeps
        ``min_area_ratio`` of its area) has no reported tolerance and must hold."""
        return isinstance(metrics, Metrics) and metrics.feasible and worst.get("area", 0.0) <= 1.0


def _key(st: SearchState) -> bytes:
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
