"""NormalSolver: one symbolic analysis reused, exact zeros and new patterns, singularity."""

import numpy as np
import pytest
import scipy.sparse as sp

from pmuse_opt.linalg import normal as _linalg
from pmuse_opt.linalg.normal import NormalSolver, SingularSystem, gram


def _random_A(seed, m=3000, n=600, density=0.004):
    A = sp.random(m, n, density=density, random_state=seed, format="csr")
    return (A + sp.eye(m, n, format="csr")).tocsr()


def test_explicit_sparse_matrices_are_factorized_once_each_and_match_dense():
    """NormalSolver.factor: a one-off factorization (its own analysis) of a matrix given
    explicitly, whatever its pattern (entries that vanish, new ones), against dense solves."""
    rng = np.random.default_rng(0)
    A = _random_A(1)
    ns = NormalSolver()
    A0 = A.copy()
    A0.data[::7] = 0.0          # exact zeros: scipy drops them from A^T A
    A1 = (A + sp.random(*A.shape, density=0.001, random_state=5, format="csr")).tocsr()
    for k, (M, lam) in enumerate(((A, 0.0), (A, 1e-3), (A0, 10.0), (A1, 0.0))):
        M2 = M.copy()
        M2.data = M.data * rng.uniform(0.5, 2.0, M.data.size)
        G = gram(M2)
        assert sp.issparse(G)
        b = rng.standard_normal(A.shape[1])
        y = ns.factor(G, lam).solve(b)
        ref = np.linalg.solve(G.toarray() + lam * np.eye(G.shape[0]), b)
        np.testing.assert_allclose(y, ref, rtol=1e-9, atol=1e-12)
        assert ns.analyses == ns.factorizations == k + 1


def test_singular_system_is_reported():
    A = _random_A(3).tolil()
    A[:, 10] = 0.0
    A[:, 11] = 0.0
    G = gram(A.tocsr()) + sp.csc_matrix(([1e-30], ([10], [10])), shape=(600, 600))
    with pytest.raises(SingularSystem):
        NormalSolver().factor(G.tocsc()).solve(np.ones(600))


def test_prepared_structure_absorbs_cancellations_without_new_analysis():
    """After prepare(A), Gram matrices whose entries cancel at an iterate reuse the analysis."""
    rng = np.random.default_rng(4)
    A = _random_A(6)
    ns = NormalSolver()
    ns.prepare(A)
    for trial in range(3):
        A2 = A.copy()
        A2.data = A.data * rng.choice([-1.0, 1.0, 0.0], A.data.size, p=[0.45, 0.45, 0.1])
        A2.data[A2.indptr[:-1]] += 1.0   # keep it well posed
        G = (A2.T @ A2).toarray()        # scipy's product, dense: the reference
        b = rng.standard_normal(A.shape[1])
        y = ns.factor_rows(A2, None, 1e-6).solve(b)
        np.testing.assert_allclose(G @ y + 1e-6 * y, b, rtol=1e-8, atol=1e-10)
    assert ns.analyses == 1 and ns.factorizations == 3


