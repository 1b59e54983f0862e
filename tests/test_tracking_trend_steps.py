"""A gross error arriving with a load step, in both transitions of the dense tracker, the
rows a load step leaves where they were, and the bad-data candidate of a sudden change ("a
gross error in one PMU row and a step of one noise row") against its definition by weighted
least squares."""

import numpy as np
import pytest
from scipy import stats

from pmuse_opt.build import build_model
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.tracking import CONSISTENCY_OPTIONS, Tracker

from .test_tracking import SIGMA, _load_step_run, _scada_pmu_2_9, case14  # noqa: F401

#: the closest-to-consistency variant without its common mode (``CONSISTENCY_OPTIONS``
#: but ``common_mode``; ``benchmarks/tracking.py``'s CLOSEST)
CLOSEST = {k: v for k, v in CONSISTENCY_OPTIONS.items() if k != "common_mode"}


@pytest.mark.parametrize("step_mw, options", [
    (20.0, {"transition": "random-walk"}), (20.0, {"transition": "trend"}), (20.0, CLOSEST),
    (40.0, {"transition": "random-walk"})],
    ids=["random-walk", "trend", "trend-closest", "random-walk-40MW"])
def test_gross_error_arriving_with_a_load_step_is_flagged(case14, step_mw, options):
    """A 20-sigma error on one PMU value in the very frame of a load step at bus 13 (case14,
    PMUs at buses 2 and 9, full SCADA every 30 frames, the power flow's truth): the frame is
    a sudden change (the step) and the injected value alone is flagged.  With a tight prior
    before the step (the trend identifies a smaller ``d`` for the other rows) or a larger
    step, the step's own whitened residual on a clean row exceeded the gross error's (a 20 MW
    step: -26.8 with the trend, about -50 with the closest variant's priors, against 18.9),
    so the row of the largest whitened residual was a clean one (before, 1 and 0 of these 3
    trials were flagged, and 1 of 3 with the random walk and a 40 MW step); with the closest
    variant's priors the bad value also leaked 0.28 of its whitened residual into a
    neighbouring current's (4.98 against the threshold 4.5) when the others were judged
    with it."""
    lay = _scada_pmu_2_9(case14)
    rng = np.random.default_rng(1)
    for bad in np.flatnonzero(lay.source == "pmu")[[0, 5, 11]]:
        _, out, _ = _load_step_run(case14, lay, 13, 41, rng, bad=bad, step_mw=step_mw,
                                   **options)
        assert out.flagged[bad] and out.flagged.sum() == 1


@pytest.mark.parametrize("options", [{"transition": "random-walk"}, CLOSEST],
                         ids=["random-walk", "trend-closest"])
@pytest.mark.parametrize("bus", [4, 10, 13, 14])
def test_a_load_step_leaves_the_reactive_injection_where_it_was(case14, bus, options):
    """A 20 MW step of the active load at one bus (case14, PMUs at buses 2 and 9, full SCADA
    every 30 frames, the power flow's truth): the reactive injection at that bus does not
    move (its load's ``Q`` is unchanged), so in the step's frame its estimate moves by no
    more than a Kalman correction of that row does, within three of its standard deviations
    before the step, and no second sudden change is declared in the five frames after.  The
    linear update moves ``x`` along ``T^{-1}`` of the step and leaves the step's
    second-order term in the other rows: with the closest variant's priors ``Q`` at bus 14
    moved by 7.9 and at bus 10 by 3.9 of those deviations, and a second change was
    declared three frames after the step at bus 14."""
    net = case14
    lay = _scada_pmu_2_9(net)
    q_b = MeasurementSet.from_records([{"kind": "q_inj", "bus": bus, "value": 0.0,
                                        "sigma": 1.0}])
    model = build_model(net, q_b)
    before = {}

    def check(k, tr, out):
        if k >= 40:      # the state consistent with its covariance through the change
            assert out.nees < stats.chi2.ppf(0.999, 2 * net.n_bus), (k, out.nees)
        x = np.append(out.state, 1.0)
        if k == 39:
            g = model.jacobian(x, dense=True)[0]
            before.update(q=model.evaluate(x)[0], sd=np.sqrt(g @ tr.covariance @ g))
        elif k == 40:
            assert abs(model.evaluate(x)[0] - before["q"]) < 3 * before["sd"]

    _load_step_run(net, lay, bus, 46, np.random.default_rng(1), each=check, **options)


