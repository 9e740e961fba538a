"""Plan generators and the eight benchmark cases of SPEC section 8.

Generators return plan meshes (z = 0, faces counter-clockwise from +z):

* :func:`rect_grid` -- a regular ``nx x ny`` grid on a rectangle;
* :func:`ngon_patches` -- a regular n-gon split into n quad patches around a
  centre vertex (each patch an ``m x m`` grid);
* :func:`disk_with_centre_patch` -- a disk: an ``m x m`` centre patch ringed
  by four ``m x m/2`` patches (four valence-3 interior vertices);
* :func:`twin_hexagons` -- two regular hexagons sharing a side, 12 patches.

Cases pair a plan with its supports, a rise and the paper's figures.  The
``c2`` family is one plan at subdivision levels 0.. (``c2-48``,
``c2-192``, ...); any ``c2-<48 * 4**L>`` name resolves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..core.mesh import QuadMesh, orient_plan, tags_from_supports
from ..errors import InputError
from ..shape.subdivision import subdivide


# ------------------------------------------------------------------ helpers
def grid_patch(corners: np.ndarray, nu: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear ``nu x nv`` grid of quads over the patch ``corners`` (4, 2), CCW.

    ``corners`` = (c00, c10, c11, c01): u runs c00 -> c10, v runs c00 -> c01.
    Returns ``(points (nu+1)(nv+1), 2)`` and ``faces (nu*nv, 4)``.
    """
    c00, c10, c11, c01 = (np.asarray(c, float) for c in corners)
    u = np.linspace(0, 1, nu + 1)
    v = np.linspace(0, 1, nv + 1)
    U, V = np.meshgrid(u, v, indexing="ij")
    P = (
        ((1 - U) * (1 - V))[..., None] * c00
        + (U * (1 - V))[..., None] * c10
        + (U * V)[..., None] * c11
        + ((1 - U) * V)[..., None] * c01
    )
    return P.reshape(-1, 2), _grid_faces(nu, nv)


def _grid_faces(nu: int, nv: int) -> np.ndarray:
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nu + 1, nv + 1)
    a = idx[:-1, :-1]
    b = idx[1:, :-1]
    c = idx[1:, 1:]
    d = idx[:-1, 1:]
    return np.stack([a, b, c, d], axis=-1).reshape(-1, 4)


def weld(points: np.ndarray, faces: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge points closer than ``tol``; returns new points and re-indexed faces."""
    tree = cKDTree(points)
    pairs = tree.query_pairs(tol, output_type="ndarray")
    parent = np.arange(len(points))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in pairs:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(a) for a in range(len(points))])
    uniq, new_index = np.unique(roots, return_inverse=True)
    return points[uniq], new_index[faces]


def assemble_patches(patches: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate ``(points, faces)`` patches and weld their shared borders."""
    pts, fcs, off = [], [], 0
    for p, f in patches:
        pts.append(p)
        fcs.append(f + off)
        off += len(p)
    P = np.concatenate(pts)
    F = np.concatenate(fcs)
    span = float(np.max(P.max(axis=0) - P.min(axis=0)))
    return weld(P, F, 1e-9 * span)


def plan_mesh(points2d: np.ndarray, faces: np.ndarray, support_mask=None) -> QuadMesh:
    """A plan mesh (z = 0, CCW faces) with supports from a boolean mask."""
    v = np.column_stack([points2d, np.zeros(len(points2d))])
    faces = orient_plan(v, faces)
    m = QuadMesh(v, faces)
    if support_mask is not None:
        m = m.with_tags(tags_from_supports(m, np.asarray(support_mask, bool)))
    return m


def on_segments(points: np.ndarray, segments: np.ndarray, tol: float) -> np.ndarray:
    """``(n,) bool``: points within ``tol`` of any segment ``(s, 2, 2)`` (2D)."""
    p = points[:, None, :2]
    a = segments[None, :, 0]
    b = segments[None, :, 1]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.sum(ab * ab, axis=-1), 0, 1)
    d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)
    return np.any(d <= tol, axis=1)


