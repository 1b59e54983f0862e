"""Bad data: selected inversion, normalised residuals, chi-square, LNR identification.

References: dense inverses and SVD projections (numpy), closed forms of critical
measurements (leverage exactly 1), the chi-square distribution (scipy.stats), and the
known location of the injected errors.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats

import pmuse_opt as po
from pmuse_opt.baddata import (BadDataReport, chi_square_test, identify_bad_data,
                               normalised_residuals)
from pmuse_opt.errors import BadDataError
from pmuse_opt.linalg.selinv import hat_diagonal, selected_inverse, structural_gram

from .conftest import PMU, case_truth


def _svd_leverage(A) -> np.ndarray:
    """Diagonal of the projection onto range(A) from a dense SVD (independent reference)."""
    U, s, _ = np.linalg.svd(np.asarray(A.toarray() if sp.issparse(A) else A), full_matrices=False)
    r = int(np.sum(s > 1e-9 * s[0]))
    return np.sum(U[:, :r] ** 2, axis=1)


# ---------------------------------------------------------------- selected inversion
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_selected_inverse_matches_dense_inverse(seed):
    rng = np.random.default_rng(seed)
    n = 120
    B = sp.random(3 * n, n, density=0.02, random_state=rng, format="csr") + sp.eye(3 * n, n)
    G = structural_gram(B)
    inv = selected_inverse(G)
    Z = np.linalg.inv(G.toarray())
    r, c = G.nonzero()
    np.testing.assert_allclose(inv.entries(r, c), Z[r, c], rtol=0, atol=1e-10 * np.abs(Z).max())
    np.testing.assert_allclose(inv.diagonal(), np.diag(Z), rtol=1e-10)
    # every entry on the factor's pattern, not only on G's
    Li, Lj = inv.L.nonzero()
    p = inv.perm
    np.testing.assert_allclose(inv.entries(p[Li], p[Lj]), Z[p[Li], p[Lj]], rtol=0,
                               atol=1e-10 * np.abs(Z).max())


def test_structural_gram_keeps_cancelled_entries():
    # columns 0 and 1 share row 0 and row 1 with products +1 and -1: (A^T A)_01 = 0
    A = sp.csr_matrix(np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 0.0, 1.0]]))
    G = structural_gram(A)
    assert (A.T @ A).tocsc().nnz < G.nnz  # scipy drops the cancelled entry, we keep it
    np.testing.assert_allclose(G.toarray(), (A.T @ A).toarray())
    K, _ = hat_diagonal(A)
    np.testing.assert_allclose(K, np.ones(3), atol=1e-14)  # square invertible: K = I


@pytest.mark.parametrize("name,pmu", [("case30", True), ("case118", True), ("case118", False),
                                      ("case300", False)])
def test_hat_diagonal_matches_dense_projection(name, pmu):
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name] if pmu else None, sigma=0.01, rng=3)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    model = po.build_model(net, ms)
    A_full = model.jacobian(res.z).multiply(1.0 / ms.sigma[:, None])
    # the projection onto range(H): no column dropped, rank from the SVD
    np.testing.assert_allclose(nr.leverage, _svd_leverage(A_full), rtol=0, atol=1e-10)
    assert nr.n_free == (2 * net.n_bus if pmu else 2 * net.n_bus - 1)
    np.testing.assert_allclose(nr.leverage.sum(), nr.n_free, rtol=1e-10)  # trace = rank


def test_normalised_residuals_do_not_depend_on_the_angle_frame():
    # case118 has its slack at 30 degrees: the estimate with v_im = 0 at the slack and the
    # same estimate rotated to the slack angle give the same normalised residuals
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=4)
    res = po.estimate(net, ms)
    s = net.slack_index
    theta = np.angle(pf.V[s])
    assert abs(np.degrees(theta)) > 20
    V = res.V * np.exp(1j * theta)
    rotated = type("R", (), {"x": np.concatenate([V.real, V.imag]), "info": res.info})()
    a = normalised_residuals(net, ms, res)
    b = normalised_residuals(net, ms, rotated)
    np.testing.assert_allclose(b.normalised, a.normalised, rtol=1e-8)
    # and a slack at 90 degrees, where v_im of the slack cannot be the reference
    V90 = res.V * 1j
    turned = type("R", (), {"x": np.concatenate([V90.real, V90.imag]), "info": res.info})()
    c = normalised_residuals(net, ms, turned)
    assert list(c.dropped) == [s]
    np.testing.assert_allclose(c.normalised, a.normalised, rtol=1e-8)


def test_normalised_residual_matches_dense_covariance_formula():
    # Omega = R - H G^-1 H^T with the unweighted H (v_im of the slack dropped), dense
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=5)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    model = po.build_model(net, ms)
    N, s = net.n_bus, net.slack_index
    free = np.setdiff1d(np.arange(2 * N), [N + s])
    H = model.jacobian(res.z, free).toarray()
    R = np.diag(ms.sigma ** 2)
    Omega = R - H @ np.linalg.inv(H.T @ np.linalg.inv(R) @ H) @ H.T
    r = ms.value - model.evaluate(res.z)
    np.testing.assert_allclose(nr.normalised, np.abs(r) / np.sqrt(np.diag(Omega)), rtol=1e-8)


# ---------------------------------------------------------------- critical measurements
def _radial_bus_set(extra_vm2: bool):
    """case30 SCADA + PMUs with bus 26 (radial, branch 33 to bus 25) seen only by the
    flows at its own end (critical), plus |V|^2 there (a critical triple)."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=6)
    touch = ((ms.bus == 26) | (ms.branch == 33))
    keep_flow = (ms.branch == 33) & (ms.side == "to") & np.isin(ms.kind, ["p_flow", "q_flow"])
    keep_vm = (ms.bus == 26) & (ms.kind == "vm2") if extra_vm2 else np.zeros(len(ms), bool)
    # the injection at bus 25 also involves V_26: drop it too
    touch |= (ms.bus == 25) & np.isin(ms.kind, ["p_inj", "q_inj"])
    return net, pf, ms.subset(~touch | keep_flow | keep_vm)


