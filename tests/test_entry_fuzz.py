"""Bad inputs at the public entry points, each refused by name before any work.

Every case here, before the fix, let a builtin/numpy/scipy exception escape (``TypeError``,
``IndexError``, ``AttributeError``, numpy's "matmul: dimension mismatch", "truth value of an
array is ambiguous", a ``ComplexWarning``) or returned an answer silently (an Estimator
option ``b=`` that replaced every snapshot's values, a chi-square p-value of a negative
``J``, a load profile of NaN times, a duplicated meter counted twice).  Now each is the
project's own error (a :class:`pmuse_opt.PmuseError`) whose message names the item; where
the check must come before work, the work is replaced by a function that fails the test.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pandas as pd
import pytest
import scipy.sparse as sp

import pmuse_opt as po
import pmuse_opt.estimator as estimator_module
import pmuse_opt.sweeps.run as sweep_run
from pmuse_opt.baddata import chi_square_test
from pmuse_opt.errors import (BadDataError, CaseError, MeasurementError, ModelError,
                              MonitorError, ObservabilityError, ScenarioError, SolverError,
                              SweepError)
from pmuse_opt.monitor import AlarmRule, SituationalAwareness
from pmuse_opt.observability import observable_by_inertia, rank_deficiency
from pmuse_opt.residuals import normalised_residuals
from pmuse_opt.scenarios import load_profile, make_scenario, make_streams, wind_profile
from pmuse_opt.sweeps import execute_run, load_spec, read_rows, run_sweep
from pmuse_opt.tables import branch_table, bus_table
from tests.conftest import case_truth

NAN = float("nan")


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    """A ComplexWarning or RuntimeWarning escaping is a failure here, not noise."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.fixture(scope="module")
def s14():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 6, 9], sigma=0.01, rng=0)
    return net, pf, ms


def _boom(*args, **kwargs):
    raise AssertionError("work started before the arguments were checked")


# ---------------------------------------------------------------------- Estimator options
@pytest.mark.parametrize("options, match", [
    (dict(b=np.ones(3)), r"`b` cannot be passed as option\(s\) of an Estimator"),
    (dict(weights=np.ones(3)), r"`weights` cannot be passed"),
    (dict(model=None), r"`model` cannot be passed"),
    (dict(max_iters=3), r"method 'curvilinear' does not take option\(s\) \['max_iters'\]"),
    (dict(criterion="huber", huber_cc=1.0), r"method 'huber' does not take .*'huber_cc'"),
    (dict(max_iter=-1), r"`max_iter` must be a non-negative integer; got -1"),
    (dict(tol=NAN), r"`tol` must be a finite number >= 0; got nan"),
    (dict(xtol=-1.0), r"`xtol` must be a finite number >= 0"),
    (dict(callback=1), r"`callback` must be callable; got int"),
    (dict(fixed=[99]), r"`fixed` indices must lie in 0\.\.27; got 99$"),
    (dict(lam0="x"), r"`lam0` must be a number >= 0; got 'x'"),
])
def test_estimator_options_are_checked_before_the_model_is_built(s14, monkeypatch, options,
                                                                 match):
    net, _, ms = s14
    monkeypatch.setattr(estimator_module, "build_model", _boom)
    with pytest.raises(SolverError, match=match):
        po.Estimator(net, ms, **options)
    with pytest.raises(SolverError, match=match):
        po.estimate(net, ms, **options)


def test_estimator_refuses_x0_as_an_option(s14, monkeypatch):
    """``x0`` is :meth:`Estimator.estimate`'s (and :func:`estimate`'s own keyword)."""
    net, _, ms = s14
    monkeypatch.setattr(estimator_module, "build_model", _boom)
    with pytest.raises(SolverError, match=r"`x0` cannot be passed as option\(s\) of an "
                                          r"Estimator.*Estimator\.estimate\(values, sigma, x0"):
        po.Estimator(net, ms, x0="flat")


