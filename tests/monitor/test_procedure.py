"""Streaming situational-awareness procedure (paper §IV.B) and the SCADA weight factor."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import MonitorState, SituationalAwareness, scada_weight
from pmuse_opt.monitor.synthetic import regime_change_stream

N_TRIALS = 50
MAX_DELAY = 8.0  # s; measured over seeds 0-49: median 3.5 s, max 6.5 s


def _run(stream, **kwargs):
    monitor = SituationalAwareness(**kwargs)
    states = [monitor.update(t, v, scada=(i % 60 == 0))
              for i, (t, v) in enumerate(zip(stream.t, stream.values))]
    return monitor, states


@pytest.fixture(scope="module")
def change_runs():
    return [(s, _run(s)[1]) for s in (regime_change_stream(seed) for seed in range(N_TRIALS))]


@pytest.fixture(scope="module")
def stationary_runs():
    return [_run(regime_change_stream(seed, change_time=None))[1]
            for seed in range(1000, 1000 + N_TRIALS)]


def test_detects_regime_change_within_delay(change_runs):
    # noisy 0.4-0.6 Hz oscillation -> Lorenz chaos at t = 20 s, 30 Hz, 50 seeds
    detected = 0
    for stream, states in change_runs:
        alarms = [s.t for s in states if s.alarm and s.t >= stream.change_time]
        if alarms and alarms[0] - stream.change_time <= MAX_DELAY:
            detected += 1
    assert detected >= 48  # measured 50 / 50


def test_no_alarm_on_stationary_segments(change_runs, stationary_runs):
    pre_change = sum(any(s.alarm and s.t < stream.change_time for s in states)
                     for stream, states in change_runs)
    stationary = sum(any(s.alarm for s in states) for states in stationary_runs)
    assert pre_change + stationary <= 1  # measured 0 / 100 segments


def _exponent_medians(change_runs):
    medians = []
    for stream, states in change_runs:
        e = [s.exponent for s in states if s.t > stream.change_time and np.isfinite(s.exponent)]
        if e:
            medians.append(np.median(e))
    return np.asarray(medians)


def test_exponent_after_chaotic_change_is_positive(change_runs):
    medians = _exponent_medians(change_runs)
    assert medians.size >= 48
    assert np.mean(medians > 0) >= 0.95  # measured 50 / 50


def test_exponent_after_chaotic_change_magnitude_characterisation(change_runs):
    """Characterisation: Lorenz has 0.906 per time unit, 0.9 time units per second of stream,
    so 0.815 per second.  The monitor's estimate (a 300-sample window of the noisy stream)
    reaches a median of 0.63 /s over the 50 seeds (5-95 %: 0.43-0.87): it underestimates by
    about a quarter; the bounds hold it to that."""
    medians = _exponent_medians(change_runs)
    assert 0.5 * 0.815 <= np.median(medians) <= 0.815


def test_periods_follow_the_procedure(change_runs):
    stream, states = change_runs[0]
    first = next(i for i, s in enumerate(states) if s.alarm)
    assert all(s.period == 3 and np.isnan(s.exponent) for s in states[:first])
    assert states[first].tau_init == states[first].t
    assert states[first].period == 2
    known = next(i for i in range(first, len(states)) if np.isfinite(states[i].exponent))
    assert all(s.period == 2 for s in states[first:known])
    for s in states[known:]:
        if s.n_events > states[first].n_events:
            break
        assert s.period == (1 if s.exponent > 0 else 3)
        np.testing.assert_allclose(
            s.weight, scada_weight(s.scada_age, s.exponent), rtol=1e-12)


def test_weight_uses_the_scada_age(change_runs):
    _, states = change_runs[1]
    ages = np.array([s.scada_age for s in states])
    np.testing.assert_allclose(ages.max(), 59 / 30, rtol=1e-9)  # SCADA every 2 s in _run
    assert all(0 < s.weight <= 1 for s in states)


def test_monitor_state_is_frozen():
    state = SituationalAwareness().update(0.0, 1.0)
    assert isinstance(state, MonitorState)
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.period = 1


def test_update_rejects_bad_samples():
    monitor = SituationalAwareness()
    monitor.update(1.0, 0.0)
    with pytest.raises(MonitorError, match="`t` must increase strictly; got 1.0 after 1.0"):
        monitor.update(1.0, 0.5)
    with pytest.raises(MonitorError, match="`value` must be a finite real number; got nan"):
        monitor.update(2.0, float("nan"))


@pytest.mark.parametrize("kwargs, message", [
    ({"dim": 0}, "`dim` must be a positive integer; got 0"),
    ({"window": 10}, "`window` must be an integer >= 30; got 10"),
    ({"radii": (2.0, 0.2)}, "`radii` must be"),
    ({"baseline_rate": -1.0}, "`baseline_rate` must be a non-negative finite number; got -1.0"),
])
def test_monitor_rejects_bad_parameters(kwargs, message):
    with pytest.raises(MonitorError, match=message.replace("(", r"\(").replace(")", r"\)")):
        SituationalAwareness(**kwargs)


@settings(max_examples=100, deadline=None)
@given(age=st.floats(0, 1e3), exponent=st.floats(-5, 5), baseline=st.floats(0, 1))
def test_scada_weight_is_a_decreasing_factor(age, exponent, baseline):
    w = scada_weight(age, exponent, baseline_rate=baseline)
    assert 0 < w <= 1
    assert scada_weight(age + 1.0, exponent, baseline_rate=baseline) <= w
    # a positive exponent never decays slower than the baseline (step 5 vs step 4)
    assert w <= scada_weight(age, -1.0, baseline_rate=baseline)


def test_scada_weight_formula():
    # ||delta(t)|| ~ ||delta_0|| e^{lambda t}: weight exp(-lambda age) for lambda > 0
    np.testing.assert_allclose(scada_weight(5.88, 0.17), np.exp(-1.0), rtol=1e-3)
    np.testing.assert_allclose(scada_weight(10.0, -0.3, baseline_rate=0.01), np.exp(-0.1))
    np.testing.assert_allclose(scada_weight(10.0, None, pending_rate=0.05), np.exp(-0.5))
    np.testing.assert_allclose(scada_weight([0.0, 1.0], 1.0), [1.0, np.exp(-1.0)])
    assert scada_weight(1e6, 10.0, min_weight=1e-8) == 1e-8


@pytest.mark.parametrize("args, message", [
    ((-1.0, 0.1), "`age` must be finite and non-negative; got -1.0"),
    ((1.0, "x"), "`exponent` must be a finite real number, None or NaN; got 'x'"),
    ((1.0, float("inf")), "`exponent` must be a finite real number, None or NaN; got inf"),
])
def test_scada_weight_rejects_bad_input(args, message):
    with pytest.raises(MonitorError, match=message):
        scada_weight(*args)


def test_a_flat_start_gives_nan_dimensions_not_an_error():
    # a stream whose first window is constant (a held value) used to raise
    # "`x` must not be constant" from update(); the lag is calibrated once the signal moves
    s = regime_change_stream(0)
    m = SituationalAwareness(window=120, every=6, min_history=6, persistence=2)
    flat = [m.update(i / 30, 1.0) for i in range(150)]
    assert all(np.isnan(st.dimension) for st in flat) and not any(st.alarm for st in flat)
    assert m.lag is None
    states = [m.update(10.0 + t, float(v)) for t, v in zip(s.t, s.values)]
    assert m.lag is not None and np.isfinite(states[-1].dimension)


@pytest.mark.parametrize("window, dim", [(300, 30), (60, 10)])
def test_automatic_lag_too_long_for_the_window_is_refused(window, dim):
    # The constructor refuses explicit lag/theiler that leave fewer than theiler + 10 delay
    # vectors in a window; the automatic ones used to be accepted, and every dimension was
    # then NaN: no alarm through a sine -> Lorenz change (window 300, dim 30: lag 9,
    # theiler 30, 300 - 29 * 9 = 39 < 40 delay vectors).
    from pmuse_opt.monitor import mutual_information_lag
    from pmuse_opt.monitor.dimension import _default_theiler

    stream = regime_change_stream(0)
    first = stream.values[:window]
    lag = mutual_information_lag(first, max_lag=max(2, window // 10))
    theiler = _default_theiler(first, dim, lag)
    assert window - (dim - 1) * lag < theiler + 10  # the case: closed-form vector count
    with pytest.raises(MonitorError, match="`window`"):
        SituationalAwareness(window=window, dim=dim, lag=lag, theiler=theiler)
    monitor = SituationalAwareness(window=window, dim=dim)
    with pytest.raises(MonitorError, match=f"`window` = {window} is too short"):
        for i, (t, v) in enumerate(zip(stream.t, stream.values)):
            monitor.update(t, v)
            assert i < window, "no MonitorError by the first full window"
    assert i == window - 1
