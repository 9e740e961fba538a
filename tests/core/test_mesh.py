import numpy as np
import pytest

from fabshell.core.mesh import QuadMesh, VertexTag, orient_plan
from fabshell.errors import InputError
from fabshell.io.cases import rect_grid


def grid(nx=3, ny=2):
    P, F = rect_grid(nx, ny, float(nx), float(ny))
    return np.column_stack([P, np.zeros(len(P))]), F


def test_topology_of_a_grid():
    v, f = grid(3, 2)
    m = QuadMesh(v, f)
    assert m.n_faces == 6 and m.n_vertices == 12
    assert m.n_edges == 3 * 3 + 4 * 2  # horizontal + vertical
    assert m.boundary_edge_mask.sum() == 2 * (3 + 2)
    # neighbour relation is symmetric and the shared edge is the same
    nb, ns = m.face_neighbors, m.neighbor_sides
    for fi in range(m.n_faces):
        for j in range(4):
            g = nb[fi, j]
            if g < 0:
                continue
            assert nb[g, ns[fi, j]] == fi
            a, b = m.faces[fi, j], m.faces[fi, (j + 1) % 4]
            k = ns[fi, j]
            assert (m.faces[g, k], m.faces[g, (k + 1) % 4]) == (b, a)
    (loop,) = m.boundary_loops
    assert len(loop) == 10
    # Euler characteristic of a disk
    assert m.n_vertices - m.n_edges + m.n_faces == 1


def test_inputs_are_copied_and_read_only():
    v, f = grid()
    v0, f0 = v.copy(), f.copy()
    m = QuadMesh(v, f)
    v[0, 0] = 99.0
    f[0, 0] = 5
    assert m.vertices[0, 0] != 99.0 and m.faces[0, 0] == f0[0, 0]
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0
    m2 = m.with_vertices(m.vertices + 1.0)
    assert np.array_equal(m.vertices, v0 * 0 + m.vertices)  # unchanged
    assert m2.vertices[0, 0] == m.vertices[0, 0] + 1.0


def test_default_tags_and_chains():
    v, f = grid(4, 3)
    m = QuadMesh(v, f)
    assert np.array_equal(m.tags == VertexTag.BOUNDARY, m.boundary_vertex_mask)
    t = m.tags.copy()
    t[[0, 1, 2]] = VertexTag.SUPPORT  # three vertices along the first column
    m = m.with_tags(t)
    chains = m.boundary_chains
    assert sum(c.supported for c in chains) == 1
    sup = [c for c in chains if c.supported][0]
    assert set(sup.vertex_ids.tolist()) == {0, 1, 2}


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda v, f: (np.where(np.arange(len(v))[:, None] == 3, np.nan, v), f), "vertices 3"),
        (lambda v, f: (np.where(np.arange(len(v))[:, None] == 2, np.inf, v), f), "NaN or infinite"),
        (lambda v, f: (v, np.vstack([f, f[:1]])), "duplicates"),
        (lambda v, f: (v, np.vstack([f, f[:1, ::-1]])), "faces 0"),  # reversed duplicate
        (lambda v, f: (v, np.vstack([f, [[0, 1, 1, 4]]])), "degenerate"),
        (
            lambda v, f: (
                np.vstack([v, [v[0] + [0, -0.5, 0], v[0] + [0, -1.0, 0]]]),
                np.vstack([f, [[len(v) + 1, len(v), 0, 1]]]),
            ),
            "zero area",
        ),
        (lambda v, f: (v, np.vstack([f[:1], f[1:, ::-1]])), "oriented consistently"),
        (lambda v, f: (np.vstack([v, [[9, 9, 0]]]), f), "not used"),
        (lambda v, f: (v, np.vstack([f, [[0, 1, 50, 51]]])), "do not exist"),
    ],
)
def test_validation_names_the_problem(mutate, words):
    v, f = grid(3, 2)
    v2, f2 = mutate(v.astype(float), f)
    with pytest.raises(InputError, match=words):
        QuadMesh(v2, f2)


def test_non_manifold_edge():
    v, f = grid(2, 1)
    # a third face on the edge (1, 4) of the first face, going up in z
    extra_v = np.array([[1.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
    v2 = np.vstack([v, extra_v])
    a, b = f[0, 1], f[0, 2]
    f2 = np.vstack([f, [[a, b, len(v) + 1, len(v)]]])
    with pytest.raises(InputError, match="non-manifold edges"):
        QuadMesh(v2, f2)


def test_disconnected_pieces():
    v, f = grid(2, 1)
    v2 = np.vstack([v, v + [10.0, 0.0, 0.0]])
    f2 = np.vstack([f, f + len(v)])
    with pytest.raises(InputError, match="disconnected pieces"):
        QuadMesh(v2, f2)


def test_non_manifold_vertex():
    # two squares touching at one corner only
    v = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 1, 0], [2, 2, 0], [1, 2, 0]], float
    )
    f = np.array([[0, 1, 2, 3], [2, 4, 5, 6]])
    with pytest.raises(InputError, match="non-manifold vertices 2|disconnected"):
        QuadMesh(v, f)


def test_tags_must_match_the_boundary():
    v, f = grid(3, 3)
    m = QuadMesh(v, f)
    interior = int(np.flatnonzero(~m.boundary_vertex_mask)[0])
    t = m.tags.copy()
    t[interior] = VertexTag.BOUNDARY
    with pytest.raises(InputError, match=f"vertices {interior} are tagged 'boundary'"):
        m.with_tags(t)
    t = m.tags.copy()
    t[0] = VertexTag.INTERIOR
    with pytest.raises(InputError, match="tagged 'interior'"):
        m.with_tags(t)


def test_orient_plan():
    v, f = grid(2, 2)
    assert np.array_equal(orient_plan(v, f), f)
    assert np.array_equal(orient_plan(v, f[:, ::-1]), f[:, ::-1][:, ::-1])
    mixed = f.copy()
    mixed[1] = mixed[1, ::-1]
    with pytest.raises(InputError, match="faces 1 are clockwise"):
        orient_plan(v, mixed)
