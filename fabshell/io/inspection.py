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

from ..core.memory import release_freed_memory
from ..elements.trims import (
    TRIMMED_FACES,
    element_trims_m,
    nominal_corners,
    polyhedron,
    solid_volumes,
    trimmed_points,
)
from ..errors import InspectionError
from ..params import manifest_processes
from .manifest import load_manifest

MM = 1e-3  # metres per millimetre


@dataclass(frozen=True)
class BRepRead:
    """The element solids of ``assembly.step`` as read back, by element id, metres:
    ``vertices`` the 8 corners ``(8, 3)`` in the manifest's order (a trimmed
    corner found again from its edges, elements.trims.nominal_corners),
    ``points`` the 16 trimmed points ``(16, 3)`` (elements.trims.trimmed_points;
    an untrimmed corner twice), ``faces`` per solid ``[(normal, point, vertices)]``
    (only for solids whose vertices are the manifest's)."""

    vertices: dict
    points: dict
    faces: dict

    def trims_m(self, name: str) -> np.ndarray:
        """``(4,)`` the corner trims of solid ``name`` measured on its B-rep points."""
        return measured_trims(self.points[name])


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


def _measured(name: str, value: float, metric: dict) -> Check:
    """A re-measured metric against the manifest's record of it and its tolerance."""
    tol = metric["tolerance"]
    ok = _agree(value, metric["value"], tol) and (tol is None or value <= tol)
    return Check(name, value, metric["value"], tol, ok)


def _nearest(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, float]:
    """Index into ``points`` of the point nearest each reference point, and the largest
    of those distances (how far the file's vertices are from the reference's)."""
    d = np.linalg.norm(reference[:, None, :] - points[None, :, :], axis=2)
    idx = np.argmin(d, axis=1)
    return idx, float(d[np.arange(len(reference)), idx].max())


def _worst(errors: dict, unit: float = 1e3, most: int = 5) -> str:
    """``"E0003 5.0 mm, E0007 0.2 mm"``: the largest errors first."""
    top = sorted(errors.items(), key=lambda kv: -kv[1])[:most]
    return ", ".join(f"{k} {v * unit:.3g} mm" for k, v in top)


def _failed(ins: Inspection, name: str, exc: Exception) -> None:
    """A check whose file is missing or unreadable fails its row; the others go on."""
    ins.checks.append(Check(name, "not measured", None, None, False, str(exc)))


