"""The package as a Rhino file, ``assembly.3dm`` (rhino3dm, OpenNURBS), in millimetres.

What it holds, one layer each (sublayers ``parent::child``):

* ``elements::Mxx``: every element as a closed polysurface (six planar faces)
  named ``E0001`` ..., on its mold's layer, in the mold's colour (the colours
  of ``assembly.step`` and the reports); user text ``mold``, ``flipped``;
* ``molds::Mxx``: each mold's master solid in its own frame (as in
  ``molds/Mxx.step``: bottom on XY, centroid at the origin), laid out in a row
  beside the shell (user text ``offset_mm``: where its frame's origin is
  placed), with ``count`` and ``members``;
* ``design surface``: the design surface as a NURBS surface (the height field's
  B-spline: poles at the Greville abscissae, so x = u and y = v, as in
  ``surface.step``, untrimmed) and its boundary curves;
* ``supports`` and ``free edges``: the bottom edge of every element side on a
  support or on a free edge, named ``E0001:2`` (element and side);
* ``contacts``: every contact as the closed outline of element a's side face,
  named ``E0001:3|E0039:3``, with the measured joint as user text (smallest and
  largest gap in mm, bearing fraction);
* ``labels``: a text dot with the element id at each element's top centre.

rhino3dm builds a polysurface from a mesh (:func:`brep_of_hexahedron`) but
leaves each edge's tolerance unset, which OpenNURBS' validity check refuses;
rhino3dm has no setter for it, so the edge tolerances are set to 0 (the
edges are exact lines shared by planar faces) in the encoded object, and
every polysurface is checked valid and closed before it is written.
"""

from __future__ import annotations

import base64
import struct
from pathlib import Path

import numpy as np

from ..core.colours import cluster_colours
from ..elements.trims import element_trims_m, mold_trims_m, solid_faces
from ..errors import ExportError

MM = 1000.0
# OpenNURBS' ON_UNSET_VALUE, as rhino3dm writes it into an unset edge tolerance
_UNSET = struct.pack("<d", -1.23432101234321e308)
_ZERO = struct.pack("<d", 0.0)


def _rhino():
    try:
        import rhino3dm
    except ImportError as exc:  # a dependency; a broken install says so
        raise ExportError(f"rhino3dm is not installed ({exc}): pip install rhino3dm") from exc
    return rhino3dm


def _quads(face: np.ndarray) -> list[np.ndarray]:
    """A convex polygon's corner indices fanned into quads from its first corner, and a
    triangle where one is left (a mesh face has 3 or 4 corners)."""
    out, i = [], 1
    while i + 2 < len(face):
        out.append(face[[0, i, i + 1, i + 2]])
        i += 2
    if i + 1 < len(face):
        out.append(face[[0, i, i + 1]])
    return out


def brep_of_hexahedron(V_mm: np.ndarray, name: str = "", trims_mm=None):
    """A closed, valid rhino3dm ``Brep`` of the element ``V_mm (8, 3)`` (bottom 0-3
    counter-clockwise about the outward normal, top 4-7 above them), mm, with its
    corner trims ``trims_mm (4,)`` (:mod:`fabshell.elements.trims`; a trimmed
    element's top and bottom polygons are each two or three coplanar faces).

    Raises :class:`ExportError` naming the element if OpenNURBS finds it invalid
    or open."""
    r3 = _rhino()
    points, faces = solid_faces(np.asarray(V_mm, float), trims_mm)
    quads = [q for f in faces for q in _quads(np.asarray(f))]
    m = r3.Mesh()
    m.Vertices.UseDoublePrecisionVertices = True
    for p in points:
        # AddPoint3d keeps doubles (Add rounds to single precision: 1e-4 mm at 6 m)
        m.Vertices.AddPoint3d(float(p[0]), float(p[1]), float(p[2]))
    for f in quads:
        m.Faces.AddFace(*map(int, f))
    b = r3.Brep.CreateFromMesh(m, False)
    if b is None:
        raise ExportError(f"element {name}: rhino3dm cannot make a polysurface of it")
    enc = b.Encode()
    data = base64.b64decode(enc["data"])
    if data.count(_UNSET) == len(b.Edges):
        enc = dict(enc, data=base64.b64encode(data.replace(_UNSET, _ZERO)).decode("ascii"))
        b = r3.CommonObject.Decode(enc)
    ok, log = b.IsValidWithLog
    if not ok or not b.IsSolid or len(b.Faces) != len(quads):
        raise ExportError(
            f"element {name}: the Rhino polysurface is not a valid closed solid "
            f"({len(b.Faces)} faces; {log.strip() or 'not closed'})"
        )
    return b


