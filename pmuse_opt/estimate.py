"""State estimation of a network: :func:`estimate`, one snapshot of a meter layout, by
:class:`pmuse_opt.estimator.Estimator` (which serves further snapshots and time series;
its module docstring describes the angle reference and the observability check).
"""

from __future__ import annotations

from .errors import SolverError
from .estimator import EstimationResult, Estimator, _start
from .measurements import MeasurementSet
from .network import Network

__all__ = ["estimate", "EstimationResult"]


def estimate(net, measurements: MeasurementSet, *, method: str | None = None, x0="flat",
             criterion: str = "wls", reference="auto", reference_angle=None,
             check_observability: bool = True, partial: bool = False,
             **options) -> EstimationResult:
    """Weighted least-squares state estimate of ``net`` from ``measurements``.

    Minimises ``rho(W (b - h(v)))`` with ``W = diag(1/sigma)`` over the Cartesian state
    ``v = [v_x; v_y]`` (eqs. 2-4), ``rho`` the criterion: ``||.||_2^2`` (WLS),
    ``||.||_1`` (LAV) or Huber's function.  The same as ``Estimator(net, measurements,
    ...).estimate(x0=x0)`` with the other keywords; build the
    :class:`~pmuse_opt.estimator.Estimator` once to estimate further snapshots of the same
    meters.

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
    method, criterion, reference, reference_angle, check_observability, **options
        See :class:`~pmuse_opt.estimator.Estimator` (``options`` go to
        :func:`pmuse_opt.solve`).
    partial : bool
        Estimate the buses the measurements determine and give the others ``V`` NaN
        instead of NotObservableError (:meth:`Estimator.estimate
        <pmuse_opt.estimator.Estimator.estimate>`).
    x0 : "flat" or array_like
        ``"flat"`` is ``net.flat_state()`` (``v = [1_N; 0_N]`` without phase shifters),
        turned to the PMU voltage phasors' angle where they give the reference
        (:meth:`Estimator.estimate <pmuse_opt.estimator.Estimator.estimate>`);
        an array is the real Cartesian state ``[v_x; v_y]`` (length 2N) or complex
        voltages (length N).  With ``criterion="lav"`` or ``"huber"`` it starts the WLS fit,
        whose estimate starts the robust one.

    Returns
    -------
    EstimationResult
        As :meth:`Estimator.estimate <pmuse_opt.estimator.Estimator.estimate>` returns it.

    Raises
    ------
    CaseError, MeasurementError, SolverError
        For an invalid argument, naming it, before any work.
    NotObservableError
        If the measurements do not determine the state.
    """
    if isinstance(x0, str) and x0 != "flat":  # "warm" has no meaning for one estimate
        raise SolverError(f"`x0` must be 'flat' or an array; got {x0!r}")
    if isinstance(net, Network):
        _start(net, x0)  # a bad start is refused before the model is built
    return Estimator(net, measurements, method=method, criterion=criterion,
                     reference=reference, reference_angle=reference_angle,
                     check_observability=check_observability, **options).estimate(
        x0=x0, partial=partial)
