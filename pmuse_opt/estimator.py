r"""The estimator of one network and one meter layout: built once, it serves snapshots.

:class:`Estimator` builds, for a network and a meter layout (a :class:`MeasurementSet`
whose values are the first snapshot's), the quadratic model of the meters, the weights
``W = diag(1/sigma)`` and the angle reference once, and keeps the layout's observability
verdict.  :func:`pmuse_opt.estimate` is ``Estimator(net, ms, ...).estimate(x0=...)``.

New values change only the model's target (:meth:`QuadraticModel.with_target`), so all
that is planned on its sparse pattern is reused: the Jacobian's index arrays (shared by
the model's copies) and the ``A^T A`` products and symbolic analysis of
:attr:`Estimator.plan`, handed to every solve and to the observability test.  A correlated
pair's targets are whitened as its rows (:func:`pmuse_opt.model_targets`); new
sigmas that change its ratio ``s_i / s_p`` change its forms, so the model is built again.

Warm start
----------
A warm start (``x0="warm"``) is the last estimate, near the minimiser: the curvilinear
method starts undamped (``lam0=0`` unless given as an option), so that its chord check
(step 6 of :mod:`pmuse_opt.solvers.curvilinear`) confirms convergence after the second
step without a third factorization, and its first step takes the factor that ended the
last solve (step 7).  The damping still rises on a rejected or singular step, and the
minimiser is the same, to the solver's tolerance, as from the default damping.  In the
solver's frame (step 1 below) the start is the last solve's end point, kept bit for bit
(step 3 undone exactly), where the plan holds its Jacobian and factor.

Reference
---------
SCADA measurements (powers, squared magnitudes) are invariant under every rotation
``V -> e^{j theta} V``, ``V -> -V`` included; a PMU phasor fixes both.  With
``reference="auto"`` and no phasor among the meters the estimate is given in the case's
own angle reference, as pandapower uses its ``ext_grid`` angle:

1. the start is rotated so that the slack bus has angle 0, and ``v_im`` of the slack
   bus is fixed to 0 (fixes the rotation up to sign);
2. after solving, the sign is chosen so that ``v_re`` of the slack bus is positive
   (exact: every measurement is unchanged by ``v -> -v``);
3. the state is rotated by the slack's angle ``reference_angle`` (default the case's,
   :attr:`Network.slack_angle`): cost and residuals are unchanged, and exact SCADA data
   give the power-flow state itself.

``reference="slack"`` always does this, ``reference=None`` never (the estimate is then
defined up to rotation); ``reference_angle=0`` gives the convention "slack angle 0".

Observability
-------------
Whether the meters determine the state depends on the layout, not on the values or the
sigmas: the test (:func:`pmuse_opt.observability.observable_by_inertia`) is on the
row-normalised Jacobian, whose rows the weights only scale (a correlated pair's whitened
row is an invertible combination of the pair's rows).  So it runs once, at the first
estimate, and the verdict is kept.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from .build import (_model_targets, build_model, slack_frame, start_state, state_to_voltage,
                    voltage_to_state)
from .errors import NotObservableError, PmuseError, SolverError
from .measurements import SIGMA_MAX, SIGMA_MIN, SQUARED_KINDS, MeasurementSet, float_or_inf
from .network import Network, _is_number, check_bus_voltages
from .observability import check_observability as observability_check
from .observability import _candidate_set, _restoring_rows, observable_by_inertia
from .residuals import fit_statistic
from .solvers import (CRITERIA, FRAME_METHODS, METHODS, FrameSolver, SolvePlan, SolveResult,
                      check_solve_arguments, fixed_indices, solve)

__all__ = ["Estimator", "EstimationResult", "SeriesResult", "CONNECT_TIMEOUT"]

#: seconds :meth:`Estimator.series` waits for a ``scheduler`` address to answer
CONNECT_TIMEOUT = 30.0
#: the longest ``connect_timeout`` (s): a day; beyond, the event loop's and the thread's
#: timers overflow (1e12 raised OverflowError)
CONNECT_TIMEOUT_MAX = 86400.0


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
        The tables, computed on first access.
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
        r"""Per bus: ``bus, vm, va_deg, vm_std, va_std_deg, p_inj_mw, q_inj_mvar``; the
        standard deviations from the inverse gain ``C = U (U^T J^T W^2 J U)^{-1} U^T`` at the
        estimate (docs/measurements.md, 'Result tables'), NaN where the gain is singular;
        ``U`` also leaves out the coordinates the estimate held (``info["fixed"]``, in the
        solver's frame)."""
        from .crlb import crlb
        from .tables import _bus_table

        self._need_net()
        lost = self.info.get("unobserved")
        if lost is not None:   # partial: the bound at the solver's point, NaN where lost
            table = replace(self, V=state_to_voltage(np.asarray(self.x)),
                            info={k: v for k, v in self.info.items() if k != "unobserved"}
                            ).buses
            table.loc[np.isin(table["bus"], lost), table.columns[1:]] = np.nan
            return table
        if not np.all(np.isfinite(self.V)):  # a failed estimate: NaN rows, no bound
            return _bus_table(self.net, self.V)
        V, fixed = self.V, self.info.get("fixed", ())
        s = self.net.slack_index
        if self.info.get("reference_angle") is not None:
            # the solver's frame (slack angle 0), where the fixed coordinates were held
            # (info["fixed"], the reference's v_im included); |V| and angle spreads are
            # the same in every frame
            V = slack_frame(V, s)
        try:
            bound = crlb(self.net, self.measurement_set, V, reference=self.reference,
                         fixed=fixed)
        except NotObservableError:
            return _bus_table(self.net, self.V)
        return _bus_table(self.net, self.V, vm_std=np.sqrt(bound.magnitude_variance),
                          va_std=np.sqrt(bound.angle_variance))

    @cached_property
    def branches(self):
        """Per branch-table row: ``from_bus, to_bus, circuit, in_service, p_from_mw,
        q_from_mvar, p_to_mw, q_to_mvar, loss_mw, loss_mvar, i_from_ka, i_to_ka``
        (:func:`pmuse_opt.tables.branch_table`)."""
        from .tables import _branch_table

        self._need_net()
        return _branch_table(self.net, self.V)

    @cached_property
    def measurements(self):
        """Per meter: the meter's columns (:meth:`MeasurementSet.to_frame`, per unit) plus
        ``estimated`` (its value at the estimate), ``residual`` (``value - estimated``) and
        ``normalized_residual`` (NaN where undefined: docs/measurements.md, 'Result tables')."""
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
        if not os.fspath(directory):
            raise SolverError("`directory` must name a directory; got ''")
        # "~/out": the user's directory (os.makedirs made a literal ./~, pandas wrote elsewhere)
        directory = os.path.expanduser(os.fsdecode(os.fspath(directory)))
        if os.path.exists(directory) and not os.path.isdir(directory):
            raise SolverError(f"`directory` {os.fspath(directory)!r} is a file, not a directory")
        try:
            os.makedirs(directory, exist_ok=True)
        except OSError as exc:
            raise SolverError(f"`directory` {os.fspath(directory)!r} cannot be created: "
                              f"{exc.strerror or exc}") from None
        paths = []
        for name in ("buses", "branches", "measurements"):
            path = os.path.join(directory, f"{name}.{suffix}")
            try:
                writer(getattr(self, name), path)
            except OSError as exc:
                raise SolverError(f"`directory`: {path!r} cannot be written: "
                                  f"{exc.strerror or exc}") from None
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


@dataclass(frozen=True, eq=False)
class SeriesResult:
    """The estimates of a time series of snapshots (:meth:`Estimator.series`).

    Attributes
    ----------
    V : ndarray of complex, shape (T, N)
        Estimated bus voltages of each snapshot, in ``bus_ids`` order.
    success : ndarray of bool, shape (T,)
    status : ndarray of int, shape (T,)
        :data:`pmuse_opt.solvers.STATUS_MESSAGES`.
    nit : ndarray of int, shape (T,)
    cost : ndarray of float, shape (T,)
        ``||eps||`` (the weighted residual norm) at each estimate.
    seconds : ndarray of float, shape (T,)
        Wall time of each snapshot's estimate (with a scheduler, on its Dask worker).
    bus_ids : ndarray of int, shape (N,)
    missing : ndarray of int, shape (T,)
        The number of missing readings (NaN values) of each snapshot, left out of its
        estimate; a snapshot they leave unobservable has status -5, ``V`` NaN.
    unobserved : ndarray of int, shape (T,)
        The buses of each snapshot without an estimate (``V`` NaN) because its readings do
        not determine them: ``N`` at status -5; with :meth:`Estimator.series`'s
        ``partial=True`` the buses its missing readings leave undetermined in a snapshot
        estimated elsewhere; 0 otherwise.
    removed : tuple of ndarray of int, optional
        With :func:`pmuse_opt.identify_bad_data_series`: each snapshot's layout rows
        identified as gross errors and left out of its estimate; None from
        :meth:`Estimator.series` (not screened).
    vm_std, va_std_deg : ndarray of float, shape (T, N), optional
        With :meth:`Estimator.series`' ``std=True``: each snapshot's per-bus standard
        deviations of ``|V|`` (p.u.) and of the angle (degrees) from the inverse gain at
        its estimate, as :attr:`EstimationResult.buses` has them; NaN where it has no
        estimate.
    chi2, dof : ndarray, shape (T,)
        Each WLS snapshot's chi-square statistic ``J`` (the weighted squared residuals
        without the precise rows, which are constraints) and its degrees of freedom
        (:func:`pmuse_opt.residuals.fit_statistic`, as :func:`pmuse_opt.identify_bad_data`
        counts them); NaN and 0 where the estimate failed or the criterion is robust.
        Where precise rows sharing coordinates form a block of more than
        :data:`pmuse_opt.residuals.FIT_RANK_MAX` rows, their rank is not computed and
        ``dof`` is the upper bound ``m - n`` (``p_value`` then too large).
        :attr:`p_value` is the test: a snapshot that fits far worse than its sigmas say
        holds a gross error (identify it with ``identify_bad_data``).
    """

    V: np.ndarray = field(repr=False)
    success: np.ndarray = field(repr=False)
    status: np.ndarray = field(repr=False)
    nit: np.ndarray = field(repr=False)
    cost: np.ndarray = field(repr=False)
    seconds: np.ndarray = field(repr=False)
    bus_ids: np.ndarray = field(repr=False)
    missing: np.ndarray = field(repr=False)
    chi2: np.ndarray = field(repr=False)
    dof: np.ndarray = field(repr=False)
    unobserved: np.ndarray | None = field(default=None, repr=False)
    removed: tuple | None = field(default=None, repr=False)
    vm_std: np.ndarray | None = field(default=None, repr=False)
    va_std_deg: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.unobserved is None:   # a result built by hand: every snapshot's buses
            object.__setattr__(self, "unobserved",
                               np.where(self.status == -5, self.V.shape[1], 0))

    def __len__(self) -> int:
        return int(self.V.shape[0])

    @property
    def p_value(self) -> np.ndarray:
        """``P(chi^2_dof > J)`` per snapshot (:attr:`chi2`, :attr:`dof`); NaN where it is
        not defined (no estimate, a robust criterion, no redundancy)."""
        from scipy.stats import chi2 as chi2_dist

        ok = np.isfinite(self.chi2) & (self.dof > 0)
        p = np.full(self.chi2.shape, np.nan)
        p[ok] = chi2_dist.sf(self.chi2[ok], self.dof[ok])
        return p

    def __repr__(self) -> str:
        T, N = self.V.shape
        ok = int(np.count_nonzero(self.success))
        nit = f", iterations {int(self.nit.min())}-{int(self.nit.max())}" if T else ""
        part = int(np.count_nonzero(np.asarray(self.unobserved) > 0)
                   - np.count_nonzero(np.asarray(self.status) == -5))
        extra = f", {part} partly" if part > 0 else ""
        if self.removed is not None:
            extra += f", {sum(len(r) > 0 for r in self.removed)} cleaned of gross errors"
        return (f"SeriesResult({T} snapshots x {N} buses, {ok} of {T} successful{nit}{extra}, "
                f"{float(np.sum(self.seconds)):.3g} s)")

    def to_frame(self, times=None):
        """Long table, one row per snapshot and bus: ``snapshot``, ``time`` (with
        ``times``: one per snapshot, seconds or date-times such as
        ``MeterSeries.timestamps``), ``bus``, ``vm`` (``|V|``, p.u.), ``va_deg``, and the
        snapshot's ``success``, ``cost`` (``||eps||``), ``status``, ``missing`` (readings
        left out) and ``p_value`` (its fit test, :attr:`p_value`), so that a filter on the
        table keeps the estimates that converged or fit; ``removed`` (gross errors left
        out) where :attr:`removed` is set, ``vm_std`` and ``va_std_deg`` where they are."""
        import pandas as pd

        T, N = self.V.shape
        cols = {"snapshot": np.repeat(np.arange(T, dtype=np.int64), N)}
        if times is not None:
            cols["time"] = _repeat_times(times, T, N)
        cols.update({
            "bus": np.tile(np.asarray(self.bus_ids, dtype=np.int64), T),
            "vm": np.abs(self.V).ravel(),
            "va_deg": np.rad2deg(np.angle(self.V)).ravel(),
            "success": np.repeat(np.asarray(self.success, dtype=bool), N),
            "cost": np.repeat(np.asarray(self.cost, dtype=float), N),
            "status": np.repeat(np.asarray(self.status, dtype=np.int64), N),
            "missing": np.repeat(np.asarray(self.missing, dtype=np.int64), N),
            "p_value": np.repeat(self.p_value, N),
        })
        if self.removed is not None:
            cols["removed"] = np.repeat(np.array([len(r) for r in self.removed],
                                                 dtype=np.int64), N)
        if self.vm_std is not None:
            cols["vm_std"] = np.asarray(self.vm_std, dtype=float).ravel()
            cols["va_std_deg"] = np.asarray(self.va_std_deg, dtype=float).ravel()
        return pd.DataFrame(cols)

    def branch_frame(self, net: Network, times=None):
        """Long table of the branch flows, one row per snapshot and branch-table row:
        ``snapshot``, ``time`` (with ``times``, as :meth:`to_frame`) and the columns of
        :func:`pmuse_opt.tables.branch_table` at each snapshot's estimate (MW, MVAr, kA;
        NaN where the snapshot has no estimate, or at a branch with an end that
        ``partial=True`` left undetermined).  ``net`` is the series' network."""
        import pandas as pd

        from .tables import _branch_table

        if not isinstance(net, Network) or not np.array_equal(net.bus_ids, self.bus_ids):
            raise SolverError(f"`net` must be the series' Network (its {len(self.bus_ids)} "
                              f"buses); got {type(net).__name__}"
                              + (f" {net.name!r}" if isinstance(net, Network) else ""))
        T, nbr = len(self), net.branch.shape[0]
        frame = pd.concat([_branch_table(net, self.V[t]) for t in range(T)],
                          ignore_index=True)
        head = {"snapshot": np.repeat(np.arange(T, dtype=np.int64), nbr)}
        if times is not None:
            head["time"] = _repeat_times(times, T, nbr)
        return pd.concat([pd.DataFrame(head), frame], axis=1)

    def to_parquet(self, path, times=None) -> str:
        """Write :meth:`to_frame` (``times`` as there) to the Parquet file ``path`` (its
        directory created if needed); returns the path."""
        if not isinstance(path, (str, os.PathLike)):
            raise SolverError(f"`path` must be a file path; got {type(path).__name__}")
        # "~/runs/x.parquet": pandas expands the user, so the directory made must be the
        # expanded one (a literal ./~ was made and the write failed, or went elsewhere)
        path = os.path.expanduser(os.fsdecode(os.fspath(path)))
        if not path or os.path.isdir(path) or path.endswith(("/", os.sep)):
            raise SolverError(f"`path` must name a file; got {path!r}")
        frame = self.to_frame(times)   # `times` checked before the directory is made
        try:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        except OSError as exc:
            raise SolverError(f"`path` {path!r}: its directory cannot be created: "
                              f"{exc.strerror}") from None
        try:
            frame.to_parquet(path, index=False)
        except OSError as exc:
            raise SolverError(f"`path` {path!r} cannot be written: {exc.strerror or exc}") \
                from None
        return path


_PARTIAL_NEEDS_CHECK = ("`partial=True` needs the observability check (it finds the buses to "
                        "leave out): not with check_observability=False")

#: how many missing-reading patterns (their Estimators) :meth:`Estimator.series` keeps
#: at once within a call; an older pattern that comes back is built again
MISSING_PATTERNS = 16

#: median ``|V|`` (p.u.) below which a converged estimate is the trivial stationary point
#: ``V = 0`` of the quadratic measurement functions, reported as ``success=False``
COLLAPSED_VM = 0.1


class Estimator:
    r"""The state estimator of one network and one meter layout, built once (module docstring).

    Minimises ``rho(W (b - h(v)))`` over ``v = [v_x; v_y]`` as :func:`pmuse_opt.estimate`
    states; meters whose sigma is far below the others' (a zero-injection bus) are
    constraints (:mod:`pmuse_opt.linalg.normal`).  All sigmas times ``c`` give the same
    estimate (every test of :func:`pmuse_opt.solve` is relative to their scale), except
    with ``"paper"``/``"paper-eq5"`` (the damping ``||W Atil||`` scales like ``W``,
    ``A^T A`` like ``W^2``) and ``"huber"`` (``huber_c`` in sigmas).

    Parameters
    ----------
    net : Network
    layout : MeasurementSet
        The meters (kinds, places, correlated pairs); its values and sigmas are the
        first snapshot's and the defaults of :meth:`estimate`.
    method : str, optional
        A method of :func:`pmuse_opt.solve` that minimises ``criterion``
        (:data:`pmuse_opt.solvers.CRITERIA`); default (None) ``"curvilinear"`` for WLS
        (``"paper"`` is Algorithm I) and the criterion's own method otherwise.
    criterion : "wls", "lav" or "huber"
        The robust criteria start from the WLS estimate (curvilinear) and report in
        ``info["rejected"]`` the measurements whose residual exceeds ``threshold``
        (default 3) sigma; ``huber_c`` (default 1.5, units of sigma) sets Huber's corner.
    reference : "auto", "slack" or None
        See the module docstring.
    reference_angle : float, optional
        Angle of the slack bus (degrees) when the reference is fixed; default the case's
        (:attr:`Network.slack_angle`); refused where it would be ignored (PMU phasors fix the
        reference, or ``reference=None``).
    check_observability : bool
        Check at the first estimate that the meters determine the state (module
        docstring); where :func:`~pmuse_opt.observability.observable_by_inertia` does not
        show it, :func:`pmuse_opt.check_observability` (reference fixed as here) decides,
        and the :class:`NotObservableError` carries its report as ``report``.
    **options
        Passed to :func:`pmuse_opt.solve` (``tol``, ``xtol``, ``max_iter``, ``callback``,
        ``fixed``, method options such as ``step="svd"``) and checked here as ``solve``
        checks them; ``model``, ``x0``, ``weights``, ``b`` and ``plan`` are refused.
        ``fixed`` coordinates are held at the start's values in the solver's frame (step 1
        of the module docstring): with the slack as the reference, in the start rotated to
        the slack's angle 0, and the estimate is then rotated by the reference angle, so
        ``result.x[fixed] == x0[fixed]`` only where ``x0``'s slack angle is the reference
        angle (case14's flat start and ``reference_angle=25``: a held bus comes out turned
        by 25 degrees; with PMU phasors or ``reference=None`` they are held in ``x0``'s own
        frame).  The standard deviations of :attr:`EstimationResult.buses` and
        :meth:`crlb` hold them too (0 where a bus is held).

    Attributes
    ----------
    net, layout, method, criterion, reference
    model : QuadraticModel
        The model of the layout (target: the layout's values).
    weights : ndarray
        ``1 / layout.sigma``.
    observable : bool or None
        True once the check passed, None before (or with ``check_observability=False``).
    last : EstimationResult or None
        The last estimate of :meth:`estimate` (the start of ``x0="warm"``).
    plan : SolvePlan
        The symbolic work on the layout's pattern (module docstring), made at the first
        estimate and reused by every later solve and the observability test.

    An Estimator keeps :attr:`last`, the last solve's model and end point: use one per
    thread (a Dask series builds one per task).

    Raises
    ------
    CaseError, MeasurementError, SolverError
        For an invalid argument, naming it, before any work.
    """

    def __init__(self, net, layout: MeasurementSet, *, method: str | None = None,
                 criterion: str = "wls", reference="auto", reference_angle=None,
                 check_observability: bool = True, **options):
        if not isinstance(net, Network):
            raise SolverError(f"`net` must be a Network (see load_case); got "
                              f"{type(net).__name__}"
                              + (f" {net!r}: use load_case({net!r})" if isinstance(net, str)
                                 else ""))
        if not isinstance(layout, MeasurementSet):
            raise SolverError(f"`measurements` must be a MeasurementSet; got "
                              f"{type(layout).__name__}")
        if not isinstance(criterion, str) or criterion not in CRITERIA:
            raise SolverError(f"`criterion` must be one of {sorted(CRITERIA)}; got "
                              f"{criterion!r}")
        if method is None:
            method = "curvilinear" if criterion == "wls" else CRITERIA[criterion][0]
        if not isinstance(method, str) or method not in METHODS:
            raise SolverError(f"`method` must be one of {sorted(METHODS)}; got {method!r}")
        if method not in CRITERIA[criterion]:
            raise SolverError(f"method {method!r} does not minimise criterion {criterion!r}; "
                              f"use one of {CRITERIA[criterion]}")
        if not (reference is None or (isinstance(reference, str)
                                      and reference in ("auto", "slack"))):
            raise SolverError(f"`reference` must be 'auto', 'slack' or None; got "
                              f"{reference!r}")
        if not isinstance(check_observability, (bool, np.bool_)):
            raise SolverError(f"`check_observability` must be True or False; got "
                              f"{check_observability!r}")
        if reference_angle is None:
            theta = net.slack_angle
        elif _is_number(reference_angle) and abs(float_or_inf(reference_angle)) <= 360.0:
            theta = float(reference_angle)  # NaN, inf, 10**400 are refused below
        else:   # beyond one turn: a unit error (radians times 1e3?) or rounding's angle
            raise SolverError(f"`reference_angle` must be an angle in degrees within one "
                              f"turn (|angle| <= 360) or None; got {reference_angle!r:.60}")
        if reference == "slack" and layout.has_phasor:
            raise SolverError("`reference='slack'` conflicts with the PMU phasors among the "
                              "measurements (they fix the angle and sign themselves); use "
                              "reference='auto' or None")
        self.net, self.layout = net, layout
        self.method, self.criterion, self.reference = method, criterion, reference
        self.reference_angle = reference_angle
        self.check_observability = bool(check_observability)
        N, s = net.n_bus, net.slack_index
        self._theta = theta
        self._fix = reference == "slack" or (reference == "auto" and not layout.has_phasor)
        if reference_angle is not None and not self._fix:  # it would be ignored
            raise SolverError(f"`reference_angle` applies only where the slack fixes the "
                              f"reference; here "
                              + ("PMU phasors fix the rotation and sign" if reference
                                 else "reference=None fixes none")
                              + f": leave it None (got {theta:g})")
        if "plan" in options:
            raise SolverError("`plan` is not an option of an Estimator: it holds its own "
                              "(Estimator.plan)")
        own = sorted(set(options) & {"model", "x0", "weights", "b"})
        if own:  # `b` would silently replace every snapshot's values
            raise SolverError(f"{', '.join(f'`{k}`' for k in own)} cannot be passed as "
                              f"option(s) of an Estimator: it builds the model and weights "
                              f"from `layout`; give the values and sigmas to "
                              f"Estimator.estimate(values, sigma, x0=...)")
        # the slack's index is appended below: a boolean mask would become the indices 1
        # and 0 next to it, and an ndarray has no truth value (the indices themselves are
        # checked where they are used, naming them)
        fixed = options.pop("fixed", None)
        fixed = [] if fixed is None else fixed.tolist() if isinstance(fixed, np.ndarray) else fixed
        if not isinstance(fixed, (str, bytes)) and hasattr(fixed, "__iter__"):
            fixed = list(fixed)     # once: an iterator is read here only
        if not isinstance(fixed, list) or any(isinstance(f, (bool, np.bool_)) for f in fixed):
            raise SolverError(f"`fixed` must be a sequence of integer state indices, not a "
                              f"boolean mask (pass np.flatnonzero(mask)); got {fixed!r:.80}")
        # solve's checks, once, before the model is built (the methods check values further)
        check_solve_arguments(method, 2 * N, fixed=fixed, **options)
        # as Python ints: 3.0 is index 3 to solve, and the observability report reads them
        self._user_fixed = [int(k) for k in fixed_indices(fixed, 2 * N)]
        self._fixed = list(self._user_fixed) + ([N + s] if self._fix else [])
        if len(set(self._fixed)) == 2 * N:
            raise SolverError(f"`fixed` holds every one of the {2 * N} state coordinates"
                              + (f" but {N + s} (v_im of the slack bus {net.slack_bus}), which "
                                 f"the reference holds" if self._fix and N + s not in
                                 self._user_fixed else "")
                              + ": nothing is left to estimate")
        self._options = options
        if self._fix:
            self._ref_msg = (f"slack bus {net.slack_bus} at {theta:g} degrees"
                             + (" (the case's)" if reference_angle is None else "")
                             + ": solved with v_im fixed to 0 and v_re > 0, then rotated"
                             + (" (no PMU phasor fixes the rotation)" if reference == "auto"
                                else ""))
        else:
            self._ref_msg = ("none fixed: PMU phasors fix the rotation and sign"
                             if layout.has_phasor else
                             "none fixed (reference=None): the estimate is defined up to "
                             "rotation")
        self.model = build_model(net, layout)
        # every sigma is within [SIGMA_MIN, SIGMA_MAX] (MeasurementSet refuses others,
        # naming the row), so 1/sigma and 1/sigma^2 are finite and normal
        self.weights = self.model.check_weights(1.0 / layout.sigma)
        # correlated pairs (p, i): row i = (h_i - k h_p) / c, target (z_i - k z_p) / c
        self._pair_i = np.flatnonzero(layout.partner >= 0)
        self._pair_p = layout.partner[self._pair_i]
        self.observable = None
        self.last = None
        self.plan = SolvePlan(self.model)
        self._solved_model = self.model
        self._squared = None
        # (estimate, the solver's end point it is the rotation of) of the last solve
        self._end = None
        # (pattern, its Estimator or NotObservableError) of the last estimate() with
        # missing readings: the next one with the same pattern reuses it
        self._missing = None
        # a restored pattern's pseudo rows (values, sigmas) and undetermined buses (_restored)
        self._pseudo, self._unobserved = None, np.zeros(0, dtype=np.int64)

    def __repr__(self) -> str:
        return (f"Estimator({self.net.name}, {len(self.layout)} meters, method={self.method!r}, "
                f"criterion={self.criterion!r}, reference={self.reference!r})")

    # ------------------------------------------------------------------ snapshots
    def _settings(self) -> dict:
        """The constructor's keywords (to build the same Estimator on a Dask worker)."""
        return dict(self._options, fixed=list(self._user_fixed), method=self.method,
                    criterion=self.criterion, reference=self.reference,
                    reference_angle=self.reference_angle,
                    check_observability=self.check_observability)

    def _new_forms(self, sigma) -> bool:
        """Whether ``sigma`` changes a correlated pair's ratio ``s_i / s_p``, on which its
        whitened forms depend (then a snapshot needs a model of its own)."""
        lay, i, p = self.layout, self._pair_i, self._pair_p
        return bool(sigma is not None and sigma is not lay.sigma and i.size
                    and not np.array_equal(sigma[i] / sigma[p], lay.sigma[i] / lay.sigma[p]))

    def _target(self, values: np.ndarray, sigma: np.ndarray | None):
        """The model and weights of one snapshot (values and sigmas already validated);
        ``sigma=None`` keeps the layout's."""
        lay, i = self.layout, self._pair_i
        own = sigma is None or sigma is lay.sigma
        w = self.weights if own else 1.0 / sigma
        if self._new_forms(sigma):
            return build_model(self.net, lay.replace(value=values, sigma=sigma)), w
        if values is lay.value:
            return self.model, w
        b = _model_targets(lay, values) if i.size else values
        # from the model last solved on: its copies share the patterns it computed
        return self._solved_model.with_target(b), w

    def _checked_values(self, values, T: int | None = None):
        """``values`` as a float array of shape (m,) (or (T, m) when ``T`` is given:
        any T >= 1), finite or NaN (a missing reading), squared magnitudes >= 0; else
        SolverError naming it."""
        m = len(self.layout)
        a = _real_array(self.layout.aligned(values, "values", SolverError), "values")
        if T is None and a.shape != (m,):
            raise SolverError(f"`values` must have one entry per meter, shape ({m},); got "
                              f"shape {a.shape}")
        if T is not None and (a.ndim != 2 or a.shape[1] != m or a.shape[0] < 1):
            raise SolverError(f"`values` must have shape (T, {m}), T >= 1: one row of the {m} "
                              f"meters' values per snapshot; got shape {a.shape}")
        self._refuse(np.isinf(a), a, "`values` must be finite (NaN marks a missing reading); "
                     "entry {at} ({meter}) is {got}")
        if self._squared is None:  # rows holding squared magnitudes (first new values)
            self._squared = np.isin(self.layout.kind, SQUARED_KINDS)
        self._refuse(self._squared & (a < 0), a, "`values` entry {at} ({meter}) is a squared "
                     "magnitude and must be >= 0; got {got}")
        return a

    def _checked_sigma(self, sigma, T: int | None = None):
        """``sigma`` of shape (m,) (or (T, m) when ``T`` is given), each within
        ``[SIGMA_MIN, SIGMA_MAX]``; else SolverError naming it."""
        m = len(self.layout)
        a = _real_array(self.layout.aligned(sigma, "sigma", SolverError), "sigma")
        ok = a.shape == (m,) or (T is not None and a.shape == (T, m))
        if not ok:
            want = f"({m},)" + ("" if T is None else f" or ({T}, {m})")
            raise SolverError(f"`sigma` must have shape {want} (one per meter"
                              + ("" if T is None else ", or one row per snapshot")
                              + f"); got shape {a.shape}")
        self._refuse(~(np.isfinite(a) & (a >= SIGMA_MIN) & (a <= SIGMA_MAX)), a,
                     "`sigma` entry {at} ({meter}) must be positive, finite and within "
                     f"[{SIGMA_MIN:.4g}, {SIGMA_MAX:.4g}]; got {{got}}")
        return a

    def _refuse(self, bad: np.ndarray, a: np.ndarray, message: str) -> None:
        """SolverError for the first True entry of ``bad``, if any: ``message`` (this
        module's text) with its index ``at``, its ``meter`` and the value it ``got``."""
        if bad.any():
            at = tuple(int(k) for k in np.argwhere(bad)[0])
            raise SolverError(message.format(at=at, meter=self.layout.describe(at[-1]),
                                             got=a[at]))

    def _warm(self) -> bool:
        """Whether :attr:`last` can start the next solve (``x0="warm"``): there is one, and
        it is finite and not near the trivial point ``V = 0`` (:func:`_can_warm`)."""
        return self.last is not None and _can_warm(self.last.x)

    def _start_of(self, x0, values=None) -> np.ndarray:
        """The starting state from ``x0`` ("flat", "warm" or an array), validated; the flat
        one turned to the snapshot's PMU voltage phasors (:meth:`_flat`)."""
        if isinstance(x0, str) and x0 == "warm":
            # last.x, not last.V: a partial estimate's V is NaN at its undetermined buses
            return _start(self.net, self.last.x) if self._warm() else self._flat(values)
        if isinstance(x0, str) and x0 != "flat":
            raise SolverError(f"`x0` must be 'flat', 'warm' or an array; got {x0!r}")
        if isinstance(x0, str):
            return self._flat(values)
        return _start(self.net, x0)

    def _flat(self, values=None) -> np.ndarray:
        """``net.flat_state()``, turned where the PMU phasors give the reference (not
        :attr:`reference` "slack", a layout with phasors, no coordinates held by
        ``fixed``) by the angle ``arg sum_i z_i conj(f_i)`` of the snapshot's voltage
        phasors ``z_i = v_re + j v_im`` (the buses with both parts read, ``values`` default
        the layout's) against the flat voltages ``f_i``: SCADA readings do not see a
        common turn, so PMU angles far from the case's (a frame half a turn away: bus 49
        of case118 at 179.7 degrees) left the flat start that far from the estimate, and
        from there the solve stopped at a spurious stationary point (J 4e6 on 855 degrees
        of freedom, |V| off by 1.5 p.u.)."""
        flat = self.net.flat_state()
        lay = self.layout
        if self._fix or not lay.has_phasor or len(self._user_fixed):
            return flat   # held coordinates (fixed=) keep their flat values
        vals = lay.value if values is None else np.asarray(values, dtype=float)
        N = self.net.n_bus
        parts = []
        for kind in ("v_re", "v_im"):
            rows = np.flatnonzero((lay.kind == kind) & np.isfinite(vals))
            part, count = np.zeros(N), np.zeros(N)
            if rows.size:
                at = self.net.bus_positions(lay.bus[rows])
                np.add.at(part, at, vals[rows])
                np.add.at(count, at, 1.0)
            parts.append((part, count))
        (re, nre), (im, nim) = parts
        both = (nre > 0) & (nim > 0)
        f = flat[:N] + 1j * flat[N:]
        turn = np.sum((re[both] / nre[both] + 1j * im[both] / nim[both]) * np.conj(f[both]))
        if not abs(turn) > 0:
            return flat
        return voltage_to_state(f * (turn / abs(turn)))

    def estimate(self, values=None, sigma=None, *, x0="flat",
                 partial: bool = False) -> EstimationResult:
        """The estimate of one snapshot of the layout's meters.

        Parameters
        ----------
        values : array_like, shape (m,), optional
            The meters' values (per unit, the layout's order); default the layout's.  NaN
            marks a missing reading: the estimate is then that of an Estimator of the layout
            without those rows (its ``measurement_set`` has only the others; see
            :meth:`series`; the last pattern's Estimator is kept for the next call), and
            NotObservableError names them where they leave the state undetermined.
        sigma : array_like, shape (m,), optional
            Their standard deviations; default the layout's.
        x0 : "flat", "warm" or array_like
            ``"flat"`` is ``net.flat_state()`` (``[1_N; 0_N]`` without phase shifters),
            turned, where the layout has phasors, ``reference`` is not ``"slack"`` and
            ``fixed`` holds no coordinate (held at their flat values), by
            the mean angle of the snapshot's voltage phasors from it (``arg sum z_i
            conj(f_i)`` over the buses with both ``v_re`` and ``v_im`` read): SCADA readings
            do not see a common turn, and from a start half a turn from the PMUs' frame
            the solve could end at a spurious stationary point (case39, PMU angles near
            180 degrees: J 2.4e6 on 229 degrees of freedom, reported a success;
            ``tests/test_estimator_pmu_frame.py``);
            ``"warm"`` the last estimate of this Estimator (:attr:`last`; flat before the
            first and after a non-finite one or one near the trivial point ``V = 0``,
            median ``|V|`` below :data:`COLLAPSED_VM`; see the module docstring);
            an array is the real Cartesian state ``[v_x; v_y]`` (length 2N) or complex
            voltages (length N).  With ``criterion="lav"`` or ``"huber"`` it starts the WLS fit,
            whose estimate starts the robust one.
        partial : bool
            Where the meters (those with a value) leave some buses undetermined, estimate
            the others and give those ``V`` NaN (``info["unobserved"]``, their ids) instead
            of NotObservableError: a minimal critical set of pseudo-measurements, fitted
            exactly, fixes the rest (:meth:`series`' ``partial``; ``measurement_set``
            holds them, source ``pseudo``); the tables have NaN rows there and the others'
            standard deviations.  Where none restores it, NotObservableError still.

        Returns
        -------
        EstimationResult
            ``info["reference"]`` says how the reference was fixed; ``info["fixed"]`` are
            the fixed coordinates in the solver's frame (slack angle 0 before step 3);
            ``measurement_set`` carries this snapshot's values and sigmas.

        Raises
        ------
        SolverError
            For an invalid argument, naming it, before any work.
        NotObservableError
            If the meters do not determine the state (checked at the first estimate).
        """
        lay = self.layout
        vals = lay.value if values is None else self._checked_values(values)
        sig = None if sigma is None else self._checked_sigma(sigma)
        if not isinstance(partial, (bool, np.bool_)):
            raise SolverError(f"`partial` must be True or False; got {partial!r}")
        if partial and not self.check_observability:
            raise SolverError(_PARTIAL_NEEDS_CHECK)
        warm = isinstance(x0, str) and x0 == "warm" and self._warm()
        x = self._start_of(x0, vals)
        miss = np.isnan(vals)
        if partial:
            sub = self._partial(miss)
            if sub is not None:   # the readings leave buses undetermined: restored
                keep = ~miss
                res = sub.estimate(np.concatenate([vals[keep], sub._pseudo[0]]),
                                   None if sig is None else np.concatenate(
                                       [sig[keep], sub._pseudo[1]]), x0=state_to_voltage(x))
                V = res.V.copy()
                V[sub._unobserved] = np.nan + 1j * np.nan
                self.last = replace(res, V=V, info={
                    **res.info, "unobserved": self.net.bus_ids[sub._unobserved].copy()})
                return self.last
        if miss.any():
            key = miss.tobytes()
            if self._missing is None or self._missing[0] != key:
                try:
                    self._missing = (key, self._without(miss))
                except NotObservableError as exc:
                    self._missing = (key, exc)
            sub = self._missing[1]
            if isinstance(sub, NotObservableError):   # the verdict of this pattern, kept
                raise NotObservableError(str(sub), deficiency=sub.deficiency,
                                         report=sub.report)
            keep = ~miss
            self.last = sub.estimate(vals[keep], None if sig is None else sig[keep],
                                     x0=state_to_voltage(x))
            return self.last
        model, w = self._target(vals, sig)
        ms = lay if values is None and sigma is None else lay.replace(
            value=vals, sigma=lay.sigma if sig is None else sig)
        xs, res, info = self._solve(model, w, x, warm)
        self.last = EstimationResult(x=xs, success=res.success, status=res.status,
                                     message=res.message, nit=res.nit, cost=res.cost,
                                     history=res.history, info=info, V=state_to_voltage(xs),
                                     bus_ids=self.net.bus_ids.copy(), net=self.net,
                                     measurement_set=ms, reference=self.reference)
        return self.last

    def snapshot(self, values, sigma=None) -> MeasurementSet:
        """One snapshot's readings as a set: the layout's rows with ``values`` and ``sigma``
        (default the layout's), a missing reading (NaN) left out -- the set that
        :meth:`estimate` of these values estimates (for ``identify_bad_data`` or
        ``check_observability`` of that snapshot); its rows are the layout's
        ``np.flatnonzero(~np.isnan(values))``.  SolverError for values or sigmas
        :meth:`estimate` refuses."""
        vals = self._checked_values(values)
        sig = self.layout.sigma if sigma is None else self._checked_sigma(sigma)
        keep = ~np.isnan(vals)
        return self.layout.replace(value=np.where(keep, vals, self.layout.value),
                                   sigma=sig).subset(keep)

    def restoring_rows(self, values) -> MeasurementSet | None:
        """The pseudo-measurements ``series(..., partial=True)`` adds to a snapshot's
        readings (a minimal, critical set at the case's scheduled values; :meth:`_restored`),
        or None where its missing readings (NaN in ``values``) leave the state determined,
        or no candidate restores it."""
        miss = np.isnan(self._checked_values(values))
        if not miss.any():
            return None
        try:   # the pattern's Estimator, kept for the next call (identify_bad_data_series)
            sub = self._partial(miss)
        except NotObservableError:
            return None
        if sub is None:
            return None
        m = len(sub.layout)
        return sub.layout.subset(np.arange(m - sub._pseudo[0].size, m))

    @property
    def settings(self) -> dict:
        """The constructor's keywords but ``net`` and ``layout``: ``Estimator(net, other,
        **est.settings)`` estimates another layout the same way."""
        return self._settings()

    def _partial(self, miss: np.ndarray):
        """For ``estimate(partial=True)``: the restored Estimator of the readings present
        (:meth:`_restored`; kept for the next call with the same pattern), or None where
        they determine the state; NotObservableError where nothing restores it."""
        plain = miss.tobytes()
        key = ("partial", plain)
        if self._missing is not None and self._missing[0] == key:
            return self._missing[1]
        if (miss.any() and self._missing is not None and self._missing[0] == plain
                and not isinstance(self._missing[1], NotObservableError)):
            return None   # the pattern's Estimator (kept by the path below) determines it
        if miss.any():
            sub = self._without(miss, None, True)
            if sub._pseudo is None:   # determined: kept as the missing readings' Estimator
                self._missing = (plain, sub)
                return None
        else:
            flat = self.net.flat_state()
            try:
                self._check(self.model, self.weights,
                            self._in_frame(flat) if self._fix else flat,
                            list(self._fixed), self.plan)
                sub = None
            except NotObservableError as exc:
                sub = self._restored(exc.report)
                if sub is None:
                    raise
        self._missing = (key, sub)
        return sub

    def _without(self, miss: np.ndarray, layout: MeasurementSet | None = None,
                 partial: bool = False):
        """The Estimator of ``layout`` (default the layout) without the rows ``miss`` (a
        snapshot's missing readings): same network, method, reference and options, its own
        model, plan and observability verdict, taken here at the flat start as
        :func:`pmuse_opt.estimate` of those rows takes it (at a warm start a reading can
        seem to determine what it does not at flat: Q readings the angle of a bus whose P
        reading is missing).  A correlated pair that lost one row keeps the other as an
        ordinary meter with its own sigma (:meth:`MeasurementSet.subset`).
        NotObservableError, named, where the rows left do not determine the state, unless
        ``partial`` and pseudo-measurements restore it (:meth:`_restored`)."""
        lay = self.layout if layout is None else layout
        if miss.all():
            raise NotObservableError(f"{self._missing_note(miss)}: no reading is left",
                                     deficiency=2 * self.net.n_bus)
        sub = Estimator(self.net, lay.subset(~miss), **self._settings())
        if sub.check_observability:
            flat = self.net.flat_state()
            try:
                sub._check(sub.model, sub.weights, sub._in_frame(flat) if sub._fix else flat,
                           list(sub._fixed), sub.plan)
            except NotObservableError as exc:
                restored = sub._restored(exc.report) if partial else None
                if restored is not None:
                    return restored
                raise NotObservableError(f"{self._missing_note(miss)}: {exc}",
                                         deficiency=exc.deficiency, report=exc.report) from None
        return sub

    def _restored(self, report):
        r"""An Estimator of this layout with pseudo-measurements that determine what its
        readings leave undetermined (``report``, its observability verdict at flat), or
        None where none do.  They are a minimal set (:func:`restore_observability`,
        candidates ``"all"``: P, Q injections and ``|V|^2`` at the case's scheduled
        values), ``d`` rows for a null space of dimension ``d``, so each is critical: for
        any point ``x`` on the readings' set of minimisers ``x^* + N a`` the pseudo rows
        are fitted exactly by some ``a`` (``P N`` is square and regular), so the estimate
        lies on that set and the determined buses (which ``N`` does not touch) are the
        readings' estimate whatever the pseudo values.  Its ``_pseudo`` holds their
        values and sigmas, ``_unobserved`` the undetermined buses' positions."""
        if report is None or report.unobservable_buses.size == 0 or \
                report.unobservable_buses.size >= self.net.n_bus:
            return None   # nothing to leave out, or nothing left: no partial estimate
        # chosen against the verdict's own null space, which holds the `fixed` coordinates
        # (restore_observability's own check, without them, had asked for a row per fixed
        # coordinate more: not critical, so not fitted, and the fit test's dof one more)
        try:
            added = _restoring_rows(self.net, self.layout, _candidate_set(self.net, "all", 1.0),
                                    report, reference="slack" if self._fix else None)
        except PmuseError:
            return None
        if added is None or len(added) != report.deficiency:
            return None
        sub = Estimator(self.net, MeasurementSet.concat([self.layout, added]),
                        **self._settings())
        flat = self.net.flat_state()
        try:
            sub._check(sub.model, sub.weights, sub._in_frame(flat) if sub._fix else flat,
                       list(sub._fixed), sub.plan)
        except NotObservableError:
            return None
        sub._pseudo = (added.value, added.sigma)
        sub._unobserved = np.array([self.net.bus_index[int(b)]
                                    for b in report.unobservable_buses], dtype=np.int64)
        return sub

    def _missing_note(self, miss: np.ndarray) -> str:
        """Which readings of a snapshot are missing, for an error message."""
        at = np.flatnonzero(miss)
        names = ", ".join(self.layout.describe(int(i)) for i in at[:5])
        return (f"without the snapshot's {at.size} missing reading(s) (NaN values) "
                f"{names}{' ...' if at.size > 5 else ''}")

    def _solve(self, model, w, x, warm: bool = False):
        """Steps 1-3 of the reference around one solve from the state ``x`` (``warm``: a
        previous estimate, module docstring); the observability check first when it has
        not run yet.  Returns ``(x, res, info)``."""
        net = self.net
        N, s = net.n_bus, net.slack_index
        fixed = list(self._fixed)
        end = self._end
        if self._fix and end is not None and np.array_equal(x, end[0]):
            x = end[1].copy()  # the last estimate: step 1 is the last solve's end point
        elif self._fix:
            x = self._in_frame(x)
        # new forms (a pair's sigma ratio changed): the solve makes its own plan
        plan = self.plan if self.plan.serves(model) else None
        if self.check_observability and self.observable is None:
            self._check(model, w, x, fixed, plan)
        options = self._options
        if self.criterion != "wls":  # a robust fit starts from the WLS estimate
            wls_opts = {k: v for k, v in options.items() if k in ("tol", "xtol")}
            start = solve(model, x, weights=w, method="curvilinear", fixed=fixed, plan=plan,
                          **wls_opts)
            if np.all(np.isfinite(start.x)):
                x = start.x
        if warm and self.method == "curvilinear" and "lam0" not in options:
            options = dict(options, lam0=0.0)
        res = solve(model, x, weights=w, method=self.method, fixed=fixed, plan=plan, **options)
        V_end = np.hypot(res.x[:N], res.x[N:])
        if res.success and np.median(V_end) < COLLAPSED_VM:
            # every measurement is quadratic in v, so J(0) = 0 and v = 0 is stationary: a
            # point there "converges" (a user's 5-bus PGM net from flat, |V| 0-0.15 p.u.)
            res = replace(res, success=False, status=-4, message=(
                f"{res.message}; but the estimate is the trivial stationary point near V = 0 "
                f"(median |V| {np.median(V_end):.3g} p.u.; every measurement is quadratic in "
                "V, so its Jacobian vanishes there): not an estimate; start from the case's "
                "voltages (x0) or check the meters' units and signs"))
        if model.rows is self.model.rows:
            self._solved_model = model
        xs = res.x
        info = dict(res.info, criterion=self.criterion, reference=self._ref_msg)
        self._end = None
        if self._fix:
            V = state_to_voltage(xs)
            flipped = bool(V[s].real < 0)
            if flipped:
                # every measurement is homogeneous (no phasor): h(-x) = h(x), cost unchanged
                V = -V
                info["sign_flipped"] = True
            xs = voltage_to_state(V * np.exp(1j * np.deg2rad(self._theta)))  # step 3
            info["reference_angle"] = self._theta
            if not flipped and np.all(np.isfinite(res.x)):
                self._end = (xs.copy(), res.x.copy())
        return xs, res, info

    def _in_frame(self, x) -> np.ndarray:
        """Step 1 of the reference (module docstring): the state ``x`` rotated so that the
        slack's angle is 0, its ``v_im`` set to 0."""
        N, s = self.net.n_bus, self.net.slack_index
        x = voltage_to_state(slack_frame(x[:N] + 1j * x[N:], s))
        x[N + s] = 0.0
        return x

    def _check(self, model, w, x, fixed, plan) -> None:
        """The observability verdict of the layout at the state ``x`` (once):
        :func:`observable_by_inertia`, and the full check if it does not pass; where that
        finds a deficiency at a start that is not flat, once more at the flat state (a
        start with buses at 0 V, where their meters' Jacobian vanishes, is no evidence
        against the layout)."""
        net, N = self.net, self.net.n_bus
        free = np.setdiff1d(np.arange(2 * N), fixed_indices(fixed, 2 * N)) if fixed else None

        def report_at(x):
            return (observability_check(self, x0=x, weak_std=None) if self._user_fixed
                    else observability_check(net, self.layout, x0=x, model=model,
                                             reference="slack" if self._fix else None,
                                             weak_std=None))

        if not observable_by_inertia(model, x, free, weights=w, plan=plan):
            report = report_at(x)
            flat = net.flat_state()
            if self._fix:
                flat = self._in_frame(flat)
            if not report.observable and not np.array_equal(flat, x) and (
                    observable_by_inertia(model, flat, free, weights=w, plan=plan)
                    or report_at(flat).observable):
                report = None
            if report is not None and not report.observable:
                bus = report.unobservable_buses
                raise NotObservableError(
                    f"the measurements do not determine the state of {net.name}: rank "
                    f"deficiency {report.deficiency}; {bus.size} unobservable bus(es) "
                    f"{', '.join(map(str, bus[:10]))}{' ...' if bus.size > 10 else ''} "
                    f"(reference: {self._ref_msg}; the report is the exception's `.report`)"
                    + _islands_note(net, self.layout), deficiency=report.deficiency,
                    report=report)
        self.observable = True

    def crlb(self, V):
        """The Cramér–Rao bound of this layout at the true voltages ``V``
        (:func:`pmuse_opt.crlb` with the Estimator's reference and model), holding its
        ``fixed`` coordinates as its estimates do: where the slack is the reference, in the
        solver's frame, ``V`` rotated to the slack's angle 0 (``CRLB.V``; the magnitude and
        angle variances and the trace are those of every frame)."""
        return self._bound(V)

    def _bound(self, V, sigma=None):
        """:meth:`crlb` of the layout with the sigmas ``sigma`` (default the layout's; its
        model's forms where they are the same)."""
        from .crlb import crlb

        lay, model = self.layout, self.model
        if sigma is not None:
            lay = lay.replace(sigma=sigma)
            model = None if self._new_forms(sigma) else model
        if not self._user_fixed:
            return crlb(self.net, lay, V, reference=self.reference, model=model)
        V = check_bus_voltages(self.net, V, SolverError)
        if self._fix:
            V = slack_frame(V, self.net.slack_index)
        return crlb(self.net, lay, V, reference=self.reference, model=model,
                    fixed=self._user_fixed)

    def frame_solver(self, **options) -> FrameSolver:
        """A :class:`~pmuse_opt.solvers.FrameSolver` for 30 Hz frames of this layout on the
        Estimator's model, fixed coordinates and :attr:`plan`, in the solver's frame (step
        1 of the module docstring).  Its targets must be whitened as the model's rows
        (``pmuse_opt.model_targets(layout, values)``: a pair's raw readings give a wrong
        estimate); ``options`` as FrameSolver's (default method the Estimator's if it has a
        frame path)."""
        if "plan" in options or "fixed" in options:
            raise SolverError("`plan` and `fixed` of a frame solver are the Estimator's")
        if "method" not in options and self.method in FRAME_METHODS:
            options["method"] = self.method
        return FrameSolver(self.model, fixed=self._fixed, plan=self.plan, **options)

    # ------------------------------------------------------------------ time series
    def series(self, values, sigma=None, *, x0="warm", progress: bool = False,
               scheduler=None, chunk: int | None = None,
               connect_timeout: float = CONNECT_TIMEOUT, partial: bool = False,
               std: bool = False) -> SeriesResult:
        """Estimate a time series of snapshots of the layout's meters.

        Parameters
        ----------
        values : array_like, shape (T, m)
            One row of the meters' per-unit model values per snapshot, in the layout's
            order (docs/measurements.md, 'One file is one snapshot').  A polar phasor's
            Cartesian sigmas and correlation depend on its reading: its correlation
            ``rho`` stays the layout's (:func:`read_series`: the meter's earliest
            reading's; ``sigma`` changes the sigmas only), which
            is wrong once the phasor's angle has turned far from the layout's (a user
            review: 1.2 rad off, MSE 1.18x the bound against 1.055x estimated one by one);
            for such a stream estimate each snapshot's own ``read_measurements`` set.
            NaN marks a missing reading: the snapshot is estimated without it, by an
            Estimator of the layout without those rows (built once per pattern of missing
            readings, the latest :data:`MISSING_PATTERNS` kept within the call), which
            checks their observability: where they leave the state undetermined (a
            critical reading, ``check_observability(...).critical``, or every reading of a
            region) the snapshot has status -5, ``success`` False and ``V`` NaN, and the
            next one starts from the last estimate.  A correlated pair with one row
            missing keeps the other as an ordinary meter with its own sigma; a snapshot
            without any PMU phasor left is given in the slack's reference, as
            :func:`pmuse_opt.estimate` of those rows gives it.  With ``partial`` such a
            snapshot is estimated where its readings determine it (below).
        sigma : array_like, shape (m,) or (T, m), optional
            Standard deviations for every snapshot, or one row per snapshot; default the
            layout's (finite, also at a missing reading).
        x0 : "warm" or "flat"
            ``"warm"``: each snapshot starts from the previous one's estimate (the first,
            and one after a non-finite estimate or one near the trivial point ``V = 0``,
            median ``|V|`` below :data:`COLLAPSED_VM`, from flat); ``"flat"``: every snapshot
            from ``net.flat_state()``, turned to that snapshot's PMU voltage phasors as
            :meth:`estimate` turns it.  Either way snapshot ``t`` is, to the solver's
            tolerance, what :meth:`estimate` gives from the same start (module docstring).
        progress : bool
            A tqdm progress bar (per snapshot; per chunk with a scheduler).
        scheduler : str or distributed.Client, optional
            A Dask scheduler address (``tcp://host:8786``) or a client: chunks of
            ``chunk`` consecutive snapshots go to the workers as tasks, each building its
            own Estimator from the network and the layout once (the model is not sent).
            With ``x0="warm"`` the first snapshot of each chunk starts from flat.
        chunk : int, optional
            Snapshots per task with a scheduler; default ``ceil(T / workers)``.
        connect_timeout : float
            Seconds to wait for a ``scheduler`` address to answer (at most a day).
        partial : bool
            Where a snapshot's missing readings leave some buses undetermined (a leaf bus
            whose injection and line flow are both missing), estimate the others and give
            those buses ``V`` NaN (``SeriesResult.unobserved`` counts them) instead of
            status -5 for the whole snapshot.  The pattern's layout gets a minimal set of
            pseudo-measurements (:func:`pmuse_opt.restore_observability`), each critical,
            so the determined buses are the readings' own estimate whatever their values
            (``_restored``); the fit test's ``dof`` is the readings' redundancy.  Where no
            candidate restores it (an island without an angle reference) the snapshot
            stays at -5.
        std : bool
            Also each snapshot's per-bus standard deviations (``SeriesResult.vm_std``,
            ``va_std_deg``: :func:`pmuse_opt.crlb` of its meters and sigmas at its
            estimate, as ``EstimationResult.buses``), at the cost of a selected inverse of
            the gain per snapshot.  For the robust criteria it is, as there, the WLS bound
            at the robust estimate: LAV's estimates spread more than it says.

        Returns
        -------
        SeriesResult

        Raises
        ------
        SolverError
            For an invalid argument, naming it, or a scheduler that does not answer;
            before any estimate.
        NotObservableError
            If the meters do not determine the state.
        """
        vals = self._checked_values(values, T=-1)
        T = vals.shape[0]
        sig = None if sigma is None else self._checked_sigma(sigma, T=T)
        if not (isinstance(x0, str) and x0 in ("warm", "flat")):
            raise SolverError(f"`x0` of a series must be 'warm' or 'flat'; got {x0!r}")
        if not isinstance(progress, (bool, np.bool_)):
            raise SolverError(f"`progress` must be True or False; got {progress!r}")
        if not isinstance(partial, (bool, np.bool_)):
            raise SolverError(f"`partial` must be True or False; got {partial!r}")
        if partial and not self.check_observability:
            raise SolverError(_PARTIAL_NEEDS_CHECK)
        if not isinstance(std, (bool, np.bool_)):
            raise SolverError(f"`std` must be True or False; got {std!r}")
        if chunk is not None and (isinstance(chunk, (bool, np.bool_))
                                  or not isinstance(chunk, (int, np.integer)) or chunk < 1):
            raise SolverError(f"`chunk` must be a positive integer (snapshots per task) or "
                              f"None; got {chunk!r}")
        if not (_is_number(connect_timeout) and 0 < connect_timeout <= CONNECT_TIMEOUT_MAX):
            raise SolverError(f"`connect_timeout` must be a positive number of seconds, at "
                              f"most {CONNECT_TIMEOUT_MAX:g} (a day); got {connect_timeout!r}")
        if scheduler is not None and self._options.get("callback") is not None:
            raise SolverError("the `callback` option runs in this process: it cannot go to "
                              "Dask workers; run the series without `scheduler`")
        if scheduler is None:
            if chunk is not None:
                raise SolverError("`chunk` needs a `scheduler` (it is the number of snapshots "
                                  "per Dask task)")
            return self._series(vals, sig, x0, progress, bool(partial), bool(std))
        return self._series_dask(vals, sig, x0, progress, scheduler, chunk, connect_timeout,
                                 bool(partial), bool(std))

    def _series(self, vals, sig, x0, progress, partial=False, std=False) -> SeriesResult:
        """The snapshots one after another in this process (arguments validated)."""
        T, N = vals.shape[0], self.net.n_bus
        per_row = sig is not None and sig.ndim == 2
        x, warm, rows = None, False, []   # x: the last estimate where warm, else set below
        shared = None   # one sigma for every snapshot that changes a pair's forms: one model
        if not per_row and self._new_forms(sig):
            lay = self.layout.replace(sigma=sig)
            shared = lay, build_model(self.net, lay), 1.0 / sig
        missing = np.isnan(vals)
        # the Estimators of this call's missing-reading patterns (None: not observable),
        # the latest MISSING_PATTERNS of them
        subs: dict[bytes, Estimator | None] = {}
        # dependent precise rows of each (pattern, precise set): the fit test's rank, once
        ranks: dict[tuple[bytes, bytes], int] = {}
        with _progress_bar(progress, T) as bar:
            for t in range(T):
                t0 = time.perf_counter()
                miss = missing[t]
                est, keep = self, slice(None)
                if miss.any():
                    key = miss.tobytes()
                    if key not in subs:
                        if len(subs) >= MISSING_PATTERNS:
                            del subs[next(iter(subs))]
                        try:
                            subs[key] = self._without(miss, None if shared is None
                                                      else shared[0], partial)
                        except NotObservableError:
                            subs[key] = None
                    est, keep = subs[key], ~miss
                xs = None
                if not warm:  # flat, turned to this snapshot's PMU phasors (_flat)
                    x = self._flat(vals[t])
                if est is not None:
                    sig_t = sig[t] if per_row else sig
                    if est is not self:
                        v_t = vals[t][keep]
                        s_t = None if shared is not None or sig_t is None else sig_t[keep]
                        if est._pseudo is not None:   # partial: the restoring rows after
                            v_t = np.concatenate([v_t, est._pseudo[0]])
                            s_t = None if s_t is None else np.concatenate([s_t,
                                                                           est._pseudo[1]])
                        model, w = est._target(v_t, s_t)
                    elif shared is None:
                        model, w = self._target(vals[t], sig_t)
                    else:
                        model, w = shared[1].with_target(
                            _model_targets(shared[0], vals[t])), shared[2]
                    xs, res, _ = est._solve(model, w, x, warm)
                bound = (np.full(N, np.nan), np.full(N, np.nan)) if std else None
                if std and xs is not None and res.success:
                    try:   # the sigmas the estimate weighed its rows with
                        b = est._bound(xs[:N] + 1j * xs[N:],
                                       s_t if est is not self else sig_t)
                        bound = (np.sqrt(b.magnitude_variance),
                                 np.rad2deg(np.sqrt(b.angle_variance)))
                    except NotObservableError:
                        pass
                    bound[0][est._unobserved] = bound[1][est._unobserved] = np.nan
                J, dof = np.nan, 0
                if xs is not None and res.success and self.criterion == "wls":
                    precise = res.info["precise"]
                    at = (miss.tobytes(), precise.tobytes())
                    J, dof, _, ranks[at] = fit_statistic(model, w, res.x, precise,
                                                         res.info["n_free"], ranks.get(at),
                                                         res.info["fixed"])
                if xs is None:  # the missing readings leave the state undetermined
                    rows.append((np.full(N, np.nan + 1j * np.nan), False, -5, 0, np.nan,
                                 time.perf_counter() - t0, int(miss.sum()), J, dof, N, bound))
                else:
                    V_t = xs[:N] + 1j * xs[N:]
                    lost = est._unobserved
                    if lost.size:   # partial: the buses the readings leave undetermined
                        V_t[lost] = np.nan + 1j * np.nan
                    rows.append((V_t, res.success, res.status, res.nit, res.cost,
                                 time.perf_counter() - t0, int(miss.sum()), J, dof,
                                 lost.size, bound))
                    if x0 == "warm":
                        warm = _can_warm(xs)
                        x = xs
                bar.update(1)
        bounds = [r[-1] for r in rows]
        V, success, status, nit, cost, secs, nmiss, chi2, dof, lost = (
            np.array(c) for c in zip(*(r[:-1] for r in rows)))
        return SeriesResult(V=V.astype(complex), success=success.astype(bool),
                            status=status.astype(np.int64), nit=nit.astype(np.int64),
                            cost=cost.astype(float), seconds=secs,
                            bus_ids=self.net.bus_ids.copy(), missing=nmiss.astype(np.int64),
                            chi2=chi2.astype(float), dof=dof.astype(np.int64),
                            unobserved=lost.astype(np.int64),
                            vm_std=np.array([b[0] for b in bounds]) if std else None,
                            va_std_deg=np.array([b[1] for b in bounds]) if std else None)

    def _series_dask(self, vals, sig, x0, progress, scheduler, chunk, timeout,
                     partial=False, std=False) -> SeriesResult:
        """Chunks of snapshots as Dask tasks (arguments validated)."""
        from distributed import Client, as_completed
        own = None
        if isinstance(scheduler, Client):
            if scheduler.status != "running":  # a closed one raised a bare KeyError
                raise SolverError(f"`scheduler` is a distributed.Client that is not running "
                                  f"(status {scheduler.status!r}: closed, or its `with` "
                                  f"block has ended); pass an open client or an address")
            client = scheduler
        elif isinstance(scheduler, str) and scheduler:
            client = own = connect(scheduler, timeout, SolverError, "`connect_timeout`")
        else:
            raise SolverError(f"`scheduler` must be a Dask scheduler address such as "
                              f"'tcp://127.0.0.1:8786' or a distributed.Client; got "
                              f"{scheduler!r}")
        try:
            T = vals.shape[0]
            if chunk is None:
                workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"]))
                chunk = -(-T // workers)
            starts = list(range(0, T, int(chunk)))
            per_row = sig is not None and sig.ndim == 2
            try:
                # unique keys: a hashed key shared with an earlier call can be released
                net_f, lay_f = client.scatter([self.net, self.layout], broadcast=True,
                                              hash=False)
                # the values go to the workers as data, not inside the task graph
                val_f = client.scatter([vals[a:a + chunk] for a in starts], hash=False)
                sig_f = (client.scatter([sig[a:a + chunk] for a in starts], hash=False)
                         if per_row else [sig] * len(starts))
            except TimeoutError as exc:  # distributed: "No valid workers found"
                raise SolverError(
                    f"`scheduler` {client.scheduler.address!r} has no worker to take the "
                    f"series' tasks ({type(exc).__name__}: {exc}); start workers (`dask "
                    f"worker ADDRESS`) or run the series without `scheduler`") from None
            settings = self._settings()
            futures = [client.submit(_series_chunk, net_f, lay_f, settings, v, sg, x0,
                                     partial, std, pure=False)
                       for v, sg in zip(val_f, sig_f)]
            at = {f.key: a for f, a in zip(futures, starts)}
            parts = {}
            with _progress_bar(progress, T) as bar:
                for fut in as_completed(futures):
                    part = fut.result()  # a worker's exception is re-raised here
                    parts[at[fut.key]] = part
                    bar.update(len(part))
        finally:
            if own is not None:
                own.close()
        ordered = [parts[a] for a in starts]
        return SeriesResult(**{f: np.concatenate([getattr(p, f) for p in ordered])
                               for f in ("V", "success", "status", "nit", "cost", "seconds",
                                         "missing", "chi2", "dof", "unobserved")},
                            **({f: np.concatenate([getattr(p, f) for p in ordered])
                                for f in ("vm_std", "va_std_deg")} if std else {}),
                            bus_ids=self.net.bus_ids.copy())


def _repeat_times(times, T: int, n: int):
    """A table's ``time`` column: ``times`` (one per snapshot, seconds or date-times) each
    repeated ``n`` times; else SolverError."""
    import pandas as pd

    stamps = times if isinstance(times, pd.Index) else np.asarray(times)
    if len(stamps) != T or getattr(stamps, "ndim", 1) != 1:
        raise SolverError(f"`times` must hold one time per snapshot ({T}); got {len(stamps)}")
    return (stamps.repeat(n) if isinstance(stamps, pd.DatetimeIndex)
            else np.repeat(np.asarray(stamps), n))


def _progress_bar(show: bool, total: int):
    """A tqdm bar over ``total`` snapshots (a disabled one, which draws nothing, unless
    ``show``); a context manager that closes it."""
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="series", unit="snapshot", disable=not show)


def _series_chunk(net, layout, settings, values, sigma, x0, partial=False,
                  std=False) -> SeriesResult:
    """One Dask task: an Estimator built once on the worker, then its snapshots."""
    return Estimator(net, layout, **settings)._series(values, sigma, x0, False, partial, std)


def _real_array(a, name: str) -> np.ndarray:
    """``a`` as a float array, or SolverError naming ``name``."""
    try:
        arr = np.asarray(a)
    except Exception:  # noqa: BLE001 - ragged input
        raise SolverError(f"`{name}` must be an array of real numbers") from None
    if arr.dtype == object and arr.size:
        # a frame of pandas' nullable or pyarrow-backed dtypes (Float64, Int64,
        # "double[pyarrow]") is an object array, with or without pd.NA (a missing reading)
        import pandas as pd

        na = np.asarray(pd.isna(arr), dtype=bool)
        real = np.array([isinstance(v, (int, float, np.integer, np.floating))
                         and not isinstance(v, (bool, np.bool_)) for v in arr.ravel()])
        if np.all(real | na.ravel()):
            arr = np.where(na, np.nan, arr).astype(float)
    if arr.dtype.kind not in "iuf":
        raise SolverError(f"`{name}` must be an array of real numbers; got dtype {arr.dtype}")
    return arr.astype(float)


def _islands_note(net, layout) -> str:
    """A note for the unobservable error of a network in several islands (each with its
    own reference bus): only one angle is fixed without a PMU phasor in each."""
    import scipy.sparse as sp

    on = net.branch_in_service & (net.branch_from >= 0) & (net.branch_to >= 0)
    N = net.n_bus
    graph = sp.csr_matrix((np.ones(int(on.sum())), (net.branch_from[on], net.branch_to[on])),
                          shape=(N, N))
    k, comp = sp.csgraph.connected_components(graph, directed=False)
    if k < 2:
        return ""
    bus = layout.bus[np.isin(layout.kind, ("v_re", "v_im")) & (layout.bus >= 0)]
    seen = {int(comp[net.bus_index[int(b)]]) for b in bus}
    return (f"; the network is {k} islands, {len(seen)} of them with a PMU voltage phasor: "
            f"an island without one has no angle of its own (put a PMU in each, or "
            f"estimate the islands as separate cases)")


def _start(net, x0) -> np.ndarray:
    """The starting state ``[v_x; v_y]`` from ``x0`` (validated,
    :func:`~pmuse_opt.build.start_state`), not all zero."""
    x = start_state(net, x0, SolverError)
    if not _can_start(x):
        raise SolverError("`x0` is degenerate: every bus voltage is 0, where the Jacobian of "
                          "every power and magnitude measurement vanishes; start from 'flat'")
    return x


def _can_start(x) -> bool:
    """Whether the state ``[v_x; v_y]`` can start a solve: finite, and some bus voltage
    above 1e-12 p.u. (at ``V = 0`` the Jacobian of every quadratic measurement vanishes)."""
    N = x.size // 2
    return bool(np.all(np.isfinite(x)) and np.max(np.hypot(x[:N], x[N:])) > 1e-12)


def _can_warm(x) -> bool:
    """Whether the estimate ``[v_x; v_y]`` can start the next snapshot (``x0="warm"``): it
    can start a solve (:func:`_can_start`) and its median ``|V|`` is not below
    :data:`COLLAPSED_VM` (near ``V = 0`` the Jacobian nearly vanishes: Gauss-Newton from
    there had a singular step at every later snapshot of a series)."""
    N = x.size // 2
    return _can_start(x) and bool(np.median(np.hypot(x[:N], x[N:])) >= COLLAPSED_VM)


def connect(scheduler: str, timeout: float, error=SolverError, raise_hint="the timeout"):
    """``distributed.Client(scheduler, timeout=timeout)``, or ``error`` naming the address
    and what to do (shared by :meth:`Estimator.series` and the sweeps)."""
    from distributed import Client

    try:
        _handshake(scheduler, timeout)
        return Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise error(
            f"`scheduler` {scheduler!r} did not answer within {timeout:g} s "
            f"({type(exc).__name__}: {exc}); start it (`dask scheduler`), check the address "
            f"(tcp://HOST:PORT) and that this machine reaches it, or raise {raise_hint}"
        ) from None


def _handshake(scheduler: str, timeout: float) -> None:
    """Open a comm to ``scheduler`` and complete Dask's handshake within ``timeout``
    seconds, in a thread of its own (any caller's event loop is left alone), then drop it.

    ``distributed.Client(address, timeout=...)`` bounds the TCP connect only: the handshake's
    reply is awaited without a limit (``distributed.comm.core.connect``), so a port that
    accepts connections but does not speak Dask -- the dashboard's (``tcp://host:8787``
    for ``:8786``) or any other service -- hung it for ever.  TimeoutError if no handshake
    came back in time; the connect's own error (OSError, ValueError) otherwise."""
    import asyncio
    import threading

    if scheduler.startswith("inproc://"):  # this process's own scheduler: nothing to probe
        return
    from distributed.comm import connect as comm_connect
    from distributed.security import Security

    args = Security().get_connection_args("client")  # TLS settings of the config, as Client
    failure = []

    async def probe():  # the TCP connect times out first (its own OSError): the margin
        comm = await asyncio.wait_for(comm_connect(scheduler, timeout=timeout, **args),
                                      timeout + 1.0)
        comm.abort()

    def run():
        try:
            asyncio.run(probe())
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=run, name="pmuse-dask-handshake", daemon=True)
    thread.start()
    thread.join(timeout + 6.0)
    if thread.is_alive() or (failure and isinstance(failure[0], asyncio.TimeoutError)):
        raise TimeoutError(f"the port accepts connections but no Dask handshake came back "
                           f"(waited {timeout + 1.0:g} s): is it the scheduler's port (8786 by "
                           f"default) and not the dashboard's (8787)?")
    if failure and isinstance(failure[0], (OSError, ValueError, TypeError)):
        raise failure[0]
    if failure:  # a reply that is not Dask's (a service speaking another protocol)
        raise OSError(f"the answer is not a Dask scheduler's ({type(failure[0]).__name__}: "
                      f"{failure[0]})")
