"""The commands, each a thin function over the Python API: ``cases``, ``formfind``,
``run``, ``export``, ``inspect``, ``report``, ``init``, ``bench``.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path

from ..errors import ConvergenceError, InputError
from .arguments import (
    _config,
    _formfind_options,
    _pick,
    _shell_input,
    effective_config,
    run_parameters,
)


def cmd_cases(args) -> int:
    from ..io.cases import case_names, get_case

    print(f"{'case':10s} {'N':>6s}  {'g':>2s}  description")
    for name in case_names():
        c = get_case(name)
        print(f"{name:10s} {c.n_faces:6d}  {c.symmetry_g:2d}  {c.description}")
    print("(c2-<48*4^L> for any level L, e.g. c2-12288; g: proper symmetries)")
    return 0


def cmd_formfind(args) -> int:
    from ..core.progress import Progress
    from ..io.outdir import check_writable, staged_directory
    from ..io.outputs import write_formfind
    from ..pipeline import run_formfind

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


def cmd_run(args) -> int:
    from ..core.progress import Progress
    from ..errors import BRepError, ConvergenceError
    from ..io.config import dump
    from ..io.outdir import check_writable, staged_directory
    from ..io.package import summary_line, write_package
    from ..pipeline import run_shell

    cfg = _config(args)
    params = run_parameters(args, cfg)  # a bad value in the design file first, by name
    shell = _shell_input(args, cfg)
    ff = _formfind_options(args, shell, cfg)
    out_cfg = cfg.get("output", {})
    out = Path(_pick(args.out, cfg, "output", "out", None) or Path("exports") / shell.name)
    brep = False if args.no_brep else bool(out_cfg.get("brep", True))
    check_writable(out, args.force)
    start_from = _pick(args.start_from, cfg, "input", "start_from", None)
    start = None
    if start_from:
        from ..errors import InspectionError
        from ..io.manifest import load_manifest, warm_start_from_manifest

        try:
            start = warm_start_from_manifest(load_manifest(start_from), str(start_from))
        except InspectionError as exc:
            raise InputError(f"--start-from: {exc}") from exc
    resume = None
    if getattr(args, "resume", None):
        from ..io.journal import read_journal

        resume = read_journal(args.resume)
    progress = Progress(enabled=False if args.quiet else None)
    result = run_shell(shell, params, ff, progress, start=start, resume=resume)
    effective = effective_config(shell, ff, params, out, brep, start_from)
    try:
        with staged_directory(out, args.force) as tmp:
            manifest = write_package(
                tmp, result, progress.text(), brep=brep, progress=progress, effective=effective
            )
            (tmp / "design.toml").write_text(dump(effective), encoding="utf-8")
            if getattr(args, "fea", False):
                from ..fea import write_fea_folder

                (tmp / "fea").mkdir()
                model = write_fea_folder(tmp / "fea", manifest)
                progress(f"fea: {len(model.mesh.nodes)} nodes, {len(model.mesh.cells)} cells")
    except BRepError as exc:
        if result.metrics.feasible:
            raise
        # No k met the tolerances and the best one's elements cannot be built (a
        # degenerate face, say): that is the answer, not a failure of the export.
        failing = ", ".join(result.metrics.failing())
        if result.search.feasible:  # the search's solids passed; the set-back ones do not
            raise ConvergenceError(
                f"the search's answer (k = {result.search.k}) met every tolerance, but its "
                f"elements set back for the {params.joint_mm:g} mm joints fail {failing}, and "
                f"OCCT cannot build one ({exc}), so no package was written; a narrower "
                "--joint-mm keeps the small elements whole"
            ) from exc
        raise ConvergenceError(
            f"no k met every tolerance (failing: {failing}); "
            f"the best k found ({result.search.k}) has an element OCCT cannot build "
            f"({exc}), so no package was written; {result.search.established}"
        ) from exc
    progress.done("package written")
    print(summary_line(manifest))
    print(f"k: {manifest['k_established']}")
    print(f"package: {out}")
    nodes = (manifest.get("joints") or {}).get("nodes") or {}
    if nodes.get("trimmed_mold_corners"):
        print(
            f"corners: {nodes['trimmed_mold_corners']} mold corners trimmed at nodes "
            f"({nodes['trimmed_element_corners']} element corners, chamfers up to "
            f"{nodes['trim_max_mm']:.1f} mm), so that elements meeting there do not "
            "interpenetrate; drawings/ and molds.csv give them"
        )
    if not manifest["feasible"]:
        failing = ", ".join(manifest["failing"])
        if result.search.feasible:  # what fails is measured on the final solids only
            j = manifest.get("joints") or {}
            raise ConvergenceError(
                f"the search's answer (k = {manifest['k']}) met the tolerances it keeps, but "
                f"the package fails {failing}"
                + _overlap_note(j, manifest["failing"])
                + f"; the package is written for inspection; failing: {failing}"
            )
        raise ConvergenceError(
            f"no k met every tolerance; the package holds the best k found ({manifest['k']}); "
            f"failing: {failing}"
        )
    return 0


def _overlap_note(joints: dict, failing: list) -> str:
    """What overlaps, for the message of a package that fails ``joints_overlap``."""
    if "joints_overlap" not in failing:
        return ""
    parts = []
    if joints.get("interpenetrating"):
        parts.append(
            f"{joints['interpenetrating']} pairs of neighbours overlap, the deepest "
            f"{joints['depth_max_mm']:.3g} mm: an element's body inside its neighbour's, which "
            "no setback mends"
        )
    nodes = joints.get("nodes") or {}
    if nodes.get("interpenetrating"):
        parts.append(
            f"{nodes['interpenetrating']} pairs of elements meeting at a node only overlap, the "
            f"deepest {nodes['depth_max_mm']:.3g} mm, which no corner trim within a quarter of "
            "the edge (and none at a reflex corner) keeps apart (manifest.json joints.nodes)"
        )
    return f" ({'; '.join(parts)})" if parts else ""


def cmd_export(args) -> int:
    import shutil

    from ..core.progress import Progress
    from ..io.manifest import load_manifest
    from ..io.outdir import check_writable, staged_directory
    from ..io.outputs import write_json
    from ..io.package import write_fabrication_files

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
        manifest["files"] = write_fabrication_files(tmp, manifest, progress=progress)
        write_json(tmp / "manifest.json", manifest)
    progress.done("exported")
    print(f"{len(manifest['elements'])} solids, {len(manifest['clusters'])} molds -> {out}")
    return 0


def cmd_inspect(args) -> int:
    from ..core.progress import Progress
    from ..errors import InspectionError
    from ..io.inspection import inspect_package

    progress = Progress(enabled=False if args.quiet else None)
    ins = inspect_package(
        args.folder, iges=not args.no_iges, progress=progress, overlaps=not args.no_overlaps
    )
    progress.done("inspected")
    print(ins.table())
    if not ins.passed:
        bad = [c.name for c in ins.checks if not c.passed]
        raise InspectionError(f"{args.folder}: {len(bad)} check(s) failed: {'; '.join(bad)}")
    return 0


def fea_options(args):
    """The :class:`~fabshell.fea.FeaOptions` of the ``--divisions ...`` options given."""
    from ..fea.options import CONTACT_CELL, FEA_PARAMETERS, FeaOptions

    given = {k: getattr(args, f"fea_{k}") for k in FEA_PARAMETERS}
    if given["joint"] == "contact" and given["cell"] is None:
        given["cell"] = CONTACT_CELL  # the cell contact converges with (fabshell.fea.contact)
    return FeaOptions(**{k: v for k, v in given.items() if v is not None})


@contextmanager
def terminate_as_interrupt():
    """SIGTERM handled as Ctrl-C while the block runs (the clean-ups of staged folders
    and child processes run; exit 130), the previous handler restored after it."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: leave the handler alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def cmd_fea(args) -> int:
    import shutil

    from ..core.progress import Progress
    from ..errors import ExportError, SolverError
    from ..fea import solve_model, write_fea_folder
    from ..io.manifest import load_manifest
    from ..io.outdir import staged_directory

    folder = Path(args.folder)
    if not (folder / "manifest.json").is_file():
        raise InputError(f"{folder} is not a package (no manifest.json)")
    options = fea_options(args)
    manifest = load_manifest(folder)
    progress = Progress(enabled=False if args.quiet else None)
    # built aside, then swapped in whole: an old fea/ stays until the new one is
    # complete, and a run stopped (Ctrl-C, SIGTERM) leaves neither half a folder
    # nor CalculiX running (fabshell.fea.ccx.run_ccx)
    with terminate_as_interrupt(), staged_directory(folder / "fea", force=True) as tmp:
        progress(f"fea: meshing {len(manifest['elements'])} elements ({options.cell})")
        model = write_fea_folder(tmp, manifest, options)
        progress(
            f"fea: {len(model.mesh.nodes)} nodes, {len(model.mesh.cells)} cells, "
            f"{len(model.contacts)} contacts tied, {len(model.support_nodes)} nodes held"
        )
        result = None
        if args.solve:
            progress("fea: running CalculiX")
            result = solve_model(tmp, model, picture=tmp / "fea_displacement.png")
            picture = tmp / "fea_displacement.png"
            if picture.exists():
                try:
                    (folder / "report").mkdir(exist_ok=True)
                    shutil.move(str(picture), str(folder / "report" / picture.name))
                except OSError as exc:
                    raise ExportError(f"cannot write {folder / 'report'}: {exc}") from exc
    progress.done("fea written")
    print(
        f"{folder / 'fea'}: model.inp, model.msh ({len(model.mesh.nodes)} nodes, "
        f"{len(model.mesh.cells)} {model.mesh.cell_type} cells, {len(model.contacts)} contacts)"
    )
    if result is not None:
        r = result
        print(
            f"self-weight {r.weight_n / 1e3:.2f} kN; support reactions "
            f"({r.reaction_n[0] / 1e3:.3f}, {r.reaction_n[1] / 1e3:.3f}, {r.reaction_n[2] / 1e3:.2f}) kN "
            f"(vertical off the weight by {r.reaction_error:.2e}); largest displacement "
            f"{r.max_displacement_m * 1e3:.3f} mm ({r.max_displacement_element}); principal stresses "
            f"{r.min_principal_pa / 1e6:.3f} MPa ({r.min_principal_element}) to "
            f"{r.max_principal_pa / 1e6:.3f} MPa ({r.max_principal_element}); ccx {r.ccx_seconds:.1f} s"
        )
        if r.stabilization_share is not None:
            print(
                f"note: the contact joints' stabilizing springs carry {r.stabilization_share:.1%} "
                "of the weight (at most; docs/fea.md)",
                file=sys.stderr,
            )
        if not r.reactions_complete:
            print(
                "note: with --joint tie the reactions are the held nodes' own: CalculiX does not "
                "say what its *TIE constraints carry into them (docs/fea.md)",
                file=sys.stderr,
            )
        elif r.reaction_error > 5e-3 or r.horizontal_error > 5e-3:
            raise SolverError(
                f"the support reactions do not balance the weight (vertical {r.reaction_error:.2%}, "
                f"horizontal {r.horizontal_error:.2%} of it): the model is wrong, please report it"
            )
    return 0


