r"""Compiled kernels of the quadratic model ``h_i(z) = z^T M_i z`` (:mod:`pmuse_opt.quadratic`).

The forms are stored as triplets ``(row, a, b, value)`` sorted by ``(row, a, b)``.
Everything here is O(nnz) (plus small per-row sorts): the stored triplets, the fixed
patterns of ``h``, of ``B(z)[row, a] = (M_row z)_a`` and of the Jacobian ``2 B(z)[:, :n]``,
and the values on them.

Index arrays are int64, values float64 (one compiled signature per kernel): the thin
wrappers cast (:func:`as_int64`, :func:`as_float64`; the network arrays given to
:func:`power_triplets` are passed as read-only views, never copied).  The hot loops
index with unsigned integers, which spares numba's negative-index test.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit

__all__ = ["as_int64", "as_float64", "symmetrise_triplets", "power_triplets", "model_pattern",
           "evaluate", "evaluate_weighted", "directional_weighted",
           "residual_jacobian", "linearize", "slot_values", "row_slot_values", "restrict_columns",
           "P_INJ", "Q_INJ", "VM2", "V_RE", "V_IM", "P_FLOW", "Q_FLOW", "IM2", "I_RE", "I_IM"]

_SMALL = 32  # runs of up to this many entries are sorted by insertion, then merged


def as_int64(x):
    """``x`` as a C-contiguous, writable int64 array (copied only if needed)."""
    a = np.ascontiguousarray(x, dtype=np.int64)
    return a if a.flags.writeable else a.copy()


def as_float64(x):
    """``x`` as a C-contiguous, writable float64 array (copied only if needed)."""
    a = np.ascontiguousarray(x, dtype=np.float64)
    return a if a.flags.writeable else a.copy()


def _readonly(x, dtype=np.int64):
    """``x`` as a C-contiguous read-only ``dtype`` array (a view unless a cast is needed)."""
    a = np.ascontiguousarray(x, dtype=dtype)
    if a.flags.writeable:
        a = a.view()
        a.flags.writeable = False
    return a


# ---------------------------------------------------------------------- helpers
@njit(cache=True)
def _sort_segment(keys, idx, s, e, kbuf, ibuf):
    """Stable sort of ``keys[s:e]`` (ascending) carrying ``idx[s:e]``, in place.

    Insertion sort up to ``_SMALL`` entries; above, runs of ``_SMALL`` sorted by insertion
    are merged bottom-up through ``kbuf``/``ibuf`` (at least ``e - s`` long).
    """
    k = e - s
    for lo in range(s, e, _SMALL):  # insertion sort of each run of _SMALL entries
        hi = min(lo + _SMALL, e)
        for i in range(lo + 1, hi):
            key, val = keys[i], idx[i]
            j = i - 1
            while j >= lo and keys[j] > key:
                keys[j + 1] = keys[j]
                idx[j + 1] = idx[j]
                j -= 1
            keys[j + 1] = key
            idx[j + 1] = val
    width = _SMALL
    while width < k:  # merge neighbouring runs (the left one first on ties: stable)
        for lo in range(s, e, 2 * width):
            mid, hi = min(lo + width, e), min(lo + 2 * width, e)
            if mid >= hi or keys[mid - 1] <= keys[mid]:
                continue  # already in order
            i, j, t = lo, mid, 0
            while i < mid and j < hi:
                if keys[j] < keys[i]:
                    kbuf[t], ibuf[t] = keys[j], idx[j]
                    j += 1
                else:
                    kbuf[t], ibuf[t] = keys[i], idx[i]
                    i += 1
                t += 1
            while i < mid:
                kbuf[t], ibuf[t] = keys[i], idx[i]
                i += 1
                t += 1
            for q in range(t):  # the rest of the right run is already in place
                keys[lo + q], idx[lo + q] = kbuf[q], ibuf[q]
        width *= 2


# ---------------------------------------------------------------------- construction
@njit(cache=True)
def _row_order(m, rows):
    """``(start, perm, grouped, widest)``: a stable counting sort of the triplets by row."""
    nt = rows.size
    start = np.zeros(m + 1, dtype=np.int64)
    grouped = True
    for k in range(nt):
        start[rows[k] + 1] += 1
        if k > 0 and rows[k] < rows[k - 1]:
            grouped = False
    widest = 0
    for r in range(m):
        widest = max(widest, start[r + 1])
        start[r + 1] += start[r]
    if grouped:
        return start, np.empty(0, dtype=np.int64), True, widest
    fill = start[:m].copy()
    perm = np.empty(nt, dtype=np.int64)
    for k in range(nt):
        r = rows[k]
        perm[fill[r]] = k
        fill[r] += 1
    return start, perm, False, widest


@njit(cache=True)
def _symmetrise(n, start, perm, grouped, widest, a, b, vals, out_r, out_a, out_b, out_v):
    """:func:`symmetrise_triplets` of the rows ``start[r]:start[r+1]`` (of ``perm``, or in
    place when ``grouped``): a stable sort by ``lo (n+1) + hi`` groups equal pairs in
    input order, the nonzero sums and their twins are sorted by ``a (n+1) + b`` and
    written.  Returns the number of triplets written."""
    N1 = n + 1
    w = max(widest, 1)
    keys, idx = np.empty(w, dtype=np.int64), np.empty(w, dtype=np.int64)
    rv = np.empty(w, dtype=np.float64)  # the row's values, contiguous
    kbuf, ibuf = np.empty(2 * w, dtype=np.int64), np.empty(2 * w, dtype=np.int64)
    skey, spos = np.empty(2 * w, dtype=np.int64), np.empty(2 * w, dtype=np.int64)
    sval = np.empty(2 * w, dtype=np.float64)
    p = 0
    for r in range(start.size - 1):
        s, cnt = start[r], start[r + 1] - start[r]
        for q in range(cnt):
            k = s + q if grouped else perm[s + q]
            x, y = a[k], b[k]
            keys[q] = x * N1 + y if x <= y else y * N1 + x
            idx[q] = q
            rv[q] = vals[k]
        _sort_segment(keys, idx, 0, cnt, kbuf, ibuf)
        c = 0
        i = 0
        while i < cnt:
            key = keys[i]
            j = i + 1
            while j < cnt and keys[j] == key:
                j += 1
            total = rv[idx[i]]
            for t in range(i + 1, j):  # in input order (the stable sort keeps it)
                total += rv[idx[t]]
            if total != 0.0:
                lo, hi = key // N1, key % N1
                if lo == hi:
                    skey[c] = key
                    sval[c] = total
                    c += 1
                else:
                    half = 0.5 * total
                    skey[c] = key
                    sval[c] = half
                    skey[c + 1] = hi * N1 + lo
                    sval[c + 1] = half
                    c += 2
            i = j
        for q in range(c):
            spos[q] = q
        _sort_segment(skey, spos, 0, c, kbuf, ibuf)
        for q in range(c):
            key = skey[q]
            out_r[p] = r
            out_a[p] = key // N1
            out_b[p] = key % N1
            out_v[p] = sval[spos[q]]
            p += 1
    return p


def symmetrise_triplets(n, m, rows, a, b, vals):
    """Stored triplets ``(rows, ia, ib, vals)`` of the symmetrised, summed raw triplets.

    ``h_row += value z_a z_b`` for each raw triplet; the result holds, for every row and
    unordered pair ``lo <= hi`` with nonzero sum ``s``, ``M[lo, hi] = M[hi, lo] = s / 2``
    (``M[lo, lo] = s``), sorted by ``(row, a, b)``.  The run ``v_0, ..., v_{k-1}`` of one
    pair is summed in input order, so a value is within ``(k - 1) eps sum_j |v_j|`` of the
    exact sum.  The indices must lie in range (``0 <= rows < m``, ``0 <= a, b <= n``: not
    checked here).
    """
    n, m = int(n), int(m)
    rows, a, b, vals = as_int64(rows), as_int64(a), as_int64(b), as_float64(vals)
    start, perm, grouped, widest = _row_order(m, rows)
    out = _outputs(2 * rows.size)  # one pass into arrays of a bound, shrunk afterwards
    size = _symmetrise(n, start, perm, grouped, widest, a, b, vals, *out)
    return _shrunk(out, size)


def _outputs(bound):
    """Four output arrays (rows, a, b: int64; values: float64) of ``bound`` entries."""
    return (np.empty(bound, dtype=np.int64), np.empty(bound, dtype=np.int64),
            np.empty(bound, dtype=np.int64), np.empty(bound, dtype=np.float64))


def _shrunk(out, size):
    """The outputs cut to ``size`` entries in place (``ndarray.resize``: a realloc that
    keeps the data; the unwritten tail was never paged in and nothing is copied)."""
    for x in out:
        x.resize(size, refcheck=False)
    return out


# ---------------------------------------------------------------------- power-system forms
#: kind codes of :func:`power_triplets` (the order of ``pmuse_opt.measurements.KINDS``)
P_INJ, Q_INJ, VM2, V_RE, V_IM, P_FLOW, Q_FLOW, IM2, I_RE, I_IM = range(10)


@njit(cache=True)
def _put_u(out_r, out_a, out_b, out_v, p, r, a, b, v):
    """Write the triplet ``(r, a, b, v)`` at the unsigned cursor ``p``; the next position."""
    out_r[p] = r
    out_a[p] = a
    out_b[p] = b
    out_v[p] = v
    return p + np.uint64(1)


@njit(cache=True)
def _power_direct(N, widest, code, pos, side, y_ptr, y_col, y_val, f_ptr, f_col, f_val,
                  t_ptr, t_col, t_val, bfrom, bto, out_r, out_a, out_b, out_v):
    """Stored triplets of every row written directly in ``(a, b)`` order (canonical CSR;
    see :func:`power_triplets`); ``widest`` is the longest ``l`` (:func:`_direct_bound`)."""
    m = code.size
    hom = 2 * N
    li = np.empty(widest, dtype=np.int64)
    c1 = np.empty(widest, dtype=np.float64)
    c2 = np.empty(widest, dtype=np.float64)
    p = np.uint64(0)  # the output cursor, unsigned (no negative-index test in _put_u)
    for i in range(m):
        c = code[i]
        if c == VM2 or c == V_RE or c == V_IM:
            k = pos[i]
            if k < 0 or k >= N:
                return -1
            if c == VM2:  # x_k^2 + y_k^2
                p = _put_u(out_r, out_a, out_b, out_v, p, i, k, k, 1.0)
                p = _put_u(out_r, out_a, out_b, out_v, p, i, N + k, N + k, 1.0)
            else:  # x_k (or y_k) times the homogenising 1
                a = k if c == V_RE else N + k
                p = _put_u(out_r, out_a, out_b, out_v, p, i, a, hom, 0.5)
                p = _put_u(out_r, out_a, out_b, out_v, p, i, hom, a, 0.5)
            continue
        if c == P_INJ or c == Q_INJ:
            ptr, col, val = y_ptr, y_col, y_val
            k = pos[i]
        elif side[i] == 0:
            ptr, col, val = f_ptr, f_col, f_val
            k = bfrom[pos[i]]
        else:
            ptr, col, val = t_ptr, t_col, t_val
            k = bto[pos[i]]
        if k < 0 or k >= N:
            return -1
        s, e = ptr[pos[i]], ptr[pos[i] + 1]
        L = e - s
        nl = 2 * L
        # l = (x_j..., y_j...) and the coefficients of I_re = g x - b y, I_im = b x + g y
        for t in range(L):
            j = col[s + t]
            g, b = val[s + t].real, val[s + t].imag
            li[t], li[L + t] = j, N + j
            c1[t], c1[L + t] = g, -b
            c2[t], c2[L + t] = b, g
        for t in range(nl):
            if not (np.isfinite(c1[t]) and np.isfinite(c2[t])):
                return -2
        if c == I_RE or c == I_IM:  # a linear form l^T z times the homogenising 1
            cc = c1 if c == I_RE else c2
            for t in range(nl):
                if cc[t] != 0.0:
                    p = _put_u(out_r, out_a, out_b, out_v, p, i, li[t], hom, 0.5 * cc[t])
            for t in range(nl):
                if cc[t] != 0.0:
                    p = _put_u(out_r, out_a, out_b, out_v, p, i, hom, li[t], 0.5 * cc[t])
        elif c == IM2:
            # |I|^2 = (c1^T z)^2 + (c2^T z)^2: the pair {u, t} sums the products
            # re(u,t), re(t,u), im(u,t), im(t,u) in that order
            for u in range(nl):
                for t in range(nl):
                    pr = c1[u] * c1[t]
                    pm = c2[u] * c2[t]
                    if not (np.isfinite(pr) and np.isfinite(pm)):
                        return -2
                    if u == t:
                        total = pr + (-0.0 + pm)
                        v = total
                    else:
                        total = pr + (((-0.0 + pr) + pm) + pm)
                        v = 0.5 * total
                    if total != 0.0:
                        p = _put_u(out_r, out_a, out_b, out_v, p, i, li[u], li[t], v)
        else:
            # P = x_k (c1^T z) + y_k (c2^T z);  Q = y_k (c1^T z) + x_k (-c2^T z):
            # first s1 (c1^T z), then s2 (d^T z); only the pair {s1, s2} occurs twice
            reactive = c == Q_INJ or c == Q_FLOW
            s1 = N + k if reactive else k
            s2 = k if reactive else N + k
            if reactive:
                for t in range(nl):
                    c2[t] = -c2[t]
            p1 = -1
            p2 = -1
            for t in range(nl):
                if li[t] == s1:
                    p1 = t
                if li[t] == s2:
                    p2 = t
            merged = 0.0
            if p1 >= 0 and p2 >= 0:
                merged = c1[p2] + (-0.0 + c2[p1])
            lo_s, hi_s = min(s1, s2), max(s1, s2)
            t = 0
            done_lo = False
            done_hi = False
            while t < nl or not done_lo or not done_hi:
                # next variable a in ascending order over l and {s1, s2}
                if not done_lo and (t >= nl or lo_s <= li[t]):
                    a, done_lo = lo_s, True
                elif not done_hi and (t >= nl or hi_s <= li[t]):
                    a, done_hi = hi_s, True
                else:
                    a = li[t]
                if t < nl and li[t] == a:
                    t += 1
                if a == s1 or a == s2:
                    cc = c1 if a == s1 else c2
                    for u in range(nl):
                        bvar = li[u]
                        if bvar == a:
                            total = cc[u]
                            v = total
                        elif bvar == s1 or bvar == s2:
                            total = merged
                            v = 0.5 * total
                        else:
                            total = cc[u]
                            v = 0.5 * total
                        if total != 0.0:
                            p = _put_u(out_r, out_a, out_b, out_v, p, i, a, bvar, v)
                else:  # a = l_u outside {s1, s2}: the twins (a, s1), (a, s2), ascending
                    u = t - 1
                    lo_c, hi_c = (c1[u], c2[u]) if s1 < s2 else (c2[u], c1[u])
                    if lo_c != 0.0:
                        p = _put_u(out_r, out_a, out_b, out_v, p, i, a, lo_s, 0.5 * lo_c)
                    if hi_c != 0.0:
                        p = _put_u(out_r, out_a, out_b, out_v, p, i, a, hi_s, 0.5 * hi_c)
    return np.int64(p)


@njit(cache=True)
def _direct_bound(code, pos, side, y_ptr, f_ptr, t_ptr):
    """``(bound, widest)``: an upper bound of the entries :func:`_power_direct` writes (per
    row: 2 for the bus kinds, ``2 nl`` for ``I_re``/``I_im``, ``nl^2`` for ``|I|^2``,
    ``4 nl + 2`` for P and Q, with ``nl`` twice the length of the admittance row) and the
    largest ``nl`` (at least 1)."""
    total = 0
    widest = 1
    for i in range(code.size):
        c = code[i]
        if c == VM2 or c == V_RE or c == V_IM:
            total += 2
            continue
        if c == P_INJ or c == Q_INJ:
            ptr = y_ptr
        elif side[i] == 0:
            ptr = f_ptr
        else:
            ptr = t_ptr
        nl = 2 * (ptr[pos[i] + 1] - ptr[pos[i]])
        widest = max(widest, nl)
        if c == IM2:
            total += nl * nl
        elif c == I_RE or c == I_IM:
            total += 2 * nl
        else:
            total += 4 * nl + 2
    return total, widest


def power_triplets(N, code, pos, side, ybus, yf, yt, bfrom, bto, *, canonical=True):
    """Stored triplets of the power-system measurement forms, row ``i`` = measurement ``i``.

    ``code[i]`` is the kind (:data:`P_INJ` ... :data:`I_IM`), ``pos[i]`` the bus position
    (bus kinds) or the branch row (branch kinds), ``side[i]`` 0 (from) or 1 (to).
    ``ybus``, ``yf``, ``yt`` are ``(indptr, indices, data)`` of the complex CSR matrices,
    ``bfrom``/``bto`` the bus positions of the branch ends.

    Every kind is a sum of outer products over ``l = (x_j..., y_j...)`` (the columns ``j``
    of the admittance row, ascending) whose only repeated pairs are known (``{x_k, y_k}``
    in P and Q, ``{u, t}`` and ``{t, u}`` in ``|I|^2``, summed in input order), so the
    entries are written in order without a sort; the result equals
    :func:`symmetrise_triplets` of the raw products within the rounding of the sums of
    repeated pairs.  That needs canonical CSR matrices (sorted columns, no duplicates);
    with ``canonical=False`` copies are brought to that form first (scipy's
    ``sum_duplicates``: within the rounding of those sums).  Returns ``None`` if an index
    is out of range or a product is not finite (the caller reports it).
    """
    if not canonical:
        ybus, yf, yt = (_canonical_csr(Y, N) for Y in (ybus, yf, yt))
    mats = [(_readonly(p), _readonly(c), _readonly(v, np.complex128)) for p, c, v in (ybus, yf, yt)]
    code, pos, side, bfrom, bto = (_readonly(x) for x in (code, pos, side, bfrom, bto))
    bound, widest = _direct_bound(code, pos, side, mats[0][0], mats[1][0], mats[2][0])
    out = _outputs(int(bound))
    size = _power_direct(int(N), widest, code, pos, side, *mats[0], *mats[1], *mats[2],
                         bfrom, bto, *out)
    return None if size < 0 else _shrunk(out, size)


def _canonical_csr(Y, N):
    """``(indptr, indices, data)`` of a copy of the complex CSR matrix ``Y`` (``N``
    columns) with sorted columns and duplicates summed."""
    M = sp.csr_matrix((np.array(Y[2], dtype=np.complex128), np.array(Y[1]), np.array(Y[0])),
                      shape=(len(Y[0]) - 1, int(N)))
    M.sum_duplicates()
    return M.indptr, M.indices, M.data


# ---------------------------------------------------------------------- patterns
@njit(cache=True)
def _pattern(n, m, rows, a, b, vals):
    # one pass; the outputs are allocated for the worst case (every entry upper, every
    # entry its own slot) and returned as views of the used part (the tail is never paged in)
    nt = rows.size
    up_ptr = np.zeros(m + 1, dtype=np.int64)
    ua = np.empty(nt, dtype=np.int64)
    ub = np.empty(nt, dtype=np.int64)
    uc = np.empty(nt, dtype=np.float64)
    slot_ptr = np.empty(nt + 1, dtype=np.int64)
    j_slots = np.empty(nt, dtype=np.int64)
    j_cols = np.empty(nt, dtype=np.int64)
    j_indptr = np.zeros(m + 1, dtype=np.int64)
    one = np.uint64(1)
    ns = np.uint64(0)
    q = np.uint64(0)
    u = np.uint64(0)
    prow = -1
    pa = -1
    for k in range(np.uint64(nt)):
        ak, bk, rk = a[k], b[k], rows[k]
        if ak <= bk:
            ua[u] = ak
            ub[u] = bk
            uc[u] = vals[k] if ak == bk else vals[k] + vals[k]
            up_ptr[np.uint64(rk) + one] += 1
            u += one
        if rk != prow or ak != pa:
            slot_ptr[ns] = k
            if ak < n:
                j_slots[q] = ns
                j_cols[q] = ak
                j_indptr[np.uint64(rk) + one] += 1
                q += one
            ns += one
        prow, pa = rk, ak
    slot_ptr[ns] = nt
    for r in range(m):
        up_ptr[r + 1] += up_ptr[r]
        j_indptr[r + 1] += j_indptr[r]
    return (up_ptr, ua[:u], ub[:u], uc[:u], slot_ptr[:ns + one],
            j_slots[:q] if q < ns else j_slots[:0], j_cols[:q], j_indptr)


def model_pattern(n, m, rows, a, b, vals):
    """Fixed patterns of ``h`` and of the Jacobian, triplets sorted by ``(row, a, b)``.

    Returns ``(up_ptr, ua, ub, uc, slot_ptr, j_slots, j_cols, j_indptr)``: the upper
    entries (``a <= b``, in order) of row ``r`` are ``up_ptr[r]:up_ptr[r+1]`` of
    ``(ua, ub, uc)`` with ``uc = M_aa`` on the diagonal and ``M_ab + M_ba`` (the entry and
    its twin) above it; slot ``s`` (a run of equal ``(row, a)``: one entry ``B[row, a]``
    of ``B(z) = [M_row z]_a``) holds the triplets ``slot_ptr[s]:slot_ptr[s+1]``; the
    Jacobian keeps the slots with ``a < n``, listed in ``j_slots`` (empty when that is
    every slot), with columns ``j_cols`` and CSR row pointer ``j_indptr``.
    """
    return _pattern(int(n), int(m), as_int64(rows), as_int64(a), as_int64(b), as_float64(vals))


@njit(cache=True)
def _restrict_increasing(j_indptr, j_slots, j_cols, free, n):
    """:func:`restrict_columns` for strictly increasing ``free``: one pass, rows stay sorted."""
    m = j_indptr.size - 1
    every = j_slots.size == 0
    cmap = -np.ones(n, dtype=np.int64)
    for p in range(free.size):
        cmap[free[p]] = p
    nj = j_cols.size
    indptr = np.zeros(m + 1, dtype=np.int64)
    indices = np.empty(nj, dtype=np.int64)
    slots = np.empty(nj, dtype=np.int64)
    one = np.uint64(1)
    e = np.uint64(0)
    for r in range(np.uint64(m)):
        for q in range(np.uint64(j_indptr[r]), np.uint64(j_indptr[r + one])):
            c = cmap[np.uint64(j_cols[q])]
            if c >= 0:
                indices[e] = c
                slots[e] = np.int64(q) if every else j_slots[q]
                e += one
        indptr[r + one] = e
    return indptr, indices[:e].copy(), slots[:e].copy()


def restrict_columns(j_indptr, j_slots, j_cols, free, n):
    """Pattern of ``J[:, free]`` (any order, repeats allowed), rows sorted by new column.

    ``(j_indptr, j_slots, j_cols)`` as from :func:`model_pattern`.  Returns
    ``(indptr, indices, slots)``: entry ``e`` of the restricted CSR matrix has column
    ``indices[e]`` (a position in ``free``) and the value of slot ``slots[e]``.
    """
    free = as_int64(free)
    args = (as_int64(j_indptr), as_int64(j_slots), as_int64(j_cols))
    if free.size < 2 or bool(np.all(free[1:] > free[:-1])):
        return _restrict_increasing(*args, free, int(n))
    # the pattern on the distinct columns, then each entry once per position of its
    # column in `free` (a row holds a column at most once: no ties in the final sort)
    cols, where = np.unique(free, return_inverse=True)
    indptr, k, slots = _restrict_increasing(*args, cols, int(n))
    at = np.argsort(where, kind="stable")  # the positions in `free` of cols[0], cols[1], ...
    start = np.searchsorted(where[at], np.arange(cols.size + 1))
    count = start[k + 1] - start[k]
    entry = np.repeat(np.arange(k.size), count)
    new = at[np.repeat(start[k] - np.cumsum(count) + count, count) + np.arange(entry.size)]
    row = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))[entry]
    order = np.lexsort((new, row))
    return (np.searchsorted(row[order], np.arange(indptr.size)), new[order],
            slots[entry[order]])


# ---------------------------------------------------------------------- values
@njit(cache=True)
def _evaluate_weighted(ptr, a, b, c, z, w, wb, mode):
    """``h`` (mode 0), ``w h`` (1) or ``wb - w h`` (2), per row in one pass."""
    one = np.uint64(1)
    m = ptr.size - 1
    h = np.empty(m, dtype=np.float64)
    k = np.uint64(ptr[0]) if m > 0 else np.uint64(0)
    for r in range(m):
        end = np.uint64(ptr[r + 1])
        acc = 0.0
        while k < end:
            acc += c[k] * (z[np.uint64(a[k])] * z[np.uint64(b[k])])
            k += one
        h[r] = acc if mode == 0 else (w[r] * acc if mode == 1 else wb[r] - w[r] * acc)
    return h


def evaluate_weighted(ptr, a, b, c, z, w, wb=None):
    """``w_r h_r`` (``wb=None``) or ``wb_r - w_r h_r`` (``h`` of :func:`evaluate`)."""
    use = wb is not None
    return _evaluate_weighted(ptr, a, b, c, as_float64(z), as_float64(w),
                              as_float64(wb) if use else np.empty(0), 2 if use else 1)


def evaluate(ptr, a, b, c, z):
    """``h_r = sum_{k = ptr[r]}^{ptr[r+1]-1} c_k z_{a_k} z_{b_k}`` (summed in order)."""
    return _evaluate_weighted(ptr, a, b, c, as_float64(z), np.empty(0), np.empty(0), 0)


@njit(cache=True)
def _directional_weighted(ptr, a, b, c, z, y, w):
    """``(w dh(z)[y], w h(y))`` per row in one pass."""
    one = np.uint64(1)
    m = ptr.size - 1
    e1 = np.empty(m, dtype=np.float64)
    e2 = np.empty(m, dtype=np.float64)
    k = np.uint64(ptr[0]) if m > 0 else np.uint64(0)
    for r in range(m):
        end = np.uint64(ptr[r + 1])
        acc1 = 0.0
        acc2 = 0.0
        while k < end:
            ak, bk = np.uint64(a[k]), np.uint64(b[k])
            ya, yb = y[ak], y[bk]
            acc1 += c[k] * (z[ak] * yb + ya * z[bk])
            acc2 += c[k] * (ya * yb)
            k += one
        e1[r] = w[r] * acc1
        e2[r] = w[r] * acc2
    return e1, e2


def directional_weighted(ptr, a, b, c, z, y, w):
    """``e1_r = w_r sum_k c_k (z_{a_k} y_{b_k} + y_{a_k} z_{b_k})`` and
    ``e2_r = w_r sum_k c_k y_{a_k} y_{b_k}`` over the entries of :func:`evaluate`, in one
    pass: the weighted directional derivative ``W J(z) y = 2 W z^T M_r y`` and the
    weighted curvature ``W h(y)``, so that ``w (b - h(z + t y)) = w b - w h(z) - t e1 -
    t^2 e2`` exactly (in exact arithmetic)."""
    return _directional_weighted(ptr, a, b, c, as_float64(z), as_float64(y), as_float64(w))


@njit(cache=True, inline="always")
def _slot_sum(slot_ptr, s, b, vals, z):
    """``sum_{k in slot s} vals_k z_{b_k}`` (``s`` unsigned)."""
    one = np.uint64(1)
    k, end = np.uint64(slot_ptr[s]), np.uint64(slot_ptr[s + one])
    acc = 0.0
    while k < end:
        acc += vals[k] * z[np.uint64(b[k])]
        k += one
    return acc


@njit(cache=True)
def _slot_values(slot_ptr, slots, b, vals, z, scale):
    out = np.empty(slots.size, dtype=np.float64)
    for j in range(slots.size):
        out[j] = scale * _slot_sum(slot_ptr, np.uint64(slots[j]), b, vals, z)
    return out


@njit(cache=True)
def _row_slot_values(slot_ptr, slots, every, indptr, b, vals, z, scale, rowscale):
    m = indptr.size - 1
    out = np.empty(indptr[m], dtype=np.float64)
    for r in range(m):
        f = scale * rowscale[r]
        for j in range(np.uint64(indptr[r]), np.uint64(indptr[r + 1])):
            s = j if every else np.uint64(slots[j])
            out[j] = f * _slot_sum(slot_ptr, s, b, vals, z)
    return out


@njit(cache=True, inline="always")
def linearize(srow_ptr, slot_col, slot_ptr, b, vals, jcol, z, w, wb, eps, out):
    """:func:`residual_jacobian` into ``eps`` and ``out``, allocating nothing (the
    compiled frame loop calls it at every iterate)."""
    j = np.uint64(0)
    one = np.uint64(1)
    for r in range(srow_ptr.size - 1):
        f = 2.0 * w[r]
        h = 0.0
        for s in range(np.uint64(srow_ptr[r]), np.uint64(srow_ptr[r + 1])):
            acc = _slot_sum(slot_ptr, s, b, vals, z)
            a = np.uint64(slot_col[s])
            h += z[a] * acc
            if jcol[a]:
                out[j] = f * acc
                j += one
        eps[r] = wb[r] - w[r] * h


def residual_jacobian(srow_ptr, slot_ptr, slot_col, b, vals, z, jcol, w, wb, nj):
    """The weighted residual and the weighted Jacobian's values in one pass over the
    slots: with ``B_ra = (M_r z)_a`` (the slot sums),

    ``eps_r = wb_r - w_r h_r``, ``h_r = z^T M_r z = sum_a z_a B_ra`` (Euler's identity
    for a quadratic form, over every slot of the row, ``srow_ptr[r]:srow_ptr[r+1]``),
    and ``out = 2 w_r B_ra`` for the slots whose column ``a = slot_col[s]`` has
    ``jcol[a]`` (in slot order: the CSR data of the restricted Jacobian for an
    increasing set of columns, ``nj`` entries, each the value :func:`row_slot_values`
    gives bit for bit)."""
    eps, out = np.empty(srow_ptr.size - 1), np.empty(int(nj))
    linearize(srow_ptr, slot_col, slot_ptr, b, vals, jcol, as_float64(z), as_float64(w),
              as_float64(wb), eps, out)
    return eps, out


def row_slot_values(slot_ptr, slots, indptr, b, vals, z, scale, rowscale):
    """``out_j = scale * rowscale_r * sum_{k in slot slots_j} vals_k z_{b_k}`` for the
    entries ``j`` of row ``r`` of the CSR row pointer ``indptr`` (``slots=None``: entry
    ``j`` is slot ``j``): a row-scaled Jacobian ``W J`` in one pass."""
    every = slots is None
    return _row_slot_values(slot_ptr, np.zeros(0, dtype=np.int64) if every else slots, every,
                            as_int64(indptr), b, vals, as_float64(z), float(scale),
                            as_float64(rowscale))


def slot_values(slot_ptr, slots, b, vals, z, scale=1.0):
    """``out_j = scale * sum_{k in slot slots_j} vals_k z_{b_k}`` (``slots=None``: all)."""
    if slots is None:
        slots = np.arange(slot_ptr.size - 1, dtype=np.int64)
    return _slot_values(slot_ptr, slots, b, vals, as_float64(z), float(scale))
