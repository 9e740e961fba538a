"""Every metric of SPEC section 7, computed from element vertices alone: the
figures of each element, contact and face (:mod:`fabshell.elements.figures`)
reduced to the reported metrics, each with its tolerance.

Nothing here knows how the geometry was optimized: the inputs are the
elements' 8 vertices, the molds' 8 vertices, which mold each element uses
(and with which vertex correspondence), the mesh, and distances to the
design surface measured by the caller (OCCT for reported figures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.mesh import QuadMesh

# Non-degeneracy (SPEC §7): each face keeps at least this share of its
# planarized area, and turns at most this far from the design surface's normal.
MIN_AREA_RATIO = 0.5
MAX_ORIENTATION_RAD = 0.5
# ... and no edge shorter than this share of its face's longest edge: two
# (nearly) coincident vertices make a triangle posing as a quad, which OCCT
# rejects as a solid.  The built-in cases' smallest share is 0.16 (c1-512).
MIN_EDGE_RATIO = 0.05


# ... and no face made a dart (a corner turning the other way: an interior angle
# over 180 degrees) that was not one after planarization, nor a dart made more
# reflex: the optimizer can push a corner of nearly 180 degrees past it (c1-512:
# 8 faces from 174.5 degrees), and a dart's element is not convex.  Planarization
# itself leaves some (c2-768 up to 183.5 degrees, c1-912 up to 208), which stay
# as they are.  The bound is on the sine of the exterior angle: 0.001 (a
# twentieth of a degree) below the planarized face's, or below 0 for a convex one.
MIN_CORNER_TURN = -1e-3


def contacts(mesh: QuadMesh) -> np.ndarray:
    """``(c, 4) int``: ``(face a, side a, face b, side b)`` for every interior edge once."""
    ef, es = mesh.edge_faces, mesh.edge_sides
    inner = ef[:, 1] >= 0
    return np.column_stack([ef[inner, 0], es[inner, 0], ef[inner, 1], es[inner, 1]])


def vertex_pairs(mesh: QuadMesh) -> np.ndarray:
    """``(p, 4) int``: ``(face a, corner a, face b, corner b)`` for every two faces that
    share a vertex (their corners a and b) and no edge, once each (a < b)."""
    F = mesh.faces
    n_f = len(F)
    v = F.ravel()
    order = np.argsort(v, kind="stable")
    vs, inc = v[order], order  # incidences grouped by vertex; inc = face * 4 + corner
    out = []
    for d in range(1, int(np.bincount(v).max())):
        same = np.flatnonzero(vs[d:] == vs[:-d])
        out.append(np.column_stack([inc[same], inc[same + d]]))
    ij = np.concatenate(out) if out else np.zeros((0, 2), np.int64)
    fa, fb = ij[:, 0] // 4, ij[:, 1] // 4
    nb = mesh.face_neighbors
    keep = ~np.any(nb[fa] == fb[:, None], axis=1) & (fa != fb)
    ij = ij[keep]
    ij = np.where((ij[:, :1] // 4) < (ij[:, 1:] // 4), ij, ij[:, ::-1])
    _, first = np.unique(ij[:, 0] // 4 * n_f + ij[:, 1] // 4, return_index=True)
    ij = ij[np.sort(first)]
    return np.column_stack([ij[:, 0] // 4, ij[:, 0] % 4, ij[:, 1] // 4, ij[:, 1] % 4])


def volume_spread(vol: np.ndarray, cluster: np.ndarray, k: int) -> np.ndarray:
    """``(k,)``: the paper's similarity error per cluster, (V_max - V_mean) / V_mean."""
    vmax = np.full(k, -np.inf)
    np.maximum.at(vmax, cluster, vol)
    mean = np.bincount(cluster, vol, k) / np.maximum(np.bincount(cluster, minlength=k), 1)
    return (vmax - mean) / mean


