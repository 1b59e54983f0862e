"""Adversarial inputs of the file, table, plot, interop, scenario and CLI entry points.

Each input here once gave a builtin/library exception, a numpy warning or a plausible wrong
answer; now it is the project's own error naming the item, or the answer of an independent
reference (a closed form written here).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.cli import main
from pmuse_opt.errors import CaseError, MeasurementError, MonitorError, ScenarioError
from pmuse_opt.measurement_files import read_measurements
from pmuse_opt.plotting import PlotError


@pytest.fixture(scope="module")
def case14():
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    return net, ms, po.estimate(net, ms)


def _one(**row):
    base = dict(kind="p_inj", bus=1, value=1.0, sigma=0.1, unit="MW")
    base.update(row)
    return pd.DataFrame([base])


# ---------------------------------------------------------------------- read_measurements
def test_csv_layout_variants(tmp_path, case14):
    net = case14[0]
    # blanks around header names and cells: read as written (14 MW on base 100 = 0.14 pu)
    p = tmp_path / "blanks.csv"
    p.write_text("kind , bus, value ,sigma, unit\n p_inj , 1 , 14 , 1 , MW \n")
    ms = read_measurements(p, net)
    np.testing.assert_allclose([ms.value[0], ms.sigma[0]], [14 / 100, 1 / 100], rtol=1e-15)
    # a repeated header was read as `value.1` and reported as an unknown column
    p = tmp_path / "dup.csv"
    p.write_text("kind,bus,value,sigma,value\np_inj,1,10,1,20\n")
    with pytest.raises(MeasurementError, match="column `value` appears more than once"):
        read_measurements(p, net)
    frame = pd.DataFrame([["p_inj", 1, 1.0, 0.1, 2.0]],
                         columns=["kind", "bus", "value", "sigma", "value"])
    with pytest.raises(MeasurementError, match="column `value` appears more than once"):
        read_measurements(frame, net)
    p = tmp_path / "semi.csv"
    p.write_text("kind;bus;value;sigma;unit\np_inj;1;10;1;MW\n")
    with pytest.raises(MeasurementError, match="separated by ';'"):
        read_measurements(p, net)
    p = tmp_path / "latin1.csv"
    p.write_bytes("kind,bus,value,sigma,unit\np_inj,1,10,1,M\xe9W\n".encode("latin-1"))
    with pytest.raises(MeasurementError, match="latin1.csv.*not UTF-8"):
        read_measurements(p, net)


def _phasor(**kw):
    row = dict(kind="v_phasor", bus=2, value=1.0, sigma=0.01, angle=10.0, sigma_angle=0.1,
               unit="pu deg")
    row.update(kw)
    return pd.DataFrame([row])


@pytest.mark.parametrize("kw, match", [
    (dict(angle=1e6), r"`angle` = 1000000.0 deg is more than one turn"),
    (dict(angle=7.0, unit="pu rad"), "more than one turn"),
    (dict(sigma_angle=1e4), "`sigma_angle` = 10000.0 deg exceeds 1 rad"),
    (dict(angle=0.1, sigma_angle=2.0, unit="pu rad"), "exceeds 1 rad"),
])
def test_phasor_angles_beyond_their_meaning(kw, match, case14):
    with pytest.raises(MeasurementError, match=r"^row 0 \(v_phasor\): .*" + match):
        read_measurements(_phasor(**kw), case14[0])


def test_phasor_angle_within_a_turn_is_its_cartesian_pair(case14):
    """-350 deg is 10 deg: the pair is (cos 10 deg, sin 10 deg), a closed form."""
    ms = read_measurements(_phasor(angle=-350.0), case14[0])
    np.testing.assert_allclose(ms.value, [math.cos(math.radians(10)),
                                          math.sin(math.radians(10))], rtol=1e-12)


def test_zero_magnitude_reading_is_named_not_a_zero_sigma(case14):
    # was: "record 0 (vm2): field `sigma` must be positive; got 0.0" for a sigma of 0.01
    with pytest.raises(MeasurementError, match=r"row 0 \(vm\): `value` .* give a reading near "
                                               r"0 as vm2"):
        read_measurements(_one(kind="vm", unit="pu", value=0.0, sigma=0.01), case14[0])


def test_record_errors_name_the_file_row(tmp_path, case14):
    p = tmp_path / "m.csv"
    # a current magnitude whose square overflows (voltages that large are refused sooner,
    # by their scale: below)
    pd.concat([_one(), _one(kind="im", bus=None, branch=0, side="from", unit="pu",
                            value=1e200, sigma=1.0)]).to_csv(p, index=False)
    with pytest.raises(MeasurementError, match=r"^row 1 of m.csv \(line 3\): .*im2.*finite"):
        read_measurements(p, case14[0])
    pd.concat([_one(), _one(kind="vm", unit="pu", value=1e200, sigma=1.0)]).to_csv(p,
                                                                                   index=False)
    with pytest.raises(MeasurementError, match=r"^row 1 of m.csv \(line 3\) \(vm\): .*above "
                                               r"3 p.u."):
        read_measurements(p, case14[0])


def _pair(**second):
    a = dict(kind="v_re", bus=1, value=1.0, sigma=0.01, unit="pu")
    b = dict(kind="v_im", bus=1, value=0.0, sigma=0.01, unit="pu", partner=0, rho=0.5)
    b.update(second)
    return [a, b]


@pytest.mark.parametrize("rows, match", [
    (_pair(rho=1.5), r"row 1 \(v_im\): `rho` must be in \(-1, 1\)"),
    (_pair(partner=1), r"row 1 \(v_im\): `partner` = 1 is the row itself"),
    # the partner was named by its output index, not its row: after a phasor they differ
    ([dict(kind="v_phasor", bus=3, value=1.0, angle=0.0, sigma=0.01, sigma_angle=0.01,
           unit="pu rad")] + _pair(partner=7), r"^row 2: `partner` = 7 is not a row"),
    (_pair() + [dict(kind="i_im", from_bus=1, to_bus=2, side="from", value=0.0, sigma=0.01,
                     unit="pu", partner=0, rho=0.1)], r"row 2: `partner` = 0 is in a "
                                                      r"correlated pair already"),
    ([dict(kind="v_phasor", bus=3, value=1.0, angle=0.0, sigma=0.01, sigma_angle=0.01,
           unit="pu rad"), dict(kind="v_im", bus=3, value=0.0, sigma=0.01, unit="pu",
                                partner=0, rho=0.2)], r"row 1: `partner` = 0 is in a "
                                                      r"correlated pair already"),
])
def test_bad_partners_name_their_row(rows, match, case14):
    with pytest.raises(MeasurementError, match=match):
        read_measurements(pd.DataFrame(rows), case14[0])


# ---------------------------------------------------------------------- plot_network
def test_plot_network_arguments(case14):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    net, ms, res = case14
    try:
        with pytest.raises(PlotError, match="`ax` must be a matplotlib Axes"):
            po.plot_network(net, res, ax="axes")            # was AttributeError
        with pytest.raises(PlotError, match="`labels` must be True or False"):
            po.plot_network(net, res, labels="no")           # was drawn with labels
        with pytest.raises(PlotError, match="`measurements` must be a MeasurementSet"):
            po.plot_network(net, quantity="observability", measurements=[1, 2])
        nan = dataclasses.replace(res, V=np.full(net.n_bus, np.nan + 0j))
        with pytest.raises(PlotError, match="non-finite voltages at 14 bus"):
            po.plot_network(net, nan)                        # was RuntimeWarning All-NaN
        lav = po.estimate(net, ms, criterion="lav")
        with pytest.raises(PlotError, match="not defined for criterion 'lav'"):
            po.plot_network(net, lav, quantity="residual")   # was a plot of zeros
        # the topology alone (the docstring's "without result") was "needs a `result`"
        fig = po.plot_network(net)
        assert len(fig.axes) == 1                            # no colour bar
        fig = po.plot_network(net, res, threshold=np.float32(3.0))  # was refused
        assert len(fig.axes) == 2
    finally:
        plt.close("all")


def test_plot_residual_keeps_undefined_buses_undefined(case14):
    """A bus whose meters all have no normalised residual was coloured 0 (a clean bus)."""
    from pmuse_opt.plotting import _bus_max

    net, ms, _ = case14
    values = np.full(len(ms), np.nan)
    at_bus1 = np.flatnonzero((ms.kind == "p_inj") & (ms.bus == 1))
    values[at_bus1] = 2.5
    c = _bus_max(net, ms, values)
    expected = np.full(net.n_bus, np.nan)
    expected[net.bus_index[1]] = 2.5
    np.testing.assert_array_equal(c, expected)


# ---------------------------------------------------------------------- the CLI
@pytest.mark.parametrize("extra, match", [
    (["--plot", "{tmp}/nodir/x.png"], "the directory .*nodir' does not exist"),
    (["--out", "{tmp}/afile"], "is a file, not a directory"),
    (["--out", "{tmp}/afile/sub"], "cannot be created: .*afile' is a file"),
    (["--out", ""], "--out must name a directory"),
    (["--measurements", "{tmp}/m.csv", "--sigma", "0.02"], "--sigma is for synthesised"),
    (["--measurements", "{tmp}/m.csv", "--seed", "3"], "--seed is for synthesised"),
    (["--measurements", "{tmp}/m.csv", "--zero-injection"], "--zero-injection is for"),
    (["--plot", "{tmp}/q.png", "--quantity", "residual", "--criterion", "lav"],
     "--quantity residual needs --criterion wls"),
    (["--quantity", "va"], "give --plot FILE.png too"),
    (["--keep-repeated"], "--keep-repeated goes with --measurements only"),
])
def test_cli_estimate_bad_outputs_and_flags(extra, match, tmp_path, capsys):
    (tmp_path / "afile").write_text("x")
    _one().to_csv(tmp_path / "m.csv", index=False)
    argv = ["estimate", "case14"] + [a.format(tmp=tmp_path) for a in extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pmuse estimate: error: ") and "Traceback" not in err
    assert re.search(match, err), err
    assert not (tmp_path / "q.png").exists()


def test_cli_plot_into_a_new_out_directory(tmp_path, capsys):
    """`--plot DIR/net.png --out DIR` on a fresh run: --out creates DIR before the picture
    is written (it was refused: "the directory ... does not exist")."""
    out = tmp_path / "run1"
    assert main(["estimate", "case14", "--out", str(out), "--plot", str(out / "net.png")]) == 0
    assert (out / "net.png").stat().st_size > 0 and (out / "buses.parquet").exists()


# ---------------------------------------------------------------------- power-grid-model
def _pgm_input():
    pgm = pytest.importorskip("power_grid_model")
    from power_grid_model import ComponentType as CT, DatasetType, LoadGenType
    from power_grid_model import MeasuredTerminalType as MTT

    def arr(c, n):
        return pgm.initialize_array(DatasetType.input, c, n)

    node = arr(CT.node, 3)
    node["id"], node["u_rated"] = [1, 2, 3], 10e3
    line = arr(CT.line, 2)
    line["id"], line["from_node"], line["to_node"] = [4, 5], [1, 2], [2, 3]
    line["from_status"] = line["to_status"] = 1
    line["r1"], line["x1"], line["c1"], line["tan1"] = 0.1, 0.3, 1e-6, 0.0
    src = arr(CT.source, 1)
    src["id"], src["node"], src["status"], src["u_ref"] = 6, 1, 1, 1.0
    load = arr(CT.sym_load, 1)
    load["id"], load["node"], load["status"] = 7, 3, 1
    load["type"], load["p_specified"], load["q_specified"] = LoadGenType.const_power, 1e6, 2e5
    vs = arr(CT.sym_voltage_sensor, 3)
    vs["id"], vs["measured_object"], vs["u_sigma"] = [8, 9, 10], [1, 2, 3], 10.0
    vs["u_measured"] = [10e3, 9.9e3, 9.8e3]
    ps = arr(CT.sym_power_sensor, 1)
    ps["id"], ps["measured_object"] = 11, 4
    ps["measured_terminal_type"], ps["power_sigma"] = MTT.branch_from, 1e3
    ps["p_measured"], ps["q_measured"] = 1e6, 2e5
    return dict(node=node, line=line, source=src, sym_load=load, sym_voltage_sensor=vs,
                sym_power_sensor=ps)


def test_pgm_values_that_do_not_survive_the_cast():
    from pmuse_opt.interop.power_grid_model import from_power_grid_model

    d = _pgm_input()
    d["node"] = {"id": np.array([1.5, 2, 3]), "u_rated": np.full(3, 10e3)}  # was id 1
    with pytest.raises(CaseError, match=r"'node': attribute 'id' = .*1\.5.* int32"):
        from_power_grid_model(d)
    d["node"] = {"id": np.array(["1", "2", "3"]), "u_rated": np.full(3, 10e3)}
    with pytest.raises(CaseError, match="'id' must be numeric"):
        from_power_grid_model(d)
    d["node"] = {"id": np.array([1.0, 2.0, 3.0]), "u_rated": np.full(3, 10e3)}
    net, ms = from_power_grid_model(d)           # exact integers in floats are ids
    assert list(net.bus_ids) == [1, 2, 3]


def test_pgm_update_shapes_and_repeated_ids():
    from power_grid_model import ComponentType as CT, DatasetType, initialize_array

    from pmuse_opt.interop.power_grid_model import from_power_grid_model

    d = _pgm_input()
    with pytest.raises(MeasurementError, match="expected 1-D or 2-D attributes; got shape"):
        from_power_grid_model(d, update_data={"sym_voltage_sensor": {
            "u_measured": np.full((1, 1, 3), 9e3)}})               # was IndexError
    u = initialize_array(DatasetType.update, CT.sym_voltage_sensor, (1, 3))
    u["id"], u["u_measured"] = [8, 8, 9], [9e3, 9.5e3, 9e3]        # was: the last one won
    with pytest.raises(MeasurementError, match="scenario 0 row 1: id 8 is updated by row 0"):
        from_power_grid_model(d, update_data={"sym_voltage_sensor": u})


# ---------------------------------------------------------------------- scenarios, monitor
def test_scenario_sizes_are_bounded_before_work():
    from pmuse_opt.scenarios import make_scenario

    with pytest.raises(ScenarioError, match="at most 1000000 are solved"):
        make_scenario(t_end=1.0, rate=1e300)                       # was numpy ValueError
    with pytest.raises(ScenarioError, match="at most 1000000"):
        make_scenario(t_end=1e7, rate=30.0)                        # was 3e8 power flows


def test_streams_and_runs_name_their_arguments():
    from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators

    sc = make_scenario(t_end=0.3, rate=10.0, seed=1)
    with pytest.raises(ScenarioError, match="`scada_period` = 1e-300 s is shorter than one"):
        make_streams(sc, scada_period=1e-300)                      # was numpy ValueError
    st = make_streams(sc)
    # the default monitor at 10 Hz (a 40-sample window) failed on `min_exponent_samples`,
    # an argument never passed; now it runs
    run = run_estimators(st, names=["intuitive"], method="curvilinear")
    assert run.states["intuitive"].shape == (3, 2 * sc.net.n_bus)
    slow = make_streams(make_scenario(t_end=0.4, rate=5.0, seed=1))
    with pytest.raises(ScenarioError, match="4 s window needs at least 30 samples.*5.0 Hz"):
        run_estimators(slow, names=["intuitive"])                  # was the `window` error
    with pytest.raises(ScenarioError, match="`method` 'lav' does not minimise the WLS"):
        run_estimators(st, method="lav")                          # was a LAV run, unlabelled
    with pytest.raises(ScenarioError, match="`xtol` must be a finite"):
        run_estimators(st, xtol=float("nan"))        # was the monitor's error, checked first


def test_monitor_short_window_gets_a_valid_default():
    from pmuse_opt.monitor import SituationalAwareness

    sa = SituationalAwareness(window=40)        # was MonitorError on min_exponent_samples
    assert sa.min_exponent_samples == 30
    assert SituationalAwareness(window=300).min_exponent_samples == 150
    with pytest.raises(MonitorError, match="min_exponent_samples"):
        SituationalAwareness(window=40, min_exponent_samples=20)


def test_cli_estimate_repeated_meter_rows(tmp_path, capsys):
    """A file listing one meter twice is refused, naming both rows and the flag that keeps
    them; with --keep-repeated the two rows are two meters (one more than the file without
    the copy reads)."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    frame = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0).to_frame(net)
    pd.concat([frame, frame.iloc[[0]]], ignore_index=True).to_csv(tmp_path / "m.csv",
                                                                    index=False)
    assert main(["estimate", "case14", "--measurements", str(tmp_path / "m.csv")]) == 2
    err = capsys.readouterr().err
    assert re.search(r"repeats row 0 of m\.csv \(line 2\) in every column.*--keep-repeated",
                     err), err
    assert main(["estimate", "case14", "--measurements", str(tmp_path / "m.csv"),
                 "--keep-repeated", "--rows", "1"]) == 0
    assert f"read {len(frame) + 1} measurements" in capsys.readouterr().out


