"""estimate(): the case's own angle reference, precise meters as constraints, bad starts.

References: the power-flow truth (pypower ``runpf``) for the reference; for precise
meters the optimality (KKT) conditions of the equality-constrained least-squares problem,
checked with the direct complex measurement formulas and finite differences.
"""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.measurements import measurement_values
from tests.conftest import PMU, case_truth


# ---------------------------------------------------------------------- angle reference
@pytest.mark.parametrize("case", ["case118", "case300", "case2869pegase", "case_ACTIVSg10k"])
def test_exact_scada_gives_the_power_flow_state(case):
    """No rotation left: the estimate is in the case's own angle reference."""
    net, pf = case_truth(case)
    ms = po.synthesize(net, pf.V, "scada")
    res = po.estimate(net, ms)
    assert res.success
    np.testing.assert_allclose(res.V, pf.V, rtol=0, atol=1e-8)
    assert np.degrees(np.angle(res.V[net.slack_index])) == pytest.approx(net.slack_angle,
                                                                          abs=1e-9)


def test_slack_angles_of_the_cases_are_the_bus_tables():
    """case118's slack (bus 69) is at 30 degrees, case_ACTIVSg10k's at -49.41."""
    net118, _ = case_truth("case118")
    assert net118.slack_bus == 69 and net118.slack_angle == 30.0
    net10k, _ = case_truth("case_ACTIVSg10k")
    assert net10k.slack_angle == pytest.approx(-49.41, abs=0.005)


def test_reference_angle_chooses_another_convention():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada")
    res = po.estimate(net, ms, reference_angle=0.0)
    np.testing.assert_allclose(res.V, pf.V * np.exp(-1j * np.deg2rad(30.0)), atol=1e-8)
    # the cost is rotation invariant: both conventions fit the data exactly
    assert res.cost < 1e-8
    with pytest.raises(po.SolverError, match="`reference_angle`"):
        po.estimate(net, ms, reference_angle="north")


def test_pmu_phasors_keep_their_own_reference():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case118"])
    res = po.estimate(net, ms)
    np.testing.assert_allclose(res.V, pf.V, atol=1e-8)
    assert "PMU phasors fix" in res.info["reference"]
    # the phasors are in the case's own reference (the truth's): an angle for the slack
    # would be ignored, so it is refused, as with reference=None (which fixes none)
    with pytest.raises(po.SolverError, match="`reference_angle` applies only .* PMU phasors"):
        po.estimate(net, ms, reference_angle=0.0)
    scada = po.synthesize(net, pf.V, "scada")
    with pytest.raises(po.SolverError, match="`reference_angle` applies only .* reference=None"):
        po.Estimator(net, scada, reference=None, reference_angle=30.0)


# ---------------------------------------------------------------------- precise meters
def _assert_constrained_optimum(net, ms, V, rtol=1e-7):
    """KKT conditions of min sum_n ((b - h)/sigma)^2 s.t. h_e = b_e (the precise rows).

    Independent of the solvers: h by the direct complex formulas, its Jacobian by central
    differences, the null space of the constraint Jacobian by a dense SVD.  At the
    constrained minimiser the gradient of the objective projected on that null space
    vanishes and the constraints hold.
    """
    precise = ms.sigma < 1e-6
    N = net.n_bus
    x = np.concatenate([V.real, V.imag])
    if not ms.has_phasor:  # the rotation about the slack is not determined: drop v_im there
        keep = np.flatnonzero(np.arange(2 * N) != N + net.slack_index)
    else:
        keep = np.arange(2 * N)

    def h(xx):
        return measurement_values(net, xx[:N] + 1j * xx[N:], ms.kind, ms.bus, ms.branch,
                                  ms.side)

    J = np.empty((len(ms), keep.size))
    for c, j in enumerate(keep):
        d = np.zeros(2 * N)
        d[j] = 1e-6
        J[:, c] = (h(x + d) - h(x - d)) / 2e-6
    r = ms.value - h(x)
    assert np.abs(r[precise]).max() < 1e-11
    w2 = 1.0 / ms.sigma[~precise] ** 2
    grad = J[~precise].T @ (w2 * r[~precise])
    _, s, Vt = np.linalg.svd(J[precise])
    null = Vt[np.sum(s > 1e-10 * s.max()):]
    scale = np.abs(J[~precise].T) @ (w2 * np.abs(r[~precise]))
    assert np.linalg.norm(null @ grad) <= rtol * np.linalg.norm(scale)


