"""read_wide: a historian's export (a meter table, readings one column per meter).

References: read_series of the same readings written as one row per reading (the
row-by-row reader, another code path), pypower's power flow at each time stamp's loads
(exact readings give the truth), and conversions by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError

SCALE = (1.0, 1.06, 0.95, 1.02)
PMU = (10, 27)


def _case(scale):
    ppc = po.load_case("case30").ppc
    ppc = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
           for k, v in ppc.items()}
    ppc["bus"][:, 2:4] *= scale
    ppc["gen"][1:, 1] *= scale
    return po.load_case(ppc)


@pytest.fixture(scope="module")
def export():
    """case30's SCADA in MW / MVAr / kV and two polar PMU phasors in kV / degrees at four
    load levels: the long table (a row per reading, some absent after the first time
    stamp) and the same readings as a meter table plus a wide table; the truths."""
    net = _case(1.0)
    rng = np.random.default_rng(0)
    long, truths = [], []
    for k, sc in enumerate(SCALE):
        V = po.solve_power_flow(_case(sc)).V
        truths.append(V)
        fr = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).to_frame(net)
        fr["value"] = fr["value"].astype(float)
        p, q = fr["kind"].isin(["p_inj", "p_flow"]), fr["kind"].isin(["q_inj", "q_flow"])
        fr.loc[p | q, ["value", "sigma"]] *= net.base_mva
        fr.loc[p, "unit"], fr.loc[q, "unit"] = "MW", "MVAr"
        vm = fr["kind"] == "vm2"
        kv = net.base_kv[[net.bus_index[int(b)] for b in fr.loc[vm, "bus"]]]
        fr.loc[vm, "value"] = np.sqrt(fr.loc[vm, "value"].to_numpy()) * kv
        fr.loc[vm, "sigma"] = 0.005 * kv
        fr.loc[vm, "kind"], fr.loc[vm, "unit"] = "vm", "kV"
        ph = pd.DataFrame([dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]) * kvb,
                                angle=np.rad2deg(np.angle(V[net.bus_index[b]])),
                                sigma=0.002 * kvb, sigma_angle=0.1, unit="kV deg",
                                source="pmu")
                           for b, kvb in ((b, net.base_kv[net.bus_index[b]]) for b in PMU)])
        fr = pd.concat([fr, ph], ignore_index=True)
        fr["name"] = [f"m{i}" for i in range(len(fr))]
        fr["time"] = f"2016-07-01T{12 + k:02d}:00:00"
        if k:
            fr = fr.drop(index=rng.choice(len(fr) - len(PMU), 5, replace=False))
        long.append(fr)
    meters = long[0].drop(columns=["value", "angle", "time"])
    meters["angle_name"] = np.where(meters["kind"] == "v_phasor", meters["name"] + ".angle",
                                    None)
    wide = {}
    for fr in long:
        row = {"time": fr["time"].iloc[0]}
        row.update(dict(zip(fr["name"], fr["value"])))
        ph = fr[fr["kind"] == "v_phasor"]
        row.update(dict(zip(ph["name"] + ".angle", ph["angle"])))
        wide[len(wide)] = row
    wide = pd.DataFrame.from_dict(wide, orient="index")
    long = pd.concat(long, ignore_index=True).drop(columns=["name"])
    return net, meters, wide, long, truths


def test_a_wide_export_is_the_long_files_series(export, tmp_path):
    net, meters, wide, long, truths = export
    meters.to_csv(tmp_path / "meters.csv", index=False)
    wide.to_csv(tmp_path / "history.csv", index=False)
    s = po.read_wide(tmp_path / "meters.csv", tmp_path / "history.csv", net)
    ref = po.read_series(long, net)
    assert list(s.layout.kind) == list(ref.layout.kind)
    np.testing.assert_array_equal(s.layout.bus, ref.layout.bus)
    np.testing.assert_array_equal(s.times, ref.times)
    assert s.dated and str(s.timestamps[1]) == "2016-07-01 13:00:00+00:00"
    np.testing.assert_array_equal(np.isnan(s.values), np.isnan(ref.values))
    np.testing.assert_allclose(s.values, ref.values, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(s.sigma, ref.sigma, rtol=1e-14)
    np.testing.assert_allclose(s.layout.rho, ref.layout.rho, rtol=1e-14)
    np.testing.assert_array_equal(s.layout.partner, ref.layout.partner)
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)
    # by hand: bus 7's injection in MW over the base MVA
    b = int(np.flatnonzero((s.layout.kind == "p_inj") & (s.layout.bus == 7))[0])
    name = meters.loc[(meters["kind"] == "p_inj") & (meters["bus"] == 7), "name"].iloc[0]
    np.testing.assert_allclose(s.values[:, b], wide[name].to_numpy() / net.base_mva,
                               rtol=1e-15)


def test_rows_in_any_order_and_a_frame(export):
    # the rows of the wide table shuffled, given as DataFrames: the same series
    net, meters, wide, long, truths = export
    a = po.read_wide(meters, wide, net)
    b = po.read_wide(meters, wide.iloc[[2, 0, 3, 1]], net)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.times, b.times)


@pytest.mark.parametrize("edit, match", [
    (lambda m, w: (m, w.assign(m5=w["m5"].astype(object).where(w.index != 2, "Bad Input"))),
     r"row 2: column 'm5' holds 'Bad Input', not a reading"),
    (lambda m, w: (m, w.assign(extra=1.0)), r"column\(s\) \['extra'\] that no meter"),
    (lambda m, w: (m, w.drop(columns=["m7"])), r"no column 'm7'"),
    (lambda m, w: (m, w.assign(time=w["time"].where(w.index != 3, w["time"].iloc[1]))),
     r"row 3: `time` 2016-07-01T13:00:00|row 3: `time` 1467378000 is row 1's too"),
    (lambda m, w: (m, w.assign(**{"m0": np.where(w.index == 1, 1e5, w["m0"])})),
     r"row 1: column 'm0': a power above 5 times the case's whole load"),
    (lambda m, w: (m.assign(value=1.0), w), r"the readings go in the readings table"),
    (lambda m, w: (m.assign(angle_name="x"), w), r"`angle_name` belongs to v_phasor"),
    (lambda m, w: (m, w.assign(**{w.columns[-1]: np.where(w.index == 2, np.nan,
                                                          w[w.columns[-1]])})),
     r"row 2: the phasor of columns .* has only its magnitude"),
    (lambda m, w: (m, w.assign(m3=np.nan)), r"the meter of column 'm3' has no reading"),
])
def test_bad_exports_are_named(export, edit, match):
    net, meters, wide, long, truths = export
    m, w = edit(meters.copy(), wide.copy())
    with pytest.raises(MeasurementError, match=match):
        po.read_wide(m, w, net)


def test_a_bad_first_reading_names_its_cell(export):
    # a vm in kV given in p.u. at the first time stamp: read_measurements' check of that
    # row, and where the reading is
    net, meters, wide, long, truths = export
    name = meters.loc[meters["kind"] == "vm", "name"].iloc[0]
    w = wide.copy()
    w.loc[0, name] = 1.01
    with pytest.raises(MeasurementError, match=rf"per-unit value.*first reading: row 0 of the "
                                               rf"DataFrame, column '{name}'"):
        po.read_wide(meters, w, net)


def test_an_infinite_reading_is_named(export):
    net, meters, wide, long, truths = export
    w = wide.copy()
    w.loc[2, "m4"] = np.inf
    with pytest.raises(MeasurementError, match=r"row 2: column 'm4' holds inf, not a reading"):
        po.read_wide(meters, w, net)


def test_the_series_command_reads_an_export(export, tmp_path, capsys):
    from pmuse_opt.cli import main

    net, meters, wide, long, truths = export
    meters.to_csv(tmp_path / "meters.csv", index=False)
    wide.to_csv(tmp_path / "history.csv", index=False)
    out = tmp_path / "v.parquet"
    assert main(["series", "case30", "--measurements", str(tmp_path / "meters.csv"),
                 "--readings", str(tmp_path / "history.csv"), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    rows = len(meters) + int((meters["kind"] == "v_phasor").sum())   # a phasor is two rows
    assert f"read 4 time stamps x {rows} meters" in text and "history.csv" in text
    table = pd.read_parquet(out)
    np.testing.assert_allclose(table["vm"].to_numpy(), np.abs(np.stack(truths)).ravel(),
                               atol=1e-8)
    assert main(["series", "case30", "--measurements", str(tmp_path / "meters.csv"),
                 "--readings", str(tmp_path / "history.csv"), "--period", "2"]) == 2
    assert "with --readings each row is one time stamp" in capsys.readouterr().err
