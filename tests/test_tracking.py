"""pmuse_opt.tracking.Tracker against closed-form Kalman filters and the snapshot WLS.

With PMU voltage phasors at every bus and nothing else, the update decouples into one
scalar Kalman filter per coordinate, so the per-bus block prior is exact there and the
tracker must reproduce the textbook recursion (an independent reference written here).
"""

import numpy as np
import pytest
from scipy import stats

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError, ModelError
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.tracking import Tracker

SIGMA = 0.002


def _voltage_layout(net, sigma=SIGMA):
    recs = [{"kind": k, "bus": int(b), "value": 0.0, "sigma": sigma}
            for k in ("v_re", "v_im") for b in net.bus_ids]
    return MeasurementSet.from_records(recs)


@pytest.fixture(scope="module")
def case14():
    return po.load_case("case14")


def _truth(net):
    V = po.solve_power_flow(net).V
    return np.concatenate([V.real, V.imag])


def _scalar_kf(zs, dts, q, s2, p0, x0, tau=None):
    """Textbook scalar Kalman filter per coordinate (random walk)."""
    x, P = x0.copy(), np.full(x0.size, p0)
    out = []
    for k, z in enumerate(zs):
        P = P + q * dts[k]
        r = s2 + (0.0 if tau is None else q * tau[k])
        K = P / (P + r)
        x = x + K * (z - x)
        P = (1 - K) * P
        out.append((x.copy(), P.copy()))
    return out


def test_decoupled_pmu_layout_is_the_scalar_kalman_filter(case14):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(1)
    q, dt, n_steps = 1e-5, 1 / 30, 40
    walk = truth + np.cumsum(np.sqrt(q * dt) * rng.standard_normal((n_steps, truth.size)), 0)
    zs = walk + SIGMA * rng.standard_normal(walk.shape)
    tr = Tracker(net, lay, process_noise=q, p0=1e-2, x0=net.flat_state())
    ref = _scalar_kf(zs, np.r_[0.0, np.full(n_steps - 1, dt)], q, SIGMA**2, 1e-2,
                     net.flat_state())
    for k in range(n_steps):
        out = tr.step(k * dt, zs[k])
        np.testing.assert_allclose(out.state, ref[k][0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.covariance_diag, ref[k][1], rtol=1e-9)


def test_aged_value_variance_grows_with_process_noise(case14):
    """A value taken tau s ago: variance sigma^2 + q tau ||J_i||^2 (||J_i|| = 1 for v_re)."""
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    q, tau = 1e-4, 1.5
    rng = np.random.default_rng(2)
    zs = truth + SIGMA * rng.standard_normal((3, truth.size))
    tr = Tracker(net, lay, process_noise=q, p0=1e-2)
    taken = np.array([0.0, 0.5, 1.0])[:, None] - np.full((3, truth.size), tau)
    taken[:, 1:] += tau  # only row 0 is aged
    taus = np.array([[tau] + [0.0] * (truth.size - 1)] * 3)
    ref = _scalar_kf(zs, [0.0, 0.5, 0.5], q, SIGMA**2, 1e-2, net.flat_state(), tau=taus)
    for k in range(3):
        out = tr.step(0.5 * k, zs[k], taken_at=taken[k])
        np.testing.assert_allclose(out.state, ref[k][0], rtol=0, atol=1e-12)


def test_first_step_with_a_vague_prior_is_the_snapshot_wls(case14):
    """p0 huge: the update is the WLS estimate of po.estimate (another solver)."""
    net = case14
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, po.Plan(scada=True, pmu=(2, 6, 9)),
                       sigma={"default": 0.01, "v_re": SIGMA, "v_im": SIGMA,
                                              "i_re": SIGMA, "i_im": SIGMA}, rng=np.random.default_rng(3))
    ref = po.estimate(net, ms)
    tr = Tracker(net, ms, process_noise=1e-6, p0=1e6)
    out = tr.step(0.0, ms.value)
    x_ref = np.concatenate([ref.V.real, ref.V.imag])
    np.testing.assert_allclose(out.state, x_ref, atol=1e-6)


