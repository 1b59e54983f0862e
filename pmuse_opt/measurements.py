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
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import MeasurementError
from .network import Network

__all__ = ["BUS_KINDS", "BRANCH_KINDS", "KINDS", "PHASOR_KINDS", "MeasurementSet", "Plan",
           "synthesize", "DEFAULT_RECORD_SIGMA", "SIGMA_MIN", "SIGMA_MAX"]

BUS_KINDS = ("p_inj", "q_inj", "vm2", "v_re", "v_im")
BRANCH_KINDS = ("p_flow", "q_flow", "im2", "i_re", "i_im")
KINDS = BUS_KINDS + BRANCH_KINDS
PHASOR_KINDS = ("v_re", "v_im", "i_re", "i_im")
SQUARED_KINDS = ("vm2", "im2")
SIDES = ("from", "to")
SOURCES = ("scada", "pmu", "pseudo")
_INT_LIMIT = 2**53  # ids beyond this are not exact in float64 and not valid bus numbers

#: sigma recorded for a measurement synthesised without noise (sigma = 0): the weight
#: ``1/sigma`` must be finite; 0.01 p.u. is the SCADA accuracy of the examples and tests.
DEFAULT_RECORD_SIGMA = 0.01
#: sigma of a zero-injection pseudo-measurement (``synthesize(zero_injection=True)``).
ZERO_INJECTION_SIGMA = 1e-10
#: The representable range of a sigma: ``SIGMA_MIN <= sigma <= SIGMA_MAX`` keeps the
#: weight of the normal equations, ``1/sigma^2``, a normal float64 (``2^1022`` down to
#: ``2^-1022``).  Below ``2^-511`` (about 1.5e-154) ``1/sigma^2`` overflows to inf; above
#: ``2^511`` (about 6.7e153) it underflows (subnormal, then 0: the measurement would be
#: silently dropped).  Such a sigma is refused, naming the measurement.
SIGMA_MIN = 2.0 ** -511
SIGMA_MAX = 2.0 ** 511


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
        Per unit; finite, ``SIGMA_MIN <= sigma <= SIGMA_MAX`` (``1/sigma^2`` a normal
        float64, see :data:`SIGMA_MIN`); ``vm2`` and ``im2`` (squared magnitudes) ``>= 0``.
    t : ndarray of float
        Time stamp in seconds (NaN when not given).
    source : ndarray of str
        ``"scada"``, ``"pmu"`` or ``"pseudo"`` (a pseudo-measurement such as a zero
        injection; default: ``"pmu"`` for phasor kinds, else ``"scada"``).
    partner : ndarray of int
        ``-1``, or the row whose error is correlated with this row's (a correlated pair,
        e.g. the Cartesian parts of a PMU phasor given in polar form,
        :func:`pmuse_opt.read_measurements`); the partner row itself has partner ``-1``.
    rho : ndarray of float
        The correlation coefficient of the pair's errors, ``|rho| < 1`` (0 without a pair).
        The pair's block of ``W`` is the inverse Cholesky factor of its covariance
        ``[[s_p^2, rho s_p s_i], [rho s_p s_i, s_i^2]]``; :func:`pmuse_opt.build_model`
        carries it as the row ``(h_i - k h_p) / sqrt(1 - rho^2)`` with ``k = rho s_i / s_p``
        and target ``(z_i - k z_p) / sqrt(1 - rho^2)``, so that the weight ``1/s_i`` of the
        row gives the whitened residual exactly and every consumer of ``1/sigma`` weights
        is right.  A subset without the partner keeps the row alone (its marginal).

    Every way of making a set (the constructor, :meth:`from_records`, :meth:`replace`,
    :meth:`subset`, :meth:`concat`) validates all columns; an invalid one raises
    :class:`MeasurementError` naming the first bad measurement and field.
    """

    kind: np.ndarray
    bus: np.ndarray
    branch: np.ndarray
    side: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    t: np.ndarray
    source: np.ndarray
    partner: np.ndarray = None
    rho: np.ndarray = None

    def __post_init__(self):
        cols = _validated_columns({f: getattr(self, f) for f in _FIELDS})
        cols.update(_validated_pairs(self.partner, self.rho, cols["kind"].size))
        for f in _ALL_FIELDS:
            object.__setattr__(self, f, cols[f])
            cols[f].flags.writeable = False

    @property
    def has_pairs(self) -> bool:
        """True if some rows form correlated pairs (:attr:`partner`)."""
        return bool(np.any(self.partner >= 0))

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
        if isinstance(records, (Mapping, str, bytes)):
            raise MeasurementError(f"`records` must be an iterable of mappings (or a pandas "
                                   f"DataFrame); got a single {type(records).__name__} (wrap "
                                   "it in a list)")
        try:
            rows = list(records)
        except TypeError:
            raise MeasurementError(f"`records` must be an iterable of mappings (or a pandas "
                                   f"DataFrame); got {type(records).__name__}") from None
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
        partner = np.full(n, -1, dtype=np.int64)
        rho = np.zeros(n)
        for i, rec in enumerate(rows):
            if not isinstance(rec, Mapping):
                raise MeasurementError(f"record {i} must be a mapping; got {type(rec).__name__}")
            k = rec.get("kind")
            if not isinstance(k, str) or k not in KINDS:
                raise MeasurementError(f"record {i}: field `kind` must be one of {KINDS}; "
                                       f"got {k!r}")
            kind[i] = k
            if k in BUS_KINDS:
                bus[i] = _as_int(rec.get("bus"), i, "bus", k)
            else:
                branch[i] = _as_int(rec.get("branch"), i, "branch", k)
                s = rec.get("side")
                if not isinstance(s, str) or s not in SIDES:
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
            if tt is not None and not (isinstance(tt, (float, np.floating)) and math.isnan(tt)):
                t[i] = _as_float(tt, i, "t", k)
            src = rec.get("source")
            if src is None or (isinstance(src, (float, np.floating)) and math.isnan(src)):
                src = "pmu" if k in PHASOR_KINDS else "scada"
            if src not in SOURCES:
                raise MeasurementError(f"record {i} ({k}): field `source` must be one of "
                                       f"{SOURCES}; got {src!r}")
            source[i] = src
            if k in SQUARED_KINDS and value[i] < 0:
                raise MeasurementError(f"record {i} ({k}): field `value` is a squared magnitude "
                                       f"and must be >= 0; got {value[i]}")
            p = rec.get("partner")
            if p is not None and not (isinstance(p, (float, np.floating)) and math.isnan(p)):
                partner[i] = _as_int(p, i, "partner", k)
                rho[i] = _as_float(rec.get("rho"), i, "rho", k)
            else:
                r = rec.get("rho")
                if r is not None and not (isinstance(r, (float, np.floating)) and math.isnan(r)) \
                        and not (_is_real_number(r) and r == 0):
                    raise MeasurementError(f"record {i} ({k}): field `rho` = {r!r} is given "
                                           "without a `partner`; a correlation needs the row "
                                           "it correlates with")
        ms = cls(kind=kind.astype(str), bus=bus, branch=branch, side=side.astype(str),
                 value=value, sigma=sigma, t=t, source=source.astype(str), partner=partner,
                 rho=rho)
        if net is not None:
            ms.check_against(net)
        return ms

    @classmethod
    def concat(cls, sets: Sequence["MeasurementSet"]) -> "MeasurementSet":
        """Concatenate measurement sets in order."""
        if isinstance(sets, MeasurementSet):
            raise MeasurementError("`sets` must be a sequence of MeasurementSets; got a single "
                                   "MeasurementSet (wrap it in a list)")
        try:
            sets = list(sets)
        except TypeError:
            raise MeasurementError(f"`sets` must be a sequence of MeasurementSets; got "
                                   f"{type(sets).__name__}") from None
        if not sets:
            raise MeasurementError("`sets` is empty")
        for k, s in enumerate(sets):
            if not isinstance(s, MeasurementSet):
                raise MeasurementError(f"`sets` item {k} must be a MeasurementSet; got "
                                       f"{type(s).__name__}")
        cols = {f: np.concatenate([getattr(s, f) for s in sets]) for f in _FIELDS}
        offset = np.cumsum([0] + [len(s) for s in sets[:-1]])
        cols["partner"] = np.concatenate([np.where(s.partner >= 0, s.partner + o, -1)
                                          for s, o in zip(sets, offset)])
        cols["rho"] = np.concatenate([s.rho for s in sets])
        return cls(**cols)

    def subset(self, index) -> "MeasurementSet":
        """Rows selected by a boolean mask or an integer index, in that order."""
        try:
            idx = np.asarray(index)
            if idx.ndim != 1:
                raise IndexError(f"got shape {idx.shape}, not a 1-D index")
            if idx.dtype == bool:
                if idx.shape != (len(self),):
                    raise IndexError(f"boolean mask of shape {idx.shape}")
            elif idx.dtype.kind not in "iu":
                raise IndexError(f"dtype {idx.dtype}")
            cols = {f: getattr(self, f)[idx] for f in _FIELDS}
            pos = np.arange(len(self))[idx]
        except IndexError as exc:
            raise MeasurementError(f"`index` must be a boolean mask of length {len(self)} or "
                                   f"integer positions in 0..{len(self) - 1}; {exc}") from None
        # a pair survives when both rows are kept once; otherwise the row stands alone
        new_of = np.full(len(self), -1, dtype=np.int64)
        counts = np.bincount(pos, minlength=len(self))
        new_of[pos] = np.arange(pos.size)
        p = self.partner[pos]
        keep = (p >= 0) & (counts[np.maximum(p, 0)] == 1) & (counts[pos] == 1)
        cols["partner"] = np.where(keep, new_of[np.maximum(p, 0)], -1)
        cols["rho"] = np.where(keep, self.rho[pos], 0.0)
        return MeasurementSet(**cols)

    def replace(self, **arrays) -> "MeasurementSet":
        """A copy with some columns replaced (e.g. ``value=``, ``sigma=``), re-validated."""
        unknown = set(arrays) - set(_ALL_FIELDS)
        if unknown:
            raise MeasurementError(f"unknown measurement fields {sorted(unknown)}; expected "
                                   f"some of {_ALL_FIELDS}")
        cols = {f: arrays.get(f, getattr(self, f)) for f in _ALL_FIELDS}
        for f, c in cols.items():
            if np.shape(c) != (len(self),):
                raise MeasurementError(f"replacement column `{f}` must have shape "
                                       f"({len(self)},); got {np.shape(c)}")
        return MeasurementSet(**cols)

    def located_at(self, net) -> np.ndarray:
        """State position of the bus each measurement is located at: a bus kind's bus, a
        branch kind's metered end (checked against ``net`` first)."""
        self.check_against(net)
        where = np.full(len(self), -1, dtype=np.int64)
        is_bus = np.isin(self.kind, BUS_KINDS)
        where[is_bus] = net.bus_positions(self.bus[is_bus])
        br = self.branch[~is_bus]
        where[~is_bus] = np.where(self.side[~is_bus] == "from", net.branch_from[br],
                                  net.branch_to[br])
        return where

    def drop_buses(self, net, buses) -> "MeasurementSet":
        """The set without the measurements located at the external bus ids ``buses``.

        A bus kind is located at its bus, a branch kind at the bus of its side (so a
        region's meters and the flows metered at its ends disappear together).
        """
        where = self.located_at(net)  # checks `net` first
        pos = net.bus_positions(list(_bus_ids(buses, "buses")), what="bus")
        keep = ~np.isin(where, pos)
        if not keep.any():
            raise MeasurementError("dropping those buses leaves no measurement")
        return self.subset(np.flatnonzero(keep))

    # ------------------------------------------------------------------ queries
    def describe(self, i: int, net=None) -> str:
        """Short label of measurement ``i``, e.g. ``"p_inj at bus 5"`` or ``"p_flow on branch
        1 (to)"`` (the 0-based branch-table row: the label of :meth:`labels`); with the
        :class:`~pmuse_opt.network.Network` ``net`` a branch row also names its ends by
        bus id, ``"p_flow on branch 1 (to), bus 1 -> 5"``, for reports."""
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) \
                or not -len(self) <= i < len(self):
            raise MeasurementError(f"`i` must be a measurement index in 0..{len(self) - 1}; "
                                   f"got {i!r}")
        k = self.kind[i]
        if k in BUS_KINDS:
            return f"{k} at bus {self.bus[i]}"
        label = f"{k} on branch {self.branch[i]} ({self.side[i]})"
        if net is None:
            return label
        if not isinstance(net, Network):
            raise MeasurementError(f"`net` must be a Network; got {type(net).__name__}")
        r = int(self.branch[i])
        if not 0 <= r < net.n_branch:
            raise MeasurementError(f"measurement {i} ({label}) is not a branch of {net.name} "
                                   f"({net.n_branch} branches)")
        ids = net.bus_ids
        return f"{label}, bus {ids[net.branch_from[r]]} -> {ids[net.branch_to[r]]}"

    def aligned(self, values, what: str = "values", error=MeasurementError):
        """``values`` in the set's row order: a pandas Series (index) or DataFrame
        (columns) labelled with :meth:`labels` is reordered by its labels; one with the
        default positional labels (a RangeIndex), and anything else, is returned as it is.
        A label that is not a meter of the set, a meter missing, or labels that repeat
        (a meter listed twice) raise ``error`` naming it: a labelled object is never read
        by position."""
        if not type(values).__module__.startswith("pandas"):
            return values
        frame = getattr(values, "columns", None) is not None
        names = values.columns if frame else getattr(values, "index", None)
        if names is None or type(names).__name__ == "RangeIndex":
            return values
        mine = self._label_index()
        if names.equals(mine):
            return values.to_numpy()
        where = "columns" if frame else "index"
        if not mine.is_unique:
            raise error(f"`{what}` is labelled, but the layout's labels repeat (a meter "
                        f"listed twice): pass the values by position (.to_numpy())")
        pos = mine.get_indexer(names)       # each label's row in the set, -1 if none
        unknown = np.flatnonzero(pos < 0)
        if unknown.size:
            bad = names[int(unknown[0])]
            bad = bad.item() if isinstance(bad, np.generic) else bad
            raise error(f"`{what}` {where} has {bad!r}, which is not a meter "
                        f"of the layout (its labels: MeasurementSet.labels())")
        if not names.is_unique:
            raise error(f"`{what}` {where} lists a meter twice")
        if len(names) != len(mine):
            seen = np.zeros(len(mine), dtype=bool)
            seen[pos] = True
            raise error(f"`{what}` {where} lacks the meter {mine[int(np.argmin(seen))]!r}")
        order = np.empty(len(mine), dtype=np.int64)
        order[pos] = np.arange(len(names))  # the set's row j is the label order[j]
        a = values.to_numpy()
        return a[:, order] if frame else a[order]

    def _label_index(self):
        """:meth:`labels` as a pandas Index, built once (the set and its arrays are
        read-only): :meth:`aligned` runs at every step of a stream."""
        idx = self.__dict__.get("_labels_index")
        if idx is None:
            import pandas as pd

            idx = pd.Index(self.labels(), dtype=object)
            self.__dict__["_labels_index"] = idx
        return idx

    def label_view(self) -> "MeasurementLabels":
        """The labels as a lazy read-only sequence (no string is built until it is read)."""
        return MeasurementLabels(self)

    def labels(self) -> tuple[str, ...]:
        """Labels of all measurements, in order."""
        return tuple(self.describe(i) for i in range(len(self)))

    @property
    def has_phasor(self) -> bool:
        """True if any measurement is a PMU phasor (fixes rotation and sign of the state)."""
        k = self.kind
        if k.dtype.kind == "U" and k.dtype.itemsize >= 8 and k.size:
            # the kinds are validated: the phasors are the ones spelled "v_..." or "i_..."
            cp = np.ascontiguousarray(k).view(np.uint32).reshape(k.size, -1)
            return bool(np.any(((cp[:, 0] == ord("v")) | (cp[:, 0] == ord("i")))
                               & (cp[:, 1] == ord("_"))))
        return bool(np.isin(k, PHASOR_KINDS).any())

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
            if self.partner[i] >= 0:
                rec.update(partner=int(self.partner[i]), rho=float(self.rho[i]))
            out.append(rec)
        return out

    def to_frame(self, net=None):
        """The set as a pandas DataFrame of the measurement-file schema
        (:mod:`pmuse_opt.measurement_files`), per unit: :func:`pmuse_opt.read_measurements`
        of it gives this set back exactly.

        With ``net`` the branches are written as ``from_bus``, ``to_bus`` and ``circuit``
        (:attr:`Network.branch_circuit`); without, as ``branch`` (the 0-based row).  The
        rows of a correlated pair carry ``partner`` (a frame row) and ``rho``.
        """
        import pandas as pd

        m = len(self)
        is_branch = np.isin(self.kind, BRANCH_KINDS)

        def ints(values, mask):
            arr = pd.array(np.asarray(values, dtype=np.int64), dtype="Int64")
            arr[~mask] = pd.NA
            return arr

        cols: dict[str, Any] = {"kind": self.kind.astype(object),
                                "bus": ints(np.where(is_branch, 0, self.bus), ~is_branch)}
        if net is not None:
            if not isinstance(net, Network):
                raise MeasurementError(f"`net` must be a Network or None; got "
                                       f"{type(net).__name__}")
            self.check_against(net)
            br = np.where(is_branch, self.branch, 0)
            cols["from_bus"] = ints(net.branch[br, 0], is_branch)
            cols["to_bus"] = ints(net.branch[br, 1], is_branch)
            cols["circuit"] = ints(net.branch_circuit[br], is_branch)
        else:
            cols["branch"] = ints(self.branch, is_branch)
        cols["side"] = np.where(is_branch, self.side, None).astype(object)
        cols["value"] = self.value.astype(float)
        cols["sigma"] = self.sigma.astype(float)
        cols["unit"] = np.full(m, "pu", dtype=object)
        cols["time"] = self.t.astype(float)
        cols["source"] = self.source.astype(object)
        if self.has_pairs:
            cols["partner"] = ints(self.partner, self.partner >= 0)
            cols["rho"] = np.where(self.partner >= 0, self.rho, np.nan)
        return pd.DataFrame(cols)

    def check_against(self, net) -> None:
        """Raise :class:`MeasurementError` for an unknown bus or an unknown/out-of-service branch."""
        if not isinstance(net, Network):
            raise MeasurementError(f"`net` must be a Network (see load_case); got "
                                   f"{type(net).__name__}")
        is_bus = np.isin(self.kind, BUS_KINDS)
        ids = net.bus_index
        for i in np.flatnonzero(is_bus):
            if int(self.bus[i]) not in ids:
                raise MeasurementError(f"measurement {i} ({self.kind[i]}): field `bus` = "
                                       f"{net.not_a_bus(self.bus[i])}")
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
_ALL_FIELDS = _FIELDS + ("partner", "rho")


