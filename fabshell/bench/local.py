"""``fabshell bench local``: merges optimized over the region they touch against the
whole shell (issue 29), the tables in ``docs/search.md`` and ``docs/benchmarks.md``.

A. From the state a search reaches with a fixed attempt budget (one worker: the
   same state on any machine), the first candidates of its 2-nearest final
   pass, each tried alone two ways: over the whole shell (the default) and over
   the region it touches (``local_merges``); and the local problem solved by
   nlopt's CCSAQ and SLSQP alone (the tolerances as constraints) against the
   least squares.  Every outcome is
   decided by the search's measure of the solids.
B. Whole searches with the same attempt budget with and without
   ``local_merges``: the k reached and the time.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .common import child, machine, publish

# (case, attempts to the state of part A, candidates tried, of them with nlopt, attempts of B)
LOCAL_CASES = {
    "c2-768": (300, 120, 20, 1500),
    "c2-3072": (400, 40, 12, 1000),
}


def _search(name: str, **params):
    from ..io.inputs import load_case
    from ..params import RunParameters
    from ..pipeline import run_formfind
    from ..search import MergeSearch
    from ..shape.surface import build_design_surface
    from ..shape.symmetry import detect_symmetry, symmetrize

    stage = run_formfind(load_case(name))
    sym = detect_symmetry(stage.planar.mesh)
    planar = symmetrize(stage.planar.mesh, sym)
    p = RunParameters.from_dict({"max_seconds": 36000.0, "workers": 1, **params}, "bench local")
    return MergeSearch(planar, build_design_surface(planar), sym, p)


def _nlopt_local(search, st, c, algorithm: str) -> dict:
    """The local problem of merge ``c`` from ``st`` solved by nlopt ``algorithm``
    alone from the start (at most 300 evaluations or 20 s), then measured."""
    from ..optim.nlopt_phase import nlopt_phase
    from ..search import ShellEvaluator

    lab, perm = search.merged_state(st, [c])
    a = search.evaluator.assignment(lab, perm)
    prob = search.problem(a, st, lab, {int(lab[c.orbit_a])})
    prob.opt = replace(
        search.opt, algorithm=algorithm, polish=False, max_evaluations=300, max_seconds=20.0
    )
    search.fresh_projection_starts()
    t = time.perf_counter()
    z, n, status = nlopt_phase(prob, prob.initial_z(), 0.0)
    x, bevels = prob.vertices(z), prob.slot_bevels(z)
    try:
        m, _ = search.evaluator.measure_unfolded(prob, x, a, bevels)
        kept = ShellEvaluator.keeps(m, prob.worst(z))
    except np.linalg.LinAlgError:
        kept = False
    return {"kept": bool(kept), "s": time.perf_counter() - t, "evaluations": n, "status": status}


def local_one(name: str) -> dict:
    """Part A and B of the module docstring for one case (a child process)."""
    to_state, n_cand, n_nlopt, budget = LOCAL_CASES[name]
    s = _search(name, max_attempts=to_state)
    st = s.run().state
    s.evaluator.local = False
    cands = s.candidates(st, set(), 2)[:n_cand]
    rows = []
    for i, c in enumerate(cands):
        row = {}
        for label, local in (("whole", False), ("local", True)):
            s.evaluator.local = local
            t = time.perf_counter()
            n0 = len(s.records)
            new, _, (prob, res, _) = s.attempt(st, [c], "bench", give_up=True)
            row[label] = {
                "kept": new is not None,
                "s": time.perf_counter() - t,
                "variables": int(prob.nz),
                "given_up": bool(res.gave_up),
                "note": s.records[n0].note,
            }
        if i < n_nlopt:
            s.evaluator.local = True
            for alg in ("LD_CCSAQ", "LD_SLSQP"):
                row[alg] = _nlopt_local(s, st, c, alg)
        rows.append(row)
    s.evaluator.local = False
    searches = {}
    from ..api import run

    for label, local in (("whole", False), ("local_merges", True)):
        out = run(name, max_attempts=budget, workers=1, max_seconds=36000.0, local_merges=local)
        r = out.search
        searches[label] = {
            "k": r.k,
            "seconds": out.timings_s["search"],
            "attempts": r.extra["final_pass"]["attempts"],
            "package_feasible": bool(out.metrics.feasible),
            "package_failing": out.metrics.failing(),
            "stepped_back_from": (r.extra.get("stepped_back_from") or {}).get("k"),
            "kept": sum(rec.feasible for rec in r.records[1:]),
            "whole_stage_kept": sum(
                rec.feasible and "whole shell" in rec.note for rec in r.records
            ),
            "refused_at_nodes": sum("no corner trim parts" in rec.note for rec in r.records),
            "refused_bearing": sum("short once set back" in rec.note for rec in r.records),
            "unpolished": out.polish.get("kept") is False,
            "established": r.established.startswith("k_min ="),
        }
    return {
        "case": name,
        "N": int(s.mesh.n_faces),
        "k_state": int(st.k),
        "to_state": to_state,
        "rows": rows,
        "searches": searches,
        "budget": budget,
    }


def _summary(r: dict) -> list[str]:
    rows = r["rows"]
    W = np.array([x["whole"]["kept"] for x in rows])
    L = np.array([x["local"]["kept"] for x in rows])
    gave = np.array([x["local"]["given_up"] for x in rows])
    tw = np.array([x["whole"]["s"] for x in rows])
    tl = np.array([x["local"]["s"] for x in rows])

    def mean(t, sel):
        return f"{t[sel].mean():.3f}" if sel.any() else "-"

    nv_w = int(np.median([x["whole"]["variables"] for x in rows]))
    nv_l = int(np.median([x["local"]["variables"] for x in rows]))
    out = [
        f"| {r['case']} (N = {r['N']}), k = {r['k_state']} after {r['to_state']} attempts | "
        f"{len(rows)} | whole shell ({nv_w} variables) | {W.sum()} | {mean(tw, ~W)} | "
        f"{mean(tw, W)} | {tw.sum():.1f} |",
        f"| | | local ({nv_l} variables, median) | {L.sum()} | {mean(tl, ~L)} | {mean(tl, L)} "
        f"| {tl.sum():.1f} |",
    ]
    agree = (
        f"{r['case']}: both kept {int((W & L).sum())}, only the whole shell "
        f"{int((W & ~L).sum())}, only the local problem {int((L & ~W).sum())}, neither "
        f"{int((~W & ~L).sum())}; of the merges the whole shell kept, the local problem gave "
        f"up early on {int((W & gave).sum())}"
    )
    return out + [agree]


def bench_local(cases=None, md: str | None = None, quiet: bool = False) -> int:
    results = []
    for name in cases or list(LOCAL_CASES):
        if not quiet:
            print(f"bench local {name} ...", file=sys.stderr, flush=True)
        results.append(child("local-one", name))
        Path("bench/out").mkdir(parents=True, exist_ok=True)
        Path("bench/out/local.json").write_text(json.dumps(results, indent=1))
    lines = [
        f"Measured by `fabshell bench local` on {time.strftime('%Y-%m-%d')}; machine: "
        f"{machine()}; one process.",
        "",
        "### A. Single merges from one state: the whole shell against the region they touch",
        "",
        "Each of the first candidates of the state's 2-nearest final pass tried alone from "
        "that state; kept = every tolerance met on the measure of its solids.",
        "",
        "| state | merges | problem | kept | s per failing merge | s per kept merge | s in all |",
        "|---|---:|---|---:|---:|---:|---:|",
    ]
    notes = []
    for r in results:
        *table, agree = _summary(r)
        lines += table
        notes.append(agree)
    lines += ["", *[f"- {n}" for n in notes], ""]
    lines += [
        "### The local problem by nlopt alone (tolerances as constraints) against least squares",
        "",
        "| case | merges | least squares kept | s | CCSAQ kept | s | SLSQP kept | s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        sub = [x for x in r["rows"] if "LD_CCSAQ" in x]
        if not sub:
            continue
        cells = [r["case"], str(len(sub))]
        for key in ("local", "LD_CCSAQ", "LD_SLSQP"):
            cells += [
                str(sum(x[key]["kept"] for x in sub)),
                f"{np.mean([x[key]['s'] for x in sub]):.2f}",
            ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "### B. Whole searches with one attempt budget",
        "",
        "Each a whole run (`fabshell.run`: the search, the polish, the package measured on "
        "its set-back, trimmed solids, stepping back if it misses), one worker.",
        "",
        "| case | attempts | problem | k | search s | merges kept | of them in the whole-shell "
        "stage | refused at nodes | refused for the bearing set back | k_min established | "
        "package |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in results:
        for label, name in (("whole", "whole shell"), ("local_merges", "`local_merges`")):
            x = r["searches"][label]
            lines.append(
                f"| {r['case']} | {r['budget']} | {name} | {x['k']} | {x['seconds']:.0f} | "
                f"{x['kept']} | {x['whole_stage_kept'] if label != 'whole' else '-'} | "
                f"{x['refused_at_nodes']} | {x.get('refused_bearing', '-')} | "
                f"{'yes' if x['established'] else 'no'} | "
                + (
                    "meets every tolerance"
                    if x["package_feasible"]
                    else "fails " + ", ".join(x["package_failing"])
                )
                + (" (with the bevels the search kept)" if x.get("unpolished") else "")
                + (
                    f" (stepped back from k = {x['stepped_back_from']})"
                    if x["stepped_back_from"]
                    else ""
                )
                + " |"
            )
    return publish(lines, md, "docs/benchmarks.md", "local")
