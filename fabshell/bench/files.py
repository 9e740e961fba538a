"""``fabshell bench files``: the files each user opens (assembly.3dm, the shop
drawings, the site's files, assembly.glb, report/index.html): the seconds each
writer takes and the size it writes, and the report page's load in Debian's
headless Chromium; the table in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path

from .common import child_rows, machine, peak_rss_mb, publish
from .export import PACKAGES, write_bench_package

FILES_CASES = ["c2-192", "c2-3072"]


def _size_mb(folder: Path, pattern: str) -> float:
    return sum(p.stat().st_size for p in folder.glob(pattern) if p.is_file()) / 1e6


def page_load(page: Path) -> dict:
    """Headless Chromium on ``page`` (SwiftShader's WebGL on the CPU): the wall time
    from start to the DOM dump with the view drawn, and the page's own time to
    the drawn view (``performance.now()`` when the viewer resolved)."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        return {"chromium": None}
    t = time.perf_counter()
    r = subprocess.run(
        [
            exe,
            "--headless",
            "--no-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--virtual-time-budget=60000",
            "--dump-dom",
            page.resolve().as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    wall = time.perf_counter() - t
    drawn = re.search(r'data-drawn-ms="([0-9.]+)"', r.stdout)
    status = re.search(r'id="viewer-status"[^>]*>([^<]*)<', r.stdout)
    errors = re.search(r'data-errors="(\d+)"', r.stdout)
    return {
        "chromium_wall_s": wall,
        "drawn_ms": float(drawn.group(1)) if drawn else None,
        "status": status.group(1) if status else None,
        "errors": int(errors.group(1)) if errors else None,
    }


def files_one(name: str) -> dict:
    """Each user-facing writer on the package of ``bench run`` (a 120 s run makes one
    if there is none), timed alone, then the page in Chromium."""
    from ..cad.rhino import write_3dm
    from ..io.drawings import write_drawings
    from ..io.gltf import write_glb
    from ..io.html_report import write_index_html
    from ..io.manifest import load_manifest
    from ..io.marking_plan import write_site_files
    from ..io.report import summary_markdown, write_report

    folder = PACKAGES / name
    if not (folder / "manifest.json").is_file():
        from ..io.inputs import load_case
        from ..params import RunParameters
        from ..pipeline import run_shell

        write_bench_package(folder, run_shell(load_case(name), RunParameters()))
    man = load_manifest(folder)
    write_report(folder, man)  # the pictures the page inlines
    out: dict = {"case": name, "N": len(man["elements"]), "k": len(man["clusters"])}
    for key, write in (
        ("3dm", lambda: write_3dm(folder / "assembly.3dm", man)),
        ("drawings", lambda: write_drawings(folder, man)),
        ("site", lambda: write_site_files(folder, man)),
        ("glb", lambda: write_glb(folder / "report" / "assembly.glb", man)),
    ):
        t = time.perf_counter()
        write()
        out[f"{key}_s"] = time.perf_counter() - t
    man["files"] = {**man.get("files", {}), "site/setting_out.csv": 1}
    summary = summary_markdown(
        man, ["clusters_top.png", "search_curves.png", "set_sizes.png", "view_3d.png"]
    )
    t = time.perf_counter()
    write_index_html(folder / "report", man, folder / "report" / "assembly.glb", summary)
    out["html_s"] = time.perf_counter() - t
    out.update(
        mb_3dm=_size_mb(folder, "assembly.3dm"),
        mb_drawings=_size_mb(folder, "drawings/*"),
        mb_site=_size_mb(folder, "site/*"),
        mb_glb=_size_mb(folder, "report/assembly.glb"),
        mb_html=_size_mb(folder, "report/index.html"),
        drawings=len(list((folder / "drawings").glob("*.dxf"))),
        peak_rss_mb=peak_rss_mb(),
    )
    out.update(page_load(folder / "report" / "index.html"))
    return out


def bench_files(cases=None, md: str | None = None, quiet: bool = False) -> int:
    rows = child_rows("files-one", cases or FILES_CASES, "files", quiet)
    lines = [
        "## The files each user opens",
        "",
        f"Machine: {machine()}. Run: `fabshell bench files` on {time.strftime('%Y-%m-%d')}, one "
        "child process per case, on the manifest of the `bench run` default row (120 s search). "
        "Each writer timed alone: assembly.3dm (rhino3dm), drawings/ (a DXF per mold, molds.csv, "
        "molds.pdf), site/ (setting_out.csv, marking_plan.dxf and .pdf), report/assembly.glb, "
        "report/index.html (the page with everything inlined). Page: Debian's Chromium "
        "headless with SwiftShader's WebGL on the CPU, wall time from start to the DOM dump "
        "with the view drawn (browser start included), and the page's own time to the drawn "
        "view (`performance.now()`).",
        "",
        "| case | N | molds | .3dm s | .3dm MB | drawings s | drawings MB | site s | site MB | "
        "GLB s | GLB MB | HTML s | HTML MB | Chromium s | drawn in page ms | page says | "
        "script errors | peak MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        drawn = "-" if r.get("drawn_ms") is None else f"{r['drawn_ms']:.0f}"
        lines.append(
            f"| {r['case']} | {r['N']} | {r['k']} | {r['3dm_s']:.2f} | {r['mb_3dm']:.2f} | "
            f"{r['drawings_s']:.1f} | {r['mb_drawings']:.2f} | {r['site_s']:.1f} | "
            f"{r['mb_site']:.2f} | {r['glb_s']:.2f} | {r['mb_glb']:.2f} | {r['html_s']:.2f} | "
            f"{r['mb_html']:.2f} | {r.get('chromium_wall_s', float('nan')):.1f} | {drawn} | "
            f"{r.get('status')} | {r.get('errors')} | {r['peak_rss_mb']:.0f} |"
        )
    return publish(lines, md, "docs/benchmarks.md", "files")
