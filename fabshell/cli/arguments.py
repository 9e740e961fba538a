"""From parsed arguments and a design file to fabshell's inputs: the shell, the
form-finding options, the run parameters (command line over design file over
defaults), and the effective configuration a package records.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError


def _config(args) -> dict:
    """The design file given with --config (``{}`` without one)."""
    path = getattr(args, "config", None)
    if not path:
        return {}
    from ..io.config import read_config

    return read_config(path)


def _pick(cli_value, cfg: dict, section: str, key: str, default=None):
    """A command-line value if given, else the design file's, else the default."""
    if cli_value is not None:
        return cli_value
    return cfg.get(section, {}).get(key, default)


def _shell_input(args, cfg: dict | None = None):
    from ..io.inputs import load_case, load_mesh_file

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
        raise InputError("give either a CASE or --mesh FILE, not both")
    if mesh:
        shell = load_mesh_file(
            mesh, supports, level=level, formfound=formfound, release_corners=release
        )
        _tell_input(shell)
        return shell
    if release:
        raise InputError(
            "--release-corners applies to --mesh; a built-in case has its own supports"
        )
    if supports:
        raise InputError("--supports applies to --mesh; a built-in case has its own supports")
    if formfound:
        raise InputError("--formfound applies to --mesh (a shell form-found elsewhere)")
    if not case:
        from ..io.cases import case_names

        raise InputError(
            "give what to run: a built-in case (one of "
            f"{', '.join(case_names())}, e.g. c2-48), your own plan "
            "(`--mesh plan.obj --supports boundary-except-corners`), or a design file "
            "(`--config design.toml`, from `fabshell init`); docs/tutorial.md shows each"
        )
    return load_case(case, level)


def _tell_input(shell) -> None:
    """What reading the plan changed or found, on stderr: the repairs, the released
    corners, the warnings (each also in the manifest's ``source`` and summary.md)."""
    import sys

    src = shell.source
    for line in (src.get("repairs") or {}).get("lines") or []:
        print(f"{src['mesh_file']}: {line}", file=sys.stderr)
    released = src.get("released_supports") or []
    if released:
        from ..errors import format_ids

        print(
            f"corners released: {len(released)} supports became free "
            f"(vertices {format_ids(released)} of the plan)",
            file=sys.stderr,
        )
    for w in src.get("warnings") or []:
        print(f"warning: {w}", file=sys.stderr)


def _formfind_options(args, shell, cfg: dict | None = None):
    from ..shape.formfind import FormFindOptions

    cfg = cfg or {}
    rise = _pick(args.rise, cfg, "formfind", "rise_m", shell.rise_m)
    if rise is None and not shell.source.get("formfound"):
        from ..io.inputs import DEFAULT_RISE_FRACTION, default_rise_m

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
    from ..io.config import RUN_SECTIONS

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


def run_parameters(args, cfg: dict | None = None):
    from ..io.config import run_values
    from ..params import PARAMETERS, RunParameters

    values = run_values(cfg or {})
    if getattr(args, "config", None):
        RunParameters.from_dict(values, args.config)  # name the design file in its errors
    for key in PARAMETERS:
        v = getattr(args, key, None)
        if v is not None:
            values[key] = v
    return RunParameters.from_dict(values, "command line")
