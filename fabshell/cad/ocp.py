"""The OCP names fabshell uses that differ between OCP 7.9 (CadQuery 2.8's) and OCP
8.0 (build123d 0.13's), in one place: fabshell runs on either.

OCP 8 moved OCCT's collection classes to ``OCP.collections`` under generic names
(``TColStd_Array1OfReal`` is ``Array1_double``, ``TDF_LabelSequence`` is
``Sequence_TDF_Label``) and dropped the ``_s`` twins of ``TopoDS``' casts
(``TopoDS.Edge`` is in both).  Everything else fabshell calls is the same in both.
"""

from __future__ import annotations

from ..errors import ExportError

try:
    import OCP  # noqa: F401
except ImportError as exc:  # pragma: no cover - an install without an OCP
    raise ExportError(
        "fabshell needs OpenCascade's OCP, which comes with build123d or CadQuery: "
        "pip install 'fabshell[build123d]' (or 'fabshell[cadquery]' beside CadQuery 2.8)"
    ) from exc

try:  # OCP 8
    from OCP.collections import (
        Array1_double,
        Array1_gp_Pnt,
        Array1_int,
        Array2_gp_Pnt,
        Sequence_TDF_Label,
    )

    OCP_VERSION = 8
except ImportError:  # OCP 7.9
    from OCP.TColgp import TColgp_Array1OfPnt as Array1_gp_Pnt
    from OCP.TColgp import TColgp_Array2OfPnt as Array2_gp_Pnt
    from OCP.TColStd import TColStd_Array1OfInteger as Array1_int
    from OCP.TColStd import TColStd_Array1OfReal as Array1_double
    from OCP.TDF import TDF_LabelSequence as Sequence_TDF_Label

    OCP_VERSION = 7

__all__ = [
    "OCP_VERSION",
    "Array1_double",
    "Array1_gp_Pnt",
    "Array1_int",
    "Array2_gp_Pnt",
    "Sequence_TDF_Label",
]
