"""The multifrontal Cholesky factor against dense linear algebra: solves, log-determinants,
the factor itself, trees with empty and uncoupled supernodes, and refused input."""

import numpy as np
import pytest
import scipy.sparse as sp

from tfminfer import continuum as cm
from tfminfer._multifrontal import Cholesky


def grid_matrix(shape, per_node, rng, keep=None):
    """An SPD matrix assembled like finite elements on an ``(ny, nx)`` node grid.

    Each cell adds a random SPD block over the ``per_node`` unknowns of its four nodes, so
    two unknowns couple when their nodes share a cell (the pattern of the continuum's
    primal system); unknown ``c`` of node ``i`` is ``c * N + i``. ``keep`` selects
    unknowns (a principal submatrix, still SPD).
    """
    ny, nx = shape
    n = ny * nx
    node = np.arange(n).reshape(ny, nx)
    rows, cols, vals = [], [], []
    for corner in np.stack([node[:-1, :-1], node[:-1, 1:], node[1:, :-1], node[1:, 1:]],
                           axis=-1).reshape(-1, 4):
        index = (np.arange(per_node)[:, None] * n + corner[None, :]).ravel()
        r = rng.normal(size=(index.size, index.size))
        block = r @ r.T / index.size + 0.05 * np.eye(index.size)
        rows.append(np.repeat(index, index.size))
        cols.append(np.tile(index, index.size))
        vals.append(block.ravel())
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(per_node * n, per_node * n))
    if keep is None:
        keep = np.ones(per_node * n, dtype=bool)
    return a[keep][:, keep], keep


def dissection(shape, per_node, keep, leaf):
    return cm._interleaved_supernodes(cm._dissection_tree(shape, leaf), per_node,
                                      shape[0] * shape[1], keep)


@pytest.mark.parametrize(("shape", "per_node", "leaf"), [((9, 11), 3, 2), ((12, 7), 2, 3),
                                                         ((2, 9), 1, 1)])
def test_solves_and_the_log_determinant_match_dense_linear_algebra(shape, per_node, leaf):
    rng = np.random.default_rng(1)
    keep = rng.random(per_node * shape[0] * shape[1]) > 0.2
    a, keep = grid_matrix(shape, per_node, rng, keep)
    factor = Cholesky(a, *dissection(shape, per_node, keep, leaf))
    dense = a.toarray()
    b = rng.normal(size=(a.shape[0], 4))
    want = np.linalg.solve(dense, b)
    # Condition numbers are about 1e3 here: 1e-10 leaves room for rounding only.
    np.testing.assert_allclose(factor.solve(b), want, rtol=0, atol=1e-10 * np.abs(want).max())
    np.testing.assert_allclose(factor.solve(b[:, 0]), want[:, 0], rtol=0,
                               atol=1e-10 * np.abs(want).max())
    sign, logdet = np.linalg.slogdet(dense)
    assert sign == 1 and factor.logdet() == pytest.approx(logdet, rel=1e-12)


def test_the_factor_is_the_cholesky_factor_in_the_elimination_order():
    rng = np.random.default_rng(2)
    shape = (6, 5)
    a, keep = grid_matrix(shape, 2, rng)
    supernodes, parents = dissection(shape, 2, keep, 2)
    factor = Cholesky(a, supernodes, parents)
    order = np.concatenate(supernodes)
    # Assemble L from the supernodes' blocks: columns of s, rows its pivots then its boundary.
    n = a.shape[0]
    lower = np.zeros((n, n))
    for s, (l11, l21) in enumerate(factor.factors):
        lo, hi = factor.starts[s], factor.starts[s + 1]
        lower[lo:hi, lo:hi] = np.tril(l11)
        lower[factor.bounds[s], lo:hi] = l21
        # Upper triangles are never written.
        assert np.all(np.triu(l11, 1) == 0)
    want = np.linalg.cholesky(a.toarray()[np.ix_(order, order)])
    np.testing.assert_allclose(lower, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_empty_and_uncoupled_supernodes():
    # Two uncoupled grids side by side (block diagonal), under a root separator that has
    # no unknowns: a child whose front has no boundary and an empty supernode to skip.
    rng = np.random.default_rng(3)
    left, _ = grid_matrix((4, 4), 1, rng)
    right, _ = grid_matrix((3, 5), 1, rng)
    a = sp.block_diag([left, right], format="csr")
    supernodes = [np.arange(0, 8), np.arange(8, 16), np.arange(16, 31), np.zeros(0, int)]
    parents = np.array([1, 3, 3, -1])
    factor = Cholesky(a, supernodes, parents)
    b = rng.normal(size=a.shape[0])
    np.testing.assert_allclose(factor.solve(b), np.linalg.solve(a.toarray(), b), rtol=1e-10)
    assert factor.logdet() == pytest.approx(np.linalg.slogdet(a.toarray())[1], rel=1e-12)


def test_bad_trees_and_indefinite_matrices_are_refused():
    rng = np.random.default_rng(4)
    a, keep = grid_matrix((4, 4), 1, rng)
    with pytest.raises(ValueError, match="partition"):
        Cholesky(a, [np.arange(15)], np.array([-1]))
    with pytest.raises(ValueError, match="partition"):
        Cholesky(a, [np.arange(15), np.array([3])], np.array([1, -1]))
    with pytest.raises(ValueError, match="one per supernode"):
        Cholesky(a, [np.arange(16)], np.array([-1, -1]))
    # Rows 0-1 and 2-3 are neighbours but neither is the other's ancestor.
    with pytest.raises(ValueError, match="ancestor"):
        Cholesky(a, [np.arange(0, 8), np.arange(8, 16)], np.array([-1, -1]))
    with pytest.raises(ValueError, match="after their children"):
        Cholesky(a, [np.arange(0, 8), np.arange(8, 16)], np.array([-1, 0]))
    indefinite = a - 2.0 * np.linalg.eigvalsh(a.toarray()).max() * sp.identity(16)
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        Cholesky(indefinite, [np.arange(16)], np.array([-1]))


def test_an_analysis_is_reused_for_the_same_pattern_only():
    rng = np.random.default_rng(5)
    shape = (7, 8)
    a, keep = grid_matrix(shape, 2, rng)
    tree = dissection(shape, 2, keep, 2)
    first = Cholesky(a, *tree)
    # Same pattern, other values: the analysis is shared and the factor still exact.
    b = a.copy()
    b.data = b.data * rng.uniform(0.5, 1.5, b.data.size)
    b = 0.5 * (b + b.T) + 0.5 * sp.identity(a.shape[0])
    same = Cholesky(b, *tree, analysis=first.analysis)
    assert same.analysis is first.analysis
    x = rng.normal(size=a.shape[0])
    np.testing.assert_allclose(same.solve(x), np.linalg.solve(b.toarray(), x), rtol=1e-10)
    # Another pattern (a diagonal), or another tree, gets its own.
    diagonal = sp.diags(np.arange(1.0, a.shape[0] + 1), format="csr")
    other = Cholesky(diagonal, *tree, analysis=first.analysis)
    assert other.analysis is not first.analysis
    np.testing.assert_allclose(other.solve(x), x / np.arange(1.0, a.shape[0] + 1), rtol=1e-14)
    single = Cholesky(a, [np.arange(a.shape[0])], np.array([-1]), analysis=first.analysis)
    assert single.analysis is not first.analysis
    assert single.logdet() == pytest.approx(first.logdet(), rel=1e-12)
