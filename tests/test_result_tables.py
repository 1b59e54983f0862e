"""The engineering tables of an estimate (EstimationResult.buses / .branches /
.measurements, to_parquet, to_csv) and the network picture (plot_network).

References: a dense inverse of the gain at the estimate (with the slack's angle direction
projected out when no PMU fixes it, written here with scipy's null_space), a Monte Carlo
spread of the estimates, pypower's own makeYbus on the case (Yf, Yt) for flows and
injections, and pypower's result tables at the power-flow state.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.linalg as sla
from pypower.api import ext2int, makeYbus

import pmuse_opt as po


def _dense_std(net, ms, V, constrained):
    """sqrt of g^T C_kk g per bus, C the dense inverse gain at V (reduced if constrained)."""
    N = net.n_bus
    model = po.build_model(net, ms)
    J = model.jacobian(np.r_[V.real, V.imag, 1.0]).toarray()
    F = J.T @ (J / ms.sigma[:, None] ** 2)
    if constrained:
        s = net.slack_index
        t = np.zeros(2 * N)
        t[s], t[N + s] = -V[s].imag, V[s].real
        U = sla.null_space(t[None, :])
        C = U @ np.linalg.inv(U.T @ F @ U) @ U.T
    else:
        C = np.linalg.inv(F)
    k = np.arange(N)
    a = np.stack([V.real, V.imag], 1) / np.abs(V)[:, None]
    b = np.stack([-V.imag, V.real], 1) / (np.abs(V) ** 2)[:, None]
    cxx, cyy, cxy = C[k, k], C[N + k, N + k], C[k, N + k]
    vm = a[:, 0] ** 2 * cxx + a[:, 1] ** 2 * cyy + 2 * a[:, 0] * a[:, 1] * cxy
    va = b[:, 0] ** 2 * cxx + b[:, 1] ** 2 * cyy + 2 * b[:, 0] * b[:, 1] * cxy
    return np.sqrt(np.maximum(vm, 0)), np.sqrt(np.maximum(va, 0))


@pytest.mark.parametrize("case, pmu", [("case14", [2, 9]), ("case30", None),
                                       ("case30", [1, 10, 12, 27])])
def test_bus_std_equals_the_dense_inverse_gain(case, pmu):
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=0.01, rng=4)
    res = po.estimate(net, ms)
    vm, va = _dense_std(net, ms, res.V, constrained=pmu is None)
    table = res.buses
    np.testing.assert_allclose(table["vm_std"], vm, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(table["va_std_deg"], np.rad2deg(va), rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(table["bus"], net.bus_ids)
    np.testing.assert_allclose(table["vm"], np.abs(res.V), rtol=0)
    if pmu is None:  # the reference: the slack's angle is fixed
        assert table["va_std_deg"][net.slack_index] == 0.0


def test_bus_std_matches_the_monte_carlo_spread():
    """case30, SCADA + PMUs at 1, 10, 12, 27, sigma 0.01, 500 seeds: the sample standard
    deviation of |V| and of the angle at every bus is within 10 % of the table's."""
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    vm, va, std_vm, std_va = [], [], None, None
    for seed in range(500):
        ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27], sigma=0.01, rng=seed)
        res = po.estimate(net, ms)
        assert res.success
        vm.append(np.abs(res.V))
        va.append(np.angle(res.V * np.conj(pf.V)))
        if seed == 0:
            std_vm = res.buses["vm_std"].to_numpy()
            std_va = np.deg2rad(res.buses["va_std_deg"].to_numpy())
    np.testing.assert_allclose(np.std(vm, axis=0, ddof=1) / std_vm, 1.0, atol=0.10)
    np.testing.assert_allclose(np.std(va, axis=0, ddof=1) / std_va, 1.0, atol=0.10)


