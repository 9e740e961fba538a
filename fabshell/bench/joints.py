"""``fabshell bench joints``: the joints of the eight cases' default packages,
measured by the run and re-measured by ``fabshell inspect`` from the files, the
table in ``docs/benchmarks.md``.

Each case is one ``fabshell run`` (default parameters, full package) in a child
process, then ``fabshell inspect`` of that package twice: without and with
OCCT's boolean common of every pair of neighbours and of every pair meeting at a
vertex only, so that the time the joints take in inspect is their difference
plus the B-rep joint rows; and the same run again with the joints'
constraints off, for the k they cost.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from .common import child_rows, machine, publish
from .export import EXPORT_CASES

JOINT_PACKAGES = Path("bench/out/joints")


def joints_one(name: str) -> dict:
    """One default run of ``name`` with its package, and two inspections of it."""
    from ..io.inputs import load_case
    from ..io.inspection import inspect_package
    from ..io.package import write_package
    from ..params import RunParameters
    from ..pipeline import run_shell

    folder = JOINT_PACKAGES / name
    if folder.exists():
        import shutil

        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    t = time.perf_counter()
    r = run_shell(load_case(name), RunParameters())
    run_s = time.perf_counter() - t
    write_package(folder, r)
    man = json.loads((folder / "manifest.json").read_text())
    # the same search without the joints' constraints (their tolerances off): the
    # k of today before they were kept, the cost of honest joints beside it
    free = run_shell(load_case(name), RunParameters(tol_joint_open_mm=1000.0, tol_bearing=0.0))
    t = time.perf_counter()
    inspect_package(folder, iges=False, overlaps=False)
    plain_s = time.perf_counter() - t
    t = time.perf_counter()
    ins = inspect_package(folder, iges=False)
    full_s = time.perf_counter() - t
    rows = {c.name: c for c in ins.checks}
    common = rows.get("joints: volume common to neighbours, cm3 (OCCT common)")
    node_common = rows.get("elements meeting at a vertex only: volume common, cm3 (OCCT common)")
    j = man["joints"]
    pol = man.get("polish") or {}
    return {
        "case": name,
        "N": man["N"],
        "k": man["k"],
        "k_without": free.search.k,
        "without_feasible": bool(free.search.feasible),
        "feasible": man["feasible"],
        "failing": man["failing"],
        "run_s": run_s,
        "gap_min_mm": j["gap_min_mm"],
        "gap_median_mm": j["gap_median_mm"],
        "gap_max_mm": j["gap_max_mm"],
        "bearing_min": j["bearing_min"],
        "interpenetrating": j["interpenetrating"],
        "depth_max_mm": j["depth_max_mm"],
        "setback_max_mm": (j.get("setbacks_mm") or {}).get("max"),
        "common_cm3": common.value if common else None,
        "common_passed": bool(common.passed) if common else None,
        "nodes_pairs": j["nodes"]["pairs"],
        "trimmed_mold_corners": j["nodes"].get("trimmed_mold_corners"),
        "trimmed_element_corners": j["nodes"].get("trimmed_element_corners"),
        "trim_max_mm": j["nodes"].get("trim_max_mm"),
        "nodes_common_cm3": node_common.value if node_common else None,
        "nodes_overlapping": j["nodes"]["interpenetrating"],
        "nodes_depth_max_mm": j["nodes"]["depth_max_mm"],
        "nodes_common_note": node_common.note if node_common else "",
        "polish_before": pol.get("widest_joint_before_mm"),
        "polish_after": pol.get("widest_joint_after_mm"),
        "polish_accepted": pol.get("accepted"),
        "inspect_plain_s": plain_s,
        "inspect_full_s": full_s,
        "inspect_passed": bool(ins.passed),
    }


def bench_joints(cases=None, md: str | None = None, quiet: bool = False) -> int:
    cases = cases or EXPORT_CASES
    rows = child_rows("joints-one", cases, "joints", quiet)

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = [
        "## Joints of the default packages",
        "",
        f"Machine: {machine()}. Run: `fabshell bench joints` on {time.strftime('%Y-%m-%d')}, one "
        "child process per row: `fabshell run CASE` with the default parameters (dry joint, "
        "`joint_mm` = 0), then `fabshell inspect` of its package without and with OCCT's "
        "common of neighbours (`inspect + common s` minus `inspect s` is what the booleans "
        "cost). Gaps in mm over every contact's bearing region (median: of each contact's "
        "mean gap); bearing: the smallest fraction; body overlap: the separating-axis depth of "
        "neighbours (<= 0: apart); nodes: the mold corners trimmed so that elements meeting "
        "at a vertex only do not cross (element corners in brackets, the largest chamfer), "
        "then the pairs still overlapping, their depth and OCCT's common of all such "
        "pairs. k without: the same run with the joints' "
        "constraints off (`--tol-joint-open-mm 1000 --tol-bearing 0`), today's k before the "
        "search kept them. Polish: the widest joint (mm, measured on the solids before the "
        "setbacks, each with its minimax bevels) before and after nlopt, kept or not.",
        "",
        "| case | N | k | k without | verdict | run s | setback max mm | gap min | gap median | gap max | "
        "bearing min | neighbours overlapping | deepest mm | OCCT common of neighbours cm3 | "
        "mold corners trimmed (element corners) | largest trim mm | nodes overlapping | "
        "node depth mm | OCCT common at nodes cm3 | polish: widest joint before -> after | inspect s | "
        "inspect + common s |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
        "---:|---|---:|---:|",
    ]
    for r in rows:
        verdict = "feasible" if r["feasible"] else "FAILS " + ", ".join(r["failing"])
        kept = {True: "kept", False: "not kept", None: ""}[r["polish_accepted"]]
        lines.append(
            f"| {r['case']} | {r['N']} | {r['k']} | {r['k_without']} | {verdict} | {r['run_s']:.0f} | "
            f"{f(r['setback_max_mm'], '.2f')} | {f(r['gap_min_mm'], '.3f')} | "
            f"{f(r['gap_median_mm'], '.3f')} | {f(r['gap_max_mm'], '.2f')} | "
            f"{f(r['bearing_min'], '.2f')} | {r['interpenetrating']} | "
            f"{f(r['depth_max_mm'], '.3f')} | {f(r['common_cm3'], '.3g')} | "
            f"{f(r['trimmed_mold_corners'], 'd')} ({f(r['trimmed_element_corners'], 'd')}) | "
            f"{f(r['trim_max_mm'], '.1f')} | "
            f"{r['nodes_overlapping']} of {r['nodes_pairs']} | "
            f"{f(r['nodes_depth_max_mm'], '.3f')} | {f(r['nodes_common_cm3'], '.3g')} | "
            f"{f(r['polish_before'], '.3f')} -> "
            f"{f(r['polish_after'], '.3f')} {kept} | {r['inspect_plain_s']:.1f} | "
            f"{r['inspect_full_s']:.1f} |"
        )
    return publish(lines, md, "docs/benchmarks.md", "joints")
