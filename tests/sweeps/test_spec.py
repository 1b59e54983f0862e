"""Sweep specs: the Cartesian product, deterministic run ids, and validation that names
the bad key before anything runs: duplicates in any list, items that do not resolve on a
case (PMU buses, measurement rows, random counts), unbounded counts."""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt import SweepError
from pmuse_opt.sweeps import load_spec
from pmuse_opt.sweeps.spec import MAX_RUNS

BASE = {"name": "t", "cases": ["case14"], "sigmas": [0.01, 0.02], "seeds": 3,
        "methods": ["curvilinear", "gauss-newton"],
        "placements": [{"name": "scada"}, {"name": "every3", "pmu": {"every": 3}}]}


def test_product_and_ids():
    spec = load_spec(BASE)
    runs = spec.runs()
    assert len(runs) == len(spec) == 1 * 2 * 2 * 1 * 3 * 2 * 1
    assert len({r.run_id for r in runs}) == len(runs)
    assert [r.run_id for r in load_spec(dict(BASE)).runs()] == [r.run_id for r in runs]
    # the noise key does not depend on the method: every method sees the same values
    by_method = {}
    for r in runs:
        by_method.setdefault(r.method, []).append(r.noise_key())
    assert by_method["curvilinear"] == by_method["gauss-newton"]
    # seeds as a table; changing a definition changes the ids
    spec2 = load_spec(BASE | {"seeds": {"start": 1, "count": 2}, "sigmas": [0.01]})
    assert [r.seed for r in spec2.runs()][:2] == [1, 1]
    assert {r.run_id for r in spec2.runs()} <= {r.run_id for r in runs}


def test_robust_criteria_run_their_own_method():
    spec = load_spec(BASE | {"criteria": ["wls", "lav", "huber"], "sigmas": [0.01],
                             "placements": [{"name": "scada"}]})
    pairs = [(r.method, r.criterion) for r in spec.runs() if r.seed == 0]
    assert pairs == [("curvilinear", "wls"), ("gauss-newton", "wls"), ("lav", "lav"),
                     ("huber", "huber")]
    assert len(spec) == 4 * 3


def test_toml_file(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "x"\ncases = ["case14"]\nsigmas = [0.01]\nseeds = [4, 7]\n'
                 '[[gross_errors]]\nname = "one"\nsize = 20\ncount = 1\nkinds = ["p_flow"]\n')
    spec = load_spec(p)
    assert [r.seed for r in spec.runs()] == [4, 7]
    assert spec.gross_errors[0].size == 20.0 and spec.placements[0].name == "scada"
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(SweepError, match="not valid TOML"):
        load_spec(bad)


@pytest.mark.parametrize("change, key", [
    ({"cases": ["case_nope"]}, r"cases\[0\]"),
    ({"sigmas": [0.01, -1]}, r"sigmas\[1\]"),
    ({"seeds": 0}, "seeds"),
    ({"methods": ["newton"]}, r"methods\[0\]"),
    ({"methods": ["curvilinear", "lav"]}, r"methods\[1\]"),
    ({"criteria": ["l3"]}, r"criteria\[0\]"),
    ({"metrics": ["speed"]}, r"metrics\[0\]"),
    ({"formulations": ["tikhonov", "shor-sdp"]}, r"formulations\[1\]"),
    ({"formulations": ["trust-region-x"]}, r"formulations\[0\]"),
    ({"formulations": ["tikhonov"], "formulation": {"solver": "OSQP-X"}},
     "formulation.solver"),
    ({"formulations": ["tikhonov"], "formulation": {"iterations": 0}},
     "formulation.iterations"),
    ({"formulations": ["tikhonov"], "formulation": {"tol": 1}}, "formulation"),
    ({"formulation": {"solver": "SCS"}}, "formulation"),
    ({"placements": [{"name": "a", "pmu": "best"}]}, r"placements\[0\].pmu"),
    ({"placements": [{"name": "a"}, {"name": "a"}]}, r"placements\[1\].name"),
    ({"placements": [{"name": "a", "pmu": {"every": 0}}]}, r"placements\[0\].pmu.every"),
    ({"placements": [{"name": "a", "scada": False}]}, r"placements\[0\]"),
    ({"gross_errors": [{"name": "g", "size": 5}]}, r"gross_errors\[0\]"),
    ({"gross_errors": [{"name": "g", "size": 5, "count": 1, "kinds": ["volt"]}]},
     r"gross_errors\[0\].kinds"),
    ({"estimate": {"max_iter": -2}}, "estimate.max_iter"),
    ({"estimate": {"lam": 1}}, "estimate"),
    ({"zero_injection": "yes"}, "zero_injection"),
])
def test_invalid_spec_names_the_key(change, key):
    with pytest.raises(SweepError, match=key):
        load_spec(BASE | change)


