"""Benchmark: a real year on case_ACTIVSg2000 as one ``Estimator.series``, one core and Dask.

``examples/activsg2000_year.py`` builds the truth: the 8 784 hourly area loads of 2016
(MATPOWER's ``scenarios_ACTIVSg2000.m``) applied to case_ACTIVSg2000, generation scaled
with the system load, one pypower power flow per hour (cached on disk; its time is
reported apart, as computed, or as recorded in the cache).  The meters are full SCADA
(sigma 0.01 p.u.) plus PMUs at an optimal placement (512 buses; sigma 0.001 p.u.), new
noise every hour.  Then, on the same values:

* one core: ``Estimator(net, layout).series(values, x0="warm")`` in this process;
* Dask: the same call with ``scheduler=`` a ``distributed.LocalCluster(n_workers=2,
  threads_per_worker=1, processes=True)`` client, ``chunk`` hours per task (default 732:
  12 tasks of 30.5 days; each task builds its own Estimator and starts its first hour
  from flat).

Both are warmed up first (numba kernels loaded, the observability check run, the
workers started and their kernels loaded), outside the timings.  With ``--repeat R`` the
two alternate R times; medians are printed.  The table: hours, power-flow time, the
series' time on one core (per hour and total), on the cluster, their ratio, the error
statistics over the hours (hourly max and RMS over the buses of the ``|V|`` and angle
errors against the truth: median and max over the hours), whether every hour succeeded
on both, and the largest difference between the two runs' estimates (the chunks' first
hours start from flat: equal to the solver's tolerance).

Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_=65536`` in its workers
(``distributed.nanny.pre-spawn-environ``).  Setting it also switches off glibc's dynamic
mmap threshold, so every temporary array above 128 KiB is mapped and unmapped again: on
this case a worker then takes 2 700 page faults per snapshot (in-process: about 10) and
about 1.6 times the in-process time per snapshot.  The benchmark unsets it (the value
None, which distributed reads as "unset"); ``--keep-malloc-trim`` keeps dask's default.

BLAS threads are pinned to 1 (the workers inherit it).  The whole year needs about 5 GB
of memory (the values, 8 784 x 24 606, are 1.7 GB and ``series`` copies them).

Run:  .venv/bin/python benchmarks/activsg2000_year.py [--hours 8784] [--chunk 732]
      [--workers 2] [--repeat 1] [--cache DIR] [--seed 0] [--plot FIGURE.png]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pmuse_opt as po  # noqa: E402
from _util import format_table, machine_line  # noqa: E402
from examples import activsg2000_year as ay  # noqa: E402


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=int, default=ay.HOURS_2016,
                    help="the first N hours of 2016 (default all 8784)")
    ap.add_argument("--chunk", type=int, default=732, help="hours per Dask task")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--cache", default=None,
                    help=f"truth cache (default {ay.default_cache_dir()})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep-malloc-trim", action="store_true",
                    help="keep distributed's MALLOC_TRIM_THRESHOLD_=65536 in the workers")
    ap.add_argument("--plot", default=None,
                    help="also save the error-over-the-year figure of the one-core run")
    a = ap.parse_args(argv)
    if not 1 <= a.hours <= ay.HOURS_2016:
        ap.error(f"--hours must be in [1, {ay.HOURS_2016}]")
    import dask
    from distributed import Client, LocalCluster

    if not a.keep_malloc_trim:  # None unsets it (distributed.nanny._get_env_variables)
        dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None})
    trim = dask.config.get("distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_")

    load0 = os.getloadavg()
    print(machine_line() + f"; {a.hours} hours, {a.workers} Dask workers (processes, 1 thread "
          f"each, MALLOC_TRIM_THRESHOLD_ {'unset' if trim is None else trim}), chunk "
          f"{a.chunk}; load average {load0[0]:.1f}", flush=True)
    net = po.load_case(ay.CASE)
    loads, t_read = _timed(lambda: ay.read_area_loads(net=net))
    hours = np.arange(a.hours)
    truth, t_truth = _timed(lambda: ay.truths(net, loads, hours, cache_dir=a.cache,
                                              progress=True))
    ok = truth.converged
    skipped = hours[~ok]
    hrs, V_true = hours[ok], truth.V[ok]
    print(f"table read in {t_read:.2f} s; truths {t_truth:.1f} s ({truth.cache_hits} days "
          f"cached, {truth.computed_seconds:.1f} s of power flows now); power flows not "
          f"converged: {skipped.size} {skipped[:10].tolist()}", flush=True)
    pmus, t_place = _timed(lambda: ay.pmu_buses(net, cache_dir=a.cache))
    layout = po.synthesize(net, V_true[0], "scada", pmu=pmus, sigma=ay.SIGMA,
                           rng=ay._rng(a.seed, hrs[0]))

    def build_values():
        vals = np.empty((hrs.size, len(layout)))
        vals[0] = layout.value
        for k in range(1, hrs.size):
            vals[k] = ay.hour_values(net, layout, V_true[k], ay._rng(a.seed, hrs[k]))
        return vals

    values, t_values = _timed(build_values)
    est, t_build = _timed(lambda: po.Estimator(net, layout))
    _, t_warm1 = _timed(lambda: est.series(values[:2]))
    print(f"placement {t_place:.1f} s ({pmus.size} PMUs); {len(layout)} meters; values "
          f"{t_values:.1f} s ({values.nbytes / 2**30:.2f} GiB); Estimator {t_build:.2f} s; "
          f"warm-up (2 hours, observability check) {t_warm1:.2f} s", flush=True)

    with LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        _, t_warm2 = _timed(lambda: est.series(values[:2 * a.workers], scheduler=client,
                                               chunk=2))
        print(f"cluster warm-up ({2 * a.workers} hours in chunks of 2) {t_warm2:.2f} s",
              flush=True)
        one, dask = [], []
        for r in range(a.repeat):
            res1, dt = _timed(lambda: est.series(values, x0="warm"))
            one.append(dt)
            print(f"repeat {r + 1}: one core {dt:.1f} s", flush=True)
            resd, dt = _timed(lambda: est.series(values, x0="warm", scheduler=client,
                                                 chunk=a.chunk))
            dask.append(dt)
            print(f"repeat {r + 1}: Dask {a.workers} workers {dt:.1f} s", flush=True)
    t1, td = statistics.median(one), statistics.median(dask)
    T = hrs.size
    out = ay._result(hrs, skipped, loads, V_true, res1, pmus, len(layout), truth.seconds[ok],
                     truth.computed_seconds, t_build, t1)
    if a.plot:
        print("figure saved:", ay.plot_year(out, a.plot))
    gap = float(np.abs(resd.V - res1.V).max())
    pf_note = (f"{truth.seconds.sum():.0f} s ({1e3 * np.median(truth.seconds):.0f} ms/h; "
               + ("this run" if truth.cache_hits == 0 else "as recorded in the cache") + ")")
    header = ("quantity", "value")
    rows = [
        ["hours (estimated / skipped)", f"{T} / {skipped.size}"],
        ["meters (SCADA + PMU buses)", f"{len(layout)} ({pmus.size} PMUs)"],
        ["power flows (the truth)", pf_note],
        ["series, one core: total", f"{t1:.1f} s"],
        ["series, one core: per hour", f"{1e3 * t1 / T:.1f} ms (median of seconds "
                                       f"{1e3 * np.median(res1.seconds):.1f} ms)"],
        [f"series, Dask {a.workers} workers: total", f"{td:.1f} s"],
        [f"series, Dask {a.workers} workers: per hour",
         f"{1e3 * td / T:.1f} ms (worker median {1e3 * np.median(resd.seconds):.1f} ms)"],
        ["one core / Dask", f"{t1 / td:.2f}"],
        ["nit (median, max)", f"{np.median(res1.nit):.0f}, {res1.nit.max()}"],
        ["hourly max | |V| error | (median, max)",
         f"{np.median(out.vm_max):.2e}, {out.vm_max.max():.2e} p.u."],
        ["hourly RMS | |V| error | (median, max)",
         f"{np.median(out.vm_rms):.2e}, {out.vm_rms.max():.2e} p.u."],
        ["hourly max | angle error | (median, max)",
         f"{np.median(out.va_max_deg):.2e}, {out.va_max_deg.max():.2e} deg"],
        ["hourly RMS | angle error | (median, max)",
         f"{np.median(out.va_rms_deg):.2e}, {out.va_rms_deg.max():.2e} deg"],
        ["every hour succeeded (one core, Dask)",
         f"{bool(res1.success.all())}, {bool(resd.success.all())}"],
        ["max |V_dask - V_one core|", f"{gap:.1e}"],
    ]
    print()
    print(format_table(header, rows))
    load1 = os.getloadavg()
    print(f"\nmedians of {a.repeat} alternating repeat(s); load average at the end "
          f"{load1[0]:.1f}")
    return 0 if (res1.success.all() and resd.success.all() and skipped.size == 0) else 1


if __name__ == "__main__":
    sys.exit(main())