def _pair_glr(Sm, nu, gi, i):
    """The chi-square reduction of fitting a gross error in row ``i`` and a step along
    ``gi`` to ``nu ~ N(0, Sm)``, by weighted least squares on the whitened problem."""
    L = np.linalg.cholesky(Sm)
    A = np.zeros((nu.size, 2))
    A[i, 0], A[:, 1] = 1.0, gi
    Aw, bw = np.linalg.solve(L, A), np.linalg.solve(L, nu)
    theta = np.linalg.lstsq(Aw, bw, rcond=None)[0]
    return bw @ bw - np.sum((bw - Aw @ theta) ** 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joint_candidate_is_the_best_pair_by_weighted_least_squares(case14, seed):
    """The candidate of a sudden change's bad-data test when the row of the largest
    whitened residual is not explained away (``Tracker._joint_candidate``): over the PMU
    rows ``i`` and the noise rows ``j`` that can step, the pair of largest likelihood ratio
    of "a gross error in ``i`` and a step along ``g_j``".  Against the same ratio from a
    generic weighted least-squares fit of the two unknowns, on innovations made of a
    planted error and a planted step (the planted row is found, and it is the best pair's
    row)."""
    rng = np.random.default_rng(seed)
    lay = _scada_pmu_2_9(case14)
    tr = Tracker(case14, lay, form="dense", transition="trend")
    pmu_rows = np.flatnonzero(lay.source == "pmu")
    Jy = tr._L[pmu_rows] @ tr.Tinv
    n = tr.n
    A = rng.standard_normal((2 * n, 2 * n)) * 1e-3
    P = A @ A.T + 1e-6 * np.eye(2 * n)       # a prior of (y, v) with the slopes' block
    s2 = np.full(pmu_rows.size, SIGMA ** 2)
    inno0 = tr._innovations(Jy, P, s2, np.zeros(pmu_rows.size))
    Sm = inno0["Sm"].copy()
    L = np.linalg.cholesky(Sm)
    ok = tr._one_row_steps(Jy, inno0)[2]
    j = int(rng.choice(np.flatnonzero(ok)))
    i = int(rng.integers(pmu_rows.size))
    nu = L @ rng.standard_normal(pmu_rows.size) + 40 * np.sqrt(Sm[i, i]) * np.eye(
        pmu_rows.size)[i] + Jy[:, j] * 30 * np.sqrt(SIGMA ** 2 / (Jy[:, j] @ Jy[:, j]))
    inno = tr._innovations(Jy, P, s2, nu)
    got = tr._joint_candidate(Jy, inno, np.ones(pmu_rows.size, dtype=bool))
    G = Jy[:, :tr.n_noise]
    best = np.array([max(_pair_glr(Sm, nu, G[:, jj], ii) for jj in np.flatnonzero(ok))
                     for ii in range(pmu_rows.size)])
    assert got == int(np.argmax(best)) == i
    # the closed form's value at the planted pair against the fit's, to the fit's rounding
    a, b, _ = tr._one_row_steps(Jy, inno)
    Si = np.linalg.inv(Sm)
    u, h, s = Si @ nu, (Si @ G[:, j])[i], Si[i, i]
    lam = (u[i] ** 2 * b[j] - 2 * u[i] * a[j] * h + a[j] ** 2 * s) / (s * b[j] - h * h)
    np.testing.assert_allclose(lam, _pair_glr(Sm, nu, G[:, j], i), rtol=1e-6)


def test_joint_candidate_without_a_row_that_can_step(case14):
    """No noise row can step (every row held): no candidate (-1), the change is raised in
    the shape of ``d``."""
    lay = _scada_pmu_2_9(case14)
    tr = Tracker(case14, lay, form="dense", transition="trend")
    tr._held = np.arange(tr.n_noise)
    pmu_rows = np.flatnonzero(lay.source == "pmu")
    Jy = tr._L[pmu_rows] @ tr.Tinv
    inno = tr._innovations(Jy, np.eye(2 * tr.n) * 1e-4, np.full(pmu_rows.size, 1e-6),
                           np.ones(pmu_rows.size))
    assert tr._joint_candidate(Jy, inno, np.ones(pmu_rows.size, bool)) == -1
