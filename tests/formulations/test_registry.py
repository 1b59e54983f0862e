"""Registry protocol, DPP and error behaviour of the formulations."""

import cvxpy as cp
import numpy as np
import pytest

import formulations as F
from formulations._registry import Formulation
from pmuse_opt.errors import PmuseError


def _state(m=12, n=4, seed=0):
    rng = np.random.default_rng(seed)
    return F.StepState(rng.standard_normal((m, n)) * 50, rng.standard_normal(m) * 10, 30.0)


def test_registered_names():
    assert set(F.names()) == {"trust-region", "tikhonov", "eq5-literal", "shor-sdp"}
    assert set(F.names("step")) == {"trust-region", "tikhonov", "eq5-literal"}


def test_every_registered_formulation_has_a_twin():
    for name in F.names():
        cls = F.get(name)
        assert cls.twin is not Formulation.twin, name
        assert cls.twin_name, name
        assert cls.solvers(), name


def test_register_refuses_a_formulation_without_twin():
    class NoTwin(Formulation):
        name, kind, cone = "no-twin", "step", "QP"
    with pytest.raises(F.FormulationError, match="twin"):
        F.register(NoTwin)
    assert "no-twin" not in F.names()


def test_unknown_name():
    with pytest.raises(F.FormulationError, match="unknown formulation"):
        F.get("nope")


@pytest.mark.parametrize("name", ["trust-region", "tikhonov", "eq5-literal"])
@pytest.mark.parametrize("posing", ["reduced", "direct"])
def test_step_problems_are_dpp(name, posing):
    form = F.get(name).for_state(_state(), posing=posing)
    for solver in form.solvers():
        assert form.problem(solver).is_dpp()
    assert form.problem(form.solvers()[0]).parameters()


def test_solver_compatibility():
    assert F.TrustRegion.solvers() == ("CLARABEL", "SCS")
    assert F.Tikhonov.solvers() == ("CLARABEL", "OSQP", "SCS")
    form = F.TrustRegion.for_state(_state())
    with pytest.raises(F.FormulationError) as err:
        form.solve(_state(), "OSQP")
    assert err.value.solver == "OSQP"
    assert isinstance(err.value, PmuseError) and isinstance(err.value, ValueError)


def test_non_optimal_status_raises_with_status_and_solver():
    st = _state()
    form = F.Eq5Literal.for_state(st)
    with pytest.raises(F.FormulationError) as err:
        form.solve(st, "CLARABEL", max_iter=1)
    assert err.value.status not in (None, cp.OPTIMAL)
    assert err.value.solver == "CLARABEL"


def test_state_shape_is_checked():
    form = F.Tikhonov.for_state(_state(12, 4))
    with pytest.raises(F.FormulationError, match="shape"):
        form.solve(_state(12, 5))
    with pytest.raises(F.FormulationError, match="`eps`"):
        F.StepState(np.ones((3, 2)), np.ones(4), 1.0)
    with pytest.raises(F.FormulationError, match="needs the number of rows"):
        F.Tikhonov(4, posing="direct")


def test_reduced_form_identity():
    """||eps - A y||^2 = ||c - R y||^2 + c_perp^2 for both factors."""
    st = _state(15, 5, seed=3)
    y = np.random.default_rng(4).standard_normal(5)
    full = np.linalg.norm(st.eps - st.A @ y) ** 2
    for factor in ("qr", "cholesky"):
        R, c, cp_ = st.reduced(factor)
        np.testing.assert_allclose(np.linalg.norm(c - R @ y) ** 2 + cp_**2, full, rtol=1e-10)
