"""Sparse Cholesky factorisation by the multifrontal method over a given assembly tree.

``A = L Lᵀ`` for a sparse symmetric positive definite ``A`` whose unknowns are grouped
into supernodes (for a nested dissection: the separators and the leaf blocks) that are
eliminated children first. Each supernode ``s`` owns a dense front over its own
unknowns (``p`` pivots) and the later unknowns they couple to (``b``, the front's
boundary): the entries of ``A`` in the supernode's columns and the update matrices of
its children are added in, then LAPACK/BLAS level-3 kernels do the work::

    L11 = chol(F11)            (p, p)   potrf
    L21 = F21 L11⁻ᵀ            (b, p)   trsm
    U   = F22 - L21 L21ᵀ       (b, b)   syrk, passed to the parent

so the flops run at dense-matrix speed (10-18 GFlop/s on one core here, against about
0.3 GFlop/s for SuperLU on the same matrices). Only lower triangles are read or
written (the upper ones stay zero).

A child's update goes into its parent's front by an index map that is monotone (both
index sets are sorted), so it is a sum of a few rectangular blocks, one per pair of
runs of consecutive positions (on a grid's nested dissection, the sides of the
child's rectangle); numpy's two-axis fancy indexing costs about 15 ns per entry,
a slice about 1. The updates live on one stack (children are eliminated just before
their parent) and the factors in one array, so that the memory is touched once.
The symbolic part (:class:`Analysis`: structures, positions, update maps) can be kept
and re-used for other matrices of the same pattern.

``tests/test_multifrontal.py`` compares the factor with dense Cholesky.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.linalg import blas, lapack
from threadpoolctl import threadpool_limits

__all__ = ["Analysis", "Cholesky"]


class Cholesky:
    """Multifrontal Cholesky factor ``A = L Lᵀ`` of a sparse SPD matrix over an assembly tree.

    Parameters
    ----------
    matrix : (n, n) scipy.sparse matrix
        Symmetric positive definite; only its upper triangle in the elimination order
        is read.
    supernodes : sequence of (k_s,) int ndarray
        The unknowns of each supernode (every unknown in exactly one; empty
        supernodes are skipped), in elimination order: children before parents, and
        the unknowns of one supernode in the order given.
    parents : (S,) int ndarray
        Parent supernode of each, -1 for a root. Every entry of ``matrix`` between
        two supernodes must couple a supernode to one of its ancestors (true of a
        nested dissection's tree); a ``ValueError`` says which does not.
    analysis : Analysis, optional
        The symbolic analysis of an earlier factor (its ``analysis``), reused if this
        matrix has the same pattern and tree.

    Attributes
    ----------
    analysis : Analysis
        This factor's symbolic analysis.

    Raises
    ------
    numpy.linalg.LinAlgError
        If ``matrix`` is not numerically positive definite.
    """

    def __init__(self, matrix, supernodes, parents, *, analysis=None):
        matrix = sp.csr_matrix(matrix)
        if not matrix.has_canonical_format:
            matrix = matrix.copy()
            matrix.sum_duplicates()
        if analysis is None or not analysis.matches(matrix, supernodes, parents):
            analysis = Analysis(matrix, supernodes, parents)
        self.analysis = analysis
        self.order, self.starts, self.bounds = analysis.order, analysis.starts, analysis.bounds
        self.storage = np.zeros(analysis.offsets[-1])
        # Thousands of small BLAS calls: on a busy 2-core machine two BLAS threads made
        # the factorisation 5-25 times slower than one (as in tfminfer.inference).
        with threadpool_limits(limits=1, user_api="blas"):
            self.factors = self._factor(matrix.data[analysis.source])

    def _factor(self, data):
        """Eliminate the supernodes in order: the storage becomes ``L``; returns the
        ``(L11, L21)`` views of each supernode.

        ``data``: the matrix's lower-triangle entries in the elimination order, column by
        column.
        """
        analysis = self.analysis
        indptr, local, runs, children = (analysis.column_starts, analysis.local, analysis.runs,
                                         analysis.children)
        count = len(self.bounds)
        widths = [b.size for b in self.bounds]
        work = np.zeros(max([w * w for w in widths], default=0))
        stack = np.zeros(_stack_size(children, widths))
        places = [0] * count  # where each pending update starts on the stack
        top = 0
        factors = []
        for s in range(count):
            lo, hi = int(self.starts[s]), int(self.starts[s + 1])
            p, b = hi - lo, widths[s]
            block = self.storage[analysis.offsets[s]:analysis.offsets[s + 1]]
            block[local[s]] = data[indptr[lo]:indptr[hi]]
            f11 = block[:p * p].reshape((p, p), order="F")
            f21 = block[p * p:].reshape((b, p), order="F")
            f22 = work[:b * b].reshape((b, b), order="F")
            f22.fill(0.0)
            fronts = (f11, f21, f22)
            for child in children[s]:
                width = widths[child]
                u = stack[places[child]:places[child] + width * width].reshape(
                    (width, width), order="F")
                pieces = runs[child]
                for i, (bi, qi, ci, li) in enumerate(pieces):
                    for bj, qj, cj, lj in pieces[:i + 1]:
                        fronts[bi + bj][qi:qi + li, qj:qj + lj] += u[ci:ci + li, cj:cj + lj]
            if children[s]:
                top = places[children[s][0]]
            _, info = lapack.dpotrf(f11, lower=1, clean=0, overwrite_a=1)
            if info != 0:
                raise np.linalg.LinAlgError(f"Cholesky: the matrix is not positive definite "
                                            f"(pivot {info} of supernode {s}).")
            places[s] = top
            if b:
                blas.dtrsm(1.0, f11, f21, side=1, lower=1, trans_a=1, overwrite_b=1)
                blas.dsyrk(-1.0, f21, beta=1.0, c=f22, lower=1, overwrite_c=1)
                stack[top:top + b * b] = work[:b * b]
                top += b * b
            factors.append((f11, f21))
        return factors

    def logdet(self) -> float:
        """``log det A`` (twice the sum of the logs of ``L``'s diagonal)."""
        return 2.0 * float(sum(np.sum(np.log(np.diagonal(l11))) for l11, _ in self.factors))

    def solve(self, b):
        """``A⁻¹ b`` for ``b`` of shape ``(n,)`` or ``(n, m)``."""
        with threadpool_limits(limits=1, user_api="blas"):
            return self._solve(np.asarray(b, dtype=float))

    def _solve(self, b):
        if b.ndim == 1:
            return self._solve_vector(b)
        y = np.array(b[self.order].reshape(b.shape[0], -1), order="C")
        starts = self.starts.tolist()
        for s, (l11, l21) in enumerate(self.factors):
            lo, hi = starts[s], starts[s + 1]
            z, _ = lapack.dtrtrs(l11, y[lo:hi], lower=1)
            y[lo:hi] = z
            if l21.shape[0]:
                y[self.bounds[s]] -= l21 @ z
        for s in range(len(self.factors) - 1, -1, -1):
            l11, l21 = self.factors[s]
            lo, hi = starts[s], starts[s + 1]
            rhs = y[lo:hi]
            if l21.shape[0]:
                rhs = rhs - l21.T @ y[self.bounds[s]]
            y[lo:hi], _ = lapack.dtrtrs(l11, rhs, lower=1, trans=1)
        out = np.empty_like(y)
        out[self.order] = y
        return out.reshape(b.shape)

    def _solve_vector(self, b):
        """One right-hand side: level-2 BLAS in place (a quarter faster than the above)."""
        y = b[self.order]
        starts = self.starts.tolist()
        for s, (l11, l21) in enumerate(self.factors):
            z = y[starts[s]:starts[s + 1]]
            blas.dtrsv(l11, z, lower=1, overwrite_x=1)
            if l21.shape[0]:
                y[self.bounds[s]] -= blas.dgemv(1.0, l21, z)
        for s in range(len(self.factors) - 1, -1, -1):
            l11, l21 = self.factors[s]
            z = y[starts[s]:starts[s + 1]]
            if l21.shape[0]:
                z -= blas.dgemv(1.0, l21, y[self.bounds[s]], trans=1)
            blas.dtrsv(l11, z, lower=1, trans=1, overwrite_x=1)
        out = np.empty_like(y)
        out[self.order] = y
        return out


class Analysis:
    """The symbolic part of a :class:`Cholesky` factorisation: what depends only on the
    matrix's sparsity pattern and the tree (the fronts' structures, where the entries of
    the matrix go, how the children's updates add in).

    :class:`Cholesky` builds one; pass a factor's ``analysis`` to the factorisation of
    another matrix to skip this part (a quarter of the time on a 256² BISM grid). It is
    used only if the matrix's pattern and the tree are the same (checked), and rebuilt
    otherwise.

    Parameters
    ----------
    matrix : (n, n) scipy.sparse.csr_matrix
        In canonical form (sorted indices, no duplicates).
    supernodes, parents
        As for :class:`Cholesky`.
    """

    def __init__(self, matrix, supernodes, parents):
        n = matrix.shape[0]
        supernodes = [np.asarray(s, dtype=np.int64).ravel() for s in supernodes]
        parents = np.asarray(parents, dtype=np.int64)
        if parents.shape != (len(supernodes),):
            raise ValueError(f"Cholesky parents: expected one per supernode "
                             f"({len(supernodes)}), got shape {parents.shape}.")
        self.shape = matrix.shape
        self.pattern = (matrix.indptr.copy(), matrix.indices.copy())
        self.tree = (np.concatenate([np.zeros(0, dtype=np.int64), *supernodes]),
                     np.array([s.size for s in supernodes], dtype=np.int64), parents.copy())
        supernodes, parents = _drop_empty(supernodes, parents)
        self.order = np.concatenate([np.zeros(0, dtype=np.int64), *supernodes])
        if (self.order.size != n or (n and (self.order.min() < 0 or self.order.max() >= n))
                or np.any(np.bincount(self.order, minlength=n) != 1)):
            raise ValueError(f"Cholesky supernodes: expected a partition of the {n} unknowns, "
                             f"got {self.order.size} indices.")
        sizes = np.array([s.size for s in supernodes], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(sizes)])
        lower = _permuted_lower(matrix, self.order)
        self.column_starts, self.source = lower[0], lower[3]
        self.bounds, self.children, self.local = _structure(lower, self.starts, parents)
        widths = np.array([b.size for b in self.bounds], dtype=np.int64)
        # Factor storage: L11 (p, p) then L21 (b, p) of each supernode, Fortran order.
        self.offsets = np.concatenate([[0], np.cumsum(sizes * sizes + widths * sizes)])
        self.runs = _child_runs(self.starts, self.bounds, parents, n)

    def matches(self, matrix, supernodes, parents) -> bool:
        """Whether this analysis is that of ``matrix`` (canonical CSR) over this tree."""
        supernodes = list(supernodes)
        order, sizes, kept_parents = self.tree
        return (matrix.shape == self.shape
                and np.array_equal(matrix.indptr, self.pattern[0])
                and np.array_equal(matrix.indices, self.pattern[1])
                and np.array_equal([np.size(s) for s in supernodes], sizes)
                and np.array_equal(np.asarray(parents), kept_parents)
                and np.array_equal(np.concatenate([np.zeros(0, dtype=np.int64),
                                                   *map(np.ravel, supernodes)]), order))


def _drop_empty(supernodes, parents):
    """Supernodes without unknowns removed, their children given to the nearest kept
    ancestor."""
    sizes = np.array([s.size for s in supernodes], dtype=np.int64)
    up = parents.copy()
    # Parents come after their children: walking backwards resolves chains of empty
    # ancestors.
    for s in range(len(supernodes) - 1, -1, -1):
        if up[s] >= 0 and sizes[up[s]] == 0:
            up[s] = up[up[s]]
    keep = np.flatnonzero(sizes)
    new = np.full(len(supernodes), -1, dtype=np.int64)
    new[keep] = np.arange(keep.size)
    kept_up = up[keep]
    return [supernodes[s] for s in keep], np.where(kept_up >= 0, new[kept_up], -1)


def _permuted_lower(matrix, order):
    """Lower triangle of ``matrix[order][:, order]`` in CSC, rows sorted in each column:
    ``(indptr, rows, columns, source)``, ``source`` the entries' positions in
    ``matrix.data``.

    Read as the upper triangle in CSR (the same arrays for a symmetric matrix): the rows
    are permuted, the columns renamed, and each row sorted by scipy with the positions
    carried as its values (integers, exact in float64), with no global sort.
    """
    n = order.size
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    counts = np.diff(matrix.indptr)[order]
    first = np.concatenate([[0], np.cumsum(counts)])
    source = np.arange(first[-1]) - np.repeat(first[:-1] - matrix.indptr[order], counts)
    cols = rank[matrix.indices[source]]
    rows = np.repeat(np.arange(n), counts)
    keep = cols >= rows
    upper = sp.csr_matrix((source[keep].astype(float), cols[keep],
                           np.concatenate([[0], np.cumsum(np.bincount(rows[keep],
                                                                      minlength=n))])),
                          shape=(n, n))
    upper.sort_indices()
    return (upper.indptr, upper.indices.astype(np.int64), rows[keep],
            upper.data.astype(np.int64))


def _structure(lower, starts, parents):
    """Every supernode's front boundary (sorted later ranks), children, and the positions
    of its lower-triangle entries in its block of the factor storage.

    A supernode's boundary is the union of the rows below it in its columns and of its
    children's boundaries past its own pivots.
    """
    indptr, rows, cols, _ = lower
    count = starts.size - 1
    children = [[] for _ in range(count)]
    for s, parent in enumerate(parents.tolist()):
        if parent >= 0:
            if parent <= s:
                raise ValueError(f"Cholesky parents: supernode {s} has parent {parent}; "
                                 "parents must come after their children.")
            children[parent].append(s)
    lookup = np.zeros(starts[-1], dtype=np.int64)
    bounds, local = [], []
    for s in range(count):
        lo, hi = int(starts[s]), int(starts[s + 1])
        segment = slice(indptr[lo], indptr[hi])
        mine = rows[segment]
        outside = mine >= hi
        parts = [mine[outside]]
        for child in children[s]:
            later = bounds[child]
            if later.size and later[0] < lo:
                raise ValueError(f"Cholesky parents: supernode {child} couples to the unknown "
                                 f"eliminated {later[0]}th, which is not in an ancestor.")
            parts.append(later[np.searchsorted(later, hi):])
        # Sorting and dropping repeats: np.unique is several times slower on these.
        bound = np.sort(np.concatenate(parts))
        if bound.size:
            bound = bound[np.append(True, bound[1:] != bound[:-1])]
        if parents[s] < 0 and bound.size:
            raise ValueError(f"Cholesky parents: root supernode {s} couples to the unknown "
                             f"eliminated {bound[0]}th, which is not in an ancestor.")
        lookup[bound] = np.arange(bound.size)
        p, column = hi - lo, cols[segment] - lo
        local.append(np.where(outside, p * p + lookup[mine] + column * bound.size,
                              mine - lo + column * p))
        bounds.append(bound)
    return bounds, children, local


def _child_runs(starts, bounds, parents, n):
    """How each child's update adds into its parent's front: per supernode, a list of
    runs of consecutive front positions ``(block, start in block, start, length)``,
    block 0 for the parent's pivots, 1 for its boundary."""
    count = len(bounds)
    widths = np.array([b.size for b in bounds], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(widths)])
    child = np.repeat(np.arange(count), widths)
    later = np.concatenate([np.zeros(0, dtype=np.int64), *bounds])
    keys = later + child * n
    parent = parents[child]
    lo, hi = starts[parent], starts[parent + 1]
    p = hi - lo
    outside = later >= hi
    # Front position: pivots first, then the parent's boundary (its keys are sorted).
    position = np.where(outside, np.searchsorted(keys, parent * n + later) - first[parent] + p,
                        later - lo)
    new = np.ones(later.size, dtype=bool)
    new[1:] = ((child[1:] != child[:-1]) | (np.diff(position) != 1)
               | (outside[1:] != outside[:-1]))
    heads = np.flatnonzero(new)
    lengths = np.diff(np.append(heads, later.size))
    block = outside[heads].astype(np.int64)
    table = np.stack([block, position[heads] - block * p[heads], heads - first[child[heads]],
                      lengths], axis=1).tolist()
    cuts = np.searchsorted(child[heads], np.arange(count + 1)).tolist()
    return [table[cuts[c]:cuts[c + 1]] for c in range(count)]


def _stack_size(children, widths):
    """Peak size of the update stack (entries) over the elimination."""
    top = peak = 0
    sizes = [w * w for w in widths]
    for s, kids in enumerate(children):
        top += sizes[s] - sum(sizes[c] for c in kids)
        peak = max(peak, top)
    return peak
