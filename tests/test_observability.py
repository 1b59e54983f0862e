"""Observability check and restoration against an independent dense null space.

Reference: the Jacobian of ``pmuse_opt.build.measurement_values`` (direct complex
evaluation, not the quadratic model) by central differences with step 1, which is exact
for quadratic measurement functions up to rounding; its row-normalised null space by
numpy's SVD.  The check under test runs its sparse path (matching + Lanczos + Schur
complement) unless a test says otherwise.
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.build import measurement_values
from pmuse_opt.errors import ObservabilityError
from pmuse_opt.observability import check_observability, restore_observability

from .conftest import case_truth


def reference_jacobian(net, ms, x, fixed):
    """Central differences (step 1) of the directly evaluated measurements."""
    N = net.n_bus
    free = [j for j in range(2 * N) if j not in fixed]
    h = lambda v: measurement_values(net, v[:N] + 1j * v[N:], ms.kind, ms.bus,  # noqa: E731
                                     ms.branch, ms.side)
    J = np.empty((len(ms), len(free)))
    for c, j in enumerate(free):
        e = np.zeros(2 * N)
        e[j] = 1.0
        J[:, c] = 0.5 * (h(x + e) - h(x - e))
    return J, np.array(free)


def reference_analysis(net, ms, *, x=None, reference="auto"):
    """(unobservable bus ids, deficiency, 1 - h_ii per row) by dense SVD."""
    N = net.n_bus
    x = net.flat_state() if x is None else x
    fixed = ([N + net.slack_index] if reference == "auto" and not ms.has_phasor else [])
    J, free = reference_jacobian(net, ms, x, fixed)
    return reference_from_jacobian(net, J, free)


def reference_from_jacobian(net, J, free):
    """The dense-SVD analysis of a reference Jacobian (rows may be a subset)."""
    N = net.n_bus
    rn = np.linalg.norm(J, axis=1)
    Jn = J / np.where(rn > 0, rn, 1.0)[:, None]
    U, s, Vt = np.linalg.svd(Jn, full_matrices=Jn.shape[0] < Jn.shape[1])
    s_full = np.zeros(Jn.shape[1])
    s_full[:s.size] = s
    # zero as defined by the check (null_rtol = 1e-6 of the largest column norm); no
    # singular value may lie within a factor 10 of it, so that rounding cannot decide
    thr = 1e-6 * np.sqrt((Jn ** 2).sum(axis=0).max())
    small = s_full <= thr
    assert not np.any((s_full > thr / 10) & (s_full < 10 * thr))
    rank = int((~small).sum())
    null = Vt[rank:].T
    P = np.zeros(2 * N)
    P[free] = np.sum(null ** 2, axis=1)
    unobs = net.bus_ids[(P[:N] + P[N:]) > 1e-10]
    gap = 1.0 - np.sum(U[:, :rank] ** 2, axis=1)
    return unobs, Jn.shape[1] - rank, gap


def random_patterns(name, count, seed, *, paired=False):
    """Random removals: single rows, or (``paired``) whole P/Q pairs as an RTU loses them."""
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada")
    group = np.arange(len(ms))
    if paired:
        key = [f"{k == 'vm2'}/{b}/{br}/{sd}" for k, b, br, sd in
               zip(ms.kind, ms.bus, ms.branch, ms.side)]
        group = np.unique(key, return_inverse=True)[1]
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        frac = (0.4, 0.7, 0.85)[i % 3]
        out.append(ms.subset(np.flatnonzero(rng.random(group.max() + 1)[group] > frac)))
    return net, pf, out


@pytest.mark.parametrize("name, count, at, paired", [
    ("case30", 9, "flat", False), ("case30", 6, "truth", True),
    ("case118", 6, "truth", True), ("case300", 2, "truth", True),
    ("case300", 2, "flat", True)])
def test_unobservable_buses_equal_dense_reference(name, count, at, paired):
    """Random removal patterns: the same unobservable buses and deficiency every time.

    At the flat start some random single-row removals on case118 leave singular values
    within a factor 10 of the zero threshold (2e-6 relative), where the verdict is a
    matter of threshold; the reference refuses such patterns (gap assertion), so these
    patterns are drawn as paired removals or taken at the power-flow state.
    """
    net, pf, patterns = random_patterns(name, count, seed=13, paired=paired)
    x = net.flat_state() if at == "flat" else pf.state
    seen_unobservable = 0
    for ms in patterns:
        rep = check_observability(net, ms, x0=x, method="sparse")
        unobs, deficiency, _ = reference_analysis(net, ms, x=x)
        np.testing.assert_array_equal(rep.unobservable_buses, unobs)
        assert rep.deficiency == deficiency
        assert rep.observable == (deficiency == 0)
        # the islands partition the observable buses
        obs = np.setdiff1d(net.bus_ids, unobs)
        joined = np.concatenate(rep.islands) if rep.islands else np.zeros(0, dtype=int)
        assert joined.size == np.unique(joined).size
        np.testing.assert_array_equal(np.sort(joined), obs)
        seen_unobservable += deficiency > 0
    assert seen_unobservable >= 1  # the patterns exercise the unobservable branch


def test_auto_and_dense_paths_agree_with_sparse():
    net, pf, patterns = random_patterns("case118", 3, seed=5, paired=True)
    for ms in patterns:
        a = check_observability(net, ms, x0=pf.V, method="sparse")
        b = check_observability(net, ms, x0=pf.V, method="dense")
        np.testing.assert_array_equal(a.unobservable_buses, b.unobservable_buses)
        np.testing.assert_array_equal(a.critical, b.critical)
        assert a.deficiency == b.deficiency


def test_critical_measurements_by_removal_case30():
    """Critical = removing the row increases the deficiency (brute force, dense reference)."""
    net, _, patterns = random_patterns("case30", 2, seed=2)
    for ms in patterns:
        rep = check_observability(net, ms, method="sparse")
        N = net.n_bus
        J, free = reference_jacobian(net, ms, net.flat_state(), [N + net.slack_index])
        d0 = reference_from_jacobian(net, J, free)[1]
        expected = [i for i in range(len(ms))
                    if reference_from_jacobian(net, np.delete(J, i, axis=0), free)[1] > d0]
        np.testing.assert_array_equal(rep.critical, expected)


@pytest.mark.parametrize("name, count", [("case118", 2), ("case300", 1)])
def test_critical_measurements_by_leverage(name, count):
    net, pf, patterns = random_patterns(name, count, seed=21, paired=True)
    for ms in patterns:
        rep = check_observability(net, ms, x0=pf.V, method="sparse")
        _, _, gap = reference_analysis(net, ms, x=pf.state)
        np.testing.assert_array_equal(rep.critical, np.flatnonzero(gap <= 1e-10))


def test_full_scada_observable_and_rotation_without_reference():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada")
    rep = check_observability(net, ms, method="sparse")
    assert rep.status in ("observable", "weakly observable") and rep.deficiency == 0
    assert len(rep.islands) == 1 and rep.islands[0].size == net.n_bus
    free = check_observability(net, ms, reference=None, method="sparse")
    # the rotation V -> e^{j t} V is the one null direction: d = (-v_im, v_re) at x0
    assert free.deficiency == 1 and free.unobservable_buses.size == net.n_bus
    x = net.flat_state()
    N = net.n_bus
    d = np.concatenate([-x[N:], x[:N]])
    basis = free.null_space.toarray()[:, 0]
    assert abs(abs(basis @ d) / np.linalg.norm(d) - 1.0) < 1e-8


def test_weights_do_not_decide_observability():
    """A zero injection at sigma 1e-10 beside sigma 1e-2 is precise, not unobservable."""
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    sigma = ms.sigma.copy()
    zero_inj = np.flatnonzero(np.isin(ms.kind, ("p_inj", "q_inj")) & (np.abs(ms.value) < 0.02))
    sigma[zero_inj] = 1e-10
    precise = ms.replace(sigma=sigma)
    a, b = check_observability(net, ms), check_observability(net, precise)
    assert a.observable and b.observable
    np.testing.assert_array_equal(a.critical, b.critical)


def test_pmu_only_topological_path_matches_reference():
    net, pf = case_truth("case57")
    for pmu in ([1, 12, 30, 45], [1, 4, 9, 20, 24, 28, 31, 32, 36, 38, 39, 41, 46, 50, 53, 57]):
        ms = po.synthesize(net, pf.V, pmu)
        rep = check_observability(net, ms)
        assert rep.method == "topological"
        unobs, deficiency, gap = reference_analysis(net, ms)
        np.testing.assert_array_equal(rep.unobservable_buses, unobs)
        assert rep.deficiency == deficiency
        np.testing.assert_array_equal(rep.critical, np.flatnonzero(gap <= 1e-10))


def test_check_at_a_given_state_and_complex_x0():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10])
    ms = ms.subset(np.flatnonzero(np.random.default_rng(4).random(len(ms)) > 0.6))
    a = check_observability(net, ms, x0=pf.V, method="sparse")
    b = check_observability(net, ms, x0=pf.state, method="sparse")
    unobs, deficiency, _ = reference_analysis(net, ms, x=pf.state)
    np.testing.assert_array_equal(a.unobservable_buses, unobs)
    np.testing.assert_array_equal(b.unobservable_buses, unobs)
    assert a.deficiency == deficiency


def test_cramer_rao_std_dense_exact_and_sparse_lower_bound():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    ms = ms.subset(np.flatnonzero(np.random.default_rng(8).random(len(ms)) > 0.55))
    rep_d = check_observability(net, ms, method="dense", weak_std=1e-3)
    rep_s = check_observability(net, ms, method="sparse", weak_std=1e-3)
    assert rep_d.observable
    N = net.n_bus
    J, free = reference_jacobian(net, ms, net.flat_state(), [N + net.slack_index])
    Jw = J / ms.sigma[:, None]
    cov = np.linalg.inv(Jw.T @ Jw)
    var = np.zeros(2 * N)
    var[free] = np.diag(cov)
    std = np.sqrt(var[:N] + var[N:])
    pos = net.bus_positions(rep_d.weak_buses)
    np.testing.assert_allclose(rep_d.weak_std, std[pos], rtol=1e-6)
    np.testing.assert_array_equal(np.sort(rep_d.weak_buses), np.sort(net.bus_ids[std > 1e-3]))
    # sparse: the part along the weakest directions, a lower bound that catches the worst bus
    pos_s = net.bus_positions(rep_s.weak_buses)
    assert np.all(rep_s.weak_std <= std[pos_s] * (1 + 1e-6))
    assert rep_s.weak_buses[0] == net.bus_ids[np.argmax(std)]
    assert rep_s.weak_std[0] >= 0.9 * std.max()


def test_restore_observability_minimal_and_critical():
    net, pf = case_truth("case118")
    ms = po.synthesize(net, pf.V, "scada")
    rng = np.random.default_rng(17)
    sub = ms.subset(np.flatnonzero(rng.random(len(ms)) > 0.75))
    res = restore_observability(net, sub, candidates="all", method="sparse")
    assert res.before.deficiency > 0
    assert res.observable and res.report.deficiency == 0
    assert len(res.added) == res.before.deficiency          # no smaller set exists
    added_rows = np.arange(len(sub), len(res.measurements))
    assert np.isin(added_rows, res.report.critical).all()   # each pseudo-measurement critical
    unobs, deficiency, _ = reference_analysis(net, res.measurements)
    assert deficiency == 0 and unobs.size == 0
    # the summary gives each pseudo-measurement's unit (a |V|^2 is in p.u. squared)
    text = res.render()
    for k, v in zip(res.added.kind, res.added.value):
        unit = "p.u.^2" if k == "vm2" else "p.u."
        assert f"= {v + 0.0:.4g} {unit} (sigma 1 {unit})" in text   # -0.0 printed as 0


def test_restore_with_insufficient_candidates_reports_the_rest():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    sub = ms.subset(np.flatnonzero(np.random.default_rng(3).random(len(ms)) > 0.85))
    res = restore_observability(net, sub, candidates="vm2", method="sparse")
    # vm2 pseudo-measurements fix magnitudes, never angles: something stays unobservable
    assert 0 < res.report.deficiency < res.before.deficiency or res.added is None
    _, deficiency, _ = reference_analysis(net, res.measurements)
    assert res.report.deficiency == deficiency


def test_render_names_the_buses():
    net, _, patterns = random_patterns("case30", 3, seed=13)
    rep = check_observability(net, patterns[2])
    text = str(rep)
    assert "unobservable" in text and str(rep.unobservable_buses[0]) in text


def test_invalid_arguments_raise_observability_error():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    with pytest.raises(ObservabilityError, match="reference"):
        check_observability(net, ms, reference="bus 1")
    with pytest.raises(ObservabilityError, match="x0"):
        check_observability(net, ms, x0=np.ones(7))
    with pytest.raises(ObservabilityError, match="measurements"):
        check_observability(net, ms.to_records())
    with pytest.raises(ObservabilityError, match="method"):
        check_observability(net, ms, method="qr")
    with pytest.raises(ObservabilityError, match="candidates"):
        restore_observability(net, ms.subset(np.arange(10)), candidates="flows")
    with pytest.raises(ObservabilityError, match="sigma"):
        restore_observability(net, ms, sigma=0.0)


@pytest.mark.parametrize("name, at", [("case30", "flat"), ("case30", "truth"),
                                      ("case300", "truth"), ("case300", "flat")])
def test_inertia_test_is_sufficient_and_sharp(name, at):
    """observable_by_inertia against the dense SVD of the reference Jacobian.

    True only where the reference's smallest eigenvalue of J_n^T J_n exceeds
    1e-6 x scale (never on an unobservable pattern); and True wherever it exceeds that
    threshold by 10x (the factorization decides every clear case).  case30 runs the
    dense (Cholesky) branch, case300 the sparse LDL^T one.
    """
    from pmuse_opt.observability import observable_by_inertia

    net, pf, patterns = random_patterns(name, 6, seed=21, paired=True)
    full = po.synthesize(net, pf.V, "scada")
    x = net.flat_state() if at == "flat" else pf.state
    N = net.n_bus
    seen = {True: 0, False: 0}
    for ms in [full] + patterns:
        J, free = reference_jacobian(net, ms, x, [N + net.slack_index])
        rn = np.linalg.norm(J, axis=1)
        Jn = J / np.where(rn > 0, rn, 1.0)[:, None]
        G = Jn.T @ Jn
        lam_min, scale = np.linalg.eigvalsh(G)[0], np.diag(G).max()
        got = observable_by_inertia(po.build_model(net, ms), x, free)
        if got:
            assert lam_min > 1e-6 * scale * (1 - 1e-6)
        if lam_min > 1e-5 * scale:
            assert got
        seen[bool(got)] += 1
    assert seen[True] >= 1 and seen[False] >= 1


def test_inertia_test_validates_cond_rtol():
    from pmuse_opt.observability import observable_by_inertia

    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    for bad in (-1.0, 0.0, float("nan"), "1e-6", True):
        with pytest.raises(ObservabilityError, match="cond_rtol"):
            observable_by_inertia(po.build_model(net, ms), net.flat_state(), cond_rtol=bad)


@pytest.mark.parametrize("name", ["case30", "case300"])
def test_inertia_test_does_not_depend_on_the_weights(name):
    """The rows are normalised: any positive row weights give the same answer (dense
    branch on case30, sparse on case300), on observable and unobservable sets."""
    from pmuse_opt.observability import observable_by_inertia

    net, pf, patterns = random_patterns(name, 4, seed=5, paired=True)
    N = net.n_bus
    free = np.setdiff1d(np.arange(2 * N), [N + net.slack_index])
    rng = np.random.default_rng(8)
    answers = set()
    for ms in [po.synthesize(net, pf.V, "scada")] + patterns:
        model = po.build_model(net, ms)
        plain = observable_by_inertia(model, net.flat_state(), free)
        w = 10.0 ** rng.uniform(-3, 3, model.m)
        assert observable_by_inertia(po.build_model(net, ms), net.flat_state(), free,
                                     weights=w) == plain
        answers.add(plain)
    assert answers == {True, False}


def test_inertia_test_validates_weights_and_x0():
    from pmuse_opt.observability import observable_by_inertia

    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    model = po.build_model(net, ms)
    with pytest.raises(ObservabilityError, match=r"`weights` must be positive"):
        observable_by_inertia(model, net.flat_state(), weights=-np.ones(model.m))
    with pytest.raises(ObservabilityError, match=r"`weights` must have one entry"):
        observable_by_inertia(model, net.flat_state(), weights=np.ones(3))
    with pytest.raises(ObservabilityError, match=r"`x0` must have shape"):
        observable_by_inertia(model, np.ones(5))
    with pytest.raises(ObservabilityError, match=r"`free` indices"):
        observable_by_inertia(model, net.flat_state(), np.array([0, 10_000]))


def test_injection_candidates_are_the_injections_the_model_measures():
    """The scheduled pseudo-injections are V conj(Ybus V) = Sg - Sd, as `synthesize` records
    p_inj/q_inj: the bus shunts are in Ybus (case118 bus 5: BS = -40 MVAr, no load, no
    generator, so its injection is exactly 0; case14 bus 9: BS = 19 MVAr)."""
    from pmuse_opt.observability import _candidate_set

    for case, bus in (("case118", 5), ("case14", 9)):
        net = po.load_case(case)
        V = po.solve_power_flow(net).V
        cand = _candidate_set(net, "injections", 1.0)
        truth = po.synthesize(net, V, "scada")
        for kind in ("p_inj", "q_inj"):
            c = cand.value[(cand.kind == kind) & (cand.bus == bus)][0]
            t = truth.value[(truth.kind == kind) & (truth.bus == bus)][0]
            assert abs(c - t) < 1e-9, (case, bus, kind, c, t)


def test_smallest_singular_values_list_the_null_ones():
    """The docs: `smallest_singular_values` include the null ones.  A bus without any
    measurement gives untouched columns, which are null directions too (case30 with every
    meter at buses 5-8 dropped: deficiency 2 at bus 7)."""
    net = po.load_case("case30")
    ms = po.synthesize(net, po.solve_power_flow(net).V, "scada").drop_buses(net, [5, 6, 7, 8])
    for method in ("dense", "sparse"):
        rep = check_observability(net, ms, method=method)
        assert rep.deficiency == 2
        assert np.sum(rep.smallest_singular_values <= 1e-12) >= rep.deficiency, method


def test_a_start_of_zeros_is_refused_unless_every_row_is_a_phasor():
    """``x0`` of all zeros: the Jacobian of every power and magnitude row vanishes there, so
    it is refused (as ``estimate`` refuses that start; before: "unobservable, deficiency
    22" for case14's full SCADA plan, which the dense reference at the flat start finds
    observable).  A PMU-only set is linear: its report at zeros is the dense reference's."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    unobs, deficiency, _ = reference_analysis(net, ms)
    assert deficiency == 0 and unobs.size == 0
    for x0 in (np.zeros(2 * net.n_bus), np.zeros(net.n_bus, dtype=complex)):
        with pytest.raises(ObservabilityError, match=r"`x0` is degenerate: every bus voltage "
                                                     r"is 0"):
            check_observability(net, ms, x0=x0)
        with pytest.raises(ObservabilityError, match=r"`x0` is degenerate"):
            restore_observability(net, ms, x0=x0)
    pmu = po.synthesize(net, pf.V, [], pmu=[2, 6])
    zero = np.zeros(2 * net.n_bus)
    rep = check_observability(net, pmu, x0=zero)
    unobs, deficiency, _ = reference_analysis(net, pmu, x=zero)
    assert rep.deficiency == deficiency > 0
    assert sorted(int(b) for b in rep.unobservable_buses) == sorted(int(b) for b in unobs)


def test_a_small_but_nonzero_start_is_not_taken_for_zeros():
    """Only an ``x0`` of zeros is degenerate: the flat start scaled by 1e-3 has the flat
    start's Jacobian times 1e-3 for every power row (and a vm2 row's), so case14's full
    SCADA plan is observable there, as the dense reference says."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada")
    x0 = 1e-3 * np.asarray(net.flat_state(), dtype=float)
    unobs, deficiency, _ = reference_analysis(net, ms, x=x0)
    rep = check_observability(net, ms, x0=x0)
    assert rep.deficiency == deficiency == 0 and unobs.size == 0
    assert rep.observable
