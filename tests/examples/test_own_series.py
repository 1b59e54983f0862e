"""examples/own_series.py: a day of meter readings in physical units with date-time stamps
and gaps, against pypower's power flow of each time stamp and the Cramér–Rao bound of each
snapshot's own meters at that truth."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from examples import own_series  # noqa: E402


def test_a_day_of_own_readings():
    r = own_series.run(seed=0, every=4)       # hourly: 24 snapshots
    assert len(r.stamps) == 24 and str(r.stamps[0]) == "2016-07-01 00:00:00+00:00"
    # the substation outage at 13:00 leaves bus 26 undetermined: that snapshot alone
    assert list(r.stamps[r.status == -5]) == [pd.Timestamp("2016-07-01T13:00:00Z")]
    ok = r.status != -5
    assert np.all(r.status[ok] > 0) and np.all(r.missing > 0)
    # an efficient estimator: the mean square error is the bound's, within the spread of
    # 23 snapshots x 30 buses of errors (the ratio's sd about 0.1)
    ratio = np.mean(r.error[ok] ** 2) / np.mean(r.bound[ok] ** 2)
    assert 0.7 < ratio < 1.3
    # partial=True: 13:00 estimated but at bus 26, as close to the truth as the other
    # snapshots (their RMS errors' range); every other snapshot as without it
    k = int(np.flatnonzero(~ok)[0])
    assert r.unobserved.tolist() == [1 if j == k else 0 for j in range(24)]
    assert r.error[ok].min() / 2 < r.partial[k] < 2 * r.error[ok].max()
    np.testing.assert_allclose(r.partial[ok], r.error[ok], rtol=1e-6)
    ax = r.figure.axes[0]
    assert len(ax.get_lines()) == 6 and "1 not observable" in ax.get_title()
