"""The site's files: setting-out coordinates against the STEP solids (read by OCCT)
in a site frame set by hand, the marking plan read back with ezdxf, its layout."""

from __future__ import annotations

import csv
import json
import re

import ezdxf
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fabshell.cad.read import read_step_solids
from fabshell.core.site import SiteFrame
from fabshell.io.marking_plan import (
    LABEL_BOX_H,
    MIN_TEXT_MM,
    label_room_m,
    marking_layout,
    write_marking_pdf,
    write_site_files,
)


@settings(max_examples=40, deadline=None)
@given(
    north=st.floats(-360, 360),
    origin=st.tuples(*[st.floats(-1e5, 1e5)] * 3),
)
def test_the_site_frame_turns_north_to_north_and_keeps_lengths(north, origin):
    frame = SiteFrame(north, *origin)
    t = np.radians(north)
    north_in_plan = np.array([-np.sin(t), np.cos(t), 0.0])  # north_deg ccw from +y
    P = np.array([[0.0, 0.0, 0.0], north_in_plan, [3.0, -2.0, 1.5], [-7.0, 4.0, -0.5]])
    S = frame.to_site(P)
    np.testing.assert_allclose(S[0], origin, atol=1e-9)
    np.testing.assert_allclose(S[1] - S[0], [0.0, 1.0, 0.0], atol=1e-9)  # due north
    d = lambda X: np.linalg.norm(X[:, None] - X[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(d(S), d(P), atol=1e-8)
    # east is north turned clockwise: the site frame is right-handed like the plan's
    e = frame.to_site(np.array([np.cos(t), np.sin(t), 0.0]))
    np.testing.assert_allclose(e - S[0], [1.0, 0.0, 0.0], atol=1e-9)


def _site_package(c2_48_package, tmp_path, frame: SiteFrame):
    _, out, m = c2_48_package
    m = json.loads(json.dumps(m))
    m["parameters"].update(
        site_north_deg=frame.north_deg,
        site_origin_e_m=frame.origin_e_m,
        site_origin_n_m=frame.origin_n_m,
        site_origin_h_m=frame.origin_h_m,
    )
    return out, m, write_site_files(tmp_path, m)


def test_setting_out_corners_are_the_step_solids_corners_on_site(c2_48_package, tmp_path):
    out, m, files = _site_package(c2_48_package, tmp_path, SiteFrame(30.0, 1000.0, 2000.0, 50.0))
    assert m["files"]["site/setting_out.csv"] > 0 and files["site/setting_out.csv"] > 0
    rows = list(csv.DictReader(open(tmp_path / "site" / "setting_out.csv", encoding="utf-8")))
    assert len(rows) == 8 * m["N"]
    solids = {s.name: s for s in read_step_solids(out / "assembly.step", faces=False)}
    t = np.radians(30.0)
    for e in m["elements"]:
        mine = [r for r in rows if r["element"] == e["id"]]
        assert [(r["face"], int(r["corner"])) for r in mine] == [
            (f, c) for f in ("bottom", "top") for c in (1, 2, 3, 4)
        ]
        assert {r["mold"] for r in mine} == {e["cluster"]}
        S = np.array([[float(r[k]) for k in ("E_m", "N_m", "H_m")] for r in mine])
        # back to the plan by hand: the inverse rotation about the origin's site point
        dE, dN = S[:, 0] - 1000.0, S[:, 1] - 2000.0
        x = dE * np.cos(t) - dN * np.sin(t)
        y = dE * np.sin(t) + dN * np.cos(t)
        P_mm = np.c_[x, y, S[:, 2] - 50.0] * 1e3
        V = solids[e["id"]].vertices_mm
        trim = np.array([float(r["corner_trim_mm"]) for r in mine])
        assert np.allclose(trim, np.tile(e["trims_mm"], 2), atol=0.051)
        # every corner of the CSV is a vertex of the element's solid in assembly.step,
        # or, where the corner is trimmed at a node, where its two edges meet: the
        # trim from two of the solid's vertices (the chamfer's ends)
        dist = np.linalg.norm(P_mm[:, None] - V[None], axis=-1)
        for j in range(8):
            if trim[j] == 0:
                assert dist[j].min() < 0.1, (e["id"], j, dist[j].min())  # written to 0.1 mm
            else:
                assert np.sum(np.abs(dist[j] - trim[j]) < 0.15) == 2, (e["id"], j)
        assert len(V) == 8 + np.count_nonzero(trim)


def _inside(p, P) -> bool:
    """Whether point p (2,) lies inside the convex polygon P (n, 2), either winding."""
    d = np.roll(P, -1, axis=0) - P
    cross = d[:, 0] * (p - P)[:, 1] - d[:, 1] * (p - P)[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def test_marking_plan_dxf_has_every_id_inside_its_element_and_the_sides(c2_48_package, tmp_path):
    out, m, _ = _site_package(c2_48_package, tmp_path, SiteFrame(-75.0, 500.0, 0.0, 0.0))
    doc = ezdxf.readfile(tmp_path / "site" / "marking_plan.dxf")
    assert doc.units == ezdxf.units.M
    msp = doc.modelspace()
    outlines = [np.array(pl.get_points("xy")) for pl in msp.query("LWPOLYLINE[layer=='ELEMENTS']")]
    ids = {t.dxf.text: t for t in msp.query("TEXT[layer=='IDS']")}
    assert len(outlines) == m["N"] and sorted(ids) == sorted(e["id"] for e in m["elements"])
    frame = SiteFrame(-75.0, 500.0, 0.0, 0.0)
    for e, P in zip(m["elements"], outlines, strict=True):
        # the outline is the element's bottom in the site frame
        np.testing.assert_allclose(P, frame.to_site(np.array(e["bottom"]))[:, :2], atol=1e-9)
        assert _inside(np.array(ids[e["id"]].dxf.align_point)[:2], P)
    for kind, layer in (("supported", "SUPPORTED"), ("free", "FREE")):
        n = sum(s == kind for e in m["elements"] for s in e["sides"])
        assert n > 0 and len(msp.query(f"LINE[layer=='{layer}']")) == n


def test_a_large_plan_is_split_into_sheets_with_every_id_legible():
    # a 60 x 40 grid of 0.4 m squares, sheared, with a row of slivers 0.06 m deep
    i, j = np.meshgrid(np.arange(60), np.arange(40), indexing="ij")
    base = np.c_[i.ravel(), j.ravel()] * 0.4
    sq = np.array([[0, 0], [0.4, 0], [0.4, 0.4], [0, 0.4]])
    plan = base[:, None] + sq[None] + 0.1 * (base[:, None, 1:2] / 16.0) * np.array([1.0, 0.0])
    sliver = np.array([[0, 0], [0.4, 0], [0.4, 0.06], [0, 0.06]])
    plan = np.concatenate([plan, np.arange(10)[:, None, None] * [0.4, 0] + sliver - [0, 0.06]])
    L = marking_layout(plan)
    assert L.n_sheets > 1
    labelled = np.concatenate(L.labelled)
    assert sorted(labelled) == list(range(len(plan)))  # each element on exactly one sheet
    assert L.text_mm >= MIN_TEXT_MM
    # the slivers do not set the scale: they carry their labels across their outline
    assert set(L.overflow) == set(range(2400, 2410)) and L.scale >= 20
    # every other label (text_mm high on paper, at its angle) lies inside its element
    h_m = L.text_mm * 1e-3 * L.scale
    a, b = 0.5 * h_m * np.array(LABEL_BOX_H)
    for w, ids in zip(L.windows_m, L.labelled, strict=True):
        for k in ids:
            c = plan[k].mean(axis=0)
            assert np.all(c >= w[:2]) and np.all(c <= w[2:])  # the label on its own sheet
            if k in L.overflow:
                continue
            t = np.radians(L.angles_deg[k])
            u, v = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
            for su, sv in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                assert _inside(c + su * a * u + sv * b * v, plan[k]), k


def test_a_long_element_reads_along_its_length():
    # 3 m by 0.25 m: a label along it is larger than one across
    P = np.array([[[0.0, 0.0], [0.0, 3.0], [-0.25, 3.0], [-0.25, 0.0]]])
    L = marking_layout(P)
    assert abs(abs(L.angles_deg[0]) - 90.0) < 1e-9
    flat = label_room_m(P)[0]
    along = label_room_m(P, np.array([[0.0, 1.0]]))[0]
    assert along > 1.25 * flat  # the label is turned where it gains a quarter


def _pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type /Page(?![s\w])", pdf))


def test_marking_plan_pdf_has_a_page_per_sheet_and_a_key_plan_when_split(c2_48_package, tmp_path):
    _, m, _ = _site_package(c2_48_package, tmp_path, SiteFrame())
    L = marking_layout(np.array([e["bottom"] for e in m["elements"]])[:, :, :2])
    assert L.n_sheets == 1  # c2-48 fits one A3 sheet: no key plan
    assert _pages((tmp_path / "site" / "marking_plan.pdf").read_bytes()) == 1
    # a 40 x 30 grid of 0.6 m elements: split, a key plan first
    i, j = np.meshgrid(np.arange(40), np.arange(30), indexing="ij")
    base = np.c_[i.ravel(), j.ravel(), np.zeros(i.size)] * 0.6
    sq = np.array([[0, 0, 0], [0.6, 0, 0], [0.6, 0.6, 0], [0, 0.6, 0]])
    grid = {
        "case": "grid",
        "k": 1,
        "parameters": {},
        "clusters": [{"id": "M01"}],
        "elements": [
            {
                "id": f"E{n + 1:04d}",
                "cluster": "M01",
                "bottom": (b + sq).tolist(),
                "top": (b + sq + [0, 0, 0.1]).tolist(),
                "sides": ["supported" if b[1] == 0 else "contact"] * 4,
            }
            for n, b in enumerate(base)
        ],
    }
    write_marking_pdf(tmp_path / "grid.pdf", grid)
    L = marking_layout(np.array([e["bottom"] for e in grid["elements"]])[:, :, :2])
    assert L.n_sheets > 1 and _pages((tmp_path / "grid.pdf").read_bytes()) == L.n_sheets + 1


def test_inspect_reads_the_setting_out_back_and_names_a_moved_corner(c2_48_package, tmp_path):
    import shutil

    from fabshell.io.inspection import inspect_package

    _, out, m = c2_48_package
    pkg = tmp_path / "pkg"
    shutil.copytree(out, pkg)
    row = "site/setting_out.csv against the solids (site frame)"
    ins = inspect_package(pkg, iges=False, overlaps=False)
    (check,) = [c for c in ins.checks if c.name == row]
    assert check.passed, check.note
    path = pkg / "site" / "setting_out.csv"
    lines = path.read_text(encoding="utf-8").splitlines()
    f = lines[20].split(",")  # E0003, top corner 1
    f[4] = f"{float(f[4]) + 0.001:.4f}"  # 1 mm east
    lines[20] = ",".join(f)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ins = inspect_package(pkg, iges=False, overlaps=False)
    (check,) = [c for c in ins.checks if c.name == row]
    assert not check.passed and check.note.startswith(f"{f[0]}: a corner ")
    assert 0.9 < float(check.note.split()[3]) < 1.1  # mm, as moved
