"""pmuse_opt.tracking.Tracker on a user's own stream, against references written here: a
pypower power flow per frame of case14 with drifting loads (the truth), and a dense
iterated extended Kalman filter in x with the measurement model from pypower's
``makeYbus`` (not the library's model)."""

import numpy as np
import pytest
from pypower.api import case14, ppoption, runpf
from pypower.ext2int import ext2int
from pypower.makeYbus import makeYbus

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError, ModelError
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.tracking import Tracker, spec_rows

N = 14
PMU_BUSES = (2, 6, 9)


def _truth(n_steps, rate, seed):
    """Bus voltages of pypower power flows of case14 with every load (PD, QD) scaled by
    its own random walk."""
    rng = np.random.default_rng(seed)
    base = case14()
    f = np.ones(N)
    out = []
    for _ in range(n_steps):
        f = f + rate * rng.standard_normal(N)
        c = case14()
        c["bus"][:, 2], c["bus"][:, 3] = base["bus"][:, 2] * f, base["bus"][:, 3] * f
        r, ok = runpf(c, ppoption(VERBOSE=0, OUT_ALL=0))
        assert ok
        out.append(r["bus"][:, 7] * np.exp(1j * np.deg2rad(r["bus"][:, 8])))
    return np.array(out)


def _layout(V):
    scada = po.synthesize(po.load_case("case14"), V, "scada", sigma=0.01, rng=0)
    pmu = MeasurementSet.from_records([{"kind": k, "bus": b, "value": 0.0, "sigma": 0.002}
                                       for b in PMU_BUSES for k in ("v_re", "v_im")])
    return MeasurementSet.concat([scada, pmu]), len(scada)


class _Model:
    """The rows of a layout from pypower's admittances: values and dense Jacobian at x."""

    def __init__(self, layout):
        ppi = ext2int(case14())
        Y, Yf, Yt = makeYbus(ppi["baseMVA"], ppi["bus"], ppi["branch"])
        self.Y, self.Yf, self.Yt = Y.toarray(), Yf.toarray(), Yt.toarray()
        self.f, self.t = ppi["branch"][:, 0].astype(int), ppi["branch"][:, 1].astype(int)
        fr = layout.to_frame()
        self.rows = [(str(r.kind), None if str(r.bus) == "<NA>" else int(r.bus) - 1,
                      None if str(r.branch) == "<NA>" else int(r.branch), r.side)
                     for r in fr.itertuples()]

    def __call__(self, x, idx=None):
        V = x[:N] + 1j * x[N:]
        I = self.Y @ V
        h, J = [], []
        for kind, b, br, side in (self.rows if idx is None else [self.rows[i] for i in idx]):
            row = np.zeros(2 * N)
            if kind in ("v_re", "v_im"):
                h.append(V[b].real if kind == "v_re" else V[b].imag)
                row[b if kind == "v_re" else N + b] = 1.0
            elif kind == "vm2":
                h.append(abs(V[b]) ** 2)
                row[b], row[N + b] = 2 * V[b].real, 2 * V[b].imag
            else:
                if kind in ("p_inj", "q_inj"):
                    k, Yb = b, self.Y[b]
                else:
                    k = self.f[br] if side == "from" else self.t[br]
                    Yb = self.Yf[br] if side == "from" else self.Yt[br]
                Ib = Yb @ V
                dr, di = V[k] * Yb.conj(), -1j * V[k] * Yb.conj()
                dr[k] += Ib.conj()
                di[k] += 1j * Ib.conj()
                part = np.real if kind[0] == "p" else np.imag
                h.append(part(V[k] * Ib.conj()))
                row[:N], row[N:] = part(dr), part(di)
            J.append(row)
        return np.array(h), np.array(J)


def _spec_T(model, spec_idx, x):
    """[ds/dx; d(slack angle)/dx] from the reference model (slack: bus 1)."""
    _, Js = model(x, spec_idx)
    r = np.zeros(2 * N)
    r[0], r[N] = -x[N], x[0]
    return np.vstack([Js, r])


def test_a_pmu_frame_in_kv_is_refused_by_row():
    """A PMU voltage phasor in kV (138 times its p.u. value) is a unit error (above
    VM_MAX, as read_measurements refuses it): refused, naming the row, before any work;
    the stream then goes on as if the frame had not come (the power flow's truth within
    0.01 p.u.).  Taken as a reading, that frame drove |V| to 158 p.u. and the filter stayed
    25 p.u. off twenty frames later."""
    Vt = _truth(60, 0.001, 0)
    lay, ns = _layout(Vt[0])
    model = _Model(lay)
    for form in ("dense", "information"):
        tr = Tracker(po.load_case("case14"), lay, form=form)
        noise = np.random.default_rng(1).standard_normal((60, len(lay))) * lay.sigma
        for k in range(60):
            z = model(np.r_[Vt[k].real, Vt[k].imag])[0] + noise[k]
            if k % 30:
                z[:ns] = np.nan
            if k == 40:
                with pytest.raises(MeasurementError, match=r"row 122 \(v_re at bus 2\).*unit"):
                    tr.step(k / 30, np.where(np.arange(z.size) >= ns, 138.0 * z, z))
            out = tr.step(k / 30, z)
        assert np.max(np.abs(out.V - Vt[-1])) < 0.01


