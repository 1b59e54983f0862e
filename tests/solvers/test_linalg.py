"""NormalSolver: one symbolic analysis reused, exact zeros and new patterns, singularity."""

import numpy as np
import pytest
import scipy.sparse as sp

from pmuse_opt.solvers._linalg import NormalSolver, SingularSystem, gram


def _random_A(seed, m=3000, n=600, density=0.004):
    A = sp.random(m, n, density=density, random_state=seed, format="csr")
    return (A + sp.eye(m, n, format="csr")).tocsr()


def test_sparse_solutions_match_dense_and_reuse_the_analysis():
    rng = np.random.default_rng(0)
    A = _random_A(1)
    ns = NormalSolver()
    for lam in (0.0, 1e-3, 10.0):
        A2 = A.copy()
        A2.data = A.data * rng.uniform(0.5, 2.0, A.data.size)  # same pattern, new values
        G = gram(A2)
        assert sp.issparse(G)
        b = rng.standard_normal(A.shape[1])
        y = ns.factor(G, lam).solve(b)
        ref = np.linalg.solve(G.toarray() + lam * np.eye(G.shape[0]), b)
        np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-12)
    assert ns.analyses == 1 and ns.factorizations == 3


def test_entries_that_vanish_keep_the_pattern_and_new_ones_extend_it():
    rng = np.random.default_rng(1)
    A = _random_A(2)
    ns = NormalSolver()
    ns.factor(gram(A))
    A0 = A.copy()
    A0.data[::7] = 0.0          # exact zeros: scipy drops them from A^T A
    G0 = gram(A0)
    b = rng.standard_normal(A.shape[1])
    np.testing.assert_allclose(ns.factor(G0).solve(b), np.linalg.solve(G0.toarray(), b),
                               rtol=1e-9)
    assert ns.analyses == 1
    A1 = (A + sp.random(*A.shape, density=0.001, random_state=5, format="csr")).tocsr()
    G1 = gram(A1)
    np.testing.assert_allclose(ns.factor(G1).solve(b), np.linalg.solve(G1.toarray(), b),
                               rtol=1e-9)
    assert ns.analyses == 2


def test_singular_system_is_reported():
    A = _random_A(3).tolil()
    A[:, 10] = 0.0
    A[:, 11] = 0.0
    G = gram(A.tocsr()) + sp.csc_matrix(([1e-30], ([10], [10])), shape=(600, 600))
    with pytest.raises(SingularSystem):
        NormalSolver().factor(G.tocsc()).solve(np.ones(600))


def test_prepared_structure_absorbs_cancellations_without_new_analysis():
    """After prepare(A), Gram matrices whose entries cancel at an iterate reuse the analysis."""
    rng = np.random.default_rng(4)
    A = _random_A(6)
    ns = NormalSolver()
    ns.prepare(A)
    for trial in range(3):
        A2 = A.copy()
        A2.data = A.data * rng.choice([-1.0, 1.0, 0.0], A.data.size, p=[0.45, 0.45, 0.1])
        A2.data[A2.indptr[:-1]] += 1.0   # keep it well posed
        G = gram(A2)
        b = rng.standard_normal(A.shape[1])
        y = ns.factor(G, 1e-6).solve(b)
        np.testing.assert_allclose(G @ y + 1e-6 * y, b, rtol=1e-8, atol=1e-10)
    assert ns.analyses == 1
