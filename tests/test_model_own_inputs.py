"""The quadratic model and its targets on inputs of our own (review of the model area).

References: a dense Cholesky whitening ``L^{-1} (z - h)`` of the pairs' covariance.
"""
import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError
from .conftest import dense_covariance


def _pair_set():
    """case14 meters with three correlated pairs (one whose partner comes later)."""
    recs = [dict(kind="v_re", bus=2, value=1.0, sigma=0.01),
            dict(kind="v_im", bus=2, value=-0.1, sigma=0.02, partner=0, rho=0.6),
            dict(kind="p_inj", bus=7, value=0.0, sigma=1e-6),
            dict(kind="i_re", branch=3, side="to", value=0.3, sigma=0.01, partner=4, rho=-0.8),
            dict(kind="i_im", branch=3, side="to", value=0.2, sigma=0.03),
            dict(kind="p_flow", branch=0, side="from", value=1.5, sigma=0.01),
            dict(kind="q_flow", branch=0, side="from", value=-0.2, sigma=0.02, partner=5,
                 rho=0.3),
            dict(kind="vm2", bus=1, value=1.1, sigma=0.01)]
    return po.MeasurementSet.from_records(recs)


def test_model_targets_of_own_readings_whiten_as_the_dense_covariance():
    ms = _pair_set()
    net = po.load_case("case14")
    rng = np.random.default_rng(7)
    values = rng.normal(size=len(ms))
    model = po.build_model(net, ms).with_target(po.model_targets(ms, values))
    plain = po.build_model(net, ms.replace(partner=np.full(len(ms), -1), rho=np.zeros(len(ms))))
    z = np.r_[net.flat_state(), 1.0] + np.r_[0.01 * rng.normal(size=2 * net.n_bus), 0.0]
    C = dense_covariance(ms)
    r = values - plain.evaluate(z)
    # the whitened residuals' squared norm is r^T C^-1 r whatever the row order of a pair
    got = (model.b - model.evaluate(z)) / ms.sigma
    np.testing.assert_allclose(got @ got, r @ np.linalg.solve(C, r), rtol=1e-10)
    # a Series labelled with the set's labels, in another order, is read by its labels
    # (it was read by position: targets up to 1.4 off)
    order = rng.permutation(len(ms))
    s = pd.Series(values[order], index=np.asarray(ms.labels())[order])
    got = (po.model_targets(ms, s) - model.evaluate(z)) / ms.sigma
    np.testing.assert_allclose(got @ got, r @ np.linalg.solve(C, r), rtol=1e-10)


@pytest.mark.parametrize("pairs", [True, False])
@pytest.mark.parametrize("bad, match", [
    ("short", "one entry per measurement"),
    ("extra", "one entry per measurement"),
    ("nan", "entry 1 .*v_im at bus 2.* is nan"),
    ("complex", "real numbers"),
    ("2d", "one entry per measurement"),
    ("column", "one entry per measurement"),
    ("text", "real numbers"),
])
def test_model_targets_refuses_readings_that_do_not_fit_the_set(pairs, bad, match):
    """Readings of the wrong length were returned as they were (no pairs) or cut to the
    pairs' rows; NaN passed through; a complex array lost its imaginary part."""
    ms = _pair_set()
    if not pairs:
        ms = ms.replace(partner=np.full(len(ms), -1), rho=np.zeros(len(ms)))
    m = len(ms)
    v = np.linspace(0.1, 0.8, m)
    values = {"extra": np.r_[v, 1.0], "nan": np.where(np.arange(m) == 1, np.nan, v),
              "complex": v + 1j, "2d": np.vstack([v, v]),
              "column": v[:, None], "text": ["a"] * m, "short": [1.0, 2.0]}[bad]
    with pytest.raises(MeasurementError, match=match):
        po.model_targets(ms, values)


def test_constructor_takes_lists_and_refuses_labels_of_another_length():
    """QuadraticModel(...) with triplets as lists: kron_matrix and spectral_norm failed with
    a numpy length error (``ia * (n + 1)`` repeated the list), nnz and subset with
    AttributeError / TypeError; labels of another length failed as IndexError at the first
    message.  Reference: the dense forms written here."""
    from pmuse_opt.quadratic import QuadraticModel
    from pmuse_opt.errors import ModelError

    rows, ia, ib, vals = [0, 1, 1, 2], [0, 0, 1, 2], [0, 1, 0, 1], [1.5, 2.0, 2.0, -1.0]
    M = np.zeros((3, 3, 3))
    np.add.at(M, (rows, ia, ib), vals)
    q = QuadraticModel(n=2, m=3, rows=rows, ia=ia, ib=ib, vals=vals)
    z = np.array([0.7, -1.3, 1.0])
    h = np.einsum("a,iab,b->i", z, M, z)
    np.testing.assert_allclose(q.kron_matrix() @ np.kron(z, z), h, rtol=1e-15)
    np.testing.assert_allclose(q.subset([2, 0]).evaluate(z), h[[2, 0]], rtol=1e-15)
    assert q.nnz == 4
    assert np.isclose(q.spectral_norm(), np.linalg.norm(M.reshape(3, -1), 2), rtol=1e-12)
    with pytest.raises(ModelError, match="one entry per form"):
        QuadraticModel(n=2, m=3, rows=rows, ia=ia, ib=ib, vals=vals, labels=("a", "b"))
    with pytest.raises(ModelError, match="`ia` must"):
        QuadraticModel(n=2, m=3, rows=rows, ia=["x"] * 4, ib=ib, vals=vals)
