"""pmuse_opt.tracking.Tracker against closed-form Kalman filters, the snapshot WLS and the
power flow.

With PMU voltage phasors at every bus and the random walk of the voltages
(``space="voltage"``), the update decouples into one scalar Kalman filter per coordinate:
the tracker must reproduce the textbook recursion (an independent reference written here).
The injection-space transition is checked against the power flow (a load change moves the
voltages as ``solve_power_flow`` says, to first order).
"""

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.errors import MeasurementError, ModelError
from pmuse_opt.measurements import MeasurementSet, measurement_values
from pmuse_opt.tracking import CONSISTENCY_OPTIONS, P0_SLOPE, Tracker, spec_rows

SIGMA = 0.002


def _voltage_layout(net, sigma=SIGMA):
    recs = [{"kind": k, "bus": int(b), "value": 0.0, "sigma": sigma}
            for k in ("v_re", "v_im") for b in net.bus_ids]
    return MeasurementSet.from_records(recs)


@pytest.fixture(params=["dense", "information"])
def form(request):
    """Both forms of the filter: the dense covariance and the information form on the
    chordal pattern (exact here: these layouts' information stays on the pattern, or the
    tests' tolerances are the statistics' own)."""
    return request.param


@pytest.fixture(scope="module")
def case14():
    return po.load_case("case14")


def _truth(net):
    V = po.solve_power_flow(net).V
    return np.concatenate([V.real, V.imag])


def _scada_and_pmus(net, buses):
    """The power flow's state and voltages, a layout of full SCADA (sigma 0.01) plus PMU
    voltages at ``buses``, and the number of SCADA rows."""
    truth = _truth(net)
    V = truth[:net.n_bus] + 1j * truth[net.n_bus:]
    scada = po.synthesize(net, V, "scada", sigma=0.01, rng=0)
    pmu = MeasurementSet.from_records([{"kind": k, "bus": b, "value": 0.0, "sigma": SIGMA}
                                       for k in ("v_re", "v_im") for b in buses])
    return truth, V, MeasurementSet.concat([scada, pmu]), len(scada)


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


def _trend_kf(zs, dts, q, qv, s2, p0, pv0, x0):
    """Textbook two-state (level, slope) Kalman filter per coordinate, the level measured."""
    x, v = x0.copy(), np.zeros(x0.size)
    P11, P12, P22 = np.full(x0.size, p0), np.zeros(x0.size), np.full(x0.size, pv0)
    out = []
    for z, dt in zip(zs, dts):
        x = x + v * dt
        P11, P12, P22 = P11 + 2 * dt * P12 + dt ** 2 * P22 + q * dt, P12 + dt * P22, \
            P22 + qv * dt
        S = P11 + s2
        K1, K2 = P11 / S, P12 / S
        r = z - x
        x, v = x + K1 * r, v + K2 * r
        P11, P12, P22 = (1 - K1) * P11, (1 - K1) * P12, P22 - K2 * P12
        out.append((x.copy(), P11.copy()))
    return out


