"""The 2x2-block gain plan and LDL^T (linalg.block_ldl, solvers.BlockGainPlan) against dense
linear algebra, and the network models that use them against the scalar QDLDL path."""

import numpy as np
import pytest
import scipy.sparse as sp

import pmuse_opt as po
from pmuse_opt.errors import ModelError
from pmuse_opt.quadratic import QuadraticModel
from pmuse_opt.solvers import Problem, SolvePlan
from pmuse_opt.linalg import normal as _linalg
from pmuse_opt.linalg.normal import BlockGainPlan, NormalSolver, free_partners, make_plan

from ..conftest import case_truth


def _paired_A(seed, m=1500, half=200, singles=7, density=0.006):
    """A random sparse A whose columns c and c + half pair up, except ``singles`` columns
    at the end (no partner); rows touching one column only are included (PMU-like)."""
    rng = np.random.default_rng(seed)
    n = 2 * half + singles
    A = sp.random(m, n, density=density, random_state=seed, format="csr")
    A = (A + sp.eye(m, n, format="csr") * 2.0).tocsr()
    A.data *= rng.choice([-1.0, 1.0], A.data.size)
    A.sum_duplicates()
    A.sort_indices()
    partner = np.full(n, -1, dtype=np.int64)
    partner[:half] = np.arange(half, 2 * half)
    partner[half:2 * half] = np.arange(half)
    return A, partner


def test_block_values_are_the_product_and_matvec_upper_agree():
    A, partner = _paired_A(1)
    plan = BlockGainPlan(A, partner)
    d = np.random.default_rng(2).uniform(0.1, 3.0, A.shape[0])
    u = plan.values(A.data, d)
    G = (A.T @ sp.diags(d) @ A).toarray()           # scipy's product: the reference
    np.testing.assert_allclose(plan.full(u).toarray(), G, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(u[plan.diag], np.diag(G), rtol=1e-13)
    np.testing.assert_allclose(plan.upper(u).toarray(), np.triu(G), rtol=1e-13, atol=1e-13)
    x = np.random.default_rng(3).standard_normal(A.shape[1])
    np.testing.assert_allclose(plan.matvec(u, x), G @ x, rtol=1e-12, atol=1e-12)
    assert plan.bp.phantom.size == 7 and plan.bp.paired == pytest.approx(400 / 407)


def test_block_factor_solves_and_its_pivots_are_the_inertia():
    """Solutions against numpy.linalg.solve; for shifted indefinite matrices the number
    of negative pivots equals the number of negative eigenvalues (Sylvester)."""
    A, partner = _paired_A(4)
    ns = NormalSolver()
    ns.partners = partner
    ns.prepare(A)
    assert ns.plan.blocked
    G = (A.T @ A).toarray()
    ev = np.linalg.eigvalsh(G)
    rng = np.random.default_rng(5)
    for lam in (0.0, 1e-3, 10.0):
        b = rng.standard_normal(G.shape[0])
        y = ns.factor_rows(A, None, lam).solve(b)
        ref = np.linalg.solve(G + lam * np.eye(G.shape[0]), b)
        np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    assert ns.backend == "block" and ns.analyses == 1
    u = ns.plan.values(A.data)
    for k in (3, 50, 200):
        shift = 0.5 * (ev[k - 1] + ev[k])           # k eigenvalues below the shift
        ns.factor_upper(u, -shift)
        assert np.count_nonzero(ns._pivots() < 0) == k
    assert ns.positive_definite(u, -0.5 * ev[0])
    assert not ns.positive_definite(u, -0.5 * (ev[0] + ev[1]))


def test_the_block_kernels_shift_exactly_as_a_shifted_copy():
    """factor_upper(u, lam) with the block backend adds lam inside the kernels (no copy of
    u): the same pivots, bit for bit, as factoring a copy with lam added to the real
    diagonal (phantoms untouched), the same solution, and ``u`` is not modified."""
    A, partner = _paired_A(12)
    ns = NormalSolver()
    ns.partners = partner
    ns.prepare(A)
    u = ns.plan.values(A.data)
    u0 = u.copy()
    b = np.random.default_rng(13).standard_normal(A.shape[1])
    for lam in (1e-3, -0.25, 7.0):
        F = ns.factor_upper(u, lam)
        piv, y = ns._plan_solver._piv.copy(), F.solve(b)
        shifted = u.copy()
        shifted[ns.plan.diag] += lam
        G = ns.factor_upper(shifted, 0.0)
        np.testing.assert_array_equal(ns._plan_solver._piv, piv)
        np.testing.assert_array_equal(G.solve(b), y)
        np.testing.assert_array_equal(F.solve(b), y)   # refactors its own matrix first
        np.testing.assert_array_equal(u, u0)


def test_a_zero_pivot_is_a_singular_system_and_the_analysis_survives():
    A, partner = _paired_A(6)
    A = A.tolil()
    A[:, 5] = 0.0                                   # column 5 (paired with 205) empty
    A = A.tocsr()
    A.eliminate_zeros()
    A.sort_indices()
    ns = NormalSolver()
    ns.partners = partner
    ns.prepare(A)
    with pytest.raises(_linalg.SingularSystem):
        ns.factor_rows(A).solve(np.ones(A.shape[1]))
    y = ns.factor_rows(A, None, 1e-2).solve(np.ones(A.shape[1]))  # damped: regular
    G = (A.T @ A).toarray() + 1e-2 * np.eye(A.shape[1])
    np.testing.assert_allclose(G @ y, np.ones(A.shape[1]), rtol=1e-8)


def test_network_models_carry_pairs_and_factor_in_blocks():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 30, 60], sigma=0.01, rng=2)
    model = po.build_model(net, ms)
    N = net.n_bus
    np.testing.assert_array_equal(model.pairs, np.r_[np.arange(N, 2 * N), np.arange(N)])
    assert model.with_target(model.b * 2).pairs is model.pairs
    assert model.subset(np.arange(10)).pairs is model.pairs
    free = np.delete(np.arange(2 * N), N + net.slack_index)
    p = free_partners(model.pairs, free)
    assert p[net.slack_index] == -1 and np.count_nonzero(p < 0) == 1   # the slack's Re V
    prob = Problem(model, 1.0 / ms.sigma, net.flat_state(), [N + net.slack_index])
    A = prob.jacobian(prob.z0[prob.free])
    prob.system(A).factor(0.0)
    assert prob.normal.backend == "block" and prob.normal.plan.blocked