def test_nees_and_innovations_are_chi_square_and_normal(case14):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(4)
    q, dt = 1e-5, 1 / 30
    tr = Tracker(net, lay, process_noise=q, p0=1e-4, x0=truth)
    x, nees, nins = truth.copy(), [], []
    for k in range(300):
        x = x + np.sqrt(q * dt) * rng.standard_normal(x.size) * (k > 0)
        out = tr.step(k * dt, x + SIGMA * rng.standard_normal(x.size), truth=x)
        nees.append(out.nees)
        nins.append(out.normalized_innovation)
    n = truth.size
    lo, hi = stats.chi2.ppf([0.025, 0.975], n)
    inside = np.mean((np.array(nees) > lo) & (np.array(nees) < hi))
    assert inside > 0.9
    assert stats.kstest(np.concatenate(nins[1:]), "norm").pvalue > 1e-3


def test_gross_pmu_error_flagged_and_sudden_change_is_not(case14):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(5)
    dt = 1 / 30
    tr = Tracker(net, lay, process_noise=1e-6, p0=1e-4, x0=truth)
    for k in range(30):
        out = tr.step(k * dt, truth + SIGMA * rng.standard_normal(truth.size))
    z = truth + SIGMA * rng.standard_normal(truth.size)
    z[7] += 20 * SIGMA
    out = tr.step(30 * dt, z)
    assert out.flagged[7] and out.flagged.sum() == 1 and not out.sudden_change
    assert abs(out.state[7] - truth[7]) < 5 * SIGMA   # left out, not pulled by 20 sigma
    # every channel jumps by 10 sigma at once: a change of state, not bad data
    jump = truth + 10 * SIGMA
    out = tr.step(31 * dt, jump + SIGMA * rng.standard_normal(truth.size))
    assert out.sudden_change and not out.flagged.any()
    assert out.process_noise > 1e-6


def test_holt_follows_a_ramp_without_the_random_walk_lag(case14):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(6)
    dt, rate = 1 / 30, 0.01  # p.u. per second on every coordinate
    errs = {}
    for tr_name in ("random-walk", "holt"):
        tr = Tracker(net, lay, transition=tr_name, process_noise=1e-7, p0=1e-4, x0=truth,
                     beta=0.2)
        r = np.random.default_rng(7)
        for k in range(240):
            x = truth + rate * k * dt
            out = tr.step(k * dt, x + SIGMA * r.standard_normal(x.size))
        errs[tr_name] = np.sqrt(np.mean((out.state - x) ** 2))
    # the random walk lags the ramp (its sudden-change rule only limits the lag)
    assert errs["random-walk"] > SIGMA, errs
    assert errs["holt"] < 0.25 * errs["random-walk"], errs
    del rng


@pytest.mark.parametrize("kw, exc", [
    (dict(transition="kalman"), ModelError),
    (dict(process_noise=-1.0), ModelError),
    (dict(threshold=0.0), ModelError),
    (dict(beta=1.5), ModelError),
    (dict(max_iter=0), ModelError),
    (dict(alarm_inflation=0.5), ModelError),
    (dict(x0=np.zeros(3)), ModelError),
])
def test_bad_options_raise_project_errors(case14, kw, exc):
    with pytest.raises(exc, match="Tracker"):
        Tracker(case14, _voltage_layout(case14), **kw)


def test_bad_inputs_raise_project_errors(case14):
    net = case14
    with pytest.raises(ModelError, match="Network"):
        Tracker("case14", _voltage_layout(net))
    scada = po.synthesize(net, po.solve_power_flow(net).V, "scada")
    with pytest.raises(MeasurementError, match="no PMU phasor"):
        Tracker(net, scada)
    tr = Tracker(net, _voltage_layout(net), process_noise=1e-6)
    z = _truth(net)
    with pytest.raises(MeasurementError, match="entries"):
        tr.step(0.0, z[:-1])
    with pytest.raises(MeasurementError, match="PMU phasor value"):
        tr.step(0.0, np.full(z.size, np.nan))
    tr.step(0.0, z)
    with pytest.raises(ModelError, match="increase"):
        tr.step(0.0, z)
    with pytest.raises(MeasurementError, match="taken_at"):
        tr.step(1.0, z, taken_at=2.0)
