"""B-rep solids and the CAD files of a package (SPEC section 9).

Solids are built with OpenCascade from each element's 8 vertices: six faces
on known planes (bottom, top, four sides) sharing their 12 edges, one
shell, one solid -- planar faces by construction, checked by OCCT's
analyser, volume compared with the NumPy volume (1e-9 relative).  A corner
trimmed at a node (:mod:`fabshell.elements.trims`) adds its chamfer face.  Every
file is in millimetres with the unit declared, so that it reads back at
true size:

* ``assembly.step`` -- AP214 with names (E0001 ...), a colour per cluster
  and one product per cluster grouping its elements (OCCT's XCAF writer,
  :mod:`fabshell.cad.xcaf`); ``assembly.igs`` -- the same solids in IGES BRep mode
  (``write.iges.brep.mode = 1``: manifold solid B-rep objects, type 186),
  which keeps solids as solids; IGES carries no names or colours here
  (OCCT's XCAF IGES writer took 92 s for 3,000 solids).
* ``molds/Mxx.step`` and ``.igs`` -- the master solid of each cluster in its
  own frame (bottom face on XY, centroid at the origin).
* ``surface.step`` and ``.igs`` -- the design surface trimmed to the plan
  outline of the shell, with the boundary curves as edges.
* ``bom.csv`` -- mold, count, element ids, area, volume, mass.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from OCP.BRep import BRep_Builder
from OCP.BRepBuilderAPI import (
    BRepBuilderAPI_MakeEdge,
    BRepBuilderAPI_MakeFace,
    BRepBuilderAPI_MakeVertex,
    BRepBuilderAPI_MakeWire,
    BRepBuilderAPI_Transform,
)
from OCP.BRepCheck import BRepCheck_Analyzer
from OCP.BRepGProp import BRepGProp
from OCP.BRepLib import BRepLib
from OCP.Geom2d import Geom2d_Line
from OCP.gp import gp_Dir, gp_Dir2d, gp_Pln, gp_Pnt, gp_Pnt2d, gp_Trsf
from OCP.GProp import GProp_GProps
from OCP.IGESControl import IGESControl_Controller, IGESControl_Writer
from OCP.Interface import Interface_Static
from OCP.TopoDS import TopoDS, TopoDS_Compound, TopoDS_Shell, TopoDS_Solid

from ..core.colours import cluster_colours
from ..elements.trims import element_trims_m, mold_trims_m, solid_faces, solid_volumes
from ..errors import BRepError, ExportError

MM = 1000.0


def scale_mm(shape):
    """``shape`` (metres) scaled to millimetres, about the origin."""
    t = gp_Trsf()
    t.SetScale(gp_Pnt(0, 0, 0), MM)
    return BRepBuilderAPI_Transform(shape, t, True).Shape()


def make_solid(V: np.ndarray, element_id: str = "", trims_m=None) -> TopoDS_Solid:
    """One solid from 8 vertices ``(8, 3)`` (bottom 0-3 counter-clockwise about the outward
    normal, top 4-7 above them): six planar faces sharing their edges; with corner
    trims ``trims_m (4,)`` m (:mod:`fabshell.elements.trims`), the trimmed prism
    (its top and bottom polygons, four sides and a chamfer per trimmed corner).

    Raises :class:`BRepError` naming the element if a face is not planar (more
    than 1e-7 m off its plane), OCCT cannot build it, or the solid is invalid.
    """
    V = np.asarray(V, float)
    points, faces = solid_faces(V, trims_m)
    verts = [BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, p))).Vertex() for p in points]
    edges: dict[tuple[int, int], object] = {}

    def edge(a, b):
        key = (min(a, b), max(a, b))
        if key not in edges:
            mk = BRepBuilderAPI_MakeEdge(verts[key[0]], verts[key[1]])
            if not mk.IsDone():
                raise BRepError(f"element {element_id}: cannot build edge {key}", element_id)
            edges[key] = mk.Edge()
        e = edges[key]
        return e if (a, b) == key else TopoDS.Edge(e.Reversed())

    builder = BRep_Builder()
    shell = TopoDS_Shell()
    builder.MakeShell(shell)
    for fi, face in enumerate(faces):
        P = points[face]
        if len(face) == 4:  # (the hexahedron's faces: the normal as it always was)
            n = np.cross(P[2] - P[0], P[3] - P[1])
        else:  # Newell's normal of a polygon
            n = np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)
        nn = np.linalg.norm(n)
        if nn <= 0:
            raise BRepError(f"element {element_id}: face {fi} is degenerate", element_id)
        n /= nn
        c = P.mean(axis=0)
        off = np.abs((P - c) @ n).max()
        if off > 1e-7:
            raise BRepError(
                f"element {element_id}: face {fi} is not planar ({off * 1e3:.2g} mm off its plane)",
                element_id,
            )
        w = BRepBuilderAPI_MakeWire()
        for j in range(len(face)):
            w.Add(edge(int(face[j]), int(face[(j + 1) % len(face)])))
        if not w.IsDone():
            raise BRepError(f"element {element_id}: cannot close the wire of face {fi}", element_id)
        mf = BRepBuilderAPI_MakeFace(
            gp_Pln(gp_Pnt(*map(float, c)), gp_Dir(*map(float, n))), w.Wire(), True
        )
        if not mf.IsDone():
            raise BRepError(f"element {element_id}: cannot build face {fi}", element_id)
        builder.Add(shell, mf.Face())
    shell.Closed(True)
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    builder.Add(solid, shell)
    if not BRepCheck_Analyzer(solid).IsValid():
        raise BRepError(f"element {element_id}: OCCT's checker finds the solid invalid", element_id)
    vol = solid_volume(solid)
    ref = float(solid_volumes(V[None], None if trims_m is None else np.asarray(trims_m)[None])[0])
    if not (vol > 0 and abs(vol - ref) <= 1e-9 * abs(ref)):
        raise BRepError(
            f"element {element_id}: B-rep volume {vol:.12g} m3 differs from the vertex volume {ref:.12g} m3",
            element_id,
        )
    return solid


def rejected_solids(V: np.ndarray, trims_m=None) -> list[tuple[int, str]]:
    """The element solids ``V (N, 8, 3)`` (with their corner trims ``(N, 4)`` m) that
    OCCT does not build as valid solids (:func:`make_solid`): ``[(index, reason)]``,
    empty when all are valid.

    The search's NumPy checks (folded faces, coincident vertices, darts) are
    meant to accept only what OCCT builds; this is the check that they did,
    about 3 ms per element.
    """
    bad = []
    for i, v in enumerate(np.asarray(V, float)):
        try:
            make_solid(v, str(i), None if trims_m is None else trims_m[i])
        except BRepError as exc:
            bad.append((i, str(exc)))
    return bad


def solid_volume(shape) -> float:
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    return float(props.Mass())


def write_iges(path: Path, shapes_mm) -> None:
    """IGES in BRep mode (MSB solids), millimetres."""
    IGESControl_Controller.Init_s()
    Interface_Static.SetIVal_s("write.iges.brep.mode", 1)
    w = IGESControl_Writer("MM", 1)
    for s in shapes_mm:
        w.AddShape(s)
    w.ComputeModel()
    if not w.Write(str(path)):
        raise ExportError(f"cannot write {path}")


def write_step_solids(path: Path, named_shapes_mm, colours=None, groups=None) -> None:
    """STEP AP214 in millimetres: named (and coloured, grouped) solids, through OCCT's
    XCAF writer (:func:`fabshell.cad.xcaf.write_named_step`)."""
    from .xcaf import write_named_step

    write_named_step(path, named_shapes_mm, colours, groups)


def design_surface_shape(manifest: dict):
    """The design surface (trimmed to the plan outline) and its boundary curves, in metres."""
    from scipy.interpolate import BSpline

    from ..shape.surface import BoundaryCurve, HeightSurface
    from .occ import occ_curve, occ_surface

    ds = manifest["design_surface"]
    hs = HeightSurface(
        np.array(ds["knots_x"]), np.array(ds["knots_y"]), np.array(ds["coefficients"])
    )
    surf = occ_surface(hs)
    b = BRep_Builder()
    comp = TopoDS_Compound()
    b.MakeCompound(comp)
    # trim to the plan outline: on a height field u = x and v = y, so the
    # outline's plan polygon is the face's boundary in parameter space
    outline = _plan_outline(manifest)
    face = None
    if outline is not None:
        w = BRepBuilderAPI_MakeWire()
        ok = True
        for p, q in zip(outline, np.roll(outline, -1, axis=0), strict=True):
            d = q - p
            L = float(np.hypot(*d))
            if L <= 0:
                continue
            line = Geom2d_Line(
                gp_Pnt2d(float(p[0]), float(p[1])), gp_Dir2d(float(d[0]), float(d[1]))
            )
            me = BRepBuilderAPI_MakeEdge(line, surf, 0.0, L)
            if not me.IsDone():
                ok = False
                break
            w.Add(me.Edge())
        if ok and w.IsDone():
            mf = BRepBuilderAPI_MakeFace(surf, w.Wire(), True)
            if mf.IsDone():
                face = mf.Face()
                BRepLib.BuildCurves3d_s(face)
                if not BRepCheck_Analyzer(face).IsValid():
                    face = None
    if face is None:  # fall back to the whole rectangular patch
        face = BRepBuilderAPI_MakeFace(surf, 1e-9).Face()
    b.Add(comp, face)
    for c in ds["boundary_curves"]:
        spl = BSpline(np.array(c["knots"]), np.array(c["poles"]), int(c["degree"]))
        curve = occ_curve(BoundaryCurve(np.array(c["vertices"]), c["supported"], c["closed"], spl))
        b.Add(comp, BRepBuilderAPI_MakeEdge(curve).Edge())
    return comp


def _plan_outline(manifest: dict) -> np.ndarray | None:
    """The shell's outer boundary loop in plan, from the optimized mesh (None for a closed shell)."""
    from ..core.mesh import QuadMesh

    om = manifest.get("optimized_mesh")
    if om is None:
        return None
    mesh = QuadMesh(
        np.array(om["vertices"]), np.array(om["faces"]), np.array(om["tags"]), validate=False
    )
    loops = mesh.boundary_loops
    if not loops:
        return None

    # the outer loop encloses the largest plan area
    def area(loop):
        p = mesh.vertices[loop, :2]
        return 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])

    outer = max(loops, key=lambda lp: abs(area(lp)))
    return mesh.vertices[outer, :2]


