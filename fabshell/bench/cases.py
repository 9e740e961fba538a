"""Benchmarks (``fabshell bench ...``), written to ``docs/benchmarks.md``.

Each case runs in a fresh child process so that its peak memory (the
child's maximum resident set size) is its own.  Wall-clock times are
measured here, never asserted in tests.

Why one module of ~730 lines: the benchmarks of four stages (form finding,
runs, export, optimizer) with their table writers; not part of a run's
import chain (only ``fabshell bench`` imports it).  Issue 25 moves it out
of the package, one module per benchmark.
"""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FORMFIND_CASES = [
    "c1-912",
    "c1-512",
    "c1-384",
    "c1-768",
    "c2-48",
    "c2-192",
    "c2-768",
    "c2-3072",
    "c2-12288",
    "c2-49152",
]


def machine() -> str:
    """One line describing this machine."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
        mem = f", {kb / 1024**2:.0f} GB memory"
    except (OSError, AttributeError):
        pass
    from importlib.metadata import PackageNotFoundError, version

    import numpy
    import scipy

    from ..core.sparse import cholmod_module

    try:  # the optimizer's heavily filled factors go to CHOLMOD when it is installed
        solvers = f"QDLDL {version('qdldl')}"
        if cholmod_module() is not None:
            solvers += f" and CHOLMOD (scikit-sparse {version('scikit-sparse')})"
    except PackageNotFoundError:
        solvers = "QDLDL"
    return (
        f"{cpu}, {os.cpu_count()} cores{mem}; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, NumPy {numpy.__version__}, SciPy {scipy.__version__}, "
        f"{solvers}"
    )


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def formfind_one(name: str, solver: str = "newton") -> dict:
    """Form finding + planarization of one case; the figures of the benchmark table."""
    from ..io.cases import get_case
    from ..io.inputs import load_case
    from ..pipeline import run_formfind
    from ..shape.formfind import FormFindOptions

    shell = load_case(name)
    t = time.perf_counter()
    stage = run_formfind(shell, FormFindOptions(solver=solver, rise_m=shell.rise_m))
    total = time.perf_counter() - t
    s = stage.summary()
    case = get_case(name)
    return {
        "case": name,
        "n_faces": s["n_faces"],
        "l_avg_m": s["mean_edge_length_m"],
        "paper_l_avg_m": case.paper.l_avg_m if case.paper else None,
        "rise_m": s["rise_m"],
        "solver": solver,
        "iterations": s["formfind"]["iterations"],
        "converged": s["formfind"]["converged"],
        "residual": s["formfind"]["residual"],
        "max_planarity_mm": s["max_planarity_mm"],
        "max_move_m": s["planarization"]["max_move_m"],
        "formfind_s": s["timings_s"]["formfind"],
        "planarize_s": s["timings_s"]["planarize"],
        "total_s": total,
        "peak_rss_mb": _peak_rss_mb(),
    }


def _child(kind: str, *args: str) -> dict:
    r = subprocess.run(
        [sys.executable, "-m", "fabshell.bench.cases", kind, *args], capture_output=True, text=True
    )
    if r.returncode != 0:
        raise RuntimeError(f"benchmark {kind} {args} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def replace_section(path: Path, key: str, body: str) -> None:
    """Replace the ``<!-- bench:key -->`` section of ``path`` (append it if missing)."""
    start, end = f"<!-- bench:{key} start -->", f"<!-- bench:{key} end -->"
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        text = text[: text.index(start)] + block + text[text.index(end) + len(end) :]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    path.write_text(text, encoding="utf-8")


def _publish(lines: list[str], md: str | None, default: str, key: str) -> int:
    """Print a benchmark's markdown and put it in its section of ``md`` (or ``default``)."""
    body = "\n".join(lines)
    print(body)
    replace_section(Path(md) if md else Path(default), key, body)
    return 0


def bench_formfind(cases=None, md: str | None = None, quiet: bool = False) -> int:
    cases = cases or FORMFIND_CASES
    rows = []
    for name in cases:
        for solver in ("newton", "dr") if name in ("c2-48", "c2-192") else ("newton",):
            if not quiet:
                print(f"bench formfind {name} ({solver}) ...", file=sys.stderr, flush=True)
            rows.append(_child("formfind-one", name, solver))
    lines = [
        "## Form finding + planarization",
        "",
        f"Machine: {machine()}.",
        f"Run: `fabshell bench formfind` on {time.strftime('%Y-%m-%d')}; one child process per row, "
        "peak memory = the child's maximum resident set size (imports included, about 80 MB).",
        "",
        "| case | N | l_avg m (paper) | rise m | solver | iterations | residual max abs(grad) | "
        "max planarity mm | largest planarization move m | form finding s | planarization s | "
        "both s | peak MB |",
        "|---|---:|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        paper = f" ({r['paper_l_avg_m']:.3f})" if r["paper_l_avg_m"] else ""
        lines.append(
            f"| {r['case']} | {r['n_faces']} | {r['l_avg_m']:.3f}{paper} | {r['rise_m']:.3f} | "
            f"{r['solver']} | {r['iterations']} | {r['residual']:.1e} | {r['max_planarity_mm']:.1e} | "
            f"{r['max_move_m']:.3f} | {r['formfind_s']:.2f} | {r['planarize_s']:.2f} | "
            f"{r['formfind_s'] + r['planarize_s']:.2f} | {r['peak_rss_mb']:.0f} |"
        )
    lines += [
        "",
        "The dr rows use the paper's stop (eq. 8, epsilon = 1e-4 x mean edge length); their rise is "
        "searched to 1e-2 relative, as exact as that stop allows. Newton's residual is the largest "
        "force imbalance in units of k x metres; nodal loads are about 1e-3 of that scale.",
    ]
    body = "\n".join(lines)
    print(body)
    target = Path(md) if md else Path("docs/benchmarks.md")
    target.parent.mkdir(parents=True, exist_ok=True)
    replace_section(target, "formfind", body)
    return 0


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
    folder = _package_folder(name, prev) if prev else None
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
    _write_bench_package(_package_folder(name, variant), r)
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
        "peak_rss_mb": _peak_rss_mb(),
    }


