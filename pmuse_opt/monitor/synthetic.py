"""Series with known invariants and streams with a known regime change.

Reference systems (literature values used by the tests):

* Hénon map ``x' = 1 - a x^2 + y, y' = b x`` with ``a = 1.4, b = 0.3``: ``D2 = 1.21`` (Grassberger
  & Procaccia 1983), largest exponent 0.419 per iteration.
* Logistic map ``x' = r x (1 - x)`` with ``r = 4``: largest exponent ``ln 2``.
* Lorenz flow ``(sigma, rho, beta) = (10, 28, 8/3)``: ``D2 = 2.05`` (Grassberger & Procaccia
  1983), largest exponent 0.906 per time unit.

Every generator takes an explicit seed or initial condition and returns its ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from pmuse_opt.errors import MonitorError

from .embedding import _positive_int

__all__ = ["henon_series", "logistic_series", "lorenz_series", "RegimeChangeStream",
           "regime_change_stream"]


def henon_series(n: int, *, a: float = 1.4, b: float = 0.3, x0: float = 0.1, y0: float = 0.1,
                 discard: int = 1000) -> np.ndarray:
    """``x`` coordinate of ``n`` Hénon iterates after ``discard`` transient ones."""
    n = _positive_int(n, "n")
    out = np.empty(n + discard)
    x, y = float(x0), float(y0)
    for i in range(n + discard):
        x, y = 1.0 - a * x * x + y, b * x
        out[i] = x
    return out[discard:]


def logistic_series(n: int, *, r: float = 4.0, x0: float = 0.1, discard: int = 1000) -> np.ndarray:
    """``n`` logistic-map iterates after ``discard`` transient ones."""
    n = _positive_int(n, "n")
    out = np.empty(n + discard)
    x = float(x0)
    for i in range(n + discard):
        x = r * x * (1.0 - x)
        out[i] = x
    return out[discard:]


def _lorenz_rhs(_t, s, sigma, rho, beta):
    return [sigma * (s[1] - s[0]), s[0] * (rho - s[2]) - s[1], s[0] * s[1] - beta * s[2]]


def lorenz_series(n: int, *, dt: float = 0.01, initial=(1.0, 1.0, 1.0), discard: float = 50.0,
                  sigma: float = 10.0, rho: float = 28.0, beta: float = 8.0 / 3.0,
                  rtol: float = 1e-10, atol: float = 1e-10) -> np.ndarray:
    """``x`` coordinate of the Lorenz flow sampled every ``dt`` after ``discard`` time units.

    Integrated with ``solve_ivp`` (DOP853) at tolerances ``rtol``, ``atol``.
    """
    n = _positive_int(n, "n")
    if not (dt > 0 and discard >= 0):
        raise MonitorError(f"`dt` must be positive and `discard` non-negative; "
                           f"got dt = {dt}, discard = {discard}")
    t_eval = discard + dt * np.arange(n)
    sol = solve_ivp(_lorenz_rhs, (0.0, float(t_eval[-1])), list(initial), method="DOP853",
                    t_eval=t_eval, rtol=rtol, atol=atol, args=(sigma, rho, beta))
    return sol.y[0]


@dataclass(frozen=True)
class RegimeChangeStream:
    """A sampled stream and its ground truth.

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    values : ndarray
        Samples.
    change_time : float
        Time of the regime change (``inf`` for a stationary stream).
    """

    t: np.ndarray
    values: np.ndarray
    change_time: float


def regime_change_stream(seed: int, *, duration: float = 40.0, change_time: float | None = 20.0,
                         rate: float = 30.0, frequency: float = 0.5, noise: float = 0.05,
                         lorenz_step: float = 0.03) -> RegimeChangeStream:
    """Noisy oscillation that turns chaotic at ``change_time``.

    Before the change: ``sin(2 pi f t + phi) + noise * N(0, 1)`` with ``f`` drawn in
    ``frequency * [0.8, 1.2]`` and a random phase — a stable limit cycle with measurement noise,
    as a load cycle seen by a PMU. After: the ``x`` coordinate of the Lorenz flow (from a random
    initial condition, advanced by ``lorenz_step`` time units per sample), scaled to the same
    standard deviation, plus the same noise — changed, chaotic dynamics of the same amplitude.
    ``change_time = None`` gives a stationary oscillation.
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    f = frequency * rng.uniform(0.8, 1.2)
    values = np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    if change_time is not None:
        k = int(np.searchsorted(t, change_time))
        if k < n:
            start = rng.normal(0.0, 5.0, size=3) + (0.0, 0.0, 25.0)
            # loose tolerances suffice: any trajectory on the attractor is a valid sample
            lor = lorenz_series(n - k, dt=lorenz_step, initial=start, discard=20.0,
                                rtol=1e-6, atol=1e-6)
            values[k:] = lor / lor.std() * (1 / np.sqrt(2))
    values = values + noise * rng.standard_normal(n)
    return RegimeChangeStream(t=t, values=values,
                              change_time=float(change_time) if change_time is not None
                              else float("inf"))
