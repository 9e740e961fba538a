"""Sparse symmetric positive-definite solves for the mesh-sized systems of fabshell.

SciPy's SuperLU with its default column ordering fills in badly on mesh
matrices; a geometric nested-dissection ordering (recursive coordinate
bisection of the mesh vertices, separators last) halves the work.  When a
matrix changes a little from one solve to the next (Newton iterations),
:class:`ChordSolver` keeps the old factorisation until the caller asks for
a new one.  The optimizer's Levenberg-Marquardt steps, many small matrices
of nearly one pattern, use :class:`PatternLDL` (QDLDL, refactorised on that
pattern; CHOLMOD's supernodal Cholesky for the few whose factors fill in
heavily, when scikit-sparse is installed) instead.
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

# A factor with more nonzeros per column than this is refactorised with
# CHOLMOD's supernodal Cholesky (dense blocks, BLAS-3) when scikit-sparse is
# installed (the ``cholmod`` extra).  The optimizer's single merges stay far
# below (c2-768 ~19, c2-3072 ~27 per column; QDLDL refactorises them in 1 and
# 9 ms, CHOLMOD in 2 and 23); a batch of hundreds of merges couples the mold
# features and bevels of large, scattered sets across the shell (c2-3072's
# second round, 303 merges: ~100 per column, QDLDL 100-280 ms, CHOLMOD 45 ms).
SUPERNODAL_FILL_PER_COLUMN = 50.0
# A matrix with more unknowns than this goes to CHOLMOD from its first
# factorisation, without QDLDL's factorisation to show the fill: on large
# shells that one factorisation is where the fill costs most (the 49,152-face
# vault's third round, 309,267 unknowns, 204 nonzeros per column of the
# factor: CHOLMOD's analysis and factorisation 2.3 + 4.7 s, QDLDL's minutes;
# the fourth round's was one least-squares step of 534 s past its budget).
# Where the fill is light CHOLMOD costs about as much (the vault's orbits'
# repair, 640,257 unknowns, 38 per column: 0.5 + 2.3 s against QDLDL's 3.8 s).
SUPERNODAL_MIN_UNKNOWNS = 50_000
_UNSET = object()
_CHOLMOD = _UNSET


def cholmod_module():
    """scikit-sparse's ``sksparse.cholmod``, or None when it is not installed.

    Its BLAS runs on one thread: the search already keeps every core busy
    with one process each, and a threaded BLAS in forked workers oversubscribes
    them."""
    global _CHOLMOD
    if _CHOLMOD is _UNSET:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        try:
            from sksparse import cholmod
        except ImportError:
            cholmod = None
        _CHOLMOD = cholmod
    return _CHOLMOD


_HELPER: tuple[int, object] | None = None  # (pid, its one-thread executor)


def off_main_thread(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on a helper thread of this process, waited for.

    CHOLMOD's supernodal factorisation runs OpenMP parallel regions of a
    fixed number of threads (not ``OMP_NUM_THREADS``), and GNU libgomp keeps
    their thread pool with the thread that ran them, with no fork handlers:
    a worker the search forks from a thread that has run one waits forever
    for that pool at its own first region (seen: the second plan run in one
    Python process hung in ``cholmod_super_numeric`` in a worker).  Run on a
    helper thread, the pool stays with the helper; the forking thread has
    none, and a forked worker starts a pool of its own.  One helper per
    process (a worker makes its own: threads do not survive a fork)."""
    global _HELPER
    if _HELPER is None or _HELPER[0] != os.getpid():
        from concurrent.futures import ThreadPoolExecutor

        _HELPER = (os.getpid(), ThreadPoolExecutor(1, thread_name_prefix="fabshell-cholmod"))
    return _HELPER[1].submit(fn, *args, **kwargs).result()


