"""``fabshell`` command line: a thin layer over the Python API.

Every command validates its input before it writes anything; a user error
prints one line ``fabshell: error: ...`` and exits non-zero (2 for bad
input; see :mod:`fabshell.errors`); ``--verbose`` shows the traceback.

Why one module of ~620 lines: the argparse definitions of every command
and their thin command functions, no geometry; the parameter options are
already derived from :data:`fabshell.params.PARAMETERS`.  Issue 25 splits
the commands (run, inspect/export/report, bench, init) into modules of
their own.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

from . import __version__
from .errors import ConvergenceError, FabshellError, InputError


def _edges_or_auto(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number of edges or auto, got {text!r}"
        ) from None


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
    p.add_argument("--level", type=int, help="extra subdivision levels (default 0)")
    p.add_argument(
        "--release-corners",
        type=_edges_or_auto,
        nargs="?",
        const="auto",
        metavar="EDGES",
        help="free the supports at corners where planar quads would lie flat, and those within "
        "EDGES boundary edges of them (no number: auto, 2 edges, or 1 where 2 would free most "
        "of the supports)",
    )
    p.add_argument(
        "--rise",
        type=float,
        metavar="M",
        help="rise of the highest vertex, metres (a plan from a file: 0.2 x its shorter "
        "extent in plan)",
    )
    p.add_argument(
        "--solver",
        choices=["newton", "dr"],
        help="form finding: newton (fast, default) or dr (the paper's explicit relaxation)",
    )


def _add_run_args(p: argparse.ArgumentParser) -> None:
    """The options of every run parameter, from :data:`fabshell.params.PARAMETERS`
    (each a design-file key of the same name)."""
    from .params import PARAMETERS

    g = p.add_argument_group("parameters (docs/parameters.md; defaults: SPEC section 7)")
    for key, par in PARAMETERS.items():
        if par.flag is None:
            continue
        if isinstance(par.default, bool):
            off = par.flag.startswith("--no-")
            g.add_argument(
                par.flag,
                dest=key,
                action="store_false" if off else "store_true",
                default=None,
                help=f"{par.help} (default: {'on; this option turns it off' if off else 'off'})",
            )
            continue
        unit = f" {par.unit}" if par.unit else ""
        g.add_argument(
            par.flag,
            dest=key,
            type=None if par.choices else type(par.default),
            choices=par.choices,
            metavar=par.metavar or (par.unit.upper().replace("/", "_") or None),
            help=f"{par.help} (default {par.default}{unit})",
        )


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
    p.add_argument(
        "--formfound",
        action="store_true",
        default=None,
        help="--mesh is a shell form-found elsewhere (Rhino/Kangaroo, COMPAS): start at planarization",
    )
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        help="a design file (fabshell init); options given here win",
    )
    p.add_argument(
        "--start-from",
        metavar="PACKAGE",
        help="start the k search from this package's sets and geometry (a run of the same "
        "shell at stricter tolerances): k never ends above its k",
    )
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

    p = sub.add_parser("report", help="(re)write report/ of a package from its manifest")
    p.add_argument("folder", metavar="DIR", help="package folder")
    _common(p)

    p = sub.add_parser("init", help="write a commented design.toml with every parameter")
    p.add_argument("path", metavar="FILE", nargs="?", default="design.toml")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    _common(p)

    p = sub.add_parser("bench", help="benchmarks; results go to docs/benchmarks.md")
    p.add_argument(
        "what",
        choices=["formfind", "run", "export", "optimizer", "plans"],
        help="which benchmark (plans: the user-plan corpus through the CLI and inspect)",
    )
    p.add_argument(
        "--resume", action="store_true", help="run: keep rows of bench/out/run.json, add missing"
    )
    p.add_argument("--json", metavar="FILE", help="run: rows file (default bench/out/run.json)")
    p.add_argument(
        "--variants", nargs="*", help="run: default cong3 cong10 paper paths (default: all)"
    )
    p.add_argument("--max-seconds", type=float, help="run: time budget of each search")
    p.add_argument(
        "--cases", nargs="*", help="cases to run (default: all, plus c2 at levels 4 and 5)"
    )
    p.add_argument("--md", metavar="FILE", help="write the markdown table there too")
    _common(p)
    return ap


def _config(args) -> dict:
    """The design file given with --config (``{}`` without one)."""
    path = getattr(args, "config", None)
    if not path:
        return {}
    from .io.config import read_config

    return read_config(path)


def _pick(cli_value, cfg: dict, section: str, key: str, default=None):
    """A command-line value if given, else the design file's, else the default."""
    if cli_value is not None:
        return cli_value
    return cfg.get(section, {}).get(key, default)


