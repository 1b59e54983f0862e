r"""Observability of a measurement set: unobservable buses, islands, critical measurements,
weak buses, and the pseudo-measurements that restore it (user guide: docs/observability.md).

Let ``J`` be the Jacobian ``dh/dv`` of the measurement functions at ``x0`` (flat start by
default) over the *free* state coordinates: ``v = [v_re; v_im]`` in ``net.bus_ids`` order,
without the slack's ``v_im`` when :func:`pmuse_opt.estimate` fixes it (``reference="auto"``
and no PMU phasor among the measurements).  Observability does not depend on the weights (a
zero injection with ``sigma = 1e-10`` is precise, not unobservable), so every test runs on
the row-normalised ``Jn = D J``, ``D = diag(1/||J_i||)``, of the meters' own rows (a
correlated pair's second row not whitened: removing the first reading leaves the second's).

Null space (rank revealing, sparse)
-----------------------------------
A direction ``d`` is unobservable iff ``Jn d = 0``.  With ``G = Jn^T Jn`` and
``scale = max_j G_jj`` (the largest squared column norm):

1. Columns that no measurement touches are null directions (exact).
2. A maximum bipartite matching of the pattern of ``Jn`` puts the structurally unmatched
   columns in ``Z``.  The others, ``R``, are checked by the smallest eigenvalues of
   ``G_RR`` (shift-invert Lanczos on a sparse LDL^T of ``G_RR + delta I``): columns chosen
   by a pivoted QR of the eigenvectors of eigenvalues ``<= cond_rtol * scale`` move to
   ``Z``, until ``G_RR`` is well conditioned (so that rounding in ``X`` cannot blur the
   test of step 3).
3. Every null vector is ``d = (d_Z, d_R = -X d_Z)`` with ``X = G_RR^{-1} G_RZ`` and
   ``S d_Z = 0`` for the Schur complement ``S = G_ZZ - G_RZ^T X = T^T T``,
   ``T = J_Z - J_R X`` (dense, ``m x |Z|``; ``S`` formed from ``T``, not as a difference of
   Gram matrices): ``null(J) = [I; -X] null(S)`` exactly, since ``J_R`` has full column
   rank.  Eigenvalues of ``S`` ``<= null_rtol^2 * scale`` are null.

For at most :data:`DENSE_MAX_COLUMNS` touched columns a dense SVD of ``Jn`` does the same
(singular values ``<= null_rtol * sqrt(scale)`` are zero).  ``deficiency`` is the dimension
of the null space; a bus is unobservable when ``P_xx + P_yy > touch_tol`` for the
orthogonal projector ``P`` on the null space (basis independent).

Topological fast path (exact): when every measurement is a PMU phasor, real and imaginary
parts in pairs, and each current is measured at a bus whose voltage is measured, the
equations are ``V_k`` and ``I = Y_kk V_k + Y_kt V_t`` with ``Y_kt != 0``: every touched bus
is determined and every other bus is touched by no equation.  Steps 2 and 3 are skipped.

Islands: the connected components of the observable buses over the in-service branches
with both ends observable, exactly the branches whose flows the measurements determine.

Critical measurements
---------------------
Measurement ``i`` is critical when removing it increases the deficiency, i.e.
``1 - h_ii <= crit_tol`` for the orthogonal projector ``H`` on the range of ``Jn``.  Dense
path: from the SVD.  Sparse path: the mean square of ``(I - H) r`` over six Gaussian probes
``r`` (fixed seed; component ``i`` is ``N(0, 1 - h_ii)``).

Weak buses (Cramér–Rao)
-----------------------
For an observable set the Fisher information is ``F = J^T W^2 J`` with ``W = diag(1/sigma)``
capped at :data:`WEIGHT_CAP` times the median weight (a cap only removes information: the
variances are upper bounds where it acts, and ``F`` factorizes accurately beside
quasi-exact measurements).  The Cramér–Rao standard deviation of bus ``k`` is
``sqrt((F^{-1})_{xx} + (F^{-1})_{yy})`` (p.u.).  Dense path (and any path with at most
28 free coordinates): exact (Cholesky of ``F``, or the SVD of ``W J`` where ``F`` is too
ill-conditioned for it).  Sparse path: the part along the ``k`` smallest eigenpairs
``(lambda_i, u_i)`` of ``F``, ``sum_i (u_ix^2 + u_iy^2) / lambda_i`` (a lower bound; each
omitted direction adds at most ``1/lambda_{k+1}``).  A bus is weakly observable when this
exceeds ``weak_std``.

Restoration: :func:`restore_observability` adds candidate pseudo-measurements (rows ``C``
of their normalised Jacobian) until ``[Jn; C]`` has full column rank: with ``N`` an
orthonormal null basis, ``d = dim N`` candidates do iff their ``d x d`` matrix ``C_sel N`` is
nonsingular.  A pivoted QR of ``(C N)^T`` picks them (JuliaGrid's ``restorationGram!`` works
on the same ``(C N)(C N)^T``); docs/observability.md, "Restoration", says why no smaller set
exists and why the observable part of the estimate does not move.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, maximum_bipartite_matching

from .build import build_model, pair_whitening, slack_frame, start_state
from .errors import ModelError, ObservabilityError
from .measurements import PHASOR_KINDS, SIGMA_MAX, SIGMA_MIN, SQUARED_KINDS, MeasurementSet
from .network import _is_number
from .quadratic import QuadraticModel
from .linalg import (ShiftedLDL, numerical_rank, smallest_eigenpairs,
                     spd_inverse_diagonal, use_dense)
from .solvers import SolvePlan

__all__ = ["ObservabilityReport", "RestorationResult", "check_observability", "rank_deficiency",
           "observable_by_inertia", "restore_observability", "DENSE_MAX_COLUMNS",
           "WEIGHT_CAP"]

#: at most this many touched columns (and ``m * n <= 2e7``): dense SVD instead of Lanczos.
DENSE_MAX_COLUMNS = 400
#: weights ``1/sigma`` are capped at this multiple of their median for the Fisher information.
WEIGHT_CAP = 1e4
_CRIT_PROBES = 6
_LANCZOS_K = 2
_WEAK_K = 6


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ObservabilityReport:
    """What the measurements determine at ``x0``, with the reference fixed as in ``estimate``.

    Attributes
    ----------
    status : str
        ``"observable"``, ``"weakly observable"`` (observable, some buses with a Cramér–Rao
        standard deviation above ``weak_std``) or ``"unobservable"``.
    observable : bool
        True unless the Jacobian has a null space (weakly observable counts as observable:
        the solver can estimate it).
    deficiency : int
        Dimension of the null space of the Jacobian over the free coordinates.
    unobservable_buses : ndarray of int
        External ids of the buses whose state the measurements do not determine.
    islands : tuple of ndarray of int
        Observable islands (external ids, each sorted), largest first; they partition the
        observable buses.
    critical : ndarray of int
        Row indices (in the measurement set) of the critical measurements.
    critical_labels : tuple of str
        Their labels, e.g. ``"p_inj at bus 5"``.
    redundancy : float
        ``m / n_free``: measurements per free state coordinate.
    weak_buses : ndarray of int
        External ids of the weakly observable buses, weakest first.
    weak_std : ndarray of float
        Their Cramér–Rao standard deviations (p.u.; see the module docstring).
    weak_truncated : bool
        True when even the last of the weakest directions examined (sparse path) is weak:
        more weak buses may exist than are listed.
    smallest_singular_values : ndarray of float
        Smallest singular values of the row-normalised Jacobian (null ones included),
        ascending, as computed (dense: the 6 smallest and all below ``1e-3`` times the largest;
        sparse: the Lanczos ones).
    null_space : scipy.sparse.csc_matrix
        Orthonormal basis of the null space, ``2N x deficiency`` in full state coordinates
        (zero row at a fixed reference coordinate).
    n_measurements, n_state : int
        ``m`` and the number of free state coordinates.
    reference : str
        How the reference was fixed.
    method : str
        ``"dense"``, ``"sparse"`` or ``"topological"``.
    """

    status: str
    observable: bool
    deficiency: int
    unobservable_buses: np.ndarray
    islands: tuple
    critical: np.ndarray
    critical_labels: tuple
    redundancy: float
    weak_buses: np.ndarray
    weak_std: np.ndarray
    weak_truncated: bool
    smallest_singular_values: np.ndarray
    null_space: sp.csc_matrix = field(repr=False)
    n_measurements: int = 0
    n_state: int = 0
    reference: str = ""
    method: str = ""
    case: str = ""

    def render(self, max_items: int = 20) -> str:
        """A human-readable summary (what ``pmuse observability`` prints); at most
        ``max_items`` items per field, all of them for ``max_items <= 0``."""

        def cut(items):
            items = [str(i) for i in items]
            if max_items <= 0:
                return ", ".join(items)
            more = len(items) - max_items
            return ", ".join(items[:max_items]) + (f", ... ({more} more)" if more > 0 else "")

        lines = [f"{self.case}: {self.status} ({self.method} check; {self.n_measurements} "
                 f"measurements, {self.n_state} free state coordinates, redundancy "
                 f"{self.redundancy:.2f})",
                 f"reference: {self.reference}"]
        if not self.observable:
            lines.append(f"rank deficiency {self.deficiency}; {self.unobservable_buses.size} "
                         f"unobservable buses: {cut(self.unobservable_buses)}")
        sizes = [len(i) for i in self.islands]
        lines.append(f"{len(self.islands)} observable island(s)"
                     + (f", sizes {cut(sizes)}" if sizes else ""))
        if self.weak_buses.size:
            lines.append("weakly observable buses (Cramer-Rao std, p.u."
                         + ("; at least these" if self.weak_truncated else "") + "): " + cut(
                f"{b} ({s:.2g})" for b, s in zip(self.weak_buses, self.weak_std)))
        if self.smallest_singular_values.size:
            lines.append("smallest singular values of the row-normalised Jacobian: "
                         + ", ".join(f"{s:.2e}" for s in self.smallest_singular_values[:6]))
        lines.append(f"{self.critical.size} critical measurement(s)"
                     + (f": {cut(self.critical_labels)}" if self.critical.size else ""))
        return "\n".join(lines)

    __str__ = render


@dataclass(frozen=True)
class RestorationResult:
    """Pseudo-measurements that make a measurement set observable.

    Attributes
    ----------
    measurements : MeasurementSet
        The original set followed by the added pseudo-measurements.
    added : MeasurementSet or None
        The pseudo-measurements added (None if none was needed).
    report : ObservabilityReport
        The check of ``measurements`` (after the addition).
    before : ObservabilityReport
        The check of the original set.
    """

    measurements: MeasurementSet
    added: MeasurementSet | None
    report: ObservabilityReport
    before: ObservabilityReport

    @property
    def observable(self) -> bool:
        """True if the restored set is observable."""
        return self.report.observable

    def render(self) -> str:
        """A summary: what was added and the verdict afterwards."""
        n = 0 if self.added is None else len(self.added)
        lines = [f"deficiency {self.before.deficiency} -> {self.report.deficiency}: "
                 f"{n} pseudo-measurement(s) added"]
        if n:
            units = ["p.u.^2" if k in SQUARED_KINDS else "p.u." for k in self.added.kind]
            lines += [f"  {lab} = {v + 0.0:.4g} {u} (sigma {s:g} {u})" for lab, v, s, u in
                      zip(self.added.labels(), self.added.value, self.added.sigma, units)]
        lines.append(self.report.render())
        return "\n".join(lines)

    __str__ = render


# ---------------------------------------------------------------------------- linear algebra
def _row_normalised(J):
    """``(D J, r)`` with ``r_i = ||J_i||`` and ``D = diag(1/r_i)`` (zero rows stay zero)."""
    rn = np.sqrt(np.asarray(J.multiply(J).sum(axis=1)).ravel())
    return (sp.diags(np.where(rn > 0, 1.0 / np.where(rn > 0, rn, 1.0), 0.0)) @ J).tocsr(), rn


def _unwhitened(J: sp.csr_matrix, ms: MeasurementSet) -> sp.csr_matrix:
    """The rows of ``J`` (of ``build_model(net, ms)``) with each correlated pair's second
    row ``(h_i - k h_p) / c`` (:func:`pmuse_opt.build.build_model`) back to ``h_i``."""
    i, p, k, c = pair_whitening(ms)
    if i.size == 0:
        return J
    m = J.shape[0]
    diag = np.ones(m)
    diag[i] = c
    T = sp.csr_matrix((np.concatenate([diag, k]), (np.concatenate([np.arange(m), i]),
                                                   np.concatenate([np.arange(m), p]))),
                      shape=(m, m))
    out = (T @ J).tocsr()
    out.eliminate_zeros()
    return out


def _free_columns(net, fix: bool, fixed=None) -> np.ndarray:
    """The state coordinates that are not fixed: neither in ``fixed`` (int array) nor the
    slack's ``v_im`` when ``fix``."""
    mask = np.ones(2 * net.n_bus, dtype=bool)
    if fix:
        mask[net.n_bus + net.slack_index] = False
    if fixed is not None:
        mask[fixed] = False
    return np.flatnonzero(mask)


