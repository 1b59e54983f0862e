"""Normalised residuals of correlated (polar) phasor pairs: exact data have zero residuals,
so every normalised residual must vanish and no meter may be identified as bad."""
import numpy as np
import pandas as pd

import pmuse_opt as po
from pmuse_opt.residuals import normalised_residuals


def _polar_frame(net, V, buses):
    rows = []
    for k in range(net.n_bus):
        rows.append(dict(kind="vm", bus=int(net.bus_ids[k]), value=abs(V[k]), sigma=0.004))
    If = np.asarray(net.Yf @ V)
    for b in buses:
        k = net.bus_index[b]
        rows.append(dict(kind="v_phasor", bus=b, value=abs(V[k]), angle=np.degrees(np.angle(V[k])),
                         sigma=0.002, sigma_angle=0.01, unit="pu deg"))
        for br in np.flatnonzero(net.branch_from == k):
            rows.append(dict(kind="i_phasor", branch=int(br), side="from", value=abs(If[br]),
                             angle=np.degrees(np.angle(If[br])), sigma=0.002, sigma_angle=0.01,
                             unit="pu deg"))
    for k in range(net.n_bus):
        rows.append(dict(kind="p_inj", bus=int(net.bus_ids[k]), value=0.0, sigma=0.01))
    return pd.DataFrame(rows)


def test_exact_polar_pairs_have_zero_normalised_residuals():
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    frame = _polar_frame(net, pf.V, [1, 10, 12, 27])
    S = pf.V * np.conj(net.Ybus @ pf.V)
    frame.loc[frame.kind == "p_inj", "value"] = S.real
    ms = po.read_measurements(frame, net)
    assert np.any(ms.partner >= 0) and np.any(np.abs(ms.rho) > 0.9)
    res = po.estimate(net, ms)
    assert res.success
    rn = res.measurements["normalized_residual"].to_numpy(dtype=float)
    assert np.nanmax(rn) < 1e-6
    assert po.identify_bad_data(net, ms).bad == ()


def _noisy_polar(seed, gross_bus=None, gross=20.0):
    """case30 at the power flow: |V| at every bus, polar PMUs (bus voltage and the currents
    leaving it) at 1, 10, 12, 27, P injections; each reading with its sigma's noise, and a
    ``gross``-sigma error on the voltage magnitude of the PMU at ``gross_bus``."""
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    frame = _polar_frame(net, pf.V, [1, 10, 12, 27])
    S = pf.V * np.conj(net.Ybus @ pf.V)
    frame.loc[frame.kind == "p_inj", "value"] = S.real
    rng = np.random.default_rng(seed)
    frame["value"] += frame["sigma"] * rng.standard_normal(len(frame))
    polar = frame.kind.isin(["v_phasor", "i_phasor"])
    frame.loc[polar, "angle"] += frame.loc[polar, "sigma_angle"] * rng.standard_normal(
        int(polar.sum()))
    if gross_bus is not None:
        k = frame.index[(frame.kind == "v_phasor") & (frame.bus == gross_bus)][0]
        frame.loc[k, "value"] += gross * frame.loc[k, "sigma"]
    return net, po.read_measurements(frame, net)


def test_a_round_after_half_a_pair_is_removed_analyses_that_set():
    # a gross polar magnitude error at bus 10 spoils both rows of its pair: the first round
    # removes one of them, which leaves the other an ordinary (unpaired) row of the next
    # round's set.  With max_removed=1 the report's estimate and clean set are the second
    # round's, so its normalised residuals must be those of that set and estimate analysed
    # on their own (a model built for the set; the full set's model whitens the row still)
    net, ms = _noisy_polar(3, gross_bus=10)
    report = po.identify_bad_data(net, ms, max_removed=1)
    gross_rows = {i for i in range(len(ms)) if ms.kind[i] in ("v_re", "v_im")
                  and ms.bus[i] == 10}
    assert len(gross_rows) == 2 and any(ms.partner[i] >= 0 for i in gross_rows)
    assert len(report.bad) == 1 and report.bad[0] in gross_rows, report.message
    (left,) = gross_rows - set(report.bad)
    assert left in report.kept and report.clean.partner.max() >= 0   # other pairs remain
    assert len(report.rounds) == 2
    fresh = normalised_residuals(net, report.clean, report.estimate)
    np.testing.assert_allclose(report.rounds[-1].normalised, fresh.normalised,
                               rtol=1e-9, atol=1e-12)
    # and the row left of the pair is judged by its own residual: not flagged by the error
    # its removed partner carried (before the fix its normalised residual was in the 1000s)
    assert report.rounds[-1].normalised[list(report.kept).index(left)] < 10


def test_clean_polar_pairs_whitened_residuals_are_standard():
    # on clean noisy data the whitened residuals' normalised values are |N(0, 1)|-like for
    # the pairs' second rows as for every other row (before the fix: mean square ~1e8)
    rn2 = {True: [], False: []}
    for seed in range(6):
        net, ms = _noisy_polar(seed)
        res = po.estimate(net, ms)
        rn = normalised_residuals(net, ms, res).normalised
        second = ms.partner >= 0
        ok = np.isfinite(rn)
        rn2[True] += list(rn[ok & second] ** 2)
        rn2[False] += list(rn[ok & ~second] ** 2)
    for key, v in rn2.items():
        # E r_N^2 = 1; the mean of n chi-square(1) has sd sqrt(2 / n)
        assert abs(np.mean(v) - 1.0) < 4 * np.sqrt(2.0 / len(v)), (key, np.mean(v), len(v))


def test_model_targets_are_the_models_and_serve_the_frame_solver():
    # the whitened targets are build_model's own, and a frame of raw readings passed
    # through model_targets gives the Estimator's estimate (raw readings would not)
    net, ms = _noisy_polar(1)
    np.testing.assert_array_equal(po.model_targets(ms), po.build_model(net, ms).b)
    est = po.Estimator(net, ms)
    ref = est.estimate()
    fs = est.frame_solver()
    x0 = net.flat_state()
    good = fs.solve(x0, po.model_targets(ms, ms.value), 1.0 / ms.sigma)
    raw = fs.solve(x0, ms.value, 1.0 / ms.sigma)
    V = good.x[:net.n_bus] + 1j * good.x[net.n_bus:]
    np.testing.assert_allclose(V, ref.V, rtol=0, atol=1e-9)
    Vraw = raw.x[:net.n_bus] + 1j * raw.x[net.n_bus:]
    assert np.abs(Vraw - ref.V).max() > 1e-3
