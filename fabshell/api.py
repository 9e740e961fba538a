"""The Python API in one call: :func:`run` a built-in case, an OBJ file or arrays,
then :func:`~fabshell.io.package.write_package` its result.

>>> import fabshell
>>> r = fabshell.run("c2-48", max_attempts=200)              # doctest: +SKIP
>>> r.search.k, r.metrics.feasible                           # doctest: +SKIP
>>> fabshell.write_package("exports/c2-48", r)               # doctest: +SKIP

The same stages and checks as ``fabshell run`` (the CLI is a layer over
this): bad input raises :class:`~fabshell.errors.InputError`, a shell whose
planar form is lost :class:`~fabshell.errors.FormError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .pipeline import RunResult


def run(
    source: str | Path | tuple[np.ndarray, np.ndarray],
    *,
    supports: list[str] | str | None = None,
    level: int = 0,
    rise_m: float | None = None,
    release_corners: int | str = 0,
    formfound: bool = False,
    progress=None,
    resume: str | Path | None = None,
    **parameters,
) -> RunResult:
    """Run the whole pipeline on ``source`` and return its :class:`~fabshell.pipeline.RunResult`.

    ``source``: a built-in case name (``fabshell cases``), a path to an OBJ quad
    mesh, or ``(vertices (n, 3) or (n, 2) m, faces (f, 4) 0-based)``.  For a
    mesh: ``supports`` (rules of :mod:`fabshell.io.supports`, e.g. ``"boundary"``;
    an OBJ may carry a ``.tags.json`` instead), ``level`` extra subdivisions,
    ``rise_m`` (default: the case's, or 0.2 x a plan's shorter extent),
    ``release_corners`` (edges, or ``"auto"``), ``formfound`` (the mesh is
    already form-found).  ``parameters``: any of :data:`fabshell.params.PARAMETERS`
    (``tol_congruence_mm=3.0``, ``max_attempts=500``, ...).  ``progress``: a
    callable taking one line of text.  ``resume``: a package folder of an
    earlier run of the same shell and parameters whose k search goes on
    (``max_attempts`` larger than that run's), to the answer of a run given
    that budget from the start.
    """
    from .errors import InputError
    from .io.cases import case_names
    from .io.inputs import default_rise_m, load_case, load_mesh_arrays, load_mesh_file
    from .params import RunParameters
    from .pipeline import run_shell
    from .shape.formfind import FormFindOptions

    params = RunParameters.from_dict(parameters, "fabshell.run")
    if isinstance(source, tuple):
        vertices, faces = source
        shell = load_mesh_arrays(vertices, faces, supports, level, formfound, release_corners)
    elif isinstance(source, str) and source in case_names():
        if supports is not None or release_corners or formfound:
            raise InputError(f"{source} is a built-in case: it has its own supports")
        shell = load_case(source, level)
    elif Path(source).suffix.lower() == ".obj" or Path(source).is_file():
        shell = load_mesh_file(source, supports, level, formfound, release_corners)
    else:
        raise InputError(
            f"{source!r} is neither a built-in case ({', '.join(case_names())}) nor an OBJ file"
        )
    rise = rise_m if rise_m is not None else shell.rise_m
    if rise is None and not formfound:
        rise = default_rise_m(shell.mesh)
    journal = None
    if resume is not None:
        from .io.journal import read_journal

        journal = read_journal(resume)
    return run_shell(
        shell, params, FormFindOptions(rise_m=rise), progress, formfound, resume=journal
    )


def build123d_compound(folder: str | Path):
    """The package in ``folder`` as a build123d ``Compound`` tree (the case, a
    ``Compound`` per mold, a ``Solid`` per element, names and colours of
    ``assembly.step``, mm): :func:`fabshell.cad.objects.build123d_compound`.
    Needs ``fabshell[build123d]``."""
    from .cad.objects import build123d_compound as compound
    from .io.manifest import load_manifest

    return compound(load_manifest(Path(folder)))


def cadquery_assembly(folder: str | Path):
    """The package in ``folder`` as a CadQuery ``Assembly`` (a sub-assembly per mold,
    a part per element, names and colours of ``assembly.step``, mm):
    :func:`fabshell.cad.objects.cadquery_assembly`.  Needs ``fabshell[cadquery]``."""
    from .cad.objects import cadquery_assembly as assembly
    from .io.manifest import load_manifest

    return assembly(load_manifest(Path(folder)))
