r"""Tests of pmuse_opt.quadratic.QuadraticModel (eqs. 2-4 of the paper).

References
----------
* Dense forms: ``h_i = z^T M_i z`` by ``numpy.einsum``; ``Atil (z \otimes z)`` by
  ``numpy.kron``; the Jacobian ``2 W Atil [I \otimes z][I_n; 0]`` by ``scipy.sparse.kron``.
* Central finite differences (exact for quadratics up to rounding).
* Spectral norm: ``numpy.linalg.norm(dense W Atil, 2)`` (LAPACK SVD).
* IEEE 30 with sigma 0.01, full SCADA + PMUs at 1, 10, 12, 27: mu ~ 1.44e4
  (a dense SVD of the stacked forms is the reference).
* The algebraic identity ``h(z + t (y;0)) = h(z) + t J y + t^2 h((y;0))``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

import pmuse_opt as po
from pmuse_opt import QuadraticModel

SETTINGS = settings(max_examples=60, deadline=None)


def random_triplets(rng, n, m, nnz):
    rows = rng.integers(0, m, nnz)
    a = rng.integers(0, n + 1, nnz)
    b = rng.integers(0, n + 1, nnz)
    vals = rng.normal(size=nnz)
    # make sure every row has at least one entry
    rows[:m] = np.arange(m)
    return rows, a, b, vals


def random_model(seed, n=None, m=None):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7)) if n is None else n
    m = int(rng.integers(1, 9)) if m is None else m
    rows, a, b, vals = random_triplets(rng, n, m, int(rng.integers(m, 4 * m + 4)))
    return QuadraticModel.from_triplets(n, m, rows, a, b, vals), (rows, a, b, vals), rng


def dense_of_triplets(n, m, rows, a, b, vals):
    """Non-symmetric dense forms with sum of value at (row, a, b) (the raw triplets)."""
    M = np.zeros((m, n + 1, n + 1))
    np.add.at(M, (rows, a, b), vals)
    return M


@functools.lru_cache(maxsize=None)
def case_model(name, plan="scada", sigma=0.0):
    net = po.load_case(name)
    V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, plan, sigma=sigma, rng=0)
    return net, V, ms, po.build_model(net, ms)


def fd_jacobian(model, z, step=1e-3):
    n = model.n
    J = np.empty((model.m, n))
    for j in range(n):
        e = np.zeros(n + 1)
        e[j] = step
        J[:, j] = (model.evaluate(z + e) - model.evaluate(z - e)) / (2 * step)
    return J


def kron_formula_jacobian(K, z, n, weights=None):
    """2 W Atil [I_{n+1} kron z][I_n; 0] with scipy.sparse.kron (the paper's Jacobian formula)."""
    N1 = n + 1
    IkZ = sp.kron(sp.eye(N1), sp.csr_matrix(z.reshape(-1, 1)))  # (N1^2) x N1
    sel = sp.vstack([sp.eye(n), sp.csr_matrix((1, n))])  # [I_n; 0]
    W = sp.eye(K.shape[0]) if weights is None else sp.diags(weights)
    return (2 * W @ K @ IkZ @ sel).toarray()


# ---------------------------------------------------------------------- construction
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_from_triplets_order_of_product_does_not_matter(seed):
    """z_a z_b written as (a, b) or (b, a) gives the same stored model."""
    model, (rows, a, b, vals), rng = random_model(seed)
    flip = rng.random(a.size) < 0.5
    a2, b2 = np.where(flip, b, a), np.where(flip, a, b)
    other = QuadraticModel.from_triplets(model.n, model.m, rows, a2, b2, vals)
    for f in ("rows", "ia", "ib"):
        np.testing.assert_array_equal(getattr(other, f), getattr(model, f))
    np.testing.assert_allclose(other.vals, model.vals, rtol=1e-15, atol=1e-15)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_from_triplets_symmetrises_and_sums_duplicates(seed):
    model, trip, rng = random_model(seed)
    M_raw = dense_of_triplets(model.n, model.m, *trip)
    M_sym = 0.5 * (M_raw + M_raw.transpose(0, 2, 1))
    np.testing.assert_allclose(model.dense_forms(), M_sym, rtol=0, atol=1e-14)
    # stored triplets are unique and symmetric
    key = (model.rows * (model.n + 1) + model.ia) * (model.n + 1) + model.ib
    assert np.unique(key).size == key.size
    K = model.kron_matrix()
    N1 = model.n + 1
    perm = (np.arange(N1 * N1) % N1) * N1 + np.arange(N1 * N1) // N1
    # symmetric up to the rounding of summing >= 3 duplicates in a different order
    np.testing.assert_allclose(K[:, perm].toarray(), K.toarray(), rtol=1e-15, atol=1e-16)
    # splitting each value into two equal duplicate halves changes nothing
    rows, a, b, vals = trip
    halves = QuadraticModel.from_triplets(model.n, model.m, np.r_[rows, rows], np.r_[a, b],
                                          np.r_[b, a], np.r_[vals, vals] / 2)
    np.testing.assert_allclose(halves.dense_forms(), model.dense_forms(), rtol=0, atol=1e-14)


def test_from_triplets_cancelling_entries_are_dropped():
    model = QuadraticModel.from_triplets(2, 1, [0, 0, 0], [0, 1, 0], [1, 0, 0],
                                         [1.0, -1.0, 2.0])
    assert model.nnz == 1
    np.testing.assert_array_equal(model.dense_forms()[0], np.diag([2.0, 0, 0]))


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_from_dense_equals_from_triplets(seed):
    model, trip, _ = random_model(seed)
    M_raw = dense_of_triplets(model.n, model.m, *trip)
    other = QuadraticModel.from_dense(M_raw)
    np.testing.assert_allclose(other.dense_forms(), model.dense_forms(), rtol=0, atol=1e-14)
    assert (other.n, other.m) == (model.n, model.m)


def test_model_is_frozen():
    model, _, _ = random_model(0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.n = 3


# ---------------------------------------------------------------------- evaluation
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), last=st.sampled_from([1.0, 0.0, -2.5]))
def test_evaluate_equals_dense_quadratic_forms(seed, last):
    model, trip, rng = random_model(seed)
    z = np.r_[rng.normal(size=model.n), last]
    M_raw = dense_of_triplets(model.n, model.m, *trip)  # the raw, non-symmetric forms
    ref = np.einsum("a,iab,b->i", z, M_raw, z)
    np.testing.assert_allclose(model.evaluate(z), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.kron_matrix() @ np.kron(z, z), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.bilinear(z) @ z, model.evaluate(z), rtol=1e-13, atol=1e-13)