# ---------------------------------------------------------------------- tables
@pytest.mark.parametrize("V, match", [
    (np.ones(13, complex), r"`V` must have shape \(14,\).*got shape \(13,\)"),
    (np.ones((2, 14), complex), r"`V` must have shape \(14,\).*got shape \(2, 14\)"),
    ("abc", r"`V` must be an array of the 14 complex bus voltages of case14; got str"),
    (None, r"`V` must be an array of the 14 complex bus voltages.*dtype object"),
    (np.full(14, 1.0 + 0j).astype(object), r"`V` must be an array.*dtype object"),
    (np.r_[np.ones(13), NAN].astype(complex), r"`V` must be finite; bus 14 is"),
])
def test_tables_refuse_bad_voltages(s14, V, match):
    net = s14[0]
    with pytest.raises(SolverError, match=match):
        bus_table(net, V)
    with pytest.raises(SolverError, match=match):
        branch_table(net, V)


@pytest.mark.parametrize("std, match", [
    (np.ones(15), r"must have shape \(14,\), one per bus of case14; got shape \(15,\)"),
    (-np.ones(14), r"must be >= 0 and finite \(NaN where unknown\); bus 1 has -1\.0"),
    (np.r_[np.ones(13), np.inf], r"must be >= 0 and finite .*bus 14 has inf"),
    ("x", r"must be an array of real standard deviations, one per bus; got dtype <U1"),
])
@pytest.mark.parametrize("which", ["vm_std", "va_std"])
def test_bus_table_refuses_bad_deviations(s14, std, match, which):
    net, pf, _ = s14
    with pytest.raises(SolverError, match=f"`{which}` " + match):
        bus_table(net, pf.V, **{which: std})


def test_tables_refuse_a_non_network(s14):
    with pytest.raises(SolverError, match=r"`net` must be a Network.*got str"):
        bus_table("case14", s14[1].V)
    with pytest.raises(SolverError, match=r"`net` must be a Network.*got NoneType"):
        branch_table(None, s14[1].V)


def test_tables_of_a_non_finite_estimate_stay_nan(s14):
    """A failed estimate's tables are NaN rows (not an error): the result's own path."""
    net, pf, ms = s14
    res = po.estimate(net, ms)
    bad = dataclasses.replace(res, V=np.full(net.n_bus, NAN + 0j))
    assert np.isnan(bad.buses["vm"]).all() and np.isnan(bad.buses["vm_std"]).all()
    assert np.isnan(bad.branches["p_from_mw"]).all()
    # the valid path still agrees with S = V conj(Ybus V) (independent here)
    S = pf.V * np.conj(net.Ybus @ pf.V) * net.base_mva
    np.testing.assert_allclose(bus_table(net, pf.V)["p_inj_mw"], S.real, rtol=0, atol=1e-9)


def test_network_branch_flows_and_flags(s14):
    net, pf, _ = s14
    with pytest.raises(CaseError, match=r"`V` must have shape \(14,\)"):
        net.branch_flows(pf.V[:-1])
    with pytest.raises(CaseError, match=r"`V` must be an array .*got str"):
        net.branch_flows("x")
    with pytest.raises(CaseError, match=r"`shunts_count` must be True or False; got 'x'"):
        net.buses_without_injection(shunts_count="x")


# ---------------------------------------------------------------------- state <-> voltage
@pytest.mark.parametrize("v, match", [
    ("x", r"`v` must be a real state \[v_x; v_y\].*dtype <U1"),
    (None, r"`v` must be a real state.*dtype object"),
    (np.ones(4, complex), r"`v` must be a real state .*voltage_to_state.*complex128"),
    (np.ones((2, 4)), r"`v` must be a real state \[v_x; v_y\], one-dimensional; got shape"),
    (np.r_[np.ones(4), 0.3], r"`v` has odd length 5: .*got last entry 0\.3"),
])
def test_state_to_voltage_refuses(v, match):
    with pytest.raises(ModelError, match=match):
        po.state_to_voltage(v)


