"""Delay embedding, mutual-information lag and false nearest neighbours."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import (
    autocorrelation_time,
    average_mutual_information,
    delay_embed,
    false_nearest_neighbours,
    mutual_information_lag,
)


@settings(max_examples=50, deadline=None)
@given(n=st.integers(5, 60), dim=st.integers(1, 5), lag=st.integers(1, 4), seed=st.integers(0, 999))
def test_delay_embed_rows_are_delayed_copies(n, dim, lag, seed):
    x = np.random.default_rng(seed).standard_normal(n)
    if n - (dim - 1) * lag < 1:
        with pytest.raises(MonitorError, match="`x` must have more than"):
            delay_embed(x, dim, lag)
        return
    X = delay_embed(x, dim, lag)
    assert X.shape == (n - (dim - 1) * lag, dim)
    for c in range(dim):
        np.testing.assert_array_equal(X[:, c], x[c * lag: c * lag + X.shape[0]])


@pytest.mark.parametrize("kwargs, message", [
    ({"dim": 0, "lag": 1}, "`dim` must be a positive integer; got 0"),
    ({"dim": 2, "lag": -1}, "`lag` must be a positive integer; got -1"),
    ({"dim": 2.5, "lag": 1}, "`dim` must be an integer >= 1; got 2.5"),
])
def test_delay_embed_rejects_bad_parameters(kwargs, message):
    with pytest.raises(MonitorError, match=message.replace("(", r"\(").replace(")", r"\)")):
        delay_embed(np.arange(10.0), **kwargs)


def test_delay_embed_rejects_non_finite_and_2d():
    with pytest.raises(MonitorError, match="sample 3 is nan"):
        delay_embed([0.0, 1.0, 2.0, np.nan], 1, 1)
    with pytest.raises(MonitorError, match="shape \\(2, 2\\)"):
        delay_embed(np.ones((2, 2)), 1, 1)


def test_mutual_information_at_lag_zero_is_histogram_entropy():
    x = np.random.default_rng(5).uniform(size=20_000)
    ami = average_mutual_information(x, 3, bins=8)
    p = np.bincount(np.minimum((x - x.min()) / np.ptp(x) * 8, 7).astype(int)) / x.size
    np.testing.assert_allclose(ami[0], -np.sum(p * np.log(p)), rtol=1e-12)
    # independent samples: only the histogram bias (bins - 1)^2 / (2 n) remains
    np.testing.assert_allclose(ami[1:], 49 / 40_000, atol=1e-3)


def test_mutual_information_lag_of_lorenz(lorenz):
    # first AMI minimum of Lorenz x at dt = 0.01 is about 0.16-0.18 time units
    _, lag = lorenz
    assert 14 <= lag <= 20


@pytest.mark.parametrize("value", [0.3, 0.5, 0.1, 0.0, -7.25])
def test_a_constant_series_has_no_autocorrelation_time_and_no_lag(value):
    # the constant's mean rounds (0.3 * n / n != 0.3): its 'autocorrelation' was rounding
    # noise, 228 for 0.3 and 1 for 0.5; the mutual information is 0 at every lag
    x = np.full(360, value)
    with pytest.raises(MonitorError, match="must not be constant"):
        autocorrelation_time(x)
    with pytest.raises(MonitorError, match="must not be constant"):
        mutual_information_lag(x)


def test_autocorrelation_time_of_ar1():
    # AR(1) with coefficient phi has autocorrelation phi^k: below 1/e at k > -1 / ln(phi)
    rng = np.random.default_rng(2)
    phi = 0.9
    x = np.empty(50_000)
    x[0] = 0.0
    e = rng.standard_normal(x.size)
    for i in range(1, x.size):
        x[i] = phi * x[i - 1] + e[i]
    expected = int(np.floor(-1 / np.log(phi))) + 1  # 10
    assert abs(autocorrelation_time(x) - expected) <= 1


def test_false_nearest_neighbours_henon_and_lorenz(henon, lorenz):
    # Kennel et al. (1992): Hénon embeds in 2, Lorenz in 3
    res_h = false_nearest_neighbours(henon[:5000], lag=1, max_dim=5)
    assert res_h.dim == 2
    assert res_h.fraction[0] > 0.5
    x, lag = lorenz
    res_l = false_nearest_neighbours(x[:6000], lag=lag, max_dim=5, theiler=lag)
    assert res_l.dim == 3
    assert res_l.fraction[1] > 0.02


def test_false_nearest_neighbours_white_noise_never_unfolds():
    x = np.random.default_rng(3).standard_normal(4000)
    res = false_nearest_neighbours(x, max_dim=4)
    assert np.all(res.fraction > 0.05)
