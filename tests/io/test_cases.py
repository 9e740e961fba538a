import numpy as np
import pytest
from conftest import formfound

from fabshell.core.mesh import VertexTag
from fabshell.errors import InputError
from fabshell.io.cases import case_names, get_case

EXPECTED_N = {
    "c1-912": 912,
    "c1-512": 512,
    "c1-384": 384,
    "c1-768": 768,
    "c2-48": 48,
    "c2-192": 192,
    "c2-768": 768,
    "c2-3072": 3072,
}


def test_the_eight_cases_exist_with_their_face_counts():
    assert set(case_names()) == set(EXPECTED_N)
    for name, n in EXPECTED_N.items():
        assert get_case(name).plan().n_faces == n


@pytest.mark.parametrize("name", list(EXPECTED_N))
def test_mean_edge_length_within_10_percent_of_the_paper(name):
    st = formfound(name)
    ours = st.relaxed.mesh.mean_edge_length()
    paper = get_case(name).paper.l_avg_m
    assert abs(ours / paper - 1) <= 0.10, (ours, paper)
    assert st.relaxed.converged


def test_singularities_and_supports():
    def interior_valence(name, val):
        m = get_case(name).plan()
        return int(np.sum((m.valence == val) & ~m.boundary_vertex_mask))

    assert interior_valence("c1-912", 3) == 0 and interior_valence("c1-912", 5) == 0
    assert interior_valence("c1-384", 6) == 1
    assert interior_valence("c1-768", 6) == 2
    assert interior_valence("c2-48", 3) == 4
    assert interior_valence("c2-3072", 3) == 4
    # c1-912: every boundary vertex but the four corners is a support
    m = get_case("c1-912").plan()
    b = m.boundary_vertex_mask
    assert np.sum(b & (m.tags == VertexTag.SUPPORT)) == b.sum() - 4
    # c1-512: the short sides (17 vertices each) are supported
    m = get_case("c1-512").plan()
    assert np.sum(m.tags == VertexTag.SUPPORT) == 34
    # c2-48: supports on 4 arcs of 45 degrees centred on the diagonals
    m = get_case("c2-48").plan()
    sup = m.vertices[m.tags == VertexTag.SUPPORT]
    ang = np.degrees(np.arctan2(sup[:, 1], sup[:, 0])) % 90
    assert np.all(np.abs(ang - 45) <= 22.5 + 1e-9) and len(sup) == 12


def test_c2_family_names_resolve():
    assert get_case("c2-12288").plan().n_faces == 12288
    with pytest.raises(InputError, match="unknown case"):
        get_case("c2-100")
    with pytest.raises(InputError, match="known cases"):
        get_case("nope")


@pytest.mark.parametrize("name", case_names())
def test_every_case_keeps_its_form_through_planarization_and_fairing(name):
    """Each built-in case passes the form checks the pipeline applies to a
    user's plan (its faces at supported corners shrink to 31-50 % of their
    form-found area: reported, not refused), no face is degenerate, and the
    pipeline would not refuse it."""
    from fabshell.elements.figures import vertex_gap_ratios
    from fabshell.elements.metrics import MIN_EDGE_RATIO
    from fabshell.io.inputs import load_case
    from fabshell.shape.fairing import fair
    from fabshell.shape.formcheck import SHRUNK_AREA_RATIO, folded_in_plan, form_kept

    shell = load_case(name)
    stage = formfound(name)
    relaxed, planar = stage.relaxed.mesh, stage.planar.mesh
    assert folded_in_plan(relaxed, planar).size == 0
    faired = fair(relaxed, planar, enabled=True).mesh
    for mesh in (planar, faired):
        assert vertex_gap_ratios(mesh.face_points()).min() >= MIN_EDGE_RATIO
        kept = form_kept(relaxed, mesh, 0.25, shell.below_ground_allowed)
        assert kept.passed, kept.message()
        assert kept.min_area_ratio > 0.25
        assert kept.shrunk_faces.size == np.count_nonzero(
            _areas(mesh) < SHRUNK_AREA_RATIO * _areas(relaxed)
        )


def _areas(mesh) -> np.ndarray:
    p = mesh.face_points()
    d1, d2 = p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]
    return 0.5 * np.linalg.norm(np.cross(d1, d2), axis=1)
