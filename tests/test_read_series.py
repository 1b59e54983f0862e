"""read_series: a meter file with several time stamps in physical units, as one series.

References: pypower's power flow at each time stamp's loads (exact readings give each
snapshot's truth), the readings converted by hand (MW / base MVA, kV / base kV, a polar
phasor's Cartesian parts), and a one-shot estimate of each time stamp's own file rows."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError

SCALE = (1.0, 1.08, 0.93)
PMU = (10, 27)


def _case(scale):
    ppc = po.load_case("case30").ppc
    ppc = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
           for k, v in ppc.items()}
    ppc["bus"][:, 2:4] *= scale        # PD, QD
    ppc["gen"][1:, 1] *= scale         # PG of the PV generators follows the load
    return po.load_case(ppc)


@pytest.fixture(scope="module")
def frames():
    """One CSV in MW / MVAr / kV / polar kV-degree phasors, three time stamps, rows shuffled
    and some readings absent; the truths (pypower) of each time stamp."""
    net = _case(1.0)
    rows, truths = [], []
    rng = np.random.default_rng(0)
    for k, sc in enumerate(SCALE):
        V = po.solve_power_flow(_case(sc)).V
        truths.append(V)
        ms = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01)
        fr = ms.to_frame(net)
        p = fr["kind"].isin(["p_inj", "p_flow"])
        q = fr["kind"].isin(["q_inj", "q_flow"])
        fr["value"] = fr["value"].astype(float)
        fr.loc[p | q, "value"] *= net.base_mva
        fr.loc[p | q, "sigma"] *= net.base_mva
        fr.loc[p, "unit"], fr.loc[q, "unit"] = "MW", "MVAr"
        vm = fr["kind"] == "vm2"   # as |V| in kV
        kv = net.base_kv[[net.bus_index[int(b)] for b in fr.loc[vm, "bus"]]]
        fr.loc[vm, "value"] = np.sqrt(fr.loc[vm, "value"].to_numpy()) * kv
        fr.loc[vm, "sigma"] = 0.005 * kv
        fr.loc[vm, "kind"], fr.loc[vm, "unit"] = "vm", "kV"
        kvs = [net.base_kv[net.bus_index[b]] for b in PMU]
        ph = pd.DataFrame([dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]) * kvb,
                                angle=np.rad2deg(np.angle(V[net.bus_index[b]])),
                                sigma=0.002 * kvb, sigma_angle=0.1, unit="kV deg",
                                source="pmu") for b, kvb in zip(PMU, kvs)])
        fr = pd.concat([fr, ph], ignore_index=True)
        fr["time"] = 2.0 * k
        if k:   # readings absent at the later time stamps
            fr = fr.drop(index=rng.choice(len(fr) - len(PMU), 6, replace=False))
        rows.append(fr)
    frame = pd.concat(rows, ignore_index=True).sample(frac=1.0, random_state=1)
    return net, frame.reset_index(drop=True), truths


def test_a_series_file_gives_each_time_stamps_truth(frames, tmp_path):
    net, frame, truths = frames
    path = tmp_path / "meters.csv"
    frame.to_csv(path, index=False)
    s = po.read_series(path, net)
    assert len(s) == 3 and np.array_equal(s.times, [0.0, 2.0, 4.0])
    n_meters = int((frame["time"] == 0.0).sum()) + len(PMU)  # a phasor is two rows
    assert s.values.shape == (3, n_meters) and len(s.layout) == n_meters
    np.testing.assert_array_equal(np.isnan(s.values).sum(axis=1), [0, 6, 6])
    # by hand: a bus injection in MW over the base MVA, |V| in kV squared over base kV^2
    b = int(np.flatnonzero((s.layout.kind == "p_inj") & (s.layout.bus == 7))[0])
    for k in range(3):
        row = frame[(frame.time == 2.0 * k) & (frame.kind == "p_inj") & (frame.bus == 7)]
        if len(row):
            assert s.values[k, b] == pytest.approx(float(row.value.iloc[0]) / net.base_mva,
                                                   rel=1e-14)
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    assert out.success.all() and out.missing.tolist() == [0, 6, 6]
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)


@pytest.mark.parametrize("correlated", [False, True])
def test_each_snapshot_is_its_own_files_estimate(frames, correlated):
    # noisy readings: the series' snapshot equals read_measurements of that time stamp's
    # rows, estimated on its own, sigmas per reading; a polar pair's rho is the layout's
    # (its first reading's), so with correlated pairs only the first time stamp is exact
    net, frame, _ = frames
    noisy = frame.copy()
    rng = np.random.default_rng(7)
    noisy["value"] = noisy["value"] + noisy["sigma"] * rng.standard_normal(len(noisy))
    noisy["angle"] = noisy["angle"] + noisy["sigma_angle"] * rng.standard_normal(len(noisy))
    s = po.read_series(noisy, net, correlated=correlated)
    assert s.layout.has_pairs == correlated
    out = po.Estimator(net, s.layout).series(s.values, s.sigma, x0="flat")
    for k, t in enumerate(s.times):
        own = po.read_measurements(noisy[noisy.time == t], net, correlated=correlated)
        ref = po.estimate(net, own)
        if k == 0 or not correlated:
            np.testing.assert_allclose(out.V[k], ref.V, rtol=0, atol=1e-8)
        else:   # the earliest reading's rho: within 1e-3 of the estimate's own spread
            std = np.hypot(ref.buses["vm_std"].to_numpy(),
                           np.deg2rad(ref.buses["va_std_deg"].to_numpy()))
            assert np.max(np.abs(out.V[k] - ref.V) / std) < 1e-3


def test_series_file_errors(frames):
    net, frame, _ = frames
    no_time = frame.copy()
    no_time.loc[5, "time"] = np.nan
    with pytest.raises(MeasurementError, match="no `time`"):
        po.read_series(no_time, net)
    # a phasor in polar form at one time, as its Cartesian rows at another
    first = frame[frame.time == 0.0]
    later = frame[frame.time == 2.0]
    ph = later[later.kind == "v_phasor"].iloc[[0]]
    b = int(ph.bus.iloc[0])
    cart = pd.DataFrame([dict(kind=k, bus=b, value=v, sigma=0.01, unit="pu", time=2.0,
                              source="pmu") for k, v in (("v_re", 1.0), ("v_im", -0.1))])
    mixed = pd.concat([first, later[~((later.kind == "v_phasor") & (later.bus == b))], cart],
                      ignore_index=True)
    with pytest.raises(MeasurementError, match="pairing must be the same"):
        po.read_series(mixed, net)
    with pytest.raises(MeasurementError, match="`net` must be a Network"):
        po.read_series(frame, "case30")


def test_two_meters_of_one_quantity(frames):
    # two p_inj meters at bus 7 read together: two meters of the layout at every time
    net, frame, truths = frames
    extra = frame[(frame.kind == "p_inj") & (frame.bus == 7)].copy()
    extra["sigma"] = 2.0 * extra["sigma"]
    s = po.read_series(pd.concat([frame, extra], ignore_index=True), net)
    p7 = np.flatnonzero((s.layout.kind == "p_inj") & (s.layout.bus == 7))
    assert p7.size == 2
    np.testing.assert_array_equal(np.isnan(s.values[:, p7[0]]), np.isnan(s.values[:, p7[1]]))
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)


def test_date_time_stamps(frames, tmp_path):
    # ISO 8601 texts (with 'T' or a blank, a zone offset) and datetime columns are seconds
    # since the Unix epoch, UTC (by hand: 2016-01-01T00:00Z is 1 451 606 400 s); the same
    # instant written two ways is one time stamp; numbers and date-times do not mix
    net, frame, truths = frames
    spell = {0.0: "2016-01-01T00:00:00", 2.0: "2016-01-01 00:00:02",
             4.0: "2016-01-01T01:00:04+01:00"}      # = 00:00:04 UTC
    dated = frame.assign(time=frame["time"].map(spell))
    path = tmp_path / "dated.csv"
    dated.to_csv(path, index=False)
    s = po.read_series(path, net)
    np.testing.assert_array_equal(s.times, 1451606400.0 + np.array([0.0, 2.0, 4.0]))
    assert s.dated and str(s.timestamps[2]) == "2016-01-01 00:00:04+00:00"
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)
    stamps = {0.0: pd.Timestamp("2016-01-01T00:00:00Z"),       # a datetime column
              2.0: pd.Timestamp("2016-01-01T00:00:02Z"), 4.0: pd.Timestamp("2016-01-01T00:00:04Z")}
    col = frame.assign(time=frame["time"].map(stamps))
    np.testing.assert_array_equal(po.read_series(col, net).times, s.times)
    naive = frame.assign(time=frame["time"].map(lambda t: np.datetime64("2016-01-01") +
                                                np.timedelta64(int(t), "s")))
    np.testing.assert_array_equal(po.read_series(naive, net).times, s.times)
    assert not po.read_series(frame, net).dated and po.read_series(frame, net).timestamps is None
    mixed = dated.copy()
    mixed.loc[mixed.index[7], "time"] = "2"
    mixed.to_csv(tmp_path / "mixed.csv", index=False)
    with pytest.raises(MeasurementError, match=r"`time` is a number here but a date-time in "
                                               r"row 0 of mixed.csv"):
        po.read_series(tmp_path / "mixed.csv", net)
    bad = dated.copy()
    bad.loc[bad.index[3], "time"] = "Jan 1st"
    with pytest.raises(MeasurementError, match=r"ISO 8601 date-time.*'Jan 1st'"):
        po.read_series(bad, net)


def test_a_pair_across_time_stamps_is_refused():
    # per-snapshot frames of MeasurementSet.to_frame concatenated with ignore_index=True: a
    # later block's `partner` positions name rows of an earlier time stamp (here a q_flow
    # reading at t = 0 for the v_im of a polar phasor at t = 1), which was taken as a pair
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    fr = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).to_frame(net)
    ph = pd.DataFrame([dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]),
                            angle=np.rad2deg(np.angle(V[net.bus_index[b]])), sigma=0.002,
                            sigma_angle=0.01, unit="pu deg", source="pmu") for b in (2, 9)])
    ms = po.read_measurements(pd.concat([fr, ph], ignore_index=True), net)
    first = po.read_measurements(fr, net).to_frame(net).assign(time=0.0)
    later = ms.subset(np.arange(10, len(ms))).to_frame(net).assign(time=1.0)
    frame = pd.concat([first, later], ignore_index=True)
    p = int(later["partner"].dropna().iloc[0])
    assert frame.loc[p, "time"] == 0.0 and frame.loc[p, "kind"] == "q_flow"
    with pytest.raises(MeasurementError, match=r"v_im at bus 2 at time 1 s is in a correlated "
                       r"pair with q_flow .* at time 0 s"):
        po.read_series(frame, net)
    # each block's own positions made file positions: one pair per phasor at every time
    later["partner"] = later["partner"].astype("Int64") + len(first)
    s = po.read_series(pd.concat([first, later], ignore_index=True), net)
    i = np.flatnonzero(s.layout.partner >= 0)
    assert [s.layout.describe(int(s.layout.partner[k])) for k in i] == ["v_re at bus 2",
                                                                       "v_re at bus 9"]


def _stream_layout():
    """case14's SCADA plan (sigma 0.01) then PMU phasors at buses 2, 6, 9: the network, its
    power flow, the layout and the number of SCADA rows."""
    net = po.load_case("case14")
    V0 = po.solve_power_flow(net).V
    scada = po.synthesize(net, V0, "scada", sigma=0.01, rng=0)
    pmu = po.MeasurementSet.from_records([{"kind": k, "bus": b, "value": 0.0, "sigma": 0.002,
                                           "source": "pmu"} for b in (2, 6, 9)
                                          for k in ("v_re", "v_im")])
    return net, V0, po.MeasurementSet.concat([scada, pmu]), len(scada)


def test_a_stream_file_feeds_the_tracker(tmp_path):
    # PMU rows every frame (30 Hz), SCADA rows every 60th frame, one file: read_series gives
    # back the frames the file was written from (NaN between scans), and a Tracker over them
    # equals one over the frames themselves
    from pmuse_opt.measurements import measurement_values

    net, V0, lay, ns = _stream_layout()
    n = 70
    rng = np.random.default_rng(2)
    base = net.ppc["bus"][:, [2, 3]].copy()
    frames, t = [], np.arange(n) / 30.0
    rows = []
    layout_rows = lay.to_frame(net)
    for k in range(n):
        V = po.solve_power_flow(net, loads=base * (1.0 + 0.02 * np.sin(t[k]))).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        z = z + lay.sigma * rng.standard_normal(len(lay))
        if k % 60:
            z[:ns] = np.nan
        frames.append(z)
        present = ~np.isnan(z)
        block = layout_rows[present].assign(value=z[present], time=t[k])
        rows.append(block)
    pd.concat(rows, ignore_index=True).to_csv(tmp_path / "stream.csv", index=False)
    s = po.read_series(tmp_path / "stream.csv", net)
    assert len(s.layout) == len(lay) and list(s.layout.kind) == list(lay.kind)
    np.testing.assert_array_equal(s.times, t)
    np.testing.assert_array_equal(s.values, np.stack(frames))   # NaN where absent, exact
    a, b = po.Tracker(net, s.layout), po.Tracker(net, lay)
    for k in range(n):
        sa, sb = a.step(float(s.times[k]), s.values[k]), b.step(float(t[k]), frames[k])
        np.testing.assert_array_equal(sa.V, sb.V)


def test_a_pseudo_measurement_given_once_holds(frames):
    # a zero injection written at the first time stamp only is in every snapshot (not a
    # missing reading); one written again with another sigma holds from there on
    net, frame, truths = frames
    zi = [int(b) for b in net.zero_injection_buses[:2]]
    assert zi
    rows = [dict(kind=k, bus=b, value=0.0, sigma=1e-6, unit="pu", time=0.0, source="pseudo")
            for b in zi for k in ("p_inj", "q_inj")]
    rows.append(dict(kind="p_inj", bus=zi[0], value=0.0, sigma=1e-7, unit="pu", time=4.0,
                     source="pseudo"))
    s = po.read_series(pd.concat([frame, pd.DataFrame(rows)], ignore_index=True), net)
    cols = np.flatnonzero(s.layout.source == "pseudo")
    assert cols.size == 2 * len(zi)
    assert np.all(s.values[:, cols] == 0.0)
    first = int(np.flatnonzero((s.layout.source == "pseudo") & (s.layout.kind == "p_inj")
                               & (s.layout.bus == zi[0]))[0])
    np.testing.assert_array_equal(s.sigma[:, first], [1e-6, 1e-6, 1e-7])
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    assert out.success.all() and out.missing.tolist() == [0, 6, 6]
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)


def test_date_times_of_every_unit_and_year(frames):
    # a PMU's nanosecond stamps (60 frames/s) are pandas' Timestamp.timestamp() (before:
    # truncated to the microsecond, 6.7e-7 s off, with a warning per row); years outside
    # pandas' nanosecond range (1677-2262) read and give their date-times back (before:
    # OutOfBoundsDatetime from s.timestamps and repr); a NaT datetime64 cell is a blank
    # time; a date is its midnight, as its ISO text (before: 'must be a number')
    import warnings
    from datetime import date, datetime, timezone

    net, frame, _ = frames
    frame = frame.drop(columns=["partner", "rho"], errors="ignore")
    stamps = pd.Timestamp("2016-01-01") + pd.to_timedelta([0, 16666667, 33333333], unit="ns")
    by = {0.0: 0, 2.0: 1, 4.0: 2}
    ns = frame.assign(time=frame["time"].map(lambda t: stamps[by[t]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = po.read_series(ns, net)
    assert s.times.tolist() == [t.tz_localize("UTC").timestamp() for t in stamps]
    assert s.times[1] == 1451606400.016667
    for year in (1600, 2300):
        far = [datetime(year, 1, 1, 0, 0, k, tzinfo=timezone.utc) for k in range(3)]
        s = po.read_series(frame.assign(time=frame["time"].map(lambda t: far[by[t]])), net)
        assert s.times[0] == (far[0] - datetime(1970, 1, 1, tzinfo=timezone.utc)).total_seconds()
        assert [t.isoformat() for t in s.timestamps] == [t.isoformat() for t in far]
        assert f"{year}-01-01T00:00:00+00:00 .. {year}-01-01T00:00:02+00:00" in repr(s)
    one = frame[frame["time"] == 0.0].reset_index(drop=True)
    cells = one.assign(time=pd.Series([np.datetime64("NaT")] * len(one), dtype=object))
    assert np.all(np.isnan(po.read_measurements(cells, net).t))
    days = one.assign(time=pd.Series([date(2016, 1, 2)] * len(one), dtype=object))
    assert np.all(po.read_measurements(days, net).t == 1451606400.0 + 86400.0)
    # a datetime64 beyond the years 1-9999 (epoch milliseconds read as seconds) is refused
    # naming the row (before: a bare ValueError "year 57971 is out of range")
    far = one.assign(time=pd.Series(np.array([1767225600000] * len(one), dtype="datetime64[s]")))
    with pytest.raises(MeasurementError, match=r"row 0 \(.*\): column `time` must be a "
                                               r"date-time of the years 1 to 9999"):
        po.read_measurements(far, net)


def test_a_row_without_a_time_is_named_by_its_row_and_line(tmp_path):
    """docs/measurements.md: an error names the row and, for a file, its line.  A blank
    `time` cell in row 10 of a two-stamp file: before, the error named the meter only
    ("p_inj at bus 11 has no `time`"), a meter with a row at every time stamp."""
    net = po.load_case("case30")
    fr = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01,
                       rng=0).to_frame(net)
    day = pd.concat([fr.assign(time="2016-01-01T00:00:00"),
                     fr.assign(time="2016-01-01T00:01:00")], ignore_index=True)
    day.loc[len(fr) + 10, "time"] = None
    path = tmp_path / "day.csv"
    day.to_csv(path, index=False)
    line = len(fr) + 10 + 2                    # the header, then 1-based lines
    with pytest.raises(MeasurementError,
                       match=rf"row {len(fr) + 10} of day\.csv \(line {line}\).*no `time`"):
        po.read_series(path, net)
    with pytest.raises(MeasurementError, match=rf"^row {len(fr) + 10} \(p_inj\).*no `time`"):
        po.read_series(day, net)
    assert np.isnan(po.read_measurements(day, net).t[len(fr) + 10])  # one snapshot: fine


def test_stacked_to_frame_tables_pair_after_shifting_partner(tmp_path):
    """docs/measurements.md: `partner` names a row of the whole file, so `to_frame` tables
    of several time stamps stacked into one file need their `partner` shifted; then every
    snapshot is the one-shot estimate of its set (unshifted, the second table's pairs
    point into the first and are refused)."""
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    fr = po.synthesize(net, V, "scada", sigma=0.01, rng=0).to_frame(net)
    ph = pd.DataFrame([dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]),
                            angle=np.rad2deg(np.angle(V[net.bus_index[b]])), sigma=0.002,
                            sigma_angle=0.1, unit="pu", source="pmu") for b in (2, 6, 9)])
    ms = po.read_measurements(pd.concat([fr, ph], ignore_index=True), net)
    one = ms.to_frame(net)
    path = tmp_path / "pairs.csv"
    pd.concat([one.assign(time=0.0), one.assign(time=1.0)],
              ignore_index=True).to_csv(path, index=False)
    with pytest.raises(MeasurementError, match="in a correlated pair already"):
        po.read_series(path, net)
    later = one.assign(time=1.0)
    later["partner"] += len(one)
    pd.concat([one.assign(time=0.0), later], ignore_index=True).to_csv(path, index=False)
    s = po.read_series(path, net)
    assert s.layout.has_pairs and len(s) == 2
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    ref = po.estimate(net, ms).V
    np.testing.assert_allclose(out.V, np.stack([ref, ref]), rtol=0, atol=1e-8)


def test_a_time_stamp_of_pseudo_rows_alone_is_no_snapshot():
    """docs/measurements.md: a pseudo-measurement is no reading.  Zero injections given
    once at t = 0, readings at 900 s and 1800 s: before, t = 0 was a snapshot with every
    reading missing (status -5, `pmuse series` exit 1).  Now two snapshots, each the
    one-shot estimate of its readings with the zero injections; a pseudo row at 1000 s
    holds from the snapshot at 1800 s on."""
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.01, rng=0, zero_injection=True)
    fr = ms.to_frame(net)
    ps = (fr["source"] == "pseudo").to_numpy()
    assert ps.sum() == 10
    changed = fr[ps].iloc[[0]].assign(time=1000.0, value=0.01)
    day = pd.concat([fr[ps].assign(time=0.0), fr[~ps].assign(time=900.0), changed,
                     fr[~ps].assign(time=1800.0)], ignore_index=True)
    s = po.read_series(day, net)
    assert s.times.tolist() == [900.0, 1800.0]
    assert not np.isnan(s.values).any()
    j = int(np.flatnonzero(s.layout.source == "pseudo")[0])
    assert s.values[:, j].tolist() == [0.0, 0.01]
    out = po.Estimator(net, s.layout).series(s.values, s.sigma, x0="flat")
    assert out.success.all() and out.missing.tolist() == [0, 0]
    np.testing.assert_allclose(out.V[0], po.estimate(net, ms).V, rtol=0, atol=1e-8)
    ref = po.estimate(net, s.layout.replace(value=s.values[1])).V
    np.testing.assert_allclose(out.V[1], ref, rtol=0, atol=1e-8)


def test_stale_readings_are_frozen_runs(frames):
    # a meter frozen at its reading for 5 time stamps of a noisy series: the 4 repeats are
    # stale, its first reading and every other meter are not; a gap ends a run; pseudo
    # rows (held, constant) are never stale; min_run is checked
    net, frame, _ = frames
    net_rows = frame[frame.time == 0.0]
    rng = np.random.default_rng(3)
    blocks = []
    for k in range(8):
        b = net_rows.assign(time=float(k))
        b["value"] = b["value"] + 0.01 * b["sigma"] * rng.standard_normal(len(b))
        blocks.append(b)
    lab = (blocks[0].kind == "p_inj") & (blocks[0].bus == 7)
    for k in range(3, 7):                       # frozen at its reading of time 2
        blocks[k].loc[lab.to_numpy(), "value"] = blocks[2].loc[lab.to_numpy(), "value"].to_numpy()
    zi = pd.DataFrame([dict(kind="p_inj", bus=int(net.zero_injection_buses[0]), value=0.0,
                            sigma=1e-6, unit="pu", time=0.0, source="pseudo")])
    s = po.read_series(pd.concat(blocks + [zi], ignore_index=True), net)
    j = int(np.flatnonzero((s.layout.kind == "p_inj") & (s.layout.bus == 7)
                           & (s.layout.source == "scada"))[0])
    st = s.stale()
    want = np.zeros(len(s), dtype=bool)
    want[3:7] = True
    np.testing.assert_array_equal(st[:, j], want)
    assert st.sum() == 4                        # nothing else (the pseudo row held at 0)
    assert s.stale(min_run=6).sum() == 0        # a run of 5 equal readings
    gap = po.MeterSeries(layout=s.layout, values=np.where(
        (np.arange(len(s)) == 4)[:, None] & (np.arange(len(s.layout)) == j)[None, :],
        np.nan, s.values), sigma=s.sigma, times=s.times)
    # readings 2, 3 | gap at 4 | 5, 6 equal: two runs of two
    assert gap.stale(min_run=2)[:, j].tolist() == [False] * 3 + [True] + [False] * 2 + \
        [True] + [False]
    assert not gap.stale(min_run=3)[:, j].any()
    with pytest.raises(MeasurementError, match="`min_run`"):
        s.stale(min_run=1)


def test_jittered_readings_align_to_their_scan(frames):
    # each reading of a scan arrives up to 0.4 s around it: with period 2 s the series is
    # the one of the exact stamps (values bit for bit, pypower's truth to 1e-8), `taken` is
    # each reading's own stamp from the file; origin 1 s and floor put the scans at -1, 1
    # and 3 s (by hand: floor((t - 1) / 2) of t in [-0.4, 0.4], [1.6, 2.4], [3.6, 4.4])
    net, frame, truths = frames
    rng = np.random.default_rng(4)
    jitter = frame.assign(time=frame["time"] + rng.uniform(-0.4, 0.4, len(frame)))
    exact = po.read_series(frame, net)
    s = po.read_series(jitter, net, period=2.0)
    np.testing.assert_array_equal(s.times, [0.0, 2.0, 4.0])
    np.testing.assert_array_equal(s.values, exact.values)
    np.testing.assert_array_equal(s.sigma, exact.sigma)
    assert list(s.layout.kind) == list(exact.layout.kind)
    for k, t0 in enumerate((0.0, 2.0, 4.0)):   # every reading's own stamp, none other
        own = jitter.loc[frame["time"] == t0, "time"].to_numpy()
        got = s.taken[k][~np.isnan(s.taken[k])]
        assert set(got) == set(own)
    np.testing.assert_array_equal(np.isnan(s.taken), np.isnan(s.values))
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)
    floor = po.read_series(jitter, net, period=2, align="floor", origin=1.0)
    np.testing.assert_array_equal(floor.times, [-1.0, 1.0, 3.0])
    np.testing.assert_array_equal(floor.values, exact.values)
    assert len(po.read_series(jitter, net)) > 3    # without: a snapshot per stamp
    np.testing.assert_array_equal(exact.taken, np.where(np.isnan(exact.values), np.nan,
                                                        exact.times[:, None]))


def test_a_meter_read_twice_in_one_period_is_refused(frames):
    # rounding the column by hand had made a second meter of a second reading; period names
    # both readings, and two meters of one quantity at one exact stamp stay two meters
    net, frame, truths = frames
    again = frame[(frame.kind == "p_inj") & (frame.bus == 7) & (frame.time == 2.0)]
    twice = pd.concat([frame, again.assign(time=2.5)], ignore_index=True)
    with pytest.raises(MeasurementError, match=r"p_inj at bus 7 is read at 2 s and at 2\.5 s, "
                                               r"which `period` 2 s aligns to one instant, "
                                               r"2 s"):
        po.read_series(twice, net, period=2.0)
    assert len(po.read_series(twice, net, period=1.0)) == 4
    two = pd.concat([frame, again.assign(sigma=2.0 * again["sigma"])], ignore_index=True)
    s = po.read_series(two, net, period=2.0)
    assert int(np.count_nonzero((s.layout.kind == "p_inj") & (s.layout.bus == 7))) == 2


def test_date_time_readings_align_to_their_scan(frames):
    # ISO stamps a few milliseconds around each scan; period "2s" (also a timedelta) gives
    # the scans' Unix seconds (2016-01-01T00:00Z is 1 451 606 400 s); an ISO origin
    import datetime as dt

    net, frame, truths = frames
    rng = np.random.default_rng(5)
    ms = rng.integers(-40, 40, len(frame))
    base = pd.Timestamp("2016-01-01T00:00:00")
    dated = frame.assign(time=[(base + pd.Timedelta(seconds=t, milliseconds=int(d)))
                               .isoformat() for t, d in zip(frame["time"], ms)])
    for period in ("2s", dt.timedelta(seconds=2), np.timedelta64(2000, "ms")):
        s = po.read_series(dated, net, period=period)
        np.testing.assert_array_equal(s.times, 1451606400.0 + np.array([0.0, 2.0, 4.0]))
        assert s.dated
    out = po.Estimator(net, s.layout).series(s.values, s.sigma)
    np.testing.assert_allclose(out.V, np.stack(truths), rtol=0, atol=1e-8)
    odd = po.read_series(dated, net, period=2, origin="2016-01-01T00:00:01", align="ceil")
    np.testing.assert_array_equal(odd.times - 1451606400.0, [1.0, 3.0, 5.0])
    with pytest.raises(MeasurementError, match="`origin` must be a date-time"):
        po.read_series(dated, net, period=2, origin=1.0)


@pytest.mark.parametrize("bad, match", [
    (dict(period=0), "`period` must be a positive"), (dict(period=-2.0), "`period` must be"),
    (dict(period=float("nan")), "`period` must be"), (dict(period=True), "`period` must be"),
    (dict(period="two seconds"), "`period` must be"), (dict(period=[2]), "`period` must be"),
    (dict(period=2, align="nearest"), "`align` must be one of round, ceil, floor"),
    (dict(align="ceil"), "give `period` too"), (dict(origin=1.0), "give `period` too"),
    (dict(period=2, origin="2016-01-01"), "`origin` must be a finite number of seconds")])
def test_bad_alignment_arguments_are_named(frames, bad, match):
    net, frame, _ = frames
    with pytest.raises(MeasurementError, match=match):
        po.read_series(frame, net, **bad)


def test_scada_rows_go_with_the_next_frame_and_are_aged(tmp_path):
    # PMU rows on the 30 Hz grid (k / 30), the scan's SCADA rows 1-30 ms before the frame
    # they go with: align="ceil" gives back the frames (bit for bit) and each SCADA
    # reading's own stamp; a Tracker aging them by `taken` equals one given the stamps by hand
    from pmuse_opt.measurements import measurement_values

    net, V0, lay, ns = _stream_layout()
    n = 45
    rng = np.random.default_rng(8)
    t = np.arange(n) / 30.0
    layout_rows = lay.to_frame(net)
    frames, ages, rows = [], [], []
    for k in range(n):
        z = measurement_values(net, V0, lay.kind, lay.bus, lay.branch, lay.side)
        z = z + lay.sigma * rng.standard_normal(len(lay))
        taken = np.full(len(lay), t[k])
        if k % 20:
            z[:ns] = np.nan
        else:
            taken[:ns] = t[k] - rng.uniform(0.001, 0.030, ns)
        frames.append(z)
        ages.append(np.where(np.isnan(z), np.nan, taken))
        present = ~np.isnan(z)
        rows.append(layout_rows[present].assign(value=z[present], time=taken[present]))
    pd.concat(rows, ignore_index=True).to_csv(tmp_path / "stream.csv", index=False)
    s = po.read_series(tmp_path / "stream.csv", net, period=1 / 30, align="ceil")
    np.testing.assert_array_equal(s.times, t)
    np.testing.assert_array_equal(s.values, np.stack(frames))
    np.testing.assert_array_equal(s.taken, np.stack(ages))   # the CSV keeps 17 digits
    a, b = po.Tracker(net, s.layout), po.Tracker(net, lay)
    for k in (0, 1, 20, 21, 40):
        ra = a.step(float(s.times[k]), s.values[k], taken_at=s.taken[k])
        rb = b.step(float(t[k]), frames[k], taken_at=ages[k])
        np.testing.assert_array_equal(ra.V, rb.V)


def _pmu_frames(times):
    """case14's PMU phasors at buses 2, 6, 9 (exact, p.u.) on every time stamp of
    ``times``: the network and the file's rows."""
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    rows = []
    for b in (2, 6, 9):
        v = V[net.bus_index[b]]
        rows += [dict(kind="v_re", bus=b, value=v.real, sigma=0.002, source="pmu"),
                 dict(kind="v_im", bus=b, value=v.imag, sigma=0.002, source="pmu")]
    return net, pd.concat([pd.DataFrame(rows).assign(time=t) for t in times],
                          ignore_index=True)


