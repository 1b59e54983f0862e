"""fig9_data on a scenario of one's own: the SCADA interval of the change of voltage is the
one that contains the wind onset (Fig9.interval_frames), the error table is the mean of the
per-frame errors over the windows it names, runs of another scenario are refused, and the
"best" estimator is chosen among the windows' means."""

import numpy as np
import pytest

from pmuse_opt.errors import ScenarioError
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators
from pmuse_opt.scenarios.figures import fig9_data


@pytest.fixture(scope="module")
def own():
    # scans every 0.2 s (6 frames at 30 Hz), the wind on at 0.5 s: between the scans at 0.4 s
    # (frame 12) and 0.6 s (frame 18)
    sc = make_scenario("case14", t_end=1.2, rate=30.0, wind_bus=9, wind_on=0.5,
                       wind_off=0.9, seed=2)
    st = make_streams(sc, pmu=(2, 6, 9), scada_period=0.2, seed=3)
    run = run_estimators(st, names=["intuitive", "linear-update"], monitor_bus=9,
                         method="curvilinear")
    return sc, st, run


def test_interval_contains_the_wind_onset(own):
    sc, st, run = own
    f9 = fig9_data({"curvilinear": run}, sc, st)
    scans = sc.t[st.scada_frames]
    assert scans[2] == pytest.approx(0.4) and scans[3] == pytest.approx(0.6)
    k0, k1 = f9.interval_frames
    assert (k0, k1) == (int(st.scada_frames[2]), int(st.scada_frames[3])) == (12, 18)
    assert sc.t[k0] <= 0.5 < sc.t[k1]
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    den = np.linalg.norm(np.r_[np.ones(14), np.zeros(14)] - truth[12])
    np.testing.assert_allclose(f9.change_of_voltage["truth"],
                               np.linalg.norm(truth[12:18] - truth[12], axis=1) / den)
    # the windows of the table, from the per-frame errors
    t = sc.t
    err = np.linalg.norm(run.states["linear-update"] - truth, axis=1)
    row = f9.errors["linear-update"]
    for name, mask in (("before_wind", t < 0.5), ("wind_onset_2s", t >= 0.5),
                       ("wind_event", (t >= 0.5) & (t < 0.9)), ("after_wind", t >= 0.9)):
        assert row[name] == pytest.approx(err[mask].mean(), rel=1e-12), name


def test_wind_onset_before_the_first_scan_is_refused():
    sc = make_scenario("case14", t_end=0.6, rate=30.0, wind_bus=9, wind_on=-0.5,
                       wind_off=0.3, seed=2)
    st = make_streams(sc, pmu=(2, 6, 9), scada_period=0.2, seed=3)
    run = run_estimators(st, names=["intuitive"], monitor_bus=9, method="curvilinear")
    with pytest.raises(ScenarioError, match="no SCADA scan at or before the wind onset"):
        fig9_data({"curvilinear": run}, sc, st)


def test_runs_of_another_scenario_are_refused(own):
    """The change of voltage takes the truth of `scenario`, the error table each run's own:
    a run over another scenario's streams mixed two truths without a word."""
    sc, st, run = own
    other = make_scenario("case14", t_end=1.2, rate=30.0, wind_bus=9, wind_on=0.5,
                          wind_off=0.9, wind_mw=80.0, seed=7)
    with pytest.raises(ScenarioError, match="`streams` were not made from `scenario`"):
        fig9_data({"curvilinear": run}, other, st)
    st_other = make_streams(other, pmu=(2, 6, 9), scada_period=0.2, seed=3)
    with pytest.raises(ScenarioError, match=r"`runs\['curvilinear'\]` ran over other streams"):
        fig9_data({"curvilinear": run}, other, st_other)
    # the same scenario and streams made again are the same data
    again = make_scenario("case14", t_end=1.2, rate=30.0, wind_bus=9, wind_on=0.5,
                          wind_off=0.9, seed=2)
    f9 = fig9_data({"curvilinear": run}, again, make_streams(again, pmu=(2, 6, 9),
                                                              scada_period=0.2, seed=3))
    assert f9.interval_frames == (12, 18)


def test_best_estimator_ignores_windows_a_run_did_not_estimate(own):
    """A run started after the wind onset has no mean in the onset and event windows (NaN):
    the "best" was then the first estimator of the dict, whichever it was."""
    sc, st, _ = own
    for names in (["intuitive", "linear-update"], ["linear-update", "intuitive"]):
        late = run_estimators(st, names=names, monitor_bus=9, method="curvilinear", start=24)
        s = fig9_data({"curvilinear": late}, sc, st).summary()
        assert all(np.isnan(e["wind_onset_2s"]) for e in s["estimator_errors"].values())
        assert s["best_at_wind_onset"] is None and s["best_during_wind_event"] is None
    # where the windows have means, the best is the smallest one
    _, _, run = own
    s = fig9_data({"curvilinear": run}, sc, st).summary()
    errs = s["estimator_errors"]
    truth = np.concatenate([sc.V.real, sc.V.imag], 1)
    mean = {n: np.linalg.norm(run.states[n] - truth, axis=1)[(sc.t >= 0.5) & (sc.t < 0.9)].mean()
            for n in errs}
    assert s["best_during_wind_event"] == min(mean, key=mean.get)


def test_onset_at_a_scan_starts_the_interval_at_that_scan():
    """The wind on at 0.4 s, the scan at frame 12: the interval is [12, 18) (the scan at the
    onset, v0 its truth), not the interval before it."""
    sc = make_scenario("case14", t_end=1.2, rate=30.0, wind_bus=9, wind_on=0.4,
                       wind_off=0.9, seed=2)
    st = make_streams(sc, pmu=(2, 6, 9), scada_period=0.2, seed=3)
    run = run_estimators(st, names=["intuitive"], monitor_bus=9, method="curvilinear")
    f9 = fig9_data({"curvilinear": run}, sc, st)
    assert sc.t[st.scada_frames[2]] == pytest.approx(0.4)
    assert f9.interval_frames == (12, 18)


def test_runs_over_other_scans_of_the_scenario_are_refused(own):
    """The same scenario with scans every 0.4 s: the run's scans are not those of `streams`."""
    sc, st, run = own
    other = make_streams(sc, pmu=(2, 6, 9), scada_period=0.4, seed=3)
    with pytest.raises(ScenarioError, match=r"`runs\['curvilinear'\]` ran over other streams"):
        fig9_data({"curvilinear": run}, sc, other)
