"""LAV with precise measurements (zero injections, sigma 1e-10) as constraints.

With the precise rows in the sum at their weights (1e10), their rounding (1e-16 of a
residual times 1e10) exceeded every decrease the sum could still make: on case14 and
case30 with zero injections every step was rejected (status -3, ``success=False``) at
the WLS start's neighbourhood; on case57 the trust radius collapsed to 5e-13 and the step
test reported success at a point whose constrained LP still predicted a decrease.

Reference: the measurement functions from pypower's own ``makeYbus`` (not the package's
model), their Jacobian by central differences (exact for quadratic functions up to
rounding) and ``scipy.optimize.linprog`` on the linearisation at the estimate, the zero
injections as equality constraints: at a LAV minimiser it predicts no decrease.
"""

import numpy as np
import pytest
from pypower.api import case14, case30, ext2int, makeYbus
from scipy.optimize import linprog

import pmuse_opt as po

from ..conftest import case_truth


def _measurement_function(ppc, ms):
    pos = {int(b): i for i, b in enumerate(ppc["bus"][:, 0])}
    ppc = ext2int(ppc)   # internal (0-based) numbering, same bus and branch order here
    Ybus, Yf, Yt = (Y.tocsr() for Y in makeYbus(ppc["baseMVA"], ppc["bus"], ppc["branch"]))
    fb, tb = ppc["branch"][:, 0].astype(int), ppc["branch"][:, 1].astype(int)

    def h(V):
        S, If, It = V * np.conj(Ybus @ V), Yf @ V, Yt @ V
        out = np.empty(len(ms))
        for k, kind in enumerate(ms.kind):
            if kind in ("p_inj", "q_inj"):
                s = S[pos[int(ms.bus[k])]]
                out[k] = s.real if kind == "p_inj" else s.imag
            elif kind == "vm2":
                out[k] = abs(V[pos[int(ms.bus[k])]]) ** 2
            else:
                j = int(ms.branch[k])
                s = (V[fb[j]] * np.conj(If[j]) if ms.side[k] == "from"
                     else V[tb[j]] * np.conj(It[j]))
                out[k] = s.real if kind == "p_flow" else s.imag
        return out
    return h


def _zero_injection_set(name):
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=2, zero_injection=True)
    v = ms.value.copy()
    v[[5, 40]] += np.array([30.0, -25.0]) * ms.sigma[[5, 40]]
    ms = ms.replace(value=v)
    assert (ms.sigma < 1e-6).sum() > 0
    return net, ms


def _assert_constrained_minimiser(net, ms, ppc, V):
    """The zero injections hold, and the LP of the linearisation at ``V`` with them as
    equalities predicts no decrease of the sum of the other rows; returns that sum."""
    precise = ms.sigma < 1e-6
    h = _measurement_function(ppc, ms)
    N, w, b = net.n_bus, 1.0 / ms.sigma, ms.value
    V = V * np.exp(-1j * np.angle(V[net.slack_index]))   # the cases' slack angle is 0
    x = np.concatenate([V.real, V.imag])
    r = b - h(V)
    assert np.max(np.abs(r[precise])) <= 1e-9          # the constraints hold
    free = np.flatnonzero(np.arange(2 * N) != N + net.slack_index)
    J = np.empty((len(ms), free.size))
    for c, j in enumerate(free):
        e = np.zeros(2 * N)
        e[j] = 1e-3
        J[:, c] = (h((x + e)[:N] + 1j * (x + e)[N:]) - h((x - e)[:N] + 1j * (x - e)[N:])) / 2e-3
    A, eps = w[~precise, None] * J[~precise], w[~precise] * r[~precise]
    m, n = A.shape
    eye = np.eye(m)
    out = linprog(np.r_[np.zeros(n), np.ones(m)], A_ub=np.block([[A, -eye], [-A, -eye]]),
                  b_ub=np.r_[eps, -eps], A_eq=np.c_[J[precise], np.zeros((precise.sum(), m))],
                  b_eq=r[precise], bounds=[(-1e-4, 1e-4)] * n + [(0, None)] * m,
                  method="highs")
    assert out.status == 0
    f = float(np.abs(eps).sum())
    assert f - out.fun <= 1e-9 * f
    return f


@pytest.mark.parametrize("name, ppc", [("case14", case14()), ("case30", case30())])
def test_lav_with_zero_injections_is_a_constrained_minimiser(name, ppc):
    net, ms = _zero_injection_set(name)
    res = po.estimate(net, ms, criterion="lav")
    assert res.success, res.message
    f = _assert_constrained_minimiser(net, ms, ppc, res.V)
    assert res.info["objective"] == pytest.approx(f, rel=1e-12)
    cold = po.estimate(net, ms, criterion="lav", lp="linprog")
    assert cold.success
    assert cold.info["objective"] == pytest.approx(res.info["objective"], rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 5, 6])
@pytest.mark.parametrize("lp", ["highspy", "linprog"])
def test_lav_with_zero_injections_from_a_start_far_from_them(lp, seed):
    """From a random start the linearised zero injections can have no solution in the
    trust region: that LP takes them as penalty terms (it raised SolverError, or every
    step was rejected, status -3).  Seeds 1, 5 and 6 need the model's value to count the
    step's linearised violation at ``mu`` (without it: status -3 twice, a SolverError)."""
    net, ms = _zero_injection_set("case30")
    model, N = po.build_model(net, ms), net.n_bus
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([rng.uniform(0.8, 1.2, N), rng.uniform(-0.3, 0.3, N)])
    x0[N + net.slack_index] = 0.0
    res = po.solve(model, x0, weights=1.0 / ms.sigma, method="lav", lp=lp,
                   fixed=[N + net.slack_index])
    assert res.success, res.message
    _assert_constrained_minimiser(net, ms, case30(), res.x[:N] + 1j * res.x[N:])
