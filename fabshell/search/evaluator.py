"""The shell evaluator: what a search state's shell is (its assignment, its
optimization problem) and how it measures (SPEC section 7), for the search,
the pipeline's final polish and the benchmarks."""

from __future__ import annotations

import numpy as np

from ..core.assignment import Assignment
from ..core.geometry import face_areas
from ..core.mesh import QuadMesh
from ..elements.metrics import (
    Metrics,
    VertexMetrics,
    corner_turns,
    measure,
    measure_vertices,
)
from ..elements.molds import MoldSet, build_molds
from ..optim import CongruenceProblem, InternalTolerances, OptimizeOptions, minimax_bevels
from ..params import BevelMode, RunParameters
from ..shape.surface import DesignSurface
from ..shape.symmetry import Symmetry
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
        self._bearings_of = (None, 0)  # (state key, its contacts short of the bearing set back)
        # (x, (elements, node pairs, cuts, assignment, row -> depth)): what
        # untrimmable measured of the last attempt it was asked about
        self._last_elements = (None, None)
        self._last_short = (None, 0)  # (x, its contacts short of the bearing set back)
        self._last_built = (None, None, None, None)  # (x, a, bevels, elements) of measure

    def __getstate__(self) -> dict:
        """Pickled (to a Dask worker) without the solids :meth:`measure` last built."""
        state = self.__dict__.copy()
        state["_last_built"] = (None, None, None, None)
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

    def measure_vertices(self, x: np.ndarray) -> tuple[VertexMetrics, tuple]:
        """The metrics of ``x (n, 3)`` that no bevel changes (surface deviation,
        planarity, the faces' orientation and area), before any solid is built,
        and ``(distances, centroid feet, normals)`` for :meth:`measure`."""
        mesh = self.mesh.with_vertices(x)
        self.design.restore_warm_starts({})  # the measure of x alone, whatever came before
        d = np.zeros(mesh.n_vertices)
        T = self._surface_vertices
        d[T] = np.linalg.norm(x[T] - self.design.foot_points(x[T], T), axis=1)
        cen = x[mesh.faces].mean(axis=1)
        foot, uv = self.design.surface.closest_points(cen)
        normals = self.design.surface.normals(uv)
        vm = measure_vertices(
            mesh, d, normals, self.ref_area, self.params.tolerances, self.ref_turns
        )
        return vm, (d, foot, normals)

    def measure(
        self,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        chord: bool = False,
        vertex_part: tuple | None = None,
    ) -> tuple[Metrics, MoldSet]:
        """Metrics of a candidate result, on its solids (NumPy distances to the design
        surface; the final figures are re-measured on the OCCT surface).  The chord
        deviation has no tolerance and is only computed with ``chord``;
        ``vertex_part``: the second value of :meth:`measure_vertices` for this ``x``."""
        mesh = self.mesh.with_vertices(x)
        ms = build_molds(mesh, x, a, slot_bevels, self.params.thickness_m, self.mode)
        # copies: an array changed in place since is not what these solids are of
        self._last_built = (x.copy(), a, slot_bevels.copy(), ms.elements.vertices)
        d, foot, normals = self.measure_vertices(x)[1] if vertex_part is None else vertex_part
        cen = x[mesh.faces].mean(axis=1)
        if chord:
            e = mesh.edges
            mid = 0.5 * (x[e[:, 0]] + x[e[:, 1]])
            chord_d = np.r_[self.design.surface_distances(mid), np.linalg.norm(cen - foot, axis=1)]
        else:
            chord_d = np.full(1, np.nan)
        m = measure(
            mesh,
            ms.elements.vertices,
            a,
            ms.molds,
            d,
            chord_d,
            normals,
            self.ref_area,
            self.params.tolerances,
            self.params.thickness_m,
            outline_only=self.mode is BevelMode.EXACT,
            reference_turns=self.ref_turns,
        )
        return m, ms

    def measure_unfolded(
        self,
        prob: CongruenceProblem,
        x: np.ndarray,
        a: Assignment,
        slot_bevels: np.ndarray,
        vertex_part: tuple | None = None,
    ) -> tuple[Metrics, np.ndarray]:
        """Metrics of ``x`` with ``slot_bevels``, and the bevels to keep.

        Optimized bevels can drift along the null space of the facing sums (+d, -d
        along chains of contacts) and fold small elements; then the minimax bevels
        nearest the bisectors (same facing, fold-guarded) replace them if they fold
        fewer solids.  ``vertex_part``: as for :meth:`measure`.
        """
        metrics, _ = self.measure(x, a, slot_bevels, vertex_part=vertex_part)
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
        vertex_part: tuple | None = None,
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
        m_lp, _ = self.measure(x, a, b_lp, vertex_part=vertex_part)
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
        vertex_part: tuple | None = None,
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
        m, _ = self.measure(x, a, b, vertex_part=vertex_part)
        return m, b

    def elements(self, x: np.ndarray, a: Assignment, slot_bevels: np.ndarray) -> np.ndarray:
        """``(N, 8, 3)``: the element solids' corners of ``x`` with ``slot_bevels``; those
        :meth:`measure` last built when it was given these arrays (an attempt's
        node and bearing tests after its measure: 0.2 s at c2-12288)."""
        bx, ba, bb, V = self._last_built
        if ba is a and np.array_equal(bx, x) and np.array_equal(bb, slot_bevels):
            return V
        mesh = self.mesh.with_vertices(x)
        ms = build_molds(mesh, x, a, slot_bevels, self.params.thickness_m, self.mode)
        return ms.elements.vertices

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
        keys = list(map(tuple, pairs[near].tolist()))
        ask = sorted({rows[p] for p in keys if p in rows and rows[p] not in known})
        if ask:
            d0 = depths_most_trimmed(V0, pairs0, cuts0, a0.corner_slot(), a0.labels, a0.k, ask)
            known.update(zip(ask, d0, strict=True))
        before = np.array([known[rows[p]] if p in rows else -np.inf for p in keys])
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
        (:func:`fabshell.elements.joints.bearing_set_back`, the first round of the
        package's setbacks): the search's measure has no setbacks, and c2-3072's
        package after 1,000 local attempts, set back up to 2.7 mm, bore on 0.483
        of a face where the search had measured 0.505, so its k and the eight
        states before it failed ``joints_bearing``.  Relative to ``st`` as
        :meth:`untrimmable` is; whole shell, because a setback is shared by every
        member of a mold (0.14 s at c2-3072).  ``V``: :meth:`elements` of ``x``."""
        from ..elements.joints import bearing_set_back, contact_joints
        from ..elements.metrics import contacts

        tol = self.params.tolerances.bearing_min
        if tol is None:
            return 0
        pairs = contacts(self.mesh)

        def short(x, a, slot_bevels, V):
            V = self.elements(x, a, slot_bevels) if V is None else V
            J = contact_joints(V, pairs, bodies=False)
            b = bearing_set_back(
                self.mesh.with_vertices(x),
                x,
                a,
                slot_bevels,
                self.params.thickness_m,
                self.mode,
                self.params.joint_mm * 1e-3,
                J,
            )
            return int(np.count_nonzero(b < tol))

        key = _key(st)
        if self._bearings_of[0] != key:
            a0 = self.assignment(st.orbit_label, st.orbit_perm)
            self._bearings_of = (key, short(st.x, a0, st.slot_bevels, None))
        n = short(x, a, slot_bevels, V)
        self._last_short = (x, n)
        return max(0, n - self._bearings_of[1])

    def carry(self, new: SearchState) -> None:
        """The attempt just measured is kept as ``new``: what :meth:`untrimmable` and
        :meth:`short_bearings` computed of its vertices is what they start from when
        an attempt starts from ``new`` (the same vertices, sets and bevels), so the
        next attempt does not build and measure them again."""
        key = _key(new)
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
    node pairs, cuts and assignment, each pair's row by its two elements, and the
    depths most trimmed ``known`` so far (row -> m)."""
    rows = {p: i for i, p in enumerate(map(tuple, pairs.tolist()))}
    return V, pairs, cuts, a, rows, known
