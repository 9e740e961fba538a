"""Symmetries of a shell and the orbits of its faces (SPEC section 5).

A symmetry is a rotation about a vertical axis or a reflection in a vertical
plane that maps the mesh onto itself: vertices onto vertices (within a
tolerance), tags onto equal tags, faces onto faces.  Faces of one orbit of
the *proper* symmetries (the rotations) are exactly congruent, so one set
per orbit, k = N/g, needs no optimization at all.

All symmetries of a mesh share one vertical axis through the centroid of
its vertices (any symmetry permutes the vertices, so it fixes their mean).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..core.mesh import QuadMesh


@dataclass(frozen=True)
class SymmetryOp:
    """One symmetry: ``x -> centre + R (x - centre)`` with ``R`` 3x3 (z unchanged).

    ``vertex_perm[i]``: the vertex that vertex i maps to.  ``face_perm[f]``:
    the face that face f maps to; ``face_shift[f]``: vertex j of f maps to
    vertex ``(j + shift) % 4`` of its image (rotations), or to
    ``(shift - j) % 4`` (reflections, which reverse the order).
    """

    R: np.ndarray
    proper: bool
    angle_deg: float
    vertex_perm: np.ndarray
    face_perm: np.ndarray
    face_shift: np.ndarray

    def apply(self, x: np.ndarray, centre: np.ndarray) -> np.ndarray:
        return centre + (x - centre) @ self.R.T

    def describe(self) -> str:
        if self.proper:
            return f"rotation {self.angle_deg:.1f} deg"
        return f"reflection in the vertical plane at {self.angle_deg:.1f} deg"


@dataclass(frozen=True)
class Symmetry:
    """The symmetry group of a mesh and the face and vertex orbits of its rotations.

    ``g``: number of proper symmetries (rotations, identity included).
    ``face_orbit (f,)``: orbit id of each face; ``orbit_rep (n_orbits,)``:
    the representative face of each orbit; ``face_op (f,)`` and
    ``face_shift (f,)``: the rotation (index into ``ops``) taking the
    representative onto the face, vertex j of the representative going to
    vertex ``(j + shift) % 4`` of the face.  ``mirror_orbit (n_orbits,)``:
    the orbit a reflection maps each orbit onto (itself when the orbit is
    mirror-symmetric; -1 without reflections).  ``vertex_rep``,
    ``vertex_op``: the same for vertices.
    """

    centre: np.ndarray
    ops: tuple[SymmetryOp, ...]
    face_orbit: np.ndarray
    orbit_rep: np.ndarray
    face_op: np.ndarray
    face_shift: np.ndarray
    mirror_orbit: np.ndarray
    vertex_rep: np.ndarray
    vertex_op: np.ndarray
    tol_m: float = field(default=0.0)

    @property
    def g(self) -> int:
        return sum(op.proper for op in self.ops)

    @property
    def n_orbits(self) -> int:
        return len(self.orbit_rep)

    @property
    def orbit_sizes(self) -> np.ndarray:
        return np.bincount(self.face_orbit, minlength=self.n_orbits)

    def describe(self) -> list[str]:
        return [op.describe() for op in self.ops]

    def to_dict(self) -> dict:
        return {
            "g": self.g,
            "n_symmetries": len(self.ops),
            "symmetries": self.describe(),
            "axis_xy_m": self.centre[:2].tolist(),
            "n_orbits": self.n_orbits,
            "tolerance_m": self.tol_m,
        }


def _rotation_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _reflection_z(phi: float) -> np.ndarray:
    """Reflection in the vertical plane through the axis at angle phi."""
    c, s = np.cos(2 * phi), np.sin(2 * phi)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])


def _face_lookup(faces: np.ndarray) -> dict[tuple[int, ...], int]:
    return {tuple(sorted(f)): i for i, f in enumerate(faces.tolist())}


def _try(mesh, R, proper, centre, tree, lookup, tol):
    v = mesh.vertices
    mapped = centre + (v - centre) @ R.T
    d, perm = tree.query(mapped, distance_upper_bound=tol)
    if not np.all(np.isfinite(d)):
        return None
    if len(np.unique(perm)) != len(perm) or not np.array_equal(mesh.tags[perm], mesh.tags):
        return None
    fp = perm[mesh.faces]
    face_perm = np.empty(mesh.n_faces, np.int64)
    face_shift = np.empty(mesh.n_faces, np.int64)
    faces = mesh.faces
    for f, row in enumerate(fp.tolist()):
        gidx = lookup.get(tuple(sorted(row)))
        if gidx is None:
            return None
        gf = faces[gidx]
        pos = int(np.flatnonzero(gf == row[0])[0])
        if proper:
            ok = all(gf[(pos + j) % 4] == row[j] for j in range(4))
        else:
            ok = all(gf[(pos - j) % 4] == row[j] for j in range(4))
        if not ok:
            return None
        face_perm[f] = gidx
        face_shift[f] = pos
    return perm, face_perm, face_shift


def detect_symmetry(mesh: QuadMesh, tol_rel: float = 1e-6) -> Symmetry:
    """Find every rotation about a vertical axis and reflection in a vertical plane
    that maps ``mesh`` (geometry, tags and faces) onto itself within ``tol_rel x span``."""
    v = mesh.vertices
    tol = tol_rel * max(mesh.span(), 1e-300)
    centre = np.array([v[:, 0].mean(), v[:, 1].mean(), 0.0])
    rel = v - centre
    r = np.hypot(rel[:, 0], rel[:, 1])
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    a = int(np.argmax(r))
    same = np.flatnonzero(
        (np.abs(r - r[a]) <= tol)
        & (mesh.tags == mesh.tags[a])
        & (mesh.valence == mesh.valence[a])
        & (np.abs(v[:, 2] - v[a, 2]) <= tol)
    )
    tree = cKDTree(v)
    lookup = _face_lookup(mesh.faces)
    found: dict[tuple, SymmetryOp] = {}
    for b in same:
        theta = float(ang[b] - ang[a])
        phi = float(0.5 * (ang[a] + ang[b]))
        for proper, R, deg in (
            (True, _rotation_z(theta), np.degrees(theta) % 360.0),
            (False, _reflection_z(phi), np.degrees(phi) % 180.0),
        ):
            res = _try(mesh, R, proper, centre, tree, lookup, tol)
            if res is None:
                continue
            perm, fperm, fshift = res
            key = (proper, tuple(perm[: min(len(perm), 64)].tolist()), int(perm.sum()))
            if key not in found:
                found[key] = SymmetryOp(R, proper, float(deg), perm, fperm, fshift)
    ops = sorted(found.values(), key=lambda op: (not op.proper, round(op.angle_deg, 6)))
    # identity first
    ops.sort(key=lambda op: not (op.proper and np.array_equal(op.vertex_perm, np.arange(len(v)))))
    return _orbits(mesh, centre, tuple(ops), tol)


def _orbits(mesh: QuadMesh, centre, ops, tol) -> Symmetry:
    proper = [i for i, op in enumerate(ops) if op.proper]
    nf = mesh.n_faces
    face_orbit = np.full(nf, -1, np.int64)
    face_op = np.zeros(nf, np.int64)
    face_shift = np.zeros(nf, np.int64)
    reps = []
    for f in range(nf):
        if face_orbit[f] >= 0:
            continue
        oid = len(reps)
        reps.append(f)
        for i in proper:
            g = ops[i].face_perm[f]
            if face_orbit[g] < 0:
                face_orbit[g] = oid
                face_op[g] = i
                face_shift[g] = ops[i].face_shift[f]
    n_orb = len(reps)
    mirror = np.full(n_orb, -1, np.int64)
    refl = [op for op in ops if not op.proper]
    if refl:
        mu = refl[0]
        mirror = face_orbit[mu.face_perm[np.asarray(reps)]]
    nv = mesh.n_vertices
    vrep = np.full(nv, -1, np.int64)
    vop = np.zeros(nv, np.int64)
    for i in range(nv):
        if vrep[i] >= 0:
            continue
        for k in proper:
            j = ops[k].vertex_perm[i]
            if vrep[j] < 0:
                vrep[j] = i
                vop[j] = k
    return Symmetry(
        centre=centre,
        ops=ops,
        face_orbit=face_orbit,
        orbit_rep=np.asarray(reps, np.int64),
        face_op=face_op,
        face_shift=face_shift,
        mirror_orbit=mirror,
        vertex_rep=vrep,
        vertex_op=vop,
        tol_m=tol,
    )


def symmetrize(mesh: QuadMesh, sym: Symmetry) -> QuadMesh:
    """The mesh averaged over its symmetry group: exactly symmetric (to round-off).

    ``x_i <- mean over ops s of  T_s^-1 (x_{p_s(i)})``; moves each vertex by
    at most the detection tolerance.
    """
    v = mesh.vertices
    acc = np.zeros_like(v)
    for op in sym.ops:
        # T^-1(y) = c + R^T (y - c)
        acc += sym.centre + (v[op.vertex_perm] - sym.centre) @ op.R
    return mesh.with_vertices(acc / len(sym.ops))


def contact_orbits(sym: Symmetry, mesh: QuadMesh) -> tuple[np.ndarray, np.ndarray]:
    """The orbits of the contacts (interior edges, in the order of
    :func:`fabshell.elements.metrics.contacts`) under the rotations: ``(reps (r,), sizes (r,))``,
    the contact of least index of every orbit and how many contacts its orbit holds.

    Side j of face f goes to side ``(j + shift) % 4`` of its image; the least
    index over the images is the same for every contact of an orbit because
    the rotations form a group.
    """
    ef, es = mesh.edge_faces, mesh.edge_sides
    inner = np.flatnonzero(ef[:, 1] >= 0)
    contact_of_edge = np.full(mesh.n_edges, -1, np.int64)
    contact_of_edge[inner] = np.arange(len(inner))
    f, j = ef[inner, 0], es[inner, 0]
    least = np.arange(len(inner))
    for op in sym.ops:
        if op.proper:
            image = mesh.face_edges[op.face_perm[f], (j + op.face_shift[f]) % 4]
            least = np.minimum(least, contact_of_edge[image])
    reps = np.flatnonzero(least == np.arange(len(inner)))
    return reps, np.bincount(least, minlength=len(inner))[reps]


class SymmetricParam:
    """Vertex displacements that keep a set of symmetries: ``dx = B y``.

    ``proper_only``: keep the rotations only (else every symmetry, reflections
    included, so that the result stays mirror-symmetric too).  Each vertex
    orbit has a representative; its displacement lies in the coordinates
    ``free`` allows and in the fixed space of its stabiliser (the axis vertex
    moves along the axis, a vertex on a mirror plane within the plane).
    Every other vertex of the orbit moves by the transformed displacement.
    ``n`` is the number of reduced variables.
    """

    def __init__(self, sym: Symmetry, free: np.ndarray, proper_only: bool = True):
        ops = [op for op in sym.ops if op.proper or not proper_only]
        nv = len(ops[0].vertex_perm)
        self.n_vertices = nv
        rep = np.full(nv, -1, np.int64)
        op_of = np.zeros(nv, np.int64)
        for i in range(nv):
            if rep[i] >= 0:
                continue
            for k, op in enumerate(ops):
                j = op.vertex_perm[i]
                if rep[j] < 0:
                    rep[j] = i
                    op_of[j] = k
        reps = np.unique(rep)
        rep_index = np.full(nv, -1, np.int64)
        rep_index[reps] = np.arange(len(reps))
        bases = np.zeros((len(reps), 3, 3))
        dims = np.zeros(len(reps), np.int64)
        for k, r in enumerate(reps):
            E = np.eye(3)[:, free[r]]
            stab = [op.R for op in ops if op.vertex_perm[r] == r]
            if E.shape[1]:
                C = np.vstack([(R - np.eye(3)) @ E for R in stab])
                _, sv, vt = np.linalg.svd(C)
                B = E @ vt[int(np.sum(sv > 1e-9)) :].T
            else:
                B = np.zeros((3, 0))
            dims[k] = B.shape[1]
            bases[k, :, : B.shape[1]] = B
        Rop = np.stack([op.R for op in ops])
        self.rep_of = rep_index[rep]  # (n,) reduced block of each vertex
        self.M = np.einsum("nij,njk->nik", Rop[op_of], bases[self.rep_of])  # (n, 3, 3)
        self.active = (np.arange(3)[None, :] < dims[:, None]).reshape(-1)
        self.n_reps = len(reps)
        self.n = int(self.active.sum())

    def displacement(self, y: np.ndarray) -> np.ndarray:
        """``(n_vertices, 3)`` displacement for reduced variables ``y (n,)``."""
        Y = np.zeros(self.n_reps * 3)
        Y[self.active] = y
        Y = Y.reshape(-1, 3)
        return np.einsum("nij,nj->ni", self.M, Y[self.rep_of])

    def pullback(self, grad_x: np.ndarray) -> np.ndarray:
        """Gradient w.r.t. ``y`` from the gradient w.r.t. vertex positions ``(n, 3)``."""
        gy = np.einsum("nji,nj->ni", self.M, grad_x)
        out = np.zeros((self.n_reps, 3))
        for c in range(3):
            out[:, c] = np.bincount(self.rep_of, gy[:, c], self.n_reps)
        return out.reshape(-1)[self.active]


def param_matrix(param: SymmetricParam):
    """``(3 n, param.n)`` sparse matrix ``B`` with ``dx.reshape(-1) = B y``."""
    import scipy.sparse as sp

    n = param.n_vertices
    col_of = np.full(param.n_reps * 3, -1, np.int64)
    col_of[param.active] = np.arange(param.n)
    rows, cols, vals = [], [], []
    for a in range(3):
        for b in range(3):
            c = col_of[param.rep_of * 3 + b]
            v = param.M[:, a, b]
            keep = (c >= 0) & (v != 0)
            rows.append(3 * np.flatnonzero(keep) + a)
            cols.append(c[keep])
            vals.append(v[keep])
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, param.n)
    )
