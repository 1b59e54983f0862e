"""The `pmuse` command line."""

import subprocess
import sys

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.cli import main


def test_estimate_prints_table_and_summary(capsys):
    rc = main(["estimate", "case14", "--pmu", "1,6", "--sigma", "0", "--rows", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "method      curvilinear" in out and "... 11 more buses" in out
    err = float(out.split("max |dV|")[1].split()[0])
    assert err < 1e-8   # exact data: the estimate is the power-flow state


def test_bad_case_is_a_clean_error(capsys):
    assert main(["estimate", "case31"]) == 2
    assert "no case named 'case31'" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["estimate", "crosscheck", "reproduce", "observability", "sweep",
                                 "sweep-report",
                                 "place-pmus"])
def test_every_command_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0 and "usage: pmuse " + cmd in capsys.readouterr().out


def test_help_through_the_module_entry_point():
    """One run through ``python -m pmuse_opt.cli`` (the others run in-process: each
    subprocess pays the package import, ~4.5 s)."""
    proc = subprocess.run([sys.executable, "-m", "pmuse_opt.cli", "estimate", "--help"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: pmuse estimate" in proc.stdout


def test_crosscheck_table(capsys):
    assert main(["crosscheck", "case14", "--pmu", "1", "--iterations", "2"]) == 0
    out = capsys.readouterr().out
    assert "trust-region" in out and "eq5-literal" in out
    rows = [line.split() for line in out.splitlines() if line.startswith("tikhonov")]
    assert {r[1] for r in rows} >= {"CLARABEL", "OSQP"}
    # columns: formulation, solver, max abs dev, max rel dev: the QP matches (8) closely
    assert all(float(r[3]) < 1e-8 for r in rows if r[1] in ("CLARABEL", "OSQP"))


def test_crosscheck_default_pmus_not_in_a_users_case_say_they_are_the_default(capsys,
                                                                              tmp_path):
    """The default --pmu is the paper's IEEE 30 set; on a case without bus 1 the error said
    only that bus 1 is not a bus of the case."""
    from pypower.api import case9

    c = case9()
    for table, cols in (("bus", [0]), ("gen", [0]), ("branch", [0, 1])):
        c[table][:, cols] += 10
    path = tmp_path / "mine.m"
    lines = ["function mpc = mine", "mpc.version = '2';", "mpc.baseMVA = 100;"]
    for table in ("bus", "gen", "branch"):
        lines += [f"mpc.{table} = ["] + [" ".join(repr(float(v)) for v in row) + ";"
                                           for row in c[table]] + ["];"]
    path.write_text("\n".join(lines) + "\n")
    assert main(["crosscheck", str(path), "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "--pmu was not given, and its default is the paper's IEEE 30 set 1,10,12,27" in err
    assert main(["crosscheck", str(path), "--iterations", "1", "--pmu", "11"]) == 0
    # a --pmu given by the user is not called the default
    assert main(["crosscheck", str(path), "--iterations", "1", "--pmu", "1,11"]) == 2
    err = capsys.readouterr().err
    assert "`PMU bus` 1 is not a bus" in err and "--pmu was not given" not in err


def test_bad_data_is_found_and_named(capsys):
    """A 25-sigma error on p_inj at bus 13 of case30: the one removed measurement."""
    rc = main(["estimate", "case30", "--pmu", "1,10,12,27", "--inject", "12:25",
               "--bad-data", "--rows", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "bad data: 1 measurement(s) removed" in out
    assert "removed p_inj at bus 13: normalised residual" in out


def test_robust_criterion_rejects_the_gross_error(capsys):
    rc = main(["estimate", "case30", "--criterion", "lav", "--inject", "12:25", "--rows", "1"])
    out = capsys.readouterr().out
    assert rc == 0 and "method      lav" in out
    assert "rejected by the robust fit: p_inj at bus 13" in out


def test_a_method_that_does_not_minimise_the_criterion_is_refused(capsys):
    assert main(["estimate", "case14", "--criterion", "lav", "--method", "gauss-newton"]) == 2
    assert "does not minimise criterion 'lav'" in capsys.readouterr().err


def test_observability_names_the_buses_and_restores(capsys):
    """Dropping every meter at buses 5-8 of case30 leaves bus 7 undetermined: its only
    links are the branches 6-7 and 5-7, whose flows were metered at 5, 6 and 7."""
    rc = main(["observability", "case30", "--drop", "5,6,7,8", "--restore"])
    out = capsys.readouterr().out
    assert rc == 1
    assert "unobservable buses: 7" in out
    assert "p_inj at bus 7" in out and "deficiency 2 -> 0" in out


def _meter_file(tmp_path, drop):
    import pmuse_opt as po
    net = po.load_case("case30")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", rng=0)
    path = tmp_path / "meters.csv"
    (ms.drop_buses(net, drop) if drop else ms).to_frame(net).to_csv(path, index=False)
    return str(path)


def test_observability_of_a_meter_file(tmp_path, capsys):
    """The same drop as above, written to a file and read back: the same verdict."""
    path = _meter_file(tmp_path, [5, 6, 7, 8])
    rc = main(["observability", "case30", "--measurements", path])
    out = capsys.readouterr().out
    assert rc == 1 and "unobservable buses: 7" in out and f"from {path}" in out
    assert main(["observability", "case30", "--measurements", _meter_file(tmp_path, [])]) == 0
    assert main(["observability", "case30", "--measurements", path, "--pmu", "1"]) == 2
    assert "--pmu is for synthesised meters" in capsys.readouterr().err


def test_an_unobservable_meter_file_prints_the_report(tmp_path, capsys):
    path = _meter_file(tmp_path, [5, 6, 7, 8])
    rc = main(["estimate", "case30", "--measurements", path])
    err = capsys.readouterr().err
    assert rc == 2
    assert "do not determine the state" in err and "unobservable buses: 7" in err
    assert f"pmuse observability case30 --measurements {path} --restore" in err


def test_the_fit_line_says_when_a_file_does_not_fit(tmp_path, capsys):
    # the same meters, once as written and once with every power's sign flipped (a load
    # convention): the chi-square test of the fit tells them apart
    import pandas as pd

    good = _meter_file(tmp_path, [])
    flipped = str(tmp_path / "flipped.csv")
    df = pd.read_csv(good)
    powers = df.kind.isin(["p_inj", "q_inj", "p_flow", "q_flow"])
    df.loc[powers, "value"] *= -1
    df.to_csv(flipped, index=False)
    assert main(["estimate", "case30", "--measurements", good]) == 0
    assert "consistent with the sigmas" in capsys.readouterr().out
    main(["estimate", "case30", "--measurements", flipped])
    assert "a gross error, or meters in other units or sign" in capsys.readouterr().out


def test_place_pmus_prints_the_optimum(capsys):
    assert main(["place-pmus", "case14", "--zero-injection", "no"]) == 0
    out = capsys.readouterr().out
    assert "case14: 4 PMUs" in out


def test_fit_line_leaves_out_precise_rows(tmp_path, capsys):
    # zero injections with sigma 1e-16 in a meter file are constraints: the fit line's
    # ||eps||^2 counted their rounding over sigma (2 922 instead of 164 on 195 degrees of
    # freedom: 'a gross error')
    import numpy as np

    import pmuse_opt as po
    from tests.test_baddata import _pypower_chi_square

    net = po.load_case("case30")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=1,
                       zero_injection=True, zero_injection_sigma=1e-16)
    path = str(tmp_path / "meters.csv")
    ms.to_frame(net).to_csv(path, index=False)
    assert main(["estimate", "case30", "--measurements", path, "--rows", "1"]) == 0
    out = capsys.readouterr().out
    J = float(out.split("||eps||^2 = ")[1].split()[0])
    ms_read = po.read_measurements(path, net)
    res = po.estimate(net, ms_read)
    precise = np.flatnonzero(ms_read.source == "pseudo")
    assert abs(J - _pypower_chi_square("case30", ms_read, res.V, precise)) < 1e-3 * J
    assert "consistent with the sigmas" in out


def test_a_removed_flow_meter_is_named_by_its_end_buses(capsys):
    """The branch-table row of a flow meter is 0-based; the report names its ends by bus id
    as the case file writes them (pypower's case30 branch table the reference)."""
    from pypower.api import case30

    net = po.load_case("case30")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", pmu=[1, 10, 12, 27])
    row = int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == 20) & (ms.side == "from"))[0])
    rc = main(["estimate", "case30", "--pmu", "1,10,12,27", "--inject", f"{row}:30",
               "--bad-data", "--rows", "1"])
    out = capsys.readouterr().out
    f, t = (int(b) for b in case30()["branch"][20, :2])
    assert rc == 0
    assert f"removed p_flow on branch 20 (from), bus {f} -> {t}: normalised residual" in out
    assert f"({ms.describe(row)}, bus {f} -> {t})" in out  # the injection line


def test_fit_line_counts_dependent_precise_rows_once(tmp_path, capsys):
    # PMUs at 1, 2, 6, 9 of case14 at sigma 1e-6 are precise rows (1e4 times the median
    # weight), 36 of rank 26 (pypower's makeYbus in tests/test_baddata_own_inputs.py): the
    # dof is (m - 36) - (2N - 26) = 120, as identify_bad_data's, not m - 2N = 130
    from tests.test_baddata_own_inputs import SIGMA, _phasor_rank

    net = po.load_case("case14")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", pmu=(1, 2, 6, 9),
                       sigma=SIGMA, rng=0)
    path = str(tmp_path / "meters.csv")
    ms.to_frame(net).to_csv(path, index=False)
    assert main(["estimate", "case14", "--measurements", path, "--rows", "1"]) == 0
    out = capsys.readouterr().out
    ms_read = po.read_measurements(path, net)
    p = int(np.count_nonzero(ms_read.sigma < 1e-4))
    dof = (len(ms_read) - p) - (2 * net.n_bus - _phasor_rank(ms_read))
    assert dof == 120
    assert f"on {dof} degrees of freedom" in out


def test_a_meter_file_without_the_schema_is_named(tmp_path, capsys):
    """An empty file, a missing column: the error names the file, not ``source`` (the
    Python parameter, and a column of the schema)."""
    empty = tmp_path / "empty.csv"
    empty.write_text("kind,bus,value,sigma,unit\n")
    assert main(["estimate", "case14", "--measurements", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "empty.csv holds no measurement" in err and "`source`" not in err
    short = tmp_path / "short.csv"
    short.write_text("kind,bus,value,unit\np_inj,2,-21.7,MW\n")
    assert main(["observability", "case14", "--measurements", str(short)]) == 2
    err = capsys.readouterr().err
    assert "short.csv has no column `sigma` (required)" in err and "`source`" not in err


@pytest.mark.parametrize("k", ["nan", "inf", "-inf"])
def test_inject_refuses_a_non_finite_size_before_any_work(k, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "case14", "--inject", f"3:{k}"])
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert "--inject: expected ROW:K with a finite K" in captured.err
    assert "injected" not in captured.out


def test_inject_refuses_a_zero_injection_pseudo_measurement(capsys):
    """25 sigma of a zero injection (sigma 1e-10) is 2.5e-9 p.u.: no gross error, and
    --bad-data found nothing; refused as the sweep specs refuse it."""
    net = po.load_case("case14")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", zero_injection=True, rng=0)
    row = int(np.flatnonzero(ms.source == "pseudo")[0])
    assert ms.sigma[row] < 1e-8
    rc = main(["estimate", "case14", "--zero-injection", "--inject", f"{row}:25", "--bad-data"])
    captured = capsys.readouterr()
    assert rc == 2 and "injected" not in captured.out
    assert f"--inject row {row} is a zero-injection pseudo-measurement" in captured.err


def test_series_command_estimates_each_time_stamp(tmp_path, capsys):
    # exact readings of case14 at three time stamps, one reading missing at the second, a
    # critical one at the third on a sparse layout: the truth (pypower) where observable,
    # status -5 and exit code 1 where not; the table and the note of `pmuse estimate`
    import pandas as pd

    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    full = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01)
    fr = full.to_frame(net)
    day = pd.concat([fr.assign(time=0.0), fr.assign(time=60.0).drop(index=[3])])
    day.to_csv(tmp_path / "day.csv", index=False)
    out = tmp_path / "res" / "series.parquet"
    rc = main(["series", "case14", "--measurements", str(tmp_path / "day.csv"),
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "read 2 time stamps x 122 meters" in text and "1 readings missing" in text
    table = pd.read_parquet(out)
    assert list(table.columns) == ["snapshot", "time", "bus", "vm", "va_deg", "success", "cost",
                                   "status", "missing", "p_value"]
    np.testing.assert_array_equal(table.groupby("snapshot")["missing"].first(), [0, 1])
    np.testing.assert_allclose(table["vm"].to_numpy(), np.tile(np.abs(V), 2), atol=1e-8)
    np.testing.assert_allclose(table["va_deg"].to_numpy(),
                               np.tile(np.rad2deg(np.angle(V)), 2), atol=1e-6)
    np.testing.assert_array_equal(table["time"].unique(), [0.0, 60.0])
    # a sparse layout whose critical reading is missing at the second time stamp
    rng = np.random.default_rng(3)
    rng.random(len(full))                  # the first draw is unobservable as a whole
    sparse = full.subset(rng.random(len(full)) < 0.35)
    c = int(po.check_observability(net, sparse).critical[0])
    fs = sparse.to_frame(net)
    pd.concat([fs.assign(time=0.0), fs.assign(time=1.0).drop(index=[c])]).to_csv(
        tmp_path / "sparse.csv", index=False)
    rc = main(["series", "case14", "--measurements", str(tmp_path / "sparse.csv")])
    text = capsys.readouterr().out
    assert rc == 1 and "1 of 2 snapshots estimated (1 not observable" in text
    assert main(["estimate", "case14", "--measurements", str(tmp_path / "day.csv"),
                 "--rows", "1"]) == 0
    assert "has 2 time stamps" in capsys.readouterr().err
    assert main(["series", "case14", "--measurements", str(tmp_path / "day.csv"),
                 "--out", str(tmp_path)]) == 2


def test_series_command_with_date_times(tmp_path, capsys):
    import pandas as pd

    net = po.load_case("case14")
    fr = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.0,
                       record_sigma=0.01).to_frame(net)
    pd.concat([fr.assign(time="2016-07-01T12:00:00"), fr.assign(time="2016-07-01T13:00:00")]
              ).to_csv(tmp_path / "d.csv", index=False)
    out = tmp_path / "d.parquet"
    assert main(["series", "case14", "--measurements", str(tmp_path / "d.csv"),
                 "--out", str(out), "--plot", str(tmp_path / "d.png")]) == 0
    assert (tmp_path / "d.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "2016-07-01T13:00:00+00:00    True" in text and "fit p" in text
    assert main(["estimate", "case14", "--measurements", str(tmp_path / "d.csv"),
                 "--rows", "1"]) == 0      # the note gives the date-times, not Unix seconds
    assert ("2 time stamps (2016-07-01T12:00:00+00:00 .. 2016-07-01T13:00:00+00:00)"
            in capsys.readouterr().err)
    t = pd.read_parquet(out)["time"]
    assert str(t.dtype) == "datetime64[ns, UTC]"
    assert list(t.unique().astype(str)) == ["2016-07-01 12:00:00+00:00", "2016-07-01 13:00:00+00:00"]


def test_series_period_aligns_jittered_readings(tmp_path, capsys):
    # two scans of case14 whose readings arrive up to 0.3 s around 0 and 60 s: --period 2
    # (or 2s) gives the two snapshots and their truth (pypower); without it a snapshot per
    # stamp; a bad period is named before any work
    import pandas as pd

    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    fr = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).to_frame(net)
    rng = np.random.default_rng(1)
    day = pd.concat([fr.assign(time=t + rng.uniform(-0.3, 0.3, len(fr))) for t in (0.0, 60.0)])
    day.to_csv(tmp_path / "jitter.csv", index=False)
    for period in ("2", "2s"):
        out = tmp_path / f"j{period}.parquet"
        assert main(["series", "case14", "--measurements", str(tmp_path / "jitter.csv"),
                     "--period", period, "--out", str(out)]) == 0
        assert "read 2 time stamps x 122 meters" in capsys.readouterr().out
        table = pd.read_parquet(out)
        np.testing.assert_array_equal(table["time"].unique(), [0.0, 60.0])
        np.testing.assert_allclose(table["vm"].to_numpy(), np.tile(np.abs(V), 2), atol=1e-8)
    main(["series", "case14", "--measurements", str(tmp_path / "jitter.csv"), "--rows", "1"])
    assert f"read {2 * len(fr)} time stamps" in capsys.readouterr().out
    assert main(["series", "case14", "--measurements", str(tmp_path / "jitter.csv"),
                 "--period", "0"]) == 2
    assert "`period` must be a positive number" in capsys.readouterr().err


def _case30_leaf_outage():
    """case30, its power flow, its exact SCADA file rows and the mask of the rows that see
    leaf bus 26 (its meters, line 25-26's flows, bus 25's injections)."""
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    fr = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).to_frame(net)
    sees = (fr["bus"].isin([25, 26]) & fr["kind"].isin(["p_inj", "q_inj"])) | \
        (fr["bus"] == 26) | fr["from_bus"].eq(26) | fr["to_bus"].eq(26)
    return net, V, fr, sees.fillna(False).astype(bool)   # nullable Int64's NA rows: False


def test_series_partial_estimates_around_a_leaf_outage(tmp_path, capsys):
    # case30's exact readings, the second time stamp without every row that sees leaf bus
    # 26: --partial estimates it (pypower's truth elsewhere, NaN at bus 26 in --out);
    # without it that snapshot is not observable and the exit code 1
    import pandas as pd

    net, V, fr, sees = _case30_leaf_outage()
    pd.concat([fr.assign(time=0.0), fr[~sees].assign(time=1.0)]).to_csv(
        tmp_path / "outage.csv", index=False)
    args = ["series", "case30", "--measurements", str(tmp_path / "outage.csv")]
    assert main(args) == 1
    assert "1 of 2 snapshots estimated (1 not observable" in capsys.readouterr().out
    assert main(args + ["--partial", "--std", "--out", str(tmp_path / "p.parquet"),
                        "--branches", str(tmp_path / "flows" / "b.parquet")]) == 0
    assert "1 of them partly: 1 bus estimates left out" in capsys.readouterr().out
    flows = pd.read_parquet(tmp_path / "flows" / "b.parquet")   # NaN on line 25-26 alone
    gap = flows["p_from_mw"].isna()
    assert flows.loc[gap, ["snapshot", "from_bus", "to_bus"]].values.tolist() == [[1, 25, 26]]
    table = pd.read_parquet(tmp_path / "p.parquet")
    gap = table["vm"].isna()
    np.testing.assert_array_equal(table["vm_std"].isna(), gap)   # --std: NaN at bus 26 alone
    assert gap.sum() == 1 and table.loc[gap, ["snapshot", "bus"]].values.tolist() == [[1, 26]]
    np.testing.assert_allclose(table["vm"][~gap], np.tile(np.abs(V), 2)[~gap.to_numpy()],
                               atol=1e-8)


def test_series_bad_data_removes_a_gross_error(tmp_path, capsys):
    # case14, three noisy time stamps, the second with +4 p.u. (400 MW) on bus 4's injection
    # (a unit mistake): --bad-data removes it there alone and the table says so
    import pandas as pd

    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    fr = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).to_frame(net)
    blocks = []
    for t in range(3):
        b = fr.assign(time=float(t))
        b["value"] = b["value"].astype(float) + 0.01 * np.random.default_rng(t).standard_normal(
            len(b))
        if t == 1:
            b.loc[(b["kind"] == "p_inj") & (b["bus"] == 4).fillna(False), "value"] += 4.0
        blocks.append(b)
    pd.concat(blocks).to_csv(tmp_path / "bad.csv", index=False)
    out = tmp_path / "b.parquet"
    assert main(["series", "case14", "--measurements", str(tmp_path / "bad.csv"), "--bad-data",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gross errors removed in 1 snapshots" in text and "1: p_inj at bus 4" in text
    table = pd.read_parquet(out)
    assert table.groupby("snapshot")["removed"].first().tolist() == [0, 1, 0]
    assert table.groupby("snapshot")["p_value"].first().min() > 0.01


def test_estimate_partial_names_the_buses_left_out(tmp_path, capsys):
    # a meter file of case30 without every row that sees leaf bus 26: refused (exit 2,
    # NotObservableError) without --partial; with it the other buses (pypower's truth) in
    # the tables, bus 26 named and NaN
    import pandas as pd

    net, V, fr, sees = _case30_leaf_outage()
    fr[~sees].to_csv(tmp_path / "m.csv", index=False)
    args = ["estimate", "case30", "--measurements", str(tmp_path / "m.csv")]
    assert main(args) == 2
    assert "unobservable bus" in capsys.readouterr().err
    assert main(args + ["--partial", "--out", str(tmp_path / "o")]) == 0
    assert "partial: 1 bus(es) the meters do not determine" in capsys.readouterr().out
    buses = pd.read_csv(tmp_path / "o" / "buses.csv")
    gap = buses["vm"].isna()
    assert buses.loc[gap, "bus"].tolist() == [26]
    np.testing.assert_allclose(buses.loc[~gap, "vm"], np.abs(V)[~gap.to_numpy()], atol=1e-8)
    assert main(args + ["--partial", "--bad-data"]) == 2
    assert main(["series", "case30", "--measurements", str(tmp_path / "m.csv"),
                 "--deviation"]) == 2
    assert "--deviation draws the --plot" in capsys.readouterr().err


def test_series_out_is_checked_before_any_work(tmp_path, capsys, monkeypatch):
    # --out under a file, or blank, was a bare FileExistsError / FileNotFoundError after the
    # whole series; "~/..." made a literal ./~ directory while pandas wrote to the home one
    import pandas as pd

    net = po.load_case("case14")
    fr = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.0,
                       record_sigma=0.01).to_frame(net)
    day = tmp_path / "day.csv"
    pd.concat([fr.assign(time=0.0), fr.assign(time=60.0)]).to_csv(day, index=False)
    (tmp_path / "afile").write_text("")
    for out, why in ((tmp_path / "afile" / "s.parquet", "is a file"),
                     (tmp_path / "afile" / "sub" / "s.parquet", "is a file"),
                     ("", "must name a file")):
        rc = main(["series", "case14", "--measurements", str(day), "--out", str(out)])
        captured = capsys.readouterr()
        assert rc == 2 and why in captured.err and "time stamps" not in captured.out
    home, cwd = tmp_path / "home", tmp_path / "cwd"
    home.mkdir()
    cwd.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(cwd)
    assert main(["series", "case14", "--measurements", str(day), "--out",
                 "~/res/s.parquet"]) == 0
    assert len(pd.read_parquet(home / "res" / "s.parquet")) == 2 * net.n_bus
    assert list(cwd.iterdir()) == []


def test_series_prints_unix_time_stamps_apart(tmp_path, capsys):
    # Unix times a minute apart were both printed 1.76662e+09 (`:g`), in the table, the
    # note of `pmuse estimate` and MeterSeries' repr
    import pandas as pd

    net = po.load_case("case14")
    fr = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.0,
                       record_sigma=0.01).to_frame(net)
    t0 = 1766620800.0
    day = tmp_path / "day.csv"
    pd.concat([fr.assign(time=t0), fr.assign(time=t0 + 60.0)]).to_csv(day, index=False)
    assert main(["series", "case14", "--measurements", str(day)]) == 0
    rows = capsys.readouterr().out.splitlines()[2:4]
    assert [r.split()[0] for r in rows] == ["1766620800", "1766620860"]
    assert main(["estimate", "case14", "--measurements", str(day), "--rows", "1"]) == 0
    assert "2 time stamps (1766620800 .. 1766620860 s)" in capsys.readouterr().err
    assert "t = 1766620800 .. 1766620860 s" in repr(po.read_series(day, net))
