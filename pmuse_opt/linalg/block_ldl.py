r"""The gain matrix of a network in 2x2 blocks, and its block ``L D L^T`` factorization.

A bus's two unknowns, ``Re V`` and ``Im V``, appear in the same measurements: the gain
``G = A^T diag(d) A`` is made of dense 2x2 blocks, one per pair of buses that share a
measurement (``QuadraticModel.pairs``; an unknown without a partner, such as the slack's
``Re V``, gets a decoupled *phantom* partner with a unit diagonal).  :class:`BlockPlan`:

* **the product** -- per row of ``A``, the 2x2 entry of ``G`` each pair of its blocks adds
  to, ``G_{IK} += d_r a_{rI} a_{rK}^T`` (``a_{rI}``: the two entries of row ``r`` in block
  ``I``; rows with the same blocks share one list of slots);
* **the ordering** -- approximate minimum degree on the block graph (:func:`_amd`, then a
  postorder; docs/factorization.md, "The ordering");
* **the factorization** ``P G P^T = L D L^T`` (``L`` unit block-lower-triangular, ``D``
  block diagonal): QDLDL's up-looking algorithm (Stellato, Goulart et al., Apache-2.0;
  Davis, *Direct Methods for Sparse Linear Systems*, SIAM 2006, ch. 4) on blocks.  For
  block row ``K`` the triangular solve ``L_{<K} D_{<K} y = G_{<K,K}`` runs along the block
  elimination tree, then ``L_{K,c} = y_c^T D_c^{-1}``, ``D_K = G_{KK} - \sum_c L_{K,c}
  y_c``.  Each ``D_K`` is eliminated without pivoting, so its two scalar pivots are those
  of the scalar ``L D L^T`` in the expanded ordering: their signs are the inertia
  (Sylvester's law).  The symbolic work is done once per pattern.

Index arrays are int64, values float64; the compiled loops cast indices to unsigned
integers (numba then skips its negative-index test).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .sparse import csr_transpose_pattern

__all__ = ["BlockPlan", "block_numeric", "block_solve_checked", "suitesparse_amd"]


@njit(cache=True)
def _row_patterns(indptr, indices, blk, bpos, nb):
    """The rows' block lists, shared by rows with the same list (a network's flow rows come
    in fours, its injection rows in pairs): ``pid`` (each row's list), the distinct lists
    ``(u_ptr, u_blk)`` (blocks in order of first appearance) and, per entry of ``A``, its
    place ``2 * (local block) + (position in the block)``.  One pass over ``A``, equal lists
    found by hashing (FNV-1a) into an open-addressing table."""
    one = np.uint64(1)
    m = indptr.size - 1
    nnz = indptr[m]
    widest = np.max(indptr[1:] - indptr[:-1]) if m > 0 else 0
    size = 1
    while size < 2 * m + 2:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.full(size, np.uint64(m + 1), dtype=np.uint64)  # m+1: empty
    stamp = np.full(nb, np.uint64(m + 1), dtype=np.uint64)
    where = np.empty(nb, dtype=np.uint64)
    buf = np.empty(widest, dtype=np.uint64)
    jloc = np.empty(nnz, dtype=np.int64)
    pid = np.empty(m, dtype=np.int64)
    u_ptr = np.zeros(m + 1, dtype=np.int64)
    u_blk = np.empty(nnz, dtype=np.int64)
    prime = np.uint64(1099511628211)
    empty = np.uint64(m + 1)
    npat = np.uint64(0)
    two = np.uint64(2)
    for ri in range(m):
        r = np.uint64(ri)
        c = np.uint64(0)
        h = np.uint64(14695981039346656037)
        for q in range(np.uint64(indptr[r]), np.uint64(indptr[r + one])):
            j = np.uint64(indices[q])
            B = np.uint64(blk[j])
            if stamp[B] != r:
                stamp[B] = r
                where[B] = c
                buf[c] = B
                c += one
                h = (h ^ B) * prime
            jloc[q] = two * where[B] + np.uint64(bpos[j])
        slot = (h ^ c) & mask
        while True:
            p = table[slot]
            if p == empty:
                table[slot] = npat
                u0 = np.uint64(u_ptr[npat])
                for t in range(c):
                    u_blk[u0 + t] = buf[t]
                u_ptr[npat + one] = u0 + c
                pid[r] = npat
                npat += one
                break
            u0 = np.uint64(u_ptr[p])
            same = np.uint64(u_ptr[p + one]) - u0 == c
            if same:
                for t in range(c):
                    if np.uint64(u_blk[u0 + t]) != buf[t]:
                        same = False
                        break
            if same:
                pid[r] = p
                break
            slot = (slot + one) & mask
    return pid, u_ptr[:npat + one].copy(), u_blk[:u_ptr[npat]].copy(), jloc


@njit(cache=True)
def _quotient(rb_ptr, rb_blk, tb_ptr, tb_row, nb):
    """Upper CSC pattern (natural numbering, diagonal included, unsorted) of the block
    graph: blocks ``B <= C`` that share a row."""
    one = np.uint64(1)
    bound = nb + np.sum(rb_ptr[tb_row + 1] - rb_ptr[tb_row])
    stamp = np.full(nb, np.uint64(nb), dtype=np.uint64)
    qptr = np.zeros(nb + 1, dtype=np.int64)
    qidx = np.empty(bound, dtype=np.int64)
    q = np.uint64(0)
    for C in range(np.uint64(nb)):
        stamp[C] = C
        qidx[q] = C
        q += one
        for k in range(np.uint64(tb_ptr[C]), np.uint64(tb_ptr[C + one])):
            r = np.uint64(tb_row[k])
            for t in range(np.uint64(rb_ptr[r]), np.uint64(rb_ptr[r + one])):
                B = np.uint64(rb_blk[t])
                if B < C and stamp[B] != C:
                    stamp[B] = C
                    qidx[q] = B
                    q += one
        qptr[C + one] = q
    return qptr, qidx[:q].copy()


def suitesparse_amd(ptr, adj) -> np.ndarray:
    """SuiteSparse's AMD of a graph (full adjacency lists, no diagonal) through ``qdldl``:
    the permutation of ``qdldl.Solver`` on a diagonally dominant matrix of the graph's
    pattern (which it also factorizes).  The reference :func:`_amd` is tested against."""
    import qdldl
    import scipy.sparse as sp

    n = len(ptr) - 1
    S = sp.csc_matrix((-np.ones(len(adj)), adj, ptr), shape=(n, n))   # symmetric
    Q = (sp.triu(S, k=1) + sp.diags(np.diff(ptr) + 1.0)).tocsc()
    Q.sort_indices()
    return np.asarray(qdldl.Solver(Q, upper=True).factors()[2], dtype=np.int64)


@njit(cache=True)
def _symmetric_adjacency(qptr, qidx, nb):
    """Full adjacency lists (no diagonal) of the graph given by an upper pattern."""
    cnt = np.zeros(nb + 1, dtype=np.int64)
    for K in range(nb):
        for q in range(qptr[K], qptr[K + 1]):
            B = qidx[q]
            if B != K:
                cnt[K + 1] += 1
                cnt[B + 1] += 1
    ptr = np.cumsum(cnt)
    fill = ptr[:-1].copy()
    adj = np.empty(ptr[nb], dtype=np.int64)
    for K in range(nb):
        for q in range(qptr[K], qptr[K + 1]):
            B = qidx[q]
            if B != K:
                adj[fill[K]] = B
                fill[K] += 1
                adj[fill[B]] = K
                fill[B] += 1
    return ptr, adj


@njit(cache=True)
def _amd(qptr, qadj, n, pool=-1):
    r"""Approximate minimum degree ordering of a graph (full adjacency lists, no diagonal).

    The quotient-graph algorithm of Amestoy, Davis and Duff (SIAM J. Matrix Anal. Appl.
    17, 1996): eliminating the pivot ``p`` turns it into an *element* whose list ``L_p``
    is the union of its variables and of the lists of its elements (which it absorbs);
    each variable ``i`` of ``L_p`` then has the approximate external degree

    .. math:: d_i = \min\bigl(n_{left} - |i|,\; d_i^{old} + |L_p \setminus i|,\;
              |A_i \setminus L_p| + |L_p \setminus i|
              + \sum_{e \in E_i \setminus p} |L_e \setminus L_p|\bigr)

    (sizes weighted by the supervariables' sizes ``|i|``); elements inside ``L_p`` are
    absorbed (aggressive absorption), variables of ``L_p`` with identical lists are merged
    into supervariables (hashes, then an exact comparison).  No dense-row handling (a
    network's block graph has none).  Returns the elimination order.  ``pool >= 0`` sets
    the size of the list pool (tests use a small one to exercise its compaction).
    """
    # one pool of lists, compacted when full: a variable i holds its elements E_i (the
    # first nel[i] entries) then its variables A_i in pool[start[i]:start[i] + ln[i]];
    # an element e its L_e (appended)
    one = np.uint64(1)
    zero = np.uint64(0)
    nnz = qptr[n]
    cap = np.uint64(2 * nnz + 8 * n + 64) if pool < 0 else np.uint64(max(pool, nnz))
    pool = np.empty(cap, dtype=np.uint64)
    pool[:nnz] = qadj[:nnz].astype(np.uint64)
    start = qptr[:n].astype(np.uint64)
    deg = qptr[1:n + 1] - qptr[:n]
    ln = deg.astype(np.uint64)
    nel = np.zeros(n, dtype=np.uint64)
    top = np.uint64(nnz)
    nv = np.ones(n, dtype=np.int64)
    status = np.zeros(n, dtype=np.int64)
    elen = np.zeros(n, dtype=np.int64)
    head = -np.ones(n + 1, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    prv = -np.ones(n, dtype=np.int64)
    for i in range(n):
        d = deg[i]
        nxt[i] = head[d]
        if head[d] >= 0:
            prv[head[d]] = i
        head[d] = i
    w = np.zeros(n, dtype=np.int64)
    wflg = np.zeros(n, dtype=np.int64)
    mark = np.zeros(n, dtype=np.int64)
    tag = 1
    merged_into = -np.ones(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    nord = 0
    Lp = np.empty(n, dtype=np.uint64)
    hsh = np.zeros(n, dtype=np.uint64)
    mind = 0
    nleft = n
    while nleft > 0:
        while head[mind] < 0:
            mind += 1
        p = np.uint64(head[mind])
        head[mind] = nxt[p]
        if nxt[p] >= 0:
            prv[np.uint64(nxt[p])] = -1
        nleft -= nv[p]
        tag += 1
        mark[p] = tag
        nl = zero
        degme = 0
        s0 = start[p]
        se = s0 + nel[p]
        for q in range(s0, s0 + ln[p]):
            x = pool[q]
            lo, hi = q, q + one            # a variable of A_p, or the list of an element of E_p
            if q < se:
                if status[x] != 1:
                    continue
                lo, hi = start[x], start[x] + ln[x]
                status[x] = 2
            for t in range(lo, hi):
                v = pool[t]
                if status[v] == 0 and nv[v] > 0 and mark[v] != tag:
                    mark[v] = tag
                    Lp[nl] = v
                    nl += one
                    degme += nv[v]
        if top + nl > cap:
            newcap = np.uint64(2) * (top + nl) + np.uint64(64)
            newpool = np.empty(newcap, dtype=np.uint64)
            t2 = zero
            for y in range(n):
                if status[y] == 2 or (status[y] == 0 and nv[y] == 0):
                    ln[y] = zero
                    start[y] = t2
                    continue
                for t in range(ln[y]):
                    newpool[t2 + t] = pool[start[y] + t]
                start[y] = t2
                t2 += ln[y]
            pool = newpool
            cap = newcap
            top = t2
        start[p] = top
        for t in range(nl):
            pool[top + t] = Lp[t]
        ln[p] = nl
        nel[p] = zero
        top += nl
        status[p] = 1
        elen[p] = degme
        order[nord] = np.int64(p)
        nord += 1
        tag += 1
        wtag = tag
        for a in range(nl):
            i = Lp[a]
            for q in range(start[i], start[i] + nel[i]):
                e = pool[q]
                if status[e] != 1 or e == p:
                    continue
                if wflg[e] != wtag:
                    wflg[e] = wtag
                    w[e] = elen[e] - nv[i]
                else:
                    w[e] -= nv[i]
        for a in range(nl):
            i = Lp[a]
            d = deg[i]
            if prv[i] >= 0:
                nxt[np.uint64(prv[i])] = nxt[i]
            else:
                head[d] = nxt[i]
            if nxt[i] >= 0:
                prv[np.uint64(nxt[i])] = prv[i]
            prv[i] = -1
            nxt[i] = -1
            s = start[i]
            ext = 0
            h = zero
            kept = zero
            for q in range(s, s + nel[i]):
                e = pool[q]
                if status[e] != 1 or e == p:
                    continue
                if wflg[e] == wtag and w[e] <= 0:
                    status[e] = 2
                    continue
                ext += w[e] if wflg[e] == wtag else elen[e]
                pool[s + kept] = e
                kept += one
                h += e
            ne_i = kept
            kv = zero
            for q in range(s + nel[i], s + ln[i]):
                v = pool[q]
                if v == p or status[v] != 0 or nv[v] == 0 or mark[v] == tag - 1:
                    continue
                pool[s + ne_i + kv] = v
                kv += one
                ext += nv[v]
                h += v
            q = s + ne_i + kv
            while q > s + ne_i:
                pool[q] = pool[q - one]
                q -= one
            pool[s + ne_i] = p
            nel[i] = ne_i + one
            ln[i] = ne_i + one + kv
            h += p
            hsh[i] = h
            deg[i] = max(0, min(ext + degme - nv[i], deg[i] + degme - nv[i], nleft - nv[i]))
        for a in range(nl):
            i = Lp[a]
            if nv[i] == 0:
                continue
            for b in range(a + one, nl):
                j = Lp[b]
                if nv[j] == 0 or hsh[j] != hsh[i] or ln[j] != ln[i] or nel[j] != nel[i]:
                    continue
                tag += 1
                for q in range(start[i], start[i] + ln[i]):
                    mark[pool[q]] = tag
                same = True
                for q in range(start[j], start[j] + ln[j]):
                    if mark[pool[q]] != tag:
                        same = False
                        break
                if same:
                    deg[i] = max(0, deg[i] - nv[j])
                    nv[i] += nv[j]
                    nv[j] = 0
                    merged_into[j] = np.int64(i)
                    status[j] = 2
        for a in range(nl):
            i = Lp[a]
            if nv[i] == 0:
                continue
            d = deg[i]
            nxt[i] = head[d]
            prv[i] = -1
            if head[d] >= 0:
                prv[head[d]] = np.int64(i)
            head[d] = np.int64(i)
            if d < mind:
                mind = d
        degme2 = 0
        kk = zero
        for t in range(start[p], start[p] + ln[p]):
            v = pool[t]
            if nv[v] > 0 and status[v] == 0:
                pool[start[p] + kk] = v
                kk += one
                degme2 += nv[v]
        ln[p] = kk
        elen[p] = degme2
    out = np.empty(n, dtype=np.int64)
    child_head = -np.ones(n, dtype=np.int64)
    child_next = -np.ones(n, dtype=np.int64)
    for j in range(n):
        r = merged_into[j]
        if r >= 0:
            child_next[j] = child_head[r]
            child_head[r] = j
    k = 0
    stack = np.empty(n, dtype=np.int64)
    for t in range(nord):                   # each pivot, then the variables merged into it
        stack[0] = order[t]
        sp_ = 1
        while sp_ > 0:
            sp_ -= 1
            v = stack[sp_]
            out[k] = v
            k += 1
            c = child_head[v]
            while c >= 0:
                stack[sp_] = c
                sp_ += 1
                c = child_next[c]
    return out[:k]


@njit(cache=True)
def _postordered(ptr, adj, perm, nb):
    """``perm`` followed by a postorder of the elimination tree of the permuted graph: the
    same factor, with every subtree's columns next to each other, in the order the
    factorization reads them (as SuiteSparse's AMD ends)."""
    ip = np.empty(nb, dtype=np.int64)
    ip[perm] = np.arange(nb)
    # the elimination tree: Liu's algorithm with path compression, O(|E| log), without
    # forming the permuted pattern
    parent = -np.ones(nb, dtype=np.int64)
    anc = -np.ones(nb, dtype=np.int64)
    for K in range(nb):
        for q in range(ptr[perm[K]], ptr[perm[K] + 1]):
            i = ip[adj[q]]
            while i != -1 and i < K:
                up = anc[i]
                anc[i] = K
                if up == -1:
                    parent[i] = K
                i = up
    # children lists (increasing), then an iterative depth-first postorder of the forest
    head = -np.ones(nb, dtype=np.int64)
    nxt = -np.ones(nb, dtype=np.int64)
    for j in range(nb - 1, -1, -1):
        if parent[j] >= 0:
            nxt[j] = head[parent[j]]
            head[parent[j]] = j
    post = np.empty(nb, dtype=np.int64)
    stack = np.empty(nb, dtype=np.int64)
    k = 0
    for root in range(nb):
        if parent[root] >= 0:
            continue
        top = 0
        stack[0] = root
        while top >= 0:
            v = stack[top]
            c = head[v]
            if c >= 0:
                head[v] = nxt[c]          # descend into the next child
                top += 1
                stack[top] = c
            else:
                post[k] = v
                k += 1
                top -= 1
    out = np.empty(nb, dtype=np.int64)
    for t in range(nb):
        out[t] = perm[post[t]]
    return out


@njit(cache=True)
def _block_plan(rb_ptr, rb_blk, tb_ptr, tb_row, tb_loc, perm, nb):
    """The permuted block pattern (diagonal first in every column) and, per pair ``a <= b``
    of blocks of a row (rows, then ``b``, then ``a``), the code ``2 e + flip`` of the block
    entry ``e`` it adds to (``flip``: as its transpose)."""
    one, two = np.uint64(1), np.uint64(2)
    m = rb_ptr.size - 1
    ip = np.empty(nb, dtype=np.int64)
    ip[perm] = np.arange(nb)
    L = rb_ptr[1:] - rb_ptr[:-1]
    pair_start = np.zeros(m + 1, dtype=np.int64)
    pair_start[1:] = np.cumsum(L * (L + 1) // 2)
    codes = np.empty(pair_start[m], dtype=np.int64)
    Ap = np.zeros(nb + 1, dtype=np.int64)
    Ai = np.empty(pair_start[m] + nb, dtype=np.int64)   # at most one entry per pair
    stamp = np.full(nb, np.uint64(nb), dtype=np.uint64)
    slot = np.empty(nb, dtype=np.uint64)
    q = np.uint64(0)
    for Ks in range(nb):
        K = np.uint64(Ks)
        C = np.uint64(perm[K])
        stamp[C] = K
        slot[C] = q
        Ai[q] = Ks
        q += one
        for k in range(np.uint64(tb_ptr[C]), np.uint64(tb_ptr[C + one])):
            r = np.uint64(tb_row[k])
            jc = np.uint64(tb_loc[k])
            s = np.uint64(rb_ptr[r])
            ps = np.uint64(pair_start[r])
            for t in range(np.uint64(rb_ptr[r + one]) - s):
                B = np.uint64(rb_blk[s + t])
                I = np.uint64(ip[B])
                if I > K:
                    continue
                if stamp[B] != K:
                    stamp[B] = K
                    slot[B] = q
                    Ai[q] = I
                    q += one
                if t <= jc:
                    codes[ps + jc * (jc + one) // two + t] = two * slot[B]
                else:
                    codes[ps + t * (t + one) // two + jc] = two * slot[B] + one
        Ap[Ks + 1] = q
    return Ap, Ai[:q].copy(), codes, pair_start, ip


@njit(cache=True)
def _block_values(data, indptr, jloc, pid, u_ptr, pair_start, codes, d, use_d, phantom,
                  out):
    """Row ``r`` has the blocks of pattern ``pid[r]``, its pair codes from ``pair_start``."""
    one, two, three = np.uint64(1), np.uint64(2), np.uint64(3)
    for q in range(out.size):
        out[q] = 0.0
    m = indptr.size - 1
    kmax = 0
    for p in range(u_ptr.size - 1):
        kmax = max(kmax, u_ptr[p + 1] - u_ptr[p])
    v = np.zeros(2 * kmax)
    for r in range(m):
        p = np.uint64(pid[r])
        nk = np.uint64(u_ptr[p + one] - u_ptr[p])
        k = np.uint64(pair_start[p])
        for t in range(two * nk):
            v[t] = 0.0
        for q in range(np.uint64(indptr[r]), np.uint64(indptr[r + 1])):
            v[np.uint64(jloc[q])] = data[q]
        w = d[r] if use_d else 1.0
        for b in range(nk):
            b0 = w * v[two * b]
            b1 = w * v[two * b + one]
            for a in range(b + one):
                a0 = v[two * a]
                a1 = v[two * a + one]
                code = np.uint64(codes[k])
                k += one
                o = (code >> one) << two
                f = code & one             # 1: the entry holds the transpose (no branch)
                out[o] += a0 * b0
                out[o + three] += a1 * b1
                out[o + one + f] += a0 * b1
                out[o + two - f] += a1 * b0
    for t in range(phantom.size):
        out[phantom[t]] = 1.0
    return out


@njit(cache=True)
def _symv_padded(Ap, Ai, Ax, xp):
    """``G xp`` in the padded, permuted numbering of the blocks."""
    one, two, three, four = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
    nb = np.uint64(Ap.size - 1)
    yp = np.zeros(2 * (Ap.size - 1))
    for K in range(nb):
        x0 = xp[two * K]
        x1 = xp[two * K + one]
        s0 = 0.0
        s1 = 0.0
        for e in range(np.uint64(Ap[K]), np.uint64(Ap[K + one])):
            I = np.uint64(Ai[e])
            o = four * e
            b00 = Ax[o]
            b01 = Ax[o + one]
            b10 = Ax[o + two]
            b11 = Ax[o + three]
            if I == K:
                s0 += b00 * x0 + b01 * x1
                s1 += b10 * x0 + b11 * x1
            else:
                yp[two * I] += b00 * x0 + b01 * x1
                yp[two * I + one] += b10 * x0 + b11 * x1
                s0 += b00 * xp[two * I] + b10 * xp[two * I + one]
                s1 += b01 * xp[two * I] + b11 * xp[two * I + one]
        yp[two * K] += s0
        yp[two * K + one] += s1
    return yp


@njit(cache=True)
def _padded(x, P):
    """``x`` in the padded, permuted numbering (phantoms 0)."""
    xp = np.zeros(P.size)
    for k in range(P.size):
        if P[k] >= 0:
            xp[k] = x[P[k]]
    return xp


@njit(cache=True)
def _unpadded(xp, P, n):
    """The inverse of :func:`_padded` (phantoms dropped)."""
    x = np.empty(n)
    for k in range(P.size):
        if P[k] >= 0:
            x[P[k]] = xp[k]
    return x


@njit(cache=True)
def _block_symv(Ap, Ai, Ax, P, x):
    return _unpadded(_symv_padded(Ap, Ai, Ax, _padded(x, P)), P, x.size)


@njit(cache=True)
def _block_to_scalar(Ap, Ai, Ax, P):
    """COO triplets (both triangles) of the scalar matrix of the blocks (phantoms out)."""
    nb = Ap.size - 1
    nnz = 8 * Ap[nb]                        # a bound: 8 per block, 4 per diagonal block
    rows = np.empty(nnz, dtype=np.int64)
    cols = np.empty(nnz, dtype=np.int64)
    vals = np.empty(nnz)
    q = 0
    for K in range(nb):
        for e in range(Ap[K], Ap[K + 1]):
            I = Ai[e]
            for s in range(2):
                i = P[2 * I + s]
                for t in range(2):
                    j = P[2 * K + t]
                    if i < 0 or j < 0:
                        continue
                    rows[q] = i
                    cols[q] = j
                    vals[q] = Ax[4 * e + 2 * s + t]
                    q += 1
                    if I != K:
                        rows[q] = j
                        cols[q] = i
                        vals[q] = Ax[4 * e + 2 * s + t]
                        q += 1
    return rows[:q], cols[:q], vals[:q]


class BlockPlan:
    """The 2x2-block gain plan and symbolic factorization for one Jacobian pattern.

    Parameters
    ----------
    indptr, indices : ndarray
        CSR pattern of ``A`` (``m x n``).
    partner : ndarray of int, shape (n,)
        The column paired with each column (``-1``: none; symmetric).

    Block ``k`` (elimination order) holds the columns ``P[2k]``, ``P[2k+1]`` (``-1``: a
    phantom).  :meth:`values` gives ``A^T diag(d) A`` as 2x2 blocks (row-major) on the
    pattern ``Ap, Ai`` (block CSC, upper triangle of the permuted matrix, diagonal block
    first); ``diag`` are the positions of the columns' scalar diagonal among them.
    """

    def __init__(self, indptr, indices, n: int, partner):
        indptr = np.asarray(indptr, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        partner = np.asarray(partner, dtype=np.int64)
        n = int(n)
        if partner.shape != (n,) or np.any((partner < -1) | (partner >= n)):
            raise ValueError(f"`partner` must hold -1 or a column 0..{n - 1} per column")
        k = np.flatnonzero(partner >= 0)
        if np.any(partner[k] == k) or np.any(partner[partner[k]] != k):
            raise ValueError("`partner` must be symmetric (partner[partner[k]] == k) "
                             "without self-pairs")
        lo = np.minimum(np.arange(n), np.where(partner >= 0, partner, n))
        is_first = lo == np.arange(n)                          # one column per block
        first = np.flatnonzero(is_first)
        nb = first.size
        blk = (np.cumsum(is_first) - 1)[lo]                    # the block of each column
        bpos = (~is_first).astype(np.int64)                    # 1: the second of its pair
        second = partner[first]                                # -1: a phantom
        self.n, self.nb = n, nb
        self.paired = float(2 * np.count_nonzero(second >= 0)) / max(n, 1)
        self._pid, u_ptr, u_blk, self._jloc = _row_patterns(indptr, indices, blk, bpos, nb)
        self._u_ptr = u_ptr
        # for every block, the row patterns it occurs in and its local index there
        tb_ptr, tb_row, t_pos = csr_transpose_pattern(u_ptr, u_blk, nb)
        tb_loc = t_pos - u_ptr[tb_row]
        qptr, qidx = _quotient(u_ptr, u_blk, tb_ptr, tb_row, nb)
        sptr, sadj = _symmetric_adjacency(qptr, qidx, nb)
        perm = _postordered(sptr, sadj, _amd(sptr, sadj, nb), nb)
        self.Ap, self.Ai, self._codes, self._pair_start, ip = _block_plan(
            u_ptr, u_blk, tb_ptr, tb_row, tb_loc, perm, nb)
        self.P = np.column_stack([first[perm], second[perm]]).ravel()
        self.size = 4 * int(self.Ap[-1])
        self.diag = 4 * self.Ap[ip[blk]] + 3 * bpos
        self.phantom = 4 * self.Ap[:-1][self.P[1::2] < 0] + 3
        self.Lp, self.Li, self.Rp, self.Rc, self.Rs = _symbolic(self.Ap, self.Ai, nb)
        self.real = self.P >= 0                       # padded positions that are columns
        self.nnz_l = int(self.Lp[-1])                 # 2x2 blocks of L

    def values(self, data, indptr, d=None) -> np.ndarray:
        """The blocks of ``A^T diag(d) A`` for the values ``data`` of ``A``."""
        use_d = d is not None
        dd = np.asarray(d, dtype=np.float64) if use_d else np.empty(0)
        return _block_values(np.asarray(data, dtype=np.float64), indptr, self._jloc,
                             self._pid, self._u_ptr, self._pair_start, self._codes, dd,
                             use_d, self.phantom, np.empty(self.size))

    def matvec(self, Ax, x) -> np.ndarray:
        """``G x`` for the matrix of the blocks ``Ax``."""
        return _block_symv(self.Ap, self.Ai, Ax, self.P, np.asarray(x, dtype=np.float64))

    def triplets(self, Ax):
        """``(rows, cols, values)`` of the scalar matrix of ``Ax`` (both triangles)."""
        return _block_to_scalar(self.Ap, self.Ai, Ax, self.P)

    def workspace(self):
        """Fresh arrays ``(Lx, Dinv, piv)`` for :func:`block_numeric`."""
        return (np.empty(4 * self.nnz_l), np.empty(4 * self.nb), np.empty(2 * self.nb))


@njit(cache=True)
def _etree(Ap, Ai, nb):
    work = np.zeros(nb, dtype=np.int64)
    Lnz = np.zeros(nb, dtype=np.int64)
    etree = -np.ones(nb, dtype=np.int64)
    for j in range(nb):
        work[j] = j
        for p in range(Ap[j], Ap[j + 1]):
            i = Ai[p]
            while work[i] != j:
                if etree[i] == -1:
                    etree[i] = j
                Lnz[i] += 1
                work[i] = j
                i = etree[i]
    return etree, Lnz


@njit(cache=True)
def _symbolic(Ap, Ai, nb):
    """Pattern of L (block CSC), each row's update order and the slots of its entries."""
    etree, Lnz = _etree(Ap, Ai, nb)
    Lp = np.zeros(nb + 1, dtype=np.int64)
    Lp[1:] = np.cumsum(Lnz)
    nnzL = Lp[nb]
    Li = np.empty(nnzL, dtype=np.int64)
    nxt = Lp[:-1].copy()
    Rp = np.zeros(nb + 1, dtype=np.int64)
    Rc = np.empty(nnzL, dtype=np.int64)     # row K's columns c in update order
    Rs = np.empty(nnzL, dtype=np.int64)     # ... and the slot of L_{K,c} in column c
    marker = -np.ones(nb, dtype=np.int64)
    buf = np.empty(nb, dtype=np.int64)
    yidx = np.empty(nb, dtype=np.int64)
    t = 0
    for K in range(nb):
        ny = 0
        for p in range(Ap[K], Ap[K + 1]):
            i = Ai[p]
            if i == K or marker[i] == K:
                continue
            ne = 0
            while i != -1 and i < K and marker[i] != K:
                marker[i] = K
                buf[ne] = i
                ne += 1
                i = etree[i]
            while ne > 0:
                ne -= 1
                yidx[ny] = buf[ne]
                ny += 1
        for q in range(ny - 1, -1, -1):   # QDLDL's order: every dependency first
            c = yidx[q]
            Rc[t] = c
            Rs[t] = nxt[c]
            Li[nxt[c]] = K
            nxt[c] += 1
            t += 1
        Rp[K + 1] = t
    return Lp, Li, Rp, Rc, Rs


@njit(cache=True)
def _numeric(Ax, Ap, Ai, Lp, Li, Rp, Rc, Rs, Lx, Dinv, piv, shift, P):
    """The kernel of :func:`block_numeric`: ``-1 - k`` at an exactly zero scalar pivot ``k``
    (padded numbering), else the positive pivots' count (phantoms' unit pivots included)."""
    one, two, three, four = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
    nb = np.uint64(Ap.size - 1)
    Y = np.zeros(4 * (Ap.size - 1))
    positive = 0
    for K in range(nb):
        e = np.uint64(Ap[K])                    # the diagonal block is first
        d00 = Ax[four * e] + shift
        d01 = Ax[four * e + one]
        d11 = Ax[four * e + three]
        if P[two * K + one] >= 0:
            d11 += shift
        for e in range(np.uint64(Ap[K]) + one, np.uint64(Ap[K + one])):
            o = four * np.uint64(Ai[e])
            q = four * e
            Y[o] = Ax[q]
            Y[o + one] = Ax[q + one]
            Y[o + two] = Ax[q + two]
            Y[o + three] = Ax[q + three]
        for t in range(np.uint64(Rp[K]), np.uint64(Rp[K + one])):
            oc = four * np.uint64(Rc[t])
            y00 = Y[oc]
            y01 = Y[oc + one]
            y10 = Y[oc + two]
            y11 = Y[oc + three]
            Y[oc] = 0.0
            Y[oc + one] = 0.0
            Y[oc + two] = 0.0
            Y[oc + three] = 0.0
            slot = np.uint64(Rs[t])
            for f in range(np.uint64(Lp[np.uint64(Rc[t])]), slot):  # Y_J -= L_{J,c} y_c, J < K
                oj = four * np.uint64(Li[f])
                of = four * f
                l00 = Lx[of]
                l01 = Lx[of + one]
                l10 = Lx[of + two]
                l11 = Lx[of + three]
                Y[oj] -= l00 * y00 + l01 * y10
                Y[oj + one] -= l00 * y01 + l01 * y11
                Y[oj + two] -= l10 * y00 + l11 * y10
                Y[oj + three] -= l10 * y01 + l11 * y11
            i00 = Dinv[oc]
            i01 = Dinv[oc + one]
            i10 = Dinv[oc + two]
            i11 = Dinv[oc + three]
            # L_{K,c} = y_c^T D_c^{-1}
            k00 = y00 * i00 + y10 * i10
            k01 = y00 * i01 + y10 * i11
            k10 = y01 * i00 + y11 * i10
            k11 = y01 * i01 + y11 * i11
            of = four * slot
            Lx[of] = k00
            Lx[of + one] = k01
            Lx[of + two] = k10
            Lx[of + three] = k11
            # D_K -= L_{K,c} y_c (symmetric: the upper triangle)
            d00 -= k00 * y00 + k01 * y10
            d01 -= k00 * y01 + k01 * y11
            d11 -= k10 * y01 + k11 * y11
        # D_K = [[1, 0], [l, 1]] diag(p0, p1) [[1, l], [0, 1]]
        kk = int(K)
        p0 = d00
        piv[2 * kk] = p0
        if p0 == 0.0:
            return -1 - 2 * kk
        l = d01 / p0
        p1 = d11 - l * d01
        piv[2 * kk + 1] = p1
        if p1 == 0.0:
            return -2 - 2 * kk
        positive += (p0 > 0.0) + (p1 > 0.0)
        a = 1.0 / p1
        od = four * K
        Dinv[od] = 1.0 / p0 + l * l * a
        Dinv[od + one] = -l * a
        Dinv[od + two] = -l * a
        Dinv[od + three] = a
    return positive


def block_numeric(st: BlockPlan, Ax, Lx, Dinv, piv, shift: float = 0.0) -> int:
    """Factor the blocks ``Ax`` (+ ``shift`` on the real columns' diagonal) into ``Lx``,
    ``Dinv`` (the D blocks' inverses) and the scalar pivots ``piv`` (padded numbering).
    Returns the real columns' number of positive pivots, or ``-1`` at an exactly zero one."""
    r = int(_numeric(Ax, st.Ap, st.Ai, st.Lp, st.Li, st.Rp, st.Rc, st.Rs, Lx, Dinv, piv,
                     float(shift), st.P))
    return -1 if r < 0 else r - int(st.phantom.size)


@njit(cache=True)
def _solve_padded(x, Lp, Li, Lx, Dinv):
    """``x <- (L D L^T)^{-1} x`` in the padded, permuted numbering."""
    one, two, three, four = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
    nbi = Lp.size - 1
    nb = np.uint64(nbi)
    for c in range(nb):                     # L z = P b
        x0 = x[two * c]
        x1 = x[two * c + one]
        for f in range(np.uint64(Lp[c]), np.uint64(Lp[c + one])):
            oj = two * np.uint64(Li[f])
            of = four * f
            x[oj] -= Lx[of] * x0 + Lx[of + one] * x1
            x[oj + one] -= Lx[of + two] * x0 + Lx[of + three] * x1
    for c in range(nb):                     # D w = z
        x0 = x[two * c]
        x1 = x[two * c + one]
        od = four * c
        x[two * c] = Dinv[od] * x0 + Dinv[od + one] * x1
        x[two * c + one] = Dinv[od + two] * x0 + Dinv[od + three] * x1
    for ci in range(nbi - 1, -1, -1):       # L^T v = w
        c = np.uint64(ci)
        s0 = 0.0
        s1 = 0.0
        for f in range(np.uint64(Lp[c]), np.uint64(Lp[c + one])):
            oj = two * np.uint64(Li[f])
            of = four * f
            s0 += Lx[of] * x[oj] + Lx[of + two] * x[oj + one]
            s1 += Lx[of + one] * x[oj] + Lx[of + three] * x[oj + one]
        x[two * c] -= s0
        x[two * c + one] -= s1


@njit(cache=True)
def _solve_checked(b, P, Lp, Li, Lx, Dinv, Ap, Ai, Ax, shift):
    """The kernel of :func:`block_solve_checked`."""
    bp = _padded(b, P)
    x = bp.copy()
    _solve_padded(x, Lp, Li, Lx, Dinv)
    out = _unpadded(x, P, b.size)
    if not np.all(np.isfinite(out)):
        return out, np.nan, np.nan
    yp = _symv_padded(Ap, Ai, Ax, x)
    # the norms scaled by max |b| (b scales like w^2: its squares may overflow)
    top = 0.0
    for k in range(P.size):
        if P[k] >= 0:
            top = max(top, abs(bp[k]))
    if top == 0.0:
        top = 1.0
    rr = 0.0
    bb = 0.0
    for k in range(P.size):
        if P[k] >= 0:
            d = ((yp[k] + shift * x[k]) - bp[k]) / top
            rr += d * d
            bb += (bp[k] / top) * (bp[k] / top)
    return out, top * np.sqrt(rr), top * np.sqrt(bb)


def block_solve_checked(st: BlockPlan, Lx, Dinv, Ax, b, shift: float = 0.0):
    """``(x, ||(G + shift I) x - b||, ||b||)``, ``x = (G + shift I)^{-1} b`` by the factor of
    the blocks ``Ax`` (:func:`block_numeric`), in one compiled call (norms NaN if ``x`` is
    not finite)."""
    return _solve_checked(np.asarray(b, dtype=np.float64), st.P, st.Lp, st.Li, Lx, Dinv,
                          st.Ap, st.Ai, np.asarray(Ax, dtype=np.float64), float(shift))
