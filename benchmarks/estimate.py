"""Benchmark: Gauss–Newton vs curvilinear state estimation on large cases, against the cost
of one sparse factorization of the same normal matrix.

For each case: full SCADA plan (P/Q injections, P/Q flows at both ends, |V|^2) plus PMUs at
every 100th bus of ``net.bus_ids`` (~1 % of buses, deterministic), Gaussian noise
sigma = 0.01 (seeded), flat start, ``check_observability=False``.  Per method:

* success, iterations, total solve time (wall time of ``estimate``, median over repeats),
  time per iteration (median of ``history.seconds[1:]`` over all repeats);
* ``final ms`` — the final iteration the driver does not record (a curvilinear run ends
  with the chord check of convergence, step 6 of the method: one solve with the previous
  factor and one curvature evaluation, then ``break``; Gauss–Newton stops after a
  recorded step): wall time of ``pmuse_opt.solve`` inside
  ``estimate`` (measured by wrapping it) minus ``sum(history.seconds)`` minus the setup
  (``Problem(...)`` + the initial residual, timed separately at the flat start on a
  freshly built model: the first ``evaluate`` builds the model's cached pair pattern);
* the reference, "one sparse factorization of the same normal matrix" ``A^T A + lam I``
  with ``A`` the weighted Jacobian at the final iterate (``lam`` = the method's last
  damping, 0 for Gauss–Newton), three ways, each the median of several:

  - ``LU ms``   — SuperLU, ``scipy.sparse.linalg.splu(G + lam I,
    permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0, options={"SymmetricMode": True})``,
    fresh (``G + lam I`` formed outside the timing);
  - ``QD ms``   — QDLDL fresh: ``qdldl.Solver(U, upper=True)`` on the upper triangle
    ``U`` of ``G + lam I`` (AMD ordering + elimination tree + numeric LDL^T);
  - ``reQD ms`` — QDLDL's numeric refactorization with the analysis reused,
    ``solver.update(U, upper=True)``: the issue's reference for one iteration (until
    2026-12-18 what the methods called from their second factorization on; networks now
    refactor in 2x2 blocks, :mod:`pmuse_opt.linalg.block_ldl`, 2.4-2.7x faster);

  timed *between* the full runs so that all columns see the same machine load (runs
  alternate GN, refs, CV, refs, CV, refs, GN, ...; inside "refs" the three references
  alternate LU, QD, reQD, LU, ...);
* ``it/LU``, ``it/QD``, ``it/reQD`` — per-iteration time / each reference (the goal is
  per-iteration <= 1.5x one sparse factorization of the same normal matrix);
* ``RSS MB`` — peak RSS of the process during the estimate minus its RSS just before
  (VmHWM reset through ``/proc/self/clear_refs``; includes QDLDL's C allocations, median
  over repeats) and ``tm MB`` — tracemalloc peak of one extra estimate (Python/numpy
  allocations only; QDLDL's factor is not seen by tracemalloc);
* ``max|dV|`` — ``max |V_est - V_true|`` (p.u.);
* ``anal/fact`` — symbolic analyses / factorizations of the run's ``NormalSolver`` (read
  from the ``Problem`` that ``solve`` builds).

Then a split of one curvilinear iteration on the largest case (at the flat start and at the
final iterate): Jacobian, A^T A (``Problem.system``: the product planned once per run on
the Jacobian's fixed pattern, in 2x2 bus blocks: :class:`pmuse_opt.linalg.BlockGainPlan`),
factorization (``system.factor``: the numeric block ``L D L^T`` of the run's analysis), the
two steps (each
``A^T r``, a solve and the residual check), model evaluations (residual and curvature),
sparse mat-vecs, step-length quartic — medians of several; the SuperLU, QDLDL-fresh and
QDLDL-update references of the same matrix are listed under the pieces (not part of the
sum).  The planned pattern is structural, so it never changes between iterates (before
2026-12-18 scipy's product dropped exactly cancelling entries and the pattern had to be
patched or re-analysed).

Nothing dense is formed (no ``toarray``; the factorization is the sparse block LDL^T since
n > 400).

Run:  OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 PYTHONPATH=. .venv/bin/python \
          benchmarks/estimate.py [--cases case2869pegase ...] [--repeat 3]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

try:
    from . import _util  # noqa: F401  (pins BLAS threads before numpy)
    from ._util import format_table, machine_line, peak_memory, timed
except ImportError:  # run as a script
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line, peak_memory, timed

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

import pmuse_opt as po  # noqa: E402
from pmuse_opt.solvers._core import Problem  # noqa: E402
import qdldl  # noqa: E402

from pmuse_opt.linalg.normal import gram  # noqa: E402
from pmuse_opt.solvers.curvilinear import best_step_length  # noqa: E402

CASES = ("case2869pegase", "case_ACTIVSg10k", "case13659pegase")
METHODS = ("gauss-newton", "curvilinear")
SHORT = {"gauss-newton": "GN", "curvilinear": "CV"}
SIGMA = 0.01
SEED = 12345
PMU_EVERY = 100
N_FACT = 3  # rounds of the three reference factorizations timed after every full run
REFS = ("LU", "QD", "reQD")
RETRY_TOL = 1e-8


# ----------------------------------------------------------------------------- memory
def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return -1


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def rss_peak(fn):
    """``(result, seconds, peak RSS delta in bytes or nan)`` of ``fn()``."""
    import gc

    gc.collect()
    ok = _reset_hwm()
    before = _status_kb("VmRSS")
    t0 = time.perf_counter()
    out = fn()
    dt = time.perf_counter() - t0
    peak = _status_kb("VmHWM")
    delta = (peak - before) * 1024.0 if ok and peak >= 0 else float("nan")
    return out, dt, delta


# ----------------------------------------------------------------------------- setup
def setup(name: str) -> dict:
    net = po.load_case(name)
    note = ""
    try:
        pf = po.solve_power_flow(net)
    except po.PowerFlowError as exc:
        note = f"default power flow failed ({exc}); used tol={RETRY_TOL:g}"
        pf = po.solve_power_flow(net, tol=RETRY_TOL)
    pmu = [int(b) for b in net.bus_ids[::PMU_EVERY]]
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu, sigma=SIGMA, rng=SEED)
    return {"name": name, "net": net, "V": pf.V, "ms": ms, "pmu": pmu, "note": note}


def final_normal(c: dict, res) -> tuple:
    """``(G, lam)``: the normal matrix at the final iterate of ``res``."""
    net, ms = c["net"], c["ms"]
    if "model" not in c:
        c["model"] = po.build_model(net, ms)
    prob = Problem(c["model"], 1.0 / ms.sigma, res.x)  # PMUs present: nothing fixed
    A = prob.jacobian(prob.z0[prob.free])
    lam = float(res.history.damping[-1]) if res.nit else 0.0
    if not np.isfinite(lam):
        lam = 0.0
    return gram(A), lam


def superlu(M):
    """SuperLU's symmetric-mode factorization of the CSC matrix ``M`` (reference)."""
    return spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True})


