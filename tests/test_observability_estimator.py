"""check_observability(estimator): the Estimator's network, layout, model and reference.

References: the report of ``check_observability(net, ms, reference=...)`` on the same meters
(another entry, which builds its own model), and for an Estimator with coordinates fixed
by the caller the dense SVD of the central-difference Jacobian of the directly evaluated
measurements without those columns (``tests/test_observability.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
import pmuse_opt.observability as obs
from pmuse_opt.errors import ObservabilityError
from pmuse_opt.observability import check_observability

from .conftest import PMU, case_truth
from .test_observability import random_patterns, reference_from_jacobian, reference_jacobian


def _same_report(a, b):
    assert a.status == b.status and a.deficiency == b.deficiency
    assert (a.n_state, a.n_measurements, a.method) == (b.n_state, b.n_measurements, b.method)
    np.testing.assert_array_equal(a.unobservable_buses, b.unobservable_buses)
    np.testing.assert_array_equal(a.critical, b.critical)
    assert a.critical_labels == b.critical_labels
    assert len(a.islands) == len(b.islands)
    for i, j in zip(a.islands, b.islands):
        np.testing.assert_array_equal(i, j)
    np.testing.assert_array_equal(a.weak_buses, b.weak_buses)


def _layouts():
    """(net, ms, reference): unobservable and observable SCADA subsets, full SCADA with
    each reference, and a PMU-only set (topological path)."""
    net, _, patterns = random_patterns("case118", 3, seed=13, paired=True)
    out = [(net, ms, "auto") for ms in patterns]
    net30, pf30 = case_truth("case30")
    scada = po.synthesize(net30, pf30.V, "scada")
    out += [(net30, scada, ref) for ref in ("auto", "slack", None)]
    pmu = po.synthesize(net30, pf30.V, list(PMU["case30"]))
    out.append((net30, pmu, "auto"))
    return out


def test_report_of_an_estimator_equals_the_report_of_its_meters():
    seen = set()
    for net, ms, ref in _layouts():
        est = po.Estimator(net, ms, reference=ref)
        for kw in ({}, {"method": "dense"}, {"x0": case_truth(net.name)[1].V}):
            a = check_observability(est, **kw)
            _same_report(a, check_observability(net, ms, reference=ref, **kw))
            seen.add(a.status)
        assert check_observability(est, reference=ref).deficiency == a.deficiency
    assert {"observable", "unobservable"} <= seen  # both branches exercised


def test_no_second_model_is_built(monkeypatch):
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    est = po.Estimator(net, ms)
    expected = check_observability(net, ms)

    def refuse(*args, **kwargs):
        raise AssertionError("build_model called: the Estimator's model must be used")

    monkeypatch.setattr(obs, "build_model", refuse)
    _same_report(check_observability(est), expected)
    with pytest.raises(AssertionError, match="build_model called"):  # the patch is live
        check_observability(net, ms)


def test_coordinates_fixed_by_the_caller_are_not_state():
    """An Estimator with ``fixed=``: the reference's Jacobian without those columns."""
    net, pf, patterns = random_patterns("case30", 3, seed=2)
    N = net.n_bus
    user = [3, N + 7]
    for ms in patterns:
        rep = check_observability(po.Estimator(net, ms, fixed=user))
        J, free = reference_jacobian(net, ms, net.flat_state(), [N + net.slack_index, *user])
        unobs, deficiency, _ = reference_from_jacobian(net, J, free)
        assert rep.n_state == 2 * N - 3 and rep.deficiency == deficiency
        np.testing.assert_array_equal(rep.unobservable_buses, unobs)
        assert rep.null_space.shape == (2 * N, deficiency)
        assert "fixed by the caller" in rep.reference


def test_invalid_combinations_name_the_argument():
    net, pf = case_truth("case30")
    ms = po.synthesize(net, pf.V, "scada")
    est = po.Estimator(net, ms, reference="slack")
    with pytest.raises(ObservabilityError, match="`measurements` must be omitted"):
        check_observability(est, ms)
    with pytest.raises(ObservabilityError, match="`model` must be omitted"):
        check_observability(est, model=est.model)
    with pytest.raises(ObservabilityError, match=r"`reference` .*\('slack'\); got None"):
        check_observability(est, reference=None)
    with pytest.raises(ObservabilityError, match="`x0` must have length"):
        check_observability(est, x0=np.ones(3))
    # an Estimator refuses bad `fixed` coordinates itself, when it is built (before its
    # model), so check_observability never sees one
    for bad, match in (([2 * net.n_bus], r"`fixed` indices must lie in 0\.\.59"),
                       ([1.5], r"`fixed` must hold integer indices; got 1\.5"),
                       ([[1, 2]], r"`fixed` must be a 1-D sequence of indices")):
        with pytest.raises(po.SolverError, match=match):
            po.Estimator(net, ms, fixed=bad)
    with pytest.raises(ObservabilityError, match="`measurements` must be a MeasurementSet"):
        check_observability(net)
