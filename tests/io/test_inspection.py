"""``fabshell inspect`` catches what was changed in a package's files, in the row
that measures it, with the measured value; a missing file fails its rows and
the rest of the table is still measured."""

from __future__ import annotations

import csv
import re
import shutil

import numpy as np
import pytest

from fabshell.elements.trims import trimmed_points
from fabshell.io.inspection import inspect_package


@pytest.fixture
def package(c2_48_package, tmp_path):
    """A copy of the session's c2-48 package, to tamper with."""
    _, out, manifest = c2_48_package
    copy = tmp_path / "pkg"
    shutil.copytree(out, copy)
    return copy, manifest


def _rows(ins) -> dict:
    return {c.name: c for c in ins.checks}


def _move_first_vertex(step_path, dx_mm: float) -> tuple[float, float, float]:
    """Move the point of the first VERTEX_POINT of a STEP file by ``dx_mm`` in x;
    returns the point as it was (mm)."""
    text = step_path.read_text()
    point_id = re.search(r"VERTEX_POINT\('[^']*',#(\d+)\)", text).group(1)
    pattern = re.compile(rf"#{point_id} = CARTESIAN_POINT\('[^']*',\(([^)]*)\)\);")
    m = pattern.search(text)
    x, y, z = (float(v) for v in m.group(1).split(","))
    moved = f"#{point_id} = CARTESIAN_POINT('',({x + dx_mm!r},{y!r},{z!r}));"
    step_path.write_text(text[: m.start()] + moved + text[m.end() :])
    return x, y, z


def test_an_untouched_package_passes_every_row(package):
    folder, manifest = package
    rows = _rows(inspect_package(folder, iges=False))
    assert all(c.passed for c in rows.values()), [c for c in rows.values() if not c.passed]
    assert rows["bom.csv against the solids (counts, volumes, masses)"].value == 0


def test_a_moved_vertex_in_the_assembly_is_named_with_its_error(package):
    folder, manifest = package
    x, y, z = _move_first_vertex(folder / "assembly.step", 5.0)
    rows = _rows(inspect_package(folder, iges=False))
    moved = rows["solids: largest vertex distance to the manifest, mm"]
    assert not moved.passed and moved.value == pytest.approx(5.0, abs=1e-6)
    # the element whose vertex it was, from the manifest's vertices
    p = np.array([x, y, z]) * 1e-3

    def points(e):  # the solid's vertices: its corners, those trimmed at a node cut back
        tm = np.array(e.get("trims_mm", [0.0] * 4))[None] * 1e-3
        return trimmed_points(np.vstack([e["bottom"], e["top"]])[None], tm)[0]

    owner = min(manifest["elements"], key=lambda e: np.linalg.norm(points(e) - p, axis=1).min())[
        "id"
    ]
    assert moved.note.startswith(f"{owner} 5 mm")
    # its congruence is measured from the moved vertex, not left out (a vertex of a
    # corner trimmed at a node moves the corner found again from its edges less, and
    # fails the row as a vertex of the solid off its mold's)
    cong = rows["congruence to the mold, mm (B-rep vertices)"]
    assert not cong.passed and (cong.value > 1.0 or cong.note.startswith(f"{owner}: a vertex"))


def test_a_moved_vertex_in_a_mold_file_is_named(package):
    folder, manifest = package
    mold = manifest["clusters"][0]
    _move_first_vertex(folder / mold["mold_file"], 5.0)
    rows = _rows(inspect_package(folder, iges=False))
    row = rows["mold files: largest vertex distance to the manifest, mm"]
    assert not row.passed and row.value == pytest.approx(5.0, abs=1e-6)
    assert row.note.startswith(f"{mold['id']} 5 mm")
    assert not rows["congruence to the mold, mm (B-rep vertices)"].passed


def _edit_bom(folder, edit):
    path = folder / "bom.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    rows = edit(rows)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


