"""pandapower's ``mv_oberrhein`` with 0.5 MW meter noise: pmuse's WLS estimate equals
pandapower's own WLS estimate (``pandapower.estimation.estimate``, the same objective).

From the flat start the first step puts the 20 kV voltages near 0 (two 150-degree
transformers) and, with the zero injections at the open line ends as constraints, the
exact step length of the curvilinear method stayed at 1e-3 while its damping decayed:
200 iterations without convergence, 1.02 p.u. from pandapower.  The damping now follows
short steps (eq. C2 of :mod:`pmuse_opt.solvers.curvilinear`).
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po

pytest.importorskip("pandapower")  # an optional extra: the tests need it installed
from pandapower.estimation import estimate as pp_estimate  # noqa: E402

from pmuse_opt.interop import from_pandapower, to_pandapower  # noqa: E402
from tests.test_pandapower_topology import (_phasors, _quiet, add_meters,  # noqa: E402
                                            oberrhein, pmu_at_ext_grids, solved)


@pytest.fixture(scope="module")
def noisy():
    net = solved(oberrhein)
    truth = net.res_bus.copy()
    add_meters(net, 0.5, np.random.default_rng(7), v=False)
    pmu_at_ext_grids(net, 1e-7, 1e-7)  # both tools: the ext_grid voltages fixed
    assert _quiet(pp_estimate, net, init="flat", tolerance=1e-12,
                  maximum_iterations=100)["success"]
    supplied = truth.vm_pu.notna().values
    pnet, ms = from_pandapower(net)
    return net, pnet, ms, _phasors(truth)[supplied], _phasors(net.res_bus_est)[supplied], supplied


def _voltages(net, pnet, res, supplied):
    return _phasors(to_pandapower(net, res, pnet))[supplied]


def test_flat_start_reaches_pandapowers_estimate(noisy):
    net, pnet, ms, V_true, V_ref, supplied = noisy
    res = po.estimate(pnet, ms, tol=1e-14)
    assert res.success, res.message
    # the crawl took 200 iterations at 0.5 MW (not converged) and 111 at 0.1 MW; 15 now
    assert res.nit <= 40
    V = _voltages(net, pnet, res, supplied)
    np.testing.assert_allclose(V, V_ref, rtol=0, atol=1e-6)
    assert np.abs(V - V_true).max() > 1e-4  # the noise did move it


def test_random_starts_reach_pandapowers_estimate(noisy):
    """Each random start stalled at ||eps|| of 375 to 423 (minimum 25.9) before."""
    net, pnet, ms, V_true, V_ref, supplied = noisy
    rng = np.random.default_rng(3)
    for _ in range(2):
        x0 = np.r_[rng.uniform(0.5, 1.5, pnet.n_bus), rng.uniform(-0.5, 0.5, pnet.n_bus)]
        res = po.estimate(pnet, ms, x0=x0, tol=1e-14)
        assert res.success, res.message
        np.testing.assert_allclose(_voltages(net, pnet, res, supplied), V_ref, rtol=0, atol=1e-6)
