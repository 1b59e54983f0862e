"""The commands ``pmuse sweep`` and ``pmuse sweep-report`` (registered by
:func:`add_commands` on the subparsers of ``pmuse``)."""

from __future__ import annotations

from .report import sweep_report
from .run import CONNECT_TIMEOUT, run_sweep

__all__ = ["add_commands"]


def _cmd_sweep(args) -> int:
    s = run_sweep(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
                  chunk_size=args.chunk_size, progress=not args.no_progress,
                  retry_errors=args.retry_errors, connect_timeout=args.connect_timeout)
    print(f"{s.total} runs: {s.skipped} already recorded, {s.ran} run on "
          f"{s.workers or 'no'} Dask worker(s) in {s.seconds:.1f} s, {s.errors} with an error; "
          f"{len(s.files)} Parquet chunk(s) written to {s.out}/runs")
    return 0


def _cmd_sweep_report(args) -> int:
    rep = sweep_report(args.out, plots=not args.no_plots)
    print(rep.markdown)
    print(f"\nwrote {', '.join(rep.files)}")
    return 0


def add_commands(subparsers) -> None:
    """Add ``sweep`` and ``sweep-report`` to the ``pmuse`` subparsers."""
    s = subparsers.add_parser(
        "sweep", help="run an experiment sweep (TOML spec) on Dask",
        description="Run every run of SPEC (cases x placements x sigmas x gross errors x seeds "
        "x methods x criteria x formulations) not yet recorded in OUT, on a "
        "dask.distributed LocalCluster "
        "sized to the machine or on an existing scheduler; rows go to OUT/runs/*.parquet. "
        "See docs/sweeps.md.")
    s.add_argument("spec", help="the TOML spec (examples/experiments/*.toml)")
    s.add_argument("--out", required=True, help="output directory (re-running resumes)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="LocalCluster worker processes (default: the number of CPUs; 0: run "
                   "in this process without Dask)")
    g.add_argument("--scheduler", default=None,
                   help="address of an existing Dask scheduler, e.g. tcp://SCHEDULER:8786")
    s.add_argument("--connect-timeout", type=float, default=CONNECT_TIMEOUT, metavar="S",
                   help="seconds to wait for --scheduler to answer before giving up "
                   f"(default {CONNECT_TIMEOUT:g})")
    s.add_argument("--chunk-size", type=int, default=500, help="rows per Parquet file")
    s.add_argument("--retry-errors", action="store_true",
                   help="also re-run the runs recorded with an error")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_sweep)

    r = subparsers.add_parser(
        "sweep-report", help="summary table and plots of a sweep",
        description="Print the summary table of the sweep in OUT and write OUT/report.md, "
        "OUT/error_vs_sigma.png and OUT/iterations_success.png.")
    r.add_argument("out", help="the --out directory of `pmuse sweep`")
    r.add_argument("--no-plots", action="store_true", help="only the table")
    r.set_defaults(func=_cmd_sweep_report)
