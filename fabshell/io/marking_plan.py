"""The site's files: ``site/setting_out.csv`` (every element's corners in the site
frame), ``site/marking_plan.dxf`` and ``site/marking_plan.pdf`` (the plan with
every element id legible, supported and free sides marked).

Everything is in the site frame of :class:`fabshell.core.site.SiteFrame`
(easting E, northing N, level H, metres; north up on the plan), set by the
parameters ``site_north_deg`` and ``site_origin_e_m`` / ``_n_m`` / ``_h_m``.

The PDF is drawn at the largest standard scale (1:n, n in :data:`SCALES`) at
which every element's id and mold, at least :data:`MIN_TEXT_MM` high on paper,
fit inside its outline; a shell too large for one A3 sheet at that scale is
split into a grid of sheets (each element labelled on the sheet that holds
its centre), after a key plan of the whole shell with the sheets numbered.
I/O and drawing layout only: the corners are the manifest's.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.site import SiteFrame

# Text on paper: ISO 3098's smallest height for drawings to be read on site, mm
MIN_TEXT_MM = 2.5
# Standard plan scales 1:n, largest drawing first
SCALES = (10, 20, 25, 50, 75, 100, 125, 200, 250, 500, 1000, 2000, 5000)
# A3 landscape, mm, and the drawable window on it (margins, title strip)
SHEET_MM = (420.0, 297.0)
WINDOW_MM = (400.0, 257.0)
# A label: the id (5 characters) over the mold (3), as a box in text heights,
# (width, height); 0.62 of the height per character of the sans-serif font
LABEL_BOX_H = (0.62 * 5, 2.4)

SETTING_OUT_COLUMNS = [
    "element",
    "mold",
    "face",
    "corner",
    "E_m",
    "N_m",
    "H_m",
    "x_m",
    "y_m",
    "z_m",
]


@dataclass(frozen=True)
class MarkingLayout:
    """How the marking plan is laid out: the scale ``1:scale``, the text height on
    paper (mm), and each sheet's window ``(E_min, N_min, E_max, N_max)`` m with the
    indices of the elements labelled on it."""

    scale: int
    text_mm: float
    windows_m: np.ndarray  # (s, 4)
    labelled: tuple[np.ndarray, ...]  # per sheet, element indices

    @property
    def n_sheets(self) -> int:
        return len(self.windows_m)


def label_room_m(plan: np.ndarray) -> np.ndarray:
    """``(N,)`` the largest text height (m, in the plan) whose label box
    (:data:`LABEL_BOX_H`), centred on the element's centroid, lies inside its
    plan outline ``plan (N, 4, 2)``: the box's half-diagonal within the
    distance from the centroid to the nearest edge (a convex outline)."""
    c = plan.mean(axis=1, keepdims=True)
    p, q = plan, np.roll(plan, -1, axis=1)
    d = q - p
    cross = d[..., 0] * (c - p)[..., 1] - d[..., 1] * (c - p)[..., 0]
    dist = np.abs(cross) / np.maximum(np.linalg.norm(d, axis=-1), 1e-12)
    half_diag = 0.5 * float(np.hypot(*LABEL_BOX_H))
    return dist.min(axis=1) / half_diag


def marking_layout(plan: np.ndarray) -> MarkingLayout:
    """The layout of the marking plan of elements with plan outlines ``plan (N, 4, 2)``
    (site E, N, m)."""
    room = float(label_room_m(plan).min())
    # the drawing's scale: the smallest element's label at least MIN_TEXT_MM high
    fits = [n for n in SCALES if room * 1e3 / n >= MIN_TEXT_MM]
    scale = fits[-1] if fits else SCALES[0]
    lo, hi = plan.reshape(-1, 2).min(axis=0), plan.reshape(-1, 2).max(axis=0)
    # a plan that fits one sheet at that scale is drawn as large as one sheet allows
    one_sheet = [n for n in fits if np.all((hi - lo) * 1e3 / n <= np.array(WINDOW_MM))]
    scale = one_sheet[0] if one_sheet else scale
    text_mm = max(MIN_TEXT_MM, min(4.0, room * 1e3 / scale))
    win = np.array(WINDOW_MM) * 1e-3 * scale  # one sheet's window, m
    ncol, nrow = np.maximum(1, np.ceil((hi - lo) / win - 1e-9)).astype(int)
    # the grid centred on the shell
    start = 0.5 * (lo + hi) - 0.5 * np.array([ncol, nrow]) * win
    centre = plan.mean(axis=1)
    windows, labelled = [], []
    for r in range(nrow - 1, -1, -1):  # top row first, left to right: as read
        for col in range(ncol):
            w0 = start + np.array([col, r]) * win
            cell = np.floor((centre - start) / win).astype(int)
            ids = np.flatnonzero((cell[:, 0] == col) & (cell[:, 1] == r))
            if ids.size:
                windows.append(np.r_[w0, w0 + win])
                labelled.append(ids)
    return MarkingLayout(scale, text_mm, np.array(windows), tuple(labelled))


def _corners(manifest: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 8, 3)`` every element's corners (bottom 0-3, top 4-7) in plan
    coordinates, m, and the same in the site frame."""
    V = np.array([np.vstack([e["bottom"], e["top"]]) for e in manifest["elements"]], float)
    return V, SiteFrame.of_parameters(manifest["parameters"]).to_site(V)


