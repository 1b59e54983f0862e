r"""Measurement files in physical units: :func:`read_measurements` and its inverse
:meth:`MeasurementSet.to_frame`.

Schema (one row per meter; CSV, Parquet or a pandas DataFrame)
---------------------------------------------------------------
============  ===================================================================
column        meaning
============  ===================================================================
kind          ``p_inj``, ``q_inj``, ``p_flow``, ``q_flow``, ``vm``, ``im``,
              ``v_phasor``, ``i_phasor``, or a kind of the model itself
              (``vm2``, ``im2``, ``v_re``, ``v_im``, ``i_re``, ``i_im``)
bus           bus id (bus kinds)
from_bus,     the branch (branch kinds), as written in the case's branch table;
to_bus,       ``circuit`` tells parallel branches apart
circuit       (:attr:`pmuse_opt.Network.branch_circuit`; default 1, required on a pair
              with parallel branches); ``branch`` (0-based row of the branch table)
              may be given instead
side          ``from`` or ``to``: the end where the meter sits (branch kinds)
value         the measured value (the magnitude for ``v_phasor``/``i_phasor``)
angle         the phasor's angle (``v_phasor``, ``i_phasor``)
sigma         standard deviation of ``value``, in the unit of ``value``
sigma_angle   standard deviation of ``angle``, in the unit of ``angle``
unit          ``MW``, ``MVAr``, ``kV``, ``A``, ``kA``, ``pu``; for phasors the
              magnitude's unit and the angle's (``deg`` or ``rad``), e.g. ``kV deg``
time          time stamp (optional; NaN when unknown): seconds, or an ISO 8601
              date-time (``2016-01-01T13:00:00``; a datetime column) read as seconds
              since the Unix epoch, UTC (without a zone: taken as UTC); not mixed
source        ``scada``, ``pmu`` or ``pseudo`` (default: ``pmu`` for phasors)
partner,      written by :meth:`MeasurementSet.to_frame` for a correlated pair
rho           (see below): the frame row of the pair's first row and the correlation
              (in a frame whose index is not 0..n-1, e.g. a subset of ``to_frame``'s
              rows, the row's index label)
============  ===================================================================

A missing ``unit`` is the argument ``unit`` (default ``"pu"``) for the value and
``angle_unit`` (default ``"deg"``) for an angle.

Conversions (to per unit on ``net.base_mva`` and the bus's base kV)
-------------------------------------------------------------------
* MW, MVAr: divided by ``base_mva``;  kV (line to line): by the bus's base kV;
  A, kA: by ``I_base = S_base / (sqrt(3) V_base)`` at the metered end.  A case without
  base kV (0, as MATPOWER's case14) takes only ``pu`` there.
* ``vm`` and ``im`` become the model's squared kinds ``vm2 = v^2`` and ``im2 = i^2`` with
  the sigma propagated to first order, ``sigma_2 = 2 |v| sigma``.  The error of that
  linearisation: ``v^2`` of a noisy ``v = |V| + e`` is ``|V|^2 + 2 |V| e + e^2``, so the
  squared target is biased by ``sigma^2`` and its sigma is exact to ``O(sigma^2)``: the
  estimate differs from the minimiser of the direct ``|V|`` objective by ``O(sigma^2)``
  (measured in ``tests/test_measurement_files.py``).
* A polar phasor ``(m, a)`` with sigmas ``(s_m, s_a)`` becomes its Cartesian pair
  ``(m cos a, m sin a)`` with the covariance

  .. math:: C = R(a) \operatorname{diag}(p, q) R(a)^T,
            \qquad R(a) = \begin{bmatrix} \cos a & -\sin a \\ \sin a & \cos a \end{bmatrix},

  the exact second moments of the pair's error about the true phasor (``m ~ N(m0, s_m^2)``,
  ``a ~ N(a0, s_a^2)``) taken at the measured values: across the phasor
  ``q = (m^2 + s_m^2) (1 - exp(-2 s_a^2)) / 2`` (the linearised ``m^2 s_a^2`` plus the
  variance ``s_m^2 s_a^2`` of ``e_m e_a``), along it
  ``p = s_m^2 (1 + exp(-2 s_a^2)) / 2 + m^2 ((1 - exp(-s_a^2))^2 / 2 + (1 - exp(-s_a^2/2))^2)``:
  ``s_m^2`` to first order, plus the spread and the mean (the bias ``m (1 - E cos e_a)``,
  kept in the value) of ``m (1 - cos e_a) ~ m e_a^2 / 2``, which outgrow ``s_m`` where
  ``m s_a^2`` is not small beside it (at ``s_m = 0.001 m``, ``s_a = 0.1 rad``, ``s_m^2``
  alone gave a pair's chi-square mean of 76, of 2).  The ``s_m^2 s_a^2`` term matters
  where ``s_m`` is not small beside ``m`` (a lightly loaded line's current): with the
  measured ``m`` near 0 the linearised covariance says the direction across the phasor is
  known almost exactly: at ``s_m = m`` 12.8 % of a pair's chi-squares were beyond the 95 %
  quantile and their mean was 191 (of 2), now 1.2 % and 1.16 (Monte Carlo in
  ``tests/test_measurement_files.py``).
  Both rows get the marginal sigmas ``sqrt(C_11)``,
  ``sqrt(C_22)``; with ``correlated=True`` (default) they also form a correlated pair
  with ``rho = C_12 / sqrt(C_11 C_22)`` (:attr:`MeasurementSet.partner`,
  :attr:`MeasurementSet.rho`): the pair's block of ``W`` is the inverse Cholesky factor
  of ``C``.  With ``correlated=False`` the cross term is dropped (the diagonal
  approximation power-grid-model makes).

Every row is validated before anything is converted; an error names the row (its
0-based position and, for a file, its line).  A CSV file is UTF-8 (a byte-order mark is
allowed) and comma-separated; blanks around column names and cells are ignored, a column
may appear once, and every data row has as many cells as the header (a short row's
missing cells would be read as blanks, a missing ``unit`` as per unit).  Refused, besides
unknown kinds, buses, branches and units: an
``angle`` beyond one turn (``|angle| <= 360 deg`` or ``2 pi rad``; a larger one is taken
for a unit error), a bus voltage above :data:`VM_MAX` (3 p.u.; a ``vm2`` above 9, a
``v_re``/``v_im`` part above 3: kV read as p.u., caught where the base kV exceeds 3) or a
``vm``/``v_phasor`` reading in kV below :data:`VM_MIN_KV` (0.1) of its bus's base kV (p.u.
labelled kV; a bus that low is given in p.u.), a ``sigma_angle`` above 1 rad (the pair's
value is biased there: ``E cos e = exp(-sigma_angle^2 / 2)`` is already 0.61), a ``vm`` or
``im`` of 0 (its square's first-order sigma ``2 |v| sigma`` would be 0: give such a
reading as ``vm2``/``im2``), a row equal to an earlier one in every column (the same
meter listed twice would count twice; two meters of one quantity differ at least in
their value or time stamp), a ``partner`` that is the row itself, is in a pair
already, or has ``|rho| >= 1``, and a ``partner`` or ``rho`` on a ``vm``, ``im``,
``v_phasor`` or ``i_phasor`` row (such a row is converted and the cell would not be read;
a polar phasor's pair takes the rho of its sigmas).
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections import Counter
from dataclasses import dataclass
from datetime import date, datetime, timedelta, timezone
from typing import Any

import numpy as np
import pandas as pd

from .errors import MeasurementError
from .measurements import BRANCH_KINDS, BUS_KINDS, SOURCES, MeasurementSet
from .network import Network

__all__ = ["read_measurements", "read_series", "read_wide", "MeterSeries", "FILE_KINDS",
           "COLUMNS"]

#: Kinds a file may hold: the physical ones and the model's own.
FILE_KINDS = ("p_inj", "q_inj", "p_flow", "q_flow", "vm", "im", "v_phasor", "i_phasor",
              "vm2", "im2", "v_re", "v_im", "i_re", "i_im")
#: Columns of the schema (module docstring).
COLUMNS = ("kind", "bus", "from_bus", "to_bus", "circuit", "branch", "side", "value",
           "angle", "sigma", "sigma_angle", "unit", "time", "source", "partner", "rho")
_FILE_BUS_KINDS = ("p_inj", "q_inj", "vm", "v_phasor") + BUS_KINDS
_PHYSICAL_UNITS = {  # kind -> units its value may be given in
    "p_inj": ("MW", "pu"), "p_flow": ("MW", "pu"),
    "q_inj": ("MVAr", "pu"), "q_flow": ("MVAr", "pu"),
    "vm": ("kV", "pu"), "v_phasor": ("kV", "pu"), "v_re": ("kV", "pu"), "v_im": ("kV", "pu"),
    "im": ("A", "kA", "pu"), "i_phasor": ("A", "kA", "pu"), "i_re": ("A", "kA", "pu"),
    "i_im": ("A", "kA", "pu"),
    "vm2": ("pu",), "im2": ("pu",),
}
_UNIT_NAMES = {"mw": "MW", "mvar": "MVAr", "kv": "kV", "a": "A", "ka": "kA", "pu": "pu",
               "p.u.": "pu", "deg": "deg", "rad": "rad"}
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")  # a CSV number
#   (ASCII digits only: float() also reads Arabic-Indic and fullwidth digits, pandas does not)
_MAX_SIGMA_ANGLE = 1.0  # rad: beyond, the pair m cos a is biased by more than 39 %
#: a bus voltage magnitude above this (p.u.) is taken for a unit error (kV read as p.u.)
VM_MAX = 3.0
#: a reading in kV below this share of its bus's base kV is taken for p.u. labelled kV
VM_MIN_KV = 0.1
#: a power reading above this many times the case's whole size (:func:`_case_mva`) is
#: taken for a unit error (kW as MW, MW labelled pu)
POWER_MAX = 5.0


# ---------------------------------------------------------------------- reading
def _load(source):
    if isinstance(source, pd.DataFrame):
        return source, None, 0
    if isinstance(source, (str, os.PathLike)):
        path = os.fspath(source)
        if not os.path.isfile(path):
            raise MeasurementError(f"`source` {path!r} is not a file")
        low = path.lower()
        try:
            if low.endswith(".csv"):
                frame = pd.read_csv(path, dtype={"kind": str, "side": str, "unit": str,
                                                 "source": str}, keep_default_na=True,
                                    float_precision="round_trip", encoding="utf-8-sig",
                                    skipinitialspace=True)
                fname = os.path.basename(path)
                records = _records(path)
                _check_cells(frame, fname, records)
                return frame, fname, _data_lines(len(frame), records)
            if low.endswith((".parquet", ".pq")):
                return pd.read_parquet(path), os.path.basename(path), None
        except MeasurementError:
            raise
        except UnicodeDecodeError as exc:
            raise MeasurementError(f"`source` {path!r} is not UTF-8 text ({exc.reason} at "
                                   f"byte {exc.start}); save it as UTF-8") from None
        except Exception as exc:  # the reader's own error, named with the file
            raise MeasurementError(f"`source` {path!r} could not be read: "
                                   f"{type(exc).__name__}: {exc}"
                                   f"{_separator_hint(_header_line(path))}") from None
        raise MeasurementError(f"`source` {path!r} must be a .csv or .parquet file")
    raise MeasurementError(f"`source` must be a CSV or Parquet path or a pandas DataFrame; "
                           f"got {type(source).__name__}")


def _header_line(path) -> str:
    """The first line of a text file ('' if it cannot be read)."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            return fh.readline()
    except OSError:
        return ""


