"""examples/historian_export.py: a day of case118 as a historian's export (a meter table and
a column per tag), against pypower's power flow of each half hour: the gross error removed
where it was put, the outage's bus left out exactly while it lasts, and the estimated branch
flows closer to the truth than the flow meters themselves."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402

from examples import historian_export as ex  # noqa: E402


def test_a_day_of_an_export():
    r = ex.run(seed=0)
    assert len(r.stamps) == 48 and str(r.stamps[0]) == "2026-03-01 00:00:00+00:00"
    hit = {k: rows for k, rows in enumerate(r.removed) if rows}
    assert hit == {ex.BAD_AT: [ex.BAD_TAG]}            # the 40-sigma reading alone
    expect = np.zeros(48, dtype=int)
    expect[ex.OUTAGE[0]:ex.OUTAGE[1]] = 1               # bus 10, 14:00 up to 16:00
    np.testing.assert_array_equal(r.unobserved, expect)
    # filtering: every estimated flow from all the day's redundant meters is better than
    # one flow meter's own noise (1 MW)
    assert r.flow_rms_mw < r.meter_rms_mw
    assert "1 cleaned of gross errors" in r.figure.axes[0].get_title()
