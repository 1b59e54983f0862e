"""Benchmark: the ordering of the block graph, pmuse's AMD against SuiteSparse's.

For each case (full SCADA plan + PMUs at every 100th bus, sigma 0.01, the Jacobian at the
flat start, slack angle fixed) the block graph of :class:`pmuse_opt.linalg.BlockGainPlan`
is ordered three ways, alternating, medians of ``--repeat``:

* ``own`` -- ``linalg.block_ldl._amd`` followed by ``_postordered`` (what the plan uses);
* ``own, no postorder`` -- ``_amd`` alone (same fill, another column order);
* ``SuiteSparse`` -- SuiteSparse's AMD as shipped inside ``qdldl`` (``qdldl.Solver`` of a
  diagonally dominant matrix with the graph's pattern, its permutation read back: the
  constructor also factorizes, which is part of its cost).

Columns: ordering ms, block entries of ``L`` (the fill), and the numeric block ``L D L^T``
of the case's gain with that ordering (ms, median).

    PYTHONPATH=. .venv/bin/python benchmarks/block_ordering.py [--cases ...] [--repeat 9]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

try:
    from ._util import format_table, machine_line
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

import pmuse_opt as po  # noqa: E402
import pmuse_opt.linalg.block_ldl as ldl  # noqa: E402
from pmuse_opt.linalg import BlockGainPlan  # noqa: E402
from pmuse_opt.linalg.normal import _BlockLDL, free_partners  # noqa: E402


ORDERINGS = {
    "own": lambda p, a, n: ldl._postordered(p, a, ldl._amd(p, a, n), n),
    "own, no postorder": lambda p, a, n: ldl._amd(p, a, n),
    "SuiteSparse (qdldl)": lambda p, a, n: ldl.suitesparse_amd(p, a),
}


def _ms(fn, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def run(case, repeat):
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=net.bus_ids[::100], sigma=0.01, rng=0)
    model = po.build_model(net, ms)
    N = net.n_bus
    free = np.delete(np.arange(2 * N), N + net.slack_index)
    A = model.jacobian(np.append(net.flat_state(), 1.0), free)
    A.data *= np.repeat(1.0 / ms.sigma, np.diff(A.indptr))
    partner = free_partners(model.pairs, free)
    bp = BlockGainPlan(A, partner).bp
    col = np.repeat(np.arange(bp.nb), np.diff(bp.Ap))
    ip = np.empty(bp.nb, dtype=np.int64)      # back to the natural block order
    ip[np.argsort(bp.P[0::2])] = np.arange(bp.nb)
    r, c = ip[bp.Ai], ip[col]
    off = r != c
    G = sp.coo_matrix((np.ones(int(off.sum())), (r[off], c[off])), shape=(bp.nb, bp.nb))
    G = ((G + G.T) > 0).tocsr()
    G.sort_indices()
    ptr, adj = G.indptr.astype(np.int64), G.indices.astype(np.int64)
    for f in ORDERINGS.values():  # compile / load
        f(ptr, adj, bp.nb)
    times = {k: [] for k in ORDERINGS}
    for _ in range(repeat):  # alternating
        for k, f in ORDERINGS.items():
            times[k].append(_ms(lambda: f(ptr, adj, bp.nb), 1))
    rows = []
    saved = ldl._amd, ldl._postordered
    for k, f in ORDERINGS.items():
        perm = f(ptr, adj, bp.nb)
        ldl._amd = lambda p, a, n, perm=perm: perm            # the plan with this ordering
        ldl._postordered = lambda p, a, q, n: q
        try:
            plan = BlockGainPlan(A, partner)
        finally:
            ldl._amd, ldl._postordered = saved
        u = plan.values(A.data)
        F = _BlockLDL(plan)
        F.numeric(u)
        rows.append([case, str(bp.nb), k, f"{statistics.median(times[k]):.2f}",
                     str(plan.bp.nnz_l), f"{_ms(lambda: F.numeric(u), repeat):.2f}"])
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", nargs="+", default=["case2869pegase", "case9241pegase"])
    p.add_argument("--repeat", type=int, default=9)
    args = p.parse_args(argv)
    print("#", machine_line())
    rows = []
    for case in args.cases:
        rows += run(case, args.repeat)
    print(format_table(("case", "blocks", "ordering", "ordering ms", "blocks of L",
                        "numeric ms"), rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
