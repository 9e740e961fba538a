import numpy as np
import pytest
from scipy.spatial import cKDTree

from fabshell.core.mesh import VertexTag
from fabshell.errors import InputError
from fabshell.io.cases import get_case, plan_mesh, rect_grid
from fabshell.shape.formfind import FormFindOptions, form_find


def mirror_permutation(v, axis):
    m = v.copy()
    m[:, axis] *= -1
    d, idx = cKDTree(v[:, :2]).query(m[:, :2])
    assert d.max() < 1e-9
    return idx


@pytest.mark.parametrize("name", ["c2-48", "c2-192"])
def test_both_solvers_reach_the_same_equilibrium(name):
    plan = get_case(name).plan()
    g = 0.01
    newton = form_find(plan, FormFindOptions(load_scale=g))
    dr = form_find(plan, FormFindOptions(solver="dr", load_scale=g, dr_eps=1e-9))
    assert newton.converged and dr.converged
    span = plan.span()
    assert np.max(np.abs(newton.mesh.vertices - dr.mesh.vertices)) <= 1e-6 * span
    assert newton.residual < 1e-9 and dr.residual < 1e-6
    assert newton.iterations > 0 and dr.iterations > newton.iterations


def test_both_solvers_reach_the_same_rise():
    plan = get_case("c2-48").plan()
    newton = form_find(plan, FormFindOptions(rise_m=4.0))
    dr = form_find(plan, FormFindOptions(solver="dr", rise_m=4.0, dr_eps=1e-10))
    assert abs(newton.rise_m - 4.0) < 1e-8
    assert abs(dr.rise_m - 4.0) < 1e-6
    assert np.max(np.abs(newton.mesh.vertices - dr.mesh.vertices)) <= 1e-6 * plan.span()


@pytest.mark.parametrize("name", ["c1-512", "c1-384", "c2-192"])
def test_constraints_and_inputs(name):
    plan = get_case(name).plan()
    before = plan.vertices.copy()
    r = form_find(plan, FormFindOptions(rise_m=get_case(name).rise_m))
    v = r.mesh.vertices
    assert np.array_equal(plan.vertices, before)  # input untouched
    sup = plan.tags == VertexTag.SUPPORT
    bnd = plan.tags == VertexTag.BOUNDARY
    assert np.array_equal(v[sup], before[sup])
    assert np.array_equal(v[bnd, :2], before[bnd, :2])
    assert np.all(v[~sup, 2] > 0)  # it rises
    assert r.converged and abs(r.rise_m - get_case(name).rise_m) < 1e-6


@pytest.mark.parametrize("name, axis", [("c1-512", 0), ("c1-512", 1), ("c2-48", 1), ("c1-768", 0)])
def test_mirror_symmetric_plan_gives_mirror_symmetric_shell(name, axis):
    plan = get_case(name).plan()
    perm = mirror_permutation(plan.vertices, axis)
    assert np.array_equal(plan.tags[perm], plan.tags)
    v = form_find(plan, FormFindOptions(rise_m=3.0)).mesh.vertices
    mirrored = v[perm].copy()
    mirrored[:, axis] *= -1
    assert np.max(np.abs(mirrored - v)) <= 1e-6 * plan.span()


def test_no_supports_is_an_error():
    P, F = rect_grid(3, 3, 3.0, 3.0)
    with pytest.raises(InputError, match="no support vertices"):
        form_find(plan_mesh(P, F), FormFindOptions(rise_m=1.0))


@pytest.mark.parametrize("kw", [{"rise_m": -1.0}, {"rest_length_factor": 0.0}, {"dr_damping": 2.5}])
def test_bad_options(kw):
    with pytest.raises(InputError):
        FormFindOptions(**kw)
