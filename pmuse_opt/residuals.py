r"""Residuals of a WLS estimate: the residual covariance, leverages and normalised residuals.

With ``r = z - h(x_hat)``, ``R = diag(sigma^2)``, ``H`` the Jacobian at ``x_hat`` on the free
state coordinates, the weighted Jacobian ``A = R^{-1/2} H``, the gain ``G = A^T A`` and the
hat matrix ``K = A G^{-1} A^T``:

* the residual covariance ``Omega = R - H G^{-1} H^T``, ``Omega_ii = sigma_i^2 (1 - K_ii)``,
  with ``K_ii`` from the sparse ``LDL^T`` factor of ``G`` by selected inversion
  (:mod:`pmuse_opt.linalg.selinv`), never from a dense inverse;
* the normalised residual ``r^N_i = |r_i / sigma_i| / sqrt(1 - K_ii)``; a measurement with
  ``1 - K_ii <= critical_tol`` is *critical* (its residual is zero whatever its error), its
  ``r^N_i`` is undefined and reported as NaN;
* precise rows (weights above ``PRECISE_WEIGHT_RATIO`` times the median: zero injections
  with ``sigma`` 1e-10) are constraints ``C y = c``, as in the solvers: ``G^{-1}`` is
  replaced by the constrained covariance ``E``
  (:func:`~pmuse_opt.linalg.selinv.constrained_hat_diagonal`; the gain with their weights
  is too ill-conditioned to factor), and their own leverage is 1.  Their ``r^N`` is the
  *normalised Lagrange multiplier* (Clements and Simões Costa, "Topology error
  identification using normalized Lagrange multipliers", IEEE TPWRS 13(2), 1998), the
  limit of a row's ``r^N`` as its sigma goes to 0: with ``C`` scaled to ``A``'s row norms,
  ``G_a = A^T A + C^T C``, ``X = G_a^{-1} C^T`` and ``S = C X`` (eigenvalues in ``(0, 1]``),

  .. math::  \lambda = S^{-1} X^T A^T \varepsilon, \qquad
             \Lambda = \operatorname{Cov}(\lambda) = S^{-1} - I, \qquad
             r^N_k = |\lambda_k| / \sqrt{\Lambda_{kk}}        \qquad \text{(NLM)}

  (``varepsilon`` the whitened residuals of the ordinary rows; ``S^{-1}`` the
  pseudo-inverse on the kept eigenvectors when precise rows are dependent).  A wrong zero
  injection (a bus whose load the case omits) has the largest one, where ordinary
  residuals spread its error over the meters around it.  A precise row with
  ``Lambda_kk <= critical_tol`` (no other meter sees its direction), or one of a dependent
  set (PMUs sharing a bus voltage: the other precise rows give it exactly, so the
  multipliers' split among them is arbitrary), has no ``r^N`` (NaN); precise rows are not
  listed as critical.

The bad-data identification (:mod:`pmuse_opt.baddata`) and the per-meter table of an
estimate (:attr:`pmuse_opt.EstimationResult.measurements`) read them from here.  The rotation
reference is handled as :mod:`pmuse_opt.baddata` describes: without a PMU phasor the column
dropped from ``H`` is the slack coordinate where the rotation's tangent is largest, unless
coordinates fixed without the slack as reference hold the rotation (:func:`_reference_columns`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .build import model_for, model_targets, slack_frame, voltage_to_state
from .errors import BadDataError, NotObservableError
from .measurements import MeasurementSet
from .network import Network
from .linalg.normal import precise_rows
from .linalg.selinv import constrained_hat_diagonal, hat_diagonal

__all__ = ["NormalisedResiduals", "normalised_residuals", "fit_statistic", "CRITICAL_TOL",
           "PAIR_TOL", "FIT_RANK_MAX"]

#: ``1 - K_ii`` at or below this marks a critical measurement (default of the option).
CRITICAL_TOL = 1e-8
#: ``|correlation|`` of two residuals at or above ``1 - PAIR_TOL`` marks a critical pair.
PAIR_TOL = 1e-6


@dataclass(frozen=True)
class NormalisedResiduals:
    """Residual analysis of one WLS estimate.

    Attributes
    ----------
    residual : ndarray
        Weighted residuals ``(z_i - h_i(x_hat)) / sigma_i``.
    leverage : ndarray
        ``K_ii`` (diagonal of the hat matrix).
    normalised : ndarray
        ``r^N_i``; NaN for critical measurements and for precise rows without a normalised
        multiplier (module docstring).
    critical : ndarray of int
        Positions (in the analysed set) of the critical measurements.
    n_free : int
        Number of free state coordinates (columns of ``H``).
    dropped : ndarray of int
        State coordinates not in ``H`` (fixed ones and the rotation's reference).
    seconds : float
        Time of the analysis (Jacobian, factorization, selected inversion).
    multiplier : ndarray or None
        The precise rows' Lagrange multipliers ``lambda`` (eq. NLM, for ``C`` scaled to the
        ordinary rows' norms), NaN on the ordinary rows and on the precise rows of a
        dependent set (their multipliers are not unique); None without precise rows.
    """

    residual: np.ndarray
    leverage: np.ndarray
    normalised: np.ndarray
    critical: np.ndarray
    n_free: int
    dropped: np.ndarray
    seconds: float
    multiplier: np.ndarray | None = None
    _inverse: object = field(default=None, repr=False, compare=False)
    _A: object = field(default=None, repr=False, compare=False)
    _W: object = field(default=None, repr=False, compare=False)
    _precise: object = field(default=None, repr=False, compare=False)
    _spectrum: object = field(default=None, repr=False, compare=False)

    def correlations(self, i: int) -> np.ndarray:
        r"""Correlations ``Omega_ij / sqrt(Omega_ii Omega_jj)`` of residual ``i`` with all.

        Column ``i`` of ``I - K`` from one solve with the factor of ``G``:
        ``(I - K) e_i = e_i - A G^{-1} a_i``.  A precise row enters by its multiplier
        (eq. NLM): ``lambda = T^T A^T e`` with ``T = X S^{-1}``, so
        ``Cov(varepsilon_i, lambda) = T^T A^T (I - K) e_i``, ``Cov(lambda_k, varepsilon) =
        (I - K) A T e_k`` and ``Cov(lambda) = Lambda``.  NaN where ``j`` is critical or a
        precise row without ``r^N``, and everywhere when ``i`` is.

        ``i`` is a row ``0..m-1`` (an integer; a negative one or a bool is refused with
        :class:`BadDataError`).
        """
        m = self.residual.size
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) \
                or not 0 <= i < m:
            raise BadDataError(f"`i` must be a measurement row in 0..{m - 1}; got {i!r}")
        i = int(i)
        A = self._A
        om = 1.0 - self.leverage
        ok = om > CRITICAL_TOL
        precise = self._precise if self._precise is not None else np.zeros(m, dtype=bool)
        ok &= ~precise
        if self._spectrum is not None:   # a precise row's variance: that of its multiplier
            Q, lam, var = self._spectrum
            om[precise] = var
            ok[precise] = np.isfinite(self.normalised[precise])
        if not ok[i]:   # residual i is zero whatever its error: no correlation defined
            return np.full(m, np.nan)

        def E(v):   # the (constrained) covariance of the step times v (linalg.selinv)
            Ev = self._inverse.solver.solve(v)
            return Ev if self._W is None else Ev - self._W @ (self._W.T @ v)

        if precise[i]:
            k = int(np.count_nonzero(precise[:i]))   # its place among the precise rows
            P = Q / np.sqrt(lam)
            u = np.zeros(m)
            u[~precise] = A[~precise] @ (self._W @ P[k])          # A T e_k
            col = u - A @ E(A[~precise].T @ u[~precise])            # (I - K) A T e_k
            col[precise] = (Q * (1.0 / lam - 1.0)) @ Q[k]           # Lambda e_k
        else:
            col = -(A @ E(np.asarray(A[i].toarray()).ravel()))
            col[i] += 1.0
            if self._spectrum is not None:                        # T^T A^T (I - K) e_i
                col[precise] = (Q / np.sqrt(lam)) @ (
                    self._W.T @ (A[~precise].T @ col[~precise]))
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.where(ok, col / np.sqrt(np.abs(om * om[i])), np.nan)
        return rho


def _reference_columns(net, measurements: MeasurementSet, x: np.ndarray, fixed,
                       info=None) -> np.ndarray:
    """State coordinates left out of ``H`` (see the module docstring): the fixed ones and,
    without a PMU phasor, the rotation's reference.  Where an Estimator fixed the slack's
    angle (``info["reference_angle"]``) the reference is the slack coordinate where the
    rotation's tangent is largest, and the slack's ``v_re`` fixed with it (in the solver's
    frame) holds the slack's whole voltage.  Without that reference (``reference=None``,
    or a :func:`pmuse_opt.solve` result) the fixed coordinates are the reference if they
    hold the rotation (one of them moves along its tangent ``(-x_im; x_re)``), else that
    slack coordinate is added."""
    N, s = net.n_bus, net.slack_index
    held = {int(f) for f in np.asarray(fixed, dtype=np.int64).ravel()}
    if measurements.has_phasor:
        return np.array(sorted(held), dtype=np.int64)
    slack = N + s if abs(x[s]) >= abs(x[N + s]) else s
    if (info or {}).get("reference_angle") is not None:
        held.discard(N + s)     # the reference, in the solver's frame
        held |= {s, N + s} if s in held else {slack}
        return np.array(sorted(held), dtype=np.int64)
    tangent = np.abs(np.concatenate([x[N:], x[:N]]))
    if not held or tangent[sorted(held)].max() <= _HOLDS_ROTATION * max(tangent.max(), 1e-300):
        held.add(slack)
    return np.array(sorted(held), dtype=np.int64)


#: a fixed coordinate holds the rotation where the rotation's tangent there exceeds this
#: fraction of its largest entry
_HOLDS_ROTATION = 1e-8


def _solver_frame(net, measurements: MeasurementSet, x: np.ndarray, fixed, info) -> np.ndarray:
    """``x`` in the frame the estimate was solved in when it matters: without phasors an
    Estimator with the slack as reference solves with ``v_im(slack) = 0`` and then rotates
    by the slack's angle (``info["reference_angle"]``), and coordinates the user fixed are
    held in that frame (``info["fixed"]``).  Fixing ``v_re`` of a bus there is not fixing it
    after the rotation, so the Jacobian is taken in the solver's frame (every measurement is
    rotation invariant: the residuals are the same).  Otherwise ``x`` itself."""
    if measurements.has_phasor or info.get("reference_angle") is None:
        return x
    N, s = net.n_bus, net.slack_index
    if not {int(f) for f in np.asarray(fixed, dtype=np.int64).ravel()} - {s, N + s}:
        return x   # only the reference: a null direction, any frame (_reference_columns)
    return voltage_to_state(slack_frame(x[:N] + 1j * x[N:], s))


def _same_set(a: MeasurementSet, b: MeasurementSet) -> bool:
    return a is b or (len(a) == len(b) and all(
        np.array_equal(getattr(a, f), getattr(b, f))
        for f in ("kind", "bus", "branch", "side", "value", "sigma", "partner", "rho")))


def _same_network(a: Network, b: Network) -> bool:
    return a is b or (a.n_bus == b.n_bus and np.array_equal(a.bus_ids, b.bus_ids)
                      and a.Ybus.shape == b.Ybus.shape and (a.Ybus != b.Ybus).nnz == 0)


def _check_result(net, measurements: MeasurementSet, result) -> None:
    """``result`` is an estimate with ``x`` and ``info``, of ``measurements`` on ``net`` when
    it records them (an :class:`~pmuse_opt.EstimationResult` does)."""
    if not hasattr(result, "x") or not isinstance(getattr(result, "info", None), dict):
        raise BadDataError(f"`result` must be the EstimationResult of pmuse_opt.estimate(net, "
                           f"measurements); got {type(result).__name__}")
    criterion = result.info.get("criterion", "wls")
    if criterion != "wls":
        raise BadDataError(f"`result` is a criterion={criterion!r} fit: the normalised "
                           "residuals are those of a WLS estimate (a robust fit reports its "
                           "gross errors in info['rejected'])")
    other_net = getattr(result, "net", None)
    if isinstance(other_net, Network) and not _same_network(other_net, net):
        raise BadDataError(f"`result` is an estimate on another network ({other_net.name}, "
                           f"{other_net.n_bus} buses) than `net` ({net.name}, {net.n_bus} buses)")
    other = getattr(result, "measurement_set", None)
    if isinstance(other, MeasurementSet) and not _same_set(other, measurements):
        partial = getattr(result, "info", {}).get("unobserved") is not None
        raise BadDataError("`result` is the estimate of another measurement set (its "
                           "measurement_set differs from `measurements`); the normalised "
                           "residuals need the estimate of this set"
                           + ("; a partial estimate (partial=True) holds its restoring "
                              "pseudo-measurements too: pass `result.measurement_set`"
                              if partial else ""))


def normalised_residuals(net, measurements: MeasurementSet, result, *,
                         critical_tol: float = CRITICAL_TOL, model=None) -> NormalisedResiduals:
    r"""Normalised residuals ``r^N`` of a WLS estimate (see the module docstring).

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
        The set the estimate was computed from.
    result : EstimationResult
        Its WLS estimate (``result.x``; ``result.info["fixed"]``); a ``criterion="lav"`` or
        ``"huber"`` fit is refused with :class:`BadDataError`.
    critical_tol : float
        ``1 - K_ii <= critical_tol`` marks a critical measurement.
    model : QuadraticModel, optional
        ``build_model(net, measurements)`` if already built (a model of other meters, or of
        a correlated pair with another sigma ratio, is refused with :class:`BadDataError`).
    """
    t0 = time.perf_counter()
    if not isinstance(net, Network):
        raise BadDataError(f"`net` must be a Network (pmuse_opt.load_case); got "
                           f"{type(net).__name__}")
    if not isinstance(measurements, MeasurementSet):
        raise BadDataError(f"`measurements` must be a MeasurementSet; got "
                           f"{type(measurements).__name__}")
    _check_result(net, measurements, result)
    if isinstance(critical_tol, (bool, np.bool_)) or not isinstance(
            critical_tol, (int, float, np.integer, np.floating)) \
            or not 0.0 < critical_tol < 1.0:
        raise BadDataError(f"`critical_tol` must be a number in (0, 1); got {critical_tol!r}")
    model = model_for(net, measurements, model, BadDataError)
    try:
        x = np.asarray(result.x, dtype=float)
    except (TypeError, ValueError):
        raise BadDataError("`result.x` must be a real state vector") from None
    if x.shape != (model.n,):
        raise BadDataError(f"`result.x` must have length 2N = {model.n}; got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise BadDataError("`result.x` must be finite")
    fixed = result.info.get("fixed", ())
    xj = _solver_frame(net, measurements, x, fixed, result.info)
    dropped = _reference_columns(net, measurements, xj, fixed, result.info)
    free = np.setdiff1d(np.arange(model.n), dropped)
    z = np.append(x, 1.0)
    w = 1.0 / measurements.sigma
    eps = w * (model_targets(measurements) - model.evaluate(z))  # whitened pairs
    J = model.jacobian(z if xj is x else np.append(xj, 1.0), free)
    J.data *= np.repeat(w, np.diff(J.indptr))
    precise = precise_rows(w)   # the solvers' rule: these rows are constraints
    if not precise.any() or precise.all():
        precise[:] = False
    W = spectrum = multiplier = None
    try:
        if precise.any():
            K = np.ones(w.size)
            K[~precise], inverse, W, (Q, lam) = constrained_hat_diagonal(J[~precise],
                                                                       J[precise])
        else:
            K, inverse = hat_diagonal(J)
    except np.linalg.LinAlgError as exc:
        raise NotObservableError(f"the gain matrix at the estimate is singular ({exc}): the "
                                 "measurements do not determine the state") from None
    om = 1.0 - K
    ok = (om > critical_tol) & ~precise
    critical = np.flatnonzero(~ok & ~precise)
    rn = np.full(om.size, np.nan)
    rn[ok] = np.abs(eps[ok]) / np.sqrt(om[ok])
    if W is not None:   # the precise rows' normalised Lagrange multipliers (eq. NLM)
        lam_k = (Q / np.sqrt(lam)) @ (W.T @ (J[~precise].T @ eps[~precise]))
        var = np.einsum("ij,j,ij->i", Q, 1.0 / lam - 1.0, Q)   # diag(S^-1 - I)
        # a row in a dependent set (its part outside the kept eigenvectors; PMUs sharing a
        # bus voltage) is predicted exactly by the other precise rows: no multiplier of its own
        # (the KKT system's multipliers differ there by any null vector of C^T; lam_k is the
        # pseudo-inverse's split)
        independent = np.einsum("ij,ij->i", Q, Q) > 1.0 - 1e-8
        multiplier = np.full(w.size, np.nan)
        multiplier[np.flatnonzero(precise)[independent]] = lam_k[independent]
        seen = (var > critical_tol) & independent
        rn[np.flatnonzero(precise)[seen]] = np.abs(lam_k[seen]) / np.sqrt(var[seen])
        spectrum = (Q, lam, var)
    return NormalisedResiduals(residual=eps, leverage=K, normalised=rn, critical=critical,
                               n_free=int(free.size), dropped=dropped,
                               seconds=time.perf_counter() - t0, multiplier=multiplier,
                               _inverse=inverse, _A=J, _W=W, _precise=precise,
                               _spectrum=spectrum)


#: :func:`fit_statistic` computes the rank of precise rows that share coordinates in
#: blocks of at most this many rows (a dense eigenvalue problem of a block's size); a larger
#: block leaves the degrees of freedom an upper bound
FIT_RANK_MAX = 3000


def fit_statistic(model, weights, x, precise, n_free: int, dependent: int | None = None,
                  fixed=()):
    r"""The chi-square statistic of a WLS estimate and its degrees of freedom.

    .. math:: J = \sum_{i \notin P} \big(w_i (b_i - h_i(x))\big)^2, \qquad
              \mathrm{dof} = m - n_{\mathrm{free}} - (|P| - \operatorname{rank} J_P)

    over the rows outside the precise set ``P`` (constraints: their residual is rounding
    over a tiny sigma), ``J_P`` the row-normalised Jacobian of the precise rows at ``x`` on
    the free coordinates (without ``fixed``: a PMU on a bus whose voltage is fixed
    constrains nothing), its rank by the eigenvalues of ``J_P J_P^T`` above ``1e-12`` of
    the largest (PMUs sharing a bus voltage constrain only their rank), as
    :func:`pmuse_opt.identify_bad_data` counts them.  The rank is the sum of those of the
    blocks of precise rows that share no coordinate (zero injections and PMUs far apart
    are blocks of their own).  Returns ``(J, dof, exact, dependent)``; ``exact`` is False
    where a block has more than :data:`FIT_RANK_MAX` rows and ``dof`` is the upper bound
    ``m - n_free``.  ``x`` is the state ``[v_x; v_y]``,
    ``precise`` the precise rows' indices (``SolveResult.info["precise"]``), ``fixed`` the
    fixed coordinates (``SolveResult.info["fixed"]``, ``x`` then in the solver's frame);
    ``dependent`` (``|P| - rank J_P``, as returned) skips the rank where the caller has it
    (a series: the same rows at every snapshot; ``exact`` is then True, the caller's)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    z = np.append(np.asarray(x, dtype=float), 1.0)
    eps = (model.b - model.evaluate(z)) * np.asarray(weights, dtype=float)
    precise = np.asarray(precise, dtype=np.int64)
    eps[precise] = 0.0
    exact = True
    if dependent is None:
        dependent = 0
        if precise.size:
            fixed = np.asarray(fixed, dtype=np.int64)
            free = np.setdiff1d(np.arange(model.n), fixed) if fixed.size else None
            Je = model.jacobian(z, free)[precise]
            norms = np.sqrt(np.asarray(Je.multiply(Je).sum(axis=1)).ravel())
            Je = sp.diags(1.0 / np.where(norms > 0, norms, 1.0)) @ Je
            G = (Je @ Je.T).tocsr()
            # rows sharing no coordinate have G_ij = 0: G is block diagonal up to a
            # permutation, its eigenvalues those of its blocks
            _, block = connected_components(G != 0, directed=False)
            sizes = np.bincount(block)
            exact = int(sizes.max()) <= FIT_RANK_MAX
            if exact:
                rows = np.split(np.argsort(block, kind="stable"), np.cumsum(sizes)[:-1])
                lam = np.concatenate([np.linalg.eigvalsh(G[r][:, r].toarray()) for r in rows])
                dependent = precise.size - int(np.count_nonzero(
                    lam > 1e-12 * max(float(lam.max()), 0.0)))
    return float(eps @ eps), int(model.m - int(n_free) - dependent), exact, int(dependent)
