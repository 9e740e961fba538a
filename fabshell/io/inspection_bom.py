"""``fabshell inspect``: ``bom.csv`` against the solids read back."""

from __future__ import annotations

from pathlib import Path

from .inspection import Check, Inspection


def _check_bom(
    ins: Inspection, folder: Path, man: dict, mold_volumes: dict, element_volumes: dict
) -> None:
    """``bom.csv`` against the re-read solids: every mold's row (count, element ids,
    volume and mass of one element, totals), and the rows' counts against the
    shell's elements."""
    from .bom import read_bom

    rows = read_bom(folder / "bom.csv")
    counted = sum(int(r["count"]) for r in rows.values() if r["count"].isdigit())
    density = float(man["parameters"]["density_kg_m3"])
    problems: list[str] = []

    def close(written: str, value: float, decimals: int) -> bool:
        return abs(float(written) - value) <= 0.5 * 10.0**-decimals + 1e-6 * abs(value)

    for c in man["clusters"]:
        r = rows.pop(c["id"], None)
        if r is None:
            problems.append(f"{c['id']}: no row")
            continue
        n = len(c["members"])
        read = sum(1 for m in c["members"] if m in element_volumes)
        if int(r["count"]) != n or (element_volumes and read != n):
            problems.append(f"{c['id']}: count {r['count']}, {n} members, {read} solids read")
        if set(r["element_ids"].split()) != set(c["members"]):
            problems.append(f"{c['id']}: element_ids are not its members")
        vol = mold_volumes.get(c["id"])
        if vol is None:
            problems.append(f"{c['id']}: no mold solid to compare with")
            continue
        for column, value, decimals in (
            ("volume_m3", vol, 6),
            ("mass_kg", vol * density, 3),
            ("total_volume_m3", vol * n, 6),
            ("total_mass_kg", vol * n * density, 3),
        ):
            if not close(r[column], value, decimals):
                problems.append(f"{c['id']}: {column} {r[column]}, measured {value:.{decimals}f}")
    if counted != len(man["elements"]):
        problems.append(f"the rows count {counted} elements, the shell has {len(man['elements'])}")
    problems += [f"{m}: not a mold of the manifest" for m in rows]
    ins.checks.append(
        Check(
            "bom.csv against the solids (counts, volumes, masses)",
            len(problems),
            0,
            None,
            not problems,
            "; ".join(problems[:4]) or f"{len(man['clusters'])} molds agree, {counted} elements",
        )
    )