@pytest.mark.parametrize("V, match", [
    ("x", r"`V` must be an array of bus voltages; got str of dtype <U1"),
    (None, r"`V` must be an array of bus voltages; got NoneType"),
    (np.array([None, 1]), r"`V` must be an array of bus voltages; got ndarray of dtype object"),
    (np.ones((2, 4), complex), r"`V` must be an array of bus voltages, one-dimensional"),
])
def test_voltage_to_state_refuses(V, match):
    with pytest.raises(ModelError, match=match):
        po.voltage_to_state(V)


# ---------------------------------------------------------------------- bad data
@pytest.mark.parametrize("args, match", [
    ((NAN, 10, 0.01), r"`J` \(the weighted sum of squared residuals\) must be a finite "
                      r"number >= 0; got nan"),
    ((-1.0, 10, 0.01), r"`J` .* got -1\.0"),
    (("x", 10, 0.01), r"`J` .* got 'x'"),
    ((1.0, -1, 0.01), r"`dof` \(degrees of freedom\) must be an integer in 0\.\.2\*\*53; got -1"),
    ((1.0, 10 ** 400, 0.01), r"`dof` .* got 1000000000"),
    ((1.0, 1.5, 0.01), r"`dof` .* got 1\.5"),
    ((1.0, True, 0.01), r"`dof` .* got True"),
    ((1.0, 10, 0.0), r"`alpha` must be a number in \(0, 1\); got 0\.0"),
    ((1.0, 10, 2.0), r"`alpha` must be a number in \(0, 1\); got 2\.0"),
])
def test_chi_square_test_refuses(args, match):
    with pytest.raises(BadDataError, match=match):
        chi_square_test(*args)


def test_residual_correlations_and_report_lines(s14):
    net, _, ms = s14
    res = po.estimate(net, ms)
    nr = normalised_residuals(net, ms, res)
    m = len(ms)
    for i in (m, -1, "a", True, 1.5):
        with pytest.raises(BadDataError, match=rf"`i` must be a measurement row in 0\.\.{m - 1}"):
            nr.correlations(i)
    report = po.identify_bad_data(net, ms)
    with pytest.raises(BadDataError, match=r"`measurements` must be the MeasurementSet .*NoneType"):
        report.describe(None)


# ---------------------------------------------------------------------- observability
@pytest.mark.parametrize("A, match", [
    ("x", r"`A` must be a 2-D matrix of real numbers .*dtype <U1"),
    (None, r"`A` must be a 2-D matrix of real numbers .*dtype object"),
    (np.ones(3), r"`A` must be a 2-D matrix .*shape \(3,\)"),
    (np.ones((3, 3), complex), r"`A` must be a 2-D matrix of real numbers .*complex128"),
    (np.zeros((0, 3)), r"`A` must have at least one row and one column; got shape \(0, 3\)"),
    (np.full((3, 3), NAN), r"`A` must be finite"),
    (sp.csr_matrix(np.array([[1.0, np.inf]])), r"`A` must be finite"),
])
def test_rank_deficiency_refuses(A, match):
    with pytest.raises(ObservabilityError, match=match):
        rank_deficiency(A)


def test_rank_deficiency_valid_and_rtol():
    # diag(1, 2, 0): one zero singular value (closed form); a sparse copy agrees
    A = np.diag([1.0, 2.0, 0.0])
    assert rank_deficiency(A) == 1 and rank_deficiency(sp.csr_matrix(A)) == 1
    for rtol in (-1.0, 0.0, 1.0, NAN, True):
        with pytest.raises(ObservabilityError, match=r"`rtol` must be a number in \(0, 1\)"):
            rank_deficiency(A, rtol=rtol)


def test_observable_by_inertia_refuses(s14):
    net, _, ms = s14
    model = po.build_model(net, ms)
    with pytest.raises(ObservabilityError, match=r"`model` must be a QuadraticModel; got str"):
        observable_by_inertia("x", net.flat_state())
    with pytest.raises(ObservabilityError, match=r"`x0` must be finite; entry 0 is nan"):
        observable_by_inertia(model, np.full(2 * net.n_bus, NAN))


