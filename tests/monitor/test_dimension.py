"""Correlation sum (eq. (1)) and Grassberger–Procaccia dimension against literature values."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist, squareform

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import correlation_dimension, correlation_sum, delay_embed
from pmuse_opt.monitor.synthetic import henon_series


def _brute_force_csum(x, radii, dim, lag, theiler):
    X = delay_embed(x, dim, lag)
    D = squareform(pdist(X))
    i, j = np.triu_indices(X.shape[0], k=theiler + 1)
    d = D[i, j]
    return np.array([np.mean(d <= r) for r in radii])


@settings(max_examples=40, deadline=None)
@given(n=st.integers(30, 120), dim=st.integers(1, 4), lag=st.integers(1, 3),
       theiler=st.integers(0, 8), seed=st.integers(0, 10_000))
def test_correlation_sum_matches_brute_force(n, dim, lag, theiler, seed):
    x = np.random.default_rng(seed).standard_normal(n)
    radii = np.array([0.1, 0.3, 0.7, 1.5, 3.0, 10.0])
    np.testing.assert_allclose(correlation_sum(x, radii, dim=dim, lag=lag, theiler=theiler),
                               _brute_force_csum(x, radii, dim, lag, theiler), rtol=0, atol=1e-12)


def test_correlation_sum_is_one_beyond_the_diameter():
    x = np.random.default_rng(0).uniform(size=500)
    np.testing.assert_allclose(correlation_sum(x, [10.0], dim=3, lag=2, theiler=5), [1.0])


def test_near_diagonal_pairs_on_a_radius_are_subtracted_as_the_tree_counted_them():
    # ramp 0.1 k, dim 2, theiler 1: the allowed pairs (offset >= 2) are 0.2 sqrt(2) (j - i)
    # apart, so C = 0 below 0.28 and C(0.3) = 47 / 1128 (the 47 pairs at offset 2 of the 49
    # vectors, out of 48 * 47 / 2 allowed ones); the offset-1 pairs (excluded) lie on the
    # radius 0.1 sqrt(2), where a square root rounded some inside, a squared distance not:
    # C was -0.0035
    x = 0.1 * np.arange(50.0)
    c = correlation_sum(x, [0.1 * np.sqrt(2.0), 0.3], dim=2, lag=1, theiler=1)
    np.testing.assert_allclose(c, [0.0, 47 / 1128], rtol=0, atol=1e-15)


def test_henon_correlation_dimension(henon):
    # Grassberger & Procaccia (1983): D2 = 1.21 +- 0.01 for the Hénon attractor
    res = correlation_dimension(henon, dim=2)
    np.testing.assert_allclose(res.value, 1.21, atol=0.01)  # measured 1.212
    lo, hi = res.fit_range
    assert hi / lo >= 10 - 1e-9
    assert res.residual < 0.05


def test_henon_dimension_saturates_with_embedding(henon):
    # saturation: the estimate stays at D2 when the embedding grows (noise gains ~1 per
    # dimension, test_white_noise_dimension_does_not_saturate); 0.05 is the finite-n spread
    # at n = 6000 (measured 1.206, 1.230, 1.177 for dim 2, 3, 4)
    values = [correlation_dimension(henon[:6000], dim=d).value for d in (2, 3, 4)]
    np.testing.assert_allclose(values, 1.21, atol=0.05)


def test_lorenz_correlation_dimension_characterisation(lorenz):
    """Characterisation: Grassberger & Procaccia (1983) give D2 = 2.05 +- 0.01; at n = 10 000
    the automatic rule reaches 2.08 here and 2.00-2.11 over five initial conditions
    (``benchmarks/monitor.py --fit-ranges``), so the bound is that spread, not the reference's."""
    x, lag = lorenz
    res = correlation_dimension(x, dim=3, lag=lag)
    np.testing.assert_allclose(res.value, 2.05, atol=0.07)


def test_lorenz_fit_reaching_large_c_underestimates(lorenz):
    # pitfall: near the attractor's size log C bends (local slopes in benchmarks/monitor.py
    # --fit-ranges), so a fit that reaches C ~ 0.1 and beyond lands well below D2 = 2.05
    x, lag = lorenz
    res = correlation_dimension(x, dim=3, lag=lag, max_csum=1.0)
    big = res.radii[(res.csum > 0.05) & (res.csum < 0.5)]
    low = correlation_dimension(x, dim=3, lag=lag, radii=res.radii,
                                fit_range=(big[0], big[-1])).value
    assert low < 1.92