def inspect_package(
    folder: str | Path, iges: bool = True, progress=None, overlaps: bool = True
) -> Inspection:
    """Re-measure the package in ``folder`` from its files (see module docstring).

    Each check reads what it needs; a missing or unreadable file fails the rows
    that need it, and the other rows are still measured.  ``overlaps``: measure
    the volume common to every pair of neighbours with OCCT's boolean (about
    20 ms a pair).
    """
    from ..cad.read import StepFile
    from ..core.progress import call

    folder = Path(folder)
    ins = Inspection(folder)
    man = load_manifest(folder)
    els = {e["id"]: e for e in man["elements"]}
    t0 = time.perf_counter()
    call(progress, "inspect: reading assembly.step")
    try:
        assembly = StepFile(folder / "assembly.step")  # read once: solids and overlaps
        solids = assembly.solids(workers=manifest_processes(man))
    except InspectionError as exc:
        _failed(ins, "solids in assembly.step", exc)
        assembly, solids = None, []
    ins.seconds["read_step"] = time.perf_counter() - t0
    t = time.perf_counter()
    brep = _check_solids(ins, solids, els)
    brep_vertices, brep_faces = brep.vertices, brep.faces
    ins.seconds["solids"] = time.perf_counter() - t
    t = time.perf_counter()
    call(progress, "inspect: molds")
    from .inspection_molds import _check_molds

    mold_volumes = _check_molds(ins, folder, man, els, brep)
    ins.seconds["molds"] = time.perf_counter() - t
    t = time.perf_counter()
    _check_contacts(ins, man, els, brep.points, brep_faces)
    ins.seconds["contacts"] = time.perf_counter() - t
    if man.get("joints"):
        t = time.perf_counter()
        call(progress, "inspect: joints")
        from .inspection_joints import _check_joints

        _check_joints(ins, folder, man, brep, assembly if overlaps else None)
        ins.seconds["joints"] = time.perf_counter() - t
    # the STEP file's shapes freed (and their pages returned) before the Rhino and
    # IGES files are read: at 49,152 elements each reader holds GBs
    del assembly
    release_freed_memory()
    t = time.perf_counter()
    call(progress, "inspect: surface")
    try:
        dev = _surface_deviation(folder, man)
        ins.checks.append(
            _measured(
                "surface deviation, m (surface.step)", dev, man["metrics"]["surface_deviation_m"]
            )
        )
    except InspectionError as exc:
        _failed(ins, "surface deviation, m (surface.step)", exc)
    ins.seconds["surface"] = time.perf_counter() - t
    vols = {sr.name: sr.volume_mm3 * MM**3 for sr in solids if sr.name in els}
    try:
        _check_volumes_planarity_form(ins, folder, man, vols)
    except InspectionError as exc:
        _failed(ins, "volume spread, planarity, form kept (meshes)", exc)
    try:
        from .inspection_bom import _check_bom

        _check_bom(ins, folder, man, mold_volumes, vols)
    except InspectionError as exc:
        _failed(ins, "bom.csv against the solids", exc)
    if "site/setting_out.csv" in man.get("files", {}):
        # (a package written before the site's files has none, and no row)
        from .inspection_site import _check_setting_out

        try:
            _check_setting_out(ins, folder, man, brep_vertices)
        except (OSError, KeyError, ValueError) as exc:
            _failed(ins, "site/setting_out.csv against the solids (site frame)", exc)
    if "assembly.3dm" in man.get("files", {}) or (folder / "assembly.3dm").exists():
        # (a package written before the Rhino file has none, and no row)
        from ..errors import ExportError
        from .inspection_rhino import _check_3dm

        call(progress, "inspect: reading assembly.3dm")
        try:
            _check_3dm(ins, folder, man)
        except (ExportError, OSError) as exc:
            _failed(ins, "solids in assembly.3dm (rhino3dm)", exc)
    if iges:
        t = time.perf_counter()
        call(progress, "inspect: reading assembly.igs")
        try:
            _check_iges(ins, folder, len(els), sum(vols.values()))
        except InspectionError as exc:
            _failed(ins, "solids in assembly.igs (BRep mode)", exc)
        ins.seconds["read_iges"] = time.perf_counter() - t
    ins.seconds["total"] = time.perf_counter() - t0
    return ins