# ---------------------------------------------------------------------- measurement files
def test_a_meter_listed_twice_is_refused(s14, tmp_path):
    net, _, ms = s14
    frame = ms.to_frame(net)
    twice = pd.concat([frame, frame.iloc[[3]]], ignore_index=True)
    with pytest.raises(MeasurementError, match=rf"row {len(frame)}: repeats row 3 in every "
                                               r"column: a meter listed twice would count"):
        po.read_measurements(twice, net)
    path = tmp_path / "meters.csv"
    twice.to_csv(path, index=False)
    with pytest.raises(MeasurementError, match=rf"row {len(frame)} of meters\.csv \(line "
                                               rf"{len(frame) + 2}\): repeats row 3 of "
                                               r"meters\.csv \(line 5\)"):
        po.read_measurements(path, net)
    # two meters of one quantity with different readings are two meters
    other = frame.iloc[[3]].assign(value=frame["value"].iloc[3] + 1e-3)
    two = po.read_measurements(pd.concat([frame, other], ignore_index=True), net)
    assert len(two) == len(po.read_measurements(frame, net)) + 1
    # two redundant meters that read the same: kept when asked, each row with its own weight
    kept = po.read_measurements(twice, net, repeated="keep")
    assert len(kept) == len(frame) + 1
    np.testing.assert_array_equal(kept.value[-1:], kept.value[3:4])
    np.testing.assert_array_equal(kept.sigma[-1:], kept.sigma[3:4])
    with pytest.raises(MeasurementError, match=r"`repeated` must be 'refuse' or 'keep'"):
        po.read_measurements(frame, net, repeated="drop")


# ---------------------------------------------------------------------- scenarios
@pytest.fixture(scope="module")
def streams14():
    sc = make_scenario("case14", t_end=0.5, rate=10.0, wind_bus=4, wind_on=0.1, wind_off=0.4)
    return sc, make_streams(sc, pmu=(1, 6, 9), scada_period=0.2)


@pytest.mark.parametrize("k", [5, -6, "a", 1.5, True])
def test_scenario_and_stream_indices(streams14, k):
    sc, st = streams14
    with pytest.raises(ScenarioError, match=r"`k` must be an integer index in \[-5, 4\]"):
        sc.state(k)
    with pytest.raises(ScenarioError, match=r"`k` must be an integer index in \[-5, 4\]"):
        st.pmu_at(k)
    with pytest.raises(ScenarioError, match=r"`k` must be an integer index in \[-5, 4\]"):
        st.last_scan(k)
    n_scans = st.scada_frames.size
    with pytest.raises(ScenarioError, match=rf"`s` must be an integer index in "
                                            rf"\[{-n_scans}, {n_scans - 1}\]"):
        st.scada_at({5: n_scans, -6: -n_scans - 1}.get(k, k))


def test_negative_indices_count_from_the_end(streams14):
    """As in Python: -1 is the last frame / scan (the reference is the arrays themselves)."""
    sc, st = streams14
    np.testing.assert_array_equal(sc.state(-1), np.concatenate([sc.V[-1].real, sc.V[-1].imag]))
    np.testing.assert_array_equal(st.pmu_at(-1).value, st.pmu_values[-1])
    np.testing.assert_array_equal(st.scada_at(-1).value, st.scada_values[-1])
    assert st.last_scan(-1) == st.scada_frames.size - 1


@pytest.mark.parametrize("t, match", [
    (np.array([0.0, NAN, 0.2]), r"`t` must be finite; t\[1\] is nan"),
    (np.zeros((1, 3)), r"`t` must be a non-empty 1-D array .*shape \(1, 3\)"),
    ("x", r"`t` must be a non-empty 1-D array of real times .*dtype <U1"),
    (np.array([]), r"`t` must be a non-empty 1-D array .*shape \(0,\)"),
    (np.array([0.0, 0.2, 0.1]), r"`t` must not decrease; t\[2\] = 0\.1 follows t\[1\] = 0\.2"),
])
def test_profiles_refuse_bad_times(t, match):
    with pytest.raises(ScenarioError, match=match):
        load_profile(t)
    with pytest.raises(ScenarioError, match=match):
        wind_profile(t)


