"""The tracker's load-shaped prior of the identified noise rows (``noise_prior="load"``),
against the case's load table."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import ModelError
from pmuse_opt.tracking import Tracker, spec_rows


@pytest.fixture(scope="module")
def case14():
    return po.load_case("case14")


@pytest.fixture(scope="module")
def layout14(case14):
    V = po.solve_power_flow(case14).V
    return po.synthesize(case14, V, po.Plan(scada=True, pmu=(2, 9)), sigma=0.01,
                         rng=np.random.default_rng(0))


def _row(net, kind, bus):
    spec = spec_rows(net)
    return int(np.flatnonzero((spec.kind == kind) & (spec.bus == bus))[0])


def test_default_prior_is_q_init_on_every_identified_row(case14, layout14):
    tr = Tracker(case14, layout14, form="dense", q_init=3e-6)
    load = np.setdiff1d(np.arange(tr.n_noise), tr._held)
    np.testing.assert_array_equal(tr.d[load], 3e-6)


def test_load_prior_follows_the_squared_loads_of_the_case(case14, layout14):
    """case14's bus table (MW, MVAr): PD 21.7 at bus 2, 94.2 at bus 3, QD -3.9 at bus 4, no
    load at the generator bus 8.  The rows start at q_init L_i^2 / mean(L^2), the mean over
    the 19 loaded rows (11 P, 8 Q): so their mean is q_init, their ratios the squared
    ratios of the loads, bus 8's P row q_min."""
    q = 1e-6
    tr = Tracker(case14, layout14, form="dense", q_init=q, noise_prior="load")
    d = tr.d
    p2, p3, q4, p8 = (_row(case14, k, b) for k, b in
                      (("p_inj", 2), ("p_inj", 3), ("q_inj", 4), ("p_inj", 8)))
    np.testing.assert_allclose(d[p3] / d[p2], (94.2 / 21.7) ** 2, rtol=1e-12)
    np.testing.assert_allclose(d[q4] / d[p2], (3.9 / 21.7) ** 2, rtol=1e-12)
    assert d[p8] == tr.q_min
    pd = [21.7, 94.2, 47.8, 7.6, 11.2, 29.5, 9.0, 3.5, 6.1, 13.5, 14.9]
    qd = [-3.9, 1.6, 16.6, 5.8, 1.8, 1.6, 5.8, 5.0]
    mean_sq = np.mean(np.square(pd + qd)) / 100.0 ** 2
    np.testing.assert_allclose(d[p3], q * (0.942 ** 2) / mean_sq, rtol=1e-12)


def test_load_prior_ties_the_slopes_prior_to_the_rows(case14, layout14):
    """With slope_horizon tau the slope noise starts at 3 d_0 / tau^2 per row (d_0 the
    load-shaped row) and the slope variance at d_0 / tau."""
    tr = Tracker(case14, layout14, form="dense", transition="trend", q_init=1e-6,
                 slope_horizon=2.0, noise_prior="load")
    p3 = _row(case14, "p_inj", 3)
    n = tr.n
    np.testing.assert_allclose(tr.ds[p3], 3 * tr.d[p3] / 4, rtol=1e-12)
    np.testing.assert_allclose(tr.Py[n + p3, n + p3], tr.d[p3] / 2, rtol=1e-12)


@pytest.mark.parametrize("kw, words", [
    ({"noise_prior": "loads"}, "noise_prior"),
    ({"noise_prior": None}, "noise_prior"),
    ({"noise_prior": "load", "space": "voltage"}, "space='voltage'"),
    ({"noise_prior": "load", "process_noise": 1e-6}, "process_noise given"),
])
def test_noise_prior_is_validated(case14, layout14, kw, words):
    with pytest.raises(ModelError, match=words):
        Tracker(case14, layout14, form="dense", **kw)


def test_load_prior_keeps_the_trend_consistent_on_a_load_proportional_walk(case14):
    """Every load doing a relative random walk (``L_i (1 + 0.01 W_i(t))``, ``W_i``
    independent Wiener processes: row variances per second proportional to ``L_i^2``, a power
    flow per step of 0.1 s; PMUs at 2 and 9, SCADA every 10th step) and the trend variant of
    the consistency goal told the true mean level as ``q_init``: with the load-shaped prior
    NEES (28 dof) is inside its 95 % chi-square band in >= 90 % of 150 steps in each of four
    seeds (0.95-1.00 in the run that set the test); with the uniform prior at the same level
    one seed falls to 0.82.  (With the random-walk transition the load prior is no help
    here: 0.53-1.00 against 0.89-0.95; docs/tracking.md.)"""
    from scipy import stats

    from pmuse_opt.measurements import measurement_values
    net = case14
    bus, base = net.ppc["bus"], net.ppc["baseMVA"]
    V0 = po.solve_power_flow(net).V
    sig = {"default": 0.01, "v_re": 0.002, "v_im": 0.002, "i_re": 0.002, "i_im": 0.002}
    lay = po.synthesize(net, V0, po.Plan(scada=True, pmu=(2, 9)), sigma=sig,
                        rng=np.random.default_rng(0))
    dt, n_steps, rel = 0.1, 150, 0.01
    L0 = bus[:, [2, 3]].copy()
    Ls = L0.T.ravel() / base
    q = rel ** 2 * np.mean(Ls[Ls != 0] ** 2)        # the true rows' mean, p.u.^2 / s
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * net.n_bus)
    options = dict(form="dense", transition="trend", q_init=q, adapt_rate=0.05,
                   slope_horizon=2.0, linearization_tol=1.0, scan_matching="scale")
    shares = {"uniform": [], "load": []}
    for seed in range(4):
        rng = np.random.default_rng(seed)
        loads, V, run = L0.copy(), V0, []
        for k in range(n_steps):
            if k:
                loads += L0 * rel * np.sqrt(dt) * rng.standard_normal(L0.shape)
                V = po.solve_power_flow(net, loads=loads).V
            z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
                + lay.sigma * rng.standard_normal(len(lay))
            if k % 10:
                z[lay.source != "pmu"] = np.nan
            run.append((z, V))
        for prior in shares:
            tr = Tracker(net, lay, noise_prior=prior, **options)
            nees = np.array([tr.step(k * dt, z, truth=V).nees for k, (z, V) in enumerate(run)])
            shares[prior].append(np.mean((nees > lo) & (nees < hi)))
    assert min(shares["load"]) >= 0.9, shares
    assert min(shares["uniform"]) < 0.9, shares     # the test can fail: the uniform prior
