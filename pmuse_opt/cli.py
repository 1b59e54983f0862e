"""The ``pmuse`` command line: ``estimate``, ``crosscheck``, ``reproduce``.

Every command has ``--help``.  The commands only parse arguments and print; the work
is done by the library functions they name.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

import formulations
import pmuse_opt as po

from .baddata import chi_square_test
from .errors import MeasurementError, NotObservableError, PmuseError
from .residuals import fit_statistic
from .measurement_files import _read, time_text
from .scenarios.reproduce import reproduce
from .solvers import CRITERIA, METHODS
from .sweeps.cli import add_commands as add_sweep_commands

#: ``pmuse crosscheck``'s default PMU buses: the paper's IEEE 30 placement
PAPER_PMU = (1, 10, 12, 27)

__all__ = ["main"]


def _bus_list(text: str) -> list[int]:
    try:
        return [int(b) for b in text.split(",") if b.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated bus ids such as "
                                         f"'1,10,12,27'; got {text!r}") from None


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0; got {v}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0; got {text!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0; got {text!r}")
    return v


def _injection(text: str) -> tuple[int, float]:
    try:
        row, k = text.split(":")
        row, k = int(row), float(k)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROW:K (add K sigma to measurement ROW), "
                                         f"e.g. 12:20; got {text!r}") from None
    if not np.isfinite(k):
        raise argparse.ArgumentTypeError(f"expected ROW:K with a finite K; got {text!r}")
    return row, k


def _check_outputs(args) -> None:
    """--out and --plot can be written, --bad-data goes with WLS (checked before any work)."""
    if getattr(args, "bad_data", False) and args.criterion != "wls":
        raise po.PmuseError(f"--bad-data identifies gross errors of the WLS fit; it does not "
                            f"go with --criterion {args.criterion} (whose robust fit reports "
                            f"the meters it rejects: leave out --bad-data)")
    if args.out is not None:
        out = args.out
        if not out.strip():
            raise po.PmuseError("--out must name a directory; got ''")
        if os.path.exists(out) and not os.path.isdir(out):
            raise po.PmuseError(f"--out {out!r} is a file, not a directory")
        parent = out
        while parent and not os.path.exists(parent):  # the part that exists
            parent = os.path.dirname(parent.rstrip(os.sep))
        parent = parent or "."
        if not os.path.isdir(parent):
            raise po.PmuseError(f"--out {out!r} cannot be created: {parent!r} is a file")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise po.PmuseError(f"--out {out!r}: {parent!r} is not writable")
    if args.plot is not None:
        if not str(args.plot).lower().endswith(".png"):
            raise po.PmuseError(f"--plot must name a .png file; got {args.plot!r}")
        if os.path.isdir(args.plot):
            raise po.PmuseError(f"--plot {args.plot!r} is a directory")
        parent = os.path.dirname(args.plot) or "."
        # the --out directory is created (and checked above) before the picture is written
        into_out = args.out is not None and os.path.abspath(parent) == os.path.abspath(args.out)
        if not into_out and not os.path.isdir(parent):
            raise po.PmuseError(f"--plot {args.plot!r}: the directory {parent!r} does not "
                                f"exist")
        if os.path.isdir(parent) and not os.access(parent, os.W_OK | os.X_OK):
            raise po.PmuseError(f"--plot {args.plot!r}: the directory {parent!r} is not "
                                f"writable")
        if args.quantity == "residual" and args.criterion != "wls":
            raise po.PmuseError(f"--quantity residual needs --criterion wls: normalised "
                                f"residuals are not defined for {args.criterion}")
    elif args.quantity is not None:
        raise po.PmuseError("--quantity colours the --plot; give --plot FILE.png too")


def _meter_file(args, net, synthetic_flags):
    """The meters of ``--measurements`` (None without it); the flags of synthesised
    meters are refused with it, ``--keep-repeated`` without it."""
    if args.measurements is None:
        if args.keep_repeated:
            raise po.PmuseError("--keep-repeated goes with --measurements only")
        return None
    for flag in synthetic_flags:
        if getattr(args, flag) not in (None, [], False):
            raise po.PmuseError(f"--{flag.replace('_', '-')} is for synthesised meters; "
                                f"it does not go with --measurements")
    # read_measurements, and whether the file's time stamps are date-times
    ms, dated = _read(args.measurements, net, "pu", "deg", True,
                      "keep" if args.keep_repeated else "refuse")
    print(f"read {len(ms)} measurements from {args.measurements}")
    stamps = np.unique(ms.t[np.isfinite(ms.t)])
    if stamps.size > 1:
        from datetime import datetime, timezone

        span = (" .. ".join(datetime.fromtimestamp(float(t), tz=timezone.utc).isoformat()
                            for t in stamps[[0, -1]]) if dated else
                f"{time_text(stamps[0])} .. {time_text(stamps[-1])} s")
        print(f"note: {args.measurements} has {stamps.size} time stamps ({span}), read as "
              f"one snapshot (every row a reading); `pmuse series` estimates one snapshot per "
              f"time stamp", file=sys.stderr)
    return ms


def _series_out(out, flag: str = "--out"):
    """--out (or ``flag``) of ``pmuse series`` as a file path that can be written (``~``
    expanded, as pandas expands it), checked before any work; else PmuseError naming it."""
    path = os.path.expanduser(out)
    if not path.strip() or os.path.isdir(path) or path.endswith(("/", os.sep)):
        raise po.PmuseError(f"{flag} {out!r} must name a file (FILE.parquet)")
    parent = os.path.dirname(os.path.abspath(path))
    while parent and not os.path.exists(parent):  # the part that exists
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        raise po.PmuseError(f"{flag} {out!r} cannot be created: {parent!r} is a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise po.PmuseError(f"{flag} {out!r}: {parent!r} is not writable")
    return path


def _cmd_series(args) -> int:
    path = None if args.out is None else _series_out(args.out)
    branches = None if args.branches is None else _series_out(args.branches, "--branches")
    if args.deviation and args.plot is None:
        raise po.PmuseError("--deviation draws the --plot: give --plot FILE.png too")
    if args.plot is not None and not os.path.isdir(os.path.dirname(os.path.abspath(args.plot))):
        raise po.PmuseError(f"--plot {args.plot!r}: its directory does not exist")
    net = po.load_case(args.case)
    if args.std and args.out is None:
        from .plotting import SERIES_LINES_MAX

        if args.plot is None or net.n_bus > SERIES_LINES_MAX:   # computed, shown nowhere
            raise po.PmuseError(
                "--std writes the standard deviations to --out (and bands in a --plot of up "
                f"to {SERIES_LINES_MAX} buses; {net.name} has {net.n_bus}): give --out "
                "FILE.parquet too")
    period = args.period
    try:
        period = None if period is None else float(period)   # seconds
    except ValueError:
        pass   # a duration text ("2s"), read_series parses it or names it
    if args.readings is not None:   # a historian's export: meters, then their readings
        if period is not None or args.align != "round" or args.keep_repeated:
            raise po.PmuseError("--period, --align and --keep-repeated read a file of a row "
                                "per reading; with --readings each row is one time stamp")
        s = po.read_wide(args.measurements, args.readings, net)
    else:
        s = po.read_series(args.measurements, net,
                           repeated="keep" if args.keep_repeated else "refuse",
                           period=period,
                           **({} if args.align == "round" else {"align": args.align}))
    gaps = int(np.count_nonzero(np.isnan(s.values)))
    print(f"read {len(s)} time stamps x {len(s.layout)} meters from {args.measurements}"
          f"{'' if args.readings is None else ' and ' + args.readings} "
          f"({gaps} readings missing)")
    est = po.Estimator(net, s.layout, method=args.method, max_iter=args.max_iter)
    kw = dict(x0="flat" if args.flat else "warm", progress=args.progress,
              partial=args.partial, std=args.std)
    out = (po.identify_bad_data_series(est, s.values, s.sigma, **kw) if args.bad_data
           else est.series(s.values, s.sigma, **kw))
    n = len(out) if args.rows <= 0 else min(len(out), args.rows)
    stamps = ([t.isoformat() for t in s.timestamps[:n]] if s.dated
              else [time_text(t) for t in s.times[:n]])
    wide = max([10] + [len(t) for t in stamps])
    print(f"{'time' if s.dated else 'time (s)':>{wide}} {'success':>7} {'status':>6} "
          f"{'nit':>4} {'missing':>7} {'||eps||':>11} {'fit p':>8} {'min |V|':>8} "
          f"{'max |V|':>8}" + (f" {'removed':>7}" if args.bad_data else ""))
    pv = out.p_value
    for k in range(n):
        vm = np.abs(out.V[k])   # NaN at the buses --partial leaves without an estimate
        lo, hi = (f"{np.nanmin(vm):8.4f}", f"{np.nanmax(vm):8.4f}") if out.success[k] else \
            ("-", "-")
        print(f"{stamps[k]:>{wide}} {str(bool(out.success[k])):>7} {int(out.status[k]):>6} "
              f"{int(out.nit[k]):>4} {int(out.missing[k]):>7} {out.cost[k]:>11.4e} "
              f"{'-' if np.isnan(pv[k]) else f'{pv[k]:.2g}':>8} {lo:>8} {hi:>8}"
              + (f" {len(out.removed[k]):>7}" if args.bad_data else ""))
    if n < len(out):
        print(f"... {len(out) - n} more time stamps (use --rows 0 for all)")
    ok = int(np.count_nonzero(out.success))
    part = out.success & (out.unobserved > 0)
    print(f"\n{ok} of {len(out)} snapshots estimated ({int(np.sum(out.status == -5))} not "
          f"observable without their missing readings), {float(np.sum(out.seconds)):.3g} s")
    if part.any():
        print(f"{int(part.sum())} of them partly: {int(out.unobserved[part].sum())} bus "
              f"estimates left out where the readings do not determine them (NaN in --out)")
    if args.bad_data:
        hit = [k for k in range(len(out)) if len(out.removed[k])]
        print(f"gross errors removed in {len(hit)} snapshots (identify_bad_data_series)")
        for k in hit[:10]:
            print(f"  {time_text(s.times[k]) if not s.dated else s.timestamps[k].isoformat()}: "
                  + ", ".join(s.layout.describe(int(i), net) for i in out.removed[k]))
        if len(hit) > 10:
            print(f"  ... {len(hit) - 10} more snapshots (see the `removed` column of --out)")
    times = s.timestamps if s.dated else s.times
    if path is not None:   # checked before any work (_series_out); a write error is named
        print(f"wrote {out.to_parquet(path, times=times)}")
    if branches is not None:
        table = out.branch_frame(net, times=times)
        os.makedirs(os.path.dirname(os.path.abspath(branches)), exist_ok=True)
        try:
            table.to_parquet(branches, index=False)
        except OSError as exc:
            raise po.PmuseError(f"--branches {args.branches!r} cannot be written: "
                                f"{exc.strerror or exc}") from None
        print(f"wrote {branches} (branch flows per snapshot)")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        fig = po.plot_series(out, times=times, deviation=args.deviation)
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    return 0 if ok == len(out) else 1


def _cmd_estimate(args) -> int:
    if args.bad_data and args.partial:   # before the case and the meters are read
        raise po.PmuseError("--partial and --bad-data: identify the gross errors of the "
                            "observable part with `pmuse series --partial --bad-data`")
    _check_outputs(args)
    net = po.load_case(args.case)
    ms = _meter_file(args, net, ("pmu", "inject", "sigma", "seed", "zero_injection"))
    pf = None
    if ms is None:
        pf = po.solve_power_flow(net)
        ms = po.synthesize(net, pf.V, "scada", pmu=args.pmu,
                           sigma=0.01 if args.sigma is None else args.sigma,
                           rng=0 if args.seed is None else args.seed,
                           zero_injection=args.zero_injection)
    if args.inject:
        value = ms.value.copy()
        for row, k in args.inject:
            if not 0 <= row < len(ms):
                raise po.MeasurementError(f"--inject row {row} is not a measurement "
                                          f"(0..{len(ms) - 1})")
            if ms.source[row] == "pseudo":   # K x sigma 1e-10: no gross error at all
                raise po.MeasurementError(f"--inject row {row} is a zero-injection "
                                          f"pseudo-measurement ({ms.describe(row, net)}); "
                                          f"a gross error goes on a metered row")
            value[row] += k * ms.sigma[row]
            print(f"injected {k:+g} sigma into measurement {row} ({ms.describe(row, net)})")
        ms = ms.replace(value=value)
    if args.bad_data:
        report = po.identify_bad_data(net, ms, method=args.method or "curvilinear",
                                      max_iter=args.max_iter)
        res = report.estimate
        removed = report.describe(ms, net)
        print(f"bad data: {len(removed)} measurement(s) removed")
        for line in removed:
            print(f"  removed {line}")
        print(f"last round: {report.message}")
    else:
        res = po.estimate(net, ms, method=args.method, criterion=args.criterion,
                          max_iter=args.max_iter, partial=args.partial)
        if res.info.get("unobserved") is not None:
            lost = res.info["unobserved"]
            print(f"partial: {lost.size} bus(es) the meters do not determine, left without an "
                  f"estimate: {', '.join(map(str, lost[:20]))}"
                  + (" ..." if lost.size > 20 else ""))
    if pf is not None:
        print(format_estimate(net, pf.V, res, max_rows=args.rows))
    else:
        print(format_bus_table(res, max_rows=args.rows))
    if args.out is not None:
        paths = res.to_parquet(args.out) + res.to_csv(args.out)
        print(f"wrote {', '.join(os.path.basename(p) for p in paths)} to {args.out}")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        fig = po.plot_network(net, res, quantity=args.quantity or "vm")
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    if res.info.get("rejected") is not None and len(res.info["rejected"]):
        print("rejected by the robust fit: "
              + "; ".join(ms.describe(int(i), net) for i in res.info["rejected"][:20]))
    return 0 if res.success else 1


def format_bus_table(res, max_rows: int = 40) -> str:
    """The estimate's bus table (with standard deviations) and a result summary."""
    table = res.buses
    n = len(table) if max_rows <= 0 else min(len(table), max_rows)
    text = table.head(n).to_string(index=False, float_format=lambda v: f"{v:.5g}")
    if n < len(table):
        text += f"\n... {len(table) - n} more buses (use --rows 0 for all)"
    return "\n".join([text, "",
                      f"method      {res.info.get('method')}",
                      f"success     {res.success} (status {res.status}: {res.message})",
                      f"iterations  {res.nit}",
                      f"||eps||     {res.cost:.6e}",
                      f"reference   {res.info.get('reference')}"] + _fit_line(res))


