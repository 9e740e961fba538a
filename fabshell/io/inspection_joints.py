"""``fabshell inspect``: the joints re-measured on the solids read back, and the
volume OCCT finds common to neighbours and to elements meeting at a vertex."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InspectionError
from ..params import manifest_processes
from .inspection import Check, Inspection, _agree, _failed


def _check_joints(
    ins: Inspection,
    folder: Path,
    man: dict,
    brep,
    assembly=None,
) -> None:
    """The joints re-measured on the solids read back (their B-rep vertices) against
    the manifest's, contact by contact (``brep``: the
    :class:`~fabshell.io.inspection.BRepRead` of the solids, their trims as measured
    on them); with ``assembly`` (the
    :class:`~fabshell.cad.read.StepFile` already read), the volume OCCT finds common
    to each pair of neighbours."""
    from ..elements.joints import contact_joints

    J0 = man["joints"]
    per = J0["per_contact"]
    names = sorted(brep.faces)
    index = {n: i for i, n in enumerate(names)}
    measured = [c for c in per if c["a"] in index and c["b"] in index]
    if names:
        V = np.stack([brep.vertices[n] for n in names])
        T = np.stack([brep.trims_m(n) for n in names])
        pairs = np.array(
            [(index[c["a"]], c["side_a"], index[c["b"]], c["side_b"]) for c in measured]
        ).reshape(-1, 4)
        J = contact_joints(V, pairs, trims_m=T)
    disagree = []
    for i, c in enumerate(measured):
        for key, value in (("gap_min_mm", J.gap_min_m[i]), ("gap_max_mm", J.gap_max_m[i])):
            rec = c[key]
            if (rec is None) != bool(np.isnan(value)) or (
                rec is not None and abs(value * 1e3 - rec) > 1e-3
            ):
                disagree.append(f"{c['a']}/{c['b']} {key}")
        if abs(J.bearing_min[i] - c["bearing"]) > 1e-6:
            disagree.append(f"{c['a']}/{c['b']} bearing")
    missing = len(per) - len(measured)
    has = ~np.isnan(J.gap_min_m) if measured else np.zeros(0, bool)
    tol = J0.get("tolerances") or {}
    overlap_mm = tol.get("overlap_um", np.inf) * 1e-3
    for name, value, key, limit, within in (
        (
            "joints: smallest gap, mm (B-rep vertices)",
            J.gap_min_m[has].min() * 1e3 if has.any() else None,
            "gap_min_mm",
            -overlap_mm,
            lambda v, lim: v >= lim,
        ),
        (
            "joints: widest gap, mm (B-rep vertices)",
            J.gap_max_m[has].max() * 1e3 if has.any() else None,
            "gap_max_mm",
            tol.get("widest_mm"),
            lambda v, lim: v <= lim,
        ),
        (
            "joints: deepest interpenetration of neighbours, mm (B-rep vertices)",
            float(J.depth_m.max() * 1e3) if measured else None,
            "depth_max_mm",
            overlap_mm,
            lambda v, lim: v <= lim,
        ),
        (
            "joints: smallest bearing fraction (B-rep vertices)",
            float(J.bearing_min.min()) if measured else None,
            "bearing_min",
            tol.get("bearing_min"),
            lambda v, lim: v >= lim,
        ),
    ):
        # as the manifest says, to 1e-6 mm (the files' round-off)
        ok = value is not None and J0.get(key) is not None and _agree(float(value), J0[key], 1.0)
        ok = ok and (limit is None or not np.isfinite(limit) or within(float(value), limit))
        note = ""
        if missing:
            ok, note = False, f"{missing} contacts not measured"
        elif disagree:
            ok, note = (
                False,
                f"{len(disagree)} disagree with the manifest: {', '.join(disagree[:3])}",
            )
        shown = None if limit is None or not np.isfinite(limit) else float(limit)
        ins.checks.append(
            Check(
                name,
                "not measured" if value is None else float(value),
                J0.get(key),
                shown,
                ok,
                note,
            )
        )
    pairs_named = [(c["a"], c["b"]) for c in per]
    corner_pairs = _vertex_pairs(folder, man, set(pairs_named))
    _check_nodes(ins, J0.get("nodes"), brep, corner_pairs, overlap_mm)
    if assembly is None:
        return
    try:
        vol = (
            assembly.overlap_volumes_mm3(pairs_named + corner_pairs, manifest_processes(man)) * 1e-3
        )
    except (InspectionError, KeyError) as exc:
        _failed(ins, "joints: volume common to neighbours, cm3 (OCCT common)", exc)
        return
    vol, corner = vol[: len(pairs_named)], vol[len(pairs_named) :]
    over = int(np.sum(vol > 1e-3))  # more than 1 mm^3
    worst = int(np.argmax(vol)) if len(vol) else None
    ins.checks.append(
        Check(
            "joints: volume common to neighbours, cm3 (OCCT common)",
            float(vol.max()) if len(vol) else 0.0,
            None,
            None,
            # the joints are set back so that none is negative: OCCT's common of
            # neighbours is empty (at most 1 mm3, round-off of the booleans)
            over == 0 or not J0.get("tolerances"),
            f"{over} of {len(vol)} contacts overlap more than 1 mm3, {vol.sum():.4g} cm3 in all"
            + (f"; largest {per[worst]['a']}/{per[worst]['b']}" if over else ""),
        )
    )
    n_over = int(np.sum(corner > 1e-3))
    ins.checks.append(
        Check(
            "elements meeting at a vertex only: volume common, cm3 (OCCT common)",
            float(corner.max()) if len(corner) else 0.0,
            None,
            None,
            True,  # reported: the setbacks do not reach it (docs/metrics.md, joints)
            f"{n_over} of {len(corner)} pairs overlap more than 1 mm3, {corner.sum():.4g} cm3 in all"
            + (
                f"; largest {corner_pairs[int(np.argmax(corner))][0]}/"
                f"{corner_pairs[int(np.argmax(corner))][1]} (reported, not yet prevented)"
                if n_over
                else ""
            ),
        )
    )


def _check_nodes(ins: Inspection, nodes: dict | None, brep, pairs: list, overlap_mm: float) -> None:
    """How deep the elements meeting at a vertex only interpenetrate, re-measured on
    their B-rep vertices with their corner trims as measured there, against the
    manifest's ``joints.nodes``."""
    from ..elements.trims import body_depths_trimmed

    name = "elements meeting at a vertex only: deepest interpenetration, mm (B-rep vertices)"
    known = [(a, b) for a, b in pairs if a in brep.vertices and b in brep.vertices]
    if not known or not nodes or nodes.get("depth_max_mm") is None:
        ins.checks.append(Check(name, "not measured", None, None, not known, ""))
        return
    names = sorted({n for p in known for n in p})
    index = {n: i for i, n in enumerate(names)}
    V = np.stack([brep.vertices[n] for n in names])
    T = np.stack([brep.trims_m(n) for n in names])
    ia = np.array([index[a] for a, _ in known])
    ib = np.array([index[b] for _, b in known])
    depth = body_depths_trimmed(V, T, ia, ib) * 1e3
    over = int(np.sum(depth > overlap_mm))
    worst = int(np.argmax(depth))
    trimmed = int(np.count_nonzero(T > 1e-9))
    ins.checks.append(
        Check(
            name,
            float(depth.max()),
            nodes["depth_max_mm"],
            overlap_mm,
            # as the manifest says (to 1e-6 mm: the file's round-off) and within the
            # overlap tolerance, as for neighbours
            _agree(float(depth.max()), nodes["depth_max_mm"], 1.0)
            and over == nodes.get("interpenetrating")
            and over == 0,
            f"{over} of {len(known)} pairs overlap"
            + (f", deepest {known[worst][0]}/{known[worst][1]}" if over else "")
            + f"; {trimmed} element corners trimmed (measured on the solids)",
        )
    )


def _vertex_pairs(folder: Path, man: dict, contacts: set) -> list[tuple[str, str]]:
    """Pairs of elements whose faces share a vertex of ``mesh/planar.obj`` but no edge."""
    from .obj import read_obj

    try:
        faces = read_obj(folder / "mesh" / "planar.obj").faces
    except Exception:  # no mesh: no pairs to add (the mesh rows say why)
        return []
    by_vertex: dict[int, list[str]] = {}
    for e in man["elements"]:
        for v in faces[e["face"]]:
            by_vertex.setdefault(int(v), []).append(e["id"])
    out = set()
    for ids in by_vertex.values():
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                pair = tuple(sorted((a, b)))
                if pair not in contacts and (pair[1], pair[0]) not in contacts:
                    out.add(pair)
    return sorted(out)
