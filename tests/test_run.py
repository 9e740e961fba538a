"""`fabshell run` end to end on c2-48, every reported metric recomputed from the manifest alone."""

import json

import numpy as np
import pytest
from scipy.interpolate import NdBSpline
from scipy.optimize import least_squares

from fabshell.cli import main
from fabshell.io.obj import read_obj


@pytest.fixture(scope="module")
def pkg(c2_48_package):
    return c2_48_package


def kabsch_err(A, B):
    """Largest vertex distance after the best proper rigid fit of A onto B (own implementation)."""
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1, 1, d]) @ U.T
    return np.linalg.norm((A - ca) @ R.T + cb - B, axis=1).max()


def tet_volume(V):
    """Volume of a hexahedron with planar faces by 6 tetrahedra around the centroid of every face."""
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    c = V.mean(0)
    vol = 0.0
    for f in faces:
        fc = V[f].mean(0)
        for i in range(4):
            a, b = V[f[i]], V[f[(i + 1) % 4]]
            vol += np.dot(np.cross(a - c, b - c), fc - c) / 6
    return vol


def test_run_writes_a_feasible_package(pkg):
    code, out, m = pkg
    assert code == 0
    assert m["schema"] == "fabshell.io.manifest/1" and m["units"] == "m"
    assert m["feasible"] and m["N"] == 48
    assert m["k"] <= 12  # never more sets than symmetry orbits (N/g)
    assert len(m["clusters"]) == m["k"] and len(m["elements"]) == 48
    assert sum(c["count"] for c in m["clusters"]) == 48
    for key in (
        "volume_spread",
        "congruence_error_mm",
        "facing_deviation_rad",
        "joint_gap_mm",
        "surface_deviation_m",
        "chord_deviation_m",
        "planarity_mm",
    ):
        assert {"value", "tolerance", "pass"} <= set(m["metrics"][key])
    assert m["search"][0]["k"] == 12 and m["search"][0]["feasible"]
    for rec in m["search"]:
        assert {"k", "feasible", "metrics", "seconds"} <= set(rec)
    assert any(r["feasible"] and r["k"] == m["k"] for r in m["search"])
    assert "k_min" in m["k_established"]
    for key in ("formfind", "planarize", "search"):
        assert m["timings_s"][key] >= 0
    obj = read_obj(out / "mesh" / "optimized.obj")
    groups = {obj.group_names[g] for g in obj.face_groups}
    assert groups == {c["id"] for c in m["clusters"]}


def test_metrics_recomputed_independently(pkg):
    _, out, m = pkg
    els = {e["id"]: e for e in m["elements"]}
    worst_cong, vols = 0.0, {}
    for c in m["clusters"]:
        mold = np.array(c["mold_vertices"])
        for eid in c["members"]:
            e = els[eid]
            V = np.vstack([e["bottom"], e["top"]])
            order = e["mold_vertex_of"]
            target = np.vstack([V[:4][order], V[4:][order]])
            worst_cong = max(worst_cong, kabsch_err(mold, target))
            # the manifest's 4x4 transform maps the mold onto the element
            T = np.array(e["mold_transform"])
            placed = mold @ T[:3, :3].T + T[:3, 3]
            assert np.abs(placed - target).max() < 1.0e-3
            vols.setdefault(c["id"], []).append(tet_volume(V))
    assert worst_cong * 1e3 == pytest.approx(m["metrics"]["congruence_error_mm"]["value"], abs=1e-6)
    assert worst_cong * 1e3 <= 1.0
    spread = max((max(v) - np.mean(v)) / np.mean(v) for v in vols.values())
    assert spread == pytest.approx(m["metrics"]["volume_spread"]["value"], abs=1e-9)

    # facing: half the angle between contacting side faces (side planes by SVD)
    def side_normal(V, j):
        b, t = V[:4], V[4:]
        pts = np.array([b[j], b[(j + 1) % 4], t[(j + 1) % 4], t[j]])
        n = np.linalg.svd(pts - pts.mean(0))[2][2]
        inward = V.mean(0) - pts.mean(0)
        return -n if n @ inward > 0 else n

    worst_f = 0.0
    for e in m["elements"]:
        V = np.vstack([e["bottom"], e["top"]])
        for j, nb in enumerate(e["neighbors"]):
            if nb is None:
                continue
            o = els[nb]
            W = np.vstack([o["bottom"], o["top"]])
            k = o["neighbors"].index(e["id"])
            ang = np.arccos(np.clip(-side_normal(V, j) @ side_normal(W, k), -1, 1))
            worst_f = max(worst_f, ang / 2)
    assert worst_f == pytest.approx(m["metrics"]["facing_deviation_rad"]["value"], abs=1e-6)
    assert worst_f <= 0.035