def _dense_numerics(Jn: sp.csr_matrix, thr_s: float):
    """``(null, sv, gap)`` on the touched columns: an orthonormal null basis, the smallest
    singular values (ascending) and ``1 - h_ii`` per row, by a dense SVD."""
    A = Jn.toarray()
    m, n = A.shape
    U, s, Vt = np.linalg.svd(A, full_matrices=m < n)
    rank = int(np.sum(s > thr_s))
    gap = 1.0 - np.sum(U[:, :rank] ** 2, axis=1)
    s_all = np.sort(np.concatenate([s, np.zeros(max(n - m, 0))]))  # n >= 1 values
    small = s_all[:max(6, int(np.sum(s_all <= 1e-3 * s_all.max())))]
    return Vt[rank:].T, small, np.maximum(gap, 0.0)


def _sparse_numerics(Jn: sp.csr_matrix, thr: float, scale: float, cond_rtol: float,
                     topological: bool):
    """:func:`_dense_numerics` by the sparse path of the module docstring."""
    m, n = Jn.shape
    Jc = Jn.tocsc()
    if topological:
        Z = np.zeros(0, dtype=np.int64)
    else:
        # an edge is an entry stored in the sparse representation, whatever its value
        Z = np.flatnonzero(maximum_bipartite_matching(Jn, perm_type="row") < 0)
    shift = 1e-14 * scale
    sv = np.zeros(0)
    k = _LANCZOS_K
    while True:
        R = np.setdiff1d(np.arange(n), Z)
        JR = Jc[:, R]
        GRR = (JR.T @ JR).tocsc()
        fac = ShiftedLDL(GRR, shift)
        if topological or R.size == 0:
            break
        w, U = smallest_eigenpairs(GRR, fac, shift, min(k, R.size), 1e-3)
        sv = np.sqrt(np.maximum(w, 0.0))
        bad = w <= cond_rtol * scale
        if not bad.any():
            break
        _, _, piv = sla.qr(U[:, bad].T, mode="economic", pivoting=True)
        Z = np.sort(np.concatenate([Z, R[piv[: int(bad.sum())]]]))
        if bad.all():
            k = 2 * k
    if Z.size:
        JZ = Jc[:, Z]
        X = fac.solve((JR.T @ JZ).toarray(), refine=1)
        T = JZ.toarray() - JR @ X  # (I - H_R) J_Z: the part of J_Z that J_R cannot explain
        mu, Q = np.linalg.eigh(T.T @ T)
        is_null = mu <= thr
        D = np.zeros((n, int(is_null.sum())))
        D[Z] = Q[:, is_null]
        D[R] = -X @ Q[:, is_null]
        null = np.linalg.qr(D)[0] if D.shape[1] else D
        sv = np.sort(np.concatenate([np.sqrt(np.maximum(mu[mu <= cond_rtol * scale], 0.0)),
                                     sv]))
    else:
        null = np.zeros((n, 0))
    # critical measurements: (I - H) r for Gaussian probes r
    rng = np.random.default_rng(12345)
    gap = np.zeros(m)
    for _ in range(_CRIT_PROBES):
        r = rng.standard_normal(m)
        u = r - JR @ fac.solve(JR.T @ r) if R.size else r
        if Z.size:
            keep = ~is_null
            c = Q[:, keep] @ ((Q[:, keep].T @ (T.T @ u)) / mu[keep])
            u = u - T @ c
        gap += u * u
    return null, sv, gap / _CRIT_PROBES


