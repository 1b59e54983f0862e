"""case_ACTIVSg70k from flat: full SCADA plan + PMUs at every 100th bus, exact and noisy data.

Issue 16's goal is < 10 s and < 4 GB on one core.  Prints load, power-flow and estimate
times (the estimate includes the model build and the observability pre-check), iterations,
accuracy against the power-flow truth, and the peak resident memory of the process.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python benchmarks/activsg70k.py \
        [--backend auto|qdldl|cholmod]

``--backend`` (benchmark-only switch): ``auto`` is the default path (the 2x2-block plan and
``L D L^T`` of the bus pairs); ``qdldl`` and ``cholmod`` plan the scalar gain and factor
it with QDLDL or with CHOLMOD (the optional ``cholmod`` extra), the paths before the block
factorization.
"""

import argparse
import resource
import sys
import time

import pmuse_opt as po


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=("auto", "qdldl", "cholmod"), default="auto",
                    help="auto: 2x2 blocks; qdldl / cholmod: the scalar plan on that backend")
    args = ap.parse_args()
    if args.backend != "auto":
        import pmuse_opt.solvers._linalg as linalg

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
        print(f"estimate sigma {sigma:<5g} {time.perf_counter() - t:6.1f} s, {res.nit} it, "
              f"success {res.success}, max |dV| {abs(res.V - pf.V).max():.2e} p.u.")
    print(f"peak RSS        {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:6.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
