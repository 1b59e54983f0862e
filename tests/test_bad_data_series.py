"""identify_bad_data_series: a series cleaned of gross errors snapshot by snapshot.

References: a one-shot estimate of each snapshot's readings without the bad one, built from
scratch (po.estimate); the plain series for the clean snapshots; pypower's power flow for
the readings; for a partly observable snapshot two arbitrary rows that fix the undetermined
bus instead of the restoring pseudo-measurements."""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import BadDataError
from pmuse_opt.measurements import measurement_values

SIGMA = 0.01


@pytest.fixture(scope="module")
def day():
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    lay = po.synthesize(net, V, "scada", sigma=SIGMA, rng=0)
    z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(1)
    vals = z + lay.sigma * rng.standard_normal((8, len(lay)))
    return net, V, lay, vals


def test_gross_errors_are_removed_snapshot_by_snapshot(day):
    # +30 sigma on row 17 at snapshot 2, -25 sigma on row 80 at snapshot 5: removed there
    # alone, each cleaned snapshot the estimate of its readings without the bad one; the
    # clean snapshots are the plain series' bit for bit
    net, V, lay, clean = day
    vals = clean.copy()
    vals[2, 17] += 30 * lay.sigma[17]
    vals[5, 80] -= 25 * lay.sigma[80]
    est = po.Estimator(net, lay)
    out = po.identify_bad_data_series(est, vals)
    assert [r.tolist() for r in out.removed] == [[], [], [17], [], [], [80], [], []]
    plain = est.series(vals)
    assert plain.p_value[2] < 1e-10 and plain.p_value[5] < 1e-10
    for t, bad in ((2, 17), (5, 80)):
        keep = np.arange(len(lay)) != bad
        ref = po.estimate(net, lay.subset(keep).replace(value=vals[t][keep]))
        np.testing.assert_allclose(out.V[t], ref.V, rtol=0, atol=1e-8)
        assert out.p_value[t] > 0.01 and out.dof[t] == plain.dof[t] - 1
    same = [0, 1, 3, 4, 6, 7]
    np.testing.assert_array_equal(out.V[same], plain.V[same])
    np.testing.assert_array_equal(out.p_value[same], plain.p_value[same])
    table = out.to_frame()
    assert table.groupby("snapshot")["removed"].first().tolist() == [0, 0, 1, 0, 0, 1, 0, 0]
    assert "removed" not in plain.to_frame().columns and plain.removed is None


def test_clean_snapshots_lose_nothing(day):
    # 8 clean snapshots (seed 1): none alarms at alpha 0.01, nothing removed
    net, V, lay, clean = day
    out = po.identify_bad_data_series(po.Estimator(net, lay), clean)
    assert sum(len(r) for r in out.removed) == 0 and np.all(out.p_value > 0.01)


def test_a_partly_observable_snapshot_with_a_gross_error(day):
    # snapshot 3 without every row that sees leaf bus 26 (partial=True) and +30 sigma on
    # row 17: removed, V NaN at bus 26 alone, the other buses the estimate of its readings
    # without row 17 plus two arbitrary rows fixing bus 26 (|V|^2 0.81, P -0.05)
    net, V, lay, clean = day
    def sees(i):
        if lay.branch[i] >= 0:
            return 26 in net.branch[lay.branch[i], :2]
        return lay.bus[i] == 26 or (lay.bus[i] == 25 and lay.kind[i] in ("p_inj", "q_inj"))
    out26 = np.array([sees(i) for i in range(len(lay))])
    assert not out26[17]
    vals = clean.copy()
    vals[3, out26] = np.nan
    vals[3, 17] += 30 * lay.sigma[17]
    out = po.identify_bad_data_series(po.Estimator(net, lay), vals, partial=True)
    assert out.removed[3].tolist() == [17] and out.unobserved[3] == 1
    gap = np.isnan(out.V[3])
    np.testing.assert_array_equal(net.bus_ids[gap], [26])
    keep = ~out26 & (np.arange(len(lay)) != 17)
    fix26 = po.MeasurementSet.from_records([
        {"kind": "vm2", "bus": 26, "value": 0.81, "sigma": 1.0, "source": "pseudo"},
        {"kind": "p_inj", "bus": 26, "value": -0.05, "sigma": 1.0, "source": "pseudo"}])
    ref = po.estimate(net, po.MeasurementSet.concat([lay.subset(keep).replace(
        value=vals[3][keep]), fix26]))
    np.testing.assert_allclose(out.V[3, ~gap], ref.V[~gap], rtol=0, atol=1e-8)


def test_bad_arguments_are_named_before_any_work(day, monkeypatch):
    net, V, lay, clean = day
    est = po.Estimator(net, lay)
    monkeypatch.setattr(po.Estimator, "series", lambda *a, **k: pytest.fail("worked"))
    with pytest.raises(BadDataError, match="`estimator` must be a pmuse_opt.Estimator"):
        po.identify_bad_data_series(lay, clean)
    with pytest.raises(BadDataError, match="criterion 'wls'"):
        po.identify_bad_data_series(po.Estimator(net, lay, criterion="lav"), clean)
    with pytest.raises(BadDataError, match="`alpha` must be a number in"):
        po.identify_bad_data_series(est, clean, alpha=2.0)
    with pytest.raises(BadDataError, match="`max_removed`"):
        po.identify_bad_data_series(est, clean, max_removed=-1)