@pytest.mark.parametrize("align", ["ceil", "floor", "round"])
def test_frames_on_the_grid_stay_with_an_origin_near_them(align):
    # frames written at origin + k period (50 Hz ISO stamps from 2016-01-01T00:00Z, or
    # 1000 + k / 30 s) are on the grid up to the rounding of the stamps' seconds (ulp
    # 2.4e-7 s at 1.45e9 s, 1.1e-13 s at 1000 s), not of (t - origin) / period alone:
    # ceil / floor had moved a third of them to the next / previous frame, refused as a
    # meter read twice.  By hand: every frame its own snapshot at its own stamp
    base = pd.Timestamp("2016-01-01T00:00:00")
    stamps = [(base + pd.Timedelta(milliseconds=20 * k)).isoformat() for k in range(40)]
    net, dated = _pmu_frames(stamps)
    s = po.read_series(dated, net, period=0.02, align=align, origin="2016-01-01T00:00:00")
    np.testing.assert_array_equal(s.times, 1451606400.0 + np.arange(40) * 0.02)
    np.testing.assert_array_equal(s.taken, np.broadcast_to(s.times[:, None], s.taken.shape))
    t = 1000.0 + np.arange(40) / 30.0
    net, plain = _pmu_frames(t)
    s = po.read_series(plain, net, period=1 / 30, align=align, origin=1000.0)
    np.testing.assert_array_equal(s.times, t)
    np.testing.assert_array_equal(s.values, np.tile(plain["value"].to_numpy()[:6], (40, 1)))


