"""Is the planar-quad shell still the form that was found?  (SPEC section 7, ``form_kept``.)

Four checks, all NumPy on plain arrays, none doing I/O:

* :func:`forced_to_ground` -- *before any work*: which vertices planar quads
  force onto the ground.  A face with three non-collinear vertices on the
  support plane z = 0 is planar only in that plane, so its fourth vertex is
  forced down too; the next face may then have three, and so on.  With every
  boundary vertex of a grid supported, the corner faces start that chain and
  it runs through the whole shell (a 5 x 5 square planarizes flat).
* :func:`release_corners` -- the alternative offered: free the support
  vertices at the corners that start such a chain, and their neighbours
  along the boundary within ``edges`` edges.
* :func:`support_layout` -- *before any work*: supports at fewer than three
  places, or all on one line in plan, carry a shell only in bending (a
  cantilever from one edge, an umbrella on one point): warned, not refused.
* :func:`form_kept` -- *after planarization and fairing*: how far the shell
  moved from the form-found one (largest and mean vertex move), the rise
  kept as a fraction of the rise found, the lowest vertex against the
  ground, and faces that lost most of their form-found area.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.mesh import QuadMesh, VertexTag
from ..errors import format_ids

#: a vertex this far below the support plane (m) counts as below the ground
GROUND_TOLERANCE_M = 1e-3
#: a face whose planar area is below this fraction of its form-found area has shrunk
#: (reported, not refused: the built-in cases' faces at supported corners shrink to
#: 31-50 % and make valid elements; a face that collapses to a triangle is refused
#: on its shape, :func:`fabshell.elements.figures.vertex_gap_ratios`)
SHRUNK_AREA_RATIO = 0.5


def _on_ground_closure(mesh: QuadMesh, ground: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grow ``ground`` (n,) bool: every face with three non-collinear (in plan)
    grounded vertices grounds its fourth.  Returns the closure and the faces
    that started it (three grounded vertices in the input mask, not four)."""
    faces = mesh.faces
    xy = mesh.vertices[:, :2]
    p = xy[faces]  # (f, 4, 2)
    # twice the plan area of the triangle left when corner j is dropped
    a, b, c = (np.roll(p, -s, axis=1) for s in (1, 2, 3))
    tri = np.abs((b - a)[..., 0] * (c - a)[..., 1] - (b - a)[..., 1] * (c - a)[..., 0])
    scale = np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1) ** 2
    # tri[f, j]: the triangle of the three corners other than j
    spans_plane = tri > 1e-6 * scale[:, None]
    g = ground.copy()
    seeds = None
    while True:
        gf = g[faces]  # (f, 4)
        lifted = ~gf
        # exactly one corner off the ground, and the other three span a plane
        one_off = lifted.sum(axis=1) == 1
        j = np.argmax(lifted, axis=1)
        forced = one_off & spans_plane[np.arange(len(faces)), j]
        if seeds is None:
            seeds = np.flatnonzero(forced)
        if not forced.any():
            return g, seeds
        g[faces[forced, j[forced]]] = True


@dataclass(frozen=True)
class ForcedGround:
    """What planar quads force onto the ground.

    ``vertices``: ids of non-support vertices that would have to lie at z = 0;
    ``seed_faces``: faces with three supports that start the chain;
    ``corner_vertices``: the middle support of each seed face (a corner).
    """

    vertices: np.ndarray
    seed_faces: np.ndarray
    corner_vertices: np.ndarray

    @property
    def any(self) -> bool:
        return bool(self.vertices.size)

    def message(self, mesh: QuadMesh) -> str:
        frac = self.vertices.size / max(int(np.sum(mesh.tags != VertexTag.SUPPORT)), 1)
        return (
            f"planar quads cannot stand on these supports: faces {format_ids(self.seed_faces)} "
            f"have three supported corners, so each is planar only lying on the ground, which "
            f"pulls its fourth vertex down, and the next face's after it ({self.vertices.size} "
            f"vertices, {frac:.0%} of those that should rise, would lie flat). "
            "Release the corners (--release-corners: the corner supports and their neighbours "
            "along the boundary become free edges), support only some sides "
            "(--supports sides:xmin,xmax), or mesh the plan so that no face has three supported "
            "vertices: a centre patch ringed by four patches whose corners meet the plan's "
            "corners along the diagonals (fabshell.io.plans.ringed_square) stands on its whole "
            "boundary"
        )


#: supports whose plan positions have a second principal extent below this share of
#: the first lie on one line (a side, a row of points)
COLLINEAR_SUPPORT_SHARE = 0.02


