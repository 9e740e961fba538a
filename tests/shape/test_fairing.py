"""Fairing takes creases out of a form-found shell, and leaves a fair one alone."""

import numpy as np
from conftest import formfound

from fabshell.core.geometry import diagonal_distance
from fabshell.core.mesh import VertexTag
from fabshell.shape.fairing import TRIGGER_RAD, fair, orientations


def test_fair_shell_is_not_touched():
    st = formfound("c2-192")
    r = fair(st.relaxed.mesh, st.planar.mesh)
    assert not r.applied and r.mesh is st.planar.mesh and r.orientation_before_rad < TRIGGER_RAD


def test_creases_of_a_form_found_shell_are_faired():
    """c2-3072's form-found shell has faces tilted 0.33 rad from its design surface (the
    start of the creases that break c2-12288); asked for 0.25 rad, fairing gets there, the
    faces are planar again, supports do not move and boundary vertices stay on their
    plan outline."""
    st = formfound("c2-3072")
    planar = st.planar.mesh
    before = orientations(planar)
    assert before.max() > 0.3
    r = fair(st.relaxed.mesh, planar, trigger_rad=0.25, target_rad=0.25)
    assert r.applied and r.orientation_before_rad == before.max()
    assert r.faces_over_trigger == int(np.sum(before > 0.25))
    after = orientations(r.mesh)
    assert after.max() <= 0.25 and r.orientation_after_rad == after.max()
    assert np.abs(diagonal_distance(r.mesh.face_points())).max() < 1e-6
    support = planar.tags == VertexTag.SUPPORT
    np.testing.assert_array_equal(r.mesh.vertices[support], planar.vertices[support])
    bnd = planar.boundary_vertex_mask
    np.testing.assert_allclose(r.mesh.vertices[bnd, :2], planar.vertices[bnd, :2], atol=1e-12)
    moved = np.linalg.norm(r.mesh.vertices - planar.vertices, axis=1).max()
    assert r.max_move_m == moved > 0
    assert r.to_dict()["trigger_rad"] == 0.25


def test_fairing_switched_off_keeps_the_shell_and_says_so():
    st = formfound("c2-3072")
    planar = st.planar.mesh
    before = orientations(planar)
    r = fair(st.relaxed.mesh, planar, trigger_rad=0.25, target_rad=0.25, enabled=False)
    assert not r.applied and r.disabled and r.mesh is planar and r.max_move_m == 0.0
    assert r.faces_over_trigger == int(np.sum(before > 0.25)) > 0
    assert r.to_dict()["disabled"] is True


def test_no_fairing_option_reaches_the_parameters(tmp_path):
    from fabshell.cli import build_parser
    from fabshell.cli.arguments import run_parameters
    from fabshell.io.config import read_config, run_values
    from fabshell.params import RunParameters

    args = build_parser().parse_args(["run", "c2-48", "--no-fairing"])
    assert run_parameters(args).fairing is False
    assert run_parameters(build_parser().parse_args(["run", "c2-48"])).fairing is True
    f = tmp_path / "design.toml"
    f.write_text("[shape]\nfairing = false\n")
    assert RunParameters.from_dict(run_values(read_config(f)), str(f)).fairing is False