def test_a_labelled_frame_and_per_snapshot_sigmas(day):
    # values as a DataFrame labelled by the layout's meters (columns shuffled), sigmas one row
    # per snapshot: the same removals and estimates as the arrays in the layout's order
    import pandas as pd

    net, V, lay, clean = day
    vals = clean.copy()
    vals[4, 40] += 40 * lay.sigma[40]
    sig = np.tile(lay.sigma, (8, 1)) * np.linspace(1.0, 1.2, 8)[:, None]
    est = po.Estimator(net, lay)
    ref = po.identify_bad_data_series(est, vals, sig)
    cols = np.random.default_rng(2).permutation(len(lay))
    frame = pd.DataFrame(vals[:, cols], columns=[lay.labels()[c] for c in cols])
    sframe = pd.DataFrame(sig[:, cols], columns=[lay.labels()[c] for c in cols])
    out = po.identify_bad_data_series(est, frame, sframe)
    assert [r.tolist() for r in out.removed] == [[], [], [], [], [40], [], [], []]
    assert [r.tolist() for r in ref.removed] == [r.tolist() for r in out.removed]
    np.testing.assert_allclose(out.V, ref.V, rtol=0, atol=1e-12)


def test_many_gross_errors_stop_at_max_removed(day):
    # 14 rows of snapshot 1 off by 40 sigma: SERIES_MAX_REMOVED (10) of them go, each one
    # of the 14, and the snapshot keeps a p-value below alpha; max_removed=2: two
    from pmuse_opt.baddata import SERIES_MAX_REMOVED

    net, V, lay, clean = day
    vals = clean.copy()
    bad = np.arange(3, len(lay), len(lay) // 14)[:14]
    vals[1, bad] += 40 * lay.sigma[bad]
    est = po.Estimator(net, lay)
    out = po.identify_bad_data_series(est, vals)
    assert len(out.removed[1]) == SERIES_MAX_REMOVED == 10 and out.p_value[1] < 0.01
    assert set(out.removed[1].tolist()) <= set(bad.tolist())
    assert all(len(out.removed[t]) == 0 for t in (0, 2, 3))
    assert len(po.identify_bad_data_series(est, vals, max_removed=2).removed[1]) == 2


def test_a_snapshot_whose_identification_fails_keeps_its_estimate(day):
    # every P reading of snapshot 1 in kW as MW (x1000): the gain is singular at that
    # estimate, identify_bad_data raises; the series goes on, that snapshot as estimated,
    # nothing removed, its p-value far below alpha, the others screened as usual
    net, V, lay, clean = day
    vals = clean.copy()
    vals[1, np.isin(lay.kind, ["p_inj", "p_flow"])] *= 1000.0
    vals[2, 17] += 30 * lay.sigma[17]
    est = po.Estimator(net, lay)
    plain = est.series(vals)
    out = po.identify_bad_data_series(est, vals)
    assert len(out.removed[1]) == 0 and out.p_value[1] < 1e-10
    np.testing.assert_array_equal(out.V[1], plain.V[1])
    assert out.removed[2].tolist() == [17]


def test_the_chi_square_screen_misses_what_every_snapshot_finds(day):
    # a 7-sigma error on row 17 at snapshot 0: J barely moves (p 0.76), so the chi-square
    # screen leaves it; screen="all" tests the largest normalised residual as
    # identify_bad_data does and removes it, the same row identify_bad_data of that
    # snapshot removes; a bad screen is named
    net, V, lay, clean = day
    vals = clean.copy()
    vals[0, 17] += 7 * lay.sigma[17]
    est = po.Estimator(net, lay)
    assert est.series(vals).p_value[0] > 0.5
    cheap = po.identify_bad_data_series(est, vals, screen="chi2")
    assert sum(len(r) for r in cheap.removed) == 0
    full = po.identify_bad_data_series(est, vals)       # screen="all", the default
    ref = po.identify_bad_data(net, est.snapshot(vals[0]))
    assert full.removed[0].tolist() == list(ref.bad) == [17]
    with pytest.raises(BadDataError, match="`screen` must be 'chi2' or 'all'"):
        po.identify_bad_data_series(est, vals, screen="lnr")


def test_the_repr_counts_cleaned_and_partial_snapshots(day):
    net, V, lay, clean = day
    vals = clean.copy()
    vals[5, 80] -= 25 * lay.sigma[80]
    out = po.identify_bad_data_series(po.Estimator(net, lay), vals)
    assert repr(out).startswith("SeriesResult(8 snapshots x 30 buses, 8 of 8 successful")
    assert ", 1 cleaned of gross errors," in repr(out)
    assert "cleaned" not in repr(po.Estimator(net, lay).series(vals))


def test_a_cleaned_snapshot_has_its_own_standard_deviations(day):
    # std=True through identify_bad_data_series: the cleaned snapshot's standard
    # deviations are those of estimate of its readings without the bad one (buses table)
    net, V, lay, clean = day
    vals = clean.copy()
    vals[2, 17] += 30 * lay.sigma[17]
    out = po.identify_bad_data_series(po.Estimator(net, lay), vals, std=True)
    assert out.removed[2].tolist() == [17]
    keep = np.arange(len(lay)) != 17
    ref = po.estimate(net, lay.subset(keep).replace(value=vals[2][keep])).buses
    np.testing.assert_allclose(out.vm_std[2], ref["vm_std"], rtol=1e-6)
    plain = po.Estimator(net, lay).series(vals, std=True)
    np.testing.assert_array_equal(out.vm_std[[0, 1, 3]], plain.vm_std[[0, 1, 3]])
    assert not np.allclose(out.vm_std[2], plain.vm_std[2], rtol=1e-6)
