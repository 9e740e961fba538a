"""Design files: every parameter of ``fabshell run`` in one TOML file.

``fabshell init design.toml`` writes a commented template with units and
defaults; ``fabshell run --config design.toml`` reads it (options given on
the command line win).  Every package holds ``design.toml`` with the
effective parameters of its run, so a package can be re-run exactly.

Unknown sections or keys, wrong types and out-of-range values are errors
that name the key, the value and what is allowed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import InputError
from ..params import PARAMETERS, Parameter

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The design file's keys besides the run parameters (params.PARAMETERS), each one
# record: its default, range, unit, meaning and command-line option.
INPUT_KEYS = {
    "case": Parameter(
        "c2-48",
        None,
        None,
        "",
        "built-in case (fabshell cases), or leave out and give mesh",
        "CASE",
    ),
    "mesh": Parameter(
        None,
        None,
        None,
        "",
        "a quad mesh from a file (OBJ): a plan at z = 0, or a form-found shell with formfound = true",
        "--mesh",
    ),
    "supports": Parameter(
        None,
        None,
        None,
        "",
        'support rules for mesh, e.g. ["boundary"], ["sides:ymin,ymax"], ["supports.json"]',
        "--supports",
    ),
    "level": Parameter(0, 0, 8, "", "extra subdivision levels", "--level"),
    "release_corners": Parameter(
        0,
        None,
        None,
        "",
        "with a support rule for mesh: free the supports at corners where planar quads would "
        'lie flat, and those within this many boundary edges of them (0: none; "auto": 2, or 1 '
        "where 2 would free most of the supports)",
        "--release-corners",
    ),
    "formfound": Parameter(
        False,
        None,
        None,
        "",
        "the mesh is already form-found (3D): start at planarization",
        "--formfound",
    ),
    "start_from": Parameter(
        None,
        None,
        None,
        "",
        "a package of the same shell (e.g. at stricter tolerances) the k search starts from",
        "--start-from",
    ),
}
FORMFIND_KEYS = {
    "rise_m": Parameter(
        None,
        None,
        None,
        "m",
        "rise of the highest vertex, m (cases have their own; a plan from a file: 0.2 x its "
        "shorter extent in plan)",
        "--rise",
        allowed="> 0",
    ),
    "solver": Parameter(
        "newton",
        None,
        None,
        "",
        "newton (fast) or dr (the paper's explicit relaxation)",
        "--solver",
        choices=("newton", "dr"),
    ),
    "rest_length_factor": Parameter(
        1.0, None, None, "", "spring rest length / plan length", allowed="> 0"
    ),
    "stiffness": Parameter(1.0, None, None, "", "spring stiffness k (uniform)", allowed="> 0"),
}
OUTPUT_KEYS = {
    "out": Parameter(None, None, None, "", "package folder (default exports/<name>)", "--out"),
    "brep": Parameter(True, None, None, "", "write the STEP/IGES files", "--no-brep"),
}
RUN_SECTIONS = {
    "shape": ["fairing", "tol_form_kept", "allow_below_ground"],
    "elements": ["thickness_m", "joint_mm", "bevel_mode"],
    "tolerances": [
        "criteria",
        "tol_congruence_mm",
        "tol_planar_mm",
        "tol_surface_m",
        "tol_facing_rad",
        "tol_volume_spread",
        "tol_overlap_um",
        "tol_joint_open_mm",
        "tol_bearing",
    ],
    "search": [
        "seed",
        "allow_flip",
        "max_seconds",
        "max_attempts",
        "workers",
        "search_paths",
        "guarded_merges",
        "local_merges",
        "scheduler",
        "w_similarity",
        "w_approximation",
        "w_facing",
    ],
    "bom": ["density_kg_m3"],
    "site": ["site_north_deg", "site_origin_e_m", "site_origin_n_m", "site_origin_h_m"],
}
SECTIONS = ["input", "formfind", *RUN_SECTIONS, "output"]


def section_keys(section: str) -> dict[str, Parameter]:
    """The keys of a design-file section, each with its :class:`~fabshell.params.Parameter`."""
    if section == "input":
        return INPUT_KEYS
    if section == "formfind":
        return FORMFIND_KEYS
    if section == "output":
        return OUTPUT_KEYS
    return {k: PARAMETERS[k] for k in RUN_SECTIONS[section]}


def read_config(path: str | Path) -> dict:
    """``{section: {key: value}}`` from a TOML design file, keys checked."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read config {path}: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from exc
    for section, body in doc.items():
        if section not in SECTIONS:
            raise InputError(
                f"{path}: unknown section [{section}]; allowed: {', '.join(f'[{s}]' for s in SECTIONS)}"
            )
        if not isinstance(body, dict):
            raise InputError(f"{path}: {section} must be a section ([{section}]), got {body!r}")
        allowed = section_keys(section)
        for key in body:
            if key not in allowed:
                raise InputError(
                    f"{path}: unknown key {key!r} in [{section}]; allowed keys there: {', '.join(allowed)}"
                )
    _check_input_types(doc.get("input", {}), doc.get("formfind", {}), doc.get("output", {}), path)
    _resolve_paths(doc, path.parent)
    return doc


