"""The main demo: IEEE 30-bus case (MATPOWER's ``case30``: Alsac & Stott's version of the
IEEE 30-bus data; the paper's figures are reproduced on it), SCADA + PMUs, the model check
and an estimate.

Run with ``make demo`` (or ``python -m pmuse_opt.demo``).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from . import build_model, estimate, load_case, solve_power_flow, synthesize
from .scenarios.reproduce import reproduce
from .solvers import CRITERIA
from .build import measurement_values


def model_check(case: str = "case30", pmu=(1, 10, 12, 27)) -> list[tuple[str, int, float]]:
    """Per kind: number of measurements and max |h(z_true) - direct complex value| (p.u.)."""
    net = load_case(case)
    pf = solve_power_flow(net)
    ms = synthesize(net, pf.V, "scada", pmu=pmu)
    model = build_model(net, ms)
    h = model.evaluate(np.append(pf.state, 1.0))
    direct = measurement_values(net, pf.V, ms.kind, ms.bus, ms.branch, ms.side)
    return [(k, int((ms.kind == k).sum()), float(np.abs(h - direct)[ms.kind == k].max()))
            for k in dict.fromkeys(ms.kind)]


def method_table(case: str = "case30", pmu=(1, 10, 12, 27), sigma: float = 0.01,
                 seed: int = 0) -> list[tuple[str, bool, int, float, float, float]]:
    """Every method on the same noisy data: (method, success, nit, ||eps||, err, seconds)."""

    net = load_case(case)
    pf = solve_power_flow(net)
    ms = synthesize(net, pf.V, "scada", pmu=pmu, sigma=sigma, rng=seed)
    rows = []
    for m in CRITERIA["wls"]:
        if m == "paper-eq5":  # thousands of iterations with noisy data (see docs/claims.md)
            continue
        res = estimate(net, ms, method=m)
        rows.append((m, res.success, res.nit, res.cost, float(np.abs(res.V - pf.V).max()),
                     float(res.history.seconds.sum())))
    return rows


def main(out: str = "out") -> None:
    rows = model_check()
    print("IEEE 30-bus (MATPOWER case30): quadratic model z^T M_i z at the power-flow solution")
    print(f"{'kind':<8} {'count':>6} {'max |h - direct|':>18}")
    for k, n, err in rows:
        print(f"{k:<8} {n:>6} {err:>18.2e}")
    print("\nIEEE 30-bus, SCADA + PMUs at 1, 10, 12, 27, noise sigma 0.01 p.u., flat start")
    print(f"{'method':<14} {'success':>7} {'iter':>5} {'||eps||':>10} {'max|V-Vtrue|':>13} "
          f"{'seconds':>8}")
    for m, ok, nit, cost, err, sec in method_table():
        print(f"{m:<14} {str(ok):>7} {nit:>5} {cost:>10.4f} {err:>13.2e} {sec:>8.3f}")
    print(f"\nReproducing the paper's Figs. 6-9 (quick) into {os.path.abspath(out)}/ ...")
    summary = reproduce(out, quick=True, progress=sys.stderr.isatty())
    print(f"alarms of the monitor (wind at bus 4 from 2 s to 14 s): "
          f"{[round(a, 2) for a in summary['alarms_s']]} s")
    print(f"best estimator during the wind event: {summary['fig9']['best_during_wind_event']}")
    print(f"figures: {', '.join(os.path.join(out, f) for f in summary['files'][:4])}")
    print(f"summary: {os.path.join(out, 'summary.md')}")


if __name__ == "__main__":
    main(*sys.argv[1:2])
