"""The plans a new user draws first: refused with the reason, or a package inspect passes.

Every row of the corpus (fabshell.bench.plans.MATRIX) runs through the CLI as a
user runs it and its package is read back by inspect (OCCT); the kernels behind
the refusals (forced_to_ground, form_kept, the mesh repairs) are checked on
their own against hand-computed cases.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fabshell.bench.plans import MATRIX, PlanRun, run_plan
from fabshell.core.hygiene import repair, unify_winding
from fabshell.core.mesh import QuadMesh, VertexTag
from fabshell.elements.figures import edge_ratios, vertex_gap_ratios
from fabshell.elements.metrics import MIN_EDGE_RATIO
from fabshell.errors import InputError
from fabshell.io import plans
from fabshell.io.inputs import load_case, load_mesh_file
from fabshell.io.obj import write_obj
from fabshell.shape.formcheck import (
    folded_in_plan,
    forced_to_ground,
    form_kept,
    release_corners,
    support_layout,
)


def _obj(tmp_path, name, P, F):
    path = tmp_path / f"{name}.obj"
    write_obj(path, plans.as_3d(P) if P.shape[1] == 2 else P, F)
    return path


# ------------------------------------------------------------------ kernels
def test_a_fully_supported_grid_is_forced_flat_from_its_corner_faces(tmp_path):
    sh = load_mesh_file(_obj(tmp_path, "r", *plans.rectangle()), ["boundary"])
    fg = forced_to_ground(sh.mesh)
    # the four corner faces (three supported vertices each) start the chain ...
    assert sorted(fg.seed_faces.tolist()) == [0, 3, 28, 31]
    # ... and it reaches every vertex that should rise
    assert fg.vertices.size == int(np.sum(sh.mesh.tags != VertexTag.SUPPORT)) == 21
    assert "--release-corners" in fg.message(sh.mesh)


def test_supports_that_leave_planar_quads_free_are_not_refused(tmp_path):
    for name, rule in [
        ("circle", "boundary"),
        ("ringed-square", "boundary"),
        ("square-5x5", "sides:xmin,xmax"),
    ]:
        sh = load_mesh_file(_obj(tmp_path, name, *plans.plan(name)), [rule], level=1)
        assert not forced_to_ground(sh.mesh).any
    for case in ("c1-912", "c1-512", "c2-48", "c1-384"):
        assert not forced_to_ground(load_case(case).mesh).any


def test_released_corners_free_every_chain(tmp_path):
    path = _obj(tmp_path, "l", *plans.l_shape())
    sh = load_mesh_file(path, ["boundary"], level=2)
    kept = release_corners(sh.base, sh.mesh, 1)
    # five convex corners, each with its two neighbours along the boundary
    assert int(np.sum((sh.base.tags == VertexTag.SUPPORT) & ~kept)) == 15
    sh2 = load_mesh_file(path, ["boundary"], level=2, release_corners=1)
    assert not forced_to_ground(sh2.mesh).any
    assert (
        sh2.source["released_supports"]
        == np.flatnonzero((sh.base.tags == VertexTag.SUPPORT) & ~kept).tolist()
    )


def test_form_kept_measures_moves_rise_ground_and_collapse(tmp_path):
    sh = load_mesh_file(_obj(tmp_path, "s", *plans.square()), ["corners"])
    v = sh.mesh.vertices.copy()
    free = sh.mesh.tags != VertexTag.SUPPORT
    found = sh.mesh.with_vertices(v + np.where(free, 2.0, 0.0)[:, None] * [0, 0, 1])
    assert form_kept(found, found, 0.25).passed
    flat = form_kept(found, sh.mesh, 0.25)  # the shell as flat as the 5 x 5 square became
    assert not flat.passed and flat.rise_kept == 0.0 and flat.max_move_m == pytest.approx(2.0)
    assert "rise" in flat.message()
    dip = found.vertices.copy()
    dip[7, 2] = -0.3
    low = form_kept(found, found.with_vertices(dip), 10.0)
    assert not low.passed and low.below_ground.tolist() == [7]
    assert form_kept(found, found.with_vertices(dip), 10.0, allow_below_ground=True).passed
    # a face shrunk to under half its area is reported, not refused (the built-in
    # cases' faces at supported corners shrink so and make valid elements)
    shrunk = found.vertices.copy()
    f = sh.mesh.faces[12]
    c = shrunk[f].mean(axis=0)
    shrunk[f] = c + 0.3 * (shrunk[f] - c)
    col = form_kept(found, found.with_vertices(shrunk), 10.0)
    assert 12 in col.shrunk_faces.tolist() and col.passed
    assert col.min_area_ratio == pytest.approx(0.09, rel=0.2)
    assert col.to_dict()["shrunk_faces"] == col.shrunk_faces.tolist()
    assert folded_in_plan(found, found).size == 0


def test_nearly_coincident_vertices_make_a_face_degenerate():
    P = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0.99, 1, 0]]], float)
    assert edge_ratios(P)[0] < MIN_EDGE_RATIO
    assert vertex_gap_ratios(P)[0] < MIN_EDGE_RATIO
    square = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    assert edge_ratios(square)[0] == 1.0 and vertex_gap_ratios(square)[0] == 1.0
    # a dart whose fourth vertex lies on the first: every edge long, a diagonal zero
    dart = np.array([[[0, 0, 0], [1, 0, 0], [0.01, 0.0, 0], [0, 1, 0]]], float)
    assert edge_ratios(dart)[0] > MIN_EDGE_RATIO
    assert vertex_gap_ratios(dart)[0] < MIN_EDGE_RATIO


def test_a_degenerate_planar_face_is_refused_with_what_the_user_can_change(tmp_path):
    """Planarization leaving a near-triangle (c2-49152 on its own supports: 32 faces)
    is refused naming the faces and a remedy the user has: for a built-in case
    another level (its supports are not the user's to release), for a plan of
    their own the released corners."""
    from fabshell.errors import FormError
    from fabshell.params import RunParameters
    from fabshell.pipeline import _hold_form, run_formfind

    def refusal(shell) -> str:
        stage = run_formfind(shell)
        relaxed, planar = stage.relaxed.mesh, stage.planar.mesh
        x = planar.vertices.copy()
        f = planar.faces[5]
        x[f[3]] = x[f[0]] + 0.01 * (x[f[3]] - x[f[0]])  # vertex 3 onto vertex 0
        with pytest.raises(FormError) as err:
            _hold_form(shell, relaxed, planar.with_vertices(x), RunParameters(), None, {})
        named = str(err.value).split(" with nearly coincident vertices")[0]
        assert 5 in [int(i) for i in named.split("faces ")[1].split(", ")]
        return str(err.value)

    built_in = refusal(load_case("c2-48"))
    assert "--level" in built_in and "--release-corners" not in built_in
    own = refusal(load_mesh_file(_obj(tmp_path, "c", *plans.plan("circle")), ["boundary"]))
    assert "--release-corners" in own


def test_supports_at_one_point_or_on_one_line_are_warned_and_the_rest_not(tmp_path, capsys):
    path = _obj(tmp_path, "s", *plans.square())
    for rule in ("ids:14", "sides:xmin", "ids:0,7,14,21"):  # a point, a side, a diagonal row
        w = support_layout(load_mesh_file(path, [rule]).mesh)
        assert w is not None and "bending" in w, rule
    assert "one vertex (14)" in support_layout(load_mesh_file(path, ["ids:14"]).mesh)
    assert "all on one line" in support_layout(load_mesh_file(path, ["sides:xmin"]).mesh)
    for rule in ("corners", "sides:xmin,xmax", "boundary", "ids:0,5,30"):
        sh = load_mesh_file(path, [rule])
        assert support_layout(sh.mesh) is None and sh.source["warnings"] == [], rule
    # the command line says so on stderr, and the package's summary too
    from fabshell.cli import main

    out = tmp_path / "pkg"
    argv = ["run", "--mesh", str(path), "--supports", "sides:xmin", "--rise", "2"]
    code = main(argv + ["--out", str(out), "--no-brep", "--quiet", "--max-attempts", "5"])
    err = capsys.readouterr().err
    assert code in (0, 3) and "warning: the shell stands on 6 vertices" in err
    man = json.loads((out / "manifest.json").read_text())
    assert man["source"]["warnings"] and "**Warning**" in (out / "report/summary.md").read_text()


# ------------------------------------------------------------------ hygiene
def test_an_unwelded_mesh_is_welded_and_reported(tmp_path, capsys):
    P, F = plans.square()
    Pu, Fu = plans.unwelded(P, F)
    path = _obj(tmp_path, "unwelded", Pu, Fu)
    sh = load_mesh_file(path, ["corners"])
    assert sh.mesh.n_vertices == len(P) and sh.mesh.n_faces == len(F)
    rep = sh.source["repairs"]
    assert rep["welded_vertices"] == len(Pu) - len(P)
    assert any("welded" in line for line in rep["lines"])
    from fabshell.cli.arguments import _tell_input

    _tell_input(sh)  # what the command line prints on reading it
    assert f"unwelded.obj: welded {len(Pu) - len(P)} vertices" in capsys.readouterr().err
    # support ids are the file's: vertex 0 of the file is the first face's first corner
    sh_ids = load_mesh_file(path, ["ids:0"])
    assert int(np.sum(sh_ids.mesh.tags == VertexTag.SUPPORT)) == 1


def test_a_face_wound_the_other_way_is_turned_round(tmp_path):
    P, F = plans.misoriented(*plans.square(), flip=(3,))
    sh = load_mesh_file(_obj(tmp_path, "mis", P, F), ["corners"])
    assert sh.source["repairs"]["flipped_faces"] == [3]
    ref = load_mesh_file(_obj(tmp_path, "ref", *plans.square()), ["corners"])
    assert np.array_equal(sh.mesh.faces, ref.mesh.faces)


def test_a_non_orientable_mesh_is_still_refused_naming_faces(tmp_path):
    # a Moebius strip of 6 quads: no winding makes every shared edge opposite
    n = 6
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack([3 * np.cos(t), 3 * np.sin(t), np.zeros(n)])
    half = 0.5 * t
    w = np.column_stack([np.cos(half) * np.cos(t), np.cos(half) * np.sin(t), np.sin(half)])
    V = np.vstack([ring - w, ring + w])
    F = [[i, (i + 1) % n, n + (i + 1) % n, n + i] for i in range(n - 1)]
    F.append([n - 1, n, 0, 2 * n - 1])  # the twist: the last face joins the other side
    faces, flipped = unify_winding(np.array(F))
    with pytest.raises(InputError, match="faces"):
        QuadMesh(V, faces)
    _, _, rep = repair(V, np.array(F), 1e-9)
    assert rep.welded_vertices == 0


# ------------------------------------------------------------------ the corpus
ATTEMPTS = 300  # per row of the corpus: every row that makes a package makes it within


def test_a_budget_that_ends_before_any_k_is_feasible_is_a_named_failure_without_a_package(
    tmp_path,
):
    """The 8 x 4 rectangle at level 1 with its corners released: its orbits fail
    (degenerate faces: bevels shorten a corner element's top edge to 4 % of the
    longest) and ten attempts do not repair them.  The run exits 3 naming the
    failing tolerance and the budget, and writes nothing (its elements could not
    be built); with the corpus's budget the same plan gives a package."""
    row = next(r for r in MATRIX if r.plan == "rectangle-8x4" and r.level == 1 and r.release)
    rec = run_plan(row, tmp_path, max_seconds=120.0, max_attempts=10)
    err = rec["stderr"]
    assert rec["exit"] == 3 and not rec["package"], err
    assert "degenerate faces" in err and "attempt budget of 10" in err
    assert "no package was written" in err
    assert not any(tmp_path.glob("pkg-*"))


@pytest.mark.slow
@pytest.mark.parametrize("row", [r for r in MATRIX if r.level < 3], ids=lambda r: r.label)
def test_every_user_plan_gives_a_verified_package_or_a_named_refusal(tmp_path, row: PlanRun):
    # an attempt budget, so that the answer does not depend on the machine's speed or load
    rec = run_plan(row, tmp_path, max_seconds=120.0, max_attempts=ATTEMPTS)
    err = rec["stderr"]
    assert "Traceback" not in err and "internal error" not in err, err
    assert rec["exit"] in (0, 2, 3), err
    if rec["exit"] == 0:
        assert rec["package"] and rec["feasible"] and rec["inspect"], rec
        assert rec["rise_kept"] >= 0.9  # the form found, not a flat shell
        if rec["orbits"] > 1:
            assert rec["k"] < rec["orbits"]
    elif rec["package"]:  # tolerances no k met: the package says which
        assert not rec["feasible"] and rec["failing"]
        assert "failing:" in err
    else:  # refused: one line naming the reason and the faces or the option
        line = err.splitlines()[-1]
        assert line.startswith("fabshell: error:")
        assert "faces" in line or "support" in line, line
        assert not any(tmp_path.glob("pkg-*/manifest.json"))
    grids = ("square-5x5", "rectangle-8x4", "l-6x6", "square-6x6-opening")
    if row.supports == ("boundary",) and row.release is None and row.plan in grids:
        # a fully supported plan with corners: answered before form finding, with the alternative
        assert rec["exit"] == 2 and "three supported corners" in err and "--release-corners" in err
    if row.package is True:
        assert rec["exit"] == 0, err
    elif row.package is False:  # no verified package: refused, or infeasible and said so
        assert rec["exit"] != 0, rec


def test_a_corpus_package_records_the_form_kept_and_the_repairs(tmp_path):
    rec = run_plan(PlanRun("circle", ("boundary",), 0, None, "unwelded"), tmp_path, 8.0)
    assert rec["exit"] == 0 and rec["inspect"]
    (man_path,) = tmp_path.glob("pkg-*/manifest.json")
    man = json.loads(man_path.read_text())
    fk = man["metrics"]["form_kept"]
    assert fk["pass"] and fk["tolerance"] == 0.25 and fk["final"]["vertices_below_ground"] == 0
    assert man["source"]["repairs"]["welded_vertices"] > 0
    summary = (man_path.parent / "report" / "summary.md").read_text()
    assert "form kept" in summary and "repaired on reading" in summary
