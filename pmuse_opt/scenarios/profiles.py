"""Quasi-static time-series scenarios: load and wind profiles solved by power flow.

A scenario is a sequence of steady states, one per PMU instant, each the AC power flow
(pypower ``runpf``) of the case with the loads and the wind injection of that instant.
This is the "set of continuous power flow simulations" of paper §V.A.

Profiles (all loads of the case scale together, P and Q alike)::

    scale(t) = 1 + ramp * (t - t0) + cycle * sin(2 pi t / period) + AR(1) noise
    wind(t)  = wind_mw * s(t) * (1 + gust(t))   for wind_on <= t < wind_off, else 0

with ``s`` a smooth 0 -> 1 -> 0 switch of ``wind_rise`` seconds at both ends and ``gust``
an AR(1) fluctuation (the wind "changes rapidly").  The wind power is an extra injection
at ``wind_bus`` (modelled as a negative load); the slack bus balances it.  On IEEE 30 the
defaults reproduce the paper's setting: a turbine at bus 4 injecting more than expected
between t = 2 s and t = 14 s, loads slowly increasing with a periodic cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import PmuseError
from ..network import Network, load_case, solve_power_flow

__all__ = ["Scenario", "make_scenario", "load_profile", "wind_profile"]

_PD, _QD = 2, 3


def _ar1(n: int, sd: float, rho: float, rng) -> np.ndarray:
    """Stationary-scale AR(1) path ``a_k = rho a_{k-1} + e_k`` with marginal std ``sd``."""
    from scipy.signal import lfilter

    e = rng.standard_normal(n) * sd * np.sqrt(1 - rho**2)
    if n:
        e[0] /= np.sqrt(1 - rho**2)  # start in the stationary distribution
    return lfilter([1.0], [1.0, -rho], e)


def load_profile(t, *, ramp=0.002, cycle=0.01, period=3.0, noise=0.002, rho=0.95, rng=None):
    """Load scale factor at times ``t`` (slow increase, periodic cycle, AR(1) noise)."""
    t = np.asarray(t, dtype=float)
    ar = _ar1(t.size, noise, rho, np.random.default_rng(rng))
    return 1.0 + ramp * (t - t[0]) + cycle * np.sin(2 * np.pi * t / period) + ar


def wind_profile(t, *, wind_mw=40.0, wind_on=2.0, wind_off=14.0, wind_rise=0.3, gust=0.1,
                 rho=0.9, rng=None):
    """Wind injection (MW) at times ``t``: a smooth on/off window with AR(1) gusts."""
    t = np.asarray(t, dtype=float)
    on = np.clip((t - wind_on) / wind_rise, 0, 1)
    off = np.clip((wind_off - t) / wind_rise, 0, 1)
    s = np.minimum(0.5 - 0.5 * np.cos(np.pi * on), 0.5 - 0.5 * np.cos(np.pi * off))
    return wind_mw * s * (1 + _ar1(t.size, gust, rho, np.random.default_rng(rng)))


@dataclass(frozen=True, eq=False)
class Scenario:
    """Ground truth of a time-series scenario.

    Attributes
    ----------
    net : Network
    t : ndarray
        PMU instants (s).
    V : ndarray of complex, shape (len(t), n_bus)
        Power-flow voltages at every instant, ``net.bus_ids`` order.
    load_scale, wind_mw : ndarray
        The profiles that produced ``V``.
    events : tuple of float
        Times at which the wind switches on and off.
    params : dict
        Everything needed to regenerate the scenario.
    """

    net: Network
    t: np.ndarray
    V: np.ndarray = field(repr=False)
    load_scale: np.ndarray = field(repr=False)
    wind_mw: np.ndarray = field(repr=False)
    events: tuple
    params: dict = field(repr=False)

    @property
    def rate(self) -> float:
        return float(self.params["rate"])

    def state(self, k: int) -> np.ndarray:
        """Cartesian truth ``[v_x; v_y]`` at instant ``k``."""
        return np.concatenate([self.V[k].real, self.V[k].imag])


def make_scenario(case="case30", *, t_start=0.0, t_end=20.0, rate=30.0, wind_bus=4,
                  wind_mw=40.0, wind_on=2.0, wind_off=14.0, wind_rise=0.3, gust=0.1,
                  ramp=0.002, cycle=0.01, period=3.0, load_noise=0.002, seed=0,
                  progress=False) -> Scenario:
    """Solve the power flow at every PMU instant of ``[t_start, t_end)``.

    Parameters
    ----------
    case : str or Network
    t_start, t_end, rate : float
        Time span (s) and PMU rate (Hz).
    wind_bus, wind_mw, wind_on, wind_off, wind_rise, gust : see :func:`wind_profile`.
    ramp, cycle, period, load_noise : see :func:`load_profile`.
    seed : int
    progress : bool
        Show a tqdm progress bar over the power flows.
    """
    net = case if isinstance(case, Network) else load_case(case)
    if not rate > 0 or not t_end > t_start:
        raise PmuseError(f"need rate > 0 and t_end > t_start; got rate={rate}, "
                         f"t_start={t_start}, t_end={t_end}")
    rng = np.random.default_rng(seed)
    t = t_start + np.arange(int(round((t_end - t_start) * rate))) / rate
    scale = load_profile(t, ramp=ramp, cycle=cycle, period=period, noise=load_noise, rng=rng)
    wind = wind_profile(t, wind_mw=wind_mw, wind_on=wind_on, wind_off=wind_off,
                        wind_rise=wind_rise, gust=gust, rng=rng)
    bus = net.ppc["bus"]
    rows = np.flatnonzero(bus[:, 0].astype(int) == int(wind_bus))
    if rows.size != 1:
        raise PmuseError(f"`wind_bus` {wind_bus} is not a bus of {net.name}")
    base = bus[:, [_PD, _QD]].copy()
    V = np.empty((t.size, net.n_bus), dtype=complex)
    it = range(t.size)
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(it, desc=f"power flows ({net.name})", unit="pf", leave=False)
    for k in it:
        loads = base * scale[k]
        loads[rows[0], 0] -= wind[k]
        V[k] = solve_power_flow(net, loads=loads).V
    params = dict(case=net.name, t_start=t_start, t_end=t_end, rate=rate, wind_bus=wind_bus,
                  wind_mw=wind_mw, wind_on=wind_on, wind_off=wind_off, wind_rise=wind_rise,
                  gust=gust, ramp=ramp, cycle=cycle, period=period, load_noise=load_noise,
                  seed=seed)
    return Scenario(net=net, t=t, V=V, load_scale=scale, wind_mw=wind, events=(wind_on, wind_off),
                    params=params)
