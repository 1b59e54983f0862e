r"""Second-order-cone relaxation of the WLS problem (``"shor-socp"``): 2x2 minors per edge.

The Shor SDP (:mod:`formulations.shor`) asks every principal submatrix of ``Z`` to be
PSD.  Keeping only the ``2 x 2`` principal minors on the edges ``(a, b)`` of the
measurement graph (the pairs some ``M_i`` couples) gives

.. math::
   \min_{u}\ \Big\| W \big(\mathrm{tr}(M_i Z) - b_i\big)_i \Big\|_2
   \quad\text{s.t.}\quad
   \Big\| \big(2 Z_{ab},\ Z_{aa} - Z_{bb}\big) \Big\|_2 \le Z_{aa} + Z_{bb}
   \ \ \forall (a, b) \in E, \qquad Z_{aa} \ge 0, \qquad Z_{nn} = 1,

each minor ``Z_aa Z_bb >= Z_ab^2`` written as a (rotated) second-order cone of dimension 3.
The variable ``u`` holds only the entries of ``Z`` on the diagonal and on ``E``; the
measurement map is the sparse ``m x |u|`` matrix of :mod:`formulations.shor`.  Every PSD
``Z`` satisfies these cones, so

``bound(socp) <= bound(sdp) <= min_x ||W (b - h(x))||^2`` (squared units).

Rounding: no block of ``Z`` is complete, so the rank-one point is propagated along a
maximum-weight spanning tree of the measurement graph (weights ``|Z_ab|``) from the
homogenising coordinate (``z_n = 1``): ``z_b = sign(Z_ab z_a) sqrt(Z_bb)``.  On exact
rank-one data ``Z = z z^T`` this returns ``z``.  ``rank_ratio`` is the largest
``lam_2 / lam_1`` over the edge minors.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from pmuse_opt.quadratic import QuadraticModel

from ._registry import Formulation, TwinResult, register, solver_options
from .errors import FormulationError
from .shor import SDPResult, SDPState, check_sdp_state, local_twin, precise_split

__all__ = ["SOCPRelaxation"]


@register
class SOCPRelaxation(Formulation):
    """SOCP relaxation (2x2 principal minors per measurement edge) of the WLS problem.

    Parameters
    ----------
    model : QuadraticModel
        Its forms are fixed; ``b`` and the weights are parameters.
    """

    name = "shor-socp"
    kind = "problem"
    cone = "SOCP"
    equation = "(3)-(4) relaxed: Z = z z^T -> 2x2 minors of Z on the measurement edges psd"
    twin_name = ("reference local minimum: pmuse_opt.solve(method='curvilinear'); "
                 "bound <= its cost**2")

    def __init__(self, model: QuadraticModel):
        super().__init__()
        if not isinstance(model, QuadraticModel):
            raise FormulationError(f"`model` must be a QuadraticModel; got {type(model).__name__}")
        self.model = model
        n1 = model.n + 1
        self.n1 = n1
        lo, hi = np.minimum(model.ia, model.ib), np.maximum(model.ia, model.ib)
        diag = np.arange(n1) * n1 + np.arange(n1)
        self.keys = np.unique(np.concatenate([lo * n1 + hi, diag]))
        self.pa, self.pb = self.keys // n1, self.keys % n1
        cols = np.searchsorted(self.keys, lo * n1 + hi)
        self._K = sp.csr_matrix((model.vals, (model.rows, cols)), shape=(model.m, self.keys.size))
        edge = np.flatnonzero(self.pa != self.pb)
        ia = np.searchsorted(self.keys, self.pa[edge] * n1 + self.pa[edge])
        ib = np.searchsorted(self.keys, self.pb[edge] * n1 + self.pb[edge])
        ne, nu = edge.size, self.keys.size
        r = np.arange(ne)
        one = np.ones(ne)
        self._edge, self._ia, self._ib = edge, ia, ib
        self._T = sp.csr_matrix((np.r_[one, one], (np.r_[r, r], np.r_[ia, ib])), shape=(ne, nu))
        self._X = sp.vstack([sp.csr_matrix((2 * one, (r, edge)), shape=(ne, nu)),
                             sp.csr_matrix((np.r_[one, -one], (np.r_[r, r], np.r_[ia, ib])),
                                           shape=(ne, nu))]).tocsr()
        self._diag = np.searchsorted(self.keys, diag)
        self._hub = int(self._diag[-1])
        self.u = cp.Variable(nu, name="Z_edges")
        self.w = cp.Parameter(model.m, nonneg=True, name="w_scaled")
        self.wb = cp.Parameter(model.m, name="wb_scaled")
        self.prec = cp.Parameter(model.m, nonneg=True, name="precise")

    @property
    def n_cones(self) -> int:
        """Number of 3-dimensional second-order cones (edges of the measurement graph)."""
        return int(self._edge.size)

    def _objective_constraints(self):
        ne = self._edge.size
        h = self._K @ self.u
        r = cp.multiply(self.w, h) - self.wb
        cons = [self.u[self._diag] >= 0, self.u[self._hub] == 1,
                cp.multiply(self.prec, h) == 0]   # zero injections (precise_split)
        if ne:
            X = cp.reshape(self._X @ self.u, (2, ne), order="C")
            cons.append(cp.SOC(self._T @ self.u, X, axis=0))
        return cp.Minimize(cp.norm(r, 2)), cons

    def solve(self, state: SDPState, solver: str = "CLARABEL", *, tight: bool = True,
              accept_inaccurate: bool = False, **options) -> SDPResult:
        """Solve the SOCP for ``state.model.b`` and ``state.weights``; an :class:`SDPResult`
        with ``sparsity="socp"`` (``Z`` sparse on the diagonal and the edges)."""
        w = check_sdp_state(state, self.model, "SOCP")
        mdl = state.model
        wd, s, self.prec.value = precise_split(w, mdl.b)
        self.w.value = wd / s
        self.wb.value = wd * mdl.b / s
        opts = solver_options(solver, "relaxation") if tight else {}
        opts.update(options)
        out = self._run(solver, tight=False, accept_inaccurate=accept_inaccurate, options=opts)
        u = np.asarray(self.u.value, dtype=float)
        x, ratio, lam = self._round(u)
        r = w * (mdl.b - mdl.evaluate(np.append(x, 1.0)))
        value = out["value"] * s
        off = self.pa != self.pb
        Z = sp.csr_matrix((np.r_[u, u[off]], (np.r_[self.pa, self.pb[off]],
                                              np.r_[self.pb, self.pa[off]])),
                          shape=(self.n1, self.n1))
        return SDPResult(bound=value**2, value=value, Z=Z, eigenvalues=lam,
                         rank=1 if ratio <= 1e-6 else 2, x=x, objective_at_x=float(r @ r),
                         status=out["status"], solver=solver.upper(),
                         wall_time=out["wall_time"], solve_time=out["solve_time"],
                         compile_time=out["compile_time"], sparsity="socp",
                         n_blocks=self.n_cones, rank_ratio=ratio)

    def _round(self, u: np.ndarray):
        n1 = self.n1
        d = np.maximum(u[self._diag], 0.0)
        zab = u[self._edge]
        a, b = self.pa[self._edge], self.pb[self._edge]
        # eigenvalues of each 2x2 minor [[d_a, z], [z, d_b]]
        mean, half = 0.5 * (d[a] + d[b]), np.hypot(0.5 * (d[a] - d[b]), zab)
        l1, l2 = mean + half, np.maximum(mean - half, 0.0)
        ratios = np.where(l1 > 0, l2 / np.where(l1 > 0, l1, 1.0), 0.0)
        k = int(np.argmax(ratios)) if ratios.size else 0
        ratio = float(ratios[k]) if ratios.size else 0.0
        lam = np.array([l1[k], l2[k]]) if ratios.size else np.array([1.0])
        # propagate z along a maximum-|Z_ab| spanning tree from the hub
        big = float(np.abs(zab).max(initial=0.0)) + 1.0
        G = sp.csr_matrix((big - np.abs(zab), (a, b)), shape=(n1, n1))
        T = csgraph.minimum_spanning_tree(G)
        T = T + T.T
        order, pred = csgraph.breadth_first_order(T, n1 - 1, directed=False,
                                                  return_predecessors=True)
        z = np.sqrt(d)
        z[n1 - 1] = 1.0
        Zs = sp.csr_matrix((np.r_[zab, zab], (np.r_[a, b], np.r_[b, a])), shape=(n1, n1))
        for v in order[1:]:
            p = pred[v]
            sgn = np.sign(Zs[p, v] * z[p])
            z[v] = (sgn if sgn != 0 else 1.0) * np.sqrt(d[v])
        return z[:-1], ratio, lam

    def twin(self, state: SDPState) -> TwinResult:
        """Reference: the local minimum from ``state.x0`` (curvilinear); ``bound <= objective``."""
        return local_twin(state)
