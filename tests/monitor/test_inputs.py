"""Input validation of every public entry point of the monitor (issue 22).

``correlation_dimension`` of a complex series used to discard the imaginary part silently
(numpy's cast to float). Every measure now refuses, with a :class:`MonitorError` naming the
argument, complex, non-finite, bool, object, string, masked, ragged and wrongly shaped
series, and checks its keyword arguments before any work: the tests that say "before any
work" replace the expensive kernel by a function that fails the test if it is called.
"""

import re

import numpy as np
import pytest

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor import (
    SituationalAwareness,
    autocorrelation_time,
    average_mutual_information,
    correlation_dimension,
    correlation_sum,
    delay_embed,
    false_nearest_neighbours,
    lyapunov_exponent,
    mutual_information_lag,
    scada_weight,
)
from pmuse_opt.monitor import dimension as dimension_module
from pmuse_opt.monitor import lyapunov as lyapunov_module

N = 400
GOOD = np.sin(0.37 * np.arange(N)) + 0.1 * np.random.default_rng(0).standard_normal(N)

# every entry point that takes a series ``x``, called with otherwise valid arguments
SERIES_FUNCTIONS = {
    "delay_embed": lambda x: delay_embed(x, 2, 1),
    "autocorrelation_time": lambda x: autocorrelation_time(x),
    "average_mutual_information": lambda x: average_mutual_information(x, 5),
    "mutual_information_lag": lambda x: mutual_information_lag(x),
    "false_nearest_neighbours": lambda x: false_nearest_neighbours(x, max_dim=3),
    "correlation_sum": lambda x: correlation_sum(x, [0.5, 1.0], dim=2, lag=1, theiler=2),
    "correlation_dimension": lambda x: correlation_dimension(x, dim=2),
    "lyapunov_exponent": lambda x: lyapunov_exponent(x, dim=2),
}

_masked = np.ma.masked_array(GOOD, mask=np.arange(N) == 7)
BAD_SERIES = {
    "complex": (GOOD * np.exp(0.3j), r"`x` must be real; got a complex array .*np\.abs\(z\)"),
    "complex, zero imaginary part": (GOOD.astype(complex), "`x` must be real; got a complex"),
    "complex list": ([complex(v, 1.0) for v in GOOD], "`x` must be real; got a complex"),
    "nan": (np.where(np.arange(N) == 5, np.nan, GOOD), "`x` must be finite; sample 5 is nan"),
    "inf": (np.where(np.arange(N) == 9, -np.inf, GOOD), "`x` must be finite; sample 9 is -inf"),
    "2-D": (np.column_stack([GOOD, GOOD]), r"`x` must be one-dimensional .*shape \(400, 2\)"),
    "column": (GOOD[:, None], r"`x` must be one-dimensional .*shape \(400, 1\)"),
    "0-D": (np.float64(1.0), r"`x` must be one-dimensional .*shape \(\)"),
    "empty": (GOOD[:0], "`x` must have at least"),
    "bool": (GOOD > 0, "`x` must be an array of real numbers; got a bool array"),
    "object": (np.array(list(GOOD), dtype=object), "`x` must be .*an object array"),
    "strings": ([str(v) for v in GOOD], "`x` must be an array of real numbers; got strings"),
    "a string": ("0.1 0.2 0.3", "`x` must be an array of real numbers; got '0.1"),
    "None": (None, "`x` must be an array of real numbers; got None"),
    "ragged": ([[1.0, 2.0], [3.0]] * 5, "`x` must be an array of real numbers"),
    "masked": (_masked, "`x` must not have masked samples; got 1 masked"),
    "datetimes": (np.arange(N).astype("datetime64[s]"), "`x` must be .*datetimes"),
}


@pytest.mark.parametrize("bad", BAD_SERIES, ids=list(BAD_SERIES))
@pytest.mark.parametrize("function", SERIES_FUNCTIONS, ids=list(SERIES_FUNCTIONS))
def test_every_measure_refuses_a_bad_series(function, bad):
    x, message = BAD_SERIES[bad]
    with pytest.raises(MonitorError, match=message):
        SERIES_FUNCTIONS[function](x)


@pytest.mark.parametrize("function", SERIES_FUNCTIONS, ids=list(SERIES_FUNCTIONS))
def test_every_measure_accepts_int_float32_and_lists(function):
    """The refusals above are not a refusal of everything but float64 arrays: the same
    series as float32, as a list and (rounded) as int gives the float64 result."""
    call = SERIES_FUNCTIONS[function]
    ints = np.round(100 * GOOD).astype(np.int64)
    for same, reference in ((GOOD.tolist(), GOOD), (ints, ints.astype(float)),
                            (GOOD.astype(np.float32), GOOD.astype(np.float32).astype(float))):
        a, b = call(same), call(reference)
        value = (lambda r: getattr(r, "value", getattr(r, "fraction", r)))
        np.testing.assert_allclose(np.asarray(value(a), dtype=float),
                                   np.asarray(value(b), dtype=float), rtol=0, atol=0)


