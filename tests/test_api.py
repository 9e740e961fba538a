"""The Python API (``fabshell.run``, ``fabshell.write_package``) as a user calls it."""

import json

import numpy as np
import pytest

import fabshell
from fabshell.errors import InputError
from fabshell.io import plans
from fabshell.io.obj import write_obj


def test_run_takes_arrays_an_obj_or_a_case_and_the_package_is_written(tmp_path):
    """The same plan as arrays and as an OBJ gives the same shell and the same
    answer to the bit (an attempt budget makes it repeatable); a built-in case
    runs by name; write_package creates its folder and writes the manifest."""
    P, F = plans.circle()
    r_arrays = fabshell.run((P, F), supports="boundary", max_attempts=40)
    obj = tmp_path / "circle.obj"
    write_obj(obj, plans.as_3d(P), F)
    r_obj = fabshell.run(obj, supports=["boundary"], max_attempts=40)
    assert r_arrays.metrics.feasible and r_obj.metrics.feasible
    assert r_arrays.search.extra["final_pass"]["attempts"] <= 40
    np.testing.assert_array_equal(r_arrays.optimized.vertices, r_obj.optimized.vertices)
    assert r_arrays.shell.source["mesh_file"] == "mesh" and r_obj.shell.name == "circle"
    # the default rise of a plan: 0.2 x its shorter extent (a 12 m circle: 2.4 m)
    assert r_arrays.form_kept.rise_found_m == pytest.approx(2.4, rel=1e-6)
    out = tmp_path / "new" / "pkg"
    man = fabshell.write_package(out, r_arrays, brep=False)
    assert json.loads((out / "manifest.json").read_text())["k"] == man["k"] == r_arrays.search.k
    case = fabshell.run("c2-48", max_attempts=20)
    assert case.search.k <= 12 and case.shell.name == "c2-48"


def test_run_refuses_what_it_cannot_take_with_the_reason():
    P, F = plans.square()
    with pytest.raises(InputError, match="neither a built-in case"):
        fabshell.run("no-such-case")
    with pytest.raises(InputError, match=r"faces must be an \(f, 4\) array"):
        fabshell.run((P, F[:, :3]), supports="boundary")
    with pytest.raises(InputError, match="no supports given"):
        fabshell.run((P, F))
    with pytest.raises(InputError, match="built-in case: it has its own supports"):
        fabshell.run("c2-48", supports="boundary")
    with pytest.raises(InputError, match="unknown key 'tol_congruence'"):
        fabshell.run("c2-48", tol_congruence=3.0)
    with pytest.raises(InputError, match="planar quads cannot stand on these supports"):
        fabshell.run((P, F), supports="boundary")
    assert set(fabshell.__all__) >= {"run", "write_package", "RunResult"}
