"""The curvilinear method reaches the WLS minimiser where the cost stops resolving it.

case30, SCADA (sigma 0.01) with two gross errors (+30 and -25 sigma on rows 3 and 50):
``po.estimate`` stopped (status 3) 1.7e-9 (seed 0) and 4.6e-9 (seed 3) from the
minimiser, and the compiled frame path 3.6e-9 and 7.8e-9, where the exact model's
predicted decrease fell below the rounding of the computed cost (the polish of step 6 of
:mod:`pmuse_opt.solvers.curvilinear` finishes them).

Reference: scipy's MINPACK Levenberg–Marquardt on residuals built from pypower's own
``makeYbus`` (not the package's model), finished with Gauss–Newton steps of a
central-difference Jacobian (exact for these quadratic residuals up to rounding);
tolerance ``2 (1e-12 + eps cond(A)^2) ||x||``, ``cond(A)`` from a dense SVD.
"""

import numpy as np
import pytest
from pypower.api import case30
from scipy.optimize import least_squares

import pmuse_opt as po

from .test_lav_precise import _measurement_function


def _gross_error_set(seed):
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=seed)
    v = ms.value.copy()
    v[3] += 30 * ms.sigma[3]
    v[50] -= 25 * ms.sigma[50]
    return net, pf, ms.replace(value=v)


def _reference(net, pf, ms):
    """Free coordinates ``(e, f without the slack's)``, the WLS minimiser and ``cond(A)``."""
    h, N, s = _measurement_function(case30(), ms), net.n_bus, net.slack_index
    f_slack = float(net.flat_state()[N + s])   # the fixed coordinate (the slack's angle)

    def V_of(x):
        f = np.insert(x[N:], s, f_slack)
        return x[:N] + 1j * f

    def r(x):
        return (ms.value - h(V_of(x))) / ms.sigma

    def jac(x, step=1e-4):
        J = np.empty((len(ms), x.size))
        for j in range(x.size):
            u = np.zeros(x.size)
            u[j] = step
            J[:, j] = (r(x + u) - r(x - u)) / (2 * step)
        return J

    x = np.concatenate([pf.V.real, np.delete(pf.V.imag, s)])
    x = least_squares(r, x, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    for _ in range(4):
        J = jac(x)
        x = x - np.linalg.lstsq(J, r(x), rcond=None)[0]
    sv = np.linalg.svd(jac(x), compute_uv=False)
    return x, V_of, sv[0] / sv[-1]


@pytest.mark.parametrize("seed", [0, 3])
def test_default_estimate_reaches_the_minimiser_with_gross_errors(seed):
    net, pf, ms = _gross_error_set(seed)
    x, V_of, cond = _reference(net, pf, ms)
    res = po.estimate(net, ms)
    assert res.success
    tol = 2 * (1e-12 + np.finfo(float).eps * cond ** 2) * np.linalg.norm(x)
    assert tol < 1e-10   # the test can tell a 1e-9 early stop
    assert np.linalg.norm(res.V - V_of(x)) <= tol


@pytest.mark.parametrize("seed", [0, 3])
def test_compiled_frame_reaches_the_minimiser_with_gross_errors(seed):
    # the compiled dense path (frame_kernels.solve_frame) had the same stop: 3.6e-9, 7.8e-9
    from pmuse_opt.solvers.frames import FrameSolver

    net, pf, ms = _gross_error_set(seed)
    x, V_of, cond = _reference(net, pf, ms)
    N = net.n_bus
    fs = FrameSolver(po.build_model(net, ms), fixed=[N + net.slack_index], max_iter=300)
    got = fs.solve(net.flat_state(), ms.value, 1.0 / ms.sigma)
    assert got.dense and got.success
    tol = 2 * (1e-12 + np.finfo(float).eps * cond ** 2) * np.linalg.norm(x)
    assert np.linalg.norm(got.x[:N] + 1j * got.x[N:2 * N] - V_of(x)) <= tol
