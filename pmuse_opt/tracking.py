r"""Tracking (forecasting-aided) state estimation: an iterated extended Kalman filter whose
prior enters the WLS problem as per-bus pseudo-measurements of the voltages.

State and transition
--------------------
The state is the Cartesian ``x = [v_re; v_im]`` (2N reals).  Between two steps ``dt``
seconds apart the prediction is

* ``"random-walk"``: ``x_pred = x``,
* ``"holt"``: ``x_pred = x + b dt`` with the trend ``b`` smoothed from the filtered states,
  ``b <- beta (x_k - x_{k-1}) / dt + (1 - beta) b`` (Holt's linear method, as in
  forecasting-aided state estimation),

and the covariance grows by the process noise, ``P_pred = P + q dt I`` (``q`` per coordinate
per second).

Prior as pseudo-measurements (O(N), sparse)
-------------------------------------------
The filter keeps only the 2x2 block ``P_b`` of every bus ``b`` (the covariance of
``(v_re, v_im)`` at that bus).  The prior enters the update as two linear
pseudo-measurements per bus with that covariance — the correlated pair of
:class:`~pmuse_opt.measurements.MeasurementSet` (``partner``, ``rho``), whose whitened rows
contribute ``P_b^{-1}`` to the gain — so that the update of step ``k`` is

.. math::

    x_k = \arg\min_x \sum_i \frac{(z_i - h_i(x) - c_i)^2}{s_i^2}
          + \sum_b (x_b - \hat x_b)^T P_b^{-1} (x_b - \hat x_b),

solved by Gauss–Newton from ``x_pred`` (the iterated extended Kalman update); the
posterior information is the gain ``G = J^T S^{-1} J + blkdiag(P_b^{-1})`` at the solution
and the new blocks ``P_b`` are the 2x2 bus blocks of ``G^{-1}`` (dense inverse up to
:data:`DENSE_MAX_N` unknowns, selected inversion of the sparse factor beyond: nothing of
size ``n x n`` is formed).  The block prior drops the correlations *between* buses that a
full-covariance EKF keeps (docs/tracking.md measures what that costs on IEEE 30).

Aged measurements
-----------------
A value taken ``tau = t - taken_at`` seconds before the step is compared with the predicted
measurement at its own time stamp: ``c_i = -tau J_i b`` (Holt; 0 for the random walk), and
its variance grows with the process noise accumulated over ``tau`` propagated through its
Jacobian row, ``s_i^2 = sigma_i^2 + q tau ||J_i||^2``.

Innovations, bad data, process noise
------------------------------------
The innovation of row ``i`` is ``nu_i = z_i - h_i(x_pred) - c_i``, its variance
``S_i = J_i P_pred J_i^T + s_i^2`` (block prior), the normalised innovation
``nu_i / sqrt(S_i)``.  A PMU row (source ``"pmu"``) with ``|nu_i / sqrt(S_i)| > threshold``
is flagged and left out of that step's update — unless more than ``max_flagged`` PMU rows
exceed the threshold at once: that is a sudden change of the state (an event, a line trip),
not bad data, and the process noise of the step is raised instead by covariance matching
(``q dt`` grows until the mean squared normalised innovation of the PMU rows is 1).  The
process noise ``q`` itself is identified on line when ``process_noise`` is None: at each
step the covariance-matching estimate

.. math:: \hat q = \frac{\sum_i (\nu_i^2 - s_i^2 - J_i P J_i^T)}{dt \sum_i \|J_i\|^2}

over the unflagged PMU rows is smoothed, ``q <- (1 - a) q + a max(\hat q, q_min)``.  An
alarm of the situational-awareness monitor (``step(..., alarm=True)``) multiplies the
process noise of that step by ``alarm_inflation``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np
import scipy.sparse as sp

from .build import build_model
from .errors import MeasurementError, ModelError
from .measurements import PHASOR_KINDS, MeasurementSet
from .network import Network
from .linalg.selinv import selected_inverse

__all__ = ["Tracker", "TrackStep", "TRANSITIONS", "DENSE_MAX_N"]

TRANSITIONS = ("random-walk", "holt")
#: unknowns up to which the gain is inverted densely (beyond: selected inversion).
DENSE_MAX_N = 600


@dataclass(frozen=True, eq=False)
class TrackStep:
    """The filter's answer at one step.

    Attributes
    ----------
    t : float
    V : ndarray of complex, (N,)
        Posterior bus voltages.
    state : ndarray, (2N,)
        ``[v_re; v_im]``.
    covariance_diag : ndarray, (2N,)
        Posterior variances of the coordinates (diagonal of ``G^{-1}``).
    innovation, normalized_innovation : ndarray, (len(layout),)
        ``nu_i`` and ``nu_i / sqrt(S_i)`` of the rows present at this step (NaN elsewhere).
    flagged : ndarray of bool, (len(layout),)
        PMU rows flagged as bad data and left out of this step.
    sudden_change : bool
        Whether more than ``max_flagged`` PMU rows exceeded the threshold (the process
        noise was raised instead of flagging).
    alarm : bool
        The monitor's alarm passed to :meth:`Tracker.step`.
    process_noise : float
        ``q dt`` used in the prediction of this step, divided by ``dt`` (per second).
    nees : float
        ``(x - x_true)^T G (x - x_true)`` when ``truth`` was given (chi-square with 2N
        degrees of freedom for a consistent filter), else NaN.
    iterations : int
        Gauss–Newton iterations of the update.
    """

    t: float
    V: np.ndarray = field(repr=False)
    state: np.ndarray = field(repr=False)
    covariance_diag: np.ndarray = field(repr=False)
    innovation: np.ndarray = field(repr=False)
    normalized_innovation: np.ndarray = field(repr=False)
    flagged: np.ndarray = field(repr=False)
    sudden_change: bool = False
    alarm: bool = False
    process_noise: float = 0.0
    nees: float = float("nan")
    iterations: int = 0


def _positive(value, name, *, allow_none=False):
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, Real) \
            or not np.isfinite(value) or not value > 0:
        raise ModelError(f"Tracker `{name}` must be a positive finite number; got {value!r}")
    return float(value)


class Tracker:
    """Tracking state estimator over a fixed measurement layout (see the module docstring).

    Parameters
    ----------
    net : Network, or an object with ``net`` and ``layout`` attributes (an estimator plan)
    layout : MeasurementSet
        Every row that may arrive at a step, in the order of the ``values`` vectors of
        :meth:`step` (e.g. ``MeasurementSet.concat([scada, pmu])``).  Must contain PMU
        phasors (they fix the angle reference); correlated pairs are not supported.
    transition : {"random-walk", "holt"}
    process_noise : float, optional
        ``q`` (p.u.^2 per coordinate per second); None: identified on line, starting at
        ``q_init``.
    x0 : ndarray (2N,), optional
        Initial state (default the flat start); its variance is ``p0`` per coordinate.
    threshold : float
        Bad-data threshold on ``|normalised innovation|`` (default 4.5).
    max_flagged : int
        More PMU rows over the threshold than this in one step is a sudden change.
    beta : float
        Holt's trend smoothing in (0, 1].
    adapt_rate : float
        ``a`` of the on-line process-noise identification, in (0, 1].
    alarm_inflation : float
        Factor on the process noise of a step at which the monitor alarms (>= 1).
    max_iter : int
    tol : float
        Gauss–Newton stops when ``||dx||_inf < tol``.

    Raises
    ------
    ModelError, MeasurementError
        On an invalid argument, before any work.
    """

    def __init__(self, net, layout=None, *, transition="random-walk", process_noise=None,
                 x0=None, p0=1.0, q_init=1e-4, q_min=1e-8, threshold=4.5, max_flagged=3,
                 beta=0.1, adapt_rate=0.02, alarm_inflation=10.0, max_iter=20, tol=1e-10):
        if layout is None and hasattr(net, "net") and hasattr(net, "layout"):
            net, layout = net.net, net.layout
        if not isinstance(net, Network):
            raise ModelError(f"Tracker `net` must be a Network (or an estimator plan with "
                             f"`net` and `layout`); got {type(net).__name__}")
        if not isinstance(layout, MeasurementSet):
            raise MeasurementError(f"Tracker `layout` must be a MeasurementSet; got "
                                   f"{type(layout).__name__}")
        if layout.has_pairs:
            raise MeasurementError("Tracker `layout` has correlated pairs (partner/rho); the "
                                   "tracker weighs rows independently, expected none")
        if not layout.has_phasor:
            raise MeasurementError("Tracker `layout` has no PMU phasor: the angle reference "
                                   "would be free; expected at least one v_re/v_im/i_re/i_im")
        if transition not in TRANSITIONS:
            raise ModelError(f"Tracker `transition` must be one of {TRANSITIONS}; got "
                             f"{transition!r}")
        self.q_fixed = _positive(process_noise, "process_noise", allow_none=True)
        self.p0 = _positive(p0, "p0")
        self.q_min = _positive(q_min, "q_min")
        q_init = _positive(q_init, "q_init")
        self.threshold = _positive(threshold, "threshold")
        self.alarm_inflation = _positive(alarm_inflation, "alarm_inflation")
        if self.alarm_inflation < 1:
            raise ModelError(f"Tracker `alarm_inflation` must be >= 1; got {alarm_inflation}")
        for name, v in (("beta", beta), ("adapt_rate", adapt_rate)):
            if _positive(v, name) > 1:
                raise ModelError(f"Tracker `{name}` must be in (0, 1]; got {v}")
        for name, v, lo in (("max_flagged", max_flagged, 0), ("max_iter", max_iter, 1)):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, Integral) or v < lo:
                raise ModelError(f"Tracker `{name}` must be an integer >= {lo}; got {v!r}")
        self.tol = _positive(tol, "tol")
        self.net, self.layout, self.transition = net, layout, transition
        self.beta, self.adapt_rate = float(beta), float(adapt_rate)
        self.max_flagged, self.max_iter = int(max_flagged), int(max_iter)
        self.model = build_model(net, layout)
        N = net.n_bus
        self.N, self.n, self.m = N, 2 * N, len(layout)
        self.sigma2 = np.asarray(layout.sigma, dtype=float) ** 2
        self.is_pmu = np.asarray(layout.source == "pmu")
        self.is_linear = np.isin(layout.kind, PHASOR_KINDS)
        self._L = self.model.jacobian(np.append(np.zeros(self.n), 1.0)).tocsr()  # linear rows
        self._dense = self.n <= DENSE_MAX_N
        if x0 is None:
            x0 = net.flat_state()
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n,) or not np.all(np.isfinite(x0)):
            raise ModelError(f"Tracker `x0` must be a finite vector of length {self.n}; got "
                             f"shape {x0.shape}")
        self.x = x0.copy()
        self.trend = np.zeros(self.n)
        # 2x2 bus blocks of P: (v_re, v_re), (v_re, v_im), (v_im, v_im)
        self.P11 = np.full(N, self.p0)
        self.P22 = np.full(N, self.p0)
        self.P12 = np.zeros(N)
        self.q = self.q_fixed if self.q_fixed is not None else q_init
        self.t = None
        idx = np.arange(N)
        self._blk_rows = np.concatenate([idx, idx + N, idx, idx + N])
        self._blk_cols = np.concatenate([idx, idx + N, idx + N, idx])

    # ------------------------------------------------------------------ helpers
    def _check_step(self, t, values, taken_at, truth):
        if isinstance(t, (bool, np.bool_)) or not isinstance(t, Real) or not np.isfinite(t):
            raise ModelError(f"Tracker.step `t` must be a finite number of seconds; got {t!r}")
        if self.t is not None and not t > self.t:
            raise ModelError(f"Tracker.step `t` must increase; got {t} after {self.t}")
        try:
            z = np.array(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise MeasurementError(f"Tracker.step `values` must be numbers; got "
                                   f"{type(values).__name__}") from None
        if z.size != self.m:
            raise MeasurementError(f"Tracker.step `values` must have {self.m} entries (the "
                                   f"layout, NaN for an absent row); got {z.size}")
        if np.any(np.isinf(z)):
            raise MeasurementError(f"Tracker.step `values` has an infinite entry (row "
                                   f"{int(np.flatnonzero(np.isinf(z))[0])}); expected finite "
                                   f"or NaN")
        present = np.isfinite(z)
        if not np.any(present & self.is_linear):
            raise MeasurementError("Tracker.step needs at least one PMU phasor value per step "
                                   "(the angle reference); got none")
        if taken_at is None:
            tau = np.zeros(self.m)
        else:
            ta = np.broadcast_to(np.asarray(taken_at, dtype=float), (self.m,))
            if np.any(~np.isfinite(ta[present])) or np.any(ta[present] > t + 1e-12):
                raise MeasurementError(f"Tracker.step `taken_at` must be finite time stamps "
                                       f"not after t={t}; got {ta[present][:4]} ...")
            tau = np.where(present, t - ta, 0.0)
        if truth is not None:
            truth = np.asarray(truth)
            if np.iscomplexobj(truth):
                truth = np.concatenate([truth.real, truth.imag])
            truth = truth.astype(float)
            if truth.shape != (self.n,) or not np.all(np.isfinite(truth)):
                raise ModelError(f"Tracker.step `truth` must be N complex voltages or a 2N "
                                 f"state; got shape {np.shape(truth)}")
        return float(t), z, present, np.maximum(tau, 0.0), truth

    def _prior_info(self):
        det = self.P11 * self.P22 - self.P12 ** 2
        return self.P22 / det, self.P11 / det, -self.P12 / det  # Lambda11, Lambda22, Lambda12

    def _row_prior_var(self, J):
        """``J_i P J_i^T`` for the block-diagonal ``P`` (J sparse csr or dense)."""
        N = self.N
        if sp.issparse(J):
            Jr, Ji = J[:, :N], J[:, N:]
            return (Jr.multiply(Jr) @ self.P11 + Ji.multiply(Ji) @ self.P22
                    + 2 * (Jr.multiply(Ji) @ self.P12))
        Jr, Ji = J[:, :N], J[:, N:]
        return Jr ** 2 @ self.P11 + Ji ** 2 @ self.P22 + 2 * (Jr * Ji) @ self.P12

    def _jac(self, x, rows):
        z = np.append(x, 1.0)
        h = self.model.evaluate(z)[rows]
        J = self.model.jacobian(z, dense=self._dense)[rows]
        return h, J

    # ------------------------------------------------------------------ the step
    def step(self, t, values, *, taken_at=None, alarm=False, truth=None) -> TrackStep:
        """Predict to ``t`` and update with the rows of ``values`` that are not NaN.

        Parameters
        ----------
        t : float
            Time of the step (s), increasing.
        values : array_like, (len(layout),)
            Measured values in layout order; NaN marks a row absent at this step.
        taken_at : float or array_like, optional
            Time stamp of each value (default ``t``); older values are aged (module
            docstring).
        alarm : bool
            The monitor's alarm at this step (inflates the process noise).
        truth : array_like, optional
            True voltages (N complex) or state (2N) for :attr:`TrackStep.nees`.
        """
        t, z, present, tau, truth = self._check_step(t, values, taken_at, truth)
        alarm = bool(alarm)
        dt = 0.0 if self.t is None else t - self.t
        rows = np.flatnonzero(present)
        # ---- prediction
        x_pred = self.x + self.trend * dt if self.transition == "holt" else self.x.copy()
        q_step = self.q * (self.alarm_inflation if alarm else 1.0)
        base11, base22, base12 = self.P11.copy(), self.P22.copy(), self.P12.copy()

        def predict(qdt):
            self.P11, self.P22, self.P12 = base11 + qdt, base22 + qdt, base12.copy()

        predict(q_step * dt)
        # ---- innovations at the prediction
        h, J = self._jac(x_pred, rows)
        Jn2 = np.asarray((J.multiply(J)).sum(axis=1)).ravel() if sp.issparse(J) \
            else np.sum(J ** 2, axis=1)
        corr = np.zeros(rows.size)
        if self.transition == "holt" and np.any(tau[rows] > 0):
            corr = -tau[rows] * (J @ self.trend)
        s2 = self.sigma2[rows] + self.q * tau[rows] * Jn2
        nu = z[rows] - h - corr
        S = self._row_prior_var(J) + s2
        nin = nu / np.sqrt(S)
        pmu = self.is_pmu[rows]
        over = pmu & (np.abs(nin) > self.threshold)
        sudden = int(over.sum()) > self.max_flagged
        flagged = np.zeros(rows.size, dtype=bool)
        if sudden:
            # covariance matching: raise q dt until mean(nu^2 / S) over the PMU rows is 1
            Jp = J[pmu]
            g = Jn2[pmu]
            excess = np.sum(nu[pmu] ** 2 - S[pmu])
            extra = max(excess / max(np.sum(g), 1e-300), 0.0)
            predict(q_step * dt + extra)
            S = self._row_prior_var(J) + s2
            nin = nu / np.sqrt(S)
            q_used = q_step + extra / max(dt, 1e-300)
            del Jp
        else:
            flagged = over
            q_used = q_step
        # ---- on-line process noise (covariance matching over the clean PMU rows)
        if self.q_fixed is None and dt > 0 and not sudden:
            keep = pmu & ~flagged
            JPJ = self._row_prior_var(J[keep]) - q_step * dt * Jn2[keep]  # J P_prev J^T
            den = dt * np.sum(Jn2[keep])
            if den > 0:
                q_hat = np.sum(nu[keep] ** 2 - s2[keep] - JPJ) / den
                a = self.adapt_rate
                self.q = (1 - a) * self.q + a * max(q_hat, self.q_min)
        # ---- iterated update (Gauss–Newton on the WLS with the prior rows)
        use = ~flagged
        urows = rows[use]
        w = 1.0 / s2[use]
        zu, cu = z[urows], corr[use]
        L11, L22, L12 = self._prior_info()
        Lam = sp.csr_matrix((np.concatenate([L11, L22, L12, L12]),
                             (self._blk_rows, self._blk_cols)), shape=(self.n, self.n))
        if self._dense:
            Lam = Lam.toarray()
        x = x_pred.copy()
        all_linear = bool(np.all(self.is_linear[urows]))
        nit = 0
        for nit in range(1, self.max_iter + 1):
            if all_linear:
                Ju = self._L[urows]
                Ju = Ju.toarray() if self._dense else Ju
                hu = Ju @ x
            else:
                hu, Ju = self._jac(x, urows)
            JW = Ju.T * w if self._dense else Ju.T.multiply(w).tocsr()
            G = JW @ Ju + Lam
            rhs = JW @ (zu - hu - cu) + Lam @ (x_pred - x)
            if self._dense:
                try:
                    cf = np.linalg.cholesky(G)
                except np.linalg.LinAlgError:
                    raise ModelError(f"Tracker.step at t={t}: the gain is not positive "
                                     f"definite (the state is not observable from the "
                                     f"prior and the rows present)") from None
                dx = np.linalg.solve(cf.T, np.linalg.solve(cf, rhs))
                inv = None
            else:
                try:
                    inv = selected_inverse(sp.csc_matrix(G))
                except np.linalg.LinAlgError as exc:
                    raise ModelError(f"Tracker.step at t={t}: {exc}") from None
                dx = inv.solver.solve(rhs)
            x = x + dx
            if all_linear or np.max(np.abs(dx)) < self.tol:
                break
        # ---- posterior blocks from G^{-1} at the solution
        if not all_linear:
            hu, Ju = self._jac(x, urows)
            JW = Ju.T * w if self._dense else Ju.T.multiply(w).tocsr()
            G = JW @ Ju + Lam
        N = self.N
        idx = np.arange(N)
        if self._dense:
            Ginv = np.linalg.inv(G)
            diag = np.diag(Ginv).copy()
            self.P11, self.P22, self.P12 = diag[:N], diag[N:], Ginv[idx, idx + N].copy()
        else:
            inv = selected_inverse(sp.csc_matrix(G))
            diag = inv.diagonal()
            self.P11, self.P22 = diag[:N].copy(), diag[N:].copy()
            self.P12 = inv.entries(idx, idx + N)
        nees = float("nan")
        if truth is not None:
            e = x - truth
            nees = float(e @ (G @ e))
        if self.transition == "holt" and dt > 0:
            self.trend = self.beta * (x - self.x) / dt + (1 - self.beta) * self.trend
        self.x, self.t = x, t
        inn = np.full(self.m, np.nan)
        ninn = np.full(self.m, np.nan)
        flg = np.zeros(self.m, dtype=bool)
        inn[rows], ninn[rows], flg[rows] = nu, nin, flagged
        return TrackStep(t=t, V=x[:N] + 1j * x[N:], state=x.copy(), covariance_diag=diag,
                         innovation=inn, normalized_innovation=ninn, flagged=flg,
                         sudden_change=bool(sudden), alarm=alarm, process_noise=float(q_used),
                         nees=nees, iterations=nit)
