"""The stage order, and nothing else: input -> form finding -> planarization -> ...

Each stage lives in its own module and takes and returns plain data; this
module chains them, times them and collects what the reports need.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .formfind import FormFindOptions, FormFindResult, form_find, form_find_levels
from .geometry import diagonal_distance
from .inputs import ShellInput
from .mesh import QuadMesh
from .planarize import PlanarizeResult, planarize
from .progress import call


@dataclass(frozen=True)
class FormFindStage:
    """Relaxed and planarized meshes with their figures."""

    shell: ShellInput
    options: FormFindOptions
    relaxed: FormFindResult
    planar: PlanarizeResult

    @property
    def mesh(self) -> QuadMesh:
        return self.planar.mesh

    def summary(self) -> dict:
        relaxed = self.relaxed.mesh
        planar = self.planar.mesh
        return {
            "schema": "fabshell.formfind/1",
            "name": self.shell.name,
            "source": self.shell.source,
            "parameters": {
                "solver": self.options.solver.value,
                "rise_m": self.options.rise_m,
                "stiffness": self.options.stiffness,
                "rest_length_factor": self.options.rest_length_factor,
                "dr_eps": self.options.dr_eps,
                "tol_residual": self.options.tol_residual,
            },
            "n_faces": relaxed.n_faces,
            "n_vertices": relaxed.n_vertices,
            "tags": relaxed.tag_counts(),
            "mean_edge_length_m": relaxed.mean_edge_length(),
            "mean_edge_length_planar_m": planar.mean_edge_length(),
            "span_m": relaxed.span(),
            "rise_m": self.relaxed.rise_m,
            "load_scale": self.relaxed.load_scale,
            "formfind": {
                "solver": self.relaxed.solver,
                "converged": self.relaxed.converged,
                "iterations": self.relaxed.iterations,
                "residual": self.relaxed.residual,
            },
            "relaxed_max_planarity_mm": float(
                np.max(np.abs(diagonal_distance(relaxed.face_points()))) * 1e3
            ),
            "planarization": self.planar.to_dict(),
            "max_planarity_mm": self.planar.max_planarity_m * 1e3,
            "timings_s": {"formfind": self.relaxed.seconds, "planarize": self.planar.seconds},
        }


def run_formfind(
    shell: ShellInput, options: FormFindOptions | None = None, progress=None
) -> FormFindStage:
    """Form-find and planarize ``shell`` (SPEC sections 3-4)."""
    if options is None:
        options = FormFindOptions(rise_m=shell.rise_m)
    t = time.perf_counter()
    call(progress, f"form finding {shell.mesh.n_faces} faces ({options.solver.value})")
    if shell.base is not None and shell.levels > 0:
        relaxed = form_find_levels(shell.base, shell.levels, options, progress)
    else:
        relaxed = form_find(shell.mesh, options, progress=progress)
    call(progress, f"form finding done in {time.perf_counter() - t:.2f} s")
    planar = planarize(relaxed.mesh, progress=progress)
    return FormFindStage(shell, options, relaxed, planar)