def test_a_held_pseudo_measurement_is_not_aged(tmp_path):
    # zero injections at bus 7 given once, at 0.05 s (they hold before their first row too):
    # `taken` is each frame's own time there (a zero injection is no reading of the past),
    # so Tracker.step(taken_at=s.taken[k]) takes every frame (it had refused frame 0 with
    # `taken_at` 0.05 after t = 0) and equals a Tracker given the SCADA stamps by hand
    net, V0, lay, ns = _stream_layout()
    rng = np.random.default_rng(3)
    from pmuse_opt.measurements import measurement_values

    z7 = (lay.kind[:ns] != "p_inj") & (lay.kind[:ns] != "q_inj") | (lay.bus[:ns] != 7)
    keep = np.concatenate([z7, np.ones(len(lay) - ns, dtype=bool)])
    zero = po.MeasurementSet.from_records([dict(kind=k, bus=7, value=0.0, sigma=1e-4,
                                                source="pseudo") for k in ("p_inj", "q_inj")])
    lay = po.MeasurementSet.concat([lay.subset(keep), zero])
    ns = int(np.count_nonzero(z7))
    n = 8
    t = np.arange(n) / 30.0
    frames, ages, rows = [], [], []
    for k in range(n):
        z = measurement_values(net, V0, lay.kind, lay.bus, lay.branch, lay.side)
        z[:-2] += lay.sigma[:-2] * rng.standard_normal(len(lay) - 2)
        z[-2:] = 0.0   # the file's zero injections
        taken = np.full(len(lay), t[k])
        if k % 4:
            z[:ns] = np.nan
        else:
            taken[:ns] = t[k] - rng.uniform(0.001, 0.030, ns)
        frames.append(z)
        ages.append(np.where(np.isnan(z), np.nan, taken))
        present = ~np.isnan(z)
        present[-2:] = False
        rows.append(lay.to_frame(net)[present].assign(value=z[present], time=taken[present]))
    rows.append(zero.to_frame(net).assign(time=0.05))
    pd.concat(rows, ignore_index=True).to_csv(tmp_path / "stream.csv", index=False)
    s = po.read_series(tmp_path / "stream.csv", net, period=1 / 30, align="ceil")
    np.testing.assert_array_equal(s.times, t)
    np.testing.assert_array_equal(s.values, np.stack(frames))
    np.testing.assert_array_equal(s.taken, np.stack(ages))
    a, b = po.Tracker(net, s.layout), po.Tracker(net, lay)
    for k in range(n):
        ra = a.step(float(s.times[k]), s.values[k], taken_at=s.taken[k])
        rb = b.step(float(t[k]), frames[k], taken_at=ages[k])
        np.testing.assert_array_equal(ra.V, rb.V)