def prepare_refs(G, lam) -> dict:
    """What the three reference timings need, built outside the timing: the matrix
    ``G + lam I`` (CSC) and its upper triangle, and one QDLDL analysis of it."""
    n = G.shape[0]
    M = sp.csc_matrix(G, copy=True)
    if lam:
        M = (M + lam * sp.identity(n, format="csc")).tocsc()
    U = sp.triu(M, format="csc")
    U.sort_indices()
    return {"G": G, "lam": lam, "M": M, "U": U, "qd": qdldl.Solver(U, upper=True)}


def time_refs(ref: dict, k: int) -> dict[str, list[float]]:
    """``k`` alternating rounds of SuperLU fresh, QDLDL fresh (analysis + numeric), and
    QDLDL's numeric refactorization alone (``Solver.update`` on the upper triangle, the
    call the methods make every iteration)."""
    M, U, qd = ref["M"], ref["U"], ref["qd"]
    out = {r: [] for r in REFS}
    for _ in range(k):
        out["LU"].append(timed(lambda: superlu(M))[1])
        out["QD"].append(timed(lambda: qdldl.Solver(U, upper=True))[1])
        out["reQD"].append(timed(lambda: qd.update(U, upper=True))[1])
    return out


_po_estimate = importlib.import_module("pmuse_opt.estimator")  # where ``Estimator`` (which
# ``pmuse_opt.estimate`` builds) looks ``solve`` up
_SOLVE_WALL: list[float] = []
_orig_solve = _po_estimate.solve