PACKAGES = Path("bench/out/pkg")


def _package_folder(name: str, variant: str = "default") -> Path:
    return PACKAGES / (name if variant == "default" else f"{name}-{variant}")


def _write_bench_package(folder: Path, r) -> Path:
    """The package of a run without B-rep files (manifest, meshes, report) under bench/out/pkg."""
    import shutil

    from ..io.package import write_package

    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    write_package(folder, r, brep=False)
    return folder


def export_one(name: str) -> dict:
    """Solids + STEP/IGES export of a package written by ``bench run``, then ``inspect`` of it."""
    import shutil

    from ..cad.export import write_brep
    from ..io.inspection import inspect_package
    from ..io.manifest import load_manifest
    from ..io.outputs import write_json

    folder = PACKAGES / name
    if not (folder / "manifest.json").is_file():  # no run benchmark yet: a short run makes one
        from ..io.inputs import load_case
        from ..params import RunParameters
        from ..pipeline import run_shell

        _write_bench_package(folder, run_shell(load_case(name), RunParameters(max_seconds=30.0)))
    man = load_manifest(folder)
    shutil.rmtree(folder / "molds", ignore_errors=True)
    t = time.perf_counter()
    files = write_brep(folder, man)
    export_s = time.perf_counter() - t
    man["files"] = files
    write_json(folder / "manifest.json", man)
    t = time.perf_counter()
    ins = inspect_package(folder)
    inspect_s = time.perf_counter() - t
    failed = [c.name for c in ins.checks if not c.passed]
    invalid = next(c for c in ins.checks if c.name.startswith("invalid solids"))

    def size(pattern):
        return sum(p.stat().st_size for p in folder.glob(pattern)) / 1e6

    return {
        "case": name,
        "N": len(man["elements"]),
        "k": len(man["clusters"]),
        "solids": len(man["elements"]) + len(man["clusters"]),
        "invalid_solids": int(invalid.value),
        "inspect_passed": bool(ins.passed),
        "failed": failed,
        "export_s": export_s,
        "inspect_s": inspect_s,
        "assembly_step_mb": size("assembly.step"),
        "assembly_igs_mb": size("assembly.igs"),
        "molds_mb": size("molds/*"),
        "surface_mb": size("surface.*"),
        "peak_rss_mb": _peak_rss_mb(),
    }


EXPORT_CASES = RUN_CASES[:-1]  # the eight cases


def bench_export(cases=None, md: str | None = None, quiet: bool = False) -> int:
    cases = cases or EXPORT_CASES
    rows = []
    for name in cases:
        if not quiet:
            print(f"bench export {name} ...", file=sys.stderr, flush=True)
        rows.append(_child("export-one", name))
        Path("bench/out/export.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "## Fabrication package: solids, STEP/IGES export, inspect",
        "",
        f"Machine: {machine()}. Run: `fabshell bench export` on {time.strftime('%Y-%m-%d')}, one "
        "child process per row, on the manifest of the `bench run` default row. Export = every "
        "element and mold solid built and checked by OCCT, assembly.step/.igs, molds/*.step/.igs, "
        "surface.step/.igs, bom.csv; inspect = `fabshell inspect`: every file read back from disk "
        "and re-measured (includes reading assembly.igs).",
        "",
        "| case | N | molds | solids built | invalid solids (re-read) | inspect verdict | export s | "
        "inspect s | export + inspect s | assembly.step MB | assembly.igs MB | molds MB | "
        "surface MB | peak MB |",
        "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        verdict = "pass" if r["inspect_passed"] else "FAIL: " + "; ".join(r["failed"])
        invalid = r["invalid_solids"]
        lines.append(
            f"| {r['case']} | {r['N']} | {r['k']} | {r['solids']} | {invalid} | {verdict} | "
            f"{r['export_s']:.1f} | {r['inspect_s']:.1f} | {r['export_s'] + r['inspect_s']:.1f} | "
            f"{r['assembly_step_mb']:.2f} | {r['assembly_igs_mb']:.2f} | {r['molds_mb']:.2f} | "
            f"{r['surface_mb']:.2f} | {r['peak_rss_mb']:.0f} |"
        )
    return _publish(lines, md, "docs/benchmarks.md", "export")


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
            rows.append(_child("run-one", name, v, str(max_seconds or "")))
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
    r = _child("optimizer-one", name)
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
    return _publish(lines, md, "docs/optimizer.md", "optimizer")


if __name__ == "__main__":  # child entry: python -m fabshell.bench.cases KIND ARGS
    kind, *rest = sys.argv[1:]
    if kind == "formfind-one":
        print(json.dumps(formfind_one(*rest)))
    elif kind == "optimizer-one":
        print(json.dumps(optimizer_one(*rest), default=float))
    elif kind == "export-one":
        print(json.dumps(export_one(*rest), default=float))
    elif kind == "run-one":
        print(json.dumps(run_one(*rest), default=float))
    else:
        raise SystemExit(f"unknown benchmark {kind}")