def _forbid(monkeypatch, module, name):
    def fail(*args, **kwargs):
        raise AssertionError(f"{name} ran before the arguments were validated")
    monkeypatch.setattr(module, name, fail)


@pytest.mark.parametrize("kwargs, message", [
    ({"dim": 2.0}, "`dim` must be an integer >= 1; got 2.0"),
    ({"dim": True}, "`dim` must be an integer >= 1; got True"),
    ({"dim": "2"}, "`dim` must be an integer >= 1; got '2'"),
    ({"dim": 2, "lag": 0}, "`lag` must be a positive integer; got 0"),
    ({"dim": 2, "lag": 1.5}, "`lag` must be an integer >= 1; got 1.5"),
    ({"dim": 3, "lag": 300}, r"`x` must have more than \(dim - 1\) \* lag = 600 samples for "
                             r"`dim` = 3, `lag` = 300; got 400"),
    ({"dim": 2, "lag": 395}, "`x` must give at least 10 delay vectors; got 5"),
    ({"dim": 2, "theiler": 2.0}, "`theiler` must be an integer >= 0; got 2.0"),
    ({"dim": 2, "theiler": 395}, "`theiler` = 395 is too large: .* 399 delay vectors"),
    ({"dim": 2, "radii": [0.1, 1j]}, "`radii` must be real; got a complex"),
    ({"dim": 2, "radii": [True, False]}, "`radii` must be .*bool array"),
    ({"dim": 2, "radii": ["0.1", "1"]}, "`radii` must be .*strings"),
    ({"dim": 2, "radii": [0.1, -1.0]}, "`radii` must be a 1-D array of positive"),
    ({"dim": 2, "radii": [[0.1, 1.0]]}, "`radii` must be a 1-D array of positive"),
    ({"dim": 2, "radii": [0.1]}, "`radii` must be an increasing 1-D array of at least 2"),
    ({"dim": 2, "fit_range": 0.1}, r"`fit_range` must be a pair \(lo, hi\) of finite real"),
    ({"dim": 2, "fit_range": (0.1, 0.5, 1.0)}, "`fit_range` must be a pair .* got 3 items"),
    ({"dim": 2, "fit_range": "ab"}, "`fit_range` must be a pair"),
    ({"dim": 2, "fit_range": (0.1, 1j)}, "`fit_range` must be a pair .* got 1j"),
    ({"dim": 2, "fit_range": (True, 2.0)}, "`fit_range` must be a pair .* got True"),
    ({"dim": 2, "fit_range": (np.nan, 1.0)}, "`fit_range` must be a pair .* got nan"),
    ({"dim": 2, "fit_range": (0.0, 1.0)}, "`fit_range` must be .*0 < lo < hi"),
    ({"dim": 2, "fit_range": (1.0, 0.1)}, "`fit_range` must be .*lo < hi"),
    ({"dim": 2, "radii": [0.1, 0.2, 0.4], "fit_range": (1.0, 2.0)},
     "`fit_range` must cover at least 2 of the `radii`"),
    ({"dim": 2, "min_pairs": 0}, "`min_pairs` must be a positive integer; got 0"),
    ({"dim": 2, "min_pairs": 10.5}, "`min_pairs` must be an integer >= 1; got 10.5"),
    ({"dim": 2, "max_csum": 0.0}, r"`max_csum` must be a finite real number in \(0, 1\]"),
    ({"dim": 2, "max_csum": 1.5}, r"`max_csum` must be a finite real number in \(0, 1\]"),
    ({"dim": 2, "max_csum": np.nan}, "`max_csum` must be a finite real number"),
    ({"dim": 2, "min_decades": -1.0}, "`min_decades` must be a finite real number > 0"),
    ({"dim": 2, "min_decades": "1"}, "`min_decades` must be a finite real number > 0; got '1'"),
])
def test_correlation_dimension_checks_arguments_before_counting(monkeypatch, kwargs, message):
    _forbid(monkeypatch, dimension_module, "_pair_counts")
    with pytest.raises(MonitorError, match=message):
        correlation_dimension(GOOD, **kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({"radii": 1j}, "`radii` must be real; got a complex"),
    ({"radii": []}, "`radii` must be a non-empty"),
    ({"theiler": 399}, "`theiler` = 399 leaves no pair: .* 399 delay vectors"),
    ({"theiler": True}, "`theiler` must be an integer >= 0; got True"),
    ({"lag": 400}, "`x` must have more than"),
])
def test_correlation_sum_checks_arguments_before_counting(monkeypatch, kwargs, message):
    _forbid(monkeypatch, dimension_module, "_pair_counts")
    args = {"radii": [0.5, 1.0], "dim": 2, "lag": 1, "theiler": 2} | kwargs
    radii = args.pop("radii")
    with pytest.raises(MonitorError, match=message):
        correlation_sum(GOOD, radii, **args)


