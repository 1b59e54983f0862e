"""The significance rule of step 2 (:class:`pmuse_opt.monitor.alarm.AlarmRule`) and its options.

References: the Markov chain of a streak of exceedances (expected hitting time by a linear
solve), Gaussian tail probabilities (scipy.stats.norm), the paper rule written out by hand
(the implementation before the options existed), and hand-built step sequences.
"""

import numpy as np
import pytest
from scipy.stats import norm

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import SituationalAwareness
from pmuse_opt.monitor.alarm import AlarmRule, expected_tests_to_alarm
from pmuse_opt.monitor.synthetic import regime_change_stream


def _paper_rule(values, z_threshold=5.0, min_change=0.25, persistence=3, min_history=10):
    """Alarm indices of the rule as SituationalAwareness._significant was written before the
    calibration options (history reset after each alarm, as the monitor does)."""
    history, streak, alarms = [], 0, []
    for i, d in enumerate(values):
        if len(history) < min_history:
            history.append(d)
            continue
        hist = np.asarray(history)
        ref = float(np.median(hist))
        scale = 1.4826 * float(np.median(np.abs(hist - ref)))
        if abs(d - ref) > max(z_threshold * scale, min_change):
            streak += 1
        else:
            streak = 0
            history.append(d)
        if streak >= persistence:
            alarms.append(i)
            history, streak = [], 0
    return alarms


def _alarms(rule, values):
    out = []
    for i, d in enumerate(values):
        if rule.test(float(d)):
            out.append(i)
            rule.reset()
    return out


def _hitting_time(p, q, k):
    """Expected tests from an empty streak to k consecutive exceedances: solve the chain
    E_0 = 1 + p E_1 + (1 - p) E_0,  E_j = 1 + q E_{j+1} + (1 - q) E_0,  E_k = 0."""
    a = np.zeros((k, k))
    b = np.ones(k)
    for j in range(k):
        a[j, j] += 1.0
        a[j, 0] -= 1.0 - (p if j == 0 else q)
        if j + 1 < k:
            a[j, j + 1] -= p if j == 0 else q
    return float(np.linalg.solve(a, b)[0])


@pytest.mark.parametrize("kwargs", [
    {}, dict(z_threshold=2.0, min_change=0.05, persistence=2, min_history=6),
    dict(z_threshold=3.0, min_change=0.0, persistence=1, min_history=4),
])
def test_defaults_are_the_paper_rule(kwargs):
    rng = np.random.default_rng(3)
    # a noisy level with shifts of +-1.5, so that both branches and the resets are exercised
    values = rng.normal(0, 0.1, 1000) + np.repeat(np.cumsum(rng.choice([-1.5, 1.5], 20)), 50)
    assert _alarms(AlarmRule(**kwargs), values) == _paper_rule(values, **kwargs)
    assert len(_paper_rule(values, **kwargs)) >= 5


@pytest.mark.parametrize("p, q, k", [(0.1, 0.1, 1), (0.05, 0.05, 2), (0.1336, 0.3173, 2),
                                     (0.2, 0.5, 4), (0.3, 1.0, 3)])
def test_expected_tests_to_alarm_solves_the_chain(p, q, k):
    np.testing.assert_allclose(expected_tests_to_alarm(p, q, k), _hitting_time(p, q, k),
                               rtol=1e-12)


def test_expected_tests_to_alarm_matches_a_simulation():
    # streak of Bernoulli exceedances (p to start, q to continue), 4000 alarms: SE 1.6 %
    rng = np.random.default_rng(11)
    p, q, k, n_alarms = 0.2, 0.5, 3, 4000
    u = rng.random(400_000)
    streak, count, tests = 0, 0, []
    for x in u:
        count += 1
        streak = streak + 1 if x < (q if streak else p) else 0
        if streak == k:
            tests.append(count)
            streak, count = 0, 0
            if len(tests) == n_alarms:
                break
    assert len(tests) == n_alarms
    np.testing.assert_allclose(np.mean(tests), expected_tests_to_alarm(p, q, k), rtol=0.07)


@pytest.mark.parametrize("persistence, hysteresis", [(2, 1.0), (3, 2 / 3)])
def test_false_alarm_rate_on_white_noise_is_the_predicted_one(persistence, hysteresis):
    """Independent N(0, 1) estimates, threshold in units of the warm-up's scale s_w (measured
    here with numpy on the first 2000 estimates): p = P(|Z| > z s_w), q = P(|Z| > h z s_w)
    and one alarm every min_history + E_0 estimates.  About 250 alarms per case: Poisson
    standard error 6.3 %; the centre (median of >= 100 accepted estimates, sd 0.125) biases
    the rate by a few per cent (second order in its error); tolerance 15 % (three seeds of
    each case came within 4 %)."""
    z, warmup, min_history = 1.5, 2000, 100
    p_nominal = 2 * norm.sf(z)
    q_nominal = 2 * norm.sf(hysteresis * z)
    e0 = _hitting_time(p_nominal, q_nominal, persistence)
    n = warmup + int(250 * (min_history + e0))
    x = np.random.default_rng(100 + persistence).standard_normal(n)
    w = x[:warmup]
    s_w = 1.4826 * np.median(np.abs(w - np.median(w)))
    rule = AlarmRule(z_threshold=z, min_change=0.0, persistence=persistence,
                     min_history=min_history, hysteresis=hysteresis, scale="warmup",
                     warmup_history=warmup)
    alarms = _alarms(rule, x)
    np.testing.assert_allclose(rule.warmup_scale, s_w, rtol=1e-12)
    p, q = 2 * norm.sf(z * s_w), 2 * norm.sf(hysteresis * z * s_w)
    # the first cycle starts testing at once (the warm-up filled the history)
    predicted = 1 + (n - warmup - _hitting_time(p, q, persistence)) \
        / (min_history + _hitting_time(p, q, persistence))
    assert all(a >= warmup for a in alarms)
    np.testing.assert_allclose(len(alarms), predicted, rtol=0.15)