def _fit_line(res) -> list[str]:
    """The chi-square test of the WLS fit (``||eps||^2`` without the precise rows, which are
    constraints, on ``m - n`` degrees of freedom less the dependent precise rows, as
    :func:`pmuse_opt.identify_bad_data` counts them: :func:`pmuse_opt.residuals.fit_statistic`):
    a file in the wrong units or sign convention fits far worse than its sigmas say."""
    ms = res.measurement_set
    if res.info.get("criterion", "wls") != "wls" or ms is None or not res.success:
        return []
    n = res.info.get("n_free")
    if n is None:
        return []
    model = po.build_model(res.net, ms)
    J, dof, exact, _ = fit_statistic(model, 1.0 / ms.sigma, res.x,
                                     res.info.get("precise", ()), int(n))
    if dof <= 0:
        return []
    bound = "" if exact else "at most "   # the rank of many precise rows is not computed
    p, alarm = chi_square_test(J, dof, 0.01)
    verdict = ("a gross error, or meters in other units or sign conventions than "
               "docs/measurements.md says (identify with --bad-data)" if alarm
               else "consistent with the sigmas")
    return [f"fit         ||eps||^2 = {J:.4g} on {bound}{dof} degrees of freedom, chi-square p = "
            f"{p:.2g}: {verdict}"]