@pytest.mark.parametrize("case", ["case118", "case300"])
def test_estimates_with_blocks_match_the_scalar_qdldl_path(case, monkeypatch):
    """Noisy data: the same iterates to rounding as QDLDL on the scalar plan; exact data:
    both reach the power-flow truth."""
    net, pf = case_truth(case)
    pmu = [int(net.bus_ids[3])]
    noisy = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=0.01, rng=7)
    exact = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=0.0, record_sigma=0.01)
    res = {}
    for name, ratio in (("block", 0.9), ("qdldl", 2.0)):
        monkeypatch.setattr(_linalg, "BLOCK_MIN_PAIRED", ratio)
        for meth in ("curvilinear", "gauss-newton"):
            res[name, meth] = po.estimate(net, noisy, method=meth)
            ex = po.estimate(net, exact, method=meth)
            assert ex.success and np.abs(ex.V - pf.V).max() < 1e-8
    for meth in ("curvilinear", "gauss-newton"):
        a, b = res["block", meth], res["qdldl", meth]
        assert a.success and b.success and abs(a.nit - b.nit) <= 1  # two factorizations
        np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)


def test_make_plan_falls_back_to_the_scalar_plan_without_enough_pairs():
    A, partner = _paired_A(8)
    assert not make_plan(A, None).blocked
    few = partner.copy()
    few[:150], few[200:350] = -1, -1                 # 100 of 407 columns paired
    assert not make_plan(A, few).blocked
    assert make_plan(A, partner).blocked
    ns = NormalSolver(backend="block")
    with pytest.raises(ValueError, match="paired"):
        ns.prepare(A)


@pytest.mark.parametrize("pairs, match", [
    (np.arange(4), "symmetric"),                        # self-pairs
    (np.array([1, 2, 0, -1]), "symmetric"),             # 0->1 but 1->2
    (np.array([1, 0, 7, -1]), r"pairs\[2\]"),           # out of range
    (np.array([1.0, 0.0, -1.0, -1.0]), "integer"),      # floats
    (np.array([1, 0, -1]), "one integer per unknown"),  # wrong length
])
def test_model_pairs_are_validated(pairs, match):
    with pytest.raises(ModelError, match=match):
        QuadraticModel.from_triplets(4, 1, [0], [0], [1], [1.0], pairs=pairs)