def _mm(trims_m):
    return None if trims_m is None else trims_m * MM


def _nurbs_surface(ds: dict):
    """The design surface (manifest ``design_surface``) as a rhino3dm NurbsSurface, mm."""
    from ..shape.surface import DEGREE, greville

    r3 = _rhino()
    tx, ty = np.asarray(ds["knots_x"], float), np.asarray(ds["knots_y"], float)
    coef = np.asarray(ds["coefficients"], float)
    nx, ny = coef.shape
    gx, gy = greville(tx), greville(ty)
    s = r3.NurbsSurface.Create(3, False, DEGREE + 1, DEGREE + 1, nx, ny)
    for i in range(nx):
        for j in range(ny):
            s.Points[i, j] = r3.Point4d(gx[i] * MM, gy[j] * MM, coef[i, j] * MM, 1.0)
    # OpenNURBS keeps order + count - 2 knots: the clamped vector without its two ends
    for i, t in enumerate(tx[1:-1]):
        s.KnotsU[i] = float(t * MM)
    for j, t in enumerate(ty[1:-1]):
        s.KnotsV[j] = float(t * MM)
    if not s.IsValid:
        raise ExportError("the design surface is not a valid NURBS surface in rhino3dm")
    return s


def _nurbs_curve(c: dict):
    """A boundary curve (manifest ``design_surface.boundary_curves``) as a NurbsCurve, mm."""
    r3 = _rhino()
    t = np.asarray(c["knots"], float)
    P = np.asarray(c["poles"], float) * MM
    k = int(c["degree"])
    n = len(t) - k - 1
    crv = r3.NurbsCurve.Create(False, k, [r3.Point3d(*map(float, p)) for p in P[:n]])
    for i, v in enumerate(t[1:-1]):
        crv.Knots[i] = float(v * MM)
    return crv


