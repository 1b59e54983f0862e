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

from dataclasses import dataclass, field, replace
from numbers import Integral

import numpy as np
from scipy.signal import lfilter
from tqdm.auto import tqdm

from ..errors import ScenarioError
from ..network import Network, load_case, solve_power_flow
from ._checks import check_flag, check_index, check_int, check_real

__all__ = ["Scenario", "make_scenario", "load_profile", "wind_profile"]

_PD, _QD, _VM, _VA = 2, 3, 7, 8  # columns of the MATPOWER bus table


#: Most instants (power flows) of one :func:`make_scenario` call.
MAX_INSTANTS = 1_000_000


def _ar1(n: int, sd: float, rho: float, rng) -> np.ndarray:
    """Stationary-scale AR(1) path ``a_k = rho a_{k-1} + e_k`` with marginal std ``sd``."""
    e = rng.standard_normal(n) * sd * np.sqrt(1 - rho**2)
    if n:
        e[0] /= np.sqrt(1 - rho**2)  # start in the stationary distribution
    return lfilter([1.0], [1.0, -rho], e)


def _times(t) -> np.ndarray:
    """``t`` as a non-empty, finite, 1-D float array of times (s), non-decreasing."""
    try:
        arr = np.asarray(t)
    except Exception:  # noqa: BLE001 - ragged input
        raise ScenarioError(f"`t` must be a 1-D array of times in seconds; got "
                            f"{type(t).__name__}") from None
    if arr.dtype.kind not in "iuf" or arr.ndim != 1 or arr.size == 0:
        raise ScenarioError(f"`t` must be a non-empty 1-D array of real times in seconds; got "
                            f"{type(t).__name__} of dtype {arr.dtype}, shape {arr.shape}")
    arr = arr.astype(float)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ScenarioError(f"`t` must be finite; t[{int(bad[0])}] is {arr[bad[0]]}")
    back = np.flatnonzero(np.diff(arr) < 0)
    if back.size:
        k = int(back[0]) + 1
        raise ScenarioError(f"`t` must not decrease; t[{k}] = {arr[k]} follows "
                            f"t[{k - 1}] = {arr[k - 1]}")
    return arr


def _generator(rng, name: str = "rng") -> np.random.Generator:
    """``np.random.default_rng(rng)`` for None, an int >= 0, a Generator, a BitGenerator or
    a SeedSequence; else ScenarioError naming ``rng``."""
    if rng is None or isinstance(rng, (np.random.Generator, np.random.BitGenerator,
                                       np.random.SeedSequence)):
        return np.random.default_rng(rng)
    return np.random.default_rng(check_int(rng, name))


def _rho(rho) -> float:
    """An AR(1) coefficient in (-1, 1)."""
    rho = check_real(rho, "rho")
    if not -1.0 < rho < 1.0:
        raise ScenarioError(f"`rho` (the AR(1) coefficient) must lie in (-1, 1); got {rho!r}")
    return rho


def load_profile(t, *, ramp=0.002, cycle=0.01, period=3.0, noise=0.002, rho=0.95, rng=None):
    """Load scale factor at times ``t`` (slow increase, periodic cycle, AR(1) noise).

    ``scale(t) = 1 + ramp (t - t_0) + cycle sin(2 pi t / period) + a(t)``, ``a`` an AR(1)
    path of coefficient ``rho`` in (-1, 1) and marginal standard deviation ``noise``.
    ``t`` is a non-empty, finite, non-decreasing 1-D array; ``period > 0``,
    ``noise >= 0``; ``rng`` None, an int >= 0 or a numpy Generator, BitGenerator or
    SeedSequence.  Anything else is
    refused with :class:`ScenarioError` naming it.
    """
    t = _times(t)
    for name, value in dict(ramp=ramp, cycle=cycle).items():
        check_real(value, name)
    check_real(period, "period", positive=True)
    check_real(noise, "noise", nonnegative=True)
    rho = _rho(rho)
    ar = _ar1(t.size, noise, rho, _generator(rng))
    return 1.0 + ramp * (t - t[0]) + cycle * np.sin(2 * np.pi * t / period) + ar