def test_critical_measurements_have_leverage_one_and_no_normalised_residual():
    net, pf, ms = _radial_bus_set(extra_vm2=False)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    crit = [ms.describe(i) for i in nr.critical]
    assert sorted(crit) == ["p_flow on branch 33 (to)", "q_flow on branch 33 (to)"]
    np.testing.assert_allclose(nr.leverage[nr.critical], 1.0, atol=1e-9)
    assert np.all(np.isnan(nr.normalised[nr.critical]))
    assert np.all(np.isfinite(np.delete(nr.normalised, nr.critical)))
    # a gross error on a critical measurement is invisible: reported, nothing removed
    i = int(nr.critical[0])
    v = ms.value.copy()
    v[i] += 50 * ms.sigma[i]
    rep = identify_bad_data(net, ms.replace(value=v))
    assert rep.bad == ()
    assert set(rep.critical_measurements) == set(nr.critical.tolist())
    # the verdict says what it could not check
    assert rep.message.startswith("no gross error")
    assert "2 critical cannot be checked" in rep.message
    assert f"over the {len(ms) - 2} measurements" in rep.message


def test_a_verdict_without_critical_or_precise_rows_names_none():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=6)
    rep = identify_bad_data(net, ms)
    assert rep.message.startswith("no gross error") and "cannot be checked" not in rep.message
    # zero injections given as precise rows (constraints): checked by their normalised
    # Lagrange multipliers, so none is named (before: "12 precise cannot be checked")
    zi = po.zero_injection_buses(net)
    rows = np.flatnonzero(np.isin(ms.kind, ["p_inj", "q_inj"]) & np.isin(ms.bus, zi))
    assert rows.size
    sigma = ms.sigma.copy()
    sigma[rows] = 1e-16
    rep = identify_bad_data(net, ms.replace(sigma=sigma))
    assert rep.message.startswith("no gross error") and "cannot be checked" not in rep.message
    assert np.isfinite(rep.rounds[0].normalised[rows]).all()


def test_critical_pair_is_reported_and_not_removed():
    net, pf, ms = _radial_bus_set(extra_vm2=True)
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    trio = [i for i in range(len(ms)) if ms.describe(i) in (
        "p_flow on branch 33 (to)", "q_flow on branch 33 (to)", "vm2 at bus 26")]
    assert nr.critical.size == 0
    rho = nr.correlations(trio[0])
    np.testing.assert_allclose(np.abs(rho[trio]), 1.0, atol=1e-8)  # one local redundancy
    i = trio[2]
    v = ms.value.copy()
    v[i] += 50 * ms.sigma[i]
    rep = identify_bad_data(net, ms.replace(value=v))
    assert rep.bad == ()
    assert not rep.identified
    # the largest of the three tied residuals is paired with the other two
    assert len(rep.critical_pairs) == 2
    assert all(set(pair) <= set(trio) for pair in rep.critical_pairs)
    assert "critical pair" in rep.message
    np.testing.assert_allclose(rep.rounds[0].normalised[trio], rep.rounds[0].largest_value,
                               rtol=1e-6)


