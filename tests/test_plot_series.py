"""plot_series: what is drawn is the series' own |V| / angle (lines or heat map), blank at
a snapshot without an estimate; bad arguments are refused by name."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

import pmuse_opt as po  # noqa: E402
from pmuse_opt.plotting import SERIES_LINES_MAX, PlotError  # noqa: E402


@pytest.fixture(scope="module")
def series():
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.01, rng=0)
    rng = np.random.default_rng(3)
    rng.random(len(ms))
    lay = ms.subset(rng.random(len(ms)) < 0.35)      # a layout with critical meters
    c = int(po.check_observability(net, lay).critical[0])
    values = np.tile(lay.value, (5, 1))
    values[2, c] = np.nan                              # snapshot 2: not observable
    return net, po.Estimator(net, lay).series(values)


def test_lines_are_the_series_values(series):
    net, out = series
    assert out.status[2] == -5
    fig = po.plot_series(out, buses=[14, 3], quantity="va", times=[0.0, 2.0, 4.0, 6.0, 8.0])
    lines = fig.axes[0].get_lines()
    assert [ln.get_label() for ln in lines] == ["bus 14", "bus 3"]
    for ln, b in zip(lines, (14, 3)):
        want = np.rad2deg(np.angle(out.V[:, net.bus_index[b]]))
        want[2] = np.nan
        np.testing.assert_array_equal(ln.get_xdata(), [0.0, 2.0, 4.0, 6.0, 8.0])
        np.testing.assert_allclose(ln.get_ydata(), want, rtol=0, atol=0)
    assert "1 not observable" in fig.axes[0].get_title()
    assert fig.axes[0].get_xlabel() == "time (s)"


def test_heat_map_is_the_series_values(series):
    net, out = series
    assert net.n_bus > SERIES_LINES_MAX
    stamps = pd.date_range("2016-01-01", periods=5, freq="h", tz="UTC")
    fig = po.plot_series(out, times=stamps)
    mesh = fig.axes[0].collections[0]
    arr = mesh.get_array()
    want = np.abs(out.V).T
    assert arr.shape == want.shape
    np.testing.assert_array_equal(np.ma.getmaskarray(arr)[:, 2], True)
    np.testing.assert_allclose(np.ma.getdata(arr)[:, [0, 1, 3, 4]], want[:, [0, 1, 3, 4]],
                               rtol=0, atol=0)
    assert fig.axes[0].get_xlabel() == "time"
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()][:3] == ["1", "2", "3"]


def test_plot_series_refuses_bad_arguments(series):
    net, out = series
    for kwargs, match in [
        (dict(series=po.estimate(net, po.synthesize(net, po.solve_power_flow(net).V,
                                                    "scada"))), "must be a SeriesResult"),
        (dict(series=out, quantity="residual"), "`quantity`"),
        (dict(series=out, buses=[99]), "99 is not a bus"),
        (dict(series=out, buses=[]), "`buses`"),
        (dict(series=out, buses=["1"]), "`buses`"),
        (dict(series=out, times=[0.0, 1.0]), r"shape \(5,\)"),
        (dict(series=out, times=[0.0, 1.0, np.inf, 3.0, 4.0]), "finite"),
        (dict(series=out, times=["a", "b", "c", "d", "e"]), "date-times"),
        (dict(series=out, ax="axes"), "`ax`"),
    ]:
        s = kwargs.pop("series")
        with pytest.raises(PlotError, match=match):
            po.plot_series(s, **kwargs)


def test_times_in_a_zone_with_daylight_saving(series):
    # the end of daylight saving time in Berlin (2016-10-30 03:00 CEST = 02:00 CET): the
    # x values are the instants, in order (before: the wall clock, 02:00 02:30 02:00 02:30,
    # the heat map's cells 1 and 2 of zero width), the ticks labelled in Berlin time; ISO
    # texts with their two offsets the same; a text that is not ISO 8601 is refused (before:
    # '01/02/2016' read as January 2) and so are times that do not increase
    from datetime import datetime, timedelta, timezone

    from matplotlib.dates import date2num, num2date

    net, out = series
    utc = [datetime(2016, 10, 30, 0, 0, tzinfo=timezone.utc) + timedelta(minutes=30 * k)
           for k in range(5)]
    want = date2num(utc)                           # matplotlib's days of the instants
    berlin = pd.DatetimeIndex(utc).tz_convert("Europe/Berlin")
    texts = [t.isoformat() for t in berlin]       # ...T02:00:00+02:00 ... T02:00:00+01:00
    assert texts[0].endswith("T02:00:00+02:00") and texts[2].endswith("T02:00:00+01:00")
    for times in (berlin, texts):
        fig = po.plot_series(out, times=times, buses=[1])
        np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_xdata(), want,
                                   rtol=0, atol=1e-9)
    fig = po.plot_series(out, times=berlin, buses=[1])
    fig.canvas.draw()
    for tick in fig.axes[0].get_xticklabels():
        at = num2date(tick.get_position()[0]).astimezone(berlin.tz)
        assert tick.get_text().endswith(at.strftime("%H:%M"))
    fig = po.plot_series(out, times=berlin)         # the heat map's cells: one per snapshot
    edges = fig.axes[0].collections[0].get_coordinates()[0, :, 0]
    assert np.all(np.diff(edges) > 0)
    with pytest.raises(PlotError, match=r"entry 0 is '01/02/2016 13:00', not an ISO 8601"):
        po.plot_series(out, times=[f"01/0{k + 2}/2016 13:00" for k in range(5)])
    with pytest.raises(PlotError, match=r"`times` must increase; entry 2 is not after entry 1"):
        po.plot_series(out, times=[0.0, 1.0, 1.0, 2.0, 3.0])


def test_heat_map_rows_are_in_the_order_of_buses():
    # 50 buses given in reverse: row k is buses[k] (the values), and the label says so
    # (before: 'row in bus_ids order')
    from pmuse_opt.estimator import SeriesResult

    T, N = 3, 50
    V = (1.0 + 0.001 * np.arange(N))[None, :] * np.ones((T, 1))
    s = SeriesResult(V=V.astype(complex), success=np.ones(T, bool), status=np.ones(T, int),
                     nit=np.ones(T, int), cost=np.ones(T), seconds=np.ones(T),
                     bus_ids=np.arange(1, N + 1), missing=np.zeros(T, int), chi2=np.ones(T),
                     dof=np.ones(T, int))
    order = np.arange(N, 0, -1)
    ax = po.plot_series(s, buses=order).axes[0]
    np.testing.assert_array_equal(ax.collections[0].get_array()[:, 0], V[0, order - 1])
    assert ax.get_ylabel() == "bus (row in `buses` order; 50 buses)"
    assert po.plot_series(s).axes[0].get_ylabel() == "bus (row in bus_ids order; 50 buses)"


def test_heat_map_with_date_times_is_in_view(series):
    # a week of case118 hourly with ISO stamps: the heat map was drawn, but setting the
    # date axis afterwards recomputed the limits from lines and patches only, so the view
    # was x -0.05..1.05 (1970), y -0.055..0.055 (nothing of the map), or the span of the
    # shaded snapshots alone.  The view must hold every cell: the snapshots' instants
    # (matplotlib's days, date2num) half a step either side, and every bus row
    from dataclasses import replace

    from matplotlib.dates import date2num

    net, out = series                                  # snapshot 2 has no estimate
    T = len(out)
    stamps = pd.date_range("2026-01-05", periods=T, freq="h", tz="UTC")
    days = date2num(stamps.tz_localize(None).to_numpy())
    half = 0.5 / 24.0
    V = out.V.copy()
    V[2] = V[0]
    complete = replace(out, V=V, success=np.ones(T, bool), status=np.full(T, 3))
    for s in (complete, out):    # without and with a shaded snapshot
        ax = po.plot_series(s, times=stamps).axes[0]
        assert len(ax.collections) == 1                    # the heat map, not lines
        np.testing.assert_allclose(ax.get_xlim(), (days[0] - half, days[-1] + half),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(ax.get_ylim(), (-0.5, net.n_bus - 0.5), rtol=0,
                                   atol=1e-12)


def test_a_badly_fitting_snapshot_is_marked_and_out_of_the_colour_range():
    # case14 full SCADA, one snapshot with bus 4's injections in kW as MW (x1000): its fit
    # p-value is far below 1e-3; it is hatched and counted, and the heat map's colour range
    # is that of the other snapshots' values (their min and max by hand)
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01)
    vals = np.tile(ms.value, (4, 1)) + 0.01 * np.random.default_rng(2).standard_normal((4, len(ms)))
    rows = np.flatnonzero(np.isin(ms.kind, ["p_inj", "q_inj"]) & (ms.bus == 4))
    vals[2, rows] *= 1000.0
    out = po.Estimator(net, ms).series(vals, x0="flat")
    assert out.p_value[2] < 1e-3 and np.all(out.p_value[[0, 1, 3]] > 1e-3)
    fig = po.plot_series(out)
    ax = fig.axes[0]
    good = np.abs(out.V[[0, 1, 3]])
    assert ax.collections[0].get_clim() == pytest.approx((good.min(), good.max()))
    assert "1 fit badly (p < 0.001)" in ax.get_title()
    assert any(p.get_hatch() == "//" for p in ax.patches)
    plain = po.plot_series(out, alpha=None).axes[0]
    assert "fit badly" not in plain.get_title()
    with pytest.raises(PlotError, match="`alpha`"):
        po.plot_series(out, alpha=2.0)


def test_a_partly_estimated_snapshot_is_drawn_with_its_bus_blank():
    # Estimator.series(partial=True): the snapshot without leaf bus 26's rows is drawn (not
    # shaded), its bus 26 cell blank (masked), every other cell the estimate's |V|
    from pmuse_opt.estimator import Estimator

    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01)
    vals = np.tile(ms.value, (3, 1))
    near = [i for i in range(len(ms)) if ms.bus[i] in (25, 26) and ms.kind[i] != "vm2"
            or ms.bus[i] == 26 or (ms.branch[i] >= 0 and 26 in net.branch[ms.branch[i], :2])]
    vals[1, near] = np.nan
    out = Estimator(net, ms).series(vals, partial=True)
    assert out.unobserved.tolist() == [0, 1, 0]
    ax = po.plot_series(out).axes[0]
    arr = ax.collections[0].get_array()          # buses x snapshots
    j = int(np.flatnonzero(net.bus_ids == 26)[0])
    mask = np.ma.getmaskarray(arr)
    assert mask[j, 1] and mask.sum() == 1
    np.testing.assert_allclose(arr[:, 1].compressed(), np.abs(np.delete(V, j)), atol=1e-8)
    assert not [p for p in ax.patches if p.get_facecolor()[:3] == (0.6, 0.6, 0.6)]
    assert "1 partly" in ax.get_title() and "0 without an estimate" in ax.get_title()


def test_deviation_and_cleaned_snapshots():
    # case30, 30 buses > 12: a heat map; deviation=True draws |V| minus each bus's median
    # over the snapshots (numpy by hand), a diverging map symmetric about 0; a snapshot
    # cleaned by identify_bad_data_series has a red triangle above it and is counted
    from pmuse_opt.measurements import measurement_values

    net = po.load_case("case30")
    base = net.ppc["bus"][:, [2, 3]].copy()
    lay = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    rng = np.random.default_rng(4)
    vals = []
    for k in range(6):
        V = po.solve_power_flow(net, loads=base * (1.0 + 0.05 * k)).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        vals.append(z + lay.sigma * rng.standard_normal(len(lay)))
    vals = np.array(vals)
    vals[3, 20] += 40 * lay.sigma[20]
    out = po.identify_bad_data_series(po.Estimator(net, lay), vals)
    assert [len(r) for r in out.removed] == [0, 0, 0, 1, 0, 0]
    ax = po.plot_series(out, deviation=True).axes[0]
    arr = ax.collections[0].get_array()                 # buses x snapshots
    vm = np.abs(out.V)
    np.testing.assert_allclose(arr, (vm - np.median(vm, axis=0)).T, atol=1e-12)
    lo, hi = ax.collections[0].get_clim()
    assert lo == -hi and hi == pytest.approx(np.max(np.abs(arr)))
    assert ax.collections[0].get_cmap().name == "RdBu_r"
    tri = [ln for ln in ax.get_lines() if ln.get_marker() == "v"]
    assert len(tri) == 1 and tri[0].get_xdata().tolist() == [3.0]
    assert "1 cleaned of gross errors" in ax.get_title()
    assert "cleaned" not in po.plot_series(po.Estimator(net, lay).series(vals)).axes[0] \
        .get_title()
    with pytest.raises(PlotError, match="`deviation` must be True or False"):
        po.plot_series(out, deviation="yes")


def _hand_series(V, chi2):
    from pmuse_opt.estimator import SeriesResult

    T, N = V.shape
    return SeriesResult(V=V, success=np.ones(T, bool), status=np.ones(T, np.int64),
                        nit=np.ones(T, np.int64), cost=np.zeros(T), seconds=np.zeros(T),
                        bus_ids=np.arange(1, N + 1), missing=np.zeros(T, np.int64),
                        chi2=np.asarray(chi2, float), dof=np.full(T, 10))


def test_deviation_of_angles_near_half_a_turn():
    # a bus at +-180 degrees (a PMU frame half a turn from the case's): its angles wrap, and
    # deviation=True drew them 358 degrees apart; by hand, about 180 degrees they are
    # -1, 1, -1.5, 2, -0.5, 0.5 (median 0); the other bus is its angle minus its median
    deg = np.array([179.0, -179.0, 178.5, -178.0, 179.5, -179.5])
    other = np.array([10.0, 11.0, 9.0, 12.0, 10.5, 8.0])
    V = np.exp(1j * np.deg2rad(np.stack([deg, other], axis=1)))
    ax = po.plot_series(_hand_series(V, np.zeros(6)), quantity="va", deviation=True).axes[0]
    a, b = (ln.get_ydata() for ln in ax.get_lines()[:2])
    np.testing.assert_allclose(a, [-1.0, 1.0, -1.5, 2.0, -0.5, 0.5], rtol=0, atol=1e-9)
    np.testing.assert_allclose(b, other - np.median(other), rtol=0, atol=1e-9)


def test_deviation_of_a_bus_estimated_only_where_the_fit_is_poor():
    # bus 3 has an estimate only in the two snapshots that fit badly (chi2 1e4 on 10 dof),
    # the medians are over the four that fit: bus 3 had no median there and was drawn at
    # its level (|V| 0.98) among deviations of 1e-2; it is about its own median, and a bus
    # without any estimate is blank without a warning
    import warnings

    vm = np.array([[1.01, 0.99, np.nan, np.nan], [1.00, 1.00, np.nan, np.nan],
                   [0.99, 1.02, np.nan, np.nan], [1.02, 0.98, np.nan, np.nan],
                   [1.05, 0.95, 0.97, np.nan], [1.04, 0.96, 0.99, np.nan]])
    out = _hand_series(vm.astype(complex), [0, 0, 0, 0, 1e4, 1e4])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ax = po.plot_series(out, deviation=True).axes[0]
    y = [ln.get_ydata() for ln in ax.get_lines()[:4]]
    np.testing.assert_allclose(y[0], vm[:, 0] - np.median(vm[:4, 0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(y[2][4:], [-0.01, 0.01], rtol=0, atol=1e-12)
    assert np.isnan(y[2][:4]).all() and np.isnan(y[3]).all()
    assert "2 fit badly" in ax.get_title()


def test_a_long_title_is_two_lines():
    # "48 snapshots, 0 without an estimate, 4 partly (...), 1 cleaned of gross errors" ran
    # off the figure's left edge; past 80 characters it breaks at a comma
    from pmuse_opt.estimator import SeriesResult

    T, N = 4, 3
    s = SeriesResult(V=np.ones((T, N), complex), success=np.ones(T, bool),
                     status=np.ones(T, int), nit=np.ones(T, int), cost=np.ones(T),
                     seconds=np.ones(T), bus_ids=np.arange(1, N + 1), missing=np.zeros(T, int),
                     chi2=np.ones(T), dof=np.ones(T, int), unobserved=np.array([0, 1, 0, 0]),
                     removed=(np.zeros(0, int), np.array([2]), np.zeros(0, int),
                              np.zeros(0, int)))
    s.V[1, 0] = np.nan
    title = po.plot_series(s).axes[0].get_title()
    assert "\n" in title and all(len(line) <= 80 for line in title.split("\n"))
    assert "1 cleaned of gross errors" in title and "1 partly" in title


def test_lines_carry_two_sigma_bands_with_std():
    # Estimator.series(std=True): each line has a band from value - 2 sd to value + 2 sd
    # (the band's vertices by hand); without std, none
    from pmuse_opt.estimator import Estimator

    net = po.load_case("case14")
    lay = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    out = Estimator(net, lay).series(np.tile(lay.value, (4, 1)), std=True)
    ax = po.plot_series(out, buses=[4, 9]).axes[0]
    bands = [c for c in ax.collections if type(c).__name__ in ("PolyCollection",
                                                               "FillBetweenPolyCollection")]
    assert len(bands) == 2
    y = bands[1].get_paths()[0].vertices[:, 1]
    j = int(np.flatnonzero(net.bus_ids == 9)[0])
    vm, sd = np.abs(out.V[:, j]), out.vm_std[:, j]
    assert np.isclose(y.min(), (vm - 2 * sd).min()) and np.isclose(y.max(), (vm + 2 * sd).max())
    plain = po.plot_series(Estimator(net, lay).series(np.tile(lay.value, (4, 1))),
                           buses=[4, 9]).axes[0]
    assert not [c for c in plain.collections if "Poly" in type(c).__name__]
