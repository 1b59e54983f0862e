"""``injection_buses``: an injection the case's tables do not list (the scenario's wind
turbine at a bus without load or generator) is not held at zero by ``hold_constant``."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.errors import ModelError
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.scenarios import make_scenario, make_streams
from pmuse_opt.scenarios.estimators import Frame, StreamSetup
from pmuse_opt.scenarios.estimators.tracking import Tracking
from pmuse_opt.tracking import CONSISTENCY_OPTIONS, Tracker, spec_rows

#: PMU buses of benchmarks/tracking.py's case57 streams (10 % of the buses, seed 0)
PMU57 = (16, 18, 29, 35, 46)


@pytest.fixture(scope="module")
def case57():
    return po.load_case("case57")


@pytest.fixture(scope="module")
def layout57(case57):
    V = po.solve_power_flow(case57).V
    return po.synthesize(case57, V, po.Plan(scada=True, pmu=PMU57), sigma=0.01,
                         rng=np.random.default_rng(0))


def _rows(net, bus):
    spec = spec_rows(net)
    return np.flatnonzero(np.isin(spec.kind, ("p_inj", "q_inj")) & (spec.bus == bus))


def test_a_listed_bus_is_not_held(case57, layout57):
    """Bus 4 of IEEE 57 has PD = QD = 0, no shunt and no generator in the case's tables (a
    zero-injection bus): held by default (no noise, no slope), identified from q_init (with
    the trend's slope prior q_init / tau) once listed; the other held rows stay held."""
    bus = np.asarray(case57.ppc["bus"])
    row4 = bus[bus[:, 0] == 4][0]
    assert not row4[2:6].any() and 4 not in np.asarray(case57.ppc["gen"])[:, 0]
    r4 = _rows(case57, 4)
    kw = dict(form="dense", transition="trend", q_init=1e-6, slope_horizon=2.0)
    held = Tracker(case57, layout57, **kw)
    free = Tracker(case57, layout57, injection_buses=[4], **kw)
    assert set(r4) <= set(held._held) and not set(r4) & set(free._held)
    assert set(free._held) == set(held._held) - set(r4)
    np.testing.assert_array_equal(held.d[r4], 0.0)
    # without the projection that holds them, their linearization error walks at q_min
    loose = Tracker(case57, layout57, project_held=False, **kw)
    np.testing.assert_array_equal(loose.d[r4], loose.q_min)
    np.testing.assert_array_equal(free.d[r4], 1e-6)
    n = free.n
    np.testing.assert_allclose(np.diag(free.Py)[n + r4], 1e-6 / 2.0, rtol=1e-12)
    assert not np.diag(held.Py)[n + r4].any()


@pytest.mark.parametrize("value, words", [
    (4, "sequence of bus ids"), ("4", "sequence of bus ids"), ([999], "got 999"),
    (np.array(4), "sequence of bus ids"), (np.array([[4]]), "sequence of bus ids"),
    ({4: "wind"}, "sequence of bus ids"), (None, "sequence of bus ids"),
    ([4.0], "got 4.0"), ([True], "got True")])
def test_injection_buses_are_validated(case57, layout57, value, words):
    with pytest.raises(ModelError, match=words):
        Tracker(case57, layout57, form="dense", injection_buses=value)


@pytest.fixture(scope="module")
def wind57(case57):
    """3 s of the scenario on IEEE 57 (the wind at bus 4 from 2 s), benchmarks/tracking.py's
    larger-case streams of seed 0."""
    sc = make_scenario(case57, t_start=0.0, t_end=3.0, wind_bus=4, seed=0)
    st = make_streams(sc, pmu=list(PMU57), seed=1)
    lay = MeasurementSet.concat([st.scada, st.pmu])
    setup = StreamSetup(streams=st, model=build_model(case57, lay), w_scada=1 / st.scada.sigma,
                        w_pmu=1 / st.pmu.sigma, method="curvilinear")
    return sc, st, setup


def test_options_naming_injection_buses_are_kept(wind57):
    _, _, setup = wind57
    Tracking.options = {"form": "dense", "injection_buses": ()}
    try:
        est = Tracking(setup)
    finally:
        Tracking.options = None
    assert est.tracker_options == {"form": "dense", "injection_buses": ()}
    assert set(_rows(setup.streams.scenario.net, 4)) <= set(est.tracker._held)


def test_scenario_tracker_follows_the_wind_at_a_zero_injection_bus(case57, wind57):
    """The scenario's wind (40 MW from 2 s) at bus 4 of IEEE 57: the "tracking" estimator
    lists it, and its estimate of P at bus 4 follows the power flow's (wind / base): RMS
    error over the last second under 0.1 p.u. (0.034 measured; the wind is 0.4 p.u.).  Held
    at zero (``injection_buses=()``) the RMS error is 0.35 p.u. (the wind put into the loads
    of buses 3, 5 and 6)."""
    sc, st, setup = wind57
    est = Tracking(setup)
    assert est.tracker_options == {**CONSISTENCY_OPTIONS, "injection_buses": (4,)}
    p4 = [i for i in _rows(case57, 4) if spec_rows(case57).kind[i] == "p_inj"][0]
    spec = build_model(case57, spec_rows(case57))
    scans = set(int(f) for f in st.scada_frames)
    err = []
    for k in range(st.n_frames):
        fr = Frame(index=k, scan=st.last_scan(k), pmu_values=st.pmu_values[k])
        out = est.scan(fr, None) if k in scans else est.frame(fr)
        if sc.t[k] >= 2.0:
            truth = np.concatenate([sc.V[k].real, sc.V[k].imag, [1.0]])
            np.testing.assert_allclose(spec.evaluate(truth)[p4], sc.wind_mw[k] / 100,
                                       atol=1e-6)   # the power flow's injection
            err.append(spec.evaluate(np.append(out.state, 1.0))[p4] - spec.evaluate(truth)[p4])
    assert np.sqrt(np.mean(np.square(err[-int(sc.rate):]))) < 0.1


@pytest.mark.parametrize("options", [{}, dict(CONSISTENCY_OPTIONS)], ids=["random walk",
                                                                           "closest variant"])
def test_held_rows_keep_no_noise_through_the_identification(wind57, options):
    """The held rows (zero injections, |V|^2 set points) have no process noise where the
    dense form's projection holds them, and keep none through the on-line identification of
    PMU frames, a scan (frame 60) and the wind's onset (2 s); without the projection they
    walk at q_min.  The other rows are identified (they move off their start)."""
    sc, st, setup = wind57
    lay = MeasurementSet.concat([st.scada, st.pmu])
    ns = len(st.scada)
    scans = set(int(f) for f in st.scada_frames)
    trackers = {held: Tracker(sc.net, lay, form="dense", injection_buses=(4,),
                              project_held=held, **options) for held in (True, False)}
    d0 = trackers[True].d.copy()
    v = np.full(len(lay), np.nan)
    for k in range(75):
        v[:ns] = st.scada_values[st.last_scan(k)] if k in scans else np.nan
        v[ns:] = st.pmu_values[k]
        for tr in trackers.values():
            tr.step(float(sc.t[k]), v)
        held = trackers[True]._held     # after every step: the scan's and the PMU frames'
        np.testing.assert_array_equal(trackers[True].d[held], 0.0)
        np.testing.assert_array_equal(trackers[False].d[held], trackers[False].q_min)
    free = np.setdiff1d(np.arange(trackers[True].n_noise), held)
    assert np.any(trackers[True].d[free] != d0[free])