def _shell_input(args, cfg: dict | None = None):
    from .io.inputs import load_case, load_mesh_file

    cfg = cfg or {}
    case = _pick(args.case, cfg, "input", "case")
    mesh = _pick(args.mesh, cfg, "input", "mesh")
    if args.case is None and args.mesh is not None:
        case = None  # the command line chose a mesh over the design file's case
    if args.mesh is None and args.case is not None:
        mesh = None
    supports = _pick(args.supports, cfg, "input", "supports")
    level = _pick(args.level, cfg, "input", "level", 0)
    release = _pick(getattr(args, "release_corners", None), cfg, "input", "release_corners", 0)
    formfound = bool(
        _pick(getattr(args, "formfound", None) or None, cfg, "input", "formfound", False)
    )
    if case and mesh:
        raise InputError("give either a CASE or --mesh FILE.obj, not both")
    if mesh:
        return load_mesh_file(
            mesh, supports, level=level, formfound=formfound, release_corners=release
        )
    if release:
        raise InputError(
            "--release-corners applies to --mesh; a built-in case has its own supports"
        )
    if supports:
        raise InputError("--supports applies to --mesh; a built-in case has its own supports")
    if formfound:
        raise InputError("--formfound applies to --mesh (a shell form-found elsewhere)")
    from .io.cases import DEFAULT_CASE

    return load_case(case or DEFAULT_CASE, level)


def _formfind_options(args, shell, cfg: dict | None = None):
    from .shape.formfind import FormFindOptions

    cfg = cfg or {}
    rise = _pick(args.rise, cfg, "formfind", "rise_m", shell.rise_m)
    if rise is None and not shell.source.get("formfound"):
        from .io.inputs import DEFAULT_RISE_FRACTION, default_rise_m

        rise = default_rise_m(shell.mesh)
        print(
            f"rise: {rise:.3g} m (the default for a plan: {DEFAULT_RISE_FRACTION:g} x its shorter "
            "extent in plan; --rise M to choose)"
        )
    ff = cfg.get("formfind", {})
    return FormFindOptions(
        solver=_pick(args.solver, cfg, "formfind", "solver", "newton"),
        rise_m=rise,
        rest_length_factor=ff.get("rest_length_factor", 1.0),
        stiffness=ff.get("stiffness", 1.0),
    )


def effective_config(shell, ff, params, out: Path, brep: bool, start_from=None) -> dict:
    """The design file that re-runs this package exactly."""
    from .io.config import RUN_SECTIONS

    src = shell.source
    inp = {"level": src.get("level", 0)}
    if "case" in src:
        inp["case"] = src["case"]
    else:
        supports = [
            str(Path(r).resolve()) if r.lower().endswith(".json") else r for r in src["supports"]
        ]
        inp.update(
            mesh=str(Path(src["mesh_file"]).resolve()),
            supports=supports,
            formfound=bool(src.get("formfound")),
            release_corners=src.get("release_corners_edges", 0),
        )
    if start_from:
        inp["start_from"] = str(Path(start_from).resolve())
    values = params.to_dict()
    doc = {
        "input": inp,
        "formfind": {
            "rise_m": ff.rise_m,
            "solver": ff.solver.value,
            "rest_length_factor": ff.rest_length_factor,
            "stiffness": ff.stiffness,
        },
    }
    for section, keys in RUN_SECTIONS.items():
        doc[section] = {k: values[k] for k in keys}
    doc["output"] = {"out": str(Path(out).resolve()), "brep": brep}
    return doc


