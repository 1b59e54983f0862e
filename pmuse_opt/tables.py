r"""Engineering tables of a state: per bus, per branch and per meter (pandas DataFrames).

These are what :attr:`EstimationResult.buses`, ``.branches`` and ``.measurements`` return;
the functions take the network and complex bus voltages, so they serve any state (the
power-flow truth too).

Units
-----
Powers in MW / MVAr (per unit times ``net.base_mva``), angles in degrees, currents in kA:
``I_base = S_base / (sqrt(3) V_base)`` with the bus's base kV (NaN where the case gives
base kV 0, as MATPOWER's case14 does at every bus).

Branch quantities (pypower's ``Yf``, ``Yt``; out-of-service branches are zero rows, their
currents 0 kA also where an end has no base kV)

.. math:: S_f = V_f \overline{(Y_f V)}, \qquad S_t = V_t \overline{(Y_t V)}, \qquad
          \mathrm{loss} = S_f + S_t,

injections :math:`S = V \overline{(Y_{bus} V)}`: generation minus load, ``Pg - Pd`` (the bus
shunts are in :math:`Y_{bus}`, so their power is not in the injection, as in the power
flow's ``Sbus``).

Circuits
--------
MATPOWER numbers no circuits: the circuit of a branch is its 1-based rank among the
branch-table rows that join the same (from bus, to bus) pair in the same orientation,
in table order (:attr:`Network.branch_circuit`).  ``read_measurements`` addresses branches by
the same key.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .errors import SolverError
from .network import Network, check_bus_voltages

__all__ = ["bus_table", "branch_table"]


def _check_net(net) -> None:
    if not isinstance(net, Network):
        raise SolverError(f"`net` must be a Network (see load_case); got {type(net).__name__}")


def _check_std(net: Network, std, name: str) -> np.ndarray:
    """A per-bus standard deviation: real, shape (n_bus,), each >= 0 and finite, or NaN
    (unknown, as where the gain is singular); else SolverError naming it and the bus."""
    try:
        a = np.asarray(std)
    except Exception:  # noqa: BLE001 - ragged input
        raise SolverError(f"`{name}` must be an array of standard deviations, one per bus; "
                          f"got {type(std).__name__}") from None
    if a.dtype.kind not in "iuf":
        raise SolverError(f"`{name}` must be an array of real standard deviations, one per "
                          f"bus; got dtype {a.dtype}")
    if a.shape != (net.n_bus,):
        raise SolverError(f"`{name}` must have shape ({net.n_bus},), one per bus of {net.name}; "
                          f"got shape {a.shape}")
    a = a.astype(float)
    bad = np.flatnonzero(~(np.isnan(a) | ((a >= 0) & np.isfinite(a))))
    if bad.size:
        raise SolverError(f"`{name}` must be >= 0 and finite (NaN where unknown); bus "
                          f"{int(net.bus_ids[bad[0]])} has {a[bad[0]]}")
    return a


def bus_table(net: Network, V, *, vm_std=None, va_std=None) -> pd.DataFrame:
    """One row per bus: ``bus, vm, va_deg, vm_std, va_std_deg, p_inj_mw, q_inj_mvar``.

    ``vm_std`` (p.u.) and ``va_std`` (radians) are the standard deviations of the
    magnitude and angle when known (NaN otherwise).

    Raises
    ------
    SolverError
        Naming the argument: ``net`` not a Network, ``V`` not ``n_bus`` finite voltages
        (:func:`pmuse_opt.network.check_bus_voltages`), a standard deviation of the wrong
        shape, negative or infinite.
    """
    _check_net(net)
    V = check_bus_voltages(net, V, SolverError)
    vm_std = None if vm_std is None else _check_std(net, vm_std, "vm_std")
    va_std = None if va_std is None else _check_std(net, va_std, "va_std")
    return _bus_table(net, V, vm_std, va_std)


def _bus_table(net: Network, V: np.ndarray, vm_std=None, va_std=None) -> pd.DataFrame:
    """:func:`bus_table` of checked arguments (non-finite voltages give NaN rows: the
    tables of a failed estimate)."""
    S = V * np.conj(net.Ybus @ V) * net.base_mva
    nan = np.full(V.size, np.nan)
    return pd.DataFrame({
        "bus": np.asarray(net.bus_ids, dtype=np.int64),
        "vm": np.abs(V),
        "va_deg": np.rad2deg(np.angle(V)),
        "vm_std": nan if vm_std is None else np.asarray(vm_std, dtype=float),
        "va_std_deg": nan if va_std is None else np.rad2deg(np.asarray(va_std, dtype=float)),
        "p_inj_mw": S.real,
        "q_inj_mvar": S.imag,
    })


def branch_table(net: Network, V) -> pd.DataFrame:
    """One row per branch-table row (module docstring): ``from_bus, to_bus, circuit,
    in_service, p_from_mw, q_from_mvar, p_to_mw, q_to_mvar, loss_mw, loss_mvar,
    i_from_ka, i_to_ka``.

    Raises
    ------
    SolverError
        ``net`` not a Network or ``V`` not ``n_bus`` finite voltages, named.
    """
    _check_net(net)
    return _branch_table(net, check_bus_voltages(net, V, SolverError))


def _branch_table(net: Network, V: np.ndarray) -> pd.DataFrame:
    """:func:`branch_table` of checked arguments (non-finite voltages give NaN rows)."""
    If, It, Sf, St = net.branch_flows(V)
    Sf, St = Sf * net.base_mva, St * net.base_mva
    f, t = net.branch_from, net.branch_to
    ib = net.current_base_ka
    ib_f = np.where(f >= 0, ib[np.maximum(f, 0)], np.nan)
    ib_t = np.where(t >= 0, ib[np.maximum(t, 0)], np.nan)
    on = np.asarray(net.branch_in_service, dtype=bool)
    return pd.DataFrame({
        "from_bus": net.branch[:, 0].astype(np.int64),
        "to_bus": net.branch[:, 1].astype(np.int64),
        "circuit": net.branch_circuit,
        "in_service": on,
        "p_from_mw": Sf.real, "q_from_mvar": Sf.imag,
        "p_to_mw": St.real, "q_to_mvar": St.imag,
        "loss_mw": (Sf + St).real, "loss_mvar": (Sf + St).imag,
        # an open branch carries no current, whatever its ends' base kV (an isolated or
        # base-kV-0 end has none)
        "i_from_ka": np.where(on, np.abs(If) * ib_f, 0.0),
        "i_to_ka": np.where(on, np.abs(It) * ib_t, 0.0),
    })
