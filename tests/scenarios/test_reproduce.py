"""`pmuse reproduce --quick`: files, alarm times (Fig. 8) and the estimator table (Fig. 9)."""

import json
import subprocess
import sys
import time

import numpy as np


def test_reproduce_quick(tmp_path):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pmuse_opt.cli", "reproduce", "--out",
                           str(tmp_path), "--quick"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert time.perf_counter() - t0 < 120
    for f in ("fig6.png", "fig7.png", "fig8.png", "fig9.png", "summary.json", "summary.md"):
        assert (tmp_path / f).stat().st_size > 500, f
    s = json.loads((tmp_path / "summary.json").read_text())
    alarms = np.array(s["alarms_s"])
    # one alarm shortly after each wind event (2 s and 14 s), none elsewhere
    assert len(alarms) == 2
    assert 2.0 <= alarms[0] <= 4.0 and 14.0 <= alarms[1] <= 16.0
    assert s["fig8"]["alarms_outside_events"] == []
    errs = s["fig9"]["estimator_errors"]
    assert set(errs) >= {"intuitive", "linear-update", "hybrid", "proposed"}
    # the intuitive estimator is the worst at the wind onset (paper §III.B)
    onset = {n: e["wind_onset_2s"] for n, e in errs.items()}
    assert max(onset, key=onset.get) == "intuitive"
    assert s["fig7"]["newton_iterates"][:4] == [1.0, -1.0, 1.0, -1.0]
    assert abs(s["fig7"]["threshold_y0"] - 3.0) < 0.05