def regular_polygon(n: int, radius: float, phase_deg: float = 0.0, centre=(0.0, 0.0)) -> np.ndarray:
    ang = np.deg2rad(phase_deg) + 2 * np.pi * np.arange(n) / n
    return np.asarray(centre) + radius * np.column_stack([np.cos(ang), np.sin(ang)])


# --------------------------------------------------------------- generators
def rect_grid(nx: int, ny: int, width: float, depth: float) -> tuple[np.ndarray, np.ndarray]:
    """A rectangle ``width x depth`` (x, y), centred at the origin, ``nx x ny`` quads."""
    c = np.array(
        [
            [-width / 2, -depth / 2],
            [width / 2, -depth / 2],
            [width / 2, depth / 2],
            [-width / 2, depth / 2],
        ]
    )
    return grid_patch(c, nx, ny)


def ngon_patches(n: int, m: int, radius: float, phase_deg: float = 0.0, centre=(0.0, 0.0)):
    """A regular n-gon split into n quad patches (``m x m`` each) around its centre.

    Patch i spans (centre, midpoint of side i-1, corner i, midpoint of side i),
    so the centre has valence n.  Returns ``(points, faces, corners)``.
    """
    corners = regular_polygon(n, radius, phase_deg, centre)
    mids = 0.5 * (corners + np.roll(corners, -1, axis=0))  # mids[i]: side i (corner i -> i+1)
    c = np.asarray(centre, float)
    patches = [grid_patch(np.array([c, mids[i - 1], corners[i], mids[i]]), m, m) for i in range(n)]
    P, F = assemble_patches(patches)
    return P, F, corners


def disk_with_centre_patch(radius: float, m: int = 4, inner_fraction: float = 0.45):
    """A disk: an ``m x m`` centre square ringed by four ``m x m/2`` patches.

    The centre square has half-width ``inner_fraction * radius``; the ring's
    outer vertices lie on the circle at equal angles (``90/m`` degrees apart),
    the square's corners joined radially to the circle at 45, 135, ... degrees.
    """
    if m % 2:
        raise ValueError("m must be even")
    a = inner_fraction * radius
    centre = grid_patch(np.array([[-a, -a], [a, -a], [a, a], [-a, a]]), m, m)
    patches = [centre]
    r_steps = m // 2
    for q in range(4):
        rot = np.deg2rad(90 * q)
        R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        s = np.linspace(-1, 1, m + 1)
        inner = np.column_stack([np.full(m + 1, a), a * s])
        ang = np.deg2rad(45 * s)
        outer = radius * np.column_stack([np.cos(ang), np.sin(ang)])
        t = np.linspace(0, 1, r_steps + 1)
        P = inner[:, None, :] * (1 - t)[None, :, None] + outer[:, None, :] * t[None, :, None]
        pts = P.reshape(-1, 2) @ R.T
        # index (i along the side, r radially); faces CCW in this local frame
        idx = np.arange((m + 1) * (r_steps + 1)).reshape(m + 1, r_steps + 1)
        f = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(
            -1, 4
        )
        patches.append((pts, f))
    return assemble_patches(patches)


def twin_hexagons(m: int, radius: float):
    """Two regular hexagons sharing a (vertical) side, each split as :func:`ngon_patches`.

    Hexagon A is centred at (-r cos 30, 0), B at (+r cos 30, 0); the shared
    side lies on x = 0.  Returns ``(points, faces, corners_a, corners_b)``,
    corners at angles -30 + 60 i (side i runs corner i -> i + 1), so the
    shared side is side 0 of A and side 3 of B.
    """
    dx = radius * np.cos(np.pi / 6)
    pa, fa, ca = ngon_patches(6, m, radius, -30.0, (-dx, 0.0))
    pb, fb, cb = ngon_patches(6, m, radius, -30.0, (dx, 0.0))
    P, F = assemble_patches([(pa, fa), (pb, fb)])
    return P, F, ca, cb


def _sides(corners: np.ndarray, which) -> np.ndarray:
    n = len(corners)
    return np.array([[corners[i], corners[(i + 1) % n]] for i in which])


