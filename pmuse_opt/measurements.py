"""Measurement kinds, validated measurement sets and their synthesis from a true state.

Kinds (all values and sigmas in per unit on ``Network.base_mva``):

=========  ==============  ==============================================================
kind       location        value
=========  ==============  ==============================================================
p_inj      bus             active power injection  Re(V_k conj(I_k)),  I = Ybus V
q_inj      bus             reactive power injection Im(V_k conj(I_k))
vm2        bus             squared voltage magnitude |V_k|^2
v_re       bus             PMU voltage phasor, real part  Re V_k
v_im       bus             PMU voltage phasor, imaginary part  Im V_k
p_flow     branch, side    active power flow  Re(V_f conj(I_f)),  I_f = Yf V  (side="from")
q_flow     branch, side    reactive power flow
im2        branch, side    squared current magnitude |I_f|^2 (or |I_t|^2)
i_re       branch, side    PMU current phasor, real part  Re I_f (or Re I_t)
i_im       branch, side    PMU current phasor, imaginary part
=========  ==============  ==============================================================

Injections include the bus shunts (they are in ``Ybus``), as the power flow does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import MeasurementError

__all__ = ["BUS_KINDS", "BRANCH_KINDS", "KINDS", "PHASOR_KINDS", "MeasurementSet", "Plan",
           "synthesize", "DEFAULT_RECORD_SIGMA"]

BUS_KINDS = ("p_inj", "q_inj", "vm2", "v_re", "v_im")
BRANCH_KINDS = ("p_flow", "q_flow", "im2", "i_re", "i_im")
KINDS = BUS_KINDS + BRANCH_KINDS
PHASOR_KINDS = ("v_re", "v_im", "i_re", "i_im")
SIDES = ("from", "to")

#: sigma recorded for a measurement synthesised without noise (sigma = 0): the weight
#: ``1/sigma`` must be finite, and 0.01 p.u. is the accuracy used throughout NOTES.md.
DEFAULT_RECORD_SIGMA = 0.01


@dataclass(frozen=True, eq=False)
class MeasurementSet:
    """An immutable, validated set of measurements (one entry per measurement).

    Attributes
    ----------
    kind : ndarray of str
    bus : ndarray of int
        External bus id for bus kinds, -1 otherwise.
    branch : ndarray of int
        0-based branch-table row for branch kinds, -1 otherwise.
    side : ndarray of str
        ``"from"``/``"to"`` for branch kinds, ``""`` otherwise.
    value, sigma : ndarray of float
        Per unit; ``sigma > 0``.
    t : ndarray of float
        Time stamp in seconds (NaN when not given).
    source : ndarray of str
        ``"scada"`` or ``"pmu"`` (default: ``"pmu"`` for phasor kinds, else ``"scada"``).
    """

    kind: np.ndarray
    bus: np.ndarray
    branch: np.ndarray
    side: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    t: np.ndarray
    source: np.ndarray

    def __post_init__(self):
        for f in _FIELDS:
            getattr(self, f).flags.writeable = False

    def __len__(self) -> int:
        return int(self.kind.size)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_records(cls, records, *, net=None) -> "MeasurementSet":
        """Build a validated set from dicts (or a pandas DataFrame) of measurements.

        Parameters
        ----------
        records : iterable of mapping, or pandas.DataFrame
            Keys/columns ``kind``, ``bus`` (bus kinds) or ``branch`` and ``side`` (branch
            kinds), ``value``, ``sigma``; optional ``t`` (s) and ``source``.
        net : Network, optional
            When given, buses and branches are checked against it (unknown bus, unknown
            or out-of-service branch); :func:`pmuse_opt.build_model` always checks.

        Raises
        ------
        MeasurementError
            Naming the row and the field of the first invalid record.
        """
        if hasattr(records, "to_dict") and hasattr(records, "columns"):
            records = records.to_dict(orient="records")
        rows = list(records)
        if not rows:
            raise MeasurementError("`records` is empty: a measurement set needs at least one row")
        n = len(rows)
        kind = np.empty(n, dtype=object)
        bus = np.full(n, -1, dtype=np.int64)
        branch = np.full(n, -1, dtype=np.int64)
        side = np.full(n, "", dtype=object)
        value = np.empty(n)
        sigma = np.empty(n)
        t = np.full(n, np.nan)
        source = np.empty(n, dtype=object)
        for i, rec in enumerate(rows):
            if not isinstance(rec, Mapping):
                raise MeasurementError(f"record {i} must be a mapping; got {type(rec).__name__}")
            k = rec.get("kind")
            if k not in KINDS:
                raise MeasurementError(f"record {i}: field `kind` must be one of {KINDS}; "
                                       f"got {k!r}")
            kind[i] = k
            if k in BUS_KINDS:
                bus[i] = _as_int(rec.get("bus"), i, "bus", k)
            else:
                branch[i] = _as_int(rec.get("branch"), i, "branch", k)
                s = rec.get("side")
                if s not in SIDES:
                    raise MeasurementError(f"record {i} ({k}): field `side` must be 'from' or "
                                           f"'to'; got {s!r}")
                side[i] = s
            value[i] = _as_float(rec.get("value"), i, "value", k)
            sg = _as_float(rec.get("sigma"), i, "sigma", k)
            if not sg > 0:
                raise MeasurementError(f"record {i} ({k}): field `sigma` must be positive; "
                                       f"got {sg}")
            sigma[i] = sg
            tt = rec.get("t")
            if tt is not None and not (isinstance(tt, float) and math.isnan(tt)):
                t[i] = _as_float(tt, i, "t", k)
            src = rec.get("source")
            if src is None or (isinstance(src, float) and math.isnan(src)):
                src = "pmu" if k in PHASOR_KINDS else "scada"
            if src not in ("scada", "pmu"):
                raise MeasurementError(f"record {i} ({k}): field `source` must be 'scada' or "
                                       f"'pmu'; got {src!r}")
            source[i] = src
        ms = cls(kind=kind.astype(str), bus=bus, branch=branch, side=side.astype(str),
                 value=value, sigma=sigma, t=t, source=source.astype(str))
        if net is not None:
            ms.check_against(net)
        return ms

    @classmethod
    def concat(cls, sets: Sequence["MeasurementSet"]) -> "MeasurementSet":
        """Concatenate measurement sets in order."""
        sets = list(sets)
        if not sets:
            raise MeasurementError("`sets` is empty")
        return cls(**{f: np.concatenate([getattr(s, f) for s in sets]) for f in _FIELDS})

    def subset(self, index) -> "MeasurementSet":
        """Rows selected by a boolean mask or an integer index, in that order."""
        return MeasurementSet(**{f: getattr(self, f)[index] for f in _FIELDS})

    def replace(self, **arrays) -> "MeasurementSet":
        """A copy with some columns replaced (e.g. ``value=``, ``sigma=``), re-validated."""
        unknown = set(arrays) - set(_FIELDS)
        if unknown:
            raise MeasurementError(f"unknown measurement fields {sorted(unknown)}")
        cols = {f: np.asarray(arrays.get(f, getattr(self, f))) for f in _FIELDS}
        for f in ("value", "sigma", "t"):
            cols[f] = cols[f].astype(float)
        if any(c.shape != (len(self),) for c in cols.values()):
            raise MeasurementError(f"replacement columns must have shape ({len(self)},)")
        bad = np.flatnonzero(~np.isfinite(cols["value"]))
        if bad.size:
            raise MeasurementError(f"measurement {bad[0]} ({self.describe(bad[0])}): "
                                   f"`value` is not finite")
        bad = np.flatnonzero(~(cols["sigma"] > 0))
        if bad.size:
            raise MeasurementError(f"`sigma` must be positive; measurement {bad[0]} "
                                   f"({self.describe(bad[0])}) has sigma = {cols['sigma'][bad[0]]}")
        return MeasurementSet(**cols)

    # ------------------------------------------------------------------ queries
    def describe(self, i: int) -> str:
        """Short label of measurement ``i``, e.g. ``"p_inj at bus 5"``."""
        k = self.kind[i]
        if k in BUS_KINDS:
            return f"{k} at bus {self.bus[i]}"
        return f"{k} on branch {self.branch[i]} ({self.side[i]})"

    def labels(self) -> tuple[str, ...]:
        """Labels of all measurements, in order."""
        return tuple(self.describe(i) for i in range(len(self)))

    @property
    def has_phasor(self) -> bool:
        """True if any measurement is a PMU phasor (fixes rotation and sign of the state)."""
        return bool(np.isin(self.kind, PHASOR_KINDS).any())

    def to_records(self) -> list[dict[str, Any]]:
        """The set as a list of dicts accepted by :meth:`from_records`."""
        out = []
        for i in range(len(self)):
            rec: dict[str, Any] = {"kind": str(self.kind[i])}
            if self.kind[i] in BUS_KINDS:
                rec["bus"] = int(self.bus[i])
            else:
                rec["branch"] = int(self.branch[i])
                rec["side"] = str(self.side[i])
            rec.update(value=float(self.value[i]), sigma=float(self.sigma[i]),
                       source=str(self.source[i]))
            if np.isfinite(self.t[i]):
                rec["t"] = float(self.t[i])
            out.append(rec)
        return out

    def check_against(self, net) -> None:
        """Raise :class:`MeasurementError` for an unknown bus or an unknown/out-of-service branch."""
        is_bus = np.isin(self.kind, BUS_KINDS)
        ids = net.bus_index
        for i in np.flatnonzero(is_bus):
            if int(self.bus[i]) not in ids:
                raise MeasurementError(f"measurement {i} ({self.kind[i]}): field `bus` = "
                                       f"{self.bus[i]} is not a bus of {net.name}")
        br = self.branch[~is_bus]
        bad = np.flatnonzero((br < 0) | (br >= net.n_branch))
        if bad.size:
            i = int(np.flatnonzero(~is_bus)[bad[0]])
            raise MeasurementError(f"measurement {i} ({self.kind[i]}): field `branch` = "
                                   f"{self.branch[i]} is not a row of the branch table of "
                                   f"{net.name} (0..{net.n_branch - 1})")
        off = np.flatnonzero(~net.branch_in_service[br])
        if off.size:
            i = int(np.flatnonzero(~is_bus)[off[0]])
            raise MeasurementError(f"measurement {i} ({self.kind[i]}): branch {self.branch[i]} "
                                   f"is out of service in {net.name}")


_FIELDS = ("kind", "bus", "branch", "side", "value", "sigma", "t", "source")


def _as_int(v, i, fieldname, kind) -> int:
    if v is None or isinstance(v, bool):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` is missing")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be an integer; "
                               f"got {v!r}") from None
    if not math.isfinite(f) or f != int(f):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be an integer; "
                               f"got {v!r}")
    return int(f)


def _as_float(v, i, fieldname, kind) -> float:
    if v is None:
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` is missing")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be a number; "
                               f"got {v!r}") from None
    if not math.isfinite(f):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be finite; "
                               f"got {f}")
    return f


# ---------------------------------------------------------------------- plans and synthesis
@dataclass(frozen=True)
class Plan:
    """Which measurements to take.

    Attributes
    ----------
    scada : bool
        P/Q injections at every bus, P/Q flows at both ends of every in-service branch
        and |V|^2 at every bus.
    pmu : tuple of int
        External ids of PMU buses; each PMU measures its bus voltage phasor and the
        current phasors of all incident in-service branches (at its own end).
    """

    scada: bool = True
    pmu: tuple = ()

    @classmethod
    def parse(cls, plan) -> "Plan":
        """Accept a Plan, ``"scada"``, ``"pmu"`` lists, or ``"scada+pmu:1,10,12,27"``."""
        if isinstance(plan, Plan):
            return plan
        if isinstance(plan, str):
            scada, pmu = False, ()
            for part in plan.split("+"):
                part = part.strip()
                if part == "scada":
                    scada = True
                elif part.startswith("pmu:"):
                    pmu = tuple(int(b) for b in part[4:].split(",") if b.strip())
                else:
                    raise MeasurementError(f"`plan` {plan!r}: unknown part {part!r}; expected "
                                           "'scada' and/or 'pmu:B1,B2,...'")
            return cls(scada=scada, pmu=pmu)
        if isinstance(plan, Iterable):
            return cls(scada=False, pmu=tuple(int(b) for b in plan))
        raise MeasurementError(f"`plan` must be a Plan, a string or bus ids; got {plan!r}")


def _sigma_for(sigma, kind: str) -> float:
    s = sigma.get(kind, sigma.get("default", 0.0)) if isinstance(sigma, Mapping) else sigma
    s = float(s)
    if not s >= 0 or not math.isfinite(s):
        raise MeasurementError(f"`sigma` for {kind} must be >= 0 and finite; got {s}")
    return s


def synthesize(net, V, plan="scada", *, sigma=0.0, rng=None, record_sigma=None,
               t=None, pmu=None) -> MeasurementSet:
    """Measurements of the true state ``V`` with Gaussian noise.

    Parameters
    ----------
    net : Network
    V : ndarray of complex, shape (n_bus,)
        True bus voltages in ``net.bus_ids`` order (e.g. ``solve_power_flow(net).V``).
    plan : Plan, str or sequence of int
        ``"scada"``, ``"scada+pmu:1,10,12,27"``, a :class:`Plan`, or PMU bus ids.
    sigma : float or dict
        Noise standard deviation (p.u.), or a dict per kind (key ``"default"`` for the
        rest). ``0`` gives exact values.
    rng : numpy.random.Generator or int, optional
    record_sigma : float or dict, optional
        The sigma stored with each measurement (its weight is ``1/sigma``); default the
        noise sigma, or :data:`DEFAULT_RECORD_SIGMA` where the noise sigma is 0.
    t : float, optional
        Time stamp of every measurement.
    pmu : sequence of int, optional
        Extra PMU buses added to ``plan``.

    Returns
    -------
    MeasurementSet
        In a fixed order: by kind as in :data:`KINDS`; SCADA buses in ``bus_ids``
        order, PMU buses in placement order; branches in table order ("from" before
        "to"); a PMU current is listed once even if two PMUs see the branch end.
    """
    from .build import measurement_values

    plan = Plan.parse(plan)
    if pmu is not None:
        plan = Plan(scada=plan.scada, pmu=tuple(plan.pmu) + tuple(int(b) for b in pmu))
    V = np.asarray(V)
    if V.shape != (net.n_bus,) or not np.iscomplexobj(V):
        raise MeasurementError(f"`V` must be a complex array of shape ({net.n_bus},); "
                               f"got {V.dtype} {V.shape}")
    rng = np.random.default_rng(rng)
    recs_kind, recs_bus, recs_branch, recs_side, recs_src = [], [], [], [], []

    def add(kind, buses=None, branches=None, sides=None, source="scada"):
        cnt = len(buses) if buses is not None else len(branches)
        recs_kind.append(np.full(cnt, kind, dtype=object))
        recs_bus.append(np.asarray(buses if buses is not None else np.full(cnt, -1)))
        recs_branch.append(np.asarray(branches if branches is not None else np.full(cnt, -1)))
        recs_side.append(np.asarray(sides if sides is not None else np.full(cnt, ""), dtype=object))
        recs_src.append(np.full(cnt, source, dtype=object))

    pmu_buses = np.asarray(plan.pmu, dtype=np.int64)
    if pmu_buses.size:
        try:
            net.bus_positions(pmu_buses, what="PMU bus")
        except ValueError as exc:
            raise MeasurementError(str(exc)) from None
        inc = sorted({rs for b in pmu_buses for rs in net.incident_branches(int(b))},
                     key=lambda rs: (rs[0], rs[1] == "to"))
    if plan.scada:
        rows = np.flatnonzero(net.branch_in_service)
        br_s = np.repeat(rows, 2)
        sd_s = np.tile(np.array(["from", "to"], dtype=object), rows.size)
    for kind in KINDS:
        if plan.scada and kind in ("p_inj", "q_inj", "vm2"):
            add(kind, buses=net.bus_ids)
        elif plan.scada and kind in ("p_flow", "q_flow"):
            add(kind, branches=br_s, sides=sd_s)
        elif pmu_buses.size and kind in ("v_re", "v_im"):
            add(kind, buses=pmu_buses, source="pmu")
        elif pmu_buses.size and inc and kind in ("i_re", "i_im"):
            add(kind, branches=np.array([r for r, _ in inc]),
                sides=np.array([sd for _, sd in inc], dtype=object), source="pmu")
    if not recs_kind:
        raise MeasurementError(f"`plan` {plan} selects no measurement")
    kind = np.concatenate(recs_kind).astype(str)
    bus = np.concatenate(recs_bus).astype(np.int64)
    branch = np.concatenate(recs_branch).astype(np.int64)
    side = np.concatenate(recs_side).astype(str)
    source = np.concatenate(recs_src).astype(str)
    exact = measurement_values(net, V, kind, bus, branch, side)
    noise_sd = np.array([_sigma_for(sigma, k) for k in KINDS])
    sd_of = dict(zip(KINDS, noise_sd))
    sd = np.array([sd_of[k] for k in kind])
    value = exact + sd * rng.standard_normal(kind.size)
    if record_sigma is None:
        rec = np.where(sd > 0, sd, DEFAULT_RECORD_SIGMA)
    else:
        rec_of = {k: _sigma_for(record_sigma, k) for k in KINDS}
        rec = np.array([rec_of[k] for k in kind])
        if not np.all(rec > 0):
            raise MeasurementError("`record_sigma` must be positive for every kind")
    tt = np.full(kind.size, np.nan if t is None else float(t))
    return MeasurementSet(kind=kind, bus=bus, branch=branch, side=side, value=value,
                          sigma=rec, t=tt, source=source)

