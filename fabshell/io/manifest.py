"""The manifest: the package's description in plain JSON (SPEC section 9).

:func:`build_manifest` turns a :class:`~fabshell.pipeline.RunResult` into a
dict with the core keys of the SPEC (their meaning fixed, so that other
tools can read a package without fabshell) and the extras fabshell needs to
rebuild every file of the package from the manifest alone (mold vertices,
the design surface's knots and coefficients, the boundary curves).
:func:`load_manifest` reads one back and checks it.

``build_manifest`` is ~125 lines: one JSON document, its keys written in the
order SPEC section 9 lists them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InspectionError

SCHEMA = "fabshell.io.manifest/1"


def element_ids(n: int) -> list[str]:
    """``E0001 ...`` (more digits when there are 10,000 elements or more)."""
    w = max(4, len(str(n)))
    return [f"E{i + 1:0{w}d}" for i in range(n)]


def cluster_ids(k: int) -> list[str]:
    w = max(2, len(str(k)))
    return [f"M{i + 1:0{w}d}" for i in range(k)]


def cluster_order(labels: np.ndarray, k: int) -> np.ndarray:
    """New number of each cluster: largest set first, ties by first face (M01 = largest)."""
    sizes = np.bincount(labels, minlength=k)
    first = np.full(k, len(labels))
    np.minimum.at(first, labels, np.arange(len(labels)))
    order = np.lexsort((first, -sizes))  # order[i] = old id of new i
    new = np.empty(k, np.int64)
    new[order] = np.arange(k)
    return new


def side_kinds(mesh) -> list[list[str]]:
    """Per face and side: ``"contact"`` (a neighbour), ``"supported"`` (both ends
    are supports) or ``"free"`` (a free edge)."""
    from ..core.mesh import VertexTag

    sup = mesh.tags[mesh.faces] == VertexTag.SUPPORT  # (f, 4)
    ends = sup & np.roll(sup, -1, axis=1)  # side j runs from vertex j to j + 1
    kind = np.where(ends, "supported", "free")
    kind = np.where(mesh.face_neighbors >= 0, "contact", kind)
    return kind.tolist()


def joints_section(r, eids: list[str]) -> dict | None:
    """The joints measured on the final solids: a summary and one entry per contact
    (millimetres; the bearing the smaller of the two faces' fractions)."""
    J = r.joints
    if J is None:
        return None
    from ..elements.metrics import contacts

    pairs = contacts(r.optimized)
    has = ~np.isnan(J.gap_min_m)
    per = [
        {
            "a": eids[fa],
            "side_a": int(ja),
            "b": eids[fb],
            "side_b": int(jb),
            "gap_min_mm": None if np.isnan(g0) else float(g0 * 1e3),
            "gap_max_mm": None if np.isnan(g1) else float(g1 * 1e3),
            "bearing": float(bm),
            "depth_mm": float(dp * 1e3),
        }
        for (fa, ja, fb, jb), g0, g1, bm, dp in zip(
            pairs,
            J.gap_min_m,
            J.gap_max_m,
            J.bearing_min,
            J.depth_m if J.depth_m is not None else np.zeros(len(pairs)),
            strict=True,
        )
    ]
    prm = r.params
    gap_min = float(np.min(J.gap_min_m[has]) * 1e3) if has.any() else None
    gap_max = float(np.max(J.gap_max_m[has]) * 1e3) if has.any() else None
    bearing = float(J.bearing_min.min()) if len(per) else None
    # No overlap, the widest joint and the bearing are criteria (the search keeps
    # the last two, Metrics.joints_open / joints_bearing); the nodes are reported
    depth = J.depth_m if J.depth_m is not None else np.zeros(len(per))
    depth_max = float(depth.max() * 1e3) if len(depth) else None
    overlapping = int(np.sum(depth > prm.tol_overlap_um * 1e-6))
    failing = []
    if J.overlapping(prm.tol_overlap_um * 1e-6):
        failing.append("joints_overlap")
    tol = r.params.tolerances
    if tol.joint_open_mm is not None and gap_max is not None:
        if gap_max > prm.joint_mm + tol.joint_open_mm:
            failing.append("joints_open")
    if tol.bearing_min is not None and bearing is not None and bearing < tol.bearing_min:
        failing.append("joints_bearing")
    nodes = _node_overlaps(r, eids, prm.tol_overlap_um * 1e-6)
    return {
        "measured_on": "the element solids' side faces, after the setbacks",
        "joint_mm": prm.joint_mm,
        "tolerances": {
            "overlap_um": prm.tol_overlap_um,
            "widest_mm": None if tol.joint_open_mm is None else prm.joint_mm + tol.joint_open_mm,
            "bearing_min": tol.bearing_min,
        },
        "pass": not failing,
        "failing": failing,
        "setbacks_mm": {
            "min": float(r.slot_setbacks_m.min() * 1e3),
            "max": float(r.slot_setbacks_m.max() * 1e3),
        }
        if r.slot_setbacks_m is not None
        else None,
        "contacts": len(per),
        "gap_min_mm": gap_min,
        "gap_median_mm": float(np.median(0.5 * (J.gap_min_m + J.gap_max_m)[has]) * 1e3)
        if has.any()
        else None,
        "gap_max_mm": gap_max,
        "interpenetrating": overlapping,
        "depth_max_mm": depth_max,
        "bearing_min": bearing,
        "nodes": nodes,
        "per_contact": per,
    }


def _node_overlaps(r, eids: list[str], tol_m: float) -> dict:
    """Elements that meet at a mesh vertex only (no shared edge): the corner trims that
    keep them apart, how many pairs, how many still interpenetrate (part of the
    ``joints_overlap`` criterion), how deep, and those pairs (millimetres)."""
    from ..elements.metrics import vertex_pairs

    depth = r.joints.corner_depth_m
    if depth is None:
        return {"pairs": None, "interpenetrating": 0, "depth_max_mm": None, "overlapping": []}
    vp = vertex_pairs(r.optimized)
    bad = np.flatnonzero(depth > tol_m)
    slot_trims = r.molds.corner_trims_m
    trims = r.molds.element_trims()
    return {
        # the corners cut back so that they do not (elements.trims): mold corner
        # slots and element corners trimmed, the largest trim
        "trimmed_mold_corners": int(np.count_nonzero(slot_trims)) if slot_trims is not None else 0,
        "trimmed_element_corners": int(np.count_nonzero(trims)),
        "trim_max_mm": float(trims.max() * 1e3) if trims.size else 0.0,
        "pairs": len(vp),
        "interpenetrating": len(bad),
        "depth_max_mm": float(depth.max() * 1e3) if len(depth) else None,
        "overlapping": [
            {"a": eids[vp[i, 0]], "b": eids[vp[i, 2]], "depth_mm": float(depth[i] * 1e3)}
            for i in bad
        ],
    }


def build_manifest(r) -> dict:
    """The manifest dict of a run result (see module docstring)."""
    mesh = r.optimized
    a = r.search.assignment
    ms = r.molds
    k = a.k
    renum = cluster_order(a.labels, k)
    labels = renum[a.labels]
    cids = cluster_ids(k)
    eids = element_ids(mesh.n_faces)
    inv = np.argsort(renum)  # new -> old
    E = ms.elements
    nb = mesh.face_neighbors
    sides = side_kinds(mesh)
    trims = ms.element_trims()
    elements = []
    for f in range(mesh.n_faces):
        elements.append(
            {
                "id": eids[f],
                "face": f,
                "cluster": cids[labels[f]],
                "bottom": E.bottom[f].tolist(),
                "top": E.top[f].tolist(),
                "mold_transform": ms.transforms[f].tolist(),
                "mold_vertex_of": a.perm[f].tolist(),
                "flipped": bool(a.flipped[f]),
                "bevels_rad": E.bevels[f].tolist(),
                # each corner's trim at a node (elements.trims; the solid is the
                # 8 corners cut there), mm
                "trims_mm": (trims[f] * 1e3).tolist(),
                "neighbors": [eids[g] if g >= 0 else None for g in nb[f]],
                "sides": sides[f],
                "congruence_error_mm": float(r.metrics.per_element_congruence_mm[f]),
            }
        )
    members = [[] for _ in range(k)]
    for f in range(mesh.n_faces):
        members[labels[f]].append(eids[f])
    vol_spread = r.metrics.per_cluster_volume_spread
    clusters = []
    for c in range(k):
        old = inv[c]
        clusters.append(
            {
                "id": cids[c],
                "mold_file": f"molds/{cids[c]}.step",
                "mold_file_iges": f"molds/{cids[c]}.igs",
                "members": members[c],
                "count": len(members[c]),
                "bevels_rad": ms.bevels[old].tolist(),
                "mold_vertices": ms.molds[old].tolist(),
                "setbacks_mm": (r.slot_setbacks_m[old] * 1e3).tolist()
                if r.slot_setbacks_m is not None
                else None,
                "corner_trims_mm": (ms.corner_trims_m[old] * 1e3).tolist()
                if ms.corner_trims_m is not None
                else [0.0] * 4,
                "volume_spread": float(vol_spread[old]),
            }
        )
    metrics = r.metrics.to_dict()
    form_ok = True
    if r.form_kept is not None:
        # the planar shell's figures (SPEC section 7); the final shell's rise and ground
        fin = r.form_kept_final
        form_ok = r.form_kept.passed and (fin is None or fin.ground_passed)
        metrics["form_kept"] = r.form_kept.to_dict() | {
            "pass": form_ok,
            "final": None
            if fin is None
            else {
                "rise_kept": fin.rise_kept,
                "min_z_m": fin.min_z_m,
                "vertices_below_ground": int(fin.below_ground.size),
                "max_move_m": fin.max_move_m,
                "mean_move_m": fin.mean_move_m,
            },
        }
    joints = joints_section(r, eids)
    joints_ok = joints is None or joints["pass"]
    search = [rec.to_dict() for rec in r.search.records]
    sizes = sorted((len(m) for m in members), reverse=True)
    params = r.params.to_dict()
    src = dict(r.shell.source)
    ds = r.design
    manifest = {
        "schema": SCHEMA,
        "fabshell_version": __version__,
        "units": "m",
        "angle_units": "rad",
        "case": r.shell.name,
        "source": src,
        "parameters": params,
        "tolerances_used": {k2: v for k2, v in r.params.tolerances.__dict__.items()},
        "N": mesh.n_faces,
        "k": k,
        "reduction": 1.0 - k / mesh.n_faces,
        "set_sizes": sizes,
        "k_established": r.search.established,
        "k_final_pass": r.search.extra.get("final_pass"),
        "k_search_paths": r.search.extra.get("paths"),
        # the search's k whose package missed a tolerance, and what (None: not so)
        "k_stepped_back_from": r.search.extra.get("stepped_back_from"),
        # a search resumed from an earlier one's journal (--resume): what it replayed
        "k_search_resumed": _resumed(r.search.journal),
        "feasible": bool(r.metrics.feasible and form_ok and joints_ok),
        "failing": list(
            dict.fromkeys(  # joints_open / joints_bearing: in both, once
                r.metrics.failing()
                + ([] if form_ok else ["form_kept"])
                + (joints["failing"] if joints else [])
            )
        ),
        "metrics": metrics,
        "joints": joints,
        "mean_edge_length_m": r.stage.relaxed.mesh.mean_edge_length()
        if r.stage and r.stage.relaxed
        else mesh.mean_edge_length(),
        "thickness_m": r.params.thickness_m,
        "symmetry": r.symmetry.to_dict(),
        "design_surface": {
            "kind": "bspline height field z = h(x, y), degree 3",
            "knots_x": ds.surface.tx.tolist(),
            "knots_y": ds.surface.ty.tolist(),
            "coefficients": ds.surface.coef.tolist(),
            "fit_max_deviation_m": r.surface_fit_occ_m,
            "boundary_curves": [
                {
                    "vertices": c.vertex_ids.tolist(),
                    "supported": c.supported,
                    "closed": c.closed,
                    "degree": int(c.spline.k),
                    "knots": np.asarray(c.spline.t).tolist(),
                    "poles": np.asarray(c.spline.c).tolist(),
                }
                for c in ds.curves
            ],
        },
        "optimized_mesh": {
            "vertices": mesh.vertices.tolist(),
            "faces": mesh.faces.tolist(),
            "tags": mesh.tags.tolist(),
        },
        "search": search,
        "polish": r.polish,
        "fairing": None if r.fairing is None else r.fairing.to_dict(),
        "clusters": clusters,
        "elements": elements,
        "timings_s": r.timings_s,
    }
    return manifest


def load_manifest(path: str | Path) -> dict:
    """Read a manifest and check its schema and core keys."""
    path = Path(path)
    if path.is_dir():
        path = path / "manifest.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InspectionError(f"cannot read {path}: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise InspectionError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from exc
    if doc.get("schema") != SCHEMA:
        raise InspectionError(f"{path}: schema is {doc.get('schema')!r}, expected {SCHEMA!r}")
    for key in ("k", "metrics", "clusters", "elements", "parameters", "search"):
        if key not in doc:
            raise InspectionError(f"{path}: the manifest has no {key!r}")
    return doc


def _resumed(journal) -> dict | None:
    """What a resumed search took from its journal (None: not resumed)."""
    if journal is None or not journal.summary()["journal_attempts"]:
        return None
    return journal.summary() | {"journal": journal.source}


def warm_start_from_manifest(doc: dict, source: str):
    """A package's answer as a :class:`~fabshell.search.WarmStart` (sets, vertex order of
    every element in its mold, vertices, mold bevels), for a search to start from."""
    from ..search import WarmStart

    try:
        index = {c["id"]: i for i, c in enumerate(doc["clusters"])}
        elements = sorted(doc["elements"], key=lambda e: e["face"])
        labels = np.array([index[e["cluster"]] for e in elements], np.int64)
        perm = np.array([e["mold_vertex_of"] for e in elements], np.int64)
        bevels = np.array([c["bevels_rad"] for c in doc["clusters"]], float)
        mesh = doc["optimized_mesh"]
        vertices = np.array(mesh["vertices"], float)
        faces = np.array(mesh["faces"], np.int64)
    except (KeyError, TypeError, ValueError) as exc:
        raise InspectionError(f"{source}: the manifest cannot start a search ({exc})") from exc
    if perm.shape != (len(elements), 4) or bevels.shape != (len(doc["clusters"]), 4):
        raise InspectionError(f"{source}: mold_vertex_of or bevels_rad are not 4 per element/mold")
    fairing = doc.get("fairing")
    faired = bool(fairing.get("applied")) if isinstance(fairing, dict) else None
    return WarmStart(labels, perm, vertices, bevels, source, faces, faired)
