"""A quad mesh read from a Rhino ``.3dm`` file (rhino3dm; I/O only, no geometry).

Every mesh object in the file is read (several are joined; the repair of
:mod:`fabshell.core.hygiene` welds their shared vertices), its vertices in
double precision where the file has them, converted from the model's units
to metres.  Triangles are refused by object and face, as in an OBJ; a file
with no mesh (only polysurfaces, SubDs or surfaces) is refused with what it
holds and what to do in Rhino.  Object names become the groups of
:class:`~fabshell.io.obj.ObjMesh`.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import InputError
from .obj import ObjMesh

# metres per model unit, for the units a plan is drawn in
UNIT_METRES = {
    "Meters": 1.0,
    "Millimeters": 1e-3,
    "Centimeters": 1e-2,
    "Decimeters": 0.1,
    "Kilometers": 1e3,
    "Inches": 0.0254,
    "Feet": 0.3048,
    "Yards": 0.9144,
}
# what Rhino calls the objects a file may hold instead of a mesh
_KINDS = {
    "Brep": "polysurface",
    "Surface": "surface",
    "SubD": "SubD",
    "Extrusion": "extrusion",
    "Curve": "curve",
    "Point": "point",
    "PointSet": "point cloud",
}


def read_3dm_mesh(path: str | os.PathLike) -> ObjMesh:
    """The quad mesh objects of a ``.3dm`` file, vertices in metres; raises
    :class:`InputError` naming the object and face that are not quads, the
    units fabshell cannot convert, or what the file holds when it has no mesh."""
    try:
        import rhino3dm as r3
    except ImportError as exc:
        raise InputError(f"reading {path} needs rhino3dm ({exc}): pip install rhino3dm") from exc
    path = Path(path)
    f = r3.File3dm.Read(str(path))
    if f is None:
        raise InputError(f"{path}: not a Rhino .3dm file that rhino3dm can read")
    units = f.Settings.ModelUnitSystem.name
    if units in ("None", "Unset"):
        scale = 1.0  # a model without units: metres, as fabshell's own files
    elif units in UNIT_METRES:
        scale = UNIT_METRES[units]
    else:
        raise InputError(
            f"{path}: model units {units}; fabshell reads plans in "
            f"{', '.join(UNIT_METRES)} (set the units in Rhino: Properties > Units)"
        )
    verts, faces, groups, names = [], [], [], []
    not_quads: list[str] = []
    others: Counter = Counter()
    for oi, o in enumerate(f.Objects):
        g = o.Geometry
        if not isinstance(g, r3.Mesh):
            kind = g.ObjectType.name
            others[_KINDS.get(kind, kind)] += 1
            continue
        label = o.Attributes.Name or f"object {oi + 1}"
        V = np.array(
            [[p.X, p.Y, p.Z] for p in (g.Vertices.Point3dAt(i) for i in range(len(g.Vertices)))]
        )
        F = np.array([tuple(g.Faces[i]) for i in range(g.Faces.Count)], dtype=np.int64).reshape(
            -1, 4
        )
        tri = np.flatnonzero(F[:, 2] == F[:, 3])
        if tri.size:
            ids = ", ".join(str(i + 1) for i in tri[:8]) + (" ..." if tri.size > 8 else "")
            not_quads.append(f"{label}: faces {ids} ({tri.size} triangles)")
            continue
        faces.append(F + sum(len(v) for v in verts))
        verts.append(V.reshape(-1, 3) * scale)
        groups.append(np.full(len(F), len(names)))
        names.append(label)
    if not_quads:
        raise InputError(
            f"{path}: fabshell needs a quad mesh, but {'; '.join(not_quads)} "
            "(in Rhino: QuadRemesh, or Mesh from a SubD)"
        )
    if not faces:
        held = ", ".join(f"{n} {k}{'s' * (n > 1)}" for k, n in others.items()) or "nothing"
        raise InputError(
            f"{path}: no mesh objects (the file holds {held}); fabshell reads a quad mesh: "
            "in Rhino, QuadRemesh a surface or Mesh from a SubD, and save that"
        )
    return ObjMesh(np.vstack(verts), np.vstack(faces), np.concatenate(groups), tuple(names))