def _separator_hint(header) -> str:
    """A hint when the header ``header`` (text) is separated by ';' or tabs, not commas."""
    if not isinstance(header, str) or "," in header:
        return ""
    for sep, name in ((";", "';'"), ("\t", "tabs")):
        if sep in header:
            return (f"; the file looks separated by {name}: read_measurements reads comma-"
                    f"separated files with decimal points (or pass pandas.read_csv(path, "
                    f"sep={sep!r}, decimal=...))")
    return ""


def _records(path):
    """``(line, cells, blank_last)`` of every record of a CSV file as :mod:`csv` reads it
    (quotes as pandas reads them): the file line (1-based) where it starts, its number of
    cells and whether its last cell is blank; a
    record of one cell of blanks and tabs is skipped as pandas skips it.  None if
    :mod:`csv` cannot read the file (a cell beyond its field size limit, which pandas read)."""
    records, end = [], 0
    with open(path, encoding="utf-8-sig", newline="") as fh:
        reader = csv.reader(fh, skipinitialspace=True)
        try:
            for rec in reader:
                begin, end = end + 1, reader.line_num
                if len(rec) > 1 or (rec and rec[0].strip(" \t")):
                    records.append((begin, len(rec), not rec[-1].strip(" \t")))
        except csv.Error:
            return None
    return records


def _check_cells(frame, fname, records) -> None:
    """A data row with fewer or more cells than the header is refused, naming it: pandas
    reads a short row's missing cells as blanks (a missing ``unit`` would be per unit, a
    reading in MW taken 100 times too large), and data rows that all end in one cell more
    (a trailing comma) as an index column, shifting every cell to the column on its left."""
    shifted = not isinstance(frame.index, pd.RangeIndex)
    if records is None or len(records) != len(frame) + 1:
        if shifted:
            raise MeasurementError(f"the data rows of {fname} have more cells than its header "
                                   f"has names ({len(frame.columns)}): a comma at the end of "
                                   f"each data line?")
        return
    n_head, head_blank = records[0][1], records[0][2]
    if n_head == 1:  # no comma in the header (a title or comment line, another separator):
        return       # the column check names it
    for i, (line, n, _) in enumerate(records[1:]):
        if n == n_head - 1 and head_blank:
            raise MeasurementError(
                f"the header of {fname} (line {records[0][0]}) ends in a comma (an unnamed "
                f"column {n_head}); row {i} (line {line}) has {n} cells: remove that comma")
        if n != n_head:
            raise MeasurementError(
                f"row {i} of {fname} (line {line}) has {n} cells, the header {n_head}"
                + (": a comma at the end of the line?" if n > n_head else
                   ": a cell left out (give an empty cell between two commas for a blank)"))


def _data_lines(n_rows, records):
    """The file line (1-based) where each data row of a CSV file starts, from
    :func:`_records`: pandas skips blank lines, so row ``i`` is on line ``i + 2`` only
    without them, and a quoted cell may span lines; if the count of records does not come
    out at ``n_rows``, ``i + 2``."""
    if records is None or len(records) != n_rows + 1:
        return 2
    return [line for line, _, _ in records[1:]]


def _partners_by_label(frame):
    """``frame`` with its rows numbered 0, 1, ...: a frame whose index is not that (a subset
    of :meth:`MeasurementSet.to_frame`'s rows, a Parquet file that kept such an index) has
    its ``partner`` cells, which name a row by its index label, turned into positions, so
    that dropping or filtering rows keeps each pair (a position would now name another
    row).  A label that is not in the index, or an index that repeats a label a
    ``partner`` names, is refused."""
    if frame.index.equals(pd.RangeIndex(len(frame))):
        return frame
    if "partner" not in frame.columns:
        return frame.reset_index(drop=True)
    labels = list(frame.index)
    pos_of: dict = {}
    for k, lab in enumerate(labels):
        pos_of.setdefault(lab, []).append(k)
    cells = list(frame["partner"])
    for k, v in enumerate(cells):
        if v is None or v is pd.NA or isinstance(v, (str, bool, np.bool_)) or not \
                isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
            continue  # a blank, or a cell the row checks refuse
        hit = pos_of.get(v, [])
        if len(hit) != 1:
            why = ("is not a label of its index" if not hit else
                   f"is the label of rows {hit[0]} and {hit[1]}")
            raise MeasurementError(f"row {k} (index label {labels[k]!r}): `partner` = {v} "
                                   f"{why}: in a DataFrame whose index is not 0..n-1, "
                                   f"`partner` names the pair's first row by its index label")
        cells[k] = hit[0]
    frame = frame.reset_index(drop=True)
    frame["partner"] = pd.array([pd.NA if v is None or v is pd.NA else v for v in cells],
                                dtype=object)
    return frame


def _where(fname) -> str:
    """How an error names the meters' origin: the file, or the DataFrame (not `source`,
    the argument's name, which is also a column of the schema)."""
    return fname if fname is not None else "the DataFrame"


def _check_columns(frame, fname):
    """Column names: text, stripped of surrounding blanks, each once, all of the schema."""
    names = [c.strip() if isinstance(c, str) else c for c in frame.columns]
    seen, dup = set(), []
    for c in names:
        if c in seen:
            dup.append(c)
        seen.add(c)
    if fname is not None:  # pandas renames a repeated CSV header `x` to `x.1`, `x.2`, ...
        for c in names:
            base, dot, num = c.rpartition(".") if isinstance(c, str) else ("", "", "")
            if dot and num.isdigit() and base in COLUMNS and base in names:
                dup.append(base)
    where = _where(fname)
    if dup:
        raise MeasurementError(f"column `{dup[0]}` appears more than once in {where}; "
                               f"give each column once")
    unknown = [c for c in names if c not in COLUMNS]
    if unknown:
        hint = _separator_hint(names[0]) if len(names) == 1 else ""
        raise MeasurementError(f"unknown column(s) {unknown} in {where}; the schema has "
                               f"{list(COLUMNS)}{hint}")
    frame = frame.copy(deep=False)
    frame.columns = names
    return frame


