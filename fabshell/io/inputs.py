"""Where a shell comes from: a built-in case, or a user's OBJ with a support rule.

Reading files is I/O (:mod:`fabshell.io.obj`); this module turns what was
read into a validated :class:`~fabshell.core.mesh.QuadMesh` with tags.

``_shell_from_arrays`` is ~105 lines: the steps from arrays to a shell share
their intermediate arrays and each names its failure (repairs, plan or
form-found, orientation, supports, released corners, subdivision).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.mesh import QuadMesh, orient_plan, tags_from_supports
from ..errors import InputError
from ..shape.formcheck import support_layout
from ..shape.subdivision import subdivide
from .cases import get_case
from .obj import read_obj, read_vertex_ids, tags_path
from .supports import support_mask


@dataclass(frozen=True)
class ShellInput:
    """A plan (or form-found mesh) ready for the pipeline.

    ``name``: case name or file stem.  ``rise_m``: the case's rise (None
    for a user's mesh unless given).  ``source``: a dict for the manifest.
    ``mesh`` is ``subdivide(base, levels)``; form finding climbs the levels.
    ``below_ground_allowed``: the input itself asks for vertices below the
    ground (a built-in case that reproduces the paper's supports).
    """

    mesh: QuadMesh
    name: str
    rise_m: float | None
    source: dict
    base: QuadMesh | None = None
    levels: int = 0
    below_ground_allowed: bool = False


def load_case(name: str, level: int = 0) -> ShellInput:
    """A built-in case, subdivided ``level`` more times."""
    case = get_case(name)
    if level < 0:
        raise InputError(f"--level must be >= 0, got {level}")
    mesh = case.plan(level)
    if level == 0:
        label = name
    elif case.family == "c2":
        label = f"c2-{mesh.n_faces}"
    else:
        label = f"{name}-L{level}"
    return ShellInput(
        mesh,
        label,
        case.rise_m,
        {"case": name, "level": level},
        case.build_base(),
        case.level + level,
        case.below_ground,
    )


#: the rise of a plan given without one: this fraction of its shorter extent in plan
DEFAULT_RISE_FRACTION = 0.2


#: ``release_corners = "auto"``: the edges tried, in order ...
AUTO_RELEASE_EDGES = (2, 1)
#: ... until this share of the supports is kept
AUTO_RELEASE_KEEP = 0.4


def default_rise_m(mesh: QuadMesh) -> float:
    """The rise given to a plan without ``--rise``: :data:`DEFAULT_RISE_FRACTION` x the
    shorter side of its bounding box in plan (a 10 x 10 m square rises 2 m)."""
    ext = np.ptp(mesh.vertices[:, :2], axis=0)
    return float(DEFAULT_RISE_FRACTION * np.min(ext))


def load_mesh_file(
    path: str | Path,
    supports: list[str] | None,
    level: int = 0,
    formfound: bool = False,
    release_corners: int | str = 0,
) -> ShellInput:
    """A user's quad mesh from an OBJ or a Rhino ``.3dm`` file (:mod:`fabshell.io.mesh3dm`).

    ``supports``: support rules (:mod:`fabshell.io.supports`); when None, a
    ``<name>.tags.json`` sidecar next to the file is used if there is one.
    The mesh is repaired first (:mod:`fabshell.core.hygiene`: vertices closer than
    1e-6 x its size welded, faces wound against their neighbours turned
    round; ``source["repairs"]`` says what changed); support ids are the
    file's.  A plan (``formfound`` False) must be flat (one z); its faces are
    turned counter-clockwise seen from +z, and it is moved to z = 0 (the
    support plane).  A form-found mesh keeps its geometry; its faces must be
    counter-clockwise seen from above (outward normals up), else they are
    all reversed.  ``release_corners`` > 0: the supports at corners where
    planar quads would be forced onto the ground, and those within that many
    boundary edges of them, become free (:func:`fabshell.shape.formcheck.release_corners`);
    ``"auto"``: :data:`AUTO_RELEASE_EDGES`, the first that keeps at least
    :data:`AUTO_RELEASE_KEEP` of the supports.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"mesh file {path} does not exist")
    if path.suffix.lower() == ".3dm":
        from .mesh3dm import read_3dm_mesh

        obj = read_3dm_mesh(path)
    else:
        obj = read_obj(path)
    sidecar = None
    if not supports and tags_path(path).is_file():
        sidecar = tags_path(path)
    elif not supports:
        raise InputError(
            f"{path}: no supports given; use --supports boundary, --supports FILE.json, "
            "or another rule (see fabshell formfind --help)"
        )
    return _shell_from_arrays(
        obj.vertices.copy(),
        obj.faces,
        supports,
        level,
        formfound,
        release_corners,
        name=path.stem,
        where=str(path),
        sidecar=sidecar,
    )


