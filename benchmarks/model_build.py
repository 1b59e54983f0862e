"""Benchmark: load, power flow, synthesis and build of the sparse quadratic model vs case size.

For each case: load time (``load_case``), power-flow time (``solve_power_flow``), time to
synthesise the full SCADA plan plus a few PMUs (``synthesize``), build time
(``build_model``, best of up to 3), number of measurements m, nnz of Atil, the model's
storage, the tracemalloc peak of the build and that peak per bus (linear growth shows as
a flat column), and the largest |h - direct| at the power-flow solution, where "direct" is
complex numpy from Ybus/Yf/Yt written here (S = V conj(Y V), |V|^2, I = Y V).

Goal: case13659pegase full plan builds in < 2 s.

Run:  python benchmarks/model_build.py [case ...]
"""

from __future__ import annotations

import sys
import time

try:
    from . import _util  # noqa: F401  (pins BLAS threads before numpy)
    from ._util import best_time, format_table, machine_line, peak_memory, timed
except ImportError:  # run as a script
    import os

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _util import best_time, format_table, machine_line, peak_memory, timed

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


def run_case(name: str) -> dict:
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
    pmus = pmu_buses(net)
    ms, row["synth_s"] = timed(lambda: po.synthesize(net, V, "scada", pmu=pmus, sigma=0.0))
    model, row["build_s"] = best_time(lambda: po.build_model(net, ms), repeat=3, budget=6.0)
    _, row["peak_B"] = peak_memory(lambda: po.build_model(net, ms))
    row["m"], row["nnz"] = model.m, model.nnz
    row["model_B"] = sum(a.nbytes for a in (model.rows, model.ia, model.ib, model.vals))
    z = np.r_[V.real, V.imag, 1.0]
    h, row["eval_s"] = best_time(lambda: model.evaluate(z), repeat=5, budget=2.0)
    ref = direct_values(net, V, ms)
    err = np.abs(h - ref)
    row["max_err"] = float(err.max())
    row["max_rel"] = float((err / np.maximum(np.abs(ref), 1.0)).max())
    row["pmu"] = pmus
    return row


def main(argv: list[str]) -> None:
    cases = argv or list(CASES)
    print(f"# model_build benchmark ({machine_line()})")
    print(f"# plan: full SCADA (P/Q injections, P/Q flows both ends, |V|^2) + {N_PMU} PMUs; "
          "build = best of up to 3; peak = tracemalloc peak of one build_model call")
    po.solve_power_flow(po.load_case("case4gs"))  # warm-up: imports of the parser and pypower
    rows, notes = [], []
    for name in cases:
        t0 = time.perf_counter()
        r = run_case(name)
        rows.append(r)
        if "pf_error" in r:
            notes.append(f"{name}: solve_power_flow with its default tol FAILED ({r['pf_error']}); "
                         f"retry: {r['pf']}")
        print(f"#   {name}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    header = ["case", "buses", "load s", "pf s", "synth s", "build s", "eval ms", "m", "nnz",
              "model MB", "peak MB", "peak B/bus", "nnz/bus", "max|h-direct|", "max rel"]
    table = [[r["case"], r["n_bus"], f"{r['load_s']:.3f}",
              f"{r['pf_s']:.3f}" + ("" if r["pf"] == "ok" else " *"),
              f"{r['synth_s']:.3f}", f"{r['build_s']:.3f}", f"{1e3 * r['eval_s']:.2f}", r["m"],
              r["nnz"], f"{r['model_B'] / 2**20:.1f}", f"{r['peak_B'] / 2**20:.1f}",
              f"{r['peak_B'] / r['n_bus']:.0f}", f"{r['nnz'] / r['n_bus']:.1f}",
              f"{r['max_err']:.1e}", f"{r['max_rel']:.1e}"] for r in rows]
    print(format_table(header, table))
    if notes:
        print("# * default power flow (tol 1e-12) failed; time shown is the retry at "
              f"tol {RETRY_TOL:g} (see notes)")
    big = [r for r in rows if r["case"] == "case13659pegase"]
    if big:
        ok = big[0]["build_s"] < 2.0
        print(f"# goal case13659pegase build < 2 s: {'met' if ok else 'MISSED'} "
              f"({big[0]['build_s']:.2f} s)")
    for n in notes:
        print("# " + n)


if __name__ == "__main__":
    main(sys.argv[1:])
