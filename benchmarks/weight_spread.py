"""Characterisation: the solvers when old SCADA is down-weighted far below the PMUs.

The paper's procedure multiplies the SCADA weights by ``scada_weight(age, lambda)``, which
:func:`pmuse_opt.monitor.scada_weight` clips at ``min_weight = 1e-8``.  This script solves
case14 with full SCADA plus PMUs at buses 2, 6 and 9 (sigma 0.01 everywhere, ``rng=0``; the
PMUs alone leave bus 8 to the SCADA rows) with the SCADA weights multiplied by a factor
``f``, from the flat start, by each method of :func:`pmuse_opt.solve`.  The reference is an
independent Gauss-Newton iteration whose steps are ``numpy.linalg.lstsq`` (SVD) of the
weighted Jacobian: an orthogonal method, whose accuracy degrades like ``cond(W J)``, not its
square.  Per factor and method: ``success``, the status, the iterations and the largest
distance from the reference's minimiser.

Below ``f ~ 1e-3`` the PMU rows weigh more than ``PRECISE_WEIGHT_RATIO`` (1e3) times the
median weight and are handled as constraints.  Hachtel's augmented form (eq. (K2) of
:mod:`pmuse_opt.linalg.normal`) is built for independent, consistent constraints (zero
injections); thirty noisy PMU rows for 28 unknowns are redundant and inconsistent, and the
multipliers of their inconsistency are ``(w_pmu / w_scada)^2`` times their residuals, which
rounding carries into the step.  On the dense path such rows go to a row-sorted QR of the
weighted Jacobian instead; the sparse path (``--case`` a case beyond ``use_dense``, e.g.
case118 with ``--pmu`` buses) still takes (K2).  ``--ratio`` sets the threshold for one run
(e.g. 1e6: the normal equations (K1) then serve up to ``f ~ 1e-6``).

Run:  .venv/bin/python benchmarks/weight_spread.py [--case case14 --pmu 2 6 9] [--ratio 1e3]
      [--methods ...]
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from _util import format_table, machine_line  # noqa: E402

import numpy as np  # noqa: E402

import pmuse_opt as po  # noqa: E402
import pmuse_opt.linalg.normal as normal  # noqa: E402
from pmuse_opt.build import build_model  # noqa: E402
from pmuse_opt.solvers import solve  # noqa: E402

FACTORS = (1.0, 1e-2, 1e-3, 1e-4, 3e-5, 1e-5, 1e-6, 1e-7, 1e-8)
METHODS = ("curvilinear", "gauss-newton", "lm", "scipy-trf")


def lstsq_minimiser(model, w, x0, iters: int = 60) -> np.ndarray:
    """Gauss-Newton with SVD steps on ``W J`` (independent of the package's kernels)."""
    x = x0.copy()
    for _ in range(iters):
        z = np.append(x, 1.0)
        r = w * (model.b - model.evaluate(z))
        A = model.jacobian(z, dense=True) * w[:, None]
        y = np.linalg.lstsq(A, r, rcond=None)[0]
        x += y
        if np.linalg.norm(y) <= 1e-14 * (1.0 + np.linalg.norm(x)):
            break
    return x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ratio", type=float, default=normal.PRECISE_WEIGHT_RATIO,
                    help="PRECISE_WEIGHT_RATIO for this run (default the package's)")
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--case", default="case14")
    ap.add_argument("--pmu", nargs="+", type=int, default=[2, 6, 9])
    a = ap.parse_args(argv)
    normal.PRECISE_WEIGHT_RATIO = a.ratio
    net = po.load_case(a.case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=a.pmu, sigma=0.01, rng=0)
    model = build_model(net, ms)
    scada = ms.source == "scada"
    rows = []
    for f in FACTORS:
        w = 1.0 / ms.sigma
        w[scada] *= f
        x_ref = lstsq_minimiser(model, w, net.flat_state())
        for m in a.methods:
            r = solve(model, net.flat_state(), weights=w, method=m)
            rows.append([f"{f:g}", m, str(bool(r.success)), r.status, r.nit,
                         f"{np.max(np.abs(r.x - x_ref)):.1e}", r.message[:60]])
    print(machine_line())
    print(f"{a.case}, SCADA + PMUs at {', '.join(map(str, a.pmu))}, sigma 0.01; "
          f"PRECISE_WEIGHT_RATIO = {a.ratio:g}")
    print(format_table(["SCADA factor", "method", "success", "status", "iterations",
                        "max |x - lstsq|", "message"], rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
