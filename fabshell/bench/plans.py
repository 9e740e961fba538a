"""``fabshell bench plans``: the plans a new user draws first, run as a user runs them.

Every row of :data:`MATRIX` writes a plan of :mod:`fabshell.io.plans` to OBJ and
runs ``fabshell run --mesh PLAN.obj --supports ... --level L`` through the
CLI (in this process), then ``fabshell inspect`` on the package it wrote.
A row ends in one of three ways, and the table says which: a package that
inspect passes, a package whose tolerances were not all met (exit 3, named),
or a refusal with its reason (exit 2 or 3, no package).  A traceback or an
internal error is a failure of fabshell, never an outcome.
"""

from __future__ import annotations

import contextlib
import io
import json
import time
from dataclasses import dataclass
from pathlib import Path

from ..io import plans


@dataclass(frozen=True)
class PlanRun:
    """One row: plan name, support rules, level, ``--release-corners`` (None: not given)."""

    plan: str
    supports: tuple[str, ...]
    level: int = 0
    release: str | None = None
    variant: str = ""  # "unwelded" or "misoriented": the OBJ as other programs export it
    #: what the tests hold the row to: True a verified package, False a refusal
    package: bool | None = None

    @property
    def label(self) -> str:
        s = "+".join(self.supports) + (
            f" --release-corners{' ' + self.release if self.release != 'auto' else ''}"
            if self.release
            else ""
        )
        return f"{self.plan}{'-' + self.variant if self.variant else ''} [{s}] L{self.level}"


B = ("boundary",)
MATRIX: tuple[PlanRun, ...] = (
    PlanRun("square-5x5", B, 0, package=False),
    PlanRun("square-5x5", B, 0, "auto"),
    PlanRun("square-5x5", B, 1, "auto"),
    # released corners at level 2: the search's answer holds, but setting the corner
    # elements back for their joints leaves one too short to build (issue 26, item 3)
    PlanRun("square-5x5", B, 2, "auto", package=False),
    PlanRun("square-5x5", ("sides:xmin,xmax",), 1, package=True),
    PlanRun("rectangle-8x4", B, 0, package=False),
    PlanRun("rectangle-8x4", B, 0, "auto"),
    # elements whose bodies overlap a neighbour's beyond their facing sides (joints_overlap)
    PlanRun("rectangle-8x4", B, 1, "auto", package=False),
    PlanRun("rectangle-8x4", ("sides:xmin,xmax",), 1, package=True),
    PlanRun("l-6x6", B, 0, package=False),
    PlanRun("l-6x6", B, 1, "auto"),
    PlanRun("l-6x6", B, 2, "auto", package=False),  # the same
    PlanRun("t-7x6", B, 1, "auto", package=True),
    PlanRun("square-6x6-opening", B, 0, package=False),
    PlanRun("square-6x6-opening", B, 1, "auto"),
    PlanRun("square-6x6-opening", B, 2, "auto", package=False),  # joints_overlap
    PlanRun("ringed-square", B, 0, package=True),
    PlanRun("ringed-square", B, 1, package=True),
    PlanRun("ringed-square", B, 2, package=True),
    PlanRun("circle", B, 0, package=True),
    PlanRun("circle", B, 1, package=True),
    PlanRun("circle", B, 2, package=True),
    PlanRun("circle", B, 3),  # 3,072 faces: in the benchmark, not in the tests
    PlanRun("ellipse", B, 1, package=True),
    PlanRun("skew-6x4", ("sides:ymin,ymax",), 1, package=True),
    PlanRun("graded-7x5", B, 1, "auto"),
    PlanRun("quarter-ring-8x3", ("boundary-except-corners",), 1, package=False),
    PlanRun("quarter-ring-8x3", B, 1, "auto", package=True),
    PlanRun("square-5x5", ("corners",), 1, package=True),
    PlanRun("ringed-square", B, 1, None, "unwelded", package=True),
    PlanRun("circle", B, 1, None, "misoriented", package=True),
)


def write_plan(row: PlanRun, folder: Path) -> Path:
    """The row's plan as an OBJ in ``folder``."""
    from ..io.obj import write_obj

    P, F = plans.plan(row.plan)
    if row.variant == "unwelded":
        P, F = plans.unwelded(P, F)
    elif row.variant == "misoriented":
        P, F = plans.misoriented(P, F)
    path = folder / f"{row.plan}{'-' + row.variant if row.variant else ''}.obj"
    write_obj(path, plans.as_3d(P), F, header=f"fabshell plan corpus: {row.plan}")
    return path


