r"""Optimal PMU placement: the integer programme of Xu and Abur, with zero-injection buses.

A PMU at bus ``k`` measures ``V_k`` and the currents of every in-service branch at ``k``,
so it observes ``k`` and its neighbours: with ``A`` the bus incidence matrix plus the
identity and ``x_k in {0, 1}`` (B. Xu, A. Abur, "Observability analysis and measurement
placement for systems with PMUs", IEEE PSCE 2004)

.. math::  \min \sum_k x_k \quad \text{s.t.} \quad A x \ge 1.

Zero-injection buses
--------------------
At a zero-injection bus ``z`` Kirchhoff's law ``sum_{j in N[z]} Y_zj V_j = 0`` is one more
(complex, linear) equation over the closed neighbourhood ``N[z]``.  Baldwin's rules use
it for one unknown at a time (a zero-injection bus whose neighbourhood is observed but
for one bus observes that bus).  The exact condition is algebraic: the buses ``U`` that
no PMU covers are determined iff the equations of the zero-injection buses have full
column rank on ``U``; for generic admittances that holds iff ``U`` can be *matched* to
distinct zero-injection buses ``z`` with ``u in N[z]`` (a matching gives a square
subsystem with a nonzero diagonal, generically nonsingular; without one the subsystem is
structurally singular).  This contains Baldwin's rules (a chain of single-unknown steps
is a matching) and also uses equations jointly.  The MILP, with ``w_{z,k} in {0, 1}`` for
``k in N[z]`` ("equation ``z`` determines bus ``k``"):

.. math::  \sum_{j \in N[k]} x_j + \sum_{z:\, k \in N[z]} w_{z,k} \ge 1 \;\forall k, \qquad
           \sum_{k \in N[z]} w_{z,k} \le 1 \;\forall z.

With a ``budget`` not every bus can be observed, and a zero-injection equation determines
a bus only if every other bus of its neighbourhood is determined as well (otherwise it
ties the bus to an undetermined one).  The programme then maximises ``sum_k y_k`` over
``y_k in {0, 1}`` ("bus ``k`` is observed") with

.. math::  y_k \le \sum_{j \in N[k]} x_j + \sum_{z:\, k \in N[z]} w_{z,k}, \qquad
           \sum_{k \in N[z]} w_{z,k} \le y_j \;\forall z,\ j \in N[z],

so the equations used are square on the buses they determine, over buses all observed
(the first programme is the case ``y = 1``).  The buses reported as observed are not read
off ``y`` but recomputed from the PMUs found (:func:`observed_buses`): the buses at or
next to a PMU and the unknowns that the zero-injection equations, with the network's
admittances, determine (no component in their null space), which is what
:func:`~pmuse_opt.observability.check_observability` finds with those PMUs and
``p_inj = q_inj = 0`` at the zero-injection buses (``tests/test_placement.py``).  Where
equal admittances make the matched equations singular (identical lines from two
zero-injection buses to the same two unknowns), the PMUs found observe fewer buses than
the programme counted: that set and its subsets are cut off (at least one PMU elsewhere;
with a budget, at most the buses they observe) and the programme is solved again.  The
matching can also miss what equal admittances add (equations that combine), so on such
layouts the count is an upper bound, the observed buses exact
(``tests/test_placement_equal_admittances.py``).

It is solved by HiGHS through :func:`scipy.optimize.milp`.  Which buses count as zero
injection: ``zero_injection=True`` takes every bus without load (PD = QD = 0) and without
an in-service generator; a bus shunt is part of ``Ybus``, so such a bus has zero injection
even with a shunt.  ``zero_injection="no-shunt"`` also requires GS = BS = 0 (the
convention of many papers).  ``tests/test_placement.py`` asserts which gives which optimum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse.csgraph import connected_components, maximum_bipartite_matching

from .errors import ObservabilityError
from .measurements import MeasurementSet, float_or_inf

__all__ = ["Placement", "place_pmus", "observed_buses", "zero_injection_buses"]


@dataclass(frozen=True)
class Placement:
    """An optimal PMU placement.

    Attributes
    ----------
    buses : ndarray of int
        External ids of all PMU buses (existing ones included), sorted.
    new : ndarray of int
        The PMUs the programme added (``buses`` minus ``existing``).
    existing : ndarray of int
    zero_injection : ndarray of int
        Zero-injection buses the programme could use (every one ``zero_injection`` selects,
        whether or not a constraint of it binds).
    observed : ndarray of int
        Buses observed by the placement (all buses unless ``budget`` binds):
        :func:`observed_buses` of ``buses`` with ``zero_injection``.
    optimal : bool
        HiGHS proved the programme optimal (with equal admittances the least count can be
        lower: module docstring).
    message : str
        HiGHS's status message.
    """

    buses: np.ndarray
    new: np.ndarray
    existing: np.ndarray
    zero_injection: np.ndarray
    observed: np.ndarray
    optimal: bool
    message: str
    case: str = ""
    n_bus: int = 0

    @property
    def count(self) -> int:
        """Number of PMUs (existing included)."""
        return int(self.buses.size)

    def render(self) -> str:
        """A summary (what ``pmuse place-pmus`` prints)."""
        lines = [f"{self.case}: {self.count} PMUs ({self.new.size} new, "
                 f"{self.existing.size} existing), {len(self.zero_injection)} zero-injection "
                 f"buses considered, {self.observed.size}/{self.n_bus} buses observed"
                 + ("" if self.optimal else f" (not proven optimal: {self.message})"),
                 "PMU buses: " + ", ".join(str(b) for b in self.buses)]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.render()


def zero_injection_buses(net, *, shunts_count: bool = True) -> np.ndarray:
    """External ids of the buses without load and without an in-service generator.

    ``shunts_count=False`` also drops buses with a shunt (GS or BS nonzero);
    :meth:`Network.buses_without_injection` holds the rule.
    """
    _check_net(net)
    if not isinstance(shunts_count, (bool, np.bool_)):
        raise ObservabilityError(f"`shunts_count` must be True or False; got {shunts_count!r}")
    return net.buses_without_injection(shunts_count=bool(shunts_count))


def _closed_neighbourhood(net) -> sp.csr_matrix:
    N = net.n_bus
    ok = net.branch_in_service & (net.branch_from >= 0) & (net.branch_to >= 0)
    f, t = net.branch_from[ok], net.branch_to[ok]
    A = sp.coo_matrix((np.ones(2 * f.size), (np.r_[f, t], np.r_[t, f])), shape=(N, N))
    A = (A.tocsr() + sp.identity(N, format="csr"))
    A.data[:] = 1.0
    return A.tocsr()


def _bus_ids(net, values, name: str, what: str) -> np.ndarray:
    """Sorted unique external bus ids from a sequence of integers (not bools, not strings)."""
    if isinstance(values, (str, bytes)) or not np.iterable(values):
        raise ObservabilityError(f"`{name}` must be a sequence of bus ids; got {values!r}")
    items = list(values.tolist() if isinstance(values, np.ndarray) else values)
    for v in items:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, Integral):
            raise ObservabilityError(f"`{name}` must hold integer bus ids; got {v!r} in "
                                     f"{values!r}")
        if abs(int(v)) >= 2 ** 63:  # np.asarray(..., int64) would raise OverflowError
            raise ObservabilityError(f"`{name}`: {v!r} is not a bus of {net.name}")
    ids = np.unique(np.asarray([int(v) for v in items], dtype=np.int64))
    try:
        net.bus_positions(ids, what=what)
    except ValueError as exc:
        raise ObservabilityError(str(exc)) from None
    return ids


def _existing_buses(net, existing) -> np.ndarray:
    if existing is None:
        return np.zeros(0, dtype=np.int64)
    if isinstance(existing, MeasurementSet):
        k = existing.kind
        re, im = set(existing.bus[k == "v_re"].tolist()), set(existing.bus[k == "v_im"].tolist())
        ids = np.array(sorted(re & im), dtype=np.int64)
        try:
            net.bus_positions(ids, what="existing PMU bus")
        except ValueError as exc:
            raise ObservabilityError(str(exc)) from None
        return ids
    if isinstance(existing, (str, bytes)) or not np.iterable(existing):
        raise ObservabilityError(f"`existing` must be bus ids or a MeasurementSet; got "
                                 f"{existing!r}")
    return _bus_ids(net, existing, "existing", "existing PMU bus")


def _zero_injection(net, zero_injection) -> np.ndarray:
    if zero_injection is True:
        return zero_injection_buses(net)
    if zero_injection is False or zero_injection is None:
        return np.zeros(0, dtype=np.int64)
    if isinstance(zero_injection, str):
        if zero_injection != "no-shunt":
            raise ObservabilityError(f"`zero_injection` must be True, False, 'no-shunt' or bus "
                                     f"ids; got {zero_injection!r}")
        return zero_injection_buses(net, shunts_count=False)
    if not np.iterable(zero_injection) or isinstance(zero_injection, bytes):
        raise ObservabilityError(f"`zero_injection` must be True, False, 'no-shunt' or bus "
                                 f"ids; got {zero_injection!r}")
    return _bus_ids(net, zero_injection, "zero_injection", "zero-injection bus")


#: the largest block (equations x unknowns) of zero-injection equations decided by a dense
#: SVD in :func:`_determined`; a larger one (few PMUs on a large case) takes the structural
#: (generic-admittance) answer of :func:`_structurally_under`
DENSE_BLOCK_MAX = 4_000_000


def _structurally_under(E) -> np.ndarray:
    """Mask of the unknowns (columns of the pattern ``E``, equations x unknowns) in the
    under-determined block of its Dulmage-Mendelsohn decomposition: with a maximum matching
    (Hopcroft-Karp), those an alternating path reaches from an unmatched unknown.  The rank
    test for generic admittances, sparse."""
    E = sp.csr_matrix(E != 0, dtype=np.int8)
    match_col = maximum_bipartite_matching(E, perm_type="row")   # row of each unknown
    Ec = E.tocsc()
    under = match_col < 0
    stack = list(np.flatnonzero(under))
    seen_row = np.zeros(E.shape[0], dtype=bool)
    row_match = np.full(E.shape[0], -1, dtype=np.int64)
    row_match[match_col[match_col >= 0]] = np.flatnonzero(match_col >= 0)
    while stack:
        c = stack.pop()
        for r in Ec.indices[Ec.indptr[c]: Ec.indptr[c + 1]]:
            if seen_row[r]:
                continue
            seen_row[r] = True
            c2 = row_match[r]        # >= 0: else the matching would not be maximum
            if c2 >= 0 and not under[c2]:
                under[c2] = True
                stack.append(c2)
    return under


def _determined(net, pmu_pos: np.ndarray, zi_pos: np.ndarray) -> np.ndarray:
    r"""Mask of the buses determined by PMUs at ``pmu_pos`` and the ZI equations ``zi_pos``.

    Covered: ``(A x)_k > 0``.  The uncovered buses ``U`` enter the equations
    ``sum_{j in N[z] cap U} Y_zj V_j = (known)`` of the zero-injection buses ``z``.  An
    unknown is determined iff it has no component in the null space of these admittances
    ``Ybus[Z, U]`` (rows normalised; a singular value ``<= 1e-6`` times the largest is zero,
    a component ``|n|^2 > 1e-10`` counts), found by a dense SVD per connected block of the
    pattern (beyond :data:`DENSE_BLOCK_MAX` entries, the structural answer).  The matching
    of the programme is the generic form of this rank test; equal admittances (identical
    lines from two zero-injection buses to the same two unknowns) can make it fail either
    way, and the numbers decide.
    """
    N = net.n_bus
    A = _closed_neighbourhood(net)
    x = np.zeros(N)
    x[pmu_pos] = 1.0
    covered = (A @ x) > 0
    U = np.flatnonzero(~covered)
    if U.size == 0 or zi_pos.size == 0:
        return covered
    Yb = net.Ybus[zi_pos][:, U].tocsr()  # equations x unknowns
    Yb.eliminate_zeros()
    nr = Yb.shape[0]
    pattern = sp.bmat([[None, Yb != 0], [(Yb != 0).T, None]], format="csr")
    _, label = connected_components(pattern, directed=False)
    under = np.ones(U.size, dtype=bool)
    for g in np.unique(label[nr:]):
        r = np.flatnonzero(label[:nr] == g)
        c = np.flatnonzero(label[nr:] == g)
        if r.size == 0:  # an unknown in no equation
            continue
        if r.size * c.size > DENSE_BLOCK_MAX:  # a dense SVD too large: the generic answer
            under[c] = _structurally_under(Yb[r][:, c])
            continue
        B = Yb[r][:, c].toarray()
        B = B / np.linalg.norm(B, axis=1)[:, None]
        # the null-space component of each unknown as 1 - its row-space one (the columns of
        # a full Vh are unit vectors): the thin SVD, without Vh's c x c (a block of few
        # equations on many unknowns, 2 x 3001 complex: 217 MB)
        _, sv, Vh = np.linalg.svd(B, full_matrices=False)
        row = Vh[:int(np.sum(sv > 1e-6 * sv[0]))]
        under[c] = 1.0 - np.sum(np.abs(row) ** 2, axis=0) > 1e-10
    out = covered.copy()
    out[U[~under]] = True
    return out


def observed_buses(net, pmus, *, zero_injection=()) -> np.ndarray:
    """External ids of the buses that PMUs at ``pmus`` and zero injections determine.

    A bus is observed if a PMU is at it or at a neighbour (in-service branch), or if the
    equations ``sum_{j in N[z]} Y_zj V_j = 0`` of the zero-injection buses determine it:
    it has no component in the null space of their admittances over the buses no PMU
    covers (dense SVD per connected block; with generic admittances the structural
    Dulmage-Mendelsohn answer, not with equal ones).  This is the
    set that :func:`pmuse_opt.observability.check_observability` finds observable for the
    PMU phasors of ``pmus`` plus ``p_inj = q_inj = 0`` at the zero-injection buses, and the
    set :attr:`Placement.observed` reports.

    Parameters
    ----------
    net : Network
    pmus : sequence of int
        External ids of the PMU buses.
    zero_injection : bool, "no-shunt" or sequence of int
        As in :func:`place_pmus` (default: none).

    Returns
    -------
    ndarray of int
        Sorted external ids.
    """
    _check_net(net)
    ids = _bus_ids(net, pmus, "pmus", "PMU bus")
    zi = _zero_injection(net, zero_injection)
    mask = _determined(net, net.bus_positions(ids).astype(np.int64),
                       net.bus_positions(zi).astype(np.int64))
    return np.sort(net.bus_ids[mask])


def _check_net(net) -> None:
    for attr in ("bus_ids", "branch_from", "branch_to", "branch_in_service", "bus_positions"):
        if not hasattr(net, attr):
            raise ObservabilityError(f"`net` must be a Network (pmuse_opt.load_case); got "
                                     f"{type(net).__name__}")


def place_pmus(net, *, zero_injection=True, existing=None, budget: int | None = None,
               time_limit: float = 60.0) -> Placement:
    r"""Minimum number of PMUs that observe every bus (Xu–Abur ILP, exact MILP with ZI).

    Parameters
    ----------
    net : Network
    zero_injection : bool, "no-shunt" or sequence of int
        ``True``: zero-injection buses by :func:`zero_injection_buses` (shunt buses count);
        ``"no-shunt"``: without the buses that have a shunt; ``False``: none; or the bus ids.
    existing : sequence of int or MeasurementSet, optional
        PMUs already installed (for a MeasurementSet: the buses with both ``v_re`` and
        ``v_im``); they are kept and counted.
    budget : int, optional
        At most this many *new* PMUs (a non-negative integer; ``0`` evaluates ``existing``
        alone): then the programme maximises the number of observed buses (ties broken by
        fewer PMUs), with a zero-injection equation used only where its whole neighbourhood
        is observed (module docstring).
    time_limit : float
        HiGHS time limit in seconds (positive).

    Returns
    -------
    Placement
        ``observed`` is :func:`observed_buses` of the PMUs found, not the programme's ``y``.

    Raises
    ------
    ObservabilityError
        For a ``net`` that is not a Network, an unknown or non-integer bus id, a ``budget``
        that is negative, not an integer or a bool, a non-positive ``time_limit``, or when
        HiGHS finds no placement.
    """
    _check_net(net)
    N = net.n_bus
    zi = _zero_injection(net, zero_injection)
    if budget is not None and (isinstance(budget, (bool, np.bool_))
                               or not isinstance(budget, Integral) or budget < 0):
        raise ObservabilityError(f"`budget` must be a non-negative integer (or None); got "
                                 f"{budget!r}")
    if isinstance(time_limit, (bool, np.bool_)) or not isinstance(time_limit, Real) \
            or not 0 < float_or_inf(time_limit):  # NaN fails
        raise ObservabilityError(f"`time_limit` must be a positive number of seconds; got "
                                 f"{time_limit!r:.60}")
    time_limit = float_or_inf(time_limit)  # an int beyond float64 (10**400) is no limit, as inf
    ex = _existing_buses(net, existing)
    A = _closed_neighbourhood(net)
    zpos = net.bus_positions(zi).astype(np.int64) if zi.size else np.zeros(0, dtype=np.int64)
    # w variables: one per (z, k in N[z])
    Az = A[zpos].tocoo() if zpos.size else sp.coo_matrix((0, N))
    w_z, w_k = Az.row, Az.col
    nw = w_z.size
    nx = N
    cover = sp.hstack([A, sp.coo_matrix((np.ones(nw), (w_k, np.arange(nw))), shape=(N, nw))])
    once = sp.hstack([sp.csr_matrix((zpos.size, nx)),
                      sp.coo_matrix((np.ones(nw), (w_z, np.arange(nw))), shape=(zpos.size, nw))])
    lb = np.zeros(nx + nw)
    if ex.size:
        lb[net.bus_positions(ex)] = 1.0
    ub = np.ones(nx + nw)
    cons = []
    if budget is None:
        c = np.r_[np.ones(nx), np.zeros(nw)]
        cons.append(LinearConstraint(cover, lb=1.0))
        ny = 0
    else:
        # y_k <= coverage_k; maximise sum y (minus a tie-break 1/(N+1) per PMU)
        ny = N
        cover_y = sp.hstack([cover, -sp.identity(N)])
        cons.append(LinearConstraint(cover_y, lb=0.0))
        c = np.r_[np.full(nx, 1.0 / (N + 1)), np.zeros(nw), -np.ones(ny)]
        lb, ub = np.r_[lb, np.zeros(ny)], np.r_[ub, np.ones(ny)]
        budget_row = sp.csr_matrix(np.r_[np.ones(nx), np.zeros(nw + ny)][None, :])
        cons.append(LinearConstraint(budget_row, ub=float(min(int(budget) + ex.size, N))))
        once = sp.hstack([once, sp.csr_matrix((zpos.size, ny))])
        if nw:
            # equation z is used (sum_k w_zk = 1) only if every j in N[z] is observed:
            # one row per pair (z, j), sum_k w_zk - y_j <= 0
            z_of_pair, j_of_pair = w_z, w_k
            used = once.tocsr()[z_of_pair]
            pick_y = sp.coo_matrix((-np.ones(nw), (np.arange(nw), nx + nw + j_of_pair)),
                                   shape=(nw, nx + nw + ny))
            cons.append(LinearConstraint((used + pick_y).tocsr(), ub=0.0))
    if zpos.size:
        cons.append(LinearConstraint(once, ub=1.0))
    start = time.monotonic()
    while True:
        left = max(time_limit - (time.monotonic() - start), 1e-3)
        res = milp(c, constraints=cons, integrality=np.ones(c.size), bounds=Bounds(lb, ub),
                   options={"time_limit": float(left), "disp": False})
        if res.x is None:
            raise ObservabilityError(f"HiGHS found no PMU placement for {net.name}: "
                                     f"{res.message}")
        xs = np.round(res.x[:nx]).astype(bool)
        seen = _determined(net, np.flatnonzero(xs), zpos)
        claimed = N if budget is None else int(np.round(res.x[nx + nw:].sum()))
        if int(seen.sum()) >= claimed or res.status != 0:
            break
        # the matching is generic; equal admittances made these PMUs' equations singular.
        # A subset of these PMUs observes no more: cut them off (a PMU elsewhere, or at
        # most the buses they observe) and solve again
        out = np.r_[(~xs).astype(float), np.zeros(c.size - nx)]
        if budget is None:
            cons.append(LinearConstraint(sp.csr_matrix(out[None, :]), lb=1.0))
        else:
            row = -N * out
            row[nx + nw:] = 1.0
            cons.append(LinearConstraint(sp.csr_matrix(row[None, :]), ub=float(seen.sum())))
    buses = np.sort(net.bus_ids[xs])
    observed = np.sort(net.bus_ids[seen])
    return Placement(buses=buses, new=np.setdiff1d(buses, ex), existing=ex,
                     zero_injection=zi, observed=observed, optimal=res.status == 0,
                     message=str(res.message), case=net.name, n_bus=N)
