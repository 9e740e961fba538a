"""Benchmarks (``fabshell bench ...``), written to ``docs/benchmarks.md``.

Each case runs in a fresh child process so that its peak memory (the
child's maximum resident set size) is its own.  Wall-clock times are
measured here, never asserted in tests.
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
    import numpy
    import scipy

    return (
        f"{cpu}, {os.cpu_count()} cores{mem}; {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, NumPy {numpy.__version__}, SciPy {scipy.__version__}"
    )


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def formfind_one(name: str, solver: str = "newton") -> dict:
    """Form finding + planarization of one case; the figures of the benchmark table."""
    from .cases import get_case
    from .formfind import FormFindOptions
    from .inputs import load_case
    from .pipeline import run_formfind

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
        [sys.executable, "-m", "fabshell.bench", kind, *args], capture_output=True, text=True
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


RUN_CASES = [
    "c1-912",
    "c1-512",
    "c1-384",
    "c1-768",
    "c2-48",
    "c2-192",
    "c2-768",
    "c2-3072",
    "c2-12288",
]
RUN_VARIANTS = {
    "default": {},
    "cong3": {"tol_congruence_mm": 3.0},
    "cong10": {"tol_congruence_mm": 10.0},
    "paper": {"criteria": "paper"},
}


def run_one(name: str, variant: str, max_seconds: str = "") -> dict:
    """One ``fabshell run`` (no B-rep files) with a parameter variant; the figures of the table."""
    from .cases import get_case
    from .inputs import load_case
    from .params import RunParameters
    from .pipeline import run_shell

    kw = dict(RUN_VARIANTS[variant])
    if max_seconds:
        kw["max_seconds"] = float(max_seconds)
    params = RunParameters(**kw)
    shell = load_case(name)
    t = time.perf_counter()
    r = run_shell(shell, params)
    total = time.perf_counter() - t
    m = r.metrics
    sizes = np.bincount(r.search.assignment.labels)
    # time at which each k was first reached (the search's own clock)
    clock, first = 0.0, {}
    for rec in r.search.records:
        clock += rec.seconds
        if rec.feasible and rec.k not in first:
            first[rec.k] = clock
    N = r.optimized.n_faces
    g = r.symmetry.g

    def reached(limit):
        ts = [t for kk, t in first.items() if kk <= limit]
        return min(ts) if ts else None

    case = get_case(name)
    return {
        "case": name,
        "variant": variant,
        "N": N,
        "g": g,
        "orbits": r.symmetry.n_orbits,
        "l_avg_m": r.stage.relaxed.mesh.mean_edge_length(),
        "k": r.search.k,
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
        "timeline": sorted(
            ((int(kk), round(tt, 2)) for kk, tt in first.items()), key=lambda p: p[1]
        ),
        "paper": None
        if case.paper is None
        else case.paper.__dict__ | {"set_sizes": list(case.paper.set_sizes)},
        "peak_rss_mb": _peak_rss_mb(),
    }


def bench_run(
    cases=None, variants=None, md: str | None = None, quiet: bool = False, max_seconds=None
) -> int:
    cases = cases or RUN_CASES
    variants = variants or list(RUN_VARIANTS)
    rows = []
    for name in cases:
        for v in variants:
            if name == "c2-12288" and v != "default":
                continue
            if not quiet:
                print(f"bench run {name} ({v}) ...", file=sys.stderr, flush=True)
            rows.append(_child("run-one", name, v, str(max_seconds or "")))
            Path("bench/out").mkdir(parents=True, exist_ok=True)
            Path("bench/out/run.json").write_text(json.dumps(rows, indent=1))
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
        "process per row, default time budget of the search (`max_seconds` = 120 s) unless stated.",
        "",
        "### fabshell's defaults beside the paper",
        "",
        "Defaults: congruence <= 1 mm on every vertex of every solid, planarity <= 0.5 mm, vertex "
        "surface deviation <= 0.05 m, facing <= 0.035 rad with mold bevels, volume spread <= 0.005.",
        "",
        "| case | N | N/g | l_avg m (paper) | k (paper) | k / (N/g) | volume spread (paper) | congruence mm | "
        "facing rad (paper) | surface m (paper) | planarity mm | largest/smallest (paper) | search s | "
        "s to k <= 0.75 N/g | total s | paper min |",
        "|---|---:|---:|---|---|---:|---|---:|---|---|---:|---|---:|---:|---:|---:|",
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
        lines.append(
            f"| {c} | {r['N']} | {r['orbits']} | {r['l_avg_m']:.3f}{pp('l_avg_m', '.3f')} | "
            f"{r['k']}{pp('k_min', 'd')} | {r['k'] / r['orbits']:.2f} | {r['volume_spread']:.4f}{pp('volume_spread', '.3f')} | "
            f"{r['congruence_mm']:.3f} | {r['facing_rad']:.4f}{pp('facing_deviation_rad', '.3f')} | "
            f"{r['surface_m']:.4f}{pp('surface_deviation_m', '.3f')} | {r['planarity_mm']:.3f} | "
            f"{r['largest']}/{r['smallest']}" + (f" ({max(ps)}/{min(ps)})" if ps else "") + " | "
            f"{r['search_s']:.1f} | {t75} | {r['total_s']:.1f} | {p.get('runtime_min', '-')} |"
        )
    lines += [
        "",
        "### k against the congruence tolerance, and in the paper's terms",
        "",
        "Paper's terms: only volume spread <= 0.005, facing <= 0.035 rad and surface deviation <= 0.05 m "
        "are required; congruence and planarity are reported, not required.",
        "",
        "| case | N/g | k at 1 mm | k at 3 mm | k at 10 mm | k, paper's terms | paper's k | "
        "congruence mm / planarity mm in paper's terms |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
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
        lines.append(
            f"| {c} | {r1['orbits']} | {kk(r1)} | {kk(r3)} | {kk(r10)} | {kk(rp)} | {pk} | {extra} |"
        )
    lines += ["", "How each k_min was established (default tolerances):", ""]
    for c in cases:
        r = by.get((c, "default"))
        if r:
            lines.append(f"- {c}: {r['established']}")
    lines += [
        "",
        "Time at which the search first reached each k (default tolerances, search clock):",
        "",
    ]
    for c in cases:
        r = by.get((c, "default"))
        if r:
            tl = ", ".join(
                f"{k}@{t}s" for k, t in r["timeline"][:: max(1, len(r["timeline"]) // 12)]
            )
            lines.append(f"- {c}: {tl}")
    return "\n".join(lines)


if __name__ == "__main__":  # child entry: python -m fabshell.bench KIND ARGS
    kind, *rest = sys.argv[1:]
    if kind == "formfind-one":
        print(json.dumps(formfind_one(*rest)))
    elif kind == "run-one":
        print(json.dumps(run_one(*rest), default=float))
    else:
        raise SystemExit(f"unknown benchmark {kind}")