def support_layout(mesh: QuadMesh) -> str | None:
    """A warning when the supports cannot carry a shell in compression, else None.

    Under its own weight a shell that stands on one point, or on supports that
    all lie on one line in plan (one side of a grid), has nothing to thrust
    against across that line: it is a cantilever or an umbrella, carried in
    bending, whatever form the spring network finds for it.  Measured on the
    supported vertices' plan positions ``(x, y)``: fewer than three, or the
    singular values ``s_1 >= s_2`` of their centred positions with
    ``s_2 < COLLINEAR_SUPPORT_SHARE * s_1``.
    """
    sup = np.flatnonzero(mesh.tags == VertexTag.SUPPORT)
    if sup.size == 0:
        return None  # no supports at all is refused where the supports are read
    xy = mesh.vertices[sup, :2]
    s = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False) if sup.size > 1 else np.zeros(2)
    if sup.size >= 3 and s[1] >= COLLINEAR_SUPPORT_SHARE * s[0]:
        return None
    where = (
        f"{'one vertex' if sup.size == 1 else f'{sup.size} vertices'} ({format_ids(sup)})"
        if s[0] <= 1e-9 * max(float(np.ptp(mesh.vertices[:, :2])), 1.0)
        else f"{sup.size} vertices ({format_ids(sup)}), all on one line in plan"
    )
    return (
        f"the shell stands on {where}: nothing across its plan takes its thrust, "
        "so it is a cantilever or an umbrella carried in bending, not a shell in "
        "compression; support it along another side or at points around its plan "
        "(e.g. --supports sides:xmin,xmax, --supports corners)"
    )


def forced_to_ground(mesh: QuadMesh) -> ForcedGround:
    """Non-support vertices of ``mesh`` that planar faces force onto the support plane.

    Supports sit at z = 0.  Any such vertex means a planar-quad shell on these
    supports cannot keep its form (it is flat there, or planarization escapes by
    collapsing faces), so the pipeline refuses before form finding.
    """
    sup = mesh.tags == VertexTag.SUPPORT
    g, seeds = _on_ground_closure(mesh, sup)
    forced = np.flatnonzero(g & ~sup)
    corners = []
    for f in seeds:
        ids = mesh.faces[f]
        j = int(np.flatnonzero(~sup[ids])[0])
        corners.append(int(ids[(j + 2) % 4]))  # the support opposite the lifted corner
    return ForcedGround(forced, seeds, np.unique(np.array(corners, np.int64)))


def release_corners(base: QuadMesh, fine: QuadMesh, edges: int = 1) -> np.ndarray:
    """``(n_base,) bool``: the support mask of ``base`` with the corners released.

    ``fine`` is ``base`` subdivided (the mesh that is planarized; its first
    ``base.n_vertices`` vertices are ``base``'s).  At every corner that starts a
    chain on the fine mesh (:func:`forced_to_ground`) the corner support is
    released with the supports within ``edges`` boundary edges of it (of the
    base mesh), and the check runs again until nothing is forced.
    """
    sup = base.tags == VertexTag.SUPPORT
    from ..core.mesh import tags_from_supports
    from .subdivision import subdivide

    levels = int(round(np.log(fine.n_faces / base.n_faces) / np.log(4))) if fine.n_faces else 0
    for _ in range(base.n_vertices):
        fg = forced_to_ground(fine)
        if not fg.any:
            return sup
        corners = fg.corner_vertices[fg.corner_vertices < base.n_vertices]
        if corners.size == 0:
            return sup  # nothing this rule can release
        for loop in base.boundary_loops:
            pos = np.flatnonzero(np.isin(loop, corners))
            for p in pos:
                run = loop[(p + np.arange(-edges, edges + 1)) % len(loop)]
                sup[run] = False
        if not sup.any():
            return sup
        base = base.with_tags(tags_from_supports(base, sup))
        fine = subdivide(base, levels)
    return sup


