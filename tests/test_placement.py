"""Optimal PMU placement: literature optima, each placement verified observable.

References (IEEE test systems, Xu–Abur ILP): without zero-injection buses 4 (case14),
10 (case30), 17 (case57), 32 (case118) - e.g. Xu & Abur, PSCE 2004; Gou, IEEE Trans.
Power Syst. 23 (2008).  With zero-injection buses: 3, 7, 11 and 28-29 for case118
depending on whether buses whose only element is a shunt count.  Measured here: with
shunt buses counted (``zero_injection=True``) case30 needs 6 and case118 28; without them
(``"no-shunt"``) case30 needs 7 and case118 29 (case14 3 and case57 11 either way).
MATPOWER's case30 is not the IEEE 30-bus data of the papers (its loads differ), which is
why its shunt bus 5 is a zero-injection bus here.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import ObservabilityError
from pmuse_opt.observability import check_observability
from pmuse_opt.placement import observed_buses, place_pmus, zero_injection_buses

from .conftest import case_truth


def verify(net, V, placement):
    """The PMU-only set (plus p_inj = q_inj = 0 at the zero-injection buses used)."""
    ms = po.synthesize(net, V, list(placement.buses))
    if placement.zero_injection.size:
        zi = po.MeasurementSet.from_records(
            [{"kind": k, "bus": int(b), "value": 0.0, "sigma": 1e-3}
             for b in placement.zero_injection for k in ("p_inj", "q_inj")])
        ms = po.MeasurementSet.concat([ms, zi])
    return check_observability(net, ms, x0=V)


@pytest.mark.parametrize("name, rule, expected", [
    ("case14", False, 4), ("case30", False, 10), ("case57", False, 17), ("case118", False, 32),
    ("case14", True, 3), ("case30", True, 6), ("case57", True, 11), ("case118", True, 28),
    ("case14", "no-shunt", 3), ("case30", "no-shunt", 7), ("case57", "no-shunt", 11),
    ("case118", "no-shunt", 29)])
def test_optimum_and_verified_observable(name, rule, expected):
    net, pf = case_truth(name)
    p = place_pmus(net, zero_injection=rule)
    assert p.optimal and p.count == expected
    rep = verify(net, pf.V, p)
    assert rep.observable and rep.deficiency == 0


def test_one_pmu_fewer_is_unobservable_without_zero_injection():
    """Optimality: dropping any PMU of the case14 optimum leaves a bus unobserved."""
    net, pf = case_truth("case14")
    p = place_pmus(net, zero_injection=False)
    for b in p.buses:
        ms = po.synthesize(net, pf.V, [x for x in p.buses if x != b])
        assert not check_observability(net, ms).observable


def test_zero_injection_buses_case118():
    net, _ = case_truth("case118")
    # buses without load and generator in IEEE 118; 5 and 37 carry shunts
    np.testing.assert_array_equal(zero_injection_buses(net),
                                  [5, 9, 30, 37, 38, 63, 64, 68, 71, 81])
    np.testing.assert_array_equal(zero_injection_buses(net, shunts_count=False),
                                  [9, 30, 38, 63, 64, 68, 71, 81])


def test_existing_pmus_are_kept_and_counted():
    net, pf = case_truth("case30")
    free = place_pmus(net, zero_injection=False)
    p = place_pmus(net, zero_injection=False, existing=[3, 4])
    assert {3, 4} <= set(p.buses.tolist()) and p.count >= free.count
    np.testing.assert_array_equal(p.existing, [3, 4])
    assert set(p.new.tolist()) == set(p.buses.tolist()) - {3, 4}
    assert verify(net, pf.V, p).observable
    ms = po.synthesize(net, pf.V, [3, 4])
    q = place_pmus(net, zero_injection=False, existing=ms)
    np.testing.assert_array_equal(q.existing, [3, 4])


def test_budget_maximises_observed_buses():
    net, pf = case_truth("case30")
    p = place_pmus(net, zero_injection=False, budget=3)
    assert p.count <= 3
    # the observed buses are exactly the buses at or next to a PMU (and maximal: the
    # full optimum needs 10, so 3 PMUs cannot observe all 30)
    rep = check_observability(net, po.synthesize(net, pf.V, list(p.buses)))
    np.testing.assert_array_equal(np.setdiff1d(net.bus_ids, rep.unobservable_buses), p.observed)
    assert p.observed.size < net.n_bus


def test_invalid_arguments():
    net, _ = case_truth("case14")
    with pytest.raises(ObservabilityError, match="zero_injection"):
        place_pmus(net, zero_injection="maybe")
    with pytest.raises(ObservabilityError, match="budget"):
        place_pmus(net, budget=-1)
    with pytest.raises(ObservabilityError, match="existing PMU bus"):
        place_pmus(net, existing=[999])


# ----------------------------------------------------------------- budgets (issue 22)
def _meters(net, V, pmus, zero_injection):
    """PMU phasors at ``pmus`` plus p_inj = q_inj = 0 at ``zero_injection`` (None if empty)."""
    parts = []
    if len(pmus):
        parts.append(po.synthesize(net, V, [int(b) for b in pmus]))
    if len(zero_injection):
        parts.append(po.MeasurementSet.from_records(
            [{"kind": k, "bus": int(b), "value": 0.0, "sigma": 1e-3}
             for b in zero_injection for k in ("p_inj", "q_inj")]))
    return po.MeasurementSet.concat(parts) if parts else None


def _observable(net, V, pmus, zero_injection):
    """Buses that check_observability (at the power-flow state) finds observable."""
    ms = _meters(net, V, pmus, zero_injection)
    if ms is None:  # nothing measured: nothing observed
        return np.zeros(0, dtype=np.int64)
    rep = check_observability(net, ms, x0=V)
    return np.setdiff1d(net.bus_ids, rep.unobservable_buses)


# (case, rule, budgets): every budget from 0 to the full optimum, except case57 with zero
# injections (0.2-1.3 s per budget there), where five of the twelve budgets are solved
_BUDGETS = [("case14", False, range(0, 5)), ("case14", True, range(0, 4)),
            ("case30", False, range(0, 11)), ("case30", True, range(0, 7)),
            ("case57", False, range(0, 18)), ("case57", True, (0, 1, 4, 7, 11))]


@pytest.mark.parametrize("name, rule, budgets", _BUDGETS)
def test_budget_observed_is_what_check_observability_finds(name, rule, budgets):
    """Issue 22: ``place_pmus(budget=0)`` reported bus 9 of case14 observed by the zero
    injection at bus 7 alone; for every budget the reported set must be the one the
    observability check finds with the same PMUs and zero injections."""
    net, pf = case_truth(name)
    sizes = []
    for b in budgets:
        p = place_pmus(net, zero_injection=rule, budget=b)
        assert p.optimal and p.count <= b
        np.testing.assert_array_equal(
            p.observed, _observable(net, pf.V, p.buses, p.zero_injection),
            err_msg=f"{name}, zero_injection={rule}, budget={b}")
        sizes.append(p.observed.size)
    assert sizes[0] == 0                       # no PMU observes nothing
    assert np.all(np.diff(sizes) > 0)          # one more PMU always observes more
    assert sizes[-1] == net.n_bus              # the full optimum observes everything


def test_budget_is_maximal_against_exhaustive_search():
    """Optimality of the budget programme: no pair of PMUs on case14 (with its zero-injection
    bus 7) observes more buses, by check_observability over all 91 pairs."""
    net, pf = case_truth("case14")
    p = place_pmus(net, zero_injection=True, budget=2)
    best = max(_observable(net, pf.V, pair, p.zero_injection).size
               for pair in itertools.combinations(net.bus_ids.tolist(), 2))
    assert p.observed.size == best == 11


def test_observed_buses_of_random_sets_match_check_observability():
    rng = np.random.default_rng(22)
    net, pf = case_truth("case30")
    zi = zero_injection_buses(net)
    for _ in range(15):
        pmus = np.sort(rng.choice(net.bus_ids, size=int(rng.integers(0, 8)), replace=False))
        np.testing.assert_array_equal(observed_buses(net, pmus, zero_injection=zi),
                                      _observable(net, pf.V, pmus, zi), err_msg=str(pmus))


def test_budget_zero_evaluates_the_existing_pmus():
    net, pf = case_truth("case14")
    p = place_pmus(net, zero_injection=True, existing=[4], budget=0)
    np.testing.assert_array_equal(p.buses, [4])
    assert p.new.size == 0
    np.testing.assert_array_equal(p.observed, _observable(net, pf.V, [4], [7]))
    np.testing.assert_array_equal(p.observed, [2, 3, 4, 5, 7, 8, 9])


def test_large_budget_gives_the_optimum():
    net, _ = case_truth("case14")
    for b in (4, 14, 10**6):
        p = place_pmus(net, zero_injection=False, budget=b)
        assert p.count == 4 and p.observed.size == 14


@pytest.mark.parametrize("kwargs, message", [
    ({"budget": -1}, "`budget` must be a non-negative integer"),
    ({"budget": 1.5}, "`budget` must be a non-negative integer"),
    ({"budget": 2.0}, "`budget` must be a non-negative integer"),
    ({"budget": True}, "`budget` must be a non-negative integer"),
    ({"budget": np.bool_(False)}, "`budget` must be a non-negative integer"),
    ({"budget": "3"}, "`budget` must be a non-negative integer"),
    ({"budget": float("nan")}, "`budget` must be a non-negative integer"),
    ({"budget": float("inf")}, "`budget` must be a non-negative integer"),
    ({"time_limit": 0.0}, "`time_limit` must be a positive number"),
    ({"time_limit": float("nan")}, "`time_limit` must be a positive number"),
    ({"time_limit": "60"}, "`time_limit` must be a positive number"),
    ({"zero_injection": 7}, "`zero_injection` must be"),
    ({"zero_injection": [7.5]}, "`zero_injection` must hold integer bus ids; got 7.5"),
    ({"zero_injection": [True]}, "`zero_injection` must hold integer bus ids; got True"),
    ({"zero_injection": [99]}, "zero-injection bus"),
    ({"existing": "12"}, "`existing` must be bus ids"),
    ({"existing": 4}, "`existing` must be bus ids"),
    ({"existing": [3.7]}, "`existing` must hold integer bus ids; got 3.7"),
    ({"existing": [np.True_]}, "`existing` must hold integer bus ids"),
])
def test_invalid_placement_arguments(kwargs, message):
    net, _ = case_truth("case14")
    with pytest.raises(ObservabilityError, match=message):
        place_pmus(net, **kwargs)


def test_invalid_observed_buses_arguments():
    net, _ = case_truth("case14")
    with pytest.raises(ObservabilityError, match="`pmus` must hold integer bus ids; got 2.5"):
        observed_buses(net, [2.5])
    with pytest.raises(ObservabilityError, match="PMU bus"):
        observed_buses(net, [0])
    with pytest.raises(ObservabilityError, match="`net` must be a Network"):
        observed_buses(None, [2])
