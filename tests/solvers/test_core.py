"""The shared driver pieces against their documented formulas (pmuse_opt.solvers._core).

* contraction: median of the last three ratios ``s_k / s_{k-1}``, clipped to
  ``[0, 1 - 1e-6]``, 0 until three steps exist;
* check_termination: status 2 iff ``s / (1 - rho) <= xtol (xtol + ||x||)``;
* gain_ratio: actual over linearly predicted decrease of ``||eps||^2``;
* the step kernel (K1) against a dense least-squares solve, and (K2) against (K1).
"""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, strategies as st

from pmuse_opt.linalg import NormalSolver
from pmuse_opt.solvers._core import check_termination, contraction, gain_ratio
from pmuse_opt.linalg.normal import DampedSystem, PRECISE_WEIGHT_RATIO

steps = st.lists(st.floats(1e-12, 1e3), min_size=0, max_size=8)


@given(steps)
def test_contraction_is_the_clipped_median_of_the_last_three_ratios(s):
    rho = contraction(s)
    if len(s) < 4:
        assert rho == 0.0
        return
    last = s[-4:]
    ratios = sorted(last[k + 1] / last[k] for k in range(3))
    assert rho == pytest.approx(min(max(ratios[1], 0.0), 1 - 1e-6), rel=1e-12)


def test_contraction_of_a_geometric_sequence_is_its_ratio():
    assert contraction([1.0, 0.9, 0.81, 0.729, 0.6561]) == pytest.approx(0.9)
    assert contraction([1.0, 2.0, 4.0, 8.0]) == 1.0 - 1e-6      # growth is clipped


@given(st.floats(1e-14, 1.0), st.floats(0.0, 0.999), st.floats(0.0, 1e3), st.floats(1e-14, 1e-3))
def test_status_2_iff_the_estimated_remaining_error_is_below_xtol(s, rho, xn, xtol):
    status = check_termination(1.0, s, xn, tol=0.0, xtol=xtol, rho=rho)
    expected = 2 if s / (1 - rho) <= xtol * (xtol + xn) else None
    assert status == expected


def test_a_linearly_convergent_tail_does_not_stop_early():
    """With rho = 0.99 a step of 1e-13 means ~1e-11 still to go: no stop at xtol 1e-12."""
    assert check_termination(1.0, 1e-13, 1.0, tol=0.0, xtol=1e-12, rho=0.0) == 2
    assert check_termination(1.0, 1e-13, 1.0, tol=0.0, xtol=1e-12, rho=0.99) is None


def test_other_statuses():
    assert check_termination(np.nan, 1.0, 1.0, tol=1e-9, xtol=1e-9) == -1
    assert check_termination(1.0, 1.0, np.inf, tol=1e-9, xtol=1e-9) == -1
    assert check_termination(1e-10, 1.0, 1.0, tol=1e-9, xtol=1e-9) == 1
    assert check_termination(1.0, None, 1.0, tol=1e-9, xtol=1e-9) is None


def test_gain_ratio_of_an_exactly_linear_model_is_one():
    rng = np.random.default_rng(0)
    A = rng.standard_normal((30, 5))
    eps = rng.standard_normal(30)
    y = np.linalg.lstsq(A, eps, rcond=None)[0]
    new = eps - A @ y                        # a linear residual: actual = predicted
    assert gain_ratio(eps @ eps, new @ new, new @ new) == pytest.approx(1.0)
    assert gain_ratio(1.0, 0.5, 1.0) == 0.0  # nothing predicted: 0, no division by zero


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("lam", [0.0, 0.3])
def test_step_kernel_matches_dense_damped_least_squares(dense, lam):
    rng = np.random.default_rng(1)
    m, n = 900, 420                           # n > 400: the sparse path is exercised too
    A = sp.random(m, n, density=0.01, random_state=2, format="csr") + sp.eye(m, n, format="csr")
    w = rng.uniform(0.5, 2.0, m)
    A = (sp.diags(w) @ A).tocsr()
    r = rng.standard_normal(m)
    Ad = A.toarray()
    ref = np.linalg.solve(Ad.T @ Ad + lam * np.eye(n), Ad.T @ r)
    sysm = DampedSystem(Ad if dense else A, w, NormalSolver())
    assert not sysm.augmented
    np.testing.assert_allclose(sysm.factor(lam).step(r), ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("dense", [True, False])
def test_augmented_system_is_the_same_minimiser(dense):
    """(K2) with precise rows gives the damped least-squares minimiser.

    Seven rows weigh 1e4 times the others (above PRECISE_WEIGHT_RATIO); the reference is
    LAPACK's SVD least squares of the stacked problem ``[A; sqrt(lam) I] y = [r; 0]``,
    which does not form ``A^T A``.
    """
    rng = np.random.default_rng(3)
    m, n = 600, 410
    J = sp.random(m, n, density=0.01, random_state=4, format="csr") + sp.eye(m, n, format="csr")
    w = np.ones(m)
    w[:7] = 10 * PRECISE_WEIGHT_RATIO          # seven precise rows
    A = (sp.diags(w) @ J).tocsr()
    r = w * rng.standard_normal(m)
    Ad = A.toarray()
    ref = np.linalg.lstsq(np.vstack([Ad, np.sqrt(0.1) * np.eye(n)]), np.r_[r, np.zeros(n)],
                          rcond=None)[0]
    sysm = DampedSystem(Ad if dense else A, w, NormalSolver())
    assert sysm.augmented and sysm.precise.sum() == 7
    np.testing.assert_allclose(sysm.factor(0.1).step(r), ref, rtol=1e-8, atol=1e-10)
