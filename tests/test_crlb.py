"""The Cramér–Rao bound against independent references: a finite-difference Fisher
information of the direct complex measurement functions, the constrained bound by an
explicit null-space basis, a polar reparametrisation, and Monte Carlo of PMU-only linear
WLS (which attains the bound exactly)."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.linalg as sla

import pmuse_opt as po
from pmuse_opt.crlb import crlb
from pmuse_opt.measurements import measurement_values

from .conftest import PMU, case_truth

# the module (``pmuse_opt.crlb`` may also be re-exported as the function)
crlb_module = importlib.import_module("pmuse_opt.crlb")


def fd_jacobian(net, ms, V, h=1e-6):
    """Central differences of ``measurement_values`` in ``[v_re; v_im]`` (exact for the
    quadratic measurement functions up to rounding)."""
    N = net.n_bus
    J = np.empty((len(ms), 2 * N))
    for j in range(2 * N):
        d = np.zeros(N, dtype=complex)
        d[j % N] = h if j < N else 1j * h
        hp = measurement_values(net, V + d, ms.kind, ms.bus, ms.branch, ms.side)
        hm = measurement_values(net, V - d, ms.kind, ms.bus, ms.branch, ms.side)
        J[:, j] = (hp - hm) / (2 * h)
    return J


def reference_bound(net, ms, V, *, fix_angle: bool, precise=None):
    """Dense constrained CRB ``U (U^T F U)^{-1} U^T`` with ``U = null_space(G)``, ``G`` the
    constraint gradients: the slack's tangential direction and the precise rows."""
    N, s = net.n_bus, net.slack_index
    J = fd_jacobian(net, ms, V)
    w = 1.0 / ms.sigma
    keep = np.ones(len(ms), dtype=bool) if precise is None else ~precise
    F = J[keep].T @ np.diag(w[keep] ** 2) @ J[keep]
    G = [] if precise is None else [J[precise]]
    if fix_angle:
        t = np.zeros(2 * N)
        t[s], t[N + s] = -V[s].imag, V[s].real
        G.append(t[None, :])
    if not G:
        return np.linalg.inv(F)
    U = sla.null_space(np.vstack(G))
    return U @ np.linalg.inv(U.T @ F @ U) @ U.T


@pytest.mark.parametrize("case", ["case30", "case118"])
@pytest.mark.parametrize("pmu", [False, True], ids=["scada", "scada+pmu"])
def test_trace_equals_finite_difference_fisher(case, pmu):
    net, pf = case_truth(case)
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU[case] if pmu else None, sigma=0.01, rng=1)
    bound = crlb(net, ms, pf.V)
    C = reference_bound(net, ms, pf.V, fix_angle=not pmu)
    assert bound.constrained is (not pmu)
    np.testing.assert_allclose(bound.trace, np.trace(C), rtol=1e-6)
    np.testing.assert_allclose(bound.variance, np.diag(C), rtol=1e-5, atol=1e-9 * C.max())
    cov = bound.covariance.tocoo()
    np.testing.assert_allclose(cov.data, C[cov.row, cov.col], rtol=1e-5, atol=1e-9 * C.max())


def test_polar_variances_equal_the_polar_parametrisation():
    """The CRB is invariant under reparametrisation: the bound of the polar state
    (|V|, theta) with the slack's theta fixed, from its own finite-difference Fisher
    information, gives the per-bus magnitude and angle variances."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.02, rng=2)
    N, s, h = net.n_bus, net.slack_index, 1e-6
    mag, ang = np.abs(pf.V), np.angle(pf.V)
    J = np.zeros((len(ms), 2 * N))
    for j in range(2 * N):
        for sign in (1, -1):
            m, a = mag.copy(), ang.copy()
            (m if j < N else a)[j % N] += sign * h
            J[:, j] += sign * measurement_values(net, m * np.exp(1j * a), ms.kind, ms.bus,
                                                 ms.branch, ms.side) / (2 * h)
    keep = np.r_[np.arange(N), N + np.delete(np.arange(N), s)]
    F = J[:, keep].T @ np.diag(ms.sigma ** -2) @ J[:, keep]
    C = np.linalg.inv(F)
    bound = crlb(net, ms, pf.V)
    np.testing.assert_allclose(bound.magnitude_variance, np.diag(C)[:N], rtol=1e-5)
    np.testing.assert_allclose(np.delete(bound.angle_variance, s), np.diag(C)[N:], rtol=1e-5)
    assert bound.angle_variance[s] == 0.0


def test_zero_injections_give_the_constrained_bound():
    """sigma = 1e-10 pseudo-measurements: the bound equals the one with those rows as
    exact constraints (null space of their Jacobian), with no numerical breakdown."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3, zero_injection=True)
    precise = ms.source == "pseudo"
    assert precise.sum() == 2 * len(net.zero_injection_buses) > 0
    bound = crlb(net, ms, pf.V)
    np.testing.assert_array_equal(bound.precise, precise)
    C = reference_bound(net, ms, pf.V, fix_angle=True, precise=precise)
    np.testing.assert_allclose(bound.trace, np.trace(C), rtol=1e-6)
    np.testing.assert_allclose(bound.variance, np.diag(C), rtol=1e-5, atol=1e-9 * C.max())