def nested_dissection(
    points: np.ndarray, adjacency: sp.csr_matrix, leaf_size: int = 64
) -> np.ndarray:
    """A fill-reducing order of graph nodes with coordinates ``points (n, d)``.

    Recursively splits the nodes at the median of their longest extent; the
    nodes of one half that touch the other half form the separator, ordered
    after both halves.  Returns a permutation ``(n,) int``.
    """
    n = len(points)
    adjacency = adjacency.tocsr()
    out: list[np.ndarray] = []
    # explicit stack of (node ids, separator-to-append-after) to avoid recursion limits
    stack: list[tuple[str, np.ndarray]] = [("split", np.arange(n))]
    while stack:
        kind, idx = stack.pop()
        if kind == "emit":
            out.append(idx)
            continue
        if len(idx) <= leaf_size:
            out.append(idx)
            continue
        p = points[idx]
        ax = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        med = np.median(p[:, ax])
        left = p[:, ax] < med
        if left.all() or not left.any():
            out.append(idx)
            continue
        L, R = idx[left], idx[~left]
        in_r = np.zeros(n, bool)
        in_r[R] = True
        sub = adjacency[L]
        touches = np.zeros(len(L), bool)
        rows = np.repeat(np.arange(len(L)), np.diff(sub.indptr))
        touches[rows[in_r[sub.indices]]] = True
        sep, L2 = L[touches], L[~touches]
        # processed in stack order: L2, R, then emit sep
        stack.append(("emit", sep))
        stack.append(("split", R))
        stack.append(("split", L2))
    return np.concatenate(out) if out else np.arange(0)