def test_missing_key():
    d = dict(BASE)
    del d["sigmas"]
    with pytest.raises(SweepError, match="`sigmas`"):
        load_spec(d)
    with pytest.raises(SweepError, match="cannot be read"):
        load_spec("/nonexistent/spec.toml")


# ---------------------------------------------------------------------- duplicates
@pytest.mark.parametrize("change, message", [
    ({"sigmas": [0.01, 0.01]}, r"`sigmas` lists the value 0\.01 twice \(`sigmas\[0\]`"),
    ({"sigmas": [0.01, 0.02, 1e-2]}, r"`sigmas` lists .* twice .*`sigmas\[2\]` = 0\.01"),
    ({"seeds": [4, 7, 4]}, r"`seeds` lists the seed 4 twice"),
    ({"cases": ["case14", "case14"]}, r"`cases` lists .*'case14' twice"),
    ({"methods": ["curvilinear", "gauss-newton", "curvilinear"]},
     r"`methods` lists the value 'curvilinear' twice"),
    ({"criteria": ["wls", "huber", "huber"]}, r"`criteria` lists the value 'huber' twice"),
    ({"metrics": ["cost", "cost"]}, r"`metrics` lists the value 'cost' twice"),
    ({"formulations": ["tikhonov", "tikhonov"]}, r"`formulations` lists .*'tikhonov' twice"),
    ({"placements": [{"name": "a", "pmu": [1, 6, 1]}]},
     r"`placements\[0\].pmu` lists the bus 1 twice"),
    ({"placements": [{"name": "a", "pmu": {"case14": [2, 2]}}]},
     r"`placements\[0\].pmu.case14` lists the bus 2 twice"),
    # two names for the same measurements: the same runs twice
    ({"placements": [{"name": "a", "pmu": [1, 6]}, {"name": "b", "pmu": [6, 1]}]},
     r"`placements\[1\]` \('b'\) selects the same measurements as `placements\[0\]` \('a'\)"),
    ({"placements": [{"name": "a", "pmu": "all"}, {"name": "b", "pmu": {"every": 1}}]},
     r"`placements\[1\]` \('b'\) selects the same measurements"),
    ({"placements": [{"name": "s"}, {"name": "t", "scada": True, "pmu": []}]},
     r"`placements\[1\]` \('t'\) selects the same measurements"),
    ({"gross_errors": [{"name": "none"}, {"name": "nothing", "size": 0}]},
     r"`gross_errors\[1\]` \('nothing'\) has the same definition as `gross_errors\[0\]`"),
    # rows and kinds in another order: the same rows get the same errors
    ({"gross_errors": [{"name": "a", "size": 5, "rows": [3, 8]},
                       {"name": "b", "size": 5.0, "rows": [8, 3]}]},
     r"`gross_errors\[1\]` \('b'\) has the same definition as `gross_errors\[0\]` \('a'\)"),
    ({"gross_errors": [{"name": "a", "size": 5, "count": 1, "kinds": ["p_flow", "q_inj"]},
                       {"name": "b", "size": 5, "count": 1, "kinds": ["q_inj", "p_flow"]}]},
     r"`gross_errors\[1\]` \('b'\) has the same definition as `gross_errors\[0\]` \('a'\)"),
    ({"gross_errors": [{"name": "g", "size": 5, "rows": [3, 8, 3]}]},
     r"`gross_errors\[0\].rows` lists the row 3 twice"),
    ({"gross_errors": [{"name": "g", "size": 5, "count": 1, "kinds": ["p_flow", "p_flow"]}]},
     r"`gross_errors\[0\].kinds` lists the kind 'p_flow' twice"),
    ({"gross_errors": [{"name": "g", "size": 0, "rows": [3]}]},
     r"`gross_errors\[0\]` has `rows` or `count` but size 0"),
])
def test_duplicates_are_refused(change, message):
    with pytest.raises(SweepError, match=message):
        load_spec(BASE | change)


