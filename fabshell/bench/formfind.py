"""``fabshell bench formfind``: form finding and planarization of the cases
(time, memory), the table in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .common import child, machine, peak_rss_mb, replace_section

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
        "peak_rss_mb": peak_rss_mb(),
    }


def bench_formfind(cases=None, md: str | None = None, quiet: bool = False) -> int:
    cases = cases or FORMFIND_CASES
    rows = []
    for name in cases:
        for solver in ("newton", "dr") if name in ("c2-48", "c2-192") else ("newton",):
            if not quiet:
                print(f"bench formfind {name} ({solver}) ...", file=sys.stderr, flush=True)
            rows.append(child("formfind-one", name, solver))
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
