"""LAV from a small first trust radius (option ``radius``): the run must still end at a
LAV minimiser, not report success at the WLS start.  A radius of 1e-15 (1e-12 with zero
injections) used to stop at once: the LP predicts no decrease within it, or its first
step passes the xtol test (case118), and the result had 15-50 % more ``||eps||_1`` than the minimiser.

Reference: the truth from pypower's ``runpf``; at the returned point, the LP
``min ||e - J y||_1, ||y||_inf <= 1e-3`` on a central-difference Jacobian
(scipy.optimize.linprog, zero injections as equality rows) and the exact ``||e||_1`` at
its step: no step may decrease the LAV sum (a descent direction means not a minimiser).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from pypower.api import case14, case30, case118, ppoption, runpf
from scipy.optimize import linprog

import pmuse_opt as po
from pmuse_opt.measurements import measurement_values

CASES = {"case14": case14, "case30": case30, "case118": case118}
PMU = {"case14": (1, 6, 9), "case30": (1, 10, 12, 27), "case118": (1, 30, 60, 90, 110)}


def _truth(name):
    r, ok = runpf(CASES[name](), ppoption(VERBOSE=0, OUT_ALL=0))
    assert ok
    return r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8]))


def _descent(net, ms, V, delta=1e-3):
    """(``||e||_1`` at ``V``, at the LP step from it) over the rows that are not precise."""
    N = net.n_bus
    prec = ms.sigma < 1e-6

    def e(z):
        W = z[:N] + 1j * z[N:]
        return (ms.value - measurement_values(net, W, ms.kind, ms.bus, ms.branch, ms.side)) / ms.sigma

    x = np.concatenate([V.real, V.imag])
    J = np.empty((len(ms), 2 * N))
    for j in range(2 * N):
        d = np.zeros(2 * N)
        d[j] = 1e-7
        J[:, j] = -(e(x + d) - e(x - d)) / 2e-7       # e(x + y) ~ e(x) - J y
    e0 = e(x)
    Jn, en = J[~prec], e0[~prec]
    m, n = Jn.shape
    eye = sp.identity(m)
    A_ub = sp.vstack([sp.hstack([sp.csr_matrix(Jn), -eye]), sp.hstack([sp.csr_matrix(-Jn), -eye])])
    eq = {}
    if prec.any():  # zero injections: constraints, in p.u.
        s = ms.sigma[prec]
        eq = dict(A_eq=sp.hstack([sp.csr_matrix(J[prec] * s[:, None]),
                                  sp.csr_matrix((int(prec.sum()), m))]), b_eq=e0[prec] * s)
    out = linprog(np.concatenate([np.zeros(n), np.ones(m)]), A_ub=A_ub,
                  b_ub=np.concatenate([en, -en]), bounds=[(-delta, delta)] * n + [(0, None)] * m,
                  method="highs", **eq)
    assert out.status == 0
    return float(np.abs(en).sum()), float(np.abs(e(x + out.x[:n])[~prec]).sum())


@pytest.mark.parametrize("name, zero_injection, radius", [
    ("case14", False, 1e-15), ("case14", False, 1e-300), ("case30", True, 1e-12),
    ("case118", False, 1e-14)])  # case118: the first step (1e-14) passed the xtol test
def test_small_first_radius_ends_at_a_lav_minimiser(name, zero_injection, radius):
    net = po.load_case(name)
    V = _truth(name)
    ms = po.synthesize(net, V, "scada", pmu=PMU[name], sigma=0.01, rng=5,
                       zero_injection=zero_injection)
    v = ms.value.copy()
    v[[4, 30]] += np.array([40.0, -25.0]) * ms.sigma[[4, 30]]
    ms = ms.replace(value=v)
    res = po.estimate(net, ms, criterion="lav", radius=radius)
    assert res.success
    f, f_step = _descent(net, ms, res.V)
    assert f_step >= f - 1e-9 * f, (f, f_step)   # old code: 7-10 % lower within 1e-3 p.u.
    assert np.max(np.abs(res.V - V)) < 0.05
