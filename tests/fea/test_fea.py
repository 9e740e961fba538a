"""The analysis model of a package, checked by the programs that read it: gmsh
reads model.msh, CalculiX solves model.inp.  No mocks: a real c2-48 package,
real gmsh, real ccx (Debian's calculix-ccx, installed by .ci/run)."""

from __future__ import annotations

import csv
import json
import os
import shutil

import numpy as np
import pytest

from fabshell.cli import main
from fabshell.elements.figures import volumes
from fabshell.errors import SolverError
from fabshell.fea import FeaOptions, fea_model, solve_model, write_fea_folder
from fabshell.fea.ccx import node_vectors, read_dat

G = 9.81


def _bom_weight_n(package) -> float:
    """Total weight (N) from bom.csv, read as a spreadsheet would: the column's sum."""
    with open(package / "bom.csv", newline="") as fh:
        return sum(float(r["total_mass_kg"]) for r in csv.DictReader(fh)) * G


@pytest.mark.parametrize("cell", ["C3D20R", "C3D8", "C3D10"])
def test_mesh_fills_every_element_exactly(c2_48_package, cell):
    _, _, man = c2_48_package
    model = fea_model(man, FeaOptions(cell=cell, divisions=3, layers=2))
    mesh = model.mesh
    vol = mesh.cell_volumes()
    assert vol.min() > 0  # every cell the right way round
    corners = np.array([np.vstack([e["bottom"], e["top"]]) for e in man["elements"]])
    per_element = np.bincount(mesh.cell_element, weights=vol)
    np.testing.assert_allclose(per_element, volumes(corners), rtol=1e-9)
    # each side's cell faces lie on the solid's side plane and cover it
    e, j = 5, 2
    cells, faces = mesh.side_faces(e, j)
    assert len(cells) == 3 * 2 * (2 if cell == "C3D10" else 1)
    P = corners[e][[j, (j + 1) % 4, 4 + (j + 1) % 4, 4 + j]]
    n = np.cross(P[1] - P[0], P[3] - P[0])
    n /= np.linalg.norm(n)
    X = mesh.nodes[mesh.face_nodes(cells, faces)]
    assert np.abs((X - P[0]) @ n).max() < 1e-9


def test_gmsh_reads_the_named_model(c2_48_package, tmp_path):
    gmsh = pytest.importorskip("gmsh")
    _, _, man = c2_48_package
    model = write_fea_folder(tmp_path, man, FeaOptions())
    gmsh.initialize(["-noenv"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "model.msh"))
        groups = {
            (d, gmsh.model.getPhysicalName(d, t)): t for d, t in gmsh.model.getPhysicalGroups()
        }
        ids = [e["id"] for e in man["elements"]]
        molds = [c["id"] for c in man["clusters"]]
        vol_names = {n for d, n in groups if d == 3}
        assert vol_names == set(ids) | set(molds)
        # one volume per element, its mold's group holding its members
        for e in man["elements"][:5]:
            ent = gmsh.model.getEntitiesForPhysicalGroup(3, groups[(3, e["id"])])
            assert len(ent) == 1
            mold_ents = gmsh.model.getEntitiesForPhysicalGroup(3, groups[(3, e["cluster"])])
            assert ent[0] in mold_ents
        members = {c["id"]: c["count"] for c in man["clusters"]}
        for m in molds:
            assert len(gmsh.model.getEntitiesForPhysicalGroup(3, groups[(3, m)])) == members[m]
        # one surface per contact side, per supported side and per free side, as in the manifest
        surf = {n for d, n in groups if d == 2}
        want = set()
        for e in man["elements"]:
            for j, kind in enumerate(e["sides"]):
                prefix = {"contact": "", "supported": "SUP_", "free": "FREE_"}[kind]
                want.add(f"{prefix}{e['id']}_S{j}")
        assert surf == want
        # the vertex supports as curves; every cell of the model meshed
        assert len([n for d, n in groups if d == 1]) == len(model.support_vertices)
        types, tags, _ = gmsh.model.mesh.getElements(3)
        assert list(types) == [17] and sum(len(t) for t in tags) == len(model.mesh.cells)
    finally:
        gmsh.finalize()


