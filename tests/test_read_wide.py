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
     r"row 3: `time` 2016-07-01T13:00:00\+00:00 is row 1's too"),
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


# ---------------------------------------------------------------------- review C
def _long(meters, wide):
    """The readings of ``wide`` a row each (read_series' format), built cell by cell."""
    rows = []
    for _, w in wide.iterrows():
        for _, m in meters.iterrows():
            if not pd.isna(w[m["name"]]):
                rows.append(dict({k: m[k] for k in meters.columns if k != "name"},
                                 value=w[m["name"]], time=w["time"]))
    return pd.DataFrame(rows)


def _write(path, text):
    path.write_text(text)
    return path


METERS = "kind,bus,sigma,unit,name\np_inj,2,0.5,MW,P2\nvm,2,0.5,kV,V2\n"


def test_a_bool_cell_is_no_reading(tmp_path):
    # pandas reads a column of True/False as bools: read_measurements refuses True as a
    # value; read_wide had read it as 1.0 (1 MW), False as 0
    net = po.load_case("case30")
    m = _write(tmp_path / "m.csv", METERS)
    r = _write(tmp_path / "r.csv", "time,P2,V2\n0,True,140\n60,False,141\n")
    with pytest.raises(MeasurementError, match=r"must be a number; got True"):
        po.read_series(_long(pd.read_csv(m), pd.read_csv(r)), net)
    with pytest.raises(MeasurementError, match=r"row 0 of r.csv \(line 2\): column 'P2' "
                                               r"holds True, not a reading"):
        po.read_wide(m, r, net)
    w = pd.DataFrame({"time": [0.0, 60.0], "P2": pd.to_datetime([1, 2]), "V2": [140.0, 141]})
    with pytest.raises(MeasurementError, match=r"row 0: column 'P2' holds Timestamp"):
        po.read_wide(pd.read_csv(m), w, net)   # not its nanoseconds as megawatts


def test_numeric_tags_name_their_columns(tmp_path):
    # a historian's tags 101, 102: the meter table's `name` column is numbers, the
    # readings' header text
    net = po.load_case("case30")
    m = _write(tmp_path / "m.csv", METERS.replace("P2", "101").replace("V2", "102"))
    r = _write(tmp_path / "r.csv", "time,101,102\n0,21,140\n60,22,141\n")
    s = po.read_wide(m, r, net)
    kv = 135.0   # bus 2's base kV in case30
    np.testing.assert_allclose(s.values, [[0.21, (140 / kv) ** 2], [0.22, (141 / kv) ** 2]],
                               rtol=1e-15)
    w = pd.read_csv(r)
    w.columns = ["time", 101, 102]   # a DataFrame's integer labels
    np.testing.assert_array_equal(po.read_wide(m, w, net).values, s.values)


def test_columns_given_twice_or_named_time_are_refused(tmp_path):
    net = po.load_case("case30")
    m = _write(tmp_path / "m.csv", METERS)
    r = _write(tmp_path / "r.csv", "time,P2,V2,P2\n0,21,140,1\n60,22,141,2\n")
    with pytest.raises(MeasurementError, match=r"column 'P2' appears more than once in r.csv"):
        po.read_wide(m, r, net)   # (pandas renames the second P2.1)
    w = pd.concat([pd.read_csv(r).iloc[:, :3], pd.DataFrame({"P2": [1.0, 2.0]})], axis=1)
    with pytest.raises(MeasurementError, match=r"column 'P2' appears more than once in the "
                                               r"DataFrame"):
        po.read_wide(m, w, net)   # was an IndexError
    with pytest.raises(MeasurementError, match=r"a meter's column cannot be `time`"):
        po.read_wide(pd.read_csv(m).assign(name=["time", "V2"]),
                     pd.DataFrame({"time": [0.0, 60.0], "V2": [140.0, 141]}), net)


