"""``assembly.glb``: the package's elements as a binary glTF 2.0 file, for any
viewer (the report's 3D view, Blender, three.js, Windows' 3D Viewer).

glTF is in metres with +Y up: a point (x, y, z) of the plan (z up) is written
as (x, z, -y).  The scene holds one node per mold (``M01`` ...), each with one
child per element (``E0001`` ..., ``extras.mold``), whose mesh is the element's
six planar faces as 12 triangles with flat normals (24 vertices, float32: 4 µm
at 50 m from the origin), in its mold's colour (the colours of
``assembly.step`` and the reports; one material per mold).  The triangles
are the element's own (not its mold's placed copy), so the file shows the
shell as built, to the congruence error.

I/O only: the elements' corners are the manifest's; the faces and their
outward order are :data:`fabshell.elements.metrics.HEXA_FACES`.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from ..core.colours import cluster_colours
from ..elements.metrics import HEXA_FACES

_FLOAT, _USHORT = 5126, 5123
_ARRAY, _ELEMENTS = 34962, 34963
# each face's quad (a, b, c, d) as triangles (a, b, c), (a, c, d)
_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])


def element_triangles(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat-shaded triangles of hexahedra ``V (N, 8, 3)``: ``(positions (N, 24, 3),
    normals (N, 24, 3), indices (36,))``, the indices into each element's 24
    vertices (the same for every element), the normals each face's unit
    outward normal (Newell's: the faces are planar)."""
    Q = V[:, HEXA_FACES]  # (N, 6, 4, 3)
    n = np.cross(Q[:, :, 2] - Q[:, :, 0], Q[:, :, 3] - Q[:, :, 1])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    positions = Q.reshape(len(V), 24, 3)
    normals = np.repeat(n, 4, axis=1)
    indices = (np.arange(6)[:, None, None] * 4 + _TRIANGLES[None]).ravel()
    return positions, normals, indices


def _y_up(P: np.ndarray) -> np.ndarray:
    """Plan (x, y, z), z up -> glTF (x, z, -y), y up."""
    return np.stack([P[..., 0], P[..., 2], -P[..., 1]], axis=-1)


def write_glb(path: str | Path, manifest: dict) -> int:
    """Write ``assembly.glb`` of a package's ``manifest``; returns its size in bytes."""
    elements = manifest["elements"]
    clusters = manifest["clusters"]
    V = np.array([np.vstack([e["bottom"], e["top"]]) for e in elements], float)
    P, Nrm, idx = element_triangles(V)
    P = _y_up(P).astype(np.float32)
    Nrm = _y_up(Nrm).astype(np.float32)
    n_el = len(elements)
    idx_bytes = idx.astype(np.uint16).tobytes()
    idx_len = (len(idx_bytes) + 3) // 4 * 4
    blob = idx_bytes.ljust(idx_len, b"\0") + P.tobytes() + Nrm.tobytes()
    stride = 24 * 12  # one element's positions (or normals), bytes
    views = [
        {"buffer": 0, "byteOffset": 0, "byteLength": len(idx_bytes), "target": _ELEMENTS},
        {"buffer": 0, "byteOffset": idx_len, "byteLength": P.nbytes, "target": _ARRAY},
        {"buffer": 0, "byteOffset": idx_len + P.nbytes, "byteLength": Nrm.nbytes, "target": _ARRAY},
    ]
    accessors = [{"bufferView": 0, "componentType": _USHORT, "count": len(idx), "type": "SCALAR"}]
    lo, hi = P.min(axis=1), P.max(axis=1)
    meshes, nodes = [], []
    mold_index = {c["id"]: i for i, c in enumerate(clusters)}
    for i, e in enumerate(elements):
        accessors.append(
            {
                "bufferView": 1,
                "byteOffset": i * stride,
                "componentType": _FLOAT,
                "count": 24,
                "type": "VEC3",
                "min": lo[i].tolist(),
                "max": hi[i].tolist(),
            }
        )
        accessors.append(
            {
                "bufferView": 2,
                "byteOffset": i * stride,
                "componentType": _FLOAT,
                "count": 24,
                "type": "VEC3",
            }
        )
        meshes.append(
            {
                "name": e["id"],
                "primitives": [
                    {
                        "attributes": {"POSITION": 1 + 2 * i, "NORMAL": 2 + 2 * i},
                        "indices": 0,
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
