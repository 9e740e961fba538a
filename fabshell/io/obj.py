"""Wavefront OBJ read and write for quad meshes (I/O only, no geometry).

Reads what Rhino, Blender and COMPAS write: ``v x y z [w]`` (optionally with
vertex colours after), ``f`` records with 1-based or negative (relative)
indices in the ``v``, ``v/vt``, ``v//vn`` and ``v/vt/vn`` forms, ``g``/``o``
groups, comments, line continuations, and records we do not need (``vt``,
``vn``, ``usemtl``, ``mtllib``, ``s``, ``l``, ...), which are ignored.
Triangles and n-gons are rejected by face number.

Vertex tags (support / boundary / interior) have no place in OBJ; fabshell
writes them in a sidecar ``<name>.tags.json`` next to the OBJ (see
:func:`write_tags`).

``read_obj`` is ~100 lines: one pass over the file's lines, one branch per
statement, each failure naming its line.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError, format_ids


@dataclass(frozen=True)
class ObjMesh:
    """What an OBJ file holds that fabshell uses.

    ``vertices`` ``(n, 3) float``; ``faces`` ``(f, 4) int`` (0-based);
    ``face_groups`` ``(f,)`` index into ``group_names`` (the ``g``/``o`` name in
    force when the face was read; ``""`` when none).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_groups: np.ndarray
    group_names: tuple[str, ...]


def read_obj(path: str | os.PathLike) -> ObjMesh:
    """Read a quad mesh from an OBJ file; raise :class:`InputError` naming line and face."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read mesh file {path}: {exc.strerror or exc}") from exc
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    face_groups: list[int] = []
    group_names: list[str] = [""]
    group_of: dict[str, int] = {"": 0}
    current = 0
    not_quads: list[tuple[int, int, int]] = []  # (face number 1-based, line, count)
    lines = text.splitlines()
    i = 0
    lineno = 0
    while i < len(lines):
        raw = lines[i]
        lineno = i + 1
        i += 1
        while raw.endswith("\\") and i < len(lines):  # continuation
            raw = raw[:-1] + " " + lines[i]
            i += 1
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        tag = parts[0]
        if tag == "v":
            if len(parts) < 4:
                raise InputError(f"{path}, line {lineno}: vertex needs x y z, got {line!r}")
            try:
                xyz = [float(parts[1]), float(parts[2]), float(parts[3])]
            except ValueError as exc:
                raise InputError(
                    f"{path}, line {lineno}: vertex coordinates are not numbers: {line!r}"
                ) from exc
            if len(parts) == 5:  # homogeneous w
                try:
                    w = float(parts[4])
                except ValueError as exc:
                    raise InputError(f"{path}, line {lineno}: bad w in {line!r}") from exc
                if w == 0.0:
                    raise InputError(f"{path}, line {lineno}: vertex weight w is 0")
                xyz = [c / w for c in xyz]
            verts.append(xyz)
        elif tag == "f":
            idx = []
            for tok in parts[1:]:
                head = tok.split("/", 1)[0]
                try:
                    k = int(head)
                except ValueError as exc:
                    raise InputError(f"{path}, line {lineno}: bad face index {tok!r}") from exc
                if k > 0:
                    k -= 1
                elif k < 0:
                    k = len(verts) + k
                else:
                    raise InputError(
                        f"{path}, line {lineno}: face index 0 is not valid in OBJ (1-based)"
                    )
                if not 0 <= k < len(verts):
                    raise InputError(
                        f"{path}, line {lineno}: face {len(faces) + len(not_quads) + 1} refers to vertex "
                        f"{tok!r}, which is not defined before it"
                    )
                idx.append(k)
            fnum = len(faces) + len(not_quads) + 1
            if len(idx) != 4:
                not_quads.append((fnum, lineno, len(idx)))
                continue
            faces.append(idx)
            face_groups.append(current)
        elif tag in ("g", "o"):
            name = " ".join(parts[1:]) if len(parts) > 1 else ""
            if name not in group_of:
                group_of[name] = len(group_names)
                group_names.append(name)
            current = group_of[name]
        # vt, vn, vp, usemtl, mtllib, s, l, p, cstype ...: not needed
    if not_quads:
        desc = ", ".join(f"face {n} (line {ln}, {c} vertices)" for n, ln, c in not_quads[:8])
        more = f" and {len(not_quads) - 8} more" if len(not_quads) > 8 else ""
        raise InputError(
            f"{path}: fabshell needs a quad mesh, but {desc}{more} "
            f"{'is not a quad' if len(not_quads) == 1 else 'are not quads'}"
        )
    if not faces:
        raise InputError(f"{path}: no faces found")
    return ObjMesh(
        np.asarray(verts, dtype=np.float64).reshape(-1, 3),
        np.asarray(faces, dtype=np.int64),
        np.asarray(face_groups, dtype=np.int64),
        tuple(group_names),
    )


def write_obj(
    path: str | os.PathLike,
    vertices: np.ndarray,
    faces: np.ndarray,
    groups: np.ndarray | None = None,
    group_names: list[str] | None = None,
    header: str = "",
) -> None:
    """Write a quad mesh (1-based indices; faces grouped by ``groups`` when given).

    ``groups``: ``(f,) int`` index into ``group_names`` (default ``g{index}``).
    Coordinates are written with 17 significant digits so they read back exactly.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    out = []
    for line in header.splitlines():
        out.append(f"# {line}")
    out.extend(f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in vertices)
    f1 = faces + 1
    if groups is None:
        out.extend("f " + " ".join(str(i) for i in row) for row in f1)
    else:
        groups = np.asarray(groups)
        for gid in np.unique(groups):
            name = group_names[gid] if group_names is not None else f"g{gid}"
            out.append(f"g {name}")
            out.extend("f " + " ".join(str(i) for i in row) for row in f1[groups == gid])
    Path(path).write_text("\n".join(out) + "\n", encoding="utf-8")


