"""Corner trims at nodes: two elements meeting at a vertex only that overlap by a known
amount, trimmed apart, measured by OCCT (volumes and the common of the two solids)."""

from __future__ import annotations

import numpy as np
import pytest

from fabshell.cad.export import make_solid, solid_volume
from fabshell.elements.figures import volumes
from fabshell.elements.trims import (
    body_depths_trimmed,
    depths_most_trimmed,
    node_trims,
    nominal_corners,
    overlap_cuts,
    polyhedron,
    solid_volumes,
    trimmed_points,
)

H = 0.1


def _box(x0, x1, y0, y1):
    b = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)
    return np.vstack([b, b + [0, 0, H]])


def _common_m3(a, b) -> float:
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common

    op = BRepAlgoAPI_Common(a, b)
    op.Build()
    return solid_volume(op.Shape())


def test_two_elements_crossing_at_a_node_are_trimmed_apart():
    """A (1 x 1 m) and C from (0.95, 0.95): their corners at the node overlap in a
    5 cm square.  A trim d cuts A's corner along x + y = 2 - d and C's along
    x + y = 1.9 + d, so d = 0.05 m separates them, exactly."""
    V = np.stack([_box(0.0, 1.0, 0.0, 1.0), _box(0.95, 2.0, 0.95, 2.0)])
    pair = np.array([[0, 2, 1, 0]])  # A's corner 2 (1, 1), C's corner 0
    assert body_depths_trimmed(V, np.zeros((2, 4)), [0], [1])[0] == pytest.approx(0.05, abs=1e-12)
    pairs, cuts = overlap_cuts(V, pair, np.zeros((0, 4), int))
    slots = node_trims(
        V,
        pairs,
        cuts,
        corner_slot=np.tile(np.arange(4), (2, 1)),
        labels=np.array([0, 1]),
        k=2,
        tol_m=1e-6,
    )
    assert slots[0, 2] == pytest.approx(0.05, abs=1e-6)
    assert slots[1, 0] == pytest.approx(0.05, abs=1e-6)
    assert np.count_nonzero(slots) == 2
    T = np.zeros((2, 4))
    T[0, 2], T[1, 0] = slots[0, 2], slots[1, 0]
    assert body_depths_trimmed(V, T, [0], [1])[0] <= 1e-6
    # OCCT: the untrimmed solids share 0.05^2 x H, the trimmed ones nothing, and each
    # trimmed solid's volume is its box less the prism d^2 / 2 x H
    a0, c0 = make_solid(V[0]), make_solid(V[1])
    assert _common_m3(a0, c0) == pytest.approx(0.05**2 * H, rel=1e-9)
    a, c = make_solid(V[0], "A", T[0]), make_solid(V[1], "C", T[1])
    assert _common_m3(a, c) < 1e-12
    d = T[0, 2]
    assert solid_volume(a) == pytest.approx(H - 0.5 * d**2 * H, rel=1e-9)
    assert solid_volumes(V, T)[0] == pytest.approx(solid_volume(a), rel=1e-12)


