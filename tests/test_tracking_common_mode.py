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
from .test_tracking import _ramp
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
    ramped 30 % over 2.5 s leaves P at bus 5 (no PMU near it) far off and the final NEES
    above the 99.9 % quantile of 28 dof (328).  With the loads' common slope the ramp seen
    at buses 2 and 9 moves every load's slope: NEES under the quantile, P at bus 5 within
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
    below the target 2.5, so q_s never leaves its floor."""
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


@pytest.mark.parametrize("options, names", [
    ({"common_mode": "loads"}, "common_mode"),
    ({"common_mode": "load", "transition": "random-walk"}, "transition='random-walk'"),
    ({"common_mode": "load", "transition": "trend", "space": "voltage"}, "space='voltage'"),
])
def test_a_bad_common_mode_is_refused(case14, layout14, options, names):
    with pytest.raises(ModelError, match=names):
        Tracker(case14, layout14, form="dense", **options)