def test_duplicate_sigmas_used_to_repeat_run_ids():
    # the refused spec would have had two runs per id; distinct values give distinct ids
    runs = load_spec(BASE | {"sigmas": [0.01, 0.010000001]}).runs()
    assert len({r.run_id for r in runs}) == len(runs)


# ---------------------------------------------------------------------- items vs the cases
def _n_scada(case):
    # docs/sweeps.md: P/Q injections and |V|^2 at every bus, P/Q flows at both ends of every
    # in-service branch
    net = po.load_case(case)
    return 3 * net.n_bus + 4 * int(np.count_nonzero(net.branch_in_service))


def test_items_are_resolved_against_every_case():
    n14 = _n_scada("case14")
    assert n14 == 3 * 14 + 4 * 20
    cases = {"cases": ["case14", "case30"]}
    refused = [
        ({"placements": [{"name": "s"}, {"name": "nobus", "pmu": [1, 999]}]},
         r"`placements\[1\].pmu\[1\]` = 999 is not a bus of 'case14' \(its bus ids: 1\.\.14\)"),
        (cases | {"placements": [{"name": "p", "pmu": [2, 20]}]},
         r"`placements\[0\].pmu\[1\]` = 20 is not a bus of 'case14'"),
        (cases | {"placements": [{"name": "p", "pmu": {"case14": [1], "case30": [31]}}]},
         r"`placements\[0\].pmu.case30\[0\]` = 31 is not a bus of 'case30' \(its bus ids: "
         r"1\.\.30\)"),
        (cases | {"placements": [{"name": "p", "pmu": {"case14": [1]}}]},
         r"`placements\[0\].pmu` gives no PMU buses for the case\(s\) \['case30'\]"),
        ({"placements": [{"name": "p", "pmu": {"case14": [1], "case30": [1]}}]},
         r"`placements\[0\].pmu` gives PMU buses for \['case30'\], which are not among"),
        (cases | {"placements": [{"name": "p", "pmu": {"every": 2, "start": 20}}]},
         r"`placements\[0\].pmu.start` = 20 is beyond the 14 buses of 'case14'"),
        ({"gross_errors": [{"name": "far", "size": 10, "rows": [5, 100000]}]},
         rf"`gross_errors\[0\].rows\[1\]` = 100000 is beyond the {n14} measurements of "
         rf"'case14' with `placements\[0\]` \('scada'\).*rows 0\.\.{n14 - 1}"),
        ({"gross_errors": [{"name": "edge", "size": 10, "rows": [n14]}]},
         rf"`gross_errors\[0\].rows\[0\]` = {n14} is beyond"),
        ({"gross_errors": [{"name": "g", "size": 10, "count": 2, "kinds": ["v_re"]}]},
         r"`gross_errors\[0\].count` = 2 rows asked, but .* have 0 metered rows of kinds "
         r"\['v_re'\]"),
        ({"gross_errors": [{"name": "g", "size": 10, "count": n14 + 1}]},
         rf"`gross_errors\[0\].count` = {n14 + 1} rows asked, but .* have {n14} metered"),
        # a placement that cannot determine the state: every run of it would fail
        ({"placements": [{"name": "one", "scada": False, "pmu": [1]}]},
         r"`placements\[0\]` \('one'\) does not observe 'case14'.*unobservable bus"),
    ]
    for change, message in refused:
        with pytest.raises(SweepError, match=message):
            load_spec(BASE | change)
    # the last row is in range, the whole pool can be drawn, a PMU set per case is fine
    last = load_spec(BASE | {"gross_errors": [{"name": "g", "size": 10, "rows": [n14 - 1]}]})
    assert last.gross_errors[0].rows == (n14 - 1,)
    load_spec(BASE | {"gross_errors": [{"name": "g", "size": 10, "count": n14}]})
    load_spec(BASE | cases | {"placements": [{"name": "p", "pmu": {"case14": [1],
                                                                       "case30": [30]}}]})
    # the observability check is the estimate's: switched off with it
    spec = load_spec(BASE | {"placements": [{"name": "one", "scada": False, "pmu": [1]}],
                             "estimate": {"check_observability": False}})
    assert spec.placements[0].pmu == (1,)


