"""Elements and metrics on hand-built cases with known answers."""

import numpy as np
import pytest
from conftest import random_rotation

from fabshell.core.assignment import Assignment
from fabshell.core.geometry import best_fit_planes
from fabshell.core.mesh import QuadMesh
from fabshell.elements.figures import contact_angles, face_planarity_of_solids, mold_fit, volumes
from fabshell.elements.hexahedra import build_elements, fold_angles
from fabshell.elements.metrics import contacts
from fabshell.elements.molds import build_molds
from fabshell.params import Tolerances


def square(a=1.0):
    return np.array([[0, 0, 0], [a, 0, 0], [a, a, 0], [0, a, 0]], float)


def test_prism_volume_and_top():
    E = build_elements(square(2.0)[None], 0.1, np.zeros((1, 4)))
    assert np.allclose(E.top[0], square(2.0) + [0, 0, 0.1])
    assert np.isclose(volumes(E.vertices)[0], 4.0 * 0.1, rtol=1e-12)


def test_bevelled_volume_is_a_frustum():
    """Bevel b on all four sides of a square a x a: the top is (a + 2 tau tan b)^2."""
    a, tau, b = 2.0, 0.1, 0.2
    E = build_elements(square(a)[None], tau, np.full((1, 4), b))
    top_side = a + 2 * tau * np.tan(b)
    assert np.allclose(np.linalg.norm(E.top[0, 1] - E.top[0, 0]), top_side)
    A1, A2 = a * a, top_side**2
    frustum = tau / 3 * (A1 + A2 + np.sqrt(A1 * A2))
    assert np.isclose(volumes(E.vertices)[0], frustum, rtol=1e-12)
    assert face_planarity_of_solids(E.vertices)[0] < 1e-14


def roof(phi):
    """Two unit squares meeting at the edge x = 0 with fold angle phi (convex ridge)."""
    h = np.tan(phi / 2)
    v = np.array([[-1, 0, -h], [0, 0, 0], [0, 1, 0], [-1, 1, -h], [1, 0, -h], [1, 1, -h]], float)
    f = np.array([[0, 1, 2, 3], [1, 4, 5, 2]])
    return QuadMesh(v, f)


@pytest.mark.parametrize("phi", [0.05, 0.2, 0.6])
def test_known_fold_gives_known_facing(phi):
    m = roof(phi)
    P = m.face_points()
    _, normals = best_fit_planes(P)
    fa = fold_angles(m, normals)
    assert np.isclose(fa[0, 1], phi) and np.isclose(fa[1, 3], phi)
    pairs = contacts(m)
    prism = build_elements(P, 0.1, np.zeros((2, 4)))
    ang = contact_angles(prism.vertices, pairs)
    assert np.isclose(ang[0] / 2, phi / 2)  # facing deviation of prisms = half the fold
    bev = np.zeros((2, 4))
    bev[0, 1] = bev[1, 3] = phi / 2  # bisector bevels close the joint
    flush = build_elements(P, 0.1, bev)
    assert contact_angles(flush.vertices, pairs)[0] < 1e-12
    # joint gap of the prisms: tau tan(angle)
    assert np.isclose(0.1 * np.tan(ang[0]), 0.1 * np.tan(phi))


def test_two_congruent_elements_have_zero_congruence_error(rng):
    base = square(1.5)
    base[2] += [0.2, 0.1, 0]
    other = np.roll(base @ random_rotation(rng).T + rng.normal(size=3), 1, axis=0)
    v = np.vstack([base, other])
    mesh = QuadMesh(v, np.array([[0, 1, 2, 3], [4, 5, 6, 7]]), validate=False)
    a = Assignment.from_shifts(np.array([0, 0]), np.array([0, 1]), 1)
    ms = build_molds(mesh, v, a, np.zeros((1, 4)), 0.1, "prism")
    _, _, err = mold_fit(a.to_mold_order(ms.elements.vertices), a.labels, ms.molds)
    assert err.max() < 1e-12
    # the mold transform maps the mold onto each element (in mold vertex order)
    target = a.to_mold_order(ms.elements.vertices)
    M = ms.molds[a.labels]
    placed = np.einsum("nij,npj->npi", ms.transforms[:, :3, :3], M) + ms.transforms[:, None, :3, 3]
    assert np.abs(placed - target).max() < 1e-12
    # the mold's frame: bottom on XY, centroid at the origin
    assert np.allclose(ms.molds[0, :4, 2], 0.0) and np.allclose(ms.molds[0, 4:, 2], 0.1)