@pytest.mark.parametrize("case", ["case30", "case118"])
def test_branch_flows_and_injections_equal_pypower_admittances(case):
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[int(net.bus_ids[2])], sigma=0.01, rng=1)
    res = po.estimate(net, ms)
    ppc = ext2int(dict(net.ppc))
    Ybus, Yf, Yt = makeYbus(ppc["baseMVA"], ppc["bus"], ppc["branch"])
    # pypower's internal order is bus-table order here (consecutive after ext2int)
    V = res.V
    f, t = ppc["branch"][:, 0].astype(int), ppc["branch"][:, 1].astype(int)
    base = ppc["baseMVA"]
    Sf = V[f] * np.conj(Yf @ V) * base
    St = V[t] * np.conj(Yt @ V) * base
    S = V * np.conj(Ybus @ V) * base
    br, bus = res.branches, res.buses
    scale = np.abs(S).max()
    on = br["in_service"].to_numpy()
    for col, ref in (("p_from_mw", Sf.real), ("q_from_mvar", Sf.imag), ("p_to_mw", St.real),
                     ("q_to_mvar", St.imag)):
        np.testing.assert_allclose(br[col].to_numpy()[on], ref[on], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(br["loss_mw"], br["p_from_mw"] + br["p_to_mw"], rtol=0,
                               atol=1e-12 * scale)
    np.testing.assert_allclose(bus["p_inj_mw"], S.real, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(bus["q_inj_mvar"], S.imag, rtol=0, atol=1e-12 * scale)
    np.testing.assert_array_equal(br["from_bus"], net.branch[:, 0].astype(int))
    # currents in kA from |S| / (sqrt(3) kV) at the from end
    kv = net.ppc["bus"][f, 9]
    np.testing.assert_allclose(br["i_from_ka"].to_numpy()[on],
                               (np.abs(Sf) / (np.sqrt(3) * kv * np.abs(V[f])))[on],
                               rtol=1e-10)


def test_measurement_table_and_files(tmp_path):
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27], sigma=0.01, rng=2)
    v = ms.value.copy()
    bad = int(np.flatnonzero(ms.kind == "p_flow")[5])
    v[bad] += 20 * ms.sigma[bad]
    res = po.estimate(net, ms.replace(value=v))
    table = res.measurements
    h = po.build_model(net, ms).evaluate(np.r_[res.V.real, res.V.imag, 1.0])
    np.testing.assert_allclose(table["estimated"], h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(table["residual"], v - h, rtol=0, atol=1e-12)
    rn = table["normalized_residual"].to_numpy()
    assert np.nanargmax(rn) == bad
    nr = po.baddata.normalised_residuals(net, ms.replace(value=v), res)
    np.testing.assert_array_equal(np.isnan(rn), np.isnan(nr.normalised))
    for writer, reader, ext in ((res.to_parquet, pd.read_parquet, "parquet"),
                                (res.to_csv, pd.read_csv, "csv")):
        paths = writer(tmp_path / ext)
        assert [p.rsplit("/", 1)[1] for p in paths] == [f"buses.{ext}", f"branches.{ext}",
                                                          f"measurements.{ext}"]
        back = reader(paths[0])
        np.testing.assert_allclose(back["vm"], res.buses["vm"], rtol=1e-15)
        assert len(reader(paths[1])) == net.n_branch and len(reader(paths[2])) == len(ms)


def test_plot_network_case118(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case118")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 12, 49, 80], sigma=0.01, rng=3)
    v = ms.value.copy()
    bad = int(np.flatnonzero(ms.kind == "p_inj")[20])
    v[bad] += 30 * ms.sigma[bad]
    res = po.estimate(net, ms.replace(value=v))
    for quantity in ("vm", "va", "residual", "observability"):
        fig = po.plot_network(net, res, quantity=quantity)
        ax = fig.axes[0]
        assert len(fig.axes) == 2  # the map and its colour bar
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(t.startswith("PMU") for t in legend)
        assert any(t.startswith("flagged meter") for t in legend), legend
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        boxes = [t.get_window_extent(r) for t in ax.texts]
        assert boxes and all(not a.overlaps(b) for i, a in enumerate(boxes)
                             for b in boxes[i + 1:])
        labelled = {int(t.get_text()) for t in ax.texts}
        assert int(ms.bus[bad]) in labelled  # the flagged meter's bus is named
        fig.savefig(tmp_path / f"{quantity}.png", dpi=60)
        matplotlib.pyplot.close(fig)
    with pytest.raises(po.PmuseError, match="quantity"):
        po.plot_network(net, res, quantity="colour")
    with pytest.raises(po.PmuseError, match="needs a `result`"):
        po.plot_network(net, quantity="vm")


def test_parallel_circuits_are_drawn_apart_with_their_own_meters():
    """case118's seven double circuits: each drawn through its own midpoint, none on
    another, and a flagged flow meter of the second circuit marked on its own path."""
    import matplotlib
    from collections import Counter

    from pmuse_opt.measurements import BRANCH_KINDS

    matplotlib.use("Agg")
    net = po.load_case("case118")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 12, 49, 80], sigma=0.01, rng=3)
    f, t = net.branch_from, net.branch_to
    count = Counter(tuple(sorted(p)) for p in zip(f.tolist(), t.tolist()))
    double = [k for k in range(net.n_branch) if count[tuple(sorted((f[k], t[k])))] == 2]
    assert len(double) == 14
    second = max(k for k in double if tuple(sorted((f[k], t[k]))) == tuple(sorted((f[double[0]],
                                                                                    t[double[0]]))))
    v = ms.value.copy()
    row = int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == second)
                             & (ms.side == "from"))[0])
    v[row] += 40 * ms.sigma[row]
    res = po.estimate(net, ms.replace(value=v))
    fig = po.plot_network(net, res, labels=False)
    ax = fig.axes[0]
    lines = ax.collections[0].get_paths()
    on = np.flatnonzero(net.branch_in_service)
    path = {int(k): p.vertices for k, p in zip(on, lines)}
    xy = ax.collections[1].get_offsets()
    for k in double:
        a, b = xy[f[k]], xy[t[k]]
        assert np.allclose(path[k][0], a) and np.allclose(path[k][-1], b)
        # the midpoint off the straight line by 0.1 of its length, each circuit to its side
        d, e = b - a, path[k][1] - a
        off = (d[0] * e[1] - d[1] * e[0]) / (d @ d)
        assert abs(off) == pytest.approx(0.1, rel=1e-9)
    # the flagged meter's mark lies on the second circuit's path, not on the first's
    mark = next(c for c in ax.collections if len(c.get_facecolor())
                and np.allclose(c.get_facecolor()[0][:3], [1.0, 0.0, 0.0])).get_offsets()
    p0, p1 = path[second][0], path[second][1]
    first = next(k for k in double if k != second and {f[k], t[k]} == {f[second], t[second]})
    q0, q1 = (path[first][0], path[first][1]) if f[first] == f[second] else \
        (path[first][-1], path[first][1])
    assert np.isclose(mark, p0 + 0.44 * (p1 - p0)).all(axis=1).any(), mark
    assert not np.isclose(mark, q0 + 0.44 * (q1 - q0)).all(axis=1).any()
    # every flow meter's tick on a double circuit lies on its own circuit's path (0.44 of
    # the way from its metered end to the circuit's drawn midpoint), not on the straight line
    tick = next(c for c in ax.collections if len(c.get_facecolor()) and len(c.get_offsets())
                and np.allclose(c.get_facecolor()[0][:3], 0.25)).get_offsets()
    for r in np.flatnonzero(np.isin(ms.branch, double) & np.isin(ms.kind, BRANCH_KINDS)):
        k = int(ms.branch[r])
        end = path[k][0] if ms.side[r] == "from" else path[k][-1]
        assert np.isclose(tick, end + 0.44 * (path[k][1] - end)).all(axis=1).any()
    matplotlib.pyplot.close(fig)


