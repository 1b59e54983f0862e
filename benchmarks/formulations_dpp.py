"""Formulations benchmark: DPP re-solve speed-up, reduced vs direct posing, cross-check
tables (case14/30/57, ``formulations.crosscheck_case``) and Shor SDP results.  The accuracy
of Clarabel against the closed forms, setting by setting, is ``benchmarks/clarabel_accuracy.py``.
Run with threads pinned:

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/formulations_dpp.py [--quick]
"""

from __future__ import annotations

import time

import numpy as np

import formulations as F
import pmuse_opt


def dpp_speedup(m: int, n: int, posing: str, name: str = "tikhonov", solver: str = "CLARABEL",
                resolves: int = 5, seed: int = 0):
    rng = np.random.default_rng(seed)
    states = [F.StepState(rng.standard_normal((m, n)) * 100, rng.standard_normal(m) * 10, 1e4)
              for _ in range(resolves + 1)]
    form = F.get(name).for_state(states[0], posing=posing)
    times = []
    for s in states:
        t0 = time.perf_counter()
        form.solve(s, solver, tight=False, accept_inaccurate=True)
        times.append(time.perf_counter() - t0)
    return times[0], float(np.median(times[1:]))


def main(quick: bool = False, sdp_only: bool = False):
    if sdp_only:
        return sdp()
    print("## DPP: first solve (compiles) vs later solves (parameter update only)")
    print(f"{'formulation':<13} {'posing':<8} {'m x n':>10} {'first [s]':>10} {'later [s]':>10} {'ratio':>7}")
    sizes = [(296, 60, "reduced"), (296, 60, "direct"), (1000, 236, "reduced"),
             (1000, 236, "direct"), (6000, 600, "reduced")]
    if quick:
        sizes = sizes[:3]
    for m, n, posing in sizes:
        for name in ("tikhonov", "trust-region"):
            first, later = dpp_speedup(m, n, posing, name)
            print(f"{name:<13} {posing:<8} {f'{m}x{n}':>10} {first:>10.3f} {later:>10.3f} "
                  f"{first / later:>7.1f}")
    print()
    for case, pmu in (("case14", [1]), ("case30", [1, 10, 12, 27]), ("case57", [1, 10, 20, 30])):
        print(F.crosscheck_case(case, pmu, iterations=10).render())
        print()
    sdp()


def sdp():
    print("## Shor SDP")
    for case, pmu, solver in (("case9", [1], "CLARABEL"), ("case14", [1], "CLARABEL"),
                              ("case30", [1, 10, 12, 27], "SCS"),
                              ("case30", [1, 10, 12, 27], "CLARABEL")):
        net = pmuse_opt.load_case(case)
        V = pmuse_opt.solve_power_flow(net).V
        truth = np.concatenate([V.real, V.imag])
        for sigma in (0.0, 0.01):
            ms = pmuse_opt.synthesize(net, V, "scada", pmu=pmu, sigma=sigma, rng=1)
            model = pmuse_opt.build_model(net, ms)
            cert = F.certificate(model, net.flat_state(), weights=1 / ms.sigma, solver=solver,
                                 accept_inaccurate=True)
            r = cert.sdp
            print(f"{case} {solver:<8} sigma={sigma}: {r.status}, rank {r.rank}, "
                  f"max|x_sdp - x_true| {np.max(np.abs(r.x - truth)):.1e}, bound {cert.bound:.6g}, "
                  f"local {cert.local:.6g}, gap {cert.gap:.3g} (rel {cert.rel_gap:.2e}), "
                  f"{r.wall_time:.2f} s")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller problems, fewer re-solves")
    ap.add_argument("--sdp", action="store_true", help="the Shor SDP results only")
    args = ap.parse_args()
    main(quick=args.quick, sdp_only=args.sdp)
