"""Chordal Shor SDP, SOCP relaxation and penalised SDP estimators.

References: the dense Shor SDP (one PSD cone) for the chordal bound; the power-flow truth
for exact-data recovery; the local WLS optimum (``pmuse_opt.estimate``) for the penalised
WLS estimator; a linear program (HiGHS) for the first-order optimality of the LAV polish;
networkx's own chordality test and maximal cliques for the clique tree.
"""

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

import formulations as F
import pmuse_opt

PMU = {"case9": [1], "case14": [1], "case30": [1, 10, 12, 27], "case57": [1, 10, 20, 30],
       "case118": [1, 30, 60, 90]}


def _setup(case, sigma, seed=0):
    net = pmuse_opt.load_case(case)
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=PMU[case], sigma=sigma, rng=seed)
    return net, V, ms, pmuse_opt.build_model(net, ms), 1.0 / ms.sigma


def _truth(V):
    return np.concatenate([V.real, V.imag])


# ----------------------------------------------------------------- clique tree
@pytest.mark.parametrize("case", ["case14", "case57"])
def test_clique_tree_is_a_chordal_extension_with_networkx_cliques(case):
    _, _, _, model, _ = _setup(case, 0.0)
    tree = F.clique_tree(model, merge=False)
    tree.check(model)                                 # covers the pattern; running intersection
    H = nx.Graph()
    H.add_nodes_from(range(model.n + 1))
    for c in tree.cliques:
        H.add_edges_from((int(a), int(b)) for i, a in enumerate(c) for b in c[i + 1:])
    assert nx.is_chordal(H)
    G = F.measurement_graph(model)
    assert all(H.has_edge(int(a), int(b)) for a, b in zip(*sp.triu(G, 1).nonzero()))
    ref = {frozenset(map(int, c)) for c in nx.chordal_graph_cliques(H)}
    assert {frozenset(map(int, c)) for c in tree.cliques} == ref
    merged = F.clique_tree(model, merge=True)
    merged.check(model)
    assert merged.n_cliques < tree.n_cliques


# ----------------------------------------------------------------- chordal = dense
@pytest.mark.parametrize("case", ["case9", "case14", "case30"])
def test_chordal_bound_equals_dense_bound_on_noisy_data(case):
    _, _, _, model, w = _setup(case, 0.01)
    dense = F.ShorSDP(model, sparsity="dense").solve(F.SDPState(model, w))
    chordal = F.ShorSDP(model, sparsity="chordal").solve(F.SDPState(model, w))
    assert dense.status == chordal.status == "optimal"
    np.testing.assert_allclose(chordal.bound, dense.bound, rtol=1e-5)
    assert chordal.n_blocks > 1 and chordal.sparsity == "chordal"
    assert dense.rank > 1 and chordal.rank > 1        # noisy data: not rank one
    # Z itself need not be unique, but the optimal residual is (a projection onto a
    # convex set): the predicted measurements tr(M_i Z) agree
    def predicted(Z):
        return np.bincount(model.rows, weights=model.vals * Z[model.ia, model.ib],
                           minlength=model.m)
    Zc = chordal.Z.toarray()          # small case: only for the comparison
    scale = np.linalg.norm(w * model.b)
    assert np.linalg.norm(w * (predicted(Zc) - predicted(dense.Z))) <= 1e-5 * scale


@pytest.mark.parametrize("case", ["case57", "case118"])
def test_chordal_recovers_the_state_from_exact_data(case):
    _, V, _, model, w = _setup(case, 0.0)
    form = F.ShorSDP(model, sparsity="chordal")
    res = form.solve(F.SDPState(model, w))
    assert res.status == "optimal"
    assert np.max(np.abs(res.x - _truth(V))) <= 1e-6
    assert res.rank_ratio <= 1e-5                     # rank one up to solver tolerance
    assert res.bound <= 1e-6


