"""The "tracking" stream estimator on a short IEEE 30 run, driven through the protocol."""

import functools

import numpy as np
import pytest

from pmuse_opt.build import build_model
from pmuse_opt.errors import ScenarioError
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.scenarios import make_scenario, make_streams
from pmuse_opt.scenarios.estimators import Frame, StreamSetup
from pmuse_opt.scenarios.estimators.tracking import Tracking, default_options
from pmuse_opt.tracking import AUTO_DENSE_MAX_N, CONSISTENCY_OPTIONS, Tracker


@functools.lru_cache(maxsize=None)
def short():
    sc = make_scenario("case30", t_end=3.0, seed=3)
    return sc, make_streams(sc, seed=4)


def _setup(st):
    net = st.scenario.net
    return StreamSetup(streams=st, model=build_model(net, MeasurementSet.concat(
        [st.scada, st.pmu])), w_scada=1 / st.scada.sigma, w_pmu=1 / st.pmu.sigma,
        method="curvilinear")


def test_protocol_run_equals_the_tracker_fed_directly():
    """Scan frames carry SCADA + PMU, the others PMU only (NaN SCADA), same time stamps;
    on IEEE 30 the scenario's tracker is the Tracker with CONSISTENCY_OPTIONS."""
    sc, st = short()
    est = Tracking(_setup(st))
    assert est.tracker_options == dict(CONSISTENCY_OPTIONS)
    assert est.tracker.transition == "trend" and est.tracker.form == "dense"
    ref = Tracker(sc.net, MeasurementSet.concat([st.scada, st.pmu]), **CONSISTENCY_OPTIONS)
    scans = set(int(f) for f in st.scada_frames)
    ns = len(st.scada)
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    for k in range(st.n_frames):
        fr = Frame(index=k, scan=st.last_scan(k), pmu_values=st.pmu_values[k])
        out = est.scan(fr, None) if k in scans else est.frame(fr)
        z = np.concatenate([st.scada_values[st.last_scan(k)] if k in scans
                            else np.full(ns, np.nan), st.pmu_values[k]])
        r = ref.step(float(sc.t[k]), z)
        np.testing.assert_allclose(out.state, r.state, rtol=0, atol=1e-12)
        # a gross failure (divergence, lost reference) would exceed this by far
        assert np.max(np.abs(out.state - truth[k])) < 0.1
    # the scan frame is answered by the tracker's own fused estimate
    assert est.answers_scan and est.steps[0].iterations >= 1


def test_alarm_inflates_the_process_noise_of_that_frame():
    sc, st = short()
    Tracking.options = {"process_noise": 1e-4}
    try:
        est = Tracking(_setup(st))
    finally:
        Tracking.options = None
    assert est.tracker.transition == "random-walk"
    for k in range(3):
        fr = Frame(index=k, scan=0, pmu_values=st.pmu_values[k])
        if k == 2:
            object.__setattr__(fr, "alarm", True)
        (est.scan(fr, None) if k == 0 else est.frame(fr))
    assert est.steps[2].alarm and not est.steps[2].sudden_change
    np.testing.assert_allclose(est.steps[1].process_noise, 1e-4, rtol=1e-12)
    np.testing.assert_allclose(est.steps[2].process_noise, 1e-4 * est.tracker.alarm_inflation,
                               rtol=1e-15)


def test_gross_pmu_error_is_flagged_and_the_wind_onset_is_not():
    """A 20-sigma error on one PMU value at 1.5 s is flagged in that frame and left out;
    the wind onset (from 2 s) is taken for a change of state, never for bad data."""
    sc, st = short()
    est = Tracking(_setup(st))
    scans = set(int(f) for f in st.scada_frames)
    k_bad, col = int(1.5 * sc.rate) + 1, 5
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    for k in range(st.n_frames):
        pm = st.pmu_values[k].copy()
        if k == k_bad:
            pm[col] += 20 * st.pmu.sigma[col]
        fr = Frame(index=k, scan=st.last_scan(k), pmu_values=pm)
        out = est.scan(fr, None) if k in scans else est.frame(fr)
        if k == k_bad:
            # left out: the estimate stays within the clean frames' error of the truth
            assert np.max(np.abs(out.state - truth[k])) < 0.01
    ns = len(st.scada)
    flags = np.array([s.flagged[ns:] for s in est.steps])
    assert flags[k_bad, col] and flags[k_bad].sum() == 1
    onset = (sc.t >= 2.0) & (sc.t < 2.5)
    assert not flags[onset].any()
    assert flags.sum() == 1      # no false flag in the 90 clean frames


def test_default_options_follow_the_form_auto_would_choose():
    """The consistency options (dense only) up to AUTO_DENSE_MAX_N coordinates, the
    Tracker's own defaults beyond, where form="auto" is the information form."""
    import pmuse_opt as po
    small, large = po.load_case("case30"), po.load_case("case118")
    assert 2 * small.n_bus <= AUTO_DENSE_MAX_N < 2 * large.n_bus
    assert default_options(small) == dict(CONSISTENCY_OPTIONS)
    assert default_options(large) == {}
    # the large network's tracker is then built in the information form
    lay = po.synthesize(large, np.ones(large.n_bus, complex), po.Plan(pmu=(1, 10)))
    assert Tracker(large, lay, **default_options(large)).form == "information"


def test_options_that_are_not_a_mapping_are_refused_by_name():
    sc, st = short()
    Tracking.options = ["transition", "trend"]
    try:
        with pytest.raises(ScenarioError, match="Tracking.options"):
            Tracking(_setup(st))
    finally:
        Tracking.options = None
