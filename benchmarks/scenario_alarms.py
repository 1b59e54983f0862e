"""Robustness of the Fig. 8 alarms: the IEEE 30 wind scenario over several seeds.

For each seed (load noise, gusts, measurement noise) the monitor of ``pmuse reproduce``
(:func:`pmuse_opt.scenarios.reproduce.scenario_monitor`) runs on the measured Im V at bus
12; the table gives the alarm times, whether each wind event (2 s, 14 s) was alarmed within
4 s, the false alarms, and the first exponent after each alarm (the paper: 0.17 and 0.08).

Run: ``python benchmarks/scenario_alarms.py [--seeds 10]``
"""

from __future__ import annotations

import argparse
import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

from pmuse_opt.scenarios import make_scenario, make_streams  # noqa: E402
from pmuse_opt.scenarios.reproduce import scenario_monitor  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    args = ap.parse_args()
    print("| seed | alarms [s] | 2 s event | 14 s event | false alarms | first exponents [1/s] |")
    print("|---|---|---|---|---|---|")
    hits = np.zeros(2, dtype=int)
    false = 0
    for seed in range(args.seeds):
        sc = make_scenario("case30", t_start=-20.0, t_end=20.0, seed=seed)
        st = make_streams(sc, seed=seed + 1)
        col = int(np.flatnonzero((st.pmu.kind == "v_im") & (st.pmu.bus == 12))[0])
        mon = scenario_monitor(sc.rate)
        states = [mon.update(float(t), float(v), scada=(k in set(st.scada_frames.tolist())))
                  for k, (t, v) in enumerate(zip(sc.t, st.pmu_values[:, col]))]
        alarms = [s.t for s in states if s.alarm]
        got = [any(0 <= a - e <= 4.0 for a in alarms) for e in sc.events]
        fa = [a for a in alarms if not any(0 <= a - e <= 4.0 for e in sc.events)]
        hits += got
        false += len(fa)
        exps = []
        for a in alarms:
            after = [s.exponent for s in states if s.t > a and s.tau_init == a
                     and np.isfinite(s.exponent)]
            exps.append(f"{after[0]:.2f}" if after else "–")
        print(f"| {seed} | {', '.join(f'{a:.2f}' for a in alarms)} | {got[0]} | {got[1]} | "
              f"{len(fa)} | {', '.join(exps)} |")
    print(f"\ndetected: 2 s event {hits[0]}/{args.seeds}, 14 s event {hits[1]}/{args.seeds}; "
          f"false alarms {false} over {args.seeds} runs of 40 s")


if __name__ == "__main__":
    main()