def _check_solids(ins: Inspection, solids: list, els: dict) -> tuple[dict, dict]:
    """One valid named solid per element, with the manifest's volume and vertices
    (its corners trimmed as the manifest says): a :class:`BRepRead`.

    An element whose solid's vertices are not the manifest's (beyond 1e-6 m) is
    named with its error; its vertices (each the nearest to the manifest's) still
    go to the congruence check, so the error shows there too.
    """
    if not solids:
        return BRepRead({}, {}, {})
    names = [sr.name for sr in solids]
    missing = sorted(set(els) - set(names))
    unknown = sorted(set(names) - set(els))
    note = "one named solid per element"
    if missing or unknown:
        note = "; ".join(
            [f"missing {missing[:5]}"] * bool(missing)
            + [f"not in the manifest {unknown[:5]}"] * bool(unknown)
        )
    ins.checks.append(
        Check(
            "solids in assembly.step",
            len(solids),
            len(els),
            None,
            len(solids) == len(els) and not missing and not unknown,
            note,
        )
    )
    invalid, vol_bad, vol_err = [], [], 0.0
    mismatch: dict[str, float] = {}
    brep_vertices: dict[str, np.ndarray] = {}
    brep_points: dict[str, np.ndarray] = {}
    brep_faces = {}
    for sr in solids:
        name = sr.name
        if name not in els:
            continue
        if not sr.valid:
            invalid.append(name)
        e = els[name]
        V = np.vstack([e["bottom"], e["top"]])
        trims = element_trims_m(e)
        ref = float(solid_volumes(V[None], None if trims is None else trims[None])[0])
        vol = sr.volume_mm3 * MM**3
        err = abs(vol - ref) / ref
        vol_err = max(vol_err, err)
        if err > 1e-6 or vol <= 0:
            vol_bad.append(name)
        points, dist, same = _solid_points(sr.vertices_mm * MM, V, trims)
        brep_points[name] = points
        brep_vertices[name] = nominal_corners(points[None])[0]  # the manifest's vertex order
        if not same:
            mismatch[name] = dist
            continue
        if sr.faces is None:
            invalid.append(name)
            continue
        brep_faces[name] = [(n, o * MM, fv * MM) for n, o, fv in sr.faces]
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
    worst = max(mismatch.values(), default=0.0)
    ins.checks.append(
        Check(
            "solids: largest vertex distance to the manifest, mm",
            worst * 1e3,
            0.0,
            1e-3,
            not mismatch,
            _worst(mismatch),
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
    return BRepRead(brep_vertices, brep_points, brep_faces)


def _solid_points(
    P: np.ndarray, V: np.ndarray, trims_m: np.ndarray | None
) -> tuple[np.ndarray, float, bool]:
    """A solid's B-rep vertices ``P (m, 3)`` against the manifest's element ``V (8, 3)``
    with its corner trims: ``(the B-rep vertex nearest each of the 16 trimmed points
    (elements.trims.trimmed_points), the largest distance, whether the solid has
    exactly the expected vertices within 1e-6 m)``."""
    T = np.zeros((1, 4)) if trims_m is None else np.asarray(trims_m, float)[None]
    expected = trimmed_points(V[None], T)[0]
    n_distinct = len(polyhedron(expected)[0])
    idx, dist = _nearest(P, expected)
    same = dist <= 1e-6 and len(P) == n_distinct and len(set(idx.tolist())) == n_distinct
    return P[idx], dist, same


def measured_trims(points: np.ndarray) -> np.ndarray:
    """``(4,)``: each corner's trim, m, measured on a solid's 16 trimmed points (as
    :func:`_solid_points` orders them): from the corner found again from its edges
    to the cut's point on edge j at the bottom."""
    corners = nominal_corners(points[None])[0]
    return np.linalg.norm(points[1:8:2] - corners[:4], axis=1)


def _check_contacts(ins: Inspection, man: dict, els: dict, brep_points: dict, brep_faces: dict):
    """Facing deviation and joint gaps from the side faces read back."""
    worst_f = 0.0
    tau = man["thickness_m"]
    unmeasured = set()  # contacts whose solids were missing or not the manifest's
    for eid, e in els.items():
        for j, nb in enumerate(e["neighbors"]):
            if nb is None or eid > nb:
                continue
            if eid not in brep_faces or nb not in brep_faces:
                unmeasured.add(f"{eid}/{nb}")
                continue
            k = els[nb]["neighbors"].index(eid)
            na = _side_normal(brep_faces[eid], brep_points[eid], j)
            nbn = _side_normal(brep_faces[nb], brep_points[nb], k)
            ang = float(np.arctan2(np.linalg.norm(np.cross(na, -nbn)), -na @ nbn))
            worst_f = max(worst_f, ang / 2)
    tol = man["metrics"]
    row = _measured(
        "facing deviation, rad (B-rep side faces)", worst_f, tol["facing_deviation_rad"]
    )
    if unmeasured:
        row.passed = False
        row.note = f"{len(unmeasured)} contacts not measured: {', '.join(sorted(unmeasured)[:4])}"
    ins.checks.append(row)
    gap = tau * np.tan(2 * worst_f) * 1e3
    gm = tol["joint_gap_mm"]
    ins.checks.append(
        Check("joint gap, mm", gap, gm["value"], None, _agree(gap, gm["value"], 1e-3))
    )


def _check_volumes_planarity_form(ins: Inspection, folder: Path, man: dict, vols: dict) -> None:
    """Volume spread from the B-rep volumes; planarity and the form kept from the meshes."""
    from ..core.geometry import diagonal_distance
    from .obj import read_obj

    tol = man["metrics"]
    spread = 0.0
    for c in man["clusters"]:
        v = np.array([vols[m] for m in c["members"] if m in vols])
        if len(v):
            spread = max(spread, (v.max() - v.mean()) / v.mean())
    ins.checks.append(_measured("volume spread (B-rep volumes)", spread, tol["volume_spread"]))
    obj = read_obj(folder / "mesh" / "optimized.obj")
    planar = float(np.abs(diagonal_distance(obj.vertices[obj.faces])).max() * 1e3)
    ins.checks.append(_measured("planarity, mm (mesh/optimized.obj)", planar, tol["planarity_mm"]))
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


def _check_iges(ins: Inspection, folder: Path, n_elements: int, total_m3: float) -> None:
    """``assembly.igs``: as many valid solids as elements, the same total volume."""
    from ..cad.read import read_iges_solids

    n_iges, iges_valid, iges_vol_mm3 = read_iges_solids(folder / "assembly.igs")
    iges_vol = iges_vol_mm3 * MM**3
    ins.checks.append(
        Check(
            "solids in assembly.igs (BRep mode)",
            n_iges,
            n_elements,
            None,
            n_iges == n_elements and iges_valid and abs(iges_vol - total_m3) <= 1e-6 * total_m3,
            "all valid, total volume agrees" if iges_valid else "invalid solids",
        )
    )


def _side_normal(faces, points: np.ndarray, j: int) -> np.ndarray:
    """Outward normal of side face j: the face through bottom j, j+1 and top j, j+1 (the
    points of their trims, ``points (16, 3)`` as :func:`_solid_points` orders them)."""
    want = points[TRIMMED_FACES[2 + j]]
    for n, _, fv in faces:
        if len(fv) == 4 and _match(fv, want, 1e-6) is not None:
            return n
    raise InspectionError("a side face of a solid is missing")


def _surface_deviation(folder: Path, man: dict) -> float:
    """Largest distance (m) of the optimized mesh's vertices (read from ``mesh/optimized.obj``)
    to the surface and boundary curves of ``surface.step``."""
    from ..cad.read import surface_deviation_mm
    from .obj import read_obj, read_vertex_ids, tags_path

    obj = read_obj(folder / "mesh" / "optimized.obj")
    x = obj.vertices
    support = set(read_vertex_ids(tags_path(folder / "mesh" / "optimized.obj"), "support").tolist())
    boundary = set(
        read_vertex_ids(tags_path(folder / "mesh" / "optimized.obj"), "boundary").tolist()
    )
    on_curve = np.zeros(len(x), bool)
    on_curve[list(boundary | support)] = True
    # each vertex's target, by the design surface's rule: a boundary chain's inner
    # vertices go to its curve; a chain's end to the supported chain's curve if it
    # ends one, else to the first chain it ends; interior supports have no curve
    # and are measured on the surface (the optimizer keeps them fixed)
    chains = man["design_surface"]["boundary_curves"]
    curve_of = np.full(len(x), -1, np.int64)
    for ci, c in enumerate(chains):
        ids = c["vertices"] if c["closed"] else c["vertices"][1:-1]
        curve_of[ids] = ci
    for ci, c in enumerate(chains):
        if c["closed"]:
            continue
        for end in (c["vertices"][0], c["vertices"][-1]):
            if curve_of[end] < 0 or c["supported"]:
                curve_of[end] = ci
    curve_of[~on_curve] = -1
    return surface_deviation_mm(folder / "surface.step", x / MM, curve_of) * MM