@dataclass(frozen=True)
class FormKept:
    """How much of the form-found shell a planar (or final) shell keeps; metres.

    ``rise_kept``: the shell's rise over the form-found shell's (rises above the
    ground the supports stand on; ``min_z_m`` is relative to it too).
    ``max_move_m`` / ``mean_move_m``: vertex moves from the form-found shell.
    ``tolerance``: the largest move and the lost rise allowed, as a fraction of
    the form-found rise.  ``below_ground``: vertices more than
    :data:`GROUND_TOLERANCE_M` below the support plane.  ``shrunk_faces``:
    faces whose area fell below :data:`SHRUNK_AREA_RATIO` of the form-found,
    and ``min_area_ratio``, the smallest such ratio: reported only.
    """

    rise_found_m: float
    rise_kept: float
    max_move_m: float
    mean_move_m: float
    min_z_m: float
    tolerance: float
    below_ground: np.ndarray
    shrunk_faces: np.ndarray
    min_area_ratio: float
    allow_below_ground: bool = False

    @property
    def form_passed(self) -> bool:
        if self.rise_found_m <= 0:
            return False
        return (
            self.max_move_m <= self.tolerance * self.rise_found_m
            and self.rise_kept >= 1.0 - self.tolerance
        )

    @property
    def ground_passed(self) -> bool:
        return self.allow_below_ground or self.below_ground.size == 0

    @property
    def passed(self) -> bool:
        return self.form_passed and self.ground_passed

    def to_dict(self) -> dict:
        return {
            "value": self.max_move_m / self.rise_found_m if self.rise_found_m > 0 else None,
            "tolerance": self.tolerance,
            "pass": self.passed,
            "max_move_m": self.max_move_m,
            "mean_move_m": self.mean_move_m,
            "rise_found_m": self.rise_found_m,
            "rise_kept": self.rise_kept,
            "min_z_m": self.min_z_m,
            "vertices_below_ground": int(self.below_ground.size),
            "allow_below_ground": self.allow_below_ground,
            "min_area_ratio": self.min_area_ratio,
            "shrunk_faces": [int(f) for f in self.shrunk_faces],
        }

    def message(
        self,
        stage: str = "planarization",
        remedy: str = "release the corners (--release-corners), support fewer sides, or try "
        "another --level",
    ) -> str:
        """Why the shell fails (empty when it passes); ``remedy``: what the user can
        change, as the pipeline words it for the plan's origin."""
        why = []
        if self.rise_found_m <= 0:
            why.append("the form-found shell does not rise above its supports")
        else:
            if self.rise_kept < 1.0 - self.tolerance:
                why.append(
                    f"it keeps {self.rise_kept:.0%} of the rise ({self.rise_kept * self.rise_found_m:.3g} "
                    f"of {self.rise_found_m:.3g} m; at least {1 - self.tolerance:.0%} required)"
                )
            if self.max_move_m > self.tolerance * self.rise_found_m:
                why.append(
                    f"vertices moved up to {self.max_move_m:.3g} m from the form-found shell "
                    f"({self.max_move_m / self.rise_found_m:.0%} of the rise; at most "
                    f"{self.tolerance:.0%} allowed, tol_form_kept)"
                )
        if not self.ground_passed:
            why.append(
                f"vertices {format_ids(self.below_ground)} go down to {self.min_z_m:.3g} m, below "
                "the ground the supports stand on"
            )
        if not why:
            return ""
        return (
            f"{stage} has lost the form-found shell: " + "; ".join(why) + ". Planar quads on "
            f"these supports cannot follow this form: {remedy}; or accept it (--tol-form-kept, "
            "--allow-below-ground)"
        )


def form_kept(
    found: QuadMesh,
    shell: QuadMesh,
    tolerance: float,
    allow_below_ground: bool = False,
) -> FormKept:
    """Compare ``shell`` (same faces) with the form-found ``found``; see :class:`FormKept`.

    Moves are Euclidean vertex distances; the ground is the lowest support of
    ``found`` (z = 0 for a plan; its lowest vertex when it has no support) and
    the rise the highest z above it.
    """
    x0, x = found.vertices, shell.vertices
    sup = found.tags == VertexTag.SUPPORT
    ground = float(x0[sup, 2].min() if sup.any() else x0[:, 2].min())
    move = np.linalg.norm(x - x0, axis=1)
    rise0 = float(x0[:, 2].max()) - ground
    rise = float(x[:, 2].max()) - ground
    below = np.flatnonzero(x[:, 2] < ground - GROUND_TOLERANCE_M)
    area0 = _areas(found)
    area = _areas(shell)
    ratio = area / np.maximum(area0, 1e-300)
    return FormKept(
        rise_found_m=rise0,
        rise_kept=rise / rise0 if rise0 > 0 else 0.0,
        max_move_m=float(move.max()),
        mean_move_m=float(move.mean()),
        min_z_m=float(x[:, 2].min()) - ground,
        tolerance=float(tolerance),
        below_ground=below,
        shrunk_faces=np.flatnonzero(ratio < SHRUNK_AREA_RATIO),
        min_area_ratio=float(ratio.min()),
        allow_below_ground=bool(allow_below_ground),
    )


def folded_in_plan(found: QuadMesh, shell: QuadMesh) -> np.ndarray:
    """Faces of ``shell`` turned over in plan (signed plan area <= 0) that were not
    turned over in ``found``: the planar shell has stopped being a height field."""
    from ..core.mesh import signed_plan_areas

    return np.flatnonzero((signed_plan_areas(shell) <= 0) & (signed_plan_areas(found) > 0))


def _areas(mesh: QuadMesh) -> np.ndarray:
    p = mesh.face_points()
    return 0.5 * np.linalg.norm(np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]), axis=1)