@pytest.mark.parametrize("horizon", [None, 2.0])
def test_trend_on_a_decoupled_layout_is_the_two_state_kalman_filter(case14, horizon):
    """transition="trend" with every coordinate measured is the textbook local-linear-trend
    filter of each coordinate (level and slope, fixed noise); with ``slope_horizon`` tau the
    slopes start at the variance q / tau (module docstring), else at P0_SLOPE."""
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(2)
    q, qv, dt, n_steps = 1e-6, 1e-4, 1 / 30, 60
    x = truth + np.cumsum(np.cumsum(np.sqrt(qv * dt) * rng.standard_normal(
        (n_steps, truth.size)), 0) * dt, 0)
    zs = x + SIGMA * rng.standard_normal(x.shape)
    tr = Tracker(net, lay, transition="trend", process_noise=q, slope_noise=qv, p0=1e-2,
                 x0=net.flat_state(), space="voltage", form="dense", slope_horizon=horizon)
    ref = _trend_kf(zs, np.r_[0.0, np.full(n_steps - 1, dt)], q, qv, SIGMA ** 2, 1e-2,
                    P0_SLOPE if horizon is None else q / horizon, net.flat_state())
    for k in range(n_steps):
        out = tr.step(k * dt, zs[k])
        np.testing.assert_allclose(out.state, ref[k][0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.covariance_diag, ref[k][1], rtol=1e-9)


def test_slope_horizon_sets_the_slopes_prior(case14):
    """With ``slope_horizon`` tau and the noise identified from ``q_init``, every row that is
    not held starts with slope variance q_init / tau and slope noise 3 q_init / tau^2 (the
    trend moves it over tau by q_init tau from each); the held rows have no slope."""
    net = case14
    lay = _scada_and_pmus(net, (2, 9))[2]
    q, tau = 1e-6, 2.0
    tr = Tracker(net, lay, transition="trend", q_init=q, slope_horizon=tau, form="dense")
    spec = spec_rows(net)
    held = np.isin(spec.bus, net.zero_injection_buses) | (spec.kind == "vm2")
    n = 2 * net.n_bus
    pv = np.diag(tr.Py)[n:]
    np.testing.assert_allclose(pv[~held], q / tau, rtol=1e-12)
    np.testing.assert_allclose(tr.ds[~held], 3 * q / tau ** 2, rtol=1e-12)
    assert not pv[held].any() and not tr.ds[held].any()


def test_trend_ages_a_value_along_its_slope(case14):
    """A ramp (0.01 p.u./s on every coordinate) measured by PMU values taken tau = 0.5 s
    before each frame: the value is of the state tau earlier, so the trend filter that
    ages it along its slope (``-tau J M v``) does not lag by ``tau * rate`` = 0.005 p.u.
    (the closed form of a filter that takes the value as the present state's).  A scan
    with an aged value, formerly refused, is taken (its Gauss-Newton on the joint (y, v),
    tests/test_tracking_trend_aging.py): exact values of the power flow aged 0.1 s with the
    slopes' prior at 0 give the truth to within the filter's own covariance."""
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(8)
    dt, rate, tau = 1 / 30, 0.01, 0.5
    tr = Tracker(net, lay, transition="trend", process_noise=1e-7, slope_noise=1e-8,
                 p0=1e-4, x0=truth - rate * tau, space="voltage", threshold=1e3,
                 form="dense")
    errs = []
    for k in range(240):
        t = k * dt
        z = truth + rate * (t - tau) + SIGMA * rng.standard_normal(truth.size)
        out = tr.step(t, z, taken_at=t - tau)
        if k >= 120:
            errs.append(np.sqrt(np.mean((out.state - truth - rate * t) ** 2)))
    assert np.mean(errs) < 0.5 * rate * tau, np.mean(errs)
    truth_s, V, lay_s, ns = _scada_and_pmus(net, (1, 4, 6, 9))
    tr = Tracker(net, lay_s, transition="trend", form="dense")
    z = measurement_values(net, V, lay_s.kind, lay_s.bus, lay_s.branch, lay_s.side)
    out = tr.step(0.0, z, taken_at=-0.1, truth=V)
    assert out.nees < stats.chi2.ppf(0.999, 2 * net.n_bus), out.nees


def _trend_prediction(x0, P0, v0, Tinv, d, ds, dt, q=0.0, c=None, fac=1.0):
    """The trend's prediction written out on ``(y, v)`` (``n + k`` coordinates, ``k`` noise
    rows): ``F P0 F^T + fac dt (diag(d, 0, d_v) + q [0; c] [0; c]^T)`` with
    ``F = [[I, dt E], [0, I]]``, and the state ``x0 + T^{-1} E v0 dt``."""
    n, k = Tinv.shape[0], d.size
    F = np.eye(n + k)
    F[np.arange(k), n + np.arange(k)] = dt
    Pp = F @ P0 @ F.T + fac * np.diag(np.concatenate([d, np.zeros(n - k), ds]) * dt)
    if c is not None:
        Pp[n:, n:] += fac * q * dt * np.outer(c, c)
    return x0 + Tinv[:, :k] @ v0 * dt, Pp


def _common_c(net):
    """The loads' common mode on the noise rows of :func:`spec_rows`, from the case's bus
    table: ``-PD`` on the ``p_inj`` rows, ``-QD`` on the ``q_inj`` rows (p.u.), 0 on the
    ``|V|^2`` rows."""
    loads = {int(b): (p, q) for b, p, q in net.ppc["bus"][:, [0, 2, 3]]}
    spec = spec_rows(net)
    return np.array([-loads[int(b)][0] if kd == "p_inj" else -loads[int(b)][1]
                     if kd == "q_inj" else 0.0 for kd, b in zip(spec.kind, spec.bus)]) \
        / net.base_mva


@pytest.mark.parametrize("common", [False, True], ids=["diagonal", "common-mode"])
@pytest.mark.parametrize("hold", [False, True])
def test_trend_steps_equal_the_joint_iterated_kalman_filter(case14, hold, common):
    """Injection space, PMU frames and SCADA scans: each step of transition="trend" (the
    scan's Gauss-Newton on the marginal of y, the slopes by conditioning) equals the
    iterated EKF written directly on the joint (y, v) in covariance form, in the step's own
    coordinates (the relinearization after a scan runs after the comparison).  With
    hold_constant the held rows' slopes and their covariance stay exactly zero (the scan's
    state then differs by the held-row projection only, which the reference lacks).  With
    ``common_mode="load"`` the slopes' noise of the reference is diag(d_v) + q_s c c^T (c
    the case's -PD, -QD in p.u., 0 on the held rows; q_s the tracker's value at the step's
    start, set to 1e-3, as large as the rows' own: c_i^2 ~ 0.1).  At steps 3 (a PMU frame)
    and 5 (a scan) the monitor alarms: every noise term of the prediction takes
    ``alarm_inflation``."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (1, 4, 6, 9))
    model = build_model(net, lay)
    h_true = model.evaluate(np.append(truth, 1.0))
    rng = np.random.default_rng(0)
    tr = Tracker(net, lay, transition="trend", process_noise=1e-5, slope_noise=1e-4,
                 x0=truth, p0=1e-4, threshold=1e3, form="dense", hold_constant=hold,
                 common_mode="load" if common else "none")
    n, k, dt = tr.n, tr.n_noise, 1 / 30
    c = np.zeros(k)
    if common:
        tr.common_noise = 1e-3
        c = _common_c(net)
    for j in range(12):
        z = h_true + lay.sigma * rng.standard_normal(len(lay))
        scan = j % 6 == 5
        if not scan:
            z[:ns] = np.nan
        x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
        d, ds, dtj = tr.d.copy(), tr.ds.copy(), (0.0 if j == 0 else dt)
        q = tr.common_noise
        relinearize = tr._linearize
        tr._linearize = lambda x: None      # compare in the step's coordinates
        alarm = j in (3, 5)      # the monitor's alarm inflates every noise term by its factor
        tr.step(j * dt, z, alarm=alarm)
        tr._linearize = relinearize
        # the reference: F P F^T + Q, then Gauss-Newton in covariance form on (y, v)
        xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dtj, q, c,
                                   tr.alarm_inflation if alarm else 1.0)
        rows = np.flatnonzero(np.isfinite(z))
        R = np.diag(lay.sigma[rows] ** 2)
        zeta = np.zeros(n + k)
        for _ in range(30):
            zz = np.append(xp + Tinv @ zeta[:n], 1.0)
            H = np.hstack([np.asarray(model.jacobian(zz, dense=True))[rows] @ Tinv,
                           np.zeros((rows.size, k))])
            new = Pp @ H.T @ np.linalg.solve(H @ Pp @ H.T + R,
                                             z[rows] - model.evaluate(zz)[rows] + H @ zeta)
            done = np.max(np.abs(new - zeta)) < 1e-13
            zeta = new
            if done:
                break
        x = xp + Tinv @ zeta[:n]
        H = np.hstack([np.asarray(model.jacobian(np.append(x, 1.0), dense=True))[rows]
                       @ Tinv, np.zeros((rows.size, k))])
        K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
        P = Pp - K @ H @ Pp
        if not (hold and scan):
            np.testing.assert_allclose(tr.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(tr.v, v0 + zeta[n:], rtol=0, atol=1e-10)
        np.testing.assert_allclose(tr.Py, P, rtol=0, atol=1e-8 * np.abs(P).max())
        if hold:
            assert not tr.v[tr._held].any() and not tr.Py[n + tr._held].any()
        if scan:
            tr._linearize(tr.x)


def test_decoupled_pmu_layout_is_the_scalar_kalman_filter(case14, form):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(1)
    q, dt, n_steps = 1e-5, 1 / 30, 40
    walk = truth + np.cumsum(np.sqrt(q * dt) * rng.standard_normal((n_steps, truth.size)), 0)
    zs = walk + SIGMA * rng.standard_normal(walk.shape)
    tr = Tracker(net, lay, process_noise=q, p0=1e-2, x0=net.flat_state(), space="voltage",
                 form=form)
    ref = _scalar_kf(zs, np.r_[0.0, np.full(n_steps - 1, dt)], q, SIGMA**2, 1e-2,
                     net.flat_state())
    for k in range(n_steps):
        out = tr.step(k * dt, zs[k])
        np.testing.assert_allclose(out.state, ref[k][0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(out.covariance_diag, ref[k][1], rtol=1e-9)


def test_aged_value_variance_grows_with_process_noise(case14, form):
    """A value taken tau s ago: variance sigma^2 + q tau ||J_i||^2 (||J_i|| = 1 for v_re)."""
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    q, tau = 1e-4, 1.5
    rng = np.random.default_rng(2)
    zs = truth + SIGMA * rng.standard_normal((3, truth.size))
    tr = Tracker(net, lay, process_noise=q, p0=1e-2, space="voltage", form=form)
    taken = np.array([0.0, 0.5, 1.0])[:, None] - np.full((3, truth.size), tau)
    taken[:, 1:] += tau  # only row 0 is aged
    taus = np.array([[tau] + [0.0] * (truth.size - 1)] * 3)
    ref = _scalar_kf(zs, [0.0, 0.5, 0.5], q, SIGMA**2, 1e-2, net.flat_state(), tau=taus)
    for k in range(3):
        out = tr.step(0.5 * k, zs[k], taken_at=taken[k])
        np.testing.assert_allclose(out.state, ref[k][0], rtol=0, atol=1e-12)


def test_first_step_with_a_vague_prior_is_the_snapshot_wls(case14, form):
    """p0 huge: the update is the WLS estimate of po.estimate (another solver)."""
    net = case14
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, po.Plan(scada=True, pmu=(2, 6, 9)),
                       sigma={"default": 0.01, "v_re": SIGMA, "v_im": SIGMA,
                              "i_re": SIGMA, "i_im": SIGMA}, rng=np.random.default_rng(3))
    ref = po.estimate(net, ms)
    tr = Tracker(net, ms, process_noise=1e-6, p0=1e6, form=form)
    out = tr.step(0.0, ms.value)
    x_ref = np.concatenate([ref.V.real, ref.V.imag])
    np.testing.assert_allclose(out.state, x_ref, atol=1e-6)


def test_nees_and_innovations_are_chi_square_and_normal(case14, form):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(4)
    q, dt = 1e-5, 1 / 30
    tr = Tracker(net, lay, process_noise=q, p0=1e-4, x0=truth, space="voltage", form=form)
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


def test_gross_pmu_error_flagged_and_sudden_change_is_not(case14, form):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(5)
    dt = 1 / 30
    tr = Tracker(net, lay, process_noise=1e-6, p0=1e-4, x0=truth, space="voltage", form=form)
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


def test_holt_follows_a_ramp_without_the_random_walk_lag(case14, form):
    net = case14
    lay = _voltage_layout(net)
    truth = _truth(net)
    rng = np.random.default_rng(6)
    dt, rate = 1 / 30, 0.01  # p.u. per second on every coordinate
    errs = {}
    for tr_name in ("random-walk", "holt") + (("trend",) if form == "dense" else ()):
        extra = {"slope_noise": 1e-8} if tr_name == "trend" else {}
        tr = Tracker(net, lay, transition=tr_name, process_noise=1e-7, p0=1e-4, x0=truth,
                     beta=0.2, space="voltage", threshold=1e3, form=form, **extra)
        r = np.random.default_rng(7)    # the transitions only: threshold 1e3
        for k in range(240):
            x = truth + rate * k * dt
            out = tr.step(k * dt, x + SIGMA * r.standard_normal(x.size))
        errs[tr_name] = np.sqrt(np.mean((out.state - x) ** 2))
    # the random walk lags the ramp (no bad-data / sudden-change rule here to limit it)
    assert errs["random-walk"] > SIGMA, errs
    assert errs["holt"] < 0.25 * errs["random-walk"], errs
    if form == "dense":   # a ramp is the local linear trend's own model: no lag either
        assert errs["trend"] < 0.25 * errs["random-walk"], errs
    del rng


@pytest.mark.parametrize("kw, exc", [
    (dict(transition="kalman"), ModelError),
    (dict(process_noise=-1.0), ModelError),
    (dict(threshold=0.0), ModelError),
    (dict(beta=1.5), ModelError),
    (dict(max_iter=0), ModelError),
    (dict(alarm_inflation=0.5), ModelError),
    (dict(x0=np.zeros(3)), ModelError),
    (dict(space="angles"), ModelError),
    (dict(process_noise=np.ones(5)), ModelError),
    (dict(process_noise=[1e-4] * 26 + [np.nan]), ModelError),
    (dict(process_noise="1e-4"), ModelError),
    (dict(innovation_rate=2.0), ModelError),
    (dict(hold_constant="yes"), ModelError),
    (dict(settle=-1), ModelError),
    (dict(form="sparse"), ModelError),
    (dict(held_ratio=1.0), ModelError),
    (dict(held_ratio=-1e-6), ModelError),
    (dict(held_ratio="1e-6"), ModelError),
    (dict(project_held="yes"), ModelError),
    (dict(relinearize_settle=1), ModelError),
    (dict(relinearize_settle=True, form="information"), ModelError),
    (dict(relinearize_settle=True, space="voltage"), ModelError),
    (dict(slope_noise=1e-6), ModelError),                      # without transition="trend"
    (dict(transition="trend", slope_noise=-1.0), ModelError),
    (dict(transition="trend", slope_noise=np.ones(3)), ModelError),
    (dict(transition="trend", form="information"), ModelError),
    (dict(slope_horizon=2.0), ModelError),                     # without transition="trend"
    (dict(transition="trend", slope_horizon=0.0), ModelError),
    (dict(transition="trend", slope_horizon=-2.0), ModelError),
    (dict(transition="trend", slope_horizon="2"), ModelError),
    (dict(transition="trend", slope_horizon=np.inf), ModelError),
])
def test_bad_options_raise_project_errors(case14, kw, exc):
    with pytest.raises(exc, match="Tracker"):
        Tracker(case14, _voltage_layout(case14), **kw)


def test_scalar_zero_process_noise_is_an_array_of_zeros(case14, form):
    """One number for every row, 0 included, as the docstring says of an array."""
    net = case14
    lay = _voltage_layout(net)
    z = _truth(net)
    a = Tracker(net, lay, process_noise=0.0, p0=1e-2, space="voltage", form=form)
    b = Tracker(net, lay, process_noise=np.zeros(2 * net.n_bus), p0=1e-2, space="voltage",
                form=form)
    for k in range(3):
        sa, sb = a.step(k / 30, z), b.step(k / 30, z)
        np.testing.assert_array_equal(sa.V, sb.V)
        np.testing.assert_array_equal(sa.covariance_diag, sb.covariance_diag)
    for bad in (np.nan, np.inf, -1e-300):
        with pytest.raises(ModelError, match="process_noise.*non-negative"):
            Tracker(net, lay, process_noise=bad, space="voltage")


@pytest.mark.parametrize("value, shown", [(-1e-6, "-1e-06"), (np.nan, "nan"),
                                           (np.inf, "inf")])
def test_a_bad_process_noise_row_is_named(case14, value, shown):
    """One bad entry of a ``process_noise`` of the right length is named by its row (before,
    the message said "must have 27 ... entries; got 27")."""
    d = np.full(2 * case14.n_bus - 1, 1e-5)
    d[5] = value
    with pytest.raises(ModelError, match=rf"`process_noise` .*row 5 is {shown}"):
        Tracker(case14, _voltage_layout(case14), process_noise=d)
    with pytest.raises(ModelError, match=r"`process_noise` must have 27 .*got 28"):
        Tracker(case14, _voltage_layout(case14), process_noise=np.full(28, 1e-5))


def test_an_estimator_with_a_layout_is_refused_by_name(case14):
    lay = _voltage_layout(case14)
    est = po.Estimator(case14, lay)
    with pytest.raises(ModelError, match="Estimator carries its network and layout; pass "
                                         "it alone"):
        Tracker(est, lay)
    assert Tracker(est).layout is est.layout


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
    with pytest.raises(MeasurementError, match="PMU phasor value.*next PMU frame, aged by "
                                               "`taken_at`"):
        tr.step(0.0, np.full(z.size, np.nan))
    tr.step(0.0, z)
    with pytest.raises(ModelError, match="increase.*goes in the frame's `values`, one step"):
        tr.step(0.0, z)
    with pytest.raises(ModelError, match="`truth` must be finite"):
        tr.step(1.0, z, truth=np.full(net.n_bus, np.nan + 0j))
    pairs = po.read_measurements(pd.DataFrame([dict(kind="v_phasor", bus=2, value=1.0, angle=-5.0,
                                                    sigma=0.002, sigma_angle=0.01)]), net)
    with pytest.raises(MeasurementError, match="correlated=False"):
        Tracker(net, pairs)
    with pytest.raises(MeasurementError, match="taken_at"):
        tr.step(1.0, z, taken_at=2.0)


@pytest.mark.parametrize("args, kw, exc, match", [
    ((10 ** 400,), {}, ModelError, "`t` must be a finite number"),       # beyond float
    ((np.float64(np.nan),), {}, ModelError, "`t` must be a finite number"),
    ((1.0, "complex"), {}, MeasurementError, r"`values` must be real numbers.*complex"),
    ((1.0, "text"), {}, MeasurementError, r"`values` must be real numbers.*text"),
    ((1.0, "huge"), {}, MeasurementError, r"`values` must be real numbers.*beyond"),
    ((1.0,), dict(taken_at=10 ** 400), MeasurementError, "`taken_at` must be real time"),
    ((1.0,), dict(taken_at=[0.5, 0.5]), MeasurementError, "`taken_at` must be one time"),
    # a mask of the aged rows is no time stamp (before, True was read as t = 1 s)
    ((1.0,), dict(taken_at=True), MeasurementError, "`taken_at` must be real time.*True"),
    ((1.0,), dict(taken_at=np.ones(28, dtype=bool)), MeasurementError,
     "`taken_at` must be real time.*True"),
    ((1.0,), dict(taken_at=pd.Series(np.ones(28, dtype=bool))), MeasurementError,
     "`taken_at` must be real time.*True"),
    ((1.0,), dict(truth=[10 ** 400] * 3), ModelError, "`truth` must be numbers"),
    ((1.0,), dict(truth=["1"] * 28), ModelError, "`truth` must be numbers"),
])
def test_bad_step_inputs_raise_project_errors(case14, args, kw, exc, match):
    """Values that do not convert to real floats are refused by name (before, an int beyond
    the float range escaped as OverflowError/TypeError and complex values lost their
    imaginary part silently)."""
    tr = Tracker(case14, _voltage_layout(case14), process_noise=1e-6)
    z = _truth(case14)
    tr.step(0.0, z)
    values = {"complex": z + 1j, "text": z.astype(str), "huge": [10 ** 400] + list(z[1:])}
    t, v = (args + (z,))[:2]
    with pytest.raises(exc, match=match):
        tr.step(t, values.get(v, v) if isinstance(v, str) else v, **kw)


def _load_walk(net, lay, q, dt, n_steps, rng):
    """Loads doing a random walk of ``q`` p.u.^2/s per row (``P`` at every bus but the slack,
    ``Q`` at the PQ buses; a power flow per step of ``dt`` s): yields the truth ``V`` and
    noisy values of ``lay`` per step, the SCADA rows NaN but at every 10th step."""
    bus, base = net.ppc["bus"], net.ppc["baseMVA"]
    is_pq = bus[:, 1] == 1
    non_slack = np.array([int(b) != net.slack_bus for b in net.bus_ids])
    sd = np.sqrt(q * dt) * base              # MW per step
    loads, V = bus[:, [2, 3]].copy(), po.solve_power_flow(net).V
    for k in range(n_steps):
        if k:
            loads[:, 0] += sd * rng.standard_normal(net.n_bus) * non_slack
            loads[:, 1] += sd * rng.standard_normal(net.n_bus) * is_pq
            V = po.solve_power_flow(net, loads=loads).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
            + lay.sigma * rng.standard_normal(len(lay))
        if k % 10:
            z[lay.source != "pmu"] = np.nan
        yield V, z


def _spec_change(net, dPd, dQd):
    """Change of the power-flow specification rows (spec_rows order) for load changes in
    MW / MVAr: -dPd at every non-slack bus, -dQd at PQ buses, nothing at |V| rows."""
    from pmuse_opt.tracking import spec_rows
    spec = spec_rows(net)
    base = net.ppc["baseMVA"]
    pos = np.array([net.bus_index[int(b)] for b in spec.bus])
    return np.where(spec.kind == "p_inj", -dPd[pos] / base,
                    np.where(spec.kind == "q_inj", -dQd[pos] / base, 0.0))


def test_injection_transition_follows_the_power_flow(case14):
    """x_1 - x_0 = M ds to first order, with x_1 the power flow of the changed loads."""
    net = case14
    bus = net.ppc["bus"]
    loads = bus[:, [2, 3]].copy()
    V0 = po.solve_power_flow(net).V
    x0 = np.concatenate([V0.real, V0.imag])
    rng = np.random.default_rng(8)
    dl = 0.2 * rng.standard_normal(loads.shape)   # MW / MVAr at every bus
    V1 = po.solve_power_flow(net, loads=loads + dl).V
    dx = np.concatenate([V1.real, V1.imag]) - x0
    tr = Tracker(net, _voltage_layout(net), x0=x0, process_noise=1e-4)
    ds = _spec_change(net, dl[:, 0], dl[:, 1])
    pred = tr.Tinv[:, :-1] @ ds
    assert np.max(np.abs(dx)) > 1e-4          # a change the test can see
    np.testing.assert_allclose(pred, dx, rtol=0, atol=2e-2 * np.max(np.abs(dx)))


def test_injection_random_walk_with_the_true_noise_is_consistent(case14, form):
    """Loads doing the random walk the filter assumes (power flow per step): NEES inside
    its 95 % chi-square band and standard-normal PMU innovations; the scans between PMU
    frames are fused, not re-anchored (the error falls below the snapshot CRLB)."""
    net = case14
    from pmuse_opt.tracking import spec_rows
    spec = spec_rows(net)
    q, dt, n_steps = 1e-5, 0.1, 120         # p.u.^2 / s per load row
    d = np.where(spec.kind == "vm2", 0.0, q)
    rng = np.random.default_rng(9)
    V = po.solve_power_flow(net).V
    plan = po.Plan(scada=True, pmu=(2, 9))
    sig = {"default": 0.01, "v_re": SIGMA, "v_im": SIGMA, "i_re": SIGMA, "i_im": SIGMA}
    lay = po.synthesize(net, V, plan, sigma=sig, rng=np.random.default_rng(0))
    p0 = 1e-5   # the initial state drawn from the initial prior: consistent from step 0
    x0 = np.concatenate([V.real, V.imag]) + np.sqrt(p0) * rng.standard_normal(2 * net.n_bus)
    tr = Tracker(net, lay, process_noise=d, x0=x0, p0=p0, form=form)
    nees, nins, errs = [], [], []
    for k, (V, z) in enumerate(_load_walk(net, lay, q, dt, n_steps, rng)):
        out = tr.step(k * dt, z, truth=V)
        nees.append(out.nees)
        nins.append(out.normalized_innovation[lay.source == "pmu"])
        errs.append(np.concatenate([out.V.real - V.real, out.V.imag - V.imag]))
    lo, hi = stats.chi2.ppf([0.025, 0.975], 2 * net.n_bus)
    nees = np.array(nees)
    assert np.mean((nees > lo) & (nees < hi)) > 0.9
    assert stats.kstest(np.concatenate(nins[1:]), "norm").pvalue > 1e-3
    # information carried over time: below the snapshot bound of one scan + PMU frame
    bound = np.sum(po.crlb(net, lay, V).covariance.diagonal())
    assert np.mean(np.sum(np.array(errs[40:]) ** 2, 1)) < bound


def test_network_beyond_the_dense_limit_is_refused(case14, monkeypatch):
    """form='dense' beyond DENSE_MAX_N is refused; 'auto' takes the information form beyond
    AUTO_DENSE_MAX_N (and DENSE_MAX_N)."""
    import pmuse_opt.tracking as tracking
    monkeypatch.setattr(tracking, "DENSE_MAX_N", 20)
    with pytest.raises(ModelError, match="dense covariance"):
        Tracker(case14, _voltage_layout(case14), form="dense")
    tr = Tracker(case14, _voltage_layout(case14))
    assert tr.form == "information" and tr.Py is None
    monkeypatch.setattr(tracking, "DENSE_MAX_N", 1200)
    assert Tracker(case14, _voltage_layout(case14)).form == "dense"       # 28 <= 200
    net118 = po.load_case("case118")
    assert Tracker(net118, _voltage_layout(net118)).form == "information"  # 236 > 200
    with pytest.raises(ModelError, match="chordal pattern"):
        tr.covariance


def test_aged_injection_in_injection_space_has_variance_sigma2_plus_tau_d(case14, form):
    """An injection row is a coordinate of the transition: aged by tau, its variance is
    sigma^2 + tau d_j with d_j its own noise row (no other row contributes)."""
    from pmuse_opt.tracking import spec_rows
    net = case14
    V = po.solve_power_flow(net).V
    spec = spec_rows(net)
    j = int(np.flatnonzero((spec.kind == "p_inj") & (spec.bus == 9))[0])
    d = np.linspace(1e-5, 3e-5, len(spec))
    tau, sig = 1.5, 0.01

    def layout(s):
        recs = [{"kind": "p_inj", "bus": 9, "value": 0.0, "sigma": s}]
        recs += [{"kind": k, "bus": int(b), "value": 0.0, "sigma": SIGMA}
                 for k in ("v_re", "v_im") for b in (1, 4, 9)]
        return MeasurementSet.from_records(recs)

    ref_lay = po.synthesize(net, V, "scada")  # only for the p_inj value at the truth
    p9 = float(ref_lay.value[(ref_lay.kind == "p_inj") & (ref_lay.bus == 9)][0])
    rng = np.random.default_rng(10)
    x0 = np.concatenate([V.real, V.imag])
    a = Tracker(net, layout(sig), process_noise=d, x0=x0, p0=1e-4, form=form)
    b = Tracker(net, layout(np.sqrt(sig**2 + tau * d[j])), process_noise=d, x0=x0, p0=1e-4,
                form=form)
    for k in range(3):
        z = np.concatenate([[p9 + sig * rng.standard_normal()],
                            [v + SIGMA * rng.standard_normal() for v in
                             np.concatenate([V.real[[0, 3, 8]], V.imag[[0, 3, 8]]])]])
        t = 0.5 * k
        ta = np.full(z.size, t)
        ta[0] = t - tau
        sa = a.step(t, z, taken_at=ta)
        sb = b.step(t, z)
        np.testing.assert_allclose(sa.state, sb.state, rtol=0, atol=1e-12)


def test_tracker_built_on_an_estimator_plan(case14):
    """Tracker(estimator) takes the plan's network, layout and model (not built again)."""
    net = case14
    lay = _voltage_layout(net)
    z = _truth(net) + SIGMA * np.random.default_rng(11).standard_normal(2 * net.n_bus)
    est = po.Estimator(net, lay)
    ta = Tracker(est, process_noise=1e-5)
    assert ta.model is est.model
    a = ta.step(0.0, z)
    b = Tracker(net, lay, process_noise=1e-5).step(0.0, z)
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-12)