class _Row:
    """Accessors of one row with errors that name it."""

    def __init__(self, rec: dict, i, fname, line0):
        self.rec = rec
        self.i = i
        where = f"row {i}"
        if fname is not None:
            if line0 is not None:
                line = line0[i] if isinstance(line0, list) else i + line0
                where += f" of {fname} (line {line})"
            else:
                where += f" of {fname}"
        self.where = where
        self.kind = None
        self.csv = fname is not None and line0 is not None  # read from a CSV file

    def fail(self, msg):
        k = f" ({self.kind})" if self.kind else ""
        raise MeasurementError(f"{self.where}{k}: {msg}")

    def has(self, col):
        if col not in self.rec:
            return False
        v = self.rec[col]
        if v is None or v is pd.NA or v is pd.NaT:
            return False
        if isinstance(v, (float, np.floating)) and math.isnan(v):
            return False
        if isinstance(v, np.datetime64) and np.isnat(v):
            return False
        return not (isinstance(v, str) and v.strip() == "")

    def _missing(self, col):
        if col in self.rec:
            return f"`{col}` is empty (a blank or NaN cell, or a short row); it is required"
        return f"column `{col}` is required"

    def text(self, col, default=None):
        if not self.has(col):
            if default is None:
                self.fail(self._missing(col))
            return default
        v = self.rec[col]
        if not isinstance(v, str):
            self.fail(f"column `{col}` must be text; got {v!r}")
        return v.strip()

    def number(self, col, default=None, *, allow_nan=False):
        if not self.has(col):
            if default is None and not allow_nan:
                self.fail(self._missing(col))
            return math.nan if default is None else default
        v = self.rec[col]
        if isinstance(v, str) and self.csv and _DECIMAL.fullmatch(v.strip()):
            # a number in a CSV column that pandas read as text because of another row's
            # cell: that row is the one to name, not this one
            v = float(v.strip())
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer,
                                                                  np.floating)):
            self.fail(f"column `{col}` must be a number; got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(f"column `{col}` must be finite; got {v}")
        return v

    def integer(self, col, default=None):
        v = self.number(col, default)
        if v != int(v) or abs(v) >= 2**53:
            self.fail(f"column `{col}` must be an integer; got {v!r}")
        return int(v)


#: 0001-01-01T00:00:00Z and 10000-01-01T00:00:00Z in seconds since the Unix epoch: the
#: date-times a datetime (an ISO 8601 text) can hold
_FIRST_SECOND, _END_SECOND = -62135596800.0, 253402300800.0


def _time(row, clock: list) -> float:
    """The row's ``time`` in seconds: a number, or a date-time (an ISO 8601 text such as
    ``2016-01-01T13:00:00``, a datetime, a pandas Timestamp, a numpy datetime64, a date: its
    midnight) as seconds since the Unix epoch, UTC (a date-time without a zone is taken as
    UTC; the years 1 to 9999); NaN where blank.  ``clock`` holds the first row's kind of
    stamp: a file mixing numbers and date-times is refused, naming both rows."""
    if not row.has("time"):
        return math.nan
    v = row.rec["time"]
    stamp = None
    if isinstance(v, str) and not (row.csv and _DECIMAL.fullmatch(v.strip())):
        try:
            stamp = datetime.fromisoformat(v.strip())
        except ValueError:
            row.fail(f"column `time` must be a number of seconds or an ISO 8601 date-time "
                     f"(2016-01-01T13:00:00); got {v!r}")
    elif isinstance(v, (datetime, np.datetime64)):
        # pandas' own seconds: a Timestamp's nanoseconds are not truncated to microseconds
        # (with a warning per row) as by to_pydatetime, and any datetime64 unit is read
        try:
            stamp = pd.Timestamp(v)
        except (ValueError, OverflowError):
            row.fail(f"column `time` must be a date-time of the years 1 to 9999 (UTC); got "
                     f"{v!r:.60}")
    elif isinstance(v, date):  # a date alone, as its ISO text: midnight
        stamp = datetime.combine(v, datetime.min.time())
    if stamp is None:
        t = row.number("time")
    else:
        try:
            if stamp.tzinfo is None:
                stamp = stamp.replace(tzinfo=timezone.utc)
            t = float(stamp.timestamp())
        except (ValueError, OverflowError):   # a datetime64 beyond datetime's years
            t = math.inf
        if not _FIRST_SECOND <= t <= _END_SECOND:
            row.fail(f"column `time` must be a date-time of the years 1 to 9999 (UTC); got "
                     f"{v!r:.60}")
    if not clock:
        clock.append((row.where, stamp is not None))
    elif clock[0][1] != (stamp is not None):
        first, dated = clock[0]
        row.fail(f"`time` is {'a date-time' if stamp is not None else 'a number'} here but "
                 f"{'a date-time' if dated else 'a number'} in {first}: give every time "
                 f"stamp of a file the same way")
    return t


def _units(row, kind, unit, angle_unit):
    raw = row.text("unit", unit)
    parts = [p for p in raw.replace(",", " ").replace("/", " ").split() if p]
    names = []
    for p in parts:
        name = _UNIT_NAMES.get(p.lower())
        if name is None:
            row.fail(f"unknown unit {p!r}; use one of MW, MVAr, kV, A, kA, pu, deg, rad")
        names.append(name)
    mags = [u for u in names if u not in ("deg", "rad")]
    angs = [u for u in names if u in ("deg", "rad")]
    phasor = kind in ("v_phasor", "i_phasor")
    if len(mags) > 1 or len(angs) > 1 or (angs and not phasor) or (not mags and not phasor):
        row.fail(f"`unit` = {raw!r} does not fit a {kind} value"
                 + (" (give the magnitude's unit and the angle's, e.g. 'kV deg')"
                    if phasor else ""))
    mag = mags[0] if mags else unit
    if mag not in _PHYSICAL_UNITS[kind]:
        row.fail(f"a {kind} value takes the unit {' or '.join(_PHYSICAL_UNITS[kind])}; "
                 f"got {mag!r}")
    ang = angs[0] if angs else angle_unit
    return mag, ang


def _polar_pq(v, s, sa):
    """The variances ``(p, q)`` of a polar phasor's Cartesian error along and across it
    (:func:`_read`'s comment), for numbers or arrays: ``x = sa^2``,
    ``p = s^2 (1 + e^-2x) / 2 + v^2 ((1 - e^-x)^2 / 2 + (1 - e^-x/2)^2)``,
    ``q = (v^2 + s^2) (1 - e^-2x) / 2``."""
    x = sa * sa
    g1, g2, h = -np.expm1(-x), -np.expm1(-2.0 * x), -np.expm1(-0.5 * x)
    p = s * s * (1.0 - 0.5 * g2) + v * v * (0.5 * g1 * g1 + h * h)
    q = (v * v + s * s) * 0.5 * g2
    return p, q


def _case_mva(net: Network) -> float:
    """The case's whole size in MVA: the largest of its total load ``sum |PD + j QD|`` and
    its in-service generators' total ``sum max(PMAX, |PG + j QG|)``; 0 where it has
    neither (then no power reading is checked)."""
    bus, gen = np.asarray(net.ppc["bus"], dtype=float), np.asarray(net.ppc["gen"], dtype=float)
    load = float(np.sum(np.hypot(bus[:, 2], bus[:, 3])))
    on = gen[:, 7] > 0
    supply = float(np.sum(np.maximum(gen[on, 8], np.hypot(gen[on, 1], gen[on, 2]))))
    return max(load, supply)


def _check_power_scale(row, kind, v, value, mag_unit, base, size) -> None:
    """Refuse a power reading above :data:`POWER_MAX` times the case's size ``size`` (MVA):
    no injection or flow of the case can be that large, and a unit error (kW given as MW,
    MW labelled pu) is."""
    if kind not in ("p_inj", "q_inj", "p_flow", "q_flow") or not size > 0:
        return
    mva = abs(v) * base
    if mva > POWER_MAX * size:
        row.fail(f"`value` = {value} {mag_unit} is {mva:.4g} MW/MVAr, {mva / size:.3g} times "
                 f"the case's whole load and generation ({size:.6g} MVA): is the unit right "
                 f"(kW given as MW, MW labelled pu)?")


def _check_voltage_scale(row, kind, v, value, mag_unit, scale) -> None:
    """Refuse a bus voltage whose size says its unit is wrong: above :data:`VM_MAX` p.u.
    (``vm2`` above its square; a ``v_re``/``v_im`` part above it), or, given in kV, below
    :data:`VM_MIN_KV` of the bus's base kV (a per-unit value labelled kV)."""
    if kind not in ("vm", "vm2", "v_phasor", "v_re", "v_im"):
        return
    size = math.sqrt(v) if kind == "vm2" and v >= 0 else abs(v)
    if size > VM_MAX:
        hint = (f" (base {scale:.6g} kV)" if mag_unit == "kV" else
                "; a value in kV needs unit = 'kV'")
        row.fail(f"`value` = {value} {mag_unit} is a voltage of {size:.4g} p.u., above "
                 f"{VM_MAX:g} p.u.{hint}: is the unit right?")
    if mag_unit == "kV" and kind in ("vm", "v_phasor") and size < VM_MIN_KV:
        row.fail(f"`value` = {value} kV is {size:.3g} of the bus's base {scale:.6g} kV, "
                 f"below {VM_MIN_KV:g} p.u.: is it a per-unit value (unit = 'pu')?")


def _as_read(frame):
    """``frame`` with its text cells as the row checks read them: surrounding blanks
    stripped (a cell of blanks empty) and the ``unit`` cells' names canonical (``mw`` is
    ``MW``), so that two rows the reader takes for the same meter compare equal."""
    def norm(v, unit=False):
        if not isinstance(v, str):
            return v
        v = v.strip()
        if not v:
            return None
        if unit:
            parts = v.replace(",", " ").replace("/", " ").split()
            v = " ".join(_UNIT_NAMES.get(p.lower(), p) for p in parts)
        return v
    out = frame.copy(deep=False)
    for col in out.columns:
        if out[col].dtype == object:
            out[col] = out[col].map(lambda v, u=(col == "unit"): norm(v, u))
    return out


def _refuse_repeated_rows(frame, fname, line0) -> None:
    """A row equal to an earlier one in every column (blanks equal) is most often the same
    meter listed twice, which would count twice: MeasurementError naming both rows and
    ``repeated="keep"`` (two meters of one quantity whose readings are equal)."""
    frame = _as_read(frame)  # compared as the rows are read: blanks stripped, units named
    try:
        repeated = np.flatnonzero(frame.duplicated(keep="first").to_numpy())
    except TypeError:  # unhashable cells (lists in a DataFrame): the rows' checks name them
        return
    if repeated.size:
        i = int(repeated[0])
        in_pair = np.flatnonzero(frame.duplicated(keep=False).to_numpy()[:i])
        j = next(int(j) for j in in_pair if frame.iloc[[j, i]].duplicated().iloc[1])
        first = _Row({}, j, fname, line0).where
        _Row({}, i, fname, line0).fail(
            f"repeats {first} in every column: a meter listed twice would count twice "
            f"(twice its weight): remove the copy, or pass repeated='keep' (pmuse: "
            f"--keep-repeated) if these are two meters of one quantity that read the same")


def read_measurements(source, net: Network, *, unit: str = "pu", angle_unit: str = "deg",
                      correlated: bool = True, repeated: str = "refuse") -> MeasurementSet:
    r"""Read meters in physical units into a :class:`MeasurementSet` (module docstring).

    Parameters
    ----------
    source : str, path or pandas.DataFrame
        A ``.csv`` or ``.parquet`` file, or a DataFrame, with the columns of the schema.
    net : Network
        The network the meters are on (bus ids, branches, base MVA and base kV).
    unit : str
        Unit of a value whose row gives none (default per unit).
    angle_unit : "deg" or "rad"
        Unit of an angle whose row gives none.
    correlated : bool
        Keep the cross term of a polar phasor's Cartesian errors (a correlated pair:
        ``W``'s 2x2 block is the inverse Cholesky factor of the pair's covariance
        ``C = R(a) diag(p, q) R(a)^T`` above); False: the diagonal approximation.
    repeated : "refuse" or "keep"
        A row equal to an earlier one in every column: refused by default (the same meter
        listed twice would count with twice its weight); ``"keep"`` takes both, for two
        redundant meters whose readings are equal (readings rounded to the meters'
        resolution can be).

    Returns
    -------
    MeasurementSet
        Per unit, the model's kinds; ``v_phasor``/``i_phasor`` rows become two rows each
        (real part, then imaginary part).

    Raises
    ------
    MeasurementError
        For an unreadable source, an unknown column, or any invalid row (named).
    """
    return _read(source, net, unit, angle_unit, correlated, repeated)[0]


def _read(source, net, unit, angle_unit, correlated, repeated, *,
          series: bool = False, conv: dict | None = None) -> tuple[MeasurementSet, bool]:
    """:func:`read_measurements`, and whether its time stamps are date-times; with
    ``series`` (:func:`read_series`) a row without a time stamp is refused, naming it.
    ``source`` may be :func:`_load`'s ``(frame, fname, line0)``; ``conv`` gets, per file
    row, ``(scale, magnitude unit, angle unit, its first record)`` (:func:`read_wide`)."""
    if not isinstance(net, Network):
        raise MeasurementError(f"`net` must be a Network (see load_case); got "
                               f"{type(net).__name__}")
    if _UNIT_NAMES.get(str(unit).lower()) not in ("MW", "MVAr", "kV", "A", "kA", "pu"):
        raise MeasurementError(f"`unit` must be one of MW, MVAr, kV, A, kA, pu; got {unit!r}")
    unit = _UNIT_NAMES[str(unit).lower()]
    if not (isinstance(angle_unit, str) and angle_unit in ("deg", "rad")):
        raise MeasurementError(f"`angle_unit` must be 'deg' or 'rad'; got {angle_unit!r}")
    if not isinstance(correlated, (bool, np.bool_)):
        raise MeasurementError(f"`correlated` must be True or False; got {correlated!r}")
    if not (isinstance(repeated, str) and repeated in ("refuse", "keep")):
        raise MeasurementError(f"`repeated` must be 'refuse' or 'keep'; got {repeated!r}")
    frame, fname, line0 = source if isinstance(source, tuple) else _load(source)
    frame = _partners_by_label(_check_columns(frame, fname))
    where = _where(fname)
    for col in ("kind", "value", "sigma"):
        if col not in frame.columns:
            raise MeasurementError(f"{where} has no column `{col}` (required)")
    if len(frame) == 0:
        raise MeasurementError(f"{where} holds no measurement")

    circuits = net.branch_circuit
    key_to_row = {(int(f), int(t), int(c)): r for r, (f, t, c) in
                  enumerate(zip(net.branch[:, 0], net.branch[:, 1], circuits))}
    n_circuits = Counter(k[:2] for k in key_to_row)     # branches per (from, to)
    kv = net.base_kv
    pos = net.bus_index
    base = float(net.base_mva)
    size = _case_mva(net)
    out: list[dict[str, Any]] = []
    origin: list[str] = []           # out index -> where its file row is (for errors)
    partner_in: dict[int, tuple[int, str]] = {}  # out index -> (its `partner`, its row)
    first_out: dict[int, int] = {}   # file row -> its first out index
    if repeated == "refuse":
        _refuse_repeated_rows(frame, fname, line0)
    records = frame.to_dict(orient="records")  # one conversion, not a Series per row
    clock: list = []   # the first row with a time stamp: (row, is a date-time)
    for i in range(len(frame)):
        row = _Row(records[i], i, fname, line0)
        kind = row.text("kind")
        if kind not in FILE_KINDS:
            row.fail(f"`kind` = {kind!r} is not one of {', '.join(FILE_KINDS)}")
        row.kind = kind
        mag_unit, ang_unit = _units(row, kind, unit, angle_unit)
        value = row.number("value")
        sigma = row.number("sigma")
        if not sigma > 0:
            row.fail(f"`sigma` must be positive; got {sigma}")
        t = _time(row, clock)
        if series and not math.isfinite(t):
            row.fail("no `time`: a series file needs a time stamp (seconds or an ISO 8601 "
                     "date-time) on every row (read a single snapshot with "
                     "read_measurements)")
        phasor = kind in ("v_phasor", "i_phasor") or kind in ("v_re", "v_im", "i_re", "i_im")
        src = row.text("source", "pmu" if phasor else "scada")
        if src not in SOURCES:
            row.fail(f"`source` = {src!r} is not one of {', '.join(SOURCES)}")
        rec: dict[str, Any] = {"source": src}
        if np.isfinite(t):
            rec["t"] = t
        # where: a bus, or a branch and its metered end
        if kind in _FILE_BUS_KINDS:
            for col in ("from_bus", "to_bus", "circuit", "branch", "side"):
                if row.has(col):
                    row.fail(f"a bus meter takes `bus`, not `{col}`")
            bus = row.integer("bus")
            if bus not in pos:
                row.fail(f"`bus` = {net.not_a_bus(bus)}")
            rec["bus"] = bus
            end_bus = pos[bus]
        else:
            if row.has("bus"):
                row.fail("a branch meter takes `from_bus`, `to_bus` (and `circuit`) or "
                         "`branch`, and `side`; not `bus`")
            side = row.text("side")
            if side not in ("from", "to"):
                row.fail(f"`side` must be 'from' or 'to'; got {side!r}")
            if row.has("branch"):
                for col in ("from_bus", "to_bus", "circuit"):
                    if row.has(col):
                        row.fail(f"give the branch by `branch` or by `from_bus`/`to_bus`/"
                                 f"`circuit`, not both (`{col}`)")
                br = row.integer("branch")
                if not 0 <= br < net.n_branch:
                    row.fail(f"`branch` = {br} is not a row of the branch table of "
                             f"{net.name} (0..{net.n_branch - 1})")
            else:
                f, tb = row.integer("from_bus"), row.integer("to_bus")
                n_c = n_circuits.get((f, tb), 0)
                if n_c > 1 and not row.has("circuit"):
                    row.fail(f"{f} -> {tb} has circuits 1..{n_c} in {net.name} (parallel "
                             f"branches): give `circuit`, or `branch`")
                c = row.integer("circuit", 1)
                br = key_to_row.get((f, tb, c))
                if br is None:
                    hint = ""
                    if (tb, f, c) in key_to_row:
                        hint = (f"; the case has it as {tb} -> {f}: swap `from_bus` and "
                                f"`to_bus` and the `side`")
                    elif n_c:
                        hint = f"; {f} -> {tb} has circuits 1..{n_c}"
                    row.fail(f"no branch {f} -> {tb} circuit {c} in {net.name}{hint}")
            if not net.branch_in_service[br]:
                row.fail(f"branch {int(net.branch[br, 0])} -> {int(net.branch[br, 1])} "
                         f"(row {br}) is out of service in {net.name}")
            rec["branch"], rec["side"] = int(br), side
            end_bus = int(net.branch_from[br] if side == "from" else net.branch_to[br])
        # the value's scale: MW/MVAr by base MVA, kV by base kV, A/kA by I_base
        if mag_unit in ("MW", "MVAr"):
            scale = base
        elif mag_unit == "kV" or mag_unit in ("A", "kA"):
            if not kv[end_bus] > 0:
                row.fail(f"bus {int(net.bus_ids[end_bus])} has no base kV in {net.name} "
                         f"(0): give the value in pu")
            if mag_unit == "kV":
                scale = kv[end_bus]
            else:
                scale = net.current_base_ka[end_bus] * (1e3 if mag_unit == "A" else 1.0)
        else:
            scale = 1.0
        v, s = value / scale, sigma / scale
        if kind in ("vm", "im", "v_phasor", "i_phasor"):
            for col in ("partner", "rho"):
                if row.has(col):
                    row.fail(f"`{col}` is not read on a {kind} row (it would be dropped): "
                             + ("a polar phasor's two Cartesian rows are paired with the "
                                "rho of its `sigma` and `sigma_angle`" if kind.endswith(
                                    "phasor") else f"a correlated pair is given in the "
                                f"model's kinds ({kind}2 rows, in pu)"))
        if kind in ("vm2", "im2") and not v >= 0:
            row.fail(f"`value` (a magnitude) must be >= 0; got {value}")
        if kind in ("vm", "im") and not v > 0:
            row.fail(f"`value` (a magnitude) must be positive: its square's sigma "
                     f"2 |v| sigma (first order) is {'0' if v == 0 else 'undefined'} at "
                     f"{value}; give a reading near 0 as {kind}2 (the square, in pu) with "
                     f"its own sigma")
        if kind in ("v_phasor", "i_phasor"):
            a = row.number("angle")
            sa = row.number("sigma_angle")
            if not sa > 0:
                row.fail(f"`sigma_angle` must be positive; got {sa}")
            if not v > 0:
                row.fail(f"`value` (the phasor's magnitude) must be positive; got {value}")
            _check_voltage_scale(row, kind, v, value, mag_unit, scale)
            turn = 360.0 if ang_unit == "deg" else 2.0 * math.pi
            if not abs(a) <= turn:
                row.fail(f"`angle` = {a} {ang_unit} is more than one turn (|angle| <= "
                         f"{turn:.6g} {ang_unit}); is the unit right?")
            if ang_unit == "deg":
                a, sa = math.radians(a), math.radians(sa)
            if not sa <= _MAX_SIGMA_ANGLE:
                row.fail(f"`sigma_angle` = {row.number('sigma_angle')} {ang_unit} exceeds "
                         f"1 rad (57.3 deg): the Cartesian pair (m cos a, m sin a) is biased "
                         f"towards 0 by E cos(e) = exp(-sigma^2/2), 0.61 at 1 rad; is the "
                         f"unit right?")
            re_kind, im_kind = ("v_re", "v_im") if kind == "v_phasor" else ("i_re", "i_im")
            ca, sn = math.cos(a), math.sin(a)
            # C = R(a) diag(p, q) R(a)^T: the exact second moments of the pair's error about
            # the true phasor (m ~ N(m0, s^2), a ~ N(a0, sa^2)), taken at the measured values.
            # Along the phasor p = s^2 (1 + e^-2x) / 2 + v^2 ((1 - e^-x)^2 / 2 + (1 - e^-x/2)^2),
            # x = sa^2: m (1 - cos e_a) ~ m e_a^2 / 2 and its mean (the bias of m cos e_a), which
            # outgrow s^2 where v sa^2 is not small beside s (0.1 rad at s = 0.001 v);
            # across it q = (v^2 + s^2) (1 - e^-2x) / 2 (the linearised v^2 sa^2 plus e_m e_a's)
            p, q = _polar_pq(v, s, sa)
            c11 = ca * ca * p + sn * sn * q
            c22 = sn * sn * p + ca * ca * q
            c12 = ca * sn * (p - q)
            first_out[i] = len(out)
            if conv is not None:
                conv[i] = (scale, mag_unit, ang_unit, len(out))
            origin += [row.where, row.where]
            out.append(dict(rec, kind=re_kind, value=v * ca, sigma=math.sqrt(c11)))
            second = dict(rec, kind=im_kind, value=v * sn, sigma=math.sqrt(c22))
            if correlated:
                rho = c12 / math.sqrt(c11 * c22)
                # 1 - rho^2 = p q / (c11 c22), not from rho: a rank-one pair is refused
                # whatever the rounding of rho (below 1e-12 the W row from rho is noise)
                if not p * q > 1e-12 * c11 * c22:  # q negligible beside p: one direction
                    row.fail(f"`sigma_angle` {row.number('sigma_angle')} is so small that "
                             f"the angle's error across the phasor, (|value|^2 + sigma^2) "
                             f"sigma_angle^2, vanishes beside `sigma` {sigma} squared: the "
                             f"Cartesian pair's covariance is singular (rho {rho:+.0f}); give "
                             f"it as {re_kind}/{im_kind} rows with their own sigmas")
                second.update(partner=len(out) - 1, rho=rho)
            out.append(second)
            continue
        for col in ("angle", "sigma_angle"):
            if row.has(col):
                row.fail(f"`{col}` belongs to v_phasor/i_phasor rows only")
        _check_voltage_scale(row, kind, v, value, mag_unit, scale)
        _check_power_scale(row, kind, v, value, mag_unit, base, size)
        first_out[i] = len(out)
        if conv is not None:
            conv[i] = (scale, mag_unit, ang_unit, len(out))
        origin.append(row.where)
        if kind in ("vm", "im"):
            out.append(dict(rec, kind="vm2" if kind == "vm" else "im2", value=v * v,
                            sigma=2.0 * v * s))
        else:
            out.append(dict(rec, kind=kind, value=v, sigma=s))
            if row.has("partner") or row.has("rho"):
                p = row.integer("partner")
                rho = row.number("rho")
                if p == i:
                    row.fail(f"`partner` = {p} is the row itself; a correlated pair is two rows")
                if not -1.0 < rho < 1.0:
                    row.fail(f"`rho` must be in (-1, 1) (a correlation); got {rho}")
                partner_in[len(out) - 1] = (p, row.where)
                out[-1]["rho"] = rho
    # rows in a pair already: both rows of a polar phasor, and each row with a `partner`
    paired = {k for k, r in enumerate(out) if "partner" in r}
    paired |= {r["partner"] for r in out if "partner" in r}
    paired |= set(partner_in)
    for j, (p, where) in partner_in.items():
        if p not in first_out:
            raise MeasurementError(f"{where}: `partner` = {p} is not a row of `source` "
                                   f"(0..{len(frame) - 1})")
        q = first_out[p]
        if q in paired:
            raise MeasurementError(f"{where}: `partner` = {p} is in a correlated pair "
                                   f"already (a v_phasor/i_phasor row, or a row with a "
                                   f"`partner` or named as one); a pair is two rows")
        paired.add(q)
        out[j]["partner"] = q
    try:
        return MeasurementSet.from_records(out, net=net), bool(clock and clock[0][1])
    except MeasurementError as exc:  # name the file row of the record it names
        m = re.match(r"(?:record|measurement) (\d+)", str(exc))
        if m is None or int(m.group(1)) >= len(origin):
            raise
        raise MeasurementError(f"{origin[int(m.group(1))]}: {exc}") from None


# ---------------------------------------------------------------------- time series
def time_text(t) -> str:
    """A time stamp (seconds) as the shortest text that reads back as it: two stamps print
    apart however close (``:g`` printed 1766620800 and 1766620860, Unix times a minute
    apart, both as 1.76662e+09)."""
    return np.format_float_positional(float(t), trim="-")


def _stamp_text(t, dated: bool) -> str:
    """A time stamp in an error message: an ISO 8601 date-time (UTC, microseconds) where
    the file gives date-times, else its seconds (:func:`time_text`)."""
    if dated:
        return pd.Timestamp(round(float(t) * 1e6), unit="us", tz="UTC").isoformat()
    return f"{time_text(t)} s"


@dataclass(frozen=True, eq=False)
class MeterSeries:
    """The readings of a file with several time stamps, as :meth:`Estimator.series`
    takes them (:func:`read_series`).

    Attributes
    ----------
    layout : MeasurementSet
        One row per meter, in the order of their earliest readings (by time, then the
        file's order); its values and sigmas (and a correlated pair's ``rho``) are the
        meter's earliest reading.
    values : ndarray of float, shape (T, m)
        Per unit, the layout's row order; NaN where a meter has no reading at that time
        (a missing reading, :meth:`Estimator.series`).
    sigma : ndarray of float, shape (T, m)
        Each reading's sigma (per unit); the layout's where the reading is missing.
    times : ndarray of float, shape (T,)
        The time stamps (seconds), increasing; seconds since the Unix epoch (UTC) where the
        file gives date-times.  With :func:`read_series`'s ``period``, the instants of the
        grid the readings were aligned to.
    dated : bool
        Whether the file's time stamps are date-times (:attr:`timestamps`).
    taken : ndarray of float, shape (T, m), optional
        Each reading's own time stamp from the file (seconds, as ``times``); NaN where the
        reading is missing; a pseudo-measurement's is the snapshot's own (it is held, not
        read: not aged).  It differs from ``times`` only where ``period`` aligned the
        readings; ``Tracker.step(t, v, taken_at=taken[k])`` ages each reading by it.
    """

    layout: MeasurementSet
    values: np.ndarray
    sigma: np.ndarray
    times: np.ndarray
    dated: bool = False
    taken: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.times.size)

    def stale(self, min_run: int = 4) -> np.ndarray:
        """Readings that repeat the meter's previous reading bit for bit, in runs of at
        least ``min_run`` equal readings at consecutive time stamps (its first reading
        excluded): frozen telemetry, which a noisy meter does not produce.  A boolean mask
        of shape (T, m); pseudo-measurements (given once, held) are never stale.  A missing
        reading ends a run.  Leave them out as missing readings::

            values = np.where(s.stale(), np.nan, s.values)

        A meter that truly reads a constant (an exact 0 of an idle unit) is flagged too.

        Raises
        ------
        MeasurementError
            ``min_run`` not an integer >= 2."""
        if isinstance(min_run, (bool, np.bool_)) or not isinstance(min_run, (int, np.integer)) \
                or min_run < 2:
            raise MeasurementError(f"`min_run` must be an integer >= 2 (equal readings in a "
                                   f"row); got {min_run!r}")
        v = self.values
        T, m = v.shape
        same = np.zeros((T, m), dtype=bool)
        same[1:] = (v[1:] == v[:-1])            # NaN never equals: a gap ends a run
        same[:, self.layout.source == "pseudo"] = False
        out = np.zeros((T, m), dtype=bool)
        for j in np.flatnonzero(same.any(axis=0)):
            col = same[:, j].astype(np.int8)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], col, [0]])))
            for a, b in zip(edges[::2], edges[1::2]):   # runs of repeats [a, b)
                if b - a + 1 >= min_run:                # with the reading they repeat
                    out[a:b, j] = True
        return out

    @property
    def timestamps(self):
        """The time stamps as a pandas DatetimeIndex (UTC) where the file gives
        date-times, else None: in nanoseconds, in microseconds where a stamp is outside
        pandas' nanosecond range (years 1677-2262)."""
        if not self.dated:
            return None
        us = pd.DatetimeIndex(np.round(self.times * 1e6).astype(np.int64)
                              .astype("datetime64[us]")).tz_localize("UTC")
        try:  # nanoseconds where they reach (1677-2262), else microseconds
            return us.as_unit("ns")
        except (OverflowError, pd.errors.OutOfBoundsDatetime):
            return us

    def __repr__(self) -> str:
        T, m = self.values.shape
        gaps = int(np.count_nonzero(np.isnan(self.values)))
        span = (f"{self.timestamps[0].isoformat()} .. {self.timestamps[-1].isoformat()}"
                if self.dated else
                f"t = {time_text(self.times[0])} .. {time_text(self.times[-1])} s")
        return f"MeterSeries({T} time stamps x {m} meters, {gaps} missing readings, {span})"


