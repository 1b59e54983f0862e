"""The monitor's per-sample update with the direct-loop kernels equals the KD-tree version.

The reference is the previous implementation of the two expensive steps, kept here: the
dimension by :func:`pmuse_opt.monitor.correlation_dimension` on the fixed radius band and
the exponent by :func:`pmuse_opt.monitor.lyapunov_exponent` (KD-tree counts and
neighbours).  Every field of every :class:`MonitorState` must agree.
"""

import dataclasses

import numpy as np
import pytest

from pmuse_opt.errors import MonitorError
from pmuse_opt.monitor.kernels import far_pair_counts, nearest_outside, track_distances
from pmuse_opt.monitor import SituationalAwareness, correlation_dimension, lyapunov_exponent
from pmuse_opt.monitor.dimension import _pair_counts
from pmuse_opt.monitor.embedding import delay_embed, nearest_outside_window
from pmuse_opt.monitor.synthetic import regime_change_stream


class _KDTreeMonitor(SituationalAwareness):
    """The monitor with the previous (KD-tree) implementation of steps 1 and 3."""

    def _dimension_now(self, values):
        std = float(np.std(values))
        if std == 0.0:
            return np.nan
        z = (values - values.mean()) / std
        try:
            res = correlation_dimension(z, dim=self.dim, lag=self.lag, theiler=self.theiler,
                                        radii=self._radii,
                                        fit_range=(self._radii[0], self._radii[-1]))
        except MonitorError:
            return np.nan
        return res.value

    def _exponent_now(self, values, times):
        dt = float((times[-1] - times[0]) / (times.size - 1))
        try:
            return lyapunov_exponent(values, dim=self.dim, lag=self.lag, theiler=self.theiler,
                                     dt=dt).value
        except MonitorError:
            return np.nan


def _states(cls, stream, **kwargs):
    m = cls(**kwargs)
    return [m.update(t, v, scada=(i % 60 == 0))
            for i, (t, v) in enumerate(zip(stream.t, stream.values))]


@pytest.mark.parametrize("seed, kwargs", [
    (0, {}),
    (3, dict(window=120, every=6, min_history=6, persistence=2)),  # the scenarios' monitor
    (1001, dict(window=120, every=6, min_history=6, persistence=2)),
])
def test_states_equal_the_kdtree_implementation(seed, kwargs):
    stream = regime_change_stream(seed, change_time=None if seed > 1000 else 20.0)
    new = _states(SituationalAwareness, stream, **kwargs)
    ref = _states(_KDTreeMonitor, stream, **kwargs)
    assert len(new) == len(ref)
    n_dim = n_exp = 0
    for a, b in zip(new, ref):
        for f in dataclasses.fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(x, float):
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=0, equal_nan=True,
                                           err_msg=f"{f.name} at t = {a.t}")
            else:
                assert x == y, (f.name, a.t)
        n_dim += a.dimension_updated
        n_exp += np.isfinite(a.exponent)
    assert n_dim > 10  # the comparison covers the estimates, not only the warm-up
    if seed < 1000:
        assert new[-1].n_events >= 1 and n_exp > 10


def test_kernels_equal_the_library_pieces():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.standard_normal(150))
    points = delay_embed((x - x.mean()) / x.std(), 3, 4)
    radii = np.geomspace(0.2, 2.0, 11)
    for theiler in (0, 1, 7):
        counts, _ = _pair_counts(points, radii, theiler)
        np.testing.assert_array_equal(far_pair_counts(points, radii, theiler), counts)
        n = points.shape[0] - 20
        j_ref, _ = nearest_outside_window(points[:n], theiler)
        j = nearest_outside(points, n, theiler)
        np.testing.assert_array_equal(j, j_ref)
        i = np.flatnonzero(j >= 0)
        d = track_distances(points, i, j[i], 20)
        for k in (0, 7, 20):
            ref = np.sqrt(np.sum((points[i + k] - points[j[i] + k]) ** 2, axis=1))
            # summed in order by a compiled loop, numpy's own order: a few ulps apart
            np.testing.assert_allclose(d[k], ref, rtol=8 * np.finfo(float).eps, atol=0)


def test_exponent_of_a_window_periodic_on_the_sampling_grid_is_not_positive():
    # a 4 s window (120 samples at 30 Hz) of sin(2 pi k / P): the repeats are 1e-15 apart
    # (rounding), and their random growth gave the step-3 exponent 0.16 /s (P = 15) and
    # 0.58 /s (P = 30) where a sine has 0; like lyapunov_exponent, which refuses the window,
    # the monitor now has no exponent there (NaN)
    k = np.arange(120)
    for P in (15, 30):
        m = SituationalAwareness(window=120, every=6, min_history=6, persistence=2,
                                 lag=P // 4, theiler=P // 2)
        x = np.sin(2 * np.pi * k / P)
        assert np.isnan(m._exponent_now(x, k / 30.0))
        with pytest.raises(MonitorError, match="periodic on the sampling grid"):
            lyapunov_exponent(x, dim=3, lag=P // 4, theiler=P // 2, dt=1 / 30)