@pytest.mark.parametrize("copy", [
    "p_inj ,2,18.3,1,MW",     # a blank before the comma: the reader strips it
    "p_inj,2,18.3,1,MW ",
    "p_inj,2,18.3,1,mw",      # the same unit, spelt in lower case
])
def test_repeated_row_refused_whatever_its_blanks(tmp_path, copy):
    """A copy of a row that differs only in what the reader ignores (blanks around a cell,
    the case of a unit's name) is the same meter listed twice: refused like an exact copy."""
    net = po.load_case("case14")
    path = tmp_path / "m.csv"
    path.write_text("kind,bus,value,sigma,unit\np_inj,2,18.3,1,MW\n" + copy + "\n")
    with pytest.raises(MeasurementError, match=r"row 1 of m\.csv \(line 3\).*repeats row 0"):
        read_measurements(path, net)
    assert len(read_measurements(path, net, repeated="keep")) == 2


def test_cli_observability_rows_zero_lists_all(capsys):
    """`--rows 0` lists every item, as `pmuse estimate --rows 0` prints every bus: it once
    printed 'unobservable buses: , ... (1 more)', hiding the bus."""
    assert main(["observability", "case30", "--drop", "5,6,7", "--rows", "0"]) == 1
    out = capsys.readouterr().out
    assert "1 unobservable buses: 7\n" in out, out
    assert "sizes 29\n" in out and "more)" not in out, out


