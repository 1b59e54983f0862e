"""Levenberg–Marquardt with precise measurements (zero injections, sigma 1e-10) as
constraints.

A rejected damped step is tried once more moved back onto the precise rows by second-order
corrections (eq. SOC of ``solvers.huber``).  Without them the precise rows' second-order violation, times their
weights (1e10), made every full step worse: the damping rose to 7e7 and the steps shrank to
4e-5 p.u., and on case30 with the zero injection of bus 6 removed (a bad-data round) lm ran
1 000 iterations to a cost of 17.55 against the minimum 14.45 (``success=False``), so
``identify_bad_data(method="lm")`` of a wrong zero injection ended "did not converge".

References: SLSQP on the WLS objective (Huber's with ``c`` = 1e6) of pypower's own
admittances with the precise rows as equality constraints (``test_huber_precise``; case14),
and Gauss-Newton's minimiser (case30, where SLSQP with central differences takes a minute).
"""

import numpy as np
import pytest
from pypower.api import case14

import pmuse_opt as po
from pmuse_opt.linalg.normal import precise_rows

from ..conftest import case_truth
from .test_huber_precise import _constrained_reference


def _set(name, bus, value):
    """SCADA (sigma 0.01) with zero injections; the p_inj row of ``bus`` removed (None) or
    given ``value``."""
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0, zero_injection=True)
    k = int(np.flatnonzero(precise_rows(1.0 / ms.sigma) & (ms.kind == "p_inj")
                           & (ms.bus == bus))[0])
    if value is None:
        return net, ms.subset(np.setdiff1d(np.arange(len(ms)), [k]))
    v = ms.value.copy()
    v[k] = value
    return net, ms.replace(value=v)


@pytest.mark.parametrize("bus, value", [(7, 0.3), (7, 0.05), (7, 0.0)])
def test_lm_reaches_the_constrained_minimum(bus, value):
    net, ms = _set("case14", bus, value)
    ppc = case14()
    res = po.estimate(net, ms, method="lm")
    assert res.success and res.nit < 50, res.message
    V_ref, f_ref, h = _constrained_reference(net, ms, ppc, c=1e6)
    precise = ms.sigma < 1e-6
    V = res.V * np.exp(-1j * np.angle(res.V[net.slack_index]))
    r = ms.value - h(V)
    assert np.max(np.abs(r[precise])) <= 1e-12
    assert 0.5 * np.sum((r[~precise] / ms.sigma[~precise]) ** 2) == pytest.approx(f_ref,
                                                                                 rel=1e-9)
    # lm's stop may come up to 1.3e-6 short of the minimiser (docs/factorization.md)
    np.testing.assert_allclose(V, V_ref, atol=2e-6)


def test_lm_after_a_zero_injection_is_removed_is_gauss_newtons_minimiser():
    """case30 without the zero injection of bus 6 (the set of the stall above); the
    reference is Gauss-Newton's minimiser of the same set (undamped full steps, no
    corrections: another solver) and pypower's admittances for the constraints."""
    net, ms = _set("case30", 6, None)
    res = po.estimate(net, ms, method="lm")
    ref = po.estimate(net, ms, method="gauss-newton")
    assert res.success and ref.success and res.nit < 50, res.message
    assert res.cost == pytest.approx(ref.cost, rel=1e-10)
    np.testing.assert_allclose(res.V, ref.V, atol=2e-6)


def test_bad_data_rounds_with_lm_identify_a_wrong_zero_injection():
    net, ms = _set("case30", 6, 0.3)
    rep = po.identify_bad_data(net, ms, method="lm")
    k = int(np.flatnonzero((ms.kind == "p_inj") & (ms.bus == 6) & (ms.sigma < 1e-6))[0])
    assert rep.bad == (k,) and rep.identified, rep.message
