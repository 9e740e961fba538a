import numpy as np
import pytest
from conftest import formfound

from fabshell.core.geometry import diagonal_distance, diagonal_distance_grad
from fabshell.core.mesh import VertexTag
from fabshell.io.cases import case_names


def independent_planarity(P):
    """Distance between the lines v0-v2 and v1-v3 (closest points, no shared code)."""
    out = []
    for q in P:
        p1, d1 = q[0], q[2] - q[0]
        p2, d2 = q[1], q[3] - q[1]
        A = np.array([[d1 @ d1, -d1 @ d2], [d1 @ d2, -d2 @ d2]])
        b = np.array([(p2 - p1) @ d1, (p2 - p1) @ d2])
        s, t = np.linalg.solve(A, b)
        out.append(np.linalg.norm((p1 + s * d1) - (p2 + t * d2)))
    return np.array(out)


def test_diagonal_distance_matches_closest_points(rng):
    P = rng.normal(size=(50, 4, 3))
    assert np.allclose(np.abs(diagonal_distance(P)), independent_planarity(P), atol=1e-12)


def test_diagonal_distance_gradient_by_finite_differences(rng):
    P = rng.normal(size=(20, 4, 3))
    c, G = diagonal_distance_grad(P)
    eps = 1e-6
    for k in range(4):
        for d in range(3):
            Pp = P.copy()
            Pm = P.copy()
            Pp[:, k, d] += eps
            Pm[:, k, d] -= eps
            fd = (diagonal_distance(Pp) - diagonal_distance(Pm)) / (2 * eps)
            assert np.allclose(G[:, k, d], fd, atol=1e-7, rtol=1e-6)


@pytest.mark.parametrize("name", case_names())
def test_every_face_planar_and_constraints_kept(name):
    st = formfound(name)
    relaxed, planar = st.relaxed.mesh, st.planar.mesh
    pl = independent_planarity(planar.face_points())
    assert pl.max() <= 0.5e-3
    assert st.planar.max_planarity_m <= 0.5e-3
    sup = planar.tags == VertexTag.SUPPORT
    bnd = planar.tags == VertexTag.BOUNDARY
    assert np.all(planar.vertices[sup, 2] == 0.0)
    assert np.array_equal(planar.vertices[sup], relaxed.vertices[sup])
    assert np.array_equal(planar.vertices[bnd, :2], relaxed.vertices[bnd, :2])
    moved = np.linalg.norm(planar.vertices - relaxed.vertices, axis=1).max()
    assert np.isclose(st.planar.max_move_m, moved)
    assert st.summary()["planarization"]["max_move_m"] == pytest.approx(moved)
