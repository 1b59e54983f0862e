"""Shared, cached test data: networks, power-flow truth and measurement sets."""

from __future__ import annotations

import functools
import os

os.environ.setdefault("MPLBACKEND", "Agg")
# Small dense SVDs are erratically slow with multi-threaded OpenBLAS on 2 cores:
# pin BLAS threads before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np
import pytest

import pmuse_opt as po

#: PMU placements used throughout the tests (IEEE 30: buses 1, 10, 12, 27).
PMU = {"case14": (1, 6, 9), "case30": (1, 10, 12, 27), "case57": (1, 12, 30, 45),
       "case118": (1, 30, 60, 90, 110), "case300": (1, 100, 200, 7049, 9001)}


@functools.lru_cache(maxsize=None)
def case_truth(name: str):
    """(Network, PowerFlowResult) of a case, solved once per test session."""
    net = po.load_case(name)
    return net, po.solve_power_flow(net)


@functools.lru_cache(maxsize=None)
def case_model(name: str, sigma: float = 0.0, seed: int = 0, pmu: bool = True):
    """(net, pf, measurements, model, weights) for SCADA (+ PMUs) with noise sigma."""
    net, pf = case_truth(name)
    ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name] if pmu else None, sigma=sigma,
                       rng=seed)
    model = po.build_model(net, ms)
    return net, pf, ms, model, 1.0 / ms.sigma


def random_starts(n_bus: int, count: int, seed: int):
    """Starts with v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)."""
    rng = np.random.default_rng(seed)
    return [np.concatenate([rng.uniform(0.5, 1.5, n_bus), rng.uniform(-0.5, 0.5, n_bus)])
            for _ in range(count)]


@pytest.fixture
def ieee30():
    return case_model("case30")


# Hypothesis: the same examples on every run (CI must not depend on the draw); the
# properties are still checked over many generated cases.
from hypothesis import settings as _hyp_settings  # noqa: E402

_hyp_settings.register_profile("pmuse", derandomize=True, deadline=None)
_hyp_settings.load_profile("pmuse")


def dense_covariance(ms):
    """The measurement covariance R written densely from ``sigma``, ``partner`` and ``rho``
    (a correlated pair's off-diagonal ``rho sigma_i sigma_p``): the tests' reference."""
    R = np.diag(ms.sigma ** 2)
    for i in np.flatnonzero(ms.partner >= 0):
        p = ms.partner[i]
        R[i, p] = R[p, i] = ms.rho[i] * ms.sigma[i] * ms.sigma[p]
    return R