def write_setting_out(path: Path, manifest: dict) -> None:
    """``setting_out.csv``: one row per element corner (:data:`SETTING_OUT_COLUMNS`;
    face bottom / top, corner 1-4 in the order of the marking plan's corner
    tick), site and plan coordinates to 0.1 mm."""
    V, S = _corners(manifest)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(SETTING_OUT_COLUMNS)
        for e, Ve, Se in zip(manifest["elements"], V, S, strict=True):
            for j in range(8):
                face, corner = ("bottom", j + 1) if j < 4 else ("top", j - 3)
                w.writerow(
                    [e["id"], e["cluster"], face, corner]
                    + [f"{v:.4f}" for v in Se[j]]
                    + [f"{v:.4f}" for v in Ve[j]]
                )


def _sides(manifest: dict, S: np.ndarray, kind: str) -> list[np.ndarray]:
    """The bottom edges ``(2, 2)`` (site E, N) of every element side of ``kind``."""
    out = []
    for e, Se in zip(manifest["elements"], S, strict=True):
        for j, k in enumerate(e.get("sides", [])):
            if k == kind:
                out.append(Se[[j, (j + 1) % 4], :2])
    return out


def write_marking_dxf(path: Path, manifest: dict) -> None:
    """``marking_plan.dxf`` (ezdxf, R2010, metres, site E/N): layers ``ELEMENTS``
    (each element's bottom outline, a closed polyline), ``IDS`` (the element id
    at its centre, one TEXT each), ``MOLDS`` (its mold below the id),
    ``CORNER1`` (a point at corner 1), ``SUPPORTED`` and ``FREE`` (the bottom
    edge of each supported or free side), ``NORTH`` (an arrow at the plan's
    origin)."""
    import ezdxf

    _, S = _corners(manifest)
    plan = S[:, :4, :2]
    room = label_room_m(plan)
    doc = ezdxf.new("R2010", setup=True)
    doc.units = ezdxf.units.M
    for name, colour in (
        ("ELEMENTS", 7),
        ("IDS", 7),
        ("MOLDS", 8),
        ("CORNER1", 6),
        ("SUPPORTED", 1),
        ("FREE", 5),
        ("NORTH", 7),
    ):
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    for e, P, h in zip(manifest["elements"], plan, room, strict=True):
        msp.add_lwpolyline([tuple(p) for p in P], close=True, dxfattribs={"layer": "ELEMENTS"})
        c = P.mean(axis=0)
        msp.add_text(e["id"], height=h, dxfattribs={"layer": "IDS"}).set_placement(
            (c[0], c[1] + 0.1 * h), align=ezdxf.enums.TextEntityAlignment.BOTTOM_CENTER
        )
        msp.add_text(e["cluster"], height=0.7 * h, dxfattribs={"layer": "MOLDS"}).set_placement(
            (c[0], c[1] - 0.1 * h), align=ezdxf.enums.TextEntityAlignment.TOP_CENTER
        )
        msp.add_point(tuple(P[0] + 0.15 * (c - P[0])), dxfattribs={"layer": "CORNER1"})
    for kind, layer in (("supported", "SUPPORTED"), ("free", "FREE")):
        for E in _sides(manifest, S, kind):
            msp.add_line(tuple(E[0]), tuple(E[1]), dxfattribs={"layer": layer})
    frame = SiteFrame.of_parameters(manifest["parameters"])
    o = np.array([frame.origin_e_m, frame.origin_n_m])
    size = 0.05 * float(np.ptp(plan.reshape(-1, 2), axis=0).max())
    msp.add_line(tuple(o), tuple(o + [0, size]), dxfattribs={"layer": "NORTH"})
    msp.add_text("N", height=0.3 * size, dxfattribs={"layer": "NORTH"}).set_placement(
        tuple(o + [0, 1.1 * size]), align=ezdxf.enums.TextEntityAlignment.BOTTOM_CENTER
    )
    doc.saveas(path)


