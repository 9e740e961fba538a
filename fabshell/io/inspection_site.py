"""``fabshell inspect``: ``site/setting_out.csv`` against the solids read back."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..core.site import SiteFrame
from .inspection import Check, Inspection

# The CSV's coordinates are written to 0.1 mm
WRITTEN_M = 0.5e-4


def _check_setting_out(ins: Inspection, folder: Path, man: dict, brep_vertices: dict) -> None:
    """Every element's eight corners in ``setting_out.csv``, taken back from the site
    frame of the manifest's parameters to the plan, against the vertices of its
    solid in ``assembly.step`` (to the 0.1 mm they are written to), and the plan
    columns against the same."""
    name = "site/setting_out.csv against the solids (site frame)"
    frame = SiteFrame.of_parameters(man["parameters"])
    with open(folder / "site" / "setting_out.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    # the CSV's (face, corner) -> the solid's vertex: bottom 1-4 are 0-3, top 1-4 are 4-7
    order = {(f, str(c + 1)): 4 * i + c for i, f in enumerate(("bottom", "top")) for c in range(4)}
    corners: dict[str, np.ndarray] = {}
    problems: list[str] = []
    for r in rows:
        j = order.get((r["face"], r["corner"]))
        V = corners.setdefault(r["element"], np.full((2, 8, 3), np.nan))
        if j is None:
            problems.append(f"{r['element']}: no corner {r['face']} {r['corner']}")
            continue
        V[0, j] = [float(r[k]) for k in ("E_m", "N_m", "H_m")]
        V[1, j] = [float(r[k]) for k in ("x_m", "y_m", "z_m")]
    worst = 0.0
    for e in man["elements"]:
        V = corners.pop(e["id"], None)
        B = brep_vertices.get(e["id"])
        if V is None or np.isnan(V).any():
            problems.append(f"{e['id']}: not every corner has a row")
            continue
        if B is None:
            problems.append(f"{e['id']}: no solid read to compare with")
            continue
        err = max(
            np.linalg.norm(frame.to_plan(V[0]) - B, axis=1).max(),
            np.linalg.norm(V[1] - B, axis=1).max(),
        )
        worst = max(worst, float(err))
        if err > WRITTEN_M * np.sqrt(3) + 1e-9:
            problems.append(f"{e['id']}: a corner {err * 1e3:.3f} mm from its solid's")
    problems += [f"{eid}: not an element of the manifest" for eid in corners]
    ins.checks.append(
        Check(
            name,
            len(problems),
            0,
            None,
            not problems,
            "; ".join(problems[:4])
            or f"{len(man['elements'])} elements x 8 corners, worst {worst * 1e3:.3f} mm; "
            + frame.describe(),
        )
    )
