"""State estimation of a network: weights, the angle reference, observability, the result.

:func:`estimate` builds the quadratic model of the measurements, the weights
``W = diag(1/sigma)``, fixes the reference where the measurements do not, and calls
:func:`pmuse_opt.solve`.

Reference
---------
SCADA measurements (powers, squared magnitudes) are invariant under every rotation
``V -> e^{j theta} V``, in particular under ``V -> -V``.  A PMU phasor fixes both.
With ``reference="auto"`` and no phasor among the measurements the estimate is given
in the case's own angle reference, as pandapower uses its ``ext_grid`` angle:

1. the start is rotated so that the slack bus has angle 0, and ``v_im`` of the slack
   bus is fixed to 0 (fixes the rotation up to sign);
2. after solving, the sign is chosen so that ``v_re`` of the slack bus is positive
   (every measurement is unchanged by ``v -> -v``, so this is exact);
3. the state is rotated by the slack's angle ``reference_angle`` (default the case's,
   :attr:`Network.slack_angle`: 30 degrees on case118, -49.41 on case_ACTIVSg10k).
   Every measurement is rotation invariant, so the cost and residuals are unchanged,
   and exact SCADA data give the power-flow state itself.

``reference="slack"`` always does this; ``reference=None`` never does (the estimate is
then defined up to rotation); ``reference_angle=0`` gives the convention "slack angle 0".
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .build import build_model, state_to_voltage, voltage_to_state
from .errors import NotObservableError, SolverError
from .measurements import MeasurementSet
from .network import Network
from .observability import check_observability as observability_check
from .observability import observable_by_inertia, rank_deficiency
from .solvers import CRITERIA, METHODS, SolveResult, solve

__all__ = ["estimate", "EstimationResult", "rank_deficiency"]


@dataclass(frozen=True)
class EstimationResult(SolveResult):
    """A :class:`~pmuse_opt.solvers.SolveResult` plus the complex voltages and the tables
    an engineer reads (:mod:`pmuse_opt.tables`).

    Attributes
    ----------
    V : ndarray of complex
        Estimated bus voltages in ``net.bus_ids`` order.
    bus_ids : ndarray of int
    net : Network
        The network estimated.
    measurement_set : MeasurementSet
        The meters the estimate was computed from.
    reference : "auto", "slack" or None
        The angle reference the estimate was computed with.
    buses, branches, measurements : pandas.DataFrame
        Computed on first access (:attr:`buses`, :attr:`branches`, :attr:`measurements`).
    """

    V: np.ndarray = field(default=None, repr=False)
    bus_ids: np.ndarray = field(default=None, repr=False)
    net: Network = field(default=None, repr=False, compare=False)
    measurement_set: MeasurementSet = field(default=None, repr=False, compare=False)
    reference: str | None = field(default="auto", repr=False, compare=False)

    def _need_net(self):
        if self.net is None or self.measurement_set is None:
            raise SolverError("this result carries no network and meters (it was not made "
                              "by pmuse_opt.estimate): the tables need both")

    @cached_property
    def buses(self):
        r"""Per bus: ``bus, vm, va_deg, vm_std, va_std_deg, p_inj_mw, q_inj_mvar``.

        ``vm_std`` and ``va_std_deg`` are the standard deviations of ``|V|`` and the angle
        from the inverse gain at the estimate, ``C = U (U^T J^T W^2 J U)^{-1} U^T`` with the
        angle reference handled as :func:`pmuse_opt.crlb` does (the slack's angle fixed when
        no PMU phasor is among the meters: its ``va_std_deg`` is 0), diagonal blocks by
        selected inversion; NaN where the gain is singular.
        """
        from .crlb import crlb
        from .tables import bus_table

        self._need_net()
        try:
            bound = crlb(self.net, self.measurement_set, self.V, reference=self.reference)
        except NotObservableError:
            return bus_table(self.net, self.V)
        return bus_table(self.net, self.V, vm_std=np.sqrt(bound.magnitude_variance),
                         va_std=np.sqrt(bound.angle_variance))

    @cached_property
    def branches(self):
        """Per branch-table row: ``from_bus, to_bus, circuit, in_service, p_from_mw,
        q_from_mvar, p_to_mw, q_to_mvar, loss_mw, loss_mvar, i_from_ka, i_to_ka``
        (:func:`pmuse_opt.tables.branch_table`)."""
        from .tables import branch_table

        self._need_net()
        return branch_table(self.net, self.V)

    @cached_property
    def measurements(self):
        """Per meter: the meter's columns (:meth:`MeasurementSet.to_frame`, per unit) plus
        ``estimated`` (its value at the estimate), ``residual`` (``value - estimated``) and
        ``normalized_residual`` (:func:`pmuse_opt.baddata.normalised_residuals`: NaN for a
        critical meter, whose residual is zero whatever its error, and for the robust
        criteria, where it is not defined; for a correlated pair's second row it is that of
        its whitened residual)."""
        from .measurements import measurement_values
        from .residuals import normalised_residuals

        self._need_net()
        ms = self.measurement_set
        frame = ms.to_frame(self.net)
        est = measurement_values(self.net, self.V, ms.kind, ms.bus, ms.branch, ms.side)
        frame["estimated"] = est
        frame["residual"] = ms.value - est
        rn = np.full(len(ms), np.nan)
        if self.info.get("criterion", "wls") == "wls":
            try:
                rn = normalised_residuals(self.net, ms, self).normalised
            except NotObservableError:
                pass
        frame["normalized_residual"] = rn
        return frame

    def _write(self, directory, suffix, writer):
        if not isinstance(directory, (str, os.PathLike)):
            raise SolverError(f"`directory` must be a path; got {type(directory).__name__}")
        os.makedirs(directory, exist_ok=True)
        paths = []
        for name in ("buses", "branches", "measurements"):
            path = os.path.join(directory, f"{name}.{suffix}")
            writer(getattr(self, name), path)
            paths.append(path)
        return paths

    def to_parquet(self, directory) -> list[str]:
        """Write ``buses.parquet``, ``branches.parquet`` and ``measurements.parquet`` into
        ``directory`` (created if needed); returns the paths."""
        return self._write(directory, "parquet", lambda df, p: df.to_parquet(p, index=False))

    def to_csv(self, directory) -> list[str]:
        """Write ``buses.csv``, ``branches.csv`` and ``measurements.csv`` into
        ``directory`` (created if needed); returns the paths."""
        return self._write(directory, "csv", lambda df, p: df.to_csv(p, index=False))


def estimate(net, measurements: MeasurementSet, *, method: str | None = None, x0="flat",
             criterion: str = "wls", reference="auto", reference_angle=None,
             check_observability: bool = True, **options) -> EstimationResult:
    """Weighted least-squares state estimate of ``net`` from ``measurements``.

    Minimises ``rho(W (b - h(v)))`` with ``W = diag(1/sigma)`` over the Cartesian state
    ``v = [v_x; v_y]`` (eqs. 2-4), ``rho`` the criterion: ``||.||_2^2`` (WLS),
    ``||.||_1`` (LAV) or Huber's function.  Measurements whose sigma is far below the
    others (a zero-injection bus) are handled as constraints
    (:mod:`pmuse_opt.solvers._linalg`).

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
    method : str, optional
        A method of :func:`pmuse_opt.solve` that minimises ``criterion``
        (:data:`pmuse_opt.solvers.CRITERIA`); default ``"curvilinear"`` for WLS
        (``"paper"`` is Algorithm I) and the criterion's own method otherwise.
    criterion : "wls", "lav" or "huber"
        The robust criteria start from the WLS estimate (curvilinear) and report in
        ``info["rejected"]`` the measurements whose residual exceeds ``threshold``
        (default 3) sigma; ``huber_c`` (default 1.5, units of sigma) sets Huber's corner.
    x0 : "flat" or array_like
        ``"flat"`` is ``v = [1_N; 0_N]``; an array is the real Cartesian state
        ``[v_x; v_y]`` (length 2N) or complex voltages (length N).
    reference : "auto", "slack" or None
        See the module docstring.
    reference_angle : float, optional
        Angle of the slack bus (degrees) when the reference is fixed; default the case's
        (:attr:`Network.slack_angle`).
    check_observability : bool
        Check first that the measurements determine the state at ``x0``
        (:func:`pmuse_opt.check_observability`, with the reference fixed as here); raises
        :class:`NotObservableError` naming the unobservable buses, with the full report
        as its ``report``.  A sufficient test comes first
        (:func:`pmuse_opt.observability.observable_by_inertia`: the pivots of one
        ``L D L^T`` factorization of the row-normalised gain matrix, whose analysis the
        solve then reuses); the full check runs only when that test does not pass.
    **options
        Passed to :func:`pmuse_opt.solve` (``tol``, ``xtol``, ``max_iter``, ``callback``,
        ``fixed``, method options such as ``step="svd"``).

    Returns
    -------
    EstimationResult
        ``info["reference"]`` says how the reference was fixed; ``info["fixed"]`` are
        the fixed coordinates in the solver's frame (slack angle 0 before step 3).

    Raises
    ------
    CaseError, MeasurementError, SolverError
        For an invalid argument, naming it, before any work.  Termination does not
        depend on the sigmas' common scale (every test of :func:`pmuse_opt.solve` is
        relative to it): all sigmas times ``c`` give the same estimate, except for the
        methods that are not scale invariant by design (``"paper"``/``"paper-eq5"``:
        the damping ``||W Atil||`` scales like ``W``, ``A^T A`` like ``W^2``; ``"huber"``:
        ``huber_c`` is in units of sigma).
    NotObservableError
        If the measurements do not determine the state.
    """
    if not isinstance(net, Network):
        raise SolverError(f"`net` must be a Network (see load_case); got {type(net).__name__}"
                          + (f" {net!r}: use load_case({net!r})" if isinstance(net, str) else ""))
    if not isinstance(measurements, MeasurementSet):
        raise SolverError(f"`measurements` must be a MeasurementSet; got "
                          f"{type(measurements).__name__}")
    if not isinstance(criterion, str) or criterion not in CRITERIA:
        raise SolverError(f"`criterion` must be one of {sorted(CRITERIA)}; got {criterion!r}")
    if method is None:
        method = "curvilinear" if criterion == "wls" else CRITERIA[criterion][0]
    if not isinstance(method, str) or method not in METHODS:
        raise SolverError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")
    if method not in CRITERIA[criterion]:
        raise SolverError(f"method {method!r} does not minimise criterion {criterion!r}; "
                          f"use one of {CRITERIA[criterion]}")
    if reference not in ("auto", "slack", None):
        raise SolverError(f"`reference` must be 'auto', 'slack' or None; got {reference!r}")
    if not isinstance(check_observability, (bool, np.bool_)):
        raise SolverError(f"`check_observability` must be True or False; got "
                          f"{check_observability!r}")
    if reference_angle is None:
        theta = net.slack_angle
    elif (isinstance(reference_angle, (int, float, np.integer, np.floating))
          and not isinstance(reference_angle, bool) and np.isfinite(reference_angle)):
        theta = float(reference_angle)
    else:
        raise SolverError(f"`reference_angle` must be a finite angle in degrees or None; "
                          f"got {reference_angle!r}")
    N = net.n_bus
    x = _start(net, x0)
    s = net.slack_index
    if reference == "slack" and measurements.has_phasor:
        raise SolverError("`reference='slack'` conflicts with the PMU phasors among the "
                          "measurements (they fix the angle and sign themselves); use "
                          "reference='auto' or None")
    fix = reference == "slack" or (reference == "auto" and not measurements.has_phasor)
    user_fixed = list(options.pop("fixed", ()) or ())
    fixed = list(user_fixed)
    model = build_model(net, measurements)
    # every sigma is within [SIGMA_MIN, SIGMA_MAX] (MeasurementSet refuses others, naming
    # the row), so 1/sigma and 1/sigma^2 are finite and normal; checked again as weights
    w = model.check_weights(1.0 / measurements.sigma)
    if fix:
        V0 = x[:N] + 1j * x[N:]
        if abs(V0[s]) > 0:  # step 1: the start in the frame where the slack's angle is 0
            V0 = V0 * np.exp(-1j * np.angle(V0[s]))
        x = voltage_to_state(V0)
        x[N + s] = 0.0
        fixed.append(N + s)
        ref_msg = (f"slack bus {net.slack_bus} at {theta:g} degrees"
                   + (" (the case's)" if reference_angle is None else "")
                   + ": solved with v_im fixed to 0 and v_re > 0, then rotated"
                   + (" (no PMU phasor fixes the rotation)" if reference == "auto" else ""))
    else:
        ref_msg = ("none fixed: PMU phasors fix the rotation and sign" if measurements.has_phasor
                   else "none fixed (reference=None): the estimate is defined up to rotation")
    if check_observability:
        if user_fixed:  # coordinates fixed by the caller: a rank test without them
            _check_rank(net, model, x, fixed, ref_msg)
        elif not observable_by_inertia(model, x, np.setdiff1d(np.arange(2 * N), fixed)
                                       if fixed else None, weights=w):
            # not shown observable by one factorization: the full check decides and reports
            report = observability_check(net, measurements, x0=x,
                                         reference="slack" if fix else None, model=model,
                                         weak_std=None)
            if not report.observable:
                bus = report.unobservable_buses
                raise NotObservableError(
                    f"the measurements do not determine the state of {net.name}: rank "
                    f"deficiency {report.deficiency}; {bus.size} unobservable bus(es) "
                    f"{', '.join(map(str, bus[:10]))}{' ...' if bus.size > 10 else ''} "
                    f"(reference: {ref_msg}; the report is the exception's `.report`)",
                    deficiency=report.deficiency, report=report)
    if criterion != "wls":  # a robust fit starts from the WLS estimate
        wls_opts = {k: v for k, v in options.items() if k in ("tol", "xtol")}
        start = solve(model, x, weights=w, method="curvilinear", fixed=fixed, **wls_opts)
        if np.all(np.isfinite(start.x)):
            x = start.x
    res = solve(model, x, weights=w, method=method, fixed=fixed, **options)
    xs = res.x
    info = dict(res.info)
    info["criterion"] = criterion
    info["reference"] = ref_msg
    if fix:
        V = state_to_voltage(xs)
        if V[s].real < 0:
            # every measurement is homogeneous (no phasor): h(-x) = h(x), the cost is unchanged
            V = -V
            info["sign_flipped"] = True
        xs = voltage_to_state(V * np.exp(1j * np.deg2rad(theta)))  # step 3
        info["reference_angle"] = theta
    return EstimationResult(x=xs, success=res.success, status=res.status, message=res.message,
                            nit=res.nit, cost=res.cost, history=res.history, info=info,
                            V=state_to_voltage(xs), bus_ids=net.bus_ids.copy(), net=net,
                            measurement_set=measurements, reference=reference)


def _check_rank(net, model, x, fixed, ref_msg) -> None:
    """Rank test of the Jacobian without the user's ``fixed`` columns (row-normalised)."""
    N = net.n_bus
    try:
        mask = np.ones(2 * N, dtype=bool)
        mask[np.asarray(fixed, dtype=np.int64)] = False
    except (IndexError, ValueError, TypeError):
        raise SolverError(f"`fixed` must hold state indices in 0..{2 * N - 1}; got "
                          f"{fixed!r}") from None
    A = model.jacobian(np.append(x, 1.0), np.flatnonzero(mask))
    deficiency = rank_deficiency(A)
    if deficiency is None or deficiency > 0:
        raise NotObservableError(
            f"the measurements do not determine the state of {net.name}: the Jacobian "
            f"at x0 ({A.shape[0]} measurements x {A.shape[1]} unknowns) has rank "
            f"deficiency {'(unknown: the factorization broke down)' if deficiency is None else deficiency}"
            f" (reference: {ref_msg})", deficiency=deficiency)


