"""Aged values in a SCADA scan under ``transition="trend"``: the scan's Gauss-Newton on the
joint (y, v) against the iterated EKF written here on (y, v) from the formulas of the
aged row (prediction ``h(x) - tau G v``, Jacobian ``[J T^{-1}, -tau G]``, ``G = J M`` at the
iterate, variance ``sigma^2 + tau G diag(d) G^T + tau^3 / 3 G diag(d_v) G^T`` at the
prediction), and a load ramp whose scan values are one second old."""

import numpy as np
import pytest
from scipy import stats

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.measurements import measurement_values
from pmuse_opt.tracking import Tracker

from .test_tracking import (SIGMA, _common_c, _scada_and_pmus, _scada_pmu_2_9,  # noqa: F401
                            _trend_prediction, case14)


def _iekf_aged(model, rows, z, tau, sig2, xp, v0, Pp, Tinv, k, q_noise):
    """The iterated EKF in covariance form on a = (y, v) (n + k coordinates, the step's
    y = T x), rows ``rows`` of ``model`` aged by ``tau``: with zeta the correction from the
    prediction, x = xp + T^{-1} zeta_y and J_y = J(x) T^{-1}, G = J_y[:, :k],

        m(a) = h(x) - tau G (v0 + zeta_v),   H = [J_y, -tau G],
        zeta <- Pp H^T (H Pp H^T + R)^{-1} (z - m(a) + H zeta),

    R = diag(sig2 + q_noise(G at xp)), P = Pp - K H Pp at the solution."""
    n = Tinv.shape[0]

    def at(x, zeta):
        Jy = np.asarray(model.jacobian(np.append(x, 1.0), dense=True))[rows] @ Tinv
        G = Jy[:, :k]
        return (np.hstack([Jy, -tau[:, None] * G]),
                model.evaluate(np.append(x, 1.0))[rows] - tau * (G @ (v0 + zeta[n:])), G)

    R = np.diag(sig2 + q_noise(at(xp, np.zeros(n + k))[2]))
    zeta = np.zeros(n + k)
    for _ in range(50):
        H, m, _ = at(xp + Tinv @ zeta[:n], zeta)
        new = Pp @ H.T @ np.linalg.solve(H @ Pp @ H.T + R, z[rows] - m + H @ zeta)
        done = np.max(np.abs(new - zeta)) < 1e-14
        zeta = new
        if done:
            break
    x = xp + Tinv @ zeta[:n]
    H = at(x, zeta)[0]
    K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + R)
    return x, zeta, Pp - K @ H @ Pp