def test_sparse_paths_equal_dense_reference(monkeypatch):
    """The sparse paths (forced on case118 by a low DENSE_MAX_N): selected inversion without
    precise rows, blocked SuperLU solves with them, against the dense null-space
    reference; full columns by ``columns``."""
    net, pf = case_truth("case118")
    monkeypatch.setattr(crlb_module, "DENSE_MAX_N", 10)
    monkeypatch.setattr(crlb_module, "BLOCK_COLUMNS", 50)
    for zi in (False, True):
        ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=4, zero_injection=zi)
        precise = (ms.source == "pseudo") if zi else None
        bound = crlb(net, ms, pf.V)
        C = reference_bound(net, ms, pf.V, fix_angle=True, precise=precise)
        np.testing.assert_allclose(bound.trace, np.trace(C), rtol=1e-6)
        cols = [0, net.slack_index, net.n_bus + net.slack_index, 2 * net.n_bus - 1]
        np.testing.assert_allclose(bound.columns(cols), C[:, cols], rtol=1e-5,
                                   atol=1e-8 * C.max())


def test_pmu_only_linear_wls_attains_the_bound():
    """PMU at every bus: h is linear, WLS is the BLUE, its MSE equals tr F^{-1}.  The Monte
    Carlo standard error of the mean squared error is sqrt(2 tr C^2 / n) / tr C, checked
    below 1 %, so the 3 % tolerance is over 3 standard errors.  (With current phasors as
    precise as the voltages, the error is dominated by the two common-mode directions that
    only the voltage phasors see, and that standard error is 3.5 % at 300 seeds; currents
    at sigma 0.3 spread the bound over more directions.)"""
    net, pf = case_truth("case30")
    sigma, n_seeds = {"default": 0.01, "i_re": 0.3, "i_im": 0.3}, 400
    plan = list(net.bus_ids)
    ms0 = po.synthesize(net, pf.V, plan, sigma=sigma, rng=0)
    bound = crlb(net, ms0, pf.V)
    assert not bound.constrained
    C = bound.columns(np.arange(2 * net.n_bus))
    assert np.sqrt(2 * np.trace(C @ C) / n_seeds) / bound.trace < 0.01
    x_true = np.concatenate([pf.V.real, pf.V.imag])
    sq = []
    for seed in range(n_seeds):
        ms = po.synthesize(net, pf.V, plan, sigma=sigma, rng=1000 + seed)
        res = po.estimate(net, ms, method="gauss-newton", check_observability=False)
        assert res.success
        sq.append(np.sum((res.x - x_true) ** 2))
    np.testing.assert_allclose(np.mean(sq), bound.trace, rtol=0.03)


def test_invalid_input_is_named():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    with pytest.raises(po.NotObservableError, match="singular"):
        crlb(net, ms, pf.V, reference=None)
    with pytest.raises(po.SolverError, match="`V`"):
        crlb(net, ms, pf.V[:-1])
    with pytest.raises(po.SolverError, match="`net`"):
        crlb("case30", ms, pf.V)
    with pytest.raises(po.SolverError, match="`reference`"):
        crlb(net, ms, pf.V, reference="bus")
    with pytest.raises(po.SolverError, match="finite"):
        crlb(net, ms, np.where(np.arange(net.n_bus) == 3, np.nan, pf.V))
    bound = crlb(net, ms, pf.V)
    with pytest.raises(po.SolverError, match="`index`"):
        bound.columns([2 * net.n_bus])


