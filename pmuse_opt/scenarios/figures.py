"""Figures of the paper that are not time series: Fig. 6 (solvers), Fig. 7 (x^3 - 5x).

Fig. 6: relative error against iteration for the solvers on IEEE 30.

The paper's error measure is ``||W (Atil (z (x) z) - b)||_2 / ||W b||_2``.  IEEE 30 with
exact SCADA measurements plus PMUs at buses 1, 10, 12 and 27 (sigma recorded 0.01),
from a seeded random start (v_re ~ U(0.5, 1.5), v_im ~ U(-0.5, 0.5)).  The paper shows
ALS, modified ALS and Algorithm I; Gauss–Newton and the curvilinear method are added.

:func:`fig6_data` returns the numbers, :func:`plot_fig6` draws them
(``examples/fig6_convergence.py`` is the runnable example).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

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
# Fig. 7 of the paper: roots of f(x) = x^3 - 5x from x0 = 1 (Sec. IV.E, eq. 9).
# Newton-Raphson on f from x0 = 1 cycles 1, -1, 1, ...  Algorithm I (method="paper", unit
# weights) on the lifting x^2 - y = 0, x y - 5x = 0 over z = (x, y, 1) converges, to sqrt(5)
# or to 0 depending on y0.  The paper puts the threshold at y0 = 3.5; measured it is 3.0:
# (x, y) = (1, 3) is a stationary point that is not a root (A^T eps = 0 there).

SQRT5 = float(np.sqrt(5.0))


@dataclass(frozen=True)
class Fig7:
    """The numbers of Fig. 7 (everything :func:`run` plots or prints).

    Attributes
    ----------
    newton_iterates : ndarray
        Newton–Raphson on ``f`` from ``x0 = 1``: ``x_0, x_1, ...``.
    trajectories : dict
        ``y0 -> ndarray (k+1, 2)`` of Algorithm I iterates ``(x_k, y_k)`` from ``(1, y0)``.
    sweep : list of dict
        One row per ``y0`` of the sweep: ``y0, x, y, nit, status, root`` where ``root`` is
        ``"sqrt5"``, ``"0"``, ``"stationary"`` or ``"other"``.
    threshold : float
        Bisection estimate of the smallest ``y0`` that leads to ``sqrt(5)``.
    bracket : tuple of float
        Final bisection bracket ``(lo -> not sqrt5, hi -> sqrt5)``.
    stationary : dict
        Result from ``y0 = 3``: ``x``, ``y``, ``nit``, ``cost``, ``gradient`` (``||A^T eps||``).
    paper_threshold : float
        3.5, as printed.
    """

    newton_iterates: np.ndarray
    trajectories: dict
    sweep: list
    threshold: float
    bracket: tuple
    stationary: dict
    paper_threshold: float = 3.5
    lifted: object = field(default=None, repr=False)


def newton_raphson(x0: float = 1.0, iterations: int = 10) -> np.ndarray:
    """Newton–Raphson on ``x^3 - 5x``: ``x <- x - f(x) / f'(x)``."""
    xs = [float(x0)]
    for _ in range(iterations):
        x = xs[-1]
        xs.append(x - (x**3 - 5 * x) / (3 * x**2 - 5))
    return np.array(xs)


def classify(x: float, y: float, atol: float = 1e-8) -> str:
    if abs(x - SQRT5) <= atol and abs(y - 5.0) <= 10 * atol:
        return "sqrt5"
    if abs(x) <= atol and abs(y) <= atol:
        return "0"
    if abs(x - 1.0) <= 1e-6 and abs(y - 3.0) <= 1e-6:
        return "stationary"
    return "other"


