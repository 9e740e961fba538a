"""The command line's options: every command's arguments, the run parameters' options
derived from :data:`fabshell.params.PARAMETERS`, and the parameter table of
``docs/parameters.md``.

``build_parser`` is ~100 lines: one option list per command, in the order
``--help`` shows them.
"""

from __future__ import annotations

import argparse

from .. import __version__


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
    p.add_argument(
        "--mesh",
        metavar="FILE",
        help="a plan (quad mesh, z = 0) from an OBJ or a Rhino .3dm file",
    )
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
    from ..params import PARAMETERS

    g = p.add_argument_group("parameters (each described in docs/parameters.md, with its default)")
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
            help=f"{par.help} (default {par.default!r}{unit})"
            if isinstance(par.default, str)
            else f"{par.help} (default {par.default}{unit})",
        )


def _add_fea_args(p: argparse.ArgumentParser) -> None:
    from ..fea.options import FEA_PARAMETERS

    for key, par in FEA_PARAMETERS.items():
        kind = None if par.choices else (int if isinstance(par.default, int) else float)
        unit = f" ({par.unit})" if par.unit else ""
        default = "" if par.default is None else f"; default {par.default}"
        p.add_argument(
            par.flag,
            dest=f"fea_{key}",
            type=kind,
            choices=par.choices,
            metavar=par.metavar,
            help=f"{par.help}{unit}{default}",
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
    p.add_argument(
        "--resume",
        metavar="PACKAGE",
        help="go on with the k search of this package (a run of the same shell and parameters "
        "cut by its budget) with a larger --max-attempts: the answer of a run given that "
        "budget from the start (with --force, PACKAGE may be --out)",
    )
    _add_run_args(p)
    p.add_argument("--out", metavar="DIR", help="package folder (default exports/<name>)")
    p.add_argument("--force", action="store_true", help="replace an existing package")
    p.add_argument(
        "--no-brep", action="store_true", help="skip the STEP/IGES files (manifest and meshes only)"
    )
    p.add_argument(
        "--fea",
        action="store_true",
        help="write the analysis model fea/ with the package (as `fabshell fea DIR` with its "
        "defaults; solve it with `fabshell fea DIR --solve`)",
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
    p.add_argument(
        "--no-overlaps",
        action="store_true",
        help="skip the volume common to each pair of neighbours (OCCT booleans, ~20 ms a pair)",
    )
    _common(p)

    p = sub.add_parser(
        "fea",
        help="an analysis model of a package: fea/model.inp (CalculiX, Abaqus), fea/model.msh "
        "(gmsh); --solve runs CalculiX under self-weight",
        description="Mesh every element of a package (structured hexahedra or tetrahedra), tie "
        "every contact, hold the supports, load self-weight; write fea/ in the package.",
    )
    p.add_argument("folder", metavar="DIR", help="package folder")
    p.add_argument(
        "--solve",
        action="store_true",
        help="run CalculiX (ccx) and report reactions, displacement, principal stresses",
    )
    _add_fea_args(p)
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
        choices=[
            "formfind",
            "run",
            "export",
            "optimizer",
            "plans",
            "joints",
            "polish",
            "fea",
            "files",
            "local",
            "dask",
            "big",
        ],
        help="which benchmark (plans: the user-plan corpus through the CLI and inspect; "
        "joints: the default packages' joints, run and inspected; polish: nlopt after the search; "
        "fea: the analysis model written and solved by CalculiX; files: the .3dm, drawings, site "
        "files, GLB and HTML report, with the page's load in headless Chromium; local: merges "
        "optimized over the region they touch against the whole shell; dask: attempts per second "
        "through the local pool and a local Dask cluster, and the data sent; big: a 49,152-face "
        "plan run and inspected, wall time and peak memory)",
    )
    p.add_argument(
        "--resume", action="store_true", help="run: keep rows of bench/out/run.json, add missing"
    )
    p.add_argument("--json", metavar="FILE", help="run: rows file (default bench/out/run.json)")
    p.add_argument(
        "--variants", nargs="*", help="run: default cong3 cong10 paper paths (default: all)"
    )
    p.add_argument("--max-seconds", type=float, help="run, big: time budget of each search")
    p.add_argument(
        "--cases", nargs="*", help="cases to run (default: all, plus c2 at levels 4 and 5)"
    )
    p.add_argument("--md", metavar="FILE", help="write the markdown table there too")
    _common(p)
    return ap


def parameter_table() -> str:
    """The parameter reference of docs/parameters.md: every design-file key with its
    command-line option, default, unit, allowed values and meaning, from the keys'
    :class:`~fabshell.params.Parameter` records (kept in sync by a test)."""
    from ..io.config import SECTIONS, allowed_values, section_keys

    lines = []
    for section in SECTIONS:
        lines += [
            f"### [{section}]",
            "",
            "| key | option | default | unit | allowed | meaning |",
            "|---|---|---|---|---|---|",
        ]
        for key, par in section_keys(section).items():
            if par.flag is None:
                opt = "-"
            elif not par.flag.startswith("-"):
                opt = f"{par.flag} (positional)"
            elif par.flag.startswith("--no-"):
                opt = f"{par.flag} (off)"
            else:
                opt = par.flag
            shown = "-" if par.default is None else f"`{par.default}`"
            lines.append(
                f"| `{key}` | `{opt}` | {shown} | {par.unit} | {allowed_values(par)} | {par.help} |"
            )
        lines.append("")
    return "\n".join(lines)
