"""Bad data on a user's own sets (review with own inputs).  References: the rank of the
precise rows' Jacobian from pypower's makeYbus (dense numpy), a Monte Carlo of the
chi-square statistic on clean data, and the docs (the normalised residuals are WLS only)."""

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import BadDataError
from pmuse_opt.residuals import normalised_residuals

from .conftest import case_truth

#: PMUs of sigma 1e-6 beside SCADA of 1e-2: weights 1e4 times the median, precise rows
SIGMA = {"default": 1e-2, "v_re": 1e-6, "v_im": 1e-6, "i_re": 1e-6, "i_im": 1e-6}


def _phasor_rank(ms, free=None) -> int:
    """Rank of the Jacobian of the PMU rows (linear in V = v_re + j v_im) on the
    coordinates ``free`` of [v_re; v_im] (default all 2N), from pypower's makeYbus
    (independent of pmuse's model)."""
    from pypower.api import case14, ext2int, makeYbus
    i2 = ext2int(case14())
    _, Yf, Yt = (Y.toarray() for Y in makeYbus(i2["baseMVA"], i2["bus"], i2["branch"]))
    N = i2["bus"].shape[0]
    rows = []
    for k, b, br, sd in zip(ms.kind, ms.bus, ms.branch, ms.side):
        if k in ("v_re", "v_im"):
            M = np.eye(N)[int(b) - 1]          # case14's buses are 1..14 in order
        elif k in ("i_re", "i_im"):
            M = (Yf if sd == "from" else Yt)[br]
        else:
            continue
        rows.append(np.r_[M.real, -M.imag] if k.endswith("re") else np.r_[M.imag, M.real])
    J = np.array(rows)
    return int(np.linalg.matrix_rank(J if free is None else J[:, free], tol=1e-9))


def test_chi_square_dof_with_dependent_precise_rows():
    # PMUs at 1, 2, 6, 9 (sigma 1e-6) overlap: their 36 precise rows see the voltages of 13
    # buses, rank 26.  They constrain 26 coordinates, not 36: dof = (m - 36) - (2N - 26) = 120.  It was
    # m - 2N = 130, and on clean data J has mean 120 (Monte Carlo below): p-values too
    # large, the chi-square test blind to errors of about 10 in J.
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=(1, 2, 6, 9), sigma=SIGMA, rng=0)
    p = int(np.count_nonzero(ms.sigma < 1e-4))
    rank = _phasor_rank(ms)
    assert (p, rank) == (36, 26)
    dof = (len(ms) - p) - (2 * net.n_bus - rank)
    rd = po.identify_bad_data(net, ms).rounds[0]
    assert rd.dof == dof == 120
    # Monte Carlo: J of clean sets has mean dof (sd of the mean sqrt(2 dof / 80) = 1.7)
    J = [po.identify_bad_data(net, po.synthesize(net, pf.V, "scada", pmu=(1, 2, 6, 9),
                                                 sigma=SIGMA, rng=100 + s),
                              max_removed=0).rounds[0].chi2 for s in range(80)]
    assert abs(np.mean(J) - dof) < 4 * np.sqrt(2 * dof / len(J))


@pytest.mark.parametrize("criterion", ["lav", "huber"])
def test_normalised_residuals_refuse_a_robust_fit(criterion):
    # the hat matrix is that of WLS (docs/bad_data.md; the result table gives NaN for a
    # robust fit): a LAV or Huber estimate was taken and analysed as if it were WLS
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=(1, 6, 9), sigma=0.01, rng=1)
    res = po.estimate(net, ms, criterion=criterion)
    with pytest.raises(BadDataError, match=f"criterion='{criterion}'"):
        normalised_residuals(net, ms, res)
    assert np.isnan(res.measurements["normalized_residual"].to_numpy(dtype=float)).all()


def test_normalised_residuals_refuse_a_model_of_other_meters():
    # a model of the same size for other meters (here the rows in another order) was taken:
    # r^N up to 342 on a clean case14 set whose largest r^N is 3.4 (dense covariance)
    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=(1, 6, 9), sigma=0.01, rng=1)
    other = ms.subset(np.r_[np.arange(1, len(ms)), 0])
    res = po.estimate(net, other)
    with pytest.raises(BadDataError, match="row 0 is p_inj at bus 1, the set's p_inj at bus 2"):
        normalised_residuals(net, other, res, model=po.build_model(net, ms))
    # a correlated pair whose sigma ratio differs: the model's whitened row is another one
    re, im = (int(np.flatnonzero((ms.kind == k) & (ms.bus == 6))[0]) for k in ("v_re", "v_im"))
    s, partner, rho = ms.sigma.copy(), np.full(len(ms), -1), np.zeros(len(ms))
    s[im], partner[im], rho[im] = 0.02, re, 0.5
    paired = ms.replace(sigma=s, partner=partner, rho=rho)
    res = po.estimate(net, paired)
    model = po.build_model(net, paired.replace(sigma=ms.sigma))
    with pytest.raises(BadDataError, match="another sigma ratio"):
        normalised_residuals(net, paired, res, model=model)
    normalised_residuals(net, paired, res, model=po.build_model(net, paired))  # its own: taken