@pytest.mark.parametrize("fn, kwargs, match", [
    (load_profile, dict(rho=1.5), r"`rho` \(the AR\(1\) coefficient\) must lie in \(-1, 1\)"),
    (wind_profile, dict(rho=-2.0), r"`rho` \(the AR\(1\) coefficient\) must lie in \(-1, 1\)"),
    (load_profile, dict(rng="x"), r"`rng` must be an integer >= 0; got 'x'"),
    (load_profile, dict(period=0.0), r"`period` must be positive; got 0\.0"),
    (load_profile, dict(noise=-1.0), r"`noise` must be non-negative"),
    (wind_profile, dict(wind_mw=NAN), r"`wind_mw` must be a finite real number; got nan"),
    (wind_profile, dict(wind_rise=0.0), r"`wind_rise` must be positive"),
    (wind_profile, dict(wind_on=5.0, wind_off=1.0), r"`wind_off` must exceed `wind_on`"),
])
def test_profiles_refuse_bad_parameters(fn, kwargs, match):
    with pytest.raises(ScenarioError, match=match):
        fn(np.linspace(0.0, 1.0, 5), **kwargs)


def test_load_profile_is_its_closed_form_without_noise():
    t = np.linspace(0.0, 2.0, 7)
    got = load_profile(t, ramp=0.01, cycle=0.02, period=3.0, noise=0.0, rng=0)
    np.testing.assert_allclose(got, 1 + 0.01 * t + 0.02 * np.sin(2 * np.pi * t / 3.0),
                               rtol=0, atol=1e-15)


# ---------------------------------------------------------------------- sweeps
_SPEC = dict(name="t", cases=["case14"], sigmas=[0.01], seeds=1, methods=["curvilinear"],
             criteria=["wls"], metrics=["success"], placements=[dict(name="s", scada=True)])


@pytest.mark.parametrize("kwargs, match", [
    (dict(progress="x"), r"`progress` must be True or False; got 'x'"),
    (dict(retry_errors=1), r"`retry_errors` must be True or False; got 1"),
    (dict(client="x"), r"`client` must be a distributed\.Client; got str"),
    (dict(workers=-1), r"`workers` must be an integer >= 0; got -1"),
])
def test_run_sweep_arguments_before_the_spec_is_loaded(monkeypatch, tmp_path, kwargs, match):
    monkeypatch.setattr(sweep_run, "load_spec", _boom)  # it loads cases, solves power flows
    with pytest.raises(SweepError, match=match):
        run_sweep(_SPEC, tmp_path / "out", **kwargs)


def test_sweep_helpers(tmp_path):
    with pytest.raises(SweepError, match=r"`out` must be the directory of a sweep; got None"):
        read_rows(None)
    f = tmp_path / "f.txt"
    f.write_text("x")
    with pytest.raises(SweepError, match=r"`out` .*f\.txt' is a file, not the directory"):
        read_rows(str(f))
    for run in (None, "x"):
        with pytest.raises(SweepError, match=r"`run` must be a pmuse_opt\.sweeps\.Run"):
            execute_run(run)
    spec = load_spec(_SPEC)
    with pytest.raises(SweepError, match=r"`criterion` must be one of the spec's criteria "
                                         r"\['wls'\]; got 'bogus'"):
        spec.methods_of("bogus")


# ---------------------------------------------------------------------- monitor
def test_monitor_flags_and_alarm_samples():
    sa = SituationalAwareness()
    with pytest.raises(MonitorError, match=r"`scada` must be True or False; got 'yes'"):
        sa.update(0.0, 1.0, scada="yes")
    rule = AlarmRule()
    for d in ("x", np.ones(3), True, 1j, 10 ** 400):
        with pytest.raises(MonitorError, match=r"`d`"):
            rule.test(d)
    assert rule.test(NAN) is False and rule.test(np.float32(2.0)) is False