_ALIGN = ("round", "ceil", "floor")


def _period_seconds(period) -> float:
    """``read_series``'s ``period`` in seconds: a positive finite number, a timedelta (also
    numpy's and pandas'), or a pandas duration text (``"2s"``, ``"100ms"``, parsed by
    ``pandas.Timedelta``); else MeasurementError naming it."""
    seconds = math.nan
    if isinstance(period, (bool, np.bool_)):
        pass
    elif isinstance(period, (str, timedelta, np.timedelta64)):   # (numpy's: an integer)
        try:
            seconds = pd.Timedelta(period).total_seconds()
        except (ValueError, TypeError, OverflowError):
            pass
    elif isinstance(period, (int, float, np.integer, np.floating)):
        seconds = float(period)
    if not (math.isfinite(seconds) and seconds > 0):
        raise MeasurementError(f"`period` must be a positive number of seconds or a duration "
                               f"(a timedelta, '2s', '100ms'); got {period!r:.60}")
    return seconds


def _origin_seconds(origin, dated: bool) -> float:
    """``read_series``'s ``origin`` in the file's seconds: a number for a file of seconds; a
    date-time (ISO 8601 text, datetime, Timestamp, datetime64; UTC without a zone) for one
    of date-times; None: 0 (the Unix epoch)."""
    if origin is None:
        return 0.0
    number = isinstance(origin, (int, float, np.integer, np.floating)) and \
        not isinstance(origin, (bool, np.bool_, np.timedelta64))
    if number and not dated and math.isfinite(float(origin)):
        return float(origin)
    if not number and dated and isinstance(origin, (str, date, np.datetime64)):
        try:
            stamp = (datetime.fromisoformat(origin.strip()) if isinstance(origin, str)
                     else pd.Timestamp(origin))
            if stamp.tzinfo is None:
                stamp = stamp.replace(tzinfo=timezone.utc)
            return float(stamp.timestamp())
        except (ValueError, TypeError, OverflowError):
            pass
    raise MeasurementError(
        f"`origin` must be {'a date-time' if dated else 'a finite number of seconds'}, as "
        f"the file's time stamps are; got {origin!r:.60}")


