"""The tracker's linearization-error trigger (``linearization_tol``) and the scale matching of
the noise rows at a scan (``scan_matching="scale"``), against the power flow's truth."""

import numpy as np
import pytest
from scipy import stats

import pmuse_opt as po
from pmuse_opt.errors import ModelError
from pmuse_opt.measurements import measurement_values
from pmuse_opt.tracking import Tracker

from .test_tracking import _load_walk

SIGMA = 0.002


@pytest.fixture(scope="module")
def case14():
    return po.load_case("case14")


def _scada_pmu_2_9(net):
    V = po.solve_power_flow(net).V
    sig = {"default": 0.01, "v_re": SIGMA, "v_im": SIGMA, "i_re": SIGMA, "i_im": SIGMA}
    return po.synthesize(net, V, po.Plan(scada=True, pmu=(2, 9)), sigma=sig,
                         rng=np.random.default_rng(0))


def test_linearization_tol_keeps_the_held_rows_honest_through_a_ramp(case14):
    """A 60 MW raised-cosine ramp of the load at bus 4 over 25 frames (the power flow's
    truth, noisy PMUs at buses 2 and 9, SCADA every 30 frames) with the sudden-change test
    off (threshold 1e3: no step is a change, so ``relinearize_settle`` cannot act): with
    ``linearization_tol`` the NEES of the held coordinates of ``y`` (zero injections, set
    points, slack angle: 8 dof) stays under its 99.9 % chi-square quantile in every frame
    from the ramp's start; without it the linearization error ``s_H(x) - s_H(x_l) -
    T_H (x - x_l)`` in coordinates held nearly fixed takes it above (max 327-402 in six
    seeds; 6-19 with the trigger)."""
    net = case14
    lay = _scada_pmu_2_9(net)
    loads0 = net.ppc["bus"][:, [2, 3]].copy()
    b4 = list(net.bus_ids).index(4)
    for tol, honest in ((1.0, True), (None, False)):
        for seed in (0, 1):
            rng = np.random.default_rng(seed)
            tr = Tracker(net, lay, form="dense", transition="trend", threshold=1e3,
                         linearization_tol=tol)
            H = np.append(tr._held, tr.n - 1)
            hi = stats.chi2.ppf(0.999, H.size)
            nh = []
            for k in range(70):
                loads = loads0.copy()
                s = min(1.0, max(0.0, (k - 39) / 25))
                loads[b4, 0] += 60.0 * (0.5 - 0.5 * np.cos(np.pi * s))
                V = po.solve_power_flow(net, loads=loads).V
                z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side) \
                    + np.asarray(lay.sigma) * rng.standard_normal(len(lay))
                if k % 30:
                    z[lay.source != "pmu"] = np.nan
                tr.step(k / 30, z, truth=V)
                if k >= 40:
                    ey = tr.T @ (tr.x - np.concatenate([V.real, V.imag]))
                    nh.append(ey[H] @ np.linalg.solve(tr.Py[np.ix_(H, H)], ey[H]))
            if honest:
                assert max(nh) < hi
            else:   # the same run without the trigger: the test would fail
                assert max(nh) > 5 * hi


def test_scale_matching_at_scans_identifies_the_true_load_noise(case14):
    """Loads doing a random walk of 1e-5 p.u.^2/s per row (a power flow per step, PMUs at
    2 and 9, SCADA every 10th step), the trend's noise rows identified on line: with
    ``scan_matching="scale"`` the median identified load row is within a factor 1.5 of the
    truth after 5 s in each of three seeds (0.93-1.20 of it in the run that set the test;
    the EWMA's ~5 scans in 1/a = 50 steps, one chi-square(1) sample per row and scan, the
    median over 16 rows: a relative sd of about 0.16).  Myers-Tapley's additive estimate at
    a scan is one chi-square(1) sample of the 10 steps' accumulated variance divided by one
    step's dt: 3.1 and 2.9 times the truth, and 1e-10 (q_min, 60 % of the rows floored) in
    the third seed."""
    net = case14
    q, dt = 1e-5, 0.1
    lay = _scada_pmu_2_9(net)
    runs = [[z for _, z in _load_walk(net, lay, q, dt, 200, np.random.default_rng(seed))]
            for seed in range(3)]      # the truth's noisy values, 200 steps per seed
    for matching, ok in (("scale", True), ("additive", False)):
        ratios = []
        for zs in runs:
            tr = Tracker(net, lay, form="dense", transition="trend", q_init=q,
                         scan_matching=matching)
            load = np.setdiff1d(np.arange(tr.n_noise), tr._held)
            med = []
            for k, z in enumerate(zs):
                tr.step(k * dt, z)
                if k >= 50:
                    med.append(np.median(tr.d[load]))
            ratios.append(np.median(med) / q)
        inside = [1 / 1.5 < r < 1.5 for r in ratios]
        assert all(inside) if ok else not all(inside), (matching, ratios)

@pytest.mark.parametrize("kw", [{"linearization_tol": 0.0}, {"linearization_tol": "1"},
                                {"linearization_tol": 1.0, "form": "information"},
                                {"linearization_tol": 1.0, "space": "voltage"},
                                {"scan_matching": "ratio"}, {"scan_matching": None},
                                {"scan_matching": "scale", "form": "information"}])
def test_bad_new_options_raise_model_error(case14, kw):
    with pytest.raises(ModelError, match=next(iter(kw))):
        Tracker(case14, _scada_pmu_2_9(case14), **kw)


def test_remainder_ratio_is_the_exact_linearization_error(case14):
    """The compiled test of ``linearization_tol`` (the quadratic part of ``s`` at
    ``x - x_l`` through the model's stored forms) against its definition from the public
    model: ``e = s(x) - s(x_l) - J_s(x_l) (x - x_l)``, ``sum_i e_i^2 / P_ii``."""
    from pmuse_opt.build import build_model
    from pmuse_opt.tracking import _remainder_ratio, spec_rows
    net = case14
    model = build_model(net, spec_rows(net))
    rng = np.random.default_rng(3)
    V = po.solve_power_flow(net).V
    x_l = np.concatenate([V.real, V.imag])
    n, k = x_l.size, model.m
    P = np.diag(rng.uniform(1e-6, 1e-3, n + k))     # the trend's (y, v) covariance: larger
    for scale in (1e-4, 1e-2, 0.1):
        x = x_l + scale * rng.standard_normal(n)
        z, z_l = np.append(x, 1.0), np.append(x_l, 1.0)
        J = model.jacobian(z_l, dense=True)[:, :n]
        e = model.evaluate(z) - model.evaluate(z_l) - J @ (x - x_l)
        p = P.diagonal()[:k]
        ref = np.sum(e ** 2 / p)
        # the definition cancels O(1) terms: its rounding, a few eps of the sums of the
        # terms' magnitudes per row
        ptr, a, b, c = model.forms
        rows = np.repeat(np.arange(k), np.diff(ptr))
        mag = np.bincount(rows, np.abs(c) * (np.abs(z[a] * z[b]) + np.abs(z_l[a] * z_l[b])),
                          minlength=k)
        de = 8 * np.finfo(float).eps * (mag + np.abs(J) @ np.abs(x - x_l))
        bound = np.sum((2 * np.abs(e) * de + de ** 2) / p) + 1e-12 * ref
        assert abs(_remainder_ratio(*model.forms, x, x_l, P) - ref) <= bound