def cmd_report(args) -> int:
    import shutil
    import tempfile

    from ..errors import ExportError
    from ..io.report import write_report

    folder = Path(args.folder)
    if not (folder / "manifest.json").is_file():
        raise InputError(f"{folder} is not a package (no manifest.json)")
    # build the new report aside, then swap it in: whole or not at all
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        from ..io.manifest import load_manifest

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
    from ..errors import ExportError
    from ..io.config import template

    path = Path(args.path)
    if path.exists() and not args.force:
        raise ExportError(f"{path} already exists; pass --force to replace it")
    path.write_text(template(), encoding="utf-8")
    print(f"wrote {path}: edit it, then run `fabshell run --config {path}`")
    return 0


def cmd_bench(args) -> int:
    from ..bench.export import bench_export
    from ..bench.formfind import bench_formfind
    from ..bench.optimizer import bench_optimizer
    from ..bench.runs import bench_run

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
    if args.what == "polish":
        from ..bench.polish import bench_polish

        return bench_polish(args.cases, args.md, quiet=args.quiet)
    if args.what == "joints":
        from ..bench.joints import bench_joints

        return bench_joints(args.cases, args.md, quiet=args.quiet)
    if args.what == "fea":
        from ..bench.fea import bench_fea

        return bench_fea(args.cases, args.md, quiet=args.quiet)
    if args.what == "plans":
        from ..bench.plans import bench_plans

        return bench_plans(args.md, quiet=args.quiet, max_seconds=args.max_seconds or 120.0)
    if args.what == "dask":
        from ..bench.dask import bench_dask

        return bench_dask(args.cases, args.md, quiet=args.quiet)
    if args.what == "local":
        from ..bench.local import bench_local

        return bench_local(args.cases, args.md, quiet=args.quiet)
    if args.what == "big":
        from ..bench.big import SEARCH_SECONDS, bench_big

        return bench_big(args.md, quiet=args.quiet, max_seconds=args.max_seconds or SEARCH_SECONDS)
    if args.what == "files":
        from ..bench.files import bench_files

        return bench_files(args.cases, args.md, quiet=args.quiet)
    return bench_formfind(args.cases, args.md, quiet=args.quiet)
