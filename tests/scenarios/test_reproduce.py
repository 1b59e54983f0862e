"""`pmuse reproduce`: the files, the numbers of Figs. 7-9 against their references, and the
output-directory check that runs before any work."""

import json

import numpy as np
import pytest

import pmuse_opt.scenarios.reproduce as rep
from pmuse_opt.cli import main as pmuse
from pmuse_opt.errors import ScenarioError
from pmuse_opt.scenarios.figures import ALARM_WINDOW_S

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    return out, rep.reproduce(str(out), quick=True, progress=False)


def test_reproduce_writes_every_file(quick_run):
    out, summary = quick_run
    for f in ("fig6.png", "fig7.png", "fig8.png", "fig9.png"):
        assert (out / f).read_bytes()[:8] == PNG, f
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        json.dumps(summary, default=float))
    md = (out / "summary.md").read_text()
    for title in ("## Fig. 6", "## Fig. 7", "## Fig. 8", "## Fig. 9"):
        assert title in md


def test_reproduce_quick_does_what_its_help_says(quick_run):
    _, s = quick_run
    assert s["quick"] is True
    # coarser Fig. 7 sweep: y0 = 0.5, 1.5, ..., 7.5; Fig. 9 by the curvilinear method only
    assert list(s["fig7"]["sweep"]) == [f"{y:g}" for y in np.arange(0.5, 8.0, 1.0)]
    assert not any("(" in name for name in s["fig9"]["estimator_errors"])
    assert s["fig9"]["estimator_errors"]["proposed"]["median_iterations"] <= 10
    # the same scenario as the full run: 20 s of warm-up, then 20 s
    assert s["fig8"]["run_span_s"][0] == -20.0 and s["fig8"]["run_span_s"][1] > 19.9


def test_fig7_numbers_match_their_references(quick_run):
    _, s = quick_run
    # Newton-Raphson on x^3 - 5x from x0 = 1 cycles exactly: x1 = 1 - (1 - 5) / (3 - 5) = -1
    assert s["fig7"]["newton_iterates"][:4] == [1.0, -1.0, 1.0, -1.0]
    # the threshold is the stationary point (x, y) = (1, 3) of the lifted system:
    # eps = (x^2 - y, x y - 5x) = (-2, -2), A^T eps = 0 at x = 1, y = 3 (closed form)
    lo, hi = s["fig7"]["bracket"]
    assert lo <= 3.0 <= hi and hi - lo <= 1e-3
    assert s["fig7"]["sweep"]["2.5"] == "0" and s["fig7"]["sweep"]["3.5"] == "sqrt5"


def test_fig8_summary_is_consistent(quick_run):
    _, s = quick_run
    ev = s["fig8"]
    assert ev["events_s"] == [2.0, 14.0]
    for e, d in zip(ev["events_s"], ev["alarm_delays_s"]):
        first = [a for a in ev["alarms_s"] if a >= e]
        assert d == (min(first) - e if first else None)
    outside = [a for a in ev["alarms_s"]
               if not any(0 <= a - e <= ALARM_WINDOW_S for e in ev["events_s"])]
    assert ev["alarms_outside_events"] == outside


def test_fig9_intuitive_estimator_is_worst_at_the_wind_onset(quick_run):
    """Paper §III.B: pasting PMU voltages into the last estimate misses the onset."""
    _, s = quick_run
    errs = s["fig9"]["estimator_errors"]
    assert set(errs) == {"intuitive", "linear-update", "hybrid", "proposed", "tracking"}
    onset = {n: e["wind_onset_2s"] for n, e in errs.items()}
    assert max(onset, key=onset.get) == "intuitive"
    # the others stay at the noise level (sigma_scada = 0.01 over 30 buses: ~0.01-0.02 p.u.)
    assert all(onset[n] < 0.5 * onset["intuitive"] for n in onset if n != "intuitive")


@pytest.fixture
def no_work(monkeypatch):
    """Make any computation of reproduce fail loudly: the check must come first."""
    def forbidden(*args, **kwargs):
        raise AssertionError("reproduce started computing before checking `out`")
    monkeypatch.setattr(rep, "fig6_data", forbidden)


@pytest.mark.parametrize("make_out, message", [
    (lambda tmp: "/proc/pmuse-out", "output directory '/proc/pmuse-out' cannot be created"),
    (lambda tmp: "/proc", "output directory '/proc' is not writable"),
    (lambda tmp: (tmp / "file.txt").write_text("x") and str(tmp / "file.txt" / "out"),
     "cannot be created"),
    (lambda tmp: (tmp / "file.txt").write_text("x") and str(tmp / "file.txt"),
     "cannot be created"),
    (lambda tmp: (tmp / "fig6.png").mkdir() or str(tmp),
     "fig6.png' exists and cannot be overwritten"),
    (lambda tmp: 3, "`out` must be a directory path; got 3"),
])
def test_reproduce_checks_the_output_directory_first(tmp_path, no_work, make_out, message):
    with pytest.raises(ScenarioError, match=message):
        rep.reproduce(make_out(tmp_path), quick=True, progress=False)


def test_reproduce_rejects_non_boolean_flags(tmp_path, no_work):
    with pytest.raises(ScenarioError, match="`quick` must be True or False; got 'yes'"):
        rep.reproduce(str(tmp_path), quick="yes")


def test_cli_reports_an_unwritable_directory(no_work, capsys):
    code = pmuse(["reproduce", "--out", "/proc/pmuse-out", "--quick", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2
    assert "pmuse reproduce: error: output directory '/proc/pmuse-out' cannot be created" in err
    assert "Traceback" not in err
