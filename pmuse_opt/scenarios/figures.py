"""Figures of the paper that are not time series: Fig. 6 (solver convergence).

Fig. 6: relative error against iteration for the solvers on IEEE 30.

The paper's error measure is ``||W (Atil (z (x) z) - b)||_2 / ||W b||_2``.  IEEE 30 with
exact SCADA measurements plus PMUs at buses 1, 10, 12 and 27 (sigma recorded 0.01),
from a seeded random start (v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)).  The paper shows
ALS, modified ALS and Algorithm I; Gauss–Newton and the curvilinear method are added.

:func:`fig6_data` returns the numbers, :func:`plot_fig6` draws them
(``examples/fig6_convergence.py`` is the runnable example).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import build_model, load_case, solve, solve_power_flow, synthesize

METHODS = ("als", "modified-als", "paper", "gauss-newton", "curvilinear")
LABELS = {"als": "ALS", "modified-als": "modified ALS", "paper": "Algorithm I (8)",
          "gauss-newton": "Gauss–Newton", "curvilinear": "curvilinear"}


@dataclass(frozen=True)
class Fig6:
    relative_error: dict          # method -> array, entry k = after k iterations
    success: dict                 # method -> bool
    error_to_truth: dict          # method -> max |v - v_true| at the end
    seed: int


def fig6_data(case: str = "case30", pmu=(1, 10, 12, 27), seed: int = 0,
              max_iter: int = 400) -> Fig6:
    """Relative error per iteration of every method of Fig. 6 from one random start."""
    net = load_case(case)
    pf = solve_power_flow(net)
    ms = synthesize(net, pf.V, "scada", pmu=pmu)
    model = build_model(net, ms)
    w = 1.0 / ms.sigma
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([rng.uniform(0.5, 1.5, net.n_bus), rng.uniform(-0.5, 0.5, net.n_bus)])
    scale = float(np.linalg.norm(w * ms.value))
    rel, ok, err = {}, {}, {}
    for m in METHODS:
        opts = {"step": "svd"} if m == "paper" else {}
        res = solve(model, x0, weights=w, method=m, max_iter=max_iter, **opts)
        rel[m] = res.history.cost / scale
        ok[m] = bool(res.success)
        err[m] = float(np.abs(res.x - pf.state).max())
    return Fig6(relative_error=rel, success=ok, error_to_truth=err, seed=seed)


def plot_fig6(fig6: Fig6, path: str) -> str:
    """Save Fig. 6 as a PNG; returns the path."""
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



# ---------------------------------------------------------------------- Fig. 7
@dataclass(frozen=True)
class Fig7:
    newton: np.ndarray            # Newton–Raphson iterates x_k from x0 = 1
    sweep_y0: np.ndarray          # y0 values of the sweep (x0 = 1)
    sweep_root: np.ndarray        # x reached by Algorithm I from (1, y0)
    sweep_nit: np.ndarray         # iterations used
    threshold: float              # y0 above which Algorithm I reaches sqrt(5) (bisection)
    paths: dict                   # y0 -> x iterates of Algorithm I


def _newton_x3(x0: float = 1.0, n: int = 12) -> np.ndarray:
    xs = [x0]
    for _ in range(n):
        x = xs[-1]
        xs.append(x - (x**3 - 5 * x) / (3 * x**2 - 5))
    return np.array(xs)


def fig7_data(sweep=None, path_y0=(2.5, 3.5, 6.0), bisect_steps: int = 12,
              max_iter: int = 400) -> Fig7:
    """Newton–Raphson and Algorithm I on the lifted ``x^3 - 5x`` (eq. 9) from ``x0 = 1``."""
    from ..lifting import lift

    ls = lift("x**3 - 5*x", "x")
    sweep = np.arange(0.5, 8.01, 0.5) if sweep is None else np.asarray(sweep, dtype=float)

    def algorithm_i(y0, record=False):
        xs = []
        cb = (lambda k, z, c: xs.append(z[0])) if record else None
        r = solve(ls.model, np.array([1.0, y0]), method="paper",
                  step="svd", max_iter=max_iter, callback=cb)
        return r, np.array([1.0] + xs)

    roots, nits = [], []
    for y0 in sweep:
        r, _ = algorithm_i(y0)
        roots.append(r.x[0])
        nits.append(r.nit)
    lo, hi = 2.0, 4.0  # bracket: 0 is reached below, sqrt(5) above (checked by the sweep)
    for _ in range(bisect_steps):
        mid = 0.5 * (lo + hi)
        r, _ = algorithm_i(mid)
        if abs(r.x[0] - np.sqrt(5)) < 1e-6:
            hi = mid
        else:
            lo = mid
    paths = {float(y0): algorithm_i(y0, record=True)[1] for y0 in path_y0}
    return Fig7(newton=_newton_x3(), sweep_y0=sweep, sweep_root=np.array(roots),
                sweep_nit=np.array(nits), threshold=0.5 * (lo + hi), paths=paths)


def plot_fig7(fig7: Fig7, path: str) -> str:
    """Save Fig. 7 (iterates of Newton–Raphson and Algorithm I) as a PNG."""
    import matplotlib.pyplot as plt
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax.plot(fig7.newton, "k--o", ms=3, label="Newton–Raphson from x0 = 1")
    for y0, xs in fig7.paths.items():
        ax.plot(xs, "-", lw=1.2, label=f"Algorithm I, y0 = {y0:g}")
    ax.axhline(np.sqrt(5), color="grey", lw=0.5)
    ax.set_xlim(0, max(60, fig7.newton.size))
    ax.set_xlabel("iteration")
    ax.set_ylabel("x")
    ax.set_title(r"$x^3 - 5x$ from $x_0 = 1$")
    ax.legend(fontsize=7)
    ax2.plot(fig7.sweep_y0, fig7.sweep_root, "o-", ms=4)
    ax2.axvline(fig7.threshold, color="r", lw=0.8,
                label=f"measured threshold {fig7.threshold:.3f} (paper: 3.5)")
    ax2.set_xlabel("y0")
    ax2.set_ylabel("root reached by Algorithm I")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