def test_evaluate_with_last_entry_zero_is_pure_quadratic_part():
    # h = 3 x0^2 + 2 x0 x1 + 5 x1 + 7 (linear and constant parts vanish at (y; 0))
    model = QuadraticModel.from_triplets(2, 1, [0, 0, 0, 0], [0, 0, 1, 2], [0, 1, 2, 2],
                                         [3.0, 2.0, 5.0, 7.0])
    np.testing.assert_allclose(model.evaluate([1.0, 2.0, 1.0]), [3 + 4 + 10 + 7], rtol=1e-15)
    np.testing.assert_allclose(model.evaluate([1.0, 2.0, 0.0]), [3 + 4], rtol=1e-15)


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), t=st.floats(-3, 3))
def test_curvilinear_identity_random_model(seed, t):
    """h(z + t (y;0)) = h(z) + t J y + t^2 h((y;0)), exactly for quadratics."""
    model, _, rng = random_model(seed)
    z = np.r_[rng.normal(size=model.n), 1.0]
    y = rng.normal(size=model.n)
    y0 = np.r_[y, 0.0]
    lhs = model.evaluate(z + t * y0)
    rhs = model.evaluate(z) + t * (model.jacobian(z) @ y) + t * t * model.evaluate(y0)
    scale = 1 + np.abs(model.vals).sum() * (1 + abs(t)) ** 2 * max(1, np.abs(z).max(),
                                                                   np.abs(y).max()) ** 2
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-13 * scale)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), t=st.floats(-1, 1))
def test_curvilinear_identity_case14(seed, t):
    _, V, _, model = case_model("case14", "scada+pmu:2,6")
    rng = np.random.default_rng(seed)
    z = np.r_[V.real, V.imag, 1.0] + np.r_[0.1 * rng.normal(size=model.n), 0.0]
    y0 = np.r_[0.1 * rng.normal(size=model.n), 0.0]
    lhs = model.evaluate(z + t * y0)
    rhs = model.evaluate(z) + t * (model.jacobian(z) @ y0[:-1]) + t * t * model.evaluate(y0)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-11)


