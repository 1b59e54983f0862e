"""Bad data on PMU-rich and mixed layouts (review).  References: pypower's makeYbus with a
central-difference Jacobian and a dense QR projection (numpy), and the rows the test itself
corrupted."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import BadDataError
from pmuse_opt.residuals import normalised_residuals

from .conftest import case_truth


def _pypower_h(name, ms):
    """``h(V)`` of SCADA kinds (injections, |V|^2, flows) from pypower's makeYbus, in the
    case's bus order (the bus ids of case14 are 1..14 in order)."""
    import pypower.api as ppapi
    from pypower.api import ext2int, makeYbus

    i2 = ext2int(getattr(ppapi, name)())
    Yb, Yf, Yt = (Y.tocsr() for Y in makeYbus(i2["baseMVA"], i2["bus"], i2["branch"]))
    f, t = i2["branch"][:, 0].astype(int), i2["branch"][:, 1].astype(int)
    bus = np.where(ms.bus >= 0, ms.bus - 1, 0)
    br = np.maximum(ms.branch, 0)
    to = ms.side == "to"

    def h(V):
        S = V * np.conj(Yb @ V)
        Sb = np.where(to, (V[t] * np.conj(Yt @ V))[br], (V[f] * np.conj(Yf @ V))[br])
        return np.select([ms.kind == "p_inj", ms.kind == "q_inj", ms.kind == "vm2",
                          ms.kind == "p_flow", ms.kind == "q_flow"],
                         [S.real[bus], S.imag[bus], np.abs(V[bus]) ** 2, Sb.real, Sb.imag],
                         np.nan)
    return h


def test_leverages_with_a_user_fixed_coordinate_are_those_of_the_solved_problem():
    # SCADA only, slack angle 25 degrees, v_re of bus 5 fixed: the Estimator solves with
    # v_im(slack) = 0 and holds v_re(5) at the start in that frame, then rotates by 25
    # degrees.  The residual analysis dropped column v_re(5) of the rotated estimate, a
    # different constraint: K off by up to 5.3e-3 (r^N by up to 0.57 %) against the
    # projection of the problem actually solved (now 1e-10).
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3)
    N, s, k = net.n_bus, net.slack_index, 4
    V0 = pf.V * np.exp(1j * np.deg2rad(25.0))
    res = po.estimate(net, ms, x0=V0, fixed=[k], reference_angle=25.0)
    assert res.success and sorted(res.info["fixed"]) == [k, N + s]
    nr = normalised_residuals(net, ms, res)
    # reference: the solver's frame (slack real), pypower's h, central differences, QR
    h = _pypower_h("case14", ms)
    Vs = res.V * np.exp(-1j * np.angle(res.V[s]))
    x = np.r_[Vs.real, Vs.imag]
    free = np.setdiff1d(np.arange(2 * N), [k, N + s])
    d = 1e-6
    H = np.empty((len(ms), free.size))
    for c, j in enumerate(free):
        e = np.zeros(2 * N)
        e[j] = d
        H[:, c] = (h((x + e)[:N] + 1j * (x + e)[N:]) - h((x - e)[:N] + 1j * (x - e)[N:])) / (2 * d)
    Q = np.linalg.qr(H / ms.sigma[:, None])[0]
    K = np.sum(Q ** 2, axis=1)
    np.testing.assert_allclose(nr.leverage, K, rtol=0, atol=1e-8)
    r = (ms.value - h(res.V)) / ms.sigma
    np.testing.assert_allclose(nr.normalised, np.abs(r) / np.sqrt(1 - K), rtol=1e-6)
    assert nr.n_free == 2 * N - 2
    # identify_bad_data analyses the same estimate: its first round has those r^N
    rep = po.identify_bad_data(net, ms, x0=V0, fixed=[k], reference_angle=25.0)
    np.testing.assert_allclose(rep.rounds[0].normalised, np.abs(r) / np.sqrt(1 - K), rtol=1e-6)


def test_describe_refuses_a_set_other_than_the_reports_input():
    # the removed rows are rows of the input set; describe(report.clean) labelled them with
    # the meters at those positions of the shorter set ("v_re at bus 2" for vm2 at bus 13)
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=(2, 6, 9), sigma=0.01, rng=1)
    rows = [int(np.flatnonzero((ms.kind == "vm2") & (ms.bus == 13))[0]),
            int(np.flatnonzero((ms.kind == "p_inj") & (ms.bus == 4))[0])]
    v = ms.value.copy()
    v[rows] += np.array([0.3, 0.2])
    bad = ms.replace(value=v)
    rep = po.identify_bad_data(net, bad)
    assert sorted(rep.bad) == sorted(rows)
    lines = rep.describe(bad)
    assert [ln.split(":")[0] for ln in lines] == [bad.describe(b) for b in rep.bad]
    assert {ln.split(":")[0] for ln in lines} == {"vm2 at bus 13", "p_inj at bus 4"}
    assert rep.describe(ms) == lines          # the same meters with other values: taken
    with pytest.raises(BadDataError, match=f"{len(bad)} rows.*clean"):
        rep.describe(rep.clean)
    order = np.r_[1:len(bad), 0]               # the same meters in another order
    with pytest.raises(BadDataError, match="its row"):
        rep.describe(bad.subset(order))
