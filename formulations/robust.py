r"""Robust steps posed in cvxpy: the LAV step (an LP) and the Huber step (a QP).

Notation as in :mod:`formulations.steps`: at an iterate, ``A`` is the weighted Jacobian
(``m x n``) and ``eps`` the weighted residual (units of sigma).

===========  =========================================================  ====  ==========================
name         problem                                                    cone  twin
===========  =========================================================  ====  ==========================
lav-step     ``min ||eps - A y||_1  s.t. ||y||_inf <= Delta``           LP    HiGHS LP (``lav_step``)
huber-step   ``min sum_i h_c(eps_i - (A y)_i)``, ``cp.huber`` (= 2 h_c)  QP    finite Newton (``huber_step``)
===========  =========================================================  ====  ==========================

The LP is one iteration of :func:`pmuse_opt.solvers.lav.solve_lav` and the QP the
linearised problem whose minimiser the Huber IRLS iteration approaches; the twins are
the native routines of those modules (HiGHS through highspy, and a finite Newton method),
independent of cvxpy.  Neither norm is invariant under an orthogonal change of the rows,
so there is no reduced (QR) posing: ``A`` is a dense ``m x n`` ``Parameter`` whatever
``posing`` says (fine for the small cases the cross-check runs on).  Scaling: ``y = beta u``
with ``beta = Delta`` (LAV, so the box is ``||u||_inf <= 1``) or the Cauchy length
(Huber); the LAV objective is divided by ``alpha = max(1, ||eps||_1 / m)``.  The default
``Delta`` is the radius of (6), the length of step (8) (``StepState.radius``).
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from pmuse_opt.linalg.normal import NormalFactor, SingularSystem, gram
from pmuse_opt.solvers.huber import huber_objective, huber_step
from pmuse_opt.solvers.lav import lav_step

from ._registry import Formulation, TwinResult, register
from .errors import FormulationError, real_number
from .steps import POSINGS, StepResult, StepState

__all__ = ["LavStep", "HuberStep"]


class _RobustStep(Formulation):
    """Shared part: dense ``A`` parameter, state checks, solve."""

    kind = "step"
    cone = "QP"

    def __init__(self, n: int, m: int | None = None, *, posing: str = "direct"):
        super().__init__()
        if posing not in POSINGS:
            raise FormulationError(f"`posing` must be one of {POSINGS}; got {posing!r}")
        if not all(isinstance(k, (int, np.integer)) and not isinstance(k, (bool, np.bool_))
                   and k >= 1 for k in (m, n)):
            raise FormulationError(f"formulation {self.name!r} needs the shape of A (m, n) "
                                   f"as positive integers; got m={m!r}, n={n!r}")
        self.n, self.m, self.posing = int(n), int(m), "direct"
        self.P = cp.Parameter((self.m, self.n), name="P")     # A beta / alpha
        self.c = cp.Parameter(self.m, name="c")               # eps / alpha
        self.u = cp.Variable(self.n, name="u")                # y = beta u

    @classmethod
    def for_state(cls, state: StepState, **kw):
        m, n = state.shape
        return cls(n, m, **kw)

    def _check_state(self, state):
        if not isinstance(state, StepState):
            raise FormulationError(f"`state` must be a StepState; got {type(state).__name__}")
        if state.shape != (self.m, self.n):
            raise FormulationError(f"`state` has A of shape {state.shape}; formulation "
                                   f"{self.name!r} was built for (m={self.m}, n={self.n})")

    def _solve(self, state, solver, beta, alpha, tight, accept_inaccurate, options):
        self.P.value = state.dense * (beta / alpha)
        self.c.value = state.eps / alpha
        out = self._run(solver, tight=tight, accept_inaccurate=accept_inaccurate, options=options)
        y = beta * np.asarray(self.u.value, dtype=float)
        return StepResult(y=y, objective=out["value"] * alpha, formulation=self.name,
                          solver=solver.upper(), posing=self.posing, status=out["status"],
                          wall_time=out["wall_time"], solve_time=out["solve_time"],
                          compile_time=out["compile_time"], num_iters=out["num_iters"],
                          first_solve=out["first_solve"])


@register
class LavStep(_RobustStep):
    """One LAV step: ``min ||eps - A y||_1  s.t. ||y||_inf <= Delta`` (an LP).

    Served by Clarabel and HiGHS (:meth:`default_solvers`); OSQP and SCS accept it but do
    not serve it at the tight settings (``docs/formulations.md``).
    """

    name = "lav-step"
    cone = "LP"
    equation = "LAV trust-region LP (pmuse_opt.solvers.lav)"
    twin_name = "HiGHS LP: pmuse_opt.solvers.lav.lav_step"
    unique = False   # the LP optimum may be a face: crosscheck compares optimal values

    def _objective_constraints(self):
        return cp.Minimize(cp.norm1(self.c - self.P @ self.u)), [cp.norm_inf(self.u) <= 1]

    @staticmethod
    def _radius(state, radius):
        return real_number(state.radius if radius is None else radius, "radius")

    def solve(self, state: StepState, solver: str = "CLARABEL", *, radius: float | None = None,
              tight: bool = True, accept_inaccurate: bool = False, **options) -> StepResult:
        """Solve with trust radius ``radius`` (default ``state.radius``)."""
        self._check_state(state)
        beta = self._radius(state, radius)
        # the mean |eps_i|, not the largest: zero-injection rows (weight 1e10, |eps_i| ~ 1e9
        # at the flat start) put the others' data below the solvers' tolerances and they
        # ended `optimal` 2.6e-3 (HiGHS) / 7.3e-4 (Clarabel) above the LP's minimum
        alpha = max(1.0, float(np.mean(np.abs(state.eps))))
        return self._solve(state, solver, beta, alpha, tight, accept_inaccurate, options)

    def twin(self, state: StepState, radius: float | None = None) -> TwinResult:
        y, value = lav_step(state.A, state.eps, self._radius(state, radius))
        return TwinResult(value=y, objective=value, source=self.twin_name)


@register
class HuberStep(_RobustStep):
    """The linearised Huber problem ``min sum h_c(eps - A y)`` (a QP through ``cp.huber``)."""

    name = "huber-step"
    equation = "Huber M-estimate of the linearised problem (pmuse_opt.solvers.huber)"
    twin_name = "finite Newton: pmuse_opt.solvers.huber.huber_step"

    def __init__(self, n: int, m: int | None = None, *, posing: str = "direct",
                 huber_c: float = 1.5):
        self.huber_c = real_number(huber_c, "huber_c")
        super().__init__(n, m, posing=posing)

    def _objective_constraints(self):
        # cp.huber(r, M) = 2 h_M(r): halve it so the objective is rho_c
        return cp.Minimize(0.5 * cp.sum(cp.huber(self.c - self.P @ self.u, self.huber_c))), []

    def solve(self, state: StepState, solver: str = "CLARABEL", *, tight: bool = True,
              accept_inaccurate: bool = False, **options) -> StepResult:
        """Solve (residuals stay in units of sigma: ``alpha = 1``, ``beta`` the Cauchy length)."""
        self._check_state(state)
        beta = state.cauchy_length(0.0)
        if not (np.isfinite(beta) and beta > 0):
            beta = 1.0
        return self._solve(state, solver, beta, 1.0, tight, accept_inaccurate, options)

    def twin(self, state: StepState) -> TwinResult:
        """``huber_step``'s minimiser; ``info["unique"]`` is False when the rows inside
        ``[-c, c]`` there do not determine ``y`` (their Gram matrix is singular): the
        minimiser may then be a whole face, and :func:`crosscheck` compares optimal values."""
        y, it = huber_step(state.A, state.eps, self.huber_c)
        r = state.eps - state.A @ y
        inside = (np.abs(r) <= self.huber_c).astype(float)
        try:
            NormalFactor(gram(sp.diags(inside) @ state.A), 0.0)
            unique = True
        except SingularSystem:
            unique = False
        return TwinResult(value=y, objective=huber_objective(r, self.huber_c),
                          source=self.twin_name,
                          info={"newton_iterations": it, "unique": unique})
