r"""Step 2 of the situational-awareness procedure: when is a change of dimension significant?

:class:`AlarmRule` judges each new dimension estimate ``D_k`` against the history ``H`` of
estimates accepted since ``tau_init`` (the last alarm, or the start of the stream):

.. math::

    m_k = \operatorname{med} H, \qquad
    s_k = \begin{cases} 1.4826\, \operatorname{med} |H - m_k| & \text{scale = "history"} \\
                        s_w & \text{scale = "warmup"} \end{cases}, \qquad
    T_k = \max(z\, s_k,\ \delta_{\min}),

    e_k = \bigl[\, |D_k - m_k| > T_k \ \text{if}\ n_{k-1} = 0, \ \text{else}\
          |D_k - m_k| > h\, T_k \,\bigr], \qquad
    n_k = \begin{cases} n_{k-1} + 1 & e_k \\ 0 & \text{otherwise} \end{cases},

and an event is alarmed when ``n_k >= persistence``; an estimate that does not exceed joins
``H`` (exceeding ones are kept out, so that a slow drift is judged against the regime before
it). Testing starts once ``H`` holds ``min_history`` estimates, ``warmup_history`` at the start
of the stream; after an alarm ``H`` is emptied (:meth:`AlarmRule.reset`).

* ``z`` (``z_threshold``), ``delta_min`` (``min_change``), ``persistence``, ``min_history``:
  the paper's rule as :class:`~.procedure.SituationalAwareness` implements it (a robust
  z-score of the history, ``persistence`` consecutive exceedances).
* ``h`` (``hysteresis``, in ``(0, 1]``, default 1: none): once a streak has begun, it continues
  while the estimate exceeds the lower threshold ``h T_k``.
* ``scale = "warmup"``: the threshold is in units of ``s_w``, the robust standard deviation
  ``1.4826 med |W - med W|`` of the first ``warmup_history`` estimates ``W`` of the stream
  (all of them, none excluded), measured once and kept after alarms. The paper's scale is
  re-estimated from the history since the last alarm, i.e. from ``min_history`` strongly
  overlapping windows right after it, and is then too small.

Rate on independent estimates (the closed form the tests check). If the estimates are
independent with a symmetric continuous law of scale ``s`` and centre ``m`` (known exactly),
``p = P(|D - m| > T)`` and ``q = P(|D - m| > h T)``, the streak is the Markov chain
``0 -> 1`` with probability ``p``, ``j -> j + 1`` (``j >= 1``) with probability ``q``, else
back to 0; the expected number of tests from an empty streak to an alarm is

.. math::

    E_0 = \frac{1 + p\,(1 - q^{k-1}) / (1 - q)}{p\, q^{k-1}}, \qquad k = \text{persistence}

(``1 / p`` for ``k = 1``; ``(1 + p) / p^2`` for ``k = 2`` without hysteresis), and one alarm
comes every ``min_history + E_0`` estimates (the refill after each alarm is not tested).
Dimension estimates of overlapping windows are neither independent nor Gaussian: on real
streams the rate is measured (``benchmarks/monitor_calibration.py``), not predicted.

Delay on a step. An estimate that exceeds ``T_k`` is followed by an alarm after exactly
``persistence - 1`` further estimates that exceed ``h T_k``: a step of the dimension larger
than ``T_k`` first seen by estimate ``j`` is alarmed at estimate ``j + persistence - 1``, i.e.
``(persistence - 1) * every`` samples after the first window that shows it.
"""

from __future__ import annotations

import numpy as np

from pmuse_opt.errors import MonitorError

from .embedding import _NON_NUMBERS, _positive_int, _real

__all__ = ["AlarmRule", "SCALES", "expected_tests_to_alarm"]

#: Scales of the threshold (see the module docstring).
SCALES = ("history", "warmup")


def expected_tests_to_alarm(p: float, q: float, persistence: int) -> float:
    """``E_0`` of the module docstring: expected tests from an empty streak to an alarm.

    Parameters
    ----------
    p : float
        Probability that a test starts a streak (``P(|D - m| > T)``), in ``(0, 1]``.
    q : float
        Probability that a test continues one (``P(|D - m| > h T)``), in ``(0, 1]``.
    persistence : int
        Consecutive exceedances needed (``k >= 1``).

    Returns
    -------
    float
        ``(1 + p (1 - q^{k-1}) / (1 - q)) / (p q^{k-1})`` (``q = 1``: ``(1 + p (k - 1)) / p``).
    """
    p = _real(p, "p", low=0.0, high=1.0, high_open=False)
    q = _real(q, "q", low=0.0, high=1.0, high_open=False)
    k = _positive_int(persistence, "persistence")
    if k == 1:
        return 1.0 / p
    geometric = (k - 1) if q == 1.0 else (1.0 - q ** (k - 1)) / (1.0 - q)
    return (1.0 + p * geometric) / (p * q ** (k - 1))