def test_a_model_of_other_meters_of_the_same_size_is_refused():
    """A model built for other meters of the same number of rows (two injection meters
    listed the other way round) gave the other layout's bound without a word; the set's own model, with new values and sigmas, gives the
    reference's bound."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10], sigma=0.01, rng=0)
    recs = ms.to_records()
    i, j = np.flatnonzero(ms.kind == "p_inj")[[0, 5]]
    recs[i]["bus"], recs[j]["bus"] = recs[j]["bus"], recs[i]["bus"]
    other = po.MeasurementSet.from_records(recs)
    assert len(other) == len(ms) and other.labels() != ms.labels()
    with pytest.raises(po.SolverError, match="other meters than `measurements`: its row"):
        crlb(net, ms, pf.V, model=po.build_model(net, other))
    # a flow meter at the other end of its branch, two flow meters' branches swapped
    f = np.flatnonzero(ms.kind == "p_flow")[[0, 3]]
    assert ms.branch[f[0]] != ms.branch[f[1]]
    for change in ("side", "branch"):
        recs = ms.to_records()
        if change == "side":
            recs[f[0]]["side"] = "to" if recs[f[0]]["side"] == "from" else "from"
        else:
            recs[f[0]]["branch"], recs[f[1]]["branch"] = recs[f[1]]["branch"], recs[f[0]]["branch"]
        other = po.MeasurementSet.from_records(recs)
        with pytest.raises(po.SolverError, match=f"its row {f[0]} is"):
            crlb(net, ms, pf.V, model=po.build_model(net, other))
    noisier = ms.replace(sigma=2 * ms.sigma, value=ms.value + 1e-3)
    bound = crlb(net, noisier, pf.V, model=po.build_model(net, ms))
    C = reference_bound(net, noisier, pf.V, fix_angle=False)
    np.testing.assert_allclose(bound.trace, np.trace(C), rtol=1e-6)


@pytest.mark.parametrize("plan, zi, sigma, rtol", [
    ("pmu-all", False, 0.01, 1e-7),   # linear model: the WLS error is exactly linear
    ("scada", False, 1e-4, 1e-3),     # nonlinear: first order, remainder O(sigma)
    ("scada", True, 1e-2, 1e-2),      # (estimate fails from flat with these pseudo rows
    ("scada+pmu", False, 1e-4, 1e-3),  # at sigma <= 1e-3: see the report)
])
def test_linear_error_is_the_first_order_wls_error(plan, zi, sigma, rtol, monkeypatch):
    """``linear_error(e)`` against the actual estimate error for the same noise (the
    estimate is the reference), on the dense and both sparse paths."""
    net, pf = case_truth("case30")
    p = {"pmu-all": list(net.bus_ids), "scada": "scada",
         "scada+pmu": "scada+pmu:" + ",".join(map(str, PMU["case30"]))}[plan]
    ms = po.synthesize(net, pf.V, p, sigma=sigma, rng=7, zero_injection=zi)
    noise = ms.value - measurement_values(net, pf.V, ms.kind, ms.bus, ms.branch, ms.side)
    res = po.estimate(net, ms, method="gauss-newton", tol=1e-14)
    assert res.success
    err = res.x - np.concatenate([pf.V.real, pf.V.imag])
    for dense_max in (1000, 10):
        monkeypatch.setattr(crlb_module, "DENSE_MAX_N", dense_max)
        delta = crlb(net, ms, pf.V).linear_error(noise)
        assert np.linalg.norm(delta - err) <= rtol * np.linalg.norm(err)


def _polar_from(C, V):
    """Per-bus |V| and angle variances from a dense covariance of ``[v_re; v_im]``."""
    N = V.size
    a, b, r2 = V.real, V.imag, np.abs(V) ** 2
    vr, vi, c = np.diag(C)[:N], np.diag(C)[N:], np.diag(C[:N, N:])
    return (a * a * vr + 2 * a * b * c + b * b * vi) / r2, (b * b * vr - 2 * a * b * c + a * a * vi) / r2 ** 2


@pytest.mark.parametrize("degrees", [0.0, 45.0])
def test_zero_injection_polar_variances_keep_the_cross_term(degrees, monkeypatch):
    """Next to a zero-injection bus the v_re-v_im entry of F is +-1e20 terms cancelling to
    rounding (or to 0, dropped by sparse sums): the polar variances must still use the
    v_re-v_im covariance of C (found by a user review: at a 45-degree frame vm_std was 21 %
    and va_std 59 % off at case30's buses 4 and 7, and 0.7 % at 0 degrees)."""
    net, pf = case_truth("case30")
    V = pf.V * np.exp(1j * np.deg2rad(degrees))
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3, zero_injection=True)
    precise = ms.source == "pseudo"
    C = reference_bound(net, ms, V, fix_angle=True, precise=precise)
    mag, ang = _polar_from(C, V)
    for dense_max in (crlb_module.DENSE_MAX_N, 10):   # dense, and blocked SuperLU solves
        monkeypatch.setattr(crlb_module, "DENSE_MAX_N", dense_max)
        bound = crlb(net, ms, V)
        np.testing.assert_allclose(bound.magnitude_variance, mag, rtol=1e-5)
        s = net.slack_index
        np.testing.assert_allclose(np.delete(bound.angle_variance, s), np.delete(ang, s), rtol=1e-5)
    # the result table: rotation-invariant standard deviations
    std = [po.estimate(net, ms, reference_angle=d).buses[["vm_std", "va_std_deg"]].to_numpy()
           for d in (0.0, degrees)]
    np.testing.assert_allclose(std[1], std[0], rtol=1e-6)