@dataclass(frozen=True)
class MetricValue:
    value: float
    tolerance: float | None
    unit: str
    at_least: bool = False  # the tolerance is a lower bound (a bearing fraction)

    @property
    def passed(self) -> bool:
        if self.tolerance is None:
            return True
        return bool(self.value >= self.tolerance if self.at_least else self.value <= self.tolerance)

    @property
    def missed_by(self) -> float:
        """How far outside its tolerance (> 1: missed), as value / tolerance or its
        inverse for a lower bound."""
        if not self.tolerance:
            return 0.0
        if self.at_least:
            return self.tolerance / max(self.value, 1e-300)
        return self.value / self.tolerance

    def to_dict(self) -> dict:
        return {
            "value": self.value,
            "tolerance": self.tolerance,
            "unit": self.unit,
            "pass": self.passed,
        }


@dataclass(frozen=True)
class Metrics:
    """The metrics of SPEC section 7, each with its tolerance (None: reported only)."""

    volume_spread: MetricValue
    congruence_error_mm: MetricValue
    facing_deviation_rad: MetricValue
    joint_gap_mm: MetricValue
    surface_deviation_m: MetricValue
    chord_deviation_m: MetricValue
    planarity_mm: MetricValue
    orientation_rad: MetricValue
    area_ratio_min: float
    per_element_congruence_mm: np.ndarray
    per_cluster_volume_spread: np.ndarray
    folded_solids: int = 0
    edge_ratio_min: float = 1.0
    corner_turn_min: float = 1.0  # corner_turns, the smallest (< 0: some face is a dart)
    darts_made: int = 0  # faces made darts, or more reflex, since planarization
    # the joints (elements.joints): the widest beyond the nominal joint once the
    # negative gaps are set back, and the smallest bearing fraction
    joints_open_mm: MetricValue = MetricValue(0.0, None, "mm")
    joints_bearing: MetricValue = MetricValue(1.0, None, "1", at_least=True)
    # element solids OCCT does not build as valid solids (measured by the pipeline on
    # the final solids, fabshell.cad.export.rejected_solids; 0 where not measured)
    occt_rejected: int = 0

    @property
    def degenerate(self) -> bool:
        """Faces flipped away from the surface normal, shrunk below half their area,
        with (nearly) coincident vertices or a reflex corner, or solids with a
        folded face (see :func:`folded_solids`)."""
        return not (
            self.orientation_rad.passed
            and self.area_ratio_min >= MIN_AREA_RATIO
            and self.edge_ratio_min >= MIN_EDGE_RATIO
            and self.darts_made == 0
            and self.folded_solids == 0
        )

    @property
    def feasible(self) -> bool:
        return (
            all(m.passed for m in self.tolerance_metrics().values())
            and not self.degenerate
            and self.occt_rejected == 0
        )

    def tolerance_metrics(self) -> dict[str, MetricValue]:
        return {
            "volume_spread": self.volume_spread,
            "congruence_error_mm": self.congruence_error_mm,
            "facing_deviation_rad": self.facing_deviation_rad,
            "surface_deviation_m": self.surface_deviation_m,
            "planarity_mm": self.planarity_mm,
            "joints_open": self.joints_open_mm,
            "joints_bearing": self.joints_bearing,
        }

    def failing(self) -> list[str]:
        bad = [k for k, m in self.tolerance_metrics().items() if not m.passed]
        if self.degenerate:
            bad.append("degenerate faces")
        if self.occt_rejected:
            bad.append("solids OCCT rejects")
        return bad

    def most_missed(self) -> str | None:
        """The failing tolerance with the largest value / tolerance (None: all met)."""
        ratio = {
            k: m.missed_by
            for k, m in self.tolerance_metrics().items()
            if not m.passed and m.tolerance
        }
        return max(ratio, key=ratio.get) if ratio else None

    def to_dict(self) -> dict:
        d = {
            name: getattr(self, name).to_dict()
            for name in (
                "volume_spread",
                "congruence_error_mm",
                "facing_deviation_rad",
                "joint_gap_mm",
                "surface_deviation_m",
                "chord_deviation_m",
                "planarity_mm",
            )
        }
        d["joints_open"] = self.joints_open_mm.to_dict()
        d["joints_bearing"] = self.joints_bearing.to_dict()
        d["non_degenerate"] = {
            "orientation_max_rad": self.orientation_rad.value,
            "orientation_tolerance_rad": self.orientation_rad.tolerance,
            "area_ratio_min": self.area_ratio_min,
            "area_ratio_tolerance": MIN_AREA_RATIO,
            "edge_ratio_min": self.edge_ratio_min,
            "edge_ratio_tolerance": MIN_EDGE_RATIO,
            "corner_turn_min": self.corner_turn_min,
            "darts_made": self.darts_made,
            "folded_solids": self.folded_solids,
            "occt_rejected_solids": self.occt_rejected,
            "pass": not self.degenerate and self.occt_rejected == 0,
        }
        return d

    def values(self) -> dict[str, float]:
        return {k: v["value"] for k, v in self.to_dict().items() if "value" in v}


