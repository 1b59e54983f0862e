"""A picture of the network and an estimate: :func:`plot_network`; a series of estimates
over time: :func:`plot_series`.

Buses are drawn at the case's coordinates when it has them (``net.ppc["bus_geo"]``, one
``(x, y)`` row per bus-table row, as :func:`pmuse_opt.load_case` takes them from a case
dict's ``bus_geo``), else at a force-directed layout computed once per network
(:attr:`Network.layout`).  Branches are grey lines; buses are coloured by the chosen
quantity with a colour bar; meters are marked (a PMU by a ring around its bus, a SCADA
bus meter by a small square, a flow meter by a tick on the branch near its metered
end); meters whose normalised residual exceeds the threshold and unobservable buses are
highlighted and named in the legend.  Labels are placed greedily, most important first
(flagged, then unobservable, then the most extreme values), and a label that would
overlap one already placed is left out, so a large case does not become a hairball of
text.
"""

from __future__ import annotations

from datetime import datetime

import numpy as np

from .errors import PmuseError
from .measurements import BRANCH_KINDS, PHASOR_KINDS, float_or_inf
from .network import Network

__all__ = ["plot_network", "plot_series", "QUANTITIES", "SERIES_LINES_MAX"]

QUANTITIES = ("vm", "va", "residual", "observability")
_MAX_LABELS = 12


class PlotError(PmuseError):
    """An argument of :func:`plot_network` is invalid."""


def _positions(net: Network) -> np.ndarray:
    geo = net.ppc.get("bus_geo") if hasattr(net.ppc, "get") else None
    if geo is not None:
        xy = np.asarray(geo, dtype=float)
        if not np.all(np.isfinite(xy)):
            return net.layout
        if xy.shape == (np.shape(net.ppc["bus"])[0], 2):
            # one row per bus-table row: the state leaves the isolated (type 4) ones out
            return xy[net.bus_rows]
        if xy.shape == (net.n_bus, 2):  # one per bus of the state (set by hand)
            return xy
    return net.layout


