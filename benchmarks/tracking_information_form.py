"""Benchmark: are the information form's variances honest?  The Tracker as a linear Kalman
filter, both forms, against a Monte Carlo of its own model.

The voltage random walk (``space="voltage"``) with its true ``process_noise`` ``q`` on every
coordinate and PMU rows only (voltage and branch-current phasors at the buses of
``place_pmus``, sigma 0.002): every row is linear, so the dense form is the textbook Kalman
filter and its variances are exact.  The information form (``form="information"``, the
default beyond 100 buses) carries the prior as the maximum-determinant completion of the
predicted covariance on its chordal pattern.  Per seed the truth starts at the power-flow
state plus ``N(0, p0)`` and walks with ``N(0, q dt)`` per frame; after ``--steps`` frames the
sample mean of the squared error of each coordinate over the seeds is divided by the
variance the form reports (data-independent here: every row is linear).  A ratio of 1 is an
honest variance; above 1 the form is optimistic.

Run:  .venv/bin/python benchmarks/tracking_information_form.py [--cases case57 case118]
      [--seeds 100] [--steps 30]
"""

from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from _util import format_table, machine_line  # noqa: E402

import numpy as np  # noqa: E402

import pmuse_opt as po  # noqa: E402
from pmuse_opt.measurements import measurement_values  # noqa: E402

FORMS = ("dense", "information")


def run_case(case: str, seeds: int, steps: int, q: float = 1e-5, p0: float = 1e-3,
             dt: float = 1 / 30) -> dict:
    """``{form: ratios}``: per coordinate, the errors' mean square over the seeds after
    ``steps`` frames over the form's reported variance."""
    net = po.load_case(case)
    V = po.solve_power_flow(net).V
    pmus = tuple(po.place_pmus(net).buses)
    full = po.synthesize(net, V, po.Plan(pmu=pmus), sigma=0.002, rng=0)
    lay = full.subset(np.flatnonzero(np.asarray(full.source) == "pmu"))
    n, m, sig = 2 * net.n_bus, len(lay), np.asarray(lay.sigma)
    err = {f: [] for f in FORMS}
    var = {}
    for s in range(seeds):
        rng = np.random.default_rng(100 + s)
        xt = np.concatenate([V.real, V.imag])
        x0 = xt + np.sqrt(p0) * rng.standard_normal(n)
        trackers = {f: po.Tracker(net, lay, space="voltage", process_noise=q, x0=x0, p0=p0,
                                  form=f, threshold=1e6) for f in FORMS}
        for k in range(steps):
            if k:
                xt = xt + np.sqrt(q * dt) * rng.standard_normal(n)
            Vt = xt[:net.n_bus] + 1j * xt[net.n_bus:]
            z = measurement_values(net, Vt, lay.kind, lay.bus, lay.branch, lay.side) \
                + sig * rng.standard_normal(m)
            for f, tr in trackers.items():
                out = tr.step(k * dt, z)
                if k == steps - 1:
                    err[f].append(out.state - xt)
                    var[f] = out.covariance_diag
    return {f: np.mean(np.square(err[f]), axis=0) / var[f] for f in FORMS}, len(pmus)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["case57", "case118"])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--steps", type=int, default=30)
    a = ap.parse_args(argv)
    print(machine_line() + "\n")
    rows = []
    for case in a.cases:
        ratios, n_pmu = run_case(case, a.seeds, a.steps)
        for f in FORMS:
            r = ratios[f]
            rows.append([case, n_pmu, f, a.seeds, f"{np.median(r):.2f}",
                         f"{np.quantile(r, 0.9):.2f}", f"{r.max():.2f}", f"{r.mean():.2f}"])
        print(f"{case} done", file=sys.stderr, flush=True)
    print(format_table(["case", "PMUs", "form", "seeds", "median MSE / reported variance",
                        "90 % quantile", "max", "mean"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
