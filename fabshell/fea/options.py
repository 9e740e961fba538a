"""The FEA model's parameters, each default written once (:data:`FEA_PARAMETERS`).

Material defaults are those of a C30/37 precast concrete (EN 1992-1-1 table
3.1: E_cm = 33 GPa, Poisson's ratio 0.2); the density is the package's own
(``density_kg_m3`` of the run, as in ``bom.csv``) unless one is given here.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..errors import InputError
from ..params import Parameter, check_value

FEA_PARAMETERS: dict[str, Parameter] = {
    "divisions": Parameter(
        2, 1, 32, "", "cells along each side of an element, in plan", "--divisions", metavar="N"
    ),
    "layers": Parameter(
        2, 1, 16, "", "cells through an element's thickness", "--layers", metavar="N"
    ),
    "cell": Parameter(
        "C3D20R",
        None,
        None,
        "",
        "C3D20R (20-node hexahedra, reduced integration), C3D8 (8-node hexahedra), "
        "C3D10 (10-node tetrahedra, six to a hexahedral cell)",
        "--cell",
        choices=("C3D20R", "C3D8", "C3D10"),
    ),
    "joint": Parameter(
        "equation",
        None,
        None,
        "",
        "equation (each contact bonded by *EQUATION ties fabshell computes, so that the "
        "reactions are complete) or tie (CalculiX's *TIE: bonded too, its master faces "
        "triangulated, and its printed reactions leave out what the ties carry into the "
        "supports) or contact (CalculiX *CONTACT PAIR with friction: joints that open and "
        "slide, a nonlinear solve)",
        "--joint",
        choices=("equation", "tie", "contact"),
    ),
    "friction": Parameter(
        0.6,
        0.0,
        2.0,
        "",
        "friction coefficient of the joints with --joint contact (0.6: a smooth concrete "
        "interface, EN 1992-1-1 6.2.5)",
        "--friction",
        metavar="MU",
    ),
    "support": Parameter(
        "fixed",
        None,
        None,
        "",
        "fixed (a supported side face held) or pinned (its bottom edge held); a vertex "
        "support holds its element's vertical edge there either way",
        "--support",
        choices=("fixed", "pinned"),
    ),
    "young_gpa": Parameter(33.0, 1e-3, 1e4, "GPa", "Young's modulus", "--young-gpa", metavar="GPA"),
    "poisson": Parameter(0.2, 0.0, 0.499, "", "Poisson's ratio", "--poisson", metavar="NU"),
    "density_kg_m3": Parameter(
        None,
        1.0,
        50000.0,
        "kg/m3",
        "density (default: the package's, as in bom.csv)",
        "--density",
        metavar="KG_M3",
    ),
    "gravity_m_s2": Parameter(
        9.81, 0.0, 100.0, "m/s2", "gravity, along -z", "--gravity", metavar="M_S2"
    ),
}


#: the one cell type CalculiX's contact converges with here: on c2-48, C3D8 in 12 s;
#: C3D20R was still cutting back its increments after 10 min (fabshell.fea.contact)
CONTACT_CELL = "C3D8"


@dataclass(frozen=True)
class FeaOptions:
    """How the analysis model is built (see :data:`FEA_PARAMETERS`)."""

    divisions: int = FEA_PARAMETERS["divisions"].default
    layers: int = FEA_PARAMETERS["layers"].default
    cell: str = FEA_PARAMETERS["cell"].default
    joint: str = FEA_PARAMETERS["joint"].default
    friction: float = FEA_PARAMETERS["friction"].default
    support: str = FEA_PARAMETERS["support"].default
    young_gpa: float = FEA_PARAMETERS["young_gpa"].default
    poisson: float = FEA_PARAMETERS["poisson"].default
    density_kg_m3: float | None = FEA_PARAMETERS["density_kg_m3"].default
    gravity_m_s2: float = FEA_PARAMETERS["gravity_m_s2"].default

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and FEA_PARAMETERS[f.name].default is None:
                continue  # the package's own (density)
            check_value(f.name, value, FEA_PARAMETERS[f.name])
        if self.joint == "contact" and self.cell != CONTACT_CELL:
            raise InputError(
                f"--joint contact needs --cell {CONTACT_CELL} (got {self.cell}): CalculiX's "
                "surface-to-surface contact on quadratic cell faces did not converge (docs/fea.md)"
            )

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}
