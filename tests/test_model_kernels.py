r"""Tests of the compiled model kernels (pmuse_opt.model_kernels) behind QuadraticModel and
build_model.

References
----------
* ``reference_from_triplets``: the previous, pure-numpy ``QuadraticModel.from_triplets``
  kept here (one int64 key ``(row, lo, hi)``, a stable ``argsort``, ``np.add.reduceat``,
  the twins appended and a second ``argsort``).  The kernels must give the same triplets
  within the rounding of the sums of repeated pairs (:func:`assert_same_triplets`: a sum
  of ``k`` terms in any order is within ``(k - 1) eps sum |v|`` of the exact one, so two
  orders differ by at most twice that; a single term is exact).
* ``reference_raw_triplets``: the previous vectorised builder of the raw products of each
  kind (``_rows_coo``/``_power_triplets``/``_current_linear``/``_square_triplets``) kept
  here; with ``reference_from_triplets`` it is the previous ``build_model``.
* Dense forms ``M_i`` (``np.add.at`` of the raw triplets): ``h_i = z^T M_i z``,
  ``(M_i z)_a`` for ``B(z)`` and ``2 (M_i z)_a`` for the Jacobian; central differences.
* scipy's own column selection ``J[:, free]`` for the restricted Jacobian.
* Complex numpy at the power-flow solution: ``S = V conj(Ybus V)``, ``I_f = Yf V``, ...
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
from pmuse_opt import model_kernels as km
from pmuse_opt.measurements import BRANCH_KINDS, BUS_KINDS, KINDS

SETTINGS = settings(max_examples=40, deadline=None)


# ---------------------------------------------------------------------- references
def reference_from_triplets(n, m, rows, a, b, vals):
    """The previous QuadraticModel.from_triplets (numpy): stored (rows, ia, ib, vals)."""
    rows, a, b = (np.asarray(x, dtype=np.int64) for x in (rows, a, b))
    vals = np.asarray(vals, dtype=float)
    N1 = n + 1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = (rows * N1 + lo) * N1 + hi
    order = np.argsort(key, kind="stable")
    ks = key[order]
    first = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]]) if ks.size else np.zeros(0, int)
    uk = ks[first]
    v = np.add.reduceat(vals[order], first) if ks.size else np.zeros(0)
    nz = v != 0
    uk, v = uk[nz], v[nz]
    r, rem = np.divmod(uk, N1 * N1)
    ia, ib = np.divmod(rem, N1)
    off = ia != ib
    rows_s = np.concatenate([r, r[off]])
    ia_s = np.concatenate([ia, ib[off]])
    ib_s = np.concatenate([ib, ia[off]])
    v_s = np.concatenate([np.where(off, 0.5 * v, v), 0.5 * v[off]])
    order = np.argsort((rows_s * N1 + ia_s) * N1 + ib_s)
    return rows_s[order], ia_s[order], ib_s[order], v_s[order]


def _rows_coo(Y, sel):
    Y = Y.tocsr()
    starts, ends = Y.indptr[sel], Y.indptr[sel + 1]
    counts = ends - starts
    local = np.repeat(np.arange(sel.size), counts)
    pos = np.repeat(starts - np.cumsum(np.r_[0, counts[:-1]]), counts) + np.arange(counts.sum())
    data = Y.data[pos]
    return local, Y.indices[pos].astype(np.int64), data.real, data.imag


def _power(rowid, k, col, g, b, N, reactive):
    xk, yk, xj, yj = k, N + k, col, N + col
    if not reactive:
        A, Bc, V = [xk, xk, yk, yk], [xj, yj, xj, yj], [g, -b, b, g]
    else:
        A, Bc, V = [yk, yk, xk, xk], [xj, yj, xj, yj], [g, -b, -b, -g]
    return np.tile(rowid, 4), np.concatenate(A), np.concatenate(Bc), np.concatenate(V)


def _linear(rowid, col, g, b, N, imag):
    vals = np.concatenate([b, g]) if imag else np.concatenate([g, -b])
    return np.concatenate([rowid, rowid]), np.concatenate([col, N + col]), vals


def _square(rowid, idx, val):
    order = np.argsort(rowid, kind="stable")
    rowid, idx, val = rowid[order], idx[order], val[order]
    _, start, counts = np.unique(rowid, return_index=True, return_counts=True)
    per = np.repeat(counts, counts)
    first = np.repeat(start, counts)
    e = np.repeat(np.arange(rowid.size), per)
    within = np.arange(e.size) - np.repeat(np.cumsum(per) - per, per)
    partner = np.repeat(first, per) + within
    return rowid[e], idx[e], idx[partner], val[e] * val[partner]


def reference_raw_triplets(N, code, pos, side, Ybus, Yf, Yt, bfrom, bto):
    """The previous vectorised builder: raw (rows, a, b, values) of every measurement."""
    hom = 2 * N
    parts = [(np.zeros(0, np.int64),) * 3 + (np.zeros(0),)]
    for c, kind in enumerate(KINDS):
        rows = np.flatnonzero(code == c)
        if rows.size == 0:
            continue
        if kind in BUS_KINDS:
            k = pos[rows]
            if kind in ("p_inj", "q_inj"):
                loc, col, g, b = _rows_coo(Ybus, k)
                parts.append(_power(rows[loc], k[loc], col, g, b, N, kind == "q_inj"))
            elif kind == "vm2":
                parts.append((np.r_[rows, rows], np.r_[k, N + k], np.r_[k, N + k],
                              np.ones(2 * rows.size)))
            else:
                idx = k if kind == "v_re" else N + k
                parts.append((rows, idx, np.full(rows.size, hom), np.ones(rows.size)))
            continue
        for s, Y, ends in ((0, Yf, bfrom), (1, Yt, bto)):
            sel = side[rows] == s
            if not sel.any():
                continue
            r_s, b_s = rows[sel], pos[rows][sel]
            loc, col, g, b = _rows_coo(Y, b_s)
            if kind in ("p_flow", "q_flow"):
                parts.append(_power(r_s[loc], ends[b_s][loc], col, g, b, N, kind == "q_flow"))
            elif kind in ("i_re", "i_im"):
                rr, ii, vv = _linear(r_s[loc], col, g, b, N, kind == "i_im")
                parts.append((rr, ii, np.full(rr.size, hom), vv))
            else:
                for imag in (False, True):
                    parts.append(_square(*_linear(r_s[loc], col, g, b, N, imag)))
    return tuple(np.concatenate(c) for c in zip(*parts))


def dense_forms(n, m, rows, a, b, vals):
    M = np.zeros((m, n + 1, n + 1))
    np.add.at(M, (rows, a, b), vals)
    return 0.5 * (M + M.transpose(0, 2, 1))


def _stored_keys(n, rows, a, b):
    N1 = n + 1
    return (np.asarray(rows, np.int64) * N1 + np.asarray(a, np.int64)) * N1 + np.asarray(b, np.int64)


def rounding_bounds(n, rows, a, b, vals):
    """Stored key ``(row, a, b)`` (both twins) of every pair of the raw triplets, and the
    largest difference two summation orders can make in its stored value:
    ``2 (k - 1) eps sum_j |v_j|`` for a pair of ``k`` raw terms (halved off the diagonal)."""
    rows, a, b = (np.asarray(x, dtype=np.int64) for x in (rows, a, b))
    N1 = n + 1
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key, inv, count = np.unique((rows * N1 + lo) * N1 + hi, return_inverse=True,
                                return_counts=True)
    absum = np.bincount(inv.ravel(), weights=np.abs(np.asarray(vals, float)),
                        minlength=key.size)
    bound = 2.0 * (count - 1) * np.finfo(float).eps * absum
    r, rem = np.divmod(key, N1 * N1)
    klo, khi = np.divmod(rem, N1)
    off = klo != khi
    keys = np.r_[key, _stored_keys(n, r[off], khi[off], klo[off])]
    bounds = np.r_[np.where(off, 0.5 * bound, bound), 0.5 * bound[off]]
    order = np.argsort(keys)
    return keys[order], bounds[order]


def assert_same_triplets(model, ref, raw, n):
    """The stored triplets of ``model`` equal those of the reference ``ref`` within the
    rounding of the sums (:func:`rounding_bounds` of the ``raw`` triplets); an entry one of
    them stores and the other does not is a sum that cancelled within that rounding."""
    got = (model.rows, model.ia, model.ib, model.vals)
    for name, g, w in zip(("rows", "ia", "ib", "vals"), got, ref):
        assert g.dtype == w.dtype, name
    keys, bounds = rounding_bounds(n, *raw)
    kg, kw = _stored_keys(n, *got[:3]), _stored_keys(n, *ref[:3])
    assert np.all(np.diff(kg) > 0), "the stored triplets are sorted by (row, a, b), unique"
    assert np.isin(kg, keys).all() and np.isin(kw, keys).all()
    vg, vw = np.zeros(keys.size), np.zeros(keys.size)
    vg[np.searchsorted(keys, kg)] = got[3]
    vw[np.searchsorted(keys, kw)] = ref[3]
    assert np.all(np.abs(vg - vw) <= bounds), np.max(np.abs(vg - vw) - bounds)
    exact = bounds == 0  # a single raw term: stored exactly, present in both
    np.testing.assert_array_equal(vg[exact], vw[exact])


# ---------------------------------------------------------------------- random triplets
@st.composite
def raw_triplets(draw):
    """Small random triplets with duplicates, cancelling pairs, zeros and diagonals."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(1, 8))
    m = draw(st.integers(1, 6))
    nt = draw(st.integers(0, 60))
    rows = rng.integers(0, m, nt)
    a = rng.integers(0, n + 1, nt)
    b = np.where(rng.random(nt) < 0.3, a, rng.integers(0, n + 1, nt))  # many diagonals
    vals = rng.choice([-2.0, -1.0, 0.0, 0.5, 1.0, 3.0], nt) * rng.choice([1.0, 1e-9, 1e9], nt)
    vals = np.where(rng.random(nt) < 0.3, rng.normal(size=nt), vals)
    if nt and draw(st.booleans()):  # a cancelling pair: (a, b, v) and (b, a, -v)
        rows, a, b, vals = (np.r_[rows, rows[:1]], np.r_[a, b[:1]], np.r_[b, a[:1]],
                            np.r_[vals, -vals[:1]])
    return n, m, rows, a, b, vals


