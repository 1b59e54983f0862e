"""Benchmark: gross-error identification and robust estimators (issue 12).

Sections (each prints a table; seeds differ from the tests'):

1. ``single``: case30 and case118, SCADA + PMUs (the test placements), sigma 0.01: for each
   of ``--trials`` trials a fresh noise draw and one 20-sigma error (random sign) on a random
   non-critical measurement; identified (the row is in ``report.bad``), good rows removed.
2. ``alarm``: chi-square alarm rate on clean data over ``--seeds`` seeds (goal alpha +- 0.02),
   next to a control: the exact chi-square of the same noise draw,
   ``J_lin = ||(I - P) e||^2`` with ``e`` the weighted noise and ``P`` the projection onto
   the range of the weighted Jacobian at the truth (dense QR); ``J_lin`` is chi-square with
   ``m - n`` degrees of freedom by construction, so what it shows is the sample, and
   ``J - J_lin`` is the model's nonlinearity.
3. ``robust``: ``estimate(criterion="lav" | "huber")`` (started from the WLS estimate)
   against clean WLS over ``--robust-seeds`` seeds: the RMS of ``||V - V_true||`` and, in
   the information metric, ``sqrt(mean d^T G d)`` with ``d = x - x_true`` and ``G`` the
   gain matrix at the truth (``n`` in expectation for WLS: the Cramér–Rao bound), each as
   a ratio to clean WLS with a bootstrap 95 % interval; on clean data (goal 1.3x) and with
   two 50-sigma errors (goal 3x).  ``share`` is the part of the WLS squared error along
   the weakest singular direction of the weighted Jacobian at the truth, and ``cos to
   rotation`` the cosine between that direction and the rotation ``V -> e^{j theta} V``.
4. ``interacting``: two conforming errors on one branch (+e on p_flow from, -e on p_flow
   to, e = 20 sigma): what LNR removes; LAV / Huber errors against clean WLS.
5. ``lav-speed``: the LAV step LP in its dual form warm-started in one HiGHS instance
   (``lp="highspy"``) against the primal LP rebuilt cold by ``scipy.optimize.linprog``
   every time (``lp="linprog"``, the first version), from flat and from the WLS estimate.
   ``huber-speed``: ``estimate(criterion="huber")`` with the Newton step (default) and
   with IRLS (``step="irls"``, the first version), clean and with two 50-sigma errors.
6. ``pandapower``: the same SCADA sets (built by ``vs_pandapower.build``: same network
   file, same noisy numbers, pandapower's conventions) with one 20-sigma error on a P or
   Q row, given to ``pandapower.estimation.remove_bad_data`` (rn_max_threshold 3) and to
   ``identify_bad_data``: identified, good rows removed, time.  pandapower runs with its
   address space capped (``--pp-mem-gb``): its normalised residuals use dense m x m arrays.
7. ``wrong-zi``: case30 and case118, SCADA with zero injections as precise rows
   (``zero_injection=True``), sigma 0.01: for each of ``--trials`` trials a fresh noise draw
   and one zero-injection ``p_inj`` row (a random zero-injection bus) given a load of
   ``size`` p.u. (the bus's load left out of the case); identified (the row is in
   ``report.bad``, found by its normalised Lagrange multiplier), good rows removed, and the
   multiplier's standard deviation in p.u. (``size`` over the normalised multiplier at
   the first round: the smallest wrong injection found is about 4 of them).
8. ``scale``: case2869pegase (SCADA): one estimate vs ``identify_bad_data`` with one gross
   error (goal: within 5x, issue 24), the residual analysis per round and, of it, the
   factorization + selected inversion + leverages (``hat_diagonal`` of the weighted
   Jacobian at the estimate); the three alternate, ``--repeat`` times (after one warm-up
   run that loads the compiled kernels), medians.  Then
   ``estimate(criterion="lav" | "huber")`` once each on the same set.
9. ``series``: ``identify_bad_data_series`` on ``--series`` clean case30 SCADA snapshots
   (sigma 0.01, alpha 0.01) with ``screen="chi2"``, and on a fifth of them with
   ``screen="all"``: chi-square alarms, snapshots that lose a (good) row, rows removed,
   per snapshot; and each cleaned snapshot against a plain ``Estimator.series`` of the
   values with the removed rows NaN (max |dV|).  ``series-scale``: case2869pegase,
   ``--series-scale`` snapshots of full SCADA with a 25-sigma error in two of them: the
   plain series against ``identify_bad_data_series`` (alternating, ``--repeat``, medians),
   and what each screened snapshot costs.

Run:  .venv/bin/python benchmarks/bad_data.py [--sections single,alarm,...] [--trials 50]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import pmuse_opt as po  # noqa: E402
from pmuse_opt.baddata import identify_bad_data, normalised_residuals  # noqa: E402
from pmuse_opt.solvers import Problem  # noqa: E402
from pmuse_opt.solvers.lav import solve_lav  # noqa: E402
from _util import format_table, machine_line  # noqa: E402

PMU = {"case30": (1, 10, 12, 27), "case118": (1, 30, 60, 90, 110)}
OPTS = dict(tol=0.0, xtol=1e-10, max_iter=100)
SEED0 = 424_242


def _truth(name):
    net = po.load_case(name)
    return net, po.solve_power_flow(net)


def single(trials):
    rows = []
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        ok = good = 0
        t = []
        for k in range(trials):
            rng = np.random.default_rng(SEED0 + k)
            ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=rng)
            nr = normalised_residuals(net, ms, po.estimate(net, ms))
            i = int(rng.choice(np.flatnonzero(np.isfinite(nr.normalised))))
            v = ms.value.copy()
            v[i] += rng.choice([-1.0, 1.0]) * 20 * ms.sigma[i]
            t0 = time.perf_counter()
            rep = identify_bad_data(net, ms.replace(value=v))
            t.append(time.perf_counter() - t0)
            ok += i in rep.bad
            good += len([b for b in rep.bad if b != i])
        rows.append([name, trials, f"{ok}/{trials}", good, f"{np.median(t):.3f}"])
    print(format_table(["case", "trials", "identified", "good removed", "median s"], rows))


def wrong_zero_injection(trials, sizes=(0.02, 0.05, 0.1, 0.3)):
    from pmuse_opt.linalg import precise_rows
    rows = []
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        for size in sizes:
            ok = good = 0
            sd = []
            for k in range(trials):
                rng = np.random.default_rng(SEED0 + k)
                ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=rng,
                                   zero_injection=True)
                zi = np.flatnonzero(precise_rows(1.0 / ms.sigma) & (ms.kind == "p_inj"))
                i = int(rng.choice(zi))
                v = ms.value.copy()
                v[i] = size
                rep = identify_bad_data(net, ms.replace(value=v))
                ok += i in rep.bad
                good += len([b for b in rep.bad if b != i])
                sd.append(size / rep.rounds[0].normalised[i])
            rows.append([name, len(zi), size, trials, f"{ok}/{trials}", good,
                         f"{np.nanmedian(sd):.4f}"])
    print(format_table(["case", "ZI p rows", "load p.u.", "trials", "identified",
                        "good removed", "median sd of lambda (p.u.)"], rows))


def alarm(seeds):
    from scipy import stats
    rows = []
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        x_true = np.concatenate([pf.V.real, pf.V.imag])
        p, p_lin, gap = [], [], []
        Q = exact = None
        for k in range(seeds):
            ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=SEED0 + 7 * k)
            if Q is None:
                model = po.build_model(net, ms)
                z = np.append(x_true, 1.0)
                Q = np.linalg.qr(model.jacobian(z).toarray() / ms.sigma[:, None])[0]
                exact = model.evaluate(z)
            res = po.estimate(net, ms)
            dof = len(ms) - res.info["n_free"]
            e = (ms.value - exact) / ms.sigma
            J_lin = float(e @ e - np.sum((Q.T @ e) ** 2))
            p.append(stats.chi2.sf(res.cost ** 2, dof))
            p_lin.append(stats.chi2.sf(J_lin, dof))
            gap.append(res.cost ** 2 - J_lin)
        p, p_lin, gap = np.array(p), np.array(p_lin), np.abs(gap)
        lo, hi = stats.binom.ppf([0.005, 0.995], seeds, 0.01) / seeds
        rows.append([name, seeds, dof, f"{np.mean(p < 0.01):.3f}", f"{np.mean(p_lin < 0.01):.3f}",
                     f"[{lo:.3f}, {hi:.3f}]", f"{np.mean(p < 0.05):.3f}",
                     f"{stats.kstest(p, 'uniform').pvalue:.3f}",
                     f"{stats.kstest(p_lin, 'uniform').pvalue:.3f}",
                     f"{np.median(gap):.3f} / {gap.max():.3f}"])
    print(format_table(["case", "seeds", "m - n", "alarm a=0.01", "control J_lin",
                        "99 % binomial range", "alarm a=0.05", "KS p", "KS p control",
                        "|J - J_lin| median / max"], rows))


def _err(net, pf, x):
    return float(np.linalg.norm(x[:net.n_bus] + 1j * x[net.n_bus:] - pf.V))


def _ratio_ci(num, den, rng, n_boot=2000):
    """``sqrt(mean num / mean den)`` and its bootstrap 95 % interval (seeds resampled)."""
    num, den = np.asarray(num), np.asarray(den)
    idx = rng.integers(0, num.size, (n_boot, num.size))
    b = np.sqrt(num[idx].mean(axis=1) / den[idx].mean(axis=1))
    lo, hi = np.percentile(b, [2.5, 97.5])
    return f"{np.sqrt(num.mean() / den.mean()):.3f} [{lo:.2f}, {hi:.2f}]"


def robust(seeds):
    rows = []
    crits = ("wls", "lav", "huber")
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        x_true = np.concatenate([pf.V.real, pf.V.imag])
        sq = {(c, b): [] for c in crits for b in ("clean", "bad")}
        info = {(c, b): [] for c in crits for b in ("clean", "bad")}
        tt = {c: [] for c in crits}
        G = weakest = None
        for k in range(seeds):
            rng = np.random.default_rng(SEED0 + 13 * k)
            ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=rng)
            if G is None:
                A = po.build_model(net, ms).jacobian(np.append(x_true, 1.0)).toarray() \
                    / ms.sigma[:, None]
                G = A.T @ A
                weakest = np.linalg.svd(A, full_matrices=False)[2][-1]
                rotation = np.concatenate([-pf.V.imag, pf.V.real])  # d/dtheta of e^{j theta} V
                cos_rot = abs(float(weakest @ rotation)) / float(np.linalg.norm(rotation))
            idx = rng.choice(len(ms), 2, replace=False)
            v = ms.value.copy()
            v[idx] += 50 * ms.sigma[idx] * rng.choice([-1.0, 1.0], 2)
            for b, s in (("clean", ms), ("bad", ms.replace(value=v))):
                for c in crits:
                    t0 = time.perf_counter()
                    d = po.estimate(net, s, criterion=c).x - x_true
                    if b == "clean":
                        tt[c].append(time.perf_counter() - t0)
                    sq[c, b].append(float(d @ d))
                    info[c, b].append(float(d @ G @ d))
                    if (c, b) == ("wls", "clean"):
                        info.setdefault("weak", []).append(float(weakest @ d) ** 2)
        brng = np.random.default_rng(0)
        w_sq, w_inf = sq["wls", "clean"], info["wls", "clean"]
        for c in crits:
            rows.append([name, seeds, c.upper(),
                         _ratio_ci(sq[c, "clean"], w_sq, brng), _ratio_ci(info[c, "clean"], w_inf, brng),
                         _ratio_ci(sq[c, "bad"], w_sq, brng), _ratio_ci(info[c, "bad"], w_inf, brng),
                         f"{np.median(tt[c]):.3f}"])
        rows.append([name, seeds, "(WLS)", f"share {np.sum(info['weak']) / np.sum(w_sq):.2f}, "
                     f"cos to rotation {cos_rot:.4f}",
                     f"mean d'Gd {np.mean(w_inf):.1f} (n = {G.shape[0]})", "", "", ""])
    print(format_table(["case", "seeds", "criterion", "clean: ||dV|| ratio", "clean: info ratio",
                        "2x50s: ||dV|| ratio", "2x50s: info ratio", "median s (clean)"], rows))
    print("(ratios to clean WLS: sqrt of mean ||d||^2 and of mean d'Gd over the seeds, "
          "bootstrap 95 % interval; goal clean <= 1.3, 2x50s <= 3)")


def interacting(seeds):
    rows = []
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        for k in range(seeds):
            rng = np.random.default_rng(SEED0 + 31 * k)
            ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=rng)
            br = int(rng.choice(np.flatnonzero(net.branch_in_service)))
            fr = int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == br) & (ms.side == "from"))[0])
            to = int(np.flatnonzero((ms.kind == "p_flow") & (ms.branch == br) & (ms.side == "to"))[0])
            v = ms.value.copy()
            v[fr] += 20 * ms.sigma[fr]
            v[to] -= 20 * ms.sigma[to]
            bad = ms.replace(value=v)
            clean = _err(net, pf, po.estimate(net, ms).x)
            rep = identify_bad_data(net, bad)
            est = {c: po.estimate(net, bad, criterion=c) for c in ("wls", "lav", "huber")}
            removed = ", ".join(("*" if b in (fr, to) else "") + bad.describe(b) for b in rep.bad)
            rej = {c: est[c].info["rejected"] for c in ("lav", "huber")}
            rows.append([name, br, removed or "-", rep.identified,
                         f"{_err(net, pf, est['wls'].x) / clean:.2f}",
                         f"{_err(net, pf, rep.estimate.x) / clean:.2f}",
                         f"{_err(net, pf, est['lav'].x) / clean:.2f}",
                         f"{_err(net, pf, est['huber'].x) / clean:.2f}",
                         " / ".join(f"{int(np.isin([fr, to], rej[c]).sum())}+{rej[c].size - int(np.isin([fr, to], rej[c]).sum())}"
                                    for c in ("lav", "huber"))])
    print(format_table(["case", "branch", "LNR removed (* = a corrupted row)", "identified",
                        "WLS err/clean", "LNR err/clean", "LAV err/clean", "Huber err/clean",
                        "rejected LAV / Huber (corrupt+good)"], rows))


def lav_speed(repeat):
    rows = []
    for name in ("case30", "case118"):
        net, pf = _truth(name)
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU[name], sigma=0.01, rng=SEED0 + 3)
        model = po.build_model(net, ms)
        starts = {"flat": net.flat_state(), "WLS": po.estimate(net, ms).x}
        for start, x0 in starts.items():
            out = {}
            for _ in range(repeat):  # alternate the two backends
                for lp in ("linprog", "highspy"):
                    t0 = time.perf_counter()
                    r = solve_lav(Problem(model, 1.0 / ms.sigma, x0, ()), **OPTS, lp=lp)
                    out.setdefault(lp, []).append((time.perf_counter() - t0, r))
            cells = []
            for lp in ("linprog", "highspy"):
                t, r = np.median([o[0] for o in out[lp]]), out[lp][0][1]
                cells += [f"{t:.3f}", f"{r.nit} / {r.info['lp_solves']} / {r.info['simplex_iterations']}"]
            r = out["highspy"][0][1]
            dx = float(np.abs(out["linprog"][0][1].x - r.x).max())
            t_old, t_new = (np.median([o[0] for o in out[k]]) for k in ("linprog", "highspy"))
            prob = Problem(model, 1.0 / ms.sigma, r.x, ())
            zeros = int(np.sum(np.abs(prob.residual(r.x)) < 1e-8))
            rows.append([name, start, *cells, f"{t_old / t_new:.1f}", f"{dx:.1e}",
                         f"{zeros} / {prob.n_free}"])
    print(format_table(["case", "start", "linprog s", "it / LPs / pivots", "highspy warm s",
                        "it / LPs / pivots", "speed-up", "max |x diff|",
                        "zero residuals / n at the end"], rows))


@contextlib.contextmanager
def _address_space_limit(gb):
    """Cap this process's address space at its current size + ``gb`` GB while pandapower
    runs (its ``remove_bad_data`` forms the m x m residual covariance densely: 5.8 GB per
    array on case2869pegase, more than a shared machine can spare), so that it fails
    with MemoryError instead of taking the machine's memory."""
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as f:
        size = int(f.read().split()[0]) * resource.getpagesize()
    cap = size + int(gb * 2 ** 30)
    resource.setrlimit(resource.RLIMIT_AS, (cap if hard < 0 else min(cap, hard), hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def huber_speed(repeat, cases=("case30", "case118", "case2869pegase")):
    rows = []
    for name in cases:
        net, pf = _truth(name)
        ms = po.synthesize(net, pf.V, "scada", pmu=PMU.get(name), sigma=0.01, rng=SEED0 + 5)
        rng = np.random.default_rng(SEED0 + 6)
        idx = rng.choice(len(ms), 2, replace=False)
        v = ms.value.copy()
        v[idx] += 50 * ms.sigma[idx]
        for label, s in (("clean", ms), ("2x50 sigma", ms.replace(value=v))):
            out = {}
            for _ in range(repeat):  # alternate the two steps
                for step in ("irls", "newton"):
                    t0 = time.perf_counter()
                    r = po.estimate(net, s, criterion="huber", step=step)
                    out.setdefault(step, []).append((time.perf_counter() - t0, r))
            (ri, rn) = (out[k][0][1] for k in ("irls", "newton"))
            ti, tn = (float(np.median([o[0] for o in out[k]])) for k in ("irls", "newton"))
            rows.append([name, label, ri.nit, f"{ti:.3f}", rn.nit, f"{tn:.3f}", f"{ti / tn:.1f}",
                         f"{np.abs(ri.x - rn.x).max():.1e}",
                         f"{abs(ri.info['objective'] - rn.info['objective']):.1e}"])
    print(format_table(["case", "data", "IRLS it", "IRLS s", "Newton it", "Newton s", "speed-up",
                        "max |x diff|", "|objective diff|"], rows))
    print("(estimate(criterion='huber', step=...), WLS start included; median of --repeat runs)")


def pandapower_side_by_side(trials, cases, mem_gb):
    import copy
    import vs_pandapower as vp
    from pandapower.estimation import remove_bad_data

    vp._quiet_pandapower()
    rows = []
    for case in cases:
        setup = vp.build(case)
        net, ms, ppn0 = setup["net"], setup["ms"], setup["ppn"]
        rng = np.random.default_rng(SEED0 + 1)
        rows_pq = np.flatnonzero(np.isin(ms.kind, ["p_inj", "q_inj", "p_flow", "q_flow"]))
        for k in range(trials):
            i = int(rng.choice(rows_pq))
            sgn = rng.choice([-1.0, 1.0])
            v = ms.value.copy()
            v[i] += sgn * 20 * ms.sigma[i]
            ppn = copy.deepcopy(ppn0)
            flip = -1.0 if ms.kind[i] in ("p_inj", "q_inj") else 1.0
            ppn.measurement.loc[ppn.measurement.index[i], "value"] += (
                flip * sgn * 20 * ms.sigma[i] * net.base_mva)
            before = set(ppn.measurement.index)
            t0 = time.perf_counter()
            try:
                with _address_space_limit(mem_gb):
                    ok = remove_bad_data(ppn, init="flat", rn_max_threshold=3.0)
                err = ""
            except MemoryError:
                ok, err = False, f"MemoryError (limit {mem_gb:g} GB)"
            except Exception as exc:  # noqa: BLE001 - report whatever pandapower raises
                ok, err = False, type(exc).__name__
            t_pp = time.perf_counter() - t0
            gone = sorted(before - set(ppn.measurement.index))
            pos = {lab: r for r, lab in enumerate(ppn0.measurement.index)}
            gone_rows = [pos[g] for g in gone]
            t0 = time.perf_counter()
            rep = identify_bad_data(net, ms.replace(value=v), check_observability=False)
            t_po = time.perf_counter() - t0
            rows.append([case, ms.describe(i), f"{i in gone_rows}{' ' + err if err else ''}",
                         len([g for g in gone_rows if g != i]), f"{t_pp:.2f}",
                         f"{i in rep.bad}", len([b for b in rep.bad if b != i]), f"{t_po:.2f}"])
    print(format_table(["case", "corrupted (20 sigma)", "pandapower found", "pp good removed",
                        "pp s", "pmuse found", "pmuse good removed", "pmuse s"], rows))


def scale(repeat):
    from pmuse_opt.linalg.selinv import hat_diagonal
    from pmuse_opt.residuals import _reference_columns
    rows = []
    for name in ("case2869pegase",):
        net, pf = _truth(name)
        ms = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=SEED0)
        i = int(np.flatnonzero(ms.kind == "p_flow")[100])
        v = ms.value.copy()
        v[i] += 20 * ms.sigma[i]
        bad = ms.replace(value=v)
        res = po.estimate(net, bad)
        model = po.build_model(net, bad)
        free = np.setdiff1d(np.arange(model.n), _reference_columns(net, bad, res.x,
                                                                   res.info["fixed"]))
        A = model.jacobian(np.append(res.x, 1.0), free)
        A.data *= np.repeat(1.0 / bad.sigma, np.diff(A.indptr))
        t_est, t_id, t_nr, t_hat, found = [], [], [], [], None
        for k in range(repeat + 1):  # alternate the three; run 0 is a warm-up
            t0 = time.perf_counter()
            res = po.estimate(net, bad)
            te = time.perf_counter() - t0
            t0 = time.perf_counter()
            rep = identify_bad_data(net, bad)
            ti = time.perf_counter() - t0
            t0 = time.perf_counter()
            hat_diagonal(A)
            th = time.perf_counter() - t0
            if k:
                t_est.append(te)
                t_id.append(ti)
                t_hat.append(th)
                t_nr.append(np.median([r.seconds for r in rep.rounds]))
            found = rep.bad
        e, d = float(np.median(t_est)), float(np.median(t_id))
        rows.append([name, len(ms), f"{e:.3f}", f"{d:.3f}", f"{d / e:.1f}", len(rep.rounds),
                     f"{np.median(t_nr):.3f}", f"{np.median(t_hat):.3f}", f"{found == (i,)}"])
    print(format_table(["case", "m", "estimate s", "identify s", "ratio (goal <= 5)", "rounds",
                        "residual analysis s / round", "of it hat_diagonal s",
                        "found exactly"], rows))
    rows = []
    for crit in ("lav", "huber"):  # once each: the robust fits on the same set
        t0 = time.perf_counter()
        r = po.estimate(net, bad, criterion=crit)
        t = time.perf_counter() - t0
        rows.append([name, crit.upper(), f"{t:.2f}", f"{t / e:.1f}", r.nit,
                     r.info.get("lp_solves", "-"), r.info.get("ipm_solves", "-"),
                     f"{i in r.info['rejected']}", r.info["rejected"].size,
                     f"{np.abs(r.V - pf.V).max():.2e}", f"{np.abs(res.V - pf.V).max():.2e}"])
    print(format_table(["case", "criterion", "s (WLS start included)", "/ one WLS estimate",
                        "it", "LPs", "of them IPM", "corrupted row rejected", "rejected",
                        "max |dV|", "WLS max |dV|"], rows))


def series_clean(T, screens=(("chi2", 1.0), ("all", 0.2))):
    """Clean case30 snapshots through identify_bad_data_series with each screen (the second
    on the given share of them: a residual analysis per snapshot)."""
    from pmuse_opt.measurements import measurement_values

    net, pf = _truth("case30")
    lay = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    z = measurement_values(net, pf.V, lay.kind, lay.bus, lay.branch, lay.side)
    vals = z + lay.sigma * np.random.default_rng(SEED0).standard_normal((T, len(lay)))
    est = po.Estimator(net, lay)
    rows = []
    for screen, share in screens:
        n = max(1, int(T * share))
        t0 = time.perf_counter()
        out = po.identify_bad_data_series(est, vals[:n], alpha=0.01, screen=screen)
        secs = time.perf_counter() - t0
        plain = est.series(vals[:n])
        cut = vals[:n].copy()
        for t, r in enumerate(out.removed):
            cut[t, r] = np.nan
        diff = float(np.max(np.abs(est.series(cut).V - out.V)))
        alarms = int(np.sum(plain.p_value < 0.01))
        hit = sum(len(r) > 0 for r in out.removed)
        rows.append([screen, n, alarms, f"{alarms / n:.2e}", hit, f"{hit / n:.1e}",
                     sum(len(r) for r in out.removed), f"{diff:.1e}", f"{secs:.1f}"])
    print(format_table(["screen", "snapshots", "alarms", "per snapshot",
                        "snapshots losing a row", "per snapshot", "rows removed",
                        "vs series of the cut values", "seconds"], rows))


def series_scale(T, repeat):
    from pmuse_opt.measurements import measurement_values

    net, pf = _truth("case2869pegase")
    lay = po.synthesize(net, pf.V, "scada", sigma=0.01, rng=0)
    z = measurement_values(net, pf.V, lay.kind, lay.bus, lay.branch, lay.side)
    rng = np.random.default_rng(SEED0)
    vals = z + lay.sigma * rng.standard_normal((T, len(lay)))
    bad = [(T // 3, 1234, 25.0), (T // 2, 5000, 25.0), (2 * T // 3, 20000, 40.0)]
    for t, i, k in bad:
        vals[t, i] += k * lay.sigma[i]
    est = po.Estimator(net, lay)
    est.series(vals[:1])   # the plan and the compiled kernels, once
    plain = est.series(vals)
    secs = {"series": [], "chi2": [], "all": []}
    outs = {}
    for _ in range(repeat):
        for name in secs:
            t0 = time.perf_counter()
            outs[name] = (est.series(vals) if name == "series" else
                          po.identify_bad_data_series(est, vals, screen=name))
            secs[name].append(time.perf_counter() - t0)
    base = float(np.median(secs["series"]))
    rows = []
    for name in ("series", "chi2", "all"):
        med = float(np.median(secs[name]))
        found = ["-" if name == "series" else
                 ("yes" if outs[name].removed[t].tolist() == [i] else "no")
                 for t, i, _ in bad]
        other = "-" if name == "series" else sum(
            len(r) for t, r in enumerate(outs[name].removed) if t not in [b[0] for b in bad])
        rows.append([name if name == "series" else f"identify, screen={name}", T,
                     f"{med:.2f}", f"{med / base:.1f}"]
                    + [f"{found[j]} (p {plain.p_value[t]:.1e})" for j, (t, _, _) in
                       enumerate(bad)] + [other])
    print(format_table(["case2869pegase", "snapshots", "seconds", "vs series"]
                       + [f"{k:g} sigma at row {i}" for _, i, k in bad]
                       + ["good rows removed"], rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections",
                    default="single,alarm,robust,interacting,lav-speed,huber-speed,pandapower,"
                            "wrong-zi,scale,series,series-scale")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--robust-seeds", type=int, default=50)
    ap.add_argument("--interacting", type=int, default=5, help="branches per case")
    ap.add_argument("--pp-trials", type=int, default=3)
    ap.add_argument("--pp-cases", default="case30,case118,case2869pegase")
    ap.add_argument("--pp-mem-gb", type=float, default=10.0,
                    help="address space pandapower may add (GB) before MemoryError")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--series", type=int, default=10000, help="clean snapshots (series)")
    ap.add_argument("--series-scale", type=int, default=20,
                    help="snapshots of case2869pegase (series-scale)")
    a = ap.parse_args(argv)
    print(machine_line())
    secs = a.sections.split(",")
    if "single" in secs:
        print("\n## single 20-sigma error"); single(a.trials)
    if "alarm" in secs:
        print("\n## chi-square alarm rate on clean data"); alarm(a.seeds)
    if "robust" in secs:
        print("\n## LAV / Huber"); robust(a.robust_seeds)
    if "interacting" in secs:
        print("\n## interacting errors"); interacting(a.interacting)
    if "huber-speed" in secs:
        print("\n## Huber: Newton step vs IRLS"); huber_speed(a.repeat)
    if "lav-speed" in secs:
        print("\n## LAV step LP: warm-started highspy vs rebuilt linprog"); lav_speed(a.repeat)
    if "pandapower" in secs:
        print("\n## against pandapower remove_bad_data"); pandapower_side_by_side(
            a.pp_trials, a.pp_cases.split(","), a.pp_mem_gb)
    if "wrong-zi" in secs:
        print("\n## a wrong zero injection"); wrong_zero_injection(a.trials)
    if "scale" in secs:
        print("\n## scale"); scale(a.repeat)
    if "series" in secs:
        print("\n## identify_bad_data_series on clean snapshots"); series_clean(a.series)
    if "series-scale" in secs:
        print("\n## identify_bad_data_series at scale"); series_scale(a.series_scale, a.repeat)


if __name__ == "__main__":
    main()