# ---------------------------------------------------------------------- Jacobian
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobian_matches_central_differences_random_model(seed):
    model, _, rng = random_model(seed)
    z = np.r_[rng.normal(size=model.n), 1.0]
    J = model.jacobian(z)
    assert sp.issparse(J) and J.shape == (model.m, model.n)
    np.testing.assert_allclose(J.toarray(), fd_jacobian(model, z), rtol=1e-8, atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobian_matches_central_differences_case14(seed):
    _, V, _, model = case_model("case14", "scada+pmu:2,6")
    rng = np.random.default_rng(seed)
    z = np.r_[rng.uniform(0.5, 1.5, 14), rng.uniform(-0.5, 0.5, 14), 1.0]
    J = model.jacobian(z).toarray()
    Jfd = fd_jacobian(model, z)
    np.testing.assert_allclose(J, Jfd, rtol=0, atol=1e-8 * np.abs(Jfd).max())


def test_jacobian_free_columns():
    _, V, _, model = case_model("case14", "scada+pmu:2,6")
    z = np.r_[V.real, V.imag, 1.0]
    free = np.array([0, 3, 20, 27])
    np.testing.assert_array_equal(model.jacobian(z, free=free).toarray(),
                                  model.jacobian(z).toarray()[:, free])
    slack_y = 14 + 0  # drop v_y of the slack (bus 1 -> position 0)
    keep = np.setdiff1d(np.arange(28), [slack_y])
    assert model.jacobian(z, free=keep).shape == (model.m, 27)


@pytest.mark.parametrize("name, plan", [("case14", "scada+pmu:2,6"), ("case30", "scada+pmu:1,10")])
def test_jacobian_equals_kron_formula(name, plan):
    """model.jacobian == 2 W Atil [I kron z][I; 0] with W = I and W = diag(random weights)."""
    _, V, ms, model = case_model(name, plan)
    rng = np.random.default_rng(4)
    z = np.r_[V.real, V.imag, 1.0] + np.r_[0.05 * rng.normal(size=model.n), 0.0]
    K = model.kron_matrix()
    J = model.jacobian(z).toarray()
    np.testing.assert_allclose(J, kron_formula_jacobian(K, z, model.n), rtol=1e-13, atol=1e-12)
    w = rng.uniform(0.5, 100, model.m)
    np.testing.assert_allclose(w[:, None] * J, kron_formula_jacobian(K, z, model.n, w),
                               rtol=1e-13, atol=1e-10)


def test_non_symmetric_forms_break_the_kron_jacobian():
    """h is unchanged by a non-symmetric M, but 2 Atil [I kron z][I;0] is wrong.

    Upper-triangular forms U with U[a,b] = M[a,b] + M[b,a] (a < b), U[a,a] = M[a,a].
    """
    _, V, _, model = case_model("case14", "scada+pmu:2,6")
    n, N1 = model.n, model.n + 1
    rng = np.random.default_rng(11)
    z = np.r_[V.real, V.imag, 1.0] + np.r_[0.05 * rng.normal(size=n), 0.0]
    up = model.ia <= model.ib
    vals_u = np.where(model.ia < model.ib, 2 * model.vals, model.vals)[up]
    rows_u, a_u, b_u = model.rows[up], model.ia[up], model.ib[up]
    K_upper = sp.csr_matrix((vals_u, (rows_u, a_u * N1 + b_u)), shape=(model.m, N1 * N1))
    K_sym = model.kron_matrix()
    zz = np.kron(z, z)
    np.testing.assert_allclose(K_upper @ zz, K_sym @ zz, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(K_sym @ zz, model.evaluate(z), rtol=1e-12, atol=1e-12)
    J_fd = fd_jacobian(model, z)
    rel = lambda J: np.linalg.norm(J - J_fd) / np.linalg.norm(J_fd)  # noqa: E731
    assert rel(kron_formula_jacobian(K_sym, z, n)) < 1e-8
    assert rel(kron_formula_jacobian(K_upper, z, n)) > 0.3
    # from_triplets restores correctness: it symmetrises the upper-triangular input
    fixed = QuadraticModel.from_triplets(n, model.m, rows_u, a_u, b_u, vals_u)
    assert rel(fixed.jacobian(z).toarray()) < 1e-8


# ---------------------------------------------------------------------- matrices
def test_kron_matrix_shape_and_sparsity():
    _, _, _, model = case_model("case30", "scada+pmu:1,10,12,27")
    K = model.kron_matrix()
    assert sp.issparse(K) and K.format == "csr"
    assert K.shape == (model.m, (model.n + 1) ** 2) == (296, 61 ** 2)
    assert K.nnz == model.nnz
    assert K.nnz < 0.02 * K.shape[0] * K.shape[1]


def test_dense_forms_symmetric_and_refused_when_big():
    _, _, _, model = case_model("case14", "scada+pmu:2,6")
    D = model.dense_forms()
    assert D.shape == (model.m, 29, 29)
    np.testing.assert_array_equal(D, D.transpose(0, 2, 1))
    _, _, _, big = case_model("case118")
    with pytest.raises(po.ModelError, match="dense_forms would allocate"):
        big.dense_forms()


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), weighted=st.booleans())
def test_spectral_norm_random_model_vs_dense_svd(seed, weighted):
    model, _, rng = random_model(seed)
    w = rng.uniform(0.1, 10, model.m) if weighted else None
    WA = model.kron_matrix().toarray() * (1.0 if w is None else w[:, None])
    np.testing.assert_allclose(model.spectral_norm(w), np.linalg.norm(WA, 2), rtol=1e-10)


