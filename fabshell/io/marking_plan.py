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
# The share of elements whose label must fit inside them at the plan's scale (the
# smallest few, slivers at a boundary, would otherwise set it: c2-3072's smallest
# takes a 29 mm label at most, its median 117 mm)
FIT_SHARE = 0.98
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
    "corner_trim_mm",
]


@dataclass(frozen=True)
class MarkingLayout:
    """How the marking plan is laid out: the scale ``1:scale``, the text height on
    paper (mm), each sheet's window ``(E_min, N_min, E_max, N_max)`` m with the
    indices of the elements labelled on it, each label's angle, and the
    elements too small for their label at this scale."""

    scale: int
    text_mm: float
    windows_m: np.ndarray  # (s, 4)
    labelled: tuple[np.ndarray, ...]  # per sheet, element indices
    angles_deg: np.ndarray  # (N,) each label's reading direction, from +E counterclockwise
    overflow: np.ndarray  # elements whose label does not fit inside them at this scale

    @property
    def n_sheets(self) -> int:
        return len(self.windows_m)


def label_room_m(plan: np.ndarray, direction: np.ndarray | None = None) -> np.ndarray:
    """``(N,)`` the largest text height (m, in the plan) whose label box
    (:data:`LABEL_BOX_H`), centred on the element's centroid and read along the
    unit ``direction (N, 2)`` (default: along +E), lies inside its convex plan
    outline ``plan (N, 4, 2)``.

    For each edge with inward unit normal n at distance d from the centroid the
    box's corners stay inside while ``h (a |n.u| + b |n.v|) <= d``, (a, b) the
    box's half sizes in text heights, u the reading direction, v across it.
    """
    N = len(plan)
    u = np.tile([1.0, 0.0], (N, 1)) if direction is None else np.asarray(direction, float)
    v = np.stack([-u[:, 1], u[:, 0]], axis=-1)
    c = plan.mean(axis=1, keepdims=True)
    d = np.roll(plan, -1, axis=1) - plan
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    dist = np.einsum("nek,nek->ne", n, c - plan)
    n *= np.sign(dist.sum(axis=1))[:, None, None]  # inward, either winding
    dist = np.abs(dist)
    a, b = 0.5 * np.array(LABEL_BOX_H)
    den = a * np.abs(np.einsum("nek,nk->ne", n, u)) + b * np.abs(np.einsum("nek,nk->ne", n, v))
    return (dist / np.maximum(den, 1e-12)).min(axis=1)


def label_directions(plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each element's reading direction ``(N, 2)`` (unit; +E, or along its longer
    first or second edge where that gives a label at least a quarter larger,
    turned to read left to right) and the label room along it ``(N,)`` m."""
    N = len(plan)
    flat = np.tile([1.0, 0.0], (N, 1))
    e1, e2 = plan[:, 1] - plan[:, 0], plan[:, 2] - plan[:, 1]
    L1, L2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
    u = np.where((L1 >= L2)[:, None], e1 / L1[:, None], e2 / L2[:, None])
    u = np.where((u[:, :1] < -1e-9) | ((np.abs(u[:, :1]) <= 1e-9) & (u[:, 1:] < 0)), -u, u)
    room_flat, room_u = label_room_m(plan, flat), label_room_m(plan, u)
    turn = room_u > 1.25 * room_flat
    return np.where(turn[:, None], u, flat), np.where(turn, room_u, room_flat)


def marking_layout(plan: np.ndarray) -> MarkingLayout:
    """The layout of the marking plan of elements with plan outlines ``plan (N, 4, 2)``
    (site E, N, m): the largest standard scale at which the labels of at least
    :data:`FIT_SHARE` of the elements, :data:`MIN_TEXT_MM` high, fit inside them
    (the others carry theirs across their outline, on a white ground)."""
    direction, room_all = label_directions(plan)
    room_all = 0.9 * room_all  # a tenth clear of the outline's lines
    room = float(np.quantile(room_all, 1.0 - FIT_SHARE))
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
    overflow = np.flatnonzero(room_all < text_mm * 1e-3 * scale)
    angles = np.degrees(np.arctan2(direction[:, 1], direction[:, 0]))
    return MarkingLayout(scale, text_mm, np.array(windows), tuple(labelled), angles, overflow)


def _corners(manifest: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 8, 3)`` every element's corners (bottom 0-3, top 4-7) in plan
    coordinates, m, and the same in the site frame."""
    V = np.array([np.vstack([e["bottom"], e["top"]]) for e in manifest["elements"]], float)
    return V, SiteFrame.of_parameters(manifest["parameters"]).to_site(V)


