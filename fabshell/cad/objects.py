"""A package as the objects of a CAD kernel's Python API, for scripts that go on
from it: a build123d ``Compound`` tree (:func:`build123d_compound`) or a CadQuery
``Assembly`` (:func:`cadquery_assembly`).

Both hold the same tree as ``assembly.step``: the shell, a node per mold
(``M01`` ..., in its colour), under it a solid per element (``E0001`` ..., the
mold's colour), in millimetres, built from the manifest by the same OCCT code
as the package's STEP (:func:`fabshell.cad.export.build_solids`).  Each comes
from its own extra, installed beside that kernel: ``fabshell[build123d]``
(OCP 8.0) or ``fabshell[cadquery]`` (CadQuery 2.8, OCP 7.9); fabshell runs on
either (:mod:`fabshell.cad.ocp`).

    from fabshell.api import cadquery_assembly
    assy = cadquery_assembly("exports/c2-192")   # then assy.export("shell.step"), show(assy)

Here they take the package's manifest (a dict); :mod:`fabshell.api` reads it from
the package's folder.
"""

from __future__ import annotations

from ..errors import ExportError


def package_solids(man: dict) -> list[tuple[str, tuple, list]]:
    """``[(mold id, (r, g, b) sRGB, [(element id, TopoDS_Solid mm)])]`` of the package
    whose manifest is ``man``, molds in the manifest's order, members in theirs."""
    from ..core.colours import cluster_colours
    from .export import build_solids, scale_mm

    solids, _ = build_solids(man)
    index = {e["id"]: i for i, e in enumerate(man["elements"])}
    colours = cluster_colours(len(man["clusters"]))
    tree = [
        (
            c["id"],
            tuple(map(float, colours[i])),
            [(m, scale_mm(solids[index[m]])) for m in c["members"]],
        )
        for i, c in enumerate(man["clusters"])
    ]
    return tree


def build123d_compound(man: dict):
    """The package of manifest ``man`` as a build123d ``Compound``: ``label`` the case, a
    child ``Compound`` per mold (``label``, ``color``), under each a ``Solid`` per
    element (``label``, ``color``); millimetres."""
    try:
        from build123d import Color, Compound, Solid
    except ImportError as exc:
        raise ExportError(
            f"build123d is not installed ({exc}): pip install 'fabshell[build123d]'"
        ) from exc
    molds = []
    for mold, rgb, members in package_solids(man):
        parts = []
        for name, shape in members:
            s = Solid(shape)
            s.label, s.color = name, Color(*rgb)
            parts.append(s)
        molds.append(Compound(children=parts, label=mold, color=Color(*rgb)))
    return Compound(children=molds, label=man["case"])


def cadquery_assembly(man: dict):
    """The package of manifest ``man`` as a CadQuery ``Assembly`` named after the case: a
    sub-assembly per mold (``name``, ``color``), under each a part per element
    (``name``, ``color``, its solid where it is in the shell); millimetres."""
    try:
        import cadquery as cq
    except ImportError as exc:
        raise ExportError(
            f"CadQuery is not installed ({exc}): pip install 'fabshell[cadquery]'"
        ) from exc
    assy = cq.Assembly(name=man["case"])
    for mold, rgb, members in package_solids(man):
        colour = cq.Color(*rgb)
        sub = cq.Assembly(name=mold, color=colour)
        for name, shape in members:
            sub.add(cq.Solid(shape), name=name, color=colour)
        assy.add(sub, name=mold, color=colour)
    return assy