def format_estimate(net, V_true, res, max_rows: int = 40) -> str:
    """Per-bus table (estimate, truth, error) and a result summary."""
    lines = [f"{'bus':>6} {'|V| est':>9} {'angle est':>10} {'|V| true':>9} "
             f"{'angle true':>10} {'|dV|':>9}"]
    ang = lambda v: np.degrees(np.angle(v))  # noqa: E731
    err = np.abs(res.V - V_true)
    n = net.n_bus if max_rows <= 0 else min(net.n_bus, max_rows)
    for k in range(n):
        lines.append(f"{net.bus_ids[k]:>6} {abs(res.V[k]):>9.5f} {ang(res.V[k]):>10.4f} "
                     f"{abs(V_true[k]):>9.5f} {ang(V_true[k]):>10.4f} {err[k]:>9.2e}")
    if n < net.n_bus:
        lines.append(f"... {net.n_bus - n} more buses (use --rows 0 for all)")
    lines += ["",
              f"method      {res.info.get('method')}",
              f"success     {res.success} (status {res.status}: {res.message})",
              f"iterations  {res.nit}",
              f"||eps||     {res.cost:.6e}",
              f"max |dV|    {err.max():.3e} p.u. against the power-flow truth",
              f"order/rate  {res.info.get('order', float('nan')):.2f} / "
              f"{res.info.get('rate', float('nan')):.3g} (measured on the tail)",
              f"reference   {res.info.get('reference')}",
              f"time        {res.history.seconds.sum():.3f} s"]
    return "\n".join(lines)


