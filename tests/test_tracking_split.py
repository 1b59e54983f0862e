"""The tracker's split of the identified noise rows by what the PMUs tell each row apart from
the others (``noise_split="prior"``), against closed forms."""

import numpy as np
import pytest
from scipy.linalg import cholesky, solve_triangular

from pmuse_opt.errors import ModelError
from pmuse_opt.tracking import Tracker

from .test_tracking_noise_prior import case14, layout14  # noqa: F401  (fixtures)


def _frame(G, d, ddt, s2):
    """``S = s2 I + ddt G diag(d) G^T`` and its Cholesky factor's inverse, as the tracker's
    innovations carry them."""
    S = s2 * np.eye(G.shape[0]) + (G * (ddt * d)) @ G.T
    Ci = solve_triangular(cholesky(S, lower=True), np.eye(G.shape[0]), lower=True)
    return {"Sm": S, "Ci": Ci}


def test_shares_of_two_rows_seen_alike_are_their_shares_of_the_step(case14, layout14):
    """Rows 0 and 1 have the same column ``g`` (unit length), row 2 an orthogonal one, the
    other rows none; ``S = s^2 I + dt sum_i d_i g_i g_i^T``.  Along ``g``, ``g^T S^{-1} g =
    1 / (s^2 + dt (d_0 + d_1))``; with the other rows' steps known,
    ``1 / (s^2 + dt d_i)``; so ``e_i = (s^2 + dt d_i) / (s^2 + dt (d_0 + d_1))`` (the row's
    share of the step when ``dt d >> s^2``), ``e_2 = 1`` (seen apart) and 1 for the rows the
    frame does not see."""
    tr = Tracker(case14, layout14, form="dense", noise_split="prior")
    k, m = tr.n_noise, 6
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((m, 2)))
    G = np.zeros((m, k + 1))          # J_y: the noise rows, then the slack angle's column
    G[:, 0] = G[:, 1] = Q[:, 0]
    G[:, 2] = 2.0 * Q[:, 1]
    d = np.full(k, 1e-6)
    d[:3] = [3e-3, 1e-3, 5e-4]
    tr.d = d
    ddt, s2 = 1 / 30, 4e-6
    e = tr._shares(G, _frame(G[:, :k], d, ddt, s2), ddt)
    np.testing.assert_allclose(e[0], (s2 + ddt * d[0]) / (s2 + ddt * (d[0] + d[1])),
                               rtol=1e-9)
    np.testing.assert_allclose(e[1], (s2 + ddt * d[1]) / (s2 + ddt * (d[0] + d[1])),
                               rtol=1e-9)
    np.testing.assert_allclose(e[2:], 1.0, rtol=1e-9)
    assert e[1] < 0.3 < 0.7 < e[0]


def test_a_row_its_neighbour_hides_returns_to_its_prior(case14, layout14):
    """On one PMU frame that says nothing new (``dy = 0``, ``P_ii - base_i = dt r_i``: the
    Myers–Tapley estimate ``d_hat = r``) with the shares ``e_0 = 0.8``, ``e_1 = 0.2`` and 1
    elsewhere, ``r_i <- (1 - a) r_i + a (e_i d_hat_i + (1 - e_i) r_{i,0})`` moves row 1
    toward its prior by ``a (1 - e_1)`` of the gap, row 0 by ``a (1 - e_0)``, and leaves
    row 2 (seen apart) where it is (three rows that are not held)."""
    a, dt = 0.05, 1 / 30
    tr = Tracker(case14, layout14, form="dense", noise_split="prior", adapt_rate=a,
                 innovation_rate=0.0, q_init=1e-6)
    k = tr.n_noise
    i = np.setdiff1d(np.arange(k), tr._held)[:3]      # three rows that are not held
    r0 = tr._r0.copy()
    r = r0.copy()
    r[i] = [3e-3, 1e-3, 5e-4]
    tr._d_raw = r.copy()
    e = np.ones(k)
    e[i[:2]] = [0.8, 0.2]
    base = np.full(tr.n, 1e-4)
    Py = np.diag(np.concatenate([base[:k] + dt * r, base[k:]]))
    tr._identify_additive(Py, base, np.zeros(tr.n), dt, np.zeros(0), e)
    np.testing.assert_allclose(tr._d_raw[i], r[i] - a * (1 - e[i]) * (r[i] - r0[i]),
                               rtol=1e-9)
    np.testing.assert_allclose(tr._d_raw[i[2]], 5e-4, rtol=1e-9)
    drop = 1 - tr._d_raw[i] / r[i]        # about a (1 - e_i): 0.04, 0.01, 0
    assert drop[1] > 3.9 * drop[0] > 0
    np.testing.assert_allclose(tr.d[i], tr._d_raw[i], rtol=1e-12)   # gamma 1


@pytest.mark.parametrize("kw, words", [
    ({"noise_split": "posterior"}, "noise_split"),
    ({"noise_split": None}, "noise_split"),
    ({"noise_split": "prior", "process_noise": 1e-6}, "process_noise given"),
    ({"noise_split": "prior", "form": "information"}, "form='information'"),
])
def test_noise_split_is_validated(case14, layout14, kw, words):
    kw = {"form": "dense", **kw}
    with pytest.raises(ModelError, match=words):
        Tracker(case14, layout14, **kw)
