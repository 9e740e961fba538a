"""Writing a fabrication package (SPEC section 9).  I/O only: every number written
was computed by the stages; this module lays them out in files.

The package is built in a staging folder and moved into place whole
(:mod:`fabshell.io.outdir`).  Writers run in order; the B-rep writers
(:mod:`fabshell.cad.export`) and the reports (:mod:`fabshell.io.report`) add their
files to the same staging folder.
"""

from __future__ import annotations

from pathlib import Path

from .manifest import build_manifest, cluster_ids, cluster_order
from .outputs import write_json, write_mesh


def write_meshes(folder: Path, r) -> None:
    """``mesh/relaxed.obj``, ``mesh/planar.obj``, ``mesh/optimized.obj`` (clusters as groups)."""
    mesh_dir = folder / "mesh"
    mesh_dir.mkdir(exist_ok=True)
    name = r.shell.name
    if r.stage is not None and r.stage.relaxed is not None:
        write_mesh(
            mesh_dir / "relaxed.obj", r.stage.relaxed.mesh, f"fabshell {name}: relaxed mesh, metres"
        )
    write_mesh(
        mesh_dir / "planar.obj", r.planar, f"fabshell {name}: planarized (symmetrized) mesh, metres"
    )
    a = r.search.assignment
    renum = cluster_order(a.labels, a.k)
    write_mesh(
        mesh_dir / "optimized.obj",
        r.optimized,
        f"fabshell {name}: optimized mesh, metres; groups = molds",
        groups=renum[a.labels],
        group_names=cluster_ids(a.k),
    )


def write_package(
    folder: str | Path,
    r,
    log_text: str = "",
    brep: bool = True,
    progress=None,
    report: bool = True,
    effective: dict | None = None,
) -> dict:
    """Write every file of the package of run result ``r`` into ``folder`` (created
    if need be, with its parents); returns the manifest.

    ``effective``: the design file of the run (recorded so that it can be re-run exactly)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest = build_manifest(r)
    if effective is not None:
        manifest["effective_config"] = effective
    write_meshes(folder, r)
    if r.search.journal is not None:  # what a later run resumes the search from
        from .journal import JOURNAL_FILE, write_journal

        write_journal(folder / JOURNAL_FILE, r.search.journal)
    if brep:
        manifest["files"] = write_fabrication_files(folder, manifest, progress)
    write_json(folder / "manifest.json", manifest)
    if report:
        from .report import write_report

        write_report(folder, manifest)
    if progress is not None:
        progress(f"package: {len(manifest['elements'])} elements, {manifest['k']} molds written")
        log_text = progress.text() if hasattr(progress, "text") else log_text
    (folder / "fabshell.log").write_text(log_text, encoding="utf-8")
    return manifest


def summary_line(manifest: dict) -> str:
    m = manifest["metrics"]
    ok = "all tolerances met" if manifest["feasible"] else "FAILS " + ", ".join(manifest["failing"])
    return (
        f"{manifest['case']}: N={manifest['N']} k={manifest['k']} "
        f"(largest set {manifest['set_sizes'][0]}, smallest {manifest['set_sizes'][-1]}); "
        f"congruence {m['congruence_error_mm']['value']:.3f} mm, facing {m['facing_deviation_rad']['value']:.4f} rad, "
        f"surface {m['surface_deviation_m']['value']:.4f} m, planarity {m['planarity_mm']['value']:.3f} mm, "
        f"volume spread {m['volume_spread']['value']:.4f}"
        + (
            f", joints open {m['joints_open']['value']:.2f} mm beyond the nominal"
            if "joints_open" in m
            else ""
        )
        + f"; {ok}"
    )


def write_fabrication_files(folder: Path, manifest: dict, progress=None) -> dict:
    """The B-rep files (:func:`fabshell.cad.export.write_brep`), the Rhino file
    (:func:`fabshell.cad.rhino.write_3dm`), the shop drawings
    (:func:`fabshell.io.drawings.write_drawings`), the site's files
    (:func:`fabshell.io.marking_plan.write_site_files`) and ``bom.csv`` of a
    package into ``folder``; returns ``{file: bytes}``."""
    from ..cad.export import write_brep
    from ..cad.rhino import write_3dm
    from .bom import write_bom
    from .drawings import write_drawings
    from .marking_plan import write_site_files

    files = write_brep(folder, manifest, progress=progress)
    files["assembly.3dm"] = write_3dm(folder / "assembly.3dm", manifest, progress)
    files.update(write_drawings(folder, manifest, progress))
    files.update(write_site_files(folder, manifest, progress))
    write_bom(folder / "bom.csv", manifest, manifest["parameters"]["density_kg_m3"])
    files["bom.csv"] = (Path(folder) / "bom.csv").stat().st_size
    return dict(sorted(files.items()))