def _aligned(t: np.ndarray, period: float, origin: float, align: str) -> np.ndarray:
    """Each time ``t`` moved to the grid ``origin + k period``: the nearest instant
    (``round``, halves up), the first at or after it (``ceil``) or the last at or before it
    (``floor``).  A time on the grid up to rounding (``(t - origin) / period`` within 8 ulps
    of an integer, and of ``t`` and ``origin`` over ``period``: ``7 / 30`` over ``1 / 30``;
    ``1000 + 7 / 30`` from ``origin`` 1000, whose difference holds the rounding of ``t``,
    1.1e-13 s) stays where it is, and is the time of every reading aligned to its instant
    (the earliest such time where they differ in the last bits), so that a stream written
    at ``origin + k / 30`` comes back as written."""
    x = (t - origin) / period
    k = np.round(x)
    ulps = np.spacing(np.maximum(np.abs(x), 1.0)) + \
        (np.spacing(np.abs(t)) + np.spacing(abs(origin))) / period
    on = np.abs(x - k) <= 8.0 * ulps
    move = {"round": lambda v: np.floor(v + 0.5), "ceil": np.ceil, "floor": np.floor}[align]
    k = np.where(on, k, move(x))
    grid, inv = np.unique(k, return_inverse=True)
    instant = origin + grid * period
    held = np.full(grid.size, np.inf)
    np.minimum.at(held, inv[on], t[on])
    instant = np.where(np.isfinite(held), held, instant)
    return instant[inv]


