"""Largest Lyapunov exponent (Rosenstein et al. 1993) against literature values."""

import numpy as np
import pytest

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import lyapunov_exponent


def test_henon_exponent(henon):
    # largest exponent of the Hénon map (a = 1.4, b = 0.3): 0.419 per iteration
    res = lyapunov_exponent(henon, dim=2)
    np.testing.assert_allclose(res.value, 0.419, atol=0.01)  # measured 0.417


def test_logistic_exponent_is_ln2(logistic):
    # r = 4 is conjugate to the tent map: exponent ln 2 exactly
    res = lyapunov_exponent(logistic, dim=1)
    np.testing.assert_allclose(res.value, np.log(2.0), atol=0.002)  # measured 0.6930


def test_lorenz_exponent_characterisation(lorenz):
    """Characterisation: the largest exponent of Lorenz (10, 28, 8/3) is 0.906 per time unit;
    Rosenstein's estimate at n = 10 000 reaches 0.857 here and 0.82-0.92 over five initial
    conditions (``benchmarks/monitor.py --fit-ranges``): the bound is that spread."""
    x, lag = lorenz
    res = lyapunov_exponent(x, dim=3, lag=lag, dt=0.01)
    np.testing.assert_allclose(res.value, 0.906, atol=0.1)
    # the automatic rule skipped the initial transient (0.25-0.5 time units)
    assert res.fit_range[0] * 0.01 >= 0.25


def test_lorenz_fit_from_zero_overestimates(lorenz):
    # pitfall: the divergence curve rises faster than 0.906 in its initial transient
    # (slope over the first 0.25 time units in benchmarks/monitor.py --fit-ranges)
    x, lag = lorenz
    res = lyapunov_exponent(x, dim=3, lag=lag, dt=0.01, fit_range=(0, 100))
    assert res.value > 1.0


def test_exponent_scales_with_dt(henon):
    a = lyapunov_exponent(henon[:4000], dim=2)
    b = lyapunov_exponent(henon[:4000], dim=2, dt=0.5)
    np.testing.assert_allclose(b.value, 2 * a.value, rtol=1e-12)
    assert a.fit_range == b.fit_range


def test_noisy_fixed_point_has_no_positive_exponent():
    # a stable AR(1) process contracts: neighbour distances do not grow exponentially
    rng = np.random.default_rng(4)
    x = np.empty(4000)
    x[0] = 0.0
    for i in range(1, x.size):
        x[i] = 0.5 * x[i - 1] + 1e-3 * rng.standard_normal()
    res = lyapunov_exponent(x, dim=2, fit_range=(5, 15))
    assert abs(res.value) < 0.05
    auto = lyapunov_exponent(x, dim=2)  # no decade of divergence: the whole curve is fitted
    assert auto.fit_range == (1, auto.steps[-1])
    assert abs(auto.value) < 0.05


@pytest.mark.parametrize("kwargs, message", [
    ({"dim": 0}, "`dim` must be a positive integer; got 0"),
    ({"dim": 2, "dt": 0.0}, "`dt` must be a positive finite number; got 0.0"),
    ({"dim": 2, "horizon": 1}, "`horizon` must be an integer >= 2; got 1"),
    ({"dim": 2, "fit_range": (5, 3)}, "`fit_range` must be"),
])
def test_lyapunov_rejects_bad_input(henon, kwargs, message):
    with pytest.raises(MonitorError, match=message):
        lyapunov_exponent(henon[:1000], **kwargs)


def test_sine_periodic_on_the_sampling_grid_is_refused_not_given_a_positive_exponent():
    # sin(2 pi k / P) repeats every P samples only to rounding (1e-15 apart): each vector's
    # nearest neighbour is its repeat, the rounding grows at random, and the exponent came
    # out 0.04-0.13 per unit time (P = 15-200) where a sine has 0; the docstring's refusal
    # of a series periodic on the sampling grid now applies to it
    k = np.arange(6000)
    for P, dt in ((30, 1 / 30), (100, 0.01)):
        with pytest.raises(MonitorError, match="periodic on the sampling grid"):
            lyapunov_exponent(np.sin(2 * np.pi * k / P), dim=3, lag=P // 4, dt=dt)
    # the same sine off the grid (no repeats): exponent 0 (closed form), as before
    res = lyapunov_exponent(np.sin(2 * np.pi * k / (100 * 1.0137)), dim=3, lag=25, dt=0.01)
    assert abs(res.value) < 1e-3


def test_too_short_series_is_named_not_a_skip_the_user_never_gave():
    # n = 12, dim 2: the default horizon is a quarter of the 11 delay vectors, 2, and the
    # refusal read "`skip` must be below horizon - 2 = 0; got 1" although no skip was passed
    x = np.random.default_rng(1).standard_normal(12)
    with pytest.raises(MonitorError, match=r"`x` is too short .*n = 12") as info:
        lyapunov_exponent(x, dim=2)
    assert "got 1" not in str(info.value)
    with pytest.raises(MonitorError, match=r"^`horizon` = 3 must exceed skip \+ 2 = 3"):
        lyapunov_exponent(np.random.default_rng(1).standard_normal(500), dim=2, horizon=3)
    with pytest.raises(MonitorError, match=r"`skip` must be below horizon - 2 = 18; got 30"):
        lyapunov_exponent(np.random.default_rng(1).standard_normal(500), dim=2, horizon=20,
                          skip=30)


def test_unresolved_divergence_is_flagged(lorenz, henon):
    """1 000 Lorenz samples are too few for the divergence curve to rise by a decade: the
    automatic rule falls back to the whole curve and its slope (0.16) is far from the
    literature's 0.906; the result says so.  Resolved: the 10 000-sample Lorenz series and
    Hénon (0.419); not resolved: white noise (no exponential divergence)."""
    x, lag = lorenz
    short = lyapunov_exponent(x[:1000], dim=3, lag=lag, dt=0.01)
    assert abs(short.value - 0.906) > 0.5 and not short.resolved
    assert lyapunov_exponent(x, dim=3, lag=lag, dt=0.01).resolved
    assert lyapunov_exponent(henon, dim=2).resolved
    noise = np.random.default_rng(0).standard_normal(2000)
    assert not lyapunov_exponent(noise, dim=3).resolved
    # a fit range the user gives is judged on its own start
    assert lyapunov_exponent(x, dim=3, lag=lag, dt=0.01, fit_range=(lag, 200)).resolved