def test_injection_random_walk_equals_a_dense_iterated_ekf():
    """Fixed process noise in injection space (nothing held): every step equals a dense
    iterated EKF in x with ``P_pred = P + dt M diag(d) M^T`` (M the first 2N - 1 columns of
    T^-1, relinearized at each scan and every 30 steps): the state, the covariance's
    diagonal, the innovations and their normalised values, NEES against the power flow's
    truth; scans aged by 5 frames (their variance grown by ``tau J M diag(d) M^T J^T``), a
    20-sigma PMU value (flagged, left out) and a dropout (zeros) of the PMU at bus 6."""
    net = po.load_case("case14")
    Vt = _truth(61, 0.002, 3)
    lay, ns = _layout(Vt[0])
    model = _Model(lay)
    spec = spec_rows(net).to_frame()
    spec_model = _Model.__new__(_Model)
    spec_model.__dict__.update(model.__dict__)
    spec_model.rows = [(str(r.kind), int(r.bus) - 1, None, None) for r in spec.itertuples()]
    d = np.linspace(1e-5, 3e-5, 2 * N - 1)
    dt, s2 = 1 / 30, np.asarray(lay.sigma) ** 2
    tr = Tracker(net, lay, process_noise=d, hold_constant=False, form="dense", p0=1e-2)
    x, P = net.flat_state(), 1e-2 * np.eye(2 * N)

    def relinearize(x):
        return np.linalg.inv(_spec_T(spec_model, None, x))[:, :2 * N - 1]

    M, since = relinearize(x), 0
    noise = np.random.default_rng(4).standard_normal((61, len(lay))) * lay.sigma
    bad, drop = 45, 50
    for k in range(61):
        xt = np.r_[Vt[k].real, Vt[k].imag]
        z = model(xt)[0] + noise[k]
        tau = np.zeros(z.size)
        if k % 30 == 5:     # the scan taken 5 frames before, with this frame
            z[:ns] = model(np.r_[Vt[k - 5].real, Vt[k - 5].imag])[0][:ns] + noise[k - 5, :ns]
            tau[:ns] = 5 * dt
        elif k % 30:
            z[:ns] = np.nan
        skip = []
        if k == bad:
            z[ns + 3] += 20 * 0.002
            skip = [ns + 3]
        if k == drop:
            z[ns + 2:ns + 4] = 0.0
            skip = [ns + 2, ns + 3]
        out = tr.step(k * dt, z, taken_at=k * dt - tau, truth=xt)
        # the reference
        Q = (M * d) @ M.T
        Pp = P if k == 0 else P + dt * Q
        idx = [i for i in np.flatnonzero(np.isfinite(z)) if i not in skip]
        h, J = model(x, idx)
        r2 = s2[idx] + tau[idx] * np.einsum("ij,jk,ik->i", J, Q, J)
        nu = z[idx] - h
        S = np.diag(J @ Pp @ J.T) + r2
        Lam, xi = np.linalg.inv(Pp), x.copy()
        for _ in range(20):
            hi, Ji = model(xi, idx)
            dx = np.linalg.solve((Ji.T / r2) @ Ji + Lam,
                                 (Ji.T / r2) @ (z[idx] - hi) - Lam @ (xi - x))
            xi = xi + dx
            if np.max(np.abs(dx)) < 1e-12:
                break
        Ji = model(xi, idx)[1]
        x, P = xi, np.linalg.inv((Ji.T / r2) @ Ji + Lam)
        since += 1
        if idx[0] < ns or since >= 30:    # a scan, or 30 steps
            M, since = relinearize(x), 0
        assert set(np.flatnonzero(out.flagged)) == set(skip)
        np.testing.assert_allclose(out.state, x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out.covariance_diag, np.diag(P), rtol=1e-8)
        np.testing.assert_allclose(out.innovation[idx], nu, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out.normalized_innovation[idx], nu / np.sqrt(S), rtol=0,
                                   atol=1e-8)
        e = x - xt
        assert out.nees == pytest.approx(e @ np.linalg.solve(P, e), rel=1e-8)