# ---------------------------------------------------------------------------- helpers
def _check_number(name: str, v, hi: float) -> None:
    """``v`` a real number (not a bool) with ``0 < v < hi`` (ObservabilityError otherwise,
    also for an integer such as ``10**400`` that ``float()`` overflows)."""
    try:
        ok = _is_number(v) and 0 < float(v) < hi
    except OverflowError:  # an int beyond float64
        ok = False
    if not ok:
        raise ObservabilityError(f"`{name}` must be a number in (0, {hi:g}); got {v!r}")


def _check_inputs(net, measurements, x0, reference):
    if not all(hasattr(net, a) for a in ("bus_ids", "Ybus", "slack_index", "branch_from")):
        raise ObservabilityError(f"`net` must be a Network (pmuse_opt.load_case); got "
                                 f"{type(net).__name__}")
    if not isinstance(measurements, MeasurementSet):
        raise ObservabilityError(f"`measurements` must be a MeasurementSet; got "
                                 f"{type(measurements).__name__}")
    if not (reference is None or (isinstance(reference, str) and reference in ("auto", "slack"))):
        raise ObservabilityError(f"`reference` must be 'auto', 'slack' or None; got "
                                 f"{reference!r}")
    if reference == "slack" and measurements.has_phasor:
        raise ObservabilityError("`reference='slack'` conflicts with the PMU phasors among "
                                 "the measurements; use reference='auto' or None")
    N = net.n_bus
    x = start_state(net, x0, ObservabilityError)
    if not np.max(np.hypot(x[:N], x[N:])) > 1e-12 and not np.isin(measurements.kind,
                                                                    PHASOR_KINDS).all():
        # as estimate refuses that start: the answer would be the zero Jacobian's
        raise ObservabilityError("`x0` is degenerate: every bus voltage is 0, where the "
                                 "Jacobian of every power and magnitude measurement "
                                 "vanishes; check at 'flat' or at a state")
    fix = reference == "slack" or (reference == "auto" and not measurements.has_phasor)
    s = net.slack_index
    if fix:  # as estimate starts: x0 rotated so that the slack's angle is 0, then v_im = 0
        V0 = slack_frame(x[:N] + 1j * x[N:], s)
        x = np.concatenate([V0.real, V0.imag])
        x[N + s] = 0.0
        if x[s] == 0.0:
            x[s] = 1.0
        ref = f"slack bus {net.slack_bus}: v_im fixed (no PMU phasor fixes the rotation)"
    elif measurements.has_phasor:
        ref = "none fixed: PMU phasors fix the rotation"
    else:
        ref = "none fixed (reference=None): the rotation is a null direction"
    return x, fix, ref


