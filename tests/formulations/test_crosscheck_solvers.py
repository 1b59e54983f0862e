"""The cross-check's solver sets and time caps (issue 22, the newcomer trap).

By default each formulation is solved only by the solvers the registry says serve it
(``SOLVER_SERVES``: OSQP and SCS accept the LP ``lav-step`` but are left out of it); a solver
asked for by name is used on what it accepts, each solve capped; a capped or failed solve is
a row with its status and measured (finite) times, never NaN.  The reference for the capped
status is the solver's own iteration cap (``max_iter``), deterministic, against the time cap
the cross-check passes.
"""

import math

import cvxpy as cp
import numpy as np
import pytest

import formulations as F
import pmuse_opt
from pmuse_opt.cli import main
from pmuse_opt.solvers import Problem

STEPS = F.names("step")


def _case14():
    net = pmuse_opt.load_case("case14")
    ms = pmuse_opt.synthesize(net, pmuse_opt.solve_power_flow(net).V, "scada", pmu=[1])
    return net, ms, pmuse_opt.build_model(net, ms)


@pytest.fixture(scope="module")
def default_report():
    net, ms, model = _case14()
    return F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=2)


def _times(row):
    return (row.wall_time, row.solve_time, row.compile_time)


@pytest.mark.parametrize("name", STEPS)
def test_default_set_only_holds_solvers_that_serve_the_formulation(name):
    cls = F.get(name)
    default = cls.default_solvers()
    assert default, f"{name} has no default solver"
    assert set(default) <= set(cls.solvers())
    for s in default:
        assert cls.cone in F.SOLVER_SERVES[s] and cls.cone in F.SOLVER_CONES[s]
    for s in set(cls.solvers()) - set(default):
        assert cls.cone not in F.SOLVER_SERVES[s]


def test_first_order_solvers_are_left_out_of_the_lp():
    assert F.LavStep.cone == "LP"
    assert {"OSQP", "SCS"} <= set(F.LavStep.solvers())          # available on request
    assert not {"OSQP", "SCS"} & set(F.LavStep.default_solvers())
    installed = set(cp.installed_solvers())
    assert set(F.LavStep.default_solvers()) == {"CLARABEL", "HIGHS"} & installed


def test_every_solver_has_a_time_cap_setting():
    assert set(F.TIME_LIMIT_OPTION) == set(F.SOLVER_CONES) == set(F.SOLVER_SERVES)
    assert set(F.TIGHT_OPTIONS) == set(F.SOLVER_CONES)


def test_default_crosscheck_uses_the_default_sets_and_has_finite_times(default_report):
    rep = default_report
    expected = [(n, s) for n in STEPS for s in F.get(n).default_solvers()]
    assert rep.pairs() == expected
    assert len(rep.rows) == 2 * len(expected)
    for r in rep.rows:
        assert all(math.isfinite(t) and t >= 0 for t in _times(r)), r
        assert r.status == "optimal", r
    assert "nan" not in rep.render(per_iteration=True)


def test_lav_step_default_solvers_match_the_highs_twin(default_report):
    # the LP's optimal value against the native HiGHS twin (highspy, not cvxpy)
    for s in F.LavStep.default_solvers():
        assert default_report.max_rel("lav-step", s) <= 1e-8


def _lav_state():
    net, ms, model = _case14()
    prob = Problem(model, 1 / ms.sigma, net.flat_state(), ())
    return F.StepState.from_problem(prob, net.flat_state()[prob.free])


def test_a_capped_solve_raises_with_its_status_and_times():
    st = _lav_state()
    form = F.LavStep.for_state(st)
    with pytest.raises(F.FormulationError, match="user_limit") as err:
        form.solve(st, "OSQP", max_iter=25)           # OSQP's own iteration cap
    exc = err.value
    assert exc.status == "user_limit" and exc.solver == "OSQP" and exc.first_solve is True
    assert all(math.isfinite(t) and t >= 0 for t in (exc.wall_time, exc.solve_time,
                                                      exc.compile_time))
    # the failed solve compiled the problem: the next one is not a first solve
    res = form.solve(st, "CLARABEL")
    assert res.first_solve is True                     # another solver: its own problem
    with pytest.raises(F.FormulationError) as err:
        form.solve(st, "OSQP", max_iter=25)
    assert err.value.first_solve is False


def test_capped_crosscheck_rows_show_status_and_time():
    net, ms, model = _case14()
    rep = F.crosscheck(model, net.flat_state(), weights=1 / ms.sigma, iterations=2,
                       solvers=("OSQP",), names=["lav-step"], time_limit=1e-3)
    assert rep.pairs() == [("lav-step", "OSQP")]            # asked for by name: used
    capped = rep.select("lav-step", "OSQP")
    assert [r.status for r in capped] == ["user_limit"] * 2
    assert [r.first_solve for r in capped] == [True, False]
    for r in capped:
        assert math.isnan(r.rel_dev) and math.isnan(r.abs_dev)   # nothing accepted
        assert all(math.isfinite(t) and t >= 0 for t in _times(r))
    assert rep.max_rel("lav-step", "OSQP") == np.inf
    line = next(x for x in rep.render().splitlines() if x.startswith("lav-step      OSQP"))
    assert "user_limit x2" in line and "nan" not in line


@pytest.mark.parametrize("kw, match", [
    (dict(time_limit=0.0), "`time_limit`"),
    (dict(time_limit=-1.0), "`time_limit`"),
    (dict(time_limit=float("nan")), "`time_limit`"),
    (dict(time_limit="5"), "`time_limit`"),
    (dict(time_limit=True), "`time_limit`"),
    (dict(solvers=()), "`solvers`"),
    (dict(solvers=("CLARABEL", "clarabel")), "`solvers` lists a solver twice"),
])
def test_bad_solver_arguments_are_refused_before_work(kw, match):
    with pytest.raises(F.FormulationError, match=match):
        F.crosscheck_case("case14", (1,), iterations=1, **kw)


def test_cli_default_leaves_first_order_solvers_out_of_the_lp(capsys):
    assert main(["crosscheck", "case14", "--pmu", "1", "--iterations", "1"]) == 0
    out = capsys.readouterr().out
    lav = {line.split()[1] for line in out.splitlines() if line.startswith("lav-step")}
    assert lav == set(F.LavStep.default_solvers())
    assert "nan" not in out


def test_cli_explicit_solver_is_capped(capsys):
    assert main(["crosscheck", "case14", "--pmu", "1", "--iterations", "1", "--solvers",
                 "OSQP", "--time-limit", "0.001"]) == 0
    out = capsys.readouterr().out
    lav = [line for line in out.splitlines() if line.startswith("lav-step")]
    assert len(lav) == 1 and "OSQP" in lav[0] and "user_limit x1" in lav[0]
    assert "nan" not in out


def test_cli_refuses_a_negative_time_limit(capsys):
    assert main(["crosscheck", "case14", "--pmu", "1", "--iterations", "1",
                 "--time-limit", "-1"]) != 0
    assert "`time_limit`" in capsys.readouterr().err
