"""Tests of pmuse_opt.measurements: kinds, validated records, plans and synthesis.

References
----------
* Counts of measurements computed here from the case's branch table.
* Exact values computed here with complex numpy from Ybus/Yf/Yt (S = V conj(Y V)).
* Noise statistics: standardized residuals of N(0, sigma^2) noise over thousands of
  seeded draws (mean within 5 standard errors of 0, std within 5 standard errors of 1).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.measurements import BRANCH_KINDS, BUS_KINDS, DEFAULT_RECORD_SIGMA


@functools.lru_cache(maxsize=None)
def truth(name: str):
    net = po.load_case(name)
    return net, po.solve_power_flow(net).V


def case14_with_branch_out(row: int = 3) -> dict:
    ppc = importlib.import_module("pypower.case14").case14()
    ppc["branch"] = ppc["branch"].copy()
    ppc["branch"][row, 10] = 0
    ppc["name"] = "case14_out"
    return ppc


def direct_values(net, V, ms):
    """Exact values of the rows of ``ms`` by complex numpy (independent of pmuse_opt.build)."""
    pos = {int(b): k for k, b in enumerate(net.bus_ids)}
    I = net.Ybus @ V
    If, It = net.Yf @ V, net.Yt @ V
    out = np.empty(len(ms))
    for i in range(len(ms)):
        k = ms.kind[i]
        if k in BUS_KINDS:
            p = pos[int(ms.bus[i])]
            s = V[p] * np.conj(I[p])
            out[i] = {"p_inj": s.real, "q_inj": s.imag, "vm2": abs(V[p]) ** 2,
                      "v_re": V[p].real, "v_im": V[p].imag}[k]
        else:
            r = int(ms.branch[i])
            frm = ms.side[i] == "from"
            end = pos[int(net.branch[r, 0 if frm else 1])]
            cur = If[r] if frm else It[r]
            s = V[end] * np.conj(cur)
            out[i] = {"p_flow": s.real, "q_flow": s.imag, "im2": abs(cur) ** 2,
                      "i_re": cur.real, "i_im": cur.imag}[k]
    return out


GOOD = [
    {"kind": "p_inj", "bus": 2, "value": 0.2, "sigma": 0.01},
    {"kind": "p_flow", "branch": 0, "side": "from", "value": 1.5, "sigma": 0.02},
    {"kind": "vm2", "bus": 1, "value": 1.1, "sigma": 0.01, "t": 3.0},
    {"kind": "i_re", "branch": 4, "side": "to", "value": -0.3, "sigma": 0.001},
]


# ---------------------------------------------------------------------- kinds and records
def test_kinds_contract():
    assert set(po.KINDS) == {"p_inj", "q_inj", "vm2", "p_flow", "q_flow", "im2",
                             "v_re", "v_im", "i_re", "i_im"}
    assert set(BUS_KINDS) == {"p_inj", "q_inj", "vm2", "v_re", "v_im"}
    assert set(BRANCH_KINDS) == {"p_flow", "q_flow", "im2", "i_re", "i_im"}


def test_from_records_dicts():
    ms = po.MeasurementSet.from_records(GOOD)
    assert len(ms) == 4
    np.testing.assert_array_equal(ms.kind, ["p_inj", "p_flow", "vm2", "i_re"])
    np.testing.assert_array_equal(ms.bus, [2, -1, 1, -1])
    np.testing.assert_array_equal(ms.branch, [-1, 0, -1, 4])
    np.testing.assert_array_equal(ms.side, ["", "from", "", "to"])
    np.testing.assert_array_equal(ms.value, [0.2, 1.5, 1.1, -0.3])
    np.testing.assert_array_equal(ms.sigma, [0.01, 0.02, 0.01, 0.001])
    np.testing.assert_array_equal(ms.t[2], 3.0)
    assert np.isnan(ms.t[[0, 1, 3]]).all()
    np.testing.assert_array_equal(ms.source, ["scada", "scada", "scada", "pmu"])
    assert ms.labels() == ("p_inj at bus 2", "p_flow on branch 0 (from)", "vm2 at bus 1",
                           "i_re on branch 4 (to)")
    assert ms.has_phasor
    with pytest.raises(dataclasses.FrozenInstanceError):
        ms.value = np.zeros(4)


def test_from_records_dataframe_equals_dicts():
    ms = po.MeasurementSet.from_records(GOOD)
    ms_df = po.MeasurementSet.from_records(pd.DataFrame(GOOD))
    for f in ("kind", "bus", "branch", "side", "value", "sigma", "source"):
        np.testing.assert_array_equal(getattr(ms_df, f), getattr(ms, f))
    np.testing.assert_array_equal(np.isnan(ms_df.t), np.isnan(ms.t))


def test_to_records_round_trip():
    net, V = truth("case14")
    ms = po.synthesize(net, V, "scada+pmu:2,9", sigma=0.01, rng=1, t=2.5)
    back = po.MeasurementSet.from_records(ms.to_records(), net=net)
    for f in ("kind", "bus", "branch", "side", "value", "sigma", "t", "source"):
        np.testing.assert_array_equal(getattr(back, f), getattr(ms, f))


def _bad(i, **change):
    recs = [dict(r) for r in GOOD]
    for k, v in change.items():
        if v is KeyError:
            recs[i].pop(k)
        else:
            recs[i][k] = v
    return recs


BAD_CASES = [
    # (records, net?, regex naming the row and the field)
    (_bad(2, kind="p_injection"), False, r"record 2: field `kind` must be one of"),
    (_bad(0, kind=None), False, r"record 0: field `kind`"),
    (_bad(1, value=float("nan")), False, r"record 1 \(p_flow\): field `value` must be finite"),
    (_bad(3, value=float("inf")), False, r"record 3 \(i_re\): field `value` must be finite"),
    (_bad(0, value=KeyError), False, r"record 0 \(p_inj\): field `value` is missing"),
    (_bad(2, sigma=0.0), False, r"record 2 \(vm2\): field `sigma` must be positive"),
    (_bad(1, sigma=-0.1), False, r"record 1 \(p_flow\): field `sigma` must be positive"),
    (_bad(1, sigma=float("nan")), False, r"record 1 \(p_flow\): field `sigma`"),
    (_bad(3, side=KeyError), False, r"record 3 \(i_re\): field `side` must be 'from' or 'to'"),
    (_bad(1, side="middle"), False, r"record 1 \(p_flow\): field `side`"),
    (_bad(0, bus=KeyError), False, r"record 0 \(p_inj\): field `bus` is missing"),
    (_bad(3, branch=KeyError), False, r"record 3 \(i_re\): field `branch` is missing"),
    (_bad(0, bus=2.5), False, r"record 0 \(p_inj\): field `bus` must be an integer"),
    (_bad(2, source="scadaa"), False, r"record 2 \(vm2\): field `source`"),
    (_bad(2, bus=99), True, r"measurement 2 \(vm2\): field `bus` = 99 is not a bus"),
    (_bad(1, branch=20), True, r"measurement 1 \(p_flow\): field `branch` = 20 is not a row"),
    (_bad(3, branch=-2), True, r"measurement 3 \(i_re\): field `branch` must be a branch-table row >= 0"),
]


@pytest.mark.parametrize("records, with_net, pattern", BAD_CASES,
                         ids=[p.split(":")[0] + "|" + p.split("`")[1] for _, _, p in BAD_CASES])
def test_from_records_invalid_rows(records, with_net, pattern):
    net = truth("case14")[0] if with_net else None
    with pytest.raises(po.MeasurementError, match=pattern):
        po.MeasurementSet.from_records(records, net=net)
    # the same rows as a DataFrame fail at the same row and field (a missing key becomes
    # NaN in a frame, so only the row and field part of the message is compared)
    row_and_field = "`".join(pattern.split("`")[:2]) + "`"
    with pytest.raises(po.MeasurementError, match=row_and_field):
        po.MeasurementSet.from_records(pd.DataFrame(records), net=net)


def test_from_records_checks_only_with_net():
    """Without `net`, an unknown bus is accepted; with it, it is an error."""
    recs = _bad(0, bus=999)
    assert po.MeasurementSet.from_records(recs).bus[0] == 999
    with pytest.raises(po.MeasurementError, match=r"measurement 0 \(p_inj\): field `bus`"):
        po.MeasurementSet.from_records(recs, net=truth("case14")[0])


def test_from_records_empty_and_non_mapping():
    with pytest.raises(po.MeasurementError, match="`records` is empty"):
        po.MeasurementSet.from_records([])
    with pytest.raises(po.MeasurementError, match="record 1 must be a mapping"):
        po.MeasurementSet.from_records([GOOD[0], ("p_inj", 1)])


def test_measurement_on_out_of_service_branch_from_records():
    net = po.load_case(case14_with_branch_out(3))
    recs = [GOOD[0], {"kind": "q_flow", "branch": 3, "side": "to", "value": 0.0, "sigma": 1.0}]
    po.MeasurementSet.from_records(recs)  # fine without the network
    with pytest.raises(po.MeasurementError,
                       match=r"measurement 1 \(q_flow\): branch 3 is out of service"):
        po.MeasurementSet.from_records(recs, net=net)


def test_replace_revalidates():
    ms = po.MeasurementSet.from_records(GOOD)
    ms2 = ms.replace(value=np.arange(4.0))
    np.testing.assert_array_equal(ms2.value, np.arange(4.0))
    np.testing.assert_array_equal(ms.value, [0.2, 1.5, 1.1, -0.3])
    with pytest.raises(po.MeasurementError, match=r"measurement 2 \(vm2\): field `sigma` must be positive"):
        ms.replace(sigma=np.array([1.0, 1.0, 0.0, 1.0]))
    with pytest.raises(po.MeasurementError, match=r"measurement 1 .*`value` must be finite"):
        ms.replace(value=np.array([1.0, np.nan, 0.0, 1.0]))
    # every column is re-validated, not only value and sigma
    side = list(ms.side)
    side[1] = "middle"
    with pytest.raises(po.MeasurementError, match=r"measurement 1 \(p_flow\): field `side` must be 'from' or 'to'; got 'middle'"):
        ms.replace(side=side)
    kind = list(ms.kind)
    kind[0] = "zzz"
    with pytest.raises(po.MeasurementError, match=r"measurement 0: field `kind` must be one of .*got 'zzz'"):
        ms.replace(kind=kind)
    with pytest.raises(po.MeasurementError, match=r"measurement 2 \(vm2\): field `value` is a squared magnitude"):
        ms.replace(value=np.array([1.0, 1.0, -0.5, 1.0]))
    with pytest.raises(po.MeasurementError, match=r"field `source` must be one of"):
        ms.replace(source=np.array(["scada", "scada", "x", "pmu"]))
    with pytest.raises(po.MeasurementError, match=r"replacement column `value` must have shape"):
        ms.replace(value=np.arange(3.0))


def test_subset_and_concat():
    ms = po.MeasurementSet.from_records(GOOD)
    sub = ms.subset([3, 0])
    np.testing.assert_array_equal(sub.kind, ["i_re", "p_inj"])
    both = po.MeasurementSet.concat([ms, sub])
    assert len(both) == 6
    np.testing.assert_array_equal(both.value, np.r_[ms.value, sub.value])


# ---------------------------------------------------------------------- plans and counts
def test_plan_parse():
    assert po.Plan.parse("scada") == po.Plan(scada=True, pmu=())
    assert po.Plan.parse("scada+pmu:1,10,12") == po.Plan(scada=True, pmu=(1, 10, 12))
    assert po.Plan.parse("pmu:4") == po.Plan(scada=False, pmu=(4,))
    assert po.Plan.parse([3, 5]) == po.Plan(scada=False, pmu=(3, 5))
    with pytest.raises(po.MeasurementError, match="`plan`.*unknown part 'scad'"):
        po.Plan.parse("scad+pmu:1")


@pytest.mark.parametrize("name", ["case30", "case118", "case14_out"])
def test_scada_plan_counts(name):
    net = po.load_case(case14_with_branch_out(3)) if name == "case14_out" else truth(name)[0]
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada")
    N = net.n_bus
    L_in = int((net.branch[:, 10] > 0).sum())
    counts = {k: int((ms.kind == k).sum()) for k in po.KINDS}
    assert counts == {"p_inj": N, "q_inj": N, "vm2": N, "p_flow": 2 * L_in,
                      "q_flow": 2 * L_in, "im2": 0, "v_re": 0, "v_im": 0, "i_re": 0, "i_im": 0}
    for k in ("p_inj", "q_inj", "vm2"):
        np.testing.assert_array_equal(np.sort(ms.bus[ms.kind == k]), np.sort(net.bus_ids))
    in_service = set(np.flatnonzero(net.branch[:, 10] > 0).tolist())
    for k in ("p_flow", "q_flow"):
        pairs = sorted(zip(ms.branch[ms.kind == k].tolist(), ms.side[ms.kind == k].tolist()))
        assert pairs == sorted((r, s) for r in in_service for s in ("from", "to"))
    assert not ms.has_phasor
    np.testing.assert_array_equal(ms.source, "scada")


def _expected_pmu_currents(branch, pmu_buses):
    """(row, side) of every in-service branch incident to a PMU bus, from the branch table."""
    out = []
    for b in pmu_buses:
        for r, row in enumerate(branch):
            if row[10] > 0 and row[0] == b:
                out.append((r, "from"))
            if row[10] > 0 and row[1] == b:
                out.append((r, "to"))
    return out


@pytest.mark.parametrize("name, pmu", [("case30", [1, 10, 12]), ("case118", [5, 69, 100]),
                                       ("case14_out", [4, 5])])
def test_pmu_placement_counts(name, pmu):
    net = po.load_case(case14_with_branch_out(3)) if name == "case14_out" else truth(name)[0]
    V = po.solve_power_flow(net).V
    expected = _expected_pmu_currents(net.branch, pmu)
    if name == "case14_out":  # branch 3 (2-4) is out and must not be measured by PMU 4
        assert net.branch[3, 1] == 4 and (3, "to") not in expected
    ms_kw = po.synthesize(net, V, "scada", pmu=pmu)
    ms_str = po.synthesize(net, V, "scada+pmu:" + ",".join(map(str, pmu)))
    ms_list = po.synthesize(net, V, pmu)  # PMUs only
    for ms in (ms_kw, ms_str):
        np.testing.assert_array_equal(ms.kind, ms_kw.kind)
        np.testing.assert_array_equal(ms.branch, ms_kw.branch)
        np.testing.assert_array_equal(ms.side, ms_kw.side)
    scada_len = len(po.synthesize(net, V, "scada"))
    assert len(ms_kw) == scada_len + len(ms_list)
    assert len(ms_list) == 2 * len(pmu) + 2 * len(expected)
    for k in ("v_re", "v_im"):
        np.testing.assert_array_equal(np.sort(ms_list.bus[ms_list.kind == k]), np.sort(pmu))
    for k in ("i_re", "i_im"):
        sel = ms_list.kind == k
        got = sorted(zip(ms_list.branch[sel].tolist(), ms_list.side[sel].tolist()))
        assert got == sorted(expected)
    np.testing.assert_array_equal(ms_list.source, "pmu")


def test_pmu_at_unknown_bus_raises():
    net, V = truth("case14")
    with pytest.raises(po.MeasurementError, match=r"`PMU bus` .*99.* is not a bus of case14"):
        po.synthesize(net, V, "scada+pmu:99")


# The docstring of synthesize promises "a fixed order: by kind as in KINDS, buses in
# bus_ids order, branches in table order ("from" before "to")".
def test_synthesize_documented_kind_order():
    net, V = truth("case30")
    ms = po.synthesize(net, V, "scada+pmu:1,10,12,27")
    first_seen = list(dict.fromkeys(ms.kind.tolist()))
    assert first_seen == [k for k in po.KINDS if k in first_seen]


@pytest.mark.parametrize("kind", ["p_flow", "q_flow", "i_re", "i_im"])
def test_synthesize_documented_branch_order(kind):
    net, V = truth("case30")
    ms = po.synthesize(net, V, "scada+pmu:1,10,12,27")
    sel = ms.kind == kind
    key = ms.branch[sel] * 2 + (ms.side[sel] == "to")
    assert np.all(np.diff(key) > 0)


def test_synthesize_bus_order():
    net, V = truth("case300")
    ms = po.synthesize(net, V, "scada")
    for k in ("p_inj", "q_inj", "vm2"):
        np.testing.assert_array_equal(ms.bus[ms.kind == k], net.bus_ids)


# ---------------------------------------------------------------------- values and noise
@pytest.mark.parametrize("name", ["case14", "case300"])
def test_sigma_zero_gives_exact_values(name):
    net, V = truth(name)
    ms = po.synthesize(net, V, "scada+pmu:" + ",".join(str(b) for b in net.bus_ids[:5]),
                       sigma=0.0)
    ref = direct_values(net, V, ms)
    np.testing.assert_allclose(ms.value, ref, rtol=1e-13, atol=1e-12)
    np.testing.assert_array_equal(ms.sigma, DEFAULT_RECORD_SIGMA)


def test_noise_statistics_and_seeding():
    net, V = truth("case300")
    sigma = 0.02
    ms = po.synthesize(net, V, "scada+pmu:" + ",".join(str(b) for b in net.bus_ids[::10]),
                       sigma=sigma, rng=np.random.default_rng(12345))
    exact = direct_values(net, V, ms)
    e = (ms.value - exact) / ms.sigma
    m = e.size
    assert m > 2500
    np.testing.assert_array_equal(ms.sigma, sigma)
    # mean of m standard normals: standard error 1/sqrt(m); std: about 1/sqrt(2m)
    assert abs(e.mean()) < 5 / np.sqrt(m)
    assert abs(e.std() - 1.0) < 5 / np.sqrt(2 * m)
    # seeded: same seed, same data; other seed, other data
    again = po.synthesize(net, V, "scada", sigma=sigma, rng=7)
    np.testing.assert_array_equal(again.value, po.synthesize(net, V, "scada", sigma=sigma,
                                                             rng=7).value)
    other = po.synthesize(net, V, "scada", sigma=sigma, rng=8)
    assert np.abs(other.value - again.value).max() > sigma


def test_noise_sigma_per_kind_and_record_sigma():
    net, V = truth("case118")
    sig = {"p_inj": 0.05, "vm2": 0.0, "default": 0.01}
    ms = po.synthesize(net, V, "scada+pmu:5,69", sigma=sig, rng=3,
                       record_sigma={"default": 0.5})
    exact = direct_values(net, V, ms)
    np.testing.assert_allclose(ms.value[ms.kind == "vm2"], exact[ms.kind == "vm2"],
                               rtol=1e-14, atol=1e-14)
    e_p = (ms.value - exact)[ms.kind == "p_inj"] / 0.05
    e_rest = (ms.value - exact)[~np.isin(ms.kind, ["p_inj", "vm2"])] / 0.01
    for e in (e_p, e_rest):
        assert abs(e.std() - 1) < 5 / np.sqrt(2 * e.size)
    np.testing.assert_array_equal(ms.sigma, 0.5)
    with pytest.raises(po.MeasurementError, match=r"`sigma\['p_inj'\]` must be a finite number >= 0"):
        po.synthesize(net, V, "scada", sigma={"p_inj": -1.0})


def test_synthesize_bad_voltage_raises():
    net, V = truth("case14")
    with pytest.raises(po.MeasurementError, match=r"`V` must be a complex array of shape \(14,\)"):
        po.synthesize(net, np.abs(V), "scada")
    with pytest.raises(po.MeasurementError, match="`V`"):
        po.synthesize(net, V[:-1], "scada")


@pytest.mark.parametrize("kinds", [(k,) for k in BUS_KINDS + BRANCH_KINDS]
                         + [("p_inj", "vm2", "q_flow"), ("im2", "vm2"), ("vm2", "i_im"),
                            ("p_flow", "v_re", "q_inj")])
def test_has_phasor_is_membership_in_the_phasor_kinds(kinds):
    """has_phasor's character test against the definition (a kind among v_re, v_im,
    i_re, i_im), for every kind alone and in mixed sets."""
    from pmuse_opt.measurements import PHASOR_KINDS

    recs = [dict(kind=k, bus=1, value=1.0, sigma=0.01) if k in BUS_KINDS
            else dict(kind=k, branch=0, side="from", value=1.0, sigma=0.01) for k in kinds]
    ms = po.MeasurementSet.from_records(recs)
    assert ms.has_phasor == any(k in PHASOR_KINDS for k in kinds)