# ---------------------------------------------------------------------- beyond float64
BIG = 10 ** 400   # an int that float() cannot hold: OverflowError / numpy TypeError before


def _series():
    return np.sin(np.arange(600) * 0.1)


@pytest.mark.parametrize("call, error, match", [
    (lambda s: po.Estimator(s[0], s[2], reference_angle=BIG), SolverError,
     r"`reference_angle` must be an angle in degrees within one turn \(\|angle\| <= 360\) "
     r"or None; got 1000000000"),
    (lambda s: po.Estimator(s[0], s[2], reference=np.ones((2, 2))), SolverError,
     r"`reference` must be 'auto', 'slack' or None"),
    (lambda s: po.read_measurements(s[2].to_frame(s[0]), s[0], angle_unit=np.ones(2)),
     MeasurementError, r"`angle_unit` must be 'deg' or 'rad'"),
    (lambda s: po.place_pmus(s[0], time_limit=float("nan")), ObservabilityError,
     r"`time_limit` must be a positive number of seconds; got nan"),
    (lambda s: observable_by_inertia(po.build_model(s[0], s[2]), s[0].flat_state(),
                                     [BIG]), ObservabilityError,
     r"`free` must hold state coordinates in 0\.\.27"),
    (lambda s: observable_by_inertia(po.build_model(s[0], s[2]), s[0].flat_state(),
                                     [np.inf]), ObservabilityError, r"`free`"),
    (lambda s: po.monitor.lyapunov_exponent(_series(), dim=3, dt=BIG), MonitorError,
     r"`dt` must be a positive finite number"),
    (lambda s: po.monitor.correlation_dimension(_series(), dim=3, max_csum=BIG), MonitorError,
     r"`max_csum`"),
    (lambda s: po.monitor.false_nearest_neighbours(_series(), rtol=BIG), MonitorError,
     r"`rtol`"),
    (lambda s: po.monitor.scada_weight(1.0, BIG), MonitorError, r"`exponent` must be a finite"),
    (lambda s: po.monitor.scada_weight(1.0, 0.1, baseline_rate=BIG), MonitorError,
     r"`baseline_rate` must be a non-negative finite number"),
    (lambda s: SituationalAwareness(z_threshold=BIG), MonitorError, r"`z_threshold`"),
    (lambda s: SituationalAwareness(window=BIG), MonitorError,
     r"`window` = 1000000000\d* samples do not fit in memory"),
    (lambda s: po.monitor.average_mutual_information(_series(), 10, bins=BIG), MonitorError,
     r"`bins` must be at most n = 600"),
    (lambda s: po.monitor.average_mutual_information(_series(), 10, bins=601), MonitorError,
     r"`bins` must be at most n = 600 .*got 601"),
    (lambda s: po.real_roots(["x**3 - 2*x - 1"], ["x"], tol=BIG), ModelError, r"`tol`"),
    (lambda s: po.real_roots(["x**3 - 2*x - 1"], ["x"], box=BIG), ModelError, r"`box`"),
    (lambda s: po.real_roots(["x**3 - 2*x - 1"], ["x"], starts=BIG), ModelError,
     r"`starts` must be at most 1000000"),
    (lambda s: make_streams(make_scenario("case14", t_end=0.2, rate=10.0, wind_bus=4,
                                          wind_on=0.05, wind_off=0.15),
                            pmu=(1, 6, 9), sigma_pmu=BIG), ScenarioError,
     r"`sigma_pmu` must be a finite real number"),
])
def test_integers_beyond_float64_and_arrays_for_names(s14, call, error, match):
    with pytest.raises(error, match=match):
        call(s14)