def test_ccx_self_weight_balances_the_bom_and_converges(c2_48_package, tmp_path):
    code, package, _ = c2_48_package
    assert code == 0
    work = tmp_path / "pkg"
    shutil.copytree(package, work)
    assert main(["fea", str(work), "--solve", "--quiet"]) == 0
    res = json.loads((work / "fea" / "results.json").read_text())
    W = _bom_weight_n(work)  # the bill of materials, not the model, says what it weighs
    Rx, Ry, Rz = res["reaction_n"]
    assert abs(Rz - W) < 5e-3 * W
    assert np.hypot(Rx, Ry) < 5e-3 * W
    assert (work / "report" / "fea_displacement.png").stat().st_size > 10_000
    # the same reactions read straight from ccx's own output: held nodes plus tie shares
    model = fea_model(json.loads((work / "manifest.json").read_text()))
    blocks = read_dat(work / "fea" / "model.dat")
    rf = node_vectors(blocks, "forces", "REACTING", len(model.mesh.nodes))
    u = node_vectors(blocks, "displacements", "NALL", len(model.mesh.nodes))
    assert np.abs(u[model.support_nodes]).max() == 0.0
    assert np.linalg.norm(u, axis=1).max() == pytest.approx(res["max_displacement_m"])
    assert np.abs(rf).sum() > 0
    # a mesh twice as fine: the largest displacement moves by less than 10 %
    fine = tmp_path / "fine"
    fine.mkdir()
    m2 = write_fea_folder(
        fine, json.loads((work / "manifest.json").read_text()), FeaOptions(divisions=4, layers=4)
    )
    r2 = solve_model(fine, m2)
    assert abs(r2.max_displacement_m - res["max_displacement_m"]) < 0.1 * res["max_displacement_m"]
    assert abs(r2.reaction_n[2] - W) < 5e-3 * W


def _joint_slip(model, u: np.ndarray, nodes: np.ndarray, element: int, side: int) -> float:
    """Largest move (m) of ``nodes`` relative to the points of side ``side`` of
    ``element`` they face (those points' motion interpolated from that side's nodes)."""
    from fabshell.fea.ties import tie_equations

    tie = tie_equations(model.mesh, model.corners, nodes, element, side)
    faced = np.einsum("dq,dqx->dx", tie.coefficients, u[tie.terms])
    return float(np.linalg.norm(u[tie.nodes] - faced, axis=1).max())


@pytest.mark.parametrize("cell", ["C3D8", "C3D10"])
def test_tied_contacts_move_together_and_released_ones_come_apart(c2_48_package, tmp_path, cell):
    _, _, man = c2_48_package
    full = fea_model(man, FeaOptions(cell=cell))
    c = full.contacts[len(full.contacts) // 2]
    pair = (full.element_ids[c.a], full.element_ids[c.b])
    slips = {}
    for name, released in (("tied", ()), ("released", (pair,))):
        folder = tmp_path / name
        folder.mkdir()
        model = fea_model(man, FeaOptions(cell=cell), released=released)
        from fabshell.fea.inp import write_inp

        write_inp(folder / "model.inp", model)
        res = solve_model(folder, model)
        assert res.reaction_error < 5e-3
        u = node_vectors(
            read_dat(folder / "model.dat"), "displacements", "NALL", len(model.mesh.nodes)
        )
        slips[name] = _joint_slip(model, u, c.tie.nodes, c.a, c.side_a)
        if name == "tied":
            scale = res.max_displacement_m
    assert slips["tied"] < 1e-6 * scale + 1e-12
    assert slips["released"] > 1e-3 * scale


def test_contact_joints_open_and_slide_and_the_reactions_balance(c2_48_package, tmp_path, capsys):
    """``--joint contact``: every contact a CalculiX *CONTACT PAIR with friction (and
    weak stabilizing springs, whose share of the weight is measured): ccx converges,
    the reactions balance the BOM's weight, and joints open and slide by millimetres
    where the bonded model's do not move."""
    _, package, man = c2_48_package
    work = tmp_path / "pkg"
    shutil.copytree(package, work)
    assert main(["fea", str(work), "--joint", "contact", "--solve"]) == 0  # C3D8 chosen for it
    assert "stabilizing springs carry" in capsys.readouterr().err
    res = json.loads((work / "fea" / "results.json").read_text())
    W = _bom_weight_n(work)
    Rx, Ry, Rz = res["reaction_n"]
    assert abs(Rz - W) < 5e-3 * W and np.hypot(Rx, Ry) < 5e-3 * W
    text = (work / "fea" / "model.inp").read_text()
    model = fea_model(man, FeaOptions(joint="contact", cell="C3D8"))
    assert text.count("*CONTACT PAIR") == len(model.contacts) == 88
    assert "*FRICTION\n0.6," in text and "*EQUATION" not in text and "*TIE" not in text
    u = node_vectors(
        read_dat(work / "fea" / "model.dat"), "displacements", "NALL", len(model.mesh.nodes)
    )
    # the springs' share, recomputed from the deck's own spring cards and ccx's displacements
    lines = text.splitlines()
    k = {
        lines[i][len("*SPRING, ELSET=") :]: float(lines[i + 2].split(",")[0])
        for i, line in enumerate(lines)
        if line.startswith("*SPRING, ELSET=")
    }
    start = lines.index("*ELEMENT, TYPE=SPRING2, ELSET=STAB1") + 1
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("*"))
    pairs = np.array([[int(v) for v in lines[i].split(",")[1:]] for i in range(start, end)]) - 1
    share = k["STAB1"] * np.abs(u[pairs[:, 0]] - u[pairs[:, 1]]).sum(axis=0).max() / W
    assert share == pytest.approx(res["stabilization_share"], rel=1e-3) and share < 0.05
    slips = [_joint_slip(model, u, c.tie.nodes, c.a, c.side_a) for c in model.contacts]
    assert max(slips) > 1e-3  # joints open or slide (c2-48: 6 mm)