def _timed_solve(*args, **kwargs):
    """``pmuse_opt.solve`` as ``estimate`` calls it, recording its wall time."""
    t0 = time.perf_counter()
    out = _orig_solve(*args, **kwargs)
    _SOLVE_WALL.append(time.perf_counter() - t0)
    return out


_po_estimate.solve = _timed_solve  # benchmark-only instrumentation (library untouched)

_PROBLEMS: list = []
_orig_problem_init = Problem.__init__


def _recording_init(self, *args, **kwargs):
    """``Problem.__init__`` that remembers the instance (to read ``normal.analyses``)."""
    _orig_problem_init(self, *args, **kwargs)
    _PROBLEMS.append(self)


Problem.__init__ = _recording_init  # benchmark-only instrumentation (library untouched)


def solve_setup_time(c: dict, reps: int = 3) -> float:
    """Median of ``Problem(...)`` + the initial residual at the flat start on a *freshly
    built* model, as inside ``estimate`` (the first ``evaluate`` builds the model's cached
    pair pattern ``_eval_pattern``, part of the setup, not of the final iteration)."""
    w, x0 = 1.0 / c["ms"].sigma, c["net"].flat_state()
    out = []
    for _ in range(reps):
        model = po.build_model(c["net"], c["ms"])  # untimed

        def f():
            prob = Problem(model, w, x0)
            return prob.residual(prob.z0[prob.free])
        out.append(timed(f)[1])
    return float(np.median(out))


def run_case(c: dict, repeat: int) -> list[dict]:
    net, ms = c["net"], c["ms"]
    if 2 * net.n_bus <= 400:
        raise SystemExit(f"{net.name}: n = {2 * net.n_bus} <= 400 takes the dense path; this "
                         "benchmark measures the sparse factorization (use a larger case)")
    rows = {m: {"method": m, "total": [], "outside": [], "final": [], "iters": [],
                "refs": {r: [] for r in REFS}, "rss": [], "res": None}
            for m in METHODS}
    normal = {}
    setup_s = solve_setup_time(c)
    for r in range(repeat):
        order = METHODS if r % 2 == 0 else METHODS[::-1]
        for m in order:
            _SOLVE_WALL.clear()
            _PROBLEMS.clear()
            res, dt, rss = rss_peak(lambda: po.estimate(net, ms, method=m,
                                                        check_observability=False))
            row = rows[m]
            row["total"].append(dt)
            row["outside"].append(dt - float(res.history.seconds.sum()))
            row["final"].append(_SOLVE_WALL[-1] - float(res.history.seconds.sum()) - setup_s)
            row["anal"] = f"{_PROBLEMS[-1].normal.analyses}/{_PROBLEMS[-1].normal.factorizations}"
            row["iters"].extend(res.history.seconds[1:].tolist())
            row["rss"].append(rss)
            row["res"] = res
            if m not in normal:
                normal[m] = prepare_refs(*final_normal(c, res))
            for k, v in time_refs(normal[m], N_FACT).items():
                row["refs"][k].extend(v)
            print(f"#   {c['name']} {m} rep {r + 1}: {dt:.2f} s, nit {res.nit}",
                  file=sys.stderr, flush=True)
    for m in METHODS:
        _, rows[m]["tm"] = peak_memory(lambda: po.estimate(net, ms, method=m,
                                                           check_observability=False))
        res = rows[m]["res"]
        rows[m]["dV"] = float(np.max(np.abs(res.V - c["V"])))
        rows[m]["lam"] = normal[m]["lam"]
        rows[m]["nnzG"] = normal[m]["G"].nnz
        rows[m]["setup"] = setup_s
    return [rows[m] for m in METHODS]


