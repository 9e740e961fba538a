"""``fabshell inspect``: ``assembly.3dm`` read back with rhino3dm against the manifest."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..elements.trims import element_trims_m
from .inspection import MM, Check, Inspection, _solid_points, _worst


def _check_3dm(ins: Inspection, folder: Path, man: dict) -> None:
    """One valid closed polysurface per element in ``assembly.3dm``, named as in the
    manifest, on its mold's layer (``elements::Mxx``), in millimetres, with the
    manifest's vertices and corner trims (to 1e-6 m); the row names the elements
    that differ."""
    from ..cad.rhino import read_3dm_solids

    units, solids = read_3dm_solids(folder / "assembly.3dm")
    els = {e["id"]: e for e in man["elements"]}
    problems: list[str] = []
    if units != "Millimeters":
        problems.append(f"model units {units}, not millimetres")
    names = [s["name"] for s in solids]
    missing = sorted(set(els) - set(names))
    extra = sorted(set(names) - set(els))
    if missing:
        problems.append(f"missing {missing[:5]}")
    if extra:
        problems.append(f"not in the manifest {extra[:5]}")
    bad = [s["name"] for s in solids if not (s["valid"] and s["closed"])]
    if bad:
        problems.append(f"not valid closed solids: {bad[:5]}")
    wrong_layer = [
        s["name"]
        for s in solids
        if s["name"] in els and s["layer"] != f"elements::{els[s['name']]['cluster']}"
    ]
    if wrong_layer:
        problems.append(f"not on their mold's layer: {wrong_layer[:5]}")
    moved: dict[str, float] = {}
    worst = 0.0
    for s in solids:
        e = els.get(s["name"])
        if e is None:
            continue
        V = np.vstack([e["bottom"], e["top"]])
        _, dist, same = _solid_points(s["vertices_mm"] * MM, V, element_trims_m(e))
        worst = max(worst, dist)
        if not same:
            moved[s["name"]] = dist
    if moved:
        problems.append(f"vertices differ from the manifest: {_worst(moved)}")
    ins.checks.append(
        Check(
            "solids in assembly.3dm (rhino3dm)",
            len(solids),
            len(els),
            None,
            not problems,
            "; ".join(problems)
            or f"valid closed polysurfaces on their molds' layers, mm; vertices within {worst / MM:.1e} mm",
        )
    )
