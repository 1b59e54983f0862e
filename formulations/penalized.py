r"""Penalised SDP estimators for noisy data (``"penalized-sdp"``, ``"penalized-sdp-wlav"``).

On noisy data the Shor relaxation's optimum has rank above one (the extra rank fits
the noise).  Madani, Lavaei and Baldick (*Convexification of power flow equations in the
presence of noisy measurements*, IEEE TAC 2019) add a linear rank-promoting term to the
data term; Zhang, Madani and Lavaei (*Conic relaxations for power system state
estimation with line measurements*, IEEE TCNS 2018) use a weighted least-absolute-value
(WLAV) data term, which tolerates gross errors:

.. math::
   \text{WLS:}\quad  \min_{Z \succeq 0,\ Z_{nn} = 1}\ \sum_i w_i^2 \big(\mathrm{tr}(M_i Z) - b_i\big)^2
                    + \eta\, \mathrm{tr}(M_0 Z), \qquad
   \text{WLAV:}\quad \min_{Z \succeq 0,\ Z_{nn} = 1}\ \sum_i w_i \big|\mathrm{tr}(M_i Z) - b_i\big|
                    + \eta\, \mathrm{tr}(M_0 Z).

Choice of ``M_0`` (``M0``, overridable): by default ``"laplacian"``, the Laplacian of the
bus graph on ``v_re`` and on ``v_im`` (:func:`voltage_laplacian`, as in Madani et al.:
``tr(M_0 z z^T) = sum_{(k,j)} |V_k - V_j|^2``); ``"trace"`` is the identity on the state
coordinates and 0 on the homogenising one, ``tr(M_0 Z) = sum_k Z_kk`` -- for PSD ``Z`` the
nuclear norm of the voltage block, the convex surrogate of its rank (Fazel 2002), in the
rank-one case ``sum_k |V_k|^2``.  Either biases the estimate, by an amount of order
``eta / (w^2 |M|^2)``, which the polishing step removes.  Any sparse ``M_0`` on the pattern
of the chordal extension can be passed instead.

``eta`` is a ``cp.Parameter`` expressed relative to the data term: ``eta = penalty * m /
n`` (the data term is about ``m`` at the WLS optimum, the trace about ``n / 2``).  The
problem is posed on the chordal clique decomposition of :mod:`formulations.chordal`
(``sparsity="dense"`` for one dense cone).

:func:`penalized_estimate` solves it, rounds ``Z`` to a point (the clique rounding of
:mod:`formulations.shor`) and polishes that point with a local method: Gauss–Newton to
the local WLS optimum, or, for WLAV, sequential linear programming with a trust region
(:func:`lav_polish`) to the local LAV optimum.  The :class:`PenalizedEstimate` reports how far the relaxation was from rank
one (``rank``, ``rank_ratio = lam_2 / lam_1`` of the worst block) and how far the
polishing moved the point.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

import pmuse_opt
from pmuse_opt.quadratic import QuadraticModel

from ._registry import Formulation, TwinResult, register, solver_options
from .chordal import CliqueTree, clique_tree
from .errors import FormulationError, real_number
from .shor import (ChordalLifting, SDPResult, SDPState, check_sdp_state,
                   local_twin, precise_split, round_blocks)

__all__ = ["PenalizedSDP", "PenalizedWLAVSDP", "PenalizedEstimate", "penalized_estimate",
           "lav_polish", "LAVResult", "voltage_laplacian", "LOSSES", "PENALTIES"]

LOSSES = ("wls", "wlav")

#: built-in penalty matrices ``M0``.
PENALTIES = ("laplacian", "trace")


def voltage_laplacian(model: QuadraticModel) -> sp.csr_matrix:
    r"""``M0 = L ⊕ L ⊕ 0``: the Laplacian of the bus graph on ``v_re`` and on ``v_im``.

    Uses the state convention of :func:`pmuse_opt.build_model`, ``z = (v_re; v_im; 1)``
    (``n = 2N``).  Buses ``k != j`` are adjacent when some form couples one of
    ``v_re,k, v_im,k`` with one of ``v_re,j, v_im,j``.  In the rank-one case
    ``tr(M0 z z^T) = sum_{(k,j)} |V_k - V_j|^2``: small voltage differences across the
    coupled buses, the angle-difference prior of Madani, Lavaei and Baldick.
    """
    if model.n % 2:
        raise FormulationError(f"`M0='laplacian'` needs the state (v_re; v_im) of even length; "
                               f"the model has n = {model.n}")
    N = model.n // 2
    keep = (model.ia < model.n) & (model.ib < model.n) & (model.ia != model.ib)
    a, b = model.ia[keep], model.ib[keep]
    both = sp.csr_matrix((np.ones(a.size), (a, b)), shape=(model.n, model.n))
    both = (both > 0).astype(float)
    A = both[:N, :N].multiply(both[N:, N:])           # v_re,k-v_re,j and v_im,k-v_im,j coupled
    A.setdiag(0)
    A.eliminate_zeros()
    A = ((A + A.T) > 0).astype(float)
    Lb = sp.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    return sp.block_diag([Lb, Lb, sp.csr_matrix((1, 1))], format="csr")


@register
class PenalizedSDP(Formulation):
    """Penalised SDP estimator, WLS data term (Madani–Lavaei–Baldick).

    Parameters
    ----------
    model : QuadraticModel
    penalty : float
        Relative penalty weight; ``eta = penalty * m / n`` (module docstring).  A
        ``cp.Parameter``: change it with :meth:`set_penalty` without recompiling.
    M0 : {"laplacian", "trace"} or scipy.sparse matrix
        Penalty matrix: :func:`voltage_laplacian` (default), the identity on the state
        coordinates, or any symmetric ``(n+1) x (n+1)`` matrix on the chordal pattern.
    tree : CliqueTree, optional
        Clique decomposition (default :func:`~formulations.chordal.clique_tree`).
    rank_tol : float
        Relative eigenvalue threshold of the rank.
    """

    name = "penalized-sdp"
    kind = "problem"
    cone = "SDP"
    loss = "wls"
    equation = ("min sum w^2 (tr(M_i Z) - b_i)^2 + eta tr(M0 Z), Z psd by cliques "
                "(Madani-Lavaei-Baldick)")
    twin_name = "reference local WLS minimum: pmuse_opt.solve(method='curvilinear')"

    def __init__(self, model: QuadraticModel, *, penalty: float = 1e-3, M0="laplacian",
                 tree: CliqueTree | None = None, rank_tol: float = 1e-6):
        super().__init__()
        if not isinstance(model, QuadraticModel):
            raise FormulationError(f"`model` must be a QuadraticModel; got {type(model).__name__}")
        if tree is not None and not isinstance(tree, CliqueTree):
            raise FormulationError(f"`tree` must be a CliqueTree; got {type(tree).__name__}")
        real_number(rank_tol, "rank_tol")
        self.model = model
        self.rank_tol = float(rank_tol)
        if tree is None:
            tree = clique_tree(model)
        else:
            tree.check(model)
        self.lifting = ChordalLifting(model, tree)
        self._c0 = self._penalty_vector(M0)
        self.u = cp.Variable(self.lifting.keys.size, name="Z_chordal")
        self.w = cp.Parameter(model.m, nonneg=True, name="w_scaled")
        self.wb = cp.Parameter(model.m, name="wb_scaled")
        self.eta = cp.Parameter(nonneg=True, name="eta_scaled")
        self.prec = cp.Parameter(model.m, nonneg=True, name="precise")
        self.set_penalty(penalty)

    def set_penalty(self, penalty: float) -> None:
        """Set the relative penalty weight (a parameter update, no recompilation)."""
        self.penalty = real_number(penalty, "penalty", positive=False)

    def _penalty_vector(self, M0) -> np.ndarray:
        """``c0`` with ``tr(M0 Z) = c0 @ u`` over the pattern entries ``u``."""
        L = self.lifting
        n1 = L.n1
        if isinstance(M0, str):
            if M0 not in PENALTIES:
                raise FormulationError(f"`M0` must be one of {PENALTIES} or a sparse matrix; "
                                       f"got {M0!r}")
            if M0 == "trace":
                c0 = np.zeros(L.keys.size)
                diag = np.searchsorted(L.keys, np.arange(n1 - 1) * (n1 + 1))
                c0[diag] = 1.0
                return c0
            M0 = voltage_laplacian(self.model)
        if not sp.issparse(M0) or M0.shape != (n1, n1):
            raise FormulationError(f"`M0` must be a scipy.sparse matrix of shape ({n1}, {n1}); "
                                   f"got {type(M0).__name__} {getattr(M0, 'shape', None)}")
        M0 = sp.coo_matrix(M0)
        if not np.isfinite(M0.data).all():
            k = int(np.flatnonzero(~np.isfinite(M0.data))[0])
            raise FormulationError(f"`M0` must be finite; entry ({M0.row[k]}, {M0.col[k]}) is "
                                   f"{M0.data[k]}")
        if abs(M0 - M0.T).max() > 1e-12 * max(abs(M0).max(), 1.0):
            raise FormulationError("`M0` must be symmetric")
        a, b, v = M0.row.astype(np.int64), M0.col.astype(np.int64), M0.data
        keys = np.minimum(a, b) * n1 + np.maximum(a, b)
        pos = np.searchsorted(L.keys, keys)
        bad = (pos >= L.keys.size) | (L.keys[np.minimum(pos, L.keys.size - 1)] != keys)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise FormulationError(f"`M0` entry ({a[k]}, {b[k]}) is outside the chordal "
                                   "pattern of the measurement graph")
        return np.bincount(pos, weights=v, minlength=L.keys.size)

    def _data_term(self, r):
        return cp.sum_squares(r)

    def _objective_constraints(self):
        L = self.lifting
        h = L.K @ self.u
        r = cp.multiply(self.w, h) - self.wb
        obj = self._data_term(r) + self.eta * (self._c0 @ self.u)
        # precise rows (zero injections) as equalities, out of the data term (precise_split)
        return cp.Minimize(obj), L.blocks(self.u) + [self.u[L.hub] == 1,
                                                     cp.multiply(self.prec, h) == 0]

    def solve(self, state: SDPState, solver: str = "CLARABEL", *, tight: bool = True,
              accept_inaccurate: bool = False, **options) -> SDPResult:
        """Solve the penalised problem; an :class:`SDPResult` whose ``bound`` is the
        penalised optimum (not a bound on the WLS minimum) and ``x`` the rounded point."""
        w = check_sdp_state(state, self.model, f"penalised SDP {self.name!r}")
        mdl = state.model
        m, n = self.model.m, self.model.n
        eta = self.penalty * m / n
        wd, s, self.prec.value = precise_split(w, mdl.b)
        # WLS: objective / s^2 (data term of ||(w/s) h - wb/s||^2); WLAV: objective / s.
        p = 2 if self.loss == "wls" else 1
        self.w.value = wd / s
        self.wb.value = wd * mdl.b / s
        self.eta.value = eta / s**p
        opts = solver_options(solver, "relaxation") if tight else {}
        opts.update(options)
        out = self._run(solver, tight=False, accept_inaccurate=accept_inaccurate, options=opts)
        u = np.asarray(self.u.value, dtype=float)
        x, rank, ratio, lam = round_blocks(self.lifting, u, self.rank_tol)
        r = w * (mdl.b - mdl.evaluate(np.append(x, 1.0)))
        value = out["value"] * s**p
        return SDPResult(bound=value, value=value, Z=self.lifting.sparse_Z(u), eigenvalues=lam,
                         rank=rank, x=x, objective_at_x=float(r @ r), status=out["status"],
                         solver=str(solver).upper(), wall_time=out["wall_time"],
                         solve_time=out["solve_time"], compile_time=out["compile_time"],
                         sparsity="chordal", n_blocks=self.lifting.tree.n_cliques,
                         rank_ratio=float(ratio))

    def twin(self, state: SDPState) -> TwinResult:
        """Reference: the local WLS minimum from ``state.x0`` (curvilinear)."""
        return local_twin(state)


@register
class PenalizedWLAVSDP(PenalizedSDP):
    """Penalised SDP estimator, WLAV data term (Zhang–Madani–Lavaei); robust to gross errors.

    Same parameters as :class:`PenalizedSDP`.  Its twin is the local LAV optimum
    (:func:`lav_polish` from ``state.x0``).
    """

    name = "penalized-sdp-wlav"
    loss = "wlav"
    equation = ("min sum w |tr(M_i Z) - b_i| + eta tr(M0 Z), Z psd by cliques "
                "(Zhang-Madani-Lavaei)")
    twin_name = "reference local LAV minimum: lav_polish (sequential LP, HiGHS)"

    def _data_term(self, r):
        return cp.norm1(r)

    def twin(self, state: SDPState) -> TwinResult:
        """Reference: the local LAV minimum from ``state.x0`` (:func:`lav_polish`)."""
        if not isinstance(state, SDPState) or state.x0 is None:
            raise FormulationError("`state` must be an SDPState with `x0` for the reference "
                                   "solver of 'penalized-sdp-wlav'")
        res = lav_polish(state.model, state.x0, weights=state.weights)
        return TwinResult(value=res.x, objective=res.objective,
                          source="local LAV minimum: lav_polish (sequential LP, HiGHS)",
                          info={"result": res})


@dataclass(frozen=True)
class LAVResult:
    """Result of :func:`lav_polish`.

    Attributes
    ----------
    x : ndarray        the local LAV optimum
    objective : float  ``sum_i w_i |b_i - h_i(x)|``
    success : bool     the last linear program predicted no decrease (stationary point)
    nit : int          linear programs solved
    radius : float     final trust radius
    message : str
    """

    x: np.ndarray
    objective: float
    success: bool
    nit: int
    radius: float
    message: str


def lav_polish(model: QuadraticModel, x0, *, weights, radius: float = 0.1,
               tol: float = 1e-10, max_iter: int = 100) -> LAVResult:
    r"""Local minimum of ``f(x) = sum_i w_i |b_i - h_i(x)|`` by sequential linear programming.

    The iterative-LP LAV estimator (Abur and Celik, *A fast algorithm for the weighted
    least absolute value state estimation*, IEEE TPWRS 1991) with a trust region: at
    ``x`` with weighted residual ``r`` and weighted Jacobian ``J``, HiGHS solves

    .. math:: \min_{d,\ t} \ \sum_i t_i \quad\text{s.t.}\quad -t \le r - J d \le t,
              \quad \|d\|_\infty \le \Delta ,

    the step is accepted when ``f`` decreases and ``Delta`` is doubled or quartered by
    the ratio of actual to predicted decrease.  Stops when the predicted decrease is below
    ``tol (1 + f)``: then ``d = 0`` minimises the linearised objective, the first-order
    condition of a LAV minimum.
    """
    w = model.check_weights(weights)
    x = np.asarray(x0, dtype=float)
    if x.shape != (model.n,):
        raise FormulationError(f"`x0` must have shape ({model.n},); got {x.shape}")
    real_number(radius, "radius")
    real_number(tol, "tol", positive=False)
    if isinstance(max_iter, (bool, np.bool_)) or not isinstance(max_iter, (int, np.integer)) \
            or max_iter < 1:
        raise FormulationError(f"`max_iter` must be a positive integer; got {max_iter!r}")

    def lav(xx):
        return float(np.abs(w * (model.b - model.evaluate(np.append(xx, 1.0)))).sum())

    m, n = model.m, model.n
    f = lav(x)
    c = np.r_[np.zeros(n), np.ones(m)]
    I = sp.identity(m, format="csr")
    delta, message, success, k = float(radius), "iteration limit reached", False, 0
    for k in range(1, int(max_iter) + 1):
        z = np.append(x, 1.0)
        r = w * (model.b - model.evaluate(z))
        J = sp.diags(w) @ model.jacobian(z)
        A = sp.vstack([sp.hstack([-J, -I]), sp.hstack([J, -I])]).tocsc()
        lp = linprog(c, A_ub=A, b_ub=np.r_[-r, r],
                     bounds=[(-delta, delta)] * n + [(0, None)] * m, method="highs")
        if lp.status != 0:
            message = f"linear program failed: {lp.message}"
            break
        pred = f - lp.fun
        if pred <= tol * (1.0 + f):
            message, success = "no predicted decrease: stationary", True
            break
        x_new = x + lp.x[:n]
        f_new = lav(x_new)
        rho = (f - f_new) / pred
        if rho > 0:
            x, f = x_new, f_new
        delta = delta * 2.0 if rho > 0.75 else (delta * 0.25 if rho < 0.25 else delta)
        if delta < 1e-14:
            message = "trust radius underflow"
            break
    return LAVResult(x=x, objective=f, success=success, nit=k, radius=delta, message=message)


@dataclass(frozen=True)
class PenalizedEstimate:
    """A penalised SDP estimate, polished by a local method.

    Attributes
    ----------
    x : ndarray            polished point (local WLS or LAV optimum)
    objective : float      ``||W (b - h(x))||^2`` at ``x`` (WLS units, for every loss)
    lav_objective : float  ``sum_i w_i |b_i - h_i(x)|`` at ``x``
    sdp : SDPResult        the penalised relaxation (its ``x`` is the rounded point)
    polish : SolveResult or LAVResult   the local method's result
    rank, rank_ratio       of the relaxation: 1 and 0 when it was rank one
    rounding_distance : float  ``max |x - sdp.x|``: how far polishing moved the point
    loss, penalty          what was solved
    """

    x: np.ndarray
    objective: float
    lav_objective: float
    sdp: SDPResult
    polish: object
    rank: int
    rank_ratio: float
    rounding_distance: float
    loss: str
    penalty: float


def penalized_estimate(model: QuadraticModel, *, weights, loss: str = "wls",
                       penalty: float | None = None, polish: str | None = None,
                       solver: str = "CLARABEL", form: PenalizedSDP | None = None,
                       accept_inaccurate: bool = False) -> PenalizedEstimate:
    """Penalised SDP estimate of ``model`` and its local polish.

    Parameters
    ----------
    model : QuadraticModel
    weights : array_like
        ``1 / sigma`` per measurement.
    loss : {"wls", "wlav"}
    penalty : float, optional
        Relative penalty weight (see :class:`PenalizedSDP`); default 1e-3, or the
        penalty ``form`` was built with (or last set to) when ``form`` is given.
    polish : {"gauss-newton", "curvilinear", "lav"}, optional
        Local method from the rounded point; default ``"gauss-newton"`` for WLS and
        ``"lav"`` (:func:`lav_polish`) for WLAV.
    form : PenalizedSDP, optional
        A built formulation to re-solve (same forms; avoids recompiling).
    """
    if loss not in LOSSES:
        raise FormulationError(f"`loss` must be one of {LOSSES}; got {loss!r}")
    polish = polish or ("gauss-newton" if loss == "wls" else "lav")
    if polish not in ("gauss-newton", "curvilinear", "lav"):
        raise FormulationError(f"`polish` must be 'gauss-newton', 'curvilinear' or 'lav'; "
                               f"got {polish!r}")
    cls = PenalizedSDP if loss == "wls" else PenalizedWLAVSDP
    if form is None:
        form = cls(model, penalty=1e-3 if penalty is None else penalty)
    elif type(form) is not cls:
        raise FormulationError(f"`form` must be a {cls.__name__} for loss={loss!r}; got "
                               f"{type(form).__name__}")
    elif penalty is not None:
        form.set_penalty(penalty)
    w = model.check_weights(weights)
    sdp = form.solve(SDPState(model, w), solver, accept_inaccurate=accept_inaccurate)
    if polish == "lav":
        loc = lav_polish(model, sdp.x, weights=w)
    else:
        loc = pmuse_opt.solve(model, sdp.x, weights=w, method=polish)
    r = w * (model.b - model.evaluate(np.append(loc.x, 1.0)))
    return PenalizedEstimate(x=loc.x, objective=float(r @ r), lav_objective=float(np.abs(r).sum()),
                             sdp=sdp, polish=loc, rank=sdp.rank, rank_ratio=sdp.rank_ratio,
                             rounding_distance=float(np.max(np.abs(loc.x - sdp.x))),
                             loss=loss, penalty=form.penalty)
