"""Joints that open and slide: each contact as a CalculiX ``*CONTACT PAIR`` with
friction (``joint = "contact"``).  Plain lines and arrays; no I/O.

Every contact of the package is a surface-to-surface pair (slave: the
dependent side ``b``, master: the independent side ``a``, both element-face
surfaces), with one interaction ``JOINT``:

- normal: linear penalty, ``p = K g`` for an overclosure ``g``, with
  ``K = CONTACT_SLOPE_PER_E * E`` per metre (CalculiX's guide: 5-50 E for
  surface-to-surface contact) and a small tension ``TENSION_AT_CLEARANCE_PA``
  at large clearance (CalculiX's ``sigma_inf``); ``ADJUST`` moves slave nodes
  within ``ADJUST_M`` onto the master side, so the dry joints start closed;
- tangential: Coulomb friction ``mu`` (``friction``, default 0.6: EN 1992-1-1
  6.2.5, a smooth concrete interface) with stick slope ``STICK_SLOPE_SHARE * K``.

Stabilization.  An element held only by its joints is a free body until they
carry load, and friction is not active in the first iteration: without help
CalculiX moves a node by 4.5e7 m and stops with "too many cutbacks" (measured
on c2-48, C3D8).  So every slave node is joined to the nearest node of the
master side by three weak springs (``SPRING2``, x, y, z; stiffness
``STABILIZATION_SHARE * K * a``, ``a`` the slave sides' mean area per node).
They are part of the model: what they carry is measured
(:func:`spring_share`, c2-48: 2.2 % of the weight) and reported with the
results.  Measured on c2-48 (C3D8, 2 x 2 x 2): a share of 1e-5 converges in
12 s; 1e-4 converges but the springs carry 12 % of the weight; 1e-6 and
removing the springs in a second step (``*MODEL CHANGE``) end in "too many
cutbacks", the contact states chattering between iterations.

Limits, measured: linear cells only (C3D20R was still cutting back its
increments after 10 min on c2-48, :data:`~fabshell.fea.options.CONTACT_CELL`);
c2-192 (5,184 nodes) did not converge with any setting tried
(docs/experiments.md), so contact is for small assemblies and single regions.
"""

from __future__ import annotations

import numpy as np

from ..elements.joints import side_faces
from .model import FeaModel

#: the penalty slope K of the joints' normal contact, as a multiple of Young's modulus per m
CONTACT_SLOPE_PER_E = 10.0
#: the stick slope of the friction law, as a share of K
STICK_SLOPE_SHARE = 0.1
#: CalculiX's sigma_inf: the (small) tension a joint carries at large clearance, Pa
TENSION_AT_CLEARANCE_PA = 1e3
#: slave nodes within this distance of the master side are moved onto it at the start, m
ADJUST_M = 2e-3
#: each stabilization spring's stiffness as a share of K x the slave area per node
STABILIZATION_SHARE = 1e-5
#: the step's increments: first, least and largest, as shares of the step
INCREMENTS = (0.05, 1e-6, 0.25)
MAX_INCREMENTS = 1000


def contact_slope_pa_m(model: FeaModel) -> float:
    """K, Pa per m of overclosure."""
    return CONTACT_SLOPE_PER_E * model.options.young_gpa * 1e9


def stabilization_springs(model: FeaModel) -> tuple[np.ndarray, float]:
    """``(pairs (s, 2), stiffness N/m)``: each slave node not held by a support
    (0-based) with the nearest node of its contact's master side, and the one
    stiffness of every spring, ``STABILIZATION_SHARE * K`` x the slave sides'
    mean area per node (over the springs)."""
    K = contact_slope_pa_m(model)
    held = np.zeros(len(model.mesh.nodes), bool)
    held[model.support_nodes] = True
    X = model.mesh.nodes
    quads = side_faces(model.corners)  # (n, 4, 4, 3): each side's four corners, in order
    pairs, area_sum = [], 0.0
    for c in model.contacts:
        side = model.mesh.side_nodes(c.b, c.side_b)
        slave = side[~held[side]]
        master = model.mesh.side_nodes(c.a, c.side_a)
        if not len(slave) or not len(master):
            continue
        d = np.linalg.norm(X[slave, None, :] - X[None, master, :], axis=2)
        P = quads[c.b, c.side_b]
        area = 0.5 * np.linalg.norm(np.cross(P[2] - P[0], P[3] - P[1]))
        area_sum += len(slave) * area / len(side)
        pairs.append(np.column_stack([slave, master[np.argmin(d, axis=1)]]))
    if not pairs:
        return np.zeros((0, 2), np.int64), 0.0
    pairs = np.vstack(pairs)
    return pairs, STABILIZATION_SHARE * K * area_sum / len(pairs)


def contact_model_lines(model: FeaModel) -> tuple[list[str], list[str]]:
    """``(lines before the material, lines after the sections)``: the spring elements
    (numbered after the cells: CalculiX sizes its arrays by the largest element
    number), then the interaction, the pairs and the springs' stiffness (CalculiX
    reads a ``*SPRING`` only once the solid section is defined)."""
    K = contact_slope_pa_m(model)
    mu = model.options.friction
    pairs, k_s = stabilization_springs(model)
    elements, sections = [], []
    number = len(model.mesh.cells) + 1
    for dof in (1, 2, 3) if len(pairs) else ():
        elements.append(f"*ELEMENT, TYPE=SPRING2, ELSET=STAB{dof}")
        for a, b in pairs + 1:
            elements.append(f"{number}, {a}, {b}")
            number += 1
        sections += [f"*SPRING, ELSET=STAB{dof}", f"{dof}, {dof}", f"{k_s:.6e},,"]
    sections += [
        "*SURFACE INTERACTION, NAME=JOINT",
        "*SURFACE BEHAVIOR, PRESSURE-OVERCLOSURE=LINEAR",
        f"{K:.6g}, {TENSION_AT_CLEARANCE_PA:.6g}",
        "*FRICTION",
        f"{mu:.6g}, {STICK_SLOPE_SHARE * K:.6g}",
    ]
    for c in model.contacts:
        sections += [
            f"*CONTACT PAIR, INTERACTION=JOINT, TYPE=SURFACE TO SURFACE, ADJUST={ADJUST_M:g}",
            f"{model.surface_name(c.b, c.side_b)}, {model.surface_name(c.a, c.side_a)}",
        ]
    return elements, sections


def step_lines() -> list[str]:
    """The opening of the nonlinear static step."""
    first, least, largest = INCREMENTS
    return [f"*STEP, INC={MAX_INCREMENTS}", "*STATIC", f"{first:g}, 1., {least:g}, {largest:g}"]


def spring_share(model: FeaModel, displacement: np.ndarray) -> float:
    """The share of the weight the stabilizing springs carry in all, in the
    direction where it is largest: ``max_d sum_s k_s |u_a,d - u_b,d| / W`` for
    displacements ``(p, 3)`` m (an upper bound: the springs' forces summed as
    magnitudes)."""
    pairs, k_s = stabilization_springs(model)
    du = np.abs(displacement[pairs[:, 0]] - displacement[pairs[:, 1]])
    return float(k_s * du.sum(axis=0).max(initial=0.0) / model.weight_n)