def _cmd_observability(args) -> int:
    net = po.load_case(args.case)
    ms = _meter_file(args, net, ("pmu", "zero_injection"))
    if ms is None:
        pf = po.solve_power_flow(net)
        ms = po.synthesize(net, pf.V, "scada", pmu=args.pmu,
                           zero_injection=args.zero_injection)
    if args.drop:
        ms = ms.drop_buses(net, args.drop)
        print(f"dropped the measurements at bus(es) {', '.join(map(str, args.drop))}: "
              f"{len(ms)} left")
    report = po.check_observability(net, ms)
    print(report.render(max_items=args.rows))
    if args.restore and not report.observable:
        restored = po.restore_observability(net, ms)
        print()
        print(restored.render())
    return 0 if report.observable else 1


def _cmd_place_pmus(args) -> int:
    net = po.load_case(args.case)
    zi = {"yes": True, "no": False, "no-shunt": "no-shunt"}[args.zero_injection]
    placement = po.place_pmus(net, zero_injection=zi, existing=args.existing or None,
                              budget=args.budget)
    print(placement.render())
    return 0


def _cmd_crosscheck(args) -> int:
    solvers = None if args.solvers is None else tuple(args.solvers.split(","))
    time_limit = None if args.time_limit == 0 else args.time_limit
    pmu = PAPER_PMU if args.pmu is None else args.pmu
    try:
        report = formulations.crosscheck_case(args.case, pmu, args.iterations, solvers,
                                              args.sigma, time_limit=time_limit)
    except MeasurementError as exc:
        if args.pmu is None and "PMU bus" in str(exc):
            raise MeasurementError(f"{exc}; --pmu was not given, and its default is the "
                                   f"paper's IEEE 30 set {','.join(map(str, PAPER_PMU))}: "
                                   "give your case's PMU buses with --pmu") from None
        raise
    print(report.render())
    return 0