@pytest.mark.parametrize("text, sep", [
    ("kind;bus;value;sigma\np_inj;2;18,3;1\nvm;2;1,045;0,01\n", "';'"),  # decimal commas
    ("kind\tbus\tvalue\tsigma\np_inj\t2\t18.3\t1\n", "tabs"),
])
def test_csv_with_another_separator_says_so(tmp_path, text, sep):
    """A European spreadsheet's export (';' with decimal commas) once gave only pandas'
    'Error tokenizing data. C error: Expected 4 fields', a tab-separated file an unknown
    column without the hint; both now name the separator."""
    path = tmp_path / "m.csv"
    path.write_text(text)
    with pytest.raises(MeasurementError, match=f"separated by {sep}"):
        read_measurements(path, po.load_case("case14"))


def test_cli_bad_data_with_a_robust_criterion_is_refused(capsys):
    """`--bad-data` runs the WLS identification: with `--criterion lav` it once ignored the
    criterion silently (and printed method curvilinear)."""
    assert main(["estimate", "case14", "--bad-data", "--criterion", "lav", "--inject",
                 "3:20"]) == 2
    out, err = capsys.readouterr()
    assert "--bad-data identifies gross errors of the WLS fit" in err
    assert "injected" not in out   # refused before any work


@pytest.mark.parametrize("cell, col", [("?", "value"), ("x5", "bus"), ("1.0 MW", "value")])
def test_a_text_cell_in_a_number_column_is_named_at_its_row(tmp_path, cell, col):
    """One text cell makes pandas read the whole CSV column as text: the error once named
    row 0 and its good number ("column `value` must be a number; got '18.3'")."""
    rows = [dict(bus="2", value="18.3"), dict(bus="3", value="-94.2"),
            dict(bus="4", value="-47.8")]
    rows[2][col] = cell
    path = tmp_path / "m.csv"
    path.write_text("kind,bus,value,sigma,unit\n"
                    + "".join(f"p_inj,{r['bus']},{r['value']},1,MW\n" for r in rows))
    with pytest.raises(MeasurementError, match=rf"row 2 of m\.csv \(line 4\) \(p_inj\): "
                                               rf"column `{col}` must be a number; got "
                                               rf"'{re.escape(cell)}'"):
        read_measurements(path, po.load_case("case14"))
    # a DataFrame's text cells are refused where they are, as before
    frame = pd.DataFrame([dict(kind="p_inj", bus=2, value="18.3", sigma=1.0, unit="MW")])
    with pytest.raises(MeasurementError, match=r"row 0 \(p_inj\): column `value` must be a "
                                               r"number; got '18.3'"):
        read_measurements(frame, po.load_case("case14"))