def test_gain_plan_values_equal_scipy_products():
    """GainPlan: upper triangle of A^T diag(d) A against scipy, pattern structural."""
    from pmuse_opt.linalg.sparse import sym_upper_matvec
    from pmuse_opt.linalg.normal import GainPlan

    rng = np.random.default_rng(7)
    A = _random_A(8, m=800, n=300, density=0.01)
    plan = GainPlan(A)
    P = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
    S = sp.triu((P.T @ P + sp.identity(A.shape[1])).tocsc()).tocsc()
    S.sort_indices()
    np.testing.assert_array_equal(plan.u_indptr, S.indptr)
    np.testing.assert_array_equal(plan.u_indices, S.indices)
    np.testing.assert_array_equal(plan.u_indices[plan.diag], np.arange(A.shape[1]))
    d = rng.uniform(0.1, 3.0, A.shape[0])
    A.data = rng.standard_normal(A.nnz)
    A.data[::5] = 0.0
    u = plan.values(A.data, d)
    ref = (A.T @ sp.diags(d) @ A).toarray()
    np.testing.assert_allclose(plan.upper(u).toarray(), np.triu(ref), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(plan.full(u).toarray(), ref, rtol=1e-13, atol=1e-13)
    x = rng.standard_normal(A.shape[1])
    np.testing.assert_allclose(sym_upper_matvec(plan.u_indptr, plan.u_indices, u, x), ref @ x,
                               rtol=1e-12, atol=1e-12)
    assert plan.matches(A) and not plan.matches(_random_A(9, m=800, n=300, density=0.01))


def test_plan_recognises_read_only_patterns_by_memory_and_compares_the_rest():
    """matches(): frozen (read-only) index arrays are recognised without comparing them;
    writeable ones are compared, so an in-place change of the pattern is seen."""
    A = _random_A(11, m=400, n=120, density=0.03)
    ind, ptr = A.indices.copy(), A.indptr.copy()
    ind.flags.writeable = ptr.flags.writeable = False
    frozen = sp.csr_matrix((A.data, ind, ptr), shape=A.shape)
    plan = _linalg.GainPlan(frozen)
    assert plan._frozen is not None
    assert plan.matches(sp.csr_matrix((2 * A.data, ind, ptr), shape=A.shape))
    # a read-only view of a writeable array is not trusted: compared, and a change seen
    ind2, ptr2 = A.indices.copy(), A.indptr.copy()
    view = ind2.view()
    view.flags.writeable = False
    B = sp.csr_matrix((A.data, view, ptr2), shape=A.shape)
    plan2 = _linalg.GainPlan(B)
    assert plan2._frozen is None and plan2.matches(B)
    gap = np.flatnonzero((np.diff(ind2) > 1) & ~np.isin(np.arange(1, ind2.size), ptr2))
    ind2[gap[0]] += 1                   # still sorted within its row, another column
    assert not plan2.matches(sp.csr_matrix((A.data, ind2, ptr2), shape=A.shape))


def test_plan_keeps_its_own_copy_of_an_int64_pattern():
    """A writeable int64 pattern is copied by the plan: changing it in place afterwards
    is seen by matches() (before, the plan compared the caller's array with itself)."""
    A = _random_A(14, m=300, n=90, density=0.04)
    A.indices = A.indices.astype(np.int64)
    A.indptr = A.indptr.astype(np.int64)
    plan = _linalg.GainPlan(A)
    assert plan.matches(A)
    ind = A.indices
    gap = np.flatnonzero((np.diff(ind) > 1) & ~np.isin(np.arange(1, ind.size), A.indptr))
    ind[gap[0]] += 1
    assert not plan.matches(A)


def test_planned_factor_reports_singular_matrices():
    A = _random_A(10).tolil()
    A[:, 10] = 0.0
    A = A.tocsr()
    A.sort_indices()
    ns = NormalSolver()
    ns.prepare(A)
    with pytest.raises(SingularSystem):
        ns.factor_rows(A).solve(np.ones(600))
    # the analysis survives: a damped matrix of the same pattern factors
    y = ns.factor_rows(A, None, 1e-3).solve(np.ones(600))
    G = (A.T @ A).toarray() + 1e-3 * np.eye(600)
    np.testing.assert_allclose(G @ y, np.ones(600), rtol=1e-8)


def test_a_plan_is_one_analysis_per_pattern_held_by_its_caller_and_interleaving_is_safe():
    """Problems with one SolvePlan (on a model and its with_target copies) share one
    analysis per set of free columns; a problem without a plan shares nothing (no hidden
    cache); a plan refuses another model; a factor whose workspace another factorization
    overwrote still solves its own matrix."""
    import pmuse_opt as po
    from pmuse_opt.errors import SolverError
    from pmuse_opt.solvers import Problem, SolvePlan

    from ..conftest import case_truth

    net, pf = case_truth("case300")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3)
    model = po.build_model(net, ms)
    x = net.flat_state()
    plan = SolvePlan(model)
    p1 = Problem(model, 1.0 / ms.sigma, x, (), plan=plan)
    p2 = Problem(model.with_target(model.b * 1.01), 2.0 / ms.sigma, x, (), plan=plan)
    assert p1.normal is p2.normal is plan.normal()
    assert Problem(model, 1.0 / ms.sigma, x, [5], plan=plan).normal is not p1.normal
    assert Problem(model, 1.0 / ms.sigma, x, ()).normal is not p1.normal
    other = po.build_model(net, po.synthesize(net, pf.V, "scada", sigma=0.01, rng=4))
    with pytest.raises(SolverError, match="another model"):
        Problem(other, 1.0 / ms.sigma, x, (), plan=plan)
    with pytest.raises(SolverError, match="SolvePlan"):
        po.solve(model, x, weights=1.0 / ms.sigma, plan=object())
    A1 = p1.jacobian(p1.z0[p1.free])
    A2 = p2.jacobian(p2.z0[p2.free] * 1.1)
    F1 = p1.system(A1).factor(1e-3)
    F2 = p2.system(A2).factor(0.0)       # overwrites the plan's numeric factor
    r = np.random.default_rng(0).standard_normal(A1.shape[0])
    for F, A, lam in ((F1, A1, 1e-3), (F2, A2, 0.0), (F1, A1, 1e-3)):
        y = F.step(r)
        G = (A.T @ A).toarray() + lam * np.eye(A.shape[1])
        rhs = A.T @ r
        np.testing.assert_allclose(G @ y, rhs, rtol=1e-8, atol=1e-8 * np.abs(rhs).max())
    assert p1.normal.analyses == 1