def test_one_very_precise_meter_is_observable_and_honoured():
    """sigma 1e-10 at a zero-injection bus beside 1e-2 meters: a constraint, not a rank loss."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case14"], sigma=0.01, rng=3)
    zi = int(net.zero_injection_buses[0])
    i = int(np.flatnonzero((ms.kind == "p_inj") & (ms.bus == zi))[0])
    value, sigma = ms.value.copy(), ms.sigma.copy()
    value[i], sigma[i] = 0.0, 1e-10
    ms = ms.replace(value=value, sigma=sigma)
    res = po.estimate(net, ms)
    assert res.success and list(res.info["precise"]) == [i]
    _assert_constrained_optimum(net, ms, res.V)


@pytest.mark.parametrize("method", ["curvilinear", "gauss-newton", "lm"])
def test_zero_injection_pseudo_measurements(method):
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU["case30"], sigma=0.01, rng=0,
                       zero_injection=True)
    # the zero-injection buses straight from the case tables: no load, shunt or generator
    bus, gen = net.ppc["bus"], net.ppc["gen"]
    expect = sorted(int(b) for b, pd, qd, gs, bs in bus[:, [0, 2, 3, 4, 5]]
                    if pd == qd == gs == bs == 0 and b not in set(gen[gen[:, 7] > 0, 0]))
    pseudo = ms.source == "pseudo"
    assert sorted(set(ms.bus[pseudo].tolist())) == expect
    assert np.all(ms.value[pseudo] == 0) and np.all(ms.sigma[pseudo] == 1e-10)
    # the metered injections at those buses were replaced, not duplicated
    inj = np.isin(ms.kind, ("p_inj", "q_inj")) & np.isin(ms.bus, expect)
    assert inj.sum() == 2 * len(expect)
    res = po.estimate(net, ms, method=method)
    assert res.success
    _assert_constrained_optimum(net, ms, res.V)


def test_exact_data_with_zero_injections_recover_the_truth():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", zero_injection=True)
    res = po.estimate(net, ms)
    np.testing.assert_allclose(res.V, pf.V, atol=1e-8)


# ---------------------------------------------------------------------- starts
def test_zero_start_is_degenerate_not_unobservable():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    with pytest.raises(po.SolverError, match="degenerate"):
        po.estimate(net, ms, x0=np.zeros(2 * net.n_bus))


@pytest.mark.parametrize("x0, pattern", [
    ("nan", r"`x0` must be finite; entry 3 is nan"),
    ("inf", r"`x0` must be finite; entry 3 is inf"),
    ("complex2N", r"a complex `x0` must hold the N = 14 bus voltages"),
    ("short", r"`x0` must have length 2N = 28"),
    ("text", r"`x0` must be 'flat' or an array"),
])
def test_bad_starts_are_named_before_any_work(x0, pattern):
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    x = net.flat_state()
    x0 = {"nan": np.where(np.arange(28) == 3, np.nan, x),
          "inf": np.where(np.arange(28) == 3, np.inf, x),
          "complex2N": x.astype(complex), "short": x[:5], "text": "warm"}[x0]
    with pytest.raises(po.SolverError, match=pattern):
        po.estimate(net, ms, x0=x0)


@pytest.mark.parametrize("sigma", [1e-1, 1e-3, 1e-5])
@pytest.mark.parametrize("method", ["curvilinear", "gauss-newton"])
def test_precise_meters_at_every_weight_ratio(method, sigma):
    """Zero injections at 1e-10 beside meters at sigma: weight ratios 1e9 ... 1e5."""
    net, pf = case_truth("case30")
    pmu = PMU["case30"] if sigma == 1e-1 else None
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=sigma, rng=7, zero_injection=True)
    res = po.estimate(net, ms, method=method)
    assert res.success and res.nit > 0
    _assert_constrained_optimum(net, ms, res.V)


def test_a_sigma_whose_weight_overflows_is_refused_naming_it():
    """1/sigma = inf for a subnormal sigma: refused when the measurement set is formed (a
    MeasurementError naming the row, before any estimate, so no observability error and no
    numpy warning)."""
    import warnings

    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(po.MeasurementError,
                           match=r"measurement 3 \(p_inj\): at bus 4, field `sigma` = 9.99989e-321 .*overflow"):
            ms.replace(sigma=np.where(np.arange(len(ms)) == 3, 1e-320, ms.sigma))


@pytest.mark.parametrize("c", [1e-6, 1e15, 1e20])
def test_a_uniform_scaling_of_the_sigmas_gives_the_same_estimate(c):
    """Termination relative to the data's scale (at c = 1e15 the flat start used to pass
    an absolute ||eps|| <= 1e-12 test: status 1 after 0 iterations, 0.08 p.u. off)."""
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada")
    res = po.estimate(net, ms.replace(sigma=ms.sigma * c))
    assert res.success and res.nit > 0
    np.testing.assert_allclose(res.V, pf.V, rtol=0, atol=1e-8)