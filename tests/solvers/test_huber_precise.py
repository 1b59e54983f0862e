"""Huber with precise measurements (zero injections, sigma 1e-10) as constraints.

With the precise rows in the line search at their weights (1e10), their second-order
violation along a step cut every step to ~2^-11 (the Maratos effect): with the zero
injection at bus 7 of case14 set to 0.3 p.u. (a wrong constraint) the run ended at the
iteration limit (status 0, ``success=False``) 13 above the constrained minimum.

Reference: the measurement functions from pypower's own ``makeYbus`` (not the package's
model), rectangular coordinates with the slack's imaginary part fixed at 0, their
Jacobian by central differences (exact for these quadratic functions up to rounding),
and ``scipy.optimize.minimize(method="SLSQP")`` on Huber's objective of the rows that
are not precise with the precise rows as equality constraints.
"""

import numpy as np
import pytest
from pypower.api import case14, ext2int, makeYbus
from scipy.optimize import minimize

import pmuse_opt as po

from ..conftest import case_truth


def _measurement_function(ppc, ms):
    """``h(V)`` of every row of ``ms`` (vectorised) from pypower's admittances."""
    pos = {int(b): i for i, b in enumerate(ppc["bus"][:, 0])}
    ppc = ext2int(ppc)   # internal (0-based) numbering, same bus and branch order here
    Ybus, Yf, Yt = (Y.tocsr() for Y in makeYbus(ppc["baseMVA"], ppc["bus"], ppc["branch"]))
    fb, tb = ppc["branch"][:, 0].astype(int), ppc["branch"][:, 1].astype(int)
    kind = np.asarray(ms.kind)
    inj = np.flatnonzero(np.isin(kind, ("p_inj", "q_inj", "vm2")))
    flow = np.flatnonzero(np.isin(kind, ("p_flow", "q_flow")))
    assert inj.size + flow.size == len(ms)
    bus = np.array([pos[int(ms.bus[k])] for k in inj])
    br = np.array([int(ms.branch[k]) for k in flow])
    frm = np.array([ms.side[k] == "from" for k in flow])
    real_inj, real_flow = kind[inj] == "p_inj", kind[flow] == "p_flow"
    vm2 = kind[inj] == "vm2"

    def h(V):
        S = V * np.conj(Ybus @ V)
        Sf, St = V[fb] * np.conj(Yf @ V), V[tb] * np.conj(Yt @ V)
        out = np.empty(len(ms))
        s = S[bus]
        out[inj] = np.where(vm2, np.abs(V[bus]) ** 2, np.where(real_inj, s.real, s.imag))
        s = np.where(frm, Sf[br], St[br])
        out[flow] = np.where(real_flow, s.real, s.imag)
        return out
    return h


def _huber(e, c):
    a = np.abs(e)
    return float(np.sum(np.where(a <= c, 0.5 * a * a, c * a - 0.5 * c * c)))


def _constrained_reference(net, ms, ppc, c=1.5):
    """SLSQP on ``sum h_c(w_i (b_i - h_i(V)))`` over the rows that are not precise, s.t.
    ``h_i(V) = b_i`` on the precise ones; ``(V, objective, the objective at V)``."""
    precise = ms.sigma < 1e-6
    h = _measurement_function(ppc, ms)
    N, w, b = net.n_bus, 1.0 / ms.sigma, ms.value
    free = np.flatnonzero(np.arange(2 * N) != N + net.slack_index)   # slack angle 0

    def V_of(u):
        x = np.zeros(2 * N)
        x[free] = u
        return x[:N] + 1j * x[N:]

    def jac(u):
        J = np.empty((len(ms), free.size))
        for k in range(free.size):
            d = np.zeros(free.size)
            d[k] = 1e-3
            J[:, k] = (h(V_of(u + d)) - h(V_of(u - d))) / 2e-3
        return J

    def fun(u):
        e = w[~precise] * (b[~precise] - h(V_of(u))[~precise])
        grad = -(w[~precise] * np.clip(e, -c, c)) @ jac(u)[~precise]
        return _huber(e, c), grad

    cons = {"type": "eq", "fun": lambda u: (b - h(V_of(u)))[precise],
            "jac": lambda u: -jac(u)[precise]}
    u0 = np.concatenate([np.ones(N), np.zeros(N)])[free]
    out = minimize(fun, u0, jac=True, method="SLSQP", constraints=[cons],
                   options=dict(ftol=1e-15, maxiter=2000))
    V = V_of(out.x)
    assert np.max(np.abs((b - h(V))[precise])) <= 1e-12
    return V, out.fun, h


@pytest.mark.parametrize("wrong", [None, 0.3])
def test_huber_reaches_the_constrained_minimum(wrong):
    # the zero injection of bus 7 right (0) or wrong (0.3 p.u.): the run succeeds at
    # SLSQP's constrained minimum (before the correction: status 0 after 200 iterations,
    # objective 165.6 against 152.683, ~11 halvings per iteration)
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0, zero_injection=True)
    if wrong is not None:
        row = np.flatnonzero((ms.source == "pseudo") & (ms.kind == "p_inj"))
        assert [int(ms.bus[k]) for k in row] == [7]
        v = ms.value.copy()
        v[row] = wrong
        ms = ms.replace(value=v)
    res = po.estimate(net, ms, criterion="huber")
    assert res.success and res.nit < 50
    V_ref, f_ref, h = _constrained_reference(net, ms, case14())
    precise = ms.sigma < 1e-6
    V = res.V * np.exp(-1j * np.angle(res.V[net.slack_index]))
    r = ms.value - h(V)
    assert np.max(np.abs(r[precise])) <= 1e-12             # the constraints hold
    f = _huber(r[~precise] / ms.sigma[~precise], 1.5)
    # SLSQP's gradient is exact up to rounding: the two agree to 2e-14 relative (|dV|
    # 5e-11) on this set; 1e-10 leaves room for SLSQP's stopping test (the old run
    # ended 8 % above)
    assert f == pytest.approx(f_ref, rel=1e-10)
    np.testing.assert_allclose(V, V_ref, atol=1e-9)
    assert not set(np.flatnonzero(precise)) & set(res.info["downweighted"].tolist())