def test_white_noise_dimension_does_not_saturate():
    # for noise D2 follows the embedding dimension instead of saturating
    x = np.random.default_rng(7).standard_normal(5000)
    values = np.array([correlation_dimension(x, dim=d).value for d in range(1, 7)])
    assert np.all(np.diff(values) > 0.6)
    np.testing.assert_allclose(values[:3], [1, 2, 3], atol=0.1)
    assert values[-1] > 5.0


def test_fit_range_override_is_used(henon):
    res = correlation_dimension(henon, dim=2, fit_range=(1e-2, 1e-1))
    assert res.fit_range == (1e-2, 1e-1)
    r, c = res.radii, res.csum
    use = (r >= 1e-2) & (r <= 1e-1)
    slope = np.polyfit(np.log(r[use]), np.log(c[use]), 1)[0]
    np.testing.assert_allclose(res.value, slope, rtol=1e-12)


def test_dimension_result_is_frozen(henon):
    res = correlation_dimension(henon[:2000], dim=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.value = 0.0


@pytest.mark.parametrize("kwargs, message", [
    ({"dim": 0}, "`dim` must be a positive integer; got 0"),
    ({"dim": 2, "theiler": -1}, "`theiler` must be an integer >= 0; got -1"),
    ({"dim": 2, "radii": [0.1, 0.05]}, "`radii` must be an increasing"),
    ({"dim": 2, "fit_range": (1.0, 0.1)}, "`fit_range` must be"),
])
def test_correlation_dimension_rejects_bad_input(henon, kwargs, message):
    with pytest.raises(MonitorError, match=message):
        correlation_dimension(henon[:1000], **kwargs)


def test_correlation_dimension_rejects_constant_series():
    with pytest.raises(MonitorError, match="must not be constant"):
        correlation_dimension(np.ones(500), dim=2)


def test_quantised_series_is_not_fitted_on_the_coincidence_plateau():
    # Hénon rounded to 0.003 (846 levels): below the resolution C(eps) counts only coincident
    # delay vectors and is flat; the fit must stay on the scaling range (D2 = 1.21), not
    # return the plateau's slope 0.
    x = np.round(henon_series(6000) / 0.003) * 0.003
    res = correlation_dimension(x, dim=2)
    assert res.fit_range[0] >= 2 * 0.003 * (1 - 1e-9)
    np.testing.assert_allclose(res.value, 1.21, atol=0.05)


def test_too_few_usable_radii_is_refused_as_a_too_short_series():
    # white noise, n = 200, dim 2: two or three default radii hold 1000 pairs with C <= 0.1;
    # the automatic rule fits 4 at least and said "no window spans 0.230259 ...; the usable
    # range spans 0.230259", which names neither the series nor its length
    x = np.random.default_rng(0).standard_normal(200)
    with pytest.raises(MonitorError, match=r"fewer than 4 radii .*\(n = 200\) is too short"):
        correlation_dimension(x, dim=2)


def test_sine_periodic_on_the_sampling_grid_is_not_fitted_on_its_repeat_plateau():
    # sin(2 pi k / P) repeats its delay vectors every P samples (to rounding): C = 1/P is flat
    # from the smallest radius up to the spacing of the P distinct vectors, and the automatic
    # rule fitted that plateau, D2 = 4e-31 for P = 200, where a closed curve has D2 = 1.
    n, P = 10_000, 200
    k = np.arange(n)
    res = correlation_dimension(np.sin(2 * np.pi * k / P), dim=3, lag=P // 4)
    np.testing.assert_allclose(res.value, 1.0, atol=0.05)
    # reference: a sine of 141.42 samples per period (no repeats) gives 1 too
    ref = correlation_dimension(np.sin(2 * np.pi * k / (100 * np.sqrt(2))), dim=3, lag=35)
    np.testing.assert_allclose(ref.value, 1.0, atol=0.05)
    # P = 100: above the plateau less than a decade of radii is left; refused, not 0
    with pytest.raises(MonitorError, match="repeats its delay vectors"):
        correlation_dimension(np.sin(2 * np.pi * k[:8000] / 100), dim=3, lag=25)
