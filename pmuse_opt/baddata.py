r"""Gross errors: chi-square detection and largest-normalised-residual identification.

Notation: ``r = z - h(x_hat)`` are the residuals of the WLS estimate, ``R = diag(sigma^2)``,
``H`` the (unweighted) Jacobian at ``x_hat`` on the free state coordinates and
``G = H^T R^{-1} H`` the gain matrix.  With the weighted Jacobian ``A = R^{-1/2} H``
(``G = A^T A``) and the hat matrix ``K = A G^{-1} A^T``:

* **chi-square test** (detection): ``J = sum_i (r_i / sigma_i)^2`` over the rows that are not
  precise (precise rows are constraints, :mod:`pmuse_opt.residuals`) is chi-square with
  ``m - n`` degrees of freedom for Gaussian errors (``n`` free state coordinates; less the
  dependent precise rows, which constrain only their rank);
  alarm when the p-value ``P(chi2_{m-n} >= J) < alpha``;
* **residual covariance** ``Omega = R - H G^{-1} H^T``, so that
  ``Omega_ii = sigma_i^2 (1 - K_ii)``; ``K_ii`` comes from the sparse ``LDL^T`` factor of
  ``G`` by selected inversion (:mod:`pmuse_opt.linalg.selinv`), never from a dense inverse;
* **normalised residual** ``r^N_i = |r_i| / sqrt(Omega_ii) = |r_i / sigma_i| / sqrt(1 - K_ii)``.
  A measurement with ``1 - K_ii <= critical_tol`` is *critical* (its residual is zero
  whatever its error: ``r^N_i`` is undefined, reported as NaN, never divided by zero or
  clamped); two measurements whose residuals are perfectly correlated
  (``|Omega_ij| = sqrt(Omega_ii Omega_jj)``) form a *critical pair*: their normalised
  residuals are always equal, and an error in one cannot be told from an error in the
  other.  A precise row's ``r^N`` is its normalised Lagrange multiplier
  (:mod:`pmuse_opt.residuals`, eq. NLM), so a wrong zero injection competes with the
  residuals and is removed alone.

Identification (Abur and Expósito, *Power System State Estimation*, 2004, ch. 5): while
the largest normalised residual exceeds the round's limit
``max(threshold, Phi^{-1}(1 - alpha / (2 m')))`` (``m'`` defined residuals), remove that
measurement and re-estimate (warm-started from the last estimate).  The second term is the
Bonferroni bound on the largest of ``m'`` standard normal residuals at level ``alpha``:
with ``m`` Gaussian residuals the largest ``r^N`` exceeds 3 with probability
``1 - 0.9973^m`` (0.95 for ``m = 1 100``), so a fixed limit of 3 removes good measurements
from every large set; with the bound, a clean set loses one with probability at most
``alpha``.  The chi-square test is computed and reported every round, but it does not gate
the removal: for ``m - n`` in the thousands it misses single errors that LNR finds (a
20-sigma error on a measurement with leverage 0.78 raises ``J`` by about 90 with
``sqrt(2 (m - n)) = 43``), and as a gate at level ``alpha`` it lets good measurements go
whenever it alarms on clean data.  A chi-square alarm with no residual over the limit is
reported (``identified=False``).  Both failure modes were measured with
``benchmarks/bad_data.py`` (section ``single``) before this rule was chosen.

Reference: with no PMU phasor, every measurement is invariant under the rotation
``V -> e^{j theta} V``, whose tangent at ``x`` is ``t = (-v_y; v_x)``; ``H t = 0``.  The
hat matrix is the projection onto the range of ``H``, which any complement of ``t``
spans, so the column dropped from ``H`` is the slack coordinate where ``t`` is largest
(``v_im`` when ``|Re V_slack| >= |Im V_slack|``, else ``v_re``).  This holds in any frame:
for the estimate rotated to the case's slack angle as for the one with ``v_im = 0`` at
the slack.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd
from scipy import stats

from .build import slack_frame, voltage_to_state
from .errors import BadDataError, NotObservableError, PmuseError
from .estimate import EstimationResult, estimate
from .estimator import Estimator
from .measurements import MeasurementSet, float_or_inf
from .network import Network
from .residuals import CRITICAL_TOL, PAIR_TOL, NormalisedResiduals, normalised_residuals

__all__ = ["BadDataRound", "BadDataReport", "NormalisedResiduals", "identify_bad_data",
           "identify_bad_data_series", "normalised_residuals", "chi_square_test"]

@dataclass(frozen=True)
class BadDataRound:
    """One round of the identification (one WLS estimate).

    Attributes
    ----------
    chi2 : float
        ``J = ||eps||^2`` of the estimate.
    dof : int
        ``m - n`` (less the dependent precise rows: they constrain only their rank).
    p_value : float
        ``P(chi2_dof >= J)`` (NaN if ``dof <= 0``).
    alarm : bool
        ``p_value < alpha``.
    rows : ndarray of int
        Rows of the input set analysed in this round.
    normalised : ndarray
        ``r^N`` of those rows (NaN for critical ones).
    largest : int
        Input row with the largest normalised residual (-1 if none is defined).
    largest_value : float
    limit : float
        The identification limit of this round, ``max(threshold, Phi^{-1}(1 - alpha / (2 m')))``
        with ``m'`` the number of defined normalised residuals (see :func:`identify_bad_data`).
    removed : int
        Input row removed after this round (-1: none).
    seconds : float
        Time of the residual analysis of this round.
    """

    chi2: float
    dof: int
    p_value: float
    alarm: bool
    rows: np.ndarray = field(repr=False)
    normalised: np.ndarray = field(repr=False)
    largest: int
    largest_value: float
    limit: float
    removed: int
    seconds: float


@dataclass(frozen=True)
class BadDataReport:
    """Result of :func:`identify_bad_data`.

    Attributes
    ----------
    bad : tuple of int
        Rows of the input set removed, in removal order.
    rounds : tuple of BadDataRound
        One per estimate (the last one is the final estimate's).
    critical : tuple of tuple of int
        ``(i,)`` for every critical measurement and ``(i, j)`` for every critical pair
        met by the identification (input rows), in the final set.
    estimate : EstimationResult
        The final estimate (on :attr:`clean`).
    clean : MeasurementSet
        The input set without :attr:`bad`.
    kept : ndarray of int
        Input rows of :attr:`clean`.
    identified : bool
        False if the end state is still suspect: the chi-square test alarms with no
        residual over the limit, a critical pair holds the largest residual, the estimate
        failed or ``max_removed`` stopped it.
    message : str
        Why the identification stopped.
    seconds : float
        Total wall time.
    """

    bad: tuple
    rounds: tuple
    critical: tuple
    estimate: EstimationResult = field(repr=False)
    clean: MeasurementSet = field(repr=False)
    kept: np.ndarray = field(repr=False)
    identified: bool
    message: str
    seconds: float

    @property
    def critical_measurements(self) -> tuple:
        return tuple(c[0] for c in self.critical if len(c) == 1)

    @property
    def critical_pairs(self) -> tuple:
        return tuple(c for c in self.critical if len(c) == 2)

    def describe(self, measurements: MeasurementSet, net=None) -> list[str]:
        """One line per removed measurement: label and normalised residual when removed
        (with ``net``, a branch meter's ends by bus id: :meth:`MeasurementSet.describe`).
        ``measurements`` is the input set (the same meters in the same order; its values
        may differ); another set, such as :attr:`clean`, is refused with
        :class:`BadDataError` (the removed rows are rows of the input set)."""
        if not isinstance(measurements, MeasurementSet):
            raise BadDataError(f"`measurements` must be the MeasurementSet the report was made "
                               f"from; got {type(measurements).__name__}")
        # the removed rows are rows of the input set: another set (e.g. `clean`, shorter,
        # or the meters in another order) would label them with other meters
        m0 = int(self.rounds[0].rows.size) if self.rounds else len(measurements)
        if len(measurements) != m0:
            raise BadDataError(f"`measurements` must be the MeasurementSet the report was made "
                               f"from ({m0} rows; the removed rows are its rows); got one of "
                               f"{len(measurements)} rows" + (" (the report's `clean` set?)"
                                                             if len(measurements) == len(self.kept)
                                                             else ""))
        for f in ("kind", "bus", "branch", "side"):
            diff = np.flatnonzero(getattr(measurements, f)[self.kept] != getattr(self.clean, f))
            if diff.size:
                i = int(self.kept[diff[0]])
                raise BadDataError(f"`measurements` must be the MeasurementSet the report was "
                                   f"made from: its row {i} is {measurements.describe(i)}, the "
                                   f"report's {self.clean.describe(int(diff[0]))}")
        out = []
        for rd in self.rounds:
            if rd.removed >= 0:
                out.append(f"{measurements.describe(rd.removed, net)}: normalised residual "
                           f"{rd.largest_value:.2f}")
        return out


def chi_square_test(J: float, dof: int, alpha: float) -> tuple[float, bool]:
    r"""``(p_value, alarm)`` of the chi-square test of ``J`` with ``dof`` degrees of freedom.

    ``p = P(chi^2_dof > J)`` (:func:`scipy.stats.chi2.sf`), ``alarm = p < alpha``; with
    ``dof = 0`` (no redundancy) the test is not defined: ``(nan, False)``.

    Raises
    ------
    BadDataError
        ``J`` not a finite number >= 0 (a 0-d array is taken), ``dof`` not an integer in
        ``0..2**53`` (an integral float is taken; a bool is refused),
        ``alpha`` not in (0, 1); named.
    """
    if isinstance(J, np.ndarray) and J.ndim == 0 and J.dtype.kind in "iuf":
        J = J.item()  # a 0-d array (e.g. r @ r of 0-d operands) is its number
    if isinstance(dof, (float, np.floating)) and math.isfinite(dof) and float(dof).is_integer():
        dof = int(dof)  # an integral float (m - n computed in floats) is that integer
    if isinstance(J, (bool, np.bool_)) or not isinstance(J, (int, float, np.integer,
                                                             np.floating)) \
            or not (J >= 0 and math.isfinite(float_or_inf(J))):
        raise BadDataError(f"`J` (the weighted sum of squared residuals) must be a finite "
                           f"number >= 0; got {J!r:.60}")
    if isinstance(dof, (bool, np.bool_)) or not isinstance(dof, (int, np.integer)) \
            or not 0 <= dof <= 2 ** 53:
        raise BadDataError(f"`dof` (degrees of freedom) must be an integer in 0..2**53; got "
                           f"{dof!r:.60}")
    if isinstance(alpha, (bool, np.bool_)) or not isinstance(alpha, (int, float, np.integer,
                                                                     np.floating)) \
            or not (0 < alpha < 1):
        raise BadDataError(f"`alpha` must be a number in (0, 1); got {alpha!r}")
    return _chi_square(float(J), int(dof), float(alpha))


def _chi_square(J: float, dof: int, alpha: float) -> tuple[float, bool]:
    """:func:`chi_square_test` of checked arguments (``dof <= 0``: not defined)."""
    if dof <= 0:
        return float("nan"), False
    p = float(stats.chi2.sf(J, dof))
    return p, bool(p < alpha)


def _pairs_whole(ms: MeasurementSet, kept: np.ndarray) -> bool:
    """Whether ``kept`` holds both rows or neither of every correlated pair of ``ms``."""
    i = np.flatnonzero(ms.partner >= 0)
    keep = np.zeros(len(ms), dtype=bool)
    keep[kept] = True
    return bool(np.array_equal(keep[i], keep[ms.partner[i]]))


def _unchecked(nr, n_def: int) -> str:
    """What "no gross error" could not check: critical rows and precise rows without a
    normalised multiplier (no ``r^N``)."""
    n_crit = int(nr.critical.size)
    n_prec = 0 if nr._precise is None else int(np.count_nonzero(
        nr._precise & ~np.isfinite(nr.normalised)))
    if not n_crit and not n_prec:
        return ""
    parts = ([f"{n_crit} critical"] if n_crit else []) + ([f"{n_prec} precise"] if n_prec else [])
    return (f" (over the {n_def} measurements with a normalised residual; "
            + " and ".join(parts) + " cannot be checked: their residual does not show "
            "their error)")


def _check_options(net, measurements, alpha, threshold, max_removed, critical_tol):
    if not isinstance(measurements, MeasurementSet):
        raise BadDataError(f"`measurements` must be a MeasurementSet; got "
                           f"{type(measurements).__name__}")
    if not isinstance(net, Network):
        raise BadDataError(f"`net` must be a Network (pmuse_opt.load_case); got "
                           f"{type(net).__name__}")
    for name, v, lo, hi in (("alpha", alpha, 0.0, 1.0), ("critical_tol", critical_tol, 0.0, 1.0)):
        # (lo < v < hi) compares a Python int exactly: no float() that 10**400 overflows
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer,
                                                                 np.floating)) \
                or not (lo < v < hi):
            raise BadDataError(f"`{name}` must be a number in ({lo:g}, {hi:g}); got {v!r}")
    if not math.isfinite(stats.norm.isf(alpha / (2 * max(len(measurements), 1)))):
        # the round's limit Phi^-1(1 - alpha / (2 m')) would be infinite: nothing removed
        raise BadDataError(f"`alpha` = {alpha!r} is too small: the limit "
                           f"Phi^-1(1 - alpha / (2 m)) with m = {len(measurements)} is not "
                           "finite in double precision")
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(
            threshold, (int, float, np.integer, np.floating)) \
            or not (0 < threshold and math.isfinite(float_or_inf(threshold))):
        raise BadDataError(f"`threshold` must be a positive finite number; got {threshold!r}")
    if max_removed is not None and (isinstance(max_removed, (bool, np.bool_))
                                    or not isinstance(max_removed, (int, np.integer))
                                    or max_removed < 0):
        raise BadDataError(f"`max_removed` must be None or a non-negative integer; got "
                           f"{max_removed!r}")


def _warm_start(net, measurements: MeasurementSet, x: np.ndarray) -> np.ndarray:
    """The last estimate as a start; without phasors, rotated so that V_slack is real > 0
    (every measurement is rotation invariant, and estimate fixes v_im = 0 there)."""
    if measurements.has_phasor:
        return x
    N = net.n_bus
    return voltage_to_state(slack_frame(x[:N] + 1j * x[N:], net.slack_index))


def identify_bad_data(net, measurements: MeasurementSet, *, alpha: float = 0.01,
                      threshold: float = 3.0, max_removed: int | None = None,
                      method: str = "curvilinear", critical_tol: float = CRITICAL_TOL,
                      **options) -> BadDataReport:
    r"""Detect (chi-square) and identify (largest normalised residual) gross errors.

    Each round estimates the state by WLS, computes ``J``, its p-value on ``m - n``
    degrees of freedom and the normalised residuals ``r^N_i = |r_i| / sqrt(Omega_ii)``
    with ``Omega_ii = sigma_i^2 - (H G^{-1} H^T)_ii`` (module docstring).  If the largest
    ``r^N`` exceeds ``max(threshold, Phi^{-1}(1 - alpha / (2 m')))`` (``m'`` the defined
    normalised residuals: the Bonferroni bound keeps the probability of removing a good
    measurement from a clean set below ``alpha``), that measurement is removed and the
    state re-estimated from the last estimate.  It stops when no ``r^N`` exceeds the limit,
    when the largest one belongs to a critical pair (the two cannot be told apart: both
    are reported and neither is removed), or after ``max_removed`` removals.

    The first estimate is an :class:`~pmuse_opt.Estimator`'s of the input set, whose model
    the residual analysis of every round uses (restricted to the kept rows:
    :meth:`QuadraticModel.subset`; a round in which a correlated pair has lost one of its
    rows builds its own model, where the other row is an ordinary one); every later
    estimate starts at the last one, without the observability check (removing a
    non-critical measurement keeps the state observable) and, for
    ``method="curvilinear"``, undamped (``lam0=0`` unless given: the start is near the
    minimiser, as for ``Estimator.estimate(x0="warm")``).

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
    alpha : float
        Significance level of the chi-square test and of the largest-normalised-residual
        test (false-alarm probability on clean data).
    threshold : float
        Smallest identification limit on ``r^N`` (units of its standard deviation, 1).
    max_removed : int, optional
        At most this many removals (default: no limit but ``m - n``).
    method : str
        Estimation method (:func:`pmuse_opt.estimate`).
    critical_tol : float
        ``1 - K_ii <= critical_tol`` marks a critical measurement.
    **options
        Passed to :func:`pmuse_opt.estimate` (``x0``: ``"flat"`` or an array, the start of
        the first estimate; ``reference``, ``tol``, ...).

    Returns
    -------
    BadDataReport

    Raises
    ------
    BadDataError
        For an invalid argument.
    NotObservableError
        If the measurements do not determine the state.
    """
    t_start = time.perf_counter()
    _check_options(net, measurements, alpha, threshold, max_removed, critical_tol)
    options = dict(options)
    criterion = options.get("criterion", "wls")
    if criterion != "wls":  # the hat matrix and the chi-square test are those of WLS
        raise BadDataError(f"`criterion` must be 'wls' (the normalised residuals and the "
                           f"chi-square test are those of the WLS estimate; a robust fit "
                           f"reports its own gross errors in info['rejected']); got "
                           f"{criterion!r}")
    x0 = options.pop("x0", "flat")
    if isinstance(x0, str) and x0 != "flat":
        raise BadDataError(f"`x0` must be 'flat' or an array (the start of the first "
                           f"estimate); got {x0!r}")
    m0 = len(measurements)
    kept = np.arange(m0)
    bad: list[int] = []
    rounds: list[BadDataRound] = []
    pairs: list[tuple[int, int]] = []
    current = measurements
    try:
        # the Estimator of the input set: its model is the full set's, built once
        full = Estimator(net, measurements, method=method, **options)
        res = full.estimate(x0=x0)
    except PmuseError as exc:
        if isinstance(exc, (NotObservableError, BadDataError)):
            raise
        raise BadDataError(f"the estimate of the input set failed: {exc}") from None
    model_full = full.model
    # later rounds start at the last estimate: undamped, as Estimator.estimate(x0="warm")
    later = {"check_observability": False, **options}
    if method == "curvilinear" and "lam0" not in options:
        later["lam0"] = 0.0
    message = ""
    identified = True
    while True:
        # a pair one of whose rows is gone is an ordinary row in `current`, whitened in
        # model_full: its model is built anew
        model = model_full if kept.size == m0 else (
            model_full.subset(kept) if _pairs_whole(measurements, kept) else None)
        nr = normalised_residuals(net, current, res, critical_tol=critical_tol, model=model)
        # precise rows are constraints: their eps is rounding over a tiny sigma, not a residual
        J = float(np.sum(nr.residual[~nr._precise] ** 2))
        # dependent precise rows (PMUs sharing a bus voltage) constrain only their rank
        dependent = int(np.count_nonzero(nr._precise)) - (0 if nr._W is None
                                                           else int(nr._W.shape[1]))
        dof = int(kept.size - nr.n_free - dependent)
        p, alarm = _chi_square(J, dof, alpha)
        rn = nr.normalised
        defined = np.isfinite(rn)
        if defined.any():
            k = int(np.nanargmax(rn))
            largest, largest_value = int(kept[k]), float(rn[k])
        else:
            k, largest, largest_value = -1, -1, float("nan")
        n_def = int(defined.sum())
        limit = max(float(threshold), float(stats.norm.isf(alpha / (2 * n_def)))) if n_def \
            else float("nan")
        removed = -1
        if not res.success:
            message = f"the estimate did not converge ({res.message}); identification stopped"
            identified = False
        elif k < 0:
            message = "every measurement is critical: no normalised residual is defined"
            identified = not alarm
        elif largest_value <= limit:
            if alarm:
                message = (f"chi-square alarm (p = {p:.2e}) but the largest normalised residual "
                           f"({largest_value:.2f}) does not exceed {limit:.2f}: no single "
                           "measurement identified")
                identified = False
            else:
                message = (f"no gross error: chi-square p = {p:.3f}, largest normalised residual "
                           f"{largest_value:.2f} <= {limit:.2f}" + _unchecked(nr, n_def))
        elif max_removed is not None and len(bad) >= max_removed:
            message = (f"max_removed = {max_removed} reached; "
                       f"{measurements.describe(largest, net)} still has normalised residual "
                       f"{largest_value:.2f} > {limit:.2f}")
            identified = False
        else:
            rho = nr.correlations(k)
            rho[k] = 0.0
            partners = np.flatnonzero(np.abs(np.nan_to_num(rho)) >= 1.0 - PAIR_TOL)
            if partners.size:
                for j in partners:
                    pairs.append(tuple(sorted((largest, int(kept[j])))))
                message = (f"the largest normalised residual "
                           f"({measurements.describe(largest, net)}, "
                           f"{largest_value:.2f}) belongs to a critical pair with "
                           + ", ".join(measurements.describe(int(kept[j]), net) for j in partners)
                           + ": the error cannot be identified")
                identified = False
            else:
                removed = largest
        rounds.append(BadDataRound(chi2=J, dof=dof, p_value=p, alarm=alarm, rows=kept.copy(),
                                   normalised=rn, largest=largest, largest_value=largest_value,
                                   limit=limit, removed=removed, seconds=nr.seconds))
        if removed < 0:
            break
        bad.append(removed)
        kept = kept[kept != removed]
        current = measurements.subset(kept)
        # removing a non-critical measurement keeps the state observable
        res = estimate(net, current, method=method,
                       x0=_warm_start(net, current, np.asarray(res.x)), **later)
    critical = tuple((int(kept[c]),) for c in nr.critical) + tuple(dict.fromkeys(pairs))
    return BadDataReport(bad=tuple(bad), rounds=tuple(rounds), critical=critical, estimate=res,
                         clean=current, kept=kept, identified=identified, message=message,
                         seconds=time.perf_counter() - t_start)


#: :func:`identify_bad_data_series`' default limit of removals per snapshot
SERIES_MAX_REMOVED = 10


def identify_bad_data_series(estimator: Estimator, values, sigma=None, *, alpha: float = 0.01,
                             threshold: float = 3.0,
                             max_removed: int | None = SERIES_MAX_REMOVED,
                             critical_tol: float = CRITICAL_TOL, screen: str = "all",
                             **series_options):
    r"""A time series estimated and cleaned of gross errors, snapshot by snapshot.

    ``estimator.series(values, sigma, **series_options)`` first (its plan serves every
    snapshot); then every snapshot whose fit test alarms (``p_value < alpha``: ``J``
    beyond the chi-square quantile of its ``dof``, the first round's test of
    :func:`identify_bad_data`; with ``screen="all"`` every snapshot) goes through
    :func:`identify_bad_data` of its own readings
    (:meth:`Estimator.snapshot`: the missing ones left out), started at its series
    estimate, with the Estimator's method and settings: the largest normalised residual
    over ``max(threshold, Phi^{-1}(1 - alpha / (2 m')))`` is removed and the snapshot
    re-estimated until none is.  Each round's limit keeps the probability of removing a
    good reading from a clean snapshot below ``alpha`` (the Bonferroni bound), with
    ``screen="all"``.  The bound is not conditional on the chi-square alarm: the largest
    normalised residual grows with ``J``, so with ``screen="chi2"`` an alarmed clean
    snapshot loses a good reading more often than ``alpha`` (both measured on clean case30
    snapshots by ``benchmarks/bad_data.py --sections series``).
    A snapshot estimated with ``partial=True`` is screened with its restoring pseudo-measurements
    (:func:`~pmuse_opt.observability.restore_observability`, critical: never removed) and
    keeps ``V`` NaN where it had it.

    Parameters
    ----------
    estimator : Estimator
        Of the series' layout, ``criterion="wls"``.
    values, sigma, **series_options
        As :meth:`Estimator.series` (``x0``, ``progress``, ``scheduler``, ``partial``...).
    screen : "all" or "chi2"
        Which snapshots go through the rounds: every one (default: the sensitivity of
        :func:`identify_bad_data` itself, which tests the largest normalised residual
        whatever ``J`` says), or only those whose chi-square test alarms (cheaper, and
        blind to one gross error in a large system, where it moves ``J`` little beside its
        spread ``sqrt(2 dof)``: on case2869pegase, ``dof`` 21 198, two 25-sigma errors gave
        p = 0.48 and 5.4e-3, a 40-sigma one 3.3e-7).  20 snapshots of case2869pegase with
        those three errors: the series 0.18 s, ``"chi2"`` 3.1 times that and the first
        error missed, ``"all"`` 8.5 times and all three removed, no good row
        (``benchmarks/bad_data.py --sections series-scale``, one run).  A snapshot from
        which nothing is removed keeps its series estimate, bit for bit.
    alpha, threshold, max_removed, critical_tol
        As :func:`identify_bad_data`, for every screened snapshot; ``max_removed`` default
        :data:`SERIES_MAX_REMOVED` (10; None: no limit but ``m - n``): many gross errors
        in one snapshot are a systematic mistake (a unit error in a whole kind of
        readings) that removing readings one by one does not mend, so the snapshot stops
        there with its low ``p_value`` (``tests/test_bad_data_series.py``: 14 gross
        errors, 10 removed, p still below alpha).

    Returns
    -------
    SeriesResult
        The series with each screened snapshot's final estimate (``V``, ``success``,
        ``status``, ``nit``, ``cost``, ``chi2``, ``dof`` of its last round; ``seconds`` with
        the rounds' time) and :attr:`~pmuse_opt.estimator.SeriesResult.removed`: the layout
        rows removed per snapshot (empty where none).  A snapshot whose rounds end without
        identifying its error (a critical pair, ``max_removed``) keeps a low ``p_value``;
        one whose identification fails (the gain singular at a round's estimate, as at an
        absurd fit) keeps its series estimate, nothing removed, and its low ``p_value``.

    Raises
    ------
    BadDataError
        For an invalid argument (``estimator`` not a WLS Estimator), before any work.
    SolverError, NotObservableError
        As :meth:`Estimator.series`.
    """
    if not isinstance(estimator, Estimator):
        raise BadDataError(f"`estimator` must be a pmuse_opt.Estimator of the series' layout; "
                           f"got {type(estimator).__name__}")
    if estimator.criterion != "wls":
        raise BadDataError(f"`estimator` must have criterion 'wls' (the normalised residuals "
                           f"and the chi-square test are those of WLS); got "
                           f"{estimator.criterion!r}")
    net, layout = estimator.net, estimator.layout
    _check_options(net, layout, alpha, threshold, max_removed, critical_tol)
    if not (isinstance(screen, str) and screen in ("chi2", "all")):
        raise BadDataError(f"`screen` must be 'chi2' or 'all'; got {screen!r:.60}")
    out = estimator.series(values, sigma, **series_options)
    partial = bool(series_options.get("partial", False))
    options = estimator.settings
    options.pop("criterion")
    options.pop("check_observability")
    method = options.pop("method")
    lost = np.isnan(out.V)
    screened = out.success & ((out.p_value < alpha) if screen == "chi2" else True)
    V, success, status = out.V.copy(), out.success.copy(), out.status.copy()
    nit, cost, seconds = out.nit.copy(), out.cost.copy(), out.seconds.copy()
    chi2, dof = out.chi2.copy(), out.dof.copy()
    std = None if out.vm_std is None else (out.vm_std.copy(), out.va_std_deg.copy())
    removed = [np.zeros(0, dtype=np.int64) for _ in range(len(out))]
    per_row = sigma is not None and np.ndim(sigma) == 2
    for t in np.flatnonzero(screened):
        row = values.iloc[t] if hasattr(values, "iloc") else np.asarray(values)[t]
        sig_t = None if sigma is None else (
            (sigma.iloc[t] if hasattr(sigma, "iloc") else np.asarray(sigma)[t]) if per_row
            else sigma)
        ms = estimator.snapshot(row, sig_t)
        rows = np.flatnonzero(~pd.isna(np.asarray(layout.aligned(row), dtype=object)))
        if partial and lost[t].any():   # the series' pseudo rows after the readings
            extra = estimator.restoring_rows(row)
            ms = ms if extra is None else MeasurementSet.concat([ms, extra])
        start = "flat" if lost[t].any() else V[t]
        try:
            rep = identify_bad_data(net, ms, alpha=alpha, threshold=threshold,
                                    max_removed=max_removed, method=method,
                                    critical_tol=critical_tol, x0=start, **options)
        except PmuseError:   # e.g. a singular gain at an absurd estimate: the series' stays
            continue
        if not rep.bad:      # nothing removed: the series' estimate stays, bit for bit
            continue
        res, last = rep.estimate, rep.rounds[-1]
        V[t] = np.where(lost[t], np.nan + 1j * np.nan, res.V)
        success[t], status[t], nit[t], cost[t] = res.success, res.status, res.nit, res.cost
        chi2[t], dof[t] = last.chi2, last.dof
        seconds[t] += rep.seconds
        removed[t] = rows[[b for b in rep.bad if b < rows.size]]
        if std is not None:   # the cleaned estimate's own (series(std=True))
            buses = res.buses
            std[0][t] = np.where(lost[t], np.nan, buses["vm_std"].to_numpy())
            std[1][t] = np.where(lost[t], np.nan, buses["va_std_deg"].to_numpy())
    return replace(out, V=V, success=success, status=status, nit=nit, cost=cost,
                   seconds=seconds, chi2=chi2, dof=dof, removed=tuple(removed),
                   **({} if std is None else {"vm_std": std[0], "va_std_deg": std[1]}))