class MeasurementLabels(Sequence):
    """Labels of a measurement set, ``"p_inj at bus 5"``, built when read (large sets have
    hundreds of thousands of rows and a label is needed only for a message)."""

    def __init__(self, ms: MeasurementSet):
        self._ms = ms

    def __len__(self) -> int:
        return len(self._ms)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self._ms.describe(k) for k in range(len(self))[i])
        n = len(self)
        if not -n <= i < n:
            raise IndexError(i)
        return self._ms.describe(int(i) % n)

    def first_difference(self, ms: "MeasurementSet") -> int | None:
        """The first row where ``ms``'s meters (kind, bus, branch, side, pair) differ from
        the set these labels describe (a model built from that set has other rows), or
        None: the same meters (the values and sigmas may differ, but not a correlated
        pair's ratio ``sigma_i / sigma_p``, which its whitened row holds)."""
        own = self._ms
        if len(own) != len(ms):
            return min(len(own), len(ms))
        diff = np.zeros(len(ms), dtype=bool)
        for f in ("kind", "bus", "branch", "side", "partner", "rho"):
            diff |= getattr(own, f) != getattr(ms, f)
        i = np.flatnonzero(~diff & (ms.partner >= 0))
        if i.size:
            p = ms.partner[i]
            diff[i] = ~np.isclose(own.sigma[i] / own.sigma[p], ms.sigma[i] / ms.sigma[p],
                                  rtol=1e-12, atol=0.0)
        bad = np.flatnonzero(diff)
        return int(bad[0]) if bad.size else None

    def __eq__(self, other):
        if isinstance(other, (MeasurementLabels, tuple, list)):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return f"MeasurementLabels({len(self)} labels)"