def test_non_congruent_elements_are_measured(rng):
    base = square(1.0)
    other = square(1.0) * [1.002, 1.0, 1.0] + [3, 0, 0]  # 2 mm longer in x
    v = np.vstack([base, other])
    mesh = QuadMesh(v, np.array([[0, 1, 2, 3], [4, 5, 6, 7]]), validate=False)
    a = Assignment.from_shifts(np.array([0, 0]), np.array([0, 0]), 1)
    ms = build_molds(mesh, v, a, np.zeros((1, 4)), 0.1, "prism")
    _, _, err = mold_fit(a.to_mold_order(ms.elements.vertices), a.labels, ms.molds)
    # against the mean mold, each is about half of 2 mm off at its long-edge corners
    assert 0.4e-3 < err.max() < 1.1e-3


def test_degenerate_faces_are_infeasible():
    from fabshell.elements.metrics import measure

    m = roof(0.2)
    a = Assignment.from_shifts(np.array([0, 1]), np.array([0, 0]), 2)
    ms = build_molds(m, m.vertices, a, np.zeros((2, 4)), 0.1, "prism")
    ok = measure(
        m,
        ms.elements.vertices,
        a,
        ms.molds,
        np.zeros(6),
        np.zeros(1),
        np.tile([0, 0, 1.0], (2, 1)),
        np.full(2, 1.0),
        Tolerances(),
        0.1,
    )
    assert not ok.degenerate
    shrunk = measure(
        m,
        ms.elements.vertices,
        a,
        ms.molds,
        np.zeros(6),
        np.zeros(1),
        np.tile([0, 0, 1.0], (2, 1)),
        np.full(2, 2.5),
        Tolerances(),
        0.1,
    )
    assert shrunk.degenerate and not shrunk.feasible and "degenerate faces" in shrunk.failing()
    flipped = measure(
        m,
        ms.elements.vertices,
        a,
        ms.molds,
        np.zeros(6),
        np.zeros(1),
        np.tile([0, 0, -1.0], (2, 1)),
        np.full(2, 1.0),
        Tolerances(),
        0.1,
    )
    assert flipped.degenerate


def test_folded_solid_is_caught_like_occt_does():
    """Large bevels on a small panel fold the top face: a positive volume, but not a solid."""
    from fabshell.cad.export import make_solid
    from fabshell.elements.figures import folded_solids, volumes
    from fabshell.elements.hexahedra import build_elements
    from fabshell.errors import BRepError

    bottom = np.array([[[0, 0, 0], [0.3, 0, 0], [0.3, 0.3, 0], [0, 0.3, 0]]], float)
    fine = build_elements(bottom, 0.1, np.full((1, 4), 0.1)).vertices
    assert not folded_solids(fine).any()
    make_solid(fine[0], "E0001")  # valid
    # bevels of -1 rad (leaning inward) on two opposite sides: the top face turns inside out
    folded = build_elements(bottom, 0.2, np.array([[-1.0, 0.0, -1.0, 0.0]])).vertices
    assert volumes(folded)[0] != 0
    assert folded_solids(folded).all()
    with pytest.raises(BRepError, match="E0002"):
        make_solid(folded[0], "E0002")


def test_folded_solids_agree_with_occt_on_random_elements():
    """The NumPy test of folded solids says exactly what OCCT's checker says, on random
    panels (some non-convex, some with short edges) with random bevels up to 1 rad."""
    from fabshell.cad.export import make_solid
    from fabshell.elements.figures import folded_solids
    from fabshell.errors import BRepError

    rng = np.random.default_rng(7)
    n = 250
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    jitter = np.concatenate([rng.normal(scale=0.25, size=(n, 4, 2)), np.zeros((n, 4, 1))], axis=2)
    P = (square + jitter) * rng.uniform(0.2, 1.0, size=(n, 1, 1))
    bevels = rng.uniform(-1, 1, size=(n, 4)) * rng.choice([0.2, 1.0], size=(n, 1))
    V = build_elements(P, 0.1, bevels).vertices
    folded = folded_solids(V)
    invalid = np.zeros(n, bool)
    for i in range(n):
        try:
            make_solid(V[i], f"E{i:04d}")
        except BRepError:
            invalid[i] = True
    assert 5 <= invalid.sum() < n // 2  # the sample holds both kinds
    np.testing.assert_array_equal(folded, invalid)


