"""Reference series shared by the monitor tests (generated once per session)."""

import pytest

from pmuse_opt.monitor import mutual_information_lag
from pmuse_opt.monitor.synthetic import henon_series, logistic_series, lorenz_series


@pytest.fixture(scope="session")
def henon():
    """10 000 Hénon iterates (a = 1.4, b = 0.3), x coordinate."""
    return henon_series(10_000)


@pytest.fixture(scope="session")
def logistic():
    """10 000 logistic-map iterates at r = 4."""
    return logistic_series(10_000, x0=0.1234)


@pytest.fixture(scope="session")
def lorenz():
    """10 000 samples of Lorenz x (10, 28, 8/3) at dt = 0.01 after 50 time units; its AMI lag."""
    x = lorenz_series(10_000, dt=0.01)
    return x, mutual_information_lag(x)
