"""State estimation of a network: weights, the angle reference, observability, the result.

:func:`estimate` builds the quadratic model of the measurements, the weights
``W = diag(1/sigma)``, fixes the reference where the measurements do not (NOTES.md §2)
and calls :func:`pmuse_opt.solve`.

Reference
---------
SCADA measurements (powers, squared magnitudes) are invariant under every rotation
``V -> e^{j theta} V``, in particular under ``V -> -V``.  A PMU phasor fixes both.
With ``reference="auto"`` and no phasor among the measurements, ``v_im`` of the slack
bus is fixed to 0 (fixes the rotation up to sign) and, after solving, the sign of the
state is chosen so that ``v_re`` of the slack bus is positive (every measurement is
unchanged by ``v -> -v``, so this is exact).  ``reference="slack"`` always does this;
``reference=None`` never does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .build import build_model, state_to_voltage
from .errors import NotObservableError, SolverError
from .measurements import MeasurementSet
from .solvers import SolveResult, solve
from .solvers._linalg import SingularSystem, gram, superlu_pivots

__all__ = ["estimate", "EstimationResult", "rank_deficiency"]

_DENSE_RANK_LIMIT = 600
_PIVOT_RTOL = 1e-13


@dataclass(frozen=True)
class EstimationResult(SolveResult):
    """A :class:`~pmuse_opt.solvers.SolveResult` plus the complex voltages.

    Attributes
    ----------
    V : ndarray of complex
        Estimated bus voltages in ``net.bus_ids`` order.
    bus_ids : ndarray of int
    """

    V: np.ndarray = field(default=None, repr=False)
    bus_ids: np.ndarray = field(default=None, repr=False)


def rank_deficiency(A, rtol: float = 1e-9) -> int | None:
    """Number of numerically zero singular values of the sparse ``A`` (m x n).

    Dense SVD (singular values below ``rtol * s_max``) for ``n <= 600``; otherwise the
    number of pivots of SuperLU's factorization of ``A^T A`` below ``1e-13`` times the
    largest (an estimate; None if the factorization breaks down).  Measured on the SCADA
    plan without a reference (one exact null direction): the null pivot is 1e-16–1e-15 of
    the largest on case300, case1354pegase and case2869pegase, the next one 1e-9–1e-6.
    """
    r = _rank(A, rtol)
    return None if r is None else A.shape[1] - r


def _rank(A, rtol):
    n = A.shape[1]
    if n <= _DENSE_RANK_LIMIT:
        s = np.linalg.svd(A.toarray(), compute_uv=False)
        return int(np.sum(s > rtol * s.max())) if s.size and s.max() > 0 else 0
    try:
        d = superlu_pivots(gram(A))
    except SingularSystem:
        return None  # the factorization broke down: rank deficient, by an unknown amount
    return int(np.sum(d > _PIVOT_RTOL * d.max()))


def estimate(net, measurements: MeasurementSet, *, method: str = "curvilinear", x0="flat",
             reference="auto", check_observability: bool = True, **options) -> EstimationResult:
    """Weighted least-squares state estimate of ``net`` from ``measurements``.

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
    method : str
        Any method of :func:`pmuse_opt.solve` (default ``"curvilinear"``; ``"paper"`` is
        Algorithm I).
    x0 : "flat" or array_like
        ``"flat"`` is ``v = [1_N; 0_N]``; an array is the Cartesian state ``[v_x; v_y]``
        (length 2N) or complex voltages (length N).
    reference : "auto", "slack" or None
        See the module docstring.
    check_observability : bool
        Check the rank of the weighted Jacobian at ``x0`` first (raises
        :class:`NotObservableError` with the deficiency).
    **options
        Passed to :func:`pmuse_opt.solve` (``tol``, ``xtol``, ``max_iter``, ``callback``,
        method options such as ``step="svd"``).

    Returns
    -------
    EstimationResult
        ``info["reference"]`` says how the reference was fixed.
    """
    if not isinstance(measurements, MeasurementSet):
        raise SolverError(f"`measurements` must be a MeasurementSet; got "
                          f"{type(measurements).__name__}")
    if reference not in ("auto", "slack", None):
        raise SolverError(f"`reference` must be 'auto', 'slack' or None; got {reference!r}")
    N = net.n_bus
    model = build_model(net, measurements)
    w = 1.0 / measurements.sigma
    if isinstance(x0, str):
        if x0 != "flat":
            raise SolverError(f"`x0` must be 'flat' or an array; got {x0!r}")
        x = net.flat_state()
    else:
        x = np.asarray(x0)
        if np.iscomplexobj(x) and x.shape == (N,):
            x = np.concatenate([x.real, x.imag])
        x = np.asarray(x, dtype=float)
        if x.shape != (2 * N,):
            raise SolverError(f"`x0` must have length 2N = {2 * N} (or N = {N} complex); "
                              f"got shape {np.shape(x0)}")
    s = net.slack_index
    if reference == "slack" and measurements.has_phasor:
        raise SolverError("`reference='slack'` conflicts with the PMU phasors among the "
                          "measurements (they fix the angle and sign themselves); use "
                          "reference='auto' or None")
    fix = reference == "slack" or (reference == "auto" and not measurements.has_phasor)
    fixed = list(options.pop("fixed", ()))
    if fix:
        x = x.copy()
        x[N + s] = 0.0
        if x[s] == 0.0:
            x[s] = 1.0
        fixed.append(N + s)
        ref_msg = (f"slack bus {net.slack_bus}: v_im fixed to 0, sign chosen with v_re > 0 "
                   "(no PMU phasor fixes the rotation)" if reference == "auto"
                   else f"slack bus {net.slack_bus}: v_im fixed to 0, v_re > 0")
    else:
        ref_msg = ("none fixed: PMU phasors fix the rotation and sign" if measurements.has_phasor
                   else "none fixed (reference=None): the estimate is defined up to rotation")
    if check_observability:
        mask = np.ones(2 * N, dtype=bool)
        mask[np.asarray(fixed, dtype=np.int64)] = False
        A = model.jacobian(np.append(x, 1.0), np.flatnonzero(mask))
        A = A.multiply(w[:, None]).tocsr()
        deficiency = rank_deficiency(A)
        if deficiency is None or deficiency > 0:
            raise NotObservableError(
                f"the measurements do not determine the state of {net.name}: the weighted "
                f"Jacobian at x0 ({A.shape[0]} measurements x {A.shape[1]} unknowns) has rank "
                f"deficiency {'(unknown: the factorization broke down)' if deficiency is None else deficiency}"
                f" (reference: {ref_msg})", deficiency=deficiency)
    res = solve(model, x, weights=w, method=method, fixed=fixed, **options)
    xs = res.x
    info = dict(res.info)
    info["reference"] = ref_msg
    if fix and xs[s] < 0:
        # every measurement is homogeneous (no phasor): h(-x) = h(x), the cost is unchanged
        xs = -xs
        info["sign_flipped"] = True
    return EstimationResult(x=xs, success=res.success, status=res.status, message=res.message,
                            nit=res.nit, cost=res.cost, history=res.history, info=info,
                            V=state_to_voltage(xs), bus_ids=net.bus_ids.copy())
