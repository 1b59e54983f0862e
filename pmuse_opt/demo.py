"""The main demo: IEEE 30-bus case, SCADA + PMUs, the model check and an estimate.

Run with ``make demo`` (or ``python -m pmuse_opt.demo``).
"""

from __future__ import annotations

import numpy as np

from . import build_model, load_case, solve_power_flow, synthesize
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


def main() -> None:
    rows = model_check()
    print("IEEE 30-bus: quadratic model z^T M_i z at the power-flow solution")
    print(f"{'kind':<8} {'count':>6} {'max |h - direct|':>18}")
    for k, n, err in rows:
        print(f"{k:<8} {n:>6} {err:>18.2e}")


if __name__ == "__main__":
    main()