# ---------------------------------------------------------------- chi-square
def test_chi_square_test_matches_scipy():
    p, alarm = chi_square_test(300.0, 236, 0.01)
    assert p == pytest.approx(stats.chi2.sf(300.0, 236), rel=1e-12)
    assert alarm == (p < 0.01)
    assert np.isnan(chi_square_test(1.0, 0, 0.01)[0])


def test_chi_square_statistic_is_the_exact_chi_square_of_the_noise():
    # J_lin = ||(I - P) e||^2, e the weighted noise and P the projection onto the range of
    # the weighted Jacobian at the truth (dense QR), is chi-square with m - n degrees of
    # freedom by construction.  J of the estimate must equal it up to the model's
    # nonlinearity (|J - J_lin| <= 0.15 over 1000 seeds at sigma 1 %, measured by
    # benchmarks/bad_data.py --sections alarm; the sd of J is sqrt(2 * 236) = 22) and its
    # degrees of freedom must be m - 2N with PMU phasors.
    net, pf = case_truth("case30")
    x_true = np.append(np.concatenate([pf.V.real, pf.V.imag]), 1.0)
    Q = exact = None
    for seed in range(20):
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=20_000 + seed)
        if Q is None:
            model = po.build_model(net, ms)
            Q = np.linalg.qr(model.jacobian(x_true).toarray() / ms.sigma[:, None])[0]
            exact = model.evaluate(x_true)
            assert Q.shape[1] == 2 * net.n_bus
        e = (ms.value - exact) / ms.sigma
        J_lin = e @ e - np.sum((Q.T @ e) ** 2)
        rd = identify_bad_data(net, ms, x0=pf.V).rounds[0]
        assert rd.dof == len(ms) - 2 * net.n_bus
        assert abs(rd.chi2 - J_lin) < 0.2
        assert rd.p_value == pytest.approx(stats.chi2.sf(rd.chi2, rd.dof), rel=1e-12)


def test_chi_square_p_values_are_uniform_on_clean_data():
    # 60 seeds on case30 (SCADA + PMUs, m - n = 236): the p-values of J are U(0, 1) if the
    # degrees of freedom are right (one free coordinate more or less shifts J by 1, which
    # the test above resolves; a wrong n by tens shifts it by several standard deviations).
    net, pf = case_truth("case30")
    ps, alarms = [], 0
    for seed in range(60):
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=10_000 + seed)
        rep = identify_bad_data(net, ms, alpha=0.1, x0=pf.V)
        ps.append(rep.rounds[0].p_value)
        alarms += rep.rounds[0].alarm
    assert stats.kstest(ps, "uniform").pvalue > 1e-3
    # alarms ~ Binomial(60, 0.1): 99.9 % interval
    lo, hi = stats.binom.ppf([0.0005, 0.9995], 60, 0.1)
    assert lo <= alarms <= hi


# ---------------------------------------------------------------- identification goals
def _truth_set(name, seed):
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=seed)
    res = po.estimate(net, ms, x0=pf.V)
    return net, pf, ms, res, normalised_residuals(net, ms, res)


@pytest.mark.parametrize("name", ["case30", "case118"])
def test_single_20_sigma_error_identified_every_time(name):
    # 50 rows on case30, 20 on case118 (time); benchmarks/bad_data.py runs 50 on both with
    # fresh noise per trial and other seeds
    net, pf, ms, res, nr = _truth_set(name, 7)
    rng = np.random.default_rng(8)
    candidates = np.flatnonzero(np.isfinite(nr.normalised))
    rows = rng.choice(candidates, size=50 if name == "case30" else 20, replace=False)
    for i in rows:
        v = ms.value.copy()
        v[i] += rng.choice([-1.0, 1.0]) * 20 * ms.sigma[i]
        rep = identify_bad_data(net, ms.replace(value=v), x0=res.x, check_observability=False)
        assert rep.bad == (int(i),), (ms.describe(int(i)), rep.message)
        assert rep.identified


