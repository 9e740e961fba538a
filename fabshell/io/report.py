"""Reports a person looks at: plots and ``summary.md``, made from the manifest alone.

Because they read only ``manifest.json``, ``fabshell report DIR`` rebuilds
them for any existing package.  Images are PNG files from matplotlib (the
Agg back end, no screen needed):

* ``clusters_top.png`` -- the shell from above, each element coloured by
  its mold (the paper's Figs. 7, 9 and 13), the same colours as in
  ``assembly.step``;
* ``search_curves.png`` -- volume spread, facing deviation, surface
  deviation and congruence error of every k the search tried, with the
  tolerance lines (the paper's Figs. 10-12);
* ``set_sizes.png`` -- elements per mold;
* ``view_3d.png`` -- a 3D view of the elements;
* ``summary.md`` -- the page to read first.

``summary_markdown`` is ~160 lines: one page whose paragraphs follow the
manifest's sections in order.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import numpy as np

from ..core.colours import cluster_colours

FIGSIZE = (9.0, 7.0)
DPI = 100


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _colour_map(man: dict) -> dict[str, tuple]:
    cols = cluster_colours(len(man["clusters"]))
    return {c["id"]: cols[i] for i, c in enumerate(man["clusters"])}


def plot_clusters_top(man: dict, path: Path) -> None:
    from matplotlib.collections import PolyCollection

    plt = _plt()
    colours = _colour_map(man)
    polys = [np.array(e["bottom"])[:, :2] for e in man["elements"]]
    fc = [colours[e["cluster"]] for e in man["elements"]]
    fig, ax = plt.subplots(figsize=FIGSIZE, dpi=DPI)
    ax.add_collection(PolyCollection(polys, facecolors=fc, edgecolors="k", linewidths=0.3))
    if len(man["elements"]) <= 800:
        for e, p in zip(man["elements"], polys, strict=True):
            c = p.mean(axis=0)
            ax.text(
                c[0],
                c[1],
                e["cluster"][1:],
                ha="center",
                va="center",
                fontsize=5 if len(polys) > 200 else 7,
            )
    ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_title(
        f"{man['case']}: {man['N']} elements from {man['k']} molds (top view, colour = mold)"
    )
    _save(plt, fig, path)


SEARCH_METRICS = [
    ("volume_spread", "volume spread (paper's similarity error)", ""),
    ("facing_deviation_rad", "facing deviation", "rad"),
    ("surface_deviation_m", "surface deviation", "m"),
    ("congruence_error_mm", "congruence error", "mm"),
]


def _measured(rec: dict) -> bool:
    """Whether a search record has the metrics of its solids (not: given up early,
    or degenerate elements, which record only the optimizer's values, or failed
    on its vertices alone, which records only the metrics of its vertices)."""
    return bool(rec.get("metrics")) and "volume_spread" in rec["metrics"]


def _path(record: dict) -> int:
    """Which search path a record of the manifest's search is from (its note says
    "path N: ..." from the second on)."""
    m = re.match(r"path (\d+): ", record.get("note") or "")
    return int(m.group(1)) if m else 1


def _best_path(man: dict) -> int:
    """The search path the answer is from (1 with one path)."""
    return next((p["path"] for p in man.get("k_search_paths") or [] if p["best"]), 1)


def _answer_line(man: dict, key: str) -> list[tuple[int, float]]:
    """``(k, metric)`` of the feasible records of the path the answer is from, by k:
    the line of the search curves (with several paths the others' points are shown,
    not joined)."""
    best = _best_path(man)
    return sorted(
        (r["k"], r["metrics"][key])
        for r in man["search"]
        if r["feasible"] and key in (r.get("metrics") or {}) and _path(r) == best
    )


def plot_search_curves(man: dict, path: Path) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 8.0), dpi=DPI)
    n_paths = len(man.get("k_search_paths") or [])
    best = _best_path(man)
    for ax, (key, label, unit) in zip(axes.ravel(), SEARCH_METRICS, strict=True):
        # an attempt failed on its vertices alone has its surface deviation
        recs = [r for r in man["search"] if key in (r.get("metrics") or {})]
        for feas, colour, name in (
            (True, "tab:green", "all tolerances met"),
            (False, "tab:red", "not met"),
        ):
            ks = [r["k"] for r in recs if r["feasible"] == feas]
            vs = [r["metrics"][key] for r in recs if r["feasible"] == feas]
            if ks:
                ax.scatter(ks, vs, s=14, c=colour, label=name, alpha=0.75, zorder=3)
        feas_pts = _answer_line(man, key)
        if feas_pts:
            ax.plot(
                *zip(*feas_pts, strict=True),
                c="tab:green",
                lw=0.8,
                alpha=0.6,
                label=f"path {best} (the answer's)" if n_paths > 1 else None,
            )
        tol = man["metrics"].get(key, {}).get("tolerance")
        if tol is not None:
            ax.axhline(tol, c="k", ls="--", lw=1.0, label=f"tolerance {tol:g} {unit}")
        ax.axvline(man["k"], c="tab:blue", ls=":", lw=1.0, label=f"k_min = {man['k']}")
        ax.set_xlabel("k (number of molds)")
        ax.set_ylabel(f"{label}" + (f", {unit}" if unit else ""))
        vals = [r["metrics"][key] for r in recs]
        if vals and min(vals) > 0 and max(vals) / max(min(vals), 1e-300) > 100:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    unmeasured = sum(not _measured(r) for r in man["search"])
    on_vertices = sum(
        not _measured(r) and "surface_deviation_m" in (r.get("metrics") or {})
        for r in man["search"]
    )
    note = ""
    if unmeasured:
        note = f"\n({unmeasured} attempts without measured solids, not shown"
        if on_vertices:
            note += f" but for the {on_vertices} failed on their vertices, on the surface panel"
        note += ")"
    if n_paths > 1:
        note += f"\n({n_paths} search paths; k_min from path {best})"
    fig.suptitle(f"{man['case']}: every k the search tried{note}")
    _save(plt, fig, path)


def plot_set_sizes(man: dict, path: Path) -> None:
    plt = _plt()
    colours = _colour_map(man)
    ids = [c["id"] for c in man["clusters"]]
    counts = [c["count"] for c in man["clusters"]]
    fig, ax = plt.subplots(figsize=FIGSIZE, dpi=DPI)
    ax.bar(range(len(ids)), counts, color=[colours[i] for i in ids], edgecolor="k", linewidth=0.3)
    if len(ids) <= 60:
        ax.set_xticks(range(len(ids)))
        ax.set_xticklabels(ids, rotation=90, fontsize=7)
    ax.set_xlabel("mold")
    ax.set_ylabel("elements cast from it")
    ax.set_title(f"{man['case']}: set sizes (largest {max(counts)}, smallest {min(counts)})")
    _save(plt, fig, path)


def plot_view_3d(man: dict, path: Path) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plt = _plt()
    colours = _colour_map(man)
    fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
    ax = fig.add_subplot(111, projection="3d")
    tops = [np.array(e["top"]) for e in man["elements"]]
    ax.add_collection3d(
        Poly3DCollection(
            tops,
            facecolors=[colours[e["cluster"]] for e in man["elements"]],
            edgecolors="k",
            linewidths=0.2,
        )
    )
    P = np.concatenate(tops)
    lo, hi = P.min(axis=0), P.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(ext / ext.max()))  # true proportions
    ax.view_init(elev=28, azim=-60)
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_zlabel("z, m")
    ax.set_title(f"{man['case']}: elements (top faces), colour = mold")
    _save(plt, fig, path)


_METRIC_OF = {
    "congruence": "congruence_error_mm",
    "planarity": "planarity_mm",
    "surface": "surface_deviation_m",
    "facing": "facing_deviation_rad",
    "volume": "volume_spread",
    "area": "degenerate faces",
}


def binding_tolerance(man: dict) -> str:
    """Which tolerance stopped k from going lower: among the failed attempts below the
    final k, the tolerance the optimizer missed by the most, most often."""
    k = man["k"]
    if not man["feasible"]:

        def missed(n: str) -> str:
            m = man["metrics"].get(n)
            if m is None or m.get("tolerance") is None:
                return n
            # a lower bound (the bearing) is missed from below
            op = ">" if m["value"] > m["tolerance"] else "<"
            return f"{n} ({m['value']:.4g} {op} {m['tolerance']:g})"

        failing = ", ".join(missed(n) for n in man["failing"])
        return f"none could be met: at the best k found ({k}) these still fail: {failing}"
    fails = Counter()
    tried = 0
    for r in man["search"]:
        if r["feasible"] or r["k"] >= k:
            continue
        tried += 1
        b = r.get("binding")
        if b:
            fails[_METRIC_OF.get(b, b)] += 1
    if not fails:
        return "not determined (no failed attempt below the final k was recorded)"
    name, count = fails.most_common(1)[0]
    others = ", ".join(f"{n} ({c})" for n, c in fails.most_common()[1:4])
    return (
        f"{name}: the one missed by the most in {count} of the {tried} attempts below k = {k}"
        + (f" (then {others})" if others else "")
    )


def summary_markdown(man: dict, images: list[str]) -> str:
    from .drawings import summary_lines as mold_summary_lines
    from .marking_plan import summary_lines as site_summary_lines

    m = man["metrics"]
    lines = [
        f"# {man['case']}: {man['k']} molds for {man['N']} elements",
        "",
        f"**{'All tolerances met.' if man['feasible'] else 'NOT all tolerances met: ' + ', '.join(man['failing'])}** "
        f"{man['N']} elements, {man['k']} different molds (reduction of unique elements "
        f"{100 * man['reduction']:.1f} %), thickness {1000 * man['thickness_m']:.0f} mm, "
        f"{man['parameters']['bevel_mode']} bevels.",
        "",
        "## Metrics",
        "",
        "| metric | value | tolerance | pass |",
        "|---|---:|---:|---|",
    ]
    names = {
        "volume_spread": "volume spread (paper's similarity error)",
        "congruence_error_mm": "congruence of every solid vertex to its mold, mm",
        "facing_deviation_rad": "facing deviation of contacts, rad",
        "joint_gap_mm": "largest joint opening, mm",
        "surface_deviation_m": "vertex distance to the design surface, m",
        "chord_deviation_m": "panel sag under the design surface (chord), m",
        "planarity_mm": "planarity of faces, mm",
    }
    for key, label in names.items():
        v = m[key]
        tol = "-" if v["tolerance"] is None else f"{v['tolerance']:g}"
        ok = "yes" if v["pass"] else "**NO**"
        lines.append(
            f"| {label} | {v['value']:.4g} | {tol} | {ok if v['tolerance'] is not None else 'reported'} |"
        )
    nd = m.get("non_degenerate", {})
    if nd:
        lines.append(
            f"| faces keep orientation and area (normal within {nd['orientation_tolerance_rad']} rad; "
            f"area >= {nd['area_ratio_tolerance']:.0%}; shortest edge >= "
            f"{nd.get('edge_ratio_tolerance', 0):.0%} of the longest; no face made a dart), "
            "no folded solid, every solid valid for OCCT | "
            f"{nd['orientation_max_rad']:.3f} rad, {nd['area_ratio_min']:.0%}, "
            f"{nd.get('edge_ratio_min', 1):.0%}, "
            f"{nd.get('darts_made', 0)} darts made, "
            f"{nd.get('folded_solids', 0)} folded, "
            f"{nd.get('occt_rejected_solids', 0)} rejected by OCCT | - | {'yes' if nd['pass'] else '**NO**'} |"
        )
    fk = m.get("form_kept")
    if fk:
        fin = fk.get("final") or {}
        low = min(fk["min_z_m"], fin.get("min_z_m", fk["min_z_m"]))
        ground = "below the ground, allowed" if fk["allow_below_ground"] else "above the ground"
        lines.append(
            f"| form kept: largest vertex move of the planar shell from the form-found one, "
            f"fraction of the rise ({fk['max_move_m']:.3g} m of {fk['rise_found_m']:.3g} m; mean "
            f"{fk['mean_move_m']:.3g} m); rise kept {fk['rise_kept']:.0%} (final shell "
            f"{fin.get('rise_kept', fk['rise_kept']):.0%}); lowest vertex {low:.3g} m ({ground}) | "
            f"{fk['value']:.3g} | {fk['tolerance']:g} | {'yes' if fk['pass'] else '**NO**'} |"
        )
    released = (man.get("source") or {}).get("released_supports")
    repairs = ((man.get("source") or {}).get("repairs") or {}).get("lines")
    warnings = (man.get("source") or {}).get("warnings") or []
    if released or repairs or warnings:
        lines.append("")
    for w in warnings:
        lines.append(f"**Warning**: {w}.")
    if repairs:
        lines.append(f"**The mesh was repaired on reading**: {'; '.join(repairs)}.")
    if released:
        lines.append(
            f"**Corners released** (`release_corners = {man['source']['release_corners_edges']}`): "
            f"the supports at vertices {', '.join(str(i) for i in released)} of the plan became "
            "free edges, so that no corner face is forced flat onto the ground."
        )
    fairing = man.get("fairing") or {}
    if fairing.get("applied"):
        lines += [
            "",
            f"**The shell was faired**: after planarization {fairing['faces_over_trigger']} faces "
            f"tilted more than {fairing['trigger_rad']} rad from the design surface (worst "
            f"{fairing['orientation_before_rad']:.2f} rad: a crease in the form-found shell), so "
            f"its vertices were moved onto a smoother surface (knots "
            f"{fairing['spacing_factor']:g} x the edge length apart) and planarized again: worst "
            f"tilt {fairing['orientation_after_rad']:.2f} rad, vertices moved up to "
            f"{fairing['max_move_m']:.3f} m from the planarized form-found shell.",
        ]
    elif fairing.get("disabled") and fairing.get("faces_over_trigger"):
        lines += [
            "",
            f"**Fairing was off** (`fairing = false`): {fairing['faces_over_trigger']} planarized "
            f"faces tilt more than {fairing['trigger_rad']} rad from the design surface (worst "
            f"{fairing['orientation_before_rad']:.2f} rad); the shell was kept as form-found.",
        ]
    sym = man["symmetry"]
    lines += [
        "",
        "## How k was found",
        "",
        f"- Symmetry: g = {sym['g']} rotations among {sym['n_symmetries']} symmetries "
        f"({', '.join(sym['symmetries'])}); {sym['n_orbits']} orbits of faces, so k = N/g = "
        f"{sym['n_orbits']} sets are exactly congruent without any optimization.",
        f"- {man['k_established']}.",
        *[
            f"- Warm start: {r['note']} (k = {r['k']}, "
            f"{'meets' if r['feasible'] else 'misses'} these tolerances)."
            for r in man["search"]
            if r["note"].startswith("warm start")
        ],
        (
            f"- The tolerance that kept k from being lower: {binding_tolerance(man)}."
            if man["feasible"]
            else f"- What failed: {binding_tolerance(man)}."
        ),
        f"- {len(man['search'])} attempts recorded (see `search_curves.png`; "
        f"{sum(not _measured(r) for r in man['search'])} of them without measured solids — "
        "given up early, failed on their vertices alone, or with degenerate elements — and "
        "not plotted, except those failed on their vertices, on the surface panel).",
        "",
        "## Molds and production batches",
        "",
        "Each mold is one batch: cast it `count` times; the element ids say where each casting goes "
        "(`assembly.step`, names E0001 ...).",
        "",
        "| mold | count | area m2 | volume m3 | mass kg | elements |",
        "|---|---:|---:|---:|---:|---|",
    ]
    dens = man["parameters"]["density_kg_m3"]
    from ..elements.trims import bottom_area, mold_trims_m, solid_volumes

    total_mass = total_volume = 0.0
    for c in man["clusters"]:
        V = np.array(c["mold_vertices"])
        trims = mold_trims_m(c)
        area = bottom_area(V, trims)
        vol = float(solid_volumes(V[None], None if trims is None else trims[None])[0])
        total_mass += vol * dens * c["count"]
        total_volume += vol * c["count"]
        members = c["members"]
        shown = " ".join(members[:8]) + (
            f" ... ({len(members)} in all)" if len(members) > 8 else ""
        )
        lines.append(
            f"| {c['id']} | {c['count']} | {area:.3f} | {vol:.4f} | {vol * dens:.0f} | {shown} |"
        )
    lines += [
        "",
        f"In all: {man['N']} elements from {len(man['clusters'])} molds, "
        f"{total_volume:.3f} m3, {total_mass / 1000:.1f} t at {dens:g} kg/m3 "
        "(`bom.csv` has one row per mold and no total row, so that its columns sum).",
        "",
        *mold_summary_lines(man),
        *(site_summary_lines(man) if "site/setting_out.csv" in man.get("files", {}) else []),
        "## Time per stage",
        "",
        "| stage | seconds |",
        "|---|---:|",
    ]
    for k, v in man["timings_s"].items():
        lines.append(f"| {k} | {v:.2f} |")
    lines += ["", "## Pictures", ""]
    for img in images:
        lines.append(f"![{img}]({img})")
        lines.append("")
    lines += [
        "## Files",
        "",
        "`assembly.step` (named, coloured, grouped by mold, millimetres), `assembly.igs` (solids), "
        "`molds/Mxx.step|.igs` (master solids in their own frame), `surface.step|.igs` (design surface), "
        "`bom.csv`, `mesh/*.obj`, `manifest.json` (everything, in metres). Check them with "
        "`fabshell inspect <this folder>`.",
        "",
    ]
    return "\n".join(lines)


def write_report(folder: str | Path, man: dict | None = None) -> list[Path]:
    """Write ``report/`` of the package in ``folder`` (reading its manifest unless given)."""
    from .manifest import load_manifest

    folder = Path(folder)
    man = man if man is not None else load_manifest(folder)
    out = folder / "report"
    out.mkdir(exist_ok=True)
    images = ["clusters_top.png", "search_curves.png", "set_sizes.png", "view_3d.png"]
    plot_clusters_top(man, out / images[0])
    plot_search_curves(man, out / images[1])
    plot_set_sizes(man, out / images[2])
    plot_view_3d(man, out / images[3])
    summary = summary_markdown(man, images)
    (out / "summary.md").write_text(summary, encoding="utf-8")
    from .gltf import write_glb
    from .html_report import write_index_html

    write_glb(out / "assembly.glb", man)
    write_index_html(out, man, out / "assembly.glb", summary)
    return [out / i for i in images] + [
        out / n for n in ("summary.md", "assembly.glb", "index.html")
    ]