@pytest.mark.parametrize("name, plan", [("case14", "scada"), ("case14", "scada+pmu:2,6")])
def test_spectral_norm_case_vs_dense_svd(name, plan):
    """m > 50: the sparse eigsh path, against LAPACK on the dense W Atil.

    The all-zero columns of Atil are dropped before the dense SVD (they do not change the
    singular values; this keeps LAPACK fast on a loaded 2-core machine).
    """
    _, _, ms, model = case_model(name, plan)
    assert model.m > 50
    w = np.random.default_rng(2).uniform(1, 100, model.m)
    K = model.kron_matrix()
    A = K[:, np.unique(K.indices)].toarray()
    for weights in (None, w):
        WA = A * (1.0 if weights is None else weights[:, None])
        np.testing.assert_allclose(model.spectral_norm(weights), np.linalg.norm(WA, 2),
                                   rtol=1e-9)


def test_spectral_norm_ieee30_reference():
    """IEEE 30, sigma 0.01, full SCADA + PMU at 1, 10, 12, 27: mu ~ 1.44e4.

    Weights are 1/sigma.  Exactness against the dense SVD of the compressed (nonzero
    column) matrix, computed here.
    """
    _, _, ms, model = case_model("case30", "scada+pmu:1,10,12,27", 0.01)
    w = 1.0 / ms.sigma
    np.testing.assert_array_equal(w, 100.0)
    mu = model.spectral_norm(w)
    assert 1.3e4 < mu < 1.6e4
    K = model.kron_matrix()
    cols = np.unique(K.indices)
    dense = (sp.diags(w) @ K[:, cols]).toarray()
    np.testing.assert_allclose(mu, np.linalg.norm(dense, 2), rtol=1e-10)
    # mu scales with 1/sigma
    np.testing.assert_allclose(model.spectral_norm(10 * w), 10 * mu, rtol=1e-10)


def test_subset():
    _, V, ms, model = case_model("case14", "scada+pmu:2,6")
    z = np.r_[V.real, V.imag, 1.0]
    rows = np.array([5, 0, 77, 5, model.m - 1])
    sub = model.subset(rows)
    assert (sub.n, sub.m) == (model.n, rows.size)
    np.testing.assert_array_equal(sub.evaluate(z), model.evaluate(z)[rows])
    np.testing.assert_array_equal(sub.jacobian(z).toarray(), model.jacobian(z).toarray()[rows])
    assert sub.labels == tuple(model.labels[r] for r in rows)
    with pytest.raises(po.ModelError, match="`rows` out of range"):
        model.subset([model.m])
    with pytest.raises(po.ModelError, match="`rows` must select"):
        model.subset([])


