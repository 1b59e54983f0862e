"""Review of the solver options (pmuse_opt.solve / Estimator), each against an independent
reference: scipy.optimize.least_squares on the same weighted residuals."""

import numpy as np
import pytest
import scipy.optimize as so

import pmuse_opt as po
from tests.conftest import case_model


def _scipy_minimiser(model, w, x0):
    """The WLS minimiser by scipy (finite-difference Jacobian), all coordinates free."""
    def r(x):
        return w * (model.b - model.evaluate(np.append(x, 1.0)))
    out = so.least_squares(r, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, x_scale="jac")
    return out.x


@pytest.mark.parametrize("method, option", [("curvilinear", "max_rejects"),
                                            ("lm", "max_rejects")])
def test_an_integral_float_integer_option_is_taken_as_an_integer(method, option):
    """`max_rejects=3.0` passes the checks (an integral float is accepted for an integer
    option) and then reached range() as a float: TypeError.  Now it is an int, and the
    solve ends at scipy's minimiser."""
    net, pf, ms, model, w = case_model("case14", sigma=0.01, seed=1)
    ref = _scipy_minimiser(model, w, np.r_[pf.V.real, pf.V.imag])
    for value in (3.0, np.float64(3.0)):
        res = po.solve(model, net.flat_state(), weights=w, method=method, **{option: value})
        assert res.success
        np.testing.assert_allclose(res.x, ref, atol=1e-7)
    res = po.estimate(net, ms, method=method, **{option: 3.0})   # through the Estimator
    assert res.success
    np.testing.assert_allclose(np.r_[res.V.real, res.V.imag], ref, atol=1e-7)