@pytest.mark.parametrize("kwargs, message", [
    ({"dt": "0.1"}, "`dt` must be a positive finite number; got '0.1'"),
    ({"dt": True}, "`dt` must be a positive finite number; got True"),
    ({"dt": 1j}, "`dt` must be a positive finite number; got 1j"),
    ({"dt": np.inf}, "`dt` must be a positive finite number; got inf"),
    ({"dt": -0.1}, "`dt` must be a positive finite number; got -0.1"),
    ({"lag": 2.0}, "`lag` must be an integer >= 1; got 2.0"),
    ({"lag": 400}, r"`x` must have more than \(dim - 1\) \* lag = 400 samples"),
    ({"theiler": -2}, "`theiler` must be an integer >= 0; got -2"),
    ({"theiler": 500}, "`x` is too short for `horizon` = .* and `theiler` = 500"),
    ({"horizon": 2.5}, "`horizon` must be an integer >= 2; got 2.5"),
    ({"horizon": 10**6}, "`x` is too short for `horizon` = 1000000"),
    ({"fit_range": (1.5, 3)}, r"`fit_range` must be a pair \(lo, hi\) of integers; got 1.5"),
    ({"fit_range": (2, 3, 4)}, "`fit_range` must be a pair .* got 3 items"),
    ({"fit_range": 3}, "`fit_range` must be a pair"),
    ({"fit_range": (-1, 3)}, "`fit_range` must be .*0 <= k_lo < k_hi"),
    ({"fit_range": (3, 3)}, "`fit_range` must be .*lo < hi"),
    ({"fit_range": (0, 10**6)}, "`fit_range` must be .*k_hi <= horizon = 20"),
    ({"skip": -1}, "`skip` must be an integer >= 0; got -1"),
    ({"skip": 1.0}, "`skip` must be an integer >= 0; got 1.0"),
    ({"skip": 18}, "`skip` must be below horizon - 2 = 18; got 18"),
    ({"min_rise": 0.0}, "`min_rise` must be a finite real number > 0; got 0.0"),
    ({"min_rise": np.nan}, "`min_rise` must be a finite real number > 0; got nan"),
])
def test_lyapunov_checks_arguments_before_the_neighbour_search(monkeypatch, kwargs, message):
    _forbid(monkeypatch, lyapunov_module, "divergence_curve")
    args = {"dim": 2, "theiler": 2} | kwargs
    with pytest.raises(MonitorError, match=message):
        lyapunov_exponent(GOOD, **args)


@pytest.mark.parametrize("call, message", [
    (lambda: delay_embed(GOOD, True, 1), "`dim` must be an integer >= 1; got True"),
    (lambda: delay_embed(GOOD, 2, np.float64(1.0)), "`lag` must be an integer >= 1; got"),
    (lambda: autocorrelation_time(GOOD, level=1.0), r"`level` must be .* in \(0, 1\)"),
    (lambda: autocorrelation_time(GOOD, level="0.5"), "`level` must be .*; got '0.5'"),
    (lambda: autocorrelation_time(GOOD, level=0.5j), "`level` must be a finite real number"),
    (lambda: average_mutual_information(GOOD, 0), "`max_lag` must be a positive integer"),
    (lambda: average_mutual_information(GOOD, N - 1), "`max_lag` must be at most n - 2 = 398"),
    (lambda: average_mutual_information(GOOD, 5, bins=2.0), "`bins` must be an integer >= 2"),
    (lambda: mutual_information_lag(GOOD, max_lag=10**6), "`max_lag` must be at most"),
    (lambda: false_nearest_neighbours(GOOD, rtol=0.0), "`rtol` must be a finite real number > 0"),
    (lambda: false_nearest_neighbours(GOOD, rtol="15"), "`rtol` must be .*; got '15'"),
    (lambda: false_nearest_neighbours(GOOD, atol=np.nan), "`atol` must be a finite real"),
    (lambda: false_nearest_neighbours(GOOD, threshold=1.0), r"`threshold` must be .* \(0, 1\)"),
    (lambda: false_nearest_neighbours(GOOD, max_dim=0), "`max_dim` must be a positive integer"),
    (lambda: false_nearest_neighbours(GOOD, theiler=-1), "`theiler` must be an integer >= 0"),
    (lambda: false_nearest_neighbours(GOOD, lag=40, max_dim=10),
     "`x` is too short for max_dim = 10, lag = 40"),
])
def test_embedding_functions_check_their_arguments(call, message):
    with pytest.raises(MonitorError, match=message):
        call()


