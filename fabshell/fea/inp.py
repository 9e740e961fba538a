"""The model as a CalculiX / Abaqus input deck (``model.inp``).  I/O only.

Units SI: m, N, Pa, kg/m3.  Names, all as in the manifest:

- ``*ELSET`` per element (``E0001`` ...), per mold (``M01`` ..., its members) and
  ``EALL``; ``*NSET`` per element (``N_E0001``), ``NALL``, ``SUPPORTS`` (every
  node a support holds) and ``REACTING`` (held and dependent nodes);
- ``*SURFACE`` per element side: ``E0001_S2`` (element faces) for every contact
  side, supported side (``SUP_E0001_S2``) and free side (``FREE_E0001_S2``); the
  dependent side of each tie also as a node surface ``E0002_S0_N``;
- the tie equations of every contact (``*EQUATION``, :mod:`fabshell.fea.ties`), or
  with ``joint = "tie"`` one ``*TIE`` per contact (``T0001`` ...: dependent node
  surface, independent element surface), or with ``joint = "contact"`` one
  ``*CONTACT PAIR`` per contact with friction and weak stabilizing springs, in a
  nonlinear step (:mod:`fabshell.fea.contact`);
- ``*BOUNDARY``: ``SUPPORTS`` fixed in x, y, z; ``*DLOAD`` gravity on ``EALL``;
  ``*NODE PRINT`` of the support reactions (totals) and of every displacement,
  ``*EL PRINT`` of the stresses (into ``model.dat``), and the same into ``model.frd``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .contact import contact_model_lines, step_lines
from .model import FeaModel

_PER_LINE = 8


def _ids(values) -> list[str]:
    values = [str(v) for v in values]
    return [", ".join(values[i : i + _PER_LINE]) for i in range(0, len(values), _PER_LINE)]


def _surface(model: FeaModel, element: int, side: int, name: str) -> list[str]:
    cells, faces = model.mesh.side_faces(element, side)
    return [f"*SURFACE, NAME={name}, TYPE=ELEMENT"] + [
        f"{c + 1}, S{f}" for c, f in zip(cells, faces, strict=True)
    ]


def _equations(model: FeaModel) -> list[str]:
    """``*EQUATION`` of each dependent node and direction, from the flattened ties."""
    F = model.tie_matrix
    out = []
    for c in model.contacts:
        if not len(c.tie.nodes):
            continue
        out.append(
            f"** tie: {model.element_ids[c.b]} side {c.side_b} on "
            f"{model.element_ids[c.a]} side {c.side_a}"
        )
        for d in c.tie.nodes:
            lo, hi = F.indptr[d], F.indptr[d + 1]
            ks, ws = F.indices[lo:hi], F.data[lo:hi]
            for dof in (1, 2, 3):
                terms = [f"{d + 1}, {dof}, 1."] + [
                    f"{k + 1}, {dof}, {-w:.12g}" for k, w in zip(ks, ws, strict=True)
                ]
                out += ["*EQUATION", str(len(terms))]
                out += [", ".join(terms[i : i + 4]) for i in range(0, len(terms), 4)]
    return out


def inp_lines(model: FeaModel) -> list[str]:
    """The deck as lines (see module docstring)."""
    mesh, opt = model.mesh, model.options
    out = [
        "*HEADING",
        f"fabshell analysis model of {model.case}: {len(model.element_ids)} elements, "
        f"{len(mesh.cells)} {mesh.cell_type} cells; SI units (m, N, Pa, kg/m3)",
        "*NODE, NSET=NALL",
    ]
    out += [f"{i + 1}, {x:.9g}, {y:.9g}, {z:.9g}" for i, (x, y, z) in enumerate(mesh.nodes)]
    cell_ids = np.arange(1, len(mesh.cells) + 1)
    for e, eid in enumerate(model.element_ids):
        on = np.flatnonzero(mesh.cell_element == e)
        out.append(f"*ELEMENT, TYPE={mesh.cell_type}, ELSET={eid}")
        for c in on:
            nodes = mesh.cells[c] + 1
            # a data line holds at most 16 numbers: a C3D20 continues on a second line
            row = [str(cell_ids[c])] + [str(n) for n in nodes]
            out.append(", ".join(row[:16]) + ("," if len(row) > 16 else ""))
            if len(row) > 16:
                out.append(", ".join(row[16:]))
    # nodes are numbered element by element, so each element's nodes are one range
    n_el = len(model.element_ids)
    first = np.searchsorted(mesh.node_element, np.arange(n_el)) + 1
    last = np.searchsorted(mesh.node_element, np.arange(n_el), side="right")
    for eid, lo, hi in zip(model.element_ids, first, last, strict=True):
        out += [f"*NSET, NSET=N_{eid}, GENERATE", f"{lo}, {hi}, 1"]
    by_mold: dict[str, list[str]] = {}
    for eid, mold in zip(model.element_ids, model.molds, strict=True):
        by_mold.setdefault(mold, []).append(eid)
    for mold in sorted(by_mold):
        out += [f"*ELSET, ELSET={mold}"] + _ids(by_mold[mold])
    out += ["*ELSET, ELSET=EALL"] + _ids(sorted(by_mold))
    out += ["*NSET, NSET=SUPPORTS"] + _ids(model.support_nodes + 1)
    # the nodes whose forces make the support reactions: held ones and dependent ones
    reacting = np.union1d(model.support_nodes, model.dependent_nodes)
    out += ["*NSET, NSET=REACTING"] + _ids(reacting + 1)

    for e, j, kind in model.named_sides():
        out += _surface(model, e, j, model.surface_name(e, j, kind))
    if opt.joint == "tie":  # the dependent sides' nodes as node surfaces
        for c in model.contacts:
            if len(c.tie.nodes):
                nset = model.surface_name(c.b, c.side_b) + "_N"
                out += [f"*NSET, NSET={nset}"] + _ids(c.tie.nodes + 1)
                out += [f"*SURFACE, NAME={nset}, TYPE=NODE", nset]

    if opt.joint == "contact":
        springs, contact = contact_model_lines(model)
        out += springs
    out += [
        "*MATERIAL, NAME=CONCRETE",
        "*ELASTIC",
        f"{opt.young_gpa * 1e9:.6g}, {opt.poisson:.6g}",
        "*DENSITY",
        f"{model.density_kg_m3:.6g}",
        "*SOLID SECTION, ELSET=EALL, MATERIAL=CONCRETE",
    ]
    if opt.joint == "equation":
        out += _equations(model)
    elif opt.joint == "tie":
        for t, c in enumerate(model.contacts, 1):
            if not len(c.tie.nodes):
                continue  # every node of that side is already tied or held
            out += [
                f"*TIE, NAME=T{t:04d}, POSITION TOLERANCE={c.tolerance_m:.6g}, ADJUST=NO",
                f"{model.surface_name(c.b, c.side_b)}_N, {model.surface_name(c.a, c.side_a)}",
            ]
    elif opt.joint == "contact":
        out += contact
    out += ["*BOUNDARY", "SUPPORTS, 1, 3"]
    load = ["*DLOAD", f"EALL, GRAV, {opt.gravity_m_s2:.6g}, 0., 0., -1."]
    out += (step_lines() if opt.joint == "contact" else ["*STEP", "*STATIC"]) + load
    out += [
        "*NODE PRINT, NSET=SUPPORTS, TOTALS=ONLY",
        "RF",
        "*NODE PRINT, NSET=REACTING",
        "RF",
        "*NODE PRINT, NSET=NALL",
        "U",
        "*EL PRINT, ELSET=EALL",
        "S",
        "*NODE FILE",
        "U, RF",
        "*EL FILE",
        "S",
        "*END STEP",
    ]
    return out


def write_inp(path: str | Path, model: FeaModel) -> Path:
    """Write the deck to ``path``; returns it."""
    path = Path(path)
    path.write_text("\n".join(inp_lines(model)) + "\n", encoding="ascii")
    return path
