"""Writing stage results to a folder (I/O only; the geometry is computed elsewhere)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.mesh import QuadMesh
from .obj import tags_path, write_obj, write_tags


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path: str | Path, doc: dict) -> None:
    Path(path).write_text(json.dumps(_jsonable(doc), indent=1) + "\n", encoding="utf-8")


def write_mesh(
    path: str | Path, mesh: QuadMesh, header: str = "", groups=None, group_names=None
) -> None:
    """OBJ plus its ``.tags.json`` sidecar."""
    write_obj(path, mesh.vertices, mesh.faces, groups, group_names, header)
    write_tags(tags_path(path), mesh.tags)


def write_formfind(folder: str | Path, stage) -> None:
    """``relaxed.obj``, ``planar.obj`` (each with tags sidecar) and ``formfind.json``."""
    folder = Path(folder)
    summary = stage.summary()
    head = f"fabshell {stage.shell.name}: "
    write_mesh(
        folder / "relaxed.obj", stage.relaxed.mesh, head + "relaxed (form-found) mesh, metres"
    )
    write_mesh(folder / "planar.obj", stage.planar.mesh, head + "planarized mesh, metres")
    write_json(folder / "formfind.json", summary)
