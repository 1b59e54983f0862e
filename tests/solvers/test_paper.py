"""Algorithm I (method "paper") and the literal eq. (5) step: exactness and measured rates."""

import numpy as np
import scipy.sparse as sp
import pytest

import pmuse_opt as po
from pmuse_opt.solvers._core import Problem
from tests.conftest import case_model, random_starts


def _iterates(model, w, x0, **kw):
    xs = []
    res = po.solve(model, x0, weights=w, method="paper", callback=lambda k, x, c: xs.append(x),
                   **kw)
    return res, np.array(xs)


def test_svd_and_sparse_steps_give_the_same_iterates():
    net, pf, ms, model, w = case_model("case14")
    r1, x1 = _iterates(model, w, net.flat_state(), step="svd", max_iter=60)
    r2, x2 = _iterates(model, w, net.flat_state(), step="sparse", max_iter=60)
    assert x1.shape == x2.shape == (60, 2 * net.n_bus)
    np.testing.assert_allclose(x1, x2, atol=1e-10, rtol=0)


def test_step_is_closed_form_eq8():
    """(A^T A + mu I) y = A^T eps (dense solve) equals the SVD formula (8)."""
    net, pf, ms, model, w = case_model("case30")
    from pmuse_opt.solvers.paper import step_svd
    p = Problem(model, w, net.flat_state())
    x = p.z0[:-1]
    A, eps = sp.csr_matrix(p.jacobian(x)).toarray(), p.residual(x)
    y_ref = np.linalg.solve(A.T @ A + p.mu * np.eye(A.shape[1]), A.T @ eps)
    y, _ = step_svd(A, eps, p.mu)
    np.testing.assert_allclose(y, y_ref, rtol=1e-10, atol=1e-14)


def test_mu_is_spectral_norm_of_weighted_kron_matrix():
    net, pf, ms, model, w = case_model("case14")
    K = model.kron_matrix().multiply(w[:, None]).tocsr()
    cols = np.unique(K.indices)
    dense = K[:, cols].toarray()
    np.testing.assert_allclose(model.spectral_norm(w), np.linalg.norm(dense, 2), rtol=1e-9)


def test_tail_rate_matches_prediction():
    """Linear rate mu/(s_min^2 + mu), not quadratic as the paper claims."""
    net, pf, ms, model, w = case_model("case30")
    res = po.solve(model, net.flat_state(), weights=w, method="paper", step="svd")
    assert res.success
    p = Problem(model, w, pf.state)
    s = np.linalg.svd(sp.csr_matrix(p.jacobian(pf.state)).toarray(), compute_uv=False)
    mu = res.info["mu"]
    predicted = mu / (s.min() ** 2 + mu)
    steps = res.history.step[1:]
    measured = np.median(steps[-40:-10] / steps[-41:-11])
    np.testing.assert_allclose(measured, predicted, rtol=2e-3)
    assert res.info["order"] == pytest.approx(1.0, abs=0.05)  # linear, not quadratic


def test_step8_can_increase_the_residual_but_eq5_never_does():
    """The paper's descent proof holds for (5) as printed, not for the closed form (8)."""
    net, pf, ms, model, w = case_model("case30")
    increases_8, increases_5 = 0, 0
    for x0 in random_starts(net.n_bus, 8, seed=3):
        r8 = po.solve(model, x0, weights=w, method="paper", step="svd", max_iter=40)
        r5 = po.solve(model, x0, weights=w, method="paper-eq5", max_iter=40)
        increases_8 += int(np.any(np.diff(r8.history.cost) > 0))
        increases_5 += int(np.any(np.diff(r5.history.cost) > 1e-12 * r5.history.cost[:-1]))
    assert increases_8 >= 1
    assert increases_5 == 0