def dof_order(vertex_order: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Expand a vertex order to free-coordinate indices (``free (n, 3) bool``)."""
    dofs = (3 * vertex_order[:, None] + np.arange(3)[None]).reshape(-1)
    flat = free.reshape(-1)
    pos = np.full(flat.size, -1, np.int64)
    pos[np.flatnonzero(flat)] = np.arange(int(flat.sum()))
    perm = pos[dofs]
    return perm[perm >= 0]


class SPDFactor:
    """SuperLU factorisation of an SPD matrix in a given symmetric order."""

    def __init__(self, A: sp.spmatrix, perm: np.ndarray | None):
        A = A.tocsc()
        self.perm = perm
        Ap = A if perm is None else A[perm][:, perm].tocsc()
        self.lu = spla.splu(
            Ap,
            permc_spec="NATURAL" if perm is not None else "COLAMD",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.perm is None:
            return self.lu.solve(b)
        y = np.empty_like(b)
        y[self.perm] = self.lu.solve(b[self.perm])
        return y


class PatternLDL:
    """LDL^T factorisations (QDLDL, AMD order) of a sequence of SPD matrices
    whose sparsity patterns are nearly the same.

    The upper triangle is kept on the union of the patterns seen so far: a
    matrix inside it costs a numeric refactorisation only (its missing
    entries are explicit zeros); one with new entries widens the union and
    redoes the ordering and the symbolic factorisation.  Used by the
    Levenberg-Marquardt steps of one problem, whose damped normal matrices
    ``J^T J + mu D`` keep the pattern of their Jacobian up to the entries of
    hinges that switch on (SciPy's products drop exact zeros).  The union
    stays far sparser than every entry the Jacobian can have (c2-3072: 89k
    nonzeros against 240k).  Measured per factorisation of an attempt's
    matrix: c2-768 (1,382 unknowns) SuperLU with COLAMD 3.8 ms, QDLDL 2.9 ms
    new and 1.1 ms refactorised; c2-3072 (5,810 unknowns) 30 ms, 15 ms and
    7.4 ms.

    When a factor of the sequence has more than
    :data:`SUPERNODAL_FILL_PER_COLUMN` nonzeros per column and scikit-sparse
    is installed, the rest of the sequence is factorised with CHOLMOD's
    supernodal Cholesky instead (one analysis per pattern): the same
    solutions to round-off, 2-6 times faster on such factors.  A matrix of
    more than :data:`SUPERNODAL_MIN_UNKNOWNS` unknowns goes to CHOLMOD from
    the first.
    """

    def __init__(self, supernodal: bool = True):
        """``supernodal``: refactorise heavily filled factors with CHOLMOD when it
        is installed (:data:`SUPERNODAL_FILL_PER_COLUMN`)."""
        self._solver = None
        self._cholmod = cholmod_module() if supernodal else None
        self._heavy = False  # this sequence's factors fill in heavily: CHOLMOD from now on
        self._super = None  # CHOLMOD's factor of the current pattern
        self._last_super = False  # whether the last factorisation was CHOLMOD's
        self._n = -1
        self._keys = np.zeros(0, np.int64)  # sorted col * n + row of the upper triangle
        self._rows = self._indptr = None
        self._up = self._pos = self._last_indices = self._last_indptr = None
        self._diag_pos = None
        self.factorizations = 0
        self.symbolic = 0
        self.pattern_maps = 0  # matrices whose pattern was looked up in the union

    def factor(self, A: sp.spmatrix, diagonal: np.ndarray | None = None) -> PatternLDL:
        """Factorise the symmetric ``A (n, n)`` (only its upper triangle is read),
        with its diagonal replaced by ``diagonal (n,)`` when that is given (entries
        ``A`` does not store included: the pattern always holds the diagonal).

        ``A``'s indices need not be sorted.  A CSC matrix whose index arrays are
        the very arrays of the last call (the Levenberg-Marquardt loop factorises
        one ``J^T J`` with another damped diagonal for each damping) skips the
        pattern work."""
        import qdldl

        if not (
            getattr(A, "format", None) == "csc"
            and A.indices is self._last_indices
            and A.indptr is self._last_indptr
        ):
            if getattr(A, "format", None) != "csc":
                A = sp.csc_matrix(A)
            self._map(A)
            self._last_indices, self._last_indptr = A.indices, A.indptr
        n, up, pos = self._n, self._up, self._pos
        data = np.zeros(len(self._keys))
        data[pos] = A.data[up]
        if diagonal is not None:
            data[self._diag_pos] = diagonal
        upper = sp.csc_matrix((data, self._rows, self._indptr), shape=(n, n))
        self.factorizations += 1
        large = self._solver is None and self._cholmod is not None and n > SUPERNODAL_MIN_UNKNOWNS
        if self._heavy or large:
            self._heavy = True
            self._factor_supernodal(upper)
            return self
        if self._solver is None:
            self._solver = qdldl.Solver(upper, upper=True)
            self.symbolic += 1
            # each new pattern's fill decides (hinges switching on can couple
            # distant sets: c2-3072, 156 merges, 37 -> 89 per column); once
            # heavy, the sequence stays with CHOLMOD (its patterns only widen)
            if self._cholmod is not None:
                fill = self._solver.factors()[0].nnz
                self._heavy = fill > SUPERNODAL_FILL_PER_COLUMN * n
        else:
            self._solver.update(upper, upper=True)
        self._last_super = False
        return self

    def _factor_supernodal(self, upper: sp.csc_matrix) -> None:
        """CHOLMOD's supernodal LL^T of the matrix whose upper triangle is ``upper``
        (a new analysis when the pattern was widened).  A matrix that is not
        positive definite raises RuntimeError, as QDLDL's failures do."""
        cm = self._cholmod
        lower = upper.T.tocsc()  # CHOLMOD reads the lower triangle
        try:
            if self._super is None:
                self._super = off_main_thread(cm.analyze, lower, mode="supernodal")
                self.symbolic += 1
            off_main_thread(self._super.cholesky_inplace, lower)
        except cm.CholmodError as exc:
            self._super = None
            raise RuntimeError(f"CHOLMOD: {exc}") from exc
        self._last_super = True

    def _map(self, A: sp.csc_matrix) -> None:
        """Where ``A``'s upper-triangle entries go in the pattern (widened if needed).

        The pattern (``_keys``, sorted ``col * n + row``) starts as the diagonal, so
        that a damped diagonal can be written whether or not ``A`` stores it."""
        self.pattern_maps += 1
        n = A.shape[0]
        cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(A.indptr))
        up = A.indices <= cols
        keys = cols[up] * n + A.indices[up]  # unique, in ``A``'s order
        if n != self._n:
            self._n, self._solver, self._super = n, None, None
            self._set_pattern(np.arange(n, dtype=np.int64) * (n + 1))
        before = np.searchsorted(self._keys, keys)  # how many pattern keys are smaller
        new = self._keys[np.minimum(before, len(self._keys) - 1)] != keys
        if new.any():  # new entries: widen the pattern, a new symbolic factorisation
            add = np.sort(keys[new])
            self._solver, self._super = None, None
            self._set_pattern(np.insert(self._keys, np.searchsorted(self._keys, add), add))
            # a key's place in the union: the old keys before it and the added ones
            before = before + np.searchsorted(add, keys)
        self._up, self._pos = up, before

    def _set_pattern(self, keys: np.ndarray) -> None:
        n = self._n
        self._keys = keys
        self._rows = (keys % n).astype(np.int32)
        self._indptr = np.r_[0, np.cumsum(np.bincount(keys // n, minlength=n))].astype(np.int32)
        self._diag_pos = np.searchsorted(keys, np.arange(n, dtype=np.int64) * (n + 1))

    @property
    def backend(self) -> str:
        """Which factorisation the last :meth:`factor` made: "qdldl" or "cholmod"."""
        return "cholmod" if self._last_super else "qdldl"

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._last_super:
            if self._super is None:
                raise RuntimeError("PatternLDL.solve after a failed factorisation")
            return self._super(np.asarray(b, float))
        if self._solver is None:
            raise RuntimeError("PatternLDL.solve before factor")
        return self._solver.solve(np.asarray(b, float))


class ChordSolver:
    """One factorisation, reused for several right-hand sides and iterations.

    Newton-type loops call :meth:`refresh` when the matrix has changed
    enough that the old factor slows convergence (the chord method in
    between: each reuse costs two triangular solves instead of a
    factorisation).
    """

    def __init__(self, perm: np.ndarray | None = None):
        self.perm = perm
        self.factor: SPDFactor | None = None
        self.factorizations = 0

    def refresh(self, A: sp.spmatrix) -> None:
        self.factor = SPDFactor(A, self.perm)
        self.factorizations += 1

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.factor is None:
            raise RuntimeError("ChordSolver.solve before refresh")
        return self.factor.solve(b)


class FixedPattern:
    """Assembles ``J = Jx @ B + Jz`` for one sparsity pattern, many times.

    A least-squares Jacobian keeps its pattern for the life of a problem
    while its values change every iteration.  ``Jx`` is given as raw
    triplets ``(rows_x, cols_x, values)`` over the ``3n`` vertex coordinates
    (duplicates summed), ``B (3n, ny)`` maps the reduced coordinates to
    them, and ``Jz`` holds raw triplets ``(rows_z, cols_z)`` directly in the
    ``nz`` columns of ``z``.  The expansion through ``B``, the duplicate sums
    and the CSR order are worked out once into a sparse matrix ``M``; each
    :meth:`matrix` call is then one sparse mat-vec, instead of a COO->CSR
    conversion and a sparse product per iteration (c2-768: 7.0 -> 1.6 ms).
    """

    def __init__(self, rows_x, cols_x, B: sp.csr_matrix, rows_z, cols_z, shape):
        m, nz = shape
        B = B.tocsr()
        cnt = np.diff(B.indptr)[cols_x]
        src = np.repeat(np.arange(len(cols_x)), cnt)
        first = np.repeat(np.cumsum(cnt) - cnt, cnt)
        idx = np.repeat(B.indptr[cols_x], cnt) + (np.arange(len(src)) - first)
        rows = np.r_[rows_x[src], rows_z].astype(np.int64)
        cols = np.r_[B.indices[idx], cols_z].astype(np.int64)
        coef = np.r_[B.data[idx], np.ones(len(rows_z))]
        src = np.r_[src, len(cols_x) + np.arange(len(rows_z))]
        uniq, pos = np.unique(rows * nz + cols, return_inverse=True)
        self.indices = (uniq % nz).astype(np.int32)
        self.indptr = np.r_[0, np.cumsum(np.bincount(uniq // nz, minlength=m))].astype(np.int32)
        self.M = sp.csr_matrix((coef, (pos, src)), shape=(len(uniq), len(cols_x) + len(rows_z)))
        self.shape = shape

    def matrix(self, values_x: np.ndarray, values_z: np.ndarray) -> sp.csr_matrix:
        """``J`` for raw values in the order the pattern was built from (entries that
        are zero now, e.g. of inactive hinges, dropped: they would only fill ``J^T J``)."""
        data = self.M @ np.concatenate([values_x, values_z])
        J = sp.csr_matrix((data, self.indices.copy(), self.indptr.copy()), shape=self.shape)
        J.eliminate_zeros()
        return J
