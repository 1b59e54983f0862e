"""case_ACTIVSg70k from flat: full SCADA plan + PMUs at every 100th bus, exact and noisy data.

Issue 16's goal is < 10 s and < 4 GB on one core.  Prints load, power-flow and estimate
times (the estimate includes the model build and the observability pre-check), iterations,
accuracy against the power-flow truth, and the peak resident memory of the process.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/activsg70k.py [--qdldl-only]

``--qdldl-only`` factors with QDLDL even when the optional CHOLMOD backend is installed (as
an install without the ``cholmod`` extra does).
"""

import argparse
import resource
import sys
import time

import pmuse_opt as po


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--qdldl-only", action="store_true",
                    help="factor with QDLDL even if CHOLMOD (cvxopt) is installed")
    args = ap.parse_args()
    if args.qdldl_only:
        import pmuse_opt.solvers._linalg as linalg

        linalg.CHOLMOD_MIN_N = sys.maxsize  # benchmark-only switch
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
        print(f"estimate sigma {sigma:<5g} {time.perf_counter() - t:6.1f} s, {res.nit} it, "
              f"success {res.success}, max |dV| {abs(res.V - pf.V).max():.2e} p.u.")
    print(f"peak RSS        {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:6.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
