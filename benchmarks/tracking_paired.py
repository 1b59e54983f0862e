"""Two tracker variants on the same seeds of the paper's scenario: the share of frames whose
NEES lies in its 95 % chi-square band, per seed and paired (issue 25).

The streams, alarms and NEES are those of ``benchmarks/tracking_consistency.py`` (case30,
PMUs 1, 10, 12, 27, SCADA every 2 s, wind from 2 s to 14 s, 16 s).  Variant A is
``--options-a`` (default: the scenario's default, ``CONSISTENCY_OPTIONS``), variant B is A
updated with ``--options-b`` (default ``{"held_ratio": 1e-300}``: the held rows at
``max(q_min, 1e-300 max(d)) = q_min``, their process noise before 341ea65).  Printed: each
variant's mean share, the per-seed standard deviation of A's shares, the paired difference
A - B with a bootstrap 95 % interval over the seeds (and on how many seeds A is better /
worse / equal), and for each variant the share of bootstrap draws of ``--draw`` seeds whose
mean reaches 0.9 (how often a benchmark on that many fresh seeds would pass the goal).

Run: ``python benchmarks/tracking_paired.py [--seeds 20] [--first-seed 0]
[--options-a JSON] [--options-b JSON] [--draw 20]``; several ``--first-seed`` values are
pooled with ``--first-seed 0 100``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from scipy import stats  # noqa: E402

from pmuse_opt.tracking import CONSISTENCY_OPTIONS  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tracking_consistency import run  # noqa: E402  (the same streams, alarms and NEES)

BOOTSTRAP = 20000


def _options(text, name, ap):
    try:
        options = json.loads(text)
    except json.JSONDecodeError as e:
        ap.error(f"{name} must be JSON ({e}); got {text!r}")
    if not isinstance(options, dict):
        ap.error(f"{name} must be a JSON object of Tracker keyword arguments; got {text!r}")
    return options


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, nargs="+", default=[0])
    ap.add_argument("--options-a", default=json.dumps(dict(CONSISTENCY_OPTIONS)))
    ap.add_argument("--options-b", default='{"held_ratio": 1e-300}')
    ap.add_argument("--draw", type=int, default=20)
    a = ap.parse_args()
    if a.seeds < 1 or a.draw < 1:
        ap.error(f"--seeds and --draw must be at least 1; got {a.seeds} and {a.draw}")
    opt_a = _options(a.options_a, "--options-a", ap)
    opt_b = {**opt_a, **_options(a.options_b, "--options-b", ap)}
    lo, hi = stats.chi2.ppf([0.025, 0.975], 60)
    seeds = [s for f in a.first_seed for s in range(f, f + a.seeds)]
    share = np.empty((len(seeds), 2))
    for i, seed in enumerate(seeds):
        for j, opts in enumerate((opt_a, opt_b)):
            nees = run(seed, opts)[1]
            share[i, j] = np.mean((nees > lo) & (nees < hi))
        print(f"seed {seed}: A {share[i, 0]:.3f}, B {share[i, 1]:.3f}", flush=True)
    d = share[:, 0] - share[:, 1]
    rng = np.random.default_rng(0)
    boot = rng.integers(0, len(seeds), size=(BOOTSTRAP, len(seeds)))
    ci = np.percentile(d[boot].mean(axis=1), [2.5, 97.5])
    draws = rng.integers(0, len(seeds), size=(BOOTSTRAP, a.draw))
    reach = [np.mean(share[draws, j].mean(axis=1) >= 0.9) for j in (0, 1)]
    print(f"\n{len(seeds)} seeds; A {opt_a}; B = A with {_options(a.options_b, '', ap)}")
    print(f"in band: A {share[:, 0].mean():.4f}, B {share[:, 1].mean():.4f}; per-seed sd of "
          f"A {share[:, 0].std(ddof=1):.3f} (range {share[:, 0].min():.3f}-"
          f"{share[:, 0].max():.3f})")
    print(f"A - B per seed: mean {d.mean():+.4f}, bootstrap 95 % [{ci[0]:+.4f}, {ci[1]:+.4f}]; "
          f"A better on {np.sum(d > 0)}, worse on {np.sum(d < 0)}, equal on {np.sum(d == 0)}")
    print(f"bootstrap means of {a.draw} seeds reaching 0.9: A {reach[0]:.2f}, B {reach[1]:.2f}")


if __name__ == "__main__":
    main()
