"""Shop drawings read back with ezdxf, every dimension against the mold solid of
``molds/Mxx.step`` read by OCCT."""

from __future__ import annotations

import csv
import itertools
import re

import ezdxf
import numpy as np

from fabshell.cad.read import read_step_solids


def _face_figures(faces):
    """Every distance between two vertices of one face (edges and diagonals), mm, and
    every angle at a vertex of a face between two of its others, degrees."""
    lengths, angles = [], []
    for _, _, P in faces:
        for a, b in itertools.combinations(range(len(P)), 2):
            lengths.append(np.linalg.norm(P[a] - P[b]))
        for c in range(len(P)):
            others = [i for i in range(len(P)) if i != c]
            for a, b in itertools.combinations(others, 2):
                u, v = P[a] - P[c], P[b] - P[c]
                cos = u @ v / np.linalg.norm(u) / np.linalg.norm(v)
                angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.array(lengths), np.array(angles)


def _untrimmed(solid, cluster):
    """The mold's solid with its corners untrimmed, as OCCT builds it from the
    manifest's mold vertices (the drawings dimension the corners where the edges
    meet; a trimmed corner's chamfer is drawn, and checked, apart), read back like
    the mold file; the mold file's own solid where nothing is trimmed."""
    if not any(t > 0 for t in cluster["corner_trims_mm"]):
        return solid
    import tempfile
    from pathlib import Path

    from fabshell.cad.export import make_solid, scale_mm, write_step_solids

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "untrimmed.step"
        shape = scale_mm(make_solid(np.array(cluster["mold_vertices"]), cluster["id"]))
        write_step_solids(path, [(cluster["id"], shape)])
        (out,) = read_step_solids(path)
    return out


def test_every_dimension_of_every_mold_drawing_matches_its_solid(c2_48_package):
    _, out, m = c2_48_package
    for c in m["clusters"]:
        assert m["files"][f"drawings/{c['id']}.dxf"] > 0
        doc = ezdxf.readfile(out / "drawings" / f"{c['id']}.dxf")
        assert doc.units == ezdxf.units.MM
        msp = doc.modelspace()
        (solid,) = read_step_solids(out / c["mold_file"])
        plain = _untrimmed(solid, c)
        lengths, angles = _face_figures(plain.faces)
        dims = list(msp.query("DIMENSION"))
        linear = [d.get_measurement() for d in dims if d.dxf.dimtype & 7 in (0, 1)]
        angular = [d.get_measurement() for d in dims if d.dxf.dimtype & 7 in (2, 5)]
        # bottom and top: 4 edges and 2 diagonals each; four sides: 4 edges each
        assert len(linear) == 2 * 6 + 4 * 4 and len(angular) == 6 * 4
        for v in linear:
            assert np.abs(lengths - v).min() <= 0.01, (c["id"], v)
        for v in angular:
            assert np.abs(angles - v).min() <= 0.01, (c["id"], v)
        # the bevels written on the sides: the side faces' tilt from vertical (OCCT normals)
        texts = " ".join(t.dxf.text for t in msp.query("TEXT"))
        written = sorted(float(x) for x in re.findall(r"bevel (-?[\d.]+) deg", texts))
        sides = [n for n, _, _ in plain.faces if abs(n[2]) < 0.99]
        measured = sorted(np.degrees(np.arcsin(-n[2])) for n in sides)
        assert np.allclose(written, measured, atol=0.01)
        assert f"mold {c['id']}: cast {c['count']}" in texts
        assert {e.dxf.layer for e in msp.query("LWPOLYLINE")} == {"BOTTOM", "TOP", "SIDES"}
        # a corner trimmed at a node: its chamfer drawn across the bottom and the top, as
        # long as the chamfer's edges of the solid in the mold file
        chamfers = [
            np.hypot(ln.dxf.end.x - ln.dxf.start.x, ln.dxf.end.y - ln.dxf.start.y)
            for ln in msp.query("LINE")
            if ln.dxf.layer == "TRIMS"
        ]
        assert len(chamfers) == 2 * sum(t > 0 for t in c["corner_trims_mm"])
        trimmed_lengths, _ = _face_figures(solid.faces)
        for v in chamfers:
            assert np.abs(trimmed_lengths - v).min() <= 0.01, (c["id"], v)