def _start(net, x0) -> np.ndarray:
    """The starting state ``[v_x; v_y]`` from ``x0`` (validated)."""
    N = net.n_bus
    if isinstance(x0, str):
        if x0 != "flat":
            raise SolverError(f"`x0` must be 'flat' or an array; got {x0!r}")
        return net.flat_state()
    try:
        x = np.asarray(x0)
    except Exception:  # noqa: BLE001 - ragged input
        raise SolverError("`x0` must be 'flat' or an array of numbers") from None
    if x.dtype.kind not in "biufc":
        raise SolverError(f"`x0` must be 'flat' or an array of numbers; got dtype {x.dtype}")
    if np.iscomplexobj(x):
        if x.shape != (N,):
            raise SolverError(f"a complex `x0` must hold the N = {N} bus voltages; got shape "
                              f"{x.shape} (a real state [v_x; v_y] has length 2N = {2 * N})")
        x = np.concatenate([x.real, x.imag])
    x = x.astype(float)
    if x.shape != (2 * N,):
        raise SolverError(f"`x0` must have length 2N = {2 * N} (or N = {N} complex); "
                          f"got shape {np.shape(x0)}")
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise SolverError(f"`x0` must be finite; entry {int(bad[0])} is {x[bad[0]]}")
    if np.max(np.hypot(x[:N], x[N:])) <= 1e-12:
        raise SolverError("`x0` is degenerate: every bus voltage is 0, where the Jacobian of "
                          "every power and magnitude measurement vanishes; start from 'flat'")
    return x