# ----------------------------------------------------------------------------- split
def split_iteration(c: dict, x_start: np.ndarray, reps: int = 5, driver: bool = True) -> dict:
    """Time the pieces of one curvilinear iteration at ``x_start`` (medians of ``reps``)."""
    net, ms = c["net"], c["ms"]
    model = c.get("model") or po.build_model(net, ms)
    c["model"] = model
    prob = Problem(model, 1.0 / ms.sigma, x_start)
    x = prob.z0[prob.free].copy()
    eps = prob.residual(x)
    parts: dict[str, list[float]] = {}
    refs: dict[str, list[float]] = {}

    def rec(key, fn):
        t0 = time.perf_counter()
        out = fn()
        parts.setdefault(key, []).append(time.perf_counter() - t0)
        return out

    z = prob.z_of(x)
    system0 = prob.system(prob.jacobian(x))
    system0.factor(1e-12 * system0.scale)  # plan + analysis, as after a first iteration
    analyses0 = prob.normal.analyses
    for _ in range(reps):
        # Jacobian: the model's part (called as Problem calls it) and the whole
        Jfree = None if prob.fixed.size == 0 else prob.free
        rec("jac: model.jacobian (part)", lambda: model.jacobian(z, Jfree))
        A = rec("jac: Problem.jacobian total", lambda: prob.jacobian(x))
        system = rec("A^T A (Problem.system: planned product + diag max)",
                     lambda: prob.system(A))
        scale = system.scale
        lam = 1e-12 * scale if 1e-12 * scale >= 1e-14 * scale else 0.0
        F = rec("factorization (system.factor: block LDL^T numeric, the default for networks)",
                lambda: system.factor(lam))
        y = rec("step 1 (A^T eps, solve, residual check)", lambda: F.step(eps))
        qy = rec("model eval: curvature q(y)", lambda: prob.curvature(y))
        e1 = rec("A @ y", lambda: A @ y)
        rec("step length quartic", lambda: best_step_length(eps, e1, qy, 2.0))
        cc = rec("step 2 (correction c: A^T q, solve, check)", lambda: F.step(-qy))
        dc = y + cc
        rec("A @ (y+c)", lambda: A @ dc)
        rec("model eval: curvature q(y+c)", lambda: prob.curvature(dc))
        rec("model eval: residual at new point", lambda: prob.residual(x + dc))
        # references (not part of the iteration): the same matrix G + lam I
        G = system.G
        ref = prepare_refs(G, lam)
        refs.setdefault("scipy's A^T A (what the planned product replaces)", []).append(
            timed(lambda: (A.T @ A).tocsc())[1])
        refs.setdefault("ref: SuperLU splu fresh", []).append(timed(lambda: superlu(ref["M"]))[1])
        refs.setdefault("ref: QDLDL fresh (analysis + numeric)", []).append(
            timed(lambda: qdldl.Solver(ref["U"], upper=True))[1])
        refs.setdefault("ref: QDLDL numeric refactorization (update)", []).append(
            timed(lambda: ref["qd"].update(ref["U"], upper=True))[1])
    assert prob.normal.analyses == analyses0, "the split's factorizations re-analysed the pattern"
    med = {k: float(np.median(v)) for k, v in parts.items()}
    med["_refs"] = {k: float(np.median(v)) for k, v in refs.items()}
    # one real iteration of the method from the same point (driver's own timing)
    its, stall = [], []
    for _ in range(reps if driver else 2):
        t0 = time.perf_counter()
        r = po.solve(model, prob.z0[:-1], weights=prob.w, method="curvilinear", max_iter=1)
        dt = time.perf_counter() - t0
        if r.nit:
            its.append(float(r.history.seconds[1]))
        else:  # stalled: the whole call is the (unrecorded) final iteration
            stall.append((dt, r.info.get("rejections", -1), r.status))
    med["_iteration"] = float(np.median(its)) if its else float("nan")
    med["_stall"] = stall
    med["_n"] = prob.n_free
    med["_nnzA"] = A.nnz
    med["_nnzG"] = G.nnz
    med["_nnzL"] = int(ref["qd"].factors()[0].nnz)
    return med