def wind_profile(t, *, wind_mw=40.0, wind_on=2.0, wind_off=14.0, wind_rise=0.3, gust=0.1,
                 rho=0.9, rng=None):
    """Wind injection (MW) at times ``t``: a smooth on/off window with AR(1) gusts.

    ``wind(t) = wind_mw s(t) (1 + g(t))``, ``s`` the raised-cosine switch of ``wind_rise``
    seconds at ``wind_on`` and ``wind_off``, ``g`` an AR(1) path of coefficient ``rho`` in
    (-1, 1) and standard deviation ``gust``.  ``t`` as :func:`load_profile`'s;
    ``wind_rise > 0``, ``gust >= 0``, ``wind_off > wind_on``; else :class:`ScenarioError`.
    """
    t = _times(t)
    for name, value in dict(wind_mw=wind_mw, wind_on=wind_on, wind_off=wind_off).items():
        check_real(value, name)
    check_real(wind_rise, "wind_rise", positive=True)
    check_real(gust, "gust", nonnegative=True)
    if not wind_off > wind_on:
        raise ScenarioError(f"`wind_off` must exceed `wind_on`; got wind_on={wind_on}, "
                            f"wind_off={wind_off}")
    rho = _rho(rho)
    rng = _generator(rng)
    on = np.clip((t - wind_on) / wind_rise, 0, 1)
    off = np.clip((wind_off - t) / wind_rise, 0, 1)
    s = np.minimum(0.5 - 0.5 * np.cos(np.pi * on), 0.5 - 0.5 * np.cos(np.pi * off))
    return wind_mw * s * (1 + _ar1(t.size, gust, rho, rng))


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
        """Cartesian truth ``[v_x; v_y]`` at instant ``k`` (``-len(t) <= k < len(t)``,
        negative from the end)."""
        k = check_index(k, "k", self.t.size)
        return np.concatenate([self.V[k].real, self.V[k].imag])