def test_plot_labels_and_legend_hide_no_bus_or_meter():
    # case30 with SCADA at every bus: a label once covered the SCADA square of its bus (up
    # and to the right) and the legend inside the axes hid bus 13 in a corner
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27], sigma=0.01, rng=0)
    res = po.estimate(net, ms)
    fig = po.plot_network(net, res, quantity="vm", measurements=ms)
    ax = fig.axes[0]
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    labels = [t.get_window_extent(r) for t in ax.texts]
    assert len(labels) >= 5
    # every marker drawn (buses, PMU rings, SCADA squares, flow ticks), in display points
    points = np.vstack([c.get_offset_transform().transform(c.get_offsets())
                        for c in ax.collections if len(c.get_offsets())])
    assert len(points) > 2 * net.n_bus
    for box in labels:
        inside = (points[:, 0] > box.x0) & (points[:, 0] < box.x1) \
            & (points[:, 1] > box.y0) & (points[:, 1] < box.y1)
        assert not inside.any(), (box, points[inside])
    legend = ax.get_legend().get_window_extent(r)
    assert legend.y1 <= ax.get_window_extent(r).y0 + 1   # below the map
    matplotlib.pyplot.close(fig)


def _renumbered_case14_with_isolated_bus_first():
    from pypower.api import case14

    c = case14()
    ids = {int(b): 1000 + 7 * int(b) ** 2 for b in c["bus"][:, 0]}
    for table, cols in (("bus", [0]), ("gen", [0]), ("branch", [0, 1])):
        for j in cols:
            c[table][:, j] = [ids[int(b)] for b in c[table][:, j]]
    iso = c["bus"][-1].copy()
    iso[0], iso[1], iso[2], iso[3] = 5, 4, 0, 0
    c["bus"] = np.vstack([iso, c["bus"][::-1]])
    return c