def write_3dm(path: str | Path, manifest: dict, progress=None) -> int:
    """Write ``assembly.3dm`` of a package's ``manifest`` to ``path``; returns its size
    in bytes.  Raises :class:`ExportError` if an object is not valid or the file
    cannot be written."""
    from ..core.progress import call

    r3 = _rhino()
    path = Path(path)
    f = r3.File3dm()
    f.Settings.ModelUnitSystem = r3.UnitSystem.Millimeters
    f.Settings.ModelAbsoluteTolerance = 0.01
    clusters = manifest["clusters"]
    colours = [
        tuple(int(round(255 * c)) for c in rgb) + (255,) for rgb in cluster_colours(len(clusters))
    ]

    def layer(name: str, colour=(0, 0, 0, 255), parent=None) -> int:
        L = r3.Layer()
        L.Name = name
        L.Color = colour
        if parent is not None:
            L.ParentLayerId = f.Layers[parent].Id
        return f.Layers.Add(L)

    def attributes(name: str, layer_index: int, **text):
        a = r3.ObjectAttributes()
        a.Name = name
        a.LayerIndex = layer_index
        for key, value in text.items():
            a.SetUserString(key, str(value))
        return a

    el_root, mold_root = layer("elements"), layer("molds")
    el_layer = {c["id"]: layer(c["id"], colours[i], el_root) for i, c in enumerate(clusters)}
    mold_layer = {c["id"]: layer(c["id"], colours[i], mold_root) for i, c in enumerate(clusters)}
    surf_layer = layer("design surface", (160, 160, 160, 255))
    side_layer = {
        "supported": layer("supports", (200, 30, 30, 255)),
        "free": layer("free edges", (30, 90, 200, 255)),
    }
    contact_layer = layer("contacts", (40, 160, 60, 255))
    label_layer = layer("labels", (0, 0, 0, 255))

    elements = manifest["elements"]
    call(progress, f"writing assembly.3dm: {len(elements)} elements")
    V = np.array([np.vstack([e["bottom"], e["top"]]) for e in elements]) * MM  # (N, 8, 3)
    index = {e["id"]: i for i, e in enumerate(elements)}
    for e, Ve in zip(elements, V, strict=True):
        f.Objects.AddBrep(
            brep_of_hexahedron(Ve, e["id"], _mm(element_trims_m(e))),
            attributes(
                e["id"], el_layer[e["cluster"]], mold=e["cluster"], flipped=e.get("flipped", False)
            ),
        )
        top = Ve[4:].mean(axis=0)
        f.Objects.AddTextDot(
            e["id"], r3.Point3d(*map(float, top)), attributes(e["id"], label_layer)
        )
        for j, kind in enumerate(e.get("sides", [])):
            if kind in side_layer:
                p, q = Ve[j], Ve[(j + 1) % 4]
                f.Objects.AddLine(
                    r3.Point3d(*map(float, p)),
                    r3.Point3d(*map(float, q)),
                    attributes(f"{e['id']}:{j}", side_layer[kind], side=kind),
                )

    # the masters in a row below the shell in plan, a mold's width apart
    lo = V[..., :2].reshape(-1, 2).min(axis=0)
    masters = [np.asarray(c["mold_vertices"], float) * MM for c in clusters]
    width = max(float(np.ptp(M[:, 0])) for M in masters)
    depth = max(float(np.ptp(M[:, 1])) for M in masters)
    for i, (c, M) in enumerate(zip(clusters, masters, strict=True)):
        offset = np.array([lo[0] + (i + 0.5) * 1.25 * width, lo[1] - 1.0 * depth, 0.0])
        f.Objects.AddBrep(
            brep_of_hexahedron(M + offset, c["id"], _mm(mold_trims_m(c))),
            attributes(
                c["id"],
                mold_layer[c["id"]],
                count=c["count"],
                members=" ".join(c["members"]),
                offset_mm=" ".join(f"{v:.3f}" for v in offset),
            ),
        )

    ds = manifest["design_surface"]
    f.Objects.AddSurface(_nurbs_surface(ds), attributes("design surface", surf_layer))
    for i, c in enumerate(ds["boundary_curves"]):
        f.Objects.AddCurve(
            _nurbs_curve(c),
            attributes(f"boundary {i + 1}", surf_layer, supported=bool(c["supported"])),
        )

    from ..elements.joints import side_faces

    S_all = side_faces(V)  # (N, 4, 4, 3)
    for pc in (manifest.get("joints") or {}).get("per_contact", []):
        S = S_all[index[pc["a"]], int(pc["side_a"])]
        pts = [r3.Point3d(*map(float, p)) for p in np.vstack([S, S[:1]])]
        text = {
            k: f"{pc[k]:.4f}"
            for k in ("gap_min_mm", "gap_max_mm", "bearing")
            if pc.get(k) is not None
        }
        f.Objects.AddPolyline(
            r3.Polyline(pts),
            attributes(f"{pc['a']}:{pc['side_a']}|{pc['b']}:{pc['side_b']}", contact_layer, **text),
        )
    if not f.Write(str(path), 8):
        raise ExportError(f"cannot write {path}")
    return path.stat().st_size


def read_3dm_solids(path: str | Path) -> tuple[str, list[dict]]:
    """The polysurfaces on the ``elements`` layers of ``assembly.3dm``: ``(model unit
    system name, [{"name", "layer" (full path), "valid", "closed", "vertices_mm"
    (v, 3)}])``.  Raises :class:`ExportError` if the file cannot be read."""
    r3 = _rhino()
    if not Path(path).is_file():
        raise ExportError(f"{path} does not exist")
    f = r3.File3dm.Read(str(path))
    if f is None:
        raise ExportError(f"rhino3dm cannot read {path}")
    out = []
    for o in f.Objects:
        g = o.Geometry
        layer = f.Layers[o.Attributes.LayerIndex].FullPath
        if not isinstance(g, r3.Brep) or not layer.startswith("elements::"):
            continue
        P = np.array([[v.Location.X, v.Location.Y, v.Location.Z] for v in g.Vertices])
        out.append(
            {
                "name": o.Attributes.Name,
                "layer": layer,
                "valid": bool(g.IsValid),
                "closed": bool(g.IsSolid),
                "vertices_mm": P.reshape(-1, 3),
            }
        )
    return f.Settings.ModelUnitSystem.name, out