class AlarmRule:
    """Significance rule of step 2 (module docstring), fed one dimension estimate at a time.

    Parameters
    ----------
    z_threshold : float
        ``z``: threshold in units of the scale (``>= 0``).
    min_change : float
        ``delta_min``: smallest threshold, in units of the dimension (``>= 0``).
    persistence : int
        Consecutive exceedances that make an alarm (``>= 1``).
    min_history : int
        Accepted estimates needed before testing after an alarm (``>= 2``).
    hysteresis : float
        ``h`` in ``(0, 1]``: a streak continues while ``|D - m| > h T`` (1: no hysteresis).
    scale : {"history", "warmup"}
        Scale of the threshold: the history's own robust standard deviation (the paper's rule)
        or that of the warm-up, measured once.
    warmup_history : int, optional
        Estimates of the warm-up: at the start of the stream, testing waits for this many
        (default ``min_history``); with ``scale = "warmup"`` they give ``s_w``. At least
        ``min_history``.

    Raises
    ------
    MonitorError
        Naming the argument, for any value outside the ranges above.
    """

    def __init__(self, *, z_threshold: float = 5.0, min_change: float = 0.25,
                 persistence: int = 3, min_history: int = 10, hysteresis: float = 1.0,
                 scale: str = "history", warmup_history: int | None = None):
        self.z_threshold = _real(z_threshold, "z_threshold", low=0.0, low_open=False)
        self.min_change = _real(min_change, "min_change", low=0.0, low_open=False)
        self.persistence = _positive_int(persistence, "persistence")
        self.min_history = _positive_int(min_history, "min_history", minimum=2)
        self.hysteresis = _real(hysteresis, "hysteresis", low=0.0, high=1.0, high_open=False)
        if not isinstance(scale, str) or scale not in SCALES:
            raise MonitorError(f"`scale` must be one of {SCALES}; got {scale!r}")
        self.scale = scale
        if warmup_history is None:
            warmup_history = self.min_history
        self.warmup_history = _positive_int(warmup_history, "warmup_history",
                                            minimum=self.min_history)
        self.warmup_scale = np.nan   # s_w, once measured
        self._warm = False           # the warm-up of the stream is over
        self._history: list[float] = []
        self._streak = 0

    @property
    def streak(self) -> int:
        """Current number of consecutive exceedances ``n_k``."""
        return self._streak

    def reset(self) -> None:
        """After an alarm: empty the history and the streak (``s_w`` is kept)."""
        self._history = []
        self._streak = 0

    def test(self, d: float) -> bool:
        """Judge the estimate ``d`` (a real number; NaN is ignored); True if it completes
        an alarm.  A string, bool, complex number or array is refused with
        :class:`MonitorError`."""
        if type(d) is not float:
            if isinstance(d, _NON_NUMBERS) or not isinstance(d, (int, float, np.integer,
                                                                     np.floating)):
                raise MonitorError(f"`d` (a correlation-dimension estimate) must be a real "
                                   f"number or NaN; got {d!r:.60}")
            try:
                d = float(d)
            except OverflowError:  # an int beyond float64
                raise MonitorError(f"`d` must be a real number within float64; got an "
                                   f"integer of {len(str(d))} digits") from None
        if d != d:  # NaN
            return False
        if not self._warm:
            self._history.append(d)
            if len(self._history) >= self.warmup_history:
                self._warm = True
                w = np.asarray(self._history)
                self.warmup_scale = 1.4826 * float(np.median(np.abs(w - np.median(w))))
            return False
        if len(self._history) < self.min_history:
            self._history.append(d)
            return False
        hist = np.asarray(self._history)
        ref = float(np.median(hist))
        if self.scale == "history":
            scale = 1.4826 * float(np.median(np.abs(hist - ref)))
        else:
            scale = self.warmup_scale
        threshold = max(self.z_threshold * scale, self.min_change)
        if self._streak > 0:
            threshold *= self.hysteresis
        if abs(d - ref) > threshold:
            self._streak += 1
        else:
            self._streak = 0
            self._history.append(d)
        return self._streak >= self.persistence
