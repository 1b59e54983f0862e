"""Sweep: the 2x2-block gain path against the scalar QDLDL path on many MATPOWER cases.

For each case (those whose power flow converges), SCADA only and SCADA + PMUs at a seeded
5 % of the buses, sigma 0.01, flat start: ``pmuse_opt.estimate`` with the block plan and
factorization (the default for networks) and with the scalar plan on QDLDL
(``solvers._linalg.BLOCK_MIN_PAIRED`` raised above 1, a benchmark-only switch), run
alternately (block first; the first block run of the process also loads the compiled
kernels).  Prints status, iterations and time of both, the largest difference of the two
estimates and the largest error against the power-flow truth.

    PYTHONPATH=. .venv/bin/python benchmarks/block_vs_scalar.py [--cases case57 case300 ...]
"""

from __future__ import annotations

import argparse
import os
import sys

try:
    from ._util import format_table, machine_line, timed
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line, timed

import numpy as np  # noqa: E402

import pmuse_opt as po  # noqa: E402
import pmuse_opt.linalg.normal as linalg  # noqa: E402

CASES = ("case57", "case89pegase", "case118", "case300", "case1354pegase", "case1888rte",
         "case2383wp", "case2736sp", "case3120sp", "case_ACTIVSg2000", "case6468rte",
         "case8387pegase")


def run(case: str) -> list[list[str]]:
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    rng = np.random.default_rng(1)
    pmu = np.sort(rng.choice(net.bus_ids, max(1, net.n_bus // 20), replace=False))
    rows = []
    for label, kw in (("SCADA", {}), ("SCADA + PMU 5 %", {"pmu": pmu})):
        ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3, **kw)
        out = {}
        for name, ratio in (("block", linalg.BLOCK_MIN_PAIRED), ("qdldl", 2.0)):
            saved = linalg.BLOCK_MIN_PAIRED
            linalg.BLOCK_MIN_PAIRED = ratio
            try:
                out[name] = timed(lambda: po.estimate(net, ms))
            finally:
                linalg.BLOCK_MIN_PAIRED = saved
        (a, ta), (b, tb) = out["block"], out["qdldl"]
        rows.append([case, label, str(net.n_bus), f"{a.status}/{a.nit}", f"{1e3 * ta:.1f}",
                     f"{b.status}/{b.nit}", f"{1e3 * tb:.1f}", f"{ta / tb:.2f}",
                     f"{np.abs(a.x - b.x).max():.1e}", f"{np.abs(a.V - pf.V).max():.1e}"])
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=list(CASES))
    args = p.parse_args(argv)
    print("#", machine_line())
    rows = []
    for case in args.cases:
        try:
            rows += run(case)
        except po.errors.PowerFlowError as exc:
            print(f"# {case}: skipped ({exc})")
        print(f"# {case} done", flush=True)
    print(format_table(("case", "set", "N", "block status/it", "block ms", "qdldl status/it",
                        "qdldl ms", "block / qdldl", "max|x_block - x_qdldl|",
                        "max|dV| truth"), rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