def test_elements_numpy_accepts_are_valid_for_occt_near_coincident_vertices():
    """Panels with one vertex pulled towards its neighbour (down to 1e-9 of the edge):
    every one the NumPy checks accept (edge ratio, not folded) is a valid OCCT solid,
    and the ones with no corner point at all raise DegenerateElementsError, never a
    bare LinAlgError."""
    from fabshell.cad.export import make_solid
    from fabshell.elements.figures import edge_ratios, folded_solids
    from fabshell.elements.metrics import MIN_EDGE_RATIO
    from fabshell.errors import DegenerateElementsError

    rng = np.random.default_rng(11)
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    accepted = rejected = raised = 0
    for gap in [1e-9, 1e-6, 1e-3, 0.02, 0.04, 0.06, 0.1, 0.3]:
        for _ in range(6):
            P = square + np.concatenate([rng.normal(scale=0.08, size=(4, 2)), np.zeros((4, 1))], 1)
            P[3] = P[2] + gap * (P[3] - P[2]) / np.linalg.norm(P[3] - P[2])
            bev = rng.uniform(-0.3, 0.3, size=(1, 4))
            try:
                V = build_elements(P[None], 0.1, bev).vertices
            except DegenerateElementsError as exc:
                assert exc.faces == (0,)
                raised += 1
                continue
            ok = edge_ratios(P[None])[0] >= MIN_EDGE_RATIO and not folded_solids(V)[0]
            if not ok:
                rejected += 1
                continue
            accepted += 1
            make_solid(V[0], "E0001")  # raises BRepError if OCCT finds it invalid
    assert accepted and rejected  # both kinds in the sample


def test_a_face_made_a_dart_is_degenerate_and_a_straight_corner_is_not():
    """A face whose corner turns the other way is a dart: made of a convex face, the
    vertex metrics call it degenerate; a corner of exactly 180 degrees and a
    convex face are not; a face that was that dart after planarization is not,
    unless it became a deeper one."""
    from fabshell.elements.figures import corner_turns
    from fabshell.elements.metrics import MIN_CORNER_TURN, measure_vertices

    def face(y):  # corner 2 at (1, y): y < 1 is a reflex corner, y = 1 straight
        return np.array([[0, 0, 0], [2, 0, 0], [1.0, y, 0], [0, 2, 0]], float)

    turns = corner_turns(np.stack([face(1.2), face(1.0), face(0.8)]))
    assert turns[0].min() > 0 and abs(turns[1, 2]) < 1e-12 and turns[2, 2] < 0
    # the sine of the exterior angle at the reflex corner: edges (-1, 0.8) -> (-1, 1.2)
    e1, e2 = np.array([-1.0, 0.8]), np.array([-1.0, 1.2])
    e1, e2 = e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)
    assert turns[2, 2] == pytest.approx(e1[0] * e2[1] - e1[1] * e2[0])
    for y, dart in ((1.2, False), (1.0, False), (0.8, True)):
        mesh = QuadMesh(face(y), np.array([[0, 1, 2, 3]]))
        vm = measure_vertices(
            mesh, np.zeros(4), np.array([[0, 0, 1.0]]), np.array([1.0]), Tolerances()
        )
        assert (vm.corner_turn_min < MIN_CORNER_TURN) == dart == (vm.darts_made == 1)
        assert ("degenerate faces" in vm.failing()) == dart
    # a face that was a dart after planarization may stay one, not become a deeper one
    mesh = QuadMesh(face(0.8), np.array([[0, 1, 2, 3]]))
    for ref, made in ((turns[2, 2], 0), (turns[2, 2] + 0.01, 1)):
        vm = measure_vertices(
            mesh, np.zeros(4), np.array([[0, 0, 1.0]]), np.array([1.0]), Tolerances(), [ref]
        )
        assert vm.darts_made == made