def read_series(source, net: Network, *, unit: str = "pu", angle_unit: str = "deg",
                correlated: bool = True, repeated: str = "refuse", period=None,
                align: str = "round", origin=None) -> MeterSeries:
    r"""Read a meter file with a ``time`` on every row (one snapshot per time stamp) into
    the layout, values and sigmas of :meth:`Estimator.series`.

    Every row is read and validated as :func:`read_measurements` reads it (the same
    arguments, schema and units).  A meter is a kind at a place (bus, or branch and side)
    from a source; its ``k``-th reading at one time stamp is the ``k``-th meter of that
    quantity (two meters of one quantity read together).  A meter without a reading at a
    time stamp has NaN there: :meth:`Estimator.series` estimates that snapshot without it
    (and marks it unobservable where it is critical).  A pseudo-measurement (``source``
    ``pseudo``, e.g. a zero injection) is not a reading: it holds from its row's time until
    its next row (and before its first), so a file may give it once, and a time stamp of
    pseudo rows alone is no snapshot.  Usage::

        s = po.read_series("meters.csv", net)
        out = po.Estimator(net, s.layout).series(s.values, s.sigma)

    A snapshot is one exact time stamp, unless ``period`` aligns the readings to the grid
    ``origin + k period`` first: each to the nearest instant (``align="round"``: a scan
    whose readings arrive a few milliseconds around it), to the first at or after it
    (``"ceil"``: the next PMU frame, which may age it by ``taken``) or to the last at or
    before it (``"floor"``).  Two readings of one meter from different time stamps that land
    on one instant are refused, naming both (a meter read twice in a period is no second
    meter; rounding the column by hand had made it one); readings at one exact time stamp
    stay as they are (two of one quantity are two meters).  ``MeterSeries.taken`` keeps
    every reading's own time stamp.

    A polar phasor's Cartesian pair keeps its earliest reading's ``rho`` in the layout (a
    series keeps a layout's correlations, :meth:`Estimator.series`: 1.5e-6 p.u., 9e-4 of
    the estimate's standard deviation, on case30 with loads 8 % apart,
    ``tests/test_read_series.py``); each
    reading's sigmas are its own.  With ``correlated=False`` every snapshot is the
    estimate of its own rows.

    Parameters
    ----------
    source, net, unit, angle_unit, correlated, repeated
        As :func:`read_measurements`.
    period : float, timedelta or str, optional
        Align the readings to a grid of this spacing (seconds, a timedelta, ``"2s"``).
    align : {"round", "ceil", "floor"}
        Where a reading goes on the grid (with ``period``).
    origin : float or date-time, optional
        An instant of the grid (seconds as the file's, or a date-time for a file of
        date-times); default 0, the Unix epoch.

    Returns
    -------
    MeterSeries

    Raises
    ------
    MeasurementError
        For what :func:`read_measurements` refuses, a row without a finite ``time``, a
        correlated pair whose two rows have different time stamps, one whose rows pair
        differently at another time stamp, a meter read twice at one instant of the grid
        (named), or a bad ``period`` / ``align`` / ``origin``.
    """
    if period is not None:   # the arguments before the file's rows
        period = _period_seconds(period)
        if not (isinstance(align, str) and align in _ALIGN):
            raise MeasurementError(f"`align` must be one of {', '.join(_ALIGN)}; got "
                                   f"{align!r:.60}")
    elif align != "round" or origin is not None:
        raise MeasurementError("`align` and `origin` place readings on the grid of "
                               "`period`; give `period` too")
    ms, dated = _read(source, net, unit, angle_unit, correlated, repeated, series=True)
    taken = ms.t   # finite on every row (_read refused a row without one, naming it)
    t = taken if period is None else \
        _aligned(taken, period, _origin_seconds(origin, dated), align)
    _, snap = np.unique(t, return_inverse=True)   # each row's time stamp, pseudo rows too
    # the meter of each reading: its quantity and its occurrence within its time stamp
    quantity = list(zip(ms.kind.tolist(), ms.bus.tolist(), ms.branch.tolist(),
                        ms.side.tolist(), ms.source.tolist()))
    seen: Counter = Counter()
    meter_of: dict[tuple, int] = {}
    first: list[int] = []
    which = np.empty(len(ms), dtype=np.int64)
    order = np.argsort(t, kind="stable").tolist()   # by time, then the file's order
    stamp_of: dict[tuple, int] = {}   # (quantity, instant) -> its first reading
    for i in order:
        q, k = quantity[i], int(snap[i])
        f = stamp_of.setdefault((q, k), i)
        if taken[f] != taken[i]:   # only with `period`: else one instant is one stamp
            def at(v):
                return _stamp_text(v, dated)
            raise MeasurementError(
                f"{ms.describe(i, net)} is read at {at(taken[f])} and at {at(taken[i])}, "
                f"which `period` {time_text(period)} s aligns to one instant, {at(t[i])}: "
                f"two readings of one meter in one snapshot (a shorter period, or leave one "
                f"out)")
        n = seen[(q, k)]
        seen[(q, k)] += 1
        j = meter_of.setdefault((q, n), len(first))
        if j == len(first):
            first.append(i)
        which[i] = j
    first = np.asarray(first, dtype=np.int64)
    # a pair's rows must be one pair of meters at every time stamp
    pair_of = np.full(first.size, -2, dtype=np.int64)   # -2: not seen yet
    for i in order:
        p = int(ms.partner[i])
        if p >= 0 and snap[p] != snap[i]:   # a `partner` counted in another time's block?
            raise MeasurementError(
                f"{ms.describe(i, net)} at time {time_text(t[i])} s is in a correlated "
                f"pair with {ms.describe(p, net)} at time {time_text(t[p])} s: a pair's two "
                f"rows are readings of one time stamp (`partner` names a row of the whole "
                f"file, by its position or index label, not of the time stamp's own rows)")
        want = -1 if p < 0 else int(which[p])
        j = int(which[i])
        if pair_of[j] == -2:
            pair_of[j] = want
        elif pair_of[j] != want:
            raise MeasurementError(
                f"{ms.describe(i, net)} at time {time_text(t[i])} s is "
                + ("in a correlated pair" if want >= 0 else "not in a correlated pair")
                + " unlike its reading at an earlier time stamp: a meter's pairing must "
                  "be the same at every time stamp (a phasor given in polar form at one "
                  "time and as Cartesian rows at another?)")
    layout = ms.subset(first)
    # the layout's pairs: the first reading's partner, renumbered to the layout's rows
    partner = np.where(pair_of >= 0, pair_of, -1)
    rho = np.where(pair_of >= 0, ms.rho[first], 0.0)
    layout = layout.replace(partner=partner, rho=rho)
    # a pseudo-measurement (a zero injection) is no reading: a time stamp of pseudo rows
    # alone is no snapshot (it was one with every reading missing, status -5)
    read = ms.source != "pseudo"
    times = np.unique(t[read]) if read.any() else np.unique(t)
    T, m = times.size, first.size
    values = np.full((T, m), np.nan)
    sigma = np.broadcast_to(layout.sigma, (T, m)).copy()
    at = np.searchsorted(times, t[read])
    values[at, which[read]] = ms.value[read]
    sigma[at, which[read]] = ms.sigma[read]
    when = np.full((T, m), np.nan)
    when[at, which[read]] = taken[read]
    # a pseudo-measurement holds from its row's time on (and before its first row), so a
    # file may give it once
    for j in np.flatnonzero(layout.source == "pseudo"):
        rows = np.flatnonzero(which == j)
        rows = rows[np.argsort(t[rows], kind="stable")]
        last = rows[np.maximum(np.searchsorted(t[rows], times, side="right") - 1, 0)]
        values[:, j], sigma[:, j] = ms.value[last], ms.sigma[last]
    # held, not read: it holds at every snapshot's own time (Tracker.step must not age a
    # zero injection, nor refuse one whose row comes after a frame it holds at)
    when[:, layout.source == "pseudo"] = times[:, None]
    return MeterSeries(layout=layout, values=values, sigma=sigma, times=times, dated=dated,
                       taken=when)


