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
    assert np.isfinite(nr.normalised).all()
    assert not np.isin(np.flatnonzero(p), nr.critical).any()
    # a residual's correlations: column j of I - A E A^T over the ordinary rows
    ordinary = np.flatnonzero(~p)
    j = 5
    rho = nr.correlations(int(ordinary[j]))
    om = 1.0 - np.diag(H)
    col = -H[:, j]
    col[j] += 1.0
    np.testing.assert_allclose(rho[ordinary], col / np.sqrt(om * om[j]), atol=1e-8)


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


def _weighted_jacobian(net, ms, res, nr):
    """``W H`` at the estimate on the analysis's free coordinates, dense."""
    model = po.build_model(net, ms)
    free = np.setdiff1d(np.arange(model.n), nr.dropped)
    return model.jacobian(np.append(res.x, 1.0), free).toarray() / ms.sigma[:, None]


def _deleted_statistic(A, C, eps):
    """The standardised prediction of each constraint from the others (dense): without
    row k of C the step is y_k = E_k A^T eps, E_k on null(C without k), and
    |c_k y_k| / sqrt(c_k E_k c_k^T), the limit of r^N as row k's sigma goes to 0."""
    out = []
    for k in range(C.shape[0]):
        Z = sla.null_space(np.delete(C, k, axis=0))
        Ek = Z @ np.linalg.solve(Z.T @ A.T @ A @ Z, Z.T)
        out.append(abs(C[k] @ Ek @ A.T @ eps) / np.sqrt(C[k] @ Ek @ C[k]))
    return np.array(out)


def _dense_correlations(A, C):
    """Correlations of (ordinary residuals, multipliers) under e ~ N(0, I), dense: the
    multipliers of the KKT system [[A^T A + C^T C, C^T], [C, 0]] (C scaled to A's row
    norms) for the right-hand side [A^T e; 0], the residuals (I - A E A^T) e."""
    C = C / np.linalg.norm(C, axis=1)[:, None] * np.median(np.linalg.norm(A, axis=1))
    n, p = A.shape[1], C.shape[0]
    M = np.block([[A.T @ A + C.T @ C, C.T], [C, np.zeros((p, p))]])
    L = np.linalg.solve(M, np.vstack([A.T, np.zeros((p, A.shape[0]))]))[n:]
    Z = sla.null_space(C)
    IK = np.eye(A.shape[0]) - A @ Z @ np.linalg.solve(Z.T @ A.T @ A @ Z, Z.T) @ A.T
    cov = np.block([[IK, IK @ L.T], [L @ IK, L @ L.T]])
    sd = np.sqrt(np.diag(cov))
    return cov / np.outer(sd, sd)


@pytest.mark.parametrize("wrong", [0.0, 0.05])
def test_precise_rows_have_normalised_lagrange_multipliers(zi_case, wrong):
    """A precise row's r^N is its normalised Lagrange multiplier (residuals, eq. NLM): equal
    to the standardised prediction of the constraint from the other meters (dense, each
    row deleted in turn); a zero injection off by 0.05 p.u. has the largest.  Before: NaN,
    and identify_bad_data could not see a wrong zero injection."""
    net, ms = zi_case
    p = precise_rows(1.0 / ms.sigma)
    v = ms.value.copy()
    v[np.flatnonzero(p)[0]] += wrong
    ms = ms.replace(value=v)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    J = _weighted_jacobian(net, ms, res, nr)
    ref = _deleted_statistic(J[~p], J[p], nr.residual[~p])
    np.testing.assert_allclose(nr.normalised[p], ref, rtol=1e-8)
    if wrong:
        assert int(np.nanargmax(nr.normalised)) == int(np.flatnonzero(p)[0])


def test_correlations_with_precise_rows_are_those_of_their_multipliers(zi_case):
    """Correlations of a precise row (its multiplier) with every row, and of an ordinary
    residual with the multipliers, against the dense KKT system; they were NaN."""
    net, ms = zi_case
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    p = precise_rows(1.0 / ms.sigma)
    J = _weighted_jacobian(net, ms, res, nr)
    ref = _dense_correlations(J[~p], J[p])
    order = np.r_[np.flatnonzero(~p), np.flatnonzero(p)]
    for local in (0, 7, int((~p).sum()), int((~p).sum()) + 1):
        np.testing.assert_allclose(nr.correlations(int(order[local]))[order], ref[local],
                                   atol=1e-8)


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
        K, _, W, _ = constrained_hat_diagonal(a, c)
        assert W.shape == (6, 2)
        np.testing.assert_allclose(K, ref, atol=1e-9)


