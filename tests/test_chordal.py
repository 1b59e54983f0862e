"""pmuse_opt.linalg.chordal against dense linear algebra: the factor, the selected inverse,
the maximum-determinant completion (its defining properties: the inverse agrees with the
covariance on the pattern, the information is zero outside it) and the row pairs."""

import numpy as np
import pytest
import scipy.sparse as sp

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.linalg.chordal import ChordalPlan, RowPairs
from pmuse_opt.measurements import synthesize


def _random_pattern(n, seed):
    A = sp.random(n, n, density=4 / n, random_state=seed)
    return (A + A.T + sp.eye(n)).tocsc()


def _on_f(plan, M):
    """``(diag, lower)`` of the dense matrix M (original order) on the plan's pattern."""
    col = np.repeat(np.arange(plan.n), np.diff(plan.indptr))
    P = plan.perm
    return M[P, P].copy(), M[P[plan.indices], P[col]].copy()


def _unit_lower(plan, Lx):
    """The dense unit lower triangle (permuted order) with ``Lx`` on the pattern ``F``."""
    L = np.eye(plan.n)
    L[plan.indices, np.repeat(np.arange(plan.n), np.diff(plan.indptr))] = Lx
    return L


def _mask(plan):
    n = plan.n
    col = np.repeat(np.arange(n), np.diff(plan.indptr))
    m = np.eye(n, dtype=bool)
    P = plan.perm
    m[P[plan.indices], P[col]] = True
    return m | m.T


def _gain_case14():
    net = po.load_case("case14")
    ms = synthesize(net, po.solve_power_flow(net).V, pmu=[2, 9], rng=0)
    J = build_model(net, ms).jacobian(np.r_[net.flat_state(), 1.0])
    return (J.T @ J + 1e-3 * sp.eye(J.shape[1])).tocsc()


@pytest.mark.parametrize("which", ["random", "case14"])
def test_factor_solve_and_selected_inverse_equal_dense(which):
    rng = np.random.default_rng(3)
    if which == "random":
        S = _random_pattern(80, 5)
        A = S.toarray()
        A = A + np.diag(np.abs(A).sum(1) + 1.0)  # diagonally dominant: SPD
    else:
        A = _gain_case14().toarray()
        S = sp.csc_matrix(A)
    plan = ChordalPlan(S)
    Lx, d = plan.factor(*_on_f(plan, A))
    n = plan.n
    L = _unit_lower(plan, Lx)
    P = plan.perm
    np.testing.assert_allclose(L @ np.diag(d) @ L.T, A[np.ix_(P, P)],
                               atol=1e-12 * np.abs(A).max())
    b = rng.standard_normal(n)
    np.testing.assert_allclose(plan.solve(Lx, d, b), np.linalg.solve(A, b),
                               rtol=1e-9, atol=1e-9 * np.abs(np.linalg.solve(A, b)).max())
    zd, zl = plan.inverse(Lx, d)
    Zd, Zl = _on_f(plan, np.linalg.inv(A))
    scale = np.abs(Zd).max()
    np.testing.assert_allclose(zd, Zd, atol=1e-9 * scale)
    np.testing.assert_allclose(zl, Zl, atol=1e-9 * scale)
    np.testing.assert_allclose(plan.matvec(*_on_f(plan, A), b), A @ b,
                               atol=1e-12 * np.abs(A).max() * np.abs(b).sum())


def test_completion_of_a_dense_covariance_has_its_defining_properties():
    """Max-det completion: W = Λ^{-1} equals C on F, and Λ is zero outside F (these two
    conditions determine it, Dempster 1972)."""
    plan = ChordalPlan(_random_pattern(70, 2))
    rng = np.random.default_rng(0)
    B = rng.standard_normal((70, 70))
    C = B @ B.T / 70 + 0.5 * np.eye(70)
    Lc, dc = plan.completion(*_on_f(plan, C))
    n = plan.n
    L = _unit_lower(plan, Lc)
    P = plan.perm
    iP = plan.iperm
    Lam = (L @ np.diag(dc) @ L.T)[np.ix_(iP, iP)]   # original order
    mask = _mask(plan)
    W = np.linalg.inv(Lam)
    np.testing.assert_allclose(W[mask], C[mask], atol=1e-12 * np.abs(C).max())
    assert np.abs(Lam[~mask]).max() < 1e-12 * np.abs(Lam).max()
    # max det: a feasible completion (C itself) has a smaller determinant
    assert np.linalg.slogdet(W)[1] > np.linalg.slogdet(C)[1]
    # the product (I + L') D' (I + L')^T on F, fused with the completion
    Ld, Ll = _on_f(plan, Lam)
    fd, fl = plan.completion_gram(*_on_f(plan, C))
    np.testing.assert_allclose(fd, Ld, atol=1e-10 * np.abs(Ld).max())
    np.testing.assert_allclose(fl, Ll, atol=1e-10 * np.abs(Ld).max())
    assert P.size == n


def test_completion_of_an_inverse_on_the_pattern_gives_it_back():
    """If C = A^{-1} with A on F, the completion's information is A itself."""
    A = _gain_case14().toarray()
    plan = ChordalPlan(sp.csc_matrix(A))
    fac = plan.factor(*_on_f(plan, A))
    gd, gl = plan.completion_gram(*plan.inverse(*fac))
    Ad, Al = _on_f(plan, A)
    cond = np.linalg.cond(A)
    np.testing.assert_allclose(gd, Ad, atol=100 * cond * 2.2e-16 * np.abs(Ad).max())
    np.testing.assert_allclose(gl, Al, atol=100 * cond * 2.2e-16 * np.abs(Ad).max())


def test_row_pairs_scatter_and_quadratic_forms():
    rng = np.random.default_rng(1)
    A = sp.random(50, 40, density=0.08, random_state=4, format="csr")
    A.sort_indices()
    plan = ChordalPlan(A.T @ A + sp.eye(40))
    rp = RowPairs(plan, A)
    w = rng.uniform(0.5, 2.0, 50)
    w[::7] = 0.0
    gd, gl = plan.zeros()
    rp.scatter(A.data, w, gd, gl)
    G = (A.T @ sp.diags(w) @ A).toarray()
    Gd, Gl = _on_f(plan, G)
    np.testing.assert_allclose(gd, Gd, atol=1e-14)
    np.testing.assert_allclose(gl, Gl, atol=1e-14)
    B = rng.standard_normal((40, 40))
    C = B @ B.T
    rows = np.arange(0, 50, 3)
    Ad = A.toarray()
    np.testing.assert_allclose(rp.quad(A.data, rows, *_on_f(plan, C)),
                               np.einsum("ij,jk,ik->i", Ad[rows], C, Ad[rows]),
                               atol=1e-12 * np.abs(C).max() * 10)


def test_not_positive_definite_is_an_error():
    plan = ChordalPlan(_random_pattern(30, 1))
    d, lo = plan.zeros()
    d[:] = 1.0
    d[5] = -1.0
    with pytest.raises(np.linalg.LinAlgError, match="pivot"):
        plan.factor(d, lo)
    with pytest.raises(np.linalg.LinAlgError, match="completion"):
        plan.completion(d, lo)