@pytest.mark.parametrize("kwargs, message", [
    ({"radii": ("0.2", 2.0)}, r"`radii` must be a pair \(lo, hi\) of finite real numbers; "
                              r"got '0.2'"),
    ({"radii": (True, 2.0)}, "`radii` must be a pair .* got True"),
    ({"radii": (0.2, 2.0j)}, "`radii` must be a pair .* got 2j"),
    ({"radii": (0.2, 1.0, 2.0)}, "`radii` must be a pair .* got 3 items"),
    ({"radii": 0.5}, "`radii` must be a pair"),
    ({"radii": (0.0, 2.0)}, "`radii` must be .*0 < lo < hi"),
    ({"window": 40, "dim": 3, "lag": 20}, "`window` = 40 is too short for `dim` = 3, `lag` = 20"),
    ({"window": 30, "dim": 25}, "`window` = 30 is too short for `dim` = 25, `lag` = auto"),
    ({"window": 60, "theiler": 50}, "`window` = 60 is too short .* `theiler` = 50"),
    ({"lag": 1.0}, "`lag` must be an integer >= 1; got 1.0"),
    ({"theiler": True}, "`theiler` must be an integer >= 0; got True"),
])
def test_procedure_checks_its_parameters(kwargs, message):
    with pytest.raises(MonitorError, match=message):
        SituationalAwareness(**kwargs)


@pytest.mark.parametrize("value, message", [
    (1 + 2j, r"`value` must be a finite real number; got the complex sample \(1\+2j\): .*abs"),
    (np.complex128(0.5), "`value` must be a finite real number; got the complex sample"),
    (True, "`value` must be a finite real number; got True"),
    ("1.0", "`value` must be a finite real number; got '1.0'"),
    (np.array([1.0]), "`value` must be a finite real number; got array"),
    (np.inf, "`value` must be a finite real number; got inf"),
])
def test_update_refuses_bad_samples(value, message):
    monitor = SituationalAwareness()
    monitor.update(0.0, 0.1)
    with pytest.raises(MonitorError, match=message):
        monitor.update(1.0, value)
    with pytest.raises(MonitorError, match=re.escape("`t` must be a finite real number; got 1j")):
        monitor.update(1j, 0.2)


@pytest.mark.parametrize("age, message", [
    (1j, "`age` must be real; got a complex"),
    ([1.0, 2.0 + 1j], "`age` must be real; got a complex"),
    (True, "`age` must be an array of real numbers; got a bool array"),
    ("1.0", "`age` must be an array of real numbers; got '1.0'"),
    (None, "`age` must be an array of real numbers; got None"),
    (np.array([1.0, None]), "`age` must be .*an object array"),
    ([1.0, np.nan], "`age` must be finite and non-negative"),
])
def test_scada_weight_refuses_bad_ages(age, message):
    with pytest.raises(MonitorError, match=message):
        scada_weight(age, 0.1)


def test_timedelta64_is_refused_by_name():
    # np.timedelta64 is a numpy signed integer (numbers.Integral): it passed the type checks
    # and then raised numpy's UFuncTypeError / TypeError, or was taken as a sample value
    from pmuse_opt.monitor import SituationalAwareness, correlation_dimension, lyapunov_exponent
    from pmuse_opt.monitor.synthetic import henon_series
    td = np.timedelta64(33, "ms")
    x = henon_series(500)
    with pytest.raises(MonitorError, match="`t`"):
        SituationalAwareness().update(td, 1.0)
    with pytest.raises(MonitorError, match="`value`"):
        SituationalAwareness().update(0.0, td)
    with pytest.raises(MonitorError, match="`dt`"):
        lyapunov_exponent(x, dim=2, dt=td)
    with pytest.raises(MonitorError, match="`lag`"):
        correlation_dimension(x, dim=2, lag=np.timedelta64(1, "s"))


def test_update_refuses_an_int_beyond_float64_by_name():
    from pmuse_opt.monitor import SituationalAwareness
    with pytest.raises(MonitorError, match="`t`"):
        SituationalAwareness().update(10**400, 1.0)
    with pytest.raises(MonitorError, match="`value`"):
        SituationalAwareness().update(0.0, 10**400)
