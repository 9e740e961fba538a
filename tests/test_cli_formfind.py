import json
import subprocess
import sys

import numpy as np
import pytest

from fabshell.cli import main
from fabshell.io.obj import read_obj, read_vertex_ids, write_obj


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_formfind_case_writes_meshes_and_json(tmp_path, capsys):
    out = tmp_path / "ff"
    code, stdout, _ = run(capsys, "formfind", "c2-48", "--out", str(out), "--quiet")
    assert code == 0, stdout
    doc = json.loads((out / "formfind.json").read_text())
    assert doc["n_faces"] == 48 and doc["formfind"]["converged"]
    assert doc["max_planarity_mm"] <= 0.5
    for key in ("formfind", "planarize"):
        assert doc["timings_s"][key] >= 0
    planar = read_obj(out / "planar.obj")
    assert planar.faces.shape == (48, 4)
    sup = read_vertex_ids(out / "planar.tags.json", "support")
    assert np.all(planar.vertices[sup, 2] == 0)
    assert len(list(tmp_path.iterdir())) == 1  # no staging folder left


def test_formfind_user_plan_with_supports(tmp_path, capsys):
    from fabshell.io.cases import rect_grid

    P, F = rect_grid(6, 4, 6.0, 4.0)
    obj = tmp_path / "plan.obj"
    write_obj(
        obj, np.column_stack([P, np.zeros(len(P))]), F[:, ::-1]
    )  # clockwise, as some tools write
    out = tmp_path / "o"
    code, stdout, err = run(
        capsys,
        "formfind",
        "--mesh",
        str(obj),
        "--supports",
        "sides:xmin,xmax",
        "--rise",
        "1.5",
        "--level",
        "1",
        "--out",
        str(out),
        "--quiet",
    )
    assert code == 0, err
    doc = json.loads((out / "formfind.json").read_text())
    assert doc["n_faces"] == 96 and abs(doc["rise_m"] - 1.5) < 1e-6


@pytest.mark.parametrize(
    "make, argv, words",
    [
        (
            lambda d: (d / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n"),
            ["--supports", "boundary", "--rise", "1"],
            "face 1 (line 4, 3 vertices)",
        ),
        (
            lambda d: (d / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
            ["--rise", "1"],
            "no supports given",
        ),
        (
            lambda d: (d / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
            ["--supports", "boundary"],
            "nothing to form-find",
        ),
        (
            lambda d: (d / "t.obj").write_text("v 0 0 0\nv 1 0 nan\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n"),
            ["--supports", "boundary", "--rise", "1"],
            "not a plan|NaN",
        ),
    ],
)
def test_bad_input_one_line_nonzero_nothing_written(tmp_path, capsys, make, argv, words):
    make(tmp_path)
    out = tmp_path / "out"
    code, _, err = run(
        capsys, "formfind", "--mesh", str(tmp_path / "t.obj"), *argv, "--out", str(out)
    )
    assert code != 0
    assert err.count("\n") == 1 and err.startswith("fabshell: error:")
    import re

    assert re.search(words.replace("(", r"\(").replace(")", r"\)"), err), err
    assert not out.exists()


def test_unknown_case_and_existing_output(tmp_path, capsys):
    code, _, err = run(capsys, "formfind", "nope", "--out", str(tmp_path / "x"))
    assert code == 2 and "unknown case 'nope'" in err
    out = tmp_path / "exists"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code, _, err = run(capsys, "formfind", "c2-48", "--out", str(out), "--quiet")
    assert code != 0 and "--force" in err
    assert (out / "keep.txt").read_text() == "mine"


def test_console_entry_point_lists_cases():
    r = subprocess.run([sys.executable, "-m", "fabshell", "cases"], capture_output=True, text=True)
    assert r.returncode == 0
    for name in ("c1-912", "c1-512", "c1-384", "c1-768", "c2-48", "c2-192", "c2-768", "c2-3072"):
        assert name in r.stdout
