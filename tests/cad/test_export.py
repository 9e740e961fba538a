"""The fabrication package on disk: solids, STEP/IGES, molds, BOM, atomic writing, inspect,
FreeCAD and gmsh reading what we wrote."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fabshell.cli import main
from fabshell.elements.figures import volumes
from fabshell.elements.trims import element_volume_m3
from fabshell.errors import BRepError


def box(a=2.0, b=1.0, t=0.1):
    return np.array(
        [[0, 0, 0], [a, 0, 0], [a, b, 0], [0, b, 0], [0, 0, t], [a, 0, t], [a, b, t], [0, b, t]],
        float,
    )


def test_solids_the_numpy_checks_accept_and_occt_rejects_make_a_package_infeasible():
    """A top edge shorter than OCCT's vertex tolerance (5e-8 m): NumPy sees no fold,
    OCCT cannot build the edge.  The pipeline's final measure counts such solids
    (``rejected_solids``) and a package with one is not feasible, so the pipeline
    steps back or reports it instead of the export stopping on it."""
    from dataclasses import replace

    from fabshell.cad.export import rejected_solids
    from fabshell.elements.figures import folded_solids
    from fabshell.elements.metrics import Metrics, MetricValue
    from fabshell.pipeline import _package_meets

    good = box()
    sliver = np.array(  # a unit square under a top whose edge 5-6 is 5e-8 m long
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
        + [[0.1, 0.1, 0.1], [0.9, 0.5 - 2.5e-8, 0.1], [0.9, 0.5 + 2.5e-8, 0.1], [0.1, 0.9, 0.1]],
        float,
    )
    V = np.stack([good, sliver, good])
    assert not folded_solids(V).any()  # the NumPy checks accept all three ...
    bad = rejected_solids(V)  # ... OCCT does not build the second
    assert [i for i, _ in bad] == [1] and "edge" in bad[0][1]

    ok = MetricValue(0.0, 1.0, "mm")
    m = Metrics(*(ok,) * 8, 1.0, np.zeros(3), np.zeros(1))
    assert m.feasible and _package_meets((None, None, m, None, None), None)
    m_bad = replace(m, occt_rejected=1)
    assert not m_bad.feasible and "solids OCCT rejects" in m_bad.failing()
    assert not _package_meets((None, None, m_bad, None, None), None)
    assert m_bad.to_dict()["non_degenerate"]["occt_rejected_solids"] == 1


def test_solid_from_8_vertices_is_valid_and_exact():
    from OCP.BRepCheck import BRepCheck_Analyzer

    from fabshell.cad.export import make_solid, solid_volume

    V = box()
    V[4:, 0] += [-0.01, 0.01, 0.01, -0.01]  # bevelled ends, still planar faces
    s = make_solid(V, "E0001")
    assert BRepCheck_Analyzer(s).IsValid()
    assert abs(solid_volume(s) - volumes(V[None])[0]) <= 1e-12
    bad = box()
    bad[6, 2] += 1e-4  # top face 0.1 mm out of plane
    with pytest.raises(BRepError, match="element E0042: face 1 is not planar") as exc:
        make_solid(bad, "E0042")
    assert exc.value.element_id == "E0042"


def test_package_files(c2_48_package):
    code, out, m = c2_48_package
    assert code == 0
    for name in (
        "manifest.json",
        "assembly.step",
        "assembly.igs",
        "surface.step",
        "surface.igs",
        "bom.csv",
        "mesh/optimized.obj",
        "mesh/relaxed.obj",
        "mesh/planar.obj",
        "fabshell.log",
    ):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for c in m["clusters"]:
        assert (out / c["mold_file"]).is_file() and (out / c["mold_file_iges"]).is_file()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no staging folder left
    # STEP declares millimetres
    head = (out / "assembly.step").read_text(errors="replace")[:20000]
    assert "SI_UNIT(.MILLI.,.METRE.)" in head.replace(" ", "")


def test_assembly_step_reads_back_named_coloured_grouped(c2_48_package):
    from build123d import import_step

    _, out, m = c2_48_package
    comp = import_step(str(out / "assembly.step"))
    groups = {g.label: g for g in comp.children}
    assert set(groups) == {c["id"] for c in m["clusters"]}
    colours = {}
    for c in m["clusters"]:
        g = groups[c["id"]]
        labels = sorted(s.label for s in g.children)
        assert labels == sorted(c["members"])
        cols = {tuple(round(x, 3) for x in tuple(s.color)) for s in g.children}
        assert len(cols) == 1
        colours[c["id"]] = cols.pop()
    assert len(set(colours.values())) == len(colours)  # a colour per cluster
    # true size: the volume in mm^3 is 1e9 x the manifest's m^3
    els = {e["id"]: e for e in m["elements"]}
    for s in [s for g in comp.children for s in g.children][:10]:
        e = els[s.label]
        ref = element_volume_m3(e)  # its corners trimmed at nodes, as the manifest says
        assert s.volume == pytest.approx(ref * 1e9, rel=1e-9)


def _untrimmed_corners(polygon: np.ndarray) -> np.ndarray:
    """``(4, 2)``: the corners of a convex polygon ``(p, 2)`` of 4 long edges and
    short chamfers between some: where the lines of consecutive long edges meet."""
    ang = np.arctan2(*(polygon - polygon.mean(0)).T[::-1])
    q = polygon[np.argsort(ang)]
    e = np.roll(q, -1, axis=0) - q
    long = np.sort(np.argsort(-np.linalg.norm(e, axis=1))[:4])
    out = []
    for i, j in zip(long, np.roll(long, -1), strict=True):
        # q[i] + s e[i] = q[j] + t e[j]
        s_t = np.linalg.solve(np.column_stack([e[i], -e[j]]), q[j] - q[i])
        out.append(q[i] + s_t[0] * e[i])
    return np.array(out)


def test_molds_in_their_frame_and_placed_by_the_manifest(c2_48_package):
    from build123d import import_step

    _, out, m = c2_48_package
    els = {e["id"]: e for e in m["elements"]}
    for c in m["clusters"]:
        mold = import_step(str(out / c["mold_file"]))
        (solid,) = mold.solids()
        P = np.array([tuple(v) for v in solid.vertices()]) / 1000.0
        zs = np.sort(P[:, 2])
        assert np.allclose(zs[:4], 0.0, atol=1e-9)  # bottom face on XY
        bottom = P[np.abs(P[:, 2]) < 1e-9]
        assert len(bottom) == 4 + sum(t > 0 for t in c["corner_trims_mm"])
        # area centroid of the (untrimmed) bottom at the origin: its 4 corners where its
        # 4 edges' lines meet (a trimmed corner's chamfer is the short edge between them)
        b = _untrimmed_corners(bottom[:, :2])
        b = np.column_stack([b, np.zeros(4)])
        a1 = np.linalg.norm(np.cross(b[1] - b[0], b[2] - b[0]))
        a2 = np.linalg.norm(np.cross(b[2] - b[0], b[3] - b[0]))
        cen = (a1 * (b[0] + b[1] + b[2]) / 3 + a2 * (b[0] + b[2] + b[3]) / 3) / (a1 + a2)
        assert np.allclose(cen[:2], 0.0, atol=1e-9)
        # thickness: the top face 0.1 m above
        assert np.isclose(zs[-1], m["thickness_m"], atol=1e-9) or zs[-1] > m["thickness_m"]
        M = np.array(c["mold_vertices"])
        for eid in c["members"]:
            e = els[eid]
            T = np.array(e["mold_transform"])
            placed = M @ T[:3, :3].T + T[:3, 3]
            order = e["mold_vertex_of"]
            V = np.vstack([np.array(e["bottom"])[order], np.array(e["top"])[order]])
            assert (
                np.abs(placed - V).max() * 1e3 <= m["metrics"]["congruence_error_mm"]["tolerance"]
            )


def test_bom(c2_48_package):
    _, out, m = c2_48_package
    rows = list(csv.DictReader(open(out / "bom.csv")))
    assert len(rows) == m["k"]  # one row per mold, no total row (its columns sum)
    assert sum(int(r["count"]) for r in rows) == m["N"]
    for r in rows:
        assert float(r["mass_kg"]) == pytest.approx(float(r["volume_m3"]) * 2400.0, rel=1e-4)
        assert len(r["element_ids"].split()) == int(r["count"])
    vol = sum(element_volume_m3(e) for e in m["elements"])
    # the molds' volumes times their counts: the shell's volume within the volume spread
    assert sum(float(r["total_volume_m3"]) for r in rows) == pytest.approx(vol, rel=5e-3)
    summary = (out / "report" / "summary.md").read_text()
    assert f"In all: {m['N']} elements from {m['k']} molds" in summary


def test_iges_keeps_solids(c2_48_package):
    """``assembly.igs`` read back by OCCT's IGES reader: one valid solid per element,
    and their volumes add up to the elements' (from the manifest's vertices)."""
    from fabshell.cad.read import read_iges_solids

    _, out, m = c2_48_package
    n, valid, vol_mm3 = read_iges_solids(out / "assembly.igs")
    ref = sum(element_volume_m3(e) for e in m["elements"])
    assert n == m["N"] and valid
    assert vol_mm3 * 1e-9 == pytest.approx(ref, rel=1e-6)


def test_inspect_passes_and_catches_a_tampered_manifest(c2_48_package, tmp_path, capsys):
    _, out, _ = c2_48_package
    assert main(["inspect", str(out), "--quiet"]) == 0
    assert "PASS" in capsys.readouterr().out
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    doc = json.loads((bad / "manifest.json").read_text())
    doc["metrics"]["congruence_error_mm"]["value"] *= 0.5  # claims better than the files are
    (bad / "manifest.json").write_text(json.dumps(doc))
    code = main(["inspect", str(bad), "--quiet", "--no-iges"])
    cap = capsys.readouterr()
    assert code != 0 and "congruence" in cap.err and "FAIL" in cap.out


def test_existing_package_is_not_overwritten(c2_48_package, capsys):
    _, out, _ = c2_48_package
    before = (out / "manifest.json").stat().st_mtime_ns
    code = main(["run", "c2-48", "--out", str(out), "--quiet"])
    assert code != 0 and "--force" in capsys.readouterr().err
    assert (out / "manifest.json").stat().st_mtime_ns == before


def test_export_from_a_manifest(c2_48_package, tmp_path):
    _, out, m = c2_48_package
    dest = tmp_path / "again"
    assert main(["export", str(out / "manifest.json"), "--out", str(dest), "--quiet"]) == 0
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.step"))
    assert names == sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*.step"))
    assert main(["inspect", str(dest), "--quiet", "--no-iges"]) == 0


def test_killed_run_leaves_no_partial_package(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "fabshell", "run", "c2-48", "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    staging = f".{out.name}.partial-{proc.pid}"
    t0 = time.time()
    while time.time() - t0 < 300 and proc.poll() is None:
        if (tmp_path / staging).exists() and any((tmp_path / staging).iterdir()):
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before the export could be interrupted"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not out.exists()  # no package, not even a partial one
    # the next run cleans up the dead process's staging folder
    assert main(["run", "c2-48", "--out", str(out), "--quiet", "--no-brep"]) == 0
    assert not (tmp_path / staging).exists() and (out / "manifest.json").is_file()


FREECAD_SCRIPT = r"""
import sys
import Part
asm, mold = sys.argv[-2], sys.argv[-1]
s = Part.read(asm)
print("SOLIDS", len(s.Solids))
print("VALID", all(x.isValid() for x in s.Solids))
m = Part.read(mold)
print("MOLD_SOLIDS", len(m.Solids), m.Solids[0].isValid())
zs = sorted(f.CenterOfMass.z for f in m.Solids[0].Faces if abs(f.normalAt(0, 0).z) > 0.999)
print("THICKNESS_MM", zs[-1] - zs[0])
# FreeCAD's own boolean common of every pair of solids whose boxes meet
for i, a in enumerate(s.Solids):
    c = a.CenterOfMass
    print("CENTRE", i, c.x, c.y, c.z)