def test_plot_threshold_beyond_float64_flags_nothing(s14):
    """``threshold=10**400`` means what ``inf`` means (no meter flagged), not an
    OverflowError; NaN is refused."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pmuse_opt.plotting import PlotError

    def flagged(threshold):
        fig = po.plot_network(net, res, quantity="residual", threshold=threshold)
        legend = fig.axes[0].get_legend()
        texts = [t.get_text() for t in legend.get_texts()] if legend is not None else []
        plt.close(fig)
        return [t for t in texts if t.startswith("flagged meter")]

    net, _, ms = s14
    res = po.estimate(net, ms)
    assert flagged(1e-9)           # every meter with a residual: the legend counts them
    assert flagged(BIG) == [] and flagged(float("inf")) == []
    with pytest.raises(PlotError, match=r"`threshold` must be a positive number or None"):
        po.plot_network(net, res, quantity="residual", threshold=NAN)


def test_sweep_report_flags(tmp_path):
    from pmuse_opt.sweeps import sweep_report

    for name in ("write", "plots"):
        with pytest.raises(SweepError, match=rf"`{name}` must be True or False; got 'x'"):
            sweep_report(tmp_path, **{name: "x"})


def test_float32_arguments_are_numbers_not_overflow_warnings(s14):
    """The range checks compare without casting float64's max to float32 (numpy warned
    "overflow encountered in cast"; warnings are errors here): each float32 argument
    gives the answer of its float64 value."""
    net, pf, ms = s14
    f32 = np.float32
    assert chi_square_test(f32(10.0), np.int64(5), f32(0.25)) == chi_square_test(
        10.0, 5, float(f32(0.25)))
    scada = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)  # the slack fixes the angle
    a = po.Estimator(net, scada, reference_angle=f32(10.0)).estimate()
    b = po.Estimator(net, scada, reference_angle=10.0).estimate()
    assert np.degrees(np.angle(b.V[net.slack_index])) == pytest.approx(10.0, abs=1e-9)
    np.testing.assert_allclose(a.V, b.V, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(po.place_pmus(net, time_limit=f32(30.0)).buses,
                                  po.place_pmus(net, time_limit=30.0).buses)
    x = np.sin(np.arange(600) * 0.1)
    assert po.monitor.lyapunov_exponent(x, dim=3, dt=f32(0.5)).value == pytest.approx(
        po.monitor.lyapunov_exponent(x, dim=3, dt=0.5).value, rel=1e-6)
    r32 = po.identify_bad_data(net, ms, threshold=f32(3.0))
    r64 = po.identify_bad_data(net, ms, threshold=3.0)
    assert r32.bad == r64.bad
    t = np.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(load_profile(t, ramp=f32(0.5), noise=0.0),
                               load_profile(t, ramp=0.5, noise=0.0), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------- Tracker
@pytest.fixture(scope="module")
def tracked14():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, po.Plan(scada=True, pmu=(2, 6, 9)), sigma=0.01, rng=0)
    return net, pf, ms


@pytest.mark.parametrize("values, match", [
    (lambda v: v[None, :], r"`values` must have \d+ entries in one dimension, shape \(\d+,\)"
                           r".*got shape \(1, \d+\)"),
    (lambda v: v.reshape(2, -1), r"`values` must have \d+ entries in one dimension.*got shape "
                                 r"\(2, \d+\)"),
    (lambda v: np.ones(v.size, bool), r"`values` must be real numbers; got a bool array"),
    (lambda v: v.astype(complex) + 1j, r"`values` must be real numbers"),
])
def test_tracker_step_refuses_values(tracked14, values, match):
    net, _, ms = tracked14
    tr = po.Tracker(net, ms, process_noise=1e-6)
    with pytest.raises(MeasurementError, match=match):
        tr.step(0.0, values(ms.value))


def test_tracker_step_refuses_a_negative_squared_magnitude_and_a_non_flag(tracked14):
    net, _, ms = tracked14
    tr = po.Tracker(net, ms, process_noise=1e-6)
    row = int(np.flatnonzero(ms.kind == "vm2")[0])
    z = ms.value.copy()
    z[row] = -1.0
    with pytest.raises(MeasurementError, match=rf"`values` row {row} \(vm2 at bus "
                                               rf"{ms.bus[row]}\) is a squared magnitude"):
        tr.step(0.0, z)
    for alarm in ("x", np.ones(3), 1):
        with pytest.raises(ModelError, match=r"Tracker\.step `alarm` must be True or False"):
            tr.step(0.0, ms.value, alarm=alarm)


def test_tracker_x0_complex_voltages_or_refused(tracked14):
    net, pf, ms = tracked14
    tr = po.Tracker(net, ms, x0=pf.V)  # N complex voltages: [Re V; Im V]
    np.testing.assert_array_equal(tr.x, np.concatenate([pf.V.real, pf.V.imag]))
    with pytest.raises(ModelError, match=r"Tracker `x0` must be a real vector of length 28 "
                                         r"\(or 14 complex voltages\); got dtype complex128"):
        po.Tracker(net, ms, x0=np.ones(28, complex))


# ---------------------------------------------------------------------- review of the audit
def test_observable_by_inertia_refuses_a_mask_or_fractions_for_free(s14):
    """A boolean mask was read as the indices 0 and 1 (a silent "not shown" for an
    observable layout) and 1.7 as coordinate 1; both are refused, naming `free`."""
    net, _, ms = s14
    model = po.build_model(net, ms)
    mask = np.ones(2 * net.n_bus, dtype=bool)
    with pytest.raises(ObservabilityError, match=r"`free` must hold state coordinates in "
                                                 r"0\.\.27, not a boolean mask"):
        observable_by_inertia(model, net.flat_state(), mask)
    with pytest.raises(ObservabilityError, match=r"`free` .*\(integers\); got \[0\.0, 1\.7\]"):
        observable_by_inertia(model, net.flat_state(), [0.0, 1.7])
    with pytest.raises(ObservabilityError, match=r"`x0` must be real"):
        observable_by_inertia(model, np.ones(2 * net.n_bus, complex))


def test_rank_deficiency_takes_a_boolean_pattern():
    """A 0/1 pattern (structural observability) as bool, dense or sparse: [[1,0,0],[0,1,0]]
    has rank 2 of 3 columns, deficiency 1 (closed form); 2ca44c1 answered it too."""
    A = np.array([[True, False, False], [False, True, False]])
    assert rank_deficiency(A) == 1
    assert rank_deficiency(sp.csr_matrix(A)) == 1


def test_chi_square_test_takes_an_integral_float_dof_and_a_0d_J():
    """dof = 2: P(chi^2_2 > J) = exp(-J / 2) in closed form."""
    for J, dof in ((10.0, 2.0), (np.array(10.0), np.float64(2.0))):
        p, alarm = chi_square_test(J, dof, 0.01)
        np.testing.assert_allclose(p, np.exp(-5.0), rtol=1e-12)
        assert alarm is True
    with pytest.raises(BadDataError, match=r"`dof` .* got 2\.5"):
        chi_square_test(10.0, 2.5, 0.01)


def test_state_to_voltage_propagates_a_failed_homogenised_state():
    """A NaN homogenising entry (a failed solve's all-NaN z) propagates, as the docstring
    says of non-finite entries; a number other than 1 there is still refused."""
    V = po.state_to_voltage(np.full(29, NAN))
    assert V.shape == (14,) and np.isnan(V).all()
    with pytest.raises(ModelError, match=r"`v` has odd length 29.*last entry 2\.0"):
        po.state_to_voltage(np.r_[np.ones(28), 2.0])


def test_profiles_take_what_default_rng_takes():
    """A SeedSequence or a BitGenerator seeds the profiles as numpy's default_rng does (the
    reference: the same profile from the Generator default_rng builds of it)."""
    t = np.linspace(0.0, 1.0, 11)
    for seed in (np.random.SeedSequence(7), np.random.PCG64(7)):
        ref = load_profile(t, rng=np.random.default_rng(np.random.SeedSequence(7)))
        np.testing.assert_array_equal(load_profile(t, rng=seed), ref)
        assert wind_profile(t, wind_on=0.1, wind_off=0.9, rng=seed).shape == t.shape