def print_split(name: str, where: str, med: dict, per_iter: float | None = None) -> None:
    keys = [k for k in med if not k.startswith("_")]
    parts = [k for k in keys if k != "jac: model.jacobian (part)"]
    total = sum(med[k] for k in parts)  # pieces that do not overlap
    print(f"\n### one curvilinear iteration on {name} at {where} "
          f"(n = {med['_n']}, nnz(A) = {med['_nnzA']}, nnz(A^T A) = {med['_nnzG']}, "
          f"nnz(L of LDL^T, strict) = {med['_nnzL']})")
    rows = [[k, f"{1e3 * med[k]:.1f}",
             f"{100 * med[k] / total:.0f} %" + ("" if k in parts else " (part of jac total)")]
            for k in keys]
    rows.append(["sum of pieces", f"{1e3 * total:.1f}", "100 %"])
    it = med["_iteration"] if per_iter is None else per_iter
    label = ("one solve(..., max_iter=1) iteration (driver timing; the model's plan and "
             "analysis are shared with the split above)" if per_iter is None
             else "median iteration of the full runs above")
    rows.append([label, f"{1e3 * it:.1f}", f"{100 * it / total:.0f} %"])
    for k, v in med["_refs"].items():
        rows.append([k, f"{1e3 * v:.1f}", f"iteration / ref = {it / v:.2f}" if k.startswith("ref:")
                     else f"{100 * v / total:.0f} % (not in sum)"])
    print(format_table(["piece", "ms (median)", "share of sum"], rows))
    for dt, rej, status in med.get("_stall", []):
        print(f"# solve(method='curvilinear', max_iter=1) from this point: status {status}, "
              f"{rej} rejected trial steps (one factorization each), {1e3 * dt:.0f} ms "
              "(not recorded in history.seconds)")


