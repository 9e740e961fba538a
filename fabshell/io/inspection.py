"""``fabshell inspect DIR``: read a package back from disk with OCCT and re-measure it.

Nothing here uses the objects that wrote the package: the STEP and IGES
files are read with OCCT readers, every quantity is measured on the B-rep
read back (vertices, faces, volumes) and on ``surface.step``, then compared
with ``manifest.json``.  A failed tolerance, an invalid solid, a missing
element or a disagreement with the manifest beyond 1e-6 (relative to the
value, or to the tolerance when the value is near zero) fails the check.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InspectionError
from .manifest import load_manifest

MM = 1e-3  # metres per millimetre


@dataclass
class Check:
    name: str
    value: float | int | str
    manifest: float | int | str | None
    tolerance: float | None
    passed: bool
    note: str = ""


@dataclass
class Inspection:
    folder: Path
    checks: list[Check] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def table(self) -> str:
        rows = [("check", "measured", "manifest", "tolerance", "ok", "note")]
        for c in self.checks:

            def f(v):
                if v is None:
                    return "-"
                if isinstance(v, float):
                    return f"{v:.6g}"
                return str(v)

            rows.append(
                (
                    c.name,
                    f(c.value),
                    f(c.manifest),
                    f(c.tolerance),
                    "ok" if c.passed else "FAIL",
                    c.note,
                )
            )
        w = [max(len(r[i]) for r in rows) for i in range(6)]
        out = []
        for i, r in enumerate(rows):
            out.append("  ".join(x.ljust(w[j]) for j, x in enumerate(r)).rstrip())
            if i == 0:
                out.append("  ".join("-" * w[j] for j in range(6)))
        verdict = "PASS" if self.passed else "FAIL"
        out.append(
            f"{verdict}: {sum(c.passed for c in self.checks)} of {len(self.checks)} checks passed"
        )
        return "\n".join(out)


def _agree(measured: float, recorded: float, tol: float | None) -> bool:
    scale = max(abs(recorded), abs(tol) if tol else 0.0, 1e-12)
    return abs(measured - recorded) <= 1e-6 * scale


def _read_step_solids(path: Path):
    """``[(name, solid)]`` from a STEP file (names from the XCAF labels), in millimetres."""
    from build123d import import_step

    if not path.is_file():
        raise InspectionError(f"{path} is missing")
    comp = import_step(str(path))
    out = []

    def walk(node):
        from build123d import Solid

        if isinstance(node, Solid):
            out.append((node.label, node.wrapped))
            return
        kids = list(getattr(node, "children", []) or [])
        if kids:
            for k in kids:
                walk(k)
        else:
            for s in node.solids():
                out.append((s.label or node.label, s.wrapped))

    walk(comp)
    return out


def _vertices(shape) -> np.ndarray:
    from OCP.BRep import BRep_Tool
    from OCP.TopAbs import TopAbs_VERTEX
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    pts = []
    seen = set()
    ex = TopExp_Explorer(shape, TopAbs_VERTEX)
    while ex.More():
        v = TopoDS.Vertex(ex.Current())
        p = BRep_Tool.Pnt_s(v)
        key = (round(p.X(), 9), round(p.Y(), 9), round(p.Z(), 9))
        if key not in seen:
            seen.add(key)
            pts.append((p.X(), p.Y(), p.Z()))
        ex.Next()
    return np.array(pts)


def _faces(shape):
    """``[(unit outward normal, point on plane, vertices (m, 3))]`` of every planar face."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface
    from OCP.GeomAbs import GeomAbs_Plane
    from OCP.TopAbs import TopAbs_FACE, TopAbs_REVERSED
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    out = []
    ex = TopExp_Explorer(shape, TopAbs_FACE)
    while ex.More():
        f = TopoDS.Face(ex.Current())
        ad = BRepAdaptor_Surface(f)
        if ad.GetType() != GeomAbs_Plane:
            raise InspectionError("a solid has a face that is not planar")
        pl = ad.Plane()
        d = pl.Axis().Direction()
        n = np.array([d.X(), d.Y(), d.Z()])
        if f.Orientation() == TopAbs_REVERSED:
            n = -n
        o = pl.Location()
        out.append((n, np.array([o.X(), o.Y(), o.Z()]), _vertices(f)))
        ex.Next()
    return out


def _match(points: np.ndarray, reference: np.ndarray, tol: float) -> np.ndarray | None:
    """Index into ``points`` of the point nearest each reference point, or None beyond ``tol``."""
    d = np.linalg.norm(reference[:, None, :] - points[None, :, :], axis=2)
    idx = np.argmin(d, axis=1)
    if d[np.arange(len(reference)), idx].max() > tol or len(set(idx.tolist())) != len(reference):
        return None
    return idx


