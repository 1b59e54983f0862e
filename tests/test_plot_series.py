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