def _pmu_rule_applies(net, measurements: MeasurementSet) -> bool:
    """True if the topological rule of the module docstring is exact for this set."""
    ms, kind = measurements, measurements.kind
    if not np.isin(kind, PHASOR_KINDS).all():
        return False
    volt = set(ms.bus[kind == "v_re"].tolist())
    cur = [set(zip(ms.branch[kind == k].tolist(), ms.side[kind == k].tolist()))
           for k in ("i_re", "i_im")]
    if volt != set(ms.bus[kind == "v_im"].tolist()) or cur[0] != cur[1]:
        return False
    br, side = ms.branch[kind == "i_re"], ms.side[kind == "i_re"]
    own = np.where(side == "from", net.branch_from[br], net.branch_to[br])
    return bool(np.isin(net.bus_ids[own], list(volt)).all())  # True for no current


def _islands(net, observable_mask: np.ndarray) -> tuple:
    N = net.n_bus
    f, t = net.branch_from, net.branch_to
    ok = net.branch_in_service & (f >= 0) & (t >= 0)
    ok &= observable_mask[np.maximum(f, 0)] & observable_mask[np.maximum(t, 0)]
    adj = sp.coo_matrix((np.ones(ok.sum()), (f[ok], t[ok])), shape=(N, N))
    _, label = connected_components(adj, directed=False)
    obs = np.flatnonzero(observable_mask)
    islands = [np.sort(net.bus_ids[obs[label[obs] == g]]) for g in np.unique(label[obs])]
    return tuple(sorted(islands, key=lambda a: (-a.size, a[0])))


def _weak_analysis(J: sp.csr_matrix, sigma: np.ndarray, free: np.ndarray, N: int,
                   weak_std: float, dense: bool):
    """``(weak, std, truncated)``: the weak buses' positions, weakest first, and their
    Cramér–Rao standard deviations (dense: exact; sparse: weakest directions)."""
    w = 1.0 / sigma
    w = np.minimum(w, WEIGHT_CAP * np.median(w))
    Jw = (sp.diags(w) @ J).tocsc()
    F = (Jw.T @ Jw).tocsc()
    # at most 3 k + 10 unknowns smallest_eigenpairs goes dense (eigh of F, whose eigenvalues
    # below eps ||F|| are rounding: clamped to 1e-300, a std of 1e150): the exact path
    if dense or F.shape[0] <= 3 * _WEAK_K + 10:
        var_free = spd_inverse_diagonal(F.toarray())
        if var_free is None:  # F too ill-conditioned for Cholesky: SVD of W J, unsquared
            _, s, Vt = np.linalg.svd(Jw.toarray(), full_matrices=False)
            with np.errstate(divide="ignore", over="ignore"):
                var_free = np.sum((Vt / s[:, None]) ** 2, axis=0)
        truncated = False
    else:
        scale = F.diagonal().max()
        shift = 1e-14 * scale
        fac = ShiftedLDL(F, shift)
        lam, U = smallest_eigenpairs(F, fac, shift, min(_WEAK_K, F.shape[0] - 1), 1e-4)
        lam = np.maximum(lam, 1e-300)
        var_free = (U ** 2) @ (1.0 / lam)
        truncated = bool(1.0 / lam[-1] > weak_std ** 2)
    var = np.zeros(2 * N)
    var[free] = var_free
    std = np.sqrt(var[:N] + var[N:])
    weak = np.flatnonzero(std > weak_std)
    weak = weak[np.argsort(-std[weak])]
    return weak, std[weak], truncated