# ------------------------------------------------------------------ cases
@dataclass(frozen=True)
class PaperFigures:
    """The paper's published figures for a case (Tables 1-4)."""

    l_avg_m: float
    k_min: int
    volume_spread: float
    facing_deviation_rad: float
    surface_deviation_m: float
    runtime_min: float
    set_sizes: tuple[int, ...]


@dataclass(frozen=True)
class Case:
    """A built-in benchmark case.

    ``build(level)`` returns the plan with support tags, subdivided
    ``level`` times from the family's base plan.
    """

    name: str
    family: str
    level: int
    description: str
    rise_m: float
    symmetry_g: int
    build_base: Callable[[], QuadMesh] = field(repr=False)
    paper: PaperFigures | None = None
    #: the paper's supports put free vertices below the ground (c1-912's corners)
    below_ground: bool = False

    def plan(self, extra_levels: int = 0) -> QuadMesh:
        return subdivide(self.build_base(), self.level + extra_levels)

    @property
    def n_faces(self) -> int:
        return self.plan().n_faces


# Plan sizes: chosen so that the mean edge length after form finding (with
# the case's rise) is within 10 % of the paper's l_avg (checked in tests).
_C1_912 = dict(nx=24, ny=38, cell=0.815)
_C1_512 = dict(nx=16, ny=32, cell=0.478)
_C1_384 = dict(m=8, radius=5.45)
_C1_768 = dict(m=8, radius=9.85)
_C2 = dict(radius=12.4, m=4)


def _c1_912() -> QuadMesh:
    c = _C1_912
    P, F = rect_grid(c["nx"], c["ny"], c["nx"] * c["cell"], c["ny"] * c["cell"])
    m = plan_mesh(P, F)
    corners = np.isclose(np.abs(P[:, 0]), c["nx"] * c["cell"] / 2) & np.isclose(
        np.abs(P[:, 1]), c["ny"] * c["cell"] / 2
    )
    return m.with_tags(tags_from_supports(m, m.boundary_vertex_mask & ~corners))


def _c1_512() -> QuadMesh:
    c = _C1_512
    w, d = c["nx"] * c["cell"], c["ny"] * c["cell"]
    P, F = rect_grid(c["nx"], c["ny"], w, d)
    m = plan_mesh(P, F)
    short = np.isclose(np.abs(P[:, 1]), d / 2)  # the two sides of length w
    return m.with_tags(tags_from_supports(m, short))


def _c1_384() -> QuadMesh:
    c = _C1_384
    P, F, corners = ngon_patches(6, c["m"], c["radius"], 0.0)
    m = plan_mesh(P, F)
    sup = on_segments(P, _sides(corners, [0, 2, 4]), 1e-9 * c["radius"])
    return m.with_tags(tags_from_supports(m, sup))


def _c1_768() -> QuadMesh:
    c = _C1_768
    P, F, ca, cb = twin_hexagons(c["m"], c["radius"])
    m = plan_mesh(P, F)
    # each hexagon: its sides alternately supported, the shared side in a free slot
    segs = np.concatenate([_sides(ca, [1, 3, 5]), _sides(cb, [0, 2, 4])])
    sup = on_segments(P, segs, 1e-9 * c["radius"])
    return m.with_tags(tags_from_supports(m, sup))


def _c2_base() -> QuadMesh:
    c = _C2
    P, F = disk_with_centre_patch(c["radius"], c["m"])
    m = plan_mesh(P, F)
    ang = np.degrees(np.arctan2(P[:, 1], P[:, 0])) % 90.0  # diagonal at 45
    sup = m.boundary_vertex_mask & (np.abs(ang - 45.0) <= 22.5 + 1e-6)
    return m.with_tags(tags_from_supports(m, sup))