@pytest.mark.parametrize("name", ["case30", "case118"])
def test_three_non_interacting_errors_identified_together(name):
    net, pf, ms, res, nr = _truth_set(name, 9)
    rng = np.random.default_rng(10)
    chosen: list[int] = []
    for i in rng.permutation(np.flatnonzero(np.isfinite(nr.normalised))):
        rho = nr.correlations(int(i))
        if all(abs(rho[j]) < 0.05 for j in chosen):
            chosen.append(int(i))
        if len(chosen) == 3:
            break
    v = ms.value.copy()
    v[chosen] += np.array([20.0, -20.0, 20.0]) * ms.sigma[chosen]
    rep = identify_bad_data(net, ms.replace(value=v), x0=res.x)
    assert sorted(rep.bad) == sorted(chosen)
    assert rep.identified and not rep.rounds[-1].alarm
    # the final estimate is as good as the one without the three measurements
    ref = po.estimate(net, ms.subset(np.setdiff1d(np.arange(len(ms)), chosen)), x0=res.x)
    np.testing.assert_allclose(rep.estimate.x, ref.x, atol=1e-8)


def test_report_fields_and_removal_order():
    net, pf, ms, res, nr = _truth_set("case30", 11)
    v = ms.value.copy()
    v[[5, 40]] += np.array([60.0, 25.0]) * ms.sigma[[5, 40]]
    rep = identify_bad_data(net, ms.replace(value=v))
    assert isinstance(rep, BadDataReport)
    assert rep.bad == (5, 40)  # larger normalised residual first
    assert len(rep.rounds) == 3 and rep.rounds[0].removed == 5 and rep.rounds[1].removed == 40
    assert len(rep.clean) == len(ms) - 2 and 5 not in rep.kept and 40 not in rep.kept
    assert rep.rounds[0].rows.size == len(ms) and rep.rounds[1].rows.size == len(ms) - 1
    assert rep.rounds[0].chi2 == pytest.approx(rep.rounds[0].dof, rel=10) and \
        rep.rounds[0].alarm
    assert rep.describe(ms)[0].startswith(ms.describe(5))
    rep1 = identify_bad_data(net, ms.replace(value=v), max_removed=1)
    assert rep1.bad == (5,) and not rep1.identified and "max_removed" in rep1.message


def test_scada_only_identification_with_rotated_slack():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=12)
    i = 300
    v = ms.value.copy()
    v[i] -= 20 * ms.sigma[i]
    rep = identify_bad_data(net, ms.replace(value=v))
    assert rep.bad == (i,)
    # the last round starts undamped at the last estimate: the same minimiser as a cold
    # estimate of the clean set from flat (both stop at the solver's step tolerance; the
    # statistical error of the state is ~2e-3, the measured gap 4e-10)
    ref = po.estimate(net, ms.replace(value=v).subset(rep.kept))
    assert rep.estimate.success and ref.success
    np.testing.assert_allclose(rep.estimate.x, ref.x, rtol=0, atol=1e-8)
    np.testing.assert_allclose(rep.estimate.cost, ref.cost, rtol=1e-10)


@pytest.mark.parametrize("kw,match", [
    ({"alpha": 0.0}, "alpha"), ({"alpha": 1.5}, "alpha"), ({"alpha": 5e-324}, "too small"),
    ({"threshold": -1.0}, "threshold"),
    ({"threshold": float("nan")}, "threshold"), ({"max_removed": -1}, "max_removed"),
    ({"max_removed": 1.5}, "max_removed"), ({"critical_tol": 2.0}, "critical_tol"),
    ({"x0": "warm"}, "x0"), ({"x0": [1.0, 2.0]}, "x0")])
def test_invalid_arguments_raise_bad_data_error(kw, match):
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    with pytest.raises(BadDataError, match=match):
        identify_bad_data(net, ms, **kw)
    with pytest.raises(BadDataError, match="measurements"):
        identify_bad_data(net, [1, 2, 3])


