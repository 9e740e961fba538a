"""Warm starts: a search that starts from a package (e.g. of stricter tolerances)."""

import json
import shutil

import numpy as np
import pytest
from conftest import formfound

from fabshell.cli import main
from fabshell.io.manifest import load_manifest, warm_start_from_manifest
from fabshell.params import RunParameters
from fabshell.search import MergeSearch, WarmStart
from fabshell.shape.surface import build_design_surface
from fabshell.shape.symmetry import detect_symmetry, symmetrize


@pytest.fixture(scope="module")
def search():
    planar = formfound("c2-48").planar.mesh
    sym = detect_symmetry(planar)
    planar = symmetrize(planar, sym)
    return MergeSearch(planar, build_design_surface(planar), sym, RunParameters())


def test_package_becomes_the_same_search_state(c2_48_package, search):
    _, out, man = c2_48_package
    w = warm_start_from_manifest(load_manifest(out), str(out))
    st = search.state_from_warm_start(w)
    assert st.k == man["k"]
    a = search.evaluator.assignment(st.orbit_label, st.orbit_perm)
    # same partition (cluster ids may be numbered differently) and the same mold slots
    pairs = {(int(x), int(y)) for x, y in zip(a.labels, w.labels, strict=True)}
    assert len(pairs) == man["k"]
    np.testing.assert_array_equal(a.perm, w.perm)
    m, _ = search.evaluator.measure(st.x, a, st.slot_bevels)
    assert m.feasible  # the package met every tolerance, so its state does
    # the package's figures are measured on its solids with the joints' setbacks, the
    # state's without: the setback of a mold edge moves each member's corner a little
    # differently (second order: ~2e-4 mm on c2-48)
    assert m.congruence_error_mm.value == pytest.approx(
        man["metrics"]["congruence_error_mm"]["value"], abs=1e-3
    )


def test_search_without_time_ends_at_the_start(c2_48_package, search):
    """With no time to merge, the search from the orbits is still at k = N/g, above the
    start's k, so the answer is the start itself: k never ends above it."""
    _, out, man = c2_48_package
    w = warm_start_from_manifest(load_manifest(out), str(out))
    r = search.run(max_seconds=0.0, start=w)
    assert r.feasible and r.k == man["k"] < search.sym.n_orbits
    assert "warm start" in r.established and "k_min <=" in r.established
    notes = [rec.note for rec in r.records]
    assert notes[1].startswith("warm start") and notes[2].startswith("continuing from the warm")
    np.testing.assert_allclose(r.state.x, np.array(man["optimized_mesh"]["vertices"]))


def test_answer_that_splits_an_orbit_is_refused(c2_48_package, search):
    _, out, _ = c2_48_package
    w = warm_start_from_manifest(load_manifest(out), str(out))
    labels = w.labels.copy()
    f = int(np.flatnonzero(search.sym.face_orbit == search.sym.face_orbit[0])[1])
    labels[f] = (labels[f] + 1) % (labels.max() + 1)  # one face of orbit 0 in another set
    bad = WarmStart(labels, w.perm, w.vertices, w.slot_bevels, "tampered", w.faces)
    with pytest.raises(ValueError, match="symmetry orbit"):
        search.state_from_warm_start(bad)


def test_looser_run_starts_from_the_stricter_package(c2_48_package, tmp_path, capsys):
    _, strict, man = c2_48_package
    out = tmp_path / "loose"
    args = ["run", "c2-48", "--tol-congruence-mm", "10", "--start-from", str(strict)]
    code = main([*args, "--out", str(out), "--no-brep", "--quiet"])
    assert code == 0
    loose = json.loads((out / "manifest.json").read_text())
    assert loose["k"] <= man["k"]
    warm = [r for r in loose["search"] if r["note"].startswith("warm start")]
    assert len(warm) == 1 and warm[0]["feasible"] and warm[0]["k"] == man["k"]
    assert loose["effective_config"]["input"]["start_from"] == str(strict.resolve())
    # the package's design.toml re-runs it with the same start; the summary names it
    assert "start_from" in (out / "design.toml").read_text()
    summary = (out / "report" / "summary.md").read_text()
    assert f"Warm start: warm start from {strict}" in summary and "meets these" in summary


def test_start_that_misses_the_tolerances_falls_back_to_the_orbits(c2_48_package, tmp_path):
    _, strict, man = c2_48_package
    tol = 0.5 * man["metrics"]["congruence_error_mm"]["value"]
    out = tmp_path / "stricter"
    code = main(
        ["run", "c2-48", "--tol-congruence-mm", f"{tol:.4f}", "--start-from", str(strict)]
        + ["--out", str(out), "--no-brep", "--quiet"]
    )
    doc = json.loads((out / "manifest.json").read_text())
    warm = next(r for r in doc["search"] if r["note"].startswith("warm start"))
    assert not warm["feasible"] and "congruence_error_mm" in warm["note"]
    assert "symmetry orbits" in doc["k_established"] and code == 0 and doc["feasible"]


def test_start_from_another_mesh_is_an_input_error(c2_48_package, tmp_path, capsys):
    _, strict, _ = c2_48_package
    other = tmp_path / "other"
    shutil.copytree(strict, other, ignore=shutil.ignore_patterns("*.step", "*.igs"))
    doc = json.loads((other / "manifest.json").read_text())
    doc["optimized_mesh"]["faces"][0] = doc["optimized_mesh"]["faces"][0][::-1]
    (other / "manifest.json").write_text(json.dumps(doc))
    out = tmp_path / "never"
    code = main(["run", "c2-48", "--start-from", str(other), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "another mesh" in err and str(other) in err
    assert not out.exists()
    code = main(["run", "c2-48", "--start-from", str(tmp_path / "nothing"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "--start-from" in err and not out.exists()


def test_start_made_on_a_faired_shell_is_refused_by_an_unfaired_run(
    c2_48_package, tmp_path, capsys
):
    """A package records whether its shell was faired; its vertices lie on that shell, so a
    run on the other shell refuses it by name and writes nothing."""
    _, strict, _ = c2_48_package
    faired = tmp_path / "faired"
    shutil.copytree(strict, faired, ignore=shutil.ignore_patterns("*.step", "*.igs"))
    doc = json.loads((faired / "manifest.json").read_text())
    assert doc["fairing"]["applied"] is False  # c2-48 is not creased
    assert warm_start_from_manifest(doc, "x").faired is False
    doc["fairing"]["applied"] = True
    (faired / "manifest.json").write_text(json.dumps(doc))
    out = tmp_path / "never"
    args = ["run", "c2-48", "--no-fairing", "--start-from", str(faired), "--out", str(out)]
    code = main([*args, "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "faired shell" in err and "fairing = false" in err and str(faired) in err
    assert not out.exists()