def test_a_stopped_solve_leaves_no_half_folder_and_no_ccx_running(c2_48_package, tmp_path):
    """SIGTERM while CalculiX runs: fabshell exits 130, CalculiX is stopped with it, and
    the package has no fea/ and no staging folder (an old fea/ would be kept)."""
    import signal
    import subprocess
    import sys
    import time

    _, package, _ = c2_48_package
    work = tmp_path / "pkg"
    shutil.copytree(package, work)
    argv = [sys.executable, "-m", "fabshell", "fea", str(work), "--solve", "--quiet"]
    proc = subprocess.Popen(argv + ["--joint", "contact"], stderr=subprocess.PIPE, text=True)

    def ccx_pids():
        out = []
        for p in os.listdir("/proc"):
            try:
                cmd = open(f"/proc/{p}/cmdline", "rb").read().split(b"\0")
                if (
                    cmd
                    and cmd[0].endswith(b"ccx")
                    and os.readlink(f"/proc/{p}/cwd").startswith(str(work))
                ):
                    out.append(int(p))
            except OSError:
                continue
        return out

    t0 = time.time()
    while time.time() - t0 < 120 and not ccx_pids() and proc.poll() is None:
        time.sleep(0.05)
    assert ccx_pids(), "CalculiX never started"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    assert "interrupted" in proc.stderr.read()
    time.sleep(0.5)
    assert not ccx_pids()
    assert not (work / "fea").exists()
    assert not [p.name for p in work.iterdir() if p.name.startswith(".fea")]


def test_missing_ccx_is_named(c2_48_package, tmp_path, monkeypatch):
    _, _, man = c2_48_package
    model = write_fea_folder(tmp_path, man, FeaOptions(cell="C3D8", divisions=1, layers=1))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(SolverError, match="calculix-ccx"):
        solve_model(tmp_path, model)
    assert not (tmp_path / "results.json").exists()


def test_fea_refuses_a_folder_that_is_no_package(tmp_path, capsys):
    assert main(["fea", str(tmp_path)]) == 2
    assert "not a package" in capsys.readouterr().err
    assert not (tmp_path / "fea").exists()
    assert os.listdir(tmp_path) == []


def test_run_writes_the_model_with_the_package(tmp_path):
    out = tmp_path / "c2-48"
    assert main(["run", "c2-48", "--no-brep", "--fea", "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "fea" / "model.json").read_text())
    man = json.loads((out / "manifest.json").read_text())
    assert doc["elements"] == man["N"] == 48
    assert doc["cell_type"] == "C3D20R"
    text = (out / "fea" / "model.inp").read_text()
    assert text.count("*ELEMENT, TYPE=C3D20R") == 48
    assert (
        len(doc["contacts"])
        == sum(s == "contact" for e in man["elements"] for s in e["sides"]) // 2
    )


def test_ccx_takes_the_tie_deck(c2_48_package, tmp_path):
    _, package, man = c2_48_package
    model = write_fea_folder(tmp_path, man, FeaOptions(joint="tie", cell="C3D8"))
    text = (tmp_path / "model.inp").read_text()
    assert text.count("*TIE,") == len(model.contacts) and "*EQUATION" not in text
    r = solve_model(tmp_path, model)
    assert not r.reactions_complete  # the ties' shares are CalculiX's and unknown
    assert abs(r.reaction_n[2] - _bom_weight_n(package)) < 5e-3 * r.weight_n


def test_fea_options_are_checked(c2_48_package, tmp_path, capsys):
    _, package, _ = c2_48_package
    work = tmp_path / "pkg"
    shutil.copytree(package, work)
    assert main(["fea", str(work), "--divisions", "0"]) == 2
    assert "divisions" in capsys.readouterr().err
    # contact converges with linear cells only: a quadratic one is refused, with the reason
    assert main(["fea", str(work), "--joint", "contact", "--cell", "C3D20R"]) == 2
    assert "--joint contact needs --cell C3D8" in capsys.readouterr().err
    assert main(["fea", str(work), "--joint", "contact", "--friction", "-1"]) == 2
    assert "friction" in capsys.readouterr().err
    assert not (work / "fea").exists()
    assert not [p for p in work.iterdir() if p.name.startswith(".fea-")]