def make_scenario(case="case30", *, t_start=0.0, t_end=20.0, rate=30.0, wind_bus=4,
                  wind_mw=40.0, wind_on=2.0, wind_off=14.0, wind_rise=0.3, gust=0.1,
                  ramp=0.002, cycle=0.01, period=3.0, load_noise=0.002, seed=0,
                  warm_start=True, progress=False) -> Scenario:
    """Solve the power flow at every PMU instant of ``[t_start, t_end)``.

    Parameters
    ----------
    case : str or Network
    t_start, t_end, rate : float
        Time span (s) and PMU rate (Hz).
    wind_bus, wind_mw, wind_on, wind_off, wind_rise, gust : see :func:`wind_profile`.
    ramp, cycle, period, load_noise : see :func:`load_profile`.
    seed : int
    warm_start : bool
        Start the Newton power flow of each instant from the solution of the previous one
        (the first from the case's own voltages).  Both starts converge to the power-flow
        tolerance of :func:`~pmuse_opt.solve_power_flow`; the warm start needs fewer Newton
        iterations (``tests/scenarios/test_streams.py`` compares the two,
        ``benchmarks/scenario_frame.py`` times them).
    progress : bool
        Show a tqdm progress bar over the power flows.

    At most :data:`MAX_INSTANTS` instants (one power flow each) are solved.

    Raises
    ------
    ScenarioError
        On an invalid argument (an unknown case raises the ``CaseError`` of
        :func:`~pmuse_opt.load_case`).
    """
    for name, value in dict(t_start=t_start, t_end=t_end, wind_mw=wind_mw, wind_on=wind_on,
                            wind_off=wind_off, ramp=ramp, cycle=cycle).items():
        check_real(value, name)
    for name, value in dict(rate=rate, wind_rise=wind_rise, period=period).items():
        check_real(value, name, positive=True)
    for name, value in dict(gust=gust, load_noise=load_noise).items():
        check_real(value, name, nonnegative=True)
    if not t_end > t_start:
        raise ScenarioError(f"`t_end` must exceed `t_start`; got t_start={t_start}, "
                            f"t_end={t_end}")
    if not wind_off > wind_on:
        raise ScenarioError(f"`wind_off` must exceed `wind_on`; got wind_on={wind_on}, "
                            f"wind_off={wind_off}")
    n_inst = (t_end - t_start) * rate
    if not n_inst < MAX_INSTANTS + 0.5:  # also catches an overflow to inf
        raise ScenarioError(f"the span [{t_start}, {t_end}) s at {rate} Hz has {n_inst:.3g} "
                            f"instants, each a power flow; at most {MAX_INSTANTS} are solved")
    if int(round(n_inst)) < 1:
        raise ScenarioError(f"the span [{t_start}, {t_end}) s at {rate} Hz has no instant")
    seed = check_int(seed, "seed")
    warm_start = check_flag(warm_start, "warm_start")
    progress = check_flag(progress, "progress")
    if isinstance(wind_bus, (bool, np.bool_)) or not isinstance(wind_bus, Integral):
        raise ScenarioError(f"`wind_bus` must be an integer bus id; got {wind_bus!r}")
    if not isinstance(case, (str, Network)):
        raise ScenarioError(f"`case` must be a case name, a .m path or a Network; got "
                            f"{type(case).__name__}")
    net = case if isinstance(case, Network) else load_case(case)
    rng = np.random.default_rng(seed)
    # every instant t_start + k / rate < t_end (a count within 1e-6 of an integer is that
    # integer: 16 s at 30 Hz is 480 instants, 0.95 s is 29)
    t = t_start + np.arange(int(np.ceil((t_end - t_start) * rate - 1e-6))) / rate
    scale = load_profile(t, ramp=ramp, cycle=cycle, period=period, noise=load_noise, rng=rng)
    wind = wind_profile(t, wind_mw=wind_mw, wind_on=wind_on, wind_off=wind_off,
                        wind_rise=wind_rise, gust=gust, rng=rng)
    bus = net.ppc["bus"]
    rows = np.flatnonzero(bus[:, 0].astype(int) == int(wind_bus))
    if rows.size != 1 or int(wind_bus) not in net.bus_index:
        # an isolated (type 4) bus is in the table but not in the power flow: no wind
        raise ScenarioError(f"`wind_bus` {net.not_a_bus(wind_bus)}")
    base = bus[:, [_PD, _QD]].copy()
    V = np.empty((t.size, net.n_bus), dtype=complex)
    start = net
    for k in tqdm(range(t.size), desc=f"power flows ({net.name})", unit="pf", leave=False,
                  disable=not progress):
        loads = base * scale[k]
        loads[rows[0], 0] -= wind[k]
        pf = solve_power_flow(start, loads=loads)
        V[k] = pf.V
        if warm_start:  # the case's VM, VA columns are Newton's start (MATPOWER convention)
            start_bus = bus.copy()
            start_bus[:, [_VM, _VA]] = pf.ppc["bus"][:, [_VM, _VA]]
            start = replace(net, ppc={**net.ppc, "bus": start_bus})
    params = dict(case=net.name, t_start=t_start, t_end=t_end, rate=rate, wind_bus=wind_bus,
                  wind_mw=wind_mw, wind_on=wind_on, wind_off=wind_off, wind_rise=wind_rise,
                  gust=gust, ramp=ramp, cycle=cycle, period=period, load_noise=load_noise,
                  seed=seed, warm_start=warm_start)
    return Scenario(net=net, t=t, V=V, load_scale=scale, wind_mw=wind, events=(wind_on, wind_off),
                    params=params)
