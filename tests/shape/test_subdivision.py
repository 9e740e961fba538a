import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fabshell.core.mesh import QuadMesh, VertexTag
from fabshell.io.cases import get_case, plan_mesh, rect_grid
from fabshell.shape.subdivision import subdivide


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(1, 2))
def test_counts(nx, ny, levels):
    P, F = rect_grid(nx, ny, 2.0, 3.0)
    m = plan_mesh(P, F)
    s = m
    for _ in range(levels):
        V, E, Fc = s.n_vertices, s.n_edges, s.n_faces
        s2 = subdivide(s)
        assert s2.n_faces == 4 * Fc
        assert s2.n_vertices == V + E + Fc
        s = s2
    # the result is a valid, consistently oriented mesh with the same area
    QuadMesh(s.vertices, s.faces, s.tags)

    def area(q):
        return 0.5 * np.abs(np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])[:, 2]).sum()

    assert np.isclose(area(s.face_points()), 6.0)


def test_tag_inheritance_on_the_disk():
    base = get_case("c2-48").build_base()
    s = subdivide(base)
    nv, ne = base.n_vertices, base.n_edges
    e = base.edges
    t = base.tags
    new_edge_tags = s.tags[nv : nv + ne]
    boundary = base.boundary_edge_mask
    both_sup = (t[e[:, 0]] == VertexTag.SUPPORT) & (t[e[:, 1]] == VertexTag.SUPPORT)
    assert np.all(new_edge_tags[boundary & both_sup] == VertexTag.SUPPORT)
    assert np.all(new_edge_tags[boundary & ~both_sup] == VertexTag.BOUNDARY)
    assert np.all(new_edge_tags[~boundary] == VertexTag.INTERIOR)
    assert np.all(s.tags[nv + ne :] == VertexTag.INTERIOR)
    assert np.array_equal(s.tags[:nv], t)
    # midpoints
    assert np.allclose(
        s.vertices[nv : nv + ne], 0.5 * (base.vertices[e[:, 0]] + base.vertices[e[:, 1]])
    )


def test_control_mesh_untouched():
    base = get_case("c1-384").plan()
    before = base.vertices.copy()
    subdivide(base, 1)
    assert np.array_equal(base.vertices, before)