def _kabsch_error(A: np.ndarray, B: np.ndarray) -> float:
    ca, cb = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((A - ca).T @ (B - cb))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return float(np.linalg.norm((A - ca) @ R.T + cb - B, axis=1).max())


def inspect_package(folder: str | Path, iges: bool = True, progress=None) -> Inspection:
    """Re-measure the package in ``folder`` from its files (see module docstring)."""
    from OCP.BRepCheck import BRepCheck_Analyzer

    from ..cad.export import solid_volume
    from ..cad.occ import quiet_occt
    from ..core.geometry import diagonal_distance
    from ..core.progress import call
    from ..elements.metrics import volumes
    from .obj import read_obj

    quiet_occt()

    folder = Path(folder)
    ins = Inspection(folder)
    man = load_manifest(folder)
    tol = man["metrics"]
    els = {e["id"]: e for e in man["elements"]}
    t0 = time.perf_counter()
    call(progress, "inspect: reading assembly.step")
    solids = _read_step_solids(folder / "assembly.step")
    ins.seconds["read_step"] = time.perf_counter() - t0
    names = [n for n, _ in solids]
    missing = sorted(set(els) - set(names))
    ins.checks.append(
        Check(
            "solids in assembly.step",
            len(solids),
            len(els),
            None,
            len(solids) == len(els) and not missing,
            f"missing {missing[:5]}" if missing else "one named solid per element",
        )
    )
    t = time.perf_counter()
    invalid, vol_bad, vol_err = [], [], 0.0
    brep_vertices: dict[str, np.ndarray] = {}
    brep_faces = {}
    for name, shape in solids:
        if name not in els:
            invalid.append(name)
            continue
        if not BRepCheck_Analyzer(shape).IsValid():
            invalid.append(name)
        e = els[name]
        V = np.vstack([e["bottom"], e["top"]])
        ref = float(volumes(V[None])[0])
        vol = solid_volume(shape) * MM**3
        err = abs(vol - ref) / ref
        vol_err = max(vol_err, err)
        if err > 1e-6 or vol <= 0:
            vol_bad.append(name)
        P = _vertices(shape) * MM
        idx = _match(P, V, 1e-6)
        if idx is None:
            invalid.append(name)
            continue
        brep_vertices[name] = P[idx]  # in the manifest's vertex order
        brep_faces[name] = [(n, o * MM, fv * MM) for n, o, fv in _faces(shape)]
    ins.seconds["solids"] = time.perf_counter() - t
    ins.checks.append(
        Check(
            "invalid solids (OCCT checker)",
            len(set(invalid)),
            0,
            None,
            not invalid,
            ", ".join(sorted(set(invalid))[:5]),
        )
    )
    ins.checks.append(
        Check(
            "volume: largest relative difference B-rep / manifest",
            vol_err,
            0.0,
            1e-6,
            not vol_bad,
            ", ".join(vol_bad[:5]),
        )
    )
    # congruence of every element to its mold, from the mold files and the B-rep vertices
    t = time.perf_counter()
    call(progress, "inspect: molds")
    worst = 0.0
    mold_ok = True
    for c in man["clusters"]:
        ms = _read_step_solids(folder / c["mold_file"])
        if len(ms) != 1 or not BRepCheck_Analyzer(ms[0][1]).IsValid():
            mold_ok = False
            continue
        M = np.array(c["mold_vertices"])
        Pm = _vertices(ms[0][1]) * MM
        im = _match(Pm, M, 1e-6)
        if im is None:
            mold_ok = False
            continue
        M = Pm[im]
        for eid in c["members"]:
            if eid not in brep_vertices:
                continue
            V = brep_vertices[eid]
            order = els[eid]["mold_vertex_of"]
            b, tp = V[:4][order], V[4:][order]
            target = np.vstack([tp, b]) if els[eid].get("flipped") else np.vstack([b, tp])
            worst = max(worst, _kabsch_error(M, target))
    ins.seconds["molds"] = time.perf_counter() - t
    ins.checks.append(
        Check("mold files: one valid solid each", "yes" if mold_ok else "no", None, None, mold_ok)
    )
    cm = tol["congruence_error_mm"]
    ins.checks.append(
        Check(
            "congruence to the mold, mm (B-rep vertices)",
            worst * 1e3,
            cm["value"],
            cm["tolerance"],
            _agree(worst * 1e3, cm["value"], cm["tolerance"])
            and (cm["tolerance"] is None or worst * 1e3 <= cm["tolerance"]),
        )
    )
    # facing deviation and joint gaps from the side faces read back
    t = time.perf_counter()
    worst_f = 0.0
    tau = man["thickness_m"]
    for eid, e in els.items():
        if eid not in brep_faces:
            continue
        for j, nb in enumerate(e["neighbors"]):
            if nb is None or nb not in brep_faces or eid > nb:
                continue
            k = els[nb]["neighbors"].index(eid)
            na = _side_normal(brep_faces[eid], brep_vertices[eid], j)
            nbn = _side_normal(brep_faces[nb], brep_vertices[nb], k)
            ang = float(np.arctan2(np.linalg.norm(np.cross(na, -nbn)), -na @ nbn))
            worst_f = max(worst_f, ang / 2)
    ins.seconds["contacts"] = time.perf_counter() - t
    fm = tol["facing_deviation_rad"]
    ins.checks.append(
        Check(
            "facing deviation, rad (B-rep side faces)",
            worst_f,
            fm["value"],
            fm["tolerance"],
            _agree(worst_f, fm["value"], fm["tolerance"])
            and (fm["tolerance"] is None or worst_f <= fm["tolerance"]),
        )
    )
    gap = tau * np.tan(2 * worst_f) * 1e3
    gm = tol["joint_gap_mm"]
    ins.checks.append(
        Check("joint gap, mm", gap, gm["value"], None, _agree(gap, gm["value"], 1e-3))
    )
    # surface deviation of the mesh read back from disk, on surface.step
    t = time.perf_counter()
    call(progress, "inspect: surface")
    dev = _surface_deviation(folder, man)
    sm = tol["surface_deviation_m"]
    ins.checks.append(
        Check(
            "surface deviation, m (surface.step)",
            dev,
            sm["value"],
            sm["tolerance"],
            _agree(dev, sm["value"], sm["tolerance"])
            and (sm["tolerance"] is None or dev <= sm["tolerance"]),
        )
    )
    ins.seconds["surface"] = time.perf_counter() - t
    # volume spread, from the B-rep volumes
    vs = tol["volume_spread"]
    spread = 0.0
    vols = {name: solid_volume(shape) * MM**3 for name, shape in solids if name in els}
    for c in man["clusters"]:
        v = np.array([vols[m] for m in c["members"] if m in vols])
        if len(v):
            spread = max(spread, (v.max() - v.mean()) / v.mean())
    ins.checks.append(
        Check(
            "volume spread (B-rep volumes)",
            spread,
            vs["value"],
            vs["tolerance"],
            _agree(spread, vs["value"], vs["tolerance"])
            and (vs["tolerance"] is None or spread <= vs["tolerance"]),
        )
    )
    pm = tol["planarity_mm"]
    obj = read_obj(folder / "mesh" / "optimized.obj")
    planar = float(np.abs(diagonal_distance(obj.vertices[obj.faces])).max() * 1e3)
    ins.checks.append(
        Check(
            "planarity, mm (mesh/optimized.obj)",
            planar,
            pm["value"],
            pm["tolerance"],
            _agree(planar, pm["value"], pm["tolerance"])
            and (pm["tolerance"] is None or planar <= pm["tolerance"]),
        )
    )
    fk = tol.get("form_kept")
    relaxed_obj = folder / "mesh" / "relaxed.obj"
    if fk and relaxed_obj.is_file():
        # re-measured from the two meshes on disk, not from the manifest's figures
        x0 = read_obj(relaxed_obj).vertices
        x = read_obj(folder / "mesh" / "planar.obj").vertices
        ground = float(x0[:, 2].min())  # a plan's supports stand on its lowest level
        rise0 = float(x0[:, 2].max()) - ground
        frac = float(np.linalg.norm(x - x0, axis=1).max()) / rise0
        kept = (float(x[:, 2].max()) - ground) / rise0
        low = min(float(x[:, 2].min()), float(obj.vertices[:, 2].min())) - ground
        ok = frac <= fk["tolerance"] and kept >= 1.0 - fk["tolerance"]
        ok = ok and (fk["allow_below_ground"] or low >= -1e-3)
        ins.checks.append(
            Check(
                "form kept: largest move / rise (mesh/relaxed.obj, planar.obj)",
                frac,
                fk["value"],
                fk["tolerance"],
                ok and fk["pass"] and abs(frac - fk["value"]) <= 1e-6,
                f"rise kept {kept:.0%}, lowest vertex {low:.3g} m",
            )
        )
    if iges:
        t = time.perf_counter()
        call(progress, "inspect: reading assembly.igs")
        n_iges, iges_valid, iges_vol = _read_iges_solids(folder / "assembly.igs")
        total = sum(vols.values())
        ins.checks.append(
            Check(
                "solids in assembly.igs (BRep mode)",
                n_iges,
                len(els),
                None,
                n_iges == len(els) and iges_valid and abs(iges_vol - total) <= 1e-6 * total,
                "all valid, total volume agrees" if iges_valid else "invalid solids",
            )
        )
        ins.seconds["read_iges"] = time.perf_counter() - t
    ins.seconds["total"] = time.perf_counter() - t0
    return ins