@dataclass(frozen=True)
class VertexMetrics:
    """The metrics of SPEC section 7 that depend on the mesh vertices alone, not on
    the bevels or the molds: surface deviation, planarity, and the faces'
    orientation and area (non-degeneracy).  No choice of bevels changes them,
    so a geometry that fails one of them fails whatever its solids."""

    surface_deviation_m: MetricValue
    planarity_mm: MetricValue
    orientation_rad: MetricValue
    area_ratio_min: float
    edge_ratio_min: float = 1.0
    corner_turn_min: float = 1.0
    darts_made: int = 0

    def failing(self) -> list[str]:
        bad = [
            name
            for name in ("surface_deviation_m", "planarity_mm")
            if not getattr(self, name).passed
        ]
        if (
            not self.orientation_rad.passed
            or self.area_ratio_min < MIN_AREA_RATIO
            or self.edge_ratio_min < MIN_EDGE_RATIO
            or self.darts_made
        ):
            bad.append("degenerate faces")
        return bad

    def values(self) -> dict[str, float]:
        return {
            "surface_deviation_m": self.surface_deviation_m.value,
            "planarity_mm": self.planarity_mm.value,
            "orientation_max_rad": self.orientation_rad.value,
            "area_ratio_min": self.area_ratio_min,
            "edge_ratio_min": self.edge_ratio_min,
            "corner_turn_min": self.corner_turn_min,
            "darts_made": self.darts_made,
        }

    def most_missed(self) -> str | None:
        """The failing tolerance with the largest value / tolerance; "degenerate
        faces" when only the faces' orientation or area fails; None: all met."""
        ratio = {
            name: m.value / m.tolerance
            for name, m in (
                ("surface_deviation_m", self.surface_deviation_m),
                ("planarity_mm", self.planarity_mm),
            )
            if not m.passed and m.tolerance
        }
        if ratio:
            return max(ratio, key=ratio.get)
        return "degenerate faces" if self.failing() else None


def measure_vertices(
    mesh: QuadMesh,
    vertex_distance_m: np.ndarray,
    surface_normals_at_centroids: np.ndarray,
    reference_areas: np.ndarray,
    tolerances,
    reference_turns: np.ndarray | None = None,
) -> VertexMetrics:
    """The vertex-only metrics (:class:`VertexMetrics`) of ``mesh``'s geometry;
    arguments as for :func:`measure`."""
    from .figures import face_figures

    ff = face_figures(
        mesh.face_points(), surface_normals_at_centroids, reference_areas, reference_turns
    )
    return vertex_metrics_of(ff, vertex_distance_m, tolerances)


def vertex_metrics_of(ff, vertex_distance_m: np.ndarray, tolerances) -> VertexMetrics:
    """:class:`VertexMetrics` of the faces' figures ``ff``
    (:class:`~fabshell.elements.figures.FaceFigures`) and the vertices' distances."""
    return VertexMetrics(
        surface_deviation_m=MetricValue(float(vertex_distance_m.max()), tolerances.surface_m, "m"),
        planarity_mm=MetricValue(float(ff.planarity_m.max() * 1e3), tolerances.planar_mm, "mm"),
        orientation_rad=MetricValue(float(ff.orientation_rad.max()), MAX_ORIENTATION_RAD, "rad"),
        area_ratio_min=float(ff.area_ratio.min()),
        edge_ratio_min=float(ff.edge_ratio.min()),
        corner_turn_min=float(ff.corner_turn.min()),
        darts_made=int(np.count_nonzero(ff.dart_made)),
    )