def test_target_values_b():
    """Target ``b`` (the measurements): zeros by default, replaced by with_target, kept by
    subset; bad targets raise ModelError naming `b`."""
    model, trip, _ = random_model(3, n=4, m=5)
    np.testing.assert_array_equal(model.b, np.zeros(5))
    b = np.arange(5.0)
    with_b = QuadraticModel.from_triplets(4, 5, *trip, target=b)
    np.testing.assert_array_equal(with_b.b, b)
    other = with_b.with_target(-b)
    np.testing.assert_array_equal(other.b, -b)
    np.testing.assert_array_equal(with_b.b, b)  # the original is unchanged
    z = np.r_[np.ones(4), 1.0]
    np.testing.assert_array_equal(other.evaluate(z), with_b.evaluate(z))
    np.testing.assert_array_equal(with_b.subset([4, 1]).b, [4.0, 1.0])
    with pytest.raises(po.ModelError, match=r"`b` must have one entry per form \(5\)"):
        with_b.with_target(np.ones(3))
    with pytest.raises(po.ModelError, match="`b` must be finite; entry 2"):
        with_b.with_target([0, 0, np.nan, 0, 0])


# ---------------------------------------------------------------------- bad input
def test_bad_z_length():
    model, _, _ = random_model(0, n=4, m=3)
    with pytest.raises(po.ModelError, match=r"`z` must be the homogenised state .* length 5"):
        model.evaluate(np.ones(4))
    with pytest.raises(po.ModelError, match=r"`z` must have shape \(5,\)"):
        model.jacobian(np.ones(7))
    with pytest.raises(po.ModelError, match="`z`"):
        model.bilinear(np.ones((5, 1)))
    with pytest.raises(po.ModelError, match="`x`"):
        model.homogenise(np.ones(5))
    np.testing.assert_array_equal(model.homogenise(np.arange(4.0)), [0, 1, 2, 3, 1])


def test_bad_free_columns():
    """errors.py: every bad-input error is a ValueError naming the argument."""
    model, _, _ = random_model(0, n=4, m=3)
    with pytest.raises(po.ModelError, match="`free`"):
        model.jacobian(np.ones(5), free=[0, 7])


def test_bad_weights():
    model, _, _ = random_model(0, n=4, m=3)
    with pytest.raises(po.ModelError, match=r"`weights` must be positive.*measurement 1"):
        model.spectral_norm([1.0, -1.0, 1.0])
    with pytest.raises(po.ModelError, match=r"`weights` must be positive"):
        model.spectral_norm([1.0, 1.0, 0.0])
    with pytest.raises(po.ModelError, match=r"`weights` must be positive"):
        model.spectral_norm([1.0, np.nan, 1.0])
    with pytest.raises(po.ModelError, match=r"`weights` must have one entry per measurement \(3\)"):
        model.spectral_norm(np.ones(4))


def test_bad_triplets():
    with pytest.raises(po.ModelError, match="`a` out of range 0..3"):
        QuadraticModel.from_triplets(3, 2, [0], [4], [0], [1.0])
    with pytest.raises(po.ModelError, match="`b` out of range 0..3"):
        QuadraticModel.from_triplets(3, 2, [0], [0], [-1], [1.0])
    with pytest.raises(po.ModelError, match="row index out of range 0..1"):
        QuadraticModel.from_triplets(3, 2, [2], [0], [0], [1.0])
    with pytest.raises(po.ModelError, match="equal lengths"):
        QuadraticModel.from_triplets(3, 2, [0, 1], [0], [0], [1.0])
    with pytest.raises(po.ModelError, match="not finite"):
        QuadraticModel.from_triplets(3, 2, [0], [0], [0], [np.inf])
    with pytest.raises(po.ModelError, match="`n` and `m` must be positive"):
        QuadraticModel.from_triplets(0, 2, [0], [0], [0], [1.0])
    with pytest.raises(po.ModelError, match="`labels`"):
        QuadraticModel.from_triplets(3, 2, [0], [0], [0], [1.0], labels=["a"])
    with pytest.raises(po.ModelError, match="`forms`"):
        QuadraticModel.from_dense(np.zeros((2, 3, 4)))
    assert issubclass(po.ModelError, ValueError)