@SETTINGS
@given(raw_triplets())
def test_from_triplets_equals_previous_numpy_implementation(trip):
    n, m, rows, a, b, vals = trip
    assert_same_triplets(QuadraticModel.from_triplets(n, m, rows, a, b, vals),
                         reference_from_triplets(n, m, rows, a, b, vals),
                         (rows, a, b, vals), n)
    # the same triplets grouped by row take the kernel's pre-sorted path
    order = np.argsort(rows, kind="stable")
    sorted_trip = (rows[order], a[order], b[order], vals[order])
    assert_same_triplets(QuadraticModel.from_triplets(n, m, *sorted_trip),
                         reference_from_triplets(n, m, *sorted_trip), sorted_trip, n)


@pytest.mark.parametrize("run", [2, 3, 7, 8, 9, 17, 128, 129, 130, 300, 1000])
def test_long_duplicate_runs_sum_within_rounding(run):
    """Runs of one pair longer than 8 and 128 terms (where numpy's reduceat switches to
    pairwise blocks), and rows longer than the insertion-sort limit (mergesort path)."""
    rng = np.random.default_rng(run)
    n, m = 5, 3
    rows = np.r_[np.zeros(run, int), rng.integers(0, m, 2 * run)]
    a = np.r_[np.full(run, 2), rng.integers(0, n + 1, 2 * run)]
    b = np.r_[np.full(run, 4), rng.integers(0, n + 1, 2 * run)]
    vals = rng.normal(size=3 * run) * 10.0 ** rng.integers(-6, 7, 3 * run)
    perm = rng.permutation(rows.size)
    trip = (rows[perm], a[perm], b[perm], vals[perm])
    assert_same_triplets(QuadraticModel.from_triplets(n, m, *trip),
                         reference_from_triplets(n, m, *trip), trip, n)