def test_plot_uses_a_case_dicts_bus_geo_with_an_isolated_bus_first():
    # a case dict's bus_geo (one row per bus-table row) was dropped by load_case, and one
    # of n_bus rows ignored with a type-4 row in the table: the spring layout was drawn
    import matplotlib

    matplotlib.use("Agg")
    c = _renumbered_case14_with_isolated_bus_first()
    geo = np.c_[c["bus"][:, 0], np.sqrt(c["bus"][:, 0])]   # x = the bus number
    c["bus_geo"] = geo
    net = po.load_case(c)
    pf = po.solve_power_flow(net)
    res = po.estimate(net, po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0))
    fig = po.plot_network(net, res, quantity="vm")
    ax = fig.axes[0]
    buses = ax.collections[1]
    want = {int(b): (x, y) for b, (x, y) in zip(c["bus"][:, 0], geo) if b != 5}
    drawn = {int(b): tuple(p) for b, p in zip(net.bus_ids, buses.get_offsets())}
    assert drawn.keys() == want.keys()
    for b, p in drawn.items():
        assert p == pytest.approx(want[b])
    for t in ax.texts:   # each label at its own bus
        assert tuple(t.xy) == pytest.approx(want[int(t.get_text())])
    matplotlib.pyplot.close(fig)
    c["bus_geo"] = geo[1:]
    with pytest.raises(po.CaseError, match="bus_geo"):
        po.load_case(c)


def test_plot_angle_colours_tell_the_extremes_apart():
    # the angle map was cyclic (twilight_shifted) on a min..max colour bar: case30's most
    # negative angle and its largest were drawn in nearly the same dark colour
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    res = po.estimate(net, po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0))
    fig = po.plot_network(net, res, quantity="va", labels=False)
    sc = fig.axes[0].collections[1]
    va = np.rad2deg(np.angle(pf.V))
    assert np.abs(np.asarray(sc.get_array()) - va).max() < 1.0   # the buses' own angles
    rgba = sc.to_rgba(np.asarray(sc.get_array()))
    lo, hi = int(np.argmin(va)), int(np.argmax(va))
    assert np.linalg.norm(rgba[lo, :3] - rgba[hi, :3]) > 0.5
    matplotlib.pyplot.close(fig)


def test_table_writers_refuse_a_file_path(tmp_path):
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    res = po.estimate(net, po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0))
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(po.SolverError, match="is a file, not a directory"):
        res.to_csv(afile)
    with pytest.raises(po.SolverError, match="cannot be created"):
        res.to_parquet(afile / "sub")
    with pytest.raises(po.SolverError, match="must name a directory"):
        res.to_csv("")


