"""The stage order, and nothing else: input -> form finding -> planarization -> ...

Each stage lives in its own module and takes and returns plain data; this
module chains them, times them and collects what the reports need.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .core.geometry import diagonal_distance
from .core.mesh import QuadMesh
from .core.progress import call
from .elements.figures import vertex_gap_ratios
from .elements.metrics import MIN_EDGE_RATIO
from .errors import FormError, InputError, format_ids
from .io.inputs import ShellInput
from .shape.fairing import FairingResult, fair
from .shape.formcheck import FormKept, folded_in_plan, form_kept
from .shape.formfind import FormFindOptions, FormFindResult, form_find, form_find_levels
from .shape.planarize import PlanarizeResult, planarize

if TYPE_CHECKING:  # types only: these modules load when a run needs them
    from .elements.joints import Joints
    from .elements.metrics import Metrics
    from .elements.molds import MoldSet
    from .params import RunParameters
    from .search import SearchResult
    from .shape.surface import DesignSurface
    from .shape.symmetry import Symmetry

# The final polish: nlopt's MMA on what the fabricator pays for, the widest joint
# (the largest facing residual, OptimizeOptions.objective), under every tolerance
# as a constraint, from the search's answer, at most this many evaluations; kept
# only when it still meets every tolerance and its measured widest joint is
# narrower.  0: not run.  Measured (docs/optimizer.md, 2026-12-18): MMA, CCSAQ and
# SLSQP on it narrowed no joint of c2-48, c2-192 or c1-384 (c2-192 1.574 ->
# 1.626-1.632 mm, c1-384 9.28 -> 10.70 mm), and MMA on F_t widened c2-48's from
# 0.051 to 0.279 mm; the minimax bevels are what narrows the joints.
POLISH_ALGORITHM = "LD_MMA"
POLISH_EVALUATIONS = 0
POLISH_OBJECTIVE = "widest_joint"


@dataclass(frozen=True)
class FormFindStage:
    """Relaxed and planarized meshes with their figures."""

    shell: ShellInput
    options: FormFindOptions
    relaxed: FormFindResult
    planar: PlanarizeResult

    @property
    def mesh(self) -> QuadMesh:
        return self.planar.mesh

    def summary(self) -> dict:
        relaxed = self.relaxed.mesh
        planar = self.planar.mesh
        return {
            "schema": "fabshell.shape.formfind/1",
            "name": self.shell.name,
            "source": self.shell.source,
            "parameters": {
                "solver": self.options.solver.value,
                "rise_m": self.options.rise_m,
                "stiffness": self.options.stiffness,
                "rest_length_factor": self.options.rest_length_factor,
                "dr_eps": self.options.dr_eps,
                "tol_residual": self.options.tol_residual,
            },
            "n_faces": relaxed.n_faces,
            "n_vertices": relaxed.n_vertices,
            "tags": relaxed.tag_counts(),
            "mean_edge_length_m": relaxed.mean_edge_length(),
            "mean_edge_length_planar_m": planar.mean_edge_length(),
            "span_m": relaxed.span(),
            "rise_m": self.relaxed.rise_m,
            "load_scale": self.relaxed.load_scale,
            "formfind": {
                "solver": self.relaxed.solver,
                "converged": self.relaxed.converged,
                "iterations": self.relaxed.iterations,
                "residual": self.relaxed.residual,
            },
            "relaxed_max_planarity_mm": float(
                np.max(np.abs(diagonal_distance(relaxed.face_points()))) * 1e3
            ),
            "planarization": self.planar.to_dict(),
            "max_planarity_mm": self.planar.max_planarity_m * 1e3,
            "timings_s": {"formfind": self.relaxed.seconds, "planarize": self.planar.seconds},
        }


def run_formfind(
    shell: ShellInput, options: FormFindOptions | None = None, progress=None
) -> FormFindStage:
    """Form-find and planarize ``shell`` (SPEC sections 3-4).

    Refuses (:class:`InputError`) before any work when planar quads cannot
    stand on the shell's supports without lying flat
    (:func:`~fabshell.shape.formcheck.forced_to_ground`).
    """
    from .shape.formcheck import forced_to_ground

    forced = forced_to_ground(shell.mesh)
    if forced.any:
        raise InputError(forced.message(shell.mesh))
    if options is None:
        options = FormFindOptions(rise_m=shell.rise_m)
    t = time.perf_counter()
    call(progress, f"form finding {shell.mesh.n_faces} faces ({options.solver.value})")
    if shell.base is not None and shell.levels > 0:
        relaxed = form_find_levels(shell.base, shell.levels, options, progress)
    else:
        relaxed = form_find(shell.mesh, options, progress=progress)
    call(progress, f"form finding done in {time.perf_counter() - t:.2f} s")
    planar = planarize(relaxed.mesh, progress=progress)
    return FormFindStage(shell, options, relaxed, planar)


@dataclass(frozen=True)
class RunResult:
    """Everything ``fabshell run`` computed; the package writer and the reports read it.

    ``planar`` is the planarized (and, if its faces needed it, faired: ``fairing``)
    mesh made exactly symmetric; ``optimized``
    the final mesh; ``metrics`` measured on the final solids with distances
    taken on the OCCT surface; ``surface_fit_occ_m`` the fit's largest
    deviation measured on the OCCT surface; ``form_kept`` the planar
    (symmetrized) shell the search starts from against the form-found one
    (SPEC section 7; the run refuses one that fails), ``form_kept_final``
    the optimized shell against it (its rise and lowest vertex count; its
    vertices slide along the design surface, so its moves are reported only).
    """

    shell: ShellInput
    params: RunParameters
    stage: FormFindStage | None
    planar: QuadMesh
    symmetry: Symmetry
    design: DesignSurface
    search: SearchResult
    optimized: QuadMesh
    molds: MoldSet
    metrics: Metrics
    polish: dict
    surface_fit_occ_m: float
    timings_s: dict
    fairing: FairingResult | None = None
    form_kept: FormKept | None = None
    form_kept_final: FormKept | None = None
    joints: Joints | None = None  # per contact of ``metrics.contacts(optimized)``
    slot_setbacks_m: np.ndarray | None = None  # (k, 4) each mold edge's setback (joints)


def run_shell(
    shell: ShellInput,
    params=None,
    formfind_options: FormFindOptions | None = None,
    progress=None,
    formfound: bool = False,
    start=None,
    search_hook=None,
    resume=None,
) -> RunResult:
    """The whole pipeline of SPEC section 1 for one shell, stage by stage.

    ``formfound``: the input mesh is already form-found (3D); start at
    planarization.  ``start``: a :class:`~fabshell.search.WarmStart` (e.g. the
    package of a run at stricter tolerances) the k search starts from when it
    meets these tolerances.  ``search_hook``: called with the
    :class:`~fabshell.search.MergeSearch` before it runs (the polish benchmark
    polishes its answer again, :mod:`fabshell.bench.polish`).  ``resume``: the
    :class:`~fabshell.search.journal.Journal` of an earlier run of this shell
    (``--resume``): its search goes on from where that one stopped.
    """
    from .cad.occ import OCCDesign
    from .params import RunParameters
    from .search import MergeSearch
    from .shape.surface import build_design_surface
    from .shape.symmetry import detect_symmetry, symmetrize

    params = params or RunParameters()
    formfound = formfound or bool(shell.source.get("formfound"))
    timings: dict[str, float] = {}
    stage, relaxed, planar = _planar_shell(shell, formfind_options, progress, formfound, timings)
    planar, fairing, kept_planar = _hold_form(shell, relaxed, planar, params, progress, timings)
    _check_start(start, fairing, params)
    below_ok = params.allow_below_ground or shell.below_ground_allowed
    t = time.perf_counter()
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    kept_planar = form_kept(relaxed, planar, params.tol_form_kept, below_ok)
    timings["symmetry"] = time.perf_counter() - t
    call(progress, f"symmetry: g = {sym.g}, {sym.n_orbits} orbits")
    t = time.perf_counter()
    design = build_design_surface(planar)
    occ = OCCDesign(design)
    fit_occ = float(np.max(occ.vertex_distances(planar.vertices)))
    timings["design_surface"] = time.perf_counter() - t
    t = time.perf_counter()
    search = MergeSearch(planar, design, sym, params, progress=progress)
    if search_hook is not None:  # a benchmark's look at the search before the polish
        search_hook(search)
    result = search.run(start=start, resume=resume)
    timings["search"] = time.perf_counter() - t
    call(progress, f"k search: k = {result.k} ({result.established[:60]}...)")
    t = time.perf_counter()
    x, bevels, polish = _polish(search, result, params, progress)
    timings["polish"] = time.perf_counter() - t
    t = time.perf_counter()
    final = _final_measure(
        planar, x, result.assignment, bevels, params, search, design, occ, progress
    )
    if result.feasible and not _package_meets(final, params):
        result, polish, final = _step_back(
            search, result, polish, final, planar, params, design, occ, progress
        )
    optimized, ms, metrics, joints, setbacks = final
    timings["measure"] = time.perf_counter() - t
    if not result.feasible and _package_meets(final, params):
        # The search measures its solids before the final bevels and the joints'
        # setbacks; those can tip a marginal tolerance (c2-3072's bearing) to a pass.
        # Say so rather than report "no k met every tolerance" beside a feasible package.
        result = replace(
            result,
            established=f"the package at k = {result.k} meets every tolerance, measured on its "
            "final solids (after the final bevels and the joints' setbacks); the search, which "
            f"measures its solids before them, found no k that did: {result.established}",
        )
    kept = form_kept(relaxed, optimized, params.tol_form_kept, below_ok)
    return RunResult(
        shell=shell,
        params=params,
        stage=stage,
        planar=planar,
        symmetry=sym,
        design=design,
        search=result,
        optimized=optimized,
        molds=ms,
        metrics=metrics,
        polish=polish,
        surface_fit_occ_m=fit_occ,
        timings_s=timings,
        fairing=fairing,
        form_kept=kept_planar,
        form_kept_final=kept,
        joints=joints,
        slot_setbacks_m=setbacks,
    )


def _planar_shell(shell, formfind_options, progress, formfound: bool, timings: dict):
    """Form finding and planarization (or planarization only of a form-found mesh):
    ``(FormFindStage, relaxed mesh, planar mesh)``."""
    if formfound:
        planar_res = planarize(shell.mesh, progress=progress)
        timings["planarize"] = planar_res.seconds
        stage = FormFindStage(shell, formfind_options or FormFindOptions(), None, planar_res)
        return stage, shell.mesh, planar_res.mesh
    stage = run_formfind(shell, formfind_options, progress)
    timings["formfind"] = stage.relaxed.seconds
    timings["planarize"] = stage.planar.seconds
    return stage, stage.relaxed.mesh, stage.planar.mesh


def _hold_form(shell, relaxed: QuadMesh, planar: QuadMesh, params, progress, timings: dict):
    """The planar shell held to the form found (SPEC section 7), faired where its faces
    tilt: ``(planar mesh, FairingResult, FormKept)``.  Raises :class:`FormError`
    for faces turned over in plan or made triangles, and for a form not kept."""
    if "case" in shell.source:  # a built-in case: its supports are not the user's to change
        remedy = "try another --level (a built-in case keeps its own supports)"
    elif shell.source.get("released_supports"):
        remedy = (
            "release more of each corner (--release-corners with more edges), support fewer "
            "sides, or try another --level"
        )
    else:
        remedy = (
            "release the corners (--release-corners), support fewer sides, or try another --level"
        )
    folded = folded_in_plan(relaxed, planar)
    if folded.size:
        raise FormError(
            f"planarization turned faces {format_ids(folded)} over in plan (seen from above they "
            "face the other way), so the planar shell is no longer a height field over its plan. "
            f"Planar quads cannot follow this form on these supports: {remedy}"
        )

    def refuse_degenerate(shell: QuadMesh, stage_name: str) -> None:
        short = np.flatnonzero(vertex_gap_ratios(shell.face_points()) < MIN_EDGE_RATIO)
        if short.size:
            raise FormError(
                f"{stage_name} left faces {format_ids(short)} with nearly coincident vertices "
                f"(an edge or diagonal under {MIN_EDGE_RATIO:.0%} of the face's longest edge: "
                f"a triangle, not a quad). Planar quads cannot follow this form on these supports: "
                f"{remedy}"
            )

    refuse_degenerate(planar, "planarization")
    fairing = fair(relaxed, planar, enabled=params.fairing, progress=progress)
    planar = fairing.mesh
    if fairing.applied:
        refuse_degenerate(planar, "planarization and fairing")
    timings["fairing"] = fairing.seconds
    below_ok = params.allow_below_ground or shell.below_ground_allowed
    kept_planar = form_kept(relaxed, planar, params.tol_form_kept, below_ok)
    if not kept_planar.passed:
        stage_name = "planarization and fairing" if fairing.applied else "planarization"
        raise FormError(kept_planar.message(stage_name, remedy))
    call(
        progress,
        f"form kept: rise {kept_planar.rise_kept:.0%}, largest vertex move "
        f"{kept_planar.max_move_m:.3g} m",
    )
    return planar, fairing, kept_planar


def _check_start(start, fairing: FairingResult, params) -> None:
    """A warm start must lie on this run's shell: faired or not as this run is."""
    if start is not None and start.faired is not None and start.faired != fairing.applied:
        # its vertices lie on another shell than this run's
        if start.faired:
            why = "the faired shell and this run keeps the shell as form-found"
            why += "" if params.fairing else " (fairing = false)"
        else:
            why = "the shell as form-found and this run fairs it"
        raise InputError(f"cannot start the search from {start.source}: it was made on {why}")


