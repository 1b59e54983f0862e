"""The README's Python snippets (and the observability page's) run as written, and what
their comments claim holds.

The fenced ``python`` blocks are read from README.md and docs/observability.md and run as
they stand (repository text, not user input), in one namespace per page, as a reader would
paste them.  What they produce is checked against references that do not come from the
code under test:

* the Quick start: the estimate against pypower's power-flow truth, each coordinate of
  ``[v_re; v_im]`` within 5 standard deviations of the Cramér–Rao bound at the truth
  (``crlb``: closed form ``(J^T W^2 J)^{-1}``); the columns its comment names; the series
  snapshots against the one-shot estimate from the same data (the documented contract,
  1e-8, docs/performance.md);
* the meter-file snippet: a file written by ``MeasurementSet.to_frame`` gives the estimate of
  the set it came from (the documented exact round trip, docs/measurements.md), and the
  tables and the picture are written;
* "More", up to the cvxpy cross-check: the roots of ``(x-1)^3 (x+2)`` with their
  multiplicities (closed form) and the minimum PMU count of IEEE 30 with zero injections
  (6, as the literature and docs/observability.md give); the cross-check lines (several
  seconds of cvxpy) are not run here: ``tests/formulations/test_accuracy.py`` runs the same
  call on case30 with ``iterations=10``;
* docs/observability.md: the PMU count its comment states (28 on case118, Xu–Abur with
  zero injections), and a restoration adding exactly ``deficiency`` rows that makes the set
  observable.

Keep README snippets cheap: this file runs in about two seconds after the imports.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pandas as pd
import pytest

import pmuse_opt as po

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _python_blocks(page: str) -> list[tuple[int, str]]:
    """``(first line, source)`` of every fenced ``python`` block of ``page``."""
    text = (ROOT / page).read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1))
            for m in re.finditer(r"^```python\n(.*?)^```", text, re.S | re.M)]


def _run(page: str, index: int, ns: dict, *, stop: str | None = None) -> dict:
    """Run block ``index`` of ``page`` in ``ns`` (up to the line ``stop``, excluded)."""
    blocks = _python_blocks(page)
    assert len(blocks) > index, f"{page} has {len(blocks)} python blocks"
    line, src = blocks[index]
    if stop is not None:
        assert stop in src, f"{page}:{line}: the block no longer contains {stop!r}"
        src = src[:src.index(stop)]
    # the repository's own README/docs text (never user input) run as a reader would paste
    # it; line numbers of a failure point into the page
    exec(compile("\n" * (line - 1) + src, str(ROOT / page), "exec"), ns)
    return ns


@pytest.fixture(scope="module")
def quick_start():
    return _run("README.md", 0, {})


def test_readme_has_the_blocks_this_file_runs():
    assert len(_python_blocks("README.md")) == 3


def test_readme_is_a_front_page_of_at_most_150_lines():
    """Issue 24: the README is a front page (at most 150 lines); the rest lives in docs/."""
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= 150, f"README.md has {n} lines"
    assert len(_python_blocks("docs/observability.md")) == 1


def test_quick_start_estimate_is_within_the_cramer_rao_bound(quick_start):
    net, pf, ms, res = (quick_start[k] for k in ("net", "pf", "ms", "res"))
    assert res.success
    bound = po.crlb(net, ms, pf.V)
    d = res.V - pf.V                       # PMU phasors fix the rotation: no reference
    dx = np.concatenate([d.real, d.imag])
    z = np.abs(dx) / np.sqrt(bound.variance)
    assert z.max() < 5.0, (z.max(), int(np.argmax(z)))


def test_quick_start_bus_table_has_the_columns_its_comment_names(quick_start):
    # "vm, va_deg, their standard deviations, P, Q"
    assert list(quick_start["res"].buses.columns) == [
        "bus", "vm", "va_deg", "vm_std", "va_std_deg", "p_inj_mw", "q_inj_mvar"]


def test_quick_start_series_reuses_the_plan_and_gives_the_one_shot_estimate(quick_start):
    res, out, net = quick_start["res"], quick_start["out"], quick_start["net"]
    assert out.V.shape == (2, net.n_bus)
    assert bool(np.all(out.success))
    np.testing.assert_allclose(out.V, np.vstack([res.V, res.V]), rtol=0, atol=1e-8)


def test_meter_file_snippet_round_trips_and_writes_its_outputs(quick_start, tmp_path,
                                                               monkeypatch):
    net, ms, res = quick_start["net"], quick_start["ms"], quick_start["res"]
    monkeypatch.chdir(tmp_path)
    ms.to_frame(net).to_csv("meters.csv", index=False)
    day = pd.concat([ms.to_frame(net).assign(time=0.0),
                     ms.to_frame(net).assign(time=60.0).drop(index=[3])])
    day.to_csv("day.csv", index=False)   # two time stamps, one reading missing at the second
    ns = _run("README.md", 1, {"po": po, "net": net})
    assert ns["res"].success
    np.testing.assert_allclose(ns["res"].V, res.V, rtol=0, atol=1e-10)
    out = ns["out"]
    assert out.success.all() and out.missing.tolist() == [0, 1]
    np.testing.assert_allclose(out.V[0], res.V, rtol=0, atol=1e-8)
    np.testing.assert_allclose(out.V[1], po.estimate(net, ms.subset(np.arange(len(ms)) != 3)).V,
                               rtol=0, atol=1e-8)
    for name in ("buses", "branches", "measurements"):
        assert (tmp_path / "out" / f"{name}.parquet").stat().st_size > 0
    assert (tmp_path / "net.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_more_block_roots_and_placement(quick_start):
    ns = _run("README.md", 2, dict(quick_start), stop="import formulations")
    roots = ns["roots"]
    order = np.argsort(roots.roots[:, 0])
    np.testing.assert_allclose(roots.roots[order, 0], [-2.0, 1.0], rtol=0, atol=1e-6)
    assert list(roots.multiplicity[order]) == [1, 3]
    assert ns["pl"].count == 6                       # IEEE 30, zero injections exact
    assert ns["rep"].status == "observable"


def test_observability_page_snippet(capsys):
    ns = _run("docs/observability.md", 0, {})
    rep, fix = ns["rep"], ns["fix"]
    assert rep.status == "unobservable" and rep.deficiency > 0
    assert len(fix.added) == rep.deficiency          # "as many rows as rep.deficiency"
    assert fix.report.deficiency == 0 and fix.report.status != "unobservable"
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1] == "28"                       # the comment's 28 (case118)