# ---------------------------------------------------------------------------- front door
def _estimator_parts(est, measurements, model, reference):
    """``(net, layout, model, reference, fixed)`` of an :class:`pmuse_opt.Estimator`,
    duck-typed (this module sits below :mod:`pmuse_opt.estimator`): ``fixed`` are the
    coordinates its caller fixed (``Estimator(..., fixed=...)``), validated later."""
    for name, given in (("measurements", measurements), ("model", model)):
        if given is not None:
            raise ObservabilityError(f"`{name}` must be omitted when the first argument is an "
                                     f"Estimator (its layout and model are used); got "
                                     f"{type(given).__name__}")
    own = est.reference
    if not (reference is own or (isinstance(reference, str) and reference in ("auto", own))):
        raise ObservabilityError(f"`reference` must be left at 'auto' or be the Estimator's "
                                 f"({own!r}); got {reference!r}")
    return est.net, est.layout, est.model, own, getattr(est, "_user_fixed", ())


def check_observability(net, measurements: MeasurementSet | None = None, *, x0="flat",
                        reference="auto", model=None, method: str = "auto",
                        null_rtol: float = 1e-6,
                        touch_tol: float = 1e-10, crit_tol: float = 1e-10,
                        weak_std: float | None = 0.05, cond_rtol: float = 1e-6) -> ObservabilityReport:
    r"""Which buses ``measurements`` determine at ``x0``, islands, critical and weak parts.

    Parameters
    ----------
    net : Network or Estimator
        The network, or a :class:`pmuse_opt.Estimator`: its network, layout, model, reference
        and ``fixed`` coordinates (removed as the slack's ``v_im``) are used; then omit
        ``measurements`` and ``model`` and leave ``reference`` at ``"auto"`` (or its own).
    measurements : MeasurementSet
        The meters (omitted with an Estimator).
    x0 : "flat" or array_like
        Where the Jacobian is taken: ``"flat"`` (``net.flat_state()``, where ``estimate``
        starts), a state of length 2N or N complex voltages; with the slack's ``v_im``
        fixed, rotated first so that the slack's angle is 0, as ``estimate`` rotates it.
    reference : "auto", "slack" or None
        As in :func:`pmuse_opt.estimate` (module docstring); ``None`` fixes nothing (then
        a SCADA-only set has the rotation as a null direction).
    model : QuadraticModel, optional
        ``build_model(net, measurements)`` if already built.
    method : "auto", "dense" or "sparse"
        ``"auto"``: the topological rule where exact, else dense SVD for at most
        :data:`DENSE_MAX_COLUMNS` touched columns, else sparse.
    null_rtol : float
        A singular value of ``Jn`` ``<= null_rtol * sqrt(scale)`` is zero.
    touch_tol : float
        A bus is unobservable when its diagonal of the null-space projector
        (``P_xx + P_yy``) exceeds this.
    crit_tol : float
        A measurement is critical when ``1 - h_ii <= crit_tol``.
    weak_std : float or None
        Cramér–Rao standard deviation (p.u.) above which an observable bus is weak;
        ``None`` skips the Cramér–Rao analysis (one factorization and Lanczos run less).
    cond_rtol : float
        Sparse path: ``G_RR`` is well conditioned when its smallest eigenvalue exceeds
        ``cond_rtol * scale`` (step 2 of the module docstring; ``X`` good to ``eps / cond_rtol``).

    Returns
    -------
    ObservabilityReport

    Raises
    ------
    ObservabilityError
        On an invalid argument (naming it).
    """
    user = ()
    if all(hasattr(net, a) for a in ("net", "layout", "model", "plan", "reference")):
        net, measurements, model, reference, user = _estimator_parts(
            net, measurements, model, reference)
    x, fix, ref = _check_inputs(net, measurements, x0, reference)
    fixed = np.zeros(0, dtype=np.int64)
    if len(user):
        try:
            fixed = np.asarray(user)
        except Exception:  # noqa: BLE001 - ragged input
            fixed = np.zeros((0, 0))
        if (fixed.ndim != 1 or fixed.dtype.kind not in "iu" or fixed.min() < 0
                or fixed.max() >= 2 * net.n_bus):
            raise ObservabilityError(f"the Estimator's `fixed` coordinates must be state "
                                     f"indices in 0..{2 * net.n_bus - 1}; got {user!r}")
        ref += f"; coordinates {sorted(set(fixed.tolist()))} fixed by the caller"
    if not (isinstance(method, str) and method in ("auto", "dense", "sparse")):
        raise ObservabilityError(f"`method` must be 'auto', 'dense' or 'sparse'; got {method!r}")
    # relative tolerances lie in (0, 1): at 1 or above every singular value would be "zero"
    # (null_rtol), no bus unobservable (touch_tol) or every measurement critical (crit_tol)
    for name, val in (("null_rtol", null_rtol), ("touch_tol", touch_tol),
                      ("crit_tol", crit_tol), ("cond_rtol", cond_rtol)):
        _check_number(name, val, 1.0)
    if weak_std is not None:
        _check_number("weak_std", weak_std, np.inf)
    N = net.n_bus
    if model is None:
        model = build_model(net, measurements)
    elif not isinstance(model, QuadraticModel):
        raise ObservabilityError(f"`model` must be a QuadraticModel (build_model(net, "
                                 f"measurements)); got {type(model).__name__}")
    elif model.n != 2 * N or model.m != len(measurements):
        raise ObservabilityError(f"`model` has n = {model.n}, m = {model.m}; the network and "
                                 f"measurements need n = {2 * N}, m = {len(measurements)}")
    free = _free_columns(net, fix, fixed)
    J = model.jacobian(np.append(x, 1.0), free).tocsr()
    J.eliminate_zeros()
    m, n = J.shape
    # the rank tests on each meter's own row: removing a pair's first row leaves the
    # second's marginal (MeasurementSet.subset), not its whitened row, which holds the first
    Jn, rn = _row_normalised(_unwhitened(J, measurements))
    colnnz = np.diff(Jn.tocsc().indptr)
    touched = np.flatnonzero(colnnz > 0)
    Jt = Jn[:, touched].tocsr()
    scale = float(Jt.multiply(Jt).sum(axis=0).max()) if touched.size else 1.0
    topo = method == "auto" and _pmu_rule_applies(net, measurements)
    dense_path = method == "dense" or (method == "auto" and not topo
                                      and touched.size <= DENSE_MAX_COLUMNS
                                      and m * touched.size <= 2e7)
    if touched.size == 0:
        null, sv, gap = np.zeros((0, 0)), np.zeros(0), np.ones(m)
        used = "topological"
    elif dense_path:
        null, sv, gap = _dense_numerics(Jt, null_rtol * np.sqrt(scale))
        used = "dense"
    else:
        null, sv, gap = _sparse_numerics(Jt, null_rtol ** 2 * scale, scale, cond_rtol, topo)
        used = "topological" if topo else "sparse"
    # null space in full coordinates: untouched free columns are unit vectors
    embed = sp.csc_matrix((np.ones(n), (free, np.arange(n))), shape=(2 * N, n))
    null_space = sp.hstack([embed[:, touched] @ sp.csc_matrix(null), embed[:, colnnz == 0]],
                           format="csc")
    deficiency = null_space.shape[1]
    proj = np.asarray(null_space.power(2).sum(axis=1)).ravel()
    unobs_mask = proj[:N] + proj[N:] > touch_tol
    critical = np.flatnonzero((gap <= crit_tol) & (rn > 0))
    weak, weak_sd, truncated = np.zeros(0, dtype=np.int64), np.zeros(0), False
    if deficiency == 0 and n > 0 and weak_std is not None:
        weak, weak_sd, truncated = _weak_analysis(J, measurements.sigma, free, N, weak_std,
                                                  used == "dense")
    weak_buses = net.bus_ids[weak]
    status = ("unobservable" if deficiency else
              "weakly observable" if weak_buses.size else "observable")
    return ObservabilityReport(
        status=status, observable=deficiency == 0, deficiency=int(deficiency),
        unobservable_buses=net.bus_ids[unobs_mask].copy(),
        islands=_islands(net, ~unobs_mask), critical=critical,
        critical_labels=tuple(measurements.describe(int(i)) for i in critical),
        redundancy=m / max(n, 1), weak_buses=weak_buses, weak_std=weak_sd,
        weak_truncated=truncated,
        # an untouched free column is a null direction: its singular value 0 is listed too
        smallest_singular_values=np.sort(np.concatenate([np.zeros(int(np.sum(colnnz == 0))),
                                                         sv])),
        null_space=null_space,
        n_measurements=m, n_state=n, reference=ref, method=used, case=net.name)