def test_chordal_is_dpp_and_resolves_new_data_without_recompiling():
    net, V, _, model, w = _setup("case14", 0.01)
    form = F.ShorSDP(model, sparsity="chordal")
    assert form.problem("CLARABEL").is_dpp()
    r1 = form.solve(F.SDPState(model, w))
    ms2 = pmuse_opt.synthesize(net, V, "scada", pmu=PMU["case14"], sigma=0.01, rng=5)
    r2 = form.solve(F.SDPState(model.with_target(ms2.value), w))
    assert len(form._problems) == 1 and r2.bound != r1.bound
    ref = F.ShorSDP(model, sparsity="chordal").solve(F.SDPState(model.with_target(ms2.value), w))
    np.testing.assert_allclose(r2.bound, ref.bound, rtol=1e-6)


def test_chordal_certificate_matches_dense_certificate():
    net, _, _, model, w = _setup("case9", 0.01)
    cd = F.certificate(model, net.flat_state(), weights=w, sparsity="dense")
    cc = F.certificate(model, net.flat_state(), weights=w, sparsity="chordal")
    np.testing.assert_allclose(cc.bound, cd.bound, rtol=1e-5)
    np.testing.assert_allclose(cc.local, cd.local, rtol=1e-10)
    assert 0 < cc.rel_gap < 1 and cc.rank > 1 and cc.rank_ratio > 0


# ----------------------------------------------------------------- SOCP
@pytest.mark.parametrize("case", ["case9", "case30"])
def test_bound_ordering_socp_sdp_local(case):
    net, _, _, model, w = _setup(case, 0.01)
    state = F.SDPState(model, w, net.flat_state())
    socp = F.SOCPRelaxation(model)
    assert socp.problem("CLARABEL").is_dpp()
    rs = socp.solve(state, accept_inaccurate=True)
    rc = F.ShorSDP(model, sparsity="chordal").solve(state)
    local = socp.twin(state)
    assert local.info["result"].success
    assert rs.bound <= rc.bound * (1 + 1e-6)
    assert rc.bound <= local.objective * (1 + 1e-6)
    assert rs.bound < 0.99 * rc.bound                # strictly weaker here
    assert rs.sparsity == "socp" and rs.n_blocks == socp.n_cones


def test_socp_rounding_is_exact_on_a_rank_one_matrix():
    _, V, _, model, w = _setup("case14", 0.0)
    socp = F.SOCPRelaxation(model)
    z = np.append(_truth(V), 1.0)
    u = z[socp.pa] * z[socp.pb]                       # Z = z z^T on the pattern
    x, ratio, _ = socp._round(u)
    np.testing.assert_allclose(x, _truth(V), atol=1e-12)
    assert ratio <= 1e-12


# ----------------------------------------------------------------- penalised estimators
def test_penalized_wls_polished_reaches_the_wls_optimum():
    net, V, ms, model, w = _setup("case30", 0.01)
    est = pmuse_opt.estimate(net, ms, method="gauss-newton")
    form = F.PenalizedSDP(model)
    assert form.problem("CLARABEL").is_dpp()
    pe = F.penalized_estimate(model, weights=w, loss="wls", form=form)
    assert pe.sdp.status == "optimal"
    np.testing.assert_allclose(pe.x, est.x, atol=1e-8)
    np.testing.assert_allclose(pe.objective, est.cost**2, rtol=1e-9)
    # the rounded SDP point is already close to the truth (the noise level is 0.01)
    assert np.max(np.abs(pe.sdp.x - _truth(V))) < 0.02
    assert pe.rank > 1 and 0 < pe.rank_ratio < 0.1
    # new penalty and new data: parameter updates on the same compiled problem
    pe2 = F.penalized_estimate(model, weights=w, penalty=1.0, form=form)
    assert len(form._problems) == 1
    np.testing.assert_allclose(pe2.x, est.x, atol=1e-8)


def _lav_lp_value(model, x, w):
    """min_d sum w |r - J d| by HiGHS: equals the LAV objective at a LAV stationary point."""
    z = np.append(x, 1.0)
    r = w * (model.b - model.evaluate(z))
    J = sp.diags(w) @ model.jacobian(z)
    m, n = J.shape
    c = np.r_[np.zeros(n), np.ones(m)]
    I = sp.identity(m)
    A = sp.vstack([sp.hstack([-J, -I]), sp.hstack([J, -I])]).tocsc()
    res = linprog(c, A_ub=A, b_ub=np.r_[-r, r], bounds=[(None, None)] * n + [(0, None)] * m,
                  method="highs")
    assert res.status == 0
    return res.fun, float(np.abs(r).sum())


