"""Fig. 6 of the paper: relative error against iteration for the solvers on IEEE 30.

The paper's error measure is ``||W (Atil (z (x) z) - b)||_2 / ||W b||_2``.  IEEE 30 with
exact SCADA measurements plus PMUs at buses 1, 10, 12 and 27 (sigma recorded 0.01),
from a seeded random start (v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)).  The paper shows
ALS, modified ALS and Algorithm I; Gauss–Newton and the curvilinear method are added.

Run ``python examples/fig6_convergence.py [out.png]``; :func:`run` returns the numbers.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

import pmuse_opt as po

METHODS = ("als", "modified-als", "paper", "gauss-newton", "curvilinear")
LABELS = {"als": "ALS", "modified-als": "modified ALS", "paper": "Algorithm I (8)",
          "gauss-newton": "Gauss–Newton", "curvilinear": "curvilinear"}


@dataclass(frozen=True)
class Fig6:
    relative_error: dict          # method -> array, entry k = after k iterations
    success: dict                 # method -> bool
    error_to_truth: dict          # method -> max |v - v_true| at the end
    seed: int


def run(case: str = "case30", pmu=(1, 10, 12, 27), seed: int = 0,
        max_iter: int = 400) -> Fig6:
    net = po.load_case(case)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada", pmu=pmu)
    model = po.build_model(net, ms)
    w = 1.0 / ms.sigma
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([rng.uniform(0.5, 1.5, net.n_bus), rng.uniform(-0.5, 0.5, net.n_bus)])
    scale = float(np.linalg.norm(w * ms.value))
    rel, ok, err = {}, {}, {}
    for m in METHODS:
        opts = {"step": "svd"} if m == "paper" else {}
        res = po.solve(model, x0, weights=w, method=m, max_iter=max_iter, **opts)
        rel[m] = res.history.cost / scale
        ok[m] = bool(res.success)
        err[m] = float(np.abs(res.x - pf.state).max())
    return Fig6(relative_error=rel, success=ok, error_to_truth=err, seed=seed)


def plot(fig6: Fig6, path: str) -> str:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    markers = {"als": "^", "modified-als": "s", "paper": "o", "gauss-newton": "x",
               "curvilinear": "d"}
    for m, r in fig6.relative_error.items():
        k = np.arange(r.size)
        ax.semilogy(k, np.maximum(r, 1e-17), marker=markers[m], markevery=max(1, r.size // 15),
                    ms=4, lw=1, label=f"{LABELS[m]} ({r.size - 1} it)")
    ax.set_xlabel("iteration")
    ax.set_ylabel(r"$\|W(\tilde A (z\otimes z) - b)\|_2 / \|W b\|_2$")
    ax.set_title("IEEE 30, SCADA + PMUs at 1, 10, 12, 27 (random start)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else "fig6.png"
    f = run()
    for m in METHODS:
        r = f.relative_error[m]
        print(f"{LABELS[m]:<18} iterations {r.size - 1:>4}  final rel. error {r[-1]:.2e}  "
              f"max |v - v_true| {f.error_to_truth[m]:.1e}  success {f.success[m]}")
    print("saved", plot(f, out))