_PAPER = {
    "c1-912": PaperFigures(0.864, 7, 0.002, 0.033, 0.010, 14.5, (152, 152, 152, 152, 152, 76, 76)),
    "c1-512": PaperFigures(0.514, 7, 0.003, 0.034, 0.015, 12.1, (128, 112, 76, 64, 60, 60, 12)),
    "c1-384": PaperFigures(
        0.485, 10, 0.004, 0.035, 0.008, 24.8, (162, 66, 42, 42, 30, 12, 12, 6, 6, 6)
    ),
    "c1-768": PaperFigures(
        0.871,
        23,
        0.005,
        0.033,
        0.033,
        42.0,
        (136, 80, 78, 72, 52, 44, 40, 32, 30, 30, 28, 24, 20, 20, 14, 12, 12, 12, 8, 8, 8, 4, 4),
    ),
    "c2-48": PaperFigures(3.343, 8, 0.003, 0.035, 0.048, 9.1, (8, 8, 8, 8, 4, 4, 4, 4)),
    "c2-192": PaperFigures(
        1.715, 10, 0.004, 0.034, 0.032, 13.5, (42, 36, 24, 20, 18, 16, 12, 10, 8, 6)
    ),
    "c2-768": PaperFigures(
        0.871,
        14,
        0.005,
        0.026,
        0.022,
        21.4,
        (106, 100, 90, 86, 56, 52, 52, 52, 48, 36, 34, 24, 20, 12),
    ),
    "c2-3072": PaperFigures(
        0.439,
        18,
        0.005,
        0.023,
        0.008,
        56.6,
        (728, 492, 434, 292, 260, 188, 128, 108, 104, 82, 76, 54, 40, 40, 14, 12, 10, 10),
    ),
}

# rise of the highest vertex above the supports, metres
_RISE = {"c1-912": 4.0, "c1-512": 3.0, "c1-384": 2.5, "c1-768": 4.5, "c2": 5.0}

_CASES: dict[str, Case] = {}


def _register(case: Case) -> None:
    _CASES[case.name] = case


_register(
    Case(
        "c1-912",
        "c1-912",
        0,
        "rectangle, 24 x 38 grid; every boundary vertex a support except the four corners "
        "(planar quads put the free corners 0.6 m below the ground)",
        _RISE["c1-912"],
        2,
        _c1_912,
        _PAPER["c1-912"],
        below_ground=True,
    )
)
_register(
    Case(
        "c1-512",
        "c1-512",
        0,
        "rectangle, 16 x 32 grid; the two short sides supported, the long sides free",
        _RISE["c1-512"],
        2,
        _c1_512,
        _PAPER["c1-512"],
    )
)
_register(
    Case(
        "c1-384",
        "c1-384",
        0,
        "hexagon, 6 patches of 8 x 8 around one valence-6 vertex; three alternate sides supported",
        _RISE["c1-384"],
        3,
        _c1_384,
        _PAPER["c1-384"],
    )
)
_register(
    Case(
        "c1-768",
        "c1-768",
        0,
        "two hexagons sharing a side, 12 patches of 8 x 8; two valence-6 vertices, two re-entrant "
        "corners; each hexagon's outer sides alternately supported (6 of 10)",
        _RISE["c1-768"],
        2,
        _c1_768,
        _PAPER["c1-768"],
    )
)
for _level, _n in enumerate((48, 192, 768, 3072)):
    _register(
        Case(
            f"c2-{_n}",
            "c2",
            _level,
            (
                "disk, 4 x 4 centre patch ringed by four 4 x 2 patches; supported on four 45-degree "
                "arcs centred on the diagonals" + (f"; subdivided {_level}x" if _level else "")
            ),
            _RISE["c2"],
            4,
            _c2_base,
            _PAPER[f"c2-{_n}"],
        )
    )


def case_names() -> list[str]:
    return list(_CASES)


def get_case(name: str) -> Case:
    """The case called ``name``; ``c2-<48 * 4**L>`` resolves for any level L."""
    if name in _CASES:
        return _CASES[name]
    if name.startswith("c2-") and name[3:].isdigit():
        n = int(name[3:])
        level, size = 0, 48
        while size < n:
            size *= 4
            level += 1
        if size == n:
            base = _CASES["c2-48"]
            return Case(
                name, "c2", level, f"c2-48 subdivided {level}x", base.rise_m, 4, _c2_base, None
            )
    raise InputError(f"unknown case {name!r}; known cases: {', '.join(_CASES)} (and c2-<48*4^L>)")
