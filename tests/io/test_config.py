"""Design files (issue 5): `fabshell init` template, `fabshell run --config`, errors that name
the key, the value and what is allowed, and the effective parameters that re-run a package
exactly; and the entry with a mesh form-found elsewhere (`--formfound`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fabshell.cli import main
from fabshell.core.mesh import VertexTag
from fabshell.io.config import read_config, run_values
from fabshell.io.config import tomllib as _toml
from fabshell.io.inputs import load_case
from fabshell.io.obj import read_obj
from fabshell.params import PARAMETERS, RunParameters

loads_toml = _toml.loads


def test_init_template_has_every_parameter_and_reads_back_as_the_defaults(tmp_path, capsys):
    path = tmp_path / "design.toml"
    assert main(["init", str(path)]) == 0
    text = path.read_text()
    for key in PARAMETERS:
        assert f"\n{key} = " in text, f"{key} missing from the template"
    assert "m (" in text or ", m" in text  # units are spelled out
    assert "0.001 to 1000 mm" in text  # ranges are spelled out
    doc = read_config(path)
    assert RunParameters.from_dict(run_values(doc)) == RunParameters()
    # it does not overwrite without --force
    assert main(["init", str(path)]) != 0
    assert "exists" in capsys.readouterr().err
    assert main(["init", str(path), "--force"]) == 0


@pytest.mark.parametrize(
    "body, words",
    [
        ("[search]\nseeed = 3\n", ["'seeed'", "[search]", "seed, allow_flip"]),
        ("[tolerances]\ntol_congruence_mm = -2\n", ["tol_congruence_mm", "-2", "0.001 to 1000 mm"]),
        ('[elements]\nbevel_mode = "round"\n', ["bevel_mode", "'round'", "mold, prism, exact"]),
        ('[elements]\nthickness_m = "thick"\n', ["thickness_m", "'thick'"]),
        ("[input]\nlevel = 12\n", ["level", "12", "0 to 8"]),
        ('[formfind]\nsolver = "fast"\n', ["solver", "'fast'", "newton or dr"]),
        ("[colour]\na = 1\n", ["[colour]", "[input]", "[tolerances]"]),
        ("tol = [\n", ["not valid TOML"]),
    ],
)
def test_bad_design_file_names_key_value_and_what_is_allowed(tmp_path, capsys, body, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(body)
    out = tmp_path / "pkg"
    assert main(["run", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(cfg) in err
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    assert not out.exists()


def test_command_line_wins_over_the_design_file(tmp_path):
    from fabshell.cli import build_parser
    from fabshell.cli.arguments import run_parameters

    cfg = tmp_path / "d.toml"
    cfg.write_text(
        "[tolerances]\ntol_congruence_mm = 3.0\ntol_planar_mm = 0.4\n[search]\nseed = 5\n"
    )
    args = build_parser().parse_args(["run", "--config", str(cfg), "--tol-congruence-mm", "2"])
    p = run_parameters(args, read_config(cfg))
    assert (p.tol_congruence_mm, p.tol_planar_mm, p.seed) == (2.0, 0.4, 5)


def test_package_design_file_reruns_it_exactly(c2_48_package, tmp_path):
    code, out, man = c2_48_package
    design = out / "design.toml"
    doc = loads_toml(design.read_text())
    assert doc["input"]["case"] == "c2-48"
    assert man["effective_config"]["tolerances"]["tol_congruence_mm"] == 1.0
    for section in ("elements", "tolerances", "search", "bom"):
        assert doc[section] == man["effective_config"][section]
    again = tmp_path / "again"
    assert main(["run", "--config", str(design), "--out", str(again), "--no-brep", "--quiet"]) == 0
    man2 = json.loads((again / "manifest.json").read_text())
    assert man2["parameters"] == man["parameters"]
    assert man2["k"] == man["k"]
    np.testing.assert_array_equal(
        np.array(man2["optimized_mesh"]["vertices"]), np.array(man["optimized_mesh"]["vertices"])
    )
    assert [c["members"] for c in man2["clusters"]] == [c["members"] for c in man["clusters"]]


def test_formfound_mesh_enters_at_planarization(tmp_path, capsys):
    ff = tmp_path / "ff"
    assert main(["formfind", "c2-48", "--out", str(ff), "--quiet"]) == 0
    shell = ff / "relaxed.obj"
    # a 3D shell without --formfound is refused, with the hint
    assert main(["run", "--mesh", str(shell), "--supports", "lowest", "--quiet"]) == 2
    assert "--formfound" in capsys.readouterr().err
    out = tmp_path / "pkg"
    argv = ["run", "--mesh", str(shell), "--formfound", "--supports", "lowest"]
    assert main([*argv, "--out", str(out), "--no-brep", "--quiet", "--max-seconds", "5"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["feasible"] and man["k"] <= man["symmetry"]["n_orbits"] == 12
    assert man["source"]["formfound"] is True
    assert "formfind" not in man["timings_s"] and "planarize" in man["timings_s"]
    # the supports are the lowest vertices and did not move; the shape is the given one
    given = read_obj(shell).vertices
    planar = read_obj(out / "mesh" / "planar.obj").vertices
    low = np.flatnonzero(given[:, 2] <= given[:, 2].min() + 1e-9)
    case_supports = np.flatnonzero(load_case("c2-48").mesh.tags == VertexTag.SUPPORT)
    np.testing.assert_array_equal(low, case_supports)
    np.testing.assert_allclose(planar[low], given[low], atol=1e-12)
    # the same planarization as `fabshell formfind` did on the same shell (then symmetrized)
    np.testing.assert_allclose(planar, read_obj(ff / "planar.obj").vertices, atol=1e-6)
    assert loads_toml((out / "design.toml").read_text())["input"]["formfound"] is True


def test_parameter_reference_in_docs_is_current():
    from pathlib import Path

    from fabshell.cli import parameter_table

    doc = (Path(__file__).parents[2] / "docs" / "parameters.md").read_text(encoding="utf-8")
    start = doc.index("<!-- generated: fabshell.cli.parameter_table() -->\n")
    body = doc[start:].split("\n", 1)[1].split("<!-- end generated -->")[0]
    assert body == parameter_table(), "docs/parameters.md is stale: regenerate it"


def test_every_parameter_is_written_once_and_the_dataclass_and_options_follow():
    """RunParameters' and Tolerances' defaults are the table's; each parameter with
    a flag is an option of ``fabshell run`` whose value reaches RunParameters
    unchanged, and a boolean flag sets the opposite of its default."""
    from dataclasses import fields

    from fabshell.cli import build_parser
    from fabshell.cli.arguments import run_parameters
    from fabshell.params import PARAMETERS, RunParameters, Tolerances

    defaults = RunParameters()
    assert {f.name for f in fields(RunParameters)} == set(PARAMETERS)
    for key, par in PARAMETERS.items():
        value = getattr(defaults, key)
        assert (value.value if key == "bevel_mode" else value) == par.default, key
    assert Tolerances().congruence_mm == PARAMETERS["tol_congruence_mm"].default
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    dest = {a.option_strings[-1]: a.dest for a in run._actions if a.option_strings}
    for key, par in PARAMETERS.items():
        if par.flag is None:
            continue
        assert dest[par.flag] == key
        if isinstance(par.default, bool):
            argv = [par.flag]
            expected = not par.default
        elif par.choices:
            expected = par.choices[-1]
            argv = [par.flag, expected]
        elif isinstance(par.default, str):  # a text: the scheduler's address
            expected = "tcp://10.0.0.7:8786"
            argv = [par.flag, expected]
        else:
            expected = par.high if isinstance(par.default, int) else 0.5 * (par.low + par.high)
            argv = [par.flag, str(expected)]
        if key == "allow_flip":  # needs prism elements
            argv += ["--bevel", "prism"]
        args = build_parser().parse_args(["run", "c2-48", *argv])
        got = getattr(run_parameters(args), key)
        assert (got.value if key == "bevel_mode" else got) == expected, key


def test_every_design_file_key_has_one_record_and_its_option_exists():
    """The input, form-finding and output keys are Parameter records as the run
    parameters are: every key of every section has one, and its option is one of
    ``fabshell run``'s (the parameter table and ``fabshell init`` read the records)."""
    from fabshell.cli import build_parser
    from fabshell.io.config import SECTIONS, section_keys, template
    from fabshell.params import Parameter

    run = build_parser()._subparsers._group_actions[0].choices["run"]
    options = {s for a in run._actions for s in a.option_strings}
    positional = {a.dest.upper() for a in run._actions if not a.option_strings}
    text = template()
    for section in SECTIONS:
        for key, par in section_keys(section).items():
            assert isinstance(par, Parameter), key
            assert par.help and par.help.split(";")[0] in text, key
            if par.flag:
                assert par.flag in options or par.flag in positional, (key, par.flag)
