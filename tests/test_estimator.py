"""The Estimator: built once for a network and a meter layout, it serves snapshots and
time series.  References: the power-flow truth (exact data), and one-shot
``pmuse_opt.estimate`` calls on a measurement set made with the snapshot's values (a model
built afresh from those values, not the Estimator's re-targeted one)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import NotObservableError, SolverError
from pmuse_opt.estimator import Estimator, SeriesResult

SIGMA = 0.01
PMU = [2, 4, 6, 9, 10, 13]  # buses of case14 and case30


@pytest.fixture(scope="module")
def c30():
    net = po.load_case("case30")
    return net, po.solve_power_flow(net).V


def _polar(net, V, rng, sm=0.002, sa=0.01):
    """PMU voltage phasors in polar form (correlated Cartesian pairs); ``rng=None``: exact."""
    recs = []
    for b in PMU:
        v = V[net.bus_index[b]]
        nm, na = (0.0, 0.0) if rng is None else rng.standard_normal(2)
        recs.append(dict(kind="v_phasor", bus=b, value=abs(v) + sm * nm,
                         angle=np.angle(v) + sa * na, sigma=sm, sigma_angle=sa, unit="pu rad"))
    return po.read_measurements(pd.DataFrame(recs), net)


def _layouts(net, V, seed, exact=False):
    """SCADA only, SCADA + PMUs, SCADA + correlated polar PMU pairs (one noisy draw, or
    exact values with the same sigmas)."""
    rng = np.random.default_rng(seed)
    kw = dict(sigma=0.0, record_sigma=SIGMA) if exact else dict(sigma=SIGMA, rng=rng)
    scada = po.synthesize(net, V, "scada", **kw)
    pmu = po.synthesize(net, V, "scada", pmu=PMU[:3], **kw)
    pairs = po.MeasurementSet.concat([scada, _polar(net, V, None if exact else rng)])
    assert pairs.has_pairs
    return {"scada": scada, "pmu": pmu, "pairs": pairs}


@pytest.mark.parametrize("case", ["case14", "case30"])
@pytest.mark.parametrize("which", ["scada", "pmu", "pairs"])
def test_estimate_is_po_estimate_and_exact_data_give_the_truth(case, which):
    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    ms = _layouts(net, V, 3)[which]
    a = Estimator(net, ms).estimate()
    b = po.estimate(net, ms)
    assert a.success and b.success
    np.testing.assert_allclose(a.V, b.V, rtol=0, atol=1e-12)
    assert a.measurement_set is ms and a.net is net and a.reference == "auto"
    # the same code path, so an independent reference too: exact data give the truth
    exact = _layouts(net, V, 3, exact=True)[which]
    e = Estimator(net, exact).estimate()
    assert e.success
    np.testing.assert_allclose(e.V, V, rtol=0, atol=1e-8)


@pytest.mark.parametrize("which", ["scada", "pmu", "pairs"])
def test_new_values_and_sigmas_equal_a_fresh_estimate(c30, which):
    """New values re-target the held model (a pair's row transformed as build_model does);
    new sigmas that change a pair's ratio rebuild it: both equal an estimate built afresh."""
    net, V = c30
    first = _layouts(net, V, 1)[which]
    later = _layouts(net, V, 2)[which]
    est = Estimator(net, first)
    est.estimate()
    got = est.estimate(later.value)
    ref = po.estimate(net, first.replace(value=later.value))
    np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(got.measurement_set.value, later.value)
    np.testing.assert_array_equal(got.measurement_set.sigma, first.sigma)
    sig = first.sigma * np.random.default_rng(5).uniform(0.5, 2.0, len(first))
    got = est.estimate(later.value, sig)
    ms = first.replace(value=later.value, sigma=sig)
    ref = po.estimate(net, ms)
    np.testing.assert_allclose(got.V, ref.V, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(got.measurement_set.sigma, sig)
    assert est.observable is True  # checked once, at the first estimate
    # the tables read the snapshot's meters: residuals against its values
    np.testing.assert_allclose(got.measurements["value"].to_numpy(), ms.value, rtol=0, atol=1e-14)


def _series_data(net, V, T, seed=7, which="scada"):
    sets = [_layouts(net, V, seed + t)[which] for t in range(T)]
    return sets, np.stack([s.value for s in sets])


@pytest.mark.parametrize("which", ["scada", "pairs"])
def test_series_snapshots_equal_one_shot_estimates_from_the_same_start(c30, which):
    net, V = c30
    sets, values = _series_data(net, V, 5, which=which)
    est = Estimator(net, sets[0])
    warm = est.series(values, x0="warm")
    flat = est.series(values, x0="flat")
    assert isinstance(warm, SeriesResult) and warm.V.shape == (5, net.n_bus)
    assert warm.success.all() and flat.success.all()
    for t, ms in enumerate(sets):
        ms = sets[0].replace(value=ms.value)  # the layout's sigmas and correlations
        ref_w = po.estimate(net, ms, x0=warm.V[t - 1] if t else "flat")
        ref_f = po.estimate(net, ms)
        np.testing.assert_allclose(warm.V[t], ref_w.V, rtol=0, atol=1e-8)
        np.testing.assert_allclose(flat.V[t], ref_f.V, rtol=0, atol=1e-8)
        assert abs(int(warm.nit[t]) - ref_w.nit) <= 1 and abs(int(flat.nit[t]) - ref_f.nit) <= 1
        np.testing.assert_allclose(warm.cost[t], ref_w.cost, rtol=1e-8)
    assert np.all(warm.nit[1:] <= flat.nit[1:])  # a warm start costs no more iterations
    assert np.all(warm.seconds > 0)


def test_series_with_one_sigma_that_changes_the_pairs_builds_one_model(c30, monkeypatch):
    # one (m,) sigma whose pair ratios differ from the layout's: every snapshot equals a
    # fresh estimate with that sigma, and the series builds the model once, not per snapshot
    import pmuse_opt.estimator as estimator_module

    net, V = c30
    sets, values = _series_data(net, V, 4, which="pairs")
    sig = sets[0].sigma * np.random.default_rng(11).uniform(0.5, 2.0, len(sets[0]))
    est = Estimator(net, sets[0])
    calls = []
    real = estimator_module.build_model
    monkeypatch.setattr(estimator_module, "build_model",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    got = est.series(values, sig, x0="flat")
    assert len(calls) == 1 and got.success.all()
    for t in range(4):
        ref = po.estimate(net, sets[0].replace(value=values[t], sigma=sig))
        np.testing.assert_allclose(got.V[t], ref.V, rtol=0, atol=1e-8)


def test_series_exact_data_give_the_truth_and_tables(c30, tmp_path):
    net, V = c30
    exact = po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA)
    est = Estimator(net, exact)
    values = np.stack([exact.value] * 3)
    res = est.series(values, exact.sigma, progress=True)
    np.testing.assert_allclose(res.V, np.broadcast_to(V, res.V.shape), rtol=0, atol=1e-8)
    frame = res.to_frame()
    assert list(frame.columns) == ["snapshot", "bus", "vm", "va_deg", "success", "cost",
                                   "status", "missing", "p_value"]
    np.testing.assert_array_equal(frame["status"].to_numpy(), np.repeat(res.status, net.n_bus))
    np.testing.assert_array_equal(frame["p_value"].to_numpy(), np.repeat(res.p_value, net.n_bus))
    timed = res.to_frame(times=[0.0, 2.0, 4.0])
    assert list(timed.columns[:3]) == ["snapshot", "time", "bus"]
    np.testing.assert_array_equal(timed["time"].to_numpy(), np.repeat([0.0, 2.0, 4.0], net.n_bus))
    with pytest.raises(SolverError, match="one time per snapshot"):
        res.to_frame(times=[0.0])
    with pytest.raises(SolverError, match="one time per snapshot"):
        res.to_parquet(tmp_path / "never" / "x.parquet", times=[0.0])
    assert not (tmp_path / "never").exists()
    assert len(frame) == 3 * net.n_bus
    assert frame["success"].all()
    np.testing.assert_array_equal(frame["cost"].to_numpy(), np.repeat(res.cost, net.n_bus))
    assert repr(res).startswith("SeriesResult(3 snapshots x 30 buses, 3 of 3 successful")
    np.testing.assert_array_equal(frame["snapshot"].to_numpy(), np.repeat(np.arange(3), net.n_bus))
    np.testing.assert_array_equal(frame["bus"].to_numpy(), np.tile(net.bus_ids, 3))
    truth = po.solve_power_flow(net)
    np.testing.assert_allclose(frame["vm"].to_numpy(), np.tile(np.abs(truth.V), 3), atol=1e-8)
    np.testing.assert_allclose(frame["va_deg"].to_numpy(),
                               np.tile(np.rad2deg(np.angle(truth.V)), 3), atol=1e-6)
    path = res.to_parquet(tmp_path / "sub" / "series.parquet")
    back = pd.read_parquet(path)
    pd.testing.assert_frame_equal(back, frame)


def test_series_per_snapshot_sigmas(c30):
    net, V = c30
    sets, values = _series_data(net, V, 3)
    sig = np.stack([s.sigma * (1.0 + 0.5 * t) for t, s in enumerate(sets)])
    sig[1, :5] *= 3.0
    res = Estimator(net, sets[0]).series(values, sig, x0="flat")
    for t, ms in enumerate(sets):
        ref = po.estimate(net, ms.replace(sigma=sig[t]))
        np.testing.assert_allclose(res.V[t], ref.V, rtol=0, atol=1e-8)


def test_series_on_a_dask_cluster_equals_serial(c30):
    from distributed import Client, LocalCluster

    net, V = c30
    sets, values = _series_data(net, V, 6)
    values[3, 4] = np.nan   # a missing reading: the workers estimate without it too
    est = Estimator(net, sets[0])
    serial = est.series(values, x0="warm")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        par = est.series(values, x0="warm", scheduler=client, chunk=2, progress=True)
        default = est.series(values, x0="flat", scheduler=client)
        sig = sets[0].sigma * np.linspace(1.0, 2.0, 6)[:, None]   # per-snapshot sigmas
        par_sig = est.series(values, sig, x0="flat", scheduler=client, chunk=4)
        # partial: a snapshot without bus 26's rows and bus 25's injections (leaf bus 26)
        gap = values.copy()
        gap[2, [i for i in range(gap.shape[1]) if sets[0].bus[i] in (25, 26)
                or (sets[0].branch[i] >= 0 and 26 in net.branch[sets[0].branch[i], :2])]] = np.nan
        par_partial = est.series(gap, x0="flat", scheduler=client, chunk=3, partial=True,
                                 std=True)
    serial_partial = est.series(gap, x0="flat", partial=True, std=True)
    np.testing.assert_allclose(par_partial.vm_std, serial_partial.vm_std, rtol=1e-8)
    assert np.isnan(serial_partial.vm_std[2]).sum() == 1   # the undetermined bus
    np.testing.assert_allclose(par_partial.V, serial_partial.V, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(par_partial.unobserved, [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(serial_partial.unobserved, par_partial.unobserved)
    np.testing.assert_allclose(par_sig.V, est.series(values, sig, x0="flat").V, rtol=0,
                               atol=1e-8)
    np.testing.assert_allclose(par.V, serial.V, rtol=0, atol=1e-8)
    np.testing.assert_allclose(default.V, serial.V, rtol=0, atol=1e-8)
    assert par.success.all() and par.V.shape == serial.V.shape
    np.testing.assert_array_equal(par.missing, [0, 0, 0, 1, 0, 0])


def test_unreachable_scheduler_is_a_solver_error(c30):
    net, V = c30
    ms = _layouts(net, V, 1)["scada"]
    with pytest.raises(SolverError, match="scheduler.*did not answer"):
        Estimator(net, ms).series(ms.value[None, :], scheduler="tcp://127.0.0.1:9",
                                  connect_timeout=0.5)


def test_not_observable_layout_is_refused_at_the_first_estimate(c30):
    net, V = c30
    ms = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    few = ms.subset(np.flatnonzero(ms.kind == "vm2"))  # magnitudes only: no angles
    est = Estimator(net, few)
    assert est.observable is None
    with pytest.raises(NotObservableError):
        est.series(few.value[None, :])


def test_bad_arguments_are_solver_errors_naming_them(c30):
    net, V = c30
    ms = _layouts(net, V, 1)["scada"]
    m = len(ms)
    est = Estimator(net, ms)
    good = np.stack([ms.value, ms.value])
    vm2 = int(np.flatnonzero(ms.kind == "vm2")[0])
    cases = [
        (lambda: Estimator("case30", ms), "`net`"),
        (lambda: Estimator(net, ms.value), "`measurements`"),
        (lambda: Estimator(net, ms, criterion="l3"), "`criterion`"),
        (lambda: Estimator(net, ms, method="newton"), "`method`"),
        (lambda: Estimator(net, ms, criterion="lav", method="curvilinear"), "does not minimise"),
        (lambda: Estimator(net, ms, reference="north"), "`reference`"),
        (lambda: Estimator(net, ms, reference_angle="0"), "`reference_angle`"),
        (lambda: Estimator(net, ms, check_observability=1), "`check_observability`"),
        (lambda: est.estimate(ms.value[:-1]), r"`values` must have one entry per meter"),
        (lambda: est.estimate(np.where(np.arange(m) == 3, -np.inf, ms.value)),
         "`values` must be finite"),
        (lambda: est.estimate(np.where(np.arange(m) == vm2, -1.0, ms.value)), "squared magnitude"),
        (lambda: est.estimate(sigma=np.zeros(m)), "`sigma` entry"),
        (lambda: est.estimate(sigma=np.ones(m + 1)), "`sigma` must have shape"),
        (lambda: est.estimate(ms.value.astype(str)), "`values` must be an array of real numbers"),
        (lambda: est.estimate(x0="hot"), "`x0`"),
        (lambda: po.estimate(net, ms, x0="warm"), "`x0`"),
        (lambda: est.series(ms.value), r"`values` must have shape \(T, "),
        (lambda: est.series(good[:, :-1]), r"`values` must have shape \(T, "),
        (lambda: est.series(np.where(np.arange(m) == 2, np.inf, good)), "`values` must be finite"),
        (lambda: est.series(good, np.ones((3, m))), "`sigma` must have shape"),
        (lambda: est.series(good, np.full((2, m), 2.0 ** 600)), "`sigma` entry"),
        (lambda: est.series(good, x0=V), "`x0` of a series"),
        (lambda: est.series(good, progress="yes"), "`progress`"),
        (lambda: est.series(good, chunk=2), "`chunk` needs a `scheduler`"),
        (lambda: est.series(good, scheduler="tcp://x:1", chunk=0), "`chunk`"),
        (lambda: est.series(good, scheduler=42), "`scheduler`"),
        (lambda: est.series(good, scheduler="tcp://x:1", connect_timeout=-1), "`connect_timeout`"),
        # beyond a day: the timers overflowed (OverflowError, not the project's error)
        (lambda: est.series(good, scheduler="tcp://x:1", connect_timeout=1e12),
         "`connect_timeout`.*at most 86400"),
        (lambda: est.series(good).to_parquet(3), "`path`"),
        (lambda: Estimator(net, ms, callback=print).series(good, scheduler="tcp://x:1"),
         "`callback`"),
    ]
    for fn, match in cases:
        with pytest.raises(SolverError, match=match):
            fn()


def test_series_to_parquet_bad_paths_are_solver_errors(c30, tmp_path):
    """A directory for the file, or a parent that is a file, is refused by name (a builtin
    FileExistsError escaped before)."""
    net, V = c30
    ms = _layouts(net, V, 1)["scada"]
    res = Estimator(net, ms).series(ms.value[None, :])
    (tmp_path / "plain").write_text("x")
    with pytest.raises(SolverError, match="must name a file"):
        res.to_parquet(tmp_path)
    with pytest.raises(SolverError, match="cannot be created"):
        res.to_parquet(tmp_path / "plain" / "series.parquet")
    # a directory that exists but takes no files (a user review: builtin FileNotFoundError)
    with pytest.raises(SolverError, match="cannot be written"):
        res.to_parquet("/proc/series.parquet")


@pytest.mark.parametrize("case", ["case30", "case300"])
def test_frame_solver_shares_the_plan_and_equals_estimate_in_the_solver_frame(case):
    """Estimator.frame_solver: the Estimator's model, fixed slack coordinate and plan (one
    symbolic analysis for the estimates and the frames); a frame from the estimate of the
    previous values equals the estimate of the new ones (rotated back to the solver's frame,
    slack angle 0) -- the dense compiled frame loop on case30, the planned general path on
    case300 -- to twice the resolution of a stop by the cost's rounding, ``sqrt(2 eps)
    ||W eps|| / sigma_min(W J)`` (2.9e-8 on case300: the two starts may stop anywhere
    within it; at least 1e-8)."""
    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    rng = np.random.default_rng(3)
    ms0 = po.synthesize(net, V, "scada", sigma=SIGMA, rng=rng)
    ms1 = po.synthesize(net, V, "scada", sigma=SIGMA, rng=rng)
    est = Estimator(net, ms0)
    r0 = est.estimate()
    fs = est.frame_solver()
    assert fs.plan is est.plan and fs.dense == (case == "case30")
    N, s = net.n_bus, net.slack_index
    rot = np.exp(-1j * np.deg2rad(r0.info["reference_angle"]))
    x0 = po.voltage_to_state(r0.V * rot)
    x0[N + s] = 0.0                       # the fixed coordinate, exactly (rounding of rot)
    fr = fs.solve(x0, ms1.value, 1.0 / ms1.sigma)
    r1 = est.estimate(ms1.value)
    assert fr.success and r1.success
    x1 = po.voltage_to_state(r1.V * rot)
    free = np.flatnonzero(np.arange(2 * N) != N + s)
    J = est.model.jacobian(np.append(x1, 1.0), free, dense=True) / ms1.sigma[:, None]
    resolution = np.sqrt(2 * np.finfo(float).eps) * r1.cost / np.linalg.svd(J, compute_uv=False)[-1]
    np.testing.assert_allclose(fr.x, x1, rtol=0, atol=max(1e-8, 2 * resolution))
    assert fr.x[N + s] == 0.0
    if not fs.dense:
        assert est.plan.normal(fs.free).analyses == 1
    with pytest.raises(SolverError, match="Estimator's"):
        est.frame_solver(plan=est.plan)


def test_estimator_crlb_is_the_bound_of_its_layout(c30):
    """Estimator.crlb(V): po.crlb of the layout with the Estimator's reference, on its model
    (SCADA only: the constrained bound; with correlated PMU pairs: the whitened rows)."""
    net, V = c30
    for which in ("scada", "pairs"):
        ms = _layouts(net, V, 4)[which]
        est = Estimator(net, ms)
        got, ref = est.crlb(V), po.crlb(net, ms, V)
        np.testing.assert_allclose(got.variance, ref.variance, rtol=1e-12, atol=0)
    with pytest.raises(SolverError, match="`model` must be build_model"):
        po.crlb(net, ms, V, model=po.build_model(net, ms.subset(np.arange(5))))


def test_fixed_is_validated_when_the_estimator_is_built(c30):
    """`fixed` is checked before the slack's index is appended: a boolean mask is refused
    (it became the indices 1 and 0), a scalar by name (a builtin TypeError), an index array
    is taken (a builtin ValueError: an ndarray has no truth value)."""
    net, V = c30
    ms = _layouts(net, V, 1)["scada"]
    N = net.n_bus
    with pytest.raises(SolverError, match="boolean mask"):
        Estimator(net, ms, fixed=[True, False])
    with pytest.raises(SolverError, match="boolean mask"):
        Estimator(net, ms, fixed=np.zeros(2 * N, dtype=bool))
    with pytest.raises(SolverError, match="`fixed` must be a sequence"):
        Estimator(net, ms, fixed=3)
    res = Estimator(net, ms, fixed=np.array([3, 5])).estimate()
    np.testing.assert_array_equal(res.info["fixed"], [3, 5, N + net.slack_index])


def test_fixed_estimator_refuses_a_numerically_unobservable_bus():
    """Bus 8 of case14 tied by a branch of 1e6 times its impedance, its meters and the
    branch's flows removed: only the injections at bus 7 see it, 1e-7 relative to their
    other entries.  With `fixed=` the Estimator ran a rank test at 1e-9 and returned
    status 3 with |V_8| ~ 8000 p.u.; now it applies check_observability, as without."""
    net0 = po.load_case("case14")
    ppc = {k: (np.array(v, dtype=float) if k in ("bus", "gen", "branch") else v)
           for k, v in net0.ppc.items() if k in ("baseMVA", "bus", "gen", "branch")}
    br = ppc["branch"]
    k = int(np.flatnonzero((br[:, 0] == 7) & (br[:, 1] == 8))[0])
    br[k, 2:4] *= 1e6
    br[k, 4] = 0.0
    ppc["bus"][ppc["bus"][:, 0] == 8, 1:4] = [1, 0.0, 0.0]  # a PQ bus, no load
    ppc["gen"] = ppc["gen"][ppc["gen"][:, 0] != 8]
    net = po.load_case(ppc)
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    desc = [ms.describe(i) for i in range(len(ms))]
    keep = [i for i, d in enumerate(desc) if not (d.endswith("bus 8") or f"branch {k} " in d)]
    layout = ms.subset(keep)
    for fixed in ([], [0]):
        with pytest.raises(NotObservableError, match="bus\\(es\\) 8") as err:
            Estimator(net, layout, fixed=fixed).estimate()
        assert err.value.report is not None and err.value.report.deficiency == 2


def test_a_huge_sigma_leaves_a_reading_out_of_a_snapshot(c30):
    # the documented way to mark a reading missing from one snapshot of a series
    net, V = c30
    sets, values = _series_data(net, V, 2)
    lay = sets[0]
    sig = np.tile(lay.sigma, (2, 1))
    sig[1, 5] *= 1e6
    got = Estimator(net, lay).series(values, sig, x0="flat")
    keep = np.arange(len(lay)) != 5
    ref = po.estimate(net, lay.replace(value=values[1]).subset(np.flatnonzero(keep)))
    np.testing.assert_allclose(got.V[1], ref.V, rtol=0, atol=1e-9)


def test_labelled_values_are_taken_by_label(c30):
    # a pandas Series / DataFrame labelled with the layout's labels is read by label, in any
    # order; positional (RangeIndex) ones by position; a wrong label is refused by name
    net, V = c30
    sets, values = _series_data(net, V, 3)
    lay = sets[0]
    est = Estimator(net, lay)
    ref = est.estimate(values[1])
    labels = list(lay.labels())
    order = np.random.default_rng(3).permutation(len(labels))
    s = pd.Series(values[1], index=labels).iloc[order]
    np.testing.assert_array_equal(est.estimate(s).V, ref.V)
    np.testing.assert_array_equal(est.estimate(pd.Series(values[1])).V, ref.V)
    frame = pd.DataFrame(values, columns=labels).iloc[:, order]
    np.testing.assert_array_equal(est.series(frame).V, est.series(values).V)
    sig = pd.Series(lay.sigma * 2, index=labels).iloc[order]
    np.testing.assert_allclose(est.estimate(values[1], sig).V,
                               est.estimate(values[1], lay.sigma * 2).V, rtol=0, atol=1e-14)
    bad = pd.Series(values[1], index=labels[:-1] + ["p_inj at bus 999"])
    with pytest.raises(po.SolverError, match="'p_inj at bus 999', which is not a meter"):
        est.estimate(bad)
    with pytest.raises(po.SolverError, match="lacks the meter"):
        est.estimate(pd.Series(values[1][:-1], index=labels[:-1]))


def _runpf_truth(net, level):
    """pypower's own power flow of the case with every load and generation times ``level``
    (bus voltages in ``net.bus_ids`` order)."""
    import copy

    from pypower.api import ppoption, runpf

    ppc = copy.deepcopy(dict(net.ppc))
    for key in ("bus", "gen", "branch"):
        ppc[key] = np.array(ppc[key], dtype=float)
    ppc["bus"][:, 2:4] *= level    # PD, QD
    ppc["gen"][:, 1] *= level      # PG
    result, ok = runpf(ppc, ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    bus = result["bus"]
    V = dict(zip(bus[:, 0].astype(int), bus[:, 7] * np.exp(1j * np.deg2rad(bus[:, 8]))))
    return np.array([V[int(b)] for b in net.bus_ids])


def test_a_snapshot_estimated_at_v_zero_does_not_start_the_next(c30):
    # a snapshot of zeros (a dropped telemetry frame) ends at the trivial point V ~ 0
    # (success False); the next "warm" snapshot starts from flat, as from a first one:
    # estimate(x0="warm") raised "`x0` is degenerate", the series started from V ~ 0
    net, _ = c30
    truths = [_runpf_truth(net, lv) for lv in (0.9, 1.1)]
    exact = [po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA) for V in truths]
    values = np.stack([exact[0].value, np.zeros(len(exact[0])), exact[1].value])
    est = Estimator(net, exact[0])
    est.estimate(values[0])
    dead = est.estimate(values[1], x0="warm")
    assert not dead.success and np.abs(dead.V).max() <= 1e-12
    after = est.estimate(values[2], x0="warm")
    assert after.success
    np.testing.assert_allclose(after.V, truths[1], rtol=0, atol=1e-8)
    res = est.series(values)
    assert res.success.tolist() == [True, False, True]
    np.testing.assert_allclose(res.V[2], truths[1], rtol=0, atol=1e-8)
    # the same start as a first snapshot's: the iterations of a flat start
    assert res.nit[2] == po.estimate(net, exact[1]).nit


def test_a_snapshot_ended_near_v_zero_does_not_start_the_next(c30):
    # a dropped frame (zeros) estimated by Gauss-Newton with PMUs ends near V = 0 but not
    # at it (median |V| ~1e-3, success False); every later "warm" snapshot started there
    # had a singular first step (status -2, 0 iterations) for the rest of the series
    net, _ = c30
    truths = [_runpf_truth(net, lv) for lv in (0.9, 1.0, 1.1)]
    exact = [po.synthesize(net, V, "scada", pmu=[1, 10, 12, 27], sigma=0.0, record_sigma=SIGMA)
             for V in truths]
    values = np.stack([exact[0].value, np.zeros(len(exact[0])), exact[1].value,
                       exact[2].value])
    est = Estimator(net, exact[0], method="gauss-newton")
    res = est.series(values)
    assert not res.success[1] and np.median(np.abs(res.V[1])) < 0.1
    assert res.success.tolist() == [True, False, True, True]
    np.testing.assert_allclose(res.V[2:], np.stack(truths[1:]), rtol=0, atol=1e-8)
    est.estimate(values[1])
    after = est.estimate(values[2], x0="warm")
    assert after.success
    np.testing.assert_allclose(after.V, truths[1], rtol=0, atol=1e-8)


@pytest.mark.parametrize("dense_max", [None, 10])   # the dense and the sparse (K2) path
def test_series_sigmas_scaled_mid_series_with_zero_injections_give_the_truth(dense_max,
                                                                             monkeypatch):
    # every sigma of a snapshot times c (README: the same estimate for c from 1e-140 to
    # 1e152) with zero injections (sigma 1e-10, constraints of Hachtel's system K2): from
    # c = 1e-74 its block c_bal^2 d overflowed to inf, the snapshot failed at its start
    # (status -3, 0.29 p.u. off), and the solve check's norms overflowed (RuntimeWarning)
    import warnings

    import pmuse_opt.linalg.normal as normal_module

    if dense_max is not None:
        monkeypatch.setattr(normal_module, "DENSE_MAX_N", dense_max)
    net = po.load_case("case14")
    truths = [_runpf_truth(net, lv) for lv in (0.9, 1.0, 1.1, 1.2)]
    exact = [po.synthesize(net, V, "scada", sigma=0.0, record_sigma=SIGMA, zero_injection=True)
             for V in truths]
    assert np.any(exact[0].sigma == 1e-10)
    sig = np.stack([exact[0].sigma * c for c in (1.0, 1e-80, 1e-140, 1e152)])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = Estimator(net, exact[0]).series(np.stack([e.value for e in exact]), sig)
    assert res.success.all()
    np.testing.assert_allclose(res.V, np.stack(truths), rtol=0, atol=1e-8)


def test_a_converged_trivial_point_has_its_own_status(c30):
    """A snapshot of zeros (a dropped frame) converges to V = 0 exactly (cost 0, a root of
    the zero data): success False with status -4, so that a filter on the status of a
    series does not take it for a converged estimate."""
    from pmuse_opt.solvers import STATUS_MESSAGES

    net, _ = c30
    ms = po.synthesize(net, _runpf_truth(net, 1.0), "scada", pmu=[1, 10, 12, 27],
                       sigma=0.0, record_sigma=SIGMA)
    est = Estimator(net, ms)
    res = est.estimate(np.zeros(len(ms)))
    assert not res.success and res.status == -4 and np.median(np.abs(res.V)) < 0.1
    assert "trivial stationary point" in res.message
    series = est.series(np.stack([ms.value, np.zeros(len(ms)), ms.value]))
    assert series.success.tolist() == [True, False, True]
    assert series.status[1] == -4 and series.status[0] in (1, 2, 3)
    assert "V = 0" in STATUS_MESSAGES[-4]


def test_reference_angle_beyond_one_turn_is_refused():
    """1e300 degrees was accepted (its cosine is rounding's); 400 is taken for a unit
    error.  Within one turn the estimate is the 0-degree one rotated (closed form)."""
    net = po.load_case("case14")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    for bad in (1e300, 400.0, -361):
        with pytest.raises(SolverError, match="within one turn"):
            po.Estimator(net, ms, reference_angle=bad)
    V0 = po.estimate(net, ms, reference_angle=0).V
    for theta in (360.0, -270.0):
        V = po.estimate(net, ms, reference_angle=theta).V
        np.testing.assert_allclose(V, V0 * np.exp(1j * np.deg2rad(theta)), atol=1e-10)