def plot_network(net, result=None, *, quantity: str | None = None, ax=None, measurements=None,
                 threshold: float | None = None, labels: bool = True):
    """Draw ``net`` with its buses coloured by ``quantity``.

    In-service branches are grey lines; parallel circuits bow apart, each with its own
    flow meters (a tick near the metered end).

    Parameters
    ----------
    net : Network
    result : EstimationResult, optional
        An estimate of ``net`` (its voltages, meters and normalised residuals; an
        estimate of another network, other bus ids or branches or another bus order, is
        refused, and so is another object, such as a ``PowerFlowResult``); without it
        only the topology (and, with ``measurements``, the meters and observability) is
        drawn.
    quantity : "vm", "va", "residual" or "observability", optional
        ``vm``: |V| (p.u.); ``va``: the angle (degrees); ``residual``: per bus, the largest
        normalised residual of the meters at the bus or on its branches (a WLS estimate
        only: the robust criteria define none; a bus whose meters all have none, e.g.
        critical meters, is grey); ``observability``: observable (1) or not (0), by
        :func:`pmuse_opt.check_observability`.  Default ``vm`` with a ``result``,
        ``observability`` with ``measurements`` only, else the topology alone (buses
        uncoloured, no colour bar).
    ax : matplotlib Axes, optional
        Drawn into (its figure gets the colour bar and is returned); by default a new
        figure.
    measurements : MeasurementSet, optional
        The meters to mark when ``result`` carries none (with a ``result`` that carries
        its meters, those meters: others are refused).
    threshold : float, optional
        A meter whose normalised residual exceeds it is flagged; default the limit of
        :func:`pmuse_opt.identify_bad_data`'s first round,
        ``max(3, Phi^{-1}(1 - 0.01 / (2 m')))`` with ``m'`` defined residuals (a clean set
        then flags a meter with probability at most 0.01).
    labels : bool
        Name the flagged and unobservable buses and the extreme values.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    from matplotlib.axes import Axes

    from .measurements import MeasurementSet

    if not isinstance(net, Network):
        raise PlotError(f"`net` must be a Network; got {type(net).__name__}")
    if quantity is not None and (not isinstance(quantity, str) or quantity not in QUANTITIES):
        raise PlotError(f"`quantity` must be one of {', '.join(QUANTITIES)} or None; got "
                        f"{quantity!r}")
    if ax is not None and not isinstance(ax, Axes):
        raise PlotError(f"`ax` must be a matplotlib Axes or None; got {type(ax).__name__}")
    if not isinstance(labels, (bool, np.bool_)):
        raise PlotError(f"`labels` must be True or False; got {labels!r}")
    if measurements is not None and not isinstance(measurements, MeasurementSet):
        raise PlotError(f"`measurements` must be a MeasurementSet or None; got "
                        f"{type(measurements).__name__}")
    if result is not None:
        from .estimator import EstimationResult

        if not isinstance(result, EstimationResult):
            # a PowerFlowResult has voltages but no meters, residuals or reference: with
            # `measurements` it raised AttributeError ('no attribute measurements')
            raise PlotError(f"`result` must be an EstimationResult (pmuse_opt.estimate's) "
                            f"of {net.name}; got {type(result).__name__}")
        V = getattr(result, "V", None)
        if V is None or np.shape(V) != (net.n_bus,):
            raise PlotError(f"`result` must be an estimate of {net.name} (voltages of "
                            f"{net.n_bus} buses)")
        ids, other = getattr(result, "bus_ids", None), getattr(result, "net", None)
        if (ids is not None and not np.array_equal(ids, net.bus_ids)) or (
                isinstance(other, Network) and other is not net
                and not np.array_equal(other.branch[:, :2], net.branch[:, :2])):
            # its voltages (bus_ids order) would colour other buses, its meters other branches
            raise PlotError(f"`result` is an estimate of another network than {net.name} "
                            f"(other buses or branches, or in another order): draw it on "
                            f"its own, `result.net`")
        # a partial estimate (estimate(partial=True)) has no voltage at its undetermined
        # buses: drawn grey and marked unobservable
        lost = np.isin(net.bus_ids, getattr(result, "info", {}).get("unobserved", []))
        bad = np.flatnonzero(~np.isfinite(np.asarray(V, dtype=complex)) & ~lost)
        if bad.size:
            raise PlotError(f"`result` has non-finite voltages at {bad.size} bus(es), first "
                            f"bus {int(net.bus_ids[bad[0]])}: nothing to draw (did the "
                            f"estimate fail? success = {getattr(result, 'success', None)})")
        own = getattr(result, "measurement_set", None)
        if measurements is None:
            measurements = own
        elif own is not None and own is not measurements:
            k = own.label_view().first_difference(measurements)
            if k is not None:  # the result's residuals would be drawn at these meters
                why = (f"{len(measurements)} meters, the result's {len(own)}"
                       if len(own) != len(measurements) else
                       f"row {k} is {measurements.describe(k)}, the result's "
                       f"{own.describe(k)}")
                raise PlotError(f"`measurements` are not the meters of `result` ({why}): "
                                f"leave `measurements` out, the result carries its own")
    if quantity is None:
        quantity = "vm" if result is not None else (
            "observability" if measurements is not None else None)
    if quantity == "residual" and result is not None \
            and getattr(result, "info", {}).get("criterion", "wls") != "wls":
        raise PlotError(f"`quantity` = 'residual' needs a WLS estimate: normalised residuals "
                        f"are not defined for criterion {result.info['criterion']!r}")
    if quantity in ("vm", "va", "residual") and result is None:
        raise PlotError(f"`quantity` = {quantity!r} needs a `result`")
    if quantity in ("residual", "observability") and measurements is None:
        raise PlotError(f"`quantity` = {quantity!r} needs the meters (`result` of estimate, "
                        f"or `measurements`)")
    if threshold is not None and not (isinstance(threshold, (int, float, np.integer,
                                                             np.floating))
                                      and not isinstance(threshold, (bool, np.bool_))
                                      and 0 < float_or_inf(threshold)):  # NaN fails
        raise PlotError(f"`threshold` must be a positive number or None; got "
                        f"{threshold!r:.60}")
    if threshold is not None:  # an int beyond float64 (10**400) flags nothing, as inf
        threshold = float_or_inf(threshold)
    if ax is None:
        size = 7.0 if net.n_bus <= 300 else 10.0
        fig, ax = plt.subplots(figsize=(size * 1.25, size), layout="constrained")
    else:
        fig = ax.figure
    xy = _positions(net)
    span = float(np.ptp(xy, axis=0).max()) or 1.0
    on = np.flatnonzero(net.branch_in_service & (net.branch_from >= 0) & (net.branch_to >= 0))
    bow = _bows(net, xy, on, span)
    mid = 0.5 * (xy[net.branch_from] + xy[net.branch_to]) + bow
    # parallel circuits bow apart (through their own midpoints), each one's meters on it
    segs = [np.stack([xy[net.branch_from[k]], mid[k], xy[net.branch_to[k]]]) for k in on]
    lw = 0.8 if net.n_bus <= 300 else 0.25
    ax.add_collection(LineCollection(segs, colors="0.65", linewidths=lw, zorder=1))
    big = net.n_bus > 300
    s_bus = 40.0 if not big else 6.0

    # --- the quantity
    unobservable = np.zeros(net.n_bus, dtype=bool)
    if measurements is not None and (quantity == "observability" or result is not None):
        from .observability import check_observability

        rep = check_observability(net, measurements)
        unobservable = np.isin(net.bus_ids, rep.unobservable_buses)
    if result is not None:
        unobservable |= lost
    flagged_rows = np.zeros(0, dtype=np.int64)
    rn = None
    if result is not None and measurements is not None:
        table = result.measurements
        rn = table["normalized_residual"].to_numpy(dtype=float)
        if threshold is None:
            from scipy.stats import norm

            defined = int(np.isfinite(rn).sum())
            threshold = max(3.0, float(norm.isf(0.01 / (2 * max(defined, 1)))))
        with np.errstate(invalid="ignore"):
            flagged_rows = np.flatnonzero(rn > threshold)
    if quantity == "vm":
        c, cmap, clabel = np.abs(result.V), "viridis", "|V| (p.u.)"
    elif quantity == "va":
        # not a cyclic map: the colour bar spans min..max, whose ends it would draw alike
        c, cmap, clabel = np.rad2deg(np.angle(result.V)), "plasma", "angle (deg)"
    elif quantity == "residual":
        c = _bus_max(net, measurements, rn)
        cmap, clabel = "magma_r", "largest normalised residual at the bus"
    elif quantity == "observability":
        c, cmap, clabel = (~unobservable).astype(float), "RdYlGn", "observable"
    else:
        c, cmap, clabel = None, None, "topology"
    if c is None:
        ax.scatter(xy[:, 0], xy[:, 1], c="tab:blue", s=s_bus, zorder=3,
                   edgecolors="k" if not big else "none", linewidths=0.3)
    else:
        import matplotlib

        cm = matplotlib.colormaps[cmap].with_extremes(bad="0.8")
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=c, cmap=cm, s=s_bus,
                        zorder=3, edgecolors="k" if not big else "none", linewidths=0.3,
                        plotnonfinite=True)
        cb = fig.colorbar(sc, ax=ax, shrink=0.8)
        cb.set_label(clabel)
        if quantity == "observability":
            cb.set_ticks([0, 1])
            cb.set_ticklabels(["no", "yes"])

    # --- meters
    handles = [Line2D([], [], color="0.65", lw=1, label="branch")]
    if measurements is not None:
        pos = net.bus_index
        kind = measurements.kind
        is_branch = np.isin(kind, BRANCH_KINDS)
        pmu_bus = {pos[int(b)] for b, k in zip(measurements.bus, kind) if k in PHASOR_KINDS
                   and not np.isin(k, BRANCH_KINDS)}
        # a PMU bus keeps its SCADA square when it has SCADA meters too
        scada_bus = {pos[int(b)] for b, k, br in zip(measurements.bus, kind, is_branch)
                     if not br and k not in PHASOR_KINDS}
        if pmu_bus:
            p = np.array(sorted(pmu_bus))
            ax.scatter(xy[p, 0], xy[p, 1], s=s_bus * 3.2, facecolors="none",
                       edgecolors="tab:blue", linewidths=1.2, zorder=4)
            handles.append(Line2D([], [], marker="o", ls="", mfc="none", mec="tab:blue",
                                  ms=9, label=f"PMU ({len(pmu_bus)} buses)"))
        if scada_bus and not big:
            p = np.array(sorted(scada_bus))
            ax.scatter(xy[p, 0] + 0.012 * span, xy[p, 1] + 0.012 * span, s=6, c="k",
                       marker="s", zorder=4)
            handles.append(Line2D([], [], marker="s", ls="", color="k", ms=3,
                                  label="SCADA bus meter"))
        rows = np.flatnonzero(is_branch)
        if rows.size:
            br = measurements.branch[rows]
            at_from = measurements.side[rows] == "from"
            a = np.where(at_from, net.branch_from[br], net.branch_to[br])
            ticks = xy[a] + 0.44 * (mid[br] - xy[a])
            if not big:
                ax.scatter(ticks[:, 0], ticks[:, 1], s=8, c="0.25", marker="|", zorder=2)
                handles.append(Line2D([], [], marker="|", ls="", color="0.25", ms=6,
                                      label="flow meter (near its end)"))
    if flagged_rows.size:
        pos_of = _meter_positions(net, measurements, xy, mid)
        f = pos_of[flagged_rows]
        ax.scatter(f[:, 0], f[:, 1], s=s_bus * 4, marker="X", c="red", edgecolors="w",
                   linewidths=0.6, zorder=6)
        handles.append(Line2D([], [], marker="X", ls="", color="red", ms=9,
                              label=f"flagged meter (r_N > {threshold:.3g}): "
                                    f"{flagged_rows.size}"))
    if unobservable.any():
        u = np.flatnonzero(unobservable)
        ax.scatter(xy[u, 0], xy[u, 1], s=s_bus * 3, marker="s", facecolors="none",
                   edgecolors="red", linewidths=1.4, zorder=5)
        handles.append(Line2D([], [], marker="s", ls="", mfc="none", mec="red", ms=9,
                              label=f"unobservable bus: {u.size}"))

    ax.set_title(f"{net.name}: {clabel}" + (f", {len(measurements)} meters"
                                            if measurements is not None else ""))
    # below the axes: inside, it hid the buses of a corner (case30's bus 13)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.01),
              ncol=min(3, len(handles)), fontsize=8, frameon=False)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xticks([])
    ax.set_yticks([])
    # --- labels: most important first, none overlapping (measured after the layout)
    if labels:
        order = []
        if flagged_rows.size:
            order += [int(k) for k in measurements.located_at(net)[flagged_rows]]
        order += [int(k) for k in np.flatnonzero(unobservable)]
        if quantity in ("vm", "va", "residual") and np.isfinite(c).any():
            dev = np.abs(c - np.nanmedian(c))
            order += [int(k) for k in np.argsort(-np.nan_to_num(dev, nan=-1.0))[:_MAX_LABELS]]
        fig.canvas.draw()
        _place_labels(ax, fig, xy, order, net.bus_ids)
    return fig


def _bows(net, xy, on, span) -> np.ndarray:
    """Per branch the offset of its drawn midpoint: 0 for a single circuit; the ``n``
    circuits between two buses at ``(k - (n - 1) / 2) * 0.2 * length`` across the pair's
    line (``k`` their order in the branch table; ``0.01 * span`` for two buses drawn at
    one point), so that none hides another."""
    bow = np.zeros((net.n_branch, 2))
    pairs = {}
    for k in on:
        f, t = int(net.branch_from[k]), int(net.branch_to[k])
        pairs.setdefault((min(f, t), max(f, t)), []).append(int(k))
    for (f, t), ks in pairs.items():
        if len(ks) < 2:
            continue
        d = xy[t] - xy[f]
        length = float(np.hypot(*d))
        normal = np.array([-d[1], d[0]]) / length if length > 0 else np.array([0.0, 1.0])
        step = 0.2 * length if length > 0 else 0.01 * span
        for j, k in enumerate(ks):
            bow[k] = (j - (len(ks) - 1) / 2) * step * normal
    return bow


def _meter_positions(net, ms, xy, mid) -> np.ndarray:
    """Where each meter is drawn: its bus, or on its branch's path near the metered end."""
    is_branch = np.isin(ms.kind, BRANCH_KINDS)
    at = xy[ms.located_at(net)].copy()
    br = ms.branch[is_branch]
    at[is_branch] += 0.44 * (mid[br] - at[is_branch])
    return at


