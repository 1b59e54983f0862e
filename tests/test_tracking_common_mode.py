"""The loads' common slope of the trend (``common_mode="load"``) against the power flow's
truth and the case's load table."""

import numpy as np
import pytest
from scipy import stats

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.errors import ModelError
from pmuse_opt.measurements import measurement_values
from pmuse_opt.tracking import COMMON_FLOOR, Tracker, spec_rows

from .test_tracking_noise_prior import _row, case14  # noqa: F401
from .test_tracking import _common_c, _ramp, _trend_prediction, _truth
from .test_tracking_trend_steps import CLOSEST

SIGMA = 0.002


@pytest.fixture(scope="module")
def layout14(case14):  # noqa: F811
    """Full SCADA (sigma 0.01) plus PMUs at buses 2 and 9 (sigma 0.002)."""
    V = po.solve_power_flow(case14).V
    sig = {"default": 0.01, "v_re": SIGMA, "v_im": SIGMA, "i_re": SIGMA, "i_im": SIGMA}
    return po.synthesize(case14, V, po.Plan(scada=True, pmu=(2, 9)), sigma=sig,
                         rng=np.random.default_rng(0))


def test_the_common_mode_is_the_case_load_table(case14, layout14):
    """case14's bus table (MW, MVAr on 100 MVA): PD 94.2 at bus 3 (a PV bus), QD -3.9 at
    bus 4, PD 29.5 / QD 16.6 at bus 9, no load at the zero-injection bus 7 and none on the
    |V|^2 rows: c_i = -L_i in p.u."""
    tr = Tracker(case14, layout14, form="dense", common_mode="load", **CLOSEST)
    c = tr._c
    for kind, bus, want in (("p_inj", 3, -0.942), ("q_inj", 4, 0.039), ("p_inj", 9, -0.295),
                            ("q_inj", 9, -0.166), ("p_inj", 7, 0.0), ("vm2", 2, 0.0)):
        np.testing.assert_allclose(c[_row(case14, kind, bus)], want, rtol=1e-12, atol=0)
    assert tr.common_noise == COMMON_FLOOR


def test_a_common_ramp_reaches_the_loads_the_pmus_do_not_see(case14, layout14):
    """The closest variant's slope prior is tuned to the paper's slow drift: every load
    ramped 30 % over 2.5 s (exact PMU values, :func:`_ramp`) leaves P at bus 5 (no PMU near
    it) far off and the final NEES (328) above the 99.9 % quantile of 28 dof (56.9).  With
    the loads' common slope the ramp seen at buses 2 and 9 moves every load's slope: the
    final NEES under the quantile, P at bus 5 within
    three of its standard deviations of the power flow's value, the PV set points within
    four."""
    net = case14
    N = net.n_bus
    hi = stats.chi2.ppf(0.999, 2 * N)
    spec = spec_rows(net)
    p5 = _row(net, "p_inj", 5)
    pv = np.array([list(net.bus_ids).index(b) for b in spec.bus[spec.kind == "vm2"]])
    row5 = spec.subset([p5])
    s5 = build_model(net, row5)
    for common, honest in (("none", False), ("load", True)):
        tr, out, V = _ramp(net, layout14, common_mode=common, **CLOSEST)
        assert (out.nees < hi) == honest, (common, out.nees)
        if not honest:
            continue
        x = np.append(out.state, 1.0)
        err = s5.evaluate(x)[0] - measurement_values(net, V, row5.kind, row5.bus, row5.branch,
                                                     row5.side)[0]
        g = s5.jacobian(x, dense=True)[0]
        assert abs(err) < 3 * np.sqrt(g @ tr.covariance @ g)
        xs, P = out.state, tr.covariance
        G = np.zeros((pv.size, 2 * N))
        G[np.arange(pv.size), pv], G[np.arange(pv.size), N + pv] = 2 * xs[pv], 2 * xs[N + pv]
        zb = (xs[pv] ** 2 + xs[N + pv] ** 2 - np.abs(V[pv]) ** 2) / np.sqrt(
            np.einsum("ij,jk,ik->i", G, P, G))
        assert np.max(np.abs(zb)) < 4
        assert tr.common_noise > 100 * COMMON_FLOOR


def test_the_common_slope_stays_at_its_floor_without_a_common_move(case14, layout14):
    """Constant loads (the power flow's truth, noisy PMUs at 2 and 9, SCADA every 30
    frames): the common mode's normalised innovation square is chi-square(1), mean 1,
    below the target 2.5, so q_s ends at its floor (over the run it left it by at most
    1.43 times, in 14 of the 87 PMU frames)."""
    rng = np.random.default_rng(4)
    V = po.solve_power_flow(case14).V
    lay = layout14
    z0 = measurement_values(case14, V, lay.kind, lay.bus, lay.branch, lay.side)
    tr = Tracker(case14, lay, form="dense", common_mode="load", **CLOSEST)
    for k in range(90):
        z = z0 + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if k % 30:
            z[lay.source != "pmu"] = np.nan
        tr.step(k / 30, z)
    assert tr.common_noise < 10 * COMMON_FLOOR


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0, 0.0])
def test_a_bad_common_noise_is_refused(case14, layout14, value):
    tr = Tracker(case14, layout14, form="dense", common_mode="load", **CLOSEST)
    with pytest.raises(ModelError, match="common_noise"):
        tr.common_noise = value