def test_dense_jacobian_equals_sparse():
    """The dense path (small models) and the sparse path give the same matrix."""
    rng = np.random.default_rng(17)
    import pmuse_opt as po
    net = po.load_case("case14")
    pf = po.solve_power_flow(net)
    model = po.build_model(net, po.synthesize(net, pf.V, "scada", pmu=[1, 6]))
    z = np.append(pf.state + 0.1 * rng.standard_normal(model.n), 1.0)
    np.testing.assert_array_equal(model.jacobian(z, dense=True), model.jacobian(z).toarray())
    free = np.array([0, 3, 17, 20])
    np.testing.assert_array_equal(model.jacobian(z, free, dense=True),
                                  model.jacobian(z, free).toarray())


def test_row_scaled_jacobian_is_diag_w_times_j():
    """jacobian(..., row_scale=w) == diag(w) J (scipy's product), sparse, restricted and
    dense; the pattern (and its index arrays) is the unscaled one."""
    _, V, _, model = case_model("case30", "scada+pmu:1,10")
    rng = np.random.default_rng(3)
    z = np.r_[V.real, V.imag, 1.0] + np.r_[0.05 * rng.standard_normal(model.n), 0.0]
    w = rng.uniform(0.1, 10.0, model.m)
    free = np.setdiff1d(np.arange(model.n), [model.n // 2 + 3, 5])
    for cols in (None, free):
        J = model.jacobian(z, cols)
        Jw = model.jacobian(z, cols, row_scale=w)
        ref = (sp.diags(w) @ J).tocsr()
        np.testing.assert_array_equal(Jw.indptr, J.indptr)
        np.testing.assert_array_equal(Jw.indices, J.indices)
        np.testing.assert_allclose(Jw.data, w[np.repeat(np.arange(model.m), np.diff(J.indptr))]
                                   * J.data, rtol=1e-15, atol=0)
        np.testing.assert_allclose(Jw.toarray(), ref.toarray(), rtol=1e-15, atol=0)
        np.testing.assert_allclose(model.jacobian(z, cols, dense=True, row_scale=w),
                                   ref.toarray(), rtol=1e-15, atol=0)
    with pytest.raises(po.ModelError, match=r"`row_scale` must be finite.*measurement 2"):
        model.jacobian(z, row_scale=np.r_[1.0, 1.0, np.inf, np.ones(model.m - 3)])
    with pytest.raises(po.ModelError, match=r"`row_scale` must have one entry per"):
        model.jacobian(z, row_scale=np.ones(3))


def test_shared_jacobian_uses_the_models_read_only_pattern():
    """The solvers' internal Jacobian: the model's cached, read-only index arrays (no copy),
    values equal to the public jacobian's."""
    _, V, _, model = case_model("case14", "scada")
    z = np.r_[V.real, V.imag, 1.0]
    w = np.linspace(1.0, 2.0, model.m)
    free = np.arange(1, model.n)
    ref = model.jacobian(z, free, row_scale=w)
    J1 = model._jacobian_shared(z, free, w)
    J2 = model._jacobian_shared(z, free, w)
    assert not J1.indices.flags.writeable and not J1.indptr.flags.writeable
    assert np.shares_memory(J2.indices, J1.indices)  # one pattern array, no copy
    assert not np.shares_memory(J2.data, J1.data)
    np.testing.assert_array_equal(J2.toarray(), ref.toarray())


def test_plan_hand_over_is_taken_once_and_only_at_the_same_point():
    """A Jacobian handed to a SolvePlan is taken once, for the same z, free columns (by
    value: int32 [5, 7] is int64 [5, 7], [5, 0, 7, 0] is not) and weights, never after."""
    from pmuse_opt.solvers import SolvePlan

    _, V, _, model = case_model("case14", "scada")
    plan = SolvePlan(model)
    z = np.r_[V.real, V.imag, 1.0]
    w = np.linspace(1.0, 2.0, model.m)
    free = np.arange(1, model.n)
    J = model._jacobian_shared(z, free, w)
    plan.hand_over(z, free, w, J)
    with pytest.raises(ValueError, match="read-only"):
        J.data[:] = 0.0                   # handed over: not writable
    assert plan.take(z, free.astype(np.int32), w) is J
    assert plan.take(z, free, w) is None  # taken once
    z2 = z.copy()
    z2[0] += 0.1
    for args in ((z2, free, w), (z, None, w), (z, free, 2 * w),
                 (z, np.array([5, 0, 7, 0], dtype=np.int32), w)):
        plan.hand_over(z, free, w, model._jacobian_shared(z, free, w))
        assert plan.take(*args) is None