def test_a_model_whose_pair_has_another_sigma_ratio_is_refused():
    """A correlated pair's whitened second row holds ``k = rho s_i / s_p``: a model built
    for the set with one sigma of a pair changed gave a bound 7.6 % below the dense one of
    the pair's 2x2 covariance (0.000932 against 0.001009 on case30) without a word.  The
    same ratio (every sigma times 3) keeps the model, and gives that reference."""
    net, pf = case_truth("case30")
    V = pf.V
    recs = po.synthesize(net, V, "scada", pmu=[1, 10], sigma=0.01, rng=0).to_records()
    for b, rho in ((12, 0.6), (4, 0.5)):
        v, n = V[net.bus_index[b]], len(recs)
        recs.append(dict(kind="v_re", bus=b, value=v.real, sigma=0.01))
        recs.append(dict(kind="v_im", bus=b, value=v.imag, sigma=0.01, partner=n, rho=rho))
    ms = po.MeasurementSet.from_records(recs)
    model = po.build_model(net, ms)

    def dense(ms):
        J, R = fd_jacobian(net, ms, V), np.diag(ms.sigma ** 2)
        for i in np.flatnonzero(ms.partner >= 0):
            p = ms.partner[i]
            R[i, p] = R[p, i] = ms.rho[i] * ms.sigma[i] * ms.sigma[p]
        return np.trace(np.linalg.inv(J.T @ np.linalg.solve(R, J)))

    sig = ms.sigma.copy()
    sig[-1] *= 5.0
    other = ms.replace(sigma=sig)
    with pytest.raises(po.SolverError, match=rf"row {len(ms) - 1} \(v_im at bus 4\) is a "
                                             "correlated pair's second row"):
        crlb(net, other, V, model=model)
    np.testing.assert_allclose(crlb(net, other, V).trace, dense(other), rtol=1e-6)
    same = ms.replace(sigma=3.0 * ms.sigma)
    np.testing.assert_allclose(crlb(net, same, V, model=model).trace, dense(same), rtol=1e-6)