@pytest.mark.parametrize("stamp", [0.75, np.nan, -np.inf])
def test_a_bad_time_stamp_is_named_by_its_row(stamp):
    """A present row's ``taken_at`` after ``t`` or not finite is refused naming that row and
    its stamp (before, the message listed the first four stamps, here all valid), before
    any work; an absent row's stamp is not read."""
    net = po.load_case("case14")
    Vt = _truth(1, 0.0, 0)
    lay, _ = _layout(Vt[0])
    z = _Model(lay)(np.r_[Vt[0].real, Vt[0].imag])[0]
    ta = np.full(z.size, 0.5)
    ta[100] = stamp
    tr = Tracker(net, lay)
    with pytest.raises(MeasurementError, match=r"row 100 \(q_flow on branch 9 \(from\)\) has "
                                               + str(stamp)):
        tr.step(0.5, z, taken_at=ta)
    z[100] = np.nan
    out = tr.step(0.5, z, taken_at=ta)
    np.testing.assert_array_equal(out.state, Tracker(net, lay).step(0.5, z).state)


def test_a_non_finite_initial_state_or_truth_is_named_by_its_entry():
    """``x0`` or ``truth`` of the right length with a NaN or an infinity names the entry
    and its bus (before: the shape, the right one, or "NaN or infinity")."""
    net = po.load_case("case14")
    lay, _ = _layout(_truth(1, 0.0, 0)[0])
    V = np.ones(N, dtype=complex)
    V[3] = np.nan
    with pytest.raises(ModelError, match=r"`x0` must be finite; entry 3 \(the real part at "
                                         r"bus 4\) is nan"):
        Tracker(net, lay, x0=V)
    x = net.flat_state()
    x[N + 5] = np.inf
    with pytest.raises(ModelError, match=r"entry 19 \(the imaginary part at bus 6\) is inf"):
        Tracker(net, lay, x0=x)
    tr = Tracker(net, lay)
    Vt = _truth(1, 0.0, 0)[0]
    z = _Model(lay)(np.r_[Vt.real, Vt.imag])[0]
    with pytest.raises(ModelError, match=r"`truth` must be finite; entry 3 \(the real part "
                                         r"at bus 4\) is nan"):
        tr.step(0.0, z, truth=V)
    assert tr.step(0.0, z, truth=Vt).nees > 0     # the refused step left no trace


def test_a_voltage_part_just_above_three_pu_is_refused():
    # the bound is VM_MAX = 3 p.u. (as read_measurements'): a v_im of -3.2 is refused by
    # its row; a v_re of -2.9 (an outlier, not a unit error) is not this check's to refuse
    Vt = _truth(2, 0.001, 0)
    lay, ns = _layout(Vt[0])
    z = _Model(lay)(np.r_[Vt[0].real, Vt[0].imag])[0]
    tr = Tracker(po.load_case("case14"), lay, form="dense")
    big = z.copy()
    big[ns + 1] = -3.2
    with pytest.raises(MeasurementError, match=rf"row {ns + 1} \(v_im at bus .*3 p\.u\."):
        tr.step(0.0, big)
    ok = z.copy()
    ok[ns] = -2.9
    tr.step(0.0, ok)


def test_unix_time_stamps_computed_two_ways_are_not_after_t():
    # t = t0 + k/60 at Unix times beside pandas' stamp of the same instant: up to 2 ulps
    # (4.8e-7 s) apart; such a taken_at is the step's own time, not a stamp after it. The
    # aging is then 0 (the same step as without taken_at); a stamp a millisecond after t
    # is still refused
    import pandas as pd

    net = po.load_case("case14")
    Vt = _truth(1, 0.0, 0)
    lay, _ = _layout(Vt[0])
    z = _Model(lay)(np.r_[Vt[0].real, Vt[0].imag])[0]
    t0 = 1451606400.0
    ks = [k for k in range(1, 40) if (pd.Timestamp("2016-01-01", tz="UTC")
                                      + pd.to_timedelta(k / 60.0, unit="s")).timestamp()
          > t0 + k / 60.0]
    assert ks                                  # such frames exist
    k = ks[0]
    t = t0 + k / 60.0
    ta = (pd.Timestamp("2016-01-01", tz="UTC") + pd.to_timedelta(k / 60.0, unit="s")).timestamp()
    assert 0 < ta - t < 1e-6
    out = Tracker(net, lay).step(t, z, taken_at=ta)
    np.testing.assert_array_equal(out.state, Tracker(net, lay).step(t, z).state)
    with pytest.raises(MeasurementError, match="not after t"):
        Tracker(net, lay).step(t, z, taken_at=t + 1e-3)
