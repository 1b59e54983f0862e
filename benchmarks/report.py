"""The current comparison tables of docs/performance.md, from one run of the benchmark scripts.

Every table comes from an existing script's own functions (nothing is measured twice in
two ways):

1. one estimate against power-grid-model (PGM) NR and IL -- ``vs_power_grid_model.bench_case``
   (SCADA set, sigma 0.01, flat start; per repeat PGM NR, PGM IL, pmuse, alternating) --
   and against pandapower's WLS -- ``vs_pandapower.bench`` (first call, then warm calls;
   peak RSS of each tool in a fresh subprocess);
2. ``Estimator.series`` per snapshot against PGM's NR batch -- ``series.bench_case``;
3. case_ACTIVSg70k exact and noisy -- ``benchmarks/activsg70k.py`` in a subprocess (its
   peak RSS is that process's);
4. streaming frames -- ``benchmarks/scenario_frame.py --skip-truth`` in a subprocess
   (the rows of the proposed estimator and the monitor alone are kept);
5. the model build -- ``model_build.run_case``.

BLAS threads are pinned to 1 before numpy is imported; times are medians.  ``--write``
regenerates docs/performance.md (a header with the date, the machine and the versions,
then one table per comparison and the method notes); the README's comparison table is
the first table ("Summary") of that file.

Run:  .venv/bin/python benchmarks/report.py [--quick] [--write]
      (``--quick``: small cases only, a smoke run of about 1.5 min; the full run takes
      about 8 min on 2 cores.  ``--quick --write`` would write a page of small cases only)
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime  # noqa: E402
import importlib.metadata  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

import model_build  # noqa: E402
import series  # noqa: E402
import vs_pandapower  # noqa: E402
import vs_power_grid_model as vpgm  # noqa: E402
from _util import format_table as _format_table  # noqa: E402


def format_table(header, rows):
    """A markdown table (``_util.format_table``) with the ``|`` inside cells escaped."""
    esc = lambda c: re.sub(r"(?<!\\)\|", r"\\|", str(c))  # noqa: E731
    return _format_table([esc(h) for h in header], [[esc(c) for c in r] for r in rows])

FULL = dict(pgm_cases=("case118", "case2869pegase", "case9241pegase", "case_ACTIVSg10k"),
            pp_cases=("case118", "case2869pegase"), pgm_repeat=9, pp_repeat=3,
            series_cases=("case2869pegase", "case9241pegase"), snapshots=30,
            series_repeat=5, activsg70k=True, frame_args=["--skip-truth"],
            build_cases=("case118", "case2869pegase", "case9241pegase", "case13659pegase"))
QUICK = dict(pgm_cases=("case118",), pp_cases=("case118",), pgm_repeat=3, pp_repeat=3,
             series_cases=("case118",), snapshots=10, series_repeat=3, activsg70k=False,
             frame_args=["--skip-truth", "--no-pegase", "--seconds", "4"],
             build_cases=("case30", "case118"))
#: why pandapower is not run on the large cases (its estimator builds dense m x m arrays)
PP_SKIP = {"case9241pegase": "n/a: a 63 GiB dense array (MemoryError)",
           "case_ACTIVSg10k": "not run: dense m x m arrays, beyond this machine's memory"}
DOC = os.path.join(ROOT, "docs", "performance.md")


# ---------------------------------------------------------------------- the machine
def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _git() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True).stdout.strip()
        # only the package's own changes matter for the figures (docs and scripts do not)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "pmuse_opt"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return rev + (" with uncommitted changes in pmuse_opt/" if dirty else
                      " (pmuse_opt/ as committed)")
    except OSError:
        return "unknown"


def header_lines(argv) -> list[str]:
    load = os.getloadavg()
    return [
        f"- date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC; "
        f"commit {_git()}",
        f"- machine: {_cpu_model()}, {os.cpu_count()} cores, "
        f"{os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30:.0f} GiB; "
        f"load average at the start {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}",
        f"- versions: Python {platform.python_version()}, numpy {_version('numpy')}, scipy "
        f"{_version('scipy')}, numba {_version('numba')}, pandapower {_version('pandapower')}"
        f", power-grid-model {_version('power-grid-model')}, qdldl {_version('qdldl')}, "
        f"pmuse_opt {_version('pmuse_opt')}",
        "- BLAS / OpenMP threads pinned to 1; every time is a median of runs in one process",
        "- command: `" + " ".join([".venv/bin/python benchmarks/report.py"] + list(argv)) + "`",
    ]


# ---------------------------------------------------------------------- 1. one estimate
def _ms(s: str) -> float:
    """Seconds of a time printed by vs_power_grid_model ('42.3 ms', '1.20 s', '-')."""
    m = re.match(r"([\d.]+) (ms|s)", s)
    if not m:
        return float("nan")
    return float(m[1]) * (1e-3 if m[2] == "ms" else 1.0)


def _t(s: float) -> str:
    if not np.isfinite(s):
        return "-"
    return f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s"


def one_estimate(cfg, log):
    """PGM NR / IL against ``estimate`` (vs_power_grid_model) and pandapower's WLS
    (vs_pandapower); returns the PGM table, the pandapower table and the summary data."""
    pgm_rows, summary = [], {}
    for case in cfg["pgm_cases"]:
        t0 = time.perf_counter()
        nr, il, pm = vpgm.bench_case(case, ["scada"], cfg["pgm_repeat"], 0.1)
        t_nr, t_il = _ms(nr[7]), _ms(il[7])
        t_pm = _ms(pm[7])
        build = re.search(r"build ([\d.]+ m?s)", pm[7])
        no_obs = re.search(r"no obs. check ([\d.]+ m?s)", pm[7])
        wrong = nr[12] not in ("-", "") and float(nr[12]) > 1e-6
        nr_txt = (f"{nr[7]}, {nr[6]} it" if nr[5] == "yes" else nr[5]) + \
            (" (wrong point)" if wrong else "")
        pgm_rows.append([case, nr[2], nr[3], nr_txt,
                         f"{il[7]}, {il[6]} it" if il[5] == "yes" else il[5],
                         f"{_t(t_pm)}, {pm[6]} it", build[1] if build else "-",
                         no_obs[1] if no_obs else "-", f"**{t_pm / t_nr:.2f}x**",
                         f"{t_pm / t_il:.2f}x", f"{nr[9]} / {pm[9]}", nr[12], pm[12]])
        summary[case] = dict(nr=nr_txt, pm=t_pm, ratio=t_pm / t_nr)
        log(f"  PGM {case}: {time.perf_counter() - t0:.0f} s")
    pp_rows = []
    for case in cfg["pp_cases"]:
        t0 = time.perf_counter()
        rows = vs_pandapower.bench(case, cfg["pp_repeat"])
        pp, gn, cv = rows
        ratio = float(cv[9]) / float(pp[9])
        pp_rows.append([case, pp[1], pp[2], pp[3], f"{pp[8]} s", f"{pp[9]} s", pp[7],
                        pp[10], pp[11], f"{float(cv[9]) * 1e3:.1f} ms", cv[7], cv[10], cv[11],
                        f"{ratio:.4f}x" if ratio < 0.01 else f"{ratio:.3f}x"])
        peak = re.match(r"([\d.]+) \(\+([\d.]+)\)", pp[11])
        summary.setdefault(case, {})["pp"] = (
            f"{float(pp[9]):.2f} s warm, {float(pp[8]):.{2 if float(pp[8]) < 1 else 1}f} s first"
            + (f", +{float(peak[2]) / 1024:.1f} GB" if peak and float(peak[2]) > 512 else ""))
        log(f"  pandapower {case}: {time.perf_counter() - t0:.0f} s")
    for case in cfg["pgm_cases"]:
        if case not in cfg["pp_cases"]:
            summary[case]["pp"] = PP_SKIP.get(case, "not run")
    return pgm_rows, pp_rows, summary


PGM_HEAD = ("case", "N", "m", "PGM NR", "PGM IL", "pmuse `estimate`", "(build)",
            "(without obs. check)", "pmuse / PGM NR", "pmuse / PGM IL",
            "max\\|dV\\| truth: NR / pmuse", "GN→own NR", "GN→own pmuse")
PP_HEAD = ("case", "N", "m", "dropped", "pandapower first", "pandapower warm", "it",
           "max\\|dV\\|", "peak RSS MB (+estimate)", "pmuse curvilinear", "it", "max\\|dV\\|",
           "peak RSS MB (+estimate)", "pmuse / pandapower warm")
SUM_HEAD = ("case", "pandapower WLS", "power-grid-model NR (C++)", "pmuse `estimate`")


def summary_table(summary):
    rows = []
    for case, s in summary.items():
        if "pm" not in s:
            continue
        rows.append([case, s.get("pp", "not run"), s["nr"],
                     f"{_t(s['pm'])} ({s['ratio']:.2f}x PGM)"])
    return format_table(SUM_HEAD, rows)


# ---------------------------------------------------------------------- 2. series
def series_table(cfg, log):
    rows, ok_all = [], True
    for case in cfg["series_cases"]:
        t0 = time.perf_counter()
        new, ok = series.bench_case(case, cfg["snapshots"], cfg["series_repeat"], 1)
        rows += new
        ok_all &= ok
        log(f"  series {case}: {time.perf_counter() - t0:.0f} s")
    return format_table(series.HEADER, rows), ok_all


# ---------------------------------------------------------------------- 3. ACTIVSg70k
def activsg70k_table(cfg, log):
    if not cfg["activsg70k"]:
        return None
    t0 = time.perf_counter()
    env = dict(os.environ, PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, os.path.join(HERE, "activsg70k.py")], cwd=ROOT,
                         env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    log(f"  activsg70k: {wall:.0f} s")
    text = out.stdout
    if out.returncode != 0:
        return f"activsg70k.py failed (exit {out.returncode}): {out.stderr[-500:]}"
    load = re.search(r"load_case\s+([\d.]+) s", text)
    pf = re.search(r"power flow\s+([\d.]+) s", text)
    rss = re.search(r"peak RSS\s+([\d.]+) MB", text)
    rows = []
    for m in re.finditer(r"estimate sigma (\S+)\s+([\d.]+) s, (\d+) it, success (\w+), max "
                         r"\|dV\| (\S+) p.u., (\d+) buses above 0.05", text):
        rows.append(["exact" if float(m[1]) == 0 else f"sigma {m[1]}", f"{m[2]} s", m[3],
                     m[4], m[5], m[6]])
    table = format_table(("data", "estimate (build + pre-check + solve)", "it", "success",
                          "max\\|dV\\| p.u.", "buses above 0.05"), rows)
    return (table + f"\n\nload_case {load[1] if load else '?'} s, power flow "
            f"{pf[1] if pf else '?'} s; peak RSS of the whole process (load, power flow, "
            f"both estimates) {float(rss[1]) / 1024 if rss else float('nan'):.2f} GB; "
            f"the script's wall time {wall:.0f} s.")


# ---------------------------------------------------------------------- 4. frames
def frames_table(cfg, log):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, os.path.join(HERE, "scenario_frame.py")]
                         + cfg["frame_args"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=ROOT),
                         capture_output=True, text=True)
    log(f"  scenario_frame: {time.perf_counter() - t0:.0f} s")
    if out.returncode != 0:
        return f"scenario_frame.py failed (exit {out.returncode}): {out.stderr[-500:]}"
    lines = out.stdout.splitlines()
    rows, monitor, where = [], [], "IEEE 30"
    for ln in lines:
        if ln.startswith("case2869pegase:"):
            where = "case2869pegase"
        if not ln.startswith("| "):
            continue
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] == "proposed":
            # estimator, solver, path, median, p95, mean, x rt median, x rt mean, it, d, d
            budget = 1000.0 / 30.0      # ms between PMU frames
            rows.append([where] + cells[1:6] + [f"{budget / float(cells[3]):.1f}",
                                                f"{budget / float(cells[5]):.1f}", cells[8]])
        elif cells[0].startswith("current"):
            monitor = cells
    head = ("case", "solver", "path", "median ms/frame", "p95 ms/frame", "mean ms/frame",
            "x real time (median)", "x real time (mean)", "median it")
    notes, where = [], "IEEE 30"
    for ln in lines:
        if ln.startswith("case2869pegase:"):
            where = "case2869pegase"
        if ln.startswith(("IEEE 30,", "case2869pegase:")):
            notes.append(ln)
        elif ln.startswith("frames reported"):
            notes.append(f"{where}: {ln}")
    txt = format_table(head, rows)
    if monitor:
        txt += (f"\n\nThe monitor alone (its update per 30 Hz sample, included in the proposed "
                f"rows): median {monitor[1]} ms, p95 {monitor[2]} ms, mean {monitor[3]} ms, "
                f"max {monitor[4]} ms.")
    return txt + "\n\n" + "\n".join(f"- {n.strip()}" for n in notes)


# ---------------------------------------------------------------------- 5. model build
def build_table(cfg, log):
    import pmuse_opt as po

    po.solve_power_flow(po.load_case("case4gs"))   # warm-up of the parser and pypower
    rows = []
    for case in cfg["build_cases"]:
        t0 = time.perf_counter()
        r = model_build.run_case(case, 15)
        rows.append([case, r["n_bus"], r["m"], r["nnz"], f"{1e3 * r['build_med']:.1f}",
                     f"{1e3 * r['first_med']:.1f}", f"{1e3 * r['eval_s']:.2f}",
                     f"{1e3 * r['jac_s']:.2f}", f"{r['peak_B'] / 2**20:.1f}",
                     f"{r['peak_B'] / r['n_bus']:.0f}", f"{r['max_err']:.1e}"])
        log(f"  model_build {case}: {time.perf_counter() - t0:.0f} s")
    return format_table(("case", "buses", "m", "nnz", "build ms", "build + first use ms",
                         "evaluate ms", "jacobian ms", "peak MB", "peak B/bus",
                         "max\\|h - direct\\|"), rows)


# ---------------------------------------------------------------------- the page
INTRO = """\
# Performance

