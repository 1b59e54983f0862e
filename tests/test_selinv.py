"""Selected inversion (:mod:`pmuse_opt.linalg.selinv`) against dense references.

The compiled Takahashi recurrence is compared with ``numpy.linalg.inv`` on every entry of
the factor's pattern; the tolerance is the first-order bound of an inverse computed by a
backward-stable factorization, ``|dZ_ij| <= c * eps * cond(G) * ||Z||_2`` (``c = 10``).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import pmuse_opt as po
from pmuse_opt.linalg.selinv import (_takahashi, hat_diagonal, selected_inverse,
                                     structural_gram)

from .conftest import case_truth

EPS = np.finfo(float).eps


def _check_against_dense(G):
    """Every entry of the selected inverse of ``G`` against the dense inverse."""
    Gd = G.toarray()
    Z = np.linalg.inv(Gd)
    cond = np.linalg.cond(Gd)
    tol = 10 * EPS * cond * np.linalg.norm(Z, 2)
    inv = selected_inverse(G)
    p = inv.perm
    Li, Lj = inv.L.nonzero()
    np.testing.assert_allclose(inv.entries(p[Li], p[Lj]), Z[p[Li], p[Lj]], rtol=0, atol=tol)
    np.testing.assert_allclose(inv.diagonal(), np.diag(Z), rtol=0, atol=tol)
    r, c = G.nonzero()
    np.testing.assert_allclose(inv.entries(r, c), Z[r, c], rtol=0, atol=tol)
    return inv


@pytest.mark.parametrize("seed,n,density,spread", [(0, 60, 0.05, 0.0), (1, 150, 0.02, 0.0),
                                                   (2, 150, 0.03, 3.0), (3, 300, 0.01, 5.0)])
def test_takahashi_matches_dense_inverse_random_spd(seed, n, density, spread):
    # G = B^T B with B sparse random plus identity rows; columns scaled over 10^spread
    rng = np.random.default_rng(seed)
    B = sp.random(3 * n, n, density=density, random_state=rng, format="csr") \
        + sp.eye(3 * n, n)
    B = B @ sp.diags(np.logspace(0, spread, n)[rng.permutation(n)])
    inv = _check_against_dense(structural_gram(B))
    assert inv.L.nnz > 2 * n  # the pattern has fill (not a trivial test)


def test_takahashi_matches_dense_inverse_case_gain():
    # the gain matrix of case118 (SCADA, sigma 0.01) at the power-flow truth
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=5)
    model = po.build_model(net, ms)
    free = np.setdiff1d(np.arange(model.n), [net.n_bus + net.slack_index])
    A = model.jacobian(np.append(np.r_[pf.V.real, pf.V.imag], 1.0), free)
    A = sp.diags(1.0 / ms.sigma) @ A
    _check_against_dense(structural_gram(A))


def test_takahashi_of_a_diagonal_and_a_dense_matrix():
    # no off-diagonal entry: Z = D^{-1}; a dense SPD matrix: a full factor
    inv = selected_inverse(sp.diags([2.0, 4.0, 8.0]).tocsc())
    np.testing.assert_allclose(inv.diagonal(), [0.5, 0.25, 0.125], rtol=1e-15)
    M = np.random.default_rng(7).standard_normal((12, 12))
    _check_against_dense(sp.csc_matrix(M.T @ M + np.eye(12)))


def test_takahashi_reports_a_pattern_that_is_not_a_factor():
    # L with (1, 0) and (2, 0) but not (2, 1): Z[S, S] of column 0 is not stored; the
    # kernel stops and names the column instead of reading elsewhere
    L = sp.csc_matrix((np.array([0.5, 0.25]), np.array([1, 2]), np.array([0, 2, 2, 2])),
                      shape=(3, 3))
    with pytest.raises(KeyError, match="column 0"):
        _takahashi(L, np.ones(3))


def test_entries_outside_the_pattern_are_refused():
    G = sp.csc_matrix(np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 2.0]]))
    inv = selected_inverse(G)
    with pytest.raises(KeyError, match="outside the pattern"):
        inv.entries([0], [2])


@pytest.mark.parametrize("seed", [0, 1])
def test_hat_diagonal_matches_dense_projection_with_duplicates_and_empty_rows(seed):
    rng = np.random.default_rng(seed)
    m, n = 200, 50
    A = (sp.random(m, n, density=0.05, random_state=rng) + sp.eye(m, n)).tocoo()
    # a duplicated entry (summed by scipy) and an empty row
    A = sp.coo_matrix((np.r_[A.data, 0.5], (np.r_[A.row, A.row[3]], np.r_[A.col, A.col[3]])),
                      shape=(m, n)).tocsr()
    A = sp.csr_matrix(A.multiply(np.where(np.arange(m) == 17, 0.0, 1.0)[:, None]))
    A.eliminate_zeros()
    Ad = A.toarray()
    U, s, _ = np.linalg.svd(Ad, full_matrices=False)
    assert s[-1] > 1e-8 * s[0]  # full column rank
    K_ref = np.sum(U ** 2, axis=1)
    tol = 10 * EPS * (s[0] / s[-1]) ** 2
    K, inv = hat_diagonal(A)
    np.testing.assert_allclose(K, K_ref, rtol=0, atol=tol)
    assert K[17] == 0.0
    # the same with the inverse given (of the full gain of A)
    K2, _ = hat_diagonal(A, selected_inverse(structural_gram(A)))
    np.testing.assert_allclose(K2, K_ref, rtol=0, atol=tol)


def test_hat_diagonal_refuses_an_inverse_of_another_pattern():
    A = sp.csr_matrix(np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 0.0],
                                [0.0, 0.0, 1.0]]))
    other = selected_inverse(sp.eye(3, format="csc"))  # diagonal: no off-diagonal entry
    with pytest.raises(KeyError, match="not of this matrix"):
        hat_diagonal(A, other)
