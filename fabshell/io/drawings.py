"""Shop drawings of the molds: ``drawings/Mxx.dxf`` per mold, ``drawings/molds.pdf``
(every mold on a few sheets) and ``drawings/molds.csv`` (the dimension table).
I/O only: every figure is from :mod:`fabshell.elements.mold_dimensions`.

Each DXF (ezdxf, R2010, millimetres) holds, left to right, the bottom face in
true shape, the top face in true shape (turned into the drawing's plane) and
the four side faces unfolded about their bottom edges, every one a closed
polyline on its layer (``BOTTOM``, ``TOP``, ``SIDES``), with real DIMENSION
entities (``DIMENSIONS``) on every edge, on both diagonals of the bottom and
top and at every corner, so that a reader measures them from the file (the
test does: each against the solid, to 0.01 mm); text (``TEXT``) gives the
mold id, how many to cast and of which elements, each side's bevel in
degrees, and the mold it is a mirror image of, if any.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..elements.mold_dimensions import MoldDimensions, mirror_pairs, mold_dimensions

MM = 1000.0


def new_dxf(units: int, layers: dict[str, int]):
    """An ezdxf R2010 document in ``units`` (``ezdxf.units``) with ``layers``
    ``{name: ACI colour}``."""
    import ezdxf

    doc = ezdxf.new("R2010", setup=True)
    doc.units = units
    for name, colour in layers.items():
        doc.layers.add(name, color=colour)
    return doc


def mirror_images(manifest: dict) -> dict[str, tuple[str, float]]:
    """``{mold id: (its mirror image's id, error m)}`` both ways."""
    clusters = manifest["clusters"]
    M = np.array([c["mold_vertices"] for c in clusters], float)
    tol_m = 1e-3 * float(manifest["tolerances_used"]["congruence_mm"])
    out = {}
    trimmed = [any(t > 0 for t in c.get("corner_trims_mm") or []) for c in clusters]
    for i, j, err in mirror_pairs(M, tol_m):
        if trimmed[i] or trimmed[j]:  # (their chamfers are not compared: not called mirrors)
            continue
        out.setdefault(clusters[i]["id"], (clusters[j]["id"], err))
        out.setdefault(clusters[j]["id"], (clusters[i]["id"], err))
    return out


def _draw_mold(msp, c: dict, M: np.ndarray, d: MoldDimensions, i: int, mirror) -> None:
    """One mold's views into the modelspace ``msp`` (mm), ``d`` the dimensions of all."""
    size = float(np.ptp(M[:, :2], axis=0).max()) * MM
    h = max(size / 60.0, 5.0)  # text and arrow height, mm
    style = {
        "dimtxt": h,
        "dimasz": h,
        "dimexe": h / 2,
        "dimexo": h / 2,
        "dimgap": h / 3,
        "dimdec": 2,
        "dimadec": 2,
    }
    gap = size * 0.35

    def quad(P2, layer, origin):
        P2 = np.asarray(P2) * MM + origin
        msp.add_lwpolyline([tuple(p) for p in P2], close=True, dxfattribs={"layer": layer})
        return P2

    def dims(P2, with_diagonals=True, with_angles=True):
        ctr = P2.mean(axis=0)
        for j in range(4):
            p, q = P2[j], P2[(j + 1) % 4]
            # the dimension line outside the face: its side of the edge away from the centre
            side = np.cross(np.r_[q - p, 0], [0, 0, 1])[:2]
            out = np.sign(np.dot(side, p - ctr)) or 1.0
            msp.add_aligned_dim(
                p1=tuple(p),
                p2=tuple(q),
                distance=out * 2.5 * h,
                override=style,
                dxfattribs={"layer": "DIMENSIONS"},
            ).render()
        if with_diagonals:
            for a, b in ((0, 2), (1, 3)):
                msp.add_aligned_dim(
                    p1=tuple(P2[a]),
                    p2=tuple(P2[b]),
                    distance=0.0,
                    override=style,
                    dxfattribs={"layer": "DIMENSIONS"},
                ).render()
        if with_angles:
            for j in range(4):
                c0, p, q = P2[j], P2[(j + 1) % 4], P2[j - 1]
                bisector = (p - c0) / np.linalg.norm(p - c0) + (q - c0) / np.linalg.norm(q - c0)
                base = c0 + 4 * h * bisector / max(np.linalg.norm(bisector), 1e-12)
                msp.add_angular_dim_3p(
                    base=tuple(base),
                    center=tuple(c0),
                    p1=tuple(p),
                    p2=tuple(q),
                    override=style,
                    dxfattribs={"layer": "DIMENSIONS"},
                ).render()

    trims = np.asarray(c.get("corner_trims_mm") or [0.0] * 4, float)

    def chamfers(P2):
        # a trimmed corner: the cut across it, trims[j] mm along both edges (the
        # molds' dimensions are the untrimmed corners', where the edges meet)
        for j in np.flatnonzero(trims > 0):
            c0 = P2[j]
            ends = [
                c0 + trims[j] * (P2[n] - c0) / np.linalg.norm(P2[n] - c0)
                for n in ((j - 1) % 4, (j + 1) % 4)
            ]
            msp.add_line(tuple(ends[0]), tuple(ends[1]), dxfattribs={"layer": "TRIMS"})

    B2, T2 = d.bottom_shape_m[i], d.top_shape_m[i]
    x0 = 0.0
    Pb = quad(B2, "BOTTOM", np.array([x0, 0.0]))
    dims(Pb)
    chamfers(Pb)
    text = msp.add_text
    text("bottom face (true shape)", height=h, dxfattribs={"layer": "TEXT"}).set_placement(
        (x0, -6 * h)
    )
    x0 += float(np.ptp(Pb[:, 0])) + gap
    Pt = quad(T2, "TOP", np.array([x0 - T2[:, 0].min() * MM, 0.0]))
    dims(Pt)
    chamfers(Pt)
    text("top face (true shape)", height=h, dxfattribs={"layer": "TEXT"}).set_placement(
        (x0, -6 * h)
    )
    x0 += float(np.ptp(Pt[:, 0])) + gap
    for j in range(4):
        S = d.templates_m[i, j]
        Ps = quad(S, "SIDES", np.array([x0 - S[:, 0].min() * MM, 0.0]))
        dims(Ps, with_diagonals=False, with_angles=True)
        text(
            f"side {j}: bevel {d.bevels_deg[i, j]:.2f} deg", height=h, dxfattribs={"layer": "TEXT"}
        ).set_placement((x0, -6 * h))
        x0 += float(np.ptp(Ps[:, 0])) + gap
    title = (
        f"mold {c['id']}: cast {c['count']} ({' '.join(c['members'][:12])}"
        f"{' ...' if len(c['members']) > 12 else ''}); millimetres and degrees"
    )
    if mirror is not None:
        title += f"; mirror image of {mirror[0]} (within {mirror[1] * MM:.3f} mm)"
    if trims.any():
        title += (
            "; corners "
            + ", ".join(f"{j}: chamfer {trims[j]:.1f}" for j in np.flatnonzero(trims > 0))
            + " mm along both edges, full height (layer TRIMS)"
        )
    text(title, height=1.5 * h, dxfattribs={"layer": "TEXT"}).set_placement(
        (0.0, float(max(Pb[:, 1].max(), Pt[:, 1].max())) + 6 * h)
    )


LAYERS = {"BOTTOM": 7, "TOP": 5, "SIDES": 3, "DIMENSIONS": 1, "TEXT": 7, "TRIMS": 6}


def _write_molds(shared, lo: int, hi: int) -> None:
    """``Mxx.dxf`` of molds ``lo..hi-1``; ``shared`` is ``(folder, clusters, mold
    vertices, their dimensions, mirror images)``."""
    import ezdxf

    out, clusters, M, d, mirrors = shared
    for i in range(lo, hi):
        c = clusters[i]
        doc = new_dxf(ezdxf.units.MM, LAYERS)
        _draw_mold(doc.modelspace(), c, M[i], d, i, mirrors.get(c["id"]))
        doc.saveas(out / f"{c['id']}.dxf")


def write_drawings(folder: str | Path, manifest: dict, progress=None) -> dict:
    """``drawings/`` of a package into ``folder``; returns ``{file: bytes}``.  The
    molds' DXF files are written by the manifest's ``workers`` processes
    (:func:`fabshell.core.forked.map_ranges`)."""
    from ..core.forked import map_ranges
    from ..core.progress import call
    from ..params import manifest_processes

    folder = Path(folder)
    out = folder / "drawings"
    out.mkdir(exist_ok=True)
    clusters = manifest["clusters"]
    M = np.array([c["mold_vertices"] for c in clusters], float)
    d = mold_dimensions(M)
    mirrors = mirror_images(manifest)
    n = len(clusters)
    call(progress, f"drawings: {n} molds")
    map_ranges(
        _write_molds,
        (out, clusters, M, d, mirrors),
        n,
        manifest_processes(manifest),
        lambda done: call(progress, f"drawings: {done} of {n} molds"),
    )
    write_dimension_table(out / "molds.csv", manifest, d, mirrors)
    _sheet(out / "molds.pdf", manifest, d)
    return {
        str(p.relative_to(folder)): p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()
    }


TABLE_COLUMNS = (
    ["mold", "count"]
    + [f"bottom_edge_{j}_mm" for j in range(4)]
    + [f"top_edge_{j}_mm" for j in range(4)]
    + ["bottom_diagonal_02_mm", "bottom_diagonal_13_mm", "top_diagonal_02_mm", "top_diagonal_13_mm"]
    + [f"bottom_angle_{j}_deg" for j in range(4)]
    + [f"top_angle_{j}_deg" for j in range(4)]
    + [f"bevel_{j}_deg" for j in range(4)]
    + ["height_mm", "mirror_of"]
    # the chamfer at each mold corner (elements.trims; 0: none), mm along both edges
    + [f"corner_trim_{j}_mm" for j in range(4)]
)


def write_dimension_table(path: Path, manifest: dict, d: MoldDimensions, mirrors: dict) -> None:
    """``molds.csv``: one row per mold, :data:`TABLE_COLUMNS` (mm to 0.01, degrees to 0.01)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_COLUMNS)
        for i, c in enumerate(manifest["clusters"]):
            mm = lambda a: [f"{v * MM:.2f}" for v in a]  # noqa: E731
            deg = lambda a: [f"{v:.2f}" for v in a]  # noqa: E731
            w.writerow(
                [c["id"], c["count"]]
                + mm(d.bottom_edges_m[i])
                + mm(d.top_edges_m[i])
                + mm(d.bottom_diagonals_m[i])
                + mm(d.top_diagonals_m[i])
                + deg(d.bottom_angles_deg[i])
                + deg(d.top_angles_deg[i])
                + deg(d.bevels_deg[i])
                + [f"{d.height_m[i] * MM:.2f}", mirrors.get(c["id"], ("",))[0]]
                + [f"{v:.2f}" for v in c.get("corner_trims_mm") or [0.0] * 4]
            )


def _sheet(path: Path, manifest: dict, d: MoldDimensions, per_page: int = 12) -> None:
    """``molds.pdf``: every mold's bottom (solid) and top (dashed) outline in plan,
    its id, count and bottom edge lengths, twelve to a page (each outline scaled to
    its cell)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    n = len(manifest["clusters"])
    fig = plt.figure(figsize=(11.69, 8.27))
    try:
        with PdfPages(path) as pdf:
            for start in range(0, n, per_page):
                _draw_page(fig, manifest, d, range(start, min(start + per_page, n)))
                pdf.savefig(fig)
    finally:
        plt.close(fig)


def _draw_page(fig, manifest: dict, d: MoldDimensions, shown: range, cols: int = 4) -> None:
    """One page of ``molds.pdf`` into ``fig`` (cleared): molds ``shown`` in a grid of
    ``cols`` columns, one axes for the page (an axes per mold costs four times the
    time at thousands of molds)."""
    from matplotlib.collections import LineCollection

    clusters = manifest["clusters"]
    rows = max(3, -(-len(shown) // cols))
    fig.clf()
    ax = fig.add_axes((0.01, 0.01, 0.98, 0.92))
    ax.set_axis_off()
    ax.set_xlim(0, cols)
    ax.set_ylim(0, rows)
    ax.set_aspect("equal")
    bottoms, tops = [], []
    for slot, i in enumerate(shown):
        c = clusters[i]
        P = np.asarray(c["mold_vertices"], float)[:, :2] * MM
        cx, cy = slot % cols + 0.5, rows - 0.5 - slot // cols
        lo, hi = P.min(axis=0), P.max(axis=0)
        Q = (P - 0.5 * (lo + hi)) * (0.7 / max(float((hi - lo).max()), 1e-9)) + (cx, cy - 0.05)
        bottoms.append(np.vstack([Q[:4], Q[:1]]))
        tops.append(np.vstack([Q[4:], Q[4:5]]))
        for j in range(4):
            mid = 0.5 * (Q[j] + Q[(j + 1) % 4])
            ax.text(mid[0], mid[1], f"{d.bottom_edges_m[i, j] * MM:.1f}", fontsize=6, ha="center")
        ax.text(cx, cy + 0.42, f"{c['id']} x {c['count']}", fontsize=9, ha="center")
    ax.add_collection(LineCollection(bottoms, colors="k", linewidths=0.8))
    ax.add_collection(LineCollection(tops, colors="k", linewidths=0.8, linestyles="--"))
    fig.suptitle(
        f"{manifest['case']}: {len(clusters)} molds (bottom solid, top dashed; bottom edges mm); "
        "drawings/Mxx.dxf has every dimension",
        fontsize=9,
    )


def summary_lines(man: dict) -> list[str]:
    """The molds' dimensions (as ``drawings/molds.csv``) and their mirror pairs: the
    section of ``report/summary.md``."""
    M = np.array([c["mold_vertices"] for c in man["clusters"]], float)
    d = mold_dimensions(M)
    mirrors = mirror_images(man)
    pairs = sorted({tuple(sorted((a, b))) for a, (b, _) in mirrors.items()})
    lines = [
        "## Mold dimensions",
        "",
        "Bottom face edges 0-3 and diagonals (0-2, 1-3) in mm, side bevels in degrees "
        "(from vertical, + leaning out); every dimension of the top and sides is in "
        "`drawings/Mxx.dxf` and `drawings/molds.csv`.",
        "",
        "| mold | count | bottom edges mm | diagonals mm | bevels deg | mirror image of |",
        "|---|---:|---|---|---|---|",
    ]
    for i, c in enumerate(man["clusters"]):
        lines.append(
            f"| {c['id']} | {c['count']} | "
            + " / ".join(f"{v * 1e3:.1f}" for v in d.bottom_edges_m[i])
            + " | "
            + " / ".join(f"{v * 1e3:.1f}" for v in d.bottom_diagonals_m[i])
            + " | "
            + " / ".join(f"{v:.2f}" for v in d.bevels_deg[i])
            + f" | {mirrors.get(c['id'], ('-',))[0]} |"
        )
    trimmed = [
        f"{c['id']} corner{'s' if np.count_nonzero(np.asarray(c['corner_trims_mm']) > 0) > 1 else ''} "
        + ", ".join(f"{j} {t:.1f}" for j, t in enumerate(c["corner_trims_mm"]) if t > 0)
        for c in man["clusters"]
        if any(t > 0 for t in c.get("corner_trims_mm") or [])
    ]
    if trimmed:
        lines += [
            "",
            "Corners trimmed at nodes (a full-height chamfer, mm along both edges from the "
            "corner, so that elements meeting there at a vertex only do not interpenetrate): "
            + "; ".join(trimmed)
            + ".",
        ]
    lines += [
        "",
        (
            f"Mirror-image pairs ({len(pairs)}; within the congruence tolerance): "
            + ", ".join(f"{a}/{b}" for a, b in pairs)
            + ": two molds, but with the same templates turned over (a flat piece's mirror "
            "image is that piece face down), so one set of template patterns serves both."
            if pairs
            else "No two molds are mirror images of each other."
        ),
        "",
    ]
    return lines
