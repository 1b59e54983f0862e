"""The flat start in the PMUs' angle frame: PMU angles far from the case's (a frame half a
turn away, an angle near +-180 degrees) must not leave the estimate at a spurious point.

Truth: pypower's Newton power flow of case39 (``solve_power_flow``), turned by the PMU
frame's angle (SCADA readings do not see a common turn; the phasors are read in it).  On
the old code the flat start stayed 170 degrees from the estimate, and the solve reported
success at a stationary point with J = 2.4e6 on 229 degrees of freedom and |V| off by
1.75 p.u.; ``identify_bad_data`` then removed four good readings.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po

PMUS = (5, 20, 30)


def _frame(net, Vr, seed=0):
    """Full SCADA of ``Vr`` (sigma 0.01) and polar voltage phasors at PMUS (degrees)."""
    rng = np.random.default_rng(seed)
    fr = po.synthesize(net, Vr, "scada", sigma=0.01, rng=seed).to_frame(net)
    ph = []
    for b in PMUS:
        v = Vr[net.bus_index[b]]
        a = np.rad2deg(np.angle(v)) + 0.05 * rng.standard_normal()
        ph.append(dict(kind="v_phasor", bus=b, value=abs(v) + 0.002 * rng.standard_normal(),
                       sigma=0.002, angle=(a + 180.0) % 360.0 - 180.0, sigma_angle=0.05,
                       source="pmu"))
    return pd.concat([fr, pd.DataFrame(ph)], ignore_index=True)


@pytest.fixture(scope="module")
def case39():
    net = po.load_case("case39")
    return net, po.solve_power_flow(net).V


@pytest.mark.parametrize("deg", [170.0, -170.0, 179.9])
def test_flat_start_in_a_pmu_frame_half_a_turn_away(case39, deg):
    net, V = case39
    Vr = V * np.exp(1j * np.deg2rad(deg))
    ms = po.read_measurements(_frame(net, Vr), net)
    dof = len(ms) - 2 * net.n_bus + 1
    res = po.estimate(net, ms)
    assert res.success
    assert np.max(np.abs(res.V - Vr)) < 0.01          # old: 1.75 p.u.
    assert res.cost ** 2 < 2 * dof                      # old: 2.4e6 on 229 degrees
    report = po.identify_bad_data(net, ms)
    assert report.bad == ()                             # old: four good readings removed


def test_series_flat_and_warm_in_a_pmu_frame_half_a_turn_away(case39):
    net, V = case39
    frames = []
    for k, deg in enumerate((170.0, -175.0)):
        fr = _frame(net, V * np.exp(1j * np.deg2rad(deg)), seed=k)
        fr["time"] = float(k)
        frames.append(fr)
    s = po.read_series(pd.concat(frames, ignore_index=True), net)
    est = po.Estimator(net, s.layout)
    for x0 in ("flat", "warm"):
        out = est.series(s.values, s.sigma, x0=x0)
        assert out.success.all()
        for k, deg in enumerate((170.0, -175.0)):
            assert np.max(np.abs(out.V[k] - V * np.exp(1j * np.deg2rad(deg)))) < 0.01
        assert np.all(out.p_value > 1e-3)
