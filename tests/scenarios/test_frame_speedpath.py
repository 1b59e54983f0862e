"""The streaming estimators' fast path (FrameSolver) gives the frames of the old path.

Reference: the same estimator classes with ``fast_frames=False`` (``pmuse_opt.solve`` at
every frame), fed frame by frame from the fast run's previous estimate, so each frame is
compared from the same start (a chained comparison would also compare rounding-level
stopping decisions of earlier frames).  The two paths round differently (the frame loop
is compiled for the host CPU), so a stopping test decided a rounding apart may take one
more step: iterations are compared within one, states to 1e-10 -- or, where one of the
two stopped at the rounding level of the cost (status 3: the exact model of the step
predicts no decrease beyond ``1e-14 ||eps||``), to the distance that stop determines the
state to, ``||dx|| <= sqrt(2e-14) ||eps|| / s_min(W J)`` (measured: 8.3e-10 on one frame with
numba's generic target, against a bound of 5.8e-9 there).
"""

import numpy as np
import pytest

from pmuse_opt.build import build_model
from pmuse_opt.errors import ScenarioError
from pmuse_opt.measurements import MeasurementSet
from pmuse_opt.scenarios import make_scenario, make_streams, run_estimators
from pmuse_opt.scenarios.estimators import ESTIMATORS, Frame, StreamSetup


@pytest.fixture(scope="module")
def streams():
    sc = make_scenario("case30", t_start=0.0, t_end=4.0, seed=0)  # 120 frames, 2 scans
    return make_streams(sc, seed=1)


def _setup(st, method, fast):
    model = build_model(st.scenario.net, MeasurementSet.concat([st.scada, st.pmu]))
    return StreamSetup(streams=st, model=model, w_scada=1.0 / st.scada.sigma,
                       w_pmu=1.0 / st.pmu.sigma, method=method, max_iter=300,
                       fast_frames=fast)


def _rounding_stop(est, setup, frame, x):
    """``sqrt(2e-14) ||eps|| / s_min(W J)`` at ``x`` for the estimator's frame problem: how
    far from the minimiser a stop at the cost's rounding level can be."""
    if hasattr(est, "_model"):     # hybrid: pseudo-measurements + PMUs
        model, w = est._model, est._weights
        b = np.concatenate([est._pseudo_values, frame.pmu_values])
    else:                          # proposed: the scan (weighted by the monitor) + PMUs
        model = setup.model
        w = np.concatenate([setup.w_scada * frame.scada_weight, setup.w_pmu])
        b = np.concatenate([setup.streams.scada_values[frame.scan], frame.pmu_values])
    z = np.append(x, 1.0)
    eps = w * (b - model.evaluate(z))
    A = w[:, None] * model.jacobian(z, dense=True)
    s_min = np.linalg.svd(A, compute_uv=False).min()
    return float(np.sqrt(2e-14) * np.linalg.norm(eps) / s_min)


@pytest.mark.parametrize("method", ["curvilinear", "gauss-newton"])
def test_frames_equal_the_solve_path(streams, method):
    st = streams
    names = ("hybrid", "proposed")
    run = run_estimators(st, names=names, method=method, fast_frames=True)
    setup = _setup(st, method, fast=False)
    is_scan = np.zeros(st.n_frames, dtype=bool)
    is_scan[st.scada_frames] = True
    for name in names:
        ref = ESTIMATORS[name](setup)
        assert getattr(ref, "_solver", None) is None  # the old path
        compared = 0
        for k in range(st.n_frames):
            frame = Frame(index=k, scan=st.last_scan(k), pmu_values=st.pmu_values[k],
                          scada_weight=float(run.scada_weight[k]))
            if is_scan[k]:
                ref.scan(frame, run.states[name][k])
                continue
            ref.previous = run.states[name][k - 1]
            out = ref.update(frame)
            assert abs(out.iterations - run.iterations[name][k]) <= 1, (name, k)
            assert out.success and not run.failures[name][k]
            np.testing.assert_allclose(run.states[name][k], out.state, rtol=0,
                                       atol=max(1e-10, _rounding_stop(ref, setup, frame,
                                                                      out.state)),
                                       err_msg=f"{name}, frame {k}")
            compared += 1
        assert compared == st.n_frames - st.scada_frames.size


def test_algorithm_one_keeps_its_path(streams, monkeypatch):
    """With Algorithm I every frame still goes through pmuse_opt.solve(method="paper")."""
    from pmuse_opt.scenarios.estimators import hybrid, proposed

    st = streams
    setup = _setup(st, "paper", fast=True)
    assert ESTIMATORS["proposed"](setup)._solver is None
    assert ESTIMATORS["hybrid"](setup)._solver is None
    calls = []
    for module in (proposed, hybrid):
        real = module.solve
        monkeypatch.setattr(module, "solve", lambda *a, _real=real, **k:
                            calls.append(k["method"]) or _real(*a, **k))
    start = int(st.scada_frames[1])  # the last 60 frames only: Algorithm I is slow
    run_estimators(st, names=("hybrid", "proposed"), method="paper", start=start,
                   max_iter=3)
    assert calls == ["paper"] * (2 * (st.n_frames - start - 1))


def test_fast_frames_is_validated(streams):
    with pytest.raises(ScenarioError, match="fast_frames"):
        run_estimators(streams, names=("intuitive",), fast_frames="yes")