def _conforming_pair(seed, branch):
    """case30 with +20 sigma on p_flow (from) and -20 sigma on p_flow (to) of ``branch``."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=700 + seed)
    fr, to = (int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == branch)
                                 & (ms.side == side))[0]) for side in ("from", "to"))
    v = ms.value.copy()
    v[fr] += 20 * ms.sigma[fr]
    v[to] -= 20 * ms.sigma[to]
    return net, pf, ms, ms.replace(value=v), fr, to


def test_interacting_conforming_errors_characterisation():
    # Characterisation (what LNR reaches, not a goal): on branches 14 and 33 LNR removes
    # the two corrupted flows; on branch 3 (buses 3-4; bus 3 has only branches 1 and 3)
    # the pair conforms with errors in the injections at buses 3 and 4, and LNR removes
    # those two good measurements instead, then stops with identified=False because the
    # chi-square test still alarms.  LAV and Huber handle all three
    # (tests/solvers/test_robust.py::test_interacting_errors_robust_fits_within_3x_of_clean).
    for seed, br in ((0, 14), (1, 33)):
        net, pf, ms, bad, fr, to = _conforming_pair(seed, br)
        rep = identify_bad_data(net, bad)
        assert sorted(rep.bad) == sorted([fr, to]) and rep.identified
    net, pf, ms, bad, fr, to = _conforming_pair(2, 3)
    rep = identify_bad_data(net, bad)
    assert [bad.describe(b) for b in rep.bad] == ["p_inj at bus 3", "p_inj at bus 4"]
    assert not rep.identified and rep.rounds[-1].alarm
    assert "chi-square alarm" in rep.message
    # a warning that the result is suspect, not a wrong estimate: still within 1.5x clean
    clean = np.linalg.norm(po.estimate(net, ms).V - pf.V)
    assert np.linalg.norm(rep.estimate.V - pf.V) <= 1.5 * clean


@pytest.mark.parametrize("criterion", ["lav", "huber"])
def test_robust_criterion_is_refused(criterion):
    # the normalised residuals and the chi-square test are those of the WLS estimate: on
    # LAV residuals they removed good measurements from clean case30 sets (6 in 12)
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    with pytest.raises(BadDataError, match="criterion"):
        po.identify_bad_data(net, ms, method=criterion, criterion=criterion)


def _pypower_chi_square(name, ms, V, precise):
    """``sum ((z - h(V)) / sigma)^2`` over the rows not in ``precise``, with h from pypower's
    makeYbus (SCADA kinds: injections, |V|^2, flows; independent reference)."""
    from pypower.api import ext2int, makeYbus, ppoption, runpf
    import pypower.api as ppapi

    ppc = runpf(getattr(ppapi, name)(), ppoption(VERBOSE=0, OUT_ALL=0))[0]
    i2 = ext2int(ppc)
    Yb, Yf, Yt = (Y.tocsr() for Y in makeYbus(i2["baseMVA"], i2["bus"], i2["branch"]))
    f, t = i2["branch"][:, 0].astype(int), i2["branch"][:, 1].astype(int)
    S = V * np.conj(Yb @ V)
    Sf, St = V[f] * np.conj(Yf @ V), V[t] * np.conj(Yt @ V)
    pos = {int(b): k for k, b in enumerate(ppc["bus"][:, 0].astype(int))}
    h = np.empty(len(ms))
    for i, (k, b, br, sd) in enumerate(zip(ms.kind, ms.bus, ms.branch, ms.side)):
        if k in ("p_inj", "q_inj", "vm2"):
            s = S[pos[int(b)]]
            h[i] = {"p_inj": s.real, "q_inj": s.imag, "vm2": abs(V[pos[int(b)]]) ** 2}[k]
        else:
            s = Sf[br] if sd == "from" else St[br]
            h[i] = s.real if k == "p_flow" else s.imag
    e = (ms.value - h) / ms.sigma
    return float(np.sum(np.delete(e, precise) ** 2))


@pytest.mark.parametrize("zero_sigma", [1e-10, 1e-16])
def test_chi_square_leaves_out_precise_rows(zero_sigma):
    # zero injections are constraints: their eps is rounding over sigma.  With sigma 1e-16
    # it was counted: J = 2 922 instead of 164 on m - n = 195, an alarm on clean data
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1, zero_injection=True,
                       zero_injection_sigma=zero_sigma)
    precise = np.flatnonzero(ms.source == "pseudo")
    assert precise.size == 10
    rep = identify_bad_data(net, ms)
    rd = rep.rounds[0]
    J = _pypower_chi_square("case30", ms, rep.estimate.V, precise)
    assert rd.dof == len(ms) - (2 * net.n_bus - 1)
    assert abs(rd.chi2 - J) < 1e-6 * J
    assert rd.p_value == pytest.approx(stats.chi2.sf(J, rd.dof), rel=1e-6)
    assert not rd.alarm and rep.identified and rep.bad == ()
