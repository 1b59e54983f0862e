"""Review of ``Estimator.series`` on Dask and of the ActivSg2000 example's ``run``.

References: one-shot ``pmuse_opt.estimate`` calls from the same start (each chunk's first
snapshot from flat), the power-flow truth, and plain sockets standing in for a port that
is not a Dask scheduler's."""

from __future__ import annotations

import socket
import threading

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import CaseError, SolverError
from pmuse_opt.estimator import Estimator

SIGMA = 0.01


@pytest.fixture(scope="module")
def c14():
    net = po.load_case("case14")
    return net, po.solve_power_flow(net).V


def _values(net, V, T):
    sets = [po.synthesize(net, V, "scada", sigma=SIGMA, rng=40 + t) for t in range(T)]
    return sets[0], np.stack([s.value for s in sets])


def test_a_port_that_accepts_but_does_not_speak_dask_is_refused_within_the_timeout(c14):
    """The dashboard's port given for the scheduler's (``tcp://host:8787``), or any port
    whose service accepts the connection and waits: ``distributed.Client(address,
    timeout=2)`` bounds the TCP connect only and waited for Dask's handshake for ever
    (over 100 s measured, the series never returned); now a SolverError within the
    timeout, naming the address."""
    net, V = c14
    lay, values = _values(net, V, 2)
    est = Estimator(net, lay)
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    accepted = []

    def accept():  # accepts and says nothing, as an HTTP server waiting for a request
        try:
            while True:
                accepted.append(server.accept()[0])
        except OSError:
            pass

    threading.Thread(target=accept, daemon=True).start()
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    outcome = []

    def call():
        try:
            est.series(values, scheduler=address, connect_timeout=1)
            outcome.append(None)
        except Exception as exc:  # noqa: BLE001 - inspected below
            outcome.append(exc)

    caller = threading.Thread(target=call, daemon=True)
    caller.start()
    caller.join(10)   # the bound: a hung handshake is still alive after it
    server.close()
    for conn in accepted:   # lets a hung handshake end (the old code's thread)
        conn.close()
    assert not caller.is_alive(), "series waited for the handshake beyond its timeout"
    assert isinstance(outcome[0], SolverError) and address in str(outcome[0])
    assert "handshake" in str(outcome[0])


def test_a_scheduler_without_workers_is_a_solver_error(c14):
    """A scheduler none of whose workers has joined: distributed's builtin TimeoutError
    ('No valid workers found') escaped from the scatter; now a SolverError that says so."""
    from distributed import Client, LocalCluster

    net, V = c14
    lay, values = _values(net, V, 2)
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster, \
            Client(cluster, timeout=1) as client:
        with pytest.raises(SolverError, match="has no worker"):
            Estimator(net, lay).series(values, scheduler=client)


@pytest.mark.parametrize("x0", ["warm", "flat"])
def test_dask_chunks_equal_one_shot_estimates_in_order_with_a_failed_snapshot(c14, x0):
    """T = 7 snapshots, snapshot 3 a dropped frame (zeros: success False, status -4), in
    chunks of 1, T-1, T, T+3 and 3 (T not divisible): every other snapshot equals a one-shot
    ``po.estimate`` from the same start (flat at each chunk's first snapshot and after the
    failed one), in the snapshots' order; the failure is reported for snapshot 3 only."""
    from distributed import Client, LocalCluster

    net, V = c14
    lay, values = _values(net, V, 7)
    values[3] = 0.0
    T = len(values)
    sig = lay.sigma * np.linspace(1.0, 3.0, T)[:, None]   # per snapshot: 1x .. 3x
    est = Estimator(net, lay)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        runs = {c: est.series(values, sig, x0=x0, scheduler=client, chunk=c)
                for c in (1, T - 1, T, T + 3, 3)}
    for c, res in runs.items():
        assert res.V.shape == (T, net.n_bus)
        assert res.success.tolist() == [t != 3 for t in range(T)], c
        assert res.status[3] == -4
        for t in range(T):
            if t == 3:
                continue
            first = t % c == 0 or t == 4 or x0 == "flat"
            ref = po.estimate(net, lay.replace(value=values[t], sigma=sig[t]),
                              x0="flat" if first else res.V[t - 1])
            np.testing.assert_allclose(res.V[t], ref.V, rtol=0, atol=1e-8)
            assert abs(res.cost[t] - ref.cost) <= 1e-8 * ref.cost
    # and near the truth: noise 1-3 x 0.01 p.u. on full SCADA of case14
    assert np.abs(runs[3].V[[0, 1, 2, 4, 5, 6]] - V).max() < 0.05


