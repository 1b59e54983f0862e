"""Benchmark: sparse LDL^T / Cholesky backends for the gain matrix ``G = A^T A + lam I``.

Every Gauss-Newton-type step of pmuse factors the gain matrix (SPD, fixed sparsity pattern
for the whole solve) and solves 1-3 right-hand sides per factorization.  Here ``A = W J``
is the weighted Jacobian at the flat start, built the way the solver builds it (full
SCADA plan + PMUs at every 100th bus, sigma 0.01), and ``G = (J^T J)`` is the scipy
product; ``U = triu(G)`` (sorted CSC) is what each backend is handed.

Per case and backend (backends alternate inside every repeat, so all see the same load):

* ``analysis ms`` -- a fresh object: ordering + symbolic analysis + the first numeric
  factorization (for backends without a separate numeric phase: one full factorization);
* ``refactor ms`` -- the numeric factorization of new values ``U + lam_k I`` on the same
  pattern with the analysis reused, *including* loading the values into the backend's own
  matrix (``values ms``, reported separately); a backend without refactorization
  (SuperLU, cholespy) factors from scratch;
* ``solve ms`` -- one solve ``G y = b`` (numpy in, numpy out);
* ``nnz(L) exact`` -- the fill of the backend's own ordering: entries (diagonal included)
  of the exact Cholesky factor of ``P G P^T``, counted by CHOLMOD's simplicial factor of
  that permutation (the ordering is read back from each backend: qdldl ``factors()``,
  CHOLMOD ``solve(F, X, sys=8)``, SuperLU ``perm_c``, PARDISO ``iparm[4] = 2``);
* ``nnz(L) stored`` -- entries of ``L`` as the backend reports them (supernodal backends
  count the stored entries, amalgamation padding included; SuperLU: ``L`` of its LU);
* ``rel. res`` -- ``||G_k y - b|| / ||b||`` for a random ``b`` against the last matrix
  factored (scipy's product of the full symmetric matrix), the worst over the repeats.

Each repeat runs every backend in turn: one analysis, then ``--refactors`` (3)
refactorizations with a solve after each; the columns are medians over all samples
(analysis: ``--repeat`` samples, 5; ``--repeat-big`` (3) for n > 30 000).

Backends:

* ``qdldl`` -- ``qdldl.Solver(U, upper=True)``, ``solver.update(U_k, upper=True)``,
  ``solver.solve(b)`` (AMD, simplicial LDL^T): pmuse's backend for models without
  paired unknowns (and for networks until 2026-12-18).
* ``block`` -- pmuse's own 2x2-block ``L D L^T`` (:mod:`pmuse_opt.linalg.block_ldl`), what the
  estimator uses since 2026-12-18: the analysis is :class:`~pmuse_opt.linalg.BlockGainPlan`
  of the Jacobian (pairs of a bus's Re V and Im V, AMD on the block graph, the symbolic
  factor); ``values`` scatters ``U``'s values into the 2x2 blocks (the estimator computes
  the blocks from the Jacobian directly instead).
* ``cholmod-super`` / ``cholmod-auto`` / ``cholmod-simpl`` -- CHOLMOD through cvxopt (its
  wheel bundles SuiteSparse's CHOLMOD 3.0.x with AMD, no METIS): ``F =
  cholmod.symbolic(A, uplo='U')``, ``cholmod.numeric(A, F)``, ``cholmod.solve(F, B)`` in
  place, with ``cholmod.options['supernodal']`` = 2 (supernodal LL^T), 1 (CHOLMOD picks
  by flops / nnz(L)) or 0 (simplicial LDL^T).  ``A``
  is a ``cvxopt.spmatrix`` of the upper triangle, built once from the triplets; per
  iteration only its values are replaced (``A.V = cvxopt.matrix(u)``).
* ``cholmod-metis`` -- the same supernodal CHOLMOD with a METIS nested-dissection
  ordering handed in (``cholmod.symbolic(A, p=perm, uplo='U')``, ``options['nmethods'] =
  1``), ``perm`` from ``pymetis.nested_dissection`` on the graph of ``G`` (its time is part
  of the analysis).
* ``superlu`` -- ``scipy.sparse.linalg.splu(G, permc_spec="MMD_AT_PLUS_A",
  diag_pivot_thresh=0, options={"SymmetricMode": True})`` on the full matrix, fresh each
  time (no refactorization in scipy).
* ``pardiso-metis`` / ``pardiso-mmd`` -- MKL PARDISO (``pypardiso`` only to load
  ``mkl_rt``; called directly through ctypes with ``mtype = 2`` (real SPD), phases 11 / 22 /
  33, ordering ``iparm[1]`` = 2 (METIS) or 0 (minimum degree), zero-based indices
  ``iparm[34] = 1``) on the upper triangle in CSR; ``MKL_NUM_THREADS=1``.
* ``cholespy`` -- ``cholespy.CholeskySolverD`` (CHOLMOD with its own ordering; no
  refactorization: a new object per matrix).

Backends whose package is not installed are skipped (with a note).  BLAS / OpenMP / MKL
threads are pinned to one before anything is imported.

    PYTHONPATH=. .venv/bin/python benchmarks/factorization_backends.py \
        [--cases case2869pegase,case9241pegase] [--repeat 5] [--refactors 3] \
        [--backends qdldl,cholmod-super,pardiso-metis]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import ctypes  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

try:
    from . import _util  # noqa: F401  (pins BLAS threads before numpy)
    from ._util import format_table, machine_line
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

CASES = ("case2869pegase", "case9241pegase", "case13659pegase", "case_ACTIVSg70k")
BIG = 30_000  # n above which the repeat count drops to --repeat-big


# ----------------------------------------------------------------------------- problem
def gain_matrix(case: str):
    """The upper triangle ``U`` (sorted CSC) of ``G = (W J)^T (W J)`` at the flat start."""
    import pmuse_opt as po
    from pmuse_opt.build import build_model

    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=net.bus_ids[::100], sigma=0.01, rng=0)
    model = build_model(net, ms)
    N = net.n_bus
    free = np.delete(np.arange(2 * N), N + net.slack_index)
    J = model.jacobian(np.append(net.flat_state(), 1.0), free)  # CSR, fixed pattern
    J.data *= np.repeat(1.0 / ms.sigma, np.diff(J.indptr))  # A = W J
    G = (J.T @ J).tocsc()  # reference product (scipy)
    U = sp.triu(G, format="csc")
    U.sort_indices()
    U.sum_duplicates()
    from pmuse_opt.linalg.normal import free_partners

    U.block_source = (J, free_partners(model.pairs, free))  # for the 2x2-block backend
    return U


def full_from_upper(U):
    """The full symmetric matrix ``U + U^T - diag(U)`` (CSC, sorted)."""
    G = (U + U.T - sp.diags(U.diagonal())).tocsc()
    G.sort_indices()
    return G


# ----------------------------------------------------------------------------- backends
class Backend:
    """Interface: ``analyse(U)`` (symbolic + first numeric), ``load(u)`` (new values of the
    pattern of ``U`` into the backend's own matrix), ``numeric()`` (refactor with the analysis
    reused), ``solve(b)``, ``nnz_L()``, ``close()``."""

    name = "?"
    refactors = True
    needs = ()  # importable modules

    def close(self) -> None:
        pass


class QDLDL(Backend):
    name, needs = "qdldl", ("qdldl",)

    def analyse(self, U):
        import qdldl

        self.U = U
        self.s = qdldl.Solver(U, upper=True)

    def load(self, u):
        self.Uk = sp.csc_matrix((u, self.U.indices, self.U.indptr), shape=self.U.shape)

    def numeric(self):
        self.s.update(self.Uk, upper=True)

    def solve(self, b):
        return self.s.solve(b)

    def nnz_L(self):
        return self.s.factors()[0].nnz + self.U.shape[0]  # strictly lower L + the diagonal

    def order(self):
        # A = P (L + I) D (L + I)^T P^T with P[p[k], k] = 1: p[k] is the k-th pivot
        return np.asarray(self.s.factors()[2], dtype=np.int64)


class Block(Backend):
    """pmuse_opt's 2x2-block L D L^T (``linalg.block_ldl``): the analysis is the block plan of
    the Jacobian (pairs of a bus's Re V / Im V, AMD on the block graph, symbolic factor);
    ``load`` scatters the scalar upper values into the blocks (in the estimator the blocks
    come straight from the Jacobian, ``BlockGainPlan.values``)."""

    name, needs = "block", ()

    def analyse(self, U):
        from pmuse_opt.linalg.normal import BlockGainPlan, _BlockLDL

        J, partner = U.block_source
        self.plan = BlockGainPlan(J, partner)     # the analysis: plan, ordering, symbolic
        self.f = _BlockLDL(self.plan)
        self.f.numeric(self.plan.values(J.data))  # the first factorization
        if getattr(U, "block_map", None) is None:
            # where each scalar entry of U (both triangles) sits among the blocks: benchmark
            # plumbing, computed in the first repeat only (the medians leave it out)
            r, c, pos = self.plan.bp.triplets(np.arange(self.plan.size, dtype=np.float64))
            n = U.shape[0]
            key = r * n + c
            order = np.argsort(key)
            col = np.repeat(np.arange(n, dtype=np.int64), np.diff(U.indptr))
            row = U.indices.astype(np.int64)  # (int32 keys would overflow from n = 46 341)
            k1, k2 = row * n + col, col * n + row
            U.block_map = (pos[order[np.searchsorted(key[order], k1)]].astype(np.int64),
                           pos[order[np.searchsorted(key[order], k2)]].astype(np.int64))
        self.p1, self.p2 = U.block_map

    def load(self, u):
        Ax = np.zeros(self.plan.size)
        Ax[self.p1] = u
        Ax[self.p2] = u
        Ax[self.plan.bp.phantom] = 1.0
        self.Ax = Ax

    def numeric(self):
        self.f.numeric(self.Ax)

    def solve(self, b):
        # the estimator's solve: the block solve plus its residual check (one product)
        return self.f.solve_checked(b, self.Ax)[0]

    def nnz_L(self):
        bp = self.plan.bp
        return 4 * bp.nnz_l + 3 * bp.nb  # stored values: 2x2 blocks of L, unit-lower D blocks

    def order(self):
        P = self.plan.bp.P
        return P[P >= 0]  # the scalar elimination order (phantoms left out)


class CholmodCvxopt(Backend):
    """CHOLMOD through cvxopt; ``supernodal`` 2 (LL^T) or 0 (LDL^T); ``metis``: user ordering."""

    needs = ("cvxopt",)

    def __init__(self, supernodal: int = 2, metis: bool = False):
        self.supernodal, self.metis = supernodal, metis
        self.name = ("cholmod-metis" if metis else
                     {2: "cholmod-super", 1: "cholmod-auto", 0: "cholmod-simpl"}[supernodal])
        if metis:
            self.needs = ("cvxopt", "pymetis")

    def _options(self):
        from cvxopt import cholmod

        cholmod.options["supernodal"] = self.supernodal
        cholmod.options["nmethods"] = 1 if self.metis else 0
        cholmod.options["postorder"] = True

    def analyse(self, U):
        from cvxopt import cholmod, matrix

        n = U.shape[0]
        self.A = cvxopt_upper(U)
        self.p = p = matrix(metis_order(U).astype(np.int64)) if self.metis else None
        self._options()
        self.F = (cholmod.symbolic(self.A, uplo="U") if p is None
                  else cholmod.symbolic(self.A, p=p, uplo="U"))
        cholmod.numeric(self.A, self.F)
        self.B = matrix(0.0, (n, 1))
        self.Bv = np.asarray(self.B)  # a view: the right-hand side is written and solved in place

    def load(self, u):
        from cvxopt import matrix

        self.A.V = matrix(u)  # same pattern, values in CSC order

    def numeric(self):
        from cvxopt import cholmod

        self._options()
        cholmod.numeric(self.A, self.F)

    def solve(self, b):
        from cvxopt import cholmod

        self.Bv[:, 0] = b
        cholmod.solve(self.F, self.B)
        return self.Bv[:, 0].copy()

    def nnz_L(self):
        """Stored entries of ``L``, from a throwaway factor of the same analysis: ``getfactor``
        converts a supernodal factor in place, which would spoil ``self.F``."""
        from cvxopt import cholmod

        self._options()
        F = (cholmod.symbolic(self.A, uplo="U") if self.p is None
             else cholmod.symbolic(self.A, p=self.p, uplo="U"))
        cholmod.numeric(self.A, F)
        return len(cholmod.getfactor(F))

    def order(self):
        from cvxopt import cholmod, matrix

        X = matrix(np.arange(self.A.size[0], dtype=np.float64))
        cholmod.solve(self.F, X, sys=8)  # X := P X: the inverse ordering, X[p[k]] = k
        return np.argsort(np.asarray(X)[:, 0])


def cvxopt_upper(U):
    """A ``cvxopt.spmatrix`` with the pattern and values of the CSC matrix ``U`` (triplets)."""
    from cvxopt import matrix, spmatrix

    n = U.shape[0]
    col = np.repeat(np.arange(n, dtype=np.int64), np.diff(U.indptr))
    return spmatrix(matrix(U.data), matrix(U.indices.astype(np.int64)), matrix(col), (n, n))


def metis_order(U):
    """METIS nested-dissection ordering of the graph of ``G`` (``perm[k]`` = k-th pivot)."""
    import pymetis

    n = U.shape[0]
    S = sp.csc_matrix((np.ones(U.nnz), U.indices, U.indptr), shape=U.shape)
    S = (S + S.T).tocsr()
    S.setdiag(0)
    S.eliminate_zeros()
    perm, _iperm = pymetis.nested_dissection(pymetis.CSRAdjacency(S.indptr.astype(np.int32),
                                                                  S.indices.astype(np.int32)))
    perm = np.asarray(perm, dtype=np.int64)
    assert perm.size == n
    return perm


class _FreshFull(Backend):
    """A backend without refactorization, factoring the full symmetric matrix afresh."""

    def analyse(self, U):
        self.U = U
        self.load(U.data)
        self.numeric()

    def load(self, u):
        U = self.U
        self.G = full_from_upper(sp.csc_matrix((u, U.indices, U.indptr), shape=U.shape))


class SuperLU(_FreshFull):
    name, refactors = "superlu", False

    def numeric(self):
        self.lu = spla.splu(self.G, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0,
                            options={"SymmetricMode": True})

    def solve(self, b):
        return self.lu.solve(b)

    def nnz_L(self):
        return self.lu.L.nnz

    def order(self):
        return np.argsort(self.lu.perm_c)  # perm_c[i] = pivot position of column i


_MKL = []


def _mkl_pardiso():
    """``(mkl_rt, pardiso)``: pypardiso's loader, once per process (``find_library`` spawns
    subprocesses) -- it finds ``mkl_rt`` and sets the ctypes signature of ``pardiso``."""
    if not _MKL:
        import pypardiso

        loader = pypardiso.PyPardisoSolver(mtype=2)
        _MKL.extend([loader.libmkl, loader._mkl_pardiso])
    return _MKL[0], _MKL[1]


class Pardiso(Backend):
    """MKL PARDISO, real SPD (mtype 2), upper triangle in CSR, zero-based indices;
    ``ordering`` = ``iparm[1]``: 2 METIS nested dissection, 0 minimum degree."""

    needs = ("pypardiso",)

    def __init__(self, ordering: int = 2):
        self.ordering = ordering
        self.name = "pardiso-metis" if ordering == 2 else "pardiso-mmd"

    def analyse(self, U):
        self.lib, self.f = _mkl_pardiso()
        n = U.shape[0]
        # CSR arrays of the upper triangle; map[k] = position in U.data of the k-th CSR entry
        M = sp.csc_matrix((np.arange(U.nnz, dtype=np.float64), U.indices, U.indptr),
                          shape=U.shape).tocsr()
        M.sort_indices()
        self.map = M.data.astype(np.int64)
        self.ia = M.indptr.astype(np.int32)
        self.ja = M.indices.astype(np.int32)
        self.a = U.data[self.map]
        self.n = n
        self.pt = np.zeros(64, dtype=np.int64)
        self.iparm = np.zeros(64, dtype=np.int32)
        ip = self.iparm
        ip[0] = 1  # no solver defaults
        ip[1] = self.ordering  # 2: METIS nested dissection, 0: minimum degree
        ip[7] = 0  # iterative refinement only when perturbed pivots
        ip[9] = 8  # pivot perturbation 1e-8 (not used for SPD)
        ip[4] = 2  # return the ordering in perm
        ip[17] = -1  # report nnz(L)
        ip[26] = 0  # no matrix checker
        ip[34] = 1  # zero-based indexing
        self.perm = np.zeros(n, dtype=np.int32)
        self.b = np.zeros(n)
        self.x = np.zeros(n)
        self._call(11)
        self._call(22)

    def _call(self, phase, b=None, x=None):
        i32p, f64p = ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_double)
        err = ctypes.c_int32(0)
        b = self.b if b is None else b
        x = self.x if x is None else x
        self.f(self.pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
               ctypes.byref(ctypes.c_int32(1)), ctypes.byref(ctypes.c_int32(1)),
               ctypes.byref(ctypes.c_int32(2)), ctypes.byref(ctypes.c_int32(phase)),
               ctypes.byref(ctypes.c_int32(self.n)), self.a.ctypes.data_as(f64p),
               self.ia.ctypes.data_as(i32p), self.ja.ctypes.data_as(i32p),
               self.perm.ctypes.data_as(i32p), ctypes.byref(ctypes.c_int32(1)),
               self.iparm.ctypes.data_as(i32p), ctypes.byref(ctypes.c_int32(0)),
               b.ctypes.data_as(f64p), x.ctypes.data_as(f64p), ctypes.byref(err))
        if err.value != 0:
            raise RuntimeError(f"PARDISO phase {phase}: error {err.value}")

    def load(self, u):
        np.take(u, self.map, out=self.a)

    def numeric(self):
        self._call(22)

    def solve(self, b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        self._call(33, b, x)
        return x

    def nnz_L(self):
        return int(self.iparm[17])

    def order(self):
        return self.perm.astype(np.int64)  # perm[k] = original index of the k-th pivot

    def threads(self) -> int:
        return int(self.lib.MKL_Get_Max_Threads())

    def close(self):
        if getattr(self, "pt", None) is not None:
            self._call(-1)
            self.pt = None


class Cholespy(_FreshFull):
    """``cholespy.CholeskySolverD`` on the full matrix: CHOLMOD, no refactorization."""

    name, refactors, needs = "cholespy", False, ("cholespy",)

    def numeric(self):
        from cholespy import CholeskySolverD, MatrixType

        G = self.G
        self.s = CholeskySolverD(G.shape[0], G.indptr.astype(np.int32),
                                 G.indices.astype(np.int32), G.data, MatrixType.CSC)

    def solve(self, b):
        b = np.ascontiguousarray(b, dtype=np.float64)
        x = np.empty_like(b)
        self.s.solve(b, x)
        return x

    def nnz_L(self):
        return None  # not exposed


def all_backends():
    return [QDLDL(), Block(), CholmodCvxopt(2), CholmodCvxopt(1), CholmodCvxopt(0),
            CholmodCvxopt(2, metis=True),
            SuperLU(), Pardiso(2), Pardiso(0), Cholespy()]


def available(b: Backend) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in b.needs)


# ----------------------------------------------------------------------------- timing
def _ms(t0):
    return (time.perf_counter() - t0) * 1e3


def exact_fill(U, p):
    """Exact ``nnz(L)`` (diagonal included) of the Cholesky factor of ``G[p][:, p]``: CHOLMOD's
    simplicial factor of that ordering (``nmethods = 1``), so supernodal padding is left out."""
    from cvxopt import cholmod, matrix

    A = cvxopt_upper(U)
    saved = dict(cholmod.options)
    cholmod.options.update(supernodal=0, nmethods=1, postorder=True)
    try:
        F = cholmod.symbolic(A, p=matrix(np.asarray(p, dtype=np.int64)), uplo="U")
        cholmod.numeric(A, F)
        return len(cholmod.getfactor(F))
    finally:
        cholmod.options.clear()
        cholmod.options.update(saved)


def warm_up(backends) -> None:
    """One untimed run of every backend on a small SPD matrix (library loading, dispatch)."""
    k = 20
    T = sp.diags([-np.ones(k - 1), 4.0 * np.ones(k), -np.ones(k - 1)], [-1, 0, 1])
    G = (sp.kron(sp.identity(k), T) + sp.kron(sp.diags([-np.ones(k - 1), -np.ones(k - 1)],
                                                          [-1, 1]), sp.identity(k))).tocsc()
    U = sp.triu(G, format="csc")
    U.sort_indices()
    for b in backends:
        if isinstance(b, Block):  # needs a network's Jacobian; its kernels are cached on disk
            continue
        b.analyse(U)
        b.load(U.data * 1.01)
        b.numeric()
        b.solve(np.ones(U.shape[0]))
        b.close()


def run_case(case, backends, repeat, repeat_big, refactors, rng):
    """Table rows of one case; every repeat runs all backends in turn (one analysis, then
    ``refactors`` refactorizations and solves each)."""
    t0 = time.perf_counter()
    U = gain_matrix(case)
    n = U.shape[0]
    repeat = repeat if n <= BIG else repeat_big
    print(f"# {case}: n = {n}, nnz(G upper) = {U.nnz}, built in {time.perf_counter() - t0:.1f} s, "
          f"{repeat} repeats x {refactors} refactorizations", flush=True)
    d = U.indptr[1:] - 1  # positions of the diagonal (last entry of each sorted upper column)
    assert np.array_equal(U.indices[d], np.arange(n))
    scale = float(np.median(U.data[d]))
    have_cvxopt = importlib.util.find_spec("cvxopt") is not None
    keys = ("analysis", "values", "refactor", "solve", "res")
    samples = {b.name: {k: [] for k in keys} for b in backends}
    info = {b.name: {} for b in backends}
    # conversion scipy -> cvxopt: triplet build (once per solve) and value swap (per iteration)
    conv = None
    if any(isinstance(b, CholmodCvxopt) for b in backends):
        from cvxopt import matrix

        build, swap = [], []
        for _ in range(repeat):
            t = time.perf_counter()
            A = cvxopt_upper(U)
            build.append(_ms(t))
            t = time.perf_counter()
            A.V = matrix(U.data)
            swap.append(_ms(t))
        conv = (float(np.median(build)), float(np.median(swap)))
        del A
    for r in range(repeat):
        for b in backends:
            s = samples[b.name]
            t = time.perf_counter()
            b.analyse(U)
            s["analysis"].append(_ms(t))
            if r == 0:
                info[b.name]["stored"] = b.nnz_L()
                p = b.order() if hasattr(b, "order") else None
                info[b.name]["exact"] = exact_fill(U, p) if p is not None and have_cvxopt else None
                if isinstance(b, Pardiso):
                    info[b.name]["threads"] = b.threads()
            for k in range(refactors):
                # new values on the same pattern: a different damping every time
                u = U.data.copy()
                u[d] += scale * 1e-6 * (r * refactors + k + 1)
                t = time.perf_counter()
                b.load(u)
                s["values"].append(_ms(t))
                b.numeric()
                s["refactor"].append(_ms(t))
                rhs = rng.standard_normal(n)
                t = time.perf_counter()
                y = b.solve(rhs)
                s["solve"].append(_ms(t))
            Gk = full_from_upper(sp.csc_matrix((u, U.indices, U.indptr), shape=U.shape))
            s["res"].append(float(np.linalg.norm(Gk @ y - rhs) / np.linalg.norm(rhs)))
            b.close()
    rows = []
    base = float(np.median(samples[backends[0].name]["refactor"]))
    for b in backends:
        s, i = samples[b.name], info[b.name]
        med = {k: float(np.median(s[k])) for k in keys[:-1]}
        fmt = lambda v: "n/a" if v is None else str(v)  # noqa: E731
        rows.append([case, n, U.nnz, b.name + ("" if b.refactors else " (fresh)"),
                     f"{med['analysis']:.1f}", f"{med['refactor']:.1f}", f"{med['values']:.2f}",
                     f"{base / med['refactor']:.2f}", f"{med['solve']:.2f}", fmt(i["exact"]),
                     fmt(i["stored"]), f"{max(s['res']):.1e}"])
        if "threads" in i:
            print(f"#   {b.name}: MKL_Get_Max_Threads() = {i['threads']}")
    if conv is not None:
        print(f"#   scipy -> cvxopt.spmatrix (triplets, once) {conv[0]:.2f} ms; "
              f"value swap A.V = matrix(u) {conv[1]:.2f} ms")
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", default=",".join(CASES))
    p.add_argument("--backends", default=None,
                   help="comma-separated names (default: all installed)")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--repeat-big", type=int, default=3, help=f"repeats for n > {BIG}")
    p.add_argument("--refactors", type=int, default=3, help="refactorizations per analysis")
    args = p.parse_args(argv)
    backends = all_backends()
    if args.backends:
        want = args.backends.split(",")
        backends = [b for b in backends if b.name in want]
    for b in [b for b in backends if not available(b)]:
        print(f"# skipped {b.name}: {', '.join(b.needs)} not installed")
    backends = [b for b in backends if available(b)]
    import pmuse_opt

    print("#", machine_line(), "| load average", " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print("# pmuse_opt from", os.path.dirname(pmuse_opt.__file__))
    warm_up(backends)
    rng = np.random.default_rng(0)
    header = ["case", "n", "nnz(G upper)", "backend", "analysis ms", "refactor ms", "values ms",
              f"refactor x vs {backends[0].name}", "solve ms", "nnz(L) exact", "nnz(L) stored",
              "rel. res"]
    rows = []
    for case in args.cases.split(","):
        rows += run_case(case, backends, args.repeat, args.repeat_big, args.refactors, rng)
        print("# load average", " ".join(f"{x:.2f}" for x in os.getloadavg()), flush=True)
    print(format_table(header, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
