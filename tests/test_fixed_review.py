"""User-held state coordinates (``fixed=``) and the uncertainty reported with them (review).

References: the measurement functions written here on pypower's own ``makeYbus`` (not the
package's model), their Jacobian by central differences, a dense inverse of ``J^T R^-1 J``
restricted to the free coordinates (numpy; zero injections as constraints through
scipy's null space, a correlated pair's full covariance ``R``), propagated to ``|V|`` and
the angle by the delta method; and scipy.optimize.least_squares over the free coordinates.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.linalg as sla
from pypower.api import case14, ext2int, makeYbus
from scipy.optimize import least_squares

import pmuse_opt as po
from pmuse_opt.errors import SolverError

from .conftest import case_truth, dense_covariance

crlb_module = importlib.import_module("pmuse_opt.crlb")


def _pypower_h(net, ms):
    """h(V) of every row of ``ms`` from pypower's Ybus, Yf, Yt of case14."""
    ppc = ext2int(case14())
    Y, Yf, Yt = (a.toarray() for a in makeYbus(ppc["baseMVA"], ppc["bus"], ppc["branch"]))
    f, t = ppc["branch"][:, 0].astype(int), ppc["branch"][:, 1].astype(int)
    bi = [net.bus_index[int(b)] if b >= 0 else -1 for b in ms.bus]

    def h(V):
        S, If, It = V * np.conj(Y @ V), Yf @ V, Yt @ V
        out = []
        for i, k in enumerate(ms.kind):
            b, br = bi[i], ms.branch[i]
            if k in ("p_inj", "q_inj", "vm2", "v_re", "v_im"):
                out.append({"p_inj": S[b].real, "q_inj": S[b].imag, "vm2": abs(V[b]) ** 2,
                            "v_re": V[b].real, "v_im": V[b].imag}[k])
                continue
            I, Vb = (If[br], V[f[br]]) if ms.side[i] == "from" else (It[br], V[t[br]])
            out.append({"p_flow": (Vb * np.conj(I)).real, "q_flow": (Vb * np.conj(I)).imag,
                        "im2": abs(I) ** 2, "i_re": I.real, "i_im": I.imag}[k])
        return np.array(out)
    return h


def _jacobian(h, V, step=1e-6):
    N = V.size
    cols = []
    for j in range(2 * N):
        d = np.zeros(N, dtype=complex)
        d[j % N] = step if j < N else 1j * step
        cols.append((h(V + d) - h(V - d)) / (2 * step))
    return np.column_stack(cols)


def _reference_std(net, ms, V, held):
    """|V| and angle standard deviations with the coordinates ``held`` known (at ``V``)."""
    N = net.n_bus
    J = _jacobian(_pypower_h(net, ms), V)
    R = dense_covariance(ms)
    precise = ms.sigma < 1e-6 * np.median(ms.sigma)
    keep = ~precise
    F = J[keep].T @ np.linalg.inv(R[np.ix_(keep, keep)]) @ J[keep]
    free = np.setdiff1d(np.arange(2 * N), sorted(held))
    Z = (sla.null_space(J[np.ix_(precise, free)]) if precise.any()
         else np.eye(free.size))
    C = np.zeros((2 * N, 2 * N))
    C[np.ix_(free, free)] = Z @ np.linalg.inv(Z.T @ F[np.ix_(free, free)] @ Z) @ Z.T
    k = np.arange(N)
    a, b, r2 = V.real, V.imag, np.abs(V) ** 2
    cxx, cyy, cxy = C[k, k], C[N + k, N + k], C[k, N + k]
    vm = (a * a * cxx + 2 * a * b * cxy + b * b * cyy) / r2
    va = (b * b * cxx - 2 * a * b * cxy + a * a * cyy) / r2 ** 2
    return np.sqrt(np.maximum(vm, 0)), np.sqrt(np.maximum(va, 0))