def test_the_slopes_own_noise_is_identified_apart_from_the_common_part(case14, layout14):
    """PMU frames of a constant truth, the slopes' noise identified (``slope_noise=None``),
    ``q_s`` 1e-3 at each step's start (``c_i^2 q_s`` ~ 1e-4, ten times the rows' own
    ``d_v``): after each step the rows' smoothed estimates are Myers–Tapley's
    ``d_v,i + (dv_i^2 - (P_pred - P)_ii) / dt`` of the filter written out on (y, v), whose
    prediction carries ``dt q_s c c^T``; without taking the common part off, every loaded
    row's estimate is ``q_s c_i^2`` larger."""
    net, lay = case14, layout14
    truth = _truth(net)
    model = build_model(net, lay)
    h_true = model.evaluate(np.append(truth, 1.0))
    tr = Tracker(net, lay, form="dense", transition="trend", process_noise=1e-5,
                 common_mode="load", x0=truth, p0=1e-4, threshold=1e3)
    n, k, dt, a = tr.n, tr.n_noise, 1 / 30, tr.adapt_rate
    c = _common_c(net)
    rng = np.random.default_rng(2)
    pmu = np.asarray(lay.source == "pmu")
    for j in range(6):
        z = h_true + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if j:
            z[~pmu] = np.nan
            tr.common_noise = 1e-3
        x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
        d, ds, raw0, q = tr.d.copy(), tr.ds.copy(), tr._ds_raw.copy(), tr.common_noise
        tr.step(j * dt, z)
        if not j:
            continue
        xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dt, q, c)
        rows = np.flatnonzero(pmu)
        zz = np.append(xp, 1.0)
        H = np.hstack([model.jacobian(zz, dense=True)[rows] @ Tinv, np.zeros((rows.size, k))])
        S = H @ Pp @ H.T + np.diag(np.asarray(lay.sigma)[rows] ** 2)
        K = Pp @ H.T @ np.linalg.inv(S)
        zeta = K @ (z[rows] - model.evaluate(zz)[rows])
        P = Pp - K @ H @ Pp
        est = ds + (zeta[n:] ** 2 - (np.diag(Pp) - np.diag(P))[n:]) / dt
        want = (1 - a) * raw0 + a * est
        want[tr._held] = tr._ds_raw[tr._held]      # the held rows' slopes carry no noise
        np.testing.assert_allclose(tr._ds_raw, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_an_aged_value_takes_the_common_slope_over_its_age(case14, layout14):
    """A PMU frame whose values are ``tau`` = 0.1 s old (q_s 1e-3): each normalised
    innovation is ``nu_i / sqrt(S_ii)`` with ``S`` the filter's on (y, v) written out,
    ``H_i = [J_i T^{-1}, -tau G_i]`` (``G = J M``, the noise rows' columns), the value's mean
    ``h_i(x_pred) - tau G_i v``, and its own variance
    ``sigma_i^2 + tau G_i^2 d + tau^3 / 3 (G_i^2 d_v + q_s (G_i c)^2)``."""
    net, lay = case14, layout14
    truth = _truth(net)
    model = build_model(net, lay)
    h_true = model.evaluate(np.append(truth, 1.0))
    tr = Tracker(net, lay, form="dense", transition="trend", process_noise=1e-5,
                 slope_noise=1e-4, common_mode="load", x0=truth, p0=1e-4, threshold=1e3)
    k, dt, tau = tr.n_noise, 1 / 30, 0.1
    c = _common_c(net)
    rng = np.random.default_rng(3)
    pmu = np.asarray(lay.source == "pmu")
    for j in range(4):
        z = h_true + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
        if j:
            z[~pmu] = np.nan
        tr.step(j * dt, z)
    tr.common_noise = 1e-3
    x0, P0, v0, Tinv = tr.x.copy(), tr.Py.copy(), tr.v.copy(), tr.Tinv.copy()
    d, ds, q, t = tr.d.copy(), tr.ds.copy(), tr.common_noise, 4 * dt
    z = h_true + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
    z[~pmu] = np.nan
    out = tr.step(t, z, taken_at=t - tau)
    xp, Pp = _trend_prediction(x0, P0, v0, Tinv, d, ds, dt, q, c)
    rows = np.flatnonzero(pmu)
    zz = np.append(xp, 1.0)
    Jy = model.jacobian(zz, dense=True)[rows] @ Tinv
    G = Jy[:, :k]
    H = np.hstack([Jy, -tau * G])
    s2 = (np.asarray(lay.sigma)[rows] ** 2 + tau * (G ** 2) @ d
          + tau ** 3 / 3 * ((G ** 2) @ ds + q * (G @ c) ** 2))
    S = H @ Pp @ H.T + np.diag(s2)
    nu = z[rows] - model.evaluate(zz)[rows] + tau * G @ v0
    np.testing.assert_allclose(out.normalized_innovation[rows], nu / np.sqrt(np.diag(S)),
                               rtol=1e-8, atol=0)


@pytest.mark.parametrize("options, names", [
    ({"common_mode": "loads"}, "common_mode"),
    ({"common_mode": "load", "transition": "random-walk"}, "transition='random-walk'"),
    ({"common_mode": "load", "transition": "trend", "space": "voltage"}, "space='voltage'"),
])
def test_a_bad_common_mode_is_refused(case14, layout14, options, names):
    with pytest.raises(ModelError, match=names):
        Tracker(case14, layout14, form="dense", **options)