def test_plan_takes_the_models_pairs():
    net, pf = case_truth("case57")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    model = po.build_model(net, ms)
    ns = SolvePlan(model).normal()
    np.testing.assert_array_equal(ns.partners, model.pairs)


@pytest.mark.parametrize("bad", [
    lambda p: np.r_[p[1:], p[:1]],                        # a shifted, asymmetric array
    lambda p: np.where(np.arange(p.size) == 3, 3, p),     # a self-pair
    lambda p: p[:-1],                                     # wrong length
])
def test_block_plan_refuses_inconsistent_partners(bad):
    """A partner array that is not a symmetric pairing would merge columns silently."""
    from pmuse_opt.errors import SolverError

    A, partner = _paired_A(9)
    with pytest.raises(SolverError, match="partner"):
        BlockGainPlan(A, bad(partner))


def test_frame_solver_takes_the_chord_option():
    from pmuse_opt.errors import SolverError
    from pmuse_opt.solvers import FrameSolver

    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3)
    model = po.build_model(net, ms)
    fixed = [net.n_bus + net.slack_index]
    a = FrameSolver(model, fixed=fixed, chord=False).solve(net.flat_state(), ms.value,
                                                          1.0 / ms.sigma)
    b = FrameSolver(model, fixed=fixed).solve(net.flat_state(), ms.value, 1.0 / ms.sigma)
    assert a.success and b.success and a.nit == b.nit
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12 * (1 + np.abs(b.x).max()))
    with pytest.raises(SolverError, match="chord"):
        FrameSolver(model, fixed=fixed, chord=1)


def _case_plan(case):
    """The Jacobian of a case's noisy SCADA plan at the flat start and its
    block plan (slack angle fixed)."""
    net, pf = case_truth(case)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=2)
    model = po.build_model(net, ms)
    N = net.n_bus
    free = np.delete(np.arange(2 * N), N + net.slack_index)
    A = model.jacobian(np.append(net.flat_state(), 1.0), free)
    plan = BlockGainPlan(A, free_partners(model.pairs, free))
    return A, plan


def test_block_ordering_fills_about_as_little_as_scalar_amd():
    """The AMD ordering of the block graph against QDLDL's AMD of the scalar matrix (an
    independent ordering): the scalar entries of the block factor's L exceed QDLDL's by
    at most 10 % (measured +0.7 to +1.9 % on the pegase cases), and the natural order
    would fill several times more."""
    import qdldl

    from pmuse_opt.linalg.block_ldl import _etree

    A, plan = _case_plan("case300")
    G = (A.T @ A).tocsc()
    G = G + sp.identity(G.shape[0], format="csc")
    U = sp.triu(G, format="csc")
    U.sort_indices()
    scalar = qdldl.Solver(U, upper=True).factors()[0].nnz      # strictly lower L
    nb = plan.bp.nb
    block_strict = 4 * plan.bp.nnz_l + nb                   # 2x2 blocks + inside D blocks
    assert block_strict <= 1.10 * scalar
    _, Lnz_nat = _etree(*_natural_block_pattern(plan), nb)
    assert Lnz_nat.sum() > 3 * plan.bp.nnz_l                # natural order: > 3x the fill


def _natural_block_pattern(plan):
    """The block pattern of ``plan`` relabelled back to the natural block order."""
    bp = plan.bp
    first = bp.P[0::2]
    order = np.argsort(np.argsort(first))                   # new block -> natural rank
    col = np.repeat(np.arange(bp.nb), np.diff(bp.Ap))
    r, c = order[bp.Ai], order[col]
    lo, hi = np.minimum(r, c), np.maximum(r, c)
    M = sp.csc_matrix((np.ones(lo.size), (lo, hi)), shape=(bp.nb, bp.nb))
    M.sum_duplicates()
    M.sort_indices()
    return M.indptr.astype(np.int64), M.indices.astype(np.int64)