def test_rows_on_zero_injection_pseudo_measurements_are_refused():
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.0, zero_injection=True)
    pseudo = np.flatnonzero(ms.source == "pseudo")
    assert pseudo.size  # case14 has a zero-injection bus (7)
    change = {"zero_injection": True,
              "gross_errors": [{"name": "g", "size": 10, "rows": [int(pseudo[0])]}]}
    with pytest.raises(SweepError, match=r"`gross_errors\[0\].rows` holds row .* "
                                         r"zero-injection pseudo-measurement"):
        load_spec(BASE | change)


# ---------------------------------------------------------------------- counts and ranges
@pytest.mark.parametrize("seeds, message", [
    (1e12, r"`seeds` must be an integer count .* got the float 1000000000000\.0"),
    (200.0, r"`seeds` must be an integer count .* got the float 200\.0"),
    (10**12, rf"`seeds` = {10**12} seeds: a sweep has at most {MAX_RUNS} runs"),
    ({"start": 0, "count": MAX_RUNS + 1}, r"`seeds.count` = 1000001 seeds"),
    ({"start": 2**63 - 1, "count": 2}, r"reaches seed 9223372036854775808"),
    ([0, 2**63], r"`seeds\[1\]` must be an integer in 0\.\.9223372036854775807"),
    ([0, 1.5], r"`seeds\[1\]`"),
    ("100", r"`seeds` must be an integer count"),
    (True, r"`seeds` must be an integer count"),
])
def test_seed_counts_are_bounded(seeds, message):
    with pytest.raises(SweepError, match=message):
        load_spec(BASE | {"seeds": seeds})


