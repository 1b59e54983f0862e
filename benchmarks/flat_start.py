"""Benchmark: the estimate from ``Network.flat_state()`` (every bus at the angle its phase
shifters give it, ``Network.phase_shift``) against the plain ``[1; 0]`` start, on the MATPOWER
cases with in-service phase shifters, and against a start along a breadth-first spanning tree
from the slack (each shift carried whole to the side beyond its branch: the rule the DC solve
replaced).

Per case: full SCADA plan, sigma 0.01, ``rng=3``, ``po.estimate`` (curvilinear) from each start;
iterations, success, the largest difference of the estimates (the same minimiser), and the time
of ``phase_shift`` (paid once per network; the first case includes numba's compilation).

Run:  .venv/bin/python benchmarks/flat_start.py [--cases case2383wp ...]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from _util import format_table, machine_line  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.sparse.csgraph import breadth_first_order  # noqa: E402

import pmuse_opt as po  # noqa: E402

CASES = ("case89pegase", "case1354pegase", "case2383wp", "case2869pegase", "case6468rte",
         "case9241pegase", "case_ACTIVSg10k", "case13659pegase")


def tree_angles(net) -> np.ndarray:
    """Each shift carried whole along a breadth-first tree from the slack."""
    on = np.flatnonzero(net.branch_in_service)
    f, t = net.branch_from[on], net.branch_to[on]
    N = net.n_bus
    first = {}
    for a, b, r in zip(f.tolist(), t.tolist(), on.tolist()):
        first.setdefault((min(a, b), max(a, b)), r)
    adj = sp.coo_matrix((np.ones(on.size), (f, t)), shape=(N, N)).tocsr()
    order, pred = breadth_first_order(adj, net.slack_index, directed=False,
                                      return_predecessors=True)
    theta = np.zeros(N)
    for v in order[1:]:
        u = int(pred[v])
        r = first[(min(u, v), max(u, v))]
        phi = np.deg2rad(net.branch[r, 9])
        theta[v] = theta[u] - phi if net.branch_from[r] == u else theta[u] + phi
    return theta


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    a = ap.parse_args(argv)
    print(machine_line() + "\n")
    rows = []
    for case in a.cases:
        net = po.load_case(case)
        t0 = time.perf_counter()   # before the power flow, which uses it (cached)
        theta = net.phase_shift
        dt = time.perf_counter() - t0
        pf = po.solve_power_flow(net)
        ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=3)
        on = net.branch_in_service & (net.branch[:, 9] != 0)
        starts = {"flat_state": net.flat_state(),
                  "[1; 0]": np.r_[np.ones(net.n_bus), np.zeros(net.n_bus)],
                  "tree": np.r_[np.cos(tree_angles(net)), np.sin(tree_angles(net))]}
        res = {k: po.estimate(net, ms, x0=x) for k, x in starts.items()}
        ref = res["flat_state"].V
        gap = max(float(np.abs(r.V - ref).max()) for r in res.values())
        rows.append([case, int(on.sum()), f"{np.abs(net.branch[on, 9]).max():.1f}",
                     f"{np.rad2deg(np.abs(theta).max()):.1f}",
                     *(f"{r.nit}{'' if r.success else ' (failed)'}" for r in res.values()),
                     f"{gap:.1e}", f"{1e3 * dt:.1f}"])
        print(f"{case} done", file=sys.stderr, flush=True)
    print(format_table(["case", "shifters", "max shift (deg)", "max angle of the start (deg)",
                        "iterations from flat_state", "from [1; 0]", "from the tree start",
                        "largest |dV| between the estimates", "phase_shift ms"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
