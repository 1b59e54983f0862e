"""The ``pmuse`` command line: ``estimate``, ``crosscheck``, ``reproduce``.

Every command has ``--help``.  The commands only parse arguments and print; the work
is done by the library functions they name.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

__all__ = ["main"]


def _bus_list(text: str) -> list[int]:
    try:
        return [int(b) for b in text.split(",") if b.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated bus ids such as "
                                         f"'1,10,12,27'; got {text!r}") from None


def _cmd_estimate(args) -> int:
    import pmuse_opt as po

    net = po.load_case(args.case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=args.pmu, sigma=args.sigma, rng=args.seed)
    res = po.estimate(net, ms, method=args.method, max_iter=args.max_iter)
    print(format_estimate(net, pf.V, res, max_rows=args.rows))
    return 0 if res.success else 1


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


def _cmd_crosscheck(args) -> int:
    import formulations

    print(formulations.crosscheck_cli(args.case, args.pmu, args.iterations,
                                      tuple(args.solvers.split(",")), args.sigma))
    return 0


def _cmd_reproduce(args) -> int:
    from .scenarios.reproduce import reproduce

    summary = reproduce(args.out, quick=args.quick, progress=not args.no_progress)
    print(f"wrote {', '.join(summary['files'])} to {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .solvers import METHODS

    p = argparse.ArgumentParser(prog="pmuse", description="SCADA + PMU state estimation "
                                "as one sparse quadratic least-squares problem.")
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("estimate", help="estimate the state of a MATPOWER case from "
                       "synthetic SCADA (+ PMU) measurements",
                       description="Solve the power flow of CASE for the truth, synthesise "
                       "the full SCADA plan (+ PMUs), estimate, and print a per-bus table.")
    e.add_argument("case", help="a MATPOWER case name (case30, case2869pegase, ...) or .m path")
    e.add_argument("--pmu", type=_bus_list, default=None, help="PMU buses, e.g. 1,10,12,27")
    e.add_argument("--method", default="curvilinear", choices=sorted(METHODS))
    e.add_argument("--sigma", type=float, default=0.01, help="noise sigma in p.u. (0 = exact)")
    e.add_argument("--seed", type=int, default=0, help="noise seed")
    e.add_argument("--max-iter", type=int, default=None)
    e.add_argument("--rows", type=int, default=40, help="buses to print (0 = all)")
    e.set_defaults(func=_cmd_estimate)

    c = sub.add_parser("crosscheck", help="cross-validate the cvxpy step formulations "
                       "against their closed forms along Algorithm I",
                       description="Run Algorithm I on CASE and, at every iteration, solve "
                       "each step formulation with each solver; print deviations and times.")
    c.add_argument("case")
    c.add_argument("--pmu", type=_bus_list, default=[1, 10, 12, 27])
    c.add_argument("--iterations", type=int, default=10)
    c.add_argument("--solvers", default="CLARABEL,OSQP,SCS")
    c.add_argument("--sigma", type=float, default=0.0)
    c.set_defaults(func=_cmd_crosscheck)

    r = sub.add_parser("reproduce", help="reproduce the paper's Figs. 6-9 and a summary",
                       description="Write fig6.png ... fig9.png, summary.json and summary.md.")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quick", action="store_true", help="shorter scenario (< 2 minutes)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_reproduce)
    return p


def main(argv=None) -> int:
    from .errors import PmuseError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except PmuseError as exc:
        print(f"pmuse {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
