"""The streaming situational-awareness procedure of paper §IV.B.

The paper's procedure, applied to one scalar PMU stream (e.g. the imaginary part of a bus
voltage, §V.A), with ``tau_init = 0`` at the start:

1. compute the dimension (eq. (1)) on the data in ``[tau_init, t]``;
2. if it changed significantly, alarm an event and set ``tau_init = t``; otherwise go to 1;
3. compute the Lyapunov exponent on the data in ``[tau_init, t]``;
4. if it is negative or zero, reduce the weight of old SCADA data only slightly;
5. otherwise reduce it significantly, following ``||delta(t)|| ~ ||delta_0|| e^{lambda t}``.

What the paper leaves open and this module fixes (all parameters of
:class:`SituationalAwareness`):

* **Bounded window.** Step 1 uses the last ``window`` samples of ``[tau_init, t]``
  (``window = 300``, 10 s at 30 Hz) and is recomputed every ``every`` samples (15: twice a second
  at 30 Hz). One dimension costs about 0.6 ms (0.2 ms for the scenarios' 120-sample window:
  the pairs of a window this short are compared directly, :mod:`pmuse_opt.monitor.kernels`,
  about three times faster than the KD-tree of :func:`correlation_dimension`, with the same
  counts), so the amortised cost per sample is about 0.04 ms against the 33 ms between samples
  of a 30 Hz stream. Estimates start once ``window`` samples exist since ``tau_init``.
* **Fixed scaling range.** The window is standardised (zero mean, unit variance) and ``D2`` is
  fitted on the fixed radius band ``radii = (0.2, 2.0)`` (11 log-spaced radii). The automatic
  range of :func:`correlation_dimension` picks a different band in every window and its jumps
  look like events; a fixed band makes successive estimates comparable. The value is therefore a
  *signature* of the dynamics, not the asymptotic ``D2`` (a noisy sine gives about 1.2, a Lorenz
  flow sampled at 0.03 time units about 1.7).
* **Significance rule (step 2).** The reference is the median of the dimension history since
  ``tau_init`` and its scale ``s = 1.4826 MAD`` (a robust z-score). An estimate *exceeds* if
  ``|D - median| > max(z_threshold * s, min_change)``; exceeding estimates are kept out of the
  history, so a slow drift is judged against the regime before it. An event is alarmed after
  ``persistence`` consecutive exceedances; testing starts once the history holds
  ``min_history`` estimates. ``min_change`` guards against the tiny MAD of overlapping windows
  of a regular signal. The rule is :class:`~.alarm.AlarmRule` (its docstring has the
  equations).
* **Calibration options** (measured trade-off and a recommended setting:
  ``docs/monitor_calibration.md``; their defaults give the rule above): ``hysteresis`` ``h``
  in ``(0, 1]`` (a streak continues while ``|D - median|`` exceeds ``h`` times the
  threshold), ``scale = "warmup"`` (the threshold in units of the robust standard deviation
  of the stream's first ``warmup_history`` estimates, measured once, instead of the
  history's) and ``warmup_history`` (estimates before the first test of the stream, default
  ``min_history``; at least ``min_history``).
* **Refractory period.** After an alarm, ``tau_init = t`` and the history is cleared; the next
  alarm needs a full window plus ``min_history`` estimates, i.e. at least
  ``window + (min_history + persistence - 1) * every`` samples (480 samples, 16 s at 30 Hz
  with the defaults); at the start of the stream ``warmup_history`` replaces ``min_history``.
* **Measured behaviour** (``tests/monitor/test_procedure.py``, ``benchmarks/monitor.py``): on a
  noisy 0.4–0.6 Hz oscillation that turns into Lorenz chaos at 20 s (30 Hz, seeds 0–49), every
  change was alarmed, median delay 3.5 s, maximum 6.5 s; no alarm on 50 pre-change segments and
  50 stationary 40 s streams.
* **Exponent (step 3).** The paper evaluates the exponent only after a change in dimension
  ("without detecting the change in dimensions, the tool does not check the exponent"). After an
  alarm it is computed every ``every`` samples on the last ``window`` samples of
  ``[tau_init, t]`` once ``min_exponent_samples`` exist (Rosenstein's method,
  :func:`lyapunov_exponent`), in units of 1 / (unit of ``t``), half a stride out of phase with
  the dimension so that no single sample pays for both (about 0.4 ms for the exponent, 0.2 ms
  on 120 samples: nearest neighbours by direct comparison, the library's fit).
* **Periods (Fig. 5).** The figure itself is not in the text; the text assigns "minor decrease
  for Period 3, moderate decrease for Period 2, significant decrease for Period 1" and steps 4–5
  assign a significant decrease to a positive exponent after an event and a minor one otherwise.
  The reading implemented: period 1 = event alarmed and exponent positive (weight
  ``exp(-lambda age)``, step 5); period 2 = event alarmed, exponent not yet computable (moderate
  decrease at ``pending_rate``); period 3 = no event yet or exponent non-positive (minor
  decrease at ``baseline_rate``, step 4 and "the weight factor ... decrease[s] regardless of the
  situational awareness").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

from pmuse_opt.errors import MonitorError
from pmuse_opt.measurements import float_or_inf

from .kernels import far_pair_counts, nearest_outside, track_distances
from .alarm import AlarmRule
from .dimension import _default_theiler
from .embedding import (
    _NON_NUMBERS,
    _COMPLEX_HINT,
    _numeric_array,
    _pair,
    _positive_int,
    delay_embed,
    mutual_information_lag,
)
from .lyapunov import _auto_fit, coincident_distance

__all__ = ["scada_weight", "MonitorState", "SituationalAwareness"]


def _nonnegative_real(value, name: str) -> float:
    if isinstance(value, _NON_NUMBERS) or not isinstance(value, Real) \
            or not math.isfinite(float_or_inf(value)) or value < 0:
        raise MonitorError(f"`{name}` must be a non-negative finite number; got {value!r}")
    return float(value)


def scada_weight(age, exponent, *, baseline_rate: float = 0.01, pending_rate: float = 0.1,
                 min_weight: float = 1e-8):
    """Factor in ``(0, 1]`` that multiplies ``1 / sigma`` of SCADA data of a given age.

    From ``||delta(t)|| ~ ||delta_0|| e^{lambda t}`` (paper §IV.A–B): the error of a SCADA value
    taken ``age`` ago grows like ``e^{lambda age}``, so its weight (``W`` of eq. (3), inverse
    standard deviation) shrinks by

    * ``exp(-max(lambda, baseline_rate) * age)`` if ``exponent = lambda > 0`` (step 5: only about
      ``1 / lambda`` of recent data is relevant);
    * ``exp(-baseline_rate * age)`` if ``exponent <= 0`` (step 4: all data since the event stay
      relevant, but the weight of old SCADA "decrease[s] regardless");
    * ``exp(-pending_rate * age)`` if ``exponent`` is ``None`` or NaN (an event was alarmed and
      the exponent is not yet known: the moderate decrease of Period 2).

    The result is clipped below at ``min_weight`` so that it stays in ``(0, 1]``.

    Parameters
    ----------
    age : float or array_like
        Time since the SCADA measurement (``>= 0``, real: complex, bool, string or object
        input is refused), in the unit of ``1 / exponent``.
    exponent : float or None
        Largest Lyapunov exponent per unit time, or ``None``/NaN if unknown.
    baseline_rate : float
        Minor decrease rate (default 0.01 per unit time: the weight halves in about 70 s if
        ``t`` is in seconds, against SCADA refreshed every 2–3 s).
    pending_rate : float
        Moderate decrease rate (default 0.1 per unit time, comparable to the exponents of
        0.08–0.17 reported in Fig. 8).
    min_weight : float
        Lower bound in ``(0, 1]``.

    Returns
    -------
    float or ndarray
        Same shape as ``age``.
    """
    a = _numeric_array(age, "age").astype(np.float64)
    if np.any(~np.isfinite(a)) or np.any(a < 0):
        raise MonitorError(f"`age` must be finite and non-negative; got {age!r}")
    baseline_rate = _nonnegative_real(baseline_rate, "baseline_rate")
    pending_rate = _nonnegative_real(pending_rate, "pending_rate")
    if isinstance(min_weight, _NON_NUMBERS) or not isinstance(min_weight, Real) \
            or not 0.0 < min_weight <= 1.0:
        raise MonitorError(f"`min_weight` must lie in (0, 1]; got {min_weight!r}")
    if exponent is not None and (isinstance(exponent, _NON_NUMBERS)
                                 or not isinstance(exponent, Real)
                                 or not (math.isfinite(float_or_inf(exponent))
                                         or exponent != exponent)):  # NaN ok
        raise MonitorError(f"`exponent` must be a finite real number, None or NaN; "
                           f"got {exponent!r}")
    rate = _decay_rate(exponent, baseline_rate, pending_rate)
    w = np.maximum(np.exp(-rate * a), min_weight)
    return float(w) if np.ndim(age) == 0 else w


def _decay_rate(exponent, baseline_rate: float, pending_rate: float) -> float:
    """Decay rate of :func:`scada_weight` (arguments already validated)."""
    if exponent is None or math.isnan(exponent):
        return pending_rate
    if exponent > 0:
        return max(float(exponent), baseline_rate)
    return baseline_rate


@dataclass(frozen=True)
class MonitorState:
    """What :meth:`SituationalAwareness.update` reports after each sample.

    Attributes
    ----------
    t : float
        Time of the sample.
    dimension : float
        Latest dimension estimate of step 1 (NaN before the first one since ``tau_init``).
    dimension_updated : bool
        Whether ``dimension`` was recomputed at this sample.
    alarm : bool
        Whether an event was alarmed at this sample (step 2).
    tau_init : float
        Start of the data used by steps 1 and 3.
    exponent : float
        Latest largest Lyapunov exponent since ``tau_init`` (step 3), per unit of ``t``; NaN if
        no event has been alarmed or too few samples exist since it.
    period : int
        1, 2 or 3 (Fig. 5; see the module docstring for the reading).
    weight : float
        :func:`scada_weight` of the most recent SCADA data at this sample.
    scada_age : float
        Age of the most recent SCADA data (``t`` minus the last ``update(..., scada=True)``,
        or minus the first sample if none was marked).
    n_events : int
        Events alarmed so far.
    """

    t: float
    dimension: float
    dimension_updated: bool
    alarm: bool
    tau_init: float
    exponent: float
    period: int
    weight: float
    scada_age: float
    n_events: int


class SituationalAwareness:
    """Streaming situational-awareness monitor (paper §IV.B, steps 1–5), fed sample by sample.

    Parameters
    ----------
    dim : int
        Embedding dimension (default 3).
    lag : int, optional
        Delay in samples. Default: :func:`mutual_information_lag` of the first ``window``
        samples, then fixed so that all estimates use the same embedding (a
        :class:`MonitorError` at that sample if the automatic lag and Theiler window leave
        fewer than ``theiler + 10`` delay vectors in a window).
    theiler : int, optional
        Theiler window. Default: ``max((dim - 1) lag, 1/e autocorrelation time)`` of the first
        ``window`` samples, then fixed.
    window : int
        Samples used by steps 1 and 3 (the most recent ones in ``[tau_init, t]``).
    every : int
        Recompute the dimension (and after an event the exponent) every ``every`` samples.
    radii : (float, float)
        Radius band, in units of the window's standard deviation, on which ``D2`` is fitted.
    z_threshold, min_change, persistence, min_history : see the module docstring.
    hysteresis, scale, warmup_history : calibration options of :class:`~.alarm.AlarmRule`
        (defaults 1.0, ``"history"``, ``min_history``: the paper's rule).
    min_exponent_samples : int, optional
        Samples since ``tau_init`` needed for the exponent (at least 30). Default
        ``max(window // 2, 30)``.
    baseline_rate, pending_rate, min_weight : float
        Passed to :func:`scada_weight`.
    """

    def __init__(self, *, dim: int = 3, lag: int | None = None, theiler: int | None = None,
                 window: int = 300, every: int = 15, radii: tuple[float, float] = (0.2, 2.0),
                 z_threshold: float = 5.0, min_change: float = 0.25, persistence: int = 3,
                 min_history: int = 10, min_exponent_samples: int | None = None,
                 baseline_rate: float = 0.01, pending_rate: float = 0.1,
                 min_weight: float = 1e-8, hysteresis: float = 1.0, scale: str = "history",
                 warmup_history: int | None = None):
        self.dim = _positive_int(dim, "dim")
        self.lag = None if lag is None else _positive_int(lag, "lag")
        self.theiler = None if theiler is None else _positive_int(theiler, "theiler", 0)
        self.window = _positive_int(window, "window", minimum=30)
        self.every = _positive_int(every, "every")
        # the dimension needs theiler + 10 delay vectors in a window (theiler >= 1 by default)
        spare = self.window - (self.dim - 1) * (1 if self.lag is None else self.lag) - 10 \
            - (1 if self.theiler is None else self.theiler)
        if spare < 0:
            raise MonitorError(
                f"`window` = {self.window} is too short for `dim` = {self.dim}, `lag` = "
                f"{'auto (>= 1)' if self.lag is None else self.lag} and `theiler` = "
                f"{'auto (>= 1)' if self.theiler is None else self.theiler}: a window must "
                f"hold (dim - 1) * lag + theiler + 10 samples for one dimension estimate")
        lo, hi = _pair(radii, "radii")
        if not lo > 0:
            raise MonitorError(f"`radii` must be (lo, hi) with 0 < lo < hi; got {radii!r}")
        self._radii = np.geomspace(float(lo), float(hi), 11)
        self._log_radii = np.log(self._radii)
        self.z_threshold = _nonnegative_real(z_threshold, "z_threshold")
        self.min_change = _nonnegative_real(min_change, "min_change")
        self.persistence = _positive_int(persistence, "persistence")
        self.min_history = _positive_int(min_history, "min_history", minimum=2)
        self._rule = AlarmRule(z_threshold=self.z_threshold, min_change=self.min_change,
                               persistence=self.persistence, min_history=self.min_history,
                               hysteresis=hysteresis, scale=scale,
                               warmup_history=warmup_history)
        self.hysteresis = self._rule.hysteresis
        self.scale = self._rule.scale
        self.warmup_history = self._rule.warmup_history
        if min_exponent_samples is None:
            min_exponent_samples = max(self.window // 2, 30)
        self.min_exponent_samples = _positive_int(min_exponent_samples, "min_exponent_samples",
                                                  minimum=30)
        scada_weight(0.0, None, baseline_rate=baseline_rate, pending_rate=pending_rate,
                     min_weight=min_weight)  # validates the three
        self.baseline_rate = float(baseline_rate)
        self.pending_rate = float(pending_rate)
        self.min_weight = float(min_weight)
        try:
            self._values = np.empty(self.window)
            self._times = np.empty(self.window)
        except (ValueError, MemoryError):  # e.g. window = 10**400 or 10**12
            raise MonitorError(f"`window` = {self.window} samples do not fit in memory (two "
                               f"float64 buffers of that length)") from None
        self._count = 0            # samples ever received
        self._since = 0            # samples since tau_init
        self._t_first = np.nan
        self._t_last = -np.inf
        self._t_scada = np.nan
        self.tau_init = np.nan
        self._dimension = np.nan
        self._exponent = np.nan
        self._event = False
        self.n_events = 0

    @property
    def samples_seen(self) -> int:
        """Samples :meth:`update` has received (0 for a fresh monitor)."""
        return self._count

    @property
    def last_time(self) -> float:
        """Time stamp of the last sample received (``-inf`` for a fresh monitor)."""
        return float(self._t_last)

    def _recent(self) -> tuple[np.ndarray, np.ndarray]:
        """The last ``min(window, samples since tau_init)`` values and times, oldest first."""
        n = min(self.window, self._since)
        idx = (self._count - n + np.arange(n)) % self.window
        return self._values[idx], self._times[idx]

    def _calibrate(self, values: np.ndarray) -> None:
        lag, theiler = self.lag, self.theiler
        if lag is None:
            lag = mutual_information_lag(values, max_lag=max(2, self.window // 10))
        if theiler is None:
            theiler = _default_theiler(values, self.dim, lag)
        # the check of __init__, now that the automatic lag and Theiler window are known:
        # otherwise every dimension would be NaN and no alarm could ever be raised
        if self.window - (self.dim - 1) * lag - 10 - theiler < 0:
            raise MonitorError(
                f"`window` = {self.window} is too short for `dim` = {self.dim}, `lag` = {lag} "
                f"and `theiler` = {theiler} (chosen automatically from the first window): a "
                f"window must hold (dim - 1) * lag + theiler + 10 samples for one dimension "
                f"estimate; lengthen `window`, lower `dim` or pass `lag`/`theiler`")
        self.lag, self.theiler = lag, theiler

    def _dimension_now(self, values: np.ndarray) -> float:
        """Step 1 on the standardised window: ``D2`` fitted on the fixed radius band.

        The value of :func:`~.dimension.correlation_dimension` with ``radii`` and
        ``fit_range`` the band (NaN where it raises :class:`MonitorError`): the pairs of
        delay vectors are counted directly (:func:`pmuse_opt.monitor.kernels.far_pair_counts`,
        the same counts as its KD-tree on a window of ~100 vectors, without the tree), and
        ``log C`` is fitted by the same ``numpy.polyfit``.
        """
        std = float(np.std(values))
        if std == 0.0:
            return np.nan
        z = (values - values.mean()) / std
        if z.size < 10:
            return np.nan
        try:
            points = delay_embed(z, self.dim, self.lag)
        except MonitorError:
            return np.nan
        m, theiler = points.shape[0], self.theiler
        if m < theiler + 10:
            return np.nan
        r = self._radii
        counts = far_pair_counts(points, r, theiler)
        n_allowed = (m - theiler) * (m - theiler - 1) // 2 if m > theiler + 1 else 0
        csum = counts / n_allowed
        use = counts > 0  # every radius lies in the fitted band
        if np.count_nonzero(use) < 2:
            return np.nan
        u, v = self._log_radii[use], np.log(csum[use])
        return float(np.polyfit(u, v, 1)[0])

    def _exponent_now(self, values: np.ndarray, times: np.ndarray) -> float:
        """Step 3: the value of :func:`~.lyapunov.lyapunov_exponent` (default horizon, skip
        and fit rule; NaN where it raises :class:`MonitorError`) on the window.

        Rosenstein's curve ``y(k) = mean_i ln ||X_{i+k} - X_{j(i)+k}||`` with the nearest
        neighbours ``j(i)`` outside the Theiler window found by direct comparison
        (:func:`pmuse_opt.monitor.kernels.nearest_outside`) instead of a KD-tree, the
        distances computed as numpy does (:func:`~pmuse_opt.monitor.kernels.track_distances`)
        and their logarithms averaged by numpy; the fit is the library's. Among equidistant
        neighbours (a quantised series) the two may choose differently, and the exponents then
        differ (by up to 0.03 per s, on exponents of 0.01-0.67, on a stream quantised to 0.1).
        """
        dt = float((times[-1] - times[0]) / (times.size - 1))
        if values.size < 10 or not (np.isfinite(dt) and dt > 0):
            return np.nan
        try:
            points = delay_embed(values, self.dim, self.lag)
        except MonitorError:
            return np.nan
        m, theiler = points.shape[0], self.theiler
        horizon = min(max(20, 10 * theiler), m // 4)
        if horizon < 2 or m - horizon < 2 * theiler + 3:
            return np.nan
        j = nearest_outside(points, m - horizon, theiler)
        i = np.flatnonzero(j >= 0)
        dist = track_distances(points, i, j[i], horizon)
        tiny = coincident_distance(values)
        if dist.size and dist.min() > tiny:
            y = np.log(dist).mean(axis=1) if i.size else np.full(horizon + 1, np.nan)
        else:  # coincident (zero or rounding) distances are left out of each step's mean
            y = np.empty(horizon + 1)
            for k in range(horizon + 1):
                d = dist[k][dist[k] > tiny]
                y[k] = float(np.mean(np.log(d))) if d.size else np.nan
        if np.any(~np.isfinite(y)):
            return np.nan
        skip = 1 if self.lag == 1 else self.lag
        if skip >= horizon - 2:
            return np.nan
        _, _, slope, _ = _auto_fit(y, float(np.log(10.0)), skip)
        return float(slope / dt)

    def _significant(self, d: float) -> bool:
        """Step 2: :meth:`.alarm.AlarmRule.test` (the rule of the module docstring)."""
        return self._rule.test(d)

    def update(self, t: float, value: float, *, scada: bool = False) -> MonitorState:
        """Feed one sample; run the steps of the procedure that are due.

        Parameters
        ----------
        t : float
            Sample time, strictly increasing, evenly spaced: the delay embedding works on
            sample indices and the exponent is scaled by the window's mean step, so a gap
            joins the samples on either side (a 2 s gap in a 30 Hz stream changed one
            window's exponent by the factor 4/6, the alarm times not); feed a dropout's
            frames as held or interpolated values.
        value : float
            Sample value: a finite real number (a complex phasor sample is refused: feed one
            real channel, e.g. ``abs(z)`` or ``z.imag``, one monitor per channel).
        scada : bool
            Whether a new set of SCADA measurements arrived at ``t`` (resets their age);
            True or False (anything else is refused with :class:`MonitorError`).

        Returns
        -------
        MonitorState
        """
        # plain finite floats (the common case) skip the abstract-type checks
        if type(t) is not float or not math.isfinite(t):
            if isinstance(t, _NON_NUMBERS) or not isinstance(t, Real) \
                    or not math.isfinite(float_or_inf(t)):
                raise MonitorError(f"`t` must be a finite real number; got {t!r}")
        if t <= self._t_last:
            raise MonitorError(f"`t` must increase strictly; got {t} after {self._t_last}")
        if type(value) is not float or not math.isfinite(value):
            if isinstance(value, (complex, np.complexfloating)):
                raise MonitorError(f"`value` must be a finite real number; got the complex "
                                   f"sample {value!r}: {_COMPLEX_HINT}")
            if isinstance(value, _NON_NUMBERS) or not isinstance(value, Real) \
                    or not math.isfinite(float_or_inf(value)):
                raise MonitorError(f"`value` must be a finite real number; got {value!r}")
        if scada is not False and scada is not True and not isinstance(scada, np.bool_):
            raise MonitorError(f"`scada` must be True or False; got {scada!r}")
        t = float(t)
        if self._count == 0:
            self._t_first = t
            self.tau_init = t
        slot = self._count % self.window
        self._values[slot] = value
        self._times[slot] = t
        self._count += 1
        self._since += 1
        self._t_last = t
        if scada:
            self._t_scada = t

        alarm = False
        updated = False
        if self._since >= self.window and (self._since - self.window) % self.every == 0:
            values, times = self._recent()
            if values.min() == values.max():
                # a flat window (a held PMU value): no lag or Theiler window to calibrate and
                # no dimension (NaN, ignored by the alarm rule) until the signal moves
                self._dimension = np.nan
            else:
                if self.lag is None or self.theiler is None:
                    self._calibrate(values)
                self._dimension = self._dimension_now(values)
            updated = True
            if self._significant(self._dimension):
                alarm = True
                self._event = True
                self.n_events += 1
                self.tau_init = t
                self._since = 0
                self._rule.reset()
                self._dimension = np.nan
                self._exponent = np.nan
        # half a stride out of phase with the dimension, so that no sample pays for both
        if self._event and not alarm and self._since >= self.min_exponent_samples \
                and (self._since - self.min_exponent_samples) % self.every == self.every // 2:
            values, times = self._recent()
            self._exponent = self._exponent_now(values, times)

        if not self._event:
            period, exponent_for_weight = 3, 0.0
        elif math.isnan(self._exponent):
            period, exponent_for_weight = 2, None
        elif self._exponent > 0:
            period, exponent_for_weight = 1, self._exponent
        else:
            period, exponent_for_weight = 3, self._exponent
        age = t - (self._t_scada if not math.isnan(self._t_scada) else self._t_first)
        # scada_weight without re-validating its (already validated) parameters: 30 Hz budget
        rate = _decay_rate(exponent_for_weight, self.baseline_rate, self.pending_rate)
        weight = max(math.exp(-rate * age), self.min_weight)
        return MonitorState(t=t, dimension=float(self._dimension), dimension_updated=updated,
                            alarm=alarm, tau_init=float(self.tau_init),
                            exponent=float(self._exponent), period=period, weight=weight,
                            scada_age=float(age), n_events=self.n_events)
