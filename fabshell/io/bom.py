"""The bill of materials, ``bom.csv``: one row per mold, nothing else.

Columns: ``mold, count, area_m2, volume_m3, mass_kg, total_volume_m3,
total_mass_kg, element_ids`` (area: the mold's bottom face; volume and mass
of one element; totals over the mold's elements; mass at the run's
``density_kg_m3``).  The shell's totals are not a row (a spreadsheet's column
sum would count them twice): ``report/summary.md`` gives them.
:func:`read_bom` reads one back for ``fabshell inspect``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..elements.trims import bottom_area, mold_trims_m, solid_volumes
from ..errors import InspectionError

COLUMNS = (
    "mold",
    "count",
    "area_m2",
    "volume_m3",
    "mass_kg",
    "total_volume_m3",
    "total_mass_kg",
    "element_ids",
)


def write_bom(path: Path, manifest: dict, density_kg_m3: float) -> None:
    """One row per mold: count, element ids, area and volume of one element, mass, totals."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(list(COLUMNS))
        for c in manifest["clusters"]:
            V = np.array(c["mold_vertices"])
            trims = mold_trims_m(c)
            area = bottom_area(V, trims)  # the bottom face, its corners trimmed
            vol = float(solid_volumes(V[None], None if trims is None else trims[None])[0])
            n = c["count"]
            w.writerow(
                [
                    c["id"],
                    n,
                    f"{area:.6f}",
                    f"{vol:.6f}",
                    f"{vol * density_kg_m3:.3f}",
                    f"{vol * n:.6f}",
                    f"{vol * n * density_kg_m3:.3f}",
                    " ".join(c["members"]),
                ]
            )


def read_bom(path: str | Path) -> dict[str, dict[str, str]]:
    """``{mold id: {column: text}}`` from a ``bom.csv``."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise InspectionError(f"cannot read {path}: {exc.strerror or exc}") from exc
    if not rows or set(COLUMNS) - set(rows[0]):
        raise InspectionError(f"{path}: not a bill of materials (columns {', '.join(COLUMNS)})")
    out = {}
    for r in rows:
        if r["mold"] in out:
            raise InspectionError(f"{path}: mold {r['mold']} has two rows")
        out[r["mold"]] = r
    return out