def test_tracker_run_is_the_loop_of_its_steps(tmp_path):
    # Tracker.run(series): the SeriesResult of one step per time stamp (V bit for bit those
    # of a loop of step() over the same frames), the rows each step flagged as `removed`
    # (a 30-sigma PMU value at frame 12), the absent rows as `missing`; plot_series and
    # to_frame take it; a series of another layout is refused
    from pmuse_opt.measurements import measurement_values

    net, V0, lay, ns = _stream_layout()
    n = 40
    rng = np.random.default_rng(3)
    t = np.arange(n) / 30.0
    rows, frames = [], []
    layout_rows = lay.to_frame(net)
    for k in range(n):
        z = measurement_values(net, V0, lay.kind, lay.bus, lay.branch, lay.side)
        z = z + lay.sigma * rng.standard_normal(len(lay))
        if k % 20:
            z[:ns] = np.nan
        if k == 12:
            z[ns] += 30 * lay.sigma[ns]        # the first PMU row
        frames.append(z)
        present = ~np.isnan(z)
        rows.append(layout_rows[present].assign(value=z[present], time=t[k]))
    pd.concat(rows, ignore_index=True).to_csv(tmp_path / "stream.csv", index=False)
    s = po.read_series(tmp_path / "stream.csv", net)
    out = po.Tracker(net, s.layout).run(s)
    ref = po.Tracker(net, lay)
    steps = [ref.step(float(t[k]), frames[k]) for k in range(n)]
    np.testing.assert_array_equal(out.V, np.stack([st.V for st in steps]))
    assert [r.tolist() for r in out.removed] == [np.flatnonzero(st.flagged).tolist()
                                                 for st in steps]
    assert ns in out.removed[12].tolist()
    np.testing.assert_array_equal(out.missing, np.isnan(np.stack(frames)).sum(axis=1))
    assert out.success.all() and len(out.to_frame()) == n * net.n_bus
    assert "cleaned of gross errors" in po.plot_series(out, times=s.times).axes[0].get_title()
    other = po.read_series(tmp_path / "stream.csv", net).layout.subset(np.arange(len(lay) - 2))
    with pytest.raises(MeasurementError, match="the series' layout is not the tracker's"):
        po.Tracker(net, other).run(s)
    with pytest.raises(MeasurementError, match="must be a MeterSeries"):
        po.Tracker(net, s.layout).run(s.values)