def _is_real_number(v) -> bool:
    """A real number (int, float or numpy scalar), not a bool, string or complex."""
    return (isinstance(v, (int, float, np.integer, np.floating))
            and not isinstance(v, (bool, np.bool_)))


def float_or_inf(v) -> float:
    """``float(v)`` of a real number; an integer too large for float64 (``10**400``) is
    ``+-inf`` instead of an ``OverflowError``, so the finiteness checks refuse it."""
    try:
        return float(v)
    except OverflowError:
        return math.inf if v > 0 else -math.inf


def _as_int(v, i, fieldname, kind) -> int:
    if v is None:
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` is missing")
    if not _is_real_number(v) or (isinstance(v, (float, np.floating))
                                  and (not math.isfinite(v) or v != int(v))):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be an integer; "
                               f"got {v!r}")
    if abs(int(v)) >= _INT_LIMIT:
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` = {v!r} is out of "
                               f"range (|id| < 2**53)")
    return int(v)


def _as_float(v, i, fieldname, kind) -> float:
    if v is None:
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` is missing")
    if not _is_real_number(v):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be a real number; "
                               f"got {v!r} ({type(v).__name__})")
    f = float_or_inf(v)
    if not math.isfinite(f):
        raise MeasurementError(f"record {i} ({kind}): field `{fieldname}` must be finite; "
                               f"got {v if isinstance(v, (float, np.floating)) else f}")
    return f


def _validated_columns(cols: dict) -> dict:
    """All columns as arrays of the right dtype, checked together (vectorised)."""
    out = {}
    try:
        for f in ("kind", "side", "source"):
            out[f] = np.asarray(cols[f]).astype(str)
        for f in ("bus", "branch"):
            a = np.asarray(cols[f])
            if a.dtype.kind not in "iu":
                if a.dtype.kind != "f" or not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
                    raise MeasurementError(f"column `{f}` must hold integers; got dtype {a.dtype}")
            if a.size and np.abs(a.astype(float)).max() >= _INT_LIMIT:
                raise MeasurementError(f"column `{f}` holds an id out of range (|id| < 2**53)")
            out[f] = a.astype(np.int64)
        for f in ("value", "sigma", "t"):
            a = np.asarray(cols[f])
            if a.dtype.kind not in "iuf":
                raise MeasurementError(f"column `{f}` must hold real numbers; got dtype {a.dtype}")
            out[f] = a.astype(float)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, MeasurementError):
            raise
        raise MeasurementError(f"invalid measurement columns: {exc}") from None
    n = out["kind"].shape
    if len(n) != 1 or n[0] == 0:
        raise MeasurementError(f"a measurement set needs at least one measurement in 1-D "
                               f"columns; got `kind` of shape {n}")
    for f in _FIELDS:
        if out[f].shape != n:
            raise MeasurementError(f"column `{f}` has shape {out[f].shape}; expected {n}")
    kind = out["kind"]

    def fail(mask, what):
        i = int(np.flatnonzero(mask)[0])
        raise MeasurementError(f"measurement {i} ({kind[i]}): {what(i)}")

    bad = ~np.isin(kind, KINDS)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeasurementError(f"measurement {i}: field `kind` must be one of {KINDS}; "
                               f"got {str(kind[i])!r}")
    is_bus = np.isin(kind, BUS_KINDS)
    bad = is_bus & (out["side"] != "")
    if bad.any():
        fail(bad, lambda i: f"field `side` must be '' for a bus kind; got {str(out['side'][i])!r}")
    bad = ~is_bus & ~np.isin(out["side"], SIDES)
    if bad.any():
        fail(bad, lambda i: f"field `side` must be 'from' or 'to'; got {str(out['side'][i])!r}")
    bad = ~is_bus & (out["branch"] < 0)
    if bad.any():
        fail(bad, lambda i: f"field `branch` must be a branch-table row >= 0; got "
                            f"{out['branch'][i]}")
    bad = ~np.isfinite(out["value"])
    if bad.any():
        fail(bad, lambda i: f"field `value` must be finite; got {out['value'][i]}")
    bad = ~(np.isfinite(out["sigma"]) & (out["sigma"] > 0))
    if bad.any():
        fail(bad, lambda i: f"field `sigma` must be positive and finite; got {out['sigma'][i]}")
    bad = (out["sigma"] < SIGMA_MIN) | (out["sigma"] > SIGMA_MAX)
    if bad.any():
        def where(i):
            return (f"bus {out['bus'][i]}" if kind[i] in BUS_KINDS else
                    f"branch {out['branch'][i]} ({out['side'][i]})")
        fail(bad, lambda i: f"at {where(i)}, field `sigma` = {out['sigma'][i]:.6g} is outside "
                            f"the representable range [{SIGMA_MIN:.4g}, {SIGMA_MAX:.4g}]: its "
                            f"weight 1/sigma^2 would "
                            f"{'overflow' if out['sigma'][i] < SIGMA_MIN else 'underflow'} "
                            f"in float64")
    bad = np.isin(kind, SQUARED_KINDS) & (out["value"] < 0)
    if bad.any():
        fail(bad, lambda i: f"field `value` is a squared magnitude and must be >= 0; got "
                            f"{out['value'][i]}")
    bad = np.isinf(out["t"])
    if bad.any():
        fail(bad, lambda i: f"field `t` must be finite or NaN; got {out['t'][i]}")
    bad = ~np.isin(out["source"], SOURCES)
    if bad.any():
        fail(bad, lambda i: f"field `source` must be one of {SOURCES}; got {str(out['source'][i])!r}")
    return out


def _validated_pairs(partner, rho, m: int) -> dict:
    """``partner`` (default -1) and ``rho`` (default 0) checked: a partner is another row
    that has no partner itself, and ``|rho| < 1``."""
    try:
        p = np.full(m, -1, dtype=np.int64) if partner is None else np.asarray(partner)
        r = np.zeros(m) if rho is None else np.asarray(rho)
        if p.dtype.kind not in "iu":
            if p.dtype.kind != "f" or not np.all(np.isfinite(p)) or np.any(p != np.round(p)):
                raise MeasurementError(f"column `partner` must hold integers; got dtype "
                                       f"{p.dtype}")
            if p.size and np.abs(p).max() >= _INT_LIMIT:
                raise MeasurementError("column `partner` holds a row out of range (|id| < 2**53)")
        elif p.dtype.kind == "u" and p.size and p.max() >= _INT_LIMIT:
            raise MeasurementError("column `partner` holds a row out of range (|id| < 2**53)")
        if r.dtype.kind not in "iuf":
            raise MeasurementError(f"column `rho` must hold real numbers; got dtype {r.dtype}")
        p, r = p.astype(np.int64), r.astype(float)
    except (TypeError, ValueError) as exc:
        raise MeasurementError(f"invalid measurement columns: {exc}") from None
    if p.shape != (m,) or r.shape != (m,):
        raise MeasurementError(f"columns `partner` and `rho` must have shape ({m},); got "
                               f"{p.shape} and {r.shape}")
    bad = (p < -1) | (p >= m) | (p == np.arange(m))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeasurementError(f"measurement {i}: field `partner` = {p[i]} must be -1 or "
                               f"another row in 0..{m - 1}")
    has = p >= 0
    bad = has & (p[np.maximum(p, 0)] >= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeasurementError(f"measurement {i}: its partner {p[i]} has a partner itself; a "
                               f"correlated pair is two rows, the second naming the first")
    if has.any() and np.unique(p[has]).size != int(has.sum()):
        raise MeasurementError("field `partner`: a row is the partner of two rows (a "
                               "correlated pair is two rows)")
    bad = (has & ~(np.abs(r) < 1.0)) | (~has & (r != 0.0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise MeasurementError(f"measurement {i}: field `rho` must be in (-1, 1) for a row "
                               f"with a partner and 0 without; got {r[i]}")
    return {"partner": p, "rho": r}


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

    Both fields are validated on construction (``scada`` a bool, ``pmu`` integer bus
    ids, not bools, strings or non-integral floats); :class:`MeasurementError` otherwise.
    """

    scada: bool = True
    pmu: tuple = ()

    def __post_init__(self):
        if not isinstance(self.scada, (bool, np.bool_)):
            raise MeasurementError(f"`Plan.scada` must be True or False; got {self.scada!r}")
        if isinstance(self.pmu, (str, bytes)) or not isinstance(self.pmu, Iterable):
            raise MeasurementError(f"`Plan.pmu` must be a sequence of integer bus ids; got "
                                   f"{self.pmu!r}")
        object.__setattr__(self, "scada", bool(self.scada))
        object.__setattr__(self, "pmu", _bus_ids(self.pmu, "Plan.pmu"))

    @classmethod
    def parse(cls, plan) -> "Plan":
        """Accept a Plan, ``"scada"``, ``"pmu"`` lists, or ``"scada+pmu:1,10,12,27"``."""
        if isinstance(plan, Plan):
            return plan
        if isinstance(plan, str):
            scada, pmu, seen = False, (), set()
            for part in plan.split("+"):
                part = part.strip()
                head = "pmu" if part.startswith("pmu:") else part
                if head in seen:
                    raise MeasurementError(f"`plan` {plan!r}: the part {head!r} is given twice; "
                                           "give it once (list every PMU bus in one 'pmu:...')")
                seen.add(head)
                if part == "scada":
                    scada = True
                elif part.startswith("pmu:"):
                    items = [b.strip() for b in part[4:].split(",") if b.strip()]
                    # ASCII digits only: int() would also take "1_0" (10) or non-ASCII digits
                    if not all(re.fullmatch(r"[0-9]+", b) for b in items):
                        raise MeasurementError(f"`plan` {plan!r}: the PMU list {part[4:]!r} "
                                               "must be comma-separated integer bus ids")
                    pmu = tuple(int(b) for b in items)
                else:
                    raise MeasurementError(f"`plan` {plan!r}: unknown part {part!r}; expected "
                                           "'scada' and/or 'pmu:B1,B2,...'")
            return cls(scada=scada, pmu=pmu)
        if isinstance(plan, (bytes, bytearray)):
            raise MeasurementError(f"`plan` must be a Plan, a string or bus ids; got bytes "
                                   f"{plan!r} (decode it)")
        if isinstance(plan, Iterable):
            return cls(scada=False, pmu=_bus_ids(plan, "plan"))
        raise MeasurementError(f"`plan` must be a Plan, a string or bus ids; got {plan!r}")


def _bus_ids(buses, name: str) -> tuple:
    """A sequence of integer bus ids as a tuple of int (MeasurementError otherwise)."""
    try:
        items = list(buses)
    except TypeError:
        raise MeasurementError(f"`{name}` must be a sequence of bus ids; got {buses!r}") from None
    out = []
    for b in items:
        if (not _is_real_number(b) or not math.isfinite(float_or_inf(b)) or float_or_inf(b) != int(b)
                or abs(int(b)) >= _INT_LIMIT):
            raise MeasurementError(f"`{name}` must hold integer bus ids; got {b!r}")
        out.append(int(b))
    return tuple(out)


def _check_sigma_spec(sigma, name: str) -> None:
    """``sigma`` is a number or a dict whose keys are kinds or ``"default"``."""
    if isinstance(sigma, Mapping):
        unknown = sorted(str(k) for k in set(sigma) - set(KINDS) - {"default"})
        if unknown:
            raise MeasurementError(f"`{name}` has unknown key(s) {unknown}; expected kinds "
                                   f"{KINDS} or 'default'")
        for k, v in sigma.items():
            _sigma_value(v, f"{name}[{k!r}]")
    else:
        _sigma_value(sigma, name)


def _sigma_value(s, name: str) -> float:
    if not _is_real_number(s) or not math.isfinite(float_or_inf(s)) or float(s) < 0:
        raise MeasurementError(f"`{name}` must be a finite number >= 0; got {s!r}")
    return float(s)


def _sigma_for(sigma, kind: str) -> float:
    s = sigma.get(kind, sigma.get("default", 0.0)) if isinstance(sigma, Mapping) else sigma
    return _sigma_value(s, f"sigma for {kind}")


def synthesize(net, V, plan="scada", *, sigma=0.0, rng=None, record_sigma=None,
               t=None, pmu=None, zero_injection: bool = False,
               zero_injection_sigma: float = ZERO_INJECTION_SIGMA) -> MeasurementSet:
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
        Extra PMU buses added to ``plan``.  A bus listed twice (in ``plan`` and/or
        ``pmu``) is refused: it would count its phasors twice.
    zero_injection : bool
        Add the classic precise pseudo-measurements ``p_inj = q_inj = 0`` (source
        ``"pseudo"``, sigma ``zero_injection_sigma``, no noise) at every bus without load,
        in-service generation or shunt (:attr:`Network.zero_injection_buses`); they
        replace the plan's metered injections at those buses.  Such measurements are
        handled as constraints by the solvers (see :mod:`pmuse_opt.linalg.normal`).
    zero_injection_sigma : float
        Their sigma (p.u.); default 1e-10.

    Returns
    -------
    MeasurementSet
        In a fixed order: by kind as in :data:`KINDS`; SCADA buses in ``bus_ids``
        order, PMU buses in placement order; branches in table order ("from" before
        "to"); a PMU current is listed once even if two PMUs see the branch end.
    """
    if not isinstance(net, Network):
        raise MeasurementError(f"`net` must be a Network (see load_case); got {type(net).__name__}")
    plan = Plan.parse(plan)
    if pmu is not None:
        if isinstance(pmu, (str, bytes)):
            raise MeasurementError(f"`pmu` must be a sequence of integer bus ids; got {pmu!r}")
        plan = Plan(scada=plan.scada, pmu=tuple(plan.pmu) + _bus_ids(pmu, "pmu"))
    seen: set = set()
    for b in plan.pmu:  # a repeated PMU would double the weight of its phasors silently
        if b in seen:
            raise MeasurementError(f"PMU bus {b} is listed twice (in `plan` and/or `pmu`); "
                                   "list every PMU bus once")
        seen.add(b)
    try:
        V = np.asarray(V)
    except Exception:  # noqa: BLE001 - ragged input
        raise MeasurementError("`V` must be a complex array") from None
    if V.shape != (net.n_bus,) or not np.iscomplexobj(V):
        raise MeasurementError(f"`V` must be a complex array of shape ({net.n_bus},); "
                               f"got {V.dtype} {V.shape}")
    if not np.all(np.isfinite(V)):
        raise MeasurementError("`V` must be finite")
    _check_sigma_spec(sigma, "sigma")
    if record_sigma is not None:
        _check_sigma_spec(record_sigma, "record_sigma")
    if t is not None and (not _is_real_number(t) or not math.isfinite(float_or_inf(t))):
        raise MeasurementError(f"`t` must be a finite number of seconds; got {t!r}")
    if not isinstance(zero_injection, (bool, np.bool_)):
        raise MeasurementError(f"`zero_injection` must be True or False; got {zero_injection!r}")
    if not (_is_real_number(zero_injection_sigma)
            and SIGMA_MIN <= float_or_inf(zero_injection_sigma) <= SIGMA_MAX):
        raise MeasurementError(f"`zero_injection_sigma` must be a positive number in "
                               f"[{SIGMA_MIN:.4g}, {SIGMA_MAX:.4g}] (1/sigma^2 a normal float64); "
                               f"got {zero_injection_sigma!r}")
    if not (rng is None or isinstance(rng, np.random.Generator)
            or (_is_real_number(rng) and math.isfinite(float_or_inf(rng)) and float_or_inf(rng) == int(rng)
                and int(rng) >= 0)):
        raise MeasurementError(f"`rng` must be None, a non-negative integer seed or a "
                               f"numpy Generator; got {rng!r}")
    # an integral float seed (3.0) is the integer 3: numpy's SeedSequence takes only ints
    rng = np.random.default_rng(rng if rng is None or isinstance(rng, np.random.Generator)
                                else int(rng))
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
    zi = (np.asarray(net.zero_injection_buses, dtype=np.int64) if zero_injection
          else np.zeros(0, dtype=np.int64))
    if not recs_kind and zi.size == 0:
        raise MeasurementError(f"`plan` {plan} selects no measurement")
    if zi.size:
        if recs_kind:  # the zero injections replace the plan's metered injections there
            k_all = np.concatenate(recs_kind)
            b_all = np.concatenate(recs_bus)
            keep = ~(np.isin(k_all, ("p_inj", "q_inj")) & np.isin(b_all, zi))
        cols = [np.concatenate(c) if c else np.zeros(0) for c in
                (recs_kind, recs_bus, recs_branch, recs_side, recs_src)]
        if recs_kind:
            cols = [c[keep] for c in cols]
        recs_kind, recs_bus, recs_branch, recs_side, recs_src = ([c] for c in cols)
        for k in ("p_inj", "q_inj"):
            add(k, buses=zi, source="pseudo")
    kind = np.concatenate(recs_kind).astype(str)
    bus = np.concatenate(recs_bus).astype(np.int64)
    branch = np.concatenate(recs_branch).astype(np.int64)
    side = np.concatenate(recs_side).astype(str)
    source = np.concatenate(recs_src).astype(str)
    with np.errstate(over="ignore", invalid="ignore"):
        exact = measurement_values(net, V, kind, bus, branch, side)
    if not np.all(np.isfinite(exact)):
        i = int(np.flatnonzero(~np.isfinite(exact))[0])
        raise MeasurementError(f"`V` is too large: measurement {i} ({kind[i]}) of it overflows "
                               f"float64 (max |V| = {float(np.max(np.abs(V))):.3g} p.u.)")
    noise_sd = np.array([_sigma_for(sigma, k) for k in KINDS])
    sd_of = dict(zip(KINDS, noise_sd))
    sd = np.array([sd_of[k] for k in kind])
    pseudo = source == "pseudo"
    sd[pseudo] = 0.0
    value = exact + sd * rng.standard_normal(kind.size)
    value[pseudo] = 0.0  # a zero-injection bus injects exactly nothing
    if record_sigma is None:
        rec = np.where(sd > 0, sd, DEFAULT_RECORD_SIGMA)
    else:
        rec_of = {k: _sigma_for(record_sigma, k) for k in KINDS}
        rec = np.array([rec_of[k] for k in kind])
        if not np.all(rec[~pseudo] > 0):
            raise MeasurementError("`record_sigma` must be positive for every kind")
    rec[pseudo] = float(zero_injection_sigma)
    neg = np.isin(kind, SQUARED_KINDS) & (value < 0)
    if neg.any():
        i = int(np.flatnonzero(neg)[0])
        raise MeasurementError(f"the noise made measurement {i} ({kind[i]}) negative "
                               f"({value[i]:.3g}); a squared magnitude cannot be: lower `sigma` "
                               f"for {kind[i]}")
    tt = np.full(kind.size, np.nan if t is None else float(t))
    return MeasurementSet(kind=kind, bus=bus, branch=branch, side=side, value=value,
                          sigma=rec, t=tt, source=source)


def measurement_values(net, V, kind, bus, branch, side) -> np.ndarray:
    """Direct complex evaluation of measurements at voltages ``V`` (the reference of every kind; used by :func:`synthesize`).

    ``S = V conj(Ybus V)``, ``S_f = V_f conj(Yf V)``, ``S_t = V_t conj(Yt V)``,
    ``I_f = Yf V``, ``I_t = Yt V``, ``|V|^2``.
    """
    V = np.asarray(V, dtype=complex)
    S = V * np.conj(net.Ybus @ V)
    If, It, Sf, St = net.branch_flows(V)
    out = np.empty(len(kind))
    is_bus = np.isin(kind, BUS_KINDS)
    pos = np.zeros(len(kind), dtype=np.int64)
    if is_bus.any():
        pos[is_bus] = net.bus_positions(bus[is_bus])
    frm = side == "from"
    for k, f in (("p_inj", lambda p: S[p].real), ("q_inj", lambda p: S[p].imag),
                 ("vm2", lambda p: np.abs(V[p]) ** 2), ("v_re", lambda p: V[p].real),
                 ("v_im", lambda p: V[p].imag)):
        m = kind == k
        out[m] = f(pos[m])
    for k, f in (("p_flow", lambda s, t: np.where(s, Sf[t].real, St[t].real)),
                 ("q_flow", lambda s, t: np.where(s, Sf[t].imag, St[t].imag)),
                 ("im2", lambda s, t: np.where(s, np.abs(If[t]) ** 2, np.abs(It[t]) ** 2)),
                 ("i_re", lambda s, t: np.where(s, If[t].real, It[t].real)),
                 ("i_im", lambda s, t: np.where(s, If[t].imag, It[t].imag))):
        m = kind == k
        out[m] = f(frm[m], branch[m])
    return out