def _polish(
    search,
    result,
    params,
    progress,
    algorithm: str = POLISH_ALGORITHM,
    objective: str = POLISH_OBJECTIVE,
    evaluations: int = POLISH_EVALUATIONS,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """nlopt on the widest joint (:data:`POLISH_OBJECTIVE`) under the tolerance
    constraints from the search's answer, each point given its minimax bevels;
    kept when it meets the search's rule and its measured widest joint is
    narrower than the answer's: ``(vertices (n, 3), slot bevels (k, 4), what the
    polish did)``."""
    from .optim import minimax_bevels, optimize
    from .params import BevelMode

    st = result.state
    a = result.assignment
    prob = search.problem(a, st, st.orbit_label)
    prob.opt = replace(
        search.opt,
        algorithm=algorithm,
        objective=objective,
        polish=True,
        max_evaluations=evaluations,
        lsq_rounds=0,  # nlopt alone, from the search's answer (no least-squares step)
        give_up_schedule=(),
    )
    z0 = prob.initial_z()
    f0 = float(prob.objective(z0))
    x, bevels = st.x, st.slot_bevels

    def with_best_bevels(x, bevels):
        """The minimax bevels of ``x`` (largest facing deviation minimised) where they
        do no worse than ``bevels``: ``(bevels, their metrics, the LP's deviation)``."""
        m, _ = search.evaluator.measure(x, a, bevels)
        if search.mode is not BevelMode.MOLD:
            return bevels, m, None
        b_lp, dev = minimax_bevels(prob, x, params.thickness_m)
        if b_lp is not None and dev <= m.facing_deviation_rad.value:
            m_lp, _ = search.evaluator.measure(x, a, b_lp)
            if m_lp.feasible or not m.feasible:
                return b_lp, m_lp, dev
        return bevels, m, None

    # without the polish: the search's answer with its best bevels
    bevels, m_old, dev = with_best_bevels(x, bevels)
    polish = {
        "algorithm": prob.opt.algorithm,
        "objective": prob.opt.objective,
        "objective_before": f0,
        # measured on the solids (before the setbacks), as the search measures,
        # each with its best bevels
        "widest_joint_before_mm": m_old.joints_open_mm.value,
        "facing_before_rad": m_old.facing_deviation_rad.value,
    }
    if prob.opt.max_evaluations > 0:
        res = optimize(prob, z0, progress)
        m_new, b_new = search.evaluator.measure_unfolded(prob, res.vertices, a, res.bevels)
        if search.evaluator.keeps(m_new, res.worst):
            b_new, m_new, dev_new = with_best_bevels(res.vertices, b_new)
        # the rule of the search, and narrower joints than without it (what it is for)
        accepted = bool(
            search.evaluator.keeps(m_new, res.worst)
            and m_new.joints_open_mm.value < m_old.joints_open_mm.value
        )
        polish.update(
            objective_after=res.objective,
            widest_joint_after_mm=m_new.joints_open_mm.value,
            facing_after_rad=m_new.facing_deviation_rad.value,
            evaluations=res.nlopt_evaluations,
            accepted=accepted,
        )
        if accepted:
            x, bevels, dev = res.vertices, b_new, dev_new
    if dev is not None:
        polish["minimax_facing_rad"] = dev
    return x, bevels, polish


def _package_meets(final: tuple, params) -> bool:
    """Whether a :func:`_final_measure` result meets every tolerance, the elements'
    interpenetration included."""
    _, _, metrics, joints, _ = final
    overlap = joints is not None and joints.overlapping(params.tol_overlap_um * 1e-6)
    return bool(metrics.feasible and not overlap)


def _step_back(search, result, polish, final, planar, params, design, occ, progress):
    """The search's answer met every tolerance as the search measures (its joints'
    setbacks estimated, NumPy distances), its package does not (the setbacks
    built, OCCT distances; c2-768 at 5,500 attempts: widest joint 9.99 mm
    estimated, 10.07 mm built, tolerance 10).  First the answer's own bevels
    instead of the polish's minimax bevels (c2-3072 after 1,000 local attempts:
    bearing 0.498 with the minimax bevels, whose corner trims at the nodes cut it,
    0.508 with its own), then each earlier state the search kept, newest first
    (:attr:`~fabshell.search.SearchResult.earlier`), polished, then as kept.
    Returns ``(result, polish, final measure)``: the first that meets them all,
    else the answer's as it was."""
    missed = ", ".join(final[2].failing()) or "joints_overlap"
    for st in (result.state, *result.earlier):
        a = search.evaluator.assignment(st.orbit_label, st.orbit_perm)
        if st is result.state:
            back, tries = result, []
        else:
            metrics, ms = search.evaluator.measure(st.x, a, st.slot_bevels, chord=True)
            back = replace(result, state=st, assignment=a, molds=ms, metrics=metrics)
            tries = [_polish(search, back, params, progress)]
        unpolished = {"kept": False, "package_missed": missed}
        if not tries or not (
            np.array_equal(tries[0][0], st.x) and np.array_equal(tries[0][1], st.slot_bevels)
        ):
            tries.append(
                (st.x, st.slot_bevels, {**(tries[0][2] if tries else polish), **unpolished})
            )
        for x, bevels, polish_back in tries:
            measured = _final_measure(
                planar, x, a, bevels, params, search, design, occ, progress, failed_occt=False
            )
            if not _package_meets(measured, params):
                continue
            if st is result.state:
                call(progress, f"k search: k = {st.k} misses {missed} polished; meets it as kept")
                est = (
                    f"k = {st.k}: with the polish's bevels its package misses {missed} "
                    "measured on its final solids; with the bevels the search kept it meets "
                    f"every tolerance. The search: {result.established}"
                )
                return replace(result, established=est), polish_back, measured
            call(progress, f"k search: k = {result.k} misses {missed} on its package; k = {st.k}")
            est = (
                f"k = {st.k}, stepped back from the search's k = {result.k}: the package of "
                f"k = {result.k} misses {missed} measured on its final solids (after the "
                "joints' setbacks, which the search estimates), the package of k = "
                f"{st.k}, the last set of molds the search kept before it, meets every "
                f"tolerance. The search: {result.established}"
            )
            extra = result.extra | {"stepped_back_from": {"k": result.k, "missed": missed}}
            return replace(back, established=est, extra=extra), polish_back, measured
    return result, polish, final


def _final_measure(
    planar: QuadMesh, x, a, bevels, params, search, design, occ, progress=None, failed_occt=True
):
    """The final figures: solids from NumPy with their side faces set back for the
    joints (:func:`~fabshell.elements.joints.set_back`), distances on the OCCT
    surface and curves: ``(optimized mesh, MoldSet, Metrics, Joints, slot
    setbacks (k, 4) m)``.  ``failed_occt=False``: OCCT builds the solids only when
    every other figure passes (a state stepped back to, kept only if it meets them
    all: 3 ms an element, 2.5 minutes at 49,152 faces)."""
    from .cad.export import rejected_solids
    from .elements.joints import contact_joints, set_back
    from .elements.metrics import contacts, measure, vertex_pairs
    from .elements.trims import node_trims, overlap_cuts
    from .params import BevelMode

    optimized = planar.with_vertices(x)
    setbacks, ms, joints = set_back(
        optimized, x, a, bevels, params.thickness_m, search.mode, params.joint_mm * 1e-3
    )
    call(
        progress,
        f"joints: {params.joint_mm:g} mm nominal, mold edges set back "
        f"{setbacks.min() * 1e3:.2f}-{setbacks.max() * 1e3:.2f} mm",
    )
    # elements meeting at a node only, and neighbours at a dart's reflex corner: their
    # corners trimmed where they would cross
    V = ms.elements.vertices
    corner_pairs = vertex_pairs(optimized)
    contact_pairs = contacts(optimized)
    pairs, cuts = overlap_cuts(V, corner_pairs, contact_pairs)
    slot_trims = node_trims(
        V, pairs, cuts, a.corner_slot(), a.labels, a.k, params.tol_overlap_um * 1e-6
    )
    ms = replace(ms, corner_trims_m=slot_trims)
    trims = ms.element_trims()
    joints = contact_joints(V, contact_pairs, corner_pairs, trims_m=trims)
    if slot_trims.any():
        call(
            progress,
            f"nodes: {np.count_nonzero(slot_trims)} mold corners trimmed, up to "
            f"{slot_trims.max() * 1e3:.1f} mm",
        )
    d = occ.vertex_distances(x)
    e = optimized.edges
    cen = x[optimized.faces].mean(axis=1)
    pts = np.vstack([0.5 * (x[e[:, 0]] + x[e[:, 1]]), cen])
    chord = occ.surface_distances(pts)
    _, uv = design.surface.closest_points(cen)
    metrics = measure(
        optimized,
        ms.elements.vertices,
        a,
        ms.molds,
        d,
        chord,
        design.surface.normals(uv),
        search.ref_area,
        params.tolerances,
        params.thickness_m,
        outline_only=search.mode is BevelMode.EXACT,
        joints_built_m=params.joint_mm * 1e-3,
        reference_turns=search.evaluator.ref_turns,
        trims_m=trims,
    )
    # the NumPy checks are meant to accept only solids OCCT builds; where they and
    # OCCT disagree the package is not feasible (and the pipeline steps back),
    # rather than the export stopping on it
    rejected = (
        rejected_solids(ms.elements.vertices, trims) if failed_occt or metrics.feasible else []
    )
    if rejected:
        call(progress, f"OCCT rejects {len(rejected)} element solids: {rejected[0][1]}")
        metrics = replace(metrics, occt_rejected=len(rejected))
    return optimized, ms, metrics, joints, setbacks
