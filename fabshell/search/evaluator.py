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
from .joint_tests import JointTests, state_key
from .state import SearchState


class ShellEvaluator(JointTests):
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
        key = state_key(st)
        if self._reference_of[0] != key:
            a = self.assignment(st.orbit_label, st.orbit_perm)
            vp = self._whole_vertex_part(st.x)
            self._reference_of = (key, self._whole_figures(st.x, a, st.slot_bevels, vp)[1])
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
        vp = self._whole_vertex_part(x) if vertex_part is None else vertex_part
        ms, fig = self._whole_figures(x, a, slot_bevels, vp)
        self._last_built = (a, fig)
        if chord:
            e = self.mesh.edges
            mid = 0.5 * (x[e[:, 0]] + x[e[:, 1]])
            cen = x[self.mesh.faces].mean(axis=1)
            chord_d = np.r_[
                self.design.surface_distances(mid), np.linalg.norm(cen - vp.foot, axis=1)
            ]
        else:
            chord_d = np.full(1, np.nan)
        return self._metrics(fig.elements, fig.contacts, vp, a, chord_d), ms

    def _whole_figures(
        self, x: np.ndarray, a: Assignment, slot_bevels: np.ndarray, vp: VertexPart
    ) -> tuple[MoldSet, StateFigures]:
        """The whole shell's solids and molds, and their figures."""
        mesh = self.mesh.with_vertices(x)
        ms = build_molds(mesh, x, a, slot_bevels, self.params.thickness_m, self.mode)
        V = ms.elements.vertices
        ef = element_figures(V, a, ms.molds, self.mode is BevelMode.EXACT)
        cf = contact_figures(V, self._pairs)
        return ms, self._figures(x, a, slot_bevels, V, ms.molds, vp, ef, cf)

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
                self._last_built = (a, self._figures(x, a, slot_bevels, V, molds, vp, ef, cf))
                return self._metrics(ef, cf, vp, a, np.full(1, np.nan))
        return self.measure(x, a, slot_bevels, vertex_part=vp)[0]

    @staticmethod
    def _figures(x, a: Assignment, slot_bevels, V, molds, vp, ef, cf) -> StateFigures:
        """What a measure built and measured, as the :class:`StateFigures` that
        :meth:`elements`, the joint tests and :meth:`carry` read (copies: an array
        changed in place since is not what these solids are of)."""
        # (not linked to the state it was measured from: no chain of states kept)
        vp = replace(vp, reference=None)
        return StateFigures(
            x.copy(), a.labels, a.perm, a.flipped, slot_bevels.copy(), V, molds, vp, ef, cf
        )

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

    @staticmethod
    def keeps(metrics: Metrics | VertexMetrics | None, worst: dict[str, float]) -> bool:
        """Whether an attempt's result is kept: on the independent measure of its
        element vertices against the reported tolerances (SPEC §7), not on the
        optimizer's internal targets (``worst``, scaled violations), which lie
        inside those tolerances, so a point that misses a margin but meets every
        tolerance is a result.  The collapse guard ("area": each face keeps
        ``min_area_ratio`` of its area) has no reported tolerance and must hold."""
        return isinstance(metrics, Metrics) and metrics.feasible and worst.get("area", 0.0) <= 1.0