def write_marking_pdf(path: Path, manifest: dict, layout: MarkingLayout | None = None) -> None:
    """``marking_plan.pdf``: A3 sheets at ``1:layout.scale``; a key plan first when
    the plan needs more than one sheet."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.collections import LineCollection, PolyCollection

    from ..core.colours import cluster_colours

    _, S = _corners(manifest)
    plan = S[:, :4, :2]
    L = layout or marking_layout(plan)
    elements = manifest["elements"]
    mold_index = {c["id"]: i for i, c in enumerate(manifest["clusters"])}
    colours = np.asarray(cluster_colours(len(mold_index)))
    face_col = 0.35 * colours[[mold_index[e["cluster"]] for e in elements]] + 0.65
    sup, free = _sides(manifest, S, "supported"), _sides(manifest, S, "free")
    pt = 72.0 / 25.4  # points per mm
    frame = SiteFrame.of_parameters(manifest["parameters"])
    title = (
        f"{manifest['case']}: marking plan, {len(elements)} elements, {manifest['k']} molds. "
        "Supported sides red, free sides blue (dashed), corner 1 a dot. " + frame.describe()
    )

    def sheet(window, scale, labelled, text_mm, caption, grid=None):
        fig = plt.figure(figsize=(SHEET_MM[0] / 25.4, SHEET_MM[1] / 25.4))
        win_mm = (window[2:] - window[:2]) * 1e3 / scale
        ax = fig.add_axes(
            [10 / SHEET_MM[0], 30 / SHEET_MM[1], win_mm[0] / SHEET_MM[0], win_mm[1] / SHEET_MM[1]]
        )
        ax.set_xlim(window[0], window[2])
        ax.set_ylim(window[1], window[3])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ax.add_collection(PolyCollection(plan, facecolors=face_col, edgecolors="k", lw=0.3))
        ax.add_collection(LineCollection(sup, colors="#c81e1e", lw=2.0))
        ax.add_collection(LineCollection(free, colors="#1e5ac8", lw=1.5, linestyles="--"))
        c1 = plan[:, 0] + 0.15 * (plan.mean(axis=1) - plan[:, 0])
        ax.plot(c1[:, 0], c1[:, 1], ".", ms=1.5, color="k")
        for i in labelled:
            c = plan[i].mean(axis=0)
            ax.text(*c, elements[i]["id"], fontsize=text_mm * pt, ha="center", va="bottom")
            ax.text(
                *c,
                elements[i]["cluster"],
                fontsize=0.7 * text_mm * pt,
                ha="center",
                va="top",
                color="0.3",
            )
        for n, w in enumerate([] if grid is None else grid):
            ax.add_patch(plt.Rectangle(w[:2], *(w[2:] - w[:2]), fill=False, lw=1.0, ec="0.2"))
            ax.text(
                *(0.5 * (w[:2] + w[2:])),
                f"sheet {n + 2}",
                fontsize=14,
                ha="center",
                va="center",
                color="0.2",
                alpha=0.6,
            )
        _north_arrow(fig)
        fig.text(10 / SHEET_MM[0], 18 / SHEET_MM[1], caption, fontsize=9)
        fig.text(10 / SHEET_MM[0], 10 / SHEET_MM[1], title, fontsize=6, wrap=True)
        return fig

    n = L.n_sheets
    with PdfPages(path) as pdf:
        if n > 1:
            lo, hi = L.windows_m[:, :2].min(axis=0), L.windows_m[:, 2:].max(axis=0)
            need = (hi - lo) * 1e3 / np.array(WINDOW_MM)
            key_scale = next((s for s in SCALES if s >= need.max()), SCALES[-1])
            ctr, half = 0.5 * (lo + hi), 0.5 * np.array(WINDOW_MM) * 1e-3 * key_scale
            fig = sheet(
                np.r_[ctr - half, ctr + half],
                key_scale,
                [],
                L.text_mm,
                f"sheet 1 of {n + 1}: key plan, 1:{key_scale}; element ids on sheets 2-{n + 1}",
                grid=L.windows_m,
            )
            pdf.savefig(fig)
            plt.close(fig)
        for s, (w, ids) in enumerate(zip(L.windows_m, L.labelled, strict=True)):
            no = s + 2 if n > 1 else 1
            fig = sheet(
                w, L.scale, ids, L.text_mm, f"sheet {no} of {n + (n > 1)}, 1:{L.scale} (A3)"
            )
            pdf.savefig(fig)
            plt.close(fig)


def _north_arrow(fig) -> None:
    """North up (the plan is drawn in the site frame): an arrow at the top right."""
    from matplotlib.patches import FancyArrow

    x, y, length = 1 - 20 / SHEET_MM[0], 1 - 35 / SHEET_MM[1], 18 / SHEET_MM[1]
    fig.add_artist(
        FancyArrow(
            x,
            y,
            0.0,
            length,
            width=0.002,
            head_width=0.012,
            head_length=0.02,
            transform=fig.transFigure,
            color="k",
            length_includes_head=True,
        )
    )
    fig.text(x, y + length + 2 / SHEET_MM[1], "N", ha="center", fontsize=12)


def summary_lines(manifest: dict) -> list[str]:
    """The site's section of ``report/summary.md``: the frame, the plan's scale and
    sheets, the supported and free sides."""
    plan = np.array([e["bottom"] for e in manifest["elements"]], float)
    frame = SiteFrame.of_parameters(manifest["parameters"])
    L = marking_layout(frame.to_site(plan)[:, :, :2])
    n = {
        k: sum(s == k for e in manifest["elements"] for s in e.get("sides", []))
        for k in ("supported", "free")
    }
    sheets = f"{L.n_sheets} A3 sheet" + ("s after a key plan" if L.n_sheets > 1 else "")
    return [
        "## Setting out",
        "",
        f"`site/setting_out.csv`: the 8 corners of every element (bottom and top, corners "
        f"1-4) in {frame.describe()} (set with `--site-north`, `--site-e`, `--site-n`, "
        "`--site-h`), and in the plan's x, y, z.",
        f"`site/marking_plan.pdf` (1:{L.scale}, {sheets}) and `site/marking_plan.dxf` "
        f"(metres, site frame): every element id and its mold, {n['supported']} supported "
        f"sides (red) and {n['free']} free sides (blue, dashed), corner 1 of each element a "
        "dot.",
        "",
    ]


def write_site_files(folder: str | Path, manifest: dict, progress=None) -> dict:
    """``site/`` of a package into ``folder``; returns ``{file: bytes}``."""
    from ..core.progress import call

    folder = Path(folder)
    out = folder / "site"
    out.mkdir(exist_ok=True)
    _, S = _corners(manifest)
    layout = marking_layout(S[:, :4, :2])
    call(
        progress,
        f"site: setting-out of {len(S)} elements, marking plan 1:{layout.scale} on "
        f"{layout.n_sheets} sheet(s)",
    )
    write_setting_out(out / "setting_out.csv", manifest)
    write_marking_dxf(out / "marking_plan.dxf", manifest)
    write_marking_pdf(out / "marking_plan.pdf", manifest, layout)
    return {
        str(p.relative_to(folder)): p.stat().st_size for p in sorted(out.iterdir()) if p.is_file()
    }
