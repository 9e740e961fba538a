"""Plain plans a new user draws first: the corpus of the tests and of ``fabshell bench plans``.

Each builder returns ``(points (n, 2), faces (f, 4))`` in metres, faces
counter-clockwise seen from +z, cells of 1.5-2 m (the sizes a designer
sketches a precast shell in).  They are not benchmark cases of the paper:
they are what :func:`fabshell.io.inputs.load_mesh_file` meets from users'
OBJ files, so the tests write them to OBJ and run them through the CLI.

:func:`unwelded` and :func:`misoriented` turn a plan into what other tools
export: every face with vertices of its own (Rhino's unwelded meshes), or
one face wound the other way.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .cases import assemble_patches, disk_with_centre_patch, grid_patch, rect_grid

Plan = tuple[np.ndarray, np.ndarray]


def square(n: int = 5, cell_m: float = 2.0) -> Plan:
    """An ``n x n`` grid of square cells."""
    return rect_grid(n, n, n * cell_m, n * cell_m)


def rectangle(nx: int = 8, ny: int = 4, cell_m: float = 1.5) -> Plan:
    """An ``nx x ny`` grid of square cells."""
    return rect_grid(nx, ny, nx * cell_m, ny * cell_m)


def _cells(mask: np.ndarray, cell_m: float) -> Plan:
    """The cells of a boolean ``(nx, ny)`` mask as one welded quad mesh."""
    patches = []
    for i, j in zip(*np.nonzero(mask), strict=True):
        c = cell_m * np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]], float)
        patches.append(grid_patch(c, 1, 1))
    P, F = assemble_patches(patches)
    return P - P.mean(axis=0), F


def l_shape(n: int = 6, cell_m: float = 1.5) -> Plan:
    """An ``n x n`` square with one quadrant removed (a re-entrant corner)."""
    mask = np.ones((n, n), bool)
    mask[n // 2 :, n // 2 :] = False
    return _cells(mask, cell_m)


def t_shape(cell_m: float = 1.5) -> Plan:
    """A T: a 7 x 2 bar over a 3 x 4 stem (two re-entrant corners)."""
    mask = np.zeros((7, 6), bool)
    mask[:, 4:] = True
    mask[2:5, :4] = True
    return _cells(mask, cell_m)


def square_with_opening(n: int = 6, hole: int = 2, cell_m: float = 1.5) -> Plan:
    """An ``n x n`` square with a ``hole x hole`` opening in the middle (two boundary loops)."""
    mask = np.ones((n, n), bool)
    a = (n - hole) // 2
    mask[a : a + hole, a : a + hole] = False
    return _cells(mask, cell_m)


def circle(radius_m: float = 6.0, m: int = 4) -> Plan:
    """A disk: an ``m x m`` centre square ringed by four patches (valence-3 interior vertices)."""
    return disk_with_centre_patch(radius_m, m)


def ringed_square(half_m: float = 5.0, m: int = 4, inner_fraction: float = 0.45) -> Plan:
    """A square meshed as a disk is: an ``m x m`` centre patch ringed by four
    trapezoids whose corners join the square's corners along the diagonals.

    No face has three vertices on the boundary (each outer corner is a vertex
    of valence 3 where two ring faces meet), so planar quads can stand on a
    fully supported boundary, which a plain grid cannot.
    """
    a = inner_fraction * half_m
    centre = grid_patch(np.array([[-a, -a], [a, -a], [a, a], [-a, a]]), m, m)
    patches = [centre]
    s = np.linspace(-1, 1, m + 1)
    t = np.linspace(0, 1, m // 2 + 1)
    for q in range(4):
        rot = np.deg2rad(90 * q)
        R = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        inner = np.column_stack([np.full(m + 1, a), a * s])
        outer = np.column_stack([np.full(m + 1, half_m), half_m * s])
        P = inner[:, None, :] * (1 - t)[None, :, None] + outer[:, None, :] * t[None, :, None]
        idx = np.arange((m + 1) * (m // 2 + 1)).reshape(m + 1, m // 2 + 1)
        f = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
        patches.append((P.reshape(-1, 2) @ R.T, f))
    return assemble_patches(patches)


def ellipse(a_m: float = 8.0, b_m: float = 5.0, m: int = 4) -> Plan:
    """The disk of :func:`circle` stretched to semi-axes ``a_m`` (x) and ``b_m`` (y)."""
    P, F = disk_with_centre_patch(1.0, m)
    return P * np.array([a_m, b_m]), F


def skew_grid(nx: int = 6, ny: int = 4, cell_m: float = 1.8, shear_deg: float = 25.0) -> Plan:
    """A parallelogram grid: a rectangle sheared by ``shear_deg`` along x."""
    P, F = rect_grid(nx, ny, nx * cell_m, ny * cell_m)
    return P + np.column_stack([np.tan(np.radians(shear_deg)) * P[:, 1], 0 * P[:, 1]]), F


def graded_grid(cell_m: float = 1.5) -> Plan:
    """A 7 x 5 grid whose columns and rows widen towards the middle (non-uniform)."""
    xs = np.cumsum(np.r_[0.0, [1.0, 1.3, 1.7, 2.0, 1.7, 1.3, 1.0]]) * cell_m
    ys = np.cumsum(np.r_[0.0, [1.0, 1.4, 1.8, 1.4, 1.0]]) * cell_m
    X, Y = np.meshgrid(xs - xs.mean(), ys - ys.mean(), indexing="ij")
    nx, ny = len(xs) - 1, len(ys) - 1
    idx = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    F = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return np.column_stack([X.ravel(), Y.ravel()]), F


def quarter_ring(
    n_arc: int = 8, n_radial: int = 3, r_in_m: float = 6.0, r_out_m: float = 10.5
) -> Plan:
    """A quarter of an annulus, ``n_arc`` faces along the arc and ``n_radial`` across."""
    t = np.linspace(0.0, np.pi / 2, n_arc + 1)
    r = np.linspace(r_in_m, r_out_m, n_radial + 1)
    R, T = np.meshgrid(r, t, indexing="ij")
    P = np.column_stack([(R * np.cos(T)).ravel(), (R * np.sin(T)).ravel()])
    idx = np.arange((n_radial + 1) * (n_arc + 1)).reshape(n_radial + 1, n_arc + 1)
    F = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return P, F


PLANS: dict[str, Callable[[], Plan]] = {
    "square-5x5": square,
    "rectangle-8x4": rectangle,
    "l-6x6": l_shape,
    "t-7x6": t_shape,
    "square-6x6-opening": square_with_opening,
    "circle": circle,
    "ringed-square": ringed_square,
    "ellipse": ellipse,
    "skew-6x4": skew_grid,
    "graded-7x5": graded_grid,
    "quarter-ring-8x3": quarter_ring,
}


def plan(name: str) -> Plan:
    """One plan of :data:`PLANS` by name."""
    return PLANS[name]()


def unwelded(points: np.ndarray, faces: np.ndarray) -> Plan:
    """Every face with four vertices of its own, as Rhino exports an unwelded mesh."""
    return points[faces.reshape(-1)], np.arange(4 * len(faces)).reshape(-1, 4)


def misoriented(points: np.ndarray, faces: np.ndarray, flip: tuple[int, ...] = (2,)) -> Plan:
    """The faces ``flip`` wound the other way (clockwise seen from +z)."""
    f = np.array(faces, copy=True)
    f[list(flip)] = f[list(flip), ::-1]
    return points, f


def as_3d(points: np.ndarray) -> np.ndarray:
    """``(n, 2)`` plan points as ``(n, 3)`` at z = 0 (for OBJ)."""
    return np.column_stack([points, np.zeros(len(points))])
