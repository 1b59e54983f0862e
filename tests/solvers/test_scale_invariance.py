"""Termination relative to the data's scale; sigmas outside the representable range refused.

Claims (pmuse_opt.solvers._core, module docstring):

* every termination test is relative to the weighted data, so scaling every sigma by
  ``c`` leaves the iterates of Gauss-Newton, curvilinear, LM (and LAV's minimiser)
  unchanged in exact arithmetic: the estimate is the same for ``c`` from 1e-140 to 1e152
  (before, ``c >= 1e15`` stopped at the flat start, status 1 after 0 iterations);
* Algorithm I is not scale invariant by design (``mu = ||W Atil||`` scales like ``W``,
  ``A^T A`` like ``W^2``), but it no longer stops at iteration 0 with a wrong answer;
* a sigma whose ``1/sigma^2`` is not a normal float64 (sigma outside
  ``[2^-511, 2^511]``) is refused, naming the row, with no numpy warning.

References: the power-flow truth (exact data), the estimate at ``c = 1`` (a metamorphic
relation, with the tolerance from the conditioning at the solution), ``numpy.roots``,
and ``numpy.finfo`` for the representable range.
"""

import warnings

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.measurements import SIGMA_MAX, SIGMA_MIN
from pmuse_opt.solvers import FrameSolver
from pmuse_opt.solvers._core import Problem, default_tol
from pmuse_opt.solvers.curvilinear import best_step_length
from pmuse_opt.solvers.step_kernels import real_cubic_roots
from tests.conftest import case_truth

SCALES = [1e-140, 1e-6, 1e-3, 1.0, 1e3, 1e6, 1e12, 1e15, 1e20, 1e152]
INVARIANT = ["curvilinear", "gauss-newton", "lm"]


def _scaled(ms, c):
    return ms.replace(sigma=ms.sigma * c)


@pytest.fixture(scope="module")
def case14_noisy():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=5)
    return net, pf, ms


def _agreement_tolerance(net, ms, V, xtol=1e-12):
    """How far apart two runs that each pass the termination tests may end: each stops
    within the xtol test's estimated remaining error, ``xtol ||x||``, of the WLS
    minimiser, itself determined to ``eps_mach cond(A)^2 ||x||`` (least squares with a
    nonzero residual); so ``2 (xtol + eps_mach cond(A)^2) ||x||``, with ``cond(A)`` from a
    dense SVD of the weighted Jacobian at the solution (free coordinates: the slack's
    v_im is fixed, in the frame where the slack's angle is 0)."""
    model = po.build_model(net, ms)
    N = net.n_bus
    rot = np.exp(-1j * np.angle(V[net.slack_index]))
    xr = np.concatenate([(V * rot).real, (V * rot).imag])
    free = np.flatnonzero(np.arange(2 * N) != N + net.slack_index)
    A = (1.0 / ms.sigma)[:, None] * model.jacobian(np.append(xr, 1.0), free, dense=True)
    s = np.linalg.svd(A, compute_uv=False)
    cond = s.max() / s.min()
    return 2 * (xtol + np.finfo(float).eps * cond**2) * np.linalg.norm(xr)


@pytest.mark.parametrize("method", INVARIANT)
def test_exact_data_give_the_power_flow_state_at_every_scale(method):
    """The reported bug: every sigma times 1e15 stopped at the flat start (error 0.08)."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for c in SCALES:
            res = po.estimate(net, _scaled(ms, c), method=method)
            assert res.success and res.nit > 0, (c, res.status, res.nit)
            np.testing.assert_allclose(res.V, pf.V, rtol=0, atol=1e-8, err_msg=f"c={c}")


@pytest.mark.parametrize("method", INVARIANT)
def test_noisy_estimate_is_the_same_at_every_scale(method, case14_noisy):
    net, pf, ms = case14_noisy
    ref = po.estimate(net, ms, method=method)
    assert ref.success
    atol = _agreement_tolerance(net, ms, ref.V)
    assert atol < 1e-10  # the claim: the same estimate to ~1e-10 (here 1.6e-11)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for c in SCALES:
            res = po.estimate(net, _scaled(ms, c), method=method)
            assert res.success and res.nit > 0, (c, res.status, res.nit)
            np.testing.assert_allclose(res.V, ref.V, rtol=0, atol=atol, err_msg=f"c={c}")
            # the cost scales like 1/c (weighted residuals)
            np.testing.assert_allclose(res.cost * c, ref.cost, rtol=1e-9)


@pytest.mark.parametrize("case, seed", [("case14", 5), ("case14", 6), ("case30", 0),
                                        ("case30", 1), ("case57", 2)])
def test_lm_reaches_the_gauss_newton_minimiser(case, seed):
    """Near the minimiser the computed cost cannot judge a step: its rounding (hundreds of
    ulps, each residual a sum of terms of size |V|^2 |Y| / sigma) exceeds the predicted
    decrease, and LM stopped at status 3 about 1e-9 from the minimiser (case14, seed 5),
    iteration-for-iteration luck deciding whether it did; a step the linear model and the
    gradient call a decrease at that level is now taken (``lm._rounding_tie``).  Reference:
    Gauss-Newton's minimiser (step test), within the conditioning tolerance."""
    net, pf = case_truth(case)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=seed)
    gn = po.estimate(net, ms, method="gauss-newton")
    lm = po.estimate(net, ms, method="lm")
    assert gn.success and lm.success
    atol = _agreement_tolerance(net, ms, gn.V)
    assert atol < 1e-10
    np.testing.assert_allclose(lm.V, gn.V, rtol=0, atol=atol)