def write_setting_out(path: Path, manifest: dict) -> None:
    """``setting_out.csv``: one row per element corner (:data:`SETTING_OUT_COLUMNS`;
    face bottom / top, corner 1-4 in the order of the marking plan's corner
    tick), site and plan coordinates to 0.1 mm.  A corner trimmed at a node
    (``corner_trim_mm`` > 0, elements.trims) is set out where its two edges meet,
    that far from the chamfer along each edge."""
    V, S = _corners(manifest)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(SETTING_OUT_COLUMNS)
        for e, Ve, Se in zip(manifest["elements"], V, S, strict=True):
            trims = e.get("trims_mm") or [0.0] * 4
            for j in range(8):
                face, corner = ("bottom", j + 1) if j < 4 else ("top", j - 3)
                w.writerow(
                    [e["id"], e["cluster"], face, corner]
                    + [f"{v:.4f}" for v in Se[j]]
                    + [f"{v:.4f}" for v in Ve[j]]
                    + [f"{trims[j % 4]:.1f}"]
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
    direction, room = label_directions(plan)
    from .drawings import new_dxf

    layers = {"ELEMENTS": 7, "IDS": 7, "MOLDS": 8, "CORNER1": 6, "SUPPORTED": 1, "FREE": 5}
    doc = new_dxf(ezdxf.units.M, layers | {"NORTH": 7})
    msp = doc.modelspace()
    align = ezdxf.enums.TextEntityAlignment
    for e, P, h, u in zip(manifest["elements"], plan, room, direction, strict=True):
        msp.add_lwpolyline([tuple(p) for p in P], close=True, dxfattribs={"layer": "ELEMENTS"})
        c, v = P.mean(axis=0), np.array([-u[1], u[0]])
        turn = {"rotation": float(np.degrees(np.arctan2(u[1], u[0])))}
        msp.add_text(e["id"], height=h, dxfattribs={"layer": "IDS", **turn}).set_placement(
            tuple(c + 0.1 * h * v), align=align.BOTTOM_CENTER
        )
        msp.add_text(
            e["cluster"], height=0.7 * h, dxfattribs={"layer": "MOLDS", **turn}
        ).set_placement(tuple(c - 0.1 * h * v), align=align.TOP_CENTER)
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
    sup = np.array(_sides(manifest, S, "supported")).reshape(-1, 2, 2)
    free = np.array(_sides(manifest, S, "free")).reshape(-1, 2, 2)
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
        # only what reaches into the window (a large shell's sheet holds a few
        # hundred of its elements; drawing all on each of 59 sheets took 79 s)
        seen = _in_window(plan, window)
        ax.add_collection(
            PolyCollection(plan[seen], facecolors=face_col[seen], edgecolors="k", lw=0.3)
        )
        for edges, style in (
            (sup, {"colors": "#c81e1e", "lw": 2.0}),
            (free, {"colors": "#1e5ac8", "lw": 1.5, "linestyles": "--"}),
        ):
            if len(edges):
                ax.add_collection(LineCollection(edges[_in_window(edges, window)], **style))
        c1 = plan[seen, 0] + 0.15 * (plan[seen].mean(axis=1) - plan[seen, 0])
        ax.plot(c1[:, 0], c1[:, 1], ".", ms=1.5, color="k")
        spill = set(L.overflow.tolist())
        for i in labelled:
            c = plan[i].mean(axis=0)
            style = {"ha": "center", "rotation": L.angles_deg[i], "rotation_mode": "anchor"}
            if i in spill:  # too small for its label: across its outline, on white
                style["bbox"] = {"fc": "white", "ec": "none", "pad": 0.3}
            ax.text(*c, elements[i]["id"], fontsize=text_mm * pt, va="bottom", **style)
            ax.text(
                *c,
                elements[i]["cluster"],
                fontsize=0.7 * text_mm * pt,
                va="top",
                color="0.3",
                **style,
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


def _in_window(shapes: np.ndarray, window: np.ndarray) -> np.ndarray:
    """``(n,)`` whether each of ``shapes (n, m, 2)`` has its bounding box in the
    window ``(E_min, N_min, E_max, N_max)``."""
    lo, hi = shapes.min(axis=1), shapes.max(axis=1)
    return np.all(hi >= window[:2], axis=1) & np.all(lo <= window[2:], axis=1)


def _north_arrow(fig) -> None:
    """North up (the plan is drawn in the site frame): an arrow at the bottom right."""
    from matplotlib.patches import FancyArrow

    # in the strip below the drawing, at the right (the drawing fills the sheet above)
    x, y, length = 1 - 20 / SHEET_MM[0], 6 / SHEET_MM[1], 16 / SHEET_MM[1]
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