def fig7_data(y0_sweep=None, *, bisect_tol: float = 1e-3, bracket=(2.0, 5.0),
        trajectory_y0=(2.5, 3.0, 3.5, 5.0), newton_iterations: int = 10) -> Fig7:
    """Reproduce Fig. 7 and measure the ``y0`` threshold.

    Parameters
    ----------
    y0_sweep : array_like, optional
        Starts of ``y`` for the sweep table (default ``0, 0.25, ..., 6``).
    bisect_tol : float
        Width of the final bisection bracket of the threshold.
    bracket : (float, float)
        Initial bracket; its ends must lead to ``0`` and to ``sqrt(5)``.
    trajectory_y0 : sequence of float
        Starts whose Algorithm I iterates are recorded (the curves of the figure).
    newton_iterations : int

    Returns
    -------
    Fig7
    """
    from ..lifting import lift

    lifted = lift("x**3 - 5*x", "x")  # y1 = x**2: x**2 - y1 = 0, x*y1 - 5*x = 0 (eq. 9)

    def algorithm_one(y0, record=False):
        path = [(1.0, float(y0))]
        cb = (lambda k, z, cost: path.append((float(z[0]), float(z[1])))) if record else None
        res = lifted.solve([1.0], [y0], method="paper", callback=cb)
        return res, np.array(path)

    trajectories = {float(y0): algorithm_one(y0, record=True)[1] for y0 in trajectory_y0}
    if y0_sweep is None:
        y0_sweep = np.arange(0.0, 6.0 + 1e-9, 0.25)
    sweep = []
    for y0 in np.asarray(y0_sweep, dtype=float):
        res, _ = algorithm_one(y0)
        x, y = res.x
        sweep.append({"y0": float(y0), "x": float(x), "y": float(y), "nit": res.nit,
                      "status": res.status, "root": classify(x, y)})

    def to_sqrt5(y0):
        res, _ = algorithm_one(y0)
        return classify(*res.x) == "sqrt5"

    lo, hi = map(float, bracket)
    if to_sqrt5(lo) or not to_sqrt5(hi):
        raise ValueError(f"`bracket` {bracket} must lead to 0 (or stall) at its lower end "
                         f"and to sqrt(5) at its upper end")
    while hi - lo > bisect_tol:
        mid = 0.5 * (lo + hi)
        if to_sqrt5(mid):
            hi = mid
        else:
            lo = mid

    res3, _ = algorithm_one(3.0)
    z3 = lifted.lift_point(res3.x[:1])
    z3[1] = res3.x[1]
    z3 = np.append(z3, 1.0)
    A = lifted.model.jacobian(z3).toarray()
    eps = lifted.model.b - lifted.model.evaluate(z3)
    stationary = {"x": float(res3.x[0]), "y": float(res3.x[1]), "nit": res3.nit,
                  "cost": float(res3.cost), "gradient": float(np.linalg.norm(A.T @ eps))}
    return Fig7(newton_iterates=newton_raphson(1.0, newton_iterations),
                trajectories=trajectories, sweep=sweep, threshold=0.5 * (lo + hi),
                bracket=(lo, hi), stationary=stationary, lifted=lifted)


def plot_fig7(out: Fig7, path) -> Path:
    """Save the two panels of Fig. 7 (iterates; ``y0 -> root`` map) to ``path``."""
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    k = np.arange(out.newton_iterates.size)
    ax1.plot(k, out.newton_iterates, "k--o", ms=4, label="Newton–Raphson")
    for y0, xy in out.trajectories.items():
        ax1.plot(np.arange(len(xy)), xy[:, 0], "-", label=f"Algorithm I, $y_0$ = {y0:g}")
    ax1.axhline(SQRT5, color="grey", lw=0.5)
    ax1.set_xlim(0, 60)
    ax1.set_xlabel("iteration")
    ax1.set_ylabel("$x_k$")
    ax1.set_title("$x^3 - 5x$ from $x_0 = 1$")
    ax1.legend(fontsize=8)
    y0 = [r["y0"] for r in out.sweep]
    xf = [r["x"] for r in out.sweep]
    ax2.plot(y0, xf, "o")
    ax2.axvline(out.threshold, color="C3", label=f"measured threshold {out.threshold:.3f}")
    ax2.axvline(out.paper_threshold, color="grey", ls=":", label="paper: 3.5")
    ax2.set_xlabel("$y_0$")
    ax2.set_ylabel("root reached by Algorithm I")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