def test_overlaps_no_trim_within_the_cap_parts_are_found():
    """The search refuses a merge whose package would fail joints_overlap: pairs that
    even the most trim within a quarter of the shorter edge cannot part.  A 5 cm
    crossing of 1 m elements: parted (cap 0.25); of 0.15 m elements (cap 0.0375):
    not; with no corner that may be cut: the whole 0.05; and the small
    pair parted when another pair of the same molds trims the shared slots further."""
    pair = np.array([[0, 2, 1, 0]])
    none = np.zeros((0, 4), int)
    own = (np.tile(np.arange(4), (2, 1)), np.array([0, 1]), 2)
    big = np.stack([_box(0.0, 1.0, 0.0, 1.0), _box(0.95, 2.0, 0.95, 2.0)])
    assert depths_most_trimmed(big, *overlap_cuts(big, pair, none), *own)[0] <= 0
    small = np.stack([_box(0.85, 1.0, 0.85, 1.0), _box(0.95, 1.1, 0.95, 1.1)])
    pairs, cuts = overlap_cuts(small, pair, none)
    # cut along x + y = 2 - d and 1.9 + d at d = 0.0375: 0.025 apart in x + y, left
    left = (0.1 - 2 * 0.0375) / np.sqrt(2)
    assert depths_most_trimmed(small, pairs, cuts, *own)[0] == pytest.approx(left, abs=1e-9)
    uncut = depths_most_trimmed(small, pairs, np.zeros_like(cuts), *own)[0]
    assert uncut == pytest.approx(0.05, abs=1e-12)
    four = np.stack([*small, _box(2.0, 3.0, 2.0, 3.0), _box(2.95, 4.0, 2.95, 4.0)])
    pairs, cuts = overlap_cuts(four, np.array([[0, 2, 1, 0], [2, 2, 3, 0]]), none)
    shared = (np.tile(np.arange(4), (4, 1)), np.array([0, 1, 0, 1]), 2)
    assert np.all(depths_most_trimmed(four, pairs, cuts, *shared) <= 0)
    assert node_trims(four, pairs, cuts, *shared[:2], 2, 1e-6)[0, 2] == pytest.approx(
        0.05, abs=1e-6
    )


def test_trimmed_points_faces_and_the_corners_found_again():
    V = _box(0.0, 1.2, 0.0, 0.8)[None]
    P0 = trimmed_points(V, np.zeros((1, 4)))
    points, faces = polyhedron(P0[0])
    assert len(points) == 8 and len(faces) == 6
    assert solid_volumes(V, np.zeros((1, 4)))[0] == pytest.approx(volumes(V)[0], rel=1e-12)
    T = np.array([[0.1, 0.0, 0.05, 0.0]])
    P = trimmed_points(V, T)
    points, faces = polyhedron(P[0])
    assert len(points) == 12  # two corners, each one point more at the top and bottom
    assert sorted(len(f) for f in faces) == [4] * 6 + [6, 6]
    assert np.abs(nominal_corners(P) - V).max() < 1e-12
    # a chamfer is a parallelogram: its top edge is its bottom edge lifted by the
    # element's vertical edge
    assert np.allclose(P[0, 8:] - P[0, :8], [0, 0, H])
    solid = make_solid(V[0], "E", T[0])  # valid, and its volume checked, by OCCT
    assert solid_volume(solid) == pytest.approx(1.2 * 0.8 * H - 0.5 * (0.1**2 + 0.05**2) * H)


def test_a_dart_is_cut_into_two_convex_pieces_and_its_neighbour_trimmed_at_its_notch():
    """A dart (reflex corner 3 at (1.4, 0.6)) and B across its side 3 (corner 3 to 0):
    the dart's two pieces fill it exactly; of the contact, the corner to trim is B's
    corner at the dart's reflex corner, which B's neighbours can lean into the notch."""
    from scipy.spatial import ConvexHull

    from fabshell.elements.joints import reflex_corners
    from fabshell.elements.trims import _pieces

    b = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [1.4, 0.6, 0]], float)
    D = np.vstack([b, b + [0, 0, H]])
    q = np.array([[0, 0, 0], [1.4, 0.6, 0], [1.0, 1.6, 0], [-0.5, 1.0, 0]], float)
    B = np.vstack([q, q + [0, 0, H]])
    V = np.stack([D, B])
    assert reflex_corners(V).tolist() == [3, -1]
    pieces = _pieces(trimmed_points(V, np.zeros((2, 4)))[0], 3)
    assert sum(ConvexHull(p).volume for p in pieces) == pytest.approx(volumes(V)[0], rel=1e-12)
    # D's side 3 runs from its corner 3 to 0; B's side 0 from its corner 0 (D's 0) to 1
    pairs, cuts = overlap_cuts(V, np.zeros((0, 4), int), np.array([[0, 3, 1, 0]]))
    assert pairs.tolist() == [[0, 1]]
    assert not cuts[0, 0].any() and cuts[0, 1].tolist() == [False, True, False, False]
    # apart as built: nothing to trim
    assert body_depths_trimmed(V, np.zeros((2, 4)), [0], [1])[0] <= 1e-9


