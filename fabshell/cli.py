"""``fabshell`` command line: a thin layer over the Python API.

Every command validates its input before it writes anything; a user error
prints one line ``fabshell: error: ...`` and exits non-zero (2 for bad
input; see :mod:`fabshell.errors`); ``--verbose`` shows the traceback.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from . import __version__
from .errors import ConvergenceError, FabshellError, InputError


def _add_input_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("case", nargs="?", help="built-in case (see `fabshell cases`)")
    p.add_argument("--mesh", metavar="FILE.obj", help="a plan (quad mesh, z = 0) from a file")
    p.add_argument(
        "--supports",
        action="append",
        metavar="RULE",
        help="support rule for --mesh, repeatable: boundary, corners, boundary-except-corners, "
        "sides:xmin,ymax, lowest, ids:1,2,3, or FILE.json with vertex ids",
    )
    p.add_argument("--level", type=int, default=0, help="extra subdivision levels (default 0)")
    p.add_argument("--rise", type=float, metavar="M", help="rise of the highest vertex, metres")
    p.add_argument(
        "--solver",
        choices=["newton", "dr"],
        default="newton",
        help="form finding: newton (fast, default) or dr (the paper's explicit relaxation)",
    )


def _add_run_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("elements and tolerances (defaults: SPEC section 7)")
    g.add_argument(
        "--thickness",
        type=float,
        metavar="M",
        dest="thickness_m",
        help="element thickness, m (0.10)",
    )
    g.add_argument(
        "--bevel", choices=["mold", "prism", "exact"], dest="bevel_mode", help="bevel mode (mold)"
    )
    g.add_argument(
        "--tol-congruence-mm", type=float, help="congruence of solids to their mold, mm (1.0)"
    )
    g.add_argument("--tol-planar-mm", type=float, help="planarity of faces, mm (0.5)")
    g.add_argument(
        "--tol-surface-m", type=float, help="distance of vertices to the design surface, m (0.05)"
    )
    g.add_argument("--tol-facing-rad", type=float, help="facing deviation of contacts, rad (0.035)")
    g.add_argument("--tol-volume-spread", type=float, help="the paper's similarity error (0.005)")
    g.add_argument(
        "--criteria",
        choices=["fabshell", "paper"],
        help="fabshell: every tolerance (default); paper: only volume spread, facing and surface",
    )
    g.add_argument("--seed", type=int, help="seed of the clustering (0)")
    g.add_argument(
        "--allow-flip",
        action="store_true",
        default=None,
        help="mirror images may share a mold (prism only)",
    )
    g.add_argument(
        "--density", type=float, dest="density_kg_m3", metavar="KG_M3", help="for the BOM (2400)"
    )
    g.add_argument("--max-seconds", type=float, help="time budget of the k search, s (120)")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--verbose", action="store_true", help="show tracebacks of errors")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fabshell",
        description="Discrete shells from as few different elements as possible.",
    )
    ap.add_argument("--version", action="version", version=f"fabshell {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("cases", help="list the built-in cases")
    _common(p)

    p = sub.add_parser(
        "formfind",
        help="form-find and planarize a plan; writes relaxed.obj, planar.obj, formfind.json",
    )
    _add_input_args(p)
    p.add_argument("--out", metavar="DIR", help="output folder (default exports/<name>-formfind)")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    _common(p)

    p = sub.add_parser(
        "run",
        help="the whole pipeline: form finding, design surface, k search, fabrication package",
        description="Form-find, planarize, fit the design surface, find the fewest sets of congruent "
        "elements that meet every tolerance, and write the package (default exports/<case>/).",
    )
    _add_input_args(p)
    _add_run_args(p)
    p.add_argument("--out", metavar="DIR", help="package folder (default exports/<name>)")
    p.add_argument("--force", action="store_true", help="replace an existing package")
    p.add_argument(
        "--no-brep", action="store_true", help="skip the STEP/IGES files (manifest and meshes only)"
    )
    _common(p)

    p = sub.add_parser(
        "export", help="write the B-rep files of a package from its manifest (re-export)"
    )
    p.add_argument("manifest", metavar="MANIFEST", help="manifest.json (or its folder)")
    p.add_argument("--out", metavar="DIR", help="package folder (default: the manifest's folder)")
    p.add_argument("--force", action="store_true", help="replace an existing package")
    _common(p)

    p = sub.add_parser(
        "inspect",
        help="read a package back with OCCT, re-measure it and compare with its manifest",
    )
    p.add_argument("folder", metavar="DIR", help="package folder")
    p.add_argument("--no-iges", action="store_true", help="skip reading assembly.igs back")
    _common(p)

    p = sub.add_parser("bench", help="benchmarks; results go to docs/benchmarks.md")
    p.add_argument("what", choices=["formfind", "run"], help="which benchmark")
    p.add_argument("--variants", nargs="*", help="run: default cong3 cong10 paper (default: all)")
    p.add_argument("--max-seconds", type=float, help="run: time budget of each search")
    p.add_argument(
        "--cases", nargs="*", help="cases to run (default: all, plus c2 at levels 4 and 5)"
    )
    p.add_argument("--md", metavar="FILE", help="write the markdown table there too")
    _common(p)
    return ap


def _shell_input(args):
    from .inputs import load_case, load_mesh_file

    if args.case and args.mesh:
        raise InputError("give either a CASE or --mesh FILE.obj, not both")
    if args.mesh:
        return load_mesh_file(args.mesh, args.supports, level=args.level)
    if args.supports:
        raise InputError("--supports applies to --mesh; a built-in case has its own supports")
    from .cases import DEFAULT_CASE

    return load_case(args.case or DEFAULT_CASE, args.level)


def _formfind_options(args, shell):
    from .formfind import FormFindOptions

    rise = args.rise if args.rise is not None else shell.rise_m
    if rise is None:
        raise InputError("a plan from a file needs --rise M (height of the highest vertex, metres)")
    return FormFindOptions(solver=args.solver, rise_m=rise)


def cmd_cases(args) -> int:
    from .cases import case_names, get_case

    print(f"{'case':10s} {'N':>6s}  {'g':>2s}  description")
    for name in case_names():
        c = get_case(name)
        print(f"{name:10s} {c.n_faces:6d}  {c.symmetry_g:2d}  {c.description}")
    print("(c2-<48*4^L> for any level L, e.g. c2-12288; g: proper symmetries)")
    return 0


def cmd_formfind(args) -> int:
    from .outdir import check_writable, staged_directory
    from .outputs import write_formfind
    from .pipeline import run_formfind
    from .progress import Progress

    shell = _shell_input(args)
    options = _formfind_options(args, shell)
    out = Path(args.out) if args.out else Path("exports") / f"{shell.name}-formfind"
    check_writable(out, args.force)
    progress = Progress(enabled=False if args.quiet else None)
    stage = run_formfind(shell, options, progress)
    with staged_directory(out, args.force) as tmp:
        write_formfind(tmp, stage)
        (tmp / "fabshell.log").write_text(progress.text(), encoding="utf-8")
    s = stage.summary()
    progress.done("done")
    print(
        f"{shell.name}: N={s['n_faces']} l_avg={s['mean_edge_length_m']:.3f} m "
        f"rise={s['rise_m']:.3f} m {s['formfind']['solver']} it={s['formfind']['iterations']} "
        f"residual={s['formfind']['residual']:.2e} planarity={s['max_planarity_mm']:.2e} mm "
        f"({s['timings_s']['formfind']:.2f} s + {s['timings_s']['planarize']:.2f} s) -> {out}"
    )
    if not (stage.relaxed.converged and stage.planar.converged):
        raise ConvergenceError(
            f"written to {out}, but "
            + (
                "form finding did not converge"
                if not stage.relaxed.converged
                else "planarization did not converge"
            )
        )
    return 0


def _run_parameters(args):
    from .params import PARAMETERS, RunParameters

    values = {}
    for key in PARAMETERS:
        v = getattr(args, key, None)
        if v is not None:
            values[key] = v
    return RunParameters.from_dict(values, "command line")


def cmd_run(args) -> int:
    from .errors import ConvergenceError
    from .outdir import check_writable, staged_directory
    from .package import summary_line, write_package
    from .pipeline import run_shell
    from .progress import Progress

    shell = _shell_input(args)
    params = _run_parameters(args)
    ff = _formfind_options(args, shell)
    out = Path(args.out) if args.out else Path("exports") / shell.name
    check_writable(out, args.force)
    progress = Progress(enabled=False if args.quiet else None)
    result = run_shell(shell, params, ff, progress)
    with staged_directory(out, args.force) as tmp:
        manifest = write_package(
            tmp, result, progress.text(), brep=not args.no_brep, progress=progress
        )
    progress.done("package written")
    print(summary_line(manifest))
    print(f"k: {manifest['k_established']}")
    print(f"package: {out}")
    if not manifest["feasible"]:
        raise ConvergenceError(
            f"no k met every tolerance; the package holds the best k found ({manifest['k']}); "
            f"failing: {', '.join(manifest['failing'])}"
        )
    return 0


def cmd_export(args) -> int:
    import shutil

    from .export import write_brep
    from .manifest import load_manifest
    from .outdir import check_writable, staged_directory
    from .outputs import write_json
    from .progress import Progress

    src = Path(args.manifest)
    src_dir = src if src.is_dir() else src.parent
    manifest = load_manifest(src)
    out = Path(args.out) if args.out else src_dir
    force = args.force or out.resolve() == src_dir.resolve()
    if out.resolve() != src_dir.resolve():
        check_writable(out, args.force)
    progress = Progress(enabled=False if args.quiet else None)
    with staged_directory(out, force) as tmp:
        for sub_name in ("mesh", "report"):
            if (src_dir / sub_name).is_dir():
                shutil.copytree(src_dir / sub_name, tmp / sub_name)
        if (src_dir / "fabshell.log").is_file():
            shutil.copy2(src_dir / "fabshell.log", tmp / "fabshell.log")
        manifest["files"] = write_brep(tmp, manifest, progress=progress)
        write_json(tmp / "manifest.json", manifest)
    progress.done("exported")
    print(f"{len(manifest['elements'])} solids, {len(manifest['clusters'])} molds -> {out}")
    return 0


def cmd_inspect(args) -> int:
    from .errors import InspectionError
    from .inspect import inspect_package
    from .progress import Progress

    progress = Progress(enabled=False if args.quiet else None)
    ins = inspect_package(args.folder, iges=not args.no_iges, progress=progress)
    progress.done("inspected")
    print(ins.table())
    if not ins.passed:
        bad = [c.name for c in ins.checks if not c.passed]
        raise InspectionError(f"{args.folder}: {len(bad)} check(s) failed: {'; '.join(bad)}")
    return 0


def cmd_bench(args) -> int:
    from .bench import bench_formfind, bench_run

    if args.what == "run":
        return bench_run(
            args.cases, args.variants, args.md, quiet=args.quiet, max_seconds=args.max_seconds
        )
    return bench_formfind(args.cases, args.md, quiet=args.quiet)


COMMANDS = {
    "cases": cmd_cases,
    "formfind": cmd_formfind,
    "run": cmd_run,
    "export": cmd_export,
    "inspect": cmd_inspect,
    "bench": cmd_bench,
}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return 0
    try:
        return COMMANDS[args.command](args)
    except FabshellError as exc:
        if getattr(args, "verbose", False):
            traceback.print_exc()
        print(f"fabshell: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("fabshell: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