def test_penalized_wlav_tolerates_a_gross_error_and_polishes_to_a_lav_optimum():
    net, V, ms, model, w = _setup("case30", 0.01)
    b = model.b.copy()
    b[5] += 50.0 / w[5]                               # one 50-sigma error (p_inj at bus 6)
    bad = model.with_target(b)
    wls = pmuse_opt.solve(bad, net.flat_state(), weights=w, method="gauss-newton")
    pe = F.penalized_estimate(bad, weights=w, loss="wlav")
    assert pe.sdp.status == "optimal" and pe.loss == "wlav"
    err_wls = np.max(np.abs(wls.x - _truth(V)))
    err_wlav = np.max(np.abs(pe.x - _truth(V)))
    assert err_wlav < 0.5 * err_wls
    lp, lav = _lav_lp_value(bad, pe.x, w)
    assert lp >= lav * (1 - 1e-6)                     # no first-order descent direction left
    # the gross error is the largest weighted residual at the LAV point
    r = w * (b - bad.evaluate(np.append(pe.x, 1.0)))
    assert int(np.argmax(np.abs(r))) == 5


def test_wlav_twin_is_the_lav_polish_from_x0():
    net, _, _, model, w = _setup("case9", 0.01)
    form = F.PenalizedWLAVSDP(model)
    tw = form.twin(F.SDPState(model, w, net.flat_state()))
    lp, lav = _lav_lp_value(model, tw.value, w)
    np.testing.assert_allclose(tw.objective, lav, rtol=1e-12)
    assert lp >= lav * (1 - 1e-6)


# ----------------------------------------------------------------- validation
def test_inputs_are_validated():
    _, _, _, model, w = _setup("case9", 0.0)
    with pytest.raises(F.FormulationError, match="sparsity"):
        F.ShorSDP(model, sparsity="banded")
    with pytest.raises(F.FormulationError, match="ordering"):
        F.clique_tree(model, ordering="amd")
    with pytest.raises(F.FormulationError, match="loss"):
        F.penalized_estimate(model, weights=w, loss="huber")
    with pytest.raises(F.FormulationError, match="penalty"):
        F.PenalizedSDP(model, penalty=-1.0)
    with pytest.raises(F.FormulationError, match="outside the chordal pattern"):
        n1 = model.n + 1
        F.PenalizedSDP(model, M0=sp.csr_matrix(np.ones((n1, n1))))
    with pytest.raises(F.FormulationError, match="M0"):
        F.PenalizedSDP(model, M0="identity")
    _, _, _, other, w2 = _setup("case14", 0.0)
    with pytest.raises(F.FormulationError, match="forms"):
        F.SOCPRelaxation(model).solve(F.SDPState(other, w2))
    with pytest.raises(F.FormulationError, match="x0"):
        F.ShorSDP(model).twin(F.SDPState(model, w))


def _tree_without_hub_in(model, k):
    """The clique tree of ``model`` with the homogenising node taken out of clique ``k``."""
    t = F.clique_tree(model)
    cl = list(t.cliques)
    cl[k] = cl[k][:-1]
    return F.CliqueTree(n_nodes=t.n_nodes, cliques=tuple(cl), parent=t.parent,
                        ordering=t.ordering, merged=t.merged)


def test_a_given_tree_must_hold_the_homogenising_node_in_every_clique():
    # case9 exact data, clique [3, 7, 12, 16, 17] without the hub 18: still a chordal
    # cover of the pattern (bound ~1e-11, rank 1), but the rounding took coordinate 17
    # (v_im at bus 8, -0.065 in the power flow) for the hub: x was 0.34 p.u. from the
    # truth and objective_at_x 4.6e6 on noise-free data
    _, V, _, model, w = _setup("case9", 0.0)
    tree = _tree_without_hub_in(model, 4)
    assert 17 in tree.cliques[4] and tree.n_nodes - 1 not in tree.cliques[4]
    with pytest.raises(F.FormulationError, match="clique 4 lacks the homogenising node 18"):
        F.ShorSDP(model, sparsity="chordal", tree=tree)
    with pytest.raises(F.FormulationError, match="homogenising"):
        F.PenalizedSDP(model, tree=tree)
    # the tree of the model itself: rounds to the power flow
    res = F.ShorSDP(model, sparsity="chordal", tree=F.clique_tree(model)).solve(
        F.SDPState(model, w))
    assert np.max(np.abs(res.x - _truth(V))) < 1e-5


