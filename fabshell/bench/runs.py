"""``fabshell bench run``: whole runs of the cases and their variants (looser
tolerances, the paper's terms, paths, guarded), the table in
``docs/benchmarks.md``.

``format_run_table`` is ~140 lines: one table whose columns are read off
the rows in the order the page shows them.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from .common import child, machine, peak_rss_mb, replace_section
from .export import (
    package_folder,
    write_bench_package,
)
from .formfind import FORMFIND_CASES

RUN_CASES = [c for c in FORMFIND_CASES if c != "c2-49152"]  # the eight + level 4


RUN_VARIANTS = {
    "default": {},
    "cong3": {"tol_congruence_mm": 3.0},
    "cong10": {"tol_congruence_mm": 10.0},
    "paper": {"criteria": "paper"},
    # default tolerances, as many search paths as the budget holds (run only for the
    # cases whose one-path search ends on its own within the budget)
    "paths": {"search_paths": 64},
    # default tolerances, one path, single merges with the guarded least squares
    "guarded": {"guarded_merges": True},
}


# each looser variant starts from the package of the stricter one before it
# (`fabshell run --start-from`): what meets 1 mm meets 3 mm, so k cannot rise
WARM_FROM = {"cong3": "default", "cong10": "cong3", "paper": "cong10"}


def run_one(name: str, variant: str, max_seconds: str = "") -> dict:
    """One ``fabshell run`` (no B-rep files) with a parameter variant; the figures of the table."""
    from ..io.cases import get_case
    from ..io.inputs import load_case
    from ..params import RunParameters
    from ..pipeline import run_shell

    kw = dict(RUN_VARIANTS[variant])
    if max_seconds:
        kw["max_seconds"] = float(max_seconds)
    params = RunParameters(**kw)
    shell = load_case(name)
    start = None
    prev = WARM_FROM.get(variant)
    folder = package_folder(name, prev) if prev else None
    if folder is not None and (folder / "manifest.json").is_file():
        from ..io.manifest import load_manifest, warm_start_from_manifest

        start = warm_start_from_manifest(load_manifest(folder), f"the {prev} run (k from {folder})")
    t = time.perf_counter()
    r = run_shell(shell, params, start=start)
    total = time.perf_counter() - t
    m = r.metrics
    sizes = np.bincount(r.search.assignment.labels)
    # wall-clock time (since the search began) at which each k was first reached;
    # attempts side by side overlap, so their seconds do not add up
    first = {}
    for rec in r.search.records:
        if rec.feasible and rec.k not in first:
            first[rec.k] = rec.at_s
    N = r.optimized.n_faces
    g = r.symmetry.g

    def reached(limit):
        ts = [t for kk, t in first.items() if kk <= limit]
        return min(ts) if ts else None

    # kept for `fabshell bench export` (default) and as the next variant's warm start
    write_bench_package(package_folder(name, variant), r)
    case = get_case(name)
    return {
        "case": name,
        "variant": variant,
        "N": N,
        "g": g,
        "orbits": r.symmetry.n_orbits,
        "l_avg_m": r.stage.relaxed.mesh.mean_edge_length(),
        "k": r.search.k,
        "warm_start": r.search.extra.get("warm_start"),
        "feasible": m.feasible,
        "established": r.search.established,
        "volume_spread": m.volume_spread.value,
        "congruence_mm": m.congruence_error_mm.value,
        "facing_rad": m.facing_deviation_rad.value,
        "surface_m": m.surface_deviation_m.value,
        "planarity_mm": m.planarity_mm.value,
        "joint_gap_mm": m.joint_gap_mm.value,
        "chord_m": m.chord_deviation_m.value,
        "largest": int(sizes.max()),
        "smallest": int(sizes.min()),
        "search_s": r.timings_s["search"],
        "total_s": total,
        "t_to_orbits_0_75": reached(int(0.75 * N / g)),
        # when the final k's first final pass (each set with its 2 nearest) was complete:
        # the search's time to establish k_min (None: the budget ended before)
        "t_established": next(iter(r.search.extra["final_pass"]["complete_at_s"].values()), None),
        "timeline": sorted(
            ((int(kk), round(tt, 2)) for kk, tt in first.items()), key=lambda p: p[1]
        ),
        "paths": r.search.extra.get("paths"),
        "paper": None
        if case.paper is None
        else case.paper.__dict__ | {"set_sizes": list(case.paper.set_sizes)},
        "peak_rss_mb": peak_rss_mb(),
    }


def bench_run(
    cases=None,
    variants=None,
    md: str | None = None,
    quiet: bool = False,
    max_seconds=None,
    resume: bool = False,
    json_path: str | None = None,
) -> int:
    """``resume``: keep the rows of the JSON file (bench/out/run.json) and run only the
    missing ones; ``json_path``: another file for the rows (to run two benchmarks side by
    side); the table is made from every row of the file."""
    cases = cases or RUN_CASES
    variants = variants or list(RUN_VARIANTS)
    saved = Path(json_path or "bench/out/run.json")
    rows = json.loads(saved.read_text()) if resume and saved.is_file() else []
    done = {(r["case"], r["variant"]) for r in rows}
    for name in cases:
        for v in variants:
            if name == "c2-12288" and v != "default":
                continue
            if (name, v) in done:
                continue
            if v == "paths":
                one = next(
                    (r for r in rows if (r["case"], r["variant"]) == (name, "default")), None
                )
                if one is None or one["established"].startswith("time budget"):
                    continue  # the first path alone takes the budget: nothing left for others
            if not quiet:
                print(f"bench run {name} ({v}) ...", file=sys.stderr, flush=True)
            rows.append(child("run-one", name, v, str(max_seconds or "")))
            saved.parent.mkdir(parents=True, exist_ok=True)
            saved.write_text(json.dumps(rows, indent=1))
    body = format_run_table(rows)
    print(body)
    target = Path(md) if md else Path("docs/benchmarks.md")
    replace_section(target, "run", body)
    return 0


def format_run_table(rows: list[dict]) -> str:
    by = {(r["case"], r["variant"]): r for r in rows}
    cases = list(dict.fromkeys(r["case"] for r in rows))
    lines = [
        "## The k search (`fabshell run`, without B-rep files)",
        "",
        f"Machine: {machine()}. Run: `fabshell bench run` on {time.strftime('%Y-%m-%d')}, one child "
        "process per row, rows one after another, default time budget of the search "
        "(`max_seconds` = 120 s) and default `workers` (one per core: single merges are tried "
        "in two worker processes here).",
        "",
        "### fabshell's defaults beside the paper",
        "",
        "Defaults: congruence <= 1 mm on every vertex of every solid, planarity <= 0.5 mm, vertex "
        "surface deviation <= 0.05 m, facing <= 0.035 rad with mold bevels, volume spread <= 0.005.",
        "",
        "| case | N | N/g | l_avg m (paper) | k (paper) | k / (N/g) | volume spread (paper) | congruence mm | "
        "facing rad (paper) | surface m (paper) | planarity mm | largest/smallest (paper) | search s | "
        "s to k <= 0.75 N/g | s to k_min established | total s | paper min |",
        "|---|---:|---:|---|---|---:|---|---:|---|---|---:|---|---:|---:|---:|---:|---:|",
    ]
    for c in cases:
        r = by.get((c, "default"))
        if not r:
            continue
        p = r["paper"] or {}
        ps = p.get("set_sizes") or []

        def pp(key, fmt, p=p):
            return f" ({format(p[key], fmt)})" if key in p else ""

        t75 = "-" if r["t_to_orbits_0_75"] is None else f"{r['t_to_orbits_0_75']:.1f}"
        t_est = r.get("t_established")
        t_est = "not within budget" if t_est is None else f"{t_est:.1f}"
        lines.append(
            f"| {c} | {r['N']} | {r['orbits']} | {r['l_avg_m']:.3f}{pp('l_avg_m', '.3f')} | "
            f"{r['k']}{pp('k_min', 'd')} | {r['k'] / r['orbits']:.2f} | {r['volume_spread']:.4f}{pp('volume_spread', '.3f')} | "
            f"{r['congruence_mm']:.3f} | {r['facing_rad']:.4f}{pp('facing_deviation_rad', '.3f')} | "
            f"{r['surface_m']:.4f}{pp('surface_deviation_m', '.3f')} | {r['planarity_mm']:.3f} | "
            f"{r['largest']}/{r['smallest']}" + (f" ({max(ps)}/{min(ps)})" if ps else "") + " | "
            f"{r['search_s']:.1f} | {t75} | {t_est} | {r['total_s']:.1f} | "
            f"{p.get('runtime_min', '-')} |"
        )
    lines += [
        "",
        "### k against the congruence tolerance, and in the paper's terms",
        "",
        "Paper's terms: only volume spread <= 0.005, facing <= 0.035 rad and surface deviation <= 0.05 m "
        "are required; congruence and planarity are reported, not required. Each looser run "
        "starts from the package of the stricter one before it (1 mm -> 3 mm -> 10 mm -> paper's "
        "terms, `fabshell run --start-from`), which meets its tolerances, so k cannot rise along a "
        "row; each run then has its own time budget (search seconds in the last column).",
        "",
        "| case | N/g | k at 1 mm | k at 3 mm | k at 10 mm | k, paper's terms | paper's k | "
        "congruence mm / planarity mm in paper's terms | search s (1 / 3 / 10 mm / paper's) |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for c in cases:
        r1 = by.get((c, "default"))
        if not r1:
            continue
        r3, r10, rp = by.get((c, "cong3")), by.get((c, "cong10")), by.get((c, "paper"))
        pk = (r1["paper"] or {}).get("k_min", "-")

        def kk(r):
            return "-" if r is None else str(r["k"]) + ("" if r["feasible"] else " (infeasible)")

        extra = "-" if rp is None else f"{rp['congruence_mm']:.1f} / {rp['planarity_mm']:.2f}"
        secs = " / ".join("-" if r is None else f"{r['search_s']:.0f}" for r in (r1, r3, r10, rp))
        lines.append(
            f"| {c} | {r1['orbits']} | {kk(r1)} | {kk(r3)} | {kk(r10)} | {kk(rp)} | {pk} | {extra} "
            f"| {secs} |"
        )
    rows_p = [(c, by[(c, "default")], by[(c, "paths")]) for c in cases if (c, "paths") in by]
    if rows_p:
        lines += [
            "",
            "### More search paths (default tolerances, `search_paths` = 64)",
            "",
            "Each path stops at its first final pass (each set with its 2 nearest); after the "
            "first (the one-path search above, in order of shape) the search merges again from "
            "the orbits in perturbed orders while the budget lasts; the smallest k is kept, and "
            "with time left its final passes widen. Only for the cases whose first path ends "
            "within the budget.",
            "",
            "| case | N/g | k, one path | k, paths | paths run | k per path | best path | "
            "s to its k_min established | search s |",
            "|---|---:|---:|---:|---:|---|---:|---:|---:|",
        ]
        for c, r1, rp in rows_p:
            ps = rp.get("paths") or []
            best = next((p["path"] for p in ps if p["best"]), 1)
            ks = [p["k"] for p in ps]
            shown = ", ".join(map(str, ks[:12])) + (", ..." if len(ks) > 12 else "")
            t_est = rp.get("t_established")
            t_est = "not within budget" if t_est is None else f"{t_est:.1f}"
            lines.append(
                f"| {c} | {r1['orbits']} | {r1['k']} | {rp['k']} | {len(ps) or 1} | {shown or '-'} "
                f"| {best} | {t_est} | {rp['search_s']:.1f} |"
            )
    rows_g = [(c, by[(c, "default")], by[(c, "guarded")]) for c in cases if (c, "guarded") in by]
    if rows_g:
        lines += [
            "",
            "### Guarded least squares for single merges (default tolerances, one path, "
            "`--guarded`)",
            "",
            "| case | N/g | k, default | k, guarded | s to k_min established, default | "
            "s to k_min established, guarded | search s, guarded |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]

        def est(r):
            t = r.get("t_established")
            return "not within budget" if t is None else f"{t:.1f}"

        for c, r1, rg in rows_g:
            lines.append(
                f"| {c} | {r1['orbits']} | {r1['k']} | {rg['k']} | {est(r1)} | {est(rg)} "
                f"| {rg['search_s']:.1f} |"
            )
    lines += ["", "How each k_min was established (default tolerances):", ""]
    for c in cases:
        r = by.get((c, "default"))
        if r:
            lines.append(f"- {c}: {r['established']}")
    lines += [
        "",
        "Time at which the search first reached each k (default tolerances, wall clock since the "
        "search began):",
        "",
    ]
    for c in cases:
        r = by.get((c, "default"))
        if r:
            full = r["timeline"]
            shown = full[:: max(1, len(full) // 12)]
            if full and shown[-1] != full[-1]:  # always show where it ended
                shown.append(full[-1])
            tl = ", ".join(f"{k}@{t}s" for k, t in shown)
            lines.append(f"- {c}: {tl}")
    return "\n".join(lines)
