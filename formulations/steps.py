r"""The step of Algorithm I posed as a convex program, three ways (paper eqs. 5, 6, 8).

Notation (as in :mod:`pmuse_opt.solvers`): at the iterate ``x_k``, ``A = A_k`` is the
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
``c_perp = ||eps - Q c||`` (``||eps - A R^{-1} c||`` for Cholesky).  The parameters are
``R`` (``n x n``), ``c``, ``c_perp`` and the scalars below, so the problem size does not
depend on ``m``.  For the non-squared norms ``c_perp`` stays under the norm,
``||(c - R y, c_perp)||``, which is exact.
``posing="direct"``: ``A`` itself is a dense ``m x n`` ``Parameter`` (its compilation grows
with ``m``: ``benchmarks/formulations_dpp.py`` times both posings).

Scaling (stated, because ``A`` has entries ~1e2–1e4 with weights 1/sigma = 100):
the objective is divided by ``alpha = ||eps||`` (``3 ||eps||`` for (5), see
:class:`Eq5Literal`; the Tikhonov QP's by ``alpha^2``, its value at the Cauchy step, at
most ``||eps||^2``) and the step is ``y = beta u`` with ``beta = r`` for the
trust region (so the ball is ``||u|| <= 1``), the length of the Cauchy step
``||g||^3 / (g^T (A^T A + mu I) g)``, ``g = A^T eps``, for the Tikhonov QP, and for (5) the
length of the Tikhonov step ``(A^T A + lam I)^{-1} A^T eps`` with ``lam = 2 mu ||eps||``
(the multiplier of (5) is ``2 mu ||eps - A y|| <= lam``; the Cauchy length can be much
shorter than the step of (5), and ``benchmarks/clarabel_accuracy.py`` compares both).  All
scalings are folded into single parameters (``P = R beta / alpha``, ``d = sqrt(mu) beta /
alpha``, ``e = mu beta^2 / alpha``) so that no product of two parameters appears (DPP).
Results (``y``, objective) are returned in the original units.

Second-order cones
------------------
Each Euclidean norm of the SOCPs, ``||v||_2`` with ``v`` of length ``L``, is posed as a
binary tree of ``L - 1`` three-dimensional cones ``t_j >= ||(a_j, b_j)||_2`` whose root
is ``||v||_2`` (exact: ``||(a, b, c, d)|| = ||(||(a, b)||, ||(c, d)||)||``), all in one
cvxpy ``SOC`` constraint.  With one ``(L+1)``-dimensional cone per norm, Clarabel's
primal residual grows from ~1e-11 to ~1e-5 in its last iterations while the gap still
falls (``benchmarks/clarabel_accuracy.py --log``), so below a gap of ~1e-12 its
full-accuracy test is never met (``optimal_inaccurate``, 1e-6–1e-5 relative deviation at
the previous settings); with 3-cones it reaches the tolerances of
:data:`~formulations._registry.TIGHT_OPTIONS` with status ``optimal``
(``benchmarks/clarabel_accuracy.py``; table in ``docs/formulations.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from pmuse_opt.solvers import Problem, eq5_step_svd, step_svd

from ._registry import Formulation, TwinResult, register
from .errors import FormulationError, real_number

__all__ = ["StepState", "StepResult", "StepFormulation", "TrustRegion", "Tikhonov",
           "Eq5Literal", "POSINGS", "FACTORS", "CONES", "deviation"]

POSINGS = ("reduced", "direct")
FACTORS = ("qr", "cholesky")
#: how a Euclidean norm of an SOCP is posed: a tree of 3-dim cones (default) or one cone.
CONES = ("tree", "single")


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
        for what, arr in (("A", A.data if sp.issparse(A) else A), ("eps", np.asarray(self.eps))):
            if arr.dtype.kind not in "biuf":   # a complex one lost its imaginary part
                raise FormulationError(f"`{what}` must hold real numbers; got dtype {arr.dtype}")
        eps = np.asarray(self.eps, dtype=float)
        if eps.shape != (A.shape[0],):
            raise FormulationError(f"`eps` must have one entry per row of `A` ({A.shape[0]}); "
                                   f"got shape {eps.shape}")
        if not np.isfinite(eps).all():
            raise FormulationError(f"`eps` must be finite; entry {int(np.flatnonzero(~np.isfinite(eps))[0])} "
                                   "is not")
        data = A.data if sp.issparse(A) else A
        if not np.isfinite(data).all():
            raise FormulationError("`A` must be finite; it holds NaN or inf")
        object.__setattr__(self, "eps", eps)
        object.__setattr__(self, "mu", real_number(self.mu, "mu"))

    @classmethod
    def from_problem(cls, problem: Problem, xf) -> "StepState":
        """The state of ``problem`` (a :class:`pmuse_opt.solvers.Problem`) at the free
        coordinates ``xf``."""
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
                perp = self.eps - Q @ c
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
                perp = self.eps - self.A @ sla.solve_triangular(R, c)
            # the residual's norm itself: ||eps||^2 - ||c||^2 cancels where the fit takes
            # almost all of ||eps|| (zero injections at the flat start gave 39.2 for 34.8 on
            # case14, 0 for 30.9 on case9)
            c_perp = float(np.linalg.norm(perp))
            if R.shape[0] < R.shape[1]:    # fewer rows than unknowns: R is m x n, pad to n x n
                pad = R.shape[1] - R.shape[0]
                R, c = np.vstack([R, np.zeros((pad, R.shape[1]))]), np.r_[c, np.zeros(pad)]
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

    def tikhonov_length(self, lam: float) -> float:
        """``||(A^T A + lam I)^{-1} A^T eps||``, from the QR factor: ``(R^T R + lam I) y = R^T c``."""
        R, c, _ = self.reduced("qr")
        n = R.shape[1]
        return float(np.linalg.norm(np.linalg.solve(R.T @ R + lam * np.eye(n), R.T @ c)))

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
    """``(max |y - twin|, ||y - twin||_2 / ||twin||_2)`` (relative is inf if twin = 0 != y).

    ``y`` and ``twin`` are arrays, :class:`StepResult` s or :class:`TwinResult` s (their
    ``y`` / ``value`` is compared).
    """
    y = y.y if isinstance(y, StepResult) else y
    twin = twin.value if isinstance(twin, TwinResult) else twin
    y, twin = np.asarray(y, dtype=float), np.asarray(twin, dtype=float)
    if y.shape != twin.shape:
        raise FormulationError(f"`y` has shape {y.shape} but `twin` has shape {twin.shape}")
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
    cones : {"tree", "single"}
        Each norm of an SOCP as a tree of 3-dimensional cones (default; see the module
        docstring) or as one cone of its full dimension.  Ignored by the QP.
    """

    kind = "step"
    #: the objective is divided by ``objective_divisor * ||eps||`` (see the module docstring).
    objective_divisor: float = 1.0

    def __init__(self, n: int, m: int | None = None, *, posing: str = "reduced",
                 factor: str = "qr", cones: str = "tree"):
        super().__init__()
        if posing not in POSINGS:
            raise FormulationError(f"`posing` must be one of {POSINGS}; got {posing!r}")
        if factor not in FACTORS:
            raise FormulationError(f"`factor` must be one of {FACTORS}; got {factor!r}")
        if cones not in CONES:
            raise FormulationError(f"`cones` must be one of {CONES}; got {cones!r}")
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
            raise FormulationError(f"`n` must be a positive integer; got {n!r}")
        n = int(n)
        if posing == "direct":
            if isinstance(m, (bool, np.bool_)) or not isinstance(m, (int, np.integer)) \
                    or m < 1:
                raise FormulationError(f"posing='direct' needs the number of rows `m`; got {m!r}")
            rows = int(m)
        else:
            rows = n
        self.n, self.m, self.posing, self.factor = n, (None if m is None else int(m)), posing, factor
        self.cones = cones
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

    def _alpha_for(self, state: StepState, beta: float) -> float:  # overridden by Tikhonov
        return (state.eps_norm if state.eps_norm > 0 else 1.0) * self.objective_divisor

    def _set_data(self, state: StepState, beta: float):
        alpha = self._alpha_for(state, beta)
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


