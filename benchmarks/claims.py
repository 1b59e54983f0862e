"""The paper's claims about Algorithm I, measured on IEEE 30 (numbers of docs/claims.md).

SCADA (exact values, sigma recorded 0.01) + PMUs at buses 1, 10, 12, 27; flat start and
20 seeded random starts (v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)).  For every method:
how many starts converge to the power-flow state (max error <= 1e-8), the iteration range,
how many runs had an increase of ||eps||, and the measured local order and rate.

Run: ``python benchmarks/claims.py [--starts 20]``
"""

from __future__ import annotations

import argparse
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

import pmuse_opt as po  # noqa: E402

METHODS = ("paper", "paper-eq5", "gauss-newton", "curvilinear", "lm", "als", "modified-als",
           "scipy-lm")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--max-iter", type=int, default=3000)
    args = ap.parse_args()
    net = po.load_case("case30")
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=[1, 10, 12, 27])
    model = po.build_model(net, ms)
    w = 1.0 / ms.sigma
    rng = np.random.default_rng(0)
    starts = [np.concatenate([rng.uniform(0.5, 1.5, net.n_bus), rng.uniform(-0.5, 0.5, net.n_bus)])
              for _ in range(args.starts)]
    print(f"IEEE 30, SCADA + PMU at 1, 10, 12, 27 (m = {model.m}, n = {model.n}), exact data, "
          f"sigma 0.01; {args.starts} random starts, max_iter {args.max_iter}\n")
    print("| method | flat: it | flat: order / rate | random: converged | random: it min–median–max "
          "| runs with an increase of ‖eps‖ |")
    print("|---|---|---|---|---|---|")
    for m in METHODS:
        opts = {"step": "svd"} if m == "paper" else {}
        flat = po.solve(model, net.flat_state(), weights=w, method=m, max_iter=args.max_iter, **opts)
        ok, its, inc = 0, [], 0
        for x0 in starts:
            r = po.solve(model, x0, weights=w, method=m, max_iter=args.max_iter, **opts)
            good = r.success and np.abs(r.x - pf.state).max() <= 1e-8
            ok += good
            its.append(r.nit)
            inc += bool(np.any(np.diff(r.history.cost) > 1e-12 * r.history.cost[:-1]))
        fl = f"{flat.nit}" + ("" if flat.success and np.abs(flat.x - pf.state).max() <= 1e-8
                              else " (not converged)")
        incs = "n/a (scipy reports no iterates)" if m.startswith("scipy") else f"{inc}/{len(starts)}"
        print(f"| {m} | {fl} | {flat.info['order']:.2f} / {flat.info['rate']:.3f} | "
              f"{ok}/{len(starts)} | {min(its)}–{int(np.median(its))}–{max(its)} | {incs} |")


if __name__ == "__main__":
    main()
