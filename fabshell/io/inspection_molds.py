"""``fabshell inspect``: each mold file read back (in the run's ``workers``
processes) and every element congruent to its mold, measured on the B-rep."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..elements.trims import mold_trims_m, nominal_corners
from ..errors import InspectionError
from ..params import manifest_processes
from .inspection import (
    MM,
    Check,
    Inspection,
    _kabsch_error,
    _measured,
    _solid_points,
    _worst,
)


def _in_mold_order(points: np.ndarray, order, flipped: bool) -> np.ndarray:
    """An element's 16 trimmed points ``(16, 3)`` (:func:`_solid_points`) in its mold's
    order: mold corner j is element corner ``order[j]``, top and bottom swapped for a
    flipped element, and each corner's two cut points swapped where the element runs
    round the other way (its ``a`` point, towards corner j - 1, is the mold's ``b``)."""
    order = np.asarray(order)
    same_way = (order[1] - order[0]) % 4 == 1
    first, second = (0, 1) if same_way else (1, 0)
    rings = []
    for ring in (points[:8], points[8:]):
        rings.append(np.stack([ring[2 * order + first], ring[2 * order + second]], axis=1))
    bottom, top = (r.reshape(8, 3) for r in rings)
    return np.vstack([top, bottom] if flipped else [bottom, top])


def _read_molds(shared, lo: int, hi: int) -> list:
    """The solids of mold files ``lo..hi-1`` of ``shared = (folder, clusters)``, each
    a list of :class:`~fabshell.cad.read.SolidRead` or None when missing or unreadable."""
    from ..cad.read import read_step_solids

    folder, clusters = shared
    out = []
    for c in clusters[lo:hi]:
        try:
            out.append(read_step_solids(folder / c["mold_file"], faces=False))
        except InspectionError:
            out.append(None)
    return out


def _check_molds(ins: Inspection, folder: Path, man: dict, els: dict, brep) -> dict[str, float]:
    """Every mold file one valid solid with the manifest's mold vertices; every element
    congruent to its mold (B-rep vertices, its trimmed corners' cut points among
    them): ``{mold id: B-rep volume m^3}``."""
    from ..core.forked import map_ranges

    worst = 0.0
    problems: list[str] = []
    mismatch: dict[str, float] = {}
    unmeasured: list[str] = []
    mold_volumes: dict[str, float] = {}
    worst_cut: tuple[str | None, float] = (None, 0.0)
    clusters = man["clusters"]
    shared = (folder, clusters)
    read = map_ranges(_read_molds, shared, len(clusters), manifest_processes(man))
    for c, ms in zip(clusters, (ms for part in read for ms in part), strict=True):
        if ms is None:
            problems.append(f"{c['id']}: {c['mold_file']} missing or unreadable")
            unmeasured += c["members"]
            continue
        if len(ms) != 1 or not ms[0].valid:
            problems.append(
                f"{c['id']}: {len(ms)} solids" if len(ms) != 1 else f"{c['id']}: invalid"
            )
            if len(ms) != 1:
                unmeasured += c["members"]
                continue
        mold_volumes[c["id"]] = ms[0].volume_mm3 * MM**3
        points, dist, same = _solid_points(
            ms[0].vertices_mm * MM, np.array(c["mold_vertices"]), mold_trims_m(c)
        )
        if not same:
            mismatch[c["id"]] = dist
        M = nominal_corners(points[None])[0]
        for eid in c["members"]:
            if eid not in brep.points:
                unmeasured.append(eid)
                continue
            e = els[eid]
            # the corners (as the run measures the congruence), a trimmed one found
            # again from its edges; and every point of the solid, the cuts included
            V = brep.vertices[eid]
            order = e["mold_vertex_of"]
            b, tp = V[:4][order], V[4:][order]
            target = np.vstack([tp, b]) if e.get("flipped") else np.vstack([b, tp])
            worst = max(worst, _kabsch_error(M, target))
            cuts = _kabsch_error(points, _in_mold_order(brep.points[eid], order, e.get("flipped")))
            if cuts > worst_cut[1]:
                worst_cut = (eid, cuts)
    ins.checks.append(
        Check(
            "mold files: one valid solid each",
            "yes" if not problems else "no",
            None,
            None,
            not problems,
            "; ".join(problems[:4]),
        )
    )
    ins.checks.append(
        Check(
            "mold files: largest vertex distance to the manifest, mm",
            max(mismatch.values(), default=0.0) * 1e3,
            0.0,
            1e-3,
            not mismatch,
            _worst(mismatch),
        )
    )
    row = _measured(
        "congruence to the mold, mm (B-rep vertices)",
        worst * 1e3,
        man["metrics"]["congruence_error_mm"],
    )
    tol = man["metrics"]["congruence_error_mm"]["tolerance"]
    if worst_cut[0] is not None and tol is not None and worst_cut[1] * 1e3 > tol:
        row.passed = False
        row.note = f"{worst_cut[0]}: a vertex {worst_cut[1] * 1e3:.3g} mm from its mold's"
    if unmeasured:  # an element that could not be measured is not congruent by default
        row.passed = False
        row.note = f"{len(unmeasured)} elements not measured: {', '.join(sorted(unmeasured)[:5])}"
    ins.checks.append(row)
    return mold_volumes