def test_a_given_tree_must_have_the_nodes_of_the_model():
    # a tree of another size (here one clique of n + 3 nodes) raised an IndexError, or
    # with fewer nodes aliased the entry keys a * n_nodes + b of the model
    _, _, _, model, _ = _setup("case9", 0.0)
    for n_nodes in (model.n + 3, model.n):
        tree = F.CliqueTree(n_nodes=n_nodes, cliques=(np.arange(n_nodes),),
                            parent=np.array([-1]), ordering="min-degree", merged=0)
        with pytest.raises(F.FormulationError, match=f"{n_nodes} nodes; the model has"):
            F.ShorSDP(model, sparsity="chordal", tree=tree)


def test_more_arguments_are_validated():
    _, V, _, model, w = _setup("case9", 0.0)
    n1 = model.n + 1
    for bad in (np.inf, "1e-6"):
        with pytest.raises(F.FormulationError, match="rank_tol"):
            F.ShorSDP(model, rank_tol=bad)
    # a NaN M0 passed the symmetry test (NaN > tol is False) and cvxpy raised a ValueError
    # at the solve
    M0 = sp.diags(np.r_[np.full(n1 - 1, np.nan), 0.0]).tocsr()
    with pytest.raises(F.FormulationError, match="`M0` must be finite"):
        F.PenalizedSDP(model, M0=M0)
    for kw, match in [(dict(tol=np.nan), "`tol`"), (dict(tol=-1.0), "`tol`"),
                      (dict(max_iter=0), "`max_iter`"), (dict(max_iter=2.5), "`max_iter`")]:
        with pytest.raises(F.FormulationError, match=match):
            F.lav_polish(model, _truth(V), weights=w, **kw)


# ----------------------------------------------------------------- zero injections
def _runpf_case14():
    """pypower's power flow of case14 (the reference state) as complex bus voltages."""
    from pypower.api import case14, ppoption, runpf

    res, ok = runpf(case14(), ppoption(VERBOSE=0, OUT_ALL=0, PF_TOL=1e-12))
    assert ok
    return res["bus"][:, 7] * np.exp(1j * np.deg2rad(res["bus"][:, 8]))