@pytest.mark.parametrize("step", ["svd", "sparse"])
def test_eq5_step_satisfies_its_optimality_condition(step):
    """The secular-equation step minimises ||eps - A y|| + mu ||y||^2 (subgradient = 0),
    from one SVD or with a factorization per evaluation (``step="sparse"``)."""
    net, pf, ms, model, w = case_model("case14")
    from pmuse_opt.solvers.paper_eq5 import eq5_step_sparse, eq5_step_svd
    p = Problem(model, w, random_starts(net.n_bus, 1, seed=5)[0])
    x = p.z0[:-1]
    A, eps = sp.csr_matrix(p.jacobian(x)), p.residual(x)
    y, lam = (eq5_step_svd(A.toarray(), eps, p.mu) if step == "svd"
              else eq5_step_sparse(p, A, eps, p.mu))
    A = A.toarray()
    r = eps - A @ y
    grad = -A.T @ r / np.linalg.norm(r) + 2 * p.mu * y
    assert np.linalg.norm(grad) <= 1e-8 * np.linalg.norm(A.T @ eps) / np.linalg.norm(eps)
    np.testing.assert_allclose(lam, 2 * p.mu * np.linalg.norm(r), rtol=1e-10)


def test_weight_scale_changes_algorithm_i():
    """mu grows like W but A^T A like W^2: the same data in other units converge faster."""
    net, pf, ms, model, _ = case_model("case30")
    its = [po.solve(model, net.flat_state(), weights=np.full(model.m, 1 / s), method="paper",
                    step="svd").nit for s in (0.01, 0.001)]
    assert its[1] < its[0] / 3


def test_eq5_sparse_and_svd_solves_give_the_same_iterates():
    net, pf, ms, model, w = case_model("case14")
    xs = {}
    for step in ("svd", "sparse"):
        xs[step] = []
        po.solve(model, net.flat_state(), weights=w, method="paper-eq5", step=step,
                 max_iter=30, callback=lambda k, x, c, s=step: xs[s].append(x))
    assert len(xs["svd"]) == len(xs["sparse"]) == 30
    np.testing.assert_allclose(xs["svd"], xs["sparse"], atol=1e-9, rtol=0)


def test_eq5_reaches_the_noisy_wls_minimiser():
    """At the WLS minimiser of noisy data ``A^T eps`` is zero to rounding and ``r(2 mu
    ||eps||)`` can exceed ``||eps||`` by an ulp: the secular root is then ``2 mu ||eps||``
    (it raised brentq's "f(a) and f(b) must have different signs" on every noisy case9
    and case14 set tried).  Reference: scipy's least_squares on the case's pypower Ybus."""
    from pypower.api import case9, ext2int, makeYbus
    from scipy.optimize import least_squares

    net = po.load_case("case9")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    res = po.estimate(net, ms, method="paper-eq5")
    assert res.success, res.message

    ppc = ext2int(case9())
    Y, Yf, Yt = (M.toarray() for M in makeYbus(ppc["baseMVA"], ppc["bus"], ppc["branch"]))
    f, t = ppc["branch"][:, 0].astype(int), ppc["branch"][:, 1].astype(int)
    pos = {b: k for k, b in enumerate(net.bus_ids)}
    n = net.n_bus

    def h(V):
        S, Sf, St = V * np.conj(Y @ V), V[f] * np.conj(Yf @ V), V[t] * np.conj(Yt @ V)
        out = []
        for k, b, r, side in zip(ms.kind, ms.bus, ms.branch, ms.side):
            if k in ("p_inj", "q_inj"):
                s = S[pos[int(b)]]
            elif k == "vm2":
                out.append(abs(V[pos[int(b)]]) ** 2)
                continue
            else:
                s = (Sf if side == "from" else St)[int(r)]
            out.append(s.real if k[0] == "p" else s.imag)
        return np.array(out)

    slack = net.slack_index
    assert set(ms.kind) <= {"p_inj", "q_inj", "p_flow", "q_flow", "vm2"}

    def resid(u):   # v_im of the slack fixed at 0 (no PMU), as estimate's reference
        im = np.insert(u[n:], slack, 0.0)
        return (ms.value - h(u[:n] + 1j * im)) / ms.sigma

    u0 = np.concatenate([np.ones(n), np.zeros(n - 1)])
    ref = least_squares(resid, u0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    V_ref = ref.x[:n] + 1j * np.insert(ref.x[n:], slack, 0.0)
    V_ref *= np.exp(1j * np.angle(res.V[slack]))   # the case's slack angle
    np.testing.assert_allclose(res.V, V_ref, atol=1e-8, rtol=0)
    assert np.abs(res.V - pf.V).max() > 1e-4   # the minimiser is not the truth