def _side_normal(faces, V: np.ndarray, j: int) -> np.ndarray:
    """Outward normal of side face j: the face through bottom j, j+1 and top j, j+1."""
    want = np.array([V[j], V[(j + 1) % 4], V[4 + (j + 1) % 4], V[4 + j]])
    for n, _, fv in faces:
        if len(fv) == 4 and _match(fv, want, 1e-6) is not None:
            return n
    raise InspectionError("a side face of a solid is missing")


def _read_iges_solids(path: Path):
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.IGESControl import IGESControl_Reader
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    from ..cad.export import solid_volume

    if not path.is_file():
        raise InspectionError(f"{path} is missing")
    r = IGESControl_Reader()
    if r.ReadFile(str(path)) != IFSelect_RetDone:
        raise InspectionError(f"cannot read {path}")
    r.TransferRoots()
    shape = r.OneShape()
    n, valid, vol = 0, True, 0.0
    ex = TopExp_Explorer(shape, TopAbs_SOLID)
    while ex.More():
        s = ex.Current()
        n += 1
        valid &= BRepCheck_Analyzer(s).IsValid()
        vol += solid_volume(s) * MM**3
        ex.Next()
    return n, bool(valid), vol


def _surface_deviation(folder: Path, man: dict) -> float:
    """Largest distance of the optimized mesh's vertices (read from ``mesh/optimized.obj``)
    to the surface and boundary curves of ``surface.step``."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.Extrema import Extrema_ExtPC, Extrema_GenLocateExtPS
    from OCP.GeomAdaptor import GeomAdaptor_Surface
    from OCP.gp import gp_Pnt
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader
    from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    from .obj import read_obj, read_vertex_ids, tags_path

    r = STEPControl_Reader()
    path = folder / "surface.step"
    if r.ReadFile(str(path)) != IFSelect_RetDone:
        raise InspectionError(f"cannot read {path}")
    r.TransferRoots()
    shape = r.OneShape()
    ex = TopExp_Explorer(shape, TopAbs_FACE)
    if not ex.More():
        raise InspectionError(f"{path} holds no surface")
    face = TopoDS.Face(ex.Current())
    surf = BRep_Tool.Surface_s(face)
    face_edges = set()
    fe = TopExp_Explorer(face, TopAbs_EDGE)
    while fe.More():
        face_edges.add(fe.Current().__hash__())
        fe.Next()
    curves = []
    ee = TopExp_Explorer(shape, TopAbs_EDGE)
    while ee.More():
        e = TopoDS.Edge(ee.Current())
        if e.__hash__() not in face_edges:
            curves.append(BRepAdaptor_Curve(e))
        ee.Next()
    obj = read_obj(folder / "mesh" / "optimized.obj")
    x = obj.vertices
    support = set(read_vertex_ids(tags_path(folder / "mesh" / "optimized.obj"), "support").tolist())
    boundary = set(
        read_vertex_ids(tags_path(folder / "mesh" / "optimized.obj"), "boundary").tolist()
    )
    on_curve = np.zeros(len(x), bool)
    on_curve[list(boundary | support)] = True
    # interior supports have no curve: the optimizer keeps them fixed, they are measured on the surface
    chains = man["design_surface"]["boundary_curves"]
    in_chain = np.zeros(len(x), bool)
    for c in chains:
        in_chain[c["vertices"]] = True
    on_curve &= in_chain
    ad = GeomAdaptor_Surface(surf)
    ext = Extrema_GenLocateExtPS(ad, 1e-12, 1e-12)
    worst = 0.0
    for i in np.flatnonzero(~on_curve):
        p = x[i] / MM
        q = gp_Pnt(*map(float, p))
        ext.Perform(q, float(x[i, 0]), float(x[i, 1]))  # on the height field u = x, v = y (metres)
        if not ext.IsDone():
            raise InspectionError(f"projection of vertex {i} on surface.step failed")
        worst = max(worst, np.sqrt(ext.SquareDistance()) * MM)
    for i in np.flatnonzero(on_curve):
        q = gp_Pnt(*map(float, x[i] / MM))
        best = np.inf
        for ca in curves:
            # a global search: a local one started from a few samples can settle on
            # the far side of a closed boundary loop
            gx = Extrema_ExtPC(q, ca, 1e-12)
            ends = [
                q.Distance(ca.Value(ca.FirstParameter())),
                q.Distance(ca.Value(ca.LastParameter())),
            ]
            dd = min(ends)
            if gx.IsDone():
                for j in range(1, gx.NbExt() + 1):
                    dd = min(dd, float(np.sqrt(gx.SquareDistance(j))))
            best = min(best, dd)
        worst = max(worst, best * MM)
    return float(worst)