@pytest.mark.parametrize("pmu", [True, False])
def test_a_start_with_buses_at_zero_volts_is_no_evidence_against_the_layout(pmu):
    """x0 with half the buses at 0 V (valid: not all zero) made the first estimate raise
    NotObservableError (rank deficiency 3-4 on case14) for an observable layout: the
    check ran at the start, where those buses' Jacobian vanishes.  Now the estimate is the
    power-flow truth (exact data, pypower), and an unobservable layout is still refused."""
    net, pf, ms, model, w = case_model("case14", pmu=pmu)
    N = net.n_bus
    V0 = np.ones(N, dtype=complex)
    V0[: N // 2] = 0.0
    res = po.estimate(net, ms, x0=V0)
    assert res.success
    np.testing.assert_allclose(res.V, pf.V, atol=1e-8)
    few = ms.subset(np.isin(ms.kind, ["p_inj", "vm2"]) & (ms.bus <= 5))
    with pytest.raises(po.NotObservableError, match="rank deficiency"):
        po.estimate(net, few, x0=V0)


@pytest.mark.parametrize("criterion, method, option, match", [
    ("wls", "curvilinear", {"t_max": 0.0}, "t_max > 0"),
    ("wls", "curvilinear", {"max_rejects": 0}, "max_rejects >= 1"),
    ("wls", "lm", {"tau": 0.0}, "tau > 0"),
    ("wls", "paper", {"mu": 0.0}, "`mu`"),
    ("wls", "paper", {"step": "qr"}, "`step`"),
    ("huber", "huber", {"huber_c": 0.0}, "`huber_c`"),
    ("huber", "huber", {"step": "dutter"}, "`step`"),
    ("lav", "lav", {"radius": 0.0}, "`radius`"),
    ("lav", "lav", {"threshold": 0.0}, "`threshold`"),
    ("lav", "lav", {"lp": "glpk"}, "`lp`"),
])
def test_option_values_the_method_refuses_are_refused_when_the_estimator_is_built(
        criterion, method, option, match, monkeypatch):
    """The Estimator promises to refuse an invalid argument before any work; these values
    passed its checks and were refused only at the first estimate (for a robust
    criterion after the whole WLS start), or on each Dask worker."""
    net, pf, ms, model, w = case_model("case14")
    import pmuse_opt.estimator as est_mod

    def no_work(*a, **k):
        raise AssertionError("the model was built before the options were checked")
    monkeypatch.setattr(est_mod, "build_model", no_work)
    with pytest.raises(po.SolverError, match=match):
        po.Estimator(net, ms, criterion=criterion, method=method, **option)


@pytest.mark.parametrize("mu", ["1.0", True])
def test_the_paper_damping_must_be_a_number(mu):
    """`mu` (default None, so check_options cannot type it) went through float(): the
    string '1.0' and True were taken as the damping 1.0."""
    net, pf, ms, model, w = case_model("case14")
    with pytest.raises(po.SolverError, match="`mu` must be a positive number"):
        po.solve(model, net.flat_state(), weights=w, method="paper", mu=mu, max_iter=3)
    with pytest.raises(po.SolverError, match="`mu` must be a positive number"):
        po.Estimator(net, ms, method="paper", mu=mu)


@pytest.mark.parametrize("method", ["gauss-newton", "lm", "curvilinear"])
def test_a_loose_xtol_failure_names_the_step_test(method):
    """xtol = 1e-2 ends the run before the minimiser (the default run's point is far
    from it), so the stationarity check refuses it (-3); the message said only "not
    stationary", now it names the loose step test and the remedy."""
    net = po.load_case("case14")
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", sigma=0.01, rng=0)
    loose = po.estimate(net, ms, method=method, xtol=1e-2)
    ref = po.estimate(net, ms, method=method)
    assert ref.success and not loose.success and loose.status == -3
    assert np.abs(loose.x - ref.x).max() > 1e-8
    assert "xtol = 0.01" in loose.message and "lower xtol" in loose.message


@pytest.mark.parametrize("ftol, gtol", [(0, 0), (0.0, 1e-17), (1e-17, 1e-15)])
def test_scipy_lm_takes_tolerances_below_machine_epsilon(ftol, gtol):
    """ftol / gtol pass the option checks as numbers >= 0, but scipy's MINPACK ('lm')
    raised a bare ValueError for any below eps, after the model, the observability check
    and the start: now they are eps (the test off in effect), and the solve ends at the
    minimiser of scipy run here with its own tolerances."""
    net, pf, ms, model, w = case_model("case14", sigma=0.01, seed=1)
    ref = _scipy_minimiser(model, w, np.r_[pf.V.real, pf.V.imag])
    res = po.solve(model, net.flat_state(), weights=w, method="scipy-lm", ftol=ftol,
                   gtol=gtol, xtol=0)
    assert res.success
    np.testing.assert_allclose(res.x, ref, atol=1e-7)
    res = po.Estimator(net, ms, method="scipy-lm", ftol=ftol, gtol=gtol).estimate()
    assert res.success
    np.testing.assert_allclose(np.r_[res.V.real, res.V.imag], ref, atol=1e-7)


@pytest.mark.parametrize("method, options", [
    ("curvilinear", {"max_rejects": 1e300}), ("curvilinear", {"max_rejects": 2 ** 64}),
    ("curvilinear", {"max_iter": 10 ** 30}), ("gauss-newton", {"max_iter": 1e300})])
def test_frame_solver_takes_counts_beyond_int64_as_solve_does(method, options):
    """An integer option or max_iter beyond int64 ("no limit") passes the checks, and
    pmuse_opt.solve takes it; FrameSolver's compiled loop raised numba's TypingError
    (1e300) or OverflowError (2**64), or gave status -3 where 2**63 was compiled as
    uint64.  Now the frame ends at scipy's minimiser, on the dense path."""
    from pmuse_opt.solvers import FrameSolver

    net, pf, ms, model, w = case_model("case14", sigma=0.01, seed=1)
    ref = _scipy_minimiser(model, w, np.r_[pf.V.real, pf.V.imag])
    fs = FrameSolver(model, method=method, **options)
    out = fs.solve(net.flat_state(), model.b, weights=w)
    assert fs.dense and out.dense and out.success
    np.testing.assert_allclose(out.x, ref, atol=1e-7)
    res = po.solve(model, net.flat_state(), weights=w, method=method, **options)
    np.testing.assert_allclose(res.x, ref, atol=1e-7)
