"""Reading a package's STEP and IGES files back with OpenCascade, into arrays.

What :mod:`fabshell.io.inspection` needs from the files, measured by OCCT:
each solid's validity (``BRepCheck_Analyzer``), volume, vertices and
planar faces, and the distances of points to ``surface.step``.  Values are
in the files' unit, millimetres; the caller converts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InspectionError
from .export import solid_volume
from .occ import quiet_occt


@dataclass(frozen=True)
class SolidRead:
    """One solid of a STEP file, as OCCT reads it (millimetres).

    ``vertices_mm (m, 3)``: its distinct vertices; ``faces``: per face its
    unit outward normal ``(3,)``, a point of its plane ``(3,)`` and its
    vertices ``(p, 3)``, or ``None`` when some face is not planar.
    """

    name: str
    valid: bool
    volume_mm3: float
    vertices_mm: np.ndarray
    faces: tuple | None


def _step_shapes(path: Path) -> list:
    """``[(name, TopoDS_Solid)]`` of every solid of a STEP file (names from the XCAF
    labels: the product of each solid, :func:`fabshell.cad.xcaf.read_named_solids`)."""
    from ..errors import ExportError
    from .xcaf import read_named_solids

    if not path.is_file():
        raise InspectionError(f"{path} is missing")
    try:
        return [(name, solid) for name, _, solid in read_named_solids(path)]
    except ExportError as exc:
        raise InspectionError(str(exc)) from None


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


def _faces(shape) -> tuple | None:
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
            return None
        pl = ad.Plane()
        d = pl.Axis().Direction()
        n = np.array([d.X(), d.Y(), d.Z()])
        if f.Orientation() == TopAbs_REVERSED:
            n = -n
        o = pl.Location()
        out.append((n, np.array([o.X(), o.Y(), o.Z()]), _vertices(f)))
        ex.Next()
    return tuple(out)


class StepFile:
    """A STEP file read once with OCCT: its named solids as arrays (:meth:`solids`) and
    the volume common to pairs of them (:meth:`overlap_volumes_mm3`).  The OCCT
    shapes stay inside; what comes out is arrays and :class:`SolidRead`."""

    def __init__(self, path: str | Path):
        quiet_occt()
        self.path = Path(path)
        self._shapes = _step_shapes(self.path)

    def solids(self, faces: bool = True, workers: int = 1) -> list[SolidRead]:
        """Every solid (``faces=False``: without their faces), checked and measured by
        ``workers`` processes."""
        from ..core.forked import map_ranges

        ranges = map_ranges(_solids_read, (self._shapes, faces), len(self._shapes), workers)
        return [sr for part in ranges for sr in part]

    def overlap_volumes_mm3(self, pairs: list[tuple[str, str]], workers: int = 1) -> np.ndarray:
        """``(len(pairs),)``: the volume (mm^3) common to each pair of named solids (OCCT's
        boolean common, ``BRepAlgoAPI_Common``): 0 for solids that do not interpenetrate.
        ``workers`` processes share the pairs."""
        from ..core.forked import map_ranges

        shared = (self.path.name, dict(self._shapes), pairs)
        parts = map_ranges(_common_volumes, shared, len(pairs), workers)
        return np.concatenate(parts) if parts else np.zeros(0)


def _solids_read(shared, lo: int, hi: int) -> list[SolidRead]:
    """:class:`SolidRead` of shapes ``lo..hi-1`` of ``shared = (shapes, faces)``."""
    from OCP.BRepCheck import BRepCheck_Analyzer

    shapes, faces = shared
    return [
        SolidRead(
            name,
            bool(BRepCheck_Analyzer(shape).IsValid()),
            float(solid_volume(shape)),
            _vertices(shape),
            _faces(shape) if faces else None,
        )
        for name, shape in shapes[lo:hi]
    ]


def _common_volumes(shared, lo: int, hi: int) -> np.ndarray:
    """The volumes (mm^3) common to pairs ``lo..hi-1`` of ``shared = (file name,
    {name: shape}, pairs)``."""
    from OCP.BRepAlgoAPI import BRepAlgoAPI_Common

    file_name, shapes, pairs = shared
    out = np.zeros(hi - lo)
    for i, (a, b) in enumerate(pairs[lo:hi]):
        op = BRepAlgoAPI_Common(shapes[a], shapes[b])
        if not op.IsDone():
            raise InspectionError(f"{file_name}: OCCT cannot intersect {a} and {b}")
        out[i] = solid_volume(op.Shape())
    return out


def read_step_solids(path: str | Path, faces: bool = True) -> list[SolidRead]:
    """Every solid of the STEP file ``path`` (``faces=False``: without their faces)."""
    return StepFile(path).solids(faces)


def read_iges_solids(path: str | Path) -> tuple[int, bool, float]:
    """``(solids, all valid, total volume in mm^3)`` of the IGES file ``path`` (BRep mode)."""
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.IGESControl import IGESControl_Reader
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer

    path = Path(path)
    if not path.is_file():
        raise InspectionError(f"{path} is missing")
    quiet_occt()
    r = IGESControl_Reader()
    if r.ReadFile(str(path)) != IFSelect_RetDone:
        raise InspectionError(f"cannot read {path}")
    r.TransferRoots()
    shape = r.OneShape()
    n, valid, volumes = 0, True, []
    ex = TopExp_Explorer(shape, TopAbs_SOLID)
    while ex.More():
        s = ex.Current()
        n += 1
        valid &= BRepCheck_Analyzer(s).IsValid()
        volumes.append(solid_volume(s))
        ex.Next()
    return n, bool(valid), float(sum(volumes))


def surface_deviation_mm(path: str | Path, points_mm: np.ndarray, curve_of: np.ndarray) -> float:
    """Largest distance (mm) of ``points_mm (n, 3)`` to their targets in the STEP file
    ``path``: ``curve_of (n,)`` -1 for the surface, else the index of the point's
    boundary curve (the file's free edges, in the order they were written).

    The surface is a height field whose parameters are plan x and y in metres,
    so each projection is seeded at the point's own (x, y) / 1000.
    """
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

    path = Path(path)
    r = STEPControl_Reader()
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
    ad = GeomAdaptor_Surface(surf)
    ext = Extrema_GenLocateExtPS(ad, 1e-12, 1e-12)
    worst = 0.0
    if curve_of.max(initial=-1) >= len(curves):
        raise InspectionError(
            f"{path.name} holds {len(curves)} boundary curves; the manifest has more"
        )
    for i in np.flatnonzero(curve_of == -1):
        p = points_mm[i]
        ext.Perform(gp_Pnt(*map(float, p)), float(p[0] / 1000.0), float(p[1] / 1000.0))
        if not ext.IsDone():
            raise InspectionError(f"projection of vertex {i} on {path.name} failed")
        worst = max(worst, np.sqrt(ext.SquareDistance()))
    for i in np.flatnonzero(curve_of >= 0):
        q = gp_Pnt(*map(float, points_mm[i]))
        ca = curves[int(curve_of[i])]
        # a global search: a local one started from a few samples can settle on
        # the far side of a closed boundary loop
        gx = Extrema_ExtPC(q, ca, 1e-12)
        dd = min(
            q.Distance(ca.Value(ca.FirstParameter())), q.Distance(ca.Value(ca.LastParameter()))
        )
        if gx.IsDone():
            for j in range(1, gx.NbExt() + 1):
                dd = min(dd, float(np.sqrt(gx.SquareDistance(j))))
        worst = max(worst, dd)
    return float(worst)


def overlap_volumes_mm3(path: str | Path, pairs: list[tuple[str, str]]) -> np.ndarray:
    """:meth:`StepFile.overlap_volumes_mm3` of the STEP file ``path``."""
    return StepFile(path).overlap_volumes_mm3(pairs)