def _polar_pairs(net, V, base, buses, rho=0.6, sigma=0.01):
    """``base`` plus a correlated (v_re, v_im) pair at each of ``buses``."""
    rng = np.random.default_rng(3)
    recs = []
    for b in buses:
        v = V[net.bus_index[b]]
        recs += [dict(kind="v_re", bus=b, value=v.real + sigma * rng.standard_normal(),
                      sigma=sigma),
                 dict(kind="v_im", bus=b, value=v.imag + 0.7 * sigma * rng.standard_normal(),
                      sigma=0.7 * sigma)]
    ms = po.MeasurementSet.concat([base, po.MeasurementSet.from_records(recs, net=net)])
    partner, r = np.full(len(ms), -1), np.zeros(len(ms))
    second = len(base) + 1 + 2 * np.arange(len(buses))
    partner[second], r[second] = second - 1, rho
    return ms.replace(partner=partner, rho=r)


# (label, PMU buses or "pairs", zero injections, fixed (index k means bus index k), reference,
# reference_angle, start rotation in degrees)
CASES = [
    ("scada v_re", None, False, lambda N, s: [3], "auto", None, 0),
    ("scada bus held, 25 deg", None, False, lambda N, s: [3, N + 3], "auto", 25.0, 0),
    ("scada slack v_re, start 40 deg", None, False, lambda N, s: [s], "auto", 90.0, 40),
    ("zero injections v_im", None, True, lambda N, s: [N + 5], "auto", 25.0, 0),
    ("reference None", None, False, lambda N, s: [3], None, None, 0),
    ("pmu bus held", [2, 9], False, lambda N, s: [3, N + 3], "auto", None, 0),
    ("pmu + zero injections", [2, 9], True, lambda N, s: [5], "auto", None, 0),
    ("polar pairs", "pairs", False, lambda N, s: [5, N + 12], "auto", None, 0),
]


@pytest.mark.parametrize("label, pmu, zi, fixed, reference, angle, start", CASES,
                         ids=[c[0] for c in CASES])
def test_bus_std_holds_the_fixed_coordinates(label, pmu, zi, fixed, reference, angle, start):
    """The bus table's vm_std / va_std_deg are those of the estimate with `fixed` held:
    before, the bound ignored them (case14, bus 4's v_re held: its vm_std 1.35e-3 against
    9.6e-5; with reference=None every std was NaN)."""
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    base = po.synthesize(net, pf.V, "scada", pmu=None if pmu == "pairs" else pmu, sigma=0.01,
                         rng=1, zero_injection=zi)
    ms = _polar_pairs(net, pf.V, base, [2, 9]) if pmu == "pairs" else base
    held = fixed(N, s)
    V0 = pf.V * np.exp(1j * np.deg2rad(start))
    res = po.estimate(net, ms, x0=np.r_[V0.real, V0.imag], fixed=held, reference=reference,
                      reference_angle=angle)
    assert res.success
    V = res.V
    if reference == "auto" and not ms.has_phasor:  # held in the frame of slack angle 0
        V = V * np.exp(-1j * np.angle(V[s]))
        held = held + [N + s]
    vm, va = _reference_std(net, ms, V, held)
    table = res.buses
    np.testing.assert_allclose(table["vm_std"], vm, rtol=0, atol=1e-9 * vm.max())
    np.testing.assert_allclose(np.deg2rad(table["va_std_deg"]), va, rtol=0,
                               atol=1e-9 * va.max())
    both = [k for k in range(N) if k in held and N + k in held]
    assert np.all(table["vm_std"].to_numpy()[both] == 0.0)