def _bus_max(net, ms, values) -> np.ndarray:
    """Per bus the largest defined value of its meters; NaN where none is defined."""
    out = np.full(net.n_bus, -np.inf)
    ok = np.isfinite(values)
    np.maximum.at(out, ms.located_at(net)[ok], values[ok])
    return np.where(np.isfinite(out), out, np.nan)


#: where a label may go, in order: (dx, dy) points from its bus and the alignment
_LABEL_SPOTS = ((-4, 4, "right", "bottom"), (4, 4, "left", "bottom"),
                (-4, -4, "right", "top"), (4, -4, "left", "top"))


def _place_labels(ax, fig, xy, order, bus_ids):
    """Label the buses of ``order`` (at most :data:`_MAX_LABELS` tried), each at the first
    spot of :data:`_LABEL_SPOTS` whose box covers no marker drawn (buses, PMU rings, SCADA
    squares, flow ticks, crosses) and no label placed; a bus with no free spot goes
    unlabelled."""
    seen, boxes = set(), []
    renderer = fig.canvas.get_renderer()
    marks = [c.get_offset_transform().transform(c.get_offsets())
             for c in ax.collections if len(c.get_offsets())]
    marks = np.vstack(marks) if marks else np.empty((0, 2))
    for k in order:
        if k in seen or len(seen) >= _MAX_LABELS:
            continue
        seen.add(k)
        for dx, dy, ha, va in _LABEL_SPOTS:
            t = ax.annotate(str(int(bus_ids[k])), xy[k], xytext=(dx, dy),
                            textcoords="offset points", ha=ha, va=va, fontsize=7, zorder=7,
                            bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none",
                                      alpha=0.7))
            box = t.get_window_extent(renderer).expanded(1.2, 1.4)  # the text and its pad
            covered = np.any((marks[:, 0] > box.x0) & (marks[:, 0] < box.x1)
                             & (marks[:, 1] > box.y0) & (marks[:, 1] < box.y1))
            if covered or any(box.overlaps(b) for b in boxes):
                t.remove()
                continue
            boxes.append(box)
            break


