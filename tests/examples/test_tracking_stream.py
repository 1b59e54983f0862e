"""examples/tracking_stream.py: a Tracker over a stream made here (power flows of drifting
loads on case14), against the truth and the snapshot estimate of each scan."""

import numpy as np
import pytest

from examples import tracking_stream


@pytest.mark.parametrize("seed", [0, 1])
def test_the_tracker_beats_each_scans_snapshot_and_knows_its_error(seed):
    r = tracking_stream.run(seconds=6.5, seed=seed)
    scans = sorted(r.snapshot_error)
    assert len(scans) == 4 and r.converged.all()
    later = [k for k in scans if k > 0]
    # after the first scan the tracker carries the earlier frames: below the snapshot
    # estimate of the same scan (truth: the power flow of that frame)
    assert np.mean([r.error[k] for k in later]) < 0.8 * np.mean(
        [r.snapshot_error[k] for k in later])
    # errors within 3 of the filter's own standard deviations (0.997 for a Gaussian)
    assert r.within_3sd > 0.95
    assert r.flagged <= 1          # clean data: at most a false flag (threshold 4.5 sigma)
