"""Benchmark: the linear rate of Algorithm I (``method="paper"``, ``step="sparse"``) against
its prediction, the weight-scale experiment, and descent failures of step (8) vs (5).

Data: exact SCADA (P/Q injections, P/Q flows at both ends, |V|^2) plus PMUs (case30: buses
1, 10, 12, 27 as in the tests; other cases: every 100th bus id), values without noise,
recorded sigma 0.01 (so W = 100 I).  Every PMU bus contributes V and all incident branch
currents (``synthesize``).

1. Rate table, per case:
   * ``mu = ||W Atil||_2`` (``Problem.mu``: sparse ``eigsh`` on the Gram of ``W Atil``);
   * ``s_min`` — smallest singular value of the weighted Jacobian ``A`` at the true state:
     dense SVD for n <= 1200, otherwise ``eigsh(A^T A, k=1, sigma=0)`` (shift-invert at 0,
     smallest eigenvalue, square root);
   * predicted rate ``mu / (s_min^2 + mu)`` and the iterations for a 1e-10 reduction,
     ``log(1e-10) / log(rate)``;
   * measured rate from a run limited to ``--iters`` iterations (default 300) from the flat
     start: median of ``s_{k+1}/s_k`` (step norms) over the last 50 steps above
     ``1e-9 (1 + ||x||)``, and the same from the true error ``||x_k - x_true||``;
   * Gauss–Newton and curvilinear iteration counts (flat start, default stopping rule).
2. Weight scale on case30: the same exact data recorded with sigma = 1 ... 1e-4; Algorithm I
   from flat with the default stopping rule of ``pmuse_opt.solve`` (``||eps|| <= 1e-12
   max(1, ||W b||)`` or ``||dx|| <= 1e-12 (1e-12 + ||x||)``), at most ``--max-iter`` iterations.
3. Descent failures on case30 at sigma 0.01: 100 random starts (v_re ~ U(0.5, 1.5),
   v_im ~ U(-0.5, 0.5), seed 2024), <= 60 iterations each, step (8) (``paper``, sparse) and
   problem (5) as printed (``paper-eq5``, SVD step), alternating: runs in which ``||eps||``
   increased at some iteration, steps that increased it, worst relative increase.

Run:  OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python \
          benchmarks/paper_rate.py [--quick] [--cases case30 case118 ...] [--iters 300]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

try:
    from . import _util  # noqa: F401  (pins BLAS threads before numpy)
    from ._util import format_table, machine_line, timed
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line, timed

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

import pmuse_opt as po  # noqa: E402
from pmuse_opt.solvers._core import Problem  # noqa: E402
from pmuse_opt.linalg.normal import gram  # noqa: E402

CASES = ("case30", "case118", "case300", "case2869pegase")
QUICK_CASES = ("case30", "case118", "case300")
SIGMA_REC = 0.01
CASE30_PMU = (1, 10, 12, 27)
DENSE_SVD_N = 1200
REDUCTION = 1e-10
SIGMAS = (1.0, 0.1, 0.01, 1e-3, 1e-4)


def pmu_buses(net) -> list[int]:
    if net.n_bus == 30:
        return list(CASE30_PMU)
    return [int(b) for b in net.bus_ids[::100]]


def data(name: str, sigma_rec: float = SIGMA_REC, net=None, V=None):
    net = po.load_case(name) if net is None else net
    if V is None:
        V = po.solve_power_flow(net).V
    ms = po.synthesize(net, V, "scada", pmu=pmu_buses(net), sigma=0.0, record_sigma=sigma_rec)
    return net, V, ms


def iters_for(rate: float) -> float:
    if not (0.0 < rate < 1.0):
        return float("inf") if rate >= 1.0 else float("nan")
    return math.log(REDUCTION) / math.log(rate)


def tail_rate(seq, floor: float, last: int = 50) -> float:
    s = np.asarray(seq, dtype=float)
    s = s[np.isfinite(s) & (s > floor)]
    if s.size < 3:
        return float("nan")
    return float(np.median((s[1:] / s[:-1])[-last:]))


def smallest_singular(A) -> tuple[float, str]:
    n = A.shape[1]
    if n <= DENSE_SVD_N:
        s = np.linalg.svd(A.toarray() if hasattr(A, 'toarray') else A, compute_uv=False)
        return float(s.min()), "dense SVD"
    lam = spla.eigsh(gram(A), k=1, sigma=0.0, which="LM", return_eigenvectors=False)[0]
    return float(np.sqrt(max(lam, 0.0))), "eigsh(A^T A, sigma=0)"


def rate_case(name: str, iters: int) -> dict:
    net, V, ms = data(name)
    model = po.build_model(net, ms)
    x_true = np.concatenate([V.real, V.imag])
    prob = Problem(model, 1.0 / ms.sigma, x_true)
    mu, t_mu = timed(lambda: prob.mu)
    A = prob.jacobian(x_true)
    (s_min, how), t_s = timed(lambda: smallest_singular(A))
    row = {"case": name, "n": model.n, "m": model.m, "pmu": len(pmu_buses(net)), "mu": mu,
           "s_min": s_min, "how": how, "t_mu": t_mu, "t_s": t_s}
    if model.n <= DENSE_SVD_N and name == "case300":  # cross-check the sparse route
        lam = spla.eigsh(gram(A), k=1, sigma=0.0, which="LM", return_eigenvectors=False)[0]
        row["check"] = f"case300: eigsh(A^T A, sigma=0) gives s_min {np.sqrt(lam):.6g} " \
                       f"(dense SVD {s_min:.6g})"
    row["pred"] = mu / (s_min**2 + mu)
    errs = []
    res, t = timed(lambda: po.estimate(
        net, ms, method="paper", step="sparse", max_iter=iters, check_observability=False,
        callback=lambda k, x, c: errs.append(float(np.linalg.norm(x - x_true)))))
    xn = 1.0 + float(np.linalg.norm(res.x))
    row.update(p_nit=res.nit, p_status=res.status, p_s=t,
               p_it_ms=1e3 * float(np.median(res.history.seconds[1:])),
               meas_step=tail_rate(res.history.step[1:], 1e-9 * xn),
               meas_err=tail_rate(errs, 1e-9 * xn),
               err_end=errs[-1] if errs else float("nan"))
    for meth, key in (("gauss-newton", "gn"), ("curvilinear", "cv")):
        r, t = timed(lambda: po.estimate(net, ms, method=meth, check_observability=False))
        row[key] = r.nit
        row[key + "_ok"] = r.success
        row[key + "_err"] = float(np.linalg.norm(r.x - x_true))
        row[key + "_s"] = t
    return row


def weight_scale(max_iter: int) -> list[list]:
    net = po.load_case("case30")
    V = po.solve_power_flow(net).V
    x_true = np.concatenate([V.real, V.imag])
    rows = []
    for sig in SIGMAS:
        _, _, ms = data("case30", sig, net, V)
        res, t = timed(lambda: po.estimate(net, ms, method="paper", step="sparse",
                                           max_iter=max_iter, check_observability=False))
        mu = res.info["mu"]
        A = Problem(po.build_model(net, ms), 1.0 / ms.sigma, x_true).jacobian(x_true)
        s_min = float(np.linalg.svd(A.toarray() if hasattr(A, 'toarray') else A, compute_uv=False).min())
        pred = mu / (s_min**2 + mu)
        rows.append([f"{sig:g}", res.nit, f"{res.status} ({res.message})",
                     f"{mu:.4g}", f"{s_min:.4g}", f"{pred:.6f}", f"{iters_for(pred):.0f}",
                     f"{res.info['rate']:.4f}", f"{np.linalg.norm(res.x - x_true):.1e}",
                     f"{t:.2f}"])
        print(f"#   weight scale sigma {sig:g}: {res.nit} it, {t:.1f} s", file=sys.stderr,
              flush=True)
    return rows


def descent(n_starts: int, max_iter: int = 60, seed: int = 2024) -> list[list]:
    net, V, ms = data("case30", SIGMA_REC)
    x_true = np.concatenate([V.real, V.imag])
    N = net.n_bus
    rng = np.random.default_rng(seed)
    starts = [np.concatenate([rng.uniform(0.5, 1.5, N), rng.uniform(-0.5, 0.5, N)])
              for _ in range(n_starts)]
    methods = (("paper", {"step": "sparse"}, "step (8), paper sparse"),
               ("paper-eq5", {"step": "svd"}, "problem (5), paper-eq5 svd"))
    st = {m: {"runs_inc": 0, "steps": 0, "steps_inc": 0, "worst": 0.0, "conv": 0,
              "secs": 0.0, "nit": []} for m, _, _ in methods}
    for i, x0 in enumerate(starts):
        order = methods if i % 2 == 0 else methods[::-1]
        for m, opt, _ in order:
            res, t = timed(lambda: po.estimate(net, ms, method=m, x0=x0, max_iter=max_iter,
                                               check_observability=False, **opt))
            c = res.history.cost
            rel = c[1:] / c[:-1] - 1.0
            inc = rel > 1e-12
            s = st[m]
            s["steps"] += int(rel.size)
            s["steps_inc"] += int(inc.sum())
            s["runs_inc"] += int(inc.any())
            s["worst"] = max(s["worst"], float(rel.max()) if rel.size else 0.0)
            s["conv"] += int(res.success and np.linalg.norm(res.x - x_true) < 1e-6)
            s["secs"] += t
            s["nit"].append(res.nit)
    rows = []
    for m, _, label in methods:
        s = st[m]
        rows.append([label, n_starts, f"{s['runs_inc']}/{n_starts}",
                     f"{s['steps_inc']}/{s['steps']}", f"{100 * s['worst']:+.1f} %",
                     f"{s['conv']}/{n_starts}", f"{np.median(s['nit']):.0f}",
                     f"{s['secs']:.1f}"])
    return rows


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="no case2869pegase, sigma=1 capped at 3000 iterations, 20 starts")
    ap.add_argument("--cases", nargs="+", default=None)
    ap.add_argument("--iters", type=int, default=300, help="limited Algorithm I run")
    ap.add_argument("--max-iter", type=int, default=30000, help="weight-scale cap")
    ap.add_argument("--starts", type=int, default=100)
    args = ap.parse_args(argv)
    cases = args.cases or list(QUICK_CASES if args.quick else CASES)
    max_iter = min(args.max_iter, 3000) if args.quick else args.max_iter
    starts = min(args.starts, 20) if args.quick else args.starts
    t_start = time.perf_counter()
    print(f"# paper_rate benchmark ({machine_line()})")
    print(f"# data: exact SCADA + PMUs (case30: buses {list(CASE30_PMU)}; others every 100th "
          f"bus id), recorded sigma {SIGMA_REC} unless stated; flat start")
    po.solve_power_flow(po.load_case("case4gs"))  # warm-up imports

    rows, checks = [], []
    for name in cases:
        t0 = time.perf_counter()
        r = rate_case(name, args.iters)
        rows.append(r)
        if "check" in r:
            checks.append(r["check"])
        print(f"#   {name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    print(f"\n## 1. Linear rate of Algorithm I (step (8), sparse), limited to {args.iters} "
          "iterations")
    header = ["case", "n", "m", "PMUs", "mu", "s_min", "s_min by", "pred rate", "pred it",
              "meas rate (step)", "meas rate (err)", "meas it", "AlgI it run", "AlgI ms/it",
              "||x-x*|| end", "pred time s", "GN it", "CV it"]
    table = []
    for r in rows:
        meas = r["meas_step"]
        table.append([r["case"], r["n"], r["m"], r["pmu"], f"{r['mu']:.4g}", f"{r['s_min']:.4g}",
                      r["how"], f"{r['pred']:.6f}", f"{iters_for(r['pred']):.0f}",
                      f"{meas:.6f}", f"{r['meas_err']:.6f}", f"{iters_for(meas):.0f}",
                      f"{r['p_nit']} (status {r['p_status']})", f"{r['p_it_ms']:.1f}",
                      f"{r['err_end']:.1e}",
                      f"{iters_for(r['pred']) * r['p_it_ms'] / 1e3:.1f}",
                      f"{r['gn']}" + ("" if r["gn_ok"] else " (fail)"),
                      f"{r['cv']}" + ("" if r["cv_ok"] else " (fail)")])
    print(format_table(header, table))
    print(f"# pred it / meas it = log({REDUCTION:g})/log(rate); pred time = pred it x AlgI ms/it; "
          "meas rate = median ratio of successive step norms (resp. true errors) over the last "
          "50 iterations above 1e-9 (1+||x||); AlgI status 0 = iteration limit")
    print("# GN/CV ||x - x_true|| at their end: " + "; ".join(
        f"{r['case']} {r['gn_err']:.1e}/{r['cv_err']:.1e}" for r in rows))
    print("# mu / s_min timings (s): " + "; ".join(
        f"{r['case']} {r['t_mu']:.2f}/{r['t_s']:.2f}" for r in rows))
    for c in checks:
        print("# " + c)

    print(f"\n## 2. Weight scale on case30 (exact data, recorded sigma varies), Algorithm I "
          f"step (8), cap {max_iter} iterations")
    header = ["sigma", "AlgI it", "status", "mu", "s_min", "pred rate", "pred it",
              "meas rate (info)", "||x-x*||", "s"]
    print(format_table(header, weight_scale(max_iter)))
    print("# stopping rule: solve() defaults, ||eps|| <= 1e-12 max(1, ||W b||) (status 1) or the rate-aware step test "
          "||dx|| <= 1e-12 (1e-12 + ||x||) (status 2)")

    print(f"\n## 3. Descent failures on case30, sigma {SIGMA_REC}, {starts} random starts, "
          "<= 60 iterations")
    header = ["step", "starts", "runs with an increase", "increasing steps",
              "worst rel. increase", "converged (<1e-6)", "median it", "s"]
    print(format_table(header, descent(starts)))
    print("# increase: ||eps_{k+1}|| > (1 + 1e-12) ||eps_k||; v_re ~ U(0.5,1.5), "
          "v_im ~ U(-0.5,0.5), seed 2024")
    print(f"\n# total benchmark time {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