# ---------------------------------------------------------------------- wide tables
#: columns of :func:`read_wide`'s meter table beyond the schema's
WIDE_NAME_COLUMNS = ("name", "angle_name")


def _wide_meters(frame, fname):
    """The meter table of :func:`read_wide`: its ``name`` (and ``angle_name``) columns
    apart, the rest as read_measurements' schema without ``value``, ``angle``, ``time``."""
    cols = [c.strip() if isinstance(c, str) else c for c in frame.columns]
    frame = frame.copy(deep=False)
    frame.columns = cols
    where = _where(fname)
    if "name" not in cols:
        raise MeasurementError(f"{where} has no column `name` (required: the column of the "
                               f"readings table that holds each meter's readings)")
    held = [c for c in ("value", "angle", "time") if c in cols]
    if held:
        raise MeasurementError(f"{where} has column(s) {held}: the readings go in the "
                               f"readings table, one column per meter (`name`)")
    names = []
    kinds = frame["kind"].tolist() if "kind" in cols else [None] * len(frame)
    angle_names = frame["angle_name"].tolist() if "angle_name" in cols else [None] * len(frame)
    for i, (n, a, k) in enumerate(zip(frame["name"].tolist(), angle_names, kinds)):
        row = _Row({"name": _wide_label(n), "angle_name": _wide_label(a)}, i, fname, None)
        names.append(row.text("name"))
        phasor = isinstance(k, str) and k.strip() in ("v_phasor", "i_phasor")
        if phasor:
            names.append(row.text("angle_name"))
        elif row.has("angle_name"):
            row.fail("`angle_name` belongs to v_phasor/i_phasor rows only")
        if "time" in names[-2 if phasor else -1:]:
            row.fail("a meter's column cannot be `time`, the readings table's time stamps")
    dup = [n for n, c in Counter(names).items() if c > 1]
    if dup:
        raise MeasurementError(f"{where}: the reading column {dup[0]!r} is named twice (each "
                               f"meter reads its own column)")
    return frame.drop(columns=[c for c in WIDE_NAME_COLUMNS if c in cols]), frame


