"""Normalised residuals and bad data with zero-injection rows (sigma 1e-10): the precise
rows are constraints, as in the solvers.  A user review found every normalised residual NaN
and ``identify_bad_data`` raising NotObservableError on observable sets (the gain with
weights 1e10 is past double precision).  References: the constrained covariance on the
null space of the precise rows, dense (scipy.linalg.null_space)."""

import numpy as np
import pytest
import scipy.linalg as sla

import pmuse_opt as po
from pmuse_opt.linalg.normal import precise_rows
from pmuse_opt.residuals import normalised_residuals


@pytest.fixture(scope="module", params=["case14", "case30"])
def zi_case(request):
    net = po.load_case(request.param)
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", pmu=[2], sigma=0.01, rng=3, zero_injection=True)
    assert precise_rows(1.0 / ms.sigma).sum() >= 2
    return net, ms


def _dense_reference(net, ms, res, dropped):
    """Leverages and residual covariance of the ordinary rows with the precise rows as
    exact constraints: E = Z (Z^T A^T A Z)^{-1} Z^T, Z a basis of null(C)."""
    model = po.build_model(net, ms)
    free = np.setdiff1d(np.arange(model.n), dropped)
    w = 1.0 / ms.sigma
    J = model.jacobian(np.append(res.x, 1.0), free).toarray() * w[:, None]
    p = precise_rows(w)
    A, C = J[~p], J[p]
    Z = sla.null_space(C)
    E = Z @ np.linalg.solve(Z.T @ A.T @ A @ Z, Z.T)
    return p, A @ E @ A.T


def test_leverages_equal_the_constrained_covariance(zi_case):
    net, ms = zi_case
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    p, H = _dense_reference(net, ms, res, nr.dropped)
    np.testing.assert_allclose(nr.leverage[~p], np.diag(H), atol=1e-9)
    assert np.all(nr.leverage[p] == 1.0)
    assert np.isnan(nr.normalised[p]).all() and np.isfinite(nr.normalised[~p]).all()
    assert not np.isin(np.flatnonzero(p), nr.critical).any()
    # a residual's correlations: column j of I - A E A^T over the ordinary rows
    ordinary = np.flatnonzero(~p)
    j = 5
    rho = nr.correlations(int(ordinary[j]))
    om = 1.0 - np.diag(H)
    col = -H[:, j]
    col[j] += 1.0
    np.testing.assert_allclose(rho[ordinary], col / np.sqrt(om * om[j]), atol=1e-8)
    assert np.isnan(rho[p]).all()


def test_bad_data_with_zero_injections(zi_case):
    net, ms = zi_case
    clean = po.identify_bad_data(net, ms)
    assert clean.bad == ()
    # a 20-sigma error on an ordinary SCADA meter is found and removed
    k = int(np.flatnonzero(~precise_rows(1.0 / ms.sigma) & (ms.kind == "p_flow"))[3])
    v = ms.value.copy()
    v[k] += 20 * ms.sigma[k]
    rep = po.identify_bad_data(net, ms.replace(value=v))
    assert rep.bad == (k,)


def test_correlations_of_a_precise_row_are_undefined(zi_case):
    """A precise row's residual is zero whatever its error (leverage 1): its correlations
    are NaN, as those of the others with it; they were +-inf (a division by 1 - K_ii = 0)."""
    net, ms = zi_case
    nr = normalised_residuals(net, ms, po.estimate(net, ms))
    p = precise_rows(1.0 / ms.sigma)
    assert np.isnan(nr.correlations(int(np.flatnonzero(p)[0]))).all()
    rho = nr.correlations(int(np.flatnonzero(~p)[0]))
    assert np.isnan(rho[p]).all() and np.isfinite(rho[~p]).sum() > 0


def test_dependent_precise_rows_are_dropped():
    """Dependent rows of C (a constraint listed twice, or a combination of others) make
    S = C G_a^-1 C^T singular: they are dropped (eigenvalues below 1e-12 of the largest),
    K equals the null-space reference, for a dense A as for a sparse one."""
    import scipy.sparse as sp
    from pmuse_opt.linalg.selinv import constrained_hat_diagonal
    rng = np.random.default_rng(1)
    A = rng.standard_normal((30, 6))
    C0 = rng.standard_normal((2, 6))
    C = np.vstack([C0, 2.0 * C0[0], 4.0 * C0[1], 8.0 * C0[0], C0[0] + C0[1]])
    Z = sla.null_space(C0)
    E = Z @ np.linalg.solve(Z.T @ A.T @ A @ Z, Z.T)
    ref = np.einsum("ij,jk,ik->i", A, E, A)
    for a, c in ((A, C), (sp.csr_matrix(A), sp.csr_matrix(C))):
        K, _, W = constrained_hat_diagonal(a, c)
        assert W.shape == (6, 2)
        np.testing.assert_allclose(K, ref, atol=1e-9)
