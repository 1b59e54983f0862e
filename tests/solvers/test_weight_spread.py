"""SCADA down-weighted far below the PMUs (the monitor's ``scada_weight`` goes down to 1e-8).

case14 with full SCADA and PMUs at 2, 6 and 9 (sigma 0.01): the PMU rows alone leave bus 8 to
the SCADA rows, so the minimiser is well defined at every factor.  Beyond a weight ratio of
1e3 the PMU rows are precise rows; Hachtel's augmented form lost the step to rounding with
thirty redundant, inconsistent precise rows (Gauss-Newton and curvilinear ran to their
iteration limit from ``f = 3e-5``, every method failed at ``1e-7``).  The reference is an
independent Gauss-Newton whose steps are ``numpy.linalg.lstsq`` (SVD) of ``W J``.
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.build import build_model
from pmuse_opt.linalg import precise_rows
from pmuse_opt.solvers import FrameSolver, solve


@pytest.fixture(scope="module")
def setup():
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada+pmu:2,6,9", sigma=0.01, rng=0)
    return net, ms, build_model(net, ms)


def weights(ms, f):
    w = 1.0 / ms.sigma
    w[ms.source == "scada"] *= f
    return w


def lstsq_minimiser(model, w, x0):
    x = x0.copy()
    for _ in range(60):
        z = np.append(x, 1.0)
        y = np.linalg.lstsq(model.jacobian(z, dense=True) * w[:, None],
                            w * (model.b - model.evaluate(z)), rcond=None)[0]
        x += y
        if np.linalg.norm(y) <= 1e-14 * (1.0 + np.linalg.norm(x)):
            return x
    raise AssertionError("the reference did not converge")


@pytest.mark.parametrize("f", [3e-5, 1e-6, 1e-8])
def test_gauss_newton_finds_the_minimiser_at_any_scada_factor(setup, f):
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method="gauss-newton")
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("f", [3e-5, 1e-6])
@pytest.mark.parametrize("method", ["curvilinear", "lm"])
def test_damped_methods_find_it_while_the_cost_resolves_the_scada_rows(setup, f, method):
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method=method)
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("f", [1e-7, 1e-8])
@pytest.mark.parametrize("method", ["curvilinear", "lm", "gauss-newton"])
def test_below_the_cost_resolution_a_method_succeeds_exactly_or_says_it_failed(setup, f, method):
    """At ``(w_scada / w_pmu)^2 ~ 1e-18`` the SCADA rows' share of the cost is below its
    rounding, which a cost-based line search cannot see: success must still mean the
    minimiser."""
    net, ms, model = setup
    w = weights(ms, f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method=method)
    if r.success:
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-6)


def test_the_frame_solver_follows_the_minimiser_as_the_factor_falls(setup):
    net, ms, model = setup
    fs = FrameSolver(model, method="gauss-newton")
    x = net.flat_state()
    for f in (1.0, 1e-2, 1e-4, 1e-6, 1e-8):
        w = weights(ms, f)
        ref = lstsq_minimiser(model, w, net.flat_state())
        r = fs.solve(x, model.b, w)
        assert r.success, (f, r.status)
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9, err_msg=f"factor {f}")
        x = r.x


def test_a_singular_correction_solve_leaves_the_direction_uncorrected(setup):
    """The geodesic correction's solve raising the internal SingularSystem must not escape
    the curvilinear step (it is outside the step's factorization guard): the direction
    stands, scored by its exact step length (compared with best_step_length directly)."""
    from pmuse_opt.linalg.normal import SingularSystem
    from pmuse_opt.solvers import Problem
    from pmuse_opt.solvers.curvilinear import _direction, best_step_length

    net, ms, model = setup
    problem = Problem(model, 1.0 / ms.sigma, net.flat_state(), np.zeros(0, dtype=np.int64))
    x = problem.z0[problem.free].copy()
    eps = problem.residual(x)
    y = problem.system(problem.jacobian(x)).factor(0.0).step(eps)

    def singular(rhs):
        raise SingularSystem("test")

    d, e1, t, pred, corrected = _direction(problem, x, eps, y, singular, alpha=0.75,
                                           t_max=2.0, correction=True)
    e1_ref, q = problem.directional(x, y)
    assert not corrected and d is y
    assert (t, pred) == best_step_length(eps, e1_ref, q, 2.0)


# ------------------------------------------------------- nearly dependent precise rows
def _exact_step(A, r, lam):
    """``(A^T A + lam I)^{-1} A^T r`` in 60 digits (mpmath): the reference step."""
    mp = pytest.importorskip("mpmath")
    with mp.workdps(60):
        Am, rm = mp.matrix(A.tolist()), mp.matrix(r.tolist())
        G = Am.T * Am
        for i in range(A.shape[1]):
            G[i, i] += lam
        return np.array([float(v) for v in mp.lu_solve(G, Am.T * rm)])


def _near_dependent(delta, ratio, seed=0):
    """Thirty unit rows and four precise rows (weight ratio ``ratio``) whose last is the
    sum of the first two plus ``delta`` times noise: nearly dependent, inconsistent."""
    rng = np.random.default_rng(seed)
    Jn, Je = rng.standard_normal((30, 12)), rng.standard_normal((4, 12))
    Je[-1] = Je[0] + Je[1] + delta * rng.standard_normal(12)
    w = np.concatenate([np.ones(30), np.full(4, ratio)])
    return np.vstack([Jn, Je]) * w[:, None], w, w * rng.standard_normal(34)


@pytest.mark.parametrize("lam", [0.0, 1e-9, 1e-4])
@pytest.mark.parametrize("delta", [1e-4, 1e-5, 1e-6])
def test_nearly_dependent_precise_rows_give_the_exact_damped_step(delta, lam):
    """Precise rows at a pivot ratio of 7e-5..6e-7 (J_e^T's pivoted QR; above the old 1e-8
    test) went to (K2): a step 3e-8 off at 7e-5 and none at all (SingularSystem) below with
    w_e / w_n = 1e6; the QR step is the 60-digit one to 1e-9, undamped and damped (``lam``
    relative to ``scale``)."""
    from pmuse_opt.linalg.normal import DampedSystem, NormalSolver

    A, w, r = _near_dependent(delta, 1e6)
    system = DampedSystem(A, w, NormalSolver())
    y = system.factor(lam * system.scale).step(r)
    ref = _exact_step(A, r, lam * system.scale)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_dependent_rows_decides_as_the_singular_values_say(setup):
    """``_dependent_rows`` against the singular values of ``J_e`` (numpy's SVD): case30's
    zero injections (well apart: (K2)), case14's thirty PMU rows (rank 26 < 30) and the
    nearly dependent rows above (smallest singular value below 1e-3 of the largest)."""
    from pmuse_opt.linalg.normal import _dependent_rows

    def svd_dependent(Je):
        s = np.linalg.svd(Je, compute_uv=False)
        return Je.shape[0] > Je.shape[1] or s.min() <= 1e-3 * s.max()

    net30 = po.load_case("case30")
    ms30 = po.synthesize(net30, po.solve_power_flow(net30).V, "scada", zero_injection=True)
    m30 = build_model(net30, ms30)
    zi = ms30.source == "pseudo"
    net, ms, model = setup
    pmu = ms.source == "pmu"
    cases = [m30.jacobian(np.append(net30.flat_state(), 1.0), dense=True)[zi],
             model.jacobian(np.append(net.flat_state(), 1.0), dense=True)[pmu]]
    cases += [_near_dependent(d, 1e6)[0][30:] / 1e6 for d in (1e-1, 1e-5)]
    decided = [_dependent_rows(Je) for Je in cases]
    assert decided == [svd_dependent(Je) for Je in cases] == [False, True, False, True]


def test_gauss_newton_with_an_own_nearly_dependent_pmu_pair():
    """Own data: case14 with branch 2-5 a short cable (charging b = 2e-6 p.u.), current
    phasors at both its ends, the PMU at bus 9, SCADA down-weighted by 1e-5: the four
    current rows are nearly dependent (pivot ratio 9e-8, I_from + I_to = j b/2 (V_2 + V_5)).
    Before, Gauss-Newton and curvilinear ran to their iteration limit (K2); now they reach
    the minimiser of a Gauss-Newton with 60-digit steps to 1e-9."""
    from pypower.case14 import case14

    ppc = case14()
    ppc["branch"][4, 4] = 2e-6
    net = po.load_case(ppc)
    pf = po.solve_power_flow(net)
    ms1 = po.synthesize(net, pf.V, "scada+pmu:9", sigma=0.01, rng=0)
    ms2 = po.synthesize(net, pf.V, [2, 5], sigma=0.01, rng=1)
    pair = ms2.to_frame()
    keep = ((pair.branch == 4) & pair.kind.isin(["i_re", "i_im"])).fillna(False).to_numpy(bool)
    ms = po.MeasurementSet.concat([ms1, ms2.subset(np.flatnonzero(keep))])
    model = build_model(net, ms)
    w = weights(ms, 1e-5)
    x = np.concatenate([pf.V.real, pf.V.imag])
    for _ in range(30):
        z = np.append(x, 1.0)
        y = _exact_step(model.jacobian(z, dense=True) * w[:, None],
                        w * (model.b - model.evaluate(z)), 0.0)
        x = x + y
        if np.linalg.norm(y) <= 1e-14 * np.linalg.norm(x):
            break
    else:
        raise AssertionError("the reference did not converge")
    for method in ("gauss-newton", "curvilinear"):
        r = solve(model, net.flat_state(), weights=w, method=method)
        assert r.success, (method, r.message)
        np.testing.assert_allclose(r.x, x, rtol=0, atol=1e-9, err_msg=method)


def test_curvilinear_reports_a_failed_correction_solve_as_a_result():
    """The same on own data: case14 with its zero injection at bus 7 (sigma 1e-10), a PMU
    there and SCADA down-weighted by 1e-6 or 1e-7: the weights span 1e14, the QR step is
    refused and (K2) solved for the step but not for the geodesic correction (before
    1dffe26 a SingularSystem from ``solve``).  The result says whether it is the minimiser
    (Gauss-Newton with 60-digit steps)."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[7], sigma=0.01, rng=0, zero_injection=True)
    model = build_model(net, ms)
    for f in (1e-6, 1e-7):
        w = weights(ms, f)
        r = solve(model, net.flat_state(), weights=w, method="curvilinear")
        if r.success:
            x = np.concatenate([pf.V.real, pf.V.imag])
            for _ in range(30):
                z = np.append(x, 1.0)
                x = x + _exact_step(model.jacobian(z, dense=True) * w[:, None],
                                    w * (model.b - model.evaluate(z)), 0.0)
            np.testing.assert_allclose(r.x, x, rtol=0, atol=1e-6)


@pytest.mark.parametrize("method", ["gauss-newton", "curvilinear"])
def test_zero_injection_beside_a_pmu_with_weights_spread_over_1e13(method):
    """case14's zero injection at bus 7 (sigma 1e-10) and a PMU there (its currents sum to
    the injection: the precise rows are dependent), SCADA down-weighted by 1e-5: weights
    from 1e10 to 1e-3.  The QR step takes pivots spread over 1e13 (its limit is 1e14);
    with (K2) Gauss-Newton ran to its iteration limit.  The reference is Gauss-Newton with
    60-digit steps."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[7], sigma=0.01, rng=0, zero_injection=True)
    model = build_model(net, ms)
    w = weights(ms, 1e-5)
    x = np.concatenate([pf.V.real, pf.V.imag])
    for _ in range(30):
        z = np.append(x, 1.0)
        y = _exact_step(model.jacobian(z, dense=True) * w[:, None],
                        w * (model.b - model.evaluate(z)), 0.0)
        x = x + y
        if np.linalg.norm(y) <= 1e-14 * np.linalg.norm(x):
            break
    else:
        raise AssertionError("the reference did not converge")
    r = solve(model, net.flat_state(), weights=w, method=method)
    assert r.success, r.message
    np.testing.assert_allclose(r.x, x, rtol=0, atol=1e-9)


# ------------------------------------------- heavy rows the majority (none precise)
def _pmu_majority(case, skip, f):
    """PMUs at every bus but ``skip`` (the buses only SCADA then determines: case14's 8,
    case118's 9) and the SCADA injections and squared magnitudes, weights times ``f``: the
    PMU rows are the majority, so none is above 1e3 times the median (no precise row)."""
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    pmu = [int(b) for b in net.bus_ids if int(b) not in skip]
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=0.01, rng=0)
    ms = ms.subset((ms.source != "scada") | np.isin(ms.kind, ["p_inj", "q_inj", "vm2"]))
    return net, ms, build_model(net, ms), weights(ms, f)


@pytest.mark.parametrize("case, skip, f, method", [
    ("case14", (7, 8), 1e-6, "lm"), ("case14", (7, 8), 1e-7, "curvilinear"),
    ("case14", (7, 8), 1e-7, "lm"), ("case118", (9, 10), 1e-6, "lm"),
    ("case118", (9, 10), 1e-7, "curvilinear"), ("case118", (9, 10), 1e-7, "lm")])
def test_pmu_majority_success_means_the_minimiser(case, skip, f, method):
    """With PMUs at most buses beside down-weighted SCADA no row is precise, and the
    relative gradient test cannot see the light rows (their share of ``A^T eps`` is below
    1e-6): lm and curvilinear ended 0.26 p.u. (case14, dense) and 0.61 p.u. (case118,
    sparse) from the minimiser at the bus only SCADA sees (5e-5 for lm on case118 at
    1e-6) with success=True.  Success must mean the minimiser (the SVD reference)."""
    net, ms, model, w = _pmu_majority(case, skip, f)
    assert not precise_rows(w).any()
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method=method)
    if r.success:
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-6)
    else:
        assert r.status == -3, r.message


@pytest.mark.parametrize("case, skip", [("case14", (7, 8)), ("case118", (9, 10))])
def test_pmu_majority_gauss_newton_still_verified(case, skip):
    """The step test that replaced the gradient test there accepts the minimiser: Gauss-Newton
    at a factor of 1e-6, within 1e-9 of the SVD reference, keeps success."""
    net, ms, model, w = _pmu_majority(case, skip, 1e-6)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = solve(model, net.flat_state(), weights=w, method="gauss-newton")
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-9)


def test_pmu_majority_frame_solver_dense_path_success_means_the_minimiser():
    """The compiled dense frame path checked stationarity by the gradient test too:
    curvilinear at a factor of 1e-7 ended 0.24 p.u. from the minimiser with success=True."""
    net, ms, model, w = _pmu_majority("case14", (7, 8), 1e-7)
    ref = lstsq_minimiser(model, w, net.flat_state())
    r = FrameSolver(model, method="curvilinear").solve(net.flat_state(), model.b, w)
    assert r.dense
    if r.success:
        np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-6)
    else:
        assert r.status == -3


@pytest.mark.parametrize("f, seed", [(1e-5, 3), (1e-8, 0)])
def test_pmu_majority_frame_solver_dense_path_keeps_the_minimiser(f, seed):
    """Warm-started 1e-3 from the minimiser (case30 without PMUs at 26, 29 and 30, SCADA
    times f).  At 1e-5 the compiled curvilinear loop's step lengths (the cubic's root near
    1 lost to cancellation) left it 1.0e-8 from the SVD minimiser, which its gradient test
    (run where the weights span more than 1e3, beside the step test) called not stationary
    (-3; solve() from the same start: success); at 1e-8 it stopped with -3 0.01-0.1 p.u.
    from it."""
    net, ms, model, w = _pmu_majority("case30", (26, 29, 30), f)
    ref = lstsq_minimiser(model, w, net.flat_state())
    x0 = ref + 1e-3 * np.random.default_rng(seed).standard_normal(ref.size)
    r = FrameSolver(model, method="curvilinear").solve(x0, model.b, w)
    assert r.dense
    assert r.success, r.message
    np.testing.assert_allclose(r.x, ref, rtol=0, atol=1e-6)


# ------------------------------------- the step length of a short step (curvilinear)
def _case30_load_step():
    """case30 with the paper's PMUs (1, 10, 12, 27) and full SCADA, exact readings of
    pypower's power flow with loads and generation times 1.002; the start is the power
    flow at 1.0 (the previous frame)."""
    import copy
    from pypower.api import ppoption, runpf
    from pypower.case30 import case30
    from pmuse_opt.measurements import measurement_values

    ppc = case30()
    net = po.load_case(ppc)

    def truth(s):
        c = copy.deepcopy(ppc)
        c["bus"][:, 2:4] *= s
        c["gen"][:, 1] *= s
        r, ok = runpf(c, ppoption(VERBOSE=0, OUT_ALL=0))
        assert ok
        return r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8]))

    V0, V1 = truth(1.0), truth(1.002)
    ms = po.synthesize(net, V0, "scada", pmu=[1, 10, 12, 27], sigma=0.0, record_sigma=0.01)
    b = measurement_values(net, V1, ms.kind, ms.bus, ms.branch, ms.side)
    return ms, build_model(net, ms).with_target(b), po.voltage_to_state(V0), \
        po.voltage_to_state(V1)


@pytest.mark.parametrize("f", [1e-7, 1e-8])
def test_curvilinear_frame_follows_a_load_step_with_scada_down_weighted(f):
    """The PMU rows are constraints; the first step's length (the root near 1 of a cubic
    with one near 1e17) was lost to cancellation: t = 0, no step taken, status -3 at
    1.4e-4 from the truth, where Gauss-Newton and lm found it to 1e-12."""
    ms, model, x0, xt = _case30_load_step()
    w = weights(ms, f)
    fs = FrameSolver(model, method="curvilinear")
    for r in (fs.solve(x0, model.b, w), solve(model, x0, weights=w, method="curvilinear")):
        assert r.success, r.message
        np.testing.assert_allclose(r.x, xt, rtol=0, atol=1e-10)