def _hull_depth(A: np.ndarray, B: np.ndarray) -> float:
    """The separating-axis depth of the convex hulls of point sets ``A``, ``B`` from
    scipy's hulls: every facet normal of either, every cross product of their
    edges (the reference the fixed-combinatorics test is checked against)."""
    from scipy.spatial import ConvexHull

    from fabshell.core.geometry import cross
    from fabshell.elements.joints import _axis_overlap

    def axes(Q):
        h = ConvexHull(np.unique(np.round(Q, 12), axis=0))
        e = h.points[h.simplices[:, [1, 2, 0]]] - h.points[h.simplices]
        return h.equations[:, :3], e.reshape(-1, 3)

    (na, ea), (nb, eb) = axes(A), axes(B)
    ax = np.concatenate([na, nb, cross(ea[:, None], eb[None]).reshape(-1, 3)])
    return float(_axis_overlap(ax[None], A[None], B[None])[0])


def test_darts_depths_match_their_pieces_hulls_and_occt_on_a_built_in_shell(rng):
    """c1-912's elements (16 darts; bisector bevels, each turned by up to 0.02 rad) with
    random corner trims: every pair with a dart
    that meets at a node or shares an edge, measured piece by piece by the fixed
    faces and edges of the pieces, is as deep as scipy's hulls of the same pieces
    say wherever either finds an overlap, apart wherever they are; and OCCT's
    common of the trimmed solids has volume exactly where the depth is clearly
    positive."""
    from conftest import formfound

    from fabshell.cad.export import make_solid
    from fabshell.core.geometry import best_fit_planes
    from fabshell.elements.hexahedra import build_elements, exact_bevels
    from fabshell.elements.joints import reflex_corners
    from fabshell.elements.metrics import contacts, vertex_pairs
    from fabshell.elements.trims import _pieces, trim_caps

    mesh = formfound("c1-912").planar.mesh
    Q = mesh.vertices[mesh.faces]
    bevels = exact_bevels(mesh, best_fit_planes(Q)[1]) + rng.uniform(-0.02, 0.02, (len(Q), 4))
    V = build_elements(Q, 0.1, bevels).vertices
    reflex = reflex_corners(V)
    assert np.count_nonzero(reflex >= 0) >= 8
    pairs = np.concatenate([vertex_pairs(mesh)[:, [0, 2]], contacts(mesh)[:, [0, 2]]])
    pairs = pairs[(reflex[pairs] >= 0).any(axis=1)]
    T = trim_caps(V) * rng.uniform(0, 1, (len(V), 4)) * (rng.uniform(size=(len(V), 4)) < 0.6)
    depth = body_depths_trimmed(V, T, pairs[:, 0], pairs[:, 1])
    P = trimmed_points(V, T)
    ref = np.array(
        [
            max(
                _hull_depth(x, y)
                for x in _pieces(P[a], reflex[a])
                for y in _pieces(P[b], reflex[b])
            )
            for a, b in pairs
        ]
    )
    over = (depth > 1e-9) | (ref > 1e-9)
    assert over.sum() >= 10 and (~over).sum() >= 10
    np.testing.assert_allclose(depth[over], ref[over], atol=1e-9)
    assert np.all(depth[~over] <= 1e-9) and np.all(ref[~over] <= 1e-9)
    checked = [*np.flatnonzero(depth > 2e-3)[:3], *np.flatnonzero(depth < -2e-3)[:3]]
    assert len(checked) == 6
    for i in checked:
        a, b = pairs[i]
        common = _common_m3(make_solid(V[a], "A", T[a]), make_solid(V[b], "B", T[b]))
        assert (common > 1e-9) == (depth[i] > 0), (a, b, depth[i], common)
