"""Support rules: which vertices of a user's mesh are the shell's foundations.

A rule is a short string, as on the command line (``--supports RULE``,
repeatable; the supports are the union):

``boundary``
    every boundary vertex.
``corners``
    boundary vertices where the boundary turns by more than 30 degrees
    (a valence-2 vertex always counts).
``boundary-except-corners``
    every boundary vertex but the corners (the rule of case c1-912).
``sides:xmin,ymax,...``
    boundary vertices on the named sides of the mesh's bounding box
    (within 1e-6 of its size): ``xmin``, ``xmax``, ``ymin``, ``ymax``.
``lowest``
    vertices at the lowest z (within 1e-6 of the mesh size): the ground
    line of a mesh that was form-found elsewhere.
``ids:3,17,42``
    the listed vertex ids (0-based, in file order).
``PATH.json``
    vertex ids from a JSON file: a list, ``{"support": [...]}``, or a
    fabshell ``*.tags.json`` sidecar; ``"index_base": 1`` for 1-based ids.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.mesh import QuadMesh
from ..errors import InputError, format_ids
from .obj import read_vertex_ids

RULES = (
    "boundary",
    "corners",
    "boundary-except-corners",
    "sides:...",
    "lowest",
    "ids:...",
    "FILE.json",
)


def corner_mask(mesh: QuadMesh, angle_deg: float = 30.0) -> np.ndarray:
    """``(n,) bool``: boundary vertices where the boundary turns by more than ``angle_deg``."""
    m = np.zeros(mesh.n_vertices, bool)
    v = mesh.vertices
    for loop in mesh.boundary_loops:
        prev = v[np.roll(loop, 1)]
        cur = v[loop]
        nxt = v[np.roll(loop, -1)]
        a = cur - prev
        b = nxt - cur
        cosang = np.einsum("ij,ij->i", a, b) / (
            np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
        )
        turn = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
        m[loop[turn > angle_deg]] = True
    m[mesh.boundary_vertex_mask & (mesh.valence == 2)] = True
    return m


def support_mask(
    mesh: QuadMesh,
    rules: list[str] | tuple[str, ...] | str,
    vertex_map: np.ndarray | None = None,
) -> np.ndarray:
    """``(n,) bool``: the union of the vertices selected by each rule.

    ``vertex_map``: for a mesh repaired after reading (:mod:`fabshell.core.hygiene`),
    the mesh id of each vertex of the file; ids in rules are file ids.
    """
    if isinstance(rules, str):
        rules = [rules]
    if not rules:
        raise InputError(f"no support rule given; use one of: {', '.join(RULES)}")
    out = np.zeros(mesh.n_vertices, bool)
    for rule in rules:
        out |= _one_rule(mesh, rule.strip(), vertex_map)
    if not out.any():
        raise InputError(f"support rule {' + '.join(rules)!r} selects no vertex of the mesh")
    return out


def _one_rule(mesh: QuadMesh, rule: str, vertex_map: np.ndarray | None = None) -> np.ndarray:
    n = mesh.n_vertices
    v = mesh.vertices
    size = max(mesh.span(), 1e-300)
    if rule == "boundary":
        return mesh.boundary_vertex_mask.copy()
    if rule == "corners":
        return corner_mask(mesh)
    if rule == "boundary-except-corners":
        return mesh.boundary_vertex_mask & ~corner_mask(mesh)
    if rule == "lowest":
        return v[:, 2] <= v[:, 2].min() + 1e-6 * size
    if rule.startswith("sides:"):
        names = [s.strip() for s in rule[6:].split(",") if s.strip()]
        allowed = {"xmin": (0, min), "xmax": (0, max), "ymin": (1, min), "ymax": (1, max)}
        m = np.zeros(n, bool)
        for name in names:
            if name not in allowed:
                raise InputError(
                    f"support rule {rule!r}: unknown side {name!r} (allowed: xmin, xmax, ymin, ymax)"
                )
            axis, fn = allowed[name]
            m |= mesh.boundary_vertex_mask & (np.abs(v[:, axis] - fn(v[:, axis])) <= 1e-6 * size)
        if not names:
            raise InputError(f"support rule {rule!r} names no side (e.g. sides:ymin,ymax)")
        return m
    if rule.startswith("ids:"):
        try:
            ids = np.array([int(t) for t in rule[4:].split(",") if t.strip()], np.int64)
        except ValueError as exc:
            raise InputError(f"support rule {rule!r}: ids must be integers") from exc
        return _mask_from_ids(ids, n, rule, vertex_map)
    if rule.lower().endswith(".json"):
        path = Path(rule)
        if not path.is_file():
            raise InputError(f"support file {rule} does not exist")
        return _mask_from_ids(read_vertex_ids(path, "support"), n, rule, vertex_map)
    raise InputError(f"unknown support rule {rule!r}; use one of: {', '.join(RULES)}")


def _mask_from_ids(
    ids: np.ndarray, n: int, source: str, vertex_map: np.ndarray | None = None
) -> np.ndarray:
    n_mesh = n
    if vertex_map is not None:
        n = len(vertex_map)
    bad = ids[(ids < 0) | (ids >= n)]
    if bad.size:
        raise InputError(
            f"{source}: vertex ids {format_ids(bad)} do not exist (the mesh has {n} vertices, ids 0..{n - 1})"
        )
    if vertex_map is not None:
        ids = vertex_map[ids]
    m = np.zeros(n_mesh, bool)
    m[ids[ids >= 0]] = True
    return m
