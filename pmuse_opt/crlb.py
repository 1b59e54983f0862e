r"""The Cramér–Rao lower bound of the state error covariance (Wang, Zamzam, Giannakis and
Sidiropoulos, IEEE TSP 2018).

For measurements ``b = h(x) + e``, ``e ~ N(0, diag(sigma^2))``, of the Cartesian state
``x = [v_re; v_im]`` (2N reals), the Fisher information at the true state is

.. math:: F = J^T W^2 J, \qquad W = \mathrm{diag}(1/\sigma), \qquad J = \partial h/\partial x

(``J`` unweighted, from :meth:`QuadraticModel.jacobian` at ``z = (x; 1)``).  Every
unbiased estimator has ``Cov(x_hat) >= F^{-1}``; for PMU-only sets ``h`` is linear and WLS
attains it exactly.

Angle reference
---------------
SCADA measurements are invariant under ``V -> e^{j theta} V``, so ``F`` is singular along
``jV``.  :func:`pmuse_opt.estimate` then fixes the slack's angle (its ``v_im`` in the
slack's frame, then a rotation to the case's slack angle).  The matching bound is the
constrained CRB (Stoica and Ng, 1998) for the constraint "the slack's angle is that of
the truth": with ``U`` an orthonormal basis of the directions that keep it (every
coordinate but the slack's tangential direction ``t_s = (-Im V_s, Re V_s)/|V_s|``),

.. math:: C = U\,(U^T F U)^{-1}\,U^T .

``U`` has one non-zero per row (the slack's pair maps onto its radial direction
``r_s = (Re V_s, Im V_s)/|V_s|``), so ``C`` keeps the sparsity of ``F``.  With a PMU
phasor the bound is unconstrained, ``U = I``, as ``estimate`` fixes nothing then.

Precise measurements
--------------------
Rows whose weight exceeds ``PRECISE_WEIGHT_RATIO`` times the median (zero-injection
pseudo-measurements with sigma 1e-10) would make ``U^T F U`` numerically singular (their
rows weigh ``1e20`` times the others).  As in the solvers, they go into Hachtel's
augmented matrix, which gives the same bound without forming those weights:

.. math:: K = \begin{bmatrix} U^T J_n^T W_n^2 J_n U & U^T J_e^T \\
                             J_e U & -\Sigma_e^2 \end{bmatrix}, \qquad
          (U^T F U)^{-1} = [K^{-1}]_{11}

(eliminating the second block gives back ``U^T F U``).  ``K`` is symmetric indefinite
and is factorized by LU with partial pivoting, its constraint rows and columns scaled by
``c = max diag(U^T J_n^T W_n^2 J_n U) / max ||J_e U row||`` as in the solvers (which leaves
``[K^{-1}]_{11}`` unchanged; unscaled, the pivots of the constraint block are ``~1/||F||``
and look singular).

Computation
-----------
Up to ``DENSE_MAX_N`` unknowns ``K`` is inverted densely (its LU by SuperLU when it
has precise rows: LAPACK's pivot-ratio test would call a precise row listed twice
singular).  Beyond, without precise rows,
``U^T F U`` is symmetric positive definite and the diagonal and the entries on the pattern
of ``F`` come from the selected inversion of its ``LDL^T`` factor
(:func:`pmuse_opt.linalg.selinv.selected_inverse`, Takahashi's recursion: work on the pattern of
the factor only).  With precise rows, ``K`` is factorized by SuperLU and the columns of
``K^{-1}`` are solved ``BLOCK_COLUMNS`` at a time, keeping only the diagonal and the
pattern of ``F`` (``n`` solves).  Nothing of size ``n x n`` is formed in either.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .build import model_for, voltage_to_state
from .errors import NotObservableError, SolverError
from .measurements import MeasurementSet
from .network import Network, check_bus_voltages
from .observability import rank_deficiency
from .solvers import fixed_indices
from .linalg import (PRECISE_WEIGHT_RATIO, IndefiniteFactor, SingularSystem,
                     precise_rows, selected_inverse, structural_gram)

__all__ = ["CRLB", "crlb", "PRECISE_WEIGHT_RATIO", "DENSE_MAX_N", "BLOCK_COLUMNS"]

#: unknowns up to which the augmented matrix is inverted densely.
DENSE_MAX_N = 1000
#: right-hand sides per block solve of the sparse path.
BLOCK_COLUMNS = 256


@dataclass(frozen=True, eq=False)
class CRLB:
    r"""The Cramér–Rao lower bound of the state error covariance at a true state.

    Attributes
    ----------
    variance : ndarray, shape (2N,)
        ``diag(C)`` per state coordinate ``[v_re; v_im]`` (p.u.^2).
    trace : float
        ``tr C``, the bound on ``E ||x_hat - x||^2``.
    magnitude_variance, angle_variance : ndarray, shape (N,)
        Per bus, ``g^T C_kk g`` with the 2x2 block ``C_kk`` of bus ``k`` and the gradients
        ``g = (Re V, Im V)/|V|`` of ``|V|`` and ``g = (-Im V, Re V)/|V|^2`` of the angle
        (p.u.^2 and rad^2).  0 at the slack's angle when the angle is fixed.
    covariance : scipy.sparse.csr_matrix, shape (2N, 2N)
        The entries of ``C`` on the pattern of ``F`` (diagonal included); ``C`` itself is
        dense, use :meth:`columns` for full columns.
    fisher : scipy.sparse.csr_matrix, shape (2N, 2N)
        ``F = J^T W^2 J`` (precise rows included with their weights).
    constrained : bool
        True if the slack's angle is fixed (no PMU phasor, ``reference="auto"``).
    precise : ndarray of bool
        Rows handled as constraints (augmented matrix).
    reference : str
        How the angle reference was handled.
    V : ndarray of complex
        The true state the bound is evaluated at.
    bus_ids : ndarray of int
    """

    variance: np.ndarray = field(repr=False)
    trace: float
    magnitude_variance: np.ndarray = field(repr=False)
    angle_variance: np.ndarray = field(repr=False)
    covariance: sp.csr_matrix = field(repr=False)
    fisher: sp.csr_matrix = field(repr=False)
    constrained: bool
    precise: np.ndarray = field(repr=False)
    reference: str
    V: np.ndarray = field(repr=False)
    bus_ids: np.ndarray = field(repr=False)
    _basis: tuple = field(repr=False, default=None)
    _solve: object = field(repr=False, default=None)
    _first_order: object = field(repr=False, default=None)

    def linear_error(self, noise) -> np.ndarray:
        r"""The first-order error ``delta = C J^T W^2 e`` of the (constrained) WLS estimate
        for the measurement errors ``e`` (length m, in measurement order; for a
        correlated pair's second row the whitened error, ``model_targets(ms, e)``, as the
        model's rows are whitened).

        ``E[delta delta^T] = C`` for Gaussian ``e`` with the recorded sigmas, and
        ``x_hat - x = delta + O(||e||^2)``: ``||delta||^2`` is a control variate for the
        Monte Carlo mean squared error (its mean is ``trace`` exactly).  Precise rows enter
        through the augmented matrix (``[delta; nu] = K^{-1} [U^T J_n^T W_n^2 e_n; e_e]``).
        """
        JU, w, precise, col, u, c = self._first_order
        try:
            e = np.asarray(noise)
        except Exception:  # noqa: BLE001 - ragged input
            raise SolverError(f"`noise` must be {w.size} finite measurement errors") from None
        if e.dtype.kind not in "iuf":
            raise SolverError(f"`noise` must be {w.size} real measurement errors; got dtype "
                              f"{e.dtype}")
        e = e.astype(float)
        if e.shape != (w.size,) or not np.all(np.isfinite(e)):
            raise SolverError(f"`noise` must be {w.size} finite measurement errors; got shape "
                              f"{e.shape}")
        rhs = np.concatenate([JU[~precise].T @ (w[~precise] ** 2 * e[~precise]),
                              c * e[precise]])
        return u * self._solve_rhs(rhs)[col]

    def _solve_rhs(self, rhs):
        return self._solve(None, rhs)

    def columns(self, index) -> np.ndarray:
        """Full columns ``C[:, index]`` (shape ``(2N, len(index))``), by solves."""
        col, u = self._basis
        n2 = col.size
        idx = np.atleast_1d(np.asarray(index))
        if idx.ndim != 1 or idx.dtype.kind not in "iu" or (
                idx.size and (idx.min() < 0 or idx.max() >= n2)):
            raise SolverError(f"`index` must hold state coordinates in 0..{n2 - 1}; "
                              f"got {index!r}")
        X = self._solve(col[idx], None)
        return u[:, None] * X[col, :] * u[idx][None, :]


def _reduction(N: int, s: int, V_s: complex, constrained: bool, held=None):
    """``U`` as (reduced column, factor) per state coordinate (one non-zero per row; a held
    coordinate's row is zero: factor 0, its column 0 a placeholder), and the reduced size."""
    held = np.zeros(2 * N, dtype=bool) if held is None else held.copy()
    pair = constrained and not (held[s] and held[N + s])
    if pair:
        c, sn = V_s.real / abs(V_s), V_s.imag / abs(V_s)
        # the angle and a held coordinate of the slack hold its pair, unless that coordinate
        # is the angle's own direction t_s = (-sn, c) (v_im of a real V_s: the solver's frame)
        if (held[s] and abs(c) > _ALIGNED) or (held[N + s] and abs(sn) > _ALIGNED):
            held[s] = held[N + s] = True
            pair = False
        else:
            held[s] = held[N + s] = False
    keep = ~held
    if pair:
        keep[N + s] = False  # v_re_s and v_im_s both load on the radial direction r_s
    col = np.cumsum(keep) - 1
    u = keep.astype(float)
    if pair:
        col[N + s] = col[s]
        u[s], u[N + s] = c, sn
    col[held] = 0
    return col, u, int(keep.sum()), held


#: |cos| or |sin| of the slack's angle below which a held slack coordinate is taken as the
#: angle's own direction (the solver's frame has the slack's v_im exactly 0)
_ALIGNED = 1e-12


def crlb(net, measurements: MeasurementSet, V, *, reference="auto", model=None,
         fixed=None) -> CRLB:
    r"""Cramér–Rao lower bound of the state error covariance at the true state ``V``.

    ``C = U (U^T J^T W^2 J U)^{-1} U^T`` (module docstring) with ``W = diag(1/sigma)`` and
    ``J`` the Jacobian of the measurement functions at ``V``.

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
        Only the kinds, locations and sigmas matter (not the values).
    V : array_like of complex, shape (N,)
        The true bus voltages in ``net.bus_ids`` order (``solve_power_flow(net).V``).
    reference : "auto", "slack" or None
        As in :func:`pmuse_opt.estimate`: ``"auto"`` fixes the slack's angle (the
        constrained bound) when no PMU phasor is in the set, ``"slack"`` always, ``None``
        never.
    model : QuadraticModel, optional
        ``build_model(net, measurements)`` if already built (an Estimator's model,
        :meth:`pmuse_opt.Estimator.crlb`); only its forms are used.
    fixed : sequence of int, optional
        State coordinates (``0..2N-1`` of ``[v_re; v_im]``, in ``V``'s frame) held known, as
        an estimate with ``fixed=`` holds them: their rows and columns of ``C`` are 0 and
        ``U`` spans the other coordinates.  With the slack's angle fixed, a held coordinate
        of the slack holds its whole voltage unless it is the angle's own direction
        (``v_im`` where ``V_s`` is real: the frame an Estimator solves in).

    Returns
    -------
    CRLB

    Raises
    ------
    SolverError
        For an invalid argument, naming it, before any work.
    NotObservableError
        If the (reduced) Fisher information is singular: the measurements do not
        determine the state (e.g. SCADA only with ``reference=None``).
    """
    if not isinstance(net, Network):
        raise SolverError(f"`net` must be a Network (see load_case); got {type(net).__name__}")
    if not isinstance(measurements, MeasurementSet):
        raise SolverError(f"`measurements` must be a MeasurementSet; got "
                          f"{type(measurements).__name__}")
    if not (reference is None or (isinstance(reference, str) and reference in ("auto", "slack"))):
        raise SolverError(f"`reference` must be 'auto', 'slack' or None; got {reference!r}")
    if reference == "slack" and measurements.has_phasor:
        raise SolverError("`reference='slack'` conflicts with the PMU phasors among the "
                          "measurements (they fix the angle themselves); use 'auto' or None")
    V = check_bus_voltages(net, V, SolverError)
    measurements.check_against(net)
    N, s = net.n_bus, net.slack_index
    held = np.zeros(2 * N, dtype=bool)
    held[fixed_indices(fixed, 2 * N)] = True
    constrained = reference == "slack" or (reference == "auto" and not measurements.has_phasor)
    if constrained and abs(V[s]) == 0:
        raise SolverError(f"`V` is 0 at the slack bus {net.slack_bus}: its angle, the "
                          "reference, is undefined")
    model = model_for(net, measurements, model, SolverError)
    x = voltage_to_state(V)
    J = model.jacobian(np.append(x, 1.0))  # m x 2N, unweighted
    w = 1.0 / measurements.sigma
    precise = precise_rows(w)   # the solvers' rule: such rows are constraints
    col, u, n, held = _reduction(N, s, V[s], constrained, held)
    if n == 0:
        raise SolverError("`fixed` holds every state coordinate: there is nothing to bound")
    on = np.flatnonzero(~held)
    Ub = sp.csr_matrix((u[on], (on, col[on])), shape=(2 * N, n))
    JU = (J @ Ub).tocsr()
    deficiency = rank_deficiency(JU)
    if deficiency is None or deficiency > 0:
        raise NotObservableError(
            f"the Fisher information of {len(measurements)} measurements on {net.name} "
            f"is singular (rank deficiency "
            f"{'unknown' if deficiency is None else deficiency} of {n} unknowns"
            + (", slack angle fixed" if constrained else ", no angle fixed") + ")",
            deficiency=deficiency)
    An = sp.diags(w[~precise]) @ JU[~precise]
    Je = JU[precise]
    # the blocks balanced as in the solvers' (K2): constraint rows scaled by c = max diag
    # of An^T An / max ||J_e row|| (multipliers nu / c, the same [K^-1]_11), else the
    # Schur complement J_e (An^T An)^-1 J_e^T is ~1/||F|| and its pivots look singular to
    # the pivot test (case300 with zero injections)
    G = (An.T @ An).tocsc()
    je_norm = np.sqrt(np.asarray(Je.multiply(Je).sum(axis=1)).ravel())
    g_max = float(G.diagonal().max()) if G.shape[0] else 0.0
    c = g_max / je_norm.max() if precise.any() and g_max > 0 and je_norm.max() > 0 else 1.0
    K = sp.bmat([[G, c * Je.T], [c * Je, sp.diags(-(c * measurements.sigma[precise]) ** 2)]],
                format="csc")
    F = (J.T @ sp.diags(w ** 2) @ J).tocsr()
    # the pattern is structural: a numerical F loses entries that cancel (a bus between two
    # zero injections: its v_re-v_im entry is +-1e20 terms summing to rounding, or to 0,
    # which sparse products and sums drop), yet C is not zero there; each bus's 2x2 block
    # is kept, as the polar variances below read its v_re-v_im covariance
    S = J.tocsr(copy=True)
    S.data = np.ones_like(S.data)
    k = np.arange(N)
    blocks = sp.csr_matrix((np.ones(4 * N), (np.r_[k, k, N + k, N + k], np.r_[k, N + k, k, N + k])),
                           shape=(2 * N, 2 * N))
    gram = S.T @ S
    # the selected inverse knows the entries on its factor's pattern only (that of gram)
    pattern = (gram + (blocks if K.shape[0] <= DENSE_MAX_N or precise.any()
                       else sp.eye(2 * N, format="csr"))).tocoo()
    pr, pc = pattern.row, pattern.col
    if held.any():  # a held coordinate's entries are 0, and not in the reduced factor
        on = ~held[pr] & ~held[pc]
        pr, pc = pr[on], pc[on]
    if K.shape[0] <= DENSE_MAX_N:
        try:
            # with precise rows by SuperLU, without the dense pivot-ratio test: a precise row
            # listed twice leaves a pivot ~c^2 sigma_e^2 (ratio 1e-16) though the bound is
            # well posed (singularity is rank_deficiency's to decide, above)
            Kinv = IndefiniteFactor(K if precise.any() else K.toarray()).solve(
                np.eye(K.shape[0]))
        except SingularSystem as exc:
            raise NotObservableError(f"the Fisher information is singular: {exc}") from None
        Cr = Kinv[:n, :n]

        def solve(cols, rhs=None):
            return Cr[:, cols] if rhs is None else (Kinv @ rhs)[:n]

        red_diag = np.diag(Cr).copy()
        red_entries = Cr[col[pr], col[pc]]
    elif not precise.any():
        try:
            inverse = selected_inverse(structural_gram(An))
        except np.linalg.LinAlgError as exc:
            raise NotObservableError(f"the Fisher information is singular: {exc}") from None

        def solve(cols, rhs=None):
            if rhs is not None:
                return inverse.solver.solve(rhs)
            return np.column_stack([inverse.solver.solve(_unit(n, c)) for c in cols])

        red_diag = inverse.diagonal()
        red_entries = inverse.entries(col[pr], col[pc])
    else:
        try:
            lu = IndefiniteFactor(K)
        except SingularSystem as exc:
            raise NotObservableError(f"the Fisher information is singular: {exc}") from None

        def solve(cols, rhs=None):
            if rhs is not None:
                return lu.solve(rhs)[:n]
            cols = np.asarray(cols)
            E = np.zeros((K.shape[0], cols.size))
            E[cols, np.arange(cols.size)] = 1.0
            return lu.solve(E)[:n]

        red_diag, red_entries = _blocked_entries(lambda c: solve(c), n, col[pr], col[pc])
    bad = np.flatnonzero(~np.isfinite(red_diag) | (red_diag < 0))
    if bad.size:
        raise NotObservableError(f"the Fisher information is numerically singular: the bound "
                                 f"of unknown {int(bad[0])} is {red_diag[bad[0]]}")
    variance = u ** 2 * red_diag[col]
    cov = sp.csr_matrix((u[pr] * u[pc] * red_entries, (pr, pc)), shape=(2 * N, 2 * N))
    cov_re_im = np.asarray(cov[np.arange(N), N + np.arange(N)]).ravel()
    a, b, r2 = V.real, V.imag, np.abs(V) ** 2
    var_re, var_im = variance[:N], variance[N:]
    mag = (a * a * var_re + 2 * a * b * cov_re_im + b * b * var_im) / r2
    ang = (b * b * var_re - 2 * a * b * cov_re_im + a * a * var_im) / r2 ** 2
    if constrained:
        ang[s] = 0.0  # exactly: C t_s = 0
        ref = (f"slack bus {net.slack_bus}: angle fixed (constrained bound; no PMU phasor)"
               if reference == "auto" else f"slack bus {net.slack_bus}: angle fixed")
    else:
        ref = ("none fixed: PMU phasors fix the rotation" if measurements.has_phasor
               else "none fixed (reference=None)")
    # both clipped at 0: a |V| (or angle) held by a precise row is a difference of terms
    # ~var_re, negative by rounding (vm2 of sigma 1e-13 at case14 bus 3: -1.3e-23, a NaN std)
    return CRLB(variance=variance, trace=float(variance.sum()),
                magnitude_variance=np.maximum(mag, 0.0),
                angle_variance=np.maximum(ang, 0.0), covariance=cov, fisher=F,
                constrained=constrained, precise=precise, reference=ref, V=V.copy(),
                bus_ids=net.bus_ids.copy(), _basis=(col, u), _solve=solve,
                _first_order=(JU, w, precise, col, u, c))


def _unit(n: int, i: int) -> np.ndarray:
    e = np.zeros(n)
    e[i] = 1.0
    return e


def _blocked_entries(solve, n: int, rows: np.ndarray, cols: np.ndarray):
    """Diagonal and the entries ``(rows, cols)`` of ``C_red`` by ``BLOCK_COLUMNS`` solves."""
    diag = np.empty(n)
    entries = np.empty(rows.size)
    order = np.argsort(cols, kind="stable")
    bounds = np.searchsorted(cols[order], np.arange(0, n + BLOCK_COLUMNS, BLOCK_COLUMNS))
    for k, c0 in enumerate(range(0, n, BLOCK_COLUMNS)):
        c1 = min(c0 + BLOCK_COLUMNS, n)
        X = solve(np.arange(c0, c1))
        diag[c0:c1] = X[np.arange(c0, c1), np.arange(c1 - c0)]
        sel = order[bounds[k]:bounds[k + 1]]
        entries[sel] = X[rows[sel], cols[sel] - c0]
    return diag, entries