def load_mesh_arrays(
    vertices: np.ndarray,
    faces: np.ndarray,
    supports: list[str] | str,
    level: int = 0,
    formfound: bool = False,
    release_corners: int | str = 0,
    name: str = "mesh",
) -> ShellInput:
    """A user's quad mesh from arrays: ``vertices (n, 3)`` metres (or ``(n, 2)``, a
    plan), ``faces (f, 4)`` 0-based vertex indices; otherwise as
    :func:`load_mesh_file` (``supports`` required; ids in rules index ``vertices``)."""
    v = np.asarray(vertices, float)
    if v.ndim == 2 and v.shape[1] == 2:
        v = np.column_stack([v, np.zeros(len(v))])
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"vertices must be an (n, 3) or (n, 2) array, got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 4 or not np.issubdtype(f.dtype, np.integer):
        raise InputError(
            f"faces must be an (f, 4) array of vertex indices, got {f.dtype} {f.shape}"
        )
    if not supports:
        raise InputError("no supports given; e.g. supports=['boundary']")
    if isinstance(supports, str):
        supports = [supports]
    return _shell_from_arrays(
        v.copy(), f.astype(np.int64), supports, level, formfound, release_corners, name, name
    )


def _shell_from_arrays(
    v: np.ndarray,
    faces: np.ndarray,
    supports: list[str] | None,
    level: int,
    formfound: bool,
    release_corners: int | str,
    name: str,
    where: str,
    sidecar: Path | None = None,
) -> ShellInput:
    """:func:`load_mesh_file` and :func:`load_mesh_arrays` after reading: repair,
    check, tag and subdivide.  ``where`` names the input in messages; ``sidecar``:
    a tags file whose support ids stand in for ``supports``."""
    from ..core.hygiene import repair
    from ..shape.formcheck import release_corners as release

    if level < 0:
        raise InputError(f"--level must be >= 0, got {level}")
    if release_corners != "auto" and (
        isinstance(release_corners, bool)
        or not isinstance(release_corners, int)
        or release_corners < 0
    ):
        raise InputError(
            f"--release-corners must be a number of edges >= 0 or auto, got {release_corners!r}"
        )
    bad = np.flatnonzero(~np.all(np.isfinite(v), axis=1))
    if bad.size:
        from ..errors import format_ids

        raise InputError(f"{where}: vertices {format_ids(bad)} have NaN or infinite coordinates")
    size = float(np.max(np.ptp(v, axis=0))) if len(v) else 0.0
    v, faces, repairs = repair(v, faces, 1e-6 * max(size, 1e-300))
    z_offset = 0.0
    if not formfound:
        zr = float(np.ptp(v[:, 2])) if len(v) else 0.0
        if zr > 1e-9 * max(size, 1.0):
            raise InputError(
                f"{where}: the mesh is not a plan (z varies by {zr:.4g} m); give a flat plan, "
                "or use --formfound for a mesh that was form-found elsewhere"
            )
        z_offset = float(v[0, 2]) if len(v) else 0.0
        v[:, 2] = 0.0
        # orientation is checked on the validated topology
        mesh = QuadMesh(v, faces)
        faces = orient_plan(v, faces)
    else:
        mesh = QuadMesh(v, faces)
        # outward normals up: total vector area has positive z
        p = mesh.face_points()
        area_z = float(np.sum(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])[:, 2]))
        if area_z < 0:
            faces = faces[:, ::-1].copy()
    mesh = QuadMesh(v, faces)
    if supports:
        mask = support_mask(mesh, supports, repairs.vertex_map)
        rule = list(supports)
    else:
        ids = read_vertex_ids(sidecar, "support")
        if ids.size and ids.max() >= len(repairs.vertex_map):
            raise InputError(
                f"{sidecar}: support ids exceed the file's {len(repairs.vertex_map)} vertices"
            )
        mask = np.zeros(mesh.n_vertices, bool)
        ids = repairs.vertex_map[ids]
        mask[ids[ids >= 0]] = True
        rule = [str(sidecar)]
    base = mesh.with_tags(tags_from_supports(mesh, mask))
    released: list[int] = []
    if release_corners:
        fine = subdivide(base, level)
        if release_corners == "auto":
            for edges in AUTO_RELEASE_EDGES:
                kept = release(base, fine, edges)
                if kept.sum() >= AUTO_RELEASE_KEEP * mask.sum():
                    break
            release_corners = edges
        else:
            kept = release(base, fine, release_corners)
        released = np.flatnonzero(mask & ~kept).tolist()
        if not kept.any():
            raise InputError(
                f"--release-corners {release_corners} releases every support of {name}; "
                "give fewer edges (--release-corners 1) or other supports"
            )
        base = mesh.with_tags(tags_from_supports(mesh, kept))
    mesh = subdivide(base, level)
    layout = support_layout(base)
    return ShellInput(
        mesh,
        name,
        None,
        {
            "mesh_file": where,
            "supports": rule,
            "level": level,
            "plan_z_offset_m": z_offset,
            "formfound": formfound,
            "repairs": repairs.to_dict() | {"lines": repairs.lines()},
            "release_corners_edges": release_corners,
            "released_supports": released,
            "warnings": [layout] if layout else [],
        },
        base,
        level,
    )