def test_pseudo_measurements_hold_as_in_read_series():
    # a zero injection and a pseudo |V| given in some rows only hold from each cell until
    # the next (and before the first); rows without a reading are no time stamp
    net = po.load_case("case30")
    m = pd.DataFrame([dict(kind="p_inj", bus=2, sigma=0.5, unit="MW", name="P2", source="scada"),
                      dict(kind="p_inj", bus=6, sigma=0.01, unit="MW", name="Z6",
                           source="pseudo"),
                      dict(kind="vm", bus=2, sigma=0.5, unit="kV", name="V2", source="pseudo")])
    w = pd.DataFrame({"time": [0.0, 60, 120, 180, 240], "P2": [21.7, np.nan, 21.0, np.nan, 20.0],
                      "Z6": [np.nan, np.nan, 0.0, 0.5, np.nan],
                      "V2": [np.nan, 140, np.nan, 141, np.nan]})
    s = po.read_wide(m, w, net)
    kv = 135.0
    np.testing.assert_array_equal(s.times, [0.0, 120.0, 240.0])
    np.testing.assert_allclose(s.values, [[0.217, 0.0, (140 / kv) ** 2],
                                          [0.21, 0.0, (140 / kv) ** 2],
                                          [0.20, 0.005, (141 / kv) ** 2]], rtol=1e-15)
    np.testing.assert_allclose(s.sigma[:, 2], 2 * np.array([140, 140, 141]) / kv * 0.5 / kv,
                               rtol=1e-15)
    np.testing.assert_array_equal(s.taken, np.repeat(s.times[:, None], 3, axis=1))
    ref = po.read_series(_long(m, w), net)   # its layout: by first reading (Z6 and V2 swap)
    order = [0, 2, 1]
    assert list(ref.layout.kind[order]) == list(s.layout.kind)
    np.testing.assert_array_equal(ref.times, s.times)
    np.testing.assert_allclose(ref.values[:, order], s.values, rtol=1e-15)
    np.testing.assert_allclose(ref.sigma[:, order], s.sigma, rtol=1e-15)
    np.testing.assert_array_equal(ref.taken[:, order], s.taken)


def test_a_bad_first_reading_names_its_line(tmp_path):
    net = po.load_case("case30")
    m = _write(tmp_path / "m.csv", METERS)
    r = _write(tmp_path / "r.csv", "time,P2,V2\n\n0,21.7,1.01\n60,,141\n")
    with pytest.raises(MeasurementError, match=r"first reading: row 0 of r.csv \(line 3\), "
                                               r"column 'V2'"):
        po.read_wide(m, r, net)


def test_a_singular_phasor_reading_is_refused_at_any_time_stamp():
    # sigma_angle 1e-10 rad beside sigma 0.001 p.u.: at angle 0 the pair's covariance is
    # diag(p, q), at 45 deg nearly rank one; read_series refuses that row, read_wide had
    # checked the first reading only
    net = po.load_case("case30")
    m = pd.DataFrame([dict(kind="v_phasor", bus=2, sigma=0.135, sigma_angle=1e-10,
                           unit="kV rad", name="V", angle_name="A")])
    w = pd.DataFrame({"time": [0.0, 60.0], "V": [140.0, 140.0], "A": [0.0, 0.785]})
    long = pd.DataFrame([dict(kind="v_phasor", bus=2, sigma=0.135, sigma_angle=1e-10,
                              unit="kV rad", value=140.0, angle=a, time=t)
                         for t, a in ((0.0, 0.0), (60.0, 0.785))])
    with pytest.raises(MeasurementError, match=r"row 1 \(v_phasor\): `sigma_angle` .*singular"):
        po.read_series(long, net)
    with pytest.raises(MeasurementError, match=r"row 1: column 'V': `sigma_angle` .*singular"):
        po.read_wide(m, w, net)
    po.read_wide(m, w, net, correlated=False)   # the diagonal approximation: no pair
    po.read_series(long, net, correlated=False)