def run_plan(
    row: PlanRun,
    folder: Path,
    max_seconds: float = 20.0,
    rise_m: float = 2.0,
    max_attempts: int = 0,
) -> dict:
    """Run one row through the CLI and inspect its package; the figures of the table.

    ``max_attempts`` > 0: an attempt budget as well, so that the row's answer does
    not depend on the machine's speed (``max_seconds`` is then only a cap)."""
    from ..cli import main
    from ..io.inspection import inspect_package

    folder.mkdir(parents=True, exist_ok=True)
    obj = write_plan(row, folder)
    out = folder / f"pkg-{abs(hash(row.label)) % 10**8}"
    argv = ["run", "--mesh", str(obj), "--level", str(row.level), "--rise", str(rise_m)]
    for s in row.supports:
        argv += ["--supports", s]
    if row.release:
        argv += ["--release-corners", row.release]
    argv += ["--out", str(out), "--force", "--quiet", "--max-seconds", str(max_seconds)]
    if max_attempts:
        argv += ["--max-attempts", str(max_attempts)]
    err, std = io.StringIO(), io.StringIO()
    t = time.perf_counter()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        code = main(argv)
    seconds = time.perf_counter() - t
    rec = {
        "label": row.label,
        "exit": code,
        "seconds": seconds,
        "stderr": err.getvalue().strip(),
        "package": (out / "manifest.json").is_file(),
    }
    if rec["package"]:
        man = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
        fk = man["metrics"].get("form_kept") or {}
        rec.update(
            N=man["N"],
            k=man["k"],
            orbits=man["symmetry"]["n_orbits"],
            feasible=man["feasible"],
            failing=man["failing"],
            rise_kept=fk.get("rise_kept"),
            released=len(man["source"].get("released_supports") or []),
        )
        ins = inspect_package(out, iges=False)
        rec["inspect"] = ins.passed
    return rec


def outcome(rec: dict) -> str:
    if rec["package"]:
        verdict = "inspect passes" if rec.get("inspect") else "**inspect FAILS**"
        if rec["feasible"]:
            return f"package, {verdict}"
        return f"package, fails {', '.join(rec['failing'])}; {verdict}"
    msg = rec["stderr"].replace("fabshell: error: ", "").splitlines()[-1] if rec["stderr"] else ""
    return f"refused (exit {rec['exit']}): {msg[:160]}{'...' if len(msg) > 160 else ''}"


def bench_plans(
    md: str | None = None, quiet: bool = False, max_seconds: float = 120.0, max_attempts: int = 300
) -> int:
    """Run :data:`MATRIX`; write the "user plans" table into ``docs/benchmarks.md``.

    Each run on an attempt budget (as the tests run the corpus), so that its answer
    does not depend on the machine; ``max_seconds`` is only a cap."""
    from .common import machine, publish

    folder = Path("bench/out/plans")
    lines = [
        f"Machine: {machine()}. Each row: `fabshell run --mesh PLAN.obj --supports RULE "
        f"--level L --rise 2 --max-attempts {max_attempts} --max-seconds {max_seconds:g}` (plans "
        "of `fabshell.io.plans`, cells "
        "1.5-2 m), then `fabshell inspect` of its package.",
        "",
        "| plan [supports] level | N | k | N/g | rise kept | corner supports released | s | outcome |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for row in MATRIX:
        rec = run_plan(row, folder, max_seconds, max_attempts=max_attempts)
        if not quiet:
            print(f"{row.label}: exit {rec['exit']} in {rec['seconds']:.1f} s", flush=True)
        if rec["package"]:
            cells = [
                str(rec["N"]),
                str(rec["k"]),
                str(rec["orbits"]),
                f"{rec['rise_kept']:.0%}",
                str(rec["released"]),
            ]
        else:
            cells = ["-"] * 5
        lines.append(
            f"| {row.label} | " + " | ".join(cells) + f" | {rec['seconds']:.1f} | {outcome(rec)} |"
        )
    return publish(lines, md, "docs/benchmarks.md", "plans")
