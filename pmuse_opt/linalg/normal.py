r"""Sparse normal-equation factorizations: the one step kernel of every method.

Every Gauss–Newton-type step solves the damped least-squares problem

.. math:: y = \arg\min_y \|r - A y\|_2^2 + \lambda \|y\|_2^2
          \iff (A^T A + \lambda I)\, y = A^T r                      (K1)

with the weighted sparse Jacobian ``A`` (rows = measurements) and a weighted residual
``r``.  :class:`DampedSystem` holds (K1) at one iterate; ``factor(lam).step(r)`` returns
``y`` for any ``r`` (the curvilinear method solves twice with one factor).

* Small systems (:func:`use_dense`) are factorized dense; larger ones on a plan made once
  for the Jacobian's fixed pattern (:meth:`NormalSolver.prepare`, held by the caller's
  :class:`~pmuse_opt.solvers.SolvePlan`): :class:`BlockGainPlan` when the unknowns pair
  up, else :class:`GainPlan` with QDLDL or CHOLMOD (docs/factorization.md,
  "Recommendation, and what the code does").
* **Precise measurements** (weights above ``PRECISE_WEIGHT_RATIO`` times the median, e.g.
  a zero injection with sigma 1e-10 beside meters at 1e-2) would make ``A^T A``
  numerically singular (their rows are ``w_e^2 ~ 1e20`` times the others): for them (K1)
  is solved in Hachtel's augmented form, the same minimiser.  With ``J_e``, ``r_e`` the
  *unweighted* rows and residuals, ``gamma`` the squared median weight and ``omega = w_e^2
  - gamma``,

  .. math:: \begin{bmatrix} A_n^T A_n + \gamma J_e^T J_e + \lambda I & J_e^T \\
                            J_e & -\Omega^{-1} \end{bmatrix}
            \begin{bmatrix} y \\ \nu \end{bmatrix} =
            \begin{bmatrix} A_n^T r_n + \gamma J_e^T r_e \\ r_e \end{bmatrix}   (K2)

  (eliminating ``nu`` gives back (K1)), symmetric indefinite: :class:`IndefiniteFactor`.
  When the precise rows are linearly dependent or nearly so (dense path,
  :func:`_dependent_rows`) the step is instead the least-squares solution of
  ``[A; sqrt(lambda) I] y ~ [r; 0]`` by a QR factorization with the rows in decreasing
  norm (:class:`_QRStep`; (K2) where that QR's pivots span more than 1e14): (K2) loses
  the step to rounding when precise rows are redundant and inconsistent, e.g. PMU rows
  beside SCADA down-weighted by the monitor (``benchmarks/weight_spread.py``);
  independent ones (zero injections) keep (K2), which is cheaper for every damping.

A singular system raises :class:`SingularSystem`: a failed factorization, a tiny pivot
ratio (dense), a non-finite solution, or a residual above ``1e-6`` of the right-hand side.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SolverError
from .dense import dense_factor, dense_solve
from .block_ldl import BlockPlan, block_numeric, block_solve_checked
from .sparse import gram_plan, gram_values, sym_upper_matvec

__all__ = ["DampedSystem", "GainPlan", "BlockGainPlan", "make_plan", "free_partners",
           "NormalFactor", "NormalSolver", "SingularSystem", "gram", "IndefiniteFactor",
           "use_dense", "DENSE_MAX_N", "DENSE_MAX_ENTRIES", "DENSE_MAX_FLOPS",
           "PRECISE_WEIGHT_RATIO", "precise_rows", "CHOLMOD_MIN_N",
           "cholmod_available"]

#: the dense path: at most this many unknowns ...
DENSE_MAX_N = 400
#: ... at most this many Jacobian entries (m x n) ...
DENSE_MAX_ENTRIES = 2_000_000
#: ... and at most this many multiply-adds in the dense product ``A^T A`` (m n^2)
DENSE_MAX_FLOPS = 4_000_000
#: from this many unknowns on, scalar plans use CHOLMOD's supernodal Cholesky when the
#: optional ``cvxopt`` is installed (``pmuse_opt[cholmod]``)
CHOLMOD_MIN_N = 15_000
#: the planned factorizations (:class:`NormalSolver`)
BACKENDS = ("auto", "qdldl", "block", "cholmod")
#: a measurement whose weight exceeds this multiple of the median weight is "precise"
#: and enters the step as an (almost) exact constraint, eq. (K2).
PRECISE_WEIGHT_RATIO = 1e3


def use_dense(m: int, n: int) -> bool:
    """True when an ``m x n`` Jacobian and its normal matrix are handled densely (``n <=
    DENSE_MAX_N``, ``m n <= DENSE_MAX_ENTRIES``, ``m n^2 <= DENSE_MAX_FLOPS``)."""
    return n <= DENSE_MAX_N and m * n <= DENSE_MAX_ENTRIES and m * n * n <= DENSE_MAX_FLOPS


def precise_rows(w: np.ndarray) -> np.ndarray:
    """Boolean mask of the weights above ``PRECISE_WEIGHT_RATIO`` times the median."""
    w = np.asarray(w, dtype=float)
    return w > PRECISE_WEIGHT_RATIO * float(np.median(w))


class SingularSystem(Exception):
    """Internal: the normal matrix is singular (numerically)."""


def gram(A):
    """``A^T A``: dense for a dense ``A`` or small ``n`` (``n <= DENSE_MAX_N``), else CSC
    (a sparse ``A`` itself is never densified)."""
    G = A.T @ A
    if not sp.issparse(A):
        return G
    return G.toarray() if A.shape[1] <= DENSE_MAX_N else G.tocsc()


class _DenseFactor:
    """:mod:`.dense`'s factor of ``G + lam I`` (the frame loop's rule for dense systems)."""

    def __init__(self, G, lam):
        M = G.toarray() if sp.issparse(G) else np.array(G, dtype=float, copy=True)
        if not np.all(np.isfinite(M)):
            raise SingularSystem("non-finite gain matrix")
        M = np.ascontiguousarray(M, dtype=np.float64)
        self._L, flag = dense_factor(M, float(lam), np.empty(M.shape[0]))
        if flag:
            raise SingularSystem("dense Cholesky failed or pivot ratio <= 1e-14")

    def solve(self, rhs):
        rhs = np.asarray(rhs, dtype=np.float64)
        cols = rhs.reshape(rhs.shape[0], -1)
        y = np.empty_like(cols)
        out = np.empty(cols.shape[0])
        for j in range(cols.shape[1]):
            if not dense_solve(self._L, np.ascontiguousarray(cols[:, j]), out):
                raise SingularSystem("non-finite solution")
            y[:, j] = out
        return y.reshape(rhs.shape)


def _checked(y, M, rhs, what):
    """``y`` if finite with residual ``||M y - rhs|| <= 1e-6 ||rhs||``; else SingularSystem.
    The test is taken on ``r / s`` and ``rhs / s``, ``s = max |rhs|``: ``rhs`` scales like
    ``w^2`` (6e165 on case14 with every sigma times 1e-80), and its squares overflowed."""
    if not np.all(np.isfinite(y)):
        raise SingularSystem("non-finite solution")
    r = M @ y - rhs
    s = float(np.max(np.abs(rhs))) if np.size(rhs) else 0.0
    s = s if 0.0 < s < np.inf else 1.0
    if np.linalg.norm(r / s) > 1e-6 * max(np.linalg.norm(rhs / s), 1e-300 / s):
        raise SingularSystem(f"{what} solution residual {s * np.linalg.norm(r / s):.1e}")
    return y


class _SparseFactor:
    def __init__(self, solver, M):
        self._solver, self._M = solver, M

    def solve(self, rhs):
        return _checked(self._solver.solve(rhs), self._M, rhs, "LDL^T")


_CHOLMOD_LOCK = threading.Lock()


def cholmod_available() -> bool:
    """Whether the optional CHOLMOD backend (``cvxopt.cholmod``) can be imported."""
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


class _Cholmod:
    """CHOLMOD's supernodal ``L L^T`` (through cvxopt) of a matrix given by its upper triangle:
    the symbolic factor once, :meth:`numeric` swaps the values and refactors (a matrix that
    is not positive definite raises :class:`SingularSystem`)."""

    def __init__(self, plan: "GainPlan", u):
        from cvxopt import cholmod, matrix, spmatrix

        self._cholmod, self._matrix = cholmod, matrix
        n = plan.shape[1]
        cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(plan.u_indptr))
        self._A = spmatrix(matrix(np.asarray(u, dtype=float)),
                           matrix(plan.u_indices.astype(np.int64)), matrix(cols), (n, n))
        self._F = self._call(cholmod.symbolic, self._A, uplo="U")
        self._numeric()

    def _call(self, fn, *args, **kwargs):
        # cvxopt's options are one module-global dict: ours for the call, under a lock
        opts = self._cholmod.options
        with _CHOLMOD_LOCK:
            saved = dict(opts)
            opts.update(supernodal=2, nmethods=0, postorder=True)
            try:
                return fn(*args, **kwargs)
            finally:
                opts.clear()
                opts.update(saved)

    def _numeric(self):
        try:
            self._call(self._cholmod.numeric, self._A, self._F)
        except ArithmeticError as exc:
            raise SingularSystem(f"CHOLMOD: not positive definite ({exc})") from None

    def numeric(self, u):
        self._A.V = self._matrix(np.asarray(u, dtype=float))
        self._numeric()

    def solve(self, rhs):
        B = self._matrix(np.array(rhs, dtype=float))
        self._call(self._cholmod.solve, self._F, B)
        return np.array(B, dtype=float).ravel()


#: the 2x2-block plan and factorization are used when at least this fraction of the
#: unknowns pair up (every bus's Re V and Im V; ``QuadraticModel.pairs``)
BLOCK_MIN_PAIRED = 0.9


class _BlockLDL:
    """The 2x2-block ``L D L^T`` (:mod:`.block_ldl`) on a :class:`BlockGainPlan`: :meth:`numeric`
    refactors, an exactly zero pivot raises :class:`SingularSystem` (as QDLDL does)."""

    def __init__(self, plan: "BlockGainPlan"):
        self._bp = plan.bp
        self._Lx, self._Dinv, self._piv = self._bp.workspace()

    def numeric(self, u, shift: float = 0.0) -> None:
        if block_numeric(self._bp, u, self._Lx, self._Dinv, self._piv, shift) < 0:
            raise SingularSystem("block LDL^T: zero pivot")

    def pivots(self) -> np.ndarray:
        """The scalar pivots of the real columns (their signs are the inertia)."""
        return self._piv[self._bp.real]

    def solve_checked(self, rhs, u, shift: float = 0.0):
        """``(x, ||(G + shift I) x - rhs||, ||rhs||)`` for the factored blocks ``u``."""
        return block_solve_checked(self._bp, self._Lx, self._Dinv, u, rhs, shift)


def _frozen(a: np.ndarray) -> bool:
    """Whether ``a`` and all its bases are read-only numpy arrays (the model's cached index
    arrays: frozen when made, never unfrozen)."""
    b = a
    while isinstance(b, np.ndarray):
        if b.flags.writeable:
            return False
        b = b.base
    return b is None  # a view of a foreign buffer is not ours to trust


def _same_array(a, held) -> bool:
    """``a`` is the read-only array ``held`` (kept alive by the plan) or a view of it with the
    same memory, shape and strides (scipy wraps its inputs in views): the same values."""
    if a is held:
        return True
    return (isinstance(a, np.ndarray) and a.base is held and a.dtype == held.dtype
            and a.shape == held.shape and a.strides == held.strides
            and a.__array_interface__["data"][0] == held.__array_interface__["data"][0])


class GainPlan:
    r"""The symbolic product ``A^T diag(d) A`` for one fixed CSR pattern of ``A``.

    Built once per run (:meth:`NormalSolver.prepare`); :meth:`values` gives the upper
    triangle of ``A^T diag(d) A`` (CSC, as QDLDL reads it) in one compiled pass over the
    rows (:func:`.sparse.gram_values`) on a fixed, structural pattern.

    Attributes
    ----------
    u_indptr, u_indices : ndarray of int64
        The upper structural pattern of ``A^T A + I`` (diagonal last in each column).
    diag : ndarray of int64
        The positions of the diagonal among the values (:meth:`values`; for
        :class:`BlockGainPlan` among its 2x2 blocks).
    """

    def __init__(self, A: sp.csr_matrix):
        self._take_pattern(A)
        self.u_indptr, self.u_indices, self.slots = gram_plan(self.indptr, self.indices,
                                                              A.shape[1])
        self.diag = self.u_indptr[1:] - 1
        self.size = int(self.u_indptr[-1])

    def matches(self, A) -> bool:
        """True when the sparse ``A`` has exactly the pattern this plan was built for."""
        if not sp.issparse(A) or A.format != "csr" or A.shape != self.shape:
            return False
        held = self._frozen
        if held is not None and _same_array(A.indices, held[0]) and _same_array(A.indptr, held[1]):
            return True  # the same read-only arrays (the model's cached pattern)
        return (A.nnz == self.indices.size and np.array_equal(A.indptr, self.indptr)
                and np.array_equal(A.indices, self.indices))

    blocked = False

    def _take_pattern(self, A) -> None:
        """Keep the (canonical) CSR pattern of ``A`` that :meth:`matches` compares with."""
        if not A.has_canonical_format:
            raise ValueError("GainPlan needs a CSR matrix with sorted indices and no "
                             "duplicate entries (scipy's canonical format)")
        self.shape = A.shape
        # copies: the caller's arrays may change later; read-only ones (a model's cached
        # Jacobian pattern) are kept too, and recognised later as the same objects
        self.indptr = np.array(A.indptr, dtype=np.int64, copy=True)
        held = tuple(a.base if a.base is not None and _same_array(a, a.base) else a
                     for a in (A.indices, A.indptr))
        self._frozen = held if all(_frozen(a) for a in held) else None
        self.indices = np.array(A.indices, dtype=np.int64, copy=True)

    def values(self, data, d=None) -> np.ndarray:
        """Upper-triangle values of ``A^T diag(d) A`` (``d`` default ones)."""
        return gram_values(data, self.indptr, self.slots, self.size, d)

    def matvec(self, u, x) -> np.ndarray:
        """``G x`` for the matrix of values ``u``."""
        return sym_upper_matvec(self.u_indptr, self.u_indices, u, x)

    def upper(self, u) -> sp.csc_matrix:
        """The upper triangle with values ``u`` as a CSC matrix (shares the pattern)."""
        n = self.shape[1]
        return sp.csc_matrix((u, self.u_indices, self.u_indptr), shape=(n, n))

    def structural(self) -> np.ndarray:
        """Upper values of ``P^T P + I`` (``P`` the pattern's ones), positive definite: analysed
        when the first matrix fails to factor, so that later ones can refactor."""
        u = self.values(np.ones(self.indices.size))
        u[self.diag] += 1.0
        return u

    def full(self, u) -> sp.csc_matrix:
        """The symmetric matrix with upper triangle ``u`` (CSC, both triangles)."""
        U = self.upper(u)
        return (U + sp.triu(U, k=1, format="csc").T).tocsc()


class BlockGainPlan(GainPlan):
    r"""The product ``A^T diag(d) A`` as 2x2 blocks of the paired columns (``partner``: a
    bus's ``Re V`` and ``Im V``), with its ordering and symbolic factor
    (:class:`.block_ldl.BlockPlan`).  :meth:`values` are the 2x2 blocks (row-major);
    :meth:`full` / :meth:`upper` the scalar matrix.
    """

    blocked = True

    def __init__(self, A: sp.csr_matrix, partner):
        self._take_pattern(A)
        try:
            self.bp = BlockPlan(self.indptr, self.indices, A.shape[1], partner)
        except ValueError as exc:  # an inconsistent pairing, named by the kernel
            raise SolverError(f"BlockGainPlan: {exc}") from None
        self.diag = self.bp.diag
        self.size = self.bp.size
        self._upper = None

    def values(self, data, d=None) -> np.ndarray:
        """The 2x2 blocks of ``A^T diag(d) A`` (``d`` default ones)."""
        return self.bp.values(data, self.indptr, d)

    def matvec(self, u, x) -> np.ndarray:
        return self.bp.matvec(u, x)

    def full(self, u) -> sp.csc_matrix:
        n = self.shape[1]
        r, c, v = self.bp.triplets(u)
        return sp.csc_matrix((v, (r, c)), shape=(n, n))

    def _scalar_upper(self):
        """The scalar upper pattern (sorted CSC) and where its values are among the blocks."""
        if self._upper is None:
            n = self.shape[1]
            r, c, pos = self.bp.triplets(np.arange(self.size, dtype=np.float64))
            keep = r <= c
            M = sp.csc_matrix((pos[keep], (r[keep], c[keep])), shape=(n, n))
            M.sort_indices()
            self._upper = (M.indptr, M.indices, M.data.astype(np.int64))
        return self._upper

    def upper(self, u) -> sp.csc_matrix:
        """The scalar upper triangle (sorted CSC) of the blocks ``u``."""
        indptr, indices, where = self._scalar_upper()
        n = self.shape[1]
        return sp.csc_matrix((u[where], indices, indptr), shape=(n, n))


def make_plan(A, partner=None) -> GainPlan:
    """:class:`BlockGainPlan` when at least ``BLOCK_MIN_PAIRED`` of the columns have a
    ``partner`` (:func:`free_partners`), else :class:`GainPlan`."""
    if partner is not None:
        partner = np.asarray(partner, dtype=np.int64)
        if partner.shape == (A.shape[1],) and np.count_nonzero(partner >= 0) >= \
                BLOCK_MIN_PAIRED * A.shape[1]:
            return BlockGainPlan(A, partner)
    return GainPlan(A)


def free_partners(pairs, free=None):
    """The partner of each free column in the free numbering (``-1``: none or fixed), from
    ``pairs`` (``QuadraticModel.pairs``) and the sorted ``free`` unknowns (default all)."""
    if pairs is None:
        return None
    pairs = np.asarray(pairs, dtype=np.int64)
    if free is None:
        return pairs.copy()
    free = np.asarray(free, dtype=np.int64)
    pos = np.full(pairs.size, -1, dtype=np.int64)
    pos[free] = np.arange(free.size)
    p = pairs[free]
    return np.where(p >= 0, pos[np.maximum(p, 0)], -1)


class _UpperFactor:
    """Factor of the planned values ``u`` (+ ``shift I``, block backend only); ``solve``
    checks the residual.  The factor lives in its :class:`NormalSolver`'s shared workspace:
    if another factorization overwrote it since, ``solve`` refactors this matrix first.
    """

    def __init__(self, normal: "NormalSolver", u, shift: float = 0.0):
        self._normal, self._u, self._plan, self._shift = normal, u, normal.plan, shift
        self._generation = normal._generation

    def solve(self, rhs):
        rhs = np.asarray(rhs, dtype=float)
        ns = self._normal
        with ns._lock:  # check, refactor and solve as one step (threads share the workspace)
            if ns._generation != self._generation:  # the workspace holds another matrix
                if ns.plan is not self._plan:
                    raise SingularSystem("the factor's plan was replaced (prepare called again)")
                ns._numeric(self._u, self._shift)
                self._generation = ns._generation
            solver = ns._plan_solver
            if isinstance(solver, _BlockLDL):  # the residual in the same compiled call
                y, nr, nb = solver.solve_checked(rhs, self._u, self._shift)
            else:
                y = solver.solve(rhs)
        if not isinstance(solver, _BlockLDL):
            if not np.all(np.isfinite(y)):
                raise SingularSystem("non-finite solution")
            nr = float(np.linalg.norm(self._plan.matvec(self._u, y) - rhs))
            nb = float(np.linalg.norm(rhs))
        elif not np.isfinite(nr):
            raise SingularSystem("non-finite solution")
        if nr > 1e-6 * max(nb, 1e-300):
            raise SingularSystem(f"LDL^T solution residual {nr:.1e}")
        return y


class NormalSolver:
    """Factorizations of ``G + lam I`` that reuse one symbolic analysis: :meth:`prepare` plans
    the products on a Jacobian's fixed pattern, then every :meth:`factor_upper` (iteration,
    trial damping, frame) refactors numerically; :meth:`factor` factors a given matrix once.
    """

    def __init__(self, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}; got {backend!r}")
        self.backend = backend  # "auto": resolved at the first analysis (_numeric)
        #: the partner of every column (-1: none; :func:`free_partners`), set by
        #: :meth:`~pmuse_opt.solvers.SolvePlan.normal`: the plan is then blocked
        self.partners = None
        self.plan = None        # GainPlan of the run's Jacobian pattern (prepare)
        self._plan_solver = None
        self._generation = 0    # numeric factorizations written into the plan's workspace
        self._lock = threading.RLock()
        self.analyses = 0       # symbolic analyses performed (1 in the common case)
        self.factorizations = 0

    def prepare(self, A) -> None:
        """Plan the products for the fixed pattern of ``A`` (:func:`make_plan`); the
        factorization's analysis follows at the first :meth:`factor_upper`."""
        with self._lock:
            self.plan = make_plan(A, self.partners if self.backend in ("auto", "block")
                                  else None)
            if self.backend == "block" and not self.plan.blocked:
                raise ValueError("backend 'block' needs paired columns (`partners`)")
            self._plan_solver = None
            self._generation += 1

    def factor_upper(self, u, lam: float = 0.0):
        """Factor the matrix of upper-triangle values ``u`` (pattern of :attr:`plan`) + ``lam I``.

        ``u`` is not modified, and must not be while the factor is in use (the factor may
        keep it, to refactor when another factorization overwrote the workspace).
        """
        block = self.plan.blocked and self.backend in ("auto", "block")
        shift = 0.0
        if lam and block:
            shift = float(lam)   # the block kernels add it: no copy of u
        elif lam:
            u = u.copy()
            u[self.plan.diag] += lam
        with self._lock:
            self.factorizations += 1
            self._numeric(u, shift)
            if self.backend != "cholmod" and u.size and self.plan.shape[1] <= DENSE_MAX_N:
                # small systems keep the dense path's pivot test (ratio 1e-14): cheap here
                d = np.abs(self._pivots())
                if d.min() <= 1e-14 * d.max():
                    raise SingularSystem(f"LDL^T pivot ratio {d.min() / d.max():.1e}")
            return _UpperFactor(self, u, shift)

    def _numeric(self, u, shift: float = 0.0) -> None:
        """Factor ``u`` (+ ``shift I``, block only) into the workspace (first call: analyse)."""
        import qdldl

        plan = self.plan
        self._generation += 1
        if self._plan_solver is None:
            self.analyses += 1
            if self.backend == "auto":
                self.backend = ("block" if plan.blocked else
                                "cholmod" if plan.shape[1] >= CHOLMOD_MIN_N
                                and cholmod_available() else "qdldl")
            if self.backend == "block":
                self._plan_solver = _BlockLDL(plan)
                self._plan_solver.numeric(u, shift)  # the plan's analysis: kept if singular
                return
            if self.backend == "cholmod":
                try:
                    self._plan_solver = _Cholmod(plan, u)
                except SingularSystem:
                    self._plan_solver = _Cholmod(plan, plan.structural())  # keep an analysis
                    raise
                return
            try:
                self._plan_solver = qdldl.Solver(plan.upper(u), upper=True)
            except RuntimeError as exc:
                # keep an analysis for the next matrices, then report this one as singular
                self._plan_solver = qdldl.Solver(plan.upper(plan.structural()), upper=True)
                raise SingularSystem(str(exc)) from None
        elif self.backend == "block":
            self._plan_solver.numeric(u, shift)
        elif self.backend == "cholmod":
            self._plan_solver.numeric(u)
        else:
            try:
                self._plan_solver.update(plan.upper(u), upper=True)
            except RuntimeError as exc:
                raise SingularSystem(str(exc)) from None

    def positive_definite(self, u, lam: float = 0.0) -> bool:
        """Whether ``U + lam I`` (upper values ``u``) is positive definite, by inertia.

        Sylvester's law: the signs of the pivots ``D`` of ``L D L^T`` are those of the
        eigenvalues (with CHOLMOD: whether ``L L^T`` exists), exact up to a perturbation of
        the order of the rounding of ``||G||`` (backward stability); a zero pivot counts as
        not definite.
        """
        with self._lock:
            try:
                self.factor_upper(u, lam)
            except SingularSystem:
                return False
            if self.backend == "cholmod":  # L L^T exists: positive definite
                return True
            return bool(np.all(self._pivots() > 0))

    def _pivots(self) -> np.ndarray:
        """The pivots ``D`` of the current ``L D L^T`` (QDLDL or block backend)."""
        if self.backend == "block":
            return self._plan_solver.pivots()
        return self._plan_solver.factors()[1]

    def factor_rows(self, A, d=None, lam: float = 0.0):
        """Factor ``A^T diag(d) A + lam I`` (``d`` default ones); ``solve(rhs)``.  By the plan
        when ``A`` has its pattern, else the product by scipy."""
        if self.plan is not None and self.plan.matches(A):
            return self.factor_upper(self.plan.values(A.data, d), lam)
        if d is not None:
            A = sp.diags(np.sqrt(d)) @ A if sp.issparse(A) else np.sqrt(d)[:, None] * A
        return self.factor(gram(A), lam)

    def factor(self, G, lam: float = 0.0):
        """Factor a given ``G + lam I`` once; ``solve(rhs)`` (residual-checked).  Dense Cholesky
        up to ``DENSE_MAX_N`` or for a dense ``G``, else QDLDL with its own analysis."""
        import qdldl

        self.factorizations += 1
        n = G.shape[0]
        if n <= DENSE_MAX_N or not sp.issparse(G):
            return _DenseFactor(G, lam)
        M = sp.csc_matrix(G)
        if lam:
            M = (M + lam * sp.identity(n, format="csc")).tocsc()
        M.sort_indices()
        self.analyses += 1
        try:
            solver = qdldl.Solver(M)
        except RuntimeError as exc:
            raise SingularSystem(str(exc)) from None
        return _SparseFactor(solver, M)


def NormalFactor(G, lam: float = 0.0):
    """One-off factor of ``G + lam I`` (no symbolic reuse); ``solve(rhs)``."""
    return NormalSolver().factor(G, lam)


# ---------------------------------------------------------------------- the step kernel
class _NormalStep:
    """Factor of (K1): ``step(r) = (A^T A + lam I)^{-1} A^T r``."""

    def __init__(self, A, factor):
        self._A, self._F = A, factor

    def step(self, r):
        return self._F.solve(self._A.T @ r)

    def step_at(self, A, r):
        """``(A_0^T A_0 + lam I)^{-1} A^T r``: this factor with another Jacobian ``A``
        (a chord step)."""
        return self._F.solve(A.T @ r)


class IndefiniteFactor:
    """LU with partial pivoting of a symmetric indefinite matrix (Hachtel's K2, the bounds'
    augmented Fisher matrix): LAPACK's for a dense ``M`` (pivot ratio ``<= 1e-14``: singular),
    SuperLU's (COLAMD) for a sparse one; :class:`SingularSystem` when it fails.
    ``solve(rhs)`` takes one right-hand side or a matrix of them."""

    def __init__(self, M):
        if sp.issparse(M):
            try:
                self._solve = spla.splu(sp.csc_matrix(M), permc_spec="COLAMD").solve
            except RuntimeError as exc:
                raise SingularSystem(str(exc)) from None
            return
        try:
            lu = sla.lu_factor(np.asarray(M, dtype=float), check_finite=True)
        except (sla.LinAlgError, ValueError) as exc:
            raise SingularSystem(str(exc)) from None
        u = np.abs(np.diag(lu[0]))
        if u.size and u.min() <= 1e-14 * u.max():
            raise SingularSystem(f"LU pivot ratio {u.min() / u.max():.1e}")
        self._solve = lambda rhs: sla.lu_solve(lu, rhs, check_finite=False)

    def solve(self, rhs) -> np.ndarray:
        return self._solve(rhs)


class _AugmentedStep:
    """Factor of (K2) (precise rows as constraints); ``step(r)`` as for (K1)."""

    def __init__(self, system, lam):
        s = system
        n = s.n
        # balance the blocks (constraint rows scaled by c = max diag K / max ||J_e row||,
        # nu = c nu'): else the Schur complement J_e K^-1 J_e^T is ~1/||K|| and its pivots
        # look singular to the pivot test
        self._c = c = (s.scale + lam) / s.je_norm
        # c^2 d, without the overflow of c^2 where the weights are scaled by 1e-80 (c 1e154)
        with np.errstate(over="ignore"):  # inf where lam itself is ~1e158: a singular step
            dd = c * c * s.d if math.isfinite(c * c) else c * (c * s.d)
        if s.dense:
            K = np.array(s.G, dtype=float, copy=True)
            K[np.diag_indices(n)] += lam
            Je = c * np.asarray(s.Je)
            M = np.block([[K, Je.T], [Je, -np.diag(dd)]])
        else:
            K = sp.csc_matrix(s.G) + lam * sp.identity(n, format="csc")
            Je = c * sp.csr_matrix(s.Je)
            M = sp.bmat([[K, Je.T], [Je, -sp.diags(dd)]], format="csc")
        self._solve = IndefiniteFactor(M).solve
        self._M, self._s, self._n = M, s, n

    def step(self, r):
        s = self._s
        r = np.asarray(r, dtype=float)
        r_n, r_e = r[~s.precise], r[s.precise] / s.w_e
        rhs = np.concatenate([s.An.T @ r_n + s.gamma * (s.Je.T @ r_e), self._c * r_e])
        sol = _checked(self._solve(rhs), self._M, rhs, "augmented-system")
        return sol[:self._n]


class _QRStep:
    """(K1) by Householder QR of ``[A; sqrt(lam) I]``, its rows in decreasing norm, with
    column pivoting (the row-wise stable order of Cox & Higham, 1998): the step's error
    grows like ``cond(A)``, not like ``cond(A)^2`` as through ``A^T A``.  The dense path
    with dependent precise rows: (K2) loses the step to rounding when precise rows are
    redundant and inconsistent (heavy PMU rows beside down-weighted SCADA: their
    multipliers are ``(w_e / w_n)^2`` times their residuals); ``step(r)`` as for (K1)."""

    def __init__(self, A, lam):
        A = np.asarray(A, dtype=float)
        m, n = A.shape
        M = A if lam == 0.0 else np.vstack([A, math.sqrt(lam) * np.eye(n)])
        if M.shape[0] < n:
            raise SingularSystem(f"{M.shape[0]} rows for {n} unknowns")
        self._order = np.argsort(-np.abs(M).max(axis=1), kind="stable")  # no overflow
        try:
            self._Q, self._R, self._piv = sla.qr(M[self._order], mode="economic",
                                                 pivoting=True, check_finite=True)
        except (sla.LinAlgError, ValueError) as exc:
            raise SingularSystem(str(exc)) from None
        u = np.abs(np.diag(self._R))
        if not u.size or u.min() <= 1e-14 * u.max():
            raise SingularSystem("QR: pivot ratio below 1e-14")
        self._rows, self._n = M.shape[0], n

    def step(self, r):
        rr = np.zeros(self._rows)
        rr[:len(r)] = r
        yp = sla.solve_triangular(self._R, self._Q.T @ rr[self._order], check_finite=False)
        y = np.empty(self._n)
        y[self._piv] = yp
        if not np.all(np.isfinite(y)):
            raise SingularSystem("non-finite QR step")
        return y


def _dependent_rows(Je) -> bool:
    """Whether the precise rows ``J_e`` (dense) are linearly dependent: more rows than
    columns, or a pivot of the column-pivoted QR of ``J_e^T`` below ``1e-3`` of the
    largest.  Then (K2) has multipliers in the null space of ``J_e^T`` (the rows'
    inconsistency, amplified by ``(w_e / w_n)^2``), and the step goes to :class:`_QRStep`.
    Nearly dependent rows count: (K2)'s step error grows like the inverse square of that
    pivot ratio (3e-8 at a ratio of 7e-5, no step at 7e-6 with ``w_e / w_n = 1e6``)."""
    Je = np.asarray(Je, dtype=float)
    m_e, n = Je.shape
    if m_e > n:
        return True
    if m_e == 0:
        return False
    r = np.abs(np.diag(sla.qr(Je.T, mode="r", pivoting=True)[0]))
    return bool(r.size < m_e or r.min() <= 1e-3 * r.max())


class DampedSystem:
    """(K1) at one iterate, for every damping ``lam``: ``factor(lam).step(r)``.

    Parameters
    ----------
    A : ndarray or sparse matrix, shape (m, n)
        The weighted Jacobian (rows scaled by ``w``).
    w : ndarray, shape (m,)
        The weights of the rows.
    normal : NormalSolver
        Keeps the symbolic analysis of the normal path across iterations.
    precise : ndarray of bool, optional
        Rows treated as constraints, eq. (K2) (default :func:`precise_rows` of ``w``).

    Attributes
    ----------
    scale : float
        ``max diag G`` (1 if zero): the scale of adaptive damping.
    """

    def __init__(self, A, w, normal: "NormalSolver", precise=None):
        self.A, self.normal = A, normal
        self.n = A.shape[1]
        self.dense = not sp.issparse(A)
        w = np.asarray(w, dtype=float)
        precise = precise_rows(w) if precise is None else np.asarray(precise, dtype=bool)
        self.precise = precise
        plan = normal.plan if normal.plan is not None and normal.plan.matches(A) else None
        self._plan, self._u, self._G = plan, None, None
        if not precise.any():
            if plan is not None:  # the compiled product on the run's fixed pattern
                self._u = plan.values(A.data)
                diag = self._u[plan.diag]
            else:
                self._G = gram(A)
                diag = self._G.diagonal()
        else:
            self.w_e = w[precise]
            self.gamma = float(np.median(w[~precise])) ** 2
            self.An = A[~precise]
            if self.dense:
                self.Je = A[precise] / self.w_e[:, None]
            else:
                self.Je = sp.diags(1.0 / self.w_e) @ sp.csr_matrix(A)[np.flatnonzero(precise)]
            if plan is not None:  # A_n^T A_n + gamma J_e^T J_e = A^T diag(d) A
                d = np.ones(A.shape[0])
                d[precise] = self.gamma / self.w_e ** 2
                self._G = plan.full(plan.values(A.data, d))
            else:
                self._G = gram(self.An) + self.gamma * gram(self.Je)
                if sp.issparse(self._G):
                    self._G = sp.csc_matrix(self._G)
            self.d = 1.0 / (self.w_e ** 2 - self.gamma)
            norms = (np.linalg.norm(self.Je, axis=1) if self.dense else spla.norm(self.Je, axis=1))
            self.je_norm = float(norms.max()) if norms.size and norms.max() > 0 else 1.0
            self.redundant = self.dense and _dependent_rows(self.Je)
            diag = self._G.diagonal()
        self.scale = float(diag.max()) if diag.size and diag.max() > 0 else 1.0

    @property
    def G(self):
        """``A^T A`` (normal path) or ``A_n^T A_n + gamma J_e^T J_e`` (augmented path)."""
        if self._G is None:
            self._G = self._plan.full(self._u)
        return self._G

    @property
    def augmented(self) -> bool:
        """True when precise rows are handled as constraints (K2)."""
        return bool(self.precise.any())

    def factor(self, lam: float = 0.0):
        """Factor for damping ``lam``; ``.step(r)`` solves the damped problem for ``r``.
        Raises :class:`SingularSystem` when the system is numerically singular."""
        if self.augmented:
            if self.redundant:
                try:
                    return _QRStep(self.A, lam)
                except SingularSystem:  # graded beyond 1e14 (or singular): (K2) decides
                    pass
            return _AugmentedStep(self, lam)
        if self._u is not None:
            return _NormalStep(self.A, self.normal.factor_upper(self._u, lam))
        return _NormalStep(self.A, self.normal.factor(self.G, lam))