def _fill(ptr, adj, perm):
    """Strictly lower nonzeros of the Cholesky factor of the graph's matrix in ``perm``
    order (the elimination tree's column counts)."""
    from pmuse_opt.linalg.block_ldl import _etree

    n = ptr.size - 1
    ip = np.empty(n, dtype=np.int64)
    ip[perm] = np.arange(n)
    col = np.repeat(np.arange(n), np.diff(ptr))
    r, c = ip[adj], ip[col]
    keep = r < c
    M = sp.csc_matrix((np.ones(int(keep.sum()) + n),
                       (np.r_[r[keep], np.arange(n)], np.r_[c[keep], np.arange(n)])),
                      shape=(n, n))
    M.sum_duplicates()
    return int(_etree(M.indptr.astype(np.int64), M.indices.astype(np.int64), n)[1].sum())


def _graph(edges, n):
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    e = e[e[:, 0] != e[:, 1]]
    G = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    G = ((G + G.T) > 0).tocsr()
    G.sort_indices()
    return G.indptr.astype(np.int64), G.indices.astype(np.int64)


@pytest.mark.parametrize("kind", ["grid", "random", "dense", "star", "path", "complete",
                                  "empty", "islands", "case300", "case1354pegase"])
def test_own_amd_is_a_permutation_and_fills_like_suitesparse(kind):
    """The block graph's ordering (linalg.block_ldl._amd, postordered) against SuiteSparse's AMD
    through qdldl: a permutation, and at most 3 % more fill (measured +0.6 % on
    case2869pegase, +0.8 % on case9241pegase); the postorder keeps the fill."""
    from pmuse_opt.linalg.block_ldl import _amd, _postordered, suitesparse_amd

    rng = np.random.default_rng(7)
    if kind == "grid":
        k = 30
        idx = np.arange(k * k).reshape(k, k)
        ptr, adj = _graph(np.r_[np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()],
                                np.c_[idx[:-1].ravel(), idx[1:].ravel()]], k * k)
    elif kind == "random":
        ptr, adj = _graph(rng.integers(0, 800, (2400, 2)), 800)
    elif kind == "dense":
        ptr, adj = _graph(rng.integers(0, 300, (3000, 2)), 300)
    elif kind == "star":
        ptr, adj = _graph(np.c_[np.zeros(99, int), np.arange(1, 100)], 100)
    elif kind == "path":
        ptr, adj = _graph(np.c_[np.arange(199), np.arange(1, 200)], 200)
    elif kind == "complete":
        i, j = np.triu_indices(40, 1)
        ptr, adj = _graph(np.c_[i, j], 40)
    elif kind == "empty":
        ptr, adj = np.zeros(51, dtype=np.int64), np.zeros(0, dtype=np.int64)
    elif kind == "islands":
        ptr, adj = _graph(np.r_[np.c_[np.arange(0, 49), np.arange(1, 50)],
                                np.c_[np.arange(60, 99), np.arange(61, 100)]], 120)
    else:
        A, plan = _case_plan(kind)
        bp = plan.bp
        col = np.repeat(np.arange(bp.nb), np.diff(bp.Ap))
        ptr, adj = _graph(np.c_[bp.Ai, col], bp.nb)
    n = ptr.size - 1
    raw = _amd(ptr, adj, n)
    perm = _postordered(ptr, adj, raw, n)
    assert np.array_equal(np.sort(perm), np.arange(n))
    assert _fill(ptr, adj, perm) == _fill(ptr, adj, raw)
    ref = _fill(ptr, adj, suitesparse_amd(ptr, adj)) if n > 1 else 0
    assert _fill(ptr, adj, perm) <= 1.03 * ref + 2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_amd_compaction_of_its_list_pool_keeps_the_order(seed):
    """With the default pool the compaction never runs on these graphs; a pool of the
    graph's size forces it (every new element's list then outgrows it): the same order."""
    from pmuse_opt.linalg.block_ldl import _amd

    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 400))
    ptr, adj = _graph(rng.integers(0, n, (int(rng.integers(2, 12)) * n, 2)), n)
    ref = _amd(ptr, adj, n)
    assert np.array_equal(np.sort(ref), np.arange(n))
    np.testing.assert_array_equal(_amd(ptr, adj, n, adj.size + 1), ref)