def test_empty_and_cancelling_rows():
    model = QuadraticModel.from_triplets(2, 3, [1, 1], [0, 1], [1, 0], [2.0, -2.0])
    assert model.nnz == 0
    np.testing.assert_array_equal(model.evaluate(np.ones(3)), np.zeros(3))
    assert model.jacobian(np.ones(3)).nnz == 0 and model.jacobian(np.ones(3)).shape == (3, 2)
    assert model.bilinear(np.ones(3)).shape == (3, 3)


# ---------------------------------------------------------------------- evaluation
@SETTINGS
@given(raw_triplets(), st.sampled_from([1.0, 0.0, -2.5]))
def test_evaluate_bilinear_jacobian_against_dense_forms(trip, last):
    n, m, rows, a, b, vals = trip
    model = QuadraticModel.from_triplets(n, m, rows, a, b, vals)
    M = dense_forms(n, m, rows, a, b, vals)
    z = np.r_[np.random.default_rng(len(rows)).normal(size=n), last]
    scale = 1 + np.abs(vals).sum() * max(1.0, np.abs(z).max()) ** 2
    np.testing.assert_allclose(model.evaluate(z), np.einsum("a,iab,b->i", z, M, z),
                               rtol=1e-12, atol=1e-14 * scale)
    Mz = np.einsum("iab,b->ia", M, z)
    np.testing.assert_allclose(model.bilinear(z).toarray(), Mz, rtol=1e-12, atol=1e-14 * scale)
    np.testing.assert_allclose(model.jacobian(z).toarray(), 2 * Mz[:, :n], rtol=1e-12,
                               atol=1e-14 * scale)
    np.testing.assert_array_equal(model.jacobian(z, dense=True), model.jacobian(z).toarray())