@pytest.mark.parametrize("backend", ["qdldl", "cholmod"])
def test_planned_backends_solve_and_report_indefinite(backend):
    """Both planned backends against a dense solve; a shifted indefinite matrix is refused
    (SingularSystem or not positive definite), and the analysis survives it."""
    A = _random_A(11, m=2000, n=500, density=0.005)
    ns = NormalSolver(backend=backend)
    ns.prepare(A)
    rng = np.random.default_rng(5)
    G = (A.T @ A).toarray()
    for lam in (0.0, 1e-2):
        b = rng.standard_normal(500)
        y = ns.factor_rows(A, None, lam).solve(b)
        np.testing.assert_allclose((G + lam * np.eye(500)) @ y, b, rtol=1e-8,
                                   atol=1e-10 * np.abs(b).max())
    u = ns.plan.values(A.data)
    lam_min = np.linalg.eigvalsh(G)[0]
    assert ns.positive_definite(u, -0.5 * lam_min)
    assert not ns.positive_definite(u, -2.0 * lam_min)
    y = ns.factor_rows(A).solve(np.ones(500))          # still usable afterwards
    np.testing.assert_allclose(G @ y, np.ones(500), rtol=1e-8)
    assert ns.analyses == 1 and ns.backend == backend


def test_gain_plan_refuses_duplicate_entries_and_prepare_starts_over():
    from pmuse_opt.linalg.normal import GainPlan

    A = sp.csr_matrix((np.array([1.0, 2.0]), np.array([0, 0]), np.array([0, 2])), shape=(1, 2))
    assert A.has_sorted_indices and not A.has_canonical_format   # a duplicate column
    with pytest.raises(ValueError, match="duplicate"):
        GainPlan(A)
    A1, A2 = _random_A(12, m=900, n=300), _random_A(13, m=900, n=300)
    ns = NormalSolver()
    ns.prepare(A1)
    ns.factor_rows(A1).solve(np.ones(300))
    ns.prepare(A2)                       # another pattern: a new analysis, not an update
    y = ns.factor_rows(A2).solve(np.ones(300))
    np.testing.assert_allclose((A2.T @ A2).toarray() @ y, np.ones(300), rtol=1e-8)
    assert ns.analyses == 2


def test_threads_solving_one_model_agree_with_sequential_solves():
    """Solves in several threads on one model (shared plans, one workspace per thread)."""
    from concurrent.futures import ThreadPoolExecutor

    import pmuse_opt as po

    from ..conftest import case_truth

    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 30, 60, 90], sigma=0.01, rng=4)
    model = po.build_model(net, ms)
    rng = np.random.default_rng(8)
    targets = [model.b + 0.01 * rng.standard_normal(model.m) for _ in range(8)]

    def run(b):
        return po.solve(model.with_target(b), net.flat_state(), weights=1.0 / ms.sigma).x

    seq = [run(b) for b in targets]
    with ThreadPoolExecutor(4) as ex:
        par = list(ex.map(run, targets))
    for a, b in zip(seq, par):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
