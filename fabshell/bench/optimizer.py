"""``fabshell bench optimizer``: least squares against nlopt's algorithms on
one merge step, and the polish, the tables in ``docs/optimizer.md``.

``optimizer_one`` is ~100 lines: one experiment's set-up, its methods and
their rows, in order.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from .common import child, machine, publish

OPTIMIZER_ALGORITHMS = ["LD_MMA", "LD_CCSAQ", "LD_SLSQP"]


def optimizer_one(name: str = "c2-768", merge_fraction: str = "0.05", seconds: str = "60") -> dict:
    """The nlopt algorithms against fabshell's least squares on one merge step of ``name``.

    A. Feasibility: merge the nearest disjoint pairs of symmetry-orbit sets
       (k: N/g -> (1 - merge_fraction) N/g), then from the planarized mesh
       reach every tolerance with (i) fabshell's least squares (LM), (ii)
       each nlopt algorithm alone on F_t under the aggregated constraints.
    B. Polish: from the LM answer, each nlopt algorithm lowers F_t under the
       constraints (150 evaluations, as ``fabshell run`` does).
    Every outcome is re-measured by :func:`fabshell.elements.metrics.measure` (the
    search's ``measure``), not by the optimizer's own bookkeeping.
    """
    from dataclasses import replace

    from ..io.inputs import load_case
    from ..optim import optimize
    from ..optim.nlopt_phase import nlopt_phase
    from ..params import RunParameters
    from ..pipeline import run_formfind
    from ..search import MergeSearch
    from ..shape.surface import build_design_surface
    from ..shape.symmetry import detect_symmetry, symmetrize

    params = RunParameters()
    stage = run_formfind(load_case(name))
    sym = detect_symmetry(stage.planar.mesh)
    planar = symmetrize(stage.planar.mesh, sym)
    design = build_design_surface(planar)
    search = MergeSearch(planar, design, sym, params)
    st0 = search.initial_state()
    n_merge = max(1, int(float(merge_fraction) * st0.k))
    pairs, used = [], set()
    for c in search.candidates(st0, set()):
        sa, sb = int(st0.orbit_label[c.orbit_a]), int(st0.orbit_label[c.orbit_b])
        if sa in used or sb in used:
            continue
        pairs.append(c)
        used |= {sa, sb}
        if len(pairs) == n_merge:
            break
    lab, perm = search.merged_state(st0, pairs)
    a = search.evaluator.assignment(lab, perm)
    budget = float(seconds)

    def problem(**kw):
        p = search.problem(a, st0, lab)
        p.opt = replace(search.opt, max_seconds=budget, **kw)
        return p

    def outcome(p, z, evals, secs, status):
        m, _ = search.evaluator.measure(p.vertices(z), a, p.slot_bevels(z))
        return {
            "feasible_internal": bool(p.feasible(z)),
            "worst_scaled": float(max(p.worst(z).values())),
            "F_t": float(p.objective(z)),
            "feasible_measured": bool(m.feasible),
            "failing": m.failing(),
            "congruence_mm": m.congruence_error_mm.value,
            "evaluations": int(evals),
            "seconds": secs,
            "status": status,
        }

    p = problem(algorithm="none")
    z0 = p.initial_z()
    rows_a = []
    t = time.perf_counter()
    res = optimize(p, z0)
    lm_row = outcome(p, res.z, res.lm_iterations, time.perf_counter() - t, res.status)
    rows_a.append({"method": "least squares (fabshell)", **lm_row})
    z_lm = res.z
    for alg in OPTIMIZER_ALGORITHMS:
        p = problem(algorithm=alg, polish=False, max_evaluations=1000)
        t = time.perf_counter()
        z, n, status = nlopt_phase(p, z0, 0.0)
        rows_a.append(
            {"method": f"nlopt {alg} alone", **outcome(p, z, n, time.perf_counter() - t, status)}
        )
    rows_b = []
    for alg in OPTIMIZER_ALGORITHMS:
        p = problem(algorithm=alg, polish=True, max_evaluations=150)
        f0 = float(p.objective(z_lm))
        t = time.perf_counter()
        z, n, status = nlopt_phase(p, z_lm, 0.0)
        rows_b.append(
            {
                "method": f"nlopt {alg} polish",
                "F_t_before": f0,
                **outcome(p, z, n, time.perf_counter() - t, status),
            }
        )
    return {
        "case": name,
        "N": planar.n_faces,
        "k_from": st0.k,
        "k_to": a.k,
        "n_variables": int(p.nz),
        "n_constraints": len(p.constraint_names()),
        "feasibility": rows_a,
        "polish": rows_b,
        "budget_s": budget,
    }


def bench_optimizer(cases=None, md: str | None = None, quiet: bool = False) -> int:
    name = (cases or ["c2-768"])[0]
    if not quiet:
        print(f"bench optimizer {name} ...", file=sys.stderr, flush=True)
    r = child("optimizer-one", name)
    Path("bench/out").mkdir(parents=True, exist_ok=True)
    Path("bench/out/optimizer.json").write_text(json.dumps(r, indent=1))
    lines = [
        f"Measured by `fabshell bench optimizer` on {time.strftime('%Y-%m-%d')}; machine: "
        f"{machine()}.",
        "",
        f"Case {r['case']} (N = {r['N']}): one merge step from the {r['k_from']} symmetry-orbit "
        f"sets to k = {r['k_to']} (the nearest disjoint pairs), default tolerances, mold bevels; "
        f"{r['n_variables']} variables, {r['n_constraints']} aggregated constraints; time budget "
        f"{r['budget_s']:.0f} s per method. 'measured' = every tolerance met when the result is "
        "re-measured from its element vertices (`metrics.measure`).",
        "",
        "### A. Reaching every tolerance from the planarized mesh",
        "",
        "| method | feasible (measured) | worst scaled violation | F_t | iterations / evaluations "
        "| seconds | failing | stop |",
        "|---|---|---:|---:|---:|---:|---|---|",
    ]
    for row in r["feasibility"]:
        lines.append(
            f"| {row['method']} | {'yes' if row['feasible_measured'] else 'no'} | "
            f"{row['worst_scaled']:.3f} | {row['F_t']:.4g} | {row['evaluations']} | "
            f"{row['seconds']:.1f} | {', '.join(row['failing']) or '-'} | {row['status']} |"
        )
    lines += [
        "",
        "### B. Polishing F_t from the least-squares answer (150 evaluations)",
        "",
        "| method | F_t before | F_t after | still feasible (measured) | worst scaled | "
        "evaluations | seconds | stop |",
        "|---|---:|---:|---|---:|---:|---:|---|",
    ]
    for row in r["polish"]:
        lines.append(
            f"| {row['method']} | {row['F_t_before']:.4g} | {row['F_t']:.4g} | "
            f"{'yes' if row['feasible_measured'] else 'no'} | {row['worst_scaled']:.3f} | "
            f"{row['evaluations']} | {row['seconds']:.1f} | {row['status']} |"
        )
    return publish(lines, md, "docs/optimizer.md", "optimizer")
