"""run_scenario checks its solvers before any work: a robust method (in METHODS, but not a
WLS method the estimators can use) was accepted until run_estimators refused it, after the
scenario's power flows and, for `compare`, the whole main run, with a message naming
`method`."""

import pytest

import pmuse_opt.scenarios.run as scenario_run
from pmuse_opt.errors import ScenarioError


@pytest.mark.parametrize("args, name", [({"method": "lav"}, "method"),
                                        ({"method": "curvilinear", "compare": "huber"},
                                         "compare")])
def test_a_method_that_is_not_wls_is_refused_before_any_work(monkeypatch, args, name):
    def no_work(*a, **k):
        raise AssertionError("the scenario was made before the arguments were checked")

    monkeypatch.setattr(scenario_run, "make_scenario", no_work)
    with pytest.raises(ScenarioError, match=f"^`{name}` must be a WLS method"):
        scenario_run.run_scenario(**args)