def cmd_cases(args) -> int:
    from .io.cases import case_names, get_case

    print(f"{'case':10s} {'N':>6s}  {'g':>2s}  description")
    for name in case_names():
        c = get_case(name)
        print(f"{name:10s} {c.n_faces:6d}  {c.symmetry_g:2d}  {c.description}")
    print("(c2-<48*4^L> for any level L, e.g. c2-12288; g: proper symmetries)")
    return 0


def cmd_formfind(args) -> int:
    from .core.progress import Progress
    from .io.outdir import check_writable, staged_directory
    from .io.outputs import write_formfind
    from .pipeline import run_formfind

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


def _run_parameters(args, cfg: dict | None = None):
    from .io.config import run_values
    from .params import PARAMETERS, RunParameters

    values = run_values(cfg or {})
    if getattr(args, "config", None):
        RunParameters.from_dict(values, args.config)  # name the design file in its errors
    for key in PARAMETERS:
        v = getattr(args, key, None)
        if v is not None:
            values[key] = v
    return RunParameters.from_dict(values, "command line")


def cmd_run(args) -> int:
    from .core.progress import Progress
    from .errors import BRepError, ConvergenceError
    from .io.config import dump
    from .io.outdir import check_writable, staged_directory
    from .io.package import summary_line, write_package
    from .pipeline import run_shell

    cfg = _config(args)
    shell = _shell_input(args, cfg)
    params = _run_parameters(args, cfg)
    ff = _formfind_options(args, shell, cfg)
    out_cfg = cfg.get("output", {})
    out = Path(_pick(args.out, cfg, "output", "out", None) or Path("exports") / shell.name)
    brep = False if args.no_brep else bool(out_cfg.get("brep", True))
    check_writable(out, args.force)
    start_from = _pick(args.start_from, cfg, "input", "start_from", None)
    start = None
    if start_from:
        from .errors import InspectionError
        from .io.manifest import load_manifest, warm_start_from_manifest

        try:
            start = warm_start_from_manifest(load_manifest(start_from), str(start_from))
        except InspectionError as exc:
            raise InputError(f"--start-from: {exc}") from exc
    progress = Progress(enabled=False if args.quiet else None)
    result = run_shell(shell, params, ff, progress, start=start)
    effective = effective_config(shell, ff, params, out, brep, start_from)
    try:
        with staged_directory(out, args.force) as tmp:
            manifest = write_package(
                tmp, result, progress.text(), brep=brep, progress=progress, effective=effective
            )
            (tmp / "design.toml").write_text(dump(effective), encoding="utf-8")
    except BRepError as exc:
        if result.metrics.feasible:
            raise
        # No k met the tolerances and the best one's elements cannot be built (a
        # degenerate face, say): that is the answer, not a failure of the export.
        raise ConvergenceError(
            f"no k met every tolerance (failing: {', '.join(result.metrics.failing())}); "
            f"the best k found ({result.search.k}) has an element OCCT cannot build "
            f"({exc}), so no package was written; {result.search.established}"
        ) from exc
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

    from .cad.export import write_brep
    from .core.progress import Progress
    from .io.manifest import load_manifest
    from .io.outdir import check_writable, staged_directory
    from .io.outputs import write_json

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
    from .core.progress import Progress
    from .errors import InspectionError
    from .io.inspection import inspect_package

    progress = Progress(enabled=False if args.quiet else None)
    ins = inspect_package(args.folder, iges=not args.no_iges, progress=progress)
    progress.done("inspected")
    print(ins.table())
    if not ins.passed:
        bad = [c.name for c in ins.checks if not c.passed]
        raise InspectionError(f"{args.folder}: {len(bad)} check(s) failed: {'; '.join(bad)}")
    return 0


def cmd_report(args) -> int:
    import shutil
    import tempfile

    from .errors import ExportError
    from .io.report import write_report

    folder = Path(args.folder)
    if not (folder / "manifest.json").is_file():
        raise InputError(f"{folder} is not a package (no manifest.json)")
    # build the new report aside, then swap it in: whole or not at all
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        from .io.manifest import load_manifest

        man = load_manifest(folder)
        write_report(Path(tmp), man)
        old = folder / "report"
        if old.exists():
            try:
                shutil.rmtree(old)
            except OSError as exc:
                raise ExportError(f"cannot replace {old}: {exc}") from exc
        shutil.move(str(Path(tmp) / "report"), str(old))
    for p in sorted((folder / "report").iterdir()):
        print(p)
    return 0