def _wide_label(v):
    """A meter's column name as text: an integer (a numeric tag, 101, which a CSV file's
    `name` column gives as a number and its readings' header as text) as its digits."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
        return str(int(v))
    return v.strip() if isinstance(v, str) else v


def _wide_column(rframe, col, rname, rline0) -> np.ndarray:
    """Column ``col`` of the readings table as floats, NaN where blank; a cell that is not
    a number (a historian's 'Bad Input' text; True or False, a date-time, as the row
    check of read_measurements refuses them) or not finite is refused, naming it."""
    raw = rframe[col].astype(object)   # the cells themselves (a bool column's True: no 1.0)
    blank = raw.isna().to_numpy() | raw.map(lambda v: isinstance(v, str) and not v.strip()) \
        .to_numpy(dtype=bool)
    text = raw.map(lambda v: isinstance(v, str)).to_numpy(dtype=bool)
    number = raw.map(lambda v: isinstance(v, (int, float, np.integer, np.floating)) and
                     not isinstance(v, (bool, np.bool_))).to_numpy(dtype=bool)
    num = np.full(len(raw), np.nan)
    num[text | number] = pd.to_numeric(raw[text | number], errors="coerce") \
        .to_numpy(dtype=float, na_value=np.nan)
    bad = np.flatnonzero((np.isnan(num) & ~blank) | np.isinf(num))
    if bad.size:
        k = int(bad[0])
        _Row({}, k, rname, rline0).fail(
            f"column {col!r} holds {raw.iloc[k]!r}, not a reading: give a number, or leave "
            f"the cell blank (a missing reading)")
    return num


def _wide_columns(rframe, cols, rname, rline0) -> np.ndarray:
    """Columns ``cols`` of the readings table as a float array (rows x cols): numeric
    columns at once, the others (text cells) each through :func:`_wide_column`."""
    if not cols:
        return np.empty((len(rframe), 0))
    block = rframe[cols]
    numeric = np.array([pd.api.types.is_numeric_dtype(t) and not pd.api.types.is_bool_dtype(t)
                        for t in block.dtypes])
    out = np.empty((len(rframe), len(cols)))
    if numeric.any():
        out[:, numeric] = block.loc[:, numeric].to_numpy(dtype=float, na_value=np.nan)
        inf = np.argwhere(np.isinf(out))
        if inf.size:
            k, j = inf[0]
            _Row({}, int(k), rname, rline0).fail(
                f"column {cols[j]!r} holds {out[k, j]}, not a reading: give a finite "
                f"number, or leave the cell blank (a missing reading)")
    for j in np.flatnonzero(~numeric):
        out[:, j] = _wide_column(rframe, cols[j], rname, rline0)
    return out


def read_wide(meters, readings, net: Network, *, unit: str = "pu", angle_unit: str = "deg",
              correlated: bool = True) -> MeterSeries:
    r"""Read a historian's export: a table of meters, and a table of their readings with one
    row per time stamp and one column per meter, into the :class:`MeterSeries` that
    :meth:`Estimator.series` takes.

    ``meters`` has :func:`read_measurements`' schema (the place, ``unit``, ``sigma``,
    ``sigma_angle``, ``source``, ``partner`` / ``rho``) without ``value``, ``angle`` and
    ``time``, plus ``name``: the column of ``readings`` with the meter's readings (a
    phasor's magnitudes; its angles in the column ``angle_name``).  ``readings`` has
    ``time`` (seconds or ISO 8601 date-times, as :func:`read_series` reads them, each once)
    and those columns; a blank or NaN cell is a missing reading (a phasor's magnitude and
    angle are both given or both missing), a text cell is refused, naming it.  A
    pseudo-measurement (``source`` ``pseudo``) holds as in :func:`read_series`: from each
    cell given until the next (and before the first), so its column may give it once; a
    row without a reading (blank but for pseudo cells) is no time stamp.  A ``name`` may
    be an integer (a numeric tag: the readings' header ``101``).  Usage::

        s = po.read_wide("meters.csv", "history.csv", net)
        out = po.Estimator(net, s.layout).series(s.values, s.sigma)

    Each meter's first reading is read as a row of :func:`read_measurements` (the checks
    of the place, the unit and the value), and every reading is converted as that row is
    (MW over the base MVA, ``|V|`` in kV squared over the base kV squared with the sigma
    ``2 |v| sigma``, a polar phasor's Cartesian pair with the covariance of
    :func:`read_measurements`, its ``rho`` the first reading's in the layout) and checked
    for its scale (:data:`VM_MAX`, :data:`VM_MIN_KV`, :data:`POWER_MAX`, a magnitude > 0,
    an angle within one turn), column by column: no Python loop over the readings.  The
    layout has the meters in the table's order (a phasor as its two rows).

    Returns
    -------
    MeterSeries

    Raises
    ------
    MeasurementError
        A meter or a reading :func:`read_measurements` would refuse, a column of
        ``readings`` that is no meter's (or a meter's that is missing), a time stamp given
        twice or blank, a meter without a reading, named.
    """
    if not isinstance(net, Network):
        raise MeasurementError(f"`net` must be a Network (see load_case); got "
                               f"{type(net).__name__}")
    mframe, mname, mline0 = _load(meters)
    rframe, rname, rline0 = _load(readings)
    schema, named = _wide_meters(mframe, mname)
    rwhere = _where(rname)
    rcols = [_wide_label(c) for c in rframe.columns]
    rframe = rframe.copy(deep=False)
    rframe.columns = rcols
    twice = [c for c, k in Counter(rcols).items() if k > 1]
    if twice:
        raise MeasurementError(f"column {twice[0]!r} appears more than once in {rwhere}; "
                               f"give each column once")
    if "time" not in rcols:
        raise MeasurementError(f"{rwhere} has no column `time` (required)")
    if len(rframe) == 0:
        raise MeasurementError(f"{rwhere} holds no time stamp")
    kinds = [k.strip() if isinstance(k, str) else k for k in
             (schema["kind"].tolist() if "kind" in schema.columns else [None] * len(schema))]
    phasor = np.array([k in ("v_phasor", "i_phasor") for k in kinds])
    mag_col = [_wide_label(n) for n in named["name"].tolist()]
    ang_col = [_wide_label(a) if ph else None for a, ph in zip(
        named["angle_name"].tolist() if "angle_name" in named.columns else [None] * len(named),
        phasor)]
    wanted = set(mag_col) | {a for a in ang_col if a is not None}
    extra = [c for c in rcols if c != "time" and c not in wanted]
    if rname is not None:  # pandas renames a repeated CSV header `x` to `x.1`, `x.2`, ...
        twice = [c.rpartition(".")[0] for c in extra if isinstance(c, str) and
                 c.rpartition(".")[2].isdigit() and c.rpartition(".")[0] in rcols]
        if twice:
            raise MeasurementError(f"column {twice[0]!r} appears more than once in {rwhere}; "
                                   f"give each column once")
    if extra:
        raise MeasurementError(f"{rwhere} has column(s) {extra[:5]} that no meter of "
                               f"{_where(mname)} names (`name`, `angle_name`): drop them")
    lacking = [c for c in mag_col + [a for a in ang_col if a] if c not in rcols]
    if lacking:
        raise MeasurementError(f"{rwhere} has no column {lacking[0]!r} (a meter's readings)")
    # the time stamps: each row's, once
    clock: list = []
    times = np.array([_time(_Row({"time": v}, k, rname, rline0), clock)
                      for k, v in enumerate(rframe["time"].tolist())])
    dated = bool(clock and clock[0][1])
    blank = np.flatnonzero(~np.isfinite(times))
    if blank.size:
        _Row({}, int(blank[0]), rname, rline0).fail("`time` is empty; every row is a time stamp")
    order = np.argsort(times, kind="stable")
    same = np.flatnonzero(np.diff(times[order]) == 0)
    if same.size:
        a, b = int(order[same[0]]), int(order[same[0] + 1])
        _Row({}, b, rname, rline0).fail(
            f"`time` {_stamp_text(times[b], dated)} is row {a}'s too: one row per time stamp")
    # every meter's readings, in time order; a phasor's two columns together
    raw = _wide_columns(rframe, mag_col, rname, rline0)[order]
    ang = dict(zip(np.flatnonzero(phasor), _wide_columns(
        rframe, [ang_col[j] for j in np.flatnonzero(phasor)], rname, rline0)[order].T))
    T, n = raw.shape
    for j, a in ang.items():
        half = np.flatnonzero(np.isnan(a) != np.isnan(raw[:, j]))
        if half.size:
            k = int(order[half[0]])
            _Row({}, k, rname, rline0).fail(
                f"the phasor of columns {mag_col[j]!r} / {ang_col[j]!r} has only "
                f"{'its angle' if np.isnan(raw[half[0], j]) else 'its magnitude'}: give "
                f"both, or leave both blank")
    present = ~np.isnan(raw)
    none = np.flatnonzero(~present.any(axis=0))
    if none.size:
        raise MeasurementError(f"the meter of column {mag_col[int(none[0])]!r} has no reading "
                               f"in {rwhere}")
    first = np.argmax(present, axis=0)   # each meter's first reading
    cols = np.arange(n)
    long = schema.copy(deep=False)
    long["value"] = raw[first, cols]
    if phasor.any():
        long["angle"] = [ang[j][first[j]] if phasor[j] else np.nan for j in range(n)]
    conv: dict = {}
    try:
        layout, _ = _read((long, mname, mline0), net, unit, angle_unit, correlated, "keep",
                          conv=conv)
    except MeasurementError as exc:   # a value is a reading: say which
        m = re.match(r"row (\d+)\b", str(exc))
        if m is None or int(m.group(1)) >= n:
            raise
        j = int(m.group(1))
        at = _Row({}, int(order[first[j]]), rname, rline0).where
        raise MeasurementError(f"{exc} (the meter's first reading: {at}"
                               f"{'' if rname is not None else ' of the DataFrame'}, column "
                               f"{mag_col[j]!r})") from None
    values = np.full((T, len(layout)), np.nan)
    sigma = np.broadcast_to(layout.sigma, (T, len(layout))).copy()
    base, size = float(net.base_mva), _case_mva(net)
    scale = np.array([conv[j][0] for j in range(n)])
    mag_unit = np.array([conv[j][1] for j in range(n)])
    deg = np.array([conv[j][2] == "deg" for j in range(n)])
    r = np.array([conv[j][3] for j in range(n)])
    kinds = np.array(kinds)
    v = raw / scale                                   # per unit, NaN where missing
    s = schema["sigma"].to_numpy(dtype=float) / scale

    def fail(bad, msg):   # the first bad reading (time order), named by its row and column
        k, j = np.argwhere(bad)[0]
        _Row({}, int(order[k]), rname, rline0).fail(f"column {mag_col[j]!r}: {msg}")

    def of(*names):
        return np.isin(kinds, names)[None, :]

    size_v = np.where(of("vm2"), np.sqrt(np.abs(v)), np.abs(v))
    with np.errstate(invalid="ignore"):
        checks = (
            (of("vm", "vm2", "v_phasor", "v_re", "v_im") & (size_v > VM_MAX),
             f"a voltage above {VM_MAX:g} p.u.: is the unit right?"),
            (of("vm", "v_phasor") & (mag_unit == "kV")[None, :] & (size_v < VM_MIN_KV),
             f"a reading in kV below {VM_MIN_KV:g} of the bus's base kV: a per-unit value "
             f"(unit = 'pu')?"),
            (of("p_inj", "q_inj", "p_flow", "q_flow") & (size > 0)
             & (np.abs(v) * base > POWER_MAX * size),
             f"a power above {POWER_MAX:g} times the case's whole load and generation "
             f"({size:.6g} MVA): is the unit right (kW given as MW, MW labelled pu)?"),
            (of("vm2", "im2") & (v < 0), "a magnitude must be >= 0"),
            (of("vm", "im", "v_phasor", "i_phasor") & (v <= 0), "a magnitude must be positive"),
        )
    for bad, msg in checks:
        if bad.any():
            fail(bad, msg)
    lin = ~np.isin(kinds, ("vm", "im", "v_phasor", "i_phasor"))
    values[:, r[lin]], sigma[:, r[lin]] = v[:, lin], np.broadcast_to(s[lin], (T, lin.sum()))
    sq = np.isin(kinds, ("vm", "im"))
    values[:, r[sq]], sigma[:, r[sq]] = v[:, sq] ** 2, 2.0 * v[:, sq] * s[sq]
    ph = np.flatnonzero(phasor)
    if ph.size:
        a = np.stack([ang[j] for j in ph], axis=1)
        turn = np.where(deg[ph], 360.0, 2.0 * math.pi)
        over = np.zeros((T, n), dtype=bool)
        with np.errstate(invalid="ignore"):
            over[:, ph] = np.abs(a) > turn
        if over.any():
            fail(over, "an angle of more than one turn: is the unit right?")
        sa = schema["sigma_angle"].to_numpy(dtype=float)[ph]
        a = np.where(deg[ph], np.deg2rad(a), a)
        sa = np.where(deg[ph], np.deg2rad(sa), sa)
        vp, sp = v[:, ph], s[ph]
        p, q = _polar_pq(vp, sp, sa)
        ca, sn = np.cos(a), np.sin(a)
        c11, c22 = ca * ca * p + sn * sn * q, sn * sn * p + ca * ca * q
        if correlated:   # read_measurements' refusal of a singular pair, at every reading
            single = np.zeros((T, n), dtype=bool)
            with np.errstate(invalid="ignore"):
                single[:, ph] = ~np.isnan(vp) & ~(p * q > 1e-12 * c11 * c22)
            if single.any():
                fail(single, "`sigma_angle` is so small that the angle's error across the "
                             "phasor vanishes beside `sigma` squared: the Cartesian pair's "
                             "covariance is singular; give it as Cartesian rows with their "
                             "own sigmas")
        values[:, r[ph]], values[:, r[ph] + 1] = vp * ca, vp * sn
        sigma[:, r[ph]], sigma[:, r[ph] + 1] = np.sqrt(c11), np.sqrt(c22)
    # a pseudo-measurement (a zero injection) is no reading: as read_series holds it, each
    # holds from its row's time until its next (and before its first), and a time stamp
    # without a reading (its cells blank, or pseudo cells alone) is no snapshot
    pseudo = layout.source == "pseudo"
    times = times[order]
    read = ~np.isnan(values[:, ~pseudo]).all(axis=1) if (~pseudo).any() else \
        np.ones(T, dtype=bool)
    if pseudo.any():
        held = np.where(np.isnan(values[:, pseudo]), -1, np.arange(T)[:, None])
        held = np.maximum.accumulate(held, axis=0)
        held = np.where(held < 0, np.argmax(held >= 0, axis=0)[None, :], held)
        cols = np.flatnonzero(pseudo)[None, :]
        values[:, pseudo], sigma[:, pseudo] = values[held, cols], sigma[held, cols]
    missing = np.isnan(values)
    sigma[missing] = np.broadcast_to(layout.sigma, (T, len(layout)))[missing]
    taken = np.where(np.isnan(values), np.nan, times[:, None])
    values, sigma, times, taken = values[read], sigma[read], times[read], taken[read]
    return MeterSeries(layout=layout, values=values, sigma=sigma, times=times, dated=dated,
                       taken=taken)
