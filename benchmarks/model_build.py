"""Benchmark: load, power flow, synthesis and build of the sparse quadratic model vs case size.

For each case: load time (``load_case``), power-flow time (``solve_power_flow``), time to
synthesise the full SCADA plan (``synthesize(net, V, "scada", sigma=0.01, rng=2024)``),
the build time of its model (``build_model``: median and best of up to ``--repeat``
runs), the time of "build + first evaluate + first jacobian" (median; the first
evaluation builds the model's fixed patterns, the first ``jacobian(z, free)`` the
restriction to the free columns), the time of a later ``evaluate`` and
``jacobian(z, free)`` (median), number of measurements m, nnz of Atil, the model's
storage, the tracemalloc peak of the build and that peak per bus (linear growth shows as
a flat column), and the largest |h - direct| at the power-flow solution (the SCADA plan
plus a few PMUs, so that every kind but |I|^2 is checked), where "direct" is complex
numpy from Ybus/Yf/Yt written here (S = V conj(Y V), |V|^2, I = Y V).  ``free`` drops
v_y of the slack (the SCADA-only reference).

Goals: build (median) <= 15 ms on case2869pegase and <= 80 ms on case13659pegase.

Run:  python benchmarks/model_build.py [--repeat R] [case ...]
"""

from __future__ import annotations

import sys
import time

try:
    from . import _util  # noqa: F401  (pins BLAS threads before numpy)
    from ._util import format_table, machine_line, peak_memory, timed
except ImportError:  # run as a script
    import os

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import format_table, machine_line, peak_memory, timed

import numpy as np

import pmuse_opt as po

CASES = ("case30", "case118", "case300", "case1354pegase", "case2869pegase",
         "case9241pegase", "case_ACTIVSg10k", "case13659pegase")
N_PMU = 4
RETRY_TOL = 1e-10  # power-flow tolerance (p.u.) used when the default one fails


def pmu_buses(net) -> list[int]:
    """A few PMU buses: the slack and the buses at 1/4, 1/2, 3/4 of the bus table."""
    picks = [net.slack_bus] + [int(net.bus_ids[int(q * (net.n_bus - 1))]) for q in (0.25, 0.5, 0.75)]
    return list(dict.fromkeys(picks))[:N_PMU]


def direct_values(net, V, ms) -> np.ndarray:
    """Independent complex evaluation of every measurement of ``ms`` at ``V``."""
    pos = net.bus_index
    S = V * np.conj(net.Ybus @ V)
    If, It = net.Yf @ V, net.Yt @ V
    f = np.array([pos.get(int(b), 0) for b in net.branch[:, 0]])
    t = np.array([pos.get(int(b), 0) for b in net.branch[:, 1]])
    Sf, St = V[f] * np.conj(If), V[t] * np.conj(It)
    bus_val = {"p_inj": S.real, "q_inj": S.imag, "vm2": np.abs(V) ** 2,
               "v_re": V.real, "v_im": V.imag}
    br_val = {"p_flow": (Sf.real, St.real), "q_flow": (Sf.imag, St.imag),
              "im2": (np.abs(If) ** 2, np.abs(It) ** 2), "i_re": (If.real, It.real),
              "i_im": (If.imag, It.imag)}
    out = np.full(len(ms), np.nan)
    bpos = np.array([pos.get(int(b), -1) for b in ms.bus])
    for k, arr in bus_val.items():
        sel = ms.kind == k
        out[sel] = arr[bpos[sel]]
    for k, (af, at) in br_val.items():
        for side, arr in (("from", af), ("to", at)):
            sel = (ms.kind == k) & (ms.side == side)
            out[sel] = arr[ms.branch[sel]]
    return out


def median_best(fn, repeat: int, budget: float) -> tuple[object, float, float]:
    """``(result, median, best)`` wall time of up to ``repeat`` runs of ``fn``."""
    times, out, spent = [], None, 0.0
    for _ in range(max(1, repeat)):
        out, dt = timed(fn)
        times.append(dt)
        spent += dt
        if spent > budget:
            break
    return out, float(np.median(times)), float(min(times))


