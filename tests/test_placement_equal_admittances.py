"""PMU placement on own layouts whose lines are identical (review).

The matching of the placement programme is the generic rank condition of the
zero-injection equations; with equal admittances it fails both ways.  The reference
here is the rank of the PMU and zero-injection equations themselves, from pypower's
``makeYbus`` (dense SVD, complex), and an exhaustive search over PMU sets.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from pypower.makeYbus import makeYbus

import pmuse_opt as po
from pmuse_opt.placement import observed_buses, place_pmus


def case(nb, lines, zero_injection):
    """Buses 1..nb, slack 1, identical lines, a load at every bus but 1 and the ZI buses."""
    bus = [[b, 3 if b == 1 else 1, 0 if b == 1 or b in zero_injection else 10,
            0 if b == 1 or b in zero_injection else 2, 0, 0, 1, 1.0, 0, 135, 1, 1.1, 0.9]
           for b in range(1, nb + 1)]
    gen = [[1, 0, 0, 300, -300, 1.0, 100, 1, 300, -300] + [0] * 11]
    br = [[f, t, 0.01, 0.05, 0, 0, 0, 0, 0, 0, 1, -360, 360] for f, t in lines]
    return {"version": "2", "baseMVA": 100.0, "bus": np.array(bus, float),
            "gen": np.array(gen, float), "branch": np.array(br, float)}


def reference_observed(ppc, pmus, zero_injection):
    """Buses (ids) the equations of PMUs at ``pmus`` (V_k and every branch current at k)
    and ``Ybus V = 0`` at the zero-injection buses determine: no null-space component."""
    bus, br = ppc["bus"].copy(), ppc["branch"].copy()
    bus[:, 0] -= 1
    br[:, :2] -= 1
    Y, Yf, Yt = (M.toarray() for M in makeYbus(ppc["baseMVA"], bus, br))
    nb = bus.shape[0]
    rows = []
    for k in (p - 1 for p in pmus):
        rows.append(np.eye(nb)[k])
        rows += [Yf[r] for r in range(br.shape[0]) if br[r, 0] == k]
        rows += [Yt[r] for r in range(br.shape[0]) if br[r, 1] == k]
    rows += [Y[z - 1] for z in zero_injection]
    if not rows:
        return np.zeros(0, dtype=int)
    A = np.array(rows)
    A = A / np.linalg.norm(A, axis=1)[:, None]
    _, s, Vh = np.linalg.svd(A, full_matrices=True)
    null = Vh[int(np.sum(s > 1e-9 * s[0])):]
    return np.flatnonzero(np.sum(np.abs(null) ** 2, axis=0) < 1e-10) + 1


# PMU at 1 covers 1, 3, 5, 6, 7; the ZI rows of 5 and 7 on the unknowns 2, 4 are both
# (-y, -y): rank 1, yet 2 and 4 match to 5 and 7
SEVEN = (7, [(1, 7), (1, 5), (1, 6), (1, 3), (2, 7), (2, 6), (2, 5), (3, 5), (3, 4), (4, 5),
             (4, 7)], (5, 7))


def test_placement_with_equal_admittances_observes_every_bus():
    nb, lines, zi = SEVEN
    ppc = case(nb, lines, zi)
    net = po.load_case(ppc)
    p = place_pmus(net)
    np.testing.assert_array_equal(p.zero_injection, zi)
    # old code: 1 PMU at bus 1, "7/7 observed"; the equations observe 5 of 7
    np.testing.assert_array_equal(reference_observed(ppc, p.buses, zi), np.arange(1, nb + 1))
    optimum = next(k for k in range(1, nb + 1) for S in itertools.combinations(
        range(1, nb + 1), k) if reference_observed(ppc, S, zi).size == nb)
    assert optimum == 2
    assert p.count == optimum and p.optimal
    np.testing.assert_array_equal(p.observed, np.arange(1, nb + 1))


@pytest.mark.parametrize("nb, lines, zi, pmus", [
    # K_{2,2} of identical lines between ZI buses 2, 3 and loads 4, 5: 4 and 5 unobserved
    (5, [(1, 2), (1, 3), (2, 4), (2, 5), (3, 4), (3, 5)], (2, 3), [1]),
    SEVEN + ([1],),
    # the other way: row 5 gives V1 + V2, so row 3 gives V3 (matching says none of 1, 2, 3)
    (6, [(1, 4), (1, 5), (1, 3), (1, 2), (2, 3), (2, 5), (3, 4), (4, 5), (4, 6), (5, 6)],
     (3, 5), [6]),
])
def test_observed_buses_are_what_the_equations_determine(nb, lines, zi, pmus):
    ppc = case(nb, lines, zi)
    net = po.load_case(ppc)
    np.testing.assert_array_equal(observed_buses(net, pmus, zero_injection=True),
                                  reference_observed(ppc, pmus, zi))


def test_budget_observed_is_true_and_maximal_with_equal_admittances():
    nb, lines, zi = SEVEN
    ppc = case(nb, lines, zi)
    net = po.load_case(ppc)
    p = place_pmus(net, budget=1)
    best = max(reference_observed(ppc, [b], zi).size for b in range(1, nb + 1))
    np.testing.assert_array_equal(p.observed, reference_observed(ppc, p.buses, zi))
    assert p.count == 1 and p.observed.size == best


def test_a_block_too_large_for_a_dense_svd_takes_the_structural_answer(monkeypatch):
    # few PMUs on a large case leave one large block of zero-injection equations: beyond
    # DENSE_BLOCK_MAX it takes the sparse matching (generic admittances), which on case118
    # (no equal-admittance coincidence) observes the same buses as check_observability
    import pmuse_opt.placement as placement

    net = po.load_case("case118")
    pmus = [int(b) for b in net.bus_ids[::9]]
    dense = set(placement.observed_buses(net, pmus, zero_injection=net.zero_injection_buses))
    monkeypatch.setattr(placement, "DENSE_BLOCK_MAX", 0)
    sparse = set(placement.observed_buses(net, pmus, zero_injection=net.zero_injection_buses))
    ms = po.synthesize(net, po.solve_power_flow(net).V, po.Plan(scada=False, pmu=tuple(pmus)),
                       zero_injection=True)
    rep = po.check_observability(net, ms)
    truth = set(net.bus_ids.tolist()) - set(np.asarray(rep.unobservable_buses).tolist())
    assert sparse == dense == truth


@pytest.mark.parametrize("scale", [1.0 + 1e-4, 1.0 + 1e-2])
def test_nearly_equal_admittances_are_distinct_numbers(scale):
    # K_{2,2} of lines between ZI buses 2, 3 and loads 4, 5, one of them scaled: the two
    # zero-injection rows are independent (their singular values 1e-4 apart relative), so
    # 4 and 5 are observed, as the rank of the equations by makeYbus says
    nb, lines, zi, pmus = 5, [(1, 2), (1, 3), (2, 4), (2, 5), (3, 4), (3, 5)], (2, 3), [1]
    ppc = case(nb, lines, zi)
    ppc["branch"][5, 2:4] *= scale
    net = po.load_case(ppc)
    ref = reference_observed(ppc, pmus, zi)
    np.testing.assert_array_equal(ref, np.arange(1, nb + 1))
    np.testing.assert_array_equal(observed_buses(net, pmus, zero_injection=True), ref)


def test_a_block_of_few_equations_on_many_unknowns_needs_no_square_basis():
    # two zero-injection hubs (2, 3) off the slack, each feeding 1500 loads, a PMU at the
    # load 4 of hub 2: two equations on 3001 unknowns, none determined (each row holds
    # 1500 unknowns of distinct admittances), so {2, 4} only.  The full SVD built the
    # 3001 x 3001 complex basis of the unknowns (217 MB, 0.7 s; the structural answer took
    # 1 MB): the thin one suffices
    import tracemalloc

    leaves, rng = 1500, np.random.default_rng(0)
    nb = 3 + 2 * leaves
    lines = [(1, 2), (1, 3)] + [(2 + h, 4 + h * leaves + k) for h in range(2)
                                for k in range(leaves)]
    ppc = case(nb, lines, (2, 3))
    ppc["branch"][:, 2:4] *= 1.0 + rng.random((len(lines), 1))
    net = po.load_case(ppc)
    tracemalloc.start()
    try:
        seen = observed_buses(net, [4], zero_injection=True)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    np.testing.assert_array_equal(seen, [2, 4])
    assert peak < 30e6