def test_plot_refuses_meters_that_are_not_the_results():
    # the flagged crosses are the result's residual rows drawn at `measurements`' rows: with
    # another set (the same meters in another order) a cross was drawn at another meter's
    # bus without a word, with a shorter one an IndexError
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27], sigma=0.01, rng=0)
    bad = int(np.flatnonzero((ms.kind == "q_inj") & (ms.bus == 15))[0])
    value = ms.value.copy()
    value[bad] += 30 * ms.sigma[bad]
    ms = ms.replace(value=value)
    res = po.estimate(net, ms)
    fig = po.plot_network(net, res, quantity="residual")
    ax = fig.axes[0]
    crosses = next(c for c in ax.collections if len(c.get_offsets()) and
                   len(c.get_facecolor()) and np.allclose(c.get_facecolor()[0][:3],
                                                          [1, 0, 0])).get_offsets()
    xy = np.asarray(ax.collections[1].get_offsets())   # the buses, bus_ids order
    assert np.isclose(crosses, xy[net.bus_index[15]]).all(axis=1).any()  # the meter spoilt
    matplotlib.pyplot.close(fig)
    order = np.random.default_rng(1).permutation(len(ms))
    for other in (ms.subset(order), ms.subset(np.arange(len(ms) // 2))):
        with pytest.raises(po.PmuseError, match="`measurements` are not the meters of "
                                                "`result`"):
            po.plot_network(net, res, quantity="residual", measurements=other)
    fig = po.plot_network(net, res, measurements=ms.subset(np.arange(len(ms))))  # the same
    matplotlib.pyplot.close(fig)


def test_plot_draws_the_scada_square_of_a_pmu_bus():
    # full SCADA plus PMUs at 1, 10, 12, 27: every bus has p_inj, q_inj and vm meters, but
    # the four PMU buses were drawn with their ring only (26 squares for 30 buses)
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27], sigma=0.01, rng=0)
    res = po.estimate(net, ms)
    fig = po.plot_network(net, res, labels=False)
    ax = fig.axes[0]
    from matplotlib.collections import PathCollection

    squares = next(c for c in ax.collections if isinstance(c, PathCollection)
                   and c.get_sizes()[0] == 6 and np.allclose(c.get_facecolor()[0][:3], 0))
    xy = np.asarray(ax.collections[1].get_offsets())   # the buses, bus_ids order
    span = float(np.ptp(xy, axis=0).max())
    scada = {int(b) for b, k in zip(ms.bus, ms.kind) if k in ("p_inj", "q_inj", "vm2")}
    assert len(scada) == net.n_bus
    want = xy[[net.bus_index[b] for b in sorted(scada)]] + 0.012 * span
    got = np.asarray(squares.get_offsets())
    assert len(got) == len(want)
    assert all(np.isclose(got, w).all(axis=1).any() for w in want)
    matplotlib.pyplot.close(fig)


def test_plot_refuses_the_result_of_another_network():
    # case30 with its bus rows reversed has the same bus count and ids: a result of one
    # drawn on the other coloured each bus by another bus's |V| (up to 0.04 p.u. off)
    import copy

    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case30")
    ppc = copy.deepcopy(dict(net.ppc))
    ppc["bus"] = np.asarray(ppc["bus"])[::-1]
    other = po.load_case(ppc)
    assert other.n_bus == net.n_bus and set(other.bus_ids) == set(net.bus_ids)
    pf = po.solve_power_flow(other)
    res = po.estimate(other, po.synthesize(other, pf.V, "scada", pmu=[1, 10], sigma=0.01,
                                           rng=0))
    fig = po.plot_network(other, res, quantity="vm", labels=False)
    np.testing.assert_allclose(fig.axes[0].collections[1].get_array(), np.abs(res.V))
    matplotlib.pyplot.close(fig)
    with pytest.raises(po.PmuseError, match="an estimate of another network"):
        po.plot_network(net, res, quantity="vm")
    fig = po.plot_network(po.load_case(ppc), res, labels=False)  # the same case, reloaded
    matplotlib.pyplot.close(fig)


def test_result_tables_expand_the_user_directory(tmp_path, monkeypatch):
    """``res.to_parquet("~/out")`` made a literal ./~ directory and pandas (which expands
    ``~`` itself) wrote the files into $HOME/out: now the paths returned are where the files
    are, read back equal to the tables."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    net = po.load_case("case14")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    res = po.estimate(net, ms)
    paths = res.to_parquet("~/out")
    assert not (tmp_path / "~").exists()
    assert all(p.startswith(str(tmp_path / "home" / "out")) for p in paths)
    pd.testing.assert_frame_equal(pd.read_parquet(paths[0]), res.buses)
    assert res.to_csv("~/out")[0].startswith(str(tmp_path / "home" / "out"))


def test_plot_refuses_a_power_flow_result():
    """A PowerFlowResult has voltages but no meters or residuals: with `measurements` it
    raised AttributeError ('PowerFlowResult' object has no attribute 'measurements'), and
    without them it was drawn as if it were an estimate; now PlotError names it."""
    import matplotlib

    matplotlib.use("Agg")
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    with pytest.raises(po.PmuseError, match="must be an EstimationResult .*PowerFlowResult"):
        po.plot_network(net, pf, measurements=ms)
    with pytest.raises(po.PmuseError, match="must be an EstimationResult .*PowerFlowResult"):
        po.plot_network(net, pf)
    fig = po.plot_network(net, po.estimate(net, ms), labels=False)  # an estimate is drawn
    matplotlib.pyplot.close(fig)


def test_branch_and_bus_tables_equal_runpf_with_phase_shifters_and_parallel_circuits():
    """Exact SCADA meters of runpf's own solution of case57 edited: two phase shifters
    (one with a tap), baseMVA 250, a reversed and a same-direction parallel circuit and an
    out-of-service branch.  The estimate's tables equal runpf's branch PF/QF/PT/QT (MW,
    MVAr, both ends as the case writes them), its angles (degrees, the slack's case angle
    of 25) and its Pg - Pd per bus."""
    import copy

    from pypower.api import ppoption, runpf

    base = po.load_case("case57").ppc
    ppc = {k: np.array(base[k], dtype=float) for k in ("bus", "gen", "branch")}
    ppc.update(baseMVA=250.0, version="2")
    ppc["bus"][:, 9] = 138.0                       # base kV, for the currents
    ppc["bus"][:, 8] += 25.0
    br = ppc["branch"]
    br[5, 8], br[5, 9] = 1.03, 12.0                 # tap and phase shift
    br[20, 9] = -7.0
    twin = br[3].copy()
    twin[[0, 1]] = twin[[1, 0]]                      # reversed parallel circuit
    same = br[7].copy()
    same[2:4] *= 1.5                                 # same-direction parallel circuit
    br[12, 10] = 0                                   # out of service
    ppc["branch"] = np.vstack([br, twin, same])
    r, ok = runpf(copy.deepcopy(ppc), ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    net = po.load_case(copy.deepcopy(ppc))
    V = r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8]))
    ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=1e-3)
    res = po.estimate(net, ms)
    tb, bb = res.branches, res.buses
    on = r["branch"][:, 10] > 0
    ref = np.where(on[:, None], r["branch"][:, 13:17], 0.0)
    got = tb[["p_from_mw", "q_from_mvar", "p_to_mw", "q_to_mvar"]].to_numpy()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_allclose(tb[["loss_mw", "loss_mvar"]].to_numpy(),
                               ref[:, [0, 1]] + ref[:, [2, 3]], rtol=0,
                               atol=1e-9 * np.abs(ref).max())
    np.testing.assert_array_equal(tb["circuit"].to_numpy()[-2:], [1, 2])
    assert not tb["in_service"][12] and tb["i_from_ka"][12] == 0.0
    # kA: |S| / (sqrt(3) kV |V|) at each end, on the case's 138 kV
    f, t = net.branch_from, net.branch_to
    i_f = np.abs(ref[:, 0] + 1j * ref[:, 1]) / (np.sqrt(3) * 138.0 * np.abs(V[f]))
    i_t = np.abs(ref[:, 2] + 1j * ref[:, 3]) / (np.sqrt(3) * 138.0 * np.abs(V[t]))
    np.testing.assert_allclose(tb["i_from_ka"], i_f, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(tb["i_to_ka"], i_t, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bb["va_deg"], r["bus"][:, 8], rtol=0, atol=1e-9)
    pg = np.zeros(net.n_bus)
    qg = np.zeros(net.n_bus)
    for g in r["gen"][r["gen"][:, 7] > 0]:
        pg[net.bus_index[int(g[0])]] += g[1]
        qg[net.bus_index[int(g[0])]] += g[2]
    np.testing.assert_allclose(bb["p_inj_mw"], pg - r["bus"][:, 2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(bb["q_inj_mvar"], qg - r["bus"][:, 3], rtol=0, atol=1e-8)
    assert np.isfinite(bb[["vm_std", "va_std_deg"]].to_numpy()).all()