def per_call(fn, calls: int) -> float:
    """Median wall time of ``calls`` back-to-back calls (as in a solver loop: no
    ``gc.collect`` in between)."""
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run_case(name: str, repeat: int) -> dict:
    row: dict = {"case": name}
    net, row["load_s"] = timed(lambda: po.load_case(name))
    row["n_bus"] = net.n_bus
    try:
        pf, row["pf_s"] = timed(lambda: po.solve_power_flow(net))
        V, row["pf"] = pf.V, "ok"
    except po.PowerFlowError as exc:
        # reported, not hidden: retry at a looser tolerance so that the evaluation error
        # is still measured at a real power-flow solution
        row["pf_fail_s"], row["pf_error"] = np.nan, str(exc)
        try:
            pf, row["pf_s"] = timed(lambda: po.solve_power_flow(net, tol=RETRY_TOL))
            V, row["pf"] = pf.V, f"ok@{RETRY_TOL:g}"
        except po.PowerFlowError as exc2:
            row["pf_s"], row["pf"] = float("nan"), f"FAILED also at {RETRY_TOL:g}: {exc2}"
            bus = net.ppc["bus"]
            lookup = {int(b): k for k, b in enumerate(bus[:, 0])}
            rows = [lookup[int(b)] for b in net.bus_ids]
            V = bus[rows, 7] * np.exp(1j * np.deg2rad(bus[rows, 8]))  # case's stored VM/VA
    ms, row["synth_s"] = timed(lambda: po.synthesize(net, V, "scada", sigma=0.01, rng=2024))
    z = np.r_[V.real, V.imag, 1.0]
    free = np.setdiff1d(np.arange(2 * net.n_bus), [net.n_bus + net.slack_index])
    po.build_model(net, ms).jacobian(z, free)  # warm-up: numba's compiled-kernel cache

    def first_use():
        m = po.build_model(net, ms)
        m.evaluate(z)
        m.jacobian(z, free)
        return m

    model, row["build_med"], row["build_best"] = median_best(
        lambda: po.build_model(net, ms), repeat, budget=6.0)
    _, row["first_med"], row["first_best"] = median_best(first_use, repeat, budget=6.0)
    _, row["peak_B"] = peak_memory(lambda: po.build_model(net, ms))
    row["m"], row["nnz"] = model.m, model.nnz
    row["model_B"] = sum(a.nbytes for a in (model.rows, model.ia, model.ib, model.vals))
    model.jacobian(z, free)
    row["eval_s"] = per_call(lambda: model.evaluate(z), 50)
    row["jac_s"] = per_call(lambda: model.jacobian(z, free), 50)
    pmus = pmu_buses(net)
    checked = po.synthesize(net, V, "scada", pmu=pmus, sigma=0.0)
    h = po.build_model(net, checked).evaluate(z)
    ref = direct_values(net, V, checked)
    err = np.abs(h - ref)
    row["max_err"] = float(err.max())
    row["max_rel"] = float((err / np.maximum(np.abs(ref), 1.0)).max())
    row["pmu"] = pmus
    return row


GOALS = {"case2869pegase": 0.015, "case13659pegase": 0.080}  # median build, seconds


def main(argv: list[str]) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15, help="build runs per case (default 15)")
    ap.add_argument("cases", nargs="*", help=f"MATPOWER case names (default: {' '.join(CASES)})")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    repeat, cases = args.repeat, args.cases or list(CASES)
    print(f"# model_build benchmark ({machine_line()})")
    print(f"# plan: full SCADA (P/Q injections, P/Q flows both ends, |V|^2), sigma 0.01, rng "
          f"2024; build and build+first = median (best) of up to {repeat} runs; first = "
          "build + first evaluate + first jacobian(z, free); eval/jac = 50 later calls back "
          "to back (median);"
          " peak = tracemalloc peak of one build_model call; |h-direct| on the plan + "
          f"{N_PMU} PMUs")
    po.solve_power_flow(po.load_case("case4gs"))  # warm-up: imports of the parser and pypower
    rows, notes = [], []
    for name in cases:
        t0 = time.perf_counter()
        r = run_case(name, repeat)
        rows.append(r)
        if "pf_error" in r:
            notes.append(f"{name}: solve_power_flow with its default tol FAILED ({r['pf_error']}); "
                         f"retry: {r['pf']}")
        print(f"#   {name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    header = ["case", "buses", "load s", "pf s", "synth s", "build ms", "(best)", "+first ms",
              "(best)", "eval ms", "jac ms", "m", "nnz", "model MB", "peak MB", "peak B/bus",
              "nnz/bus", "max|h-direct|", "max rel"]
    table = [[r["case"], r["n_bus"], f"{r['load_s']:.3f}",
              f"{r['pf_s']:.3f}" + ("" if r["pf"] == "ok" else " *"),
              f"{r['synth_s']:.3f}", f"{1e3 * r['build_med']:.1f}", f"{1e3 * r['build_best']:.1f}",
              f"{1e3 * r['first_med']:.1f}", f"{1e3 * r['first_best']:.1f}",
              f"{1e3 * r['eval_s']:.2f}", f"{1e3 * r['jac_s']:.2f}", r["m"],
              r["nnz"], f"{r['model_B'] / 2**20:.1f}", f"{r['peak_B'] / 2**20:.1f}",
              f"{r['peak_B'] / r['n_bus']:.0f}", f"{r['nnz'] / r['n_bus']:.1f}",
              f"{r['max_err']:.1e}", f"{r['max_rel']:.1e}"] for r in rows]
    print(format_table(header, table))
    if notes:
        print("# * default power flow (tol 1e-12) failed; time shown is the retry at "
              f"tol {RETRY_TOL:g} (see notes)")
    for r in rows:
        if r["case"] in GOALS:
            goal = GOALS[r["case"]]
            ok = r["build_med"] <= goal
            print(f"# goal {r['case']} build <= {1e3 * goal:.0f} ms (median): "
                  f"{'met' if ok else 'MISSED'} ({1e3 * r['build_med']:.1f} ms)")
    for n in notes:
        print("# " + n)


if __name__ == "__main__":
    main(sys.argv[1:])
