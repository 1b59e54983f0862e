r"""The step of Algorithm I posed as a convex program, three ways (paper eqs. 5, 6, 8).

Notation (as in :mod:`pmuse_opt.solvers._core`): at the iterate ``x_k``, ``A = A_k`` is the
weighted Jacobian on the free coordinates (``m x n``), ``eps = eps_k = W b - W h(z_k)``
and ``mu = ||W \tilde A||_2``.

============  =====================================================  ======  =====================
name          problem                                                cone    twin
============  =====================================================  ======  =====================
trust-region  ``min ||eps - A y||  s.t. ||y|| <= r``, ``r`` from (6)  SOCP    step (8)
tikhonov      ``min ||eps - A y||^2 + mu ||y||^2``                    QP      step (8)
eq5-literal   ``min ||eps - A y|| + mu ||y||^2``  (5) as printed      SOCP    secular step of (5)
============  =====================================================  ======  =====================

Posing
------
``posing="reduced"`` (default): with ``A = Q R`` (``factor="qr"``) or ``A^T A = R^T R``
(``factor="cholesky"``, Gram matrix; squares the condition number),
``||eps - A y||^2 = ||c - R y||^2 + c_perp^2`` with ``c = Q^T eps`` and
``c_perp^2 = ||eps||^2 - ||c||^2``.  The parameters are ``R`` (``n x n``), ``c``, ``c_perp``
and the scalars below, so the problem size does not depend on ``m``.  For the
non-squared norms ``c_perp`` stays under the norm, ``||(c - R y, c_perp)||``, which is exact.
``posing="direct"``: ``A`` itself is a dense ``m x n`` ``Parameter`` (expensive to
compile for large ``m``; NOTES.md §5).

Internal scaling (stated, because ``A`` has entries ~1e2–1e4 with weights 1/sigma = 100):
the objective is divided by ``alpha = ||eps||`` (``alpha^2`` for the squared one) and the
step is ``y = beta u`` with ``beta = r`` for the trust region (so the ball is
``||u|| <= 1``) and ``beta`` the length of the Cauchy step
``||g||^3 / (g^T (A^T A + mu I) g)``, ``g = A^T eps``, otherwise.  All scalings are
folded into single parameters (``P = R beta / alpha``, ``d = sqrt(mu) beta / alpha``,
``e = mu beta^2 / alpha``) so that no product of two parameters appears (DPP).  Results
(``y``, objective) are returned in the original units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from pmuse_opt.solvers._core import Problem
from pmuse_opt.solvers.paper import step_svd
from pmuse_opt.solvers.paper_eq5 import eq5_step_svd

from ._registry import Formulation, register
from .errors import FormulationError

__all__ = ["StepState", "StepResult", "StepFormulation", "TrustRegion", "Tikhonov",
           "Eq5Literal", "POSINGS", "FACTORS", "deviation"]

POSINGS = ("reduced", "direct")
FACTORS = ("qr", "cholesky")


@dataclass(frozen=True, eq=False)
class StepState:
    """``(A_k, eps_k, mu)`` at one iterate of Algorithm I.

    Attributes
    ----------
    A : sparse matrix or ndarray, shape (m, n)
    eps : ndarray, shape (m,)
    mu : float
        Damping ``||W \\tilde A||_2`` (> 0).
    """

    A: object
    eps: np.ndarray
    mu: float
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        A = self.A
        if not (sp.issparse(A) or isinstance(A, np.ndarray)) or A.ndim != 2:
            raise FormulationError(f"`A` must be a 2-D array or sparse matrix; got {type(A).__name__}")
        eps = np.asarray(self.eps, dtype=float)
        if eps.shape != (A.shape[0],):
            raise FormulationError(f"`eps` must have one entry per row of `A` ({A.shape[0]}); "
                                   f"got shape {eps.shape}")
        if not (np.isfinite(self.mu) and self.mu > 0):
            raise FormulationError(f"`mu` must be positive and finite; got {self.mu}")
        object.__setattr__(self, "eps", eps)
        object.__setattr__(self, "mu", float(self.mu))

    @classmethod
    def from_problem(cls, problem: Problem, xf) -> "StepState":
        """The state of ``problem`` (a :class:`pmuse_opt.solvers._core.Problem`) at ``xf``."""
        return cls(problem.jacobian(xf), problem.residual(xf), problem.mu)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.A.shape)

    @cached_property
    def dense(self) -> np.ndarray:
        return self.A.toarray() if sp.issparse(self.A) else np.asarray(self.A, dtype=float)

    @cached_property
    def eps_norm(self) -> float:
        return float(np.linalg.norm(self.eps))

    def reduced(self, factor: str = "qr"):
        """``(R, c, c_perp)`` with ``||eps - A y||^2 = ||c - R y||^2 + c_perp^2``."""
        if factor not in FACTORS:
            raise FormulationError(f"`factor` must be one of {FACTORS}; got {factor!r}")
        if factor not in self._cache:
            if factor == "qr":
                Q, R = np.linalg.qr(self.dense, mode="reduced")
                c = Q.T @ self.eps
            else:
                G = (self.A.T @ self.A)
                G = G.toarray() if sp.issparse(G) else np.asarray(G)
                try:
                    L = np.linalg.cholesky(G)
                except np.linalg.LinAlgError:
                    raise FormulationError("factor='cholesky': A^T A is not positive definite "
                                           "(rank-deficient Jacobian); use factor='qr'") from None
                R = L.T
                c = sla.solve_triangular(L, self.A.T @ self.eps, lower=True)
            c_perp = np.sqrt(max(self.eps_norm**2 - float(c @ c), 0.0))
            self._cache[factor] = (R, c, c_perp)
        return self._cache[factor]

    @cached_property
    def radius(self) -> float:
        """The radius of (6): ``sqrt(sum_j [s_j (u_j^T eps) / (s_j^2 + mu)]^2)``.

        Computed from the SVD of the QR factor ``R`` (same singular values; ``U^T eps =
        U_R^T Q^T eps``).
        """
        R, c, _ = self.reduced("qr")
        U, s, _ = np.linalg.svd(R)
        return float(np.linalg.norm(s * (U.T @ c) / (s**2 + self.mu)))

    def cauchy_length(self, lam: float) -> float:
        """``||g||^3 / (g^T (A^T A + lam I) g)``, ``g = A^T eps`` (a step-length scale)."""
        g = self.A.T @ self.eps
        gg = float(g @ g)
        if gg == 0.0:
            return 1.0
        Ag = self.A @ g
        return gg**1.5 / (float(Ag @ Ag) + lam * gg)


@dataclass(frozen=True)
class StepResult:
    """One solve of a step formulation (original units).

    Attributes
    ----------
    y : ndarray              the step
    objective : float        the formulation's objective at ``y`` as the solver reports it
    formulation, solver, posing, status : str
    wall_time : float        seconds in ``cp.Problem.solve`` (compilation included)
    solve_time : float       seconds inside the solver
    compile_time : float     cvxpy's compilation time of this call (small on DPP re-solves)
    num_iters : int or None
    first_solve : bool       True on the call that compiled the problem
    """

    y: np.ndarray
    objective: float
    formulation: str
    solver: str
    posing: str
    status: str
    wall_time: float
    solve_time: float
    compile_time: float
    num_iters: int | None
    first_solve: bool


def deviation(y, twin) -> tuple[float, float]:
    """``(max |y - twin|, ||y - twin||_2 / ||twin||_2)`` (relative is inf if twin = 0 != y)."""
    y, twin = np.asarray(y), np.asarray(twin)
    d = y - twin
    ab = float(np.max(np.abs(d))) if d.size else 0.0
    tn = float(np.linalg.norm(twin))
    rel = float(np.linalg.norm(d)) / tn if tn > 0 else (0.0 if ab == 0 else float("inf"))
    return ab, rel


class StepFormulation(Formulation):
    """Common part of the step formulations.

    Parameters
    ----------
    n : int
        Number of free unknowns (columns of ``A``).
    m : int, optional
        Rows of ``A``; required for ``posing="direct"``.
    posing : {"reduced", "direct"}
    factor : {"qr", "cholesky"}
        Reduction of ``A`` used by ``posing="reduced"``.
    """

    kind = "step"

    def __init__(self, n: int, m: int | None = None, *, posing: str = "reduced",
                 factor: str = "qr"):
        super().__init__()
        if posing not in POSINGS:
            raise FormulationError(f"`posing` must be one of {POSINGS}; got {posing!r}")
        if factor not in FACTORS:
            raise FormulationError(f"`factor` must be one of {FACTORS}; got {factor!r}")
        n = int(n)
        if n < 1:
            raise FormulationError(f"`n` must be a positive integer; got {n}")
        if posing == "direct":
            if m is None or int(m) < 1:
                raise FormulationError(f"posing='direct' needs the number of rows `m`; got {m!r}")
            rows = int(m)
        else:
            rows = n
        self.n, self.m, self.posing, self.factor = n, (None if m is None else int(m)), posing, factor
        self.P = cp.Parameter((rows, n), name="P")           # R beta/alpha (or A beta/alpha)
        self.c = cp.Parameter(rows, name="c")                # Q^T eps / alpha (or eps / alpha)
        self.c_perp = cp.Parameter(nonneg=True, name="c_perp")
        self.u = cp.Variable(n, name="u")                    # y = beta u
        self._beta = 1.0
        self._alpha = 1.0

    @classmethod
    def for_state(cls, state: StepState, **kw) -> "StepFormulation":
        """Build sized for ``state`` (passes ``m`` for the direct posing)."""
        m, n = state.shape
        return cls(n, m, **kw)

    def _check_state(self, state: StepState):
        if not isinstance(state, StepState):
            raise FormulationError(f"`state` must be a StepState; got {type(state).__name__}")
        m, n = state.shape
        if n != self.n or (self.posing == "direct" and m != self.m):
            want = f"(m={self.m}, n={self.n})" if self.posing == "direct" else f"n={self.n} columns"
            raise FormulationError(f"`state` has A of shape {state.shape}; formulation "
                                   f"{self.name!r} was built for {want}")

    def _set_data(self, state: StepState, beta: float):
        alpha = state.eps_norm if state.eps_norm > 0 else 1.0
        if self.posing == "reduced":
            R, c, c_perp = state.reduced(self.factor)
        else:
            R, c, c_perp = state.dense, state.eps, 0.0
        self.P.value = R * (beta / alpha)
        self.c.value = c / alpha
        self.c_perp.value = c_perp / alpha
        self._alpha, self._beta = alpha, beta
        return alpha

    def _beta_for(self, state: StepState) -> float:  # overridden by the trust region
        return state.cauchy_length(state.mu)

    def _scalars(self, state: StepState, alpha: float, beta: float):  # pragma: no cover
        pass

    def _value_scale(self, alpha: float) -> float:
        return alpha

    def solve(self, state: StepState, solver: str = "CLARABEL", *, tight: bool = True,
              accept_inaccurate: bool = False, **options) -> StepResult:
        """Set the parameters from ``state`` and solve.

        Parameters
        ----------
        state : StepState
        solver : str
            One of :meth:`solvers` (``"CLARABEL"``, ``"SCS"``; ``"OSQP"`` for QPs).
        tight : bool
            Use :data:`~formulations._registry.TIGHT_OPTIONS` (default) or the solver's
            defaults.
        accept_inaccurate : bool
            Return an ``optimal_inaccurate`` solution (its ``status`` says so) instead of
            raising :class:`FormulationError`.
        **options
            Extra solver settings (override the tight ones).
        """
        self._check_state(state)
        beta = self._beta_for(state)
        if not (np.isfinite(beta) and beta > 0):
            beta = 1.0
        alpha = self._set_data(state, beta)
        self._scalars(state, alpha, beta)
        out = self._run(solver, tight=tight, accept_inaccurate=accept_inaccurate, options=options)
        y = beta * np.asarray(self.u.value, dtype=float)
        return StepResult(y=y, objective=out["value"] * self._value_scale(alpha),
                          formulation=self.name, solver=solver.upper(), posing=self.posing,
                          status=out["status"], wall_time=out["wall_time"],
                          solve_time=out["solve_time"], compile_time=out["compile_time"],
                          num_iters=out["num_iters"], first_solve=out["first_solve"])


def _residual_norm(form: StepFormulation):
    """``||(c - P u, c_perp)||_2`` = ``||eps - A y|| / alpha`` (exact in both posings)."""
    return cp.norm(cp.hstack([form.c - form.P @ form.u, cp.reshape(form.c_perp, (1,), order="F")]), 2)


@register
class TrustRegion(StepFormulation):
    """Eq. (6): ``min ||eps - A y||_2  s.t.  ||y||_2 <= r``, ``r`` the radius printed in (6).

    By trust-region duality its solution is step (8) (the multiplier of the ball is
    ``mu``; NOTES.md §3), which is the twin.  The radius can be overridden with
    ``radius=`` in :meth:`solve` (any ``r``: the twin is then no longer (8)).
    """

    name = "trust-region"
    cone = "SOCP"
    equation = "(6)"
    twin_name = "step (8): pmuse_opt.solvers.paper.step_svd"

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self._radius = None

    def _objective_constraints(self):
        return cp.Minimize(_residual_norm(self)), [cp.norm(self.u, 2) <= 1]

    def _beta_for(self, state):
        return state.radius if self._radius is None else self._radius

    def solve(self, state, solver="CLARABEL", *, radius: float | None = None, **kw):
        if radius is not None and not (np.isfinite(radius) and radius > 0):
            raise FormulationError(f"`radius` must be positive and finite; got {radius}")
        self._radius = radius
        try:
            return super().solve(state, solver, **kw)
        finally:
            self._radius = None

    def twin(self, state: StepState) -> np.ndarray:
        return step_svd(state.A, state.eps, state.mu)[0]


@register
class Tikhonov(StepFormulation):
    """``min ||eps - A y||^2 + mu ||y||^2`` (a QP), whose minimiser is step (8)."""

    name = "tikhonov"
    cone = "QP"
    equation = "(8) as the Tikhonov problem it solves"
    twin_name = "step (8): pmuse_opt.solvers.paper.step_svd"

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.d = cp.Parameter(nonneg=True, name="sqrt_mu_scaled")

    def _objective_constraints(self):
        obj = (cp.sum_squares(self.c - self.P @ self.u) + cp.sum_squares(self.d * self.u)
               + cp.square(self.c_perp))
        return cp.Minimize(obj), []

    def _scalars(self, state, alpha, beta):
        self.d.value = np.sqrt(state.mu) * beta / alpha

    def _value_scale(self, alpha):
        return alpha**2

    def twin(self, state: StepState) -> np.ndarray:
        return step_svd(state.A, state.eps, state.mu)[0]


@register
class Eq5Literal(StepFormulation):
    """Problem (5) exactly as printed: ``min ||eps - A y||_2 + mu ||y||_2^2`` (SOCP).

    The twin is the secular-equation minimiser of ``method="paper-eq5"``.
    """

    name = "eq5-literal"
    cone = "SOCP"
    equation = "(5)"
    twin_name = "secular step of (5): pmuse_opt.solvers.paper_eq5.eq5_step_svd"

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.e = cp.Parameter(nonneg=True, name="mu_scaled")

    def _objective_constraints(self):
        return cp.Minimize(_residual_norm(self) + self.e * cp.sum_squares(self.u)), []

    def _scalars(self, state, alpha, beta):
        self.e.value = state.mu * beta**2 / alpha

    def twin(self, state: StepState) -> np.ndarray:
        return eq5_step_svd(state.A, state.eps, state.mu)[0]