def test_activsg_run_refuses_a_chunk_without_a_scheduler_before_any_work(tmp_path):
    """``run(chunk=24)`` without a scheduler: ``series`` refuses such a chunk, ``run``
    dropped it silently (after the case, the table and the power flows); now a
    CaseError before any of them (no cache file written)."""
    from examples import activsg2000_year as ay

    with pytest.raises(CaseError, match="`chunk` needs a `scheduler`"):
        ay.run(hours=2, chunk=24, cache_dir=str(tmp_path))
    with pytest.raises(CaseError, match="`chunk` must be a positive integer"):
        ay.run(hours=2, chunk=0, scheduler="tcp://127.0.0.1:9", cache_dir=str(tmp_path))
    assert not any(tmp_path.iterdir())   # no power flow ran: no cache file


def test_a_closed_client_is_a_solver_error(c14):
    """A Client used after its ``with`` block: a bare ``KeyError: 'workers'`` escaped from
    the scheduler's info; now a SolverError naming the client's state."""
    from distributed import Client, LocalCluster

    net, V = c14
    lay, values = _values(net, V, 2)
    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            pass
        with pytest.raises(SolverError, match="not running"):
            Estimator(net, lay).series(values, scheduler=client)


def test_to_parquet_expands_the_user_and_refuses_a_directory_name(c14, tmp_path, monkeypatch):
    """``to_parquet("~/runs/series.parquet")``: the directory was made as a literal ``./~``
    and pandas, which expands the user, found no ``$HOME/runs``: SolverError, a stray
    directory, no file.  Now the file is in ``$HOME/runs`` (read back with pyarrow: the
    columns, types and values of ``res.V`` by hand, bus ids and degrees), and a path
    ending in a separator (a directory) is refused before any directory is made."""
    import pyarrow.parquet as pq

    net, V = c14
    lay, values = _values(net, V, 3)
    res = Estimator(net, lay).series(values)
    home, cwd = tmp_path / "home", tmp_path / "cwd"
    home.mkdir()
    cwd.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(cwd)
    out = res.to_parquet("~/runs/series.parquet")
    assert out == str(home / "runs" / "series.parquet")
    assert not (cwd / "~").exists()
    table = pq.read_table(out)
    assert [(f.name, str(f.type)) for f in table.schema] == [
        ("snapshot", "int64"), ("bus", "int64"), ("vm", "double"), ("va_deg", "double"),
        ("success", "bool"), ("cost", "double"), ("status", "int64"), ("missing", "int64"),
        ("p_value", "double")]
    col = table.to_pydict()
    N = net.n_bus
    ids = [int(b) for b in np.asarray(net.ppc["bus"])[:, 0]]   # the case's bus numbers
    for r in (0, N + 5, 3 * N - 1):
        t, k = divmod(r, N)
        assert col["snapshot"][r] == t and col["bus"][r] == ids[k]
        assert col["vm"][r] == pytest.approx(abs(res.V[t, k]), abs=1e-15)
        assert col["va_deg"][r] == pytest.approx(
            np.arctan2(res.V[t, k].imag, res.V[t, k].real) * 180 / np.pi, abs=1e-12)
        assert col["success"][r] is True and col["cost"][r] == res.cost[t]
        assert col["status"][r] == res.status[t] and col["missing"][r] == 0
        assert col["p_value"][r] == res.p_value[t]
    with pytest.raises(SolverError, match="must name a file"):
        res.to_parquet("fresh/sub/")
    assert not (cwd / "fresh").exists()