The current figures, from one run of `benchmarks/report.py --write`, which regenerates this
page: do not edit it by hand (edit the notes in `benchmarks/report.py`). Earlier measurements,
with their dates and scripts, are in [CHANGELOG.md](../CHANGELOG.md). Timings on a shared
2-core machine drift by 10-15 % between runs: read the ratios of tools timed side by side in
one process rather than the absolute times.
"""

NOTES = """\
## Method notes

**The mapping to power-grid-model.** `benchmarks/vs_power_grid_model.py`'s module docstring
gives it (bus -> `node`, branch -> `generic_branch` on the to-bus base voltage, shunts, one
`source`, a zero `sym_load` per bus, P/Q and |V| sensors); `tests/test_vs_power_grid_model.py`
checks it against pypower's power-flow truth (exact data: PGM's estimate is the truth to
1e-10, base voltages scrambled or not) and against scipy's minimiser of PGM's objective.

**Sets.** `scada` is the full SCADA plan (P/Q injections at every bus, P/Q flows at both
ends of every in-service branch, |V|² at every bus) with σ = 0.01 p.u. noise, seed 2024.
`vs_power_grid_model.py --sets` also has `exact` and two PMU sets (voltage phasors at 10 %
of the buses, with or without the branch currents there; |V|² is left out at PMU buses in
both tools, since PGM merges a bus's voltage sensors and drops the angle if one has none).

**Time.** PGM: `PowerGridModel(input)` plus its first `calculate_state_estimation` (error
tolerance 1e-8, at most 100 NR / 5000 IL iterations), the input arrays built outside the
timing as pmuse's `MeasurementSet` is. pmuse: `estimate()`, which includes the model build
and the observability pre-check; `build_model` alone and `estimate(...,
check_observability=False)` are timed in the same loop. PGM does not report its iterations:
`it` is the smallest `max_iterations` that does not raise `IterationDiverge` (bisection).

**Same WLS minimiser?** The objectives never coincide exactly: PGM has no |V|² sensor, and
its |V| residual is `(m − |V|)·2m/σ` where ours is `(m² − |V|²)/σ` (equal to first order);
the P/Q terms are the same (PGM's NR imposes the injections through Lagrange multipliers with
variance σ², the same WLS). So the scripts check per objective: `GN→own` is the length of one
Gauss–Newton step of a tool's *own* objective from its estimate (0 at a minimiser), and the
two estimates differ by the second-order term only (one Gauss–Newton step of pmuse's
objective from PGM's NR estimate lands on pmuse's, `GN→pmuse` in the script's full table).
PGM's iterative_linear linearises the power sensors around the current voltage: another
objective again.

**case_ACTIVSg10k.** PGM's Newton–Raphson stops at a point that is not a minimiser of its
own objective (`GN→own` ~1e-2 above), even with exact data and at tolerance 1e-12 (a fixed
point of its iteration, not a loose tolerance:
`vs_power_grid_model.py --cases case_ACTIVSg10k --sets exact --tolerance 1e-12`);
iterative_linear and pmuse reach the truth from the same input, so the mapping is right.

**With PMUs.** PGM 1.12 takes a voltage phasor as a `sym_voltage_sensor` with
`u_angle_measured` (its NR fits magnitude and angle, polar; pmuse fits `Re V`, `Im V`) and a
current phasor as a `sym_current_sensor` with `angle_measurement_type = global_angle` (its
form was not identified). Its NR diverges or raises `SparseMatrixError` on the pegase cases
as soon as more than a handful of buses have PMU angles (a likely cause, read in
`newton_raphson_se_solver.hpp`: it starts every bus at the mean measured angle), and its
iterative_linear needs hundreds of iterations there. `vs_power_grid_model.py --sets
scada+pmuV scada+pmuVI` prints those tables.

**pandapower.** `benchmarks/vs_pandapower.py` builds both networks from the same MATPOWER
file (`pandapower.converter.from_mpc`) and gives both tools the same noisy numbers (bus
injections change sign: pandapower's bus measurements use the load convention; |V| as
measured, pmuse's `vm2 = m²` with σ `2 m 0.01`); flows on branches that `from_mpc` turns into
`impedance` elements are dropped for both (`dropped`). pandapower's estimator is
`StateEstimation(net, 1e-6, 50, "wls").estimate(...)` from a flat start (what
`pandapower.estimation.estimate(net, init="flat")` runs); pmuse runs with
`check_observability=False` there, as pandapower checks nothing either. Its noise draw is
not the one of `vs_power_grid_model.py`, so the two tables' pmuse times differ slightly.
pandapower's WLS builds dense m x m arrays: about 6 GB on case2869pegase and a 63 GiB one on
case9241pegase, so it is not run on the larger cases.

**Other measurements.** [BENCHMARKS.md](../benchmarks/BENCHMARKS.md) lists every script;
the factorization backends are compared in [factorization.md](factorization.md).
"""


def page(head, sections) -> str:
    out = [INTRO, "\n".join(head), ""]
    for title, cmd, includes, body in sections:
        out += [f"## {title}", "", f"`{cmd}`", "", includes, "", body, ""]
    out.append(NOTES)
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small cases only (smoke run)")
    ap.add_argument("--write", action="store_true", help="regenerate docs/performance.md")
    a = ap.parse_args(argv)
    argv = sys.argv[1:] if argv is None else list(argv)
    cfg = QUICK if a.quick else FULL
    t_start = time.perf_counter()
    head = header_lines(argv)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    print("\n".join(head) + "\n", flush=True)
    sections = []

    def add(title, cmd, includes, body):
        sections.append((title, cmd, includes, body))
        print(f"## {title}\n\n{body}\n", flush=True)

    log("1. one estimate")
    pgm_rows, pp_rows, summary = one_estimate(cfg, log)
    rep = cfg["pgm_repeat"]
    add("Summary", ".venv/bin/python benchmarks/report.py",
        "The README's table. Same network, same noisy SCADA values (σ = 0.01 p.u.), flat "
        "start. pandapower: warm call (and the first call of the process) from table 1b; "
        "power-grid-model: construction + first call; pmuse: `estimate()` with the model "
        "build and the observability check; both from table 1a.",
        summary_table(summary))
    add("1a. One estimate against power-grid-model",
        f".venv/bin/python benchmarks/vs_power_grid_model.py --cases "
        f"{' '.join(cfg['pgm_cases'])} --sets scada "
        f"--repeat {rep}",
        f"Medians of {rep} repeats, alternating in one process (PGM NR, PGM IL, pmuse). "
        "PGM: `PowerGridModel(input)` + first `calculate_state_estimation` (tolerance 1e-8). "
        "pmuse: `estimate(net, ms, method=\"curvilinear\")` with the model build and the "
        "observability pre-check; in brackets the build alone and the estimate without the "
        "pre-check. `GN→own`: one Gauss–Newton step of the tool's own objective from its "
        "estimate (0 at a minimiser).",
        format_table(PGM_HEAD, pgm_rows))
    add("1b. One estimate against pandapower",
        f".venv/bin/python benchmarks/vs_pandapower.py --cases {' '.join(cfg['pp_cases'])} "
        f"--repeat {cfg['pp_repeat']}",
        "pandapower `StateEstimation(...).estimate` (WLS, flat start): the first call of the "
        f"process, then the median of {cfg['pp_repeat']} warm calls; pmuse `estimate(..., "
        f"method=\"curvilinear\", check_observability=False)`, median of {cfg['pp_repeat']}. "
        "Peak RSS: each tool once more in a fresh subprocess (setup included; in brackets the "
        "increase due to the estimate). "
        + "; ".join(f"{c}: {PP_SKIP[c]}" for c in cfg["pgm_cases"] if c in PP_SKIP) + ".",
        format_table(PP_HEAD, pp_rows))
    log("2. series")
    body, ok = series_table(cfg, log)
    add("2. Time series: `Estimator.series` against power-grid-model's batch",
        f".venv/bin/python benchmarks/series.py --cases {' '.join(cfg['series_cases'])} "
        "--snapshots "
        f"{cfg['snapshots']} --repeat {cfg['series_repeat']}",
        f"{cfg['snapshots']} snapshots of the same full SCADA meters with new noise. PGM: one "
        "`PowerGridModel`, one `calculate_state_estimation(update_data=...)` with the "
        "sensors' new values, sequential (`threading=-1`). pmuse: one `Estimator`, "
        "`series(values, x0=\"warm\" | \"flat\")`; the loop of `estimate` it replaces for "
        "reference. ms/snapshot: the whole call / T (median of the repeats), the construction "
        "of PGM's model and of the Estimator outside (in `notes`); `vs one-shot`: the largest "
        "difference of a snapshot to `estimate` from the same start (the contract: <= 1e-8). "
        f"Every series snapshot converged: {ok}.", body)
    log("3. ACTIVSg70k")
    body = activsg70k_table(cfg, log)
    if body is not None:
        add("3. case_ACTIVSg70k", ".venv/bin/python benchmarks/activsg70k.py",
            "Full SCADA plan + PMUs at every 100th bus, from flat, one process, the estimate "
            "with the model build and the observability pre-check; peak RSS: `VmHWM` of the "
            "script's process. Goal: < 10 s, < 4 GB. With noise the largest errors are at "
            "weakly observable buses (Cramér–Rao std up to 0.58 p.u., "
            "[observability.md](observability.md)); `activsg70k.py --check-minimiser` "
            "re-estimates from the power-flow truth to check that flat start and truth reach "
            "the same minimiser.",
            body)
    log("4. frames")
    fa = " ".join(cfg["frame_args"])
    add("4. Streaming frames (30 Hz PMUs, SCADA every 2 s)",
        f".venv/bin/python benchmarks/scenario_frame.py {fa}",
        "The proposed estimator per PMU frame between SCADA scans (the monitor's update "
        "included), IEEE 30 over the 40 s scenario of `pmuse reproduce` (1200 frames) and "
        "case2869pegase over 4 s (120 frames, PMUs at 10 % of the buses): the old path "
        "(`solve` at every frame) and the new one (one `FrameSolver`), runs alternating, the "
        "second run of each reported; real time is 33.3 ms per frame. Goals: IEEE 30 >= 100x "
        "real time (median), case2869pegase >= 1x. The scenario's truth (power flows) is "
        "built outside the timing.", frames_table(cfg, log))
    log("5. model build")
    add("5. Model build",
        f".venv/bin/python benchmarks/model_build.py {' '.join(cfg['build_cases'])}",
        "Full SCADA plan. `build_model`: median of up to 15 runs (6 s budget); build + first "
        "use: with the first `evaluate` and the first `jacobian(z, free)` (which build the "
        "fixed patterns); evaluate / jacobian: median of 50 later calls; peak: tracemalloc "
        "peak of one build; max\\|h - direct\\|: the model against complex numpy from Ybus at "
        "the power-flow solution.", build_table(cfg, log))
    total = time.perf_counter() - t_start
    load = os.getloadavg()
    tail = (f"Whole run: {total / 60:.1f} min; load average at the end {load[0]:.1f} / "
            f"{load[1]:.1f} / {load[2]:.1f}.")
    print(tail)
    if a.write:
        text = page(head, sections).replace("- BLAS / OpenMP", f"- {tail}\n- BLAS / OpenMP")
        with open(DOC, "w") as fh:
            fh.write(text.rstrip() + "\n")
        log(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