@pytest.mark.parametrize("blank", ["", "  "])
def test_a_cell_of_blanks_repeats_a_missing_cell(blank):
    """A DataFrame's `unit` of blanks (or '') and a missing one (None) are both read as no
    unit: the rows are the same meter listed twice."""
    frame = pd.DataFrame([dict(kind="p_inj", bus=2, value=0.183, sigma=0.01, unit=None),
                          dict(kind="p_inj", bus=2, value=0.183, sigma=0.01, unit=blank)])
    with pytest.raises(MeasurementError, match=r"row 1: repeats row 0"):
        read_measurements(frame, po.load_case("case14"))


@pytest.mark.parametrize("cell", ["\u0669\u0664.2", "\uff19\uff14.2"])  # Arabic-Indic, fullwidth
def test_non_ascii_digits_in_a_text_column_are_refused(tmp_path, cell):
    """pandas reads only ASCII digits; a column holding another script's digits is text, and
    float() of the cell would read it (94.2) silently where pandas and the parser refuse it."""
    path = tmp_path / "m.csv"
    path.write_text("kind,bus,value,sigma,unit\np_inj,2,18.3,1,MW\np_inj,3," + cell + ",1,MW\n",
                    encoding="utf-8")
    with pytest.raises(MeasurementError, match=r"row 1 of m\.csv \(line 3\) \(p_inj\): column "
                                               r"`value` must be a number"):
        read_measurements(path, po.load_case("case14"))