def _norm_tree(v, pairs: list) -> cp.Expression:
    """Root ``t`` of a binary tree of 3-cones with ``t >= ||v||_2``; appends ``(t_level, X_level)``.

    Level ``k`` pairs the entries of ``v_k`` (zero-padded to even length) as the columns of
    ``X_k`` (``2 x L_k/2``) and bounds each column by ``t_k``; ``v_{k+1} = t_k``.
    """
    while v.shape[0] > 1:
        if v.shape[0] % 2:
            v = cp.hstack([v, np.zeros(1)])
        L = v.shape[0]
        t = cp.Variable(L // 2)
        pairs.append((t, cp.vstack([v[0:L:2], v[1:L:2]])))
        v = t
    return v[0]


class _Norms:
    """Collects the norms of one problem and emits their cone constraint(s)."""

    def __init__(self, cones: str):
        self.cones, self.pairs, self.single = cones, [], []

    def norm(self, v) -> cp.Expression:
        """An expression equal to ``||v||_2`` at the optimum (an epigraph variable)."""
        if self.cones == "tree":
            return _norm_tree(v, self.pairs)
        t = cp.Variable()
        self.single.append(cp.SOC(t, v))
        return t

    def constraints(self) -> list:
        if not self.pairs:
            return self.single
        # one SOC object for every 3-cone: cvxpy restructures each SOC constraint of a
        # parametrised problem with a product over the whole parameter tensor.
        return self.single + [cp.SOC(cp.hstack([t for t, _ in self.pairs]),
                                     cp.hstack([X for _, X in self.pairs]), axis=0)]


def _residual(form: StepFormulation):
    """``(c - P u, c_perp)``: its norm is ``||eps - A y|| / alpha`` (exact in both posings)."""
    return cp.hstack([form.c - form.P @ form.u, cp.reshape(form.c_perp, (1,), order="F")])


def _step8_twin(state: StepState, source: str) -> TwinResult:
    y, s = step_svd(state.A, state.eps, state.mu)
    return TwinResult(value=y, objective=float("nan"), source=source,
                      info={"singular_values": s})


@register
class TrustRegion(StepFormulation):
    """Eq. (6): ``min ||eps - A y||_2  s.t.  ||y||_2 <= r``, ``r`` the radius printed in (6).

    Its solution is step (8): (8) minimises ``||eps - A y||^2 + mu ||y||^2``, so it
    minimises ``||eps - A y||`` over ``||y|| <= ||y_(8)||`` (trust-region duality with
    multiplier ``mu``; Nocedal & Wright, *Numerical Optimization*, Thm. 4.1), and the
    radius printed in (6) is ``||y_(8)||``.  That is the twin.  The radius can be
    overridden with ``radius=`` in :meth:`solve` (any ``r``: the twin is then no longer (8)).
    """

    name = "trust-region"
    cone = "SOCP"
    equation = "(6)"
    twin_name = "step (8): pmuse_opt.solvers.step_svd"

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self._radius = None

    def _objective_constraints(self):
        norms = _Norms(self.cones)
        obj = norms.norm(_residual(self))
        ball = norms.norm(self.u) <= 1
        return cp.Minimize(obj), [ball] + norms.constraints()

    def _beta_for(self, state):
        return state.radius if self._radius is None else self._radius

    def solve(self, state, solver="CLARABEL", *, radius: float | None = None, **kw):
        if radius is not None:
            radius = real_number(radius, "radius")
        self._radius = radius
        try:
            return super().solve(state, solver, **kw)
        finally:
            self._radius = None

    def twin(self, state: StepState) -> TwinResult:
        """Step (8) by the SVD of ``A``; objective ``||eps - A y||`` there."""
        tw = _step8_twin(state, self.twin_name)
        obj = float(np.linalg.norm(state.eps - state.A @ tw.value))
        return TwinResult(tw.value, obj, tw.source, tw.info)


@register
class Tikhonov(StepFormulation):
    """``min ||eps - A y||^2 + mu ||y||^2`` (a QP), whose minimiser is step (8)."""

    name = "tikhonov"
    cone = "QP"
    equation = "(8) as the Tikhonov problem it solves"
    twin_name = "step (8): pmuse_opt.solvers.step_svd"

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.d = cp.Parameter(nonneg=True, name="sqrt_mu_scaled")

    def _objective_constraints(self):
        obj = (cp.sum_squares(self.c - self.P @ self.u) + cp.sum_squares(self.d * self.u)
               + cp.square(self.c_perp))
        return cp.Minimize(obj), []

    def _alpha_for(self, state, beta):
        # sqrt of the objective at the Cauchy step y_C = beta g / ||g|| (>= the optimum):
        # where the step fits almost all of ||eps|| (zero-injection rows of weight 1e10 at
        # the flat start: optimum 6e-12 ||eps||^2) a division by ||eps||^2 left the optimum
        # below the solvers' tolerances and they ended `optimal` 59-135 % off the step.
        g = state.A.T @ state.eps
        gn = float(np.linalg.norm(g))
        f0 = state.eps_norm ** 2
        if gn > 0:
            Ay = state.A @ (g * (beta / gn))
            f_c = float(np.linalg.norm(state.eps - Ay) ** 2) + state.mu * beta ** 2
            if np.isfinite(f_c) and 0 < f_c < f0:
                return float(np.sqrt(f_c))
        return state.eps_norm if f0 > 0 else 1.0

    def _scalars(self, state, alpha, beta):
        self.d.value = np.sqrt(state.mu) * beta / alpha

    def _value_scale(self, alpha):
        return alpha**2

    def twin(self, state: StepState) -> TwinResult:
        """Step (8) by the SVD of ``A``; objective ``||eps - A y||^2 + mu ||y||^2`` there."""
        tw = _step8_twin(state, self.twin_name)
        y = tw.value
        obj = float(np.linalg.norm(state.eps - state.A @ y) ** 2 + state.mu * (y @ y))
        return TwinResult(y, obj, tw.source, tw.info)


@register
class Eq5Literal(StepFormulation):
    """Problem (5) exactly as printed: ``min ||eps - A y||_2 + mu ||y||_2^2`` (SOCP).

    The twin is the secular-equation minimiser of ``method="paper-eq5"``.
    """

    name = "eq5-literal"
    cone = "SOCP"
    equation = "(5)"
    twin_name = "secular step of (5): pmuse_opt.solvers.eq5_step_svd"
    # Its optimal value (/ ||eps||) is ~1 and, when the step barely reduces ||eps|| (case118),
    # Clarabel's duality gap stalls just above the 3e-14 of TIGHT_OPTIONS: divided by 3, all
    # solves of benchmarks/clarabel_accuracy.py end optimal (docs/formulations.md).
    objective_divisor = 3.0

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.e = cp.Parameter(nonneg=True, name="mu_scaled")

    def _objective_constraints(self):
        norms = _Norms(self.cones)
        obj = norms.norm(_residual(self)) + self.e * cp.sum_squares(self.u)
        return cp.Minimize(obj), norms.constraints()

    def _beta_for(self, state):
        # The minimiser of (5) is a Tikhonov step with multiplier 2 mu ||eps - A y|| <=
        # 2 mu ||eps||; the Tikhonov step with that upper bound is the scale of the step
        # (within a factor ||eps|| / ||eps - A y|| of its length).
        return state.tikhonov_length(2.0 * state.mu * state.eps_norm)

    def _scalars(self, state, alpha, beta):
        self.e.value = state.mu * beta**2 / alpha

    def twin(self, state: StepState) -> TwinResult:
        """The secular-equation minimiser of (5); objective ``||eps - A y|| + mu ||y||^2``."""
        y, lam = eq5_step_svd(state.A, state.eps, state.mu)
        obj = float(np.linalg.norm(state.eps - state.A @ y) + state.mu * (y @ y))
        return TwinResult(y, obj, self.twin_name, {"multiplier": float(lam)})
