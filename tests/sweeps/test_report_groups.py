"""sweep_report: groups without the metric "success", groups mixing definitions, and the
error-vs-sigma figure with gross errors (review)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from pmuse_opt import SweepError
from pmuse_opt.sweeps import read_rows, run_sweep, sweep_report

BASE = {"name": "g", "cases": ["case14"], "sigmas": [0.01, 0.02], "seeds": 3}


def test_report_without_the_success_metric_keeps_the_mse(tmp_path):
    run_sweep(BASE | {"metrics": ["error", "crlb"]}, tmp_path, workers=0, progress=False)
    df = read_rows(tmp_path).to_pandas()
    t = sweep_report(tmp_path, write=False).table
    for r in t.itertuples():
        g = df[df.sigma == r.sigma]
        assert r.mse == pytest.approx(g.sq_error.mean(), rel=1e-12)
        assert r.mse_ratio == pytest.approx(g.sq_error.mean() / g.crlb_trace.iloc[0], rel=1e-12)
        assert np.isnan(r.success_rate)  # not recorded, not 0 %


@pytest.mark.parametrize("other", [{"zero_injection": True},
                                   {"estimate": {"max_iter": 50}},
                                   {"placements": [{"name": "scada", "pmu": [2]}]}])
def test_report_refuses_groups_mixing_two_specs(tmp_path, other):
    run_sweep(BASE, tmp_path, workers=0, progress=False)
    run_sweep(BASE | other, tmp_path, workers=0, progress=False)
    with pytest.raises(SweepError, match="own --out"):
        sweep_report(tmp_path, write=False)


def test_report_seeds_split_over_two_specs_is_one_group(tmp_path):
    run_sweep(BASE | {"seeds": {"start": 0, "count": 2}}, tmp_path, workers=0, progress=False)
    run_sweep(BASE | {"seeds": {"start": 2, "count": 2}}, tmp_path, workers=0, progress=False)
    assert (sweep_report(tmp_path, write=False).table.runs == 4).all()


def test_error_vs_sigma_has_a_panel_per_gross_error(tmp_path, monkeypatch):
    spec = BASE | {"gross_errors": [{"name": "none"},
                                    {"name": "bad50", "size": 50, "count": 3}]}
    run_sweep(spec, tmp_path, workers=0, progress=False)
    figs, save = [], Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (figs.append(self),
                                                                    save(self, *a, **k)))
    t = sweep_report(tmp_path).table
    axes = figs[0].axes
    titles = [ax.get_title() for ax in axes if ax.get_title()]
    assert titles == ["case14, scada, bad50", "case14, scada"]
    clean = t[t.gross_error == "none"].sort_values("sigma")
    line = axes[1].get_lines()[0]
    np.testing.assert_allclose(line.get_ydata(), np.sqrt(clean.mse))


def test_bad_data_identification_takes_the_estimate_options(tmp_path):
    import zlib

    import pmuse_opt as po
    from pmuse_opt.baddata import identify_bad_data
    from pmuse_opt.sweeps import load_spec

    spec = BASE | {"sigmas": [0.01], "seeds": 2, "metrics": ["success", "bad_data"],
                   "estimate": {"max_iter": 1},
                   "gross_errors": [{"name": "g", "size": 20, "rows": [5]}]}
    run_sweep(spec, tmp_path, workers=0, progress=False)
    df = read_rows(tmp_path).to_pandas().set_index("run_id")
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    for run in load_spec(spec).runs():
        rng = np.random.default_rng([run.seed, zlib.crc32(run.noise_key().encode())])
        ms = po.synthesize(net, V, "scada", sigma=0.01, rng=rng)
        v = ms.value.copy()
        v[5] += 20 * ms.sigma[5]
        rep = identify_bad_data(net, ms.replace(value=v), method="curvilinear", max_iter=1)
        row = df.loc[run.run_id]
        assert not row.success
        assert row.bad_removed == str(sorted(int(i) for i in rep.bad))
        assert row.bad_identified == (rep.identified and list(rep.bad) == [5])


def test_iterations_success_plot_counts_every_group(tmp_path, monkeypatch):
    """The bars of iterations_success.png against the rows: the success rate is the share of
    successful runs over every group (groups without a successful run included, which an
    older version left out of the figure: 100 % plotted for a method that succeeded in 4 of
    12 runs), the iterations the mean over the successful runs."""
    spec = BASE | {"sigmas": [0.001, 0.01, 0.05], "seeds": 4,
                   "methods": ["curvilinear", "gauss-newton"], "estimate": {"max_iter": 4}}
    run_sweep(spec, tmp_path, workers=0, progress=False)
    df = read_rows(tmp_path).to_pandas()
    figs, save = [], Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (figs.append(self),
                                                                    save(self, *a, **k)))
    sweep_report(tmp_path)
    a1, a2 = figs[1].axes
    labels = [t.get_text() for t in a1.get_xticklabels()]
    assert labels == ["case14\ncurvilinear/wls", "case14\ngauss-newton/wls"]
    for label, nit, rate in zip(labels, a1.patches, a2.patches):
        method = label.split("\n")[1].split("/")[0]
        g = df[df.method == method]
        good = g[g.success.eq(True)]
        assert rate.get_height() == pytest.approx(100 * g.success.eq(True).mean(), rel=1e-12)
        if len(good):
            assert nit.get_height() == pytest.approx(good.nit.mean(), rel=1e-12)
        else:
            assert np.isnan(nit.get_height())
    # the spec makes both kinds of group: some runs succeed, some do not
    assert 0 < df.success.mean() < 1


def test_iterations_are_weighted_by_each_groups_successful_runs():
    """Groups with partial success: the mean iterations over the successful runs by hand
    (1 success at 10 iterations, 4 at 2: 18 / 5), the success rate over the runs without an
    error (5 of 8: one run of the second group and every run of the third raised)."""
    import pandas as pd

    from pmuse_opt.sweeps.report import _per_case_method

    table = pd.DataFrame({"case": ["c"] * 3, "method": ["m"] * 3, "criterion": ["wls"] * 3,
                          "runs": [4, 5, 3], "errors": [0, 1, 3],
                          "success_rate": [0.25, 1.0, np.nan],
                          "mean_nit": [10.0, 2.0, np.nan]})
    nit, succ = _per_case_method(table)
    assert nit[("c", "m", "wls")] == pytest.approx(18 / 5, rel=1e-12)
    assert succ[("c", "m", "wls")] == pytest.approx(5 / 8, rel=1e-12)


def test_error_vs_sigma_draws_the_bound_of_a_single_sigma(tmp_path, monkeypatch):
    """A sweep of one sigma: the bound's line is one point, which a dashed line without a
    marker leaves invisible (the legend listed it, the panel showed nothing).  It is drawn
    at sqrt(tr C), C the Cramér–Rao bound of case14's full SCADA at sigma 0.01 with the
    slack angle fixed: 5.67017078e-05 from a dense inverse of the Fisher matrix of
    central-difference Jacobians of pypower's makeYbus injections and flows (computed
    outside the package)."""
    run_sweep(BASE | {"sigmas": [0.01], "seeds": 2}, tmp_path, workers=0, progress=False)
    figs, save = [], Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (figs.append(self),
                                                                    save(self, *a, **k)))
    sweep_report(tmp_path)
    bound = [ln for ln in figs[0].axes[0].get_lines() if ln.get_label() == "sqrt(CRLB trace)"]
    assert len(bound) == 1
    line = bound[0]
    assert line.get_marker() not in (None, "None", "", " ") and line.get_markersize() > 0
    np.testing.assert_allclose(line.get_xdata(), [0.01])
    np.testing.assert_allclose(line.get_ydata(), [np.sqrt(5.67017078e-05)], rtol=1e-6)


def test_a_spec_with_its_metrics_in_another_order_resumes_its_runs(tmp_path):
    """The order of `metrics` changes nothing a run records, so the same spec with its metrics
    reordered is the same 2 sigmas x 3 seeds = 6 runs.  Before, their ids hashed the list as
    written: the second call ran all 6 again, and sweep_report refused the `out` (every seed
    twice in a group)."""
    first = run_sweep(BASE | {"metrics": ["success", "error", "crlb"]}, tmp_path, workers=0,
                      progress=False)
    again = run_sweep(BASE | {"metrics": ["crlb", "error", "success"]}, tmp_path, workers=0,
                      progress=False)
    assert (first.ran, again.ran, again.skipped) == (6, 0, 6)
    assert (sweep_report(tmp_path, write=False).table.runs == 3).all()


def test_a_seed_recorded_twice_is_counted_as_twice(tmp_path):
    """Two specs (other `max_iter`) in one `out`: each seed of a group is there twice (one row
    per spec).  The message said "holds seed 0 6 times", the group's 3 seeds x 2 rows."""
    run_sweep(BASE, tmp_path, workers=0, progress=False)
    run_sweep(BASE | {"estimate": {"max_iter": 50}}, tmp_path, workers=0, progress=False)
    with pytest.raises(SweepError, match=r"holds seed 0 2 times"):
        sweep_report(tmp_path, write=False)