@pytest.mark.parametrize("common", [False, True], ids=["diagonal", "common-mode"])
@pytest.mark.parametrize("hold", [False, True])
def test_aged_scan_equals_the_joint_iterated_kalman_filter(case14, hold, common):
    """Injection space, loads ramping 2 % a frame (so the slopes are far from 0), PMU frames
    with and without aged phasors and two SCADA scans whose rows are aged by 0 to 1 s each
    (the PMU rows of a scan 0.05 s): every step equals :func:`_iekf_aged` in the step's own
    coordinates (the relinearization after a scan runs after the comparison; with
    hold_constant the scan's state differs by the held-row projection only, which the
    reference lacks, and the held rows' slopes and their covariance stay exactly zero).
    With ``common_mode="load"`` the slopes' noise is diag(d_v) + q_s c c^T (q_s = 1e-3) and
    an aged row's variance takes tau^3 / 3 q_s (G c)^2.  The same reference with the
    slopes' columns and mean left out of the aged rows (tau G = 0) puts the scans' state
    more than 1e-3 away (3.3e-3 to 7.2e-3 here), against the tolerance 1e-10."""
    net = case14
    truth0, V0, lay, ns = _scada_and_pmus(net, (1, 4, 6, 9))
    model = build_model(net, lay)
    loads0 = net.ppc["bus"][:, [2, 3]].copy()
    rng = np.random.default_rng(0)
    tr = Tracker(net, lay, transition="trend", process_noise=1e-5, slope_noise=1e-4,
                 x0=truth0, p0=1e-4, threshold=1e3,
                 form="dense", hold_constant=hold, common_mode="load" if common else "none")
    n, k, dt = tr.n, tr.n_noise, 1 / 30
    c = np.zeros(k)
    if common:
        tr.common_noise = 1e-3
        c = _common_c(net)
    gaps = []
    for j in range(12):
        t = j * dt
        V = po.solve_power_flow(net, loads=loads0 * (1 + 0.02 * j)).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
            + lay.sigma * rng.standard_normal(len(lay))
        scan = j % 6 == 5
        tau = np.zeros(len(lay))
        if scan:
            tau[:ns] = rng.uniform(0.0, 1.0, ns)
            tau[ns:] = 0.05
        else:
            z[:ns] = np.nan
            if j % 2 and j:
                tau[ns:] = 0.2
        x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
        d, ds, dtj = tr.d.copy(), tr.ds.copy(), (0.0 if j == 0 else dt)
        q = tr.common_noise
        relinearize = tr._linearize
        tr._linearize = lambda x: None      # compare in the step's coordinates
        tr.step(t, z, taken_at=t - tau)
        tr._linearize = relinearize
        xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dtj, q, c)
        rows = np.flatnonzero(np.isfinite(z))
        ta = tau[rows]

        def q_noise(G, ta=ta):
            return ta * ((G ** 2) @ d) + ta ** 3 / 3 * ((G ** 2) @ ds + q * (G @ c) ** 2)

        x, zeta, P = _iekf_aged(model, rows, z, ta, lay.sigma[rows] ** 2, xp, v0, Pp, Tinv, k,
                                q_noise)
        if not (hold and scan):
            np.testing.assert_allclose(tr.x, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(tr.v, v0 + zeta[n:], rtol=0, atol=1e-10)
        np.testing.assert_allclose(tr.Py, P, rtol=0, atol=1e-8 * np.abs(P).max())
        if scan:
            x_no = _iekf_aged(model, rows, z, 0.0 * ta, lay.sigma[rows] ** 2, xp, v0, Pp,
                              Tinv, k, q_noise)[0]
            gaps.append(np.max(np.abs(x_no - x)))
        if hold:
            assert not tr.v[tr._held].any() and not tr.Py[n + tr._held].any()
        if scan:
            tr._linearize(tr.x)
    assert min(gaps) > 1e-3, gaps


@pytest.mark.parametrize("alarm", [False, True], ids=["quiet", "alarm"])
def test_a_bad_pmu_value_in_an_aged_scan_is_left_out_of_the_joint_update(case14, alarm):
    """A scan whose SCADA rows are 0 to 1 s old (two of them missing: NaN value and time
    stamp) and whose PMU rows are fresh (tau = 0), one PMU value 20 sigma off: that row
    alone is flagged, and the joint update equals :func:`_iekf_aged` over the other rows
    (each aged row with its own tau).  At an alarm the prediction's noise terms take
    ``alarm_inflation``; the aged rows' variance keeps the rates ``d``, ``d_v``.  No other
    test has a flagged row or an alarm at an aged scan: passing the flagged row's tau (or
    the row itself) to the joint update, or the alarm's factor on the aged variance, passed
    every test."""
    net = case14
    lay = _scada_pmu_2_9(net)
    model = build_model(net, lay)
    V = po.solve_power_flow(net).V
    h_true = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    pmu = np.asarray(lay.source == "pmu")
    bad = int(np.flatnonzero(pmu & (lay.kind == "v_re"))[1])
    rng = np.random.default_rng(7)
    tr = Tracker(net, lay, transition="trend", process_noise=1e-5, slope_noise=1e-4,
                 x0=np.concatenate([V.real, V.imag]), p0=1e-4, form="dense",
                 hold_constant=False)
    n, k, dt = tr.n, tr.n_noise, 1 / 30
    for j in range(5):
        z = h_true + lay.sigma * rng.standard_normal(len(lay))
        z[~pmu] = np.nan
        tr.step(j * dt, z)
    t = 5 * dt
    z = h_true + lay.sigma * rng.standard_normal(len(lay))
    z[bad] += 20 * SIGMA
    tau = np.where(pmu, 0.0, rng.uniform(0.0, 1.0, len(lay)))
    taken = t - tau
    gone = np.flatnonzero(~pmu)[[3, 17]]      # two SCADA rows missing, no time stamp
    z[gone], taken[gone] = np.nan, np.nan
    x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
    d, ds = tr.d.copy(), tr.ds.copy()
    tr._linearize = lambda x: None      # compare in the step's coordinates
    out = tr.step(t, z, taken_at=taken, alarm=alarm)
    assert np.flatnonzero(out.flagged).tolist() == [bad]
    assert not out.sudden_change
    xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dt,
                               fac=tr.alarm_inflation if alarm else 1.0)
    rows = np.flatnonzero(np.isfinite(z) & (np.arange(len(lay)) != bad))
    ta = tau[rows]

    def q_noise(G):
        return ta * ((G ** 2) @ d) + ta ** 3 / 3 * ((G ** 2) @ ds)

    x, zeta, P = _iekf_aged(model, rows, z, ta, lay.sigma[rows] ** 2, xp, v0, Pp, Tinv, k,
                            q_noise)
    np.testing.assert_allclose(tr.x, x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(tr.v, v0 + zeta[n:], rtol=0, atol=1e-10)
    np.testing.assert_allclose(tr.Py, P, rtol=0, atol=1e-8 * np.abs(P).max())

def _ramp_with_old_scans(net, lay, aged, rate=0.05, lag=1.0, n=181):
    """Every load ramped ``rate`` per second (a power flow per frame at 30 frames/s, the
    layout's noise on the values, PMUs at buses 2 and 9); a SCADA scan every 60 frames
    whose values are the power flow's ``lag`` s before the frame (the scan at frame 0 is
    fresh), stamped ``taken_at = t - lag`` if ``aged`` else given as fresh.  Returns the
    error ``|x - x_true(t)|`` (2-norm) and NEES at the scans after the first."""
    loads0 = net.ppc["bus"][:, [2, 3]].copy()
    rng = np.random.default_rng(5)
    tr = Tracker(net, lay, transition="trend", form="dense")
    scada = lay.source != "pmu"
    errs, nees = [], []

    def values(s):
        V = po.solve_power_flow(net, loads=loads0 * (1 + rate * s)).V
        return V, measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)

    for k in range(n):
        t = k / 30
        V, z = values(t)
        taken = None
        if k % 60:
            z[scada] = np.nan
        elif k:
            z[scada] = values(t - lag)[1][scada]
            if aged:
                taken = np.where(scada, t - lag, t)
        z = z + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        out = tr.step(t, z, taken_at=taken, truth=V)
        if k and not k % 60:
            errs.append(np.linalg.norm(out.state - np.concatenate([V.real, V.imag])))
            nees.append(out.nees)
    return np.array(errs), np.array(nees)


def test_a_scan_one_second_old_is_aged_along_the_slopes(case14):
    """Loads ramping 5 %/s, PMUs at buses 2 and 9, SCADA scans every 2 s whose values were
    taken 1 s before their frame: stamping them (``taken_at = t - 1``) puts the trend's
    estimate at the scans closer to the truth at the frame's time than the same scans
    given as fresh, and its NEES stays under the 99.9 % chi-square quantile (28 dof)."""
    net = case14
    lay = _scada_pmu_2_9(net)
    e_aged, n_aged = _ramp_with_old_scans(net, lay, aged=True)
    e_fresh, n_fresh = _ramp_with_old_scans(net, lay, aged=False)
    assert np.all(e_aged < e_fresh), (e_aged, e_fresh)
    assert np.all(n_aged < stats.chi2.ppf(0.999, 2 * net.n_bus)), n_aged