def _resolve_paths(doc: dict, base: Path) -> None:
    """Paths in a design file are relative to the file's folder (like pyproject.toml's)."""
    inp = doc.get("input", {})
    for key in ("mesh", "start_from"):
        if key in inp and isinstance(inp[key], str):
            inp[key] = str(base / inp[key])
    if "supports" in inp:
        inp["supports"] = [
            str(base / r) if r.lower().endswith(".json") else r for r in inp["supports"]
        ]
    out = doc.get("output", {})
    if "out" in out:
        out["out"] = str(base / out["out"])


def _check_input_types(inp: dict, ff: dict, out: dict, path) -> None:
    def need(cond, key, value, allowed):
        if not cond:
            raise InputError(f"{path}: {key} = {value!r} is not allowed; {allowed}")

    if "case" in inp:
        need(isinstance(inp["case"], str), "case", inp["case"], "give a case name (fabshell cases)")
    if "mesh" in inp:
        need(isinstance(inp["mesh"], str), "mesh", inp["mesh"], "give a file path")
    if "supports" in inp:
        v = inp["supports"]
        need(
            isinstance(v, list) and all(isinstance(x, str) for x in v),
            "supports",
            v,
            "give a list of rules",
        )
    if "level" in inp:
        v = inp["level"]
        need(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 8,
            "level",
            v,
            "allowed 0 to 8",
        )
    if "release_corners" in inp:
        v = inp["release_corners"]
        need(
            v == "auto" or (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 64),
            "release_corners",
            v,
            'give a number of boundary edges (0 to 64) or "auto"',
        )
    if "formfound" in inp:
        need(isinstance(inp["formfound"], bool), "formfound", inp["formfound"], "true or false")
    if "start_from" in inp:
        need(
            isinstance(inp["start_from"], str), "start_from", inp["start_from"], "a package folder"
        )
    if "solver" in ff:
        need(ff["solver"] in ("newton", "dr"), "solver", ff["solver"], "use newton or dr")
    for key in ("rise_m", "rest_length_factor", "stiffness"):
        if key in ff:
            v = ff[key]
            need(
                isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0,
                key,
                v,
                "a positive number",
            )
    if "brep" in out:
        need(isinstance(out["brep"], bool), "brep", out["brep"], "true or false")
    if "out" in out:
        need(isinstance(out["out"], str), "out", out["out"], "give a folder path")


def run_values(doc: dict) -> dict:
    """The run parameters of a config (flat, for :class:`~fabshell.params.RunParameters`)."""
    out = {}
    for section in RUN_SECTIONS:
        out.update(doc.get(section, {}))
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def allowed_values(par: Parameter) -> str:
    """What a parameter allows, in words: its range, its choices, true/false, or its text."""
    if par.allowed:
        return par.allowed
    if par.choices:
        return ", ".join(par.choices)
    if isinstance(par.default, bool):
        return "true, false"
    if par.low is not None:
        lo, hi = par.low, par.high
        return f"{lo} to {hi}" if isinstance(hi, int) else f"{lo:g} to {hi:g}"
    return ""


def template() -> str:
    """A commented design file with every parameter, its unit and its default."""
    lines = [
        "# fabshell design file: every parameter of `fabshell run`, with its default.",
        "# Run it with:  fabshell run --config design.toml   (command-line options win).",
        "# Units: metres, radians, millimetres where the name says _mm.",
        "# Paths (mesh, supports files, start_from, out) are relative to this file's folder.",
        "",
    ]
    for section in SECTIONS:
        lines.append(f"[{section}]")
        for key, par in section_keys(section).items():
            default, help_, unit = par.default, par.help, par.unit
            if key in PARAMETERS and par.low is not None:
                help_ = f"{help_}; {allowed_values(par)}" + (f" {unit}" if unit else "")
            lines.append(f"# {help_}")
            if default is None:
                example = {
                    "mesh": '"plan.obj"',
                    "supports": '["boundary"]',
                    "rise_m": "5.0",
                    "out": '"exports/my-shell"',
                    "start_from": '"exports/my-shell-1mm"',
                }
                lines.append(f"# {key} = {example.get(key, '...')}")
            else:
                lines.append(f"{key} = {_toml_value(default)}")
        lines.append("")
    return "\n".join(lines)


def dump(doc: dict) -> str:
    """A design file with exactly these values (the effective parameters of a run)."""
    lines = [
        "# the effective parameters of this package's run: fabshell run --config design.toml --force",
        "",
    ]
    for section in SECTIONS:
        body = {k: v for k, v in doc.get(section, {}).items() if v is not None}
        if not body:
            continue
        lines.append(f"[{section}]")
        for k, v in body.items():
            lines.append(f"{k} = {_toml_value(v)}")
        lines.append("")
    return "\n".join(lines)