def cmd_init(args) -> int:
    from .errors import ExportError
    from .io.config import template

    path = Path(args.path)
    if path.exists() and not args.force:
        raise ExportError(f"{path} already exists; pass --force to replace it")
    path.write_text(template(), encoding="utf-8")
    print(f"wrote {path}: edit it, then run `fabshell run --config {path}`")
    return 0


def cmd_bench(args) -> int:
    from .bench.export import bench_export
    from .bench.formfind import bench_formfind
    from .bench.optimizer import bench_optimizer
    from .bench.runs import bench_run

    if args.what == "run":
        return bench_run(
            args.cases,
            args.variants,
            args.md,
            quiet=args.quiet,
            max_seconds=args.max_seconds,
            resume=args.resume,
            json_path=args.json,
        )
    if args.what == "export":
        return bench_export(args.cases, args.md, quiet=args.quiet)
    if args.what == "optimizer":
        return bench_optimizer(args.cases, args.md, quiet=args.quiet)
    if args.what == "plans":
        from .bench.plans import bench_plans

        return bench_plans(args.md, quiet=args.quiet, max_seconds=args.max_seconds or 20.0)
    return bench_formfind(args.cases, args.md, quiet=args.quiet)


COMMANDS = {
    "cases": cmd_cases,
    "formfind": cmd_formfind,
    "run": cmd_run,
    "export": cmd_export,
    "inspect": cmd_inspect,
    "report": cmd_report,
    "init": cmd_init,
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
    except Exception as exc:  # a geometry the code cannot handle: never a bare traceback
        if getattr(args, "verbose", False):
            traceback.print_exc()
        from .core.progress import last_stage

        stage = last_stage()
        where = f" during {stage!r}" if stage else ""
        print(
            f"fabshell: internal error{where}: {type(exc).__name__}: {exc}. The input reached a "
            "case fabshell does not handle; --verbose shows the traceback (please report it "
            "with the input)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


def parameter_table() -> str:
    """The parameter reference of docs/parameters.md: every design-file key with its
    command-line option, default, unit, allowed range and meaning (kept in sync by a test)."""
    from .io.config import SECTIONS, _section_keys
    from .params import PARAMETERS

    run = build_parser()._subparsers._group_actions[0].choices["run"]
    option = {}
    for act in run._actions:
        if act.option_strings:
            option[act.dest] = act.option_strings[-1]
        elif act.dest == "case":
            option["case"] = "CASE (positional)"
    option.update(rise_m=option.get("rise"), out=option.get("out"), brep="--no-brep (off)")
    lines = []
    for section in SECTIONS:
        lines += [
            f"### [{section}]",
            "",
            "| key | option | default | unit | allowed | meaning |",
            "|---|---|---|---|---|---|",
        ]
        for key, (default, help_) in _section_keys(section).items():
            unit = allowed = ""
            if key in PARAMETERS:
                lo, hi, unit = PARAMETERS[key][1:4]
                if lo is not None:
                    allowed = f"{lo} to {hi}" if isinstance(hi, int) else f"{lo:g} to {hi:g}"
            allowed = allowed or {
                "bevel_mode": "mold, prism, exact",
                "criteria": "fabshell, paper",
                "solver": "newton, dr",
                "level": "0 to 8",
                "allow_flip": "true, false",
                "fairing": "true, false",
                "formfound": "true, false",
                "brep": "true, false",
                "rise_m": "> 0",
                "rest_length_factor": "> 0",
                "stiffness": "> 0",
            }.get(key, "")
            if key == "rise_m":
                unit = "m"
            shown = "-" if default is None else f"`{default}`"
            opt = option.get(key) or "-"
            lines.append(f"| `{key}` | `{opt}` | {shown} | {unit} | {allowed} | {help_} |")
        lines.append("")
    return "\n".join(lines)
