r"""pandapower nets in and out: ``from_pandapower`` and ``to_pandapower``.

pandapower is optional (``pip install pmuse_opt[pandapower]``): it is imported inside the
functions, and a missing installation raises :class:`~pmuse_opt.errors.CaseError`.  Both
functions refuse anything but a ``pandapowerNet`` with a :class:`~pmuse_opt.errors.CaseError`
naming the argument, and wrap a failure of pandapower's conversion in one.

Network
-------
The net is converted by pandapower's own ``to_ppc`` (the internal pypower case ``ppci`` its
power flow uses: lines, transformers, impedances, shunts, ext_grid as reference) and loaded
with the table checks of :func:`pmuse_opt.load_case` (bus id 0 allowed).  ``to_ppc``
leaves out what pandapower's power flow leaves out: out-of-service buses, buses that are not
supplied (no path to an ext_grid or slack), out-of-service lines and transformers, and
branches at an unsupplied bus.  What stays is mapped with pandapower's own lookups, as its
estimator does:

* bus: ``net._pd2ppc_lookups["bus"][b]`` is the ``ppci`` row of pandapower bus ``b`` (a row
  at or past the end means ``b`` is not in the case).  Buses that closed bus-bus switches fuse
  share one row, one state, and carry the smallest pandapower index of the group as bus id;
  the other bus ids are the pandapower indices.  Rows without a pandapower bus (the auxiliary
  bus at the open end of a line switch, the star point of a trafo3w, the internal bus of an
  xward) get ids above the largest pandapower index.
* branch: ``net._pd2ppc_lookups["branch"][etype] = (start, end)`` gives the rows of the
  element table (in table order) in pandapower's full branch table, and
  ``ppci["internal"]["branch_is"]`` which of those rows are in ``ppci``; the pmuse branch of
  element ``e`` at position ``k`` of its table is ``cumsum(branch_is)[start + k] - 1``.
  A line with an open switch at one end, or with one end at an out-of-service bus, stays in
  the case, that end moved to an auxiliary bus (its meters there measure the flow into the
  open end).

The angle reference is the ext_grid's (its ``va_degree`` is the slack angle of the case).
Of several ext_grids (or slack gens) the power flow holds every angle, the estimate only
the slack's, where pandapower's estimator holds them all (two ext_grids at 10 and 7
degrees, SCADA P/Q meters: the estimates differ by 2.6e-3 p.u.): ``v`` and ``va`` meters at
the other reference buses hold them, and an island without the slack needs them (else
:class:`~pmuse_opt.errors.NotObservableError`).
A bus with an in-service load, sgen, storage, ... whose powers are 0 or cancel gets a
generator row with ``PG = QG = 0``: it is not in ``Network.zero_injection_buses``, as it is
not a zero injection to pandapower's estimator (``zero_injection="no_inj_bus"``).
Loads are constant power: ``to_ppc`` writes their nominal ``p_mw``/``q_mvar``, and the
``const_z_*_percent``/``const_i_*_percent`` parts that ``runpp`` models
(``voltage_depend_loads=True``, its default) are not in :func:`~pmuse_opt.solve_power_flow`
(an 80 % constant-impedance 2 MW load at 0.965 p.u.: 2.1e-3 p.u. off ``runpp``); the
estimate is not affected, its meters measure the injections.
The branch table keeps the 13 MATPOWER columns: what ``to_ppc`` puts beside them for an
in-service branch, a shunt conductance (line ``g_us_per_km``; a transformer's magnetising
branch, ``pfe_kw`` or ``i0_percent`` nonzero) or an asymmetric impedance, is not represented
and is refused with a :class:`~pmuse_opt.errors.CaseError` naming the element; so are
in-service TCSC, SVC, SSC, VSC, B2B VSC and DC line (``dcline``) elements, which ``to_ppc``
keeps outside those tables or leaves out, and a line or impedance whose two ends closed
bus-bus switches fuse into one bus (a branch from a bus to itself), which pandapower's
power flow accepts.

Measurements (``net.measurement``)
----------------------------------
Per unit on ``net.sn_mva`` and the bus's ``vn_kv``:

===========  ====================  =======================================================
pandapower   element               pmuse
===========  ====================  =======================================================
p, q         bus                   ``p_inj = -p_mw / sn``, ``q_inj = -q_mvar / sn``: pandapower
                                   counts load positive; both exclude the power of bus shunts
                                   (the shunts are in ``Ybus``; so are the ``pz_mw``/``qz_mvar``
                                   parts of wards and xwards), sigma ``std_dev / sn``
v            bus                   ``vm2 = v^2``, sigma ``2 v std_dev`` (first-order propagation)
v + va       bus                   ``v_re = v cos(va)``, ``v_im = v sin(va)`` with sigma
                                   ``sqrt(std_v^2 + (v std_va)^2)`` each (va in radians); the
                                   ``v`` row is then used only for the phasor
p, q         line / trafo, side    ``p_flow``, ``q_flow`` at ``from`` / ``to`` (trafo: hv = from,
                                   lv = to; a bus index as side picks the end at that bus)
i            line / trafo, side    ``im2 = (i / I_base)^2``, ``I_base = sn / (sqrt(3) vn_kv)``
                                   (kA), sigma ``2 |i| std_dev / I_base^2``
i + ia       line / trafo, side    ``i_re``, ``i_im`` (as for voltages)
===========  ====================  =======================================================

Several rows at one place are merged as pandapower's estimator merges them: rows of one type
at one bus (or one fused group) or one branch end become their weighted mean
``sum(z_k / s_k^2) / sum(1 / s_k^2)`` with ``s = sum(1 / s_k^2)^(-1/2)``, before the
conversions above (for ``p``/``q`` flows, which are linear, separate rows are kept: same
least-squares problem).  The injection of a fused group is the sum over its buses,
``z = sum_b zbar_b`` with ``s^2 = sum_b s_b^2``; a group in which a bus carrying an
in-service load, generator, ext_grid, storage, ward or motor has no such row is refused
(its injection is not measured).  Like pandapower's estimator, every auxiliary bus without a
generator gets the virtual zero injection ``p_inj = q_inj = 0`` with sigma ``1e-6``
(source ``"pseudo"``): nothing is connected there.

Refused with a :class:`~pmuse_opt.errors.MeasurementError` naming the row: a ``value`` or
``std_dev`` that is not a real number (a string, None, a bool), an element or side index
that is a bool, a ``std_dev`` outside ``[SIGMA_MIN, SIGMA_MAX]`` of
:mod:`pmuse_opt.measurements`, a negative magnitude (``v``, ``i``: squared, it would read
as positive), an angle (``va``, ``ia``) without the magnitude at the same place, trafo3w
and other element types, an element index that is not in the net, and a meter on an
element that is not in the converted case (out of service, at an out-of-service or
unsupplied bus, or otherwise dropped by ``to_ppc``).
pandapower's estimator drops such meters (bus meters with a warning, branch meters without
one); ``skip_out_of_service=True`` does the same.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import CaseError, MeasurementError
from ..measurements import SIGMA_MAX, SIGMA_MIN, MeasurementSet
from ..tables import _branch_table
from ..network import Network, _network_from_ppc, check_bus_voltages

__all__ = ["from_pandapower", "to_pandapower"]

#: sigma (p.u.) of pandapower's virtual zero injections at auxiliary buses
_AUX_SIGMA = 1e-6
#: tables whose in-service rows put power into their bus (shunts are in Ybus)
_INJECTING = ("load", "sgen", "gen", "ext_grid", "storage", "ward", "xward", "motor",
              "asymmetric_load", "asymmetric_sgen")
_MEAS_COLUMNS = ("measurement_type", "element_type", "element", "value", "std_dev", "side")


def _import_pandapower():
    try:
        import pandapower  # noqa: F401
        from pandapower.auxiliary import pandapowerNet
        from pandapower.converter.pypower.to_ppc import to_ppc
    except ImportError:
        raise CaseError("pandapower is not installed; install the optional extra with "
                        "`pip install pmuse_opt[pandapower]`") from None
    return to_ppc, pandapowerNet


def _check_net(pp_net):
    """``to_ppc`` after checking that ``pp_net`` is a pandapower net with buses."""
    to_ppc, pandapower_net = _import_pandapower()
    if not isinstance(pp_net, pandapower_net):
        raise CaseError("`pp_net` must be a pandapower net (pandapower.auxiliary.pandapowerNet);"
                        f" got {type(pp_net).__name__}")
    for table in ("bus", "line", "trafo", "ext_grid"):
        if table not in pp_net or not hasattr(pp_net[table], "index"):
            raise CaseError(f"`pp_net` has no table `{table}`: not a complete pandapower net")
    if len(pp_net.bus) == 0:
        raise CaseError("`pp_net` has no buses")
    try:
        sn = float(pp_net.sn_mva)
    except (TypeError, ValueError, KeyError, AttributeError):
        sn = float("nan")
    if not (math.isfinite(sn) and sn > 0):
        raise CaseError(f"`pp_net.sn_mva` must be a finite positive number; got "
                        f"{pp_net.get('sn_mva')!r}")
    index = pp_net.bus.index
    if not (index.is_unique and np.issubdtype(index.dtype, np.integer) and index.min() >= 0):
        raise CaseError("`pp_net.bus` must have a unique non-negative integer index; got "
                        f"{index.dtype} {list(index[:5])}...")
    return to_ppc


@dataclass(frozen=True)
class _Conversion:
    net: Network            # the pmuse network (ppci rows and branches, in ppci order)
    lookup: np.ndarray      # pandapower bus index -> ppci row (past the end: not in the case)
    ext: np.ndarray         # ppci row -> pmuse bus id
    branch_row: dict        # etype -> {element index: ppci branch row (trafo3w: 3 rows)}
    aux_rows: np.ndarray    # ppci rows without a pandapower bus and without a generator

    def bus_row(self, b: int) -> int:
        """ppci row of pandapower bus ``b``, or -1 when it is not in the converted case."""
        r = int(self.lookup[b]) if 0 <= b < self.lookup.size else -1
        return r if 0 <= r < self.ext.size else -1


def _state_ids(pp_net, lookup: np.ndarray, n_rows: int) -> np.ndarray:
    """The bus id of each ppci row.

    A fused group takes its smallest pandapower index; rows without a pandapower bus
    (pandapower's auxiliary buses) get ids above the largest index.
    """
    pp_bus = np.asarray(pp_net.bus.index, dtype=np.int64)
    ok = pp_bus < lookup.size
    rows = np.full(pp_bus.size, -1, dtype=np.int64)
    rows[ok] = lookup[pp_bus[ok]]
    ext = np.full(n_rows, -1, dtype=np.int64)
    for b, r in sorted(zip(pp_bus.tolist(), rows.tolist()), reverse=True):
        if 0 <= r < n_rows:
            ext[r] = b
    aux = ext < 0
    ext[aux] = pp_bus.max() + 1 + np.arange(aux.sum())
    return ext


def _network(pp_net) -> _Conversion:
    to_ppc = _check_net(pp_net)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ppc = to_ppc(pp_net, init="flat", calculate_voltage_angles=True)
        lookup = np.asarray(pp_net._pd2ppc_lookups["bus"], dtype=np.int64)
        ranges = dict(pp_net._pd2ppc_lookups.get("branch", {}))
        branch_is = np.asarray(ppc["internal"]["branch_is"], dtype=bool)
    except Exception as exc:  # pandapower raises builtins and its own errors alike
        raise CaseError(f"pandapower's to_ppc could not convert `pp_net`: "
                        f"{type(exc).__name__}: {exc}") from None
    _refuse_unrepresented(pp_net, ppc, ranges, branch_is)
    _refuse_devices(pp_net)
    n_rows = ppc["bus"].shape[0]
    if n_rows == 0:
        raise CaseError("`pp_net` has no supplied in-service bus (pandapower's to_ppc left "
                        "none)")
    ext = _state_ids(pp_net, lookup, n_rows)
    ppci_row = np.cumsum(branch_is) - 1
    branch_row = {}
    for etype, (start, end) in ranges.items():
        if etype == "trafo3w" and etype in pp_net and 3 * len(pp_net[etype]) == end - start:
            # blocks of n rows: hv, mv, lv; an element's three ppci rows (-1: not in ppci)
            n = len(pp_net[etype])
            branch_row[etype] = {
                int(e): tuple(int(ppci_row[start + w * n + k]) if branch_is[start + w * n + k]
                              else -1 for w in range(3))
                for k, e in enumerate(pp_net[etype].index)
                if any(branch_is[start + w * n + k] for w in range(3))}
            continue
        if etype not in pp_net or len(pp_net[etype]) != end - start:
            continue
        index = pp_net[etype].index
        branch_row[etype] = {int(e): int(ppci_row[start + k]) for k, e in enumerate(index)
                             if branch_is[start + k]}
    bus = np.array(ppc["bus"][:, :13], dtype=float)
    gen = np.array(ppc["gen"][:, :21], dtype=float)
    branch = np.array(ppc["branch"][:, :13], dtype=float)
    loops = np.flatnonzero((branch[:, 0] == branch[:, 1]) & (branch[:, 10] == 1))
    if loops.size:  # both ends fused by closed bus-bus switches: named, not a ppci row
        full = int(np.flatnonzero(branch_is)[loops[0]])
        group = sorted(int(b) for b in pp_net.bus.index
                       if int(b) < lookup.size and lookup[int(b)] == int(branch[loops[0], 0]))
        raise CaseError(f"`pp_net`: {_element_of(pp_net, ranges, full)} connects buses that "
                        f"closed bus-bus switches fuse into one ({group}), which a pmuse "
                        "Network does not represent (a branch from a bus to itself); open a "
                        "switch of the group or take the element out of service")
    has_pp = np.zeros(n_rows, dtype=bool)
    pp_rows = lookup[np.asarray(pp_net.bus.index, dtype=np.int64)]
    has_pp[pp_rows[(pp_rows >= 0) & (pp_rows < n_rows)]] = True
    has_gen = np.zeros(n_rows, dtype=bool)
    has_gen[gen[:, 0].astype(np.int64)] = True
    aux_rows = np.flatnonzero(~has_pp & ~has_gen)
    # an in-service load, sgen, storage, ... makes its bus's injection unknown even where
    # its powers are 0 or cancel (PD = QD = 0): a generator row with PG = QG = 0 keeps such a
    # bus out of Network.zero_injection_buses (place_pmus, synthesize), as pandapower's
    # estimator (zero_injection="no_inj_bus") and from_power_grid_model keep it out
    sourced = np.zeros(n_rows, dtype=bool)
    for b in _injecting_buses(pp_net):
        r = int(lookup[b]) if 0 <= b < lookup.size else -1
        if 0 <= r < n_rows:
            sourced[r] = True
    gen_on = np.zeros(n_rows, dtype=bool)
    gen_on[gen[gen[:, 7] > 0, 0].astype(np.int64)] = True
    zero = np.flatnonzero(sourced & ~gen_on & np.all(bus[:, 2:4] == 0, axis=1))
    if zero.size:
        extra = np.zeros((zero.size, gen.shape[1]))
        extra[:, 0], extra[:, 5], extra[:, 6], extra[:, 7] = zero, 1.0, ppc["baseMVA"], 1
        gen = np.vstack([gen, extra])
    bus[:, 0] = ext
    branch[:, 0] = ext[branch[:, 0].astype(np.int64)]
    branch[:, 1] = ext[branch[:, 1].astype(np.int64)]
    gen[:, 0] = ext[gen[:, 0].astype(np.int64)]
    name = str(pp_net.name) if getattr(pp_net, "name", None) else "pandapower"
    # bus ids are pandapower's 0-based indices: 0 is a valid id here
    net = _network_from_ppc(name, {"baseMVA": float(ppc["baseMVA"]), "bus": bus, "gen": gen,
                                   "branch": branch}, min_bus_id=0)
    return _Conversion(net, lookup, ext, branch_row, aux_rows)


_EXTRA_COLUMNS = {
    "branch_g": "a shunt conductance (line g_us_per_km; trafo magnetising branch: pfe_kw, or "
                "i0_percent, whose pi equivalent has a conductance even with pfe_kw = 0)",
    "branch_r_asym": "an asymmetric resistance", "branch_x_asym": "an asymmetric reactance",
    "branch_g_asym": "an asymmetric conductance", "branch_b_asym": "an asymmetric susceptance",
}


#: pandapower tables that ``to_ppc`` keeps outside the MATPOWER bus/branch/gen tables
#: (``ppc["tcsc"]``, ``ppc["svc"]``, ...): a pmuse Network would silently lack them.  A
#: ``dcline`` is not in ``to_ppc``'s case at all (``runpp`` adds it as two generators
#: first): a 0.5 MW line was missing from the power flow (1.6e-2 p.u. off ``runpp``) and
#: its buses counted as zero injections
_DEVICES = ("tcsc", "svc", "ssc", "vsc", "b2b_vsc", "dcline")


def _refuse_devices(pp_net) -> None:
    """Refuse in-service FACTS / converter elements and DC lines, which the case would
    silently miss."""
    for table in _DEVICES:
        if table not in pp_net or not hasattr(pp_net[table], "index") or len(pp_net[table]) == 0:
            continue
        t = pp_net[table]
        on = t.in_service.values.astype(bool) if "in_service" in t.columns \
            else np.ones(len(t), dtype=bool)
        if on.any():
            raise CaseError(f"`pp_net`: {table} {t.index[on][0]} is in service, but a pmuse "
                            "Network (MATPOWER bus and branch tables) does not represent "
                            f"pandapower's {table} elements; take it out of service or leave "
                            "it out")


def _element_of(pp_net, ranges: dict, row: int) -> str:
    """The pandapower element behind row ``row`` of pandapower's full branch table."""
    for etype, (start, end) in ranges.items():
        if not (start <= row < end and etype in pp_net):
            continue
        n = len(pp_net[etype])
        if n == end - start:
            return f"{etype} {pp_net[etype].index[row - start]}"
        if etype == "trafo3w" and 3 * n == end - start:  # blocks of n rows: hv, mv, lv
            side = ("hv", "mv", "lv")[(row - start) // n]
            return f"trafo3w {pp_net[etype].index[(row - start) % n]} ({side} winding)"
    return f"branch row {row} of pandapower's branch table"


def _refuse_unrepresented(pp_net, ppc, ranges: dict, branch_is: np.ndarray) -> None:
    """Refuse in-service branch terms that the 13 MATPOWER branch columns cannot hold.

    ``to_ppc`` moves them out of ``ppci["branch"]`` into ``ppci["branch_g"]`` etc.; dropping
    them would change ``Ybus`` and the flows.  pandapower gives one entry per row of its full
    branch table, or (pandapower 3.5: when a branch is out of service) one per row of
    ``ppci["branch"]``, the in-service rows; any other length is refused, not skipped.
    """
    full_rows = np.flatnonzero(branch_is)
    for col, what in _EXTRA_COLUMNS.items():
        if col not in ppc:
            continue
        vals = np.asarray(ppc[col]).ravel()
        if vals.shape == branch_is.shape:
            bad = np.flatnonzero(branch_is & (vals != 0))
        elif vals.shape == full_rows.shape:
            bad = full_rows[np.flatnonzero(vals != 0)]
            vals = np.zeros(branch_is.shape, dtype=vals.dtype)
            vals[full_rows] = np.asarray(ppc[col]).ravel()
        else:
            raise CaseError(f"`pp_net`: pandapower's converted case has {what} for "
                            f"{vals.size} branches, but {branch_is.size} branch rows "
                            f"({full_rows.size} in service); cannot tell which elements have it")
        if bad.size:
            raise CaseError(f"`pp_net`: {_element_of(pp_net, ranges, int(bad[0]))} has {what} "
                            f"({complex(vals[bad[0]]).real:g} p.u.), which the MATPOWER branch "
                            "table of a pmuse Network does not represent; set it to zero or "
                            "leave the element out")
    br = np.asarray(ppc["branch"])
    if np.iscomplexobj(br) and np.any(br[:, :13].imag != 0):
        r = int(np.flatnonzero(np.any(br[:, :13].imag != 0, axis=1))[0])
        raise CaseError(f"`pp_net`: row {r} of pandapower's converted branch table has complex "
                        "entries, which the MATPOWER branch table does not represent")


def _bus_state(pp_net, conv: _Conversion, b: int) -> str:
    """Why pandapower bus ``b`` is not in the converted case."""
    if not bool(pp_net.bus.at[b, "in_service"]):
        return f"bus {b} is out of service"
    return (f"bus {b} is not supplied (no in-service path to an ext_grid or slack), so "
            "pandapower's to_ppc dropped it")


def _dropped(i, what: str, skip: bool):
    if skip:
        return None
    raise MeasurementError(f"measurement {i}: {what}; it is not in the converted case, so the "
                           "meter measures nothing pmuse can model (pass "
                           "skip_out_of_service=True to skip such meters as pandapower's "
                           "estimator does)")


def _branch_end(pp_net, conv: _Conversion, etype, element, side, i, skip):
    if etype not in ("line", "trafo"):
        raise MeasurementError(f"measurement {i}: element_type {etype!r} is not supported "
                               "(bus, line and trafo are)")
    table = pp_net[etype]
    if element not in table.index:
        raise MeasurementError(f"measurement {i}: {etype} {element} is not in the net")
    ends = ("from_bus", "to_bus") if etype == "line" else ("hv_bus", "lv_bus")
    names = ("from", "to") if etype == "line" else ("hv", "lv")
    if isinstance(side, str) and side in names:
        s = ("from", "to")[names.index(side)]
    else:
        try:
            if isinstance(side, (bool, np.bool_)):
                raise TypeError
            b = int(side)
            if b != side:
                raise ValueError
        except (TypeError, ValueError, OverflowError):
            raise MeasurementError(f"measurement {i}: side {side!r} of {etype} {element} must "
                                   f"be one of {names} or a bus index") from None
        at = [int(table.at[element, e]) for e in ends]
        if b not in at:
            raise MeasurementError(f"measurement {i}: side bus {b} is not an end of "
                                   f"{etype} {element} ({at})")
        s = ("from", "to")[at.index(b)]
    end_bus = int(table.at[element, ends[0 if s == "from" else 1]])
    row = conv.branch_row.get(etype, {}).get(int(element))
    if row is None:
        if not bool(table.at[element, "in_service"]):
            why = f"{etype} {element} is out of service"
        else:
            why = f"{etype} {element} was dropped by pandapower's to_ppc"
            for e in ends:
                b = int(table.at[element, e])
                if conv.bus_row(b) < 0:
                    why = f"{etype} {element} ends at bus {b}: " + _bus_state(pp_net, conv, b)
                    break
        return _dropped(i, why, skip)
    return row, s, end_bus


def _merge(rows):
    """Weighted mean of ``[(i, z, s), ...]``: ``(first i, zbar, sbar)``."""
    w = np.array([1.0 / (s * s) for _, _, s in rows])
    z = np.array([z for _, z, _ in rows])
    return rows[0][0], float(w @ z / w.sum()), float(1.0 / math.sqrt(w.sum()))


def _injecting_buses(pp_net) -> set:
    out = set()
    for table in _INJECTING:
        if table in pp_net and hasattr(pp_net[table], "columns") and len(pp_net[table]) \
                and "bus" in pp_net[table].columns:
            t = pp_net[table]
            on = t.in_service.values.astype(bool) if "in_service" in t.columns \
                else np.ones(len(t), dtype=bool)
            out.update(int(b) for b in t.bus.values[on])
    return out


def _real(value, i, column: str) -> float:
    """``value`` of column ``column`` of measurement row ``i`` as a float: a real number
    (not a string, a bool, None or a complex number)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)):
        raise MeasurementError(f"measurement {i}: {column} {value!r} must be a real number")
    try:
        return float(value)
    except OverflowError:   # an int beyond float64
        raise MeasurementError(f"measurement {i}: {column} {value!r} is beyond "
                               "float64") from None


def _element_index(value, i) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise MeasurementError(f"measurement {i}: element {value!r} must be an integer "
                               "index")
    try:
        e = int(value)
        if e != value:
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise MeasurementError(f"measurement {i}: element {value!r} must be an integer "
                               "index") from None
    return e


def from_pandapower(pp_net, *, skip_out_of_service: bool = False):
    """A :class:`~pmuse_opt.Network` and :class:`~pmuse_opt.MeasurementSet` from a pandapower net.

    Parameters
    ----------
    pp_net : pandapowerNet
        With its measurements in ``pp_net.measurement`` (may be empty: then the returned
        set is None).
    skip_out_of_service : bool, default False
        Skip meters on elements that are not in the converted case (out of service, at an
        out-of-service or unsupplied bus) as pandapower's estimator does, instead of
        refusing them.

    Returns
    -------
    (Network, MeasurementSet or None)
        Conversions as in the module docstring.

    Raises
    ------
    CaseError
        ``pp_net`` not a pandapower net, pandapower missing, or a net element that cannot be
        represented.
    MeasurementError
        A measurement row that cannot be converted (named by its index).
    """
    if not isinstance(skip_out_of_service, bool):
        raise CaseError("`skip_out_of_service` must be True or False; got "
                        f"{skip_out_of_service!r}")
    conv = _network(pp_net)
    net = conv.net
    skip = skip_out_of_service
    sn = float(pp_net.sn_mva)
    meas = pp_net.measurement if "measurement" in pp_net else None
    if meas is None or len(meas) == 0:
        return net, None
    missing = [c for c in _MEAS_COLUMNS if c not in getattr(meas, "columns", ())]
    if missing:
        raise MeasurementError(f"`pp_net.measurement` lacks the columns {missing}")
    vn = pp_net.bus.vn_kv
    recs = []
    injection = {}   # (kind, ppci row) -> {pandapower bus: [(i, z, s), ...]}
    angle = {}       # place -> [(i, z, s), ...]
    magnitude = {}
    for i, r in meas.iterrows():
        mtype, etype = str(r.measurement_type), str(r.element_type)
        element = _element_index(r.element, i)
        value, sd = _real(r.value, i, "value"), _real(r.std_dev, i, "std_dev")
        if not (math.isfinite(value) and math.isfinite(sd) and sd > 0):
            raise MeasurementError(f"measurement {i}: value {value} / std_dev {sd} must be "
                                   "finite with std_dev > 0")
        if not SIGMA_MIN <= sd <= SIGMA_MAX:   # 1e-200 and 1e200 divided by zero (merge)
            raise MeasurementError(f"measurement {i}: std_dev {sd:g} is outside "
                                   f"[{SIGMA_MIN:.3g}, {SIGMA_MAX:.3g}], where its weight "
                                   "1/std_dev^2 is a normal float64")
        if mtype in ("v", "i") and value < 0:   # squared, -1.0 p.u. was read as 1.0
            raise MeasurementError(f"measurement {i}: a magnitude ({mtype}) must be >= 0; "
                                   f"got {value:g}")
        if etype == "bus":
            if mtype not in ("p", "q", "v", "va"):
                raise MeasurementError(f"measurement {i}: type {mtype!r} on a bus is not "
                                       "supported (v, va, p, q are)")
            if element not in pp_net.bus.index:
                raise MeasurementError(f"measurement {i}: bus {element} is not in the net")
            row = conv.bus_row(element)
            if row < 0:
                _dropped(i, _bus_state(pp_net, conv, element), skip)
                continue
            if mtype in ("p", "q"):
                kind = "p_inj" if mtype == "p" else "q_inj"
                injection.setdefault((kind, row), {}).setdefault(element, []).append(
                    (i, -value / sn, sd / sn))
            elif mtype == "v":
                magnitude.setdefault(("bus", row), []).append((i, value, sd))
            else:
                angle.setdefault(("bus", row), []).append(
                    (i, math.radians(value), math.radians(sd)))
            continue
        if mtype not in ("p", "q", "i", "ia"):
            if etype in ("line", "trafo"):
                raise MeasurementError(f"measurement {i}: type {mtype!r} on a {etype} is not "
                                       "supported (p, q, i, ia are)")
        end = _branch_end(pp_net, conv, etype, element, r.side, i, skip)
        if end is None:
            continue
        row, side, end_bus = end
        key = ("branch", row, side)
        if mtype in ("p", "q"):
            recs.append({"kind": "p_flow" if mtype == "p" else "q_flow", "branch": row,
                         "side": side, "value": value / sn, "sigma": sd / sn})
        elif mtype == "i":
            i_base = sn / (math.sqrt(3.0) * float(vn[end_bus]))
            magnitude.setdefault(key, []).append((i, value / i_base, sd / i_base))
        else:
            angle.setdefault(key, []).append((i, math.radians(value), math.radians(sd)))
    if injection:
        members = {}
        for b in pp_net.bus.index:
            rb = conv.bus_row(int(b))
            if rb >= 0:
                members.setdefault(rb, []).append(int(b))
        loaded = _injecting_buses(pp_net)
    for (kind, row), per_bus in injection.items():
        merged = {b: _merge(rows) for b, rows in per_bus.items()}
        first = min(m[0] for m in merged.values())
        lacking = [b for b in members[row] if b not in merged and b in loaded]
        if lacking:
            raise MeasurementError(
                f"measurement {first}: {kind[0]} at bus {sorted(merged)} is part of the "
                f"injection of buses {members[row]}, which closed bus-bus switches fuse into "
                f"one; bus {lacking[0]} of the group has in-service load or generation but no "
                f"{kind[0]} measurement, so the injection of the group is not measured")
        recs.append({"kind": kind, "bus": int(conv.ext[row]),
                     "value": sum(m[1] for m in merged.values()),
                     "sigma": math.sqrt(sum(m[2] ** 2 for m in merged.values()))})
    for key, rows in angle.items():
        if key not in magnitude:
            where = f"bus {conv.ext[key[1]]}" if key[0] == "bus" else \
                f"branch {key[1]} ({key[2]})"
            raise MeasurementError(f"measurement {rows[0][0]}: an angle without the magnitude "
                                   f"at the same place ({where}) cannot be converted")
    for key, rows in magnitude.items():
        _, mag, sd = _merge(rows)
        loc = {"bus": int(conv.ext[key[1]])} if key[0] == "bus" else \
            {"branch": key[1], "side": key[2]}
        if key in angle:
            _, a, sd_a = _merge(angle[key])
            s = math.hypot(sd, mag * sd_a)
            kinds = ("v_re", "v_im") if key[0] == "bus" else ("i_re", "i_im")
            recs.append({"kind": kinds[0], **loc, "value": mag * math.cos(a), "sigma": s})
            recs.append({"kind": kinds[1], **loc, "value": mag * math.sin(a), "sigma": s})
        else:
            kind = "vm2" if key[0] == "bus" else "im2"
            recs.append({"kind": kind, **loc, "value": mag * mag,
                         "sigma": max(2.0 * abs(mag) * sd, sd * sd)})
    if not recs:
        return net, None
    for row in conv.aux_rows:
        for kind in ("p_inj", "q_inj"):
            recs.append({"kind": kind, "bus": int(conv.ext[row]), "value": 0.0,
                         "sigma": _AUX_SIGMA, "source": "pseudo"})
    return net, MeasurementSet.from_records(recs, net=net)


def to_pandapower(pp_net, result, net=None):
    """Write ``pp_net.res_bus_est`` (vm_pu, va_degree, p_mw, q_mvar), ``res_line_est``,
    ``res_trafo_est`` and ``res_trafo3w_est`` from a pmuse estimate.

    The branch tables have pandapower's estimator columns but ``loading_percent``: the
    flows at both ends (``p_from_mw`` ... for lines, ``p_hv_mw`` ... for transformers, hv
    the from end as ``to_ppc`` writes it; ``p_hv_mw``, ``p_mv_mw``, ``p_lv_mw`` ... and the
    star point's ``vm_internal_pu``/``va_internal_degree`` for trafo3w), the losses
    ``pl_mw``/``ql_mvar``, the currents in
    kA and the voltages at both ends, from ``S_f = V_f conj(Yf V)``
    (:func:`pmuse_opt.tables.branch_table`); NaN for an element not in the converted case.

    As pandapower's estimator does: one row per pandapower bus (fused buses share their
    group's voltage), ``p_mw``/``q_mvar`` the bus power in load convention: the group's
    ``-S sn`` with ``S = V conj(Ybus V)`` of the estimate (bus shunts excluded, they are
    in ``Ybus``) at the group's main bus and 0 at the buses merged into it, plus each bus's
    own in-service shunt power ``(p + j q) |V|^2`` (shunt, ward and xward impedance parts),
    NaN for buses out of service or not supplied; a failed estimate (non-finite ``V``)
    gives NaN rows, as its own tables do.  ``net`` is the Network
    of :func:`from_pandapower` (rebuilt if omitted).  ``pp_net`` is converted again, so the
    mapping is that of the net as it is now; an estimate or ``net`` whose bus ids or branch
    ends differ from that conversion (say the bus index was renumbered after
    :func:`from_pandapower`) is refused.

    Returns
    -------
    pandas.DataFrame
        The table written to ``pp_net.res_bus_est``.

    Raises
    ------
    CaseError
        ``pp_net`` not a pandapower net, ``result`` not an estimate, or ``net`` / ``result``
        not matching ``pp_net``'s conversion (naming the first differing bus id).
    """
    import pandas as pd

    _check_net(pp_net)
    if not hasattr(result, "V") or not hasattr(result, "bus_ids"):
        raise CaseError(f"`result` must be an EstimationResult; got {type(result).__name__}")
    try:
        conv = _network(pp_net)
    except CaseError as exc:
        raise CaseError(f"`pp_net` as it is now cannot be converted (was it changed after "
                        f"from_pandapower?): {exc}") from None
    if net is None:
        net = conv.net
    else:
        if not isinstance(net, Network):
            raise CaseError(f"`net` must be the Network of from_pandapower; got "
                            f"{type(net).__name__}")
        _same_buses("`net`", net.bus_ids, conv.net.bus_ids)
        same = net.branch.shape[0] == conv.net.branch.shape[0] and np.array_equal(
            net.branch[:, :2], conv.net.branch[:, :2])
        if not same:
            raise CaseError("`net` does not match `pp_net` as it is now: the branch ends "
                            "differ from pandapower's conversion (was the net edited after "
                            "from_pandapower? convert it again)")
    V = np.asarray(result.V)
    if V.shape != (net.n_bus,):
        raise CaseError(f"`result` does not belong to this net: {V.shape[0]} voltages for "
                        f"{net.n_bus} buses of the converted network")
    # a failed estimate's NaN voltages give NaN rows (as its own tables do), not an error
    V = check_bus_voltages(net, V, CaseError, "result.V", finite=False)
    _same_buses("`result`", np.asarray(result.bus_ids), net.bus_ids)
    sn = float(pp_net.sn_mva)
    # load convention, bus shunts excluded (they are in Ybus): -V conj(Ybus V) sn
    S_load = -V * np.conj(net.Ybus @ V) * sn
    shunt = _shunt_admittance(pp_net)
    merged = pp_net._pd2ppc_lookups.get("merged_bus")
    merged = np.zeros(0, dtype=bool) if merged is None else np.asarray(merged, dtype=bool)
    pos_of = net.bus_index
    idx = pp_net.bus.index
    vm, va, p, q = (np.full(len(idx), np.nan) for _ in range(4))
    for j, b in enumerate(idx):
        r = conv.bus_row(int(b))
        if r < 0:
            continue  # out of service or not supplied
        k = pos_of[int(conv.ext[r])]
        vm[j], va[j] = abs(V[k]), math.degrees(np.angle(V[k]))
        # the group's injection at its main bus, 0 at the buses merged into it (as
        # pandapower's estimator writes it), plus each bus's own shunt power Y |V|^2
        is_merged = bool(merged[b]) if int(b) < merged.size else int(b) != int(conv.ext[r])
        s_b = (0.0 if is_merged else S_load[k]) + shunt.get(int(b), 0.0) * abs(V[k]) ** 2
        p[j], q[j] = s_b.real, s_b.imag
    out = pd.DataFrame({"vm_pu": vm, "va_degree": va, "p_mw": p, "q_mvar": q}, index=idx)
    pp_net["res_bus_est"] = out
    flows = _branch_table(net, V)
    for etype, ends in (("line", ("from", "to")), ("trafo", ("hv", "lv"))):
        if etype not in pp_net or not hasattr(pp_net[etype], "index"):
            continue
        pp_net[f"res_{etype}_est"] = _branch_result(pp_net[etype].index,
                                                    conv.branch_row.get(etype, {}), flows,
                                                    net, V, ends)
    if "trafo3w" in pp_net and hasattr(pp_net["trafo3w"], "index"):
        pp_net["res_trafo3w_est"] = _trafo3w_result(pp_net["trafo3w"].index,
                                                     conv.branch_row.get("trafo3w", {}),
                                                     flows, net, V)
    return out


def _trafo3w_result(index, rows: dict, flows, net, V):
    """pandapower's res_trafo3w_est columns but ``loading_percent`` for the elements
    ``index``: ``to_ppc`` writes a trafo3w as three branches, hv (hv bus to the star point),
    mv and lv (star point to the mv / lv bus); NaN for one not in the converted case, and
    for the columns of a winding whose branch ``to_ppc`` dropped (its bus out of service)."""
    import pandas as pd

    cols = ("p_hv_mw", "q_hv_mvar", "p_mv_mw", "q_mv_mvar", "p_lv_mw", "q_lv_mvar", "pl_mw",
            "ql_mvar", "i_hv_ka", "i_mv_ka", "i_lv_ka", "vm_hv_pu", "va_hv_degree", "vm_mv_pu",
            "va_mv_degree", "vm_lv_pu", "va_lv_degree", "va_internal_degree", "vm_internal_pu")
    out = {c: np.full(len(index), np.nan) for c in cols}
    f, t = net.branch_from, net.branch_to
    for j, e in enumerate(index):
        r3 = rows.get(int(e))
        if r3 is None:
            continue
        # hv at the from end of the hv branch, mv / lv at the to ends of theirs
        for w, r, side in zip(("hv", "mv", "lv"), r3, ("from", "to", "to")):
            if r < 0:
                continue
            out[f"p_{w}_mw"][j] = flows[f"p_{side}_mw"].iat[r]
            out[f"q_{w}_mvar"][j] = flows[f"q_{side}_mvar"].iat[r]
            out[f"i_{w}_ka"][j] = flows[f"i_{side}_ka"].iat[r]
            k = f[r] if side == "from" else t[r]
            out[f"vm_{w}_pu"][j] = abs(V[k])
            out[f"va_{w}_degree"][j] = math.degrees(np.angle(V[k]))
        out["pl_mw"][j] = np.nansum([out[f"p_{w}_mw"][j] for w in ("hv", "mv", "lv")])
        out["ql_mvar"][j] = np.nansum([out[f"q_{w}_mvar"][j] for w in ("hv", "mv", "lv")])
        star = t[r3[0]] if r3[0] >= 0 else f[max(r3[1:])]
        out["vm_internal_pu"][j] = abs(V[star])
        out["va_internal_degree"][j] = math.degrees(np.angle(V[star]))
    return pd.DataFrame(out, index=index)


def _branch_result(index, rows: dict, flows, net, V, ends):
    """pandapower's res_line_est / res_trafo_est columns for the elements ``index``."""
    import pandas as pd

    a, b = ends
    cols = {f"p_{a}_mw": "p_from_mw", f"q_{a}_mvar": "q_from_mvar", f"p_{b}_mw": "p_to_mw",
            f"q_{b}_mvar": "q_to_mvar", "pl_mw": "loss_mw", "ql_mvar": "loss_mvar",
            f"i_{a}_ka": "i_from_ka", f"i_{b}_ka": "i_to_ka"}
    out = {c: np.full(len(index), np.nan) for c in cols}
    for c in (f"vm_{a}_pu", f"va_{a}_degree", f"vm_{b}_pu", f"va_{b}_degree"):
        out[c] = np.full(len(index), np.nan)
    f, t = net.branch_from, net.branch_to
    for j, e in enumerate(index):
        r = rows.get(int(e), -1)
        if r < 0:
            continue
        for c, src in cols.items():
            out[c][j] = flows[src].iat[r]
        for end, k in ((a, f[r]), (b, t[r])):
            if k >= 0:
                out[f"vm_{end}_pu"][j] = abs(V[k])
                out[f"va_{end}_degree"][j] = math.degrees(np.angle(V[k]))
    return pd.DataFrame(out, index=index)


def _shunt_admittance(pp_net) -> dict:
    """Per pandapower bus, the in-service shunt power at ``|V| = 1`` p.u. (MW + j MVAr).

    ``shunt``: ``(p_mw + j q_mvar) step (vn_bus / vn_shunt)^2``; ``ward``/``xward``:
    ``pz_mw + j qz_mvar``, the constant-impedance parts that ``to_ppc`` puts in ``Ybus``.
    """
    out = {}
    vn = pp_net.bus.vn_kv
    tables = (("shunt", "p_mw", "q_mvar"), ("ward", "pz_mw", "qz_mvar"),
              ("xward", "pz_mw", "qz_mvar"))
    for table, pcol, qcol in tables:
        if table not in pp_net or not hasattr(pp_net[table], "columns") \
                or len(pp_net[table]) == 0:
            continue
        t = pp_net[table]
        for _, row in t.iterrows():
            if "in_service" in t.columns and not bool(row.in_service):
                continue
            y = complex(float(row[pcol]), float(row[qcol]))
            if table == "shunt":
                y *= float(row.step) * (float(vn[int(row.bus)]) / float(row.vn_kv)) ** 2
            out[int(row.bus)] = out.get(int(row.bus), 0.0) + y
    return out


def _same_buses(what: str, ids, expected) -> None:
    ids, expected = np.asarray(ids), np.asarray(expected)
    if ids.shape == expected.shape and np.array_equal(ids, expected):
        return
    if ids.shape != expected.shape:
        detail = f"{ids.size} buses against {expected.size}"
    else:
        k = int(np.flatnonzero(ids != expected)[0])
        detail = f"position {k}: bus id {ids[k]} against {expected[k]}"
    raise CaseError(f"{what} does not belong to `pp_net` as it is now: its bus ids differ from "
                    f"pandapower's conversion of the net ({detail}); was the bus index "
                    "renumbered after from_pandapower? convert the net again")