def tags_path(obj_path: str | os.PathLike) -> Path:
    """The sidecar path of an OBJ: ``planar.obj`` -> ``planar.tags.json``."""
    p = Path(obj_path)
    return p.with_name(p.stem + ".tags.json")


def write_tags(path: str | os.PathLike, tags: np.ndarray) -> None:
    """Write vertex tags as ``{"support": [ids], "boundary": [ids], "interior": [ids]}``.

    Ids are 0-based vertex numbers in file order (vertex ``i`` is the
    ``i + 1``-th ``v`` line of the OBJ).
    """
    from ..core.mesh import VertexTag

    tags = np.asarray(tags)
    doc = {
        "schema": "fabshell.tags/1",
        "index_base": 0,
        **{t.name.lower(): np.flatnonzero(tags == t).tolist() for t in VertexTag},
    }
    Path(path).write_text(json.dumps(doc) + "\n", encoding="utf-8")


def read_vertex_ids(path: str | os.PathLike, key: str = "support") -> np.ndarray:
    """Read vertex ids from JSON: a list, ``{key: [...]}``, or a fabshell tags sidecar.

    ``{"index_base": 1, ...}`` marks 1-based ids (as OBJ counts vertices).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    base = 0
    if isinstance(doc, dict):
        base = doc.get("index_base", 0)
        if base not in (0, 1):
            raise InputError(f"{path}: index_base must be 0 or 1, got {base!r}")
        if key not in doc:
            raise InputError(f"{path}: no {key!r} list in the file (keys: {sorted(doc)})")
        ids = doc[key]
    else:
        ids = doc
    if not isinstance(ids, list) or not all(
        isinstance(i, int) and not isinstance(i, bool) for i in ids
    ):
        raise InputError(f"{path}: {key!r} must be a list of integer vertex ids")
    arr = np.asarray(ids, dtype=np.int64) - base
    bad = arr[arr < 0]
    if bad.size:
        raise InputError(f"{path}: negative vertex ids {format_ids(bad + base)}")
    return arr