for i, a in enumerate(s.Solids):
    for j in range(i + 1, len(s.Solids)):
        b = s.Solids[j]
        box = a.BoundBox
        box.enlarge(20.0)  # mm: neighbours stand a joint apart
        if box.intersect(b.BoundBox):
            print("COMMON", i, j, a.common(b).Volume)
"""


def test_freecad_reads_the_package(c2_48_package, tmp_path):
    _, out, m = c2_48_package
    exe = shutil.which("freecadcmd")
    assert exe, "freecadcmd is not installed (.ci/run installs Debian's freecad)"
    script = tmp_path / "check.py"
    script.write_text(FREECAD_SCRIPT)
    mold = out / m["clusters"][0]["mold_file"]
    # freecadcmd runs the script with the file paths after it
    r = subprocess.run(
        [exe, str(script), "--pass", str(out / "assembly.step"), str(mold)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    text = r.stdout + r.stderr
    if "SOLIDS" not in text:  # older freecadcmd: pass arguments through the environment
        env = dict(os.environ, FABSHELL_ASM=str(out / "assembly.step"), FABSHELL_MOLD=str(mold))
        script.write_text(
            FREECAD_SCRIPT.replace(
                "asm, mold = sys.argv[-2], sys.argv[-1]",
                "import os\nasm, mold = os.environ['FABSHELL_ASM'], os.environ['FABSHELL_MOLD']",
            )
        )
        r = subprocess.run([exe, str(script)], capture_output=True, text=True, timeout=600, env=env)
        text = r.stdout + r.stderr
    lines = dict(
        line.split(" ", 1)
        for line in text.splitlines()
        if line.split(" ")[0] in ("SOLIDS", "VALID", "MOLD_SOLIDS", "THICKNESS_MM")
    )
    assert int(lines["SOLIDS"]) == m["N"], text
    assert lines["VALID"].strip() == "True"
    assert lines["MOLD_SOLIDS"].split() == ["1", "True"]
    assert float(lines["THICKNESS_MM"]) == pytest.approx(100.0, abs=1e-6)
    # with the joints set back no two neighbours (across an edge) interpenetrate, by
    # FreeCAD's booleans too; each FreeCAD solid is the element whose centre is nearest
    centres = np.array(
        [[float(v) for v in ln.split()[2:]] for ln in text.splitlines() if ln.startswith("CENTRE ")]
    )
    mine = np.array([np.vstack([e["bottom"], e["top"]]).mean(axis=0) * 1e3 for e in m["elements"]])
    which = np.linalg.norm(centres[:, None] - mine[None], axis=2).argmin(axis=1)
    assert len(set(which.tolist())) == m["N"]
    common = {}
    for ln in text.splitlines():
        if ln.startswith("COMMON "):
            _, i, j, vol = ln.split()
            a, b = sorted((m["elements"][which[int(i)]]["id"], m["elements"][which[int(j)]]["id"]))
            common[a, b] = float(vol)
    contacts = {tuple(sorted((c["a"], c["b"]))) for c in m["joints"]["per_contact"]}
    assert contacts <= set(common)  # every contact's pair was intersected
    assert max(common[p] for p in contacts) < 1e-3, text
    # nor do elements meeting at a node only, their corners trimmed there (c2-48:
    # 59 cm3 each for 4 pairs before the trims)
    assert m["joints"]["nodes"]["trimmed_element_corners"] > 0
    assert max(common.values()) < 1e-3, text


def test_gmsh_meshes_the_assembly_for_fea(c2_48_package, tmp_path):
    import gmsh

    _, out, m = c2_48_package
    gmsh.initialize(["-noenv"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Geometry.OCCImportLabels", 1)
        gmsh.model.add("shell")
        gmsh.model.occ.importShapes(str(out / "assembly.step"))
        gmsh.model.occ.synchronize()
        vols = gmsh.model.getEntities(3)
        assert len(vols) == m["N"]
        for _, tag in vols:
            gmsh.model.addPhysicalGroup(3, [tag], name=f"V{tag}")
        gmsh.option.setNumber("Mesh.MeshSizeMin", 300.0)
        gmsh.option.setNumber("Mesh.MeshSizeMax", 800.0)
        gmsh.model.mesh.generate(3)
        groups = gmsh.model.getPhysicalGroups(3)
        assert len(groups) == m["N"]
        for dim, tag in groups:
            (ent,) = gmsh.model.getEntitiesForPhysicalGroup(dim, tag)
            types, elems, _ = gmsh.model.mesh.getElements(3, int(ent))
            assert sum(len(e) for e in elems) > 0  # every element has tetrahedra
        gmsh.write(str(tmp_path / "shell.msh"))
        assert (tmp_path / "shell.msh").stat().st_size > 0
    finally:
        gmsh.finalize()