def test_branch_frame_is_pypowers_flows_at_each_snapshot():
    # exact readings of case14 at three load levels: each snapshot's branch flows are
    # pypower runpf's PF, QF, PT, QT (MW, MVAr) of that level; times repeat per branch; the
    # wrong network is refused
    import copy

    import pandas as pd
    from pypower.api import case14, ppoption, runpf

    from pmuse_opt.errors import SolverError

    net = po.load_case("case14")
    levels = (1.0, 1.1, 0.9)
    flows, values = [], []
    for sc in levels:
        ppc = case14()
        ppc["bus"][:, 2:4] *= sc
        ppc["gen"][1:, 1] *= sc
        res, ok = runpf(copy.deepcopy(ppc), ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
        assert ok
        flows.append(res["branch"][:, 13:17])
        V = res["bus"][:, 7] * np.exp(1j * np.deg2rad(res["bus"][:, 8]))
        values.append(po.synthesize(net, V, "scada", sigma=0.0, record_sigma=0.01).value)
    lay = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.0, record_sigma=0.01)
    out = po.Estimator(net, lay).series(np.stack(values))
    stamps = pd.date_range("2016-01-01", periods=3, freq="h", tz="UTC")
    table = out.branch_frame(net, times=stamps)
    nbr = net.branch.shape[0]
    assert len(table) == 3 * nbr and list(table.columns[:3]) == ["snapshot", "time", "from_bus"]
    got = table[["p_from_mw", "q_from_mvar", "p_to_mw", "q_to_mvar"]].to_numpy()
    np.testing.assert_allclose(got, np.concatenate(flows), rtol=0, atol=1e-5)
    assert (table["time"].iloc[nbr] == stamps[1]) and table["snapshot"].iloc[-1] == 2
    with pytest.raises(SolverError, match="`net` must be the series' Network"):
        out.branch_frame(po.load_case("case30"))


def test_series_standard_deviations_are_each_snapshots_own():
    # std=True: each snapshot's per-bus standard deviations equal those of a one-shot
    # estimate of its own readings and sigmas (EstimationResult.buses), with a missing
    # reading in one snapshot and sigmas per snapshot; to_frame carries them
    from pmuse_opt.measurements import measurement_values

    net = po.load_case("case14")
    base = net.ppc["bus"][:, [2, 3]].copy()
    lay = po.synthesize(net, po.solve_power_flow(net).V, "scada", pmu=[2, 9], sigma=0.01,
                        rng=0)
    rng = np.random.default_rng(5)
    vals, sig = [], []
    for k in range(3):
        V = po.solve_power_flow(net, loads=base * (1.0 + 0.1 * k)).V
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        s = lay.sigma * (1.0 + 0.5 * k)
        vals.append(z + s * rng.standard_normal(len(lay)))
        sig.append(s)
    vals, sig = np.array(vals), np.array(sig)
    vals[1, 7] = np.nan
    est = Estimator(net, lay)
    out = est.series(vals, sig, x0="flat", std=True)
    assert out.vm_std.shape == (3, net.n_bus)
    for k in range(3):
        keep = ~np.isnan(vals[k])
        ref = po.estimate(net, lay.subset(keep).replace(value=vals[k][keep],
                                                        sigma=sig[k][keep])).buses
        np.testing.assert_allclose(out.vm_std[k], ref["vm_std"], rtol=1e-6)
        np.testing.assert_allclose(out.va_std_deg[k], ref["va_std_deg"], rtol=1e-6,
                                   atol=1e-12)
    table = out.to_frame()
    np.testing.assert_array_equal(table["vm_std"].to_numpy(), out.vm_std.ravel())
    assert est.series(vals, sig).vm_std is None
    with pytest.raises(SolverError, match="`std` must be True or False"):
        est.series(vals, std="yes")


