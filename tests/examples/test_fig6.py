"""examples/fig6_convergence.py: the numbers it plots (paper Fig. 6 plus two baselines)."""

import numpy as np

from examples import fig6_convergence


def test_fig6_numbers(tmp_path):
    f = fig6_convergence.run(max_iter=400)
    rel = f.relative_error
    # ALS as described does not converge (NOTES.md §3): the error stalls far from zero.
    assert not f.success["als"] and rel["als"][-1] > 1e-3
    # Algorithm I converges, linearly: hundreds of iterations (NOTES: 139-170 to its tol).
    assert f.success["paper"] and 100 < rel["paper"].size - 1 < 400
    # modified ALS, Gauss-Newton and curvilinear converge in a handful of iterations.
    for m in ("modified-als", "gauss-newton", "curvilinear"):
        assert f.success[m] and rel[m].size - 1 <= 15
        assert f.error_to_truth[m] < 1e-8
    assert rel["curvilinear"].size <= rel["gauss-newton"].size
    assert np.all(np.diff(rel["curvilinear"]) <= 0)
    out = fig6_convergence.plot(f, str(tmp_path / "fig6.png"))
    assert (tmp_path / "fig6.png").stat().st_size > 10_000 and out.endswith("fig6.png")
