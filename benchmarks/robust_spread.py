"""Spread of the robust estimates against the reported (WLS) standard deviations.

``EstimationResult.buses``' ``vm_std`` / ``va_std_deg`` are the WLS bound at the estimate
(docs/measurements.md); with ``criterion="lav"`` or ``"huber"`` the estimator is another
one.  Monte Carlo on ``--case`` (default case14), SCADA (``--pmu``: and PMUs at those
buses), sigma 0.01, clean data, seeds 0 .. ``--seeds`` - 1: per criterion, the sample
standard deviation of ``|V|`` and of the angle (against the truth's) at each bus over the
seeds divided by the table's value of seed 0, median and range over the buses (the slack's
angle, fixed, left out).

    .venv/bin/python benchmarks/robust_spread.py [--case case14] [--pmu 1 6 9] [--seeds 400]
"""

from __future__ import annotations

import argparse
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

import pmuse_opt as po  # noqa: E402

CRITERIA = ("wls", "lav", "huber")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="case14")
    ap.add_argument("--pmu", type=int, nargs="*", default=[])
    ap.add_argument("--seeds", type=int, default=400)
    a = ap.parse_args()
    net = po.load_case(a.case)
    pf = po.solve_power_flow(net)
    vm = {c: [] for c in CRITERIA}
    va = {c: [] for c in CRITERIA}
    std = {}
    for seed in tqdm(range(a.seeds), desc="seeds"):
        ms = po.synthesize(net, pf.V, "scada", pmu=a.pmu or None, sigma=0.01, rng=seed)
        for c in CRITERIA:
            res = po.estimate(net, ms, criterion=c)
            if not res.success:
                raise SystemExit(f"seed {seed}, {c}: {res.message}")
            vm[c].append(np.abs(res.V))
            va[c].append(np.angle(res.V * np.conj(pf.V)))
            if seed == 0:
                std[c] = (res.buses["vm_std"].to_numpy(),
                          np.deg2rad(res.buses["va_std_deg"].to_numpy()))
    keep = std["wls"][1] > 0
    print(f"{a.case}, SCADA{' + PMUs at ' + str(a.pmu) if a.pmu else ''}, sigma 0.01, "
          f"{a.seeds} seeds: Monte Carlo spread / reported standard deviation, median over "
          f"the buses (range)\n")
    print("| criterion | \\|V\\| | angle |")
    print("|---|---|---|")
    for c in CRITERIA:
        r_vm = np.std(vm[c], axis=0, ddof=1) / std[c][0]
        r_va = (np.std(va[c], axis=0, ddof=1) / np.where(keep, std[c][1], 1.0))[keep]
        print(f"| {c} | {np.median(r_vm):.2f} ({r_vm.min():.2f}-{r_vm.max():.2f}) | "
              f"{np.median(r_va):.2f} ({r_va.min():.2f}-{r_va.max():.2f}) |")


if __name__ == "__main__":
    main()
