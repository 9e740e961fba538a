"""A large shell through the whole pipeline as a user runs it (issue 29): ``fabshell
run`` on a plan of their own, then ``fabshell inspect`` of its package, each a
child process whose wall time and peak memory are measured.

The plan is a barrel vault: a rectangular grid of square cells supported on its
two short sides (``sides:ymin,ymax``).  The built-in c2 at 49,152 faces is not
used: on its own supports its planarization leaves 32 near-triangles, which the
pipeline refuses (docs/benchmarks.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .common import machine, publish

# (cells along x, cells along y): 128 x 384 = 49,152 faces
SIZES = {"vault-49152": (128, 384)}
# cells of 0.5 m, five times the default thickness (0.1 m): at 0.1 m (elements as
# thick as they are wide) the vault's elements at its corners interpenetrate, and
# even one set per orbit fails (docs/benchmarks.md)
CELL_M = 0.5
SEARCH_SECONDS = 600.0
# both cores, for the search's attempts and the package's files (the target is for
# a 2-core machine)
WORKERS = 2
SAMPLE_S = 2.0  # how often the memory of the child's whole tree is read


def _tree_pss_mb(root: int) -> float:
    """The proportional set size (MB) of process ``root`` and its descendants, from
    ``/proc`` (a forked worker's pages shared with its parent count once)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d))
    total_kb, todo = 0, [root]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            with open(f"/proc/{pid}/smaps_rollup") as fh:
                for line in fh:
                    if line.startswith("Pss:"):
                        total_kb += int(line.split()[1])
                        break
        except OSError:
            continue
    return total_kb / 1024.0


def _timed(cmd: list[str]) -> tuple[int, float, float, float, str]:
    """``cmd`` in a child process: ``(exit code, wall s, peak resident MB of its
    largest process, peak MB of its whole tree, stderr tail)``.  The first peak is
    ``wait4``'s (the child and the descendants it waited for); the second the
    largest sum of the tree's proportional set sizes, read every
    :data:`SAMPLE_S` seconds (so a shorter peak can be missed)."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        tree_mb = 0.0
        while True:
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            tree_mb = max(tree_mb, _tree_pss_mb(p.pid))
            time.sleep(SAMPLE_S)
        p.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        tail = err.read().decode(errors="replace")[-600:]
    return p.returncode, time.perf_counter() - t, usage.ru_maxrss / 1024.0, tree_mb, tail


def big_one(name: str, nx: int, ny: int, out_dir: str, max_seconds: float) -> dict:
    """The plan ``nx x ny`` written as OBJ, run and inspected: one row."""
    from ..io import plans
    from ..io.obj import write_obj

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    obj = out / f"{name}.obj"
    P, F = plans.rectangle(nx, ny, CELL_M)
    write_obj(obj, plans.as_3d(P), F)
    package = out / name
    fab = [sys.executable, "-m", "fabshell"]
    run = fab + ["run", "--mesh", str(obj), "--supports", "sides:ymin,ymax", "--local-merges"]
    run += ["--max-seconds", f"{max_seconds:g}", "--workers", str(WORKERS)]
    run += ["--out", str(package), "--force", "--quiet"]
    code, run_s, run_mb, run_tree_mb, run_err = _timed(run)
    row = {
        "case": name,
        "N": int(len(F)),
        "run_exit": code,
        "run_s": run_s,
        "run_peak_mb": run_mb,
        "run_tree_peak_mb": run_tree_mb,
        "run_stderr": run_err.strip(),
    }
    manifest = package / "manifest.json"
    if code not in (0, 3) or not manifest.exists():
        return row
    m = json.loads(manifest.read_text())
    row.update(
        k=m.get("k"),
        feasible=m.get("feasible"),
        timings_s=m.get("timings_s", {}),
        failing=m.get("failing", []),
    )
    code, insp_s, insp_mb, insp_tree_mb, insp_err = _timed(
        fab + ["inspect", str(package), "--quiet"]
    )
    row.update(
        inspect_exit=code,
        inspect_s=insp_s,
        inspect_peak_mb=insp_mb,
        inspect_tree_peak_mb=insp_tree_mb,
    )
    row["inspect_stderr"] = insp_err.strip()
    return row


def _mb(row: dict, step: str) -> str:
    return f"{row[step + '_peak_mb']:.0f}, {row[step + '_tree_peak_mb']:.0f}"


def bench_big(
    md: str | None = None,
    quiet: bool = False,
    sizes: dict | None = None,
    out_dir: str = "bench/out/big",
    max_seconds: float = SEARCH_SECONDS,
) -> int:
    rows = []
    for name, (nx, ny) in (sizes or SIZES).items():
        if not quiet:
            print(f"bench big {name} ...", file=sys.stderr, flush=True)
        rows.append(big_one(name, nx, ny, out_dir, max_seconds))
        Path(out_dir, "big.json").write_text(json.dumps(rows, indent=1, default=float))
    lines = [
        f"Measured by `fabshell bench big` on {time.strftime('%Y-%m-%d')}; machine: "
        f"{machine()}. The plan written as OBJ, then `fabshell run --mesh PLAN --supports "
        f"sides:ymin,ymax --local-merges --max-seconds {max_seconds:g} --workers {WORKERS}` and "
        "`fabshell inspect` of its package, each a child process: wall time, the peak "
        "resident memory of its largest process and the peak of its processes together "
        f"(proportional set sizes, read every {SAMPLE_S:g} s). The plan: "
        + ", ".join(f"{nx} x {ny}" for nx, ny in (sizes or SIZES).values())
        + f" square cells of {CELL_M:g} m, its short sides supported.",
        "",
        "| plan | N | k | package | run s | of it: form finding, planarization, search, "
        "polish and measure, the rest (symmetry, surface, files) s | run peak MB: largest, all | "
        "inspect | inspect s | inspect peak MB: largest, all | total s |",
        "|---|---:|---:|---|---:|---|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        t = r.get("timings_s", {})
        named = [t.get("formfind", 0.0), t.get("planarize", 0.0), t.get("search", 0.0)]
        named.append(t.get("polish", 0.0) + t.get("measure", 0.0))
        stages = ", ".join(f"{v:.0f}" for v in [*named, r["run_s"] - sum(named)])
        if "k" not in r:
            lines.append(
                f"| {r['case']} | {r['N']} | - | refused (exit {r['run_exit']}): "
                f"{r['run_stderr'][-200:]} | {r['run_s']:.0f} | - | {_mb(r, 'run')} | - "
                "| - | - | - |"
            )
            continue
        verdict = "meets every tolerance" if r["feasible"] else "fails " + ", ".join(r["failing"])
        inspected = "passes" if r.get("inspect_exit") == 0 else f"FAILS (exit {r['inspect_exit']})"
        lines.append(
            f"| {r['case']} | {r['N']} | {r['k']} | {verdict} | {r['run_s']:.0f} | {stages} | "
            f"{_mb(r, 'run')} | {inspected} | {r['inspect_s']:.0f} | "
            f"{_mb(r, 'inspect')} | {r['run_s'] + r['inspect_s']:.0f} |"
        )
    return publish(lines, md, "docs/benchmarks.md", "big")