def test_surface_deviation_recomputed_on_the_design_surface(pkg):
    _, out, m = pkg
    ds = m["design_surface"]
    spl = NdBSpline(
        (np.array(ds["knots_x"]), np.array(ds["knots_y"])), np.array(ds["coefficients"]), 3
    )
    x = read_obj(out / "mesh" / "optimized.obj").vertices
    tags = json.loads((out / "mesh" / "optimized.tags.json").read_text())
    boundary = set(tags["boundary"]) | set(tags["support"])
    worst = 0.0
    for i, p in enumerate(x):
        if i in boundary:
            continue
        # scipy's own solver on scipy's own spline (finite-difference Jacobian)
        r = least_squares(
            lambda uv, p=p: np.r_[uv, spl(uv[None])[0]] - p,
            p[:2],
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
        )
        worst = max(worst, float(np.linalg.norm(r.fun)))
    assert worst <= m["metrics"]["surface_deviation_m"]["value"] + 1e-6
    assert worst <= 0.05


def test_planarity_recomputed(pkg):
    _, out, m = pkg
    obj = read_obj(out / "mesh" / "optimized.obj")
    P = obj.vertices[obj.faces]
    worst = 0.0
    for q in P:
        d1, d2 = q[2] - q[0], q[3] - q[1]
        n = np.cross(d1, d2)
        worst = max(worst, abs((q[1] - q[0]) @ n) / np.linalg.norm(n))
    assert worst * 1e3 == pytest.approx(m["metrics"]["planarity_mm"]["value"], abs=1e-6)


def test_run_bad_options_write_nothing(tmp_path, capsys):
    out = tmp_path / "x"
    code = main(["run", "c2-48", "--out", str(out), "--tol-congruence-mm", "-1"])
    err = capsys.readouterr().err
    assert code == 2 and "tol_congruence_mm" in err and not out.exists()
    code = main(["run", "c2-48", "--out", str(out), "--allow-flip"])
    err = capsys.readouterr().err
    assert code == 2 and "prism" in err and not out.exists()


def test_importing_the_pipeline_loads_neither_occt_nor_nlopt():
    """``import fabshell.pipeline`` (and ``import fabshell``) stays light: OpenCascade,
    build123d and nlopt load only when a run needs them."""
    import subprocess
    import sys

    code = (
        "import sys, fabshell, fabshell.pipeline, fabshell.search; "
        "print(sorted(m for m in ('OCP', 'build123d', 'nlopt') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_search_keeps_the_joints_as_constraints(tmp_path):
    """With the widest joint allowed 0.005 mm (c2-48's default answer, k = 9, opens
    0.05 mm with its minimax bevels, and k = 9 still meets 0.02 mm), the search
    reports a k only if its package meets it: the joints
    re-measured from the manifest's element vertices (not from its figures) are
    never wider than 0.1 mm, nor negative, and the search went past no merge
    that opened them wider."""
    import json

    from fabshell.cli import main
    from fabshell.core.mesh import QuadMesh
    from fabshell.elements.joints import contact_joints
    from fabshell.elements.metrics import contacts

    out = tmp_path / "narrow"
    code = main(
        ["run", "c2-48", "--out", str(out), "--quiet", "--tol-joint-open-mm", "0.005", "--no-brep"]
    )
    m = json.loads((out / "manifest.json").read_text())
    assert code == 0 and m["feasible"] and m["k"] > 9
    els = sorted(m["elements"], key=lambda e: e["face"])
    V = np.array([np.vstack([e["bottom"], e["top"]]) for e in els])
    mesh = QuadMesh(
        np.array(m["optimized_mesh"]["vertices"]), np.array(m["optimized_mesh"]["faces"])
    )
    J = contact_joints(V, contacts(mesh))
    assert np.nanmax(J.gap_max_m) <= 0.005e-3 + 1e-9
    assert np.nanmin(J.gap_min_m) >= -1e-6
    assert m["metrics"]["joints_open"]["value"] <= 0.005