def test_relaxations_take_zero_injection_rows_as_constraints():
    """``synthesize(..., zero_injection=True)`` (bus 7 of case14, weights 1e10): every
    relaxation ends optimal, the zero injections hold at the rounded point, and on exact
    data the Shor SDP (dense and chordal) and the polished penalised estimates are
    pypower's power flow; on noisy data the bound is below the local WLS cost and the
    dense optimum keeps ``tr(M_i Z) = 0`` there; precise PMU readings stay data.  Before,
    each ended optimal_inaccurate or "solver CLARABEL failed" (the 1e10 weights in the
    norm)."""
    net = pmuse_opt.load_case("case14")
    V = _runpf_case14()
    truth = _truth(V)
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=[1], sigma=0.0, zero_injection=True)
    model, w = pmuse_opt.build_model(net, ms), 1.0 / ms.sigma
    zi = np.flatnonzero(ms.sigma < 1e-6)
    assert zi.size == 2
    for form in (F.ShorSDP(model), F.ShorSDP(model, sparsity="chordal")):
        res = form.solve(F.SDPState(model, w))
        assert res.status == "optimal" and res.rank == 1
        np.testing.assert_allclose(res.x, truth, rtol=0, atol=1e-6)
    for loss in ("wls", "wlav"):
        est = F.penalized_estimate(model, weights=w, loss=loss)
        assert est.sdp.status == "optimal"
        np.testing.assert_allclose(est.x, truth, rtol=0, atol=1e-6)
    assert F.SOCPRelaxation(model).solve(F.SDPState(model, w)).status == "optimal"
    noisy = pmuse_opt.synthesize(net, V, "scada", pmu=[1], sigma=0.01, rng=0,
                                 zero_injection=True)
    model, w = pmuse_opt.build_model(net, noisy), 1.0 / noisy.sigma
    local = pmuse_opt.solve(model, truth, weights=w, method="curvilinear")
    for form in (F.ShorSDP(model), F.ShorSDP(model, sparsity="chordal"),
                 F.SOCPRelaxation(model)):
        res = form.solve(F.SDPState(model, w))
        assert res.status == "optimal"
        assert res.bound <= local.cost**2 * (1 + 1e-6)
        if form.name == "shor-sdp" and form.sparsity == "dense":
            # tr(M_i Z) = 0 on the zero-injection rows, from the model's triplets
            tr = np.bincount(model.rows, weights=model.vals * res.Z[model.ia, model.ib],
                             minlength=model.m)
            assert np.abs(tr[zi]).max() < 1e-7
    # precise rows with readings (PMUs at sigma 1e-6 beside SCADA at 1e-2) stay in the norm:
    # as equalities the noisy phasors contradict each other (infeasible)
    ms = pmuse_opt.MeasurementSet.concat([
        pmuse_opt.synthesize(net, V, "scada", sigma=0.01, rng=0),
        pmuse_opt.synthesize(net, V, [], pmu=[2, 6, 9], sigma=1e-6, rng=1)])
    model, w = pmuse_opt.build_model(net, ms), 1.0 / ms.sigma
    local = pmuse_opt.solve(model, truth, weights=w, method="curvilinear")
    res = F.ShorSDP(model, sparsity="chordal").solve(F.SDPState(model, w))
    assert res.status == "optimal" and res.bound <= local.cost**2 * (1 + 1e-6)


def test_penalized_estimate_keeps_the_penalty_of_a_given_form():
    """``penalized_estimate(form=f)`` re-solves ``f`` at the penalty it was built with
    (docstring: a built formulation to re-solve); its bound is the penalised optimum of a
    dense cvxpy posing written here (one PSD cone, ``eta = 0.1 m / n``, the Laplacian
    ``M0``).  Before, the penalty was reset to 1e-3 silently (bound 37.9594 instead of
    37.9782 on case9)."""
    import cvxpy as cp

    _, _, _, model, w = _setup("case9", 0.01)
    form = F.PenalizedSDP(model, penalty=0.1)
    est = F.penalized_estimate(model, weights=w, form=form)
    assert est.penalty == form.penalty == 0.1
    n1 = model.n + 1
    Z = cp.Variable((n1, n1), symmetric=True)
    K = sp.csr_matrix((model.vals, (model.rows, model.ia + model.ib * n1)),
                      shape=(model.m, n1 * n1))
    M0 = F.voltage_laplacian(model).toarray()
    obj = cp.sum_squares(cp.multiply(w, K @ cp.vec(Z, order="F") - model.b)) \
        + 0.1 * model.m / model.n * cp.trace(M0 @ Z)
    prob = cp.Problem(cp.Minimize(obj), [Z >> 0, Z[n1 - 1, n1 - 1] == 1])
    prob.solve(solver="CLARABEL")
    np.testing.assert_allclose(est.sdp.bound, prob.value, rtol=1e-5)
    est = F.penalized_estimate(model, weights=w, form=form, penalty=1e-3)
    assert est.penalty == form.penalty == 1e-3


def test_certificate_with_no_weights_uses_unit_weights():
    """``certificate(weights=None)``: unit weights, as ``pmuse_opt.solve`` (before: a
    ModelError "got shape ()"); the local optimum is scipy's least-squares minimum of the
    unweighted residuals from the same start and the bound lies below it."""
    from scipy.optimize import least_squares

    _, V, _, model, _ = _setup("case9", 0.01)
    x0 = _truth(V)
    cert = F.certificate(model, x0, weights=None)
    ref = least_squares(lambda x: model.b - model.evaluate(np.append(x, 1.0)), x0,
                        method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    np.testing.assert_allclose(cert.local, 2 * ref.cost, rtol=1e-8)
    assert cert.bound <= cert.local * (1 + 1e-6)
