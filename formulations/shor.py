r"""Shor's SDP relaxation of the whole weighted least-squares problem (``"shor-sdp"``).

With ``Z ≈ z z^T`` for ``z = (x; 1)`` and ``h_i(z) = tr(M_i z z^T)`` (eqs. 2–4):

.. math:: \min_{Z \succeq 0,\; Z_{nn} = 1} \Big\| W \big(\mathrm{tr}(M_i Z) - b_i\big)_i \Big\|_2 ,

whose square is the relaxation ``min sum_i w_i^2 (tr(M_i Z) - b_i)^2`` (the norm is posed
instead of its square: same minimisers, and an interior-point solver gets the optimal *Z*
linearly rather than as the square root of its tolerance when the optimum is ~0).
The weights and the weighted targets are ``Parameter`` s (``w / s``, ``w b / s`` with
``s = ||W b||``, an internal scaling), so new data re-solve without recompiling.
Zero injections (precise rows, weights above ``PRECISE_WEIGHT_RATIO`` times the median,
:func:`pmuse_opt.linalg.normal.precise_rows`, with target 0: those of
``synthesize(zero_injection=True)``, weight 1e10) are constraints: the equalities
``tr(M_i Z) = 0``, out of the norm (:func:`precise_split`; in the norm their weights, 1e8
times the others' after the scaling, left Clarabel ``optimal_inaccurate`` or failing on
case14).  The bound is then of the problem with those rows exact.

Because the relaxation minimises over a superset of the rank-one ``Z``,
``bound = value^2 <= min_x ||W (b - h(x))||^2`` — **squared units**, compare with
``SolveResult.cost ** 2``.  The bound is the solver's primal optimum: valid up to its
tolerance (a few 1e-9 relative here).

Two posings of the same relaxation (``sparsity=``):

``"dense"``
    one ``(n+1) x (n+1)`` symmetric variable ``Z``, ``Z ⪰ 0``;
    ``tr(M_i Z) = sum_k vals_k Z[ia_k, ib_k]`` is a sparse ``m x (n+1)^2`` map of
    ``vec(Z)``.  cvxpy hands the solver one dense cone (every entry of ``Z`` appears), so
    the cost grows steeply with ``n`` (case57: about two minutes).
``"chordal"``
    the clique decomposition of :mod:`formulations.chordal`: one variable ``u`` holding
    the entries of ``Z`` on a chordal extension of the measurement graph, and one PSD
    constraint per maximal clique ``C``, ``Z_CC = reshape(P_C u) ⪰ 0`` with ``P_C`` a sparse
    0/1 selection.  The blocks share their overlapping entries through ``u`` itself (no
    overlap equalities are needed); ``tr(M_i Z) = (K u)_i`` with ``K`` sparse ``m x |u|``.
    By Grone's completion theorem the optimum is the dense one.

Rank and rounding: ``rank`` counts eigenvalues above ``rank_tol * lam_1``; in the
chordal posing it is the largest block rank, which is the smallest rank of any PSD
completion (Dancis 1992).  ``rank_ratio = lam_2 / lam_1`` (largest over the blocks) is 0
for a rank-one relaxation and says how far from rank one it is otherwise.  The rank-one
point is ``sqrt(lam_1) v_1`` of ``Z`` (dense), or of each clique block (chordal; every
block holds the homogenising coordinate, whose entry fixes the sign, and a coordinate
held by several blocks takes the mean of its block values), with the homogenising
entry positive.  On exact data ``Z = z z^T`` and both give ``z``.

With SCADA only the solution is unique only up to the rotation ``v -> e^{j theta} v``
(``Z`` may have rank 2); use a PMU phasor or compare modulo rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

import pmuse_opt
from pmuse_opt.linalg.normal import precise_rows
from pmuse_opt.quadratic import QuadraticModel

from ._registry import Formulation, TwinResult, register, solver_options
from .chordal import CliqueTree, clique_tree
from .errors import FormulationError, real_number

__all__ = ["ShorSDP", "SDPState", "SDPResult", "Certificate", "certificate", "SPARSITIES",
           "ChordalLifting", "round_blocks", "precise_split"]

#: the posings of :class:`ShorSDP`.
SPARSITIES = ("dense", "chordal")



@dataclass(frozen=True, eq=False)
class SDPState:
    """The data of one SDP solve: model (forms and targets ``b``), weights and a start
    ``x0`` (used only by the reference solver :meth:`ShorSDP.twin`)."""

    model: QuadraticModel
    weights: np.ndarray
    x0: np.ndarray | None = None


@dataclass(frozen=True)
class SDPResult:
    """Result of a relaxation (Shor SDP, dense or chordal; SOCP; penalised SDP).

    Attributes
    ----------
    bound : float        ``value**2``: lower bound on ``min ||W (b - h(x))||^2`` (for a
                         penalised estimator: its own optimum, not a bound)
    value : float        optimum of the norm objective
    Z : ndarray or scipy.sparse.csr_matrix
                         optimal ``(n+1) x (n+1)`` matrix (dense posing), or its entries on
                         the chordal pattern (sparse posings; the rest is unspecified)
    eigenvalues : ndarray  of ``Z`` (dense) or of its block farthest from rank one, descending
    rank : int           eigenvalues above ``rank_tol * lam_1`` (largest over blocks)
    x : ndarray          rank-one point (length n), usable as ``x0``
    objective_at_x : float  ``||W (b - h(x))||^2`` (an upper bound on the minimum)
    status, solver : str
    wall_time, solve_time, compile_time : float
    sparsity : str       ``"dense"``, ``"chordal"`` or ``"socp"``
    n_blocks : int       number of PSD blocks (second-order cones for ``"socp"``)
    rank_ratio : float   ``lam_2 / lam_1``, largest over the blocks (0: rank one)
    """

    bound: float
    value: float
    Z: object
    eigenvalues: np.ndarray
    rank: int
    x: np.ndarray
    objective_at_x: float
    status: str
    solver: str
    wall_time: float
    solve_time: float
    compile_time: float
    sparsity: str = "dense"
    n_blocks: int = 1
    rank_ratio: float = float("nan")


class ChordalLifting:
    r"""The entries of ``Z`` on a chordal extension, as one vector ``u``, and its maps.

    Built from a :class:`~formulations.chordal.CliqueTree` of ``model``:

    * ``keys`` — sorted ``a (n+1) + b`` (``a <= b``) of the kept entries; ``u[k] = Z[a, b]``;
    * ``K`` — sparse ``m x |u|``: ``(K u)_i = tr(M_i Z)``;
    * ``P`` — sparse 0/1 ``sum_C |C|^2 x |u|``: ``P u`` stacks ``vec(Z_CC)`` (column-major)
      of every clique; ``offsets[c]`` is where clique ``c`` starts;
    * ``hub`` — index in ``u`` of ``Z[n, n]``.

    Shared by the chordal Shor SDP and the penalised estimators.
    """

    def __init__(self, model: QuadraticModel, tree: CliqueTree):
        n1 = model.n + 1
        self.tree = tree
        pa, pb = tree.pattern()
        self.keys = pa * n1 + pb
        self.pa, self.pb = pa, pb
        lo, hi = np.minimum(model.ia, model.ib), np.maximum(model.ia, model.ib)
        cols = np.searchsorted(self.keys, lo * n1 + hi)
        self.K = sp.csr_matrix((model.vals, (model.rows, cols)), shape=(model.m, self.keys.size))
        rows, cols, self.offsets = [], [], []
        off = 0
        for c in tree.cliques:
            k = c.size
            i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")   # (i, j) -> i + j k
            ci, cj = c[i.ravel(order="F")], c[j.ravel(order="F")]
            rows.append(np.arange(off, off + k * k))
            cols.append(np.searchsorted(self.keys, np.minimum(ci, cj) * n1 + np.maximum(ci, cj)))
            self.offsets.append(off)
            off += k * k
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        self.P = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(off, self.keys.size))
        self.hub = int(np.searchsorted(self.keys, (n1 - 1) * n1 + (n1 - 1)))
        self.n1 = n1

    def blocks(self, u_expr):
        """The PSD constraints ``Z_CC ⪰ 0``, one per clique, over the cvxpy vector ``u``."""
        stacked = self.P @ u_expr
        cons = []
        for c, off in zip(self.tree.cliques, self.offsets):
            k = c.size
            cons.append(cp.reshape(stacked[off:off + k * k], (k, k), order="F") >> 0)
        return cons

    def block_values(self, u: np.ndarray) -> list:
        """The clique blocks ``Z_CC`` of a numeric ``u``."""
        stacked = self.P @ u
        return [stacked[off:off + c.size**2].reshape(c.size, c.size, order="F")
                for c, off in zip(self.tree.cliques, self.offsets)]

    def sparse_Z(self, u: np.ndarray) -> sp.csr_matrix:
        """``Z`` on the pattern as a symmetric sparse matrix."""
        off = self.pa != self.pb
        r = np.concatenate([self.pa, self.pb[off]])
        c = np.concatenate([self.pb, self.pa[off]])
        return sp.csr_matrix((np.concatenate([u, u[off]]), (r, c)), shape=(self.n1, self.n1))


def round_blocks(lifting: ChordalLifting, u: np.ndarray, rank_tol: float):
    """Rank-one rounding of the clique blocks of ``u``: ``(x, rank, rank_ratio, eigs)``.

    Each block's ``sqrt(lam_1) v_1`` with its homogenising entry (the last: the hub has
    the largest index) positive; a coordinate held by several blocks takes the mean.
    """
    n1 = lifting.n1
    acc = np.zeros(n1)
    cnt = np.zeros(n1)
    rank, ratio, worst = 0, -1.0, None
    for c, B in zip(lifting.tree.cliques, lifting.block_values(u)):
        lam, U = np.linalg.eigh(0.5 * (B + B.T))
        lam, U = lam[::-1], U[:, ::-1]
        v = U[:, 0] * np.sqrt(max(lam[0], 0.0))
        if v[-1] < 0:
            v = -v
        acc[c] += v
        cnt[c] += 1
        r = lam[1] / lam[0] if lam.size > 1 and lam[0] > 0 else 0.0
        rank = max(rank, int(np.sum(lam > rank_tol * lam[0])) if lam[0] > 0 else 0)
        if r > ratio:
            ratio, worst = r, lam
    z = acc / np.maximum(cnt, 1)
    return z[:-1], rank, max(ratio, 0.0), worst


def _dense_rounding(Z: np.ndarray, rank_tol: float):
    lam, U = np.linalg.eigh(Z)
    lam, U = lam[::-1], U[:, ::-1]
    v = U[:, 0] * np.sqrt(max(lam[0], 0.0))
    if v[-1] < 0:
        v = -v
    rank = int(np.sum(lam > rank_tol * lam[0])) if lam[0] > 0 else 0
    ratio = float(max(lam[1], 0.0) / lam[0]) if lam.size > 1 and lam[0] > 0 else 0.0
    return v[:-1], rank, ratio, lam


def precise_split(w: np.ndarray, b: np.ndarray):
    """``(w_data, s, p)``: the precise rows of zero target (zero injections,
    :func:`~pmuse_opt.linalg.normal.precise_rows` with ``b_i = 0``) out of the data term
    (weight 0 in ``w_data``; ``s = ||w_data b||``, the scaling) and into the equalities
    ``p_i tr(M_i Z) = 0``, posed at the median weight over ``s`` as the other rows
    (``p_i = median(w) / s``; ``0 = 0`` on the other rows): the parameters of every
    relaxation.  Homogeneous, they always hold at ``Z = e_n e_n^T``; a precise row with a
    reading (a noisy PMU at sigma 1e-6) stays in the data term, where equalities could
    contradict each other."""
    pr = precise_rows(w) & (b == 0)
    wd = np.where(pr, 0.0, w)
    s = float(np.linalg.norm(wd * b)) or 1.0
    p = np.where(pr, float(np.median(w)) / s, 0.0)
    return wd, s, p


def check_sdp_state(state, model: QuadraticModel, what: str) -> np.ndarray:
    """Validate an :class:`SDPState` against the forms ``model``; return the weights."""
    if not isinstance(state, SDPState):
        raise FormulationError(f"`state` must be an SDPState; got {type(state).__name__}")
    mdl = state.model
    if not isinstance(mdl, QuadraticModel):
        raise FormulationError(f"`state.model` must be a QuadraticModel; got "
                               f"{type(mdl).__name__}")
    if mdl.n != model.n or mdl.m != model.m or mdl.nnz != model.nnz:
        raise FormulationError(f"`state.model` (n={mdl.n}, m={mdl.m}) does not have the forms "
                               f"this {what} was built for (n={model.n}, m={model.m})")
    if mdl is not model and not all(
            getattr(mdl, k) is getattr(model, k) or np.array_equal(getattr(mdl, k),
                                                                   getattr(model, k))
            for k in ("rows", "ia", "ib", "vals")):
        # same sizes, other forms (e.g. another PMU bus with as many branches, or the
        # rows in another order): the built problem would pair model's forms with
        # state.model's targets and return a number that bounds nothing
        k = int(np.flatnonzero((mdl.rows != model.rows) | (mdl.ia != model.ia)
                               | (mdl.ib != model.ib) | (mdl.vals != model.vals))[0])
        raise FormulationError(f"`state.model` has the sizes (n={mdl.n}, m={mdl.m}) of the "
                               f"model this {what} was built for but other forms (first "
                               f"difference at triplet {k}, measurement {int(mdl.rows[k])}); "
                               "build the formulation for it, or pass model.with_target(b)")
    return model.check_weights(state.weights)


def local_twin(state: SDPState, method: str = "curvilinear") -> TwinResult:
    """The reference of every relaxation: the local WLS minimum from ``state.x0``."""
    if not isinstance(state, SDPState):
        raise FormulationError(f"`state` must be an SDPState; got {type(state).__name__}")
    if state.x0 is None:
        raise FormulationError("`state.x0` is needed by the reference (local) solver of a "
                               "relaxation")
    res = pmuse_opt.solve(state.model, state.x0, weights=state.weights, method=method)
    return TwinResult(value=res.x, objective=float(res.cost**2),
                      source=f"local minimum: pmuse_opt.solve(method={method!r})",
                      info={"result": res})


@register
class ShorSDP(Formulation):
    """Shor's SDP relaxation of ``min ||W (b - h(x))||^2`` over the forms of ``model``.

    Parameters
    ----------
    model : QuadraticModel
        Its forms (triplets) are fixed; ``b`` and the weights are parameters.
    sparsity : {"dense", "chordal"}
        One dense PSD cone, or one per maximal clique of a chordal extension (module
        docstring).  Same optimum.
    rank_tol : float
        Relative eigenvalue threshold for :attr:`SDPResult.rank`.
    tree : CliqueTree, optional
        Clique decomposition to use with ``sparsity="chordal"`` (default
        :func:`formulations.chordal.clique_tree` of ``model``, merged).
    """

    name = "shor-sdp"
    kind = "problem"
    cone = "SDP"
    equation = "(3)-(4) relaxed: Z = z z^T -> Z psd"
    twin_name = ("reference local minimum: pmuse_opt.solve(method='curvilinear'); "
                 "bound <= its cost**2")

    def __init__(self, model: QuadraticModel, *, sparsity: str = "dense",
                 rank_tol: float = 1e-6, tree: CliqueTree | None = None):
        super().__init__()
        if not isinstance(model, QuadraticModel):
            raise FormulationError(f"`model` must be a QuadraticModel; got {type(model).__name__}")
        if sparsity not in SPARSITIES:
            raise FormulationError(f"`sparsity` must be one of {SPARSITIES}; got {sparsity!r}")
        if tree is not None and (not isinstance(tree, CliqueTree) or sparsity != "chordal"):
            raise FormulationError("`tree` must be a CliqueTree and needs sparsity='chordal'; "
                                   f"got {type(tree).__name__} with sparsity={sparsity!r}")
        real_number(rank_tol, "rank_tol")
        self.model = model
        self.sparsity = sparsity
        self.rank_tol = float(rank_tol)
        n1 = model.n + 1
        self.w = cp.Parameter(model.m, nonneg=True, name="w_scaled")
        self.wb = cp.Parameter(model.m, name="wb_scaled")
        self.prec = cp.Parameter(model.m, nonneg=True, name="precise")
        if sparsity == "dense":
            # column-major vec(Z): entry (a, b) is column a + b (n+1); Z and M_i symmetric.
            self._K = sp.csr_matrix((model.vals, (model.rows, model.ia + model.ib * n1)),
                                    shape=(model.m, n1 * n1))
            self.Z = cp.Variable((n1, n1), symmetric=True, name="Z")
            self.lifting = None
        else:
            if tree is None:
                tree = clique_tree(model)
            else:
                tree.check(model)
            self.lifting = ChordalLifting(model, tree)
            self._K = self.lifting.K
            self.u = cp.Variable(self.lifting.keys.size, name="Z_chordal")

    def _measurement_map(self):
        """``(tr(M_i Z))_i`` as a cvxpy expression, and the PSD / homogenising constraints."""
        n = self.model.n
        if self.lifting is None:
            return self._K @ cp.vec(self.Z, order="F"), [self.Z >> 0, self.Z[n, n] == 1]
        return (self._K @ self.u,
                self.lifting.blocks(self.u) + [self.u[self.lifting.hub] == 1])

    def _objective_constraints(self):
        h, cons = self._measurement_map()
        r = cp.multiply(self.w, h) - self.wb
        return cp.Minimize(cp.norm(r, 2)), cons + [cp.multiply(self.prec, h) == 0]

    def _set_parameters(self, state: SDPState) -> tuple[np.ndarray, float]:
        w = check_sdp_state(state, self.model, "SDP")
        wd, s, self.prec.value = precise_split(w, state.model.b)
        self.w.value = wd / s
        self.wb.value = wd * state.model.b / s
        return w, s

    def _rounded(self):
        """``(Z, x, rank, rank_ratio, eigenvalues, n_blocks)`` from the solved variables."""
        if self.lifting is None:
            Z = np.asarray(self.Z.value, dtype=float)
            Z = 0.5 * (Z + Z.T)
            x, rank, ratio, lam = _dense_rounding(Z, self.rank_tol)
            return Z, x, rank, ratio, lam, 1
        u = np.asarray(self.u.value, dtype=float)
        x, rank, ratio, lam = round_blocks(self.lifting, u, self.rank_tol)
        return self.lifting.sparse_Z(u), x, rank, ratio, lam, self.lifting.tree.n_cliques

    def solve(self, state: SDPState, solver: str = "CLARABEL", *, tight: bool = True,
              accept_inaccurate: bool = False, **options) -> SDPResult:
        """Solve the relaxation for the targets ``state.model.b`` and ``state.weights``.

        ``state.model`` must have the same forms as the model this was built for (a
        :meth:`~pmuse_opt.QuadraticModel.with_target` copy is fine).
        """
        w, s = self._set_parameters(state)
        opts = (solver_options(solver, "sdp" if self.lifting is None else "relaxation")
                if tight else {})
        opts.update(options)
        out = self._run(solver, tight=False, accept_inaccurate=accept_inaccurate, options=opts)
        Z, x, rank, ratio, lam, nb = self._rounded()
        mdl = state.model
        r = w * (mdl.b - mdl.evaluate(np.append(x, 1.0)))
        value = out["value"] * s
        return SDPResult(bound=value**2, value=value, Z=Z, eigenvalues=lam, rank=rank, x=x,
                         objective_at_x=float(r @ r), status=out["status"],
                         solver=solver.upper(), wall_time=out["wall_time"],
                         solve_time=out["solve_time"], compile_time=out["compile_time"],
                         sparsity=self.sparsity, n_blocks=nb, rank_ratio=float(ratio))

    def twin(self, state: SDPState) -> TwinResult:
        """Reference: the local minimum from ``state.x0`` (curvilinear); ``bound <= objective``."""
        return local_twin(state)


@dataclass(frozen=True)
class Certificate:
    """SDP lower bound against a local optimum, in squared units ``||W (b - h)||^2``.

    ``gap = local - bound >= 0`` up to solver tolerance; ``rel_gap = gap / local``;
    ``rank`` and ``rank_ratio = lam_2 / lam_1`` say how far the relaxation is from rank
    one (``rank == 1`` with ``gap ~ 0``: the local optimum is global).  ``sdp`` and
    ``local_result`` are the full results.
    """

    bound: float
    local: float
    gap: float
    rel_gap: float
    rank: int
    sdp: SDPResult
    local_result: object
    rank_ratio: float = float("nan")


def certificate(model: QuadraticModel, x0, *, weights, solver: str = "CLARABEL",
                local_method: str = "curvilinear", from_sdp: bool = False,
                accept_inaccurate: bool = False, sparsity: str = "dense") -> Certificate:
    """Solve the Shor SDP and a local method; report bound, local optimum and gap.

    ``from_sdp=True`` starts the local method from the SDP's rank-one point instead of ``x0``;
    ``accept_inaccurate=True`` accepts an ``optimal_inaccurate`` SDP (see ``cert.sdp.status``);
    ``sparsity="chordal"`` poses the SDP by cliques (same bound, much faster at scale).
    ``weights`` are ``1 / sigma`` per measurement, None for ones (as :func:`pmuse_opt.solve`).
    """
    form = ShorSDP(model, sparsity=sparsity)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (model.n,):
        raise FormulationError(f"`x0` must have shape ({model.n},); got {x0.shape}")
    weights = model.check_weights(weights)
    res = form.solve(SDPState(model, weights, x0), solver,
                     accept_inaccurate=accept_inaccurate)
    start = res.x if from_sdp else x0
    loc = pmuse_opt.solve(model, start, weights=weights, method=local_method)
    local = loc.cost**2
    gap = local - res.bound
    return Certificate(bound=res.bound, local=local, gap=gap,
                       rel_gap=gap / local if local > 0 else float("nan"), rank=res.rank,
                       sdp=res, local_result=loc, rank_ratio=res.rank_ratio)
