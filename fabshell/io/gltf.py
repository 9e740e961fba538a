"""``assembly.glb``: the package's elements as a binary glTF 2.0 file, for any
viewer (the report's 3D view, Blender, three.js, Windows' 3D Viewer).

glTF is in metres with +Y up: a point (x, y, z) of the plan (z up) is written
as (x, z, -y).  The scene holds one node per mold (``M01`` ...), each with one
child per element (``E0001`` ..., ``extras.mold``), whose mesh is the element's
six planar faces as 12 triangles with flat normals (24 vertices, float32: 4 µm
at 50 m from the origin; a corner trimmed at a node adds its chamfer and
fans its top and bottom polygons), in its mold's colour (the colours of
``assembly.step`` and the reports; one material per mold).  The triangles
are the element's own (not its mold's placed copy), so the file shows the
shell as built, to the congruence error.

I/O only: the elements' corners and trims are the manifest's; the faces and
their outward order are :func:`fabshell.elements.trims.solid_faces`.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from ..core.colours import cluster_colours
from ..elements.trims import element_trims_m, solid_faces

_FLOAT, _USHORT = 5126, 5123
_ARRAY, _ELEMENTS = 34962, 34963


def element_triangles(points: np.ndarray, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat-shaded triangles of one element, its ``points (m, 3)`` and outward
    ``faces`` (index arrays: :func:`fabshell.elements.trims.solid_faces`):
    ``(positions (v, 3), normals (v, 3), indices (t * 3,))``, each face's corners
    once with its unit outward normal (Newell's: the faces are planar) and fanned
    into triangles from its first corner.  A hexahedron is 24 positions and 12
    triangles."""
    pos, nrm, idx = [], [], []
    for f in faces:
        Q = points[f]
        n = np.cross(Q, np.roll(Q, -1, axis=0)).sum(axis=0)
        base = sum(len(q) for q in pos)
        pos.append(Q)
        nrm.append(np.repeat((n / np.linalg.norm(n))[None], len(f), axis=0))
        idx += [(base, base + i, base + i + 1) for i in range(1, len(f) - 1)]
    return np.vstack(pos), np.vstack(nrm), np.array(idx, np.int64).ravel()


def _y_up(P: np.ndarray) -> np.ndarray:
    """Plan (x, y, z), z up -> glTF (x, z, -y), y up."""
    return np.stack([P[..., 0], P[..., 2], -P[..., 1]], axis=-1)


def write_glb(path: str | Path, manifest: dict) -> int:
    """Write ``assembly.glb`` of a package's ``manifest``; returns its size in bytes."""
    elements = manifest["elements"]
    clusters = manifest["clusters"]
    n_el = len(elements)
    tris = [
        element_triangles(*solid_faces(np.vstack([e["bottom"], e["top"]]), element_trims_m(e)))
        for e in elements
    ]
    # one index list per distinct face layout (every untrimmed element shares one)
    layouts: dict[bytes, int] = {}
    idx_parts, idx_counts, idx_of = [], [], []
    for _, _, idx in tris:
        key = idx.astype(np.uint16).tobytes()
        if key not in layouts:
            layouts[key] = len(idx_parts)
            idx_parts.append(key.ljust((len(key) + 3) // 4 * 4, b"\0"))  # 4-byte aligned
            idx_counts.append(len(idx))
        idx_of.append(layouts[key])
    idx_bytes = b"".join(idx_parts)
    P = [_y_up(p).astype(np.float32) for p, _, _ in tris]
    Nrm = [_y_up(n).astype(np.float32) for _, n, _ in tris]
    pos_bytes = b"".join(p.tobytes() for p in P)
    blob = idx_bytes + pos_bytes + b"".join(n.tobytes() for n in Nrm)
    views = [
        {"buffer": 0, "byteOffset": 0, "byteLength": len(idx_bytes), "target": _ELEMENTS},
        {"buffer": 0, "byteOffset": len(idx_bytes), "byteLength": len(pos_bytes), "target": _ARRAY},
        {
            "buffer": 0,
            "byteOffset": len(idx_bytes) + len(pos_bytes),
            "byteLength": len(pos_bytes),
            "target": _ARRAY,
        },
    ]
    accessors = []
    offset = 0
    for part, count in zip(idx_parts, idx_counts, strict=True):
        accessors.append(
            {
                "bufferView": 0,
                "byteOffset": offset,
                "componentType": _USHORT,
                "count": count,
                "type": "SCALAR",
            }
        )
        offset += len(part)
    first = len(accessors)
    meshes, nodes = [], []
    mold_index = {c["id"]: i for i, c in enumerate(clusters)}
    offset = 0
    for i, e in enumerate(elements):
        accessors.append(
            {
                "bufferView": 1,
                "byteOffset": offset,
                "componentType": _FLOAT,
                "count": len(P[i]),
                "type": "VEC3",
                "min": P[i].min(axis=0).tolist(),
                "max": P[i].max(axis=0).tolist(),
            }
        )
        accessors.append(
            {
                "bufferView": 2,
                "byteOffset": offset,
                "componentType": _FLOAT,
                "count": len(P[i]),
                "type": "VEC3",
            }
        )
        offset += P[i].nbytes
        meshes.append(
            {
                "name": e["id"],
                "primitives": [
                    {
                        "attributes": {"POSITION": first + 2 * i, "NORMAL": first + 1 + 2 * i},
                        "indices": idx_of[i],
                        "material": mold_index[e["cluster"]],
                    }
                ],
            }
        )
        nodes.append({"name": e["id"], "mesh": i, "extras": {"mold": e["cluster"]}})
    members: dict[str, list[int]] = {c["id"]: [] for c in clusters}
    for i, e in enumerate(elements):
        members[e["cluster"]].append(i)
    mold_nodes = []
    for c in clusters:
        mold_nodes.append(len(nodes))
        nodes.append(
            {
                "name": c["id"],
                "children": members[c["id"]],
                "extras": {"count": len(members[c["id"]])},
            }
        )
    root = len(nodes)
    nodes.append({"name": f"fabshell {manifest['case']}", "children": mold_nodes})
    materials = [
        {
            "name": c["id"],
            "pbrMetallicRoughness": {
                "baseColorFactor": [*map(float, rgb), 1.0],
                "metallicFactor": 0.0,
                "roughnessFactor": 0.8,
            },
        }
        for c, rgb in zip(clusters, cluster_colours(len(clusters)), strict=True)
    ]
    doc = {
        "asset": {"version": "2.0", "generator": "fabshell"},
        "scene": 0,
        "scenes": [{"name": manifest["case"], "nodes": [root]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
        "extras": {"N": n_el, "k": len(clusters), "units": "m", "up": "+Y (plan z)"},
    }
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text = text.ljust((len(text) + 3) // 4 * 4, b" ")
    blob = blob.ljust((len(blob) + 3) // 4 * 4, b"\0")
    total = 12 + 8 + len(text) + 8 + len(blob)
    data = (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<I4s", len(text), b"JSON")
        + text
        + struct.pack("<I4s", len(blob), b"BIN\0")
        + blob
    )
    Path(path).write_bytes(data)
    return len(data)