def _step_both_forms(tr, t, z, truth):
    """One step of the dense and the information form (``tr``: a dict of both) with the
    same values: their states agree to 1e-9 and their variances to 1e-6 (relative)."""
    out = {f: tr[f].step(t, z, truth=truth) for f in tr}
    np.testing.assert_allclose(out["information"].state, out["dense"].state, atol=1e-9)
    np.testing.assert_allclose(out["information"].covariance_diag,
                               out["dense"].covariance_diag, rtol=1e-6)
    return out


def test_information_form_equals_the_dense_form_without_process_noise(case14):
    """With (almost) no process noise the posterior information stays on the chordal
    pattern (it is a gain matrix), so the completion is exact and the information form is
    the dense filter: same states and variances over SCADA scans and PMU frames (the dense
    form without its held-row projection, which the information form does not make)."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    rng = np.random.default_rng(2)
    tr = {f: Tracker(net, lay, process_noise=1e-12, form=f, project_held=f == "information")
          for f in ("dense", "information")}
    for k in range(12):
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
            + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 5:
            z[:ns] = np.nan
        out = _step_both_forms(tr, k / 30, z, truth)
        assert out["information"].nees == pytest.approx(out["dense"].nees, rel=1e-5)


@pytest.mark.parametrize("form", ["dense", "information"])
def test_holt_trend_stays_bounded_with_sparse_scans(case14, form):
    """Holt's trend learns from the PMU frames only: a SCADA scan corrects directions the
    PMUs do not see after 2 s of drift, and that correction divided by one frame's dt made
    the trend grow five-fold per scan (the paper's scenario diverged after 12 scans).  A
    constant truth, PMUs at two buses, SCADA every 60 frames: the trend and the error stay
    at the noise level."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(5)
    tr = Tracker(net, lay, transition="holt", form=form)
    errs = []
    for k in range(600):
        z = exact + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 60:
            z[:ns] = np.nan
        out = tr.step(k / 30, z)
        errs.append(np.max(np.abs(out.state - truth)))
    assert np.max(np.abs(tr.trend)) < 0.05            # p.u. per second
    assert np.max(errs[300:]) < 0.05


def test_a_flagged_value_is_left_out_exactly(case14, form):
    """A 20-sigma PMU value is flagged and the step is the step without it (the information
    form removes the row by a rank-one downdate of its posterior): same state, variances and
    next step as a tracker that never received the value."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(8)
    a, b = (Tracker(net, lay, process_noise=1e-6, form=form) for _ in range(2))
    for k in range(40):
        z = exact + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 30:
            z[:ns] = np.nan
        za, zb = z.copy(), z.copy()
        if k in (20, 21):
            za[ns + 4] += 20 * SIGMA
            zb[ns + 4] = np.nan
        sa, sb = a.step(k / 30, za), b.step(k / 30, zb)
        assert sa.flagged[ns + 4] == (k in (20, 21)) and sa.flagged.sum() == (k in (20, 21))
        np.testing.assert_allclose(sa.state, sb.state, rtol=0, atol=1e-10)
        np.testing.assert_allclose(sa.covariance_diag, sb.covariance_diag, rtol=1e-8)


def _scada_pmu_2_9(net):
    """Full SCADA (sigma 0.01) plus PMUs at buses 2 and 9 (sigma ``SIGMA``), laid out at the
    power flow of ``net``."""
    V = po.solve_power_flow(net).V
    sig = {"default": 0.01, "v_re": SIGMA, "v_im": SIGMA, "i_re": SIGMA, "i_im": SIGMA}
    return po.synthesize(net, V, po.Plan(scada=True, pmu=(2, 9)), sigma=sig,
                         rng=np.random.default_rng(0))


def _load_step_run(net, lay, bus, n, rng, bad=None, form="dense", step_mw=20.0, each=None,
                   **options):
    """A fresh tracker (``options`` its keywords) over ``n`` frames of the power flow's
    truth with a ``step_mw`` MW step of the load at ``bus`` at frame 40 (SCADA every 30
    frames; ``bad``: a layout row that gets 20 sigma in that frame; ``each(k, tracker,
    step)`` called after every frame, the truth passed for NEES).  Returns the tracker,
    the last step and the truth."""
    loads = net.ppc["bus"][:, [2, 3]].copy()
    tr = Tracker(net, lay, form=form, **options)
    for k in range(n):
        if k == 40:
            loads[list(net.bus_ids).index(bus), 0] += step_mw
        V = po.solve_power_flow(net, loads=loads).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
            + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 30:
            z[lay.source != "pmu"] = np.nan
        if k == 40 and bad is not None:
            z[bad] += 20 * SIGMA
        out = tr.step(k / 30, z, truth=V)
        assert out.sudden_change == (k == 40)
        if each is not None:
            each(k, tr, out)
    return tr, out, V


def _ramp(net, lay, **options):
    """Every load ramped 30 % up and back over 5 s (a power flow per frame, exact PMU
    values at buses 2 and 9, one SCADA scan at the start) through a dense tracker with
    ``options``: the tracker, its last step and the truth."""
    loads = net.ppc["bus"][:, [2, 3]].copy()
    tr = Tracker(net, lay, form="dense", **options)
    for k in range(151):
        V = po.solve_power_flow(net, loads=loads * (1 + 0.3 * np.sin(np.pi * k / 150) ** 2)).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        if k:
            z[lay.source != "pmu"] = np.nan
        out = tr.step(k / 30, z, truth=V)
    return tr, out, V


def test_held_set_points_stay_where_the_power_flow_holds_them(case14):
    """The update is linear in y = T x, so at every step the PV buses' |V|^2 of the estimate
    moves by the second-order term |dV_b|^2 although the filter believes it held.  Loads
    ramped 30 % up and back (a power flow per step, exact PMU values at buses 2 and 9, one
    SCADA scan at the start): with the held-row projection the set points the power flow
    holds are within 4 standard deviations of the filter's own at the end (without it one
    was 11.6 of them away and NEES was 1 677 with 28 dof)."""
    net = case14
    from pmuse_opt.tracking import spec_rows
    spec = spec_rows(net)
    pv = np.array([list(net.bus_ids).index(b) for b in spec.bus[spec.kind == "vm2"]])
    N = net.n_bus
    tr, out, V = _ramp(net, _scada_pmu_2_9(net))
    x, P = out.state, tr.covariance
    G = np.zeros((pv.size, 2 * N))       # d|V_b|^2 / dx
    G[np.arange(pv.size), pv], G[np.arange(pv.size), N + pv] = 2 * x[pv], 2 * x[N + pv]
    zb = (x[pv] ** 2 + x[N + pv] ** 2 - np.abs(V[pv]) ** 2) / np.sqrt(
        np.einsum("ij,jk,ik->i", G, P, G))
    assert np.max(np.abs(zb)) < 4
    assert out.nees < stats.chi2.ppf(0.999, 2 * N)


@pytest.mark.parametrize("bus", [4, 10, 13, 14])
def test_a_load_step_is_placed_where_it_happened(case14, bus, form):
    """A 20 MW step of one load (the power flow's truth, PMUs at buses 2 and 9, SCADA every
    30 frames): the sudden change's process noise goes where a step of one injection row
    explains the innovations, so five frames later that injection is estimated to within
    0.02 p.u. (a tenth of the step) and inside three of the filter's own standard
    deviations.  (With the noise raised in the shape of the identified ``d`` instead, the
    previous rule, the error was 0.046, 0.166 and 0.030 p.u. at buses 10, 13 and 14 in the
    dense form, 0.052, 0.181 and 0.030 in the information form.)"""
    net = case14
    p_b = MeasurementSet.from_records([{"kind": "p_inj", "bus": bus, "value": 0.0,
                                        "sigma": 1.0}])
    model = build_model(net, p_b)
    tr, out, V = _load_step_run(net, _scada_pmu_2_9(net), bus, 46, np.random.default_rng(1),
                                form=form)
    x = np.append(out.state, 1.0)
    err = model.evaluate(x)[0] - measurement_values(net, V, p_b.kind, p_b.bus, p_b.branch,
                                                    p_b.side)[0]
    assert abs(err) < 0.02
    if form == "dense":
        g = model.jacobian(x, dense=True)[0]
        var = g @ tr.covariance @ g
    else:   # the injection's variance from the posterior covariance on F (its pairs are on F)
        j = int(np.flatnonzero((tr.spec.kind == "p_inj") & (tr.spec.bus == bus))[0])
        var = tr._tpairs.quad(tr._T.data, np.array([j]), tr._zd, tr._zl)[0]
    assert abs(err) < 3 * np.sqrt(var)


@pytest.mark.parametrize("transition", ["random-walk", "trend"])
def test_relinearizing_through_the_settle_window_keeps_nees_honest(case14, transition):
    """A 60 MW load ramp at bus 4 over 9 frames (the power flow's truth, noisy PMUs at
    buses 2 and 9, SCADA every 30 frames): with ``relinearize_settle`` the filter's NEES in
    the 20 frames from the ramp's start stays under the 99.9 % chi-square quantile (28 dof)
    in every frame.  Without it the held rows' linearization error ``s_H(x) - s_H(x_lin) -
    T_H (x - x_lin)`` sits in coordinates the filter holds nearly fixed: most of those
    frames are above the band (median NEES about 400 in a run of six seeds)."""
    net = case14
    lay = _scada_pmu_2_9(net)
    loads0 = net.ppc["bus"][:, [2, 3]].copy()
    b4 = list(net.bus_ids).index(4)
    hi = stats.chi2.ppf(0.999, 2 * net.n_bus)
    for relin, expect_honest in ((True, True), (False, False)):
        rng = np.random.default_rng(3)
        tr = Tracker(net, lay, form="dense", transition=transition, relinearize_settle=relin)
        nees = []
        for k in range(60):
            loads = loads0.copy()
            loads[b4, 0] += 60.0 * min(1.0, max(0.0, (k - 39) / 9))
            V = po.solve_power_flow(net, loads=loads).V
            z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
                + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
            if k % 30:
                z[lay.source != "pmu"] = np.nan
            out = tr.step(k / 30, z, truth=V)
            if k >= 40:
                nees.append(out.nees)
        if expect_honest:
            assert max(nees) < hi
        else:   # the same run without it: the test would fail
            assert np.median(nees) > hi


def test_the_innovation_screen_is_numpy_count_and_argmax():
    """The step's innovation tests (one compiled pass) against the numpy expressions they
    stand for: ``count_nonzero(pmu & (|nu| > thr sqrt(S)))`` and, with its value,
    ``argmax(where(pmu, |r|, 0))`` (the first of equal values, a NaN the largest), over
    random rows with ties, NaN residuals on PMU rows and frames with no PMU row; -1 and 0
    without rows."""
    from pmuse_opt.tracking import _screen
    rng = np.random.default_rng(11)
    thr = 4.5
    for trial in range(60):
        m = int(rng.integers(1, 12))
        nu = rng.normal(0.0, 5.0, m)
        sqS = rng.uniform(0.5, 2.0, m)
        r = np.round(rng.normal(0.0, 5.0, m))       # rounded: equal values
        pmu = rng.random(m) < 0.6
        if trial % 3 == 1:                          # a NaN residual on a PMU row
            i = int(rng.integers(m))
            r[i], pmu[i] = np.nan, True
            if trial % 2 and m > 2:                 # and a second, later one
                r[m - 1], pmu[m - 1] = np.nan, True
        if trial % 10 == 5:
            pmu[:] = False
        ar = np.where(pmu, np.abs(r), 0.0)
        count, worst, best = _screen(nu, sqS, r, pmu, thr)
        assert count == np.count_nonzero(pmu & (np.abs(nu) > thr * sqS))
        assert worst == int(np.argmax(ar))
        np.testing.assert_equal(best, ar[worst])
    assert _screen(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, bool), thr) \
        == (0, -1, 0.0)


def test_the_common_slope_noise_takes_its_step_from_the_frames_signature(case14):
    """``common_mode="load"``, PMU frames before and after a scan's relinearization:
    ``q_s <- max(q_s exp(a (min(u, u_cap) - u_0)), q_floor)`` with ``u = (g^T S^{-1} nu)^2 / (g^T S^{-1} g)`` and the frame's signature
    ``g = J T^{-1} E c`` of the loads' common move (``c`` from the case's bus table), all
    written out here from the prediction on (y, v); ``a`` 0.5 so that ``u`` shows."""
    from pmuse_opt.tracking import COMMON_CAP, COMMON_FLOOR, COMMON_TARGET
    net = case14
    lay = _scada_pmu_2_9(net)
    model = build_model(net, lay)
    truth = _truth(net)
    h_true = model.evaluate(np.append(truth, 1.0))
    pmu = np.asarray(lay.source == "pmu")
    rows = np.flatnonzero(pmu)
    rng = np.random.default_rng(8)
    tr = Tracker(net, lay, form="dense", transition="trend", process_noise=1e-5,
                 slope_noise=1e-4, common_mode="load", adapt_rate=0.5, x0=truth, p0=1e-4,
                 threshold=1e3)
    dt, c, k = 1 / 30, _common_c(net), tr.n_noise
    us = []
    for j in range(8):          # scans at 0 and 4 (each followed by a relinearization)
        z = h_true + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if j % 4:
            z[~pmu] = np.nan
            tr.common_noise = 1e-2
        x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
        d, ds, q = tr.d.copy(), tr.ds.copy(), tr.common_noise
        out = tr.step(j * dt, z)
        if not j % 4:
            continue
        assert not out.sudden_change and not out.flagged.any()
        xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dt, q, c)
        zz = np.append(xp, 1.0)
        Hy = model.jacobian(zz, dense=True)[rows] @ Tinv
        H = np.hstack([Hy, np.zeros((rows.size, k))])
        S = H @ Pp @ H.T + np.diag(np.asarray(lay.sigma)[rows] ** 2)
        nu = z[rows] - model.evaluate(zz)[rows]
        g = Hy[:, :k] @ c
        u = (g @ np.linalg.solve(S, nu)) ** 2 / (g @ np.linalg.solve(S, g))
        us.append(u)
        want = max(q * np.exp(0.5 * (min(u, COMMON_CAP) - COMMON_TARGET)), COMMON_FLOOR)
        np.testing.assert_allclose(tr.common_noise, want, rtol=1e-8)
    assert max(us) > 0.1        # the frames see the common mode


def test_a_steps_state_is_its_own_copy(case14):
    """``TrackStep.state`` is the step's copy: writing into it leaves the tracker's state
    (and so its next step) alone."""
    net = case14
    lay = _scada_pmu_2_9(net)
    truth = _truth(net)
    z = build_model(net, lay).evaluate(np.append(truth, 1.0))
    for kw in (dict(transition="trend"), dict(form="information")):
        tr = Tracker(net, lay, x0=truth, **kw)
        out = tr.step(0.0, z)
        x = tr.x.copy()
        out.state[:] = 0.0
        np.testing.assert_array_equal(tr.x, x)


TWIN_FORMS = [("dense", {}), ("information", {}), ("dense", {"transition": "trend"})]


def _twin_run(net, form, options, n, seed, spoil, check):
    """Two trackers over the same noisy frames of case14's power flow (full SCADA every 30
    frames, PMUs at 2, 6, 9): ``spoil(k, za, zb, lay, ns)`` edits frame ``k`` of each (a
    spoiled value for one, its absence for the other); ``check(k, sa, sb, ns)`` judges their
    steps, whose states and variances must agree.  Returns the last steps and the truth."""
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(seed)
    a, b = (Tracker(net, lay, process_noise=1e-6, form=form, **options) for _ in range(2))
    for k in range(n):
        z = exact + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 30:
            z[:ns] = np.nan
        za, zb = z.copy(), z.copy()
        spoil(k, za, zb, lay, ns)
        sa, sb = a.step(k / 30, za), b.step(k / 30, zb)
        check(k, sa, sb, ns)
        np.testing.assert_allclose(sa.state, sb.state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sa.covariance_diag, sb.covariance_diag, rtol=1e-10)
    return sa, sb, V


@pytest.mark.parametrize("form, options", TWIN_FORMS)
def test_a_scan_that_does_not_converge_is_left_out(case14, form, options):
    """A scan in the wrong units (every power in MW given as p.u., 100 times too large):
    its Gauss-Newton cannot fit it and ran to max_iter, the state going to |V| ~ 9 and the
    filter failing a few steps later.  Now the step is retaken from the same state with its
    PMU rows only: ``converged`` False, the scan's rows flagged, and the state, variances and
    every later step those of a tracker that received that frame without its scan."""
    def spoil(k, za, zb, lay, ns):
        if k == 30:
            za[np.isin(np.asarray(lay.kind), ["p_inj", "q_inj", "p_flow", "q_flow"])] *= 100.0
            zb[:ns] = np.nan

    def check(k, sa, sb, ns):
        assert sa.converged == (k != 30) and sb.converged
        if k == 30:
            assert sa.flagged[:ns].all() and not sa.flagged[ns:].any()

    sa, _, V = _twin_run(case14, form, options, 75, 4, spoil, check)
    # and the scan after it is taken: the filter is where the truth is
    assert np.abs(sa.V - V).max() < 5e-3


def test_a_labelled_series_is_read_by_label(case14):
    # a pandas Series with the layout's labels, in another order, is the same step as the
    # array in layout order (it was read by position: a swap of two meters)
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    a, b = (Tracker(net, lay, process_noise=1e-6) for _ in range(2))
    order = np.random.default_rng(0).permutation(len(lay))
    sa = a.step(0.0, exact)
    sb = b.step(0.0, pd.Series(exact, index=list(lay.labels())).iloc[order])
    np.testing.assert_array_equal(sa.state, sb.state)
    with pytest.raises(MeasurementError, match="not a meter of the layout"):
        b.step(1 / 30, pd.Series(exact, index=[f"x{i}" for i in range(len(lay))]))


@pytest.mark.parametrize("form", ["dense", "information"])
def test_a_scan_with_a_sudden_change_keeps_the_rows_that_see_it(case14, form):
    """A load step of 5 MW at bus 14 in the frame of a scan: the PMU rows declare a sudden
    change, and the scan's rows that see the step (bus 14's injection) are evidence of it,
    not gross errors.  The dense form screened the scan before it looked at the PMU rows
    and left bus 14's injection out, flagged as bad data; the information form kept it."""
    pp = pytest.importorskip("pypower.api")
    net = case14
    V0 = po.solve_power_flow(net).V
    scada = po.synthesize(net, V0, "scada", sigma=0.01, rng=0)
    pmu = MeasurementSet.from_records([{"kind": k, "bus": b, "value": 0.0, "sigma": 1e-3}
                                       for k in ("v_re", "v_im") for b in (2, 6, 9)])
    lay = MeasurementSet.concat([scada, pmu])
    ns, sig = len(scada), np.asarray(lay.sigma)
    loads = pp.case14()["bus"][:, 2:4].copy()
    loads[13, 0] += 5.0
    V1 = po.solve_power_flow(net, loads=loads).V
    e0, e1 = (measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
              for V in (V0, V1))
    rng = np.random.default_rng(3)
    tr = Tracker(net, lay, form=form)
    for k in range(31):
        z = (e0 if k < 30 else e1) + sig * rng.standard_normal(len(lay))
        if k % 30:
            z[:ns] = np.nan
        out = tr.step(k / 30, z)
    assert out.sudden_change and out.converged
    assert not out.flagged[:ns].any()
    assert np.abs(out.V - V1).max() < 3e-3