@pytest.mark.parametrize(
    "what, edit, says",
    [
        (
            "mass",
            lambda r: [dict(x, mass_kg="9999") if x["mold"] == "M01" else x for x in r],
            "M01: mass_kg 9999",
        ),
        (
            "count",
            lambda r: [dict(x, count="6") if x["mold"] == "M02" else x for x in r],
            "M02: count 6",
        ),
        ("row", lambda r: [x for x in r if x["mold"] != "M03"], "M03: no row"),
        (
            "total row",
            lambda r: r + [dict(r[0], mold="total", count=str(sum(int(x["count"]) for x in r)))],
            "total: not a mold of the manifest",
        ),
    ],
)
def test_an_edited_bill_of_materials_fails_its_row(package, what, edit, says):
    folder, _ = package
    _edit_bom(folder, edit)
    rows = _rows(inspect_package(folder, iges=False))
    bom = rows["bom.csv against the solids (counts, volumes, masses)"]
    assert not bom.passed and bom.value >= 1 and says in bom.note, (what, bom.note)
    others = [c for name, c in rows.items() if not name.startswith("bom.csv")]
    assert all(c.passed for c in others)


def test_a_deleted_mold_file_fails_its_rows_and_the_rest_is_measured(package):
    folder, manifest = package
    mold = manifest["clusters"][1]
    (folder / mold["mold_file"]).unlink()
    rows = _rows(inspect_package(folder, iges=False))
    files = rows["mold files: one valid solid each"]
    assert not files.passed and mold["mold_file"] in files.note
    cong = rows["congruence to the mold, mm (B-rep vertices)"]
    assert not cong.passed and f"{len(mold['members'])} elements not measured" in cong.note
    bom = rows["bom.csv against the solids (counts, volumes, masses)"]
    assert not bom.passed and f"{mold['id']}: no mold solid" in bom.note
    for name in (
        "solids in assembly.step",
        "surface deviation, m (surface.step)",
        "planarity, mm (mesh/optimized.obj)",
        "facing deviation, rad (B-rep side faces)",
    ):
        assert rows[name].passed, name


def test_a_deleted_assembly_fails_its_rows_and_the_molds_are_still_read(package):
    folder, _ = package
    (folder / "assembly.step").unlink()
    rows = _rows(inspect_package(folder, iges=False))
    assert rows["solids in assembly.step"].value == "not measured"
    assert not rows["solids in assembly.step"].passed
    assert rows["mold files: one valid solid each"].passed
    assert not rows["congruence to the mold, mm (B-rep vertices)"].passed
    assert not rows["facing deviation, rad (B-rep side faces)"].passed
    assert rows["surface deviation, m (surface.step)"].passed


def test_the_nodes_overlap_is_re_measured_from_the_solids(package):
    """c2-48's elements that meet at a vertex only and overlap there (their top
    corners; reported, not yet mended): the manifest lists them, inspect finds the
    same depth on the B-rep vertices, and OCCT's common of each listed pair is
    not empty; a manifest that understates the depth fails the row."""
    import json

    from fabshell.cad.read import overlap_volumes_mm3

    folder, manifest = package
    nodes = manifest["joints"]["nodes"]
    assert nodes["pairs"] > 0 and nodes["interpenetrating"] == len(nodes["overlapping"])
    name = "elements meeting at a vertex only: deepest interpenetration, mm (B-rep vertices)"
    row = _rows(inspect_package(folder, iges=False, overlaps=False))[name]
    assert row.passed and row.value == pytest.approx(nodes["depth_max_mm"], rel=1e-6)
    if nodes["interpenetrating"]:
        pairs = [(p["a"], p["b"]) for p in nodes["overlapping"]]
        assert np.all(overlap_volumes_mm3(folder / "assembly.step", pairs) > 1.0)
    doc = json.loads((folder / "manifest.json").read_text())
    doc["joints"]["nodes"]["depth_max_mm"] = nodes["depth_max_mm"] / 2
    (folder / "manifest.json").write_text(json.dumps(doc))
    assert not _rows(inspect_package(folder, iges=False, overlaps=False))[name].passed


def test_two_processes_measure_what_one_does(package):
    """The run's ``workers`` share the mold files, the solids' checks and the booleans
    between them: every row the same as one process's."""
    import json

    folder, manifest = package
    tables = []
    for workers in (1, 2):
        m = dict(manifest, parameters=dict(manifest["parameters"], workers=workers))
        (folder / "manifest.json").write_text(json.dumps(m))
        ins = inspect_package(folder)
        tables.append([(c.name, c.value, c.manifest, c.passed, c.note) for c in ins.checks])
    assert tables[0] == tables[1]
    assert all(row[3] for row in tables[1])
