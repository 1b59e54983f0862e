"""The example ``examples/x3_minus_5x.py`` (Fig. 7) runs and returns the measured numbers.

Reference: NOTES.md §4 (Newton–Raphson cycles 1, -1; Algorithm I threshold measured at 3.0,
not the 3.5 printed in the paper; (1, 3) is a stationary point that is not a root).
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "x3_minus_5x.py"


def load():
    spec = importlib.util.spec_from_file_location("x3_minus_5x", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_fig7_numbers(tmp_path):
    module = load()
    out = module.run(y0_sweep=[0.5, 2.5, 2.95, 3.0, 3.05, 3.5, 5.0], bisect_tol=1e-4)
    # Newton-Raphson from x0 = 1 alternates exactly
    nr = out.newton_iterates
    np.testing.assert_array_equal(nr, [(-1.0) ** k for k in range(nr.size)])
    # the threshold is 3.0, not 3.5
    assert 2.95 <= out.bracket[0] <= out.threshold <= out.bracket[1] <= 3.05
    assert abs(out.threshold - 3.0) <= 1e-4
    assert not (abs(out.threshold - 3.5) < 0.4)
    roots = {r["y0"]: r for r in out.sweep}
    for y0 in (0.5, 2.5, 2.95):
        assert roots[y0]["root"] == "0"
        np.testing.assert_allclose([roots[y0]["x"], roots[y0]["y"]], 0.0, atol=1e-8)
    for y0 in (3.05, 3.5, 5.0):
        assert roots[y0]["root"] == "sqrt5"
        np.testing.assert_allclose([roots[y0]["x"], roots[y0]["y"]], [np.sqrt(5), 5.0],
                                   atol=1e-8)
    # y0 = 3 stays at the stationary point (1, 3), where A^T eps = 0 but eps != 0
    assert roots[3.0]["root"] == "stationary"
    np.testing.assert_allclose([out.stationary["x"], out.stationary["y"]], [1.0, 3.0])
    assert out.stationary["gradient"] <= 1e-12
    np.testing.assert_allclose(out.stationary["cost"], np.sqrt(8.0))
    path = module.plot(out, tmp_path / "fig7.png")
    assert path.exists() and path.stat().st_size > 10_000
