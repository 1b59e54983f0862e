"""Sweep runs: a 2-worker LocalCluster gives the in-process rows row for row, a re-run
skips the recorded runs, a failing run is recorded and does not stop the sweep (a retried
one replaces its row), the report's figures equal the rows', a damaged chunk and an
unreachable scheduler are SweepErrors naming the file or the address."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt import SweepError
from pmuse_opt.crlb import crlb
from pmuse_opt.sweeps import read_rows, run_sweep, sweep_report
from pmuse_opt.sweeps.cli import add_commands
from pmuse_opt.sweeps.run import VOLATILE_FIELDS

SPEC = {"name": "small", "cases": ["case14"], "sigmas": [0.005, 0.02], "seeds": 2,
        "methods": ["curvilinear", "gauss-newton"],
        "placements": [{"name": "scada"}, {"name": "pmu", "pmu": {"every": 4}}],
        "gross_errors": [{"name": "none"}, {"name": "one", "size": 40, "count": 1,
                                            "kinds": ["p_flow"]}]}


def _rows(out):
    df = read_rows(out).to_pandas().drop(columns=list(VOLATILE_FIELDS))
    return df.sort_values("run_id").reset_index(drop=True)


def test_cluster_equals_in_process(tmp_path):
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    a = run_sweep(SPEC, tmp_path / "local", workers=0, progress=False)
    assert a.ran == 32 and a.errors == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        b = run_sweep(SPEC, tmp_path / "dask", client=client, progress=False, chunk_size=15)
    assert b.workers == 2 and b.ran == 32 and len(b.files) == 3
    ra, rb = _rows(tmp_path / "local"), _rows(tmp_path / "dask")
    assert ra.equals(rb)
    assert ra.success.all()
    # the same noise for every method: both converge to the same WLS minimiser
    cost = ra.pivot_table(index=["case", "placement", "sigma", "gross_error", "seed"],
                          columns="method", values="cost")
    np.testing.assert_allclose(cost["curvilinear"], cost["gauss-newton"], rtol=1e-6)


def test_resume_skips_recorded_runs(tmp_path):
    spec = SPEC | {"gross_errors": [{"name": "none"}], "criteria": ["wls", "huber"]}
    first = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (first.ran, first.skipped, first.errors) == (24, 0, 0)
    again = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (again.ran, again.skipped, again.files) == (0, 24, ())
    more = run_sweep(spec | {"seeds": 3}, tmp_path, workers=0, progress=False)
    assert (more.ran, more.skipped) == (12, 24)
    rows = read_rows(tmp_path).to_pandas()
    assert len(rows) == 36 and rows.run_id.is_unique
    assert sorted(rows.seed.unique()) == [0, 1, 2]
    huber = rows[rows.criterion == "huber"]
    assert len(huber) == 12 and (huber.method == "huber").all() and huber.success.all()


def test_failing_run_is_recorded(tmp_path, monkeypatch):
    # what the spec cannot know beforehand (here: the solver raising on one placement)
    # is recorded per run; the spec's own items are refused before (test_spec.py)
    from pmuse_opt.sweeps import run as run_module

    real = run_module.estimate

    def flaky(net, ms, **kw):
        if ms.has_phasor:
            raise po.SolverError("the solver gave up")
        return real(net, ms, **kw)

    monkeypatch.setattr(run_module, "estimate", flaky)
    spec = {"name": "f", "cases": ["case14"], "sigmas": [0.01], "seeds": 2,
            "placements": [{"name": "scada"}, {"name": "pmu", "pmu": [1, 6]}],
            "gross_errors": [{"name": "none"}, {"name": "one", "size": 10, "rows": [3]}]}
    s = run_sweep(spec, tmp_path, workers=0, progress=False)
    rows = read_rows(tmp_path).to_pandas()
    assert (s.ran, s.errors) == (8, 4) and len(rows) == 8
    bad = rows[rows.placement == "pmu"]
    assert (bad.status == "error").all()
    assert bad.error.str.startswith("SolverError: the solver gave up").all()
    good = rows[rows.placement == "scada"]
    assert (good.status == "ok").all() and good.success.all()
    # retry_errors re-runs exactly the failed ones; their new rows replace the error rows
    monkeypatch.setattr(run_module, "estimate", real)
    s2 = run_sweep(spec, tmp_path, workers=0, progress=False, retry_errors=True)
    assert (s2.ran, s2.errors, s2.skipped) == (4, 0, 4)
    rows = read_rows(tmp_path).to_pandas()
    assert len(rows) == 8 and rows.run_id.is_unique and (rows.status == "ok").all()
    rep = sweep_report(tmp_path, write=False)
    assert rep.table.runs.sum() == 8 and rep.table.errors.sum() == 0


def test_report_and_cli(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('name = "c"\ncases = ["case14"]\nsigmas = [0.01, 0.03]\nseeds = 4\n'
                    'methods = ["gauss-newton"]\n')
    parser = argparse.ArgumentParser(prog="pmuse")
    add_commands(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "out"
    args = parser.parse_args(["sweep", str(spec), "--out", str(out), "--workers", "0",
                              "--no-progress"])
    assert args.func(args) == 0
    assert "8 runs: 0 already recorded, 8 run" in capsys.readouterr().out
    args = parser.parse_args(["sweep-report", str(out)])
    assert args.func(args) == 0
    assert "| case14 | scada | none | 0.01 | gauss-newton | wls | 4 | 0 | 100%" in \
        capsys.readouterr().out
    assert (out / "report.md").is_file() and (out / "error_vs_sigma.png").is_file()
    rep = sweep_report(out, plots=False, write=False)
    rows = read_rows(out).to_pandas()
    for sigma, g in rows.groupby("sigma"):
        t = rep.table[rep.table.sigma == sigma].iloc[0]
        np.testing.assert_allclose(t.mse, g.sq_error.mean(), rtol=1e-12)
        np.testing.assert_allclose(t.mse_ratio, g.sq_error.mean() / g.crlb_trace.iloc[0],
                                   rtol=1e-12)
        np.testing.assert_allclose(
            t.cv_ratio, 1 + (g.sq_error - g.sq_error_linear).mean() / g.crlb_trace.iloc[0],
            rtol=1e-12)
        # first order: the estimate's error and its linear part agree to O(sigma)
        assert np.all(np.abs(g.sq_error / g.sq_error_linear - 1) < 30 * sigma)
    # the row's bound is the library's bound of that measurement set
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01)
    np.testing.assert_allclose(rows[rows.sigma == 0.01].crlb_trace.iloc[0],
                               crlb(net, ms, pf.V).trace, rtol=1e-12)


def test_older_chunks_without_a_column_are_read(tmp_path):
    import pyarrow.parquet as pq

    run_sweep(SPEC | {"seeds": 1, "gross_errors": [{"name": "none"}]}, tmp_path, workers=0,
              progress=False)
    part = tmp_path / "runs" / "part-00000.parquet"
    pq.write_table(pq.read_table(part).drop_columns(["sq_error_linear"]), part)
    rows = read_rows(tmp_path).to_pandas()
    assert len(rows) == 8 and rows.sq_error_linear.isna().all() and rows.sq_error.notna().all()


def test_runner_arguments_are_checked(tmp_path):
    with pytest.raises(SweepError, match="`workers`"):
        run_sweep(SPEC, tmp_path, workers=-1)
    with pytest.raises(SweepError, match="at most one"):
        run_sweep(SPEC, tmp_path, workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(SweepError, match="`chunk_size`"):
        run_sweep(SPEC, tmp_path, workers=0, chunk_size=0)
    with pytest.raises(SweepError, match="holds no recorded runs"):
        sweep_report(tmp_path)
    # a SweepSpec made by hand bypasses load_spec: its repeated runs are still refused
    import dataclasses

    from pmuse_opt.sweeps import load_spec

    spec = dataclasses.replace(load_spec(SPEC), sigmas=(0.005, 0.005))
    with pytest.raises(SweepError, match="repeats runs"):
        run_sweep(spec, tmp_path, workers=0, progress=False)


# ---------------------------------------------------------------------- damaged chunks
SMALL = {"name": "small", "cases": ["case14"], "sigmas": [0.01], "seeds": 3,
         "methods": ["gauss-newton"]}


def _damage(path, how):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if how == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif how == "not-parquet":
        path.write_text("run_id,status\nabc,ok\n")
    elif how == "empty":
        path.write_bytes(b"")
    else:  # a Parquet file whose `seed` column is text: the cast to the row schema fails
        t = pq.read_table(path)
        t = t.set_column(t.column_names.index("seed"), "seed", pa.array(["x"] * t.num_rows))
        pq.write_table(t, path)


@pytest.mark.parametrize("how", ["truncated", "not-parquet", "empty", "wrong-type"])
def test_damaged_chunk_is_a_sweep_error_naming_the_file(tmp_path, how, capsys):
    from pmuse_opt.cli import main

    out = tmp_path / "out"
    first = run_sweep(SMALL, out, workers=0, progress=False, chunk_size=1)
    assert first.ran == 3 and len(first.files) == 3
    part = out / "runs" / "part-00000.parquet"
    _damage(part, how)
    for call in (lambda: run_sweep(SMALL, out, workers=0, progress=False),
                 lambda: read_rows(out), lambda: sweep_report(out, write=False)):
        with pytest.raises(SweepError, match="part-00000.parquet") as info:
            call()
        assert "Delete it and run `pmuse sweep` again" in str(info.value)
    # the command line prints the message, no traceback, and exits with 2
    spec = tmp_path / "s.toml"
    spec.write_text('name = "small"\ncases = ["case14"]\nsigmas = [0.01]\nseeds = 3\n'
                    'methods = ["gauss-newton"]\n')
    capsys.readouterr()
    for argv in (["sweep", str(spec), "--out", str(out), "--workers", "0", "--no-progress"],
                 ["sweep-report", str(out), "--no-plots"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"pmuse {argv[0]}: error: the chunk ") and "part-00000" in err
        assert "Traceback" not in err
    # doing what the message says recomputes exactly the lost run, in a new chunk
    part.unlink()
    again = run_sweep(SMALL, out, workers=0, progress=False, chunk_size=1)
    assert (again.ran, again.skipped) == (1, 2)
    assert [p.rsplit("/", 1)[1] for p in again.files] == ["part-00003.parquet"]
    rows = read_rows(out).to_pandas()
    assert len(rows) == 3 and rows.run_id.is_unique and (rows.status == "ok").all()
    assert sorted(rows.seed) == [0, 1, 2]


# ---------------------------------------------------------------------- the scheduler
def _closed_port() -> int:
    import socket

    with socket.socket() as s:  # a port nothing listens on once the socket is closed
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_a_sweep_error(tmp_path, capsys):
    pytest.importorskip("distributed")
    from pmuse_opt.cli import main
    from pmuse_opt.sweeps.run import CONNECT_TIMEOUT

    assert 0 < CONNECT_TIMEOUT <= 10  # distributed's own default is 30 s
    address = f"tcp://127.0.0.1:{_closed_port()}"
    with pytest.raises(SweepError, match=f"`scheduler` '{address}' did not answer within 1 s"):
        run_sweep(SMALL, tmp_path / "a", scheduler=address, connect_timeout=1, progress=False)
    assert not (tmp_path / "a" / "runs").exists()
    spec = tmp_path / "s.toml"
    spec.write_text('name = "small"\ncases = ["case14"]\nsigmas = [0.01]\nseeds = 1\n')
    assert main(["sweep", str(spec), "--out", str(tmp_path / "b"), "--scheduler", address,
                 "--connect-timeout", "0.5", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"'{address}' did not answer within 0.5 s" in err and "Traceback" not in err
    for bad in (0, -1, float("nan"), "5", True, 1e12):   # 1e12: OverflowError before
        with pytest.raises(SweepError, match="`connect_timeout`"):
            run_sweep(SMALL, tmp_path / "c", scheduler=address, connect_timeout=bad)


def test_a_closed_client_is_a_sweep_error_before_any_run(tmp_path):
    """A Client used after its ``with`` block (as ``Estimator.series`` now refuses one):
    a bare ``KeyError: 'workers'`` escaped from ``scheduler_info`` after the spec was
    loaded and ``spec.json`` written; now a SweepError before anything is written."""
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            pass
        with pytest.raises(SweepError, match="not running"):
            run_sweep(SMALL, tmp_path / "a", client=client, progress=False)
    assert not (tmp_path / "a").exists()


def test_the_latest_chunk_wins_in_number_order(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    run_sweep(SMALL | {"seeds": 1}, tmp_path, workers=0, progress=False)
    runs = tmp_path / "runs"
    t = pq.read_table(runs / "part-00000.parquet")
    (runs / "part-00000.parquet").unlink()
    col = t.column_names.index("status")
    pq.write_table(t.set_column(col, "status", pa.array(["error"])), runs / "part-99999.parquet")
    pq.write_table(t, runs / "part-100000.parquet")  # after 99999 by number, not by name
    rows = read_rows(tmp_path).to_pandas()
    assert len(rows) == 1 and rows.status.iloc[0] == "ok"
    more = run_sweep(SMALL | {"seeds": 2}, tmp_path, workers=0, progress=False)
    assert more.ran == 1 and more.files[0].endswith("part-100001.parquet")
