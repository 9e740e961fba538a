"""``assembly.3dm`` read back with rhino3dm, and plans read from ``.3dm`` files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import rhino3dm as r3
from scipy.spatial import ConvexHull

from fabshell.cli import main
from fabshell.core.colours import cluster_colours
from fabshell.elements.trims import element_trims_m, trimmed_points
from fabshell.errors import ExportError, InputError


def _objects(path):
    f = r3.File3dm.Read(str(path))
    assert f is not None
    return f, [(o, f.Layers[o.Attributes.LayerIndex]) for o in f.Objects]


def test_3dm_holds_every_element_mold_and_the_design_surface(c2_48_package):
    code, out, m = c2_48_package
    assert code == 0 and m["files"]["assembly.3dm"] == (out / "assembly.3dm").stat().st_size
    f, objs = _objects(out / "assembly.3dm")
    assert f.Settings.ModelUnitSystem == r3.UnitSystem.Millimeters
    by_layer: dict[str, list] = {}
    for o, layer in objs:
        by_layer.setdefault(layer.FullPath, []).append(o)
    colours = cluster_colours(len(m["clusters"]))
    els = {e["id"]: e for e in m["elements"]}
    for ci, c in enumerate(m["clusters"]):
        members = by_layer[f"elements::{c['id']}"]
        assert sorted(o.Attributes.Name for o in members) == sorted(c["members"])
        layer = next(L for o, L in objs if L.FullPath == f"elements::{c['id']}")
        assert layer.Color[:3] == tuple(int(round(255 * v)) for v in colours[ci])
        for o in members:
            b = o.Geometry
            e = els[o.Attributes.Name]
            # 6 faces; a corner trimmed at a node adds its chamfer, and the top and
            # bottom polygons (4 + t corners) are fanned into quads (rhino3dm has no
            # polygon faces): ceil((2 + t) / 2) coplanar faces each
            t = sum(v > 0 for v in e["trims_mm"])
            assert isinstance(b, r3.Brep) and b.IsValid and b.IsSolid
            assert len(b.Faces) == 4 + t + 2 * -(-(2 + t) // 2)
            assert all(b.Faces[i].IsPlanar() for i in range(len(b.Faces)))
            # its vertices are the solid's: the corners, each trimmed one cut back
            P = np.array([[v.Location.X, v.Location.Y, v.Location.Z] for v in b.Vertices])
            tm = np.array(e["trims_mm"])[None] * 1e-3
            W = np.unique(trimmed_points(np.vstack([e["bottom"], e["top"]])[None], tm)[0], axis=0)
            assert len(P) == 8 + 2 * t
            assert np.abs(P[:, None] - W[None] * 1e3).max(axis=2).min(axis=1).max() < 1e-6
        (mold,) = by_layer[f"molds::{c['id']}"]
        assert mold.Geometry.IsValid and mold.Geometry.IsSolid
        assert mold.Attributes.GetUserString("count") == str(c["count"])
    from fabshell.cad.export import make_solid, solid_volume

    # its volume, from its own vertices (c2-48's elements are convex), against the
    # volume OCCT gives the element's solid: an untrimmed one and a trimmed one
    trimmed = [e for e in m["elements"] if any(v > 0 for v in e["trims_mm"])]
    assert trimmed, "c2-48 has corners trimmed at nodes"
    for e in (m["elements"][0], trimmed[0]):
        b = next(o for o, _ in objs if o.Attributes.Name == e["id"]).Geometry
        P = np.array([[v.Location.X, v.Location.Y, v.Location.Z] for v in b.Vertices])
        solid = make_solid(np.vstack([e["bottom"], e["top"]]), e["id"], element_trims_m(e))
        assert ConvexHull(P).volume * 1e-9 == pytest.approx(solid_volume(solid), rel=1e-9)
    # supports and free edges apart, each an element's side; contacts with their joints
    sides = [(e["id"], j, s) for e in m["elements"] for j, s in enumerate(e["sides"])]
    for kind, layer in (("supported", "supports"), ("free", "free edges")):
        want = sorted(f"{i}:{j}" for i, j, s in sides if s == kind)
        assert want, f"c2-48 has {kind} sides"
        assert sorted(o.Attributes.Name for o in by_layer.get(layer, [])) == want
    contacts = by_layer["contacts"]
    assert len(contacts) == len(m["joints"]["per_contact"])
    pc = m["joints"]["per_contact"][0]
    o = next(o for o in contacts if o.Attributes.Name.startswith(f"{pc['a']}:{pc['side_a']}|"))
    assert float(o.Attributes.GetUserString("bearing")) == pytest.approx(pc["bearing"], abs=1e-4)
    assert len(by_layer["labels"]) == m["N"]
    # the design surface: z = h(x, y) of the manifest's B-spline, in mm
    from fabshell.shape.surface import HeightSurface

    ds = m["design_surface"]
    hs = HeightSurface(
        np.array(ds["knots_x"]), np.array(ds["knots_y"]), np.array(ds["coefficients"])
    )
    (surf,) = [o.Geometry for o in by_layer["design surface"] if isinstance(o.Geometry, r3.Surface)]
    xy = np.array([[0.0, 0.0], [3.1, -2.2], [-7.0, 5.0]])
    z = np.array([surf.PointAt(x * 1e3, y * 1e3).Z for x, y in xy])
    assert np.allclose(z, hs.height(xy) * 1e3, atol=1e-6)


def test_inspect_catches_a_moved_vertex_and_a_missing_3dm(c2_48_package, tmp_path, capsys):
    from fabshell.cad.rhino import brep_of_hexahedron

    _, out, m = c2_48_package
    bad = tmp_path / "moved"
    shutil.copytree(out, bad)
    f = r3.File3dm.Read(str(bad / "assembly.3dm"))
    e = m["elements"][6]
    V = np.vstack([e["bottom"], e["top"]]) * 1e3
    V[:4, 2] += 5.0  # the bottom 5 mm up: still a valid hexahedron
    o = next(o for o in f.Objects if o.Attributes.Name == e["id"])
    attrs = o.Attributes
    f.Objects.Delete(o.Attributes.Id)
    f.Objects.AddBrep(brep_of_hexahedron(V, e["id"], np.array(e["trims_mm"])), attrs)
    f.Write(str(bad / "assembly.3dm"), 8)
    assert main(["inspect", str(bad), "--quiet", "--no-iges", "--no-overlaps"]) != 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if "assembly.3dm" in ln)
    assert "FAIL" in row and f"{e['id']} 5 mm" in row
    (bad / "assembly.3dm").unlink()
    assert main(["inspect", str(bad), "--quiet", "--no-iges", "--no-overlaps"]) != 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if "assembly.3dm" in ln)
    assert "FAIL" in row and "does not exist" in row


def test_a_degenerate_element_is_refused_by_name():
    from fabshell.cad.rhino import brep_of_hexahedron

    V = np.zeros((8, 3))
    with pytest.raises(ExportError, match="element E0007"):
        brep_of_hexahedron(V, "E0007")


def _plan_3dm(path, units=r3.UnitSystem.Millimeters, scale=1e3, split=False, triangle=False):
    """A 4 x 3 grid of 1.5 m squares drawn as Rhino would store it."""
    f = r3.File3dm()
    f.Settings.ModelUnitSystem = units
    nx, ny, s = 4, 3, 1.5 * scale
    meshes = [r3.Mesh(), r3.Mesh()] if split else [r3.Mesh()]
    for k, mesh in enumerate(meshes):
        for j in range(ny + 1):
            for i in range(nx + 1):
                mesh.Vertices.AddPoint3d(i * s, j * s, 0.0)
        for j in range(ny):
            for i in range(nx):
                if split and (i < 2) != (k == 0):
                    continue
                a = j * (nx + 1) + i
                if triangle and (i, j) == (1, 1):
                    mesh.Faces.AddFace(a, a + 1, a + nx + 2)
                else:
                    mesh.Faces.AddFace(a, a + 1, a + nx + 2, a + nx + 1)
        att = r3.ObjectAttributes()
        att.Name = f"plan {k + 1}"
        f.Objects.AddMesh(mesh, att)
    f.Write(str(path), 8)
    return path


def test_a_plan_from_3dm_in_mm_reads_as_metres(tmp_path):
    from fabshell.io.inputs import load_mesh_file
    from fabshell.io.mesh3dm import read_3dm_mesh

    obj = read_3dm_mesh(_plan_3dm(tmp_path / "plan.3dm"))
    assert obj.faces.shape == (12, 4) and np.ptp(obj.vertices[:, 0]) == pytest.approx(6.0)
    # two mesh objects (unwelded, as a user might join them in Rhino) and feet
    shell = load_mesh_file(
        _plan_3dm(tmp_path / "two.3dm", r3.UnitSystem.Feet, 1 / 0.3048, split=True),
        ["boundary-except-corners"],
    )
    assert shell.mesh.n_faces == 12 and shell.mesh.n_vertices == 20
    assert np.ptp(shell.mesh.vertices[:, 0]) == pytest.approx(6.0)


def test_3dm_plans_that_are_not_quad_meshes_are_refused(tmp_path):
    from fabshell.io.mesh3dm import read_3dm_mesh

    with pytest.raises(InputError, match=r"plan 1: faces 6 \(1 triangles\)"):
        read_3dm_mesh(_plan_3dm(tmp_path / "tri.3dm", triangle=True))
    f = r3.File3dm()
    f.Objects.AddSphere(r3.Sphere(r3.Point3d(0, 0, 0), 1.0))
    f.Write(str(tmp_path / "sphere.3dm"), 8)
    with pytest.raises(InputError, match=r"no mesh objects \(the file holds 1 surface\)"):
        read_3dm_mesh(tmp_path / "sphere.3dm")
    (tmp_path / "junk.3dm").write_text("not a rhino file")
    with pytest.raises(InputError, match="not a Rhino .3dm file"):
        read_3dm_mesh(tmp_path / "junk.3dm")


def test_cli_formfinds_a_3dm_plan(tmp_path, capsys):
    plan = _plan_3dm(tmp_path / "plan.3dm")
    out = tmp_path / "ff"
    code = main(
        [
            "formfind",
            "--mesh",
            str(plan),
            "--supports",
            "boundary-except-corners",
            "--out",
            str(out),
        ]
    )
    assert code == 0, capsys.readouterr().err
    from fabshell.io.obj import read_obj

    relaxed = read_obj(out / "relaxed.obj")
    assert relaxed.faces.shape == (12, 4)
    assert np.ptp(relaxed.vertices[:, 0]) == pytest.approx(6.0, rel=1e-9)  # metres, not mm
    assert relaxed.vertices[:, 2].max() == pytest.approx(0.2 * 4.5)  # the default rise