def measure(
    mesh: QuadMesh,
    element_vertices: np.ndarray,
    assignment,
    mold_vertices: np.ndarray,
    vertex_distance_m: np.ndarray,
    chord_distance_m: np.ndarray,
    surface_normals_at_centroids: np.ndarray,
    reference_areas: np.ndarray,
    tolerances,
    thickness_m: float,
    outline_only: bool = False,
    joints_built_m: float = 0.0,
    reference_turns: np.ndarray | None = None,
    trims_m: np.ndarray | None = None,
) -> Metrics:
    """All metrics from the final geometry.

    ``assignment``: a :class:`~fabshell.core.assignment.Assignment` (cluster and
    vertex correspondence of every element); ``outline_only``: measure the
    congruence on the bottom (panel outline) vertices, as for ``exact``
    bevels where only the outline repeats.
    ``vertex_distance_m (n,)``: each mesh vertex's distance to its design
    target (surface, or boundary curve); ``chord_distance_m``: distances of
    edge midpoints and face centroids to the surface;
    ``surface_normals_at_centroids (N, 3)``; ``reference_areas (N,)``: face
    areas after planarization; ``tolerances``: a
    :class:`~fabshell.params.Tolerances`; ``reference_turns (N,)``: each face's
    smallest :func:`corner_turns` after planarization (None: every face convex).  ``joints_built_m``: the nominal joint
    the element solids already leave (their setbacks; 0 for solids built
    without): the joints are measured beyond it
    (:func:`~fabshell.elements.joints.joints_open`); ``trims_m (N, 4)``: the
    elements' corner trims, which the joints' bearing is measured with.
    """
    from .figures import contact_figures, element_figures, face_figures

    V = element_vertices
    pairs = contacts(mesh)
    ef = element_figures(V, assignment, mold_vertices, outline_only, trims_m)
    cf = contact_figures(V, pairs, trims_m)
    ff = face_figures(
        mesh.face_points(), surface_normals_at_centroids, reference_areas, reference_turns
    )
    vm = vertex_metrics_of(ff, vertex_distance_m, tolerances)
    return metrics_of(
        ef, cf, vm, chord_distance_m, assignment, pairs, tolerances, thickness_m, joints_built_m
    )


def metrics_of(
    ef,
    cf,
    vm: VertexMetrics,
    chord_distance_m: np.ndarray,
    assignment,
    pairs: np.ndarray,
    tolerances,
    thickness_m: float,
    joints_built_m: float = 0.0,
) -> Metrics:
    """:class:`Metrics` of the elements' and contacts' figures ``ef``, ``cf``
    (:mod:`fabshell.elements.figures`) and the vertex metrics ``vm``; the other
    arguments as for :func:`measure`."""
    from .joints import joints_open

    tol = tolerances
    spread = volume_spread(ef.volume_m3, assignment.labels, assignment.k)
    cong = ef.congruence_m
    ang = cf.angle_rad
    J = cf.joints
    opened = joints_open(J, pairs, assignment, joints_built_m)
    has = ~np.isnan(opened)
    return Metrics(
        volume_spread=MetricValue(float(spread.max()), tol.volume_spread, "1"),
        congruence_error_mm=MetricValue(float(cong.max() * 1e3), tol.congruence_mm, "mm"),
        facing_deviation_rad=MetricValue(
            float(ang.max() / 2 if ang.size else 0.0), tol.facing_rad, "rad"
        ),
        joint_gap_mm=MetricValue(
            float(thickness_m * np.tan(ang.max()) * 1e3 if ang.size else 0.0), None, "mm"
        ),
        surface_deviation_m=vm.surface_deviation_m,
        chord_deviation_m=MetricValue(float(chord_distance_m.max()), None, "m"),
        planarity_mm=vm.planarity_mm,
        orientation_rad=vm.orientation_rad,
        area_ratio_min=vm.area_ratio_min,
        edge_ratio_min=vm.edge_ratio_min,
        corner_turn_min=vm.corner_turn_min,
        darts_made=vm.darts_made,
        per_element_congruence_mm=cong * 1e3,
        per_cluster_volume_spread=spread,
        folded_solids=int(np.count_nonzero(ef.folded)),
        joints_open_mm=MetricValue(
            float(opened[has].max() * 1e3) if has.any() else 0.0, tol.joint_open_mm, "mm"
        ),
        joints_bearing=MetricValue(
            float(J.bearing_min.min()) if len(pairs) else 1.0, tol.bearing_min, "1", at_least=True
        ),
    )