@pytest.mark.parametrize("dense_max", [1000, 0], ids=["dense", "sparse"])
@pytest.mark.parametrize("zi", [False, True], ids=["scada", "zero-injections"])
def test_crlb_fixed_is_the_bound_with_those_coordinates_known(zi, dense_max, monkeypatch):
    """crlb(..., fixed=) against the null space of the constraint gradients (the slack's
    tangential direction, a unit row per held coordinate, the precise rows), in a frame
    where the slack's angle is 28.6 degrees: a held slack coordinate holds its voltage."""
    monkeypatch.setattr(crlb_module, "DENSE_MAX_N", dense_max)
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    V = pf.V * np.exp(0.5j)
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1, zero_injection=zi)
    J = _jacobian(_pypower_h(net, ms), V)
    precise = ms.sigma < 1e-6 * np.median(ms.sigma)
    keep = ~precise
    F = J[keep].T @ (J[keep] / ms.sigma[keep, None] ** 2)
    for fixed in ([3], [s], [3, N + 7]):
        G = np.zeros((1 + len(fixed), 2 * N))
        G[0, s], G[0, N + s] = -V[s].imag, V[s].real
        G[np.arange(1, 1 + len(fixed)), fixed] = 1.0
        U = sla.null_space(np.vstack([G, J[precise]]))
        C = U @ np.linalg.inv(U.T @ F @ U) @ U.T
        bound = crlb_module.crlb(net, ms, V, fixed=fixed)
        scale = np.abs(C).max()
        np.testing.assert_allclose(bound.variance, np.diag(C), rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(bound.columns(np.arange(2 * N)), C, rtol=0,
                                   atol=1e-9 * scale)
        e = 0.01 * np.random.default_rng(0).standard_normal(len(ms))
        e[precise] = 0.0
        delta = C @ J[keep].T @ (e[keep] / ms.sigma[keep] ** 2)
        np.testing.assert_allclose(bound.linear_error(e), delta, rtol=0,
                                   atol=1e-9 * np.abs(delta).max())


def test_fixed_estimate_is_the_minimiser_over_the_free_coordinates():
    """Without a phasor the coordinates are held at the start rotated to the slack's angle
    0 and the estimate is then rotated by reference_angle (the Estimator's docstring):
    scipy's least_squares over the other coordinates of that frame gives the same state."""
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    V0 = pf.V * np.exp(0.5j)
    fixed = [3, N + 3]
    res = po.estimate(net, ms, x0=np.r_[V0.real, V0.imag], fixed=fixed, reference_angle=25)
    h = _pypower_h(net, ms)
    Vs = V0 * np.exp(-1j * np.angle(V0[s]))
    x0 = np.r_[Vs.real, Vs.imag]
    x0[N + s] = 0.0
    free = np.setdiff1d(np.arange(2 * N), fixed + [N + s])

    def fun(xf):
        x = x0.copy()
        x[free] = xf
        return (ms.value - h(x[:N] + 1j * x[N:])) / ms.sigma

    sol = least_squares(fun, x0[free], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    x = x0.copy()
    x[free] = sol.x
    V_ref = (x[:N] + 1j * x[N:]) * np.exp(1j * np.deg2rad(25))
    np.testing.assert_allclose(res.V, V_ref, rtol=0, atol=1e-8)
    assert res.V[3] == pytest.approx(Vs[3] * np.exp(1j * np.deg2rad(25)), abs=1e-15)


def test_fixing_every_coordinate_is_refused_when_built():
    """All coordinates but the slack's v_im, which the reference holds: refused by the
    constructor naming it (before, at the first estimate, 'pins every coordinate')."""
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    with pytest.raises(SolverError, match=rf"every one of the 28 .* but {N + s} \(v_im of the "
                                          rf"slack bus {net.slack_bus}\)"):
        po.Estimator(net, ms, fixed=[k for k in range(2 * N) if k != N + s])
    with pytest.raises(SolverError, match="every one of the 28 state coordinates: nothing"):
        po.Estimator(net, ms, fixed=range(2 * N))
    with pytest.raises(SolverError, match="`fixed` holds every state coordinate"):
        crlb_module.crlb(net, ms, pf.V, fixed=range(2 * N))


def test_estimator_crlb_holds_its_fixed_coordinates():
    """Estimator.crlb(V) of an Estimator with `fixed=` holds them as its estimates do: in
    the solver's frame (V rotated to the slack's angle 0), the dense reference's |V| and angle
    variances; before, the bound ignored them (as the table did)."""
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    V = pf.V * np.exp(0.5j)   # a frame where the slack's angle is 28.6 degrees
    for fixed in ([3], [s], [3, N + 7]):
        bound = po.Estimator(net, ms, fixed=fixed, reference_angle=25).crlb(V)
        Vs = V * np.exp(-1j * np.angle(V[s]))
        vm, va = _reference_std(net, ms, Vs, fixed + [N + s])
        np.testing.assert_allclose(np.sqrt(bound.magnitude_variance), vm, rtol=0,
                                   atol=1e-9 * vm.max())
        np.testing.assert_allclose(np.sqrt(bound.angle_variance), va, rtol=0,
                                   atol=1e-9 * va.max())
        np.testing.assert_allclose(bound.V, Vs, rtol=0, atol=1e-15)


def test_integral_float_fixed_reaches_the_observability_report():
    """`fixed=[3.0]` is index 3 to solve and the Estimator; an unobservable layout then
    raises NotObservableError as with [3] (before, the report's check refused 3.0 with an
    ObservabilityError about the Estimator's `fixed`).  Reference: case14 without any meter
    at buses 7 and 8 or on bus 8's branch, where bus 8 is unobservable by construction."""
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    at8 = np.flatnonzero((net.branch[:, 0] == 8) | (net.branch[:, 1] == 8))
    drop = np.isin(ms.bus, [7, 8]) | np.isin(ms.branch, at8)
    layout = ms.subset(np.flatnonzero(~drop))
    for fixed in ([3], [3.0], np.array([3.0])):
        with pytest.raises(po.NotObservableError, match="unobservable bus"):
            po.Estimator(net, layout, fixed=fixed).estimate()
    report = po.check_observability(po.Estimator(net, ms, fixed=[3.0]))
    assert report.observable and "coordinates [3] fixed by the caller" in report.reference


@pytest.mark.parametrize("fixed, reference, angle", [
    (lambda N, s: [s], "auto", 25.0),          # the slack's v_re: with the reference, V_s held
    (lambda N, s: [3], None, None),            # bus 4's v_re holds the rotation itself
    (lambda N, s: [s, N + s], None, None),
    (lambda N, s: [3, N + 3], None, None),
], ids=["slack v_re, 25 deg", "ref None v_re", "ref None slack", "ref None bus"])
def test_normalised_residuals_with_fixed_coordinates_that_hold_the_rotation(
        fixed, reference, angle):
    """The measurement table's r^N with the leverages of a dense QR of pypower's weighted
    Jacobian on the free coordinates (solver's frame).  Before, a fixed slack coordinate was
    taken for the reference and one more slack column dropped where a fixed coordinate held
    the rotation already: r^N off by up to 0.083 (of 2.77) on case14."""
    net, pf = case_truth("case14")
    N, s = net.n_bus, net.slack_index
    ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    held = fixed(N, s)
    res = po.estimate(net, ms, x0=np.r_[pf.V.real, pf.V.imag], fixed=held,
                      reference=reference, reference_angle=angle)
    V = res.V
    if reference == "auto":
        V = V * np.exp(-1j * np.angle(V[s]))
        held = held + [N + s]
    h = _pypower_h(net, ms)
    free = np.setdiff1d(np.arange(2 * N), held)
    Q, _ = np.linalg.qr(_jacobian(h, V)[:, free] / ms.sigma[:, None])
    leverage = np.sum(Q ** 2, axis=1)
    rn = np.abs((ms.value - h(res.V)) / ms.sigma) / np.sqrt(1 - leverage)
    np.testing.assert_allclose(res.measurements["normalized_residual"], rn, rtol=1e-8)


def test_a_magnitude_held_by_a_precise_row_has_a_finite_std():
    """A vm2 pseudo-measurement of sigma 1e-13 (a known |V|) at buses 3, 5-8: the bound of
    |V| there is sigma / (2 |V|) ~ 5e-14, below the rounding of the polar propagation
    (terms ~1e-6 p.u.^2); it came out negative, a NaN std in the bus table (which means
    'singular gain').  Now >= 0 and within that rounding of the closed form."""
    net, pf = case_truth("case14")
    base = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=1)
    for b in (3, 5, 6, 7, 8):
        k = net.bus_index[b]
        vm = abs(pf.V[k])
        extra = po.MeasurementSet.from_records(
            [dict(kind="vm2", bus=b, value=vm ** 2, sigma=1e-13)], net=net)
        res = po.estimate(net, po.MeasurementSet.concat([base, extra]))
        std = res.buses["vm_std"].to_numpy()
        assert np.all(np.isfinite(std)), b
        assert abs(std[k] - 1e-13 / (2 * vm)) < 1e-10