@pytest.mark.parametrize("name, bus", [("case14", 7), ("case30", 6)])
def test_a_wrong_zero_injection_is_identified_alone(name, bus):
    """A bus whose load the case omits (its zero injection given 0.3 p.u., the precise row
    wrong): the largest normalised value is the row's multiplier, and it is the only row
    removed, on three noise seeds; clean sets lose nothing (20 seeds).  Before, the
    multiplier had no r^N: 5-6 good meters around bus 7 of case14 and 3-4 around bus 6 of
    case30 were removed, the wrong constraint kept (on case30 with a chi-square alarm)."""
    net = po.load_case(name)
    V = po.solve_power_flow(net).V
    for seed in range(3):
        ms = po.synthesize(net, V, "scada", sigma=0.01, rng=seed, zero_injection=True)
        p = precise_rows(1.0 / ms.sigma)
        k = int(np.flatnonzero(p & (ms.kind == "p_inj") & (ms.bus == bus))[0])
        v = ms.value.copy()
        v[k] = 0.3
        rep = po.identify_bad_data(net, ms.replace(value=v))
        assert rep.bad == (k,) and rep.identified, rep.message
        # the estimate without it is the truth's to the noise (sigma 0.01)
        assert np.abs(rep.estimate.V - V).max() < 0.05
    removed = sum(len(po.identify_bad_data(net, po.synthesize(
        net, V, "scada", sigma=0.01, rng=100 + s, zero_injection=True)).bad) for s in range(20))
    assert removed == 0


def test_multipliers_of_clean_pmu_rows_are_standard_normal():
    """PMUs of sigma 1e-6 beside SCADA of 1e-2 are precise rows.  Independent ones (case30,
    PMUs at 1, 10, 15): their normalised multipliers have mean square 1 over 60 seeds (1 800
    values, sd of the mean 0.033); nothing is removed from clean sets.  A dependent set
    (case14, PMUs at 1, 2, 6, 9: 36 precise rows of rank 26, each row of the dependent part
    given exactly by the others) has no multipliers of its own: NaN, and the verdict says they
    cannot be checked."""
    sigma = {"default": 1e-2, "v_re": 1e-6, "v_im": 1e-6, "i_re": 1e-6, "i_im": 1e-6}
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    sq, removed = [], 0
    for s in range(60):
        ms = po.synthesize(net, V, "scada", pmu=(1, 10, 15), sigma=sigma, rng=s)
        p = precise_rows(1.0 / ms.sigma)
        nr = normalised_residuals(net, ms, po.estimate(net, ms))
        assert np.isfinite(nr.normalised).all()
        sq.append(nr.normalised[p] ** 2)
        if s < 5:
            removed += len(po.identify_bad_data(net, ms).bad)
    assert abs(np.mean(sq) - 1.0) < 0.12 and removed == 0
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", pmu=(1, 2, 6, 9), sigma=sigma, rng=0)
    p = precise_rows(1.0 / ms.sigma)
    nr = normalised_residuals(net, ms, po.estimate(net, ms))
    undefined = np.isnan(nr.normalised[p])
    assert p.sum() == 36 and 0 < undefined.sum() < 36
    rep = po.identify_bad_data(net, ms)
    assert rep.bad == () and f"{undefined.sum()} precise cannot be checked" in rep.message


def test_multiplier_field_is_nan_where_the_kkt_multipliers_are_not_unique():
    """``NormalisedResiduals.multiplier`` against the dense KKT condition
    ``A^T eps = C^T mu`` (C scaled to the ordinary rows' median norm, as documented): where
    the precise rows are independent ``mu`` is unique (lstsq, scipy), and the field equals
    it; on the rows of a dependent set (a nonzero component in ``null(C^T)``) any null vector
    can be added, and the field is NaN as their ``r^N`` is.  Review: it held the
    pseudo-inverse's split there (case14, PMUs at 1, 2, 6, 9: 22 of 36 rows), a number
    another equally valid multiplier vector changes."""
    sigma = {"default": 1e-2, "v_re": 1e-6, "v_im": 1e-6, "i_re": 1e-6, "i_im": 1e-6}
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", pmu=(1, 2, 6, 9), sigma=sigma, rng=0)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    p = precise_rows(1.0 / ms.sigma)
    J = _weighted_jacobian(net, ms, res, nr)
    A, C = J[~p], J[p]
    C = C / np.linalg.norm(C, axis=1)[:, None] * np.median(np.linalg.norm(A, axis=1))
    g = A.T @ nr.residual[~p]
    mu = np.linalg.lstsq(C.T, g, rcond=None)[0]
    N = sla.null_space(C.T)
    dependent = np.sum(N ** 2, axis=1) > 1e-8
    assert dependent.sum() == 22
    # another solution of the KKT condition, different on the dependent rows only
    other = mu + N[:, 0] / np.abs(N[:, 0]).max()
    assert np.linalg.norm(C.T @ other - g) < 1e-8 * np.linalg.norm(g)
    assert np.abs(other - mu)[dependent].max() > 0.1 and np.abs(other - mu)[~dependent].max() < 1e-8
    got = nr.multiplier[p]
    np.testing.assert_allclose(got[~dependent], mu[~dependent], rtol=1e-8, atol=1e-10)
    assert np.all(np.isnan(got[dependent]))
    assert np.all(np.isnan(nr.multiplier[~p]))