def test_labelled_time_stamps_are_read_by_label_with_the_values(case14):
    # `taken_at` as a Series labelled like the values, both in another order: the values
    # were reordered by label but the time stamps read by position (each value aged by
    # another meter's age: 1.3e-3 p.u. off the positional step)
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    labels = list(lay.labels())
    rng = np.random.default_rng(1)
    order = rng.permutation(len(lay))
    z = exact + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
    ta = np.full(len(lay), 1.0)
    ta[:ns] = np.linspace(0.0, 0.9, ns)
    a, b = (Tracker(net, lay, process_noise=1e-4) for _ in range(2))
    a.step(0.0, exact), b.step(0.0, exact)
    sa = a.step(1.0, z, taken_at=ta)
    sb = b.step(1.0, pd.Series(z, index=labels).iloc[order],
                taken_at=pd.Series(ta, index=labels).iloc[order])
    np.testing.assert_array_equal(sa.state, sb.state)


def test_a_large_labelled_series_is_aligned_from_labels_built_once(monkeypatch):
    # 8607 meters in reverse order (a set of the labels was once built for each label, and
    # the labels for each call: aligned runs at every step of a stream; the timing is a
    # review's, not a test's): the values come back in layout order, and however many
    # calls, the layout's labels are built once
    recs = [{"kind": k, "bus": b, "value": 0.0, "sigma": 0.01}
            for b in range(1, 2870) for k in ("p_inj", "q_inj", "vm2")]
    lay = MeasurementSet.from_records(recs)
    values = np.arange(len(lay), dtype=float)
    s = pd.Series(values, index=list(lay.labels())).iloc[::-1]
    built = []
    real = MeasurementSet.labels
    monkeypatch.setattr(MeasurementSet, "labels", lambda self: built.append(1) or real(self))
    for _ in range(3):
        np.testing.assert_array_equal(lay.aligned(s), values)
    assert len(built) == 1
    with pytest.raises(MeasurementError, match="lacks the meter 'p_inj at bus 1'"):
        lay.aligned(s.iloc[:-1])
    with pytest.raises(MeasurementError, match="has 'x', which is not a meter"):
        lay.aligned(pd.concat([s, pd.Series([1.0], index=["x"])]))
    with pytest.raises(MeasurementError, match="lists a meter twice"):
        lay.aligned(pd.concat([s, s.iloc[:1]]))