def test_lav_minimiser_is_the_same_at_every_scale(case14_noisy):
    """The LAV step LP is posed at a fixed scale (HiGHS's tolerances are absolute): at
    c = 1e20 it used to predict no decrease at the start (status 3, 0 iterations)."""
    net, pf, ms = case14_noisy
    ref = po.estimate(net, ms, criterion="lav")
    assert ref.success and ref.nit > 0
    for c in [1e-60, 1e-6, 1e6, 1e20, 1e60]:
        res = po.estimate(net, _scaled(ms, c), criterion="lav")
        assert res.success and res.nit > 0, (c, res.status, res.nit)
        np.testing.assert_allclose(res.V, ref.V, rtol=0, atol=1e-10, err_msg=f"c={c}")


@pytest.mark.parametrize("c", [1e15, 1e20])
def test_algorithm_one_no_longer_stops_at_the_start_with_a_wrong_answer(c):
    """Algorithm I's damping is not scale free (the paper's step (8)); at huge sigmas it
    may fail to converge, but it must not report success at iteration 0."""
    net, pf = case_truth("case14")
    ms = _scaled(po.synthesize(net, pf.V, "scada"), c)
    res = po.estimate(net, ms, method="paper", max_iter=50)
    assert res.nit > 0 and res.status != 1
    if res.success:
        np.testing.assert_allclose(res.V, pf.V, rtol=0, atol=1e-8)


def test_default_tol_is_relative_to_the_weighted_data():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    model = po.build_model(net, ms)
    for c in [1e-3, 1.0, 1e15]:
        w = 1.0 / (ms.sigma * c)
        p = Problem(model, w, net.flat_state())
        assert default_tol(p) == pytest.approx(1e-12 * np.sqrt(np.sum((w * ms.value) ** 2)),
                                               rel=1e-12)
    # all targets zero: the weights' norm (a unit error on every row)
    p = Problem(model.with_target(np.zeros(model.m)), np.full(model.m, 4.0), net.flat_state())
    assert default_tol(p) == pytest.approx(1e-12 * 4.0 * np.sqrt(model.m), rel=1e-12)


def test_frame_solver_is_scale_free(case14_noisy):
    net, pf, ms = case14_noisy
    model = po.build_model(net, ms)
    x0 = net.flat_state()
    fixed = [net.n_bus + net.slack_index]
    fs = FrameSolver(model, fixed=fixed)
    ref = fs.solve(x0, ms.value, 1.0 / ms.sigma)
    assert ref.success and ref.nit > 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for c in [1e-6, 1e15, 1e20]:
            got = fs.solve(x0, ms.value, 1.0 / (ms.sigma * c))
            assert got.success and got.nit > 0, (c, got.status, got.nit)
            np.testing.assert_allclose(got.x, ref.x, rtol=0, atol=1e-10, err_msg=f"c={c}")


# ---------------------------------------------------------------------- the cubic
@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1.0, 1e150, 1e300])
def test_cubic_roots_do_not_depend_on_the_scale_of_the_coefficients(scale):
    rng = np.random.default_rng(11)
    for _ in range(20):
        r = np.sort(rng.uniform(-3, 3, 3))
        coef = np.poly(r) * rng.uniform(0.5, 2.0)
        got = np.sort(real_cubic_roots(*(coef * scale)))
        ref = np.sort(np.roots(coef).real)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7)  # roots conditioned by gaps