def test_dimension_table_and_mirror_pairs(c2_48_package):
    _, out, m = c2_48_package
    rows = {r["mold"]: r for r in csv.DictReader(open(out / "drawings" / "molds.csv"))}
    assert list(rows) == [c["id"] for c in m["clusters"]]
    solids = {c["id"]: read_step_solids(out / c["mold_file"])[0] for c in m["clusters"]}
    for c in m["clusters"]:
        r = rows[c["id"]]
        lengths, _ = _face_figures(_untrimmed(solids[c["id"]], c).faces)
        for key in [k for k in r if k.endswith("_mm") and k[:6] in ("bottom", "top_ed", "top_di")]:
            assert np.abs(lengths - float(r[key])).min() <= 0.006, (c["id"], key)
        trims = [float(r[f"corner_trim_{j}_mm"]) for j in range(4)]
        assert trims == [round(t, 2) for t in c["corner_trims_mm"]]
    # a flagged pair: the one reflected fits the other (best rigid fit of the vertices,
    # over every correspondence) within the congruence tolerance
    tol = m["tolerances_used"]["congruence_mm"]

    def mirror_error(a, b):
        A = solids[a].vertices_mm * np.array([1.0, -1.0, 1.0])
        B = solids[b].vertices_mm
        best = np.inf
        for perm in itertools.permutations(range(8)):
            if best <= tol:
                break
            P = A[list(perm)]
            if abs(np.linalg.norm(P[0] - P[1]) - np.linalg.norm(B[0] - B[1])) > tol:
                continue
            ca, cb = P.mean(0), B.mean(0)
            U, _, Vt = np.linalg.svd((P - ca).T @ (B - cb))
            R = Vt.T @ np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
            best = min(best, np.linalg.norm((P - ca) @ R.T + cb - B, axis=1).max())
        return best

    flagged = {(a, r["mirror_of"]) for a, r in rows.items() if r["mirror_of"]}
    assert flagged, "c2-48 has a pair of mirror-image molds"
    for a, b in flagged:
        assert (b, a) in flagged and mirror_error(a, b) <= tol
    summary = (out / "report" / "summary.md").read_text()
    assert "## Mold dimensions" in summary and "Mirror-image pairs (1" in summary
    assert (out / "drawings" / "molds.pdf").read_bytes()[:5] == b"%PDF-"


def _dxf_content(path) -> list:
    """What a reader sees in a DXF: every entity's type, layer, text and measured
    dimension (handles and timestamps differ between two writes)."""
    doc = ezdxf.readfile(path)
    out = []
    for e in doc.modelspace():
        item = [e.dxftype(), e.dxf.layer]
        if e.dxftype() == "TEXT":
            item.append(e.dxf.text)
        elif e.dxftype() == "DIMENSION":
            item.append(round(float(e.get_measurement()), 9))
        elif e.dxftype() == "LWPOLYLINE":
            item.append(np.round(np.array(e.get_points("xy")), 9).tolist())
        out.append(item)
    return out


def test_drawings_written_by_two_processes_are_those_of_one(c2_48_package, tmp_path):
    """A package's molds drawn by two forked processes: the same DXF files, one
    molds.pdf page per twelve molds."""
    import copy
    import re as _re

    from fabshell.io.drawings import write_drawings

    _, _, m = c2_48_package
    big = copy.deepcopy(m)
    # enough molds for two processes: the manifest's, four times over, renamed
    big["clusters"] = [
        dict(c, id=f"M{r}{c['id'][1:]}") for r in range(1, 5) for c in copy.deepcopy(m["clusters"])
    ]
    written = {}
    for workers in (1, 2):
        big["parameters"] = dict(m["parameters"], workers=workers)
        folder = tmp_path / f"w{workers}"
        folder.mkdir()
        written[workers] = (folder, write_drawings(folder, big))
    (one, files1), (two, files2) = written[1], written[2]
    assert sorted(files1) == sorted(files2)
    dxf = [f for f in files1 if f.endswith(".dxf")]
    assert len(dxf) == len(big["clusters"])
    for f in dxf:
        assert _dxf_content(one / f) == _dxf_content(two / f), f
    assert (one / "drawings" / "molds.csv").read_text() == (
        two / "drawings" / "molds.csv"
    ).read_text()
    pdf = (two / "drawings" / "molds.pdf").read_bytes()
    pages = len(_re.findall(rb"/Type /Page(?![s\w])", pdf))
    assert pages == -(-len(big["clusters"]) // 12)