@pytest.mark.parametrize("form, options", TWIN_FORMS)
def test_a_gross_scada_value_is_left_out_of_its_scan(case14, form, options):
    """A 30-sigma error in one SCADA value of a scan is screened at the prediction (its own
    normalised innovation) and left out: the step, and every later one, equals a tracker's
    that got the scan without that value; the clean scans of the run flag nothing."""
    bad = []

    def spoil(k, za, zb, lay, ns):
        if not bad:
            bad.append(int(np.flatnonzero(np.asarray(lay.kind) == "p_inj")[3]))
        if k == 60:
            za[bad[0]] += 30 * lay.sigma[bad[0]]
            zb[bad[0]] = np.nan

    def check(k, sa, sb, ns):
        assert sa.converged
        assert sa.flagged[:ns].sum() == (k == 60) and sa.flagged[bad[0]] == (k == 60)

    _twin_run(case14, form, options, 125, 6, spoil, check)


@pytest.mark.parametrize("form", ["dense", "information"])
def test_a_pmu_dropout_filled_with_zeros_is_left_out(case14, form):
    """A PMU whose values are zero for a frame (a dropout filled with zeros) was taken for a
    change of state (error 9e-2, seconds to recover).  Its voltage phasor reads 0 p.u.: its
    rows are left out and flagged, the step equal to a tracker's that got NaN there; when
    every PMU drops out the step is refused by name, before any work."""
    truth, V, lay, ns = _scada_and_pmus(case14, (2, 6, 9))
    bus6 = np.flatnonzero((np.asarray(lay.source) == "pmu") & (lay.bus == 6))
    assert bus6.size == 2

    def spoil(k, za, zb, lay, ns):
        if k == 40:
            za[bus6] = 0.0
            zb[bus6] = np.nan

    def check(k, sa, sb, ns):
        assert sa.flagged[bus6].all() == (k == 40) and not sb.flagged.any()
        assert not sa.sudden_change

    sa, _, V = _twin_run(case14, form, {}, 50, 2, spoil, check)
    tr = Tracker(case14, lay, process_noise=1e-6, form=form)
    z = measurement_values(case14, V, lay.kind, lay.bus, lay.branch, lay.side)
    tr.step(0.0, z)
    z[ns:] = 0.0
    with pytest.raises(MeasurementError, match="every PMU voltage phasor present reads below"):
        tr.step(1 / 30, z)
    assert tr.t == 0.0