def test_best_step_length_is_scale_free():
    rng = np.random.default_rng(12)
    e0, e1, e2 = rng.standard_normal((3, 40))
    t, v = best_step_length(e0, e1, e2)
    for s in [1e-150, 1e150]:
        ts, vs = best_step_length(e0 * s, e1 * s, e2 * s)
        assert ts == pytest.approx(t, rel=1e-12)
        assert vs == pytest.approx(v * s, rel=1e-12)


# ---------------------------------------------------------------------- refusals
def test_the_representable_range_is_where_one_over_sigma_squared_is_normal():
    """[2^-511, 2^511]: 1/sigma^2 from 2^-1022 (the smallest normal float64) to 2^1022
    (a factor 4 below overflow); a factor 2 beyond either end it is not representable."""
    fi = np.finfo(float)
    assert 1.0 / SIGMA_MAX**2 == fi.tiny and np.isfinite(1.0 / SIGMA_MIN**2)
    with np.errstate(over="ignore", under="ignore"):
        assert np.isinf(1.0 / np.float64(SIGMA_MIN / 2) ** 2)
        assert 1.0 / np.float64(2 * SIGMA_MAX) ** 2 < fi.tiny        # subnormal
        assert 1.0 / np.nextafter(SIGMA_MAX, np.inf) ** 2 < fi.tiny


@pytest.mark.parametrize("sigma, what", [(1e-300, "overflow"), (1e-160, "overflow"),
                                         (1e300, "underflow"), (1e160, "underflow"),
                                         (np.nextafter(SIGMA_MIN, 0.0), "overflow"),
                                         (np.nextafter(SIGMA_MAX, np.inf), "underflow")])
def test_a_sigma_outside_the_range_is_refused_naming_the_row(sigma, what):
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    k = 3
    assert ms.kind[k] == "p_inj" and ms.bus[k] == 4
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(po.MeasurementError,
                           match=rf"measurement 3 \(p_inj\): at bus 4, field `sigma` = "
                                 rf".*{what}"):
            ms.replace(sigma=np.where(np.arange(len(ms)) == k, sigma, ms.sigma))


@pytest.mark.parametrize("k, sigma", [(3, SIGMA_MIN), (5, SIGMA_MAX)])
def test_the_range_ends_are_accepted_and_never_silently_wrong(k, sigma):
    """One sigma at an end of the range beside 0.01 meters: accepted, no warning.  The
    tiny one is a constraint of weight ratio 1e156 (a p_inj of value -0.478, not a zero
    injection), the huge one a meter without weight.  Gauss-Newton gives the power-flow
    state from exact data; every method either does too or reports failure."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    sig = ms.sigma.copy()
    sig[k] = sigma
    ms = ms.replace(sigma=sig)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        for method in INVARIANT:
            res = po.estimate(net, ms, method=method)
            if method == "gauss-newton":
                assert res.success
            if res.success:
                np.testing.assert_allclose(res.V, pf.V, rtol=0, atol=1e-8, err_msg=method)


@pytest.mark.parametrize("weight, what", [(1e200, "overflows"), (1e-200, "underflows")])
def test_raw_weights_outside_the_range_are_refused(weight, what):
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    model = po.build_model(net, ms)
    w = np.full(model.m, 100.0)
    w[3] = weight
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(po.ModelError, match=rf"measurement 3 \(.*bus 4\).*{what}"):
            po.solve(model, net.flat_state(), weights=w)
        with pytest.raises(po.ModelError, match=rf"measurement 3 \(.*bus 4\).*{what}"):
            FrameSolver(model).solve(net.flat_state(), ms.value, w)


@pytest.mark.parametrize("method", INVARIANT)
def test_case118_exact_data_at_tiny_sigmas_give_the_pypower_state(method):
    """On case118 (2x2 block factorization) every sigma times 1e-90 or 1e-140 failed at
    iteration 0 ("singular"): the solve's residual check summed squares of a right-hand
    side of order w^2 (~1e187), which overflowed.  Reference: pypower's runpf."""
    from pypower.api import case118, ppoption, runpf

    r, ok = runpf(case118(), ppoption(VERBOSE=0, OUT_ALL=0))
    assert ok
    V_ref = r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8]))
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada")
    for c in (1e-90, 1e-140):
        res = po.estimate(net, _scaled(ms, c), method=method)
        assert res.success and res.nit > 0, (c, res.status, res.message)
        np.testing.assert_allclose(res.V, V_ref, rtol=0, atol=1e-8, err_msg=f"c={c}")