def test_the_product_is_bounded():
    # 4 runs per seed (2 sigmas x 2 placements x 1 method): MAX_RUNS / 4 seeds fit, one more not
    base = BASE | {"methods": ["curvilinear"]}
    per_seed = 2 * 2
    with pytest.raises(SweepError, match=rf"holds {(MAX_RUNS // per_seed + 1) * per_seed} runs "
                                         rf".* at most {MAX_RUNS}"):
        load_spec(base | {"seeds": MAX_RUNS // per_seed + 1})
    assert len(load_spec(base | {"seeds": MAX_RUNS // per_seed})) == MAX_RUNS


def _weight_is_normal(sigma) -> bool:
    with np.errstate(all="ignore"):
        w2 = np.float64(1.0) / np.float64(sigma) ** 2
    return bool(np.isfinite(w2) and w2 >= np.finfo(float).tiny)


@pytest.mark.parametrize("sigma", [1e-300, 1e300, 1e-155, 1e154])
def test_sigma_whose_weight_leaves_the_floating_range_is_refused(sigma):
    assert not _weight_is_normal(sigma)  # the premise
    with pytest.raises(SweepError, match=r"`sigmas\[1\]` .* 1/sigma\^2 is outside"):
        load_spec(BASE | {"sigmas": [0.01, sigma]})


@pytest.mark.parametrize("sigma", [1e-150, 1e150])
def test_sigma_whose_weight_is_a_normal_double_is_accepted(sigma):
    assert _weight_is_normal(sigma)
    assert load_spec(BASE | {"sigmas": [0.01, sigma]}).sigmas == (0.01, sigma)


@pytest.mark.parametrize("change, message", [
    ({"criteria": ["lav"]}, r"`methods` lists WLS methods, but `criteria` = \['lav'\]"),
    ({"bad_data": {"alpha": 0.05}}, r"the `bad_data` table .* metric 'bad_data'"),
    ({"metrics": ["error", "bad_data"], "bad_data": {"alpha": 1.5}},
     r"`bad_data.alpha` must be a significance level in \(0, 1\)"),
])
def test_options_that_would_be_ignored_or_refused_later(change, message):
    with pytest.raises(SweepError, match=message):
        load_spec(BASE | change)


def test_a_refused_spec_runs_nothing(tmp_path):
    from pmuse_opt.sweeps import run_sweep

    with pytest.raises(SweepError, match=r"pmu\[0\]` = 999"):
        run_sweep(BASE | {"placements": [{"name": "s"}, {"name": "x", "pmu": [999]}]},
                  tmp_path, workers=0, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_a_sigma_the_spec_accepts_is_one_a_measurement_set_takes():
    """Between sqrt(1/float64 max) ~ 7.46e-155 and 2^-511 ~ 1.49e-154 the spec used to accept
    a sigma that every run then failed on (the MeasurementSet refuses it): the two ranges
    are one.  The reference is the MeasurementSet's own refusal of the same sigma."""
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    for s in (1e-154, 7.5e-155, 1e154):
        with pytest.raises(po.MeasurementError, match="sigma"):
            po.synthesize(net, pf.V, "scada", sigma=s, rng=0)
        with pytest.raises(SweepError, match=r"`sigmas\[0\]`"):
            load_spec(BASE | {"sigmas": [s]})


def test_a_gross_error_that_alone_makes_a_squared_magnitude_negative_is_refused():
    """``size`` may be negative (a reading too low: the run subtracts ``|size|`` sigmas), but
    not so far that a |V|^2 row turns negative whatever the noise: every such run failed
    with a MeasurementError.  |V_3|^2 = 1.01^2 from pypower's runpf of case14; at sigma 0.02
    a -50 sigma error leaves 1.0201 - 1.0 > 0, a -60 sigma error does not.  An integer
    beyond the doubles is refused as a number (before: a foreign OverflowError)."""
    from pypower.api import case14, ppoption, runpf

    res, ok = runpf(case14(), ppoption(VERBOSE=0, OUT_ALL=0))
    vm2 = res["bus"][2, 7] ** 2                                  # bus 3
    net = po.load_case("case14")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.0)
    row = int(np.flatnonzero((ms.kind == "vm2") & (ms.bus == 3))[0])
    assert ok and vm2 - 50 * 0.02 > 0 > vm2 - 60 * 0.02
    load_spec(BASE | {"gross_errors": [{"name": "low", "size": -50, "rows": [row]}]})
    load_spec(BASE | {"gross_errors": [{"name": "low", "size": -60, "rows": [0]}]})  # p_inj
    with pytest.raises(SweepError, match=rf"`gross_errors\[0\].rows\[0\]` = {row} is vm2 at "
                                         r"bus 3 .*size -60 x sigma 0.02 makes that squared "
                                         r"magnitude negative"):
        load_spec(BASE | {"gross_errors": [{"name": "low", "size": -60, "rows": [row]}]})
    for change, item in (({"sigmas": [10**400]}, r"sigmas\[0\]"),
                         ({"gross_errors": [{"name": "g", "size": 10**400, "rows": [0]}]},
                          r"gross_errors\[0\].size")):
        with pytest.raises(SweepError, match=item):
            load_spec(BASE | change)


def test_a_random_gross_error_that_alone_makes_a_squared_magnitude_negative_is_refused():
    """``count`` random rows among the |V|^2 rows with a size that turns the smallest of them
    negative whatever the noise: before, the spec was accepted and every run recorded a
    MeasurementError (``value ... must be >= 0``).  The smallest |V|^2 of case14 is
    1.01^2 (bus 3, pypower's runpf); at sigma 0.02 a -50 sigma error leaves it positive, a
    -60 sigma error does not."""
    from pypower.api import case14, ppoption, runpf

    res, ok = runpf(case14(), ppoption(VERBOSE=0, OUT_ALL=0))
    vm2 = res["bus"][:, 7] ** 2
    assert ok and vm2.min() - 50 * 0.02 > 0 > vm2.min() - 60 * 0.02
    low = lambda size, kinds: BASE | {"gross_errors": [  # noqa: E731
        {"name": "low", "size": size, "count": 1, "kinds": kinds}]}
    load_spec(low(-50, ["vm2"]))
    load_spec(low(-60, ["p_inj", "q_flow"]))
    for kinds in (["vm2"], ["p_flow", "vm2"]):
        with pytest.raises(SweepError, match=r"`gross_errors\[0\].count` draws among .* vm2 "
                                             r"at bus \d+, .*size -60 x sigma 0.02 makes that "
                                             r"squared magnitude negative"):
            load_spec(low(-60, kinds))
