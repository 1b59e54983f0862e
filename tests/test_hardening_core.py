"""Hardening of the core entry points against inputs outside the listed classes.

Each case was, before the fix, a plausible wrong answer (a boolean mask read as indices,
a repeated PMU counted twice, ``"1_0"`` read as bus 10, a complex array with its
imaginary part dropped) or a builtin/library exception (``OverflowError`` on ``10**400``,
``TypeError``, ``AttributeError``, numpy's "truth value is ambiguous" ``ValueError``,
``RuntimeWarning`` overflow).  Now each gets the project's error naming the item, or the
right answer checked against an independent reference.
"""

import warnings

import numpy as np
import pytest
from pypower.api import case14

import pmuse_opt as po
from pmuse_opt.residuals import normalised_residuals
from tests.conftest import case_truth

BIG = 10 ** 400          # an int that float() cannot hold


@pytest.fixture(scope="module")
def setup():
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1], sigma=0.01, rng=0)
    return net, pf, ms, po.build_model(net, ms)


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    """A ComplexWarning or RuntimeWarning (overflow) is a failure here, not noise."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _case(**tables):
    c = case14()
    d = {k: c[k] for k in ("baseMVA", "bus", "gen", "branch")}
    d.update(tables)
    return d


# ---------------------------------------------------------------------- load_case
def test_case_tables_refuse_non_real_entries():
    bus = case14()["bus"]
    for table, pattern in [(bus.astype(complex), r"table `bus` row 0 column 0 is complex"),
                           (bus.astype(str), r"table `bus` row 0 column 0 is not a number: "
                                             r".*'1\.0'"),
                           (bus.astype(bool), r"table `bus` row 0 column 0 is not a number")]:
        with pytest.raises(po.CaseError, match=pattern):
            po.load_case(_case(bus=table))


def test_case_base_and_taps_that_overflow_are_refused():
    with pytest.raises(po.CaseError, match=r"`baseMVA` must be positive and finite"):
        po.load_case(_case(baseMVA=BIG))
    with pytest.raises(po.CaseError, match=r"`baseMVA` = .* below the smallest normal"):
        po.load_case(_case(baseMVA=1e-320))
    branch = case14()["branch"].copy()
    branch[0, 8] = 1e300
    with pytest.raises(po.CaseError, match=r"table `branch` row 0 column TAP = 1e\+300"):
        po.load_case(_case(branch=branch))
    bus = case14()["bus"].copy()
    bus[3, 2] = 1e300                      # PD / baseMVA(1e-10) overflows
    with pytest.raises(po.CaseError, match=r"table `bus` row 3 column PD .* overflows"):
        po.load_case(_case(baseMVA=1e-10, bus=bus))


def test_power_flow_loads_must_be_real_numbers(setup):
    net = setup[0]
    n = net.ppc["bus"].shape[0]
    with pytest.raises(po.CaseError, match=r"`loads` must be real"):
        po.solve_power_flow(net, loads=np.ones((n, 2)) * (1 + 1j))
    with pytest.raises(po.CaseError, match=r"`loads` must be an array of real numbers.*<U"):
        po.solve_power_flow(net, loads=np.full((n, 2), "1.0"))
    with pytest.raises(po.CaseError, match=r"`gen_p` must be an array of real numbers.*bool"):
        po.solve_power_flow(net, gen_p=np.ones(net.ppc["gen"].shape[0], dtype=bool))


# ---------------------------------------------------------------------- synthesize
def test_repeated_pmus_are_refused(setup):
    net, pf, _, _ = setup
    for plan, kw in [("scada", {"pmu": [1, 1]}), ("pmu:4,4", {}), ([2, 2], {}),
                     ("pmu:3", {"pmu": [3]})]:
        with pytest.raises(po.MeasurementError, match=r"PMU bus \d+ is listed twice"):
            po.synthesize(net, pf.V, plan, **kw)
    # "pmu:1+pmu:2" used to keep only bus 2, silently
    with pytest.raises(po.MeasurementError, match=r"the part 'pmu' is given twice"):
        po.synthesize(net, pf.V, "pmu:1+pmu:2")


def test_plan_strings_take_ascii_digits_only(setup):
    net, pf, _, _ = setup
    for bad in ("pmu:1_0", "pmu:\u0661"):       # int() reads 10 and 1
        with pytest.raises(po.MeasurementError, match=r"must be comma-separated integer"):
            po.synthesize(net, pf.V, bad)
    with pytest.raises(po.MeasurementError, match=r"got bytes"):
        po.synthesize(net, pf.V, b"scada")


def test_plan_fields_are_validated(setup):
    net, pf, _, _ = setup
    for kwargs, pattern in [({"pmu": (1.5,)}, r"`Plan.pmu` must hold integer bus ids; got 1.5"),
                            ({"pmu": ("2",)}, r"`Plan.pmu` must hold integer bus ids; got '2'"),
                            ({"pmu": (True,)}, r"`Plan.pmu` must hold integer bus ids; got True"),
                            ({"pmu": 5}, r"`Plan.pmu` must be a sequence"),
                            ({"scada": "no"}, r"`Plan.scada` must be True or False")]:
        with pytest.raises(po.MeasurementError, match=pattern):
            po.Plan(**kwargs)
    assert po.Plan(scada=True, pmu=[np.int64(4)]).pmu == (4,)


def test_synthesize_huge_integers_and_float_seeds(setup):
    net, pf, _, _ = setup
    for kwargs, pattern in [({"sigma": BIG}, r"`sigma` must be a finite number"),
                            ({"sigma": {"p_inj": BIG}}, r"`sigma\['p_inj'\]`"),
                            ({"record_sigma": BIG}, r"`record_sigma`"),
                            ({"t": BIG}, r"`t` must be a finite number"),
                            ({"pmu": [BIG]}, r"`pmu` must hold integer bus ids"),
                            ({"rng": BIG}, r"`rng` must be None"),
                            ({"zero_injection": True, "zero_injection_sigma": BIG},
                             r"`zero_injection_sigma`"),
                            ({"zero_injection": True, "zero_injection_sigma": True},
                             r"`zero_injection_sigma`")]:
        with pytest.raises(po.MeasurementError, match=pattern):
            po.synthesize(net, pf.V, "scada", **kwargs)
    # an integral float seed is that integer seed (was numpy's TypeError)
    a = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3.0)
    noise = np.random.default_rng(3).standard_normal(len(a)) * 0.01
    b = po.synthesize(net, pf.V, "scada")                         # exact values
    np.testing.assert_allclose(a.value - b.value, noise, rtol=0, atol=1e-15)


def test_synthesize_refuses_a_voltage_whose_measurements_overflow(setup):
    net, pf, _, _ = setup
    with pytest.raises(po.MeasurementError, match=r"`V` is too large: measurement 0 \(p_inj\)"):
        po.synthesize(net, pf.V * 1e200, "scada")


# ---------------------------------------------------------------------- MeasurementSet
def test_records_container_and_fields():
    rec = {"kind": "vm2", "bus": 1, "value": 1.0, "sigma": 0.01}
    for records, pattern in [(None, r"`records` must be an iterable of mappings.*NoneType"),
                             (5, r"got int"), (rec, r"got a single dict \(wrap it in a list\)")]:
        with pytest.raises(po.MeasurementError, match=pattern):
            po.MeasurementSet.from_records(records)
    for edit, pattern in [({"bus": BIG}, r"field `bus` = 1000.* is out of range"),
                          ({"value": BIG}, r"field `value` must be finite"),
                          ({"sigma": BIG}, r"field `sigma` must be finite"),
                          ({"t": BIG}, r"field `t` must be finite"),
                          ({"rho": 0.5}, r"field `rho` = 0.5 is given without a `partner`")]:
        with pytest.raises(po.MeasurementError, match=pattern):
            po.MeasurementSet.from_records([rec | edit])
    with pytest.raises(po.MeasurementError, match=r"`net` must be a Network"):
        po.MeasurementSet.from_records([rec], net="case14")


def test_set_methods_refuse_malformed_arguments(setup):
    net, _, ms, _ = setup
    for index in (0, [[0, 1]], None):
        with pytest.raises(po.MeasurementError, match=r"not a 1-D index"):
            ms.subset(index)
    with pytest.raises(po.MeasurementError, match=r"got a single MeasurementSet"):
        po.MeasurementSet.concat(ms)
    with pytest.raises(po.MeasurementError, match=r"`sets` must be a sequence.*NoneType"):
        po.MeasurementSet.concat(None)
    for call in (lambda: ms.drop_buses("case14", [1]), lambda: ms.check_against(None)):
        with pytest.raises(po.MeasurementError, match=r"`net` must be a Network"):
            call()
    with pytest.raises(po.MeasurementError, match=r"`i` must be a measurement index"):
        ms.describe(10 ** 6)
    cols = {f: getattr(ms, f) for f in ("kind", "bus", "branch", "side", "value", "sigma",
                                        "t", "source")}
    partner = np.full(len(ms), -1.0)
    partner[1] = 1e30                   # numpy's cast wraps it (RuntimeWarning)
    rho = np.zeros(len(ms))
    rho[1] = 0.5
    with pytest.raises(po.MeasurementError, match=r"column `partner` holds a row out of range"):
        po.MeasurementSet(**cols, partner=partner, rho=rho)


# ---------------------------------------------------------------------- QuadraticModel
def test_model_refuses_complex_string_and_ragged_input(setup):
    _, pf, ms, model = setup
    z = np.append(pf.state, 1.0)
    for call, pattern in [(lambda: model.evaluate(z + 0j), r"`z` must be real"),
                          (lambda: model.jacobian(z + 1j), r"`z` must be real"),
                          (lambda: model.bilinear(list(z + 1j)), r"`z` must be real"),
                          (lambda: model.homogenise(pf.state + 0j), r"`x` must be real"),
                          (lambda: model.with_target(model.b + 0j), r"`b` must be real"),
                          (lambda: model.with_target(["a"] * model.m), r"`b` must be an array "
                                                                       r"of real numbers"),
                          (lambda: model.evaluate([[1], [1, 2]]), r"`z` must be an array"),
                          (lambda: model.evaluate(np.full(z.shape, np.nan)), r"`z` must be "
                                                                             r"finite; entry 0"),
                          (lambda: model.check_weights(np.ones(model.m, bool)), r"dtype bool"),
                          (lambda: model.jacobian(z, dense="no"), r"`dense` must be True"),
                          (lambda: model.label(10 ** 6), r"`i` must be a form index")]:
        with pytest.raises(po.ModelError, match=pattern):
            call()


def test_from_triplets_validates_sizes_and_indices():
    Q = po.QuadraticModel.from_triplets
    for args, kwargs, pattern in [
            ((None, 1, [0], [0], [0], [1.0]), {}, r"`n` must be a positive integer; got None"),
            ((1.5, 1, [0], [0], [0], [1.0]), {}, r"`n` must be a positive integer; got 1.5"),
            (("3", 1, [0], [0], [0], [1.0]), {}, r"`n` must be a positive integer; got '3'"),
            ((True, 1, [0], [0], [0], [1.0]), {}, r"`n` must be a positive integer; got True"),
            ((BIG, 1, [0], [0], [0], [1.0]), {}, r"`n` must be a positive integer below 2\*\*53"),
            ((2, 2, [0.5], [0], [0], [1.0]), {}, r"`rows` must hold integer indices; got 0.5"),
            ((2, 2, ["1"], [0], [0], [1.0]), {}, r"`rows` must be an array of integer indices"),
            ((2, 2, [BIG], [0], [0], [1.0]), {}, r"`rows` must be an array of integer indices"),
            ((2, 2, [0], [np.nan], [0], [1.0]), {}, r"`a` must hold integer indices; got nan"),
            ((2, 2, [0], [0], [0], np.array([1 + 1j])), {}, r"`values` must be real"),
            ((2, 2, [0], [0], [0], [1.0]), {"labels": 5}, r"`labels` must be a sequence"),
            ((2, 2, [0], [0], [0], [1.0]), {"target": np.array([1j, 0])}, r"`target` must be real")]:
        with pytest.raises(po.ModelError, match=pattern):
            Q(*args, **kwargs)
    with pytest.raises(po.ModelError, match=r"`forms` must be real"):
        po.QuadraticModel.from_dense(np.ones((1, 2, 2)) * (1 + 1j))


def test_model_subset_takes_a_boolean_mask_as_a_mask(setup):
    _, _, _, model = setup
    mask = np.zeros(model.m, dtype=bool)
    mask[[3, 7]] = True                       # was read as the indices 0 and 1, m times
    sub = model.subset(mask)
    ref = model.subset([3, 7])
    assert sub.m == 2
    np.testing.assert_array_equal(sub.b, model.b[[3, 7]])
    np.testing.assert_array_equal(sub.vals, ref.vals)
    with pytest.raises(po.ModelError, match=r"boolean mask must have shape"):
        model.subset(mask[:5])
    with pytest.raises(po.ModelError, match=r"`rows` must be 1-D"):
        model.subset([[0, 1]])


# ---------------------------------------------------------------------- solve
def test_solve_fixed_refuses_a_boolean_mask(setup):
    net, _, ms, model = setup
    x0 = net.flat_state()
    mask = np.zeros(model.n, dtype=bool)
    mask[net.n_bus] = True                    # was read as the indices 1 and 0
    for fixed, pattern in [(mask, r"not a boolean mask; pass np.flatnonzero"),
                           (True, r"not a boolean mask"),
                           (["14"], r"`fixed` must hold integer indices in 0\.\.27"),
                           ([BIG], r"`fixed` must hold integer indices"),
                           ([[14]], r"`fixed` must be a 1-D sequence"),
                           ([14 + 0j], r"`fixed` must hold integer indices")]:
        with pytest.raises(po.SolverError, match=pattern):
            po.solve(model, x0, weights=1 / ms.sigma, fixed=fixed)


def test_solve_refuses_complex_bool_and_huge_arguments(setup):
    net, _, ms, model = setup
    x0, w = net.flat_state(), 1 / ms.sigma
    for kwargs, err, pattern in [
            ({"weights": w + 0j}, po.ModelError, r"`weights` must be real"),
            ({"weights": list(w + 1j)}, po.ModelError, r"`weights` must be real"),
            ({"weights": np.full(model.m, "1")}, po.ModelError, r"`weights` must be an array "
                                                                r"of real numbers"),
            ({"weights": [BIG] * model.m}, po.ModelError, r"dtype object"),
            ({"b": model.b + 0j}, po.ModelError, r"`b` must be real"),
            ({"tol": BIG}, po.SolverError, r"`tol` must be a finite number"),
            ({"xtol": BIG}, po.SolverError, r"`xtol` must be a finite number"),
            ({"method": "paper", "mu": BIG}, po.SolverError, r"option `mu` of method 'paper'"),
            ({"method": "huber", "huber_c": BIG}, po.SolverError, r"option `huber_c`")]:
        with pytest.raises(err, match=pattern):
            po.solve(model, x0, **kwargs)
    with pytest.raises(po.SolverError, match=r"`x0` must be an array of real numbers; got "
                                             r"dtype bool"):
        po.solve(model, np.ones(model.n, dtype=bool), weights=w)
    # an integer max_iter beyond float64 is just a large budget: the answer of the default
    ref = po.solve(model, x0, weights=w)
    res = po.solve(model, x0, weights=w, max_iter=BIG)
    assert res.success and ref.success
    np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- crlb
def test_crlb_reference_and_noise(setup):
    net, pf, ms, _ = setup
    for ref in (np.array([1, 2]), True, "SLACK"):
        with pytest.raises(po.SolverError, match=r"`reference` must be 'auto', 'slack' or None"):
            po.crlb(net, ms, pf.V, reference=ref)
    bound = po.crlb(net, ms, pf.V)
    for noise, pattern in [(np.ones(len(ms)) + 1j, r"got dtype complex"),
                           (np.full(len(ms), "1"), r"got dtype <U1")]:
        with pytest.raises(po.SolverError, match=r"`noise` must be \d+ real measurement errors; "
                                                 + pattern):
            bound.linear_error(noise)


# ---------------------------------------------------------------------- bad data
def test_bad_data_options_beyond_float64(setup):
    net, _, ms, _ = setup
    for kwargs, pattern in [({"alpha": BIG}, r"`alpha` must be a number in \(0, 1\)"),
                            ({"critical_tol": BIG}, r"`critical_tol` must be a number"),
                            ({"threshold": BIG}, r"`threshold` must be a positive finite")]:
        with pytest.raises(po.BadDataError, match=pattern):
            po.identify_bad_data(net, ms, **kwargs)


def test_normalised_residuals_refuse_a_foreign_result(setup):
    net, pf, ms, _ = setup
    res = po.estimate(net, ms)
    other = po.synthesize(net, pf.V, "scada", pmu=[1], sigma=0.01, rng=5)   # same layout
    with pytest.raises(po.BadDataError, match=r"estimate of another measurement set"):
        normalised_residuals(net, other, res)
    net9, pf9 = case_truth("case9")
    with pytest.raises(po.BadDataError, match=r"estimate on another network \(case14"):
        normalised_residuals(net9, po.synthesize(net9, pf9.V, "scada"), res)
    for kwargs, pattern in [({"critical_tol": -1}, r"`critical_tol` must be a number in"),
                            ({"critical_tol": float("nan")}, r"`critical_tol`"),
                            ({"critical_tol": BIG}, r"`critical_tol`"),
                            ({"model": "x"}, r"`model` must be build_model")]:
        with pytest.raises(po.BadDataError, match=pattern):
            normalised_residuals(net, ms, res, **kwargs)
    with pytest.raises(po.BadDataError, match=r"`result` must be the EstimationResult"):
        normalised_residuals(net, ms, None)
    with pytest.raises(po.BadDataError, match=r"`net` must be a Network"):
        normalised_residuals("case14", ms, res)


# ---------------------------------------------------------------------- observability
def test_observability_options(setup):
    net, _, ms, _ = setup
    arr = np.array([1, 2])
    for kwargs, pattern in [({"reference": arr}, r"`reference` must be"),
                            ({"method": arr}, r"`method` must be"),
                            ({"null_rtol": arr}, r"`null_rtol` must be a number in \(0, 1\)"),
                            ({"null_rtol": 1e300}, r"`null_rtol`"),
                            ({"touch_tol": 1e300}, r"`touch_tol`"),     # every bus observable
                            ({"crit_tol": 1e300}, r"`crit_tol`"),       # every meter critical
                            ({"weak_std": True}, r"`weak_std` must be a number"),
                            ({"weak_std": BIG}, r"`weak_std`"),
                            ({"x0": np.full(2 * net.n_bus, "1")}, r"`x0` must be 'flat' or an "
                                                                  r"array of numbers"),
                            ({"x0": np.ones(2 * net.n_bus, bool)}, r"dtype bool"),
                            ({"x0": [[1], [1, 2]]}, r"`x0` must be 'flat' or an array"),
                            ({"model": "x"}, r"`model` must be a QuadraticModel")]:
        with pytest.raises(po.ObservabilityError, match=pattern):
            po.check_observability(net, ms, **kwargs)
    part = ms.subset(np.flatnonzero(ms.kind != "p_inj"))
    for kwargs, pattern in [({"sigma": True}, r"`sigma` must be a positive number"),
                            ({"sigma": "a"}, r"`sigma`"), ({"sigma": BIG}, r"`sigma`"),
                            ({"sigma": 1e-320}, r"`sigma`"),
                            ({"candidates": arr}, r"`candidates` must be"),
                            ({"bogus": 1}, r"does not take option\(s\) \['bogus'\]")]:
        with pytest.raises(po.ObservabilityError, match=pattern):
            po.restore_observability(net, part, **kwargs)