@settings(max_examples=20, deadline=None)
@given(raw_triplets())
def test_jacobian_matches_central_differences(trip):
    n, m, rows, a, b, vals = trip
    model = QuadraticModel.from_triplets(n, m, rows, a, b, vals)
    z = np.r_[np.random.default_rng(7).normal(size=n), 1.0]
    J = np.empty((m, n))
    for j in range(n):
        e = np.zeros(n + 1)
        e[j] = 1e-3
        J[:, j] = (model.evaluate(z + e) - model.evaluate(z - e)) / 2e-3
    scale = 1 + np.abs(vals).sum() * max(1.0, np.abs(z).max()) ** 2
    np.testing.assert_allclose(model.jacobian(z).toarray(), J, rtol=1e-7, atol=1e-9 * scale)


def test_unsorted_and_non_symmetric_constructor_input():
    """Triplets given to the constructor directly (not sorted; an upper-only form without
    the twin invariant): h sums every stored entry, B(z) = M z of the stored M."""
    rng = np.random.default_rng(5)
    n, m = 4, 3
    ref = reference_from_triplets(n, m, rng.integers(0, m, 30), rng.integers(0, n + 1, 30),
                                  rng.integers(0, n + 1, 30), rng.normal(size=30))
    perm = rng.permutation(ref[0].size)
    shuffled = QuadraticModel(n=n, m=m, rows=ref[0][perm], ia=ref[1][perm], ib=ref[2][perm],
                              vals=ref[3][perm])
    z = np.r_[rng.normal(size=n), 1.0]
    M = dense_forms(n, m, *ref)
    np.testing.assert_allclose(shuffled.evaluate(z), np.einsum("a,iab,b->i", z, M, z),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(shuffled.jacobian(z).toarray(),
                               2 * np.einsum("iab,b->ia", M, z)[:, :n], rtol=1e-13, atol=1e-13)
    up = ref[1] <= ref[2]
    upper = QuadraticModel(n=n, m=m, rows=ref[0][up], ia=ref[1][up], ib=ref[2][up],
                           vals=ref[3][up])
    U = np.zeros((m, n + 1, n + 1))
    np.add.at(U, (ref[0][up], ref[1][up], ref[2][up]), ref[3][up])
    np.testing.assert_allclose(upper.evaluate(z), np.einsum("a,iab,b->i", z, U, z),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(upper.bilinear(z).toarray(), np.einsum("iab,b->ia", U, z),
                               rtol=1e-13, atol=1e-13)


# ---------------------------------------------------------------------- restricted Jacobian
def _model_with_linear_rows(seed):
    rng = np.random.default_rng(seed)
    n, m = 9, 7
    rows = np.r_[rng.integers(0, m, 60), np.arange(m)]
    a = np.r_[rng.integers(0, n + 1, 60), rng.integers(0, n, m)]
    b = np.r_[rng.integers(0, n + 1, 60), np.full(m, n)]  # linear terms: the column n
    return QuadraticModel.from_triplets(n, m, rows, a, b, rng.normal(size=rows.size)), rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobian_free_equals_scipy_column_selection(seed):
    model, rng = _model_with_linear_rows(seed)
    z = np.r_[rng.normal(size=model.n), 1.0]
    full = model.jacobian(z)
    for free in (np.arange(model.n), np.array([0, 3, 4, 8]), rng.permutation(model.n)[:5],
                 np.array([2, 2, 0, 7, 2]), np.array([], dtype=np.int64),
                 np.array([1, 5], dtype=np.int32)):
        J = model.jacobian(z, free)
        assert J.shape == (model.m, free.size) and J.has_sorted_indices
        np.testing.assert_array_equal(J.toarray(), full[:, free].toarray())
        np.testing.assert_array_equal(model.jacobian(z, free, dense=True),
                                      full.toarray()[:, free])


def test_jacobian_pattern_is_fixed_and_cached():
    """Same pattern for every z (zeros stay stored), one cached restriction per `free`,
    shared by with_target; the returned index arrays are the caller's (eliminate_zeros
    on one result does not touch the next)."""
    model, rng = _model_with_linear_rows(4)
    free = np.array([0, 2, 3, 5, 6, 8])
    z1 = np.r_[rng.normal(size=model.n), 1.0]
    z0 = np.r_[np.zeros(model.n), 1.0]
    J1, J0 = model.jacobian(z1, free), model.jacobian(z0, free)
    np.testing.assert_array_equal(J1.indices, J0.indices)
    np.testing.assert_array_equal(J1.indptr, J0.indptr)
    assert len(model.__dict__["_free_cache"]) == 1
    other = model.with_target(np.ones(model.m))
    assert other.__dict__["_free_cache"] is model.__dict__["_free_cache"]
    assert other.__dict__["_pattern"] is model.__dict__["_pattern"]
    J0.eliminate_zeros()
    J2 = other.jacobian(z1, free)
    np.testing.assert_array_equal(J2.indices, J1.indices)
    np.testing.assert_array_equal(J2.data, J1.data)
    for k in range(12):  # the cache stays small
        model.jacobian(z1, np.arange(k % model.n + 1))
    assert len(model.__dict__["_free_cache"]) <= 8


# ---------------------------------------------------------------------- power-system kinds
def _random_csr(rng, rows, N, density, canonical):
    D = (rng.normal(size=(rows, N)) + 1j * rng.normal(size=(rows, N))) * (
        rng.random((rows, N)) < density)
    k = np.arange(min(rows, N))
    keep = rng.random(k.size) < 0.8  # most rows hold their diagonal, some do not
    D[k[keep], k[keep]] = rng.normal(size=keep.sum()) + 1j * rng.normal(size=keep.sum())
    Y = sp.csr_matrix(D)
    Y.data[rng.random(Y.nnz) < 0.15] = 0.0  # stored zeros: g = 0 and b = 0
    pure = rng.random(Y.nnz) < 0.1
    Y.data[pure] = 1j * rng.normal(size=pure.sum())  # g = 0 only
    if canonical:
        return Y
    # duplicated and unsorted column indices (a non-canonical CSR)
    coo = Y.tocoo()
    extra = rng.random(coo.nnz) < 0.3
    r = np.r_[coo.row, coo.row[extra]]
    c = np.r_[coo.col, coo.col[extra]]
    d = np.r_[coo.data, 0.5 * coo.data[extra]]
    order = np.lexsort((rng.random(r.size), r))
    indptr = np.r_[0, np.cumsum(np.bincount(r, minlength=rows))]
    Z = sp.csr_matrix((d[order], c[order], indptr), shape=(rows, N))
    assert not Z.has_canonical_format
    return Z


@pytest.mark.parametrize("canonical", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_power_triplets_equal_previous_builder(seed, canonical):
    """Every kind on random admittance matrices (missing diagonals, stored zeros, and for
    the general path unsorted duplicated columns): the kernels' stored triplets equal the
    previous builder + previous from_triplets within the rounding of the sums."""
    rng = np.random.default_rng(seed)
    N, L = 12, 15
    Ybus = _random_csr(rng, N, N, 0.25, canonical)
    Yf = _random_csr(rng, L, N, 0.15, canonical)
    Yt = _random_csr(rng, L, N, 0.15, canonical)
    bfrom, bto = rng.integers(0, N, L), rng.integers(0, N, L)
    m = 200
    code = rng.integers(0, 10, m)
    is_bus = code < len(BUS_KINDS)
    pos = np.where(is_bus, rng.integers(0, N, m), rng.integers(0, L, m))
    side = rng.integers(0, 2, m)
    mats = [(Y.indptr, Y.indices, Y.data) for Y in (Ybus, Yf, Yt)]
    got = km.power_triplets(N, code, pos, side, *mats, bfrom, bto, canonical=canonical)
    raw = reference_raw_triplets(N, code, pos, side, Ybus, Yf, Yt, bfrom, bto)
    want = reference_from_triplets(2 * N, m, *raw)
    stored = QuadraticModel(n=2 * N, m=m, rows=got[0], ia=got[1], ib=got[2], vals=got[3])
    assert_same_triplets(stored, want, raw, 2 * N)
    if not canonical:  # the direct path needs canonical matrices: same values within rounding
        Yc = [Y.copy() for Y in (Ybus, Yf, Yt)]
        for Y in Yc:
            Y.sum_duplicates()
        direct = km.power_triplets(N, code, pos, side, *[(Y.indptr, Y.indices, Y.data)
                                                         for Y in Yc], bfrom, bto)
        z = np.r_[rng.normal(size=2 * N), 1.0]
        h = QuadraticModel(n=2 * N, m=m, rows=got[0], ia=got[1], ib=got[2], vals=got[3])
        hd = QuadraticModel(n=2 * N, m=m, rows=direct[0], ia=direct[1], ib=direct[2],
                            vals=direct[3])
        np.testing.assert_allclose(hd.evaluate(z), h.evaluate(z), rtol=1e-12, atol=1e-12)


def _every_kind(net):
    recs = []
    for k in BUS_KINDS:
        recs += [{"kind": k, "bus": int(b), "value": 0.0, "sigma": 1.0} for b in net.bus_ids]
    for k in BRANCH_KINDS:
        recs += [{"kind": k, "branch": int(r), "side": s, "value": 0.0, "sigma": 1.0}
                 for r in np.flatnonzero(net.branch_in_service) for s in ("from", "to")]
    perm = np.random.default_rng(0).permutation(len(recs))  # kinds interleaved
    return po.MeasurementSet.from_records([recs[i] for i in perm])


@functools.lru_cache(maxsize=None)
def _case(name):
    net = po.load_case(name)
    return net, po.solve_power_flow(net).V


def _reference_model(net, ms):
    pos_bus = {int(b): k for k, b in enumerate(net.bus_ids)}
    code = np.array([KINDS.index(k) for k in ms.kind])
    pos = np.array([pos_bus[int(ms.bus[i])] if code[i] < len(BUS_KINDS) else ms.branch[i]
                    for i in range(len(ms))])
    side = (ms.side == "to").astype(int)
    raw = reference_raw_triplets(net.n_bus, code, pos, side, net.Ybus, net.Yf, net.Yt,
                                 net.branch_from, net.branch_to)
    return reference_from_triplets(2 * net.n_bus, len(ms), *raw), raw, 2 * net.n_bus


@pytest.mark.parametrize("name", ["case14", "case118"])
def test_build_model_equals_previous_build_within_rounding(name):
    net, V = _case(name)
    ms = _every_kind(net)
    assert_same_triplets(po.build_model(net, ms), *_reference_model(net, ms))
    scada = po.synthesize(net, V, "scada", pmu=[int(net.bus_ids[3])], sigma=0.01, rng=1)
    assert_same_triplets(po.build_model(net, scada), *_reference_model(net, scada))


def test_build_model_with_unsorted_admittance_rows_takes_the_general_path():
    """Ybus/Yf/Yt with the columns of every row stored in reverse order (not canonical):
    the general per-row path, still the previous build within rounding (same storage order)."""
    net, V = _case("case14")

    def reversed_rows(Y):
        Y = Y.tocsr()
        perm = np.concatenate([np.arange(Y.indptr[r + 1] - 1, Y.indptr[r] - 1, -1)
                               for r in range(Y.shape[0])]).astype(np.int64)
        Z = sp.csr_matrix((Y.data[perm], Y.indices[perm], Y.indptr.copy()), shape=Y.shape)
        assert not Z.has_canonical_format
        return Z

    odd = dataclasses.replace(net, Ybus=reversed_rows(net.Ybus), Yf=reversed_rows(net.Yf),
                              Yt=reversed_rows(net.Yt))
    ms = _every_kind(net)
    assert_same_triplets(po.build_model(odd, ms), *_reference_model(odd, ms))
    z = np.r_[V.real, V.imag, 1.0]
    np.testing.assert_allclose(po.build_model(odd, ms).evaluate(z),
                               po.build_model(net, ms).evaluate(z), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name", ["case30", "case300"])
def test_build_model_h_at_power_flow_equals_complex_formulas(name):
    net, V = _case(name)
    ms = _every_kind(net)
    model = po.build_model(net, ms)
    pos = net.bus_index
    S = V * np.conj(net.Ybus @ V)
    If, It = net.Yf @ V, net.Yt @ V
    Sf, St = V[net.branch_from] * np.conj(If), V[net.branch_to] * np.conj(It)
    bus = {"p_inj": S.real, "q_inj": S.imag, "vm2": np.abs(V) ** 2, "v_re": V.real,
           "v_im": V.imag}
    branch = {"p_flow": (Sf.real, St.real), "q_flow": (Sf.imag, St.imag),
              "im2": (np.abs(If) ** 2, np.abs(It) ** 2), "i_re": (If.real, It.real),
              "i_im": (If.imag, It.imag)}
    ref = np.array([bus[k][pos[int(ms.bus[i])]] if k in bus
                    else branch[k][ms.side[i] == "to"][ms.branch[i]]
                    for i, k in enumerate(ms.kind)])
    h = model.evaluate(np.r_[V.real, V.imag, 1.0])
    im2 = ms.kind == "im2"
    np.testing.assert_allclose(h[~im2], ref[~im2], rtol=0, atol=1e-10)
    # |I|^2 expands into products of size (sum_j |Y_j| |V_j|)^2 = c that cancel: the
    # rounding bound of any triplet form is ~ eps c (see tests/test_build.py)
    absV = np.abs(V)
    c = np.where(ms.side == "from", ((abs(net.Yf) @ absV) ** 2)[ms.branch],
                 ((abs(net.Yt) @ absV) ** 2)[ms.branch])[im2]
    assert np.all(np.abs(h[im2] - ref[im2])
                  <= 1e-10 + 1e-12 * np.abs(ref[im2]) + 8 * np.finfo(float).eps * c)


def test_build_model_errors_name_the_measurement():
    net, V = _case("case14")
    ms = po.synthesize(net, V, "scada", sigma=0.01, rng=1)
    bad = ms.replace(bus=np.where(ms.kind == "vm2", 999, ms.bus))
    with pytest.raises(po.MeasurementError, match=r"measurement \d+ \(vm2\): field `bus` = 999"):
        po.build_model(net, bad)
    out = int(np.flatnonzero(ms.kind == "p_flow")[0])
    br = np.array(ms.branch)
    br[out] = net.n_branch
    with pytest.raises(po.MeasurementError, match=f"measurement {out} .*not a row"):
        po.build_model(net, ms.replace(branch=br))
    Y = net.Ybus.copy()
    Y.data[0] = np.inf
    with pytest.raises(po.ModelError, match="is not finite"):
        po.build_model(dataclasses.replace(net, Ybus=Y), ms)


@pytest.mark.parametrize("sorted_model", [True, False])
def test_subset_keeps_rows_in_the_given_order(sorted_model):
    """subset == the rows of the dense forms, repeats allowed; for an unsorted model built
    by the constructor as well."""
    rng = np.random.default_rng(9)
    n, m = 5, 8
    ref = reference_from_triplets(n, m, rng.integers(0, m, 80), rng.integers(0, n + 1, 80),
                                  rng.integers(0, n + 1, 80), rng.normal(size=80))
    if sorted_model:
        model = QuadraticModel.from_triplets(n, m, *ref)
    else:
        perm = rng.permutation(ref[0].size)
        model = QuadraticModel(n=n, m=m, rows=ref[0][perm], ia=ref[1][perm],
                               ib=ref[2][perm], vals=ref[3][perm])
    pick = np.array([6, 0, 6, 3, 7])
    sub = model.subset(pick)
    M = dense_forms(n, m, *ref)[pick]
    z = np.r_[rng.normal(size=n), 1.0]
    np.testing.assert_allclose(sub.evaluate(z), np.einsum("a,iab,b->i", z, M, z),
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(sub.jacobian(z).toarray(),
                               2 * np.einsum("iab,b->ia", M, z)[:, :n], rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(np.bincount(sub.rows, minlength=pick.size),
                                  np.bincount(model.rows, minlength=m)[pick])


def test_constructor_triplets_are_checked_before_the_kernels():
    """QuadraticModel(...) built directly: an index out of range is a ModelError at the first
    use, not an unchecked read by a compiled kernel."""
    from pmuse_opt.errors import ModelError
    from pmuse_opt.quadratic import QuadraticModel

    bad = QuadraticModel(n=2, m=1, rows=np.array([0]), ia=np.array([7]), ib=np.array([7]),
                         vals=np.array([1.0]))
    with pytest.raises(ModelError, match="out of range"):
        bad.evaluate(np.ones(3))
    with pytest.raises(ModelError, match="out of range"):
        QuadraticModel(n=2, m=1, rows=np.array([3]), ia=np.array([0]), ib=np.array([0]),
                       vals=np.array([1.0])).jacobian(np.ones(3))
