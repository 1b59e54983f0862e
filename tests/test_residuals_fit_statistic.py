"""The chi-square test of a series snapshot (residuals.fit_statistic) on a user's own
layouts.  References: the rank of the precise PMU rows' Jacobian from pypower's makeYbus on
the free coordinates (dense numpy), identify_bad_data's first round, pandas' own dtypes."""

import numpy as np

import pmuse_opt as po
from pmuse_opt.estimator import Estimator
# PMUs of sigma 1e-6 beside SCADA of 1e-2 (precise rows), and their rank from makeYbus
from tests.test_baddata_own_inputs import SIGMA, _phasor_rank


def test_series_dof_with_a_precise_pmu_on_a_fixed_bus():
    # case14 with the slack at 1.0 p.u., 0 degrees (the flat start), held there by the
    # user (fixed=) and seen by a precise PMU: its v_re, v_im rows constrain nothing left
    # free, nor does the part of its currents on bus 1.  The series counted the rank of the
    # precise rows on all 2N coordinates (dof 120); on the free ones, as identify_bad_data
    # counts them and the reference says, it is 118
    from pypower.api import case14
    ppc = case14()
    ppc["bus"][0, 7] = 1.0
    ppc["gen"][0, 5] = 1.0
    net = po.load_case(ppc)
    V = po.solve_power_flow(net).V
    assert abs(V[0] - 1.0) < 1e-12
    N = net.n_bus
    fixed = [0, N]
    ms = po.synthesize(net, V, "scada", pmu=(1, 6), sigma=SIGMA, rng=3)
    precise = ms.sigma < 1e-4
    free = [k for k in range(2 * N) if k not in fixed]
    dof = (len(ms) - int(precise.sum())) - (len(free) - _phasor_rank(ms.subset(precise), free))
    out = Estimator(net, ms, fixed=fixed).series(ms.value[None, :], x0="flat")
    assert out.success.all()
    rd = po.identify_bad_data(net, ms, fixed=fixed, max_removed=0).rounds[0]
    assert out.dof[0] == rd.dof == dof
    np.testing.assert_allclose(out.chi2[0], rd.chi2, rtol=1e-8)


def test_series_dof_beyond_fit_rank_max_in_blocks(monkeypatch):
    # more precise rows than FIT_RANK_MAX made the dof the upper bound m - n silently (the
    # series keeps no flag): here 22 precise rows with the limit at 20 gave dof 130.  The
    # PMUs at 1, 2 (sharing buses 1-5) and at 14 share no coordinate: blocks of 16 and 6
    # rows, each ranked, as identify_bad_data and the pypower reference count them
    import pmuse_opt.residuals as residuals
    from .conftest import case_truth

    net, pf = case_truth("case14")
    ms = po.synthesize(net, pf.V, "scada", pmu=(1, 2, 14), sigma=SIGMA, rng=4)
    precise = ms.sigma < 1e-4
    N = net.n_bus
    assert precise.sum() == 22
    monkeypatch.setattr(residuals, "FIT_RANK_MAX", 20)
    out = Estimator(net, ms).series(ms.value[None, :], x0="flat")
    rank = _phasor_rank(ms.subset(precise), list(range(2 * N)))
    dof = (len(ms) - 22) - (2 * N - rank)
    assert out.success.all() and dof < len(ms) - 2 * N
    assert out.dof[0] == po.identify_bad_data(net, ms, max_removed=0).rounds[0].dof == dof
    # one block beyond the limit: the upper bound, flagged as not exact
    model = po.build_model(net, ms)
    J, d, exact, dep = residuals.fit_statistic(model, 1.0 / ms.sigma, np.r_[pf.V.real,
                                               pf.V.imag], np.flatnonzero(precise), 2 * N)
    assert exact and d == dof
    monkeypatch.setattr(residuals, "FIT_RANK_MAX", 15)
    _, d, exact, dep = residuals.fit_statistic(model, 1.0 / ms.sigma, np.r_[pf.V.real,
                                               pf.V.imag], np.flatnonzero(precise), 2 * N)
    assert not exact and (d, dep) == (len(ms) - 2 * N, 0)