@pytest.mark.parametrize("persistence", [1, 2, 3, 4])
@pytest.mark.parametrize("hysteresis", [1.0, 0.5])
def test_a_step_is_alarmed_persistence_minus_one_estimates_after_it(persistence, hysteresis):
    rng = np.random.default_rng(persistence)
    values = np.concatenate([rng.normal(1.2, 0.01, 40), rng.normal(2.2, 0.01, 10)])
    rule = AlarmRule(persistence=persistence, hysteresis=hysteresis)
    assert _alarms(rule, values) == [40 + persistence - 1]


def test_hysteresis_continues_a_streak_below_the_starting_threshold():
    # history at exactly 1.0 (MAD 0): the threshold is min_change = 0.25; one estimate 0.5
    # above starts a streak; 0.2 above continues it only if 0.2 > h * 0.25
    values = [1.0] * 10 + [1.5, 1.2, 1.2]
    assert _alarms(AlarmRule(persistence=3, hysteresis=1.0), values) == []
    assert _alarms(AlarmRule(persistence=3, hysteresis=0.7), values) == [12]
    assert _alarms(AlarmRule(persistence=3, hysteresis=0.9), values) == []  # 0.2 < 0.225


def test_warmup_history_delays_the_first_test():
    values = np.r_[np.full(10, 1.0), np.full(30, 3.0)]  # a step right after min_history
    assert _alarms(AlarmRule(min_history=10), values) == [12]
    # with a warm-up of 30 estimates the step is part of the warm-up's history: its median
    # is 3.0 by then and nothing is tested before estimate 30
    assert _alarms(AlarmRule(min_history=10, warmup_history=30), values) == []


def test_warmup_scale_sets_the_threshold():
    a = 0.1
    warm = np.tile([1.0 - a, 1.0 + a], 10)  # median 1, MAD a: s_w = 1.4826 a
    s_w = 1.4826 * a
    for factor, alarmed in ((1.01, True), (0.99, False)):
        rule = AlarmRule(z_threshold=3.0, min_change=0.0, persistence=1, min_history=10,
                         scale="warmup", warmup_history=20)
        for d in warm:
            assert not rule.test(float(d))
        np.testing.assert_allclose(rule.warmup_scale, s_w, rtol=1e-12)
        assert rule.test(1.0 + factor * 3.0 * s_w) is alarmed
    # kept after an alarm: the refilled history (MAD 0) does not replace it
    rule.reset()
    for _ in range(10):
        assert not rule.test(1.0)
    assert rule.test(1.0 + 1.01 * 3.0 * s_w)


def test_monitor_alarm_delay_grows_by_one_stride_per_persistence():
    """A noisy oscillation turning into Lorenz chaos: the dimension estimates exceed from the
    first window that shows the change on; each extra required exceedance costs one stride
    (``every`` samples), the delay stated in the docstring of pmuse_opt.monitor.alarm."""
    s = regime_change_stream(4)
    every = 15
    first = []
    for k in (1, 2, 3, 4):
        m = SituationalAwareness(persistence=k, every=every)
        first.append(next(t for t, v in zip(s.t, s.values) if m.update(t, v).alarm))
    assert first[0] >= s.change_time
    np.testing.assert_allclose(np.diff(first), every / 30.0, atol=1e-9)


@pytest.mark.parametrize("kwargs, message", [
    ({"hysteresis": 0.0}, "`hysteresis` must be a finite real number in (0, 1]; got 0.0"),
    ({"hysteresis": 1.5}, "`hysteresis` must be a finite real number in (0, 1]; got 1.5"),
    ({"hysteresis": True}, "`hysteresis` must be a finite real number in (0, 1]; got True"),
    ({"hysteresis": "0.5"}, "`hysteresis` must be a finite real number in (0, 1]; got '0.5'"),
    ({"scale": "mad"}, "`scale` must be one of ('history', 'warmup'); got 'mad'"),
    ({"scale": None}, "`scale` must be one of ('history', 'warmup'); got None"),
    ({"warmup_history": 5}, "`warmup_history` must be an integer >= 10; got 5"),
    ({"warmup_history": 20.0}, "`warmup_history` must be an integer >= 10; got 20.0"),
    ({"min_history": 6, "warmup_history": 3}, "`warmup_history` must be an integer >= 6; got 3"),
])
def test_bad_options_are_refused_by_rule_and_monitor(kwargs, message):
    pattern = message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")
    with pytest.raises(MonitorError, match=pattern):
        AlarmRule(**kwargs)
    with pytest.raises(MonitorError, match=pattern):
        SituationalAwareness(**kwargs)


@pytest.mark.parametrize("args, message", [
    ((0.0, 0.5, 2), "`p` must be a finite real number in (0, 1]; got 0.0"),
    ((0.5, 1.5, 2), "`q` must be a finite real number in (0, 1]; got 1.5"),
    ((0.5, 0.5, 0), "`persistence` must be a positive integer; got 0"),
])
def test_expected_tests_to_alarm_refuses_bad_input(args, message):
    with pytest.raises(MonitorError, match=message.replace("(", r"\(").replace("]", r"\]")):
        expected_tests_to_alarm(*args)