def _cmd_reproduce(args) -> int:
    summary = reproduce(args.out, quick=args.quick, progress=not args.no_progress)
    print(f"wrote {', '.join(summary['files'])} to {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:

    p = argparse.ArgumentParser(prog="pmuse", description="SCADA + PMU state estimation "
                                "as one sparse quadratic least-squares problem.")
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("estimate", help="estimate the state of a MATPOWER case from "
                       "synthetic SCADA (+ PMU) measurements",
                       description="Solve the power flow of CASE for the truth, synthesise "
                       "the full SCADA plan (+ PMUs), estimate, and print a per-bus table; "
                       "or, with --measurements FILE, estimate from the meters in the file.")
    e.add_argument("case", help="a MATPOWER case name (case30, case2869pegase, ...) or .m path")
    e.add_argument("--pmu", type=_bus_list, default=None, help="PMU buses, e.g. 1,10,12,27")
    e.add_argument("--method", default=None, choices=sorted(METHODS),
                   help="solver (default: curvilinear for WLS, the criterion's own otherwise)")
    e.add_argument("--criterion", default="wls", choices=sorted(CRITERIA),
                   help="wls (default), lav (least absolute value) or huber")
    e.add_argument("--bad-data", action="store_true",
                   help="identify gross errors (chi-square test, largest normalised residual) "
                   "and print the removed measurements")
    e.add_argument("--partial", action="store_true",
                   help="where the meters leave buses undetermined, estimate the others "
                   "(those buses NaN) instead of refusing")
    e.add_argument("--inject", type=_injection, action="append", default=[],
                   metavar="ROW:K", help="add K sigma to measurement ROW (repeatable)")
    e.add_argument("--zero-injection", action="store_true",
                   help="add exact zero-injection pseudo-measurements")
    e.add_argument("--sigma", type=_nonneg_float, default=None,
                   help="noise sigma in p.u. of the synthesised meters (0 = exact; "
                   "default 0.01)")
    e.add_argument("--seed", type=_nonneg_int, default=None,
                   help="noise seed of the synthesised meters (integer >= 0; default 0)")
    e.add_argument("--max-iter", type=_nonneg_int, default=None)
    e.add_argument("--rows", type=_nonneg_int, default=40, help="buses to print (0 = all)")
    e.add_argument("--measurements", default=None, metavar="FILE",
                   help="read the meters from a CSV or Parquet file in physical units "
                   "(pmuse_opt.read_measurements) instead of synthesising them")
    e.add_argument("--keep-repeated", action="store_true",
                   help="with --measurements: take two rows equal in every column as two "
                   "meters (refused by default: a meter listed twice would count twice)")
    e.add_argument("--out", default=None, metavar="DIR",
                   help="write buses, branches and measurements tables (.parquet and .csv)")
    e.add_argument("--plot", default=None, metavar="FILE.png",
                   help="draw the network coloured by --quantity (pmuse_opt.plot_network)")
    e.add_argument("--quantity", default=None, choices=("vm", "va", "residual",
                                                         "observability"),
                   help="what --plot colours the buses by (default vm; residual needs "
                   "--criterion wls)")
    e.set_defaults(func=_cmd_estimate)

    t = sub.add_parser("series", help="estimate every time stamp of a meter file "
                       "(pmuse_opt.read_series, Estimator.series)",
                       description="Read a meter file with a `time` on every row (one "
                       "snapshot per time stamp; a meter without a row at a time stamp is a "
                       "missing reading), estimate each snapshot, print a line per time "
                       "stamp (exit code 1 if one did not succeed).")
    t.add_argument("case", help="a MATPOWER case name or .m path")
    t.add_argument("--measurements", required=True, metavar="FILE",
                   help="CSV or Parquet file in physical units with a `time` column")
    t.add_argument("--keep-repeated", action="store_true",
                   help="take two rows equal in every column as two meters")
    t.add_argument("--readings", default=None, metavar="FILE",
                   help="a historian's export: --measurements is then the meter table "
                   "(with a `name` per meter) and FILE a row per time stamp, a column per "
                   "meter (pmuse_opt.read_wide)")
    t.add_argument("--period", default=None, metavar="SECONDS",
                   help="align every reading to a grid of this spacing first (seconds, or "
                   "a duration such as 2s or 100ms): readings of one scan that arrive a few "
                   "milliseconds apart are one snapshot")
    t.add_argument("--align", default="round", choices=("round", "ceil", "floor"),
                   help="with --period: to the nearest instant (default), the next or the "
                   "previous one")
    t.add_argument("--method", default=None, choices=sorted(CRITERIA["wls"]),
                   help="WLS solver (default curvilinear)")
    t.add_argument("--max-iter", type=_nonneg_int, default=None)
    t.add_argument("--flat", action="store_true",
                   help="start every snapshot from flat (default: from the last estimate)")
    t.add_argument("--bad-data", action="store_true",
                   help="identify and remove gross errors in every snapshot "
                   "(pmuse_opt.identify_bad_data_series, alpha 0.01)")
    t.add_argument("--branches", default=None, metavar="FILE.parquet",
                   help="write the branch flows of every snapshot (MW, MVAr, kA; "
                   "SeriesResult.branch_frame)")
    t.add_argument("--std", action="store_true",
                   help="per-bus standard deviations of every snapshot (in --out; bands in "
                   "--plot of up to 12 buses; refused where neither shows them)")
    t.add_argument("--deviation", action="store_true",
                   help="with --plot: each bus about its own median over the series")
    t.add_argument("--partial", action="store_true",
                   help="estimate a snapshot whose missing readings leave some buses "
                   "undetermined at the others (those buses NaN), not status -5 for all")
    t.add_argument("--rows", type=_nonneg_int, default=40,
                   help="time stamps to print (0 = all)")
    t.add_argument("--progress", action="store_true", help="a progress bar")
    t.add_argument("--out", default=None, metavar="FILE.parquet",
                   help="write the long table: snapshot, time, bus, vm, va_deg, success, "
                   "cost, status, missing, p_value")
    t.add_argument("--plot", default=None, metavar="FILE.png",
                   help="draw |V| over time (pmuse_opt.plot_series)")
    t.set_defaults(func=_cmd_series)

    o = sub.add_parser("observability", help="which buses the measurements determine: "
                       "unobservable and weak buses, islands, critical measurements",
                       description="Synthesise the full SCADA plan (+ PMUs) of CASE, or read "
                       "a meter file (--measurements), optionally drop the measurements at "
                       "some buses, and print the observability report (exit code 1 if "
                       "unobservable).")
    o.add_argument("case")
    o.add_argument("--measurements", default=None, metavar="FILE",
                   help="meters from a CSV or Parquet file (docs/measurements.md) instead "
                   "of the synthesised plan")
    o.add_argument("--keep-repeated", action="store_true",
                   help="with --measurements: keep rows equal in every column")
    o.add_argument("--pmu", type=_bus_list, default=None, help="PMU buses, e.g. 1,10,12,27")
    o.add_argument("--drop", type=_bus_list, default=None,
                   help="remove every measurement at these buses, e.g. 5,6,7")
    o.add_argument("--zero-injection", action="store_true",
                   help="add exact zero-injection pseudo-measurements")
    o.add_argument("--restore", action="store_true",
                   help="if unobservable, add a minimal set of pseudo-measurements")
    o.add_argument("--rows", type=_nonneg_int, default=20,
                   help="items listed per field (0 = all)")
    o.set_defaults(func=_cmd_observability)

    pp = sub.add_parser("place-pmus", help="the minimum number of PMUs that make every bus "
                        "observable (Xu-Abur integer programme, HiGHS)",
                        description="Optimal PMU placement of CASE; zero-injection buses by "
                        "the exact rank rule (contains Baldwin's rules).")
    pp.add_argument("case")
    pp.add_argument("--zero-injection", choices=("yes", "no", "no-shunt"), default="yes",
                    help="use zero-injection buses (no-shunt: buses with a shunt do not count)")
    pp.add_argument("--existing", type=_bus_list, default=None, help="buses that have a PMU")
    pp.add_argument("--budget", type=_nonneg_int, default=None,
                    help="at most this many new PMUs (maximise the observed buses)")
    pp.set_defaults(func=_cmd_place_pmus)

    c = sub.add_parser("crosscheck", help="cross-validate the cvxpy step formulations "
                       "against their closed forms along Algorithm I",
                       description="Run Algorithm I on CASE and, at every iteration, solve "
                       "each step formulation with each solver; print deviations and times.")
    c.add_argument("case")
    c.add_argument("--pmu", type=_bus_list, default=None,
                   help="PMU buses, e.g. 1,10,12,27 (default: %s, the paper's IEEE 30 set)"
                   % ",".join(map(str, PAPER_PMU)))
    c.add_argument("--iterations", type=int, default=10)
    c.add_argument("--solvers", default=None,
                   help="comma-separated solvers, each used on every formulation it accepts "
                   "(default: each formulation's own set, the solvers that serve it; OSQP "
                   "and SCS are left out of the LP lav-step)")
    c.add_argument("--time-limit", type=float, default=formulations.DEFAULT_TIME_LIMIT,
                   help="cap in seconds on each solve; a capped solve is reported with status "
                   "user_limit and its time (0: no cap; default %(default)s)")
    c.add_argument("--sigma", type=float, default=0.0)
    c.set_defaults(func=_cmd_crosscheck)

    r = sub.add_parser("reproduce", help="reproduce the paper's Figs. 6-9 and a summary",
                       description="Write fig6.png ... fig9.png, summary.json and summary.md "
                       "to OUT (created if needed; checked for writing before any work).")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quick", action="store_true",
                   help="coarser Fig. 7 sweep of y0, and Fig. 9's hybrid and proposed "
                   "estimators solved by the curvilinear method only, not also by Algorithm "
                   "I (Figs. 6 and 8 and the scenario are unchanged)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_reproduce)

    add_sweep_commands(sub)   # `sweep SPEC --out DIR` and `sweep-report DIR`
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except PmuseError as exc:
        print(f"pmuse {args.command}: error: {exc}", file=sys.stderr)
        report = getattr(exc, "report", None)
        if isinstance(exc, NotObservableError) and report is not None:
            where = getattr(args, "measurements", None) or "FILE"
            print(f"\nthe exception's report:\n{report.render(max_items=20)}\n\n(`pmuse "
                  f"observability {getattr(args, 'case', 'CASE')} --measurements {where} "
                  f"--restore` proposes pseudo-measurements)", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