def build_solids(manifest: dict, progress=None) -> tuple[list, list]:
    """Solids of every element and mold, in metres: ``(element solids, mold solids)``."""
    from ..core.progress import call

    out = []
    els = manifest["elements"]
    for i, e in enumerate(els):
        V = np.vstack([e["bottom"], e["top"]])
        out.append(make_solid(V, e["id"], element_trims_m(e)))
        if progress and (i + 1) % 200 == 0:
            call(progress, f"solids: {i + 1} of {len(els)}")
    molds = [
        make_solid(np.array(c["mold_vertices"]), c["id"], mold_trims_m(c))
        for c in manifest["clusters"]
    ]
    return out, molds


def _write_mold_files(shared, lo: int, hi: int) -> None:
    """``Mxx.step`` and ``Mxx.igs`` of molds ``lo..hi-1``; ``shared`` is ``(folder,
    clusters, mold solids in metres, colours)``."""
    folder, clusters, molds, colours = shared
    for ci in range(lo, hi):
        c, mm = clusters[ci], scale_mm(molds[ci])
        write_step_solids(folder / f"{c['id']}.step", [(c["id"], mm)], colours=[colours[ci]])
        write_iges(folder / f"{c['id']}.igs", [mm])


def write_brep(folder: Path, manifest: dict, progress=None) -> dict:
    """Write the B-rep files into ``folder``; returns ``{file: bytes}``.  The molds'
    files are written by the manifest's ``workers`` processes
    (:func:`fabshell.core.forked.map_ranges`)."""
    from ..core.forked import map_ranges
    from ..core.memory import release_freed_memory
    from ..core.progress import call
    from ..params import manifest_processes

    folder = Path(folder)
    call(progress, f"building {len(manifest['elements'])} solids")
    solids, molds = build_solids(manifest, progress)
    colours = cluster_colours(len(manifest["clusters"]))
    idx = {e["id"]: i for i, e in enumerate(manifest["elements"])}
    # scaled in place: each solid in metres (27 kB) is freed as its copy in mm is
    # made, so that one copy (1.3 GB at 49,152 elements) is held while the STEP
    # writer, which needs the most memory, runs
    solids_mm = solids
    for i in range(len(solids_mm)):
        solids_mm[i] = scale_mm(solids_mm[i])
    groups = []
    for ci, c in enumerate(manifest["clusters"]):
        groups.append((c["id"], [(m, solids_mm[idx[m]]) for m in c["members"]], colours[ci]))
    call(progress, "writing assembly.step")
    write_step_solids(folder / "assembly.step", None, groups=groups)
    release_freed_memory()  # the STEP writer's model, GBs at 49,152 solids
    call(progress, "writing assembly.igs")
    write_iges(folder / "assembly.igs", solids_mm)
    # freed before the molds' processes are forked (map_ranges returns the pages)
    del groups, solids_mm, solids
    (folder / "molds").mkdir(exist_ok=True)
    n = len(molds)
    call(progress, f"writing molds/: {n} molds")
    map_ranges(
        _write_mold_files,
        (folder / "molds", manifest["clusters"], molds, colours),
        n,
        manifest_processes(manifest),
        lambda done: call(progress, f"writing molds/: {done} of {n} molds"),
    )
    call(progress, "writing surface.step")
    surf = scale_mm(design_surface_shape(manifest))
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer

    Interface_Static.SetCVal_s("write.step.unit", "MM")
    sw = STEPControl_Writer()
    sw.Transfer(surf, STEPControl_AsIs)
    if sw.Write(str(folder / "surface.step")) != 1:
        raise ExportError(f"cannot write {folder / 'surface.step'}")
    write_iges(folder / "surface.igs", [surf])
    files = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.suffix in (".step", ".igs"):
            files[str(p.relative_to(folder))] = p.stat().st_size
    return files