def test_zero_injections_on_a_wide_admittance_range_are_not_called_singular():
    """case300 with zero injections: the augmented matrix's constraint pivots are
    ~1/||F|| (its Fisher information spans 1e3 to 2e11 on the zero injections' null
    space), and the unbalanced dense LU called the bound singular (pivot ratio 3.3e-17):
    ``crlb`` raised NotObservableError and ``res.buses`` had vm_std and va_std_deg NaN at
    every bus of a successful estimate.  The null-space bound is finite and well posed."""
    net, pf = case_truth("case300")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1, zero_injection=True)
    precise = ms.source == "pseudo"
    C = reference_bound(net, ms, pf.V, fix_angle=True, precise=precise)
    bound = crlb(net, ms, pf.V)
    np.testing.assert_allclose(bound.trace, np.trace(C), rtol=1e-6)
    np.testing.assert_allclose(bound.variance, np.diag(C), rtol=1e-5, atol=1e-9 * C.max())
    mag, ang = _polar_from(C, pf.V)
    np.testing.assert_allclose(bound.magnitude_variance, mag, rtol=1e-5)
    res = po.estimate(net, po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3,
                                         zero_injection=True))
    assert res.success
    Ce = reference_bound(net, ms, res.V, fix_angle=True, precise=precise)
    np.testing.assert_allclose(res.buses.vm_std, np.sqrt(_polar_from(Ce, res.V)[0]), rtol=1e-5)


def test_precise_pmus_beside_scada_are_not_called_singular():
    """PMU rows with sigma 5e-6 beside SCADA at 0.01 are precise rows (weight ratio 2000):
    54 of them on case14's 28 unknowns, with pivots ~1/||F|| in the unbalanced augmented
    matrix, called singular (pivot ratio 1.1e-18): NotObservableError, and NaN vm_std at
    all 14 buses of a successful estimate.  The reference is the dense inverse of the whole
    Fisher information (every weight in it, no constraint)."""
    net, pf = case_truth("case14")
    sig = {"default": 0.01, "v_re": 5e-6, "v_im": 5e-6, "i_re": 5e-6, "i_im": 5e-6}
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 3, 5, 7, 9, 11, 13], sigma=sig, rng=1)
    J = fd_jacobian(net, ms, pf.V)
    C = np.linalg.inv(J.T @ np.diag(ms.sigma ** -2.0) @ J)
    bound = crlb(net, ms, pf.V)
    assert bound.precise.sum() == 54
    np.testing.assert_allclose(bound.variance, np.diag(C), rtol=1e-6)
    assert po.estimate(net, ms).buses.vm_std.notna().all()


def test_a_zero_injection_listed_twice_is_not_called_singular():
    """The same zero injection twice (dependent precise rows): the augmented matrix's
    multiplier block has a pivot ~sigma_e^2 and the dense LU's pivot test called the bound
    singular (ratio 2.5e-16) while the sparse path gave it; the constraint counts once, so
    the bound is the null-space one of the set without the copy."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1, zero_injection=True)
    recs = ms.to_records()
    twice = po.MeasurementSet.from_records(recs + [r for r in recs if r["source"] == "pseudo"][:2])
    C = reference_bound(net, ms, pf.V, fix_angle=True, precise=ms.source == "pseudo")
    bound = crlb(net, twice, pf.V)
    np.testing.assert_allclose(bound.variance, np.diag(C), rtol=1e-6, atol=1e-9 * C.max())


@pytest.mark.parametrize("dense_max", [1000, 10])
def test_linear_error_with_noisy_precise_rows(dense_max, monkeypatch):
    """``linear_error`` where the precise rows carry noise (PMUs at sigma 5e-6 beside SCADA
    at 0.01): the balanced augmented matrix scales the constraint block by c, so the precise
    rows' errors enter its right-hand side times c.  The reference is the dense WLS step of
    the whole Fisher information, ``(J^T W^2 J)^-1 J^T W^2 e`` (no constraint)."""
    monkeypatch.setattr(crlb_module, "DENSE_MAX_N", dense_max)
    net, pf = case_truth("case14")
    sig = {"default": 0.01, "v_re": 5e-6, "v_im": 5e-6, "i_re": 5e-6, "i_im": 5e-6}
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 3, 5, 7, 9, 11, 13], sigma=sig, rng=1)
    J = fd_jacobian(net, ms, pf.V)
    W2 = np.diag(ms.sigma ** -2.0)
    e = np.random.default_rng(5).standard_normal(ms.sigma.size) * ms.sigma
    bound = crlb(net, ms, pf.V)
    assert bound.precise.sum() == 54
    ref = np.linalg.solve(J.T @ W2 @ J, J.T @ W2 @ e)
    np.testing.assert_allclose(bound.linear_error(e), ref, rtol=1e-5, atol=1e-6 * np.abs(ref).max())