# ----------------------------------------------------------------------------- main
def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES))
    ap.add_argument("--repeat", type=int, default=3, help="full estimates per method and case")
    ap.add_argument("--no-split", action="store_true", help="skip the per-iteration split")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    print(f"# estimate benchmark ({machine_line()})")
    print(f"# plan: full SCADA + PMUs at every {PMU_EVERY}th bus id, noise sigma {SIGMA} "
          f"(seed {SEED}), flat start; repeat {args.repeat}, GN and CV alternating, "
          f"{N_FACT} rounds of the 3 reference factorizations timed after every run")
    po.solve_power_flow(po.load_case("case4gs"))  # warm-up imports
    table, notes, cases, setups = [], [], [], []
    for name in args.cases:
        t0 = time.perf_counter()
        c = setup(name)
        cases.append(c)
        if c["note"]:
            notes.append(f"{name}: {c['note']}")
        rows = run_case(c, args.repeat)
        setups.append((c, rows[0]["setup"]))
        dgc = float(np.max(np.abs(rows[0]["res"].V - rows[1]["res"].V)))
        notes.append(f"{name}: max |V_GN - V_CV| = {dgc:.1e} (same WLS minimiser); "
                     f"final ||eps|| GN {rows[0]['res'].cost:.10g}, CV {rows[1]['res'].cost:.10g}")
        for r in rows:
            res = r["res"]
            per_it = float(np.median(r["iters"])) if r["iters"] else float("nan")
            ref = {k: float(np.median(v)) for k, v in r["refs"].items()}
            outside = float(np.median(r["outside"]))
            final = float(np.median(r["final"]))
            table.append([name, c["net"].n_bus, len(c["ms"]), len(c["pmu"]),
                          SHORT[r["method"]], "yes" if res.success else f"NO ({res.status})",
                          res.nit, res.info.get("rejections", "-"), r["anal"],
                          f"{np.median(r['total']):.2f}", f"{outside:.2f}", f"{1e3 * final:.0f}",
                          f"{1e3 * per_it:.0f}",
                          f"{1e3 * ref['LU']:.0f}", f"{per_it / ref['LU']:.2f}",
                          f"{1e3 * ref['QD']:.0f}", f"{per_it / ref['QD']:.2f}",
                          f"{1e3 * ref['reQD']:.0f}", f"{per_it / ref['reQD']:.2f}",
                          f"{np.median(r['rss']) / 2**20:.0f}", f"{r['tm'] / 2**20:.0f}",
                          f"{r['dV']:.1e}", f"{r['lam']:.1e}"])
        print(f"#   {name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    header = ["case", "buses", "m", "PMUs", "method", "success", "iters", "rej", "anal/fact",
              "total s",
              "outside s", "final ms",
              "ms/iter", "LU ms", "it/LU", "QD ms", "it/QD", "reQD ms", "it/reQD",
              "RSS MB", "tm MB", "max|dV|", "lam final"]
    print(format_table(header, table))
    print("# anal/fact = symbolic analyses / factorizations of the run's NormalSolver (last "
          "repeat); an analysis after the first means the pattern of A^T A changed (new keys: "
          "re-analysis of the union of the patterns)")
    print("# rej = rejected trial steps (curvilinear); outside s = total s minus the sum of the "
          "recorded iteration times (model build, initial residual, and a final iteration "
          "that stalls, which the driver does not record)")
    print("# final ms = wall time of solve() inside estimate() minus sum(history.seconds) minus "
          "the solve setup (Problem + initial residual on a fresh model, timed apart: "
          + ", ".join(f"{c['name']} {1e3 * s:.0f} ms" for c, s in setups) + "): the final, "
          "unrecorded iteration (curvilinear: the chord check of convergence; a difference "
          "of timings, so it can come out negative when that iteration is shorter than the "
          "timing noise)")
    print("# total s = median wall time of estimate() (model build, setup and the iterations); "
          "ms/iter = median of history.seconds[1:]; reference factorizations of A^T A + lam I at "
          f"the final iterate, medians of {N_FACT}x{args.repeat}: LU = SuperLU splu fresh "
          "(MMD_AT_PLUS_A, SymmetricMode), QD = QDLDL fresh (NormalFactor: analysis + numeric), "
          "reQD = QDLDL numeric refactorization with the analysis reused "
          "(NormalSolver.factor, as the methods do); goal it/<ref> <= 1.5")
    for n in notes:
        print("# " + n)
    if not args.no_split and cases:
        big = max(cases, key=lambda c: c["net"].n_bus)
        print_split(big["name"], "the flat start", split_iteration(big, big["net"].flat_state()))
        cv = po.estimate(big["net"], big["ms"], method="curvilinear", check_observability=False)
        cv_iters = [r for r in table if r[0] == big["name"] and r[4] == "CV"]
        per_it = float(cv_iters[0][header.index("ms/iter")]) / 1e3 if cv_iters else None
        print_split(big["name"], "the final iterate",
                    split_iteration(big, cv.x, driver=False), per_it)
    print(f"\n# total benchmark time {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