@pytest.mark.parametrize("form, options, q", [("dense", {}, 1e-5), ("information", {}, 1e-5),
                                              ("dense", dict(CONSISTENCY_OPTIONS), 0.0)])
def test_a_stream_that_starts_between_scans_is_consistent_from_its_first_scan(case14, form,
                                                                              options, q):
    """A stream that starts between scans: 15 PMU frames (buses 2, 6, 9, which do not
    observe case14) from the flat start, then full SCADA every 60 frames; the loads do a
    random walk of ``q`` p.u.^2/s per row (a power flow per frame).  The first scan resolves
    the initial prior: its corrections are of ``p0``, not of the process noise, and the
    estimate before it is the flat start.  Identifying ``d`` from that scan put every row at
    ``q_min`` (information form: NEES up to 621, 28 dof), and the held rows' belief taken
    from the flat-start estimate was projected onto at the scan (dense: NEES up to 3 047;
    26 118 with CONSISTENCY_OPTIONS).  The power flow's truth and the
    chi-square quantile are the reference: NEES under its 99.9 % quantile from the first
    scan on for 4 s, as when the stream starts with a scan."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    bus, base = net.ppc["bus"], net.ppc["baseMVA"]
    moves = np.stack([[int(b) != net.slack_bus for b in net.bus_ids], bus[:, 1] == 1], 1)
    rng = np.random.default_rng(1)
    frames, loads = [], bus[:, [2, 3]].copy()
    for k in range(15 + 121):
        loads = loads + np.sqrt(q / 30) * base * rng.standard_normal(loads.shape) * moves
        V = po.solve_power_flow(net, loads=loads).V
        frames.append((V, measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
                       + np.asarray(lay.sigma) * rng.standard_normal(len(lay))))
    q999 = stats.chi2.ppf(0.999, 2 * net.n_bus)
    for start in (0, 15):
        tr = Tracker(net, lay, form=form, **options)
        nees = []
        for k in range(start + 121):
            V, z = frames[k]
            z = z.copy()
            if (k - start) % 60:
                z[:ns] = np.nan
            out = tr.step(k / 30, z, truth=V)
            if k >= start:
                nees.append(out.nees)
        assert max(nees) < q999, (start, max(nees))
        assert np.sqrt(np.mean(np.abs(out.V - V) ** 2)) < 2e-3


def test_the_information_form_takes_a_process_noise_of_zeros(case14):
    """``process_noise`` of zeros (one per row: "finite non-negative entries") is a filter
    without process noise.  The information form floors every row at ``rho max(d)`` to
    factor ``T^T diag(d)^{-1} T``: with every row 0 nothing factored, and the tracker refused
    to start with "the power-flow specification Jacobian is singular ... (a voltage
    collapsed?)".  Now ``Q = 0``, and the information form is the dense filter (exact
    without process noise): same states and variances over scans and PMU frames."""
    net = case14
    truth, V, lay, ns = _scada_and_pmus(net, (2, 6, 9))
    exact = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(5)
    zeros = np.zeros(2 * net.n_bus - 1)
    tr = {f: Tracker(net, lay, process_noise=zeros, form=f, project_held=False)
          for f in ("dense", "information")}
    for k in range(40):
        z = exact + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 15:
            z[:ns] = np.nan
        out = _step_both_forms(tr, k / 30, z, truth)
    assert out["dense"].nees < stats.chi2.ppf(0.999, 2 * net.n_bus)