def test_cli_series_std_needs_somewhere_to_show_it(tmp_path, capsys):
    # pmuse series --std computed the standard deviations and showed them nowhere without
    # --out (the printed table has none; a --plot of case14's 14 buses is a heat map,
    # without bands): refused before any work, exit 2, as --deviation without --plot; with
    # --out the table's vm_std is that of po.estimate of each time stamp's readings
    import pandas as pd

    from pmuse_opt.cli import main

    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    lay = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    fr = lay.to_frame(net)
    rng = np.random.default_rng(2)
    blocks = []
    for t in range(2):
        b = fr.assign(time=float(t))
        b["value"] = b["value"].astype(float) + SIGMA * rng.standard_normal(len(b))
        blocks.append(b)
    pd.concat(blocks).to_csv(tmp_path / "m.csv", index=False)
    args = ["series", "case14", "--measurements", str(tmp_path / "m.csv"), "--std"]
    assert main(args) == 2
    assert "--std writes the standard deviations to --out" in capsys.readouterr().err
    assert main(args + ["--plot", str(tmp_path / "p.png")]) == 2   # 14 buses: a heat map
    assert not (tmp_path / "p.png").exists()
    assert main(args + ["--out", str(tmp_path / "o.parquet")]) == 0
    table = pd.read_parquet(tmp_path / "o.parquet")
    for t, b in enumerate(blocks):
        ref = po.estimate(net, po.read_measurements(b.drop(columns="time"), net)).buses
        np.testing.assert_allclose(table.loc[table["snapshot"] == t, "vm_std"], ref["vm_std"],
                                   rtol=1e-6)


@pytest.mark.parametrize("settings, kind", [
    (dict(reference_angle=25.0, fixed=[3]), "scada"),   # held v_re, rotated frame
    (dict(reference="slack"), "scada"),
    ({}, "shared"),        # one sigma row for every snapshot, a pair's ratio changed
    ({}, "per_row"),       # a (T, m) sigma, the pair's ratio changing per snapshot
    (dict(criterion="huber"), "per_row"),
])
def test_series_std_is_each_snapshots_estimate_in_every_reference(settings, kind):
    # std=True against po.estimate's buses table of each snapshot's own readings and
    # sigmas, with a missing reading at snapshot 1, where the model is the layout's, a
    # shared one of new forms (_new_forms) or a snapshot's own
    import pandas as pd

    from pmuse_opt.measurements import measurement_values

    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    lay = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    if kind != "scada":   # polar PMU phasors: correlated Cartesian pairs
        recs = [dict(kind="v_phasor", bus=b, value=abs(V[net.bus_index[b]]),
                     angle=np.angle(V[net.bus_index[b]]), sigma=0.002, sigma_angle=0.01,
                     unit="pu rad") for b in (2, 6, 9)]
        lay = po.MeasurementSet.concat([lay, po.read_measurements(pd.DataFrame(recs), net)])
    i = np.flatnonzero(lay.partner >= 0)
    sig = np.tile(lay.sigma, (3, 1))
    sig[:, i] *= np.array([[1.0], [3.0], [0.4]])
    sig = sig[1] if kind == "shared" else sig if kind == "per_row" else None
    rows = np.broadcast_to(lay.sigma if sig is None else sig, (3, len(lay)))
    z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    vals = z + rows * np.random.default_rng(8).standard_normal((3, len(lay)))
    vals[1, 7] = np.nan
    out = Estimator(net, lay, **settings).series(vals, sig, std=True)
    assert out.success.all()
    for t in range(3):
        keep = ~np.isnan(vals[t])
        ref = po.estimate(net, lay.subset(keep).replace(value=vals[t][keep],
                                                        sigma=rows[t][keep]), **settings).buses
        np.testing.assert_allclose(out.vm_std[t], ref["vm_std"], rtol=1e-6)
        np.testing.assert_allclose(out.va_std_deg[t], ref["va_std_deg"], rtol=1e-6, atol=1e-12)
