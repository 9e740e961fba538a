import numpy as np
import pytest
from conftest import formfound, random_rotation

from fabshell.core.mesh import QuadMesh
from fabshell.elements.similarity import similarity
from fabshell.io.cases import case_names, get_case
from fabshell.optim import optimization_free_mask
from fabshell.shape.symmetry import SymmetricParam, detect_symmetry, symmetrize

SPEC_G = {
    "c1-912": 2,
    "c1-512": 2,
    "c1-384": 3,
    "c1-768": 2,
    "c2-48": 4,
    "c2-192": 4,
    "c2-768": 4,
    "c2-3072": 4,
}


@pytest.mark.parametrize("name", case_names())
def test_plan_symmetry_matches_the_spec(name):
    plan = get_case(name).plan()
    s = detect_symmetry(plan)
    assert s.g == SPEC_G[name]
    assert s.n_orbits == plan.n_faces // SPEC_G[name]
    assert len(s.ops) == 2 * s.g  # every plan here also has mirror planes


@pytest.mark.parametrize("name", ["c2-192", "c1-384", "c1-512"])
def test_form_found_shell_keeps_the_symmetry(name):
    planar = formfound(name).planar.mesh
    s = detect_symmetry(planar)
    assert s.g == SPEC_G[name] and s.n_orbits == planar.n_faces // s.g
    m = symmetrize(planar, s)
    assert np.max(np.abs(m.vertices - planar.vertices)) < 1e-6 * planar.span()
    # faces of one orbit are exactly congruent
    P = m.face_points()
    rep = P[s.orbit_rep[s.face_orbit]]
    assert similarity(P, rep).max() < 1e-9


def test_rotated_and_translated_plan_has_the_same_orbits(rng):
    plan = get_case("c2-192").plan()
    s0 = detect_symmetry(plan)
    R = random_rotation(rng)
    # a rotation about z only, and a translation, keep it a plan
    c, sn = np.cos(1.234), np.sin(1.234)
    Rz = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
    moved = QuadMesh(plan.vertices @ Rz.T + [123.4, -56.7, 0.0], plan.faces, plan.tags)
    s1 = detect_symmetry(moved)
    assert s1.g == s0.g and s1.n_orbits == s0.n_orbits
    assert np.array_equal(s1.face_orbit, s0.face_orbit)
    del R


def test_symmetric_parametrisation_keeps_symmetry(rng):
    planar = formfound("c2-48").planar.mesh
    s = detect_symmetry(planar)
    m = symmetrize(planar, s)
    for proper_only in (True, False):
        p = SymmetricParam(s, optimization_free_mask(m), proper_only=proper_only)
        x = m.vertices + p.displacement(rng.normal(scale=0.05, size=p.n))
        moved = m.with_vertices(x)
        # the proper symmetries still hold exactly (and the mirrors when kept)
        for op in s.ops:
            if op.proper or not proper_only:
                assert np.max(np.abs(op.apply(x, s.centre) - x[op.vertex_perm])) < 1e-12
        assert p.pullback(np.ones_like(x)).shape == (p.n,)
        del moved
