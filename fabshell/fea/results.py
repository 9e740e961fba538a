"""What a solved model says: reactions against the weight, the largest
displacement, the principal stresses (plain numbers from arrays; no I/O).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .contact import spring_share
from .loads import gravity_loads, support_reactions
from .model import FeaModel


@dataclass(frozen=True)
class FeaResult:
    """The figures of one static self-weight analysis (SI units).

    ``reaction_n (3,)`` the sum of the support reactions; ``weight_n`` the model's
    self-weight (volume x density x g); ``reaction_error`` ``|R_z - W| / W``;
    ``horizontal_error`` ``|(R_x, R_y)| / W``; ``max_displacement_m`` and the node
    and element where it is; ``max_principal_pa`` / ``min_principal_pa`` the
    largest tension and compression over all integration points, with their
    elements; ``ccx_seconds``, ``ccx_max_rss_mb``; ``reactions_complete``: False
    with CalculiX ``*TIE`` joints, whose shares of the reactions are unknown (the
    reactions are then the held nodes' own, docs/fea.md); ``stabilization_share``
    with contact joints: the share of the weight their stabilizing springs carry
    (:func:`~fabshell.fea.contact.spring_share`; None otherwise)."""

    reaction_n: tuple[float, float, float]
    weight_n: float
    reaction_error: float
    horizontal_error: float
    max_displacement_m: float
    max_displacement_element: str
    max_principal_pa: float
    max_principal_element: str
    min_principal_pa: float
    min_principal_element: str
    nodes: int
    cells: int
    ccx_seconds: float
    ccx_max_rss_mb: float
    reactions_complete: bool
    stabilization_share: float | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["reaction_n"] = list(self.reaction_n)
        return d


def principal_stresses(S: np.ndarray) -> np.ndarray:
    """Eigenvalues ``(p, 3)`` ascending of stress tensors ``S (p, 6)`` (xx yy zz xy xz yz)."""
    T = np.empty((len(S), 3, 3))
    T[:, 0, 0], T[:, 1, 1], T[:, 2, 2] = S[:, 0], S[:, 1], S[:, 2]
    T[:, 0, 1] = T[:, 1, 0] = S[:, 3]
    T[:, 0, 2] = T[:, 2, 0] = S[:, 4]
    T[:, 1, 2] = T[:, 2, 1] = S[:, 5]
    return np.linalg.eigvalsh(T)


def summarize(
    model: FeaModel,
    rf: np.ndarray,
    displacement: np.ndarray,
    stress: np.ndarray,
    stress_cells: np.ndarray,
    ccx: dict,
) -> FeaResult:
    """The :class:`FeaResult` of printed forces ``rf (p, 3)`` (zero where not
    printed), displacements ``(p, 3)`` m, stresses ``(q, 6)`` Pa at integration
    points of cells ``stress_cells (q,)`` (0-based)."""
    opt = model.options
    loads = gravity_loads(model.mesh, model.density_kg_m3, opt.gravity_m_s2)
    complete = opt.joint in ("equation", "contact")
    ties = model.tie_matrix if opt.joint == "equation" else None
    R = support_reactions(rf, loads, model.support_nodes, ties).sum(axis=0)
    W = model.weight_n
    mag = np.linalg.norm(displacement, axis=1)
    node = int(np.argmax(mag))
    p = principal_stresses(stress)
    hi, lo = int(np.argmax(p[:, 2])), int(np.argmin(p[:, 0]))
    eid = model.element_ids
    cell_el = model.mesh.cell_element
    return FeaResult(
        reaction_n=tuple(float(x) for x in R),
        weight_n=float(W),
        reaction_error=float(abs(R[2] - W) / W),
        horizontal_error=float(np.hypot(R[0], R[1]) / W),
        max_displacement_m=float(mag[node]),
        max_displacement_element=eid[model.mesh.node_element[node]],
        max_principal_pa=float(p[hi, 2]),
        max_principal_element=eid[cell_el[stress_cells[hi]]],
        min_principal_pa=float(p[lo, 0]),
        min_principal_element=eid[cell_el[stress_cells[lo]]],
        nodes=len(model.mesh.nodes),
        cells=len(model.mesh.cells),
        ccx_seconds=float(ccx["seconds"]),
        ccx_max_rss_mb=float(ccx["max_rss_mb"]),
        reactions_complete=complete,
        stabilization_share=spring_share(model, displacement) if opt.joint == "contact" else None,
    )
