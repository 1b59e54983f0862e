"""case_ACTIVSg70k from flat: full SCADA plan + PMUs at every 100th bus, exact and noisy data.

Issue 16's goal is < 10 s and < 4 GB on one core.  Prints load, power-flow and estimate
times (the estimate includes the model build and the observability pre-check), iterations,
accuracy against the power-flow truth, and the peak resident memory of the process.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/activsg70k.py \
        [--backend auto|qdldl|cholmod] [--check-minimiser]

``--backend`` (benchmark-only switch): ``auto`` is the default path (the 2x2-block plan and
``L D L^T`` of the bus pairs); ``qdldl`` and ``cholmod`` plan the scalar gain and factor
it with QDLDL or with CHOLMOD (the optional ``cholmod`` extra), the paths before the block
factorization.
"""

import argparse
import resource
import sys
import time

import numpy as np

import pmuse_opt as po


def _peak_rss_kb() -> float:
    """High-water RSS of this process (kB): ``VmHWM`` of ``/proc/self/status``, not
    ``ru_maxrss``, which on Linux keeps the parent's peak across fork + exec (a child of a
    6 GB benchmark process would read 6 GB)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("auto", "qdldl", "cholmod"), default="auto",
                    help="auto: 2x2 blocks; qdldl / cholmod: the scalar plan on that backend")
    ap.add_argument("--check-minimiser", action="store_true",
                    help="re-estimate the noisy set from the power-flow truth")
    args = ap.parse_args()
    if args.backend != "auto":
        import pmuse_opt.linalg.normal as linalg

        linalg.BLOCK_MIN_PAIRED = 2.0  # benchmark-only switches: never the block plan
        if args.backend == "qdldl":
            linalg.CHOLMOD_MIN_N = sys.maxsize
        elif not linalg.cholmod_available():
            ap.error("--backend cholmod needs the optional cvxopt (pip install .[cholmod])")
    print(f"backend         {args.backend}")
    t = time.perf_counter()
    net = po.load_case("case_ACTIVSg70k")
    print(f"load_case       {time.perf_counter() - t:6.1f} s")
    t = time.perf_counter()
    pf = po.solve_power_flow(net)
    print(f"power flow      {time.perf_counter() - t:6.1f} s")
    for sigma in (0.0, 0.01):
        ms = po.synthesize(net, pf.V, "scada", pmu=net.bus_ids[::100], sigma=sigma, rng=0)
        t = time.perf_counter()
        res = po.estimate(net, ms)
        dv = abs(res.V - pf.V)
        print(f"estimate sigma {sigma:<5g} {time.perf_counter() - t:6.1f} s, {res.nit} it, "
              f"success {res.success}, max |dV| {dv.max():.2e} p.u., "
              f"{int((dv > 0.05).sum())} buses above 0.05, cost {res.cost:.10g}")
        if args.check_minimiser and sigma > 0:
            # the same minimiser from the power-flow truth? (a local minimum would differ)
            ref = po.estimate(net, ms, x0=pf.V)
            print(f"  from the truth: cost {ref.cost:.10g}, {ref.nit} it; max |V - V_flat| "
                  f"{abs(ref.V - res.V).max():.1e}; the worst buses |V| truth / estimate:")
            for k in dv.argsort()[-3:]:
                print(f"    bus {net.bus_ids[k]}: |dV| {dv[k]:.3f}, |V| {abs(pf.V[k]):.4f} / "
                      f"{abs(res.V[k]):.4f}, angle error {abs(np.angle(res.V[k] / pf.V[k])):.3f} rad")
    print(f"peak RSS        {_peak_rss_kb() / 1024:6.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