#: at most this many buses are drawn as lines by :func:`plot_series`; more as a heat map
SERIES_LINES_MAX = 12


def plot_series(series, *, quantity: str = "vm", times=None, buses=None, ax=None,
                alpha: float | None = 1e-3, deviation: bool = False):
    """Draw a time series of estimates (:meth:`Estimator.series`) over time.

    Up to :data:`SERIES_LINES_MAX` buses are lines, one per bus (with a band of +-2
    standard deviations where the series has them, ``Estimator.series(std=True)``); more
    are a heat map (a
    row per bus in the order of ``buses``, default ``bus_ids``; a column per snapshot, a
    colour bar).  A snapshot without an estimate (not converged, ``success`` False, or not
    observable without its missing readings, status -5) is left blank and shaded, and
    counted in the title; one that fits badly (:attr:`SeriesResult.p_value` below
    ``alpha``: a gross error or a unit mistake) is drawn, hatched in red, counted, and
    left out of the heat map's colour range, which it would take over.  A snapshot
    cleaned of gross errors (:func:`pmuse_opt.identify_bad_data_series`, ``removed``) has a
    red triangle above it.  With ``deviation`` each bus is drawn as its difference from its
    own median over the series (a diverging colour map centred at 0): the motion over the
    day, which the buses' own levels (0.94-1.05 p.u.) hide in a heat map.

    Parameters
    ----------
    series : SeriesResult
    quantity : "vm" or "va"
        ``|V|`` (p.u.) or the angle (degrees).
    times : array_like, shape (T,), optional
        The x axis, increasing: seconds, or date-times (``MeterSeries.timestamps``;
        datetimes, datetime64, ISO 8601 texts), labelled in their zone; default the
        snapshot number.
    buses : sequence of int, optional
        Bus ids to draw (default every bus).
    ax : matplotlib Axes, optional
    alpha : float or None
        The fit test's level below which a snapshot is marked as fitting badly (None: no
        marking).
    deviation : bool
        Draw ``value - median over the snapshots with an estimate`` per bus (those that
        fit, where the bus has an estimate in any; an angle about the bus's mean
        direction first, so that angles near +-180 degrees do not wrap).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    PlotError
        For an invalid argument, named.
    """
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    from .estimator import SeriesResult

    if not isinstance(series, SeriesResult):
        raise PlotError(f"`series` must be a SeriesResult (Estimator.series'); got "
                        f"{type(series).__name__}")
    if alpha is not None and (isinstance(alpha, (bool, np.bool_))
                              or not isinstance(alpha, (int, float, np.integer, np.floating))
                              or not 0.0 < float(alpha) < 1.0):
        raise PlotError(f"`alpha` must be a level in (0, 1) or None; got {alpha!r:.60}")
    if not (isinstance(quantity, str) and quantity in ("vm", "va")):
        raise PlotError(f"`quantity` must be 'vm' or 'va'; got {quantity!r}")
    if not isinstance(deviation, (bool, np.bool_)):
        raise PlotError(f"`deviation` must be True or False; got {deviation!r:.60}")
    if ax is not None and not isinstance(ax, Axes):
        raise PlotError(f"`ax` must be a matplotlib Axes or None; got {type(ax).__name__}")
    T = len(series)
    if T == 0:
        raise PlotError("`series` has no snapshot: nothing to draw")
    ids = np.asarray(series.bus_ids)
    if buses is None:
        cols = np.arange(ids.size)
    else:
        try:
            want = np.asarray(buses)
        except Exception:  # noqa: BLE001 - ragged input
            want = np.asarray([None])
        if want.ndim != 1 or want.size == 0 or want.dtype.kind not in "iu":
            raise PlotError(f"`buses` must be a non-empty sequence of bus ids; got "
                            f"{buses!r:.80}")
        pos = {int(b): k for k, b in enumerate(ids)}
        missing = [int(b) for b in want if int(b) not in pos]
        if missing:
            raise PlotError(f"`buses`: {missing[0]} is not a bus of the series "
                            f"({len(missing)} unknown)")
        cols = np.array([pos[int(b)] for b in want])
    x = np.arange(T, dtype=float)
    dated = False
    if times is not None:
        import pandas as pd

        raw = np.asarray(times)
        if raw.shape != (T,):
            raise PlotError(f"`times` must have one entry per snapshot, shape ({T},); got "
                            f"shape {raw.shape}")
        if raw.dtype.kind in "iuf":
            x = raw.astype(float)
            if not np.all(np.isfinite(x)):
                raise PlotError("`times` must be finite seconds or date-times")
        else:
            stamps = _date_times(times, raw)
            if stamps.hasnans:
                raise PlotError("`times` must be finite seconds or date-times (NaT found)")
            from matplotlib.dates import date2num

            dated = True
            # the instants (UTC), labelled in their own zone below: a zone's wall clock
            # runs back at the end of daylight saving time
            x = date2num((stamps.tz_convert("UTC").tz_localize(None) if stamps.tz is not None
                          else stamps).to_numpy())
        if T > 1 and not np.all(np.diff(x) > 0):
            k = int(np.flatnonzero(~(np.diff(x) > 0))[0])
            raise PlotError(f"`times` must increase; entry {k + 1} is not after entry {k} "
                            f"({raw[k + 1]!s:.40} after {raw[k]!s:.40})")
    V = np.asarray(series.V)[:, cols]
    # a snapshot with an estimate; its buses without one (Estimator.series' partial=True:
    # V NaN where the readings do not determine it) are blank cells, gaps in a line
    ok = np.asarray(series.success, dtype=bool) & np.any(np.isfinite(V), axis=1)
    val = np.abs(V) if quantity == "vm" else np.rad2deg(np.angle(V))
    val = np.where(ok[:, None], val, np.nan)
    label = "|V| (p.u.)" if quantity == "vm" else "angle (deg)"
    if deviation:   # each bus about its own median (the snapshots that fit, where any do)
        import warnings

        pv0 = np.asarray(series.p_value)[:T]
        fit = ok & ~(pv0 < alpha) if alpha is not None else ok
        if quantity == "va":   # about each bus's mean direction: near +-180 degrees the
            # angles wrap, and a bus there had deviations of +-358 degrees
            with np.errstate(all="ignore"):
                unit = np.where(np.isfinite(V) & ok[:, None], V / np.abs(V), 0.0)
            turn = unit.sum(axis=0)
            turn = np.where(np.abs(turn) > 0, turn / np.where(np.abs(turn) > 0,
                                                              np.abs(turn), 1.0), 1.0)
            val = np.where(ok[:, None], np.rad2deg(np.angle(V * np.conj(turn))), np.nan)
        with warnings.catch_warnings():   # a bus without any estimate: All-NaN slice
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(np.where(fit[:, None], val, np.nan), axis=0)
            # a bus estimated only in snapshots that fit badly: about those (it was drawn
            # at its level, |V| ~ 1, on the deviations' scale)
            med = np.where(np.isnan(med), np.nanmedian(val, axis=0), med)
        val = val - np.where(np.isnan(med), 0.0, med)[None, :]
        label = ("|V| - its median (p.u.)" if quantity == "vm"
                 else "angle - its median (deg)")
    if ax is None:
        fig, ax = plt.subplots(figsize=(9.0, 4.5), layout="constrained")
    else:
        fig = ax.figure
    if dated:
        # before drawing: setting the axis' date units afterwards recomputes the data
        # limits from lines and patches only, so a heat map (a QuadMesh) was dropped from
        # them (matplotlib 3.11): x -0.05..1.05, y -0.055..0.055, or the shaded bands' span
        ax.xaxis_date(tz=stamps.tz)
    # snapshots that fit badly: an estimate, but of readings that do not fit their sigmas
    pv = np.asarray(series.p_value)[:T]
    poor = ok & (pv < alpha) if alpha is not None else np.zeros(T, dtype=bool)
    # cell edges around each snapshot (half-way to its neighbours; one unit wide alone)
    if T > 1:
        mid = (x[1:] + x[:-1]) / 2.0
        edges = np.concatenate([[2 * x[0] - mid[0]], mid, [2 * x[-1] - mid[-1]]])
    else:
        edges = np.array([x[0] - 0.5, x[0] + 0.5])
    if cols.size <= SERIES_LINES_MAX:
        spread = getattr(series, "vm_std" if quantity == "vm" else "va_std_deg", None)
        for j, c in enumerate(cols):
            line, = ax.plot(x, val[:, j], marker="." if T <= 60 else None,
                            label=f"bus {ids[c]}")
            if spread is not None:   # Estimator.series(std=True): a band of +-2 sigma
                sd = np.asarray(spread)[:T, c]
                ax.fill_between(x, val[:, j] - 2 * sd, val[:, j] + 2 * sd,
                                color=line.get_color(), alpha=0.2, lw=0)
        ax.set_ylabel(label)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small",
                  borderaxespad=0.0)
    else:
        fits = val[~poor] if (~poor).any() else val
        lo, hi = ((float(np.nanmin(fits)), float(np.nanmax(fits)))
                  if np.isfinite(fits).any() else (None, None))
        cmap = "viridis"
        if deviation and lo is not None:   # symmetric about 0
            lo, hi, cmap = -max(abs(lo), abs(hi)), max(abs(lo), abs(hi)), "RdBu_r"
        mesh = ax.pcolormesh(edges, np.arange(cols.size + 1) - 0.5,
                             np.ma.masked_invalid(val.T), cmap=cmap, shading="flat",
                             vmin=lo, vmax=hi)
        fig.colorbar(mesh, ax=ax, label=label)
        if cols.size <= 40:
            ax.set_yticks(np.arange(cols.size), [str(ids[c]) for c in cols],
                          fontsize="small" if cols.size > 20 else None)
            ax.set_ylabel("bus")
        else:
            ax.set_ylabel(f"bus (row in {'bus_ids' if buses is None else '`buses`'} order; "
                          f"{cols.size} buses)")
    bad = np.flatnonzero(~ok)
    for t in bad:  # a shaded band over each snapshot without an estimate
        ax.axvspan(edges[t], edges[t + 1], color="0.6", alpha=0.4, lw=0)
    ax.set_xlabel("time" if dated else ("time (s)" if times is not None else "snapshot"))
    for t in np.flatnonzero(poor):  # hatched red: fits worse than its sigmas say
        ax.axvspan(edges[t], edges[t + 1], facecolor="none", edgecolor="tab:red",
                   hatch="//", lw=0)
    cleaned = (np.flatnonzero([len(r) > 0 for r in series.removed])
               if series.removed is not None else np.zeros(0, dtype=int))
    if cleaned.size:   # a red triangle above each snapshot cleaned of gross errors
        ax.plot(x[cleaned], np.ones(cleaned.size), "v", color="tab:red", ms=7, clip_on=False,
                transform=ax.get_xaxis_transform(), label="_cleaned")
    unobs = int(np.count_nonzero(np.asarray(series.status) == -5))
    part = ok & (np.asarray(series.unobserved) > 0)
    title = (f"{T} snapshots, {bad.size} without an estimate"
             + (f" ({unobs} not observable without their missing readings)" if unobs
                else "")
             + (f", {int(part.sum())} partly (buses without an estimate blank)"
                if part.any() else "")
             + (f", {int(poor.sum())} fit badly (p < {alpha:g})" if poor.any() else "")
             + (f", {cleaned.size} cleaned of gross errors" if cleaned.size else ""))
    # two lines where it is long (the figure's width holds about 80 characters)
    if len(title) > 80 and ", " in title[40:]:
        cut = title.index(", ", 40)
        title = title[:cut + 1] + "\n" + title[cut + 2:]
    ax.set_title(title)
    return fig


def _date_times(times, raw):
    """``times`` (not numbers) as a DatetimeIndex: texts read as ISO 8601 (as meter files'
    ``time``; '01/02/2016' is refused, not taken for January 2), date-times with different
    UTC offsets (the two sides of a daylight-saving change) as UTC."""
    import pandas as pd

    values = times
    if raw.dtype.kind in "US" or (raw.dtype.kind == "O" and
                                  any(isinstance(v, str) for v in raw.tolist())):
        values = []
        for k, v in enumerate(raw.tolist()):
            if isinstance(v, str):
                try:
                    v = datetime.fromisoformat(v.strip())
                except ValueError:
                    raise PlotError(f"`times` must be seconds or date-times; entry {k} is "
                                    f"{v!r:.40}, not an ISO 8601 date-time "
                                    f"(2016-01-01T13:00:00)") from None
            values.append(v)
    try:
        try:
            return pd.DatetimeIndex(values)
        except ValueError:   # date-times of several UTC offsets
            return pd.DatetimeIndex(pd.to_datetime(values, utc=True))
    except (TypeError, ValueError, OverflowError):
        raise PlotError(f"`times` must be seconds or date-times; got dtype "
                        f"{raw.dtype}") from None