def _free_indices(free, n: int) -> np.ndarray:
    """``free`` as state coordinates (integers; integral floats allowed) for
    :meth:`QuadraticModel._check_free`, which checks their range; a boolean mask (it would
    be read as the indices 0 and 1) or a fraction is refused with ObservabilityError."""
    what = f"`free` must hold state coordinates in 0..{n - 1}"
    try:
        arr = np.asarray(free)
    except Exception:  # noqa: BLE001 - ragged input
        raise ObservabilityError(f"{what}; got {type(free).__name__}") from None
    if arr.dtype.kind == "b":
        raise ObservabilityError(f"{what}, not a boolean mask (pass np.flatnonzero(mask)); "
                                 f"got {free!r:.60}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr) & (arr == np.round(arr)) & (np.abs(arr) < 2.0 ** 62)):
            raise ObservabilityError(f"{what} (integers); got {free!r:.60}")
        return arr.astype(np.int64)
    if arr.dtype.kind == "O":
        try:
            return arr.astype(np.int64)
        except (OverflowError, TypeError, ValueError):  # 10**400, text, None
            raise ObservabilityError(f"{what}; got {free!r:.60}") from None
    return arr


def observable_by_inertia(model, x0, free=None, *, cond_rtol: float = 1e-6,
                          weights=None, plan=None) -> bool:
    r"""A sufficient test of observability: one factorization, no eigenvalue iteration.

    True means

    .. math:: \lambda_{\min}(J_n^T J_n) > \mathrm{cond\_rtol} \cdot \mathrm{scale}

    for the row-normalised Jacobian ``J_n`` at ``x0`` on the columns ``free``, ``scale`` its
    largest squared column norm (then :func:`check_observability` finds no null direction):
    the ``L D L^T`` factor of ``G - tau I``, ``tau = cond_rtol * scale``, has only positive
    pivots (Sylvester's law of inertia; Cholesky where the solvers go dense,
    :func:`pmuse_opt.linalg.use_dense`).  False means "not shown": run
    :func:`check_observability`.  The symbolic analysis goes into ``plan`` (a
    :class:`pmuse_opt.solvers.SolvePlan` of ``model``, default a private one) for the next
    solve.  ``weights`` (positive, one per measurement) do not change the answer (the
    normalisation undoes them, up to rounding); with the next solve's weights the plan hands
    this Jacobian at ``x0`` to that solve (:meth:`~pmuse_opt.solvers.SolvePlan.hand_over`).

    Raises
    ------
    ObservabilityError
        ``model`` not a QuadraticModel, ``x0`` not ``model.n`` finite numbers, ``free``
        (integer state coordinates, not a boolean mask), ``weights`` or ``plan`` not of
        ``model``, ``cond_rtol`` not positive; named.
    """
    _check_number("cond_rtol", cond_rtol, np.inf)
    if not isinstance(model, QuadraticModel):
        raise ObservabilityError(f"`model` must be a QuadraticModel; got {type(model).__name__}")
    if plan is not None and not isinstance(plan, SolvePlan):
        raise ObservabilityError(f"`plan` must be a pmuse_opt.solvers.SolvePlan; got "
                                 f"{type(plan).__name__}")
    try:
        if plan is not None:
            plan.check(model)
        weights = None if weights is None else model.check_weights(weights)
        z = model.homogenise(x0)
        bad = np.flatnonzero(~np.isfinite(z))
        if bad.size:  # the Jacobian at a non-finite point says nothing ("not shown")
            raise ObservabilityError(f"`x0` must be finite; entry {int(bad[0])} is "
                                     f"{z[bad[0]]}")
        if free is not None:
            free = model._check_free(_free_indices(free, model.n))
    except OverflowError:  # inf or an int beyond int64 among `free`
        raise ObservabilityError(f"`free` must hold state coordinates in 0..{model.n - 1}; "
                                 f"got {free!r:.60}") from None
    except (ModelError, TypeError, ValueError) as exc:  # SolverError is a ValueError
        # the model's checks name its own argument `x`: here it is `x0`
        raise ObservabilityError(str(exc).replace("`x` ", "`x0` ", 1)) from None
    dense = use_dense(model.m, model.n if free is None else free.size)  # the solvers' rule
    J = model._jacobian_shared(z, free, weights)
    if plan is not None and not dense and weights is not None:
        plan.hand_over(z, free, weights, J)
    if J.nnz == 0:
        return False
    with np.errstate(over="ignore"):  # a row norm beyond float64: d = 0 ("not shown")
        rn2 = sp.csr_matrix((J.data ** 2, J.indices, J.indptr), shape=J.shape) @ np.ones(J.shape[1])
    d = np.where(rn2 > 0, 1.0 / np.where(rn2 > 0, rn2, 1.0), 0.0)
    if dense:
        Jd = J.toarray()
        G = Jd.T @ (d[:, None] * Jd)
        scale = float(np.max(np.diag(G)))
        if not scale > 0:
            return False
        try:
            np.linalg.cholesky(G - cond_rtol * scale * np.eye(G.shape[0]))
        except np.linalg.LinAlgError:
            return False
        return True
    normal = (SolvePlan(model) if plan is None else plan).normal(free)
    if normal.plan is None:
        normal.prepare(J)
    if not normal.plan.matches(J):
        return False
    u = normal.plan.values(J.data, d)
    scale = float(u[normal.plan.diag].max())
    if not scale > 0:
        return False
    return normal.positive_definite(u, -cond_rtol * scale)


# ---------------------------------------------------------------------------- restoration
def _candidate_set(net, candidates, sigma) -> MeasurementSet:
    """The candidates of :func:`restore_observability` (``candidates`` already checked):
    ``(PG - PD) / baseMVA`` and ``(QG - QD) / baseMVA`` per bus over in-service generators
    (the injection ``V conj(Ybus V)`` of :mod:`pmuse_opt.measurements`: the bus shunts are in
    ``Ybus``, so their power is not part of it, as in MATPOWER's ``Sbus``) and
    ``vm2 = VM^2`` from the case tables."""
    if isinstance(candidates, MeasurementSet):
        return candidates
    names = {"injections": ("p_inj", "q_inj"), "vm2": ("vm2",),
             "all": ("p_inj", "q_inj", "vm2")}
    bus, gen = np.asarray(net.ppc["bus"]), np.asarray(net.ppc["gen"])
    row = {int(b): r for r, b in enumerate(bus[:, 0].astype(np.int64))}
    r = np.array([row[int(b)] for b in net.bus_ids])
    p, q = -bus[r, 2], -bus[r, 3]  # shunts are in Ybus: not part of the injection
    on = gen[:, 7] > 0
    pos = net.bus_positions(gen[on, 0].astype(np.int64))
    np.add.at(p, pos, gen[on, 1])
    np.add.at(q, pos, gen[on, 2])
    vals = {"p_inj": p / net.base_mva, "q_inj": q / net.base_mva, "vm2": bus[r, 7] ** 2}
    recs = [{"kind": k, "bus": int(b), "value": float(vals[k][i]), "sigma": float(sigma),
             "source": "pseudo"}
            for k in names[candidates] for i, b in enumerate(net.bus_ids)]
    return MeasurementSet.from_records(recs)


def restore_observability(net, measurements: MeasurementSet, *, candidates="injections",
                          sigma: float = 1.0, x0="flat", reference="auto",
                          **check_options) -> RestorationResult:
    r"""A minimal set of pseudo-measurements that makes ``measurements`` observable.

    Parameters
    ----------
    net : Network
    measurements : MeasurementSet
    candidates : "injections", "vm2", "all" or MeasurementSet
        Where pseudo-measurements may be placed: P and Q injections at every bus
        (``"injections"``, values scheduled from the case tables: generation minus load;
        the bus shunts are in ``Ybus``, so a bus with only a shunt gets 0), squared magnitudes (``"vm2"``, the case's VM
        squared), both (``"all"``), or an explicit set of candidates with their values
        (forecasts, say).
    sigma : float
        Standard deviation (p.u.) recorded with named candidates: only the uncertainty
        attached to the restored part (the estimate fits a critical set exactly).
    x0, reference, **check_options
        As in :func:`check_observability` (a ``model`` is that of ``measurements``: the
        check of the restored set builds its own).

    Returns
    -------
    RestorationResult
        ``added`` has ``before.deficiency`` rows when the candidates suffice (no set can
        have fewer); otherwise as many as help, and ``report`` states what remains.
    """
    if not (_is_number(sigma) and SIGMA_MIN <= sigma <= SIGMA_MAX):  # exact int compare
        raise ObservabilityError(f"`sigma` must be a positive number in [{SIGMA_MIN:.4g}, "
                                 f"{SIGMA_MAX:.4g}] (1/sigma^2 a normal float64); got {sigma!r}")
    allowed = {"model", "method", "null_rtol", "touch_tol", "crit_tol", "weak_std", "cond_rtol"}
    unknown = sorted(set(check_options) - allowed)
    if unknown:
        raise ObservabilityError(f"restore_observability does not take option(s) {unknown}; "
                                 f"it passes on those of check_observability: {sorted(allowed)}")
    if not isinstance(candidates, MeasurementSet) and not (
            isinstance(candidates, str) and candidates in ("injections", "vm2", "all")):
        raise ObservabilityError(f"`candidates` must be 'injections', 'vm2', 'all' or a "
                                 f"MeasurementSet; got {candidates!r}")
    before = check_observability(net, measurements, x0=x0, reference=reference,
                                 **check_options)
    unchanged = RestorationResult(measurements=measurements, added=None, report=before,
                                  before=before)
    if before.observable:
        return unchanged
    cand = _candidate_set(net, candidates, sigma)
    if cand.has_phasor and not measurements.has_phasor and reference == "auto":
        raise ObservabilityError("phasor candidates would change the reference of a set "
                                 "without phasors; pass reference=None or other candidates")
    added = _restoring_rows(net, measurements, cand, before, x0, reference)
    if added is None:
        return unchanged
    restored = MeasurementSet.concat([measurements, added])
    # a `model` given is the original set's: the restored set has rows more
    after = {k: v for k, v in check_options.items() if k != "model"}
    report = check_observability(net, restored, x0=x0, reference=reference, **after)
    return RestorationResult(measurements=restored, added=added, report=report, before=before)


def _restoring_rows(net, measurements: MeasurementSet, cand: MeasurementSet, before,
                    x0="flat", reference="auto") -> MeasurementSet | None:
    """restore_observability's choice: the candidates ``cand`` (at most
    ``before.deficiency`` of them) whose rows span most of ``before``'s null space (its
    verdict of ``measurements``, also one with coordinates an Estimator fixes: zero rows
    there), or None where none adds anything."""
    x, fix, _ = _check_inputs(net, measurements, x0, reference)
    free = _free_columns(net, fix)
    Cn = _row_normalised(build_model(net, cand).jacobian(np.append(x, 1.0), free).tocsr())[0]
    Nb = before.null_space[free]  # orthonormal null basis over the free coordinates
    P = np.asarray((Cn @ Nb).todense())  # candidates x deficiency
    d = before.deficiency
    _, R, piv = sla.qr(P.T, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    # unit rows times an orthonormal basis: |R_jj| <= 1, and a pivot of rounding size is a
    # candidate that adds nothing (relative to the largest, it was taken when none helps)
    ok = int(np.sum(diag > 1e-6))
    chosen = np.sort(piv[:min(ok, d)])
    return cand.subset(chosen) if chosen.size else None


def rank_deficiency(A, rtol: float = 1e-9) -> int | None:
    """Number of numerically zero singular values of the sparse ``A`` (m x n).

    The rows are normalised first (a precise meter is not a rank deficiency).  Dense SVD
    (singular values below ``rtol * s_max``) for ``n <= 600``; otherwise the number of
    pivots of SuperLU's factorization of ``A^T A`` below ``1e-13`` times the largest (an
    estimate; None if the factorization breaks down).

    Raises
    ------
    ObservabilityError
        ``A`` not a non-empty, finite, real (or boolean) 2-D matrix (dense or scipy.sparse), or
        ``rtol`` not in (0, 1); named.
    """
    _check_number("rtol", rtol, 1.0)
    if not sp.issparse(A):
        try:
            A = np.asarray(A)
        except Exception:  # noqa: BLE001 - ragged input
            raise ObservabilityError(f"`A` must be a 2-D matrix of real numbers; got "
                                     f"{type(A).__name__}") from None
    if A.ndim != 2 or A.dtype.kind not in "biuf":  # a boolean pattern is 0/1
        raise ObservabilityError(f"`A` must be a 2-D matrix of real numbers (dense or "
                                 f"scipy.sparse); got {type(A).__name__} of dtype {A.dtype}, "
                                 f"shape {A.shape}")
    if 0 in A.shape:
        raise ObservabilityError(f"`A` must have at least one row and one column; got shape "
                                 f"{A.shape}")
    A = sp.csr_matrix(A, dtype=float)
    if not np.all(np.isfinite(A.data)):
        raise ObservabilityError("`A` must be finite; it holds a NaN or an infinity")
    A = _row_normalised(A)[0]
    r = numerical_rank(A, rtol, dense_limit=600, pivot_rtol=1e-13)
    return None if r is None else A.shape[1] - r
