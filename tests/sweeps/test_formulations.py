"""Formulation cross-checks in a sweep: the recorded deviation of every (run, formulation)
row equals a direct ``formulations.crosscheck`` on the same measurements, the spec
validates the formulation names and the solver, a failing formulation is recorded without
stopping the sweep, and ``sweep-report`` tabulates the max over the runs."""

from __future__ import annotations

import json
import zlib

import numpy as np
import pytest

import formulations
import pmuse_opt as po
from pmuse_opt import SweepError
from pmuse_opt.sweeps import load_spec, read_rows, run_sweep, sweep_report

SPEC = {"name": "forms", "cases": ["case14"], "sigmas": [0.01], "seeds": 2,
        "placements": [{"name": "scada"}, {"name": "pmu", "pmu": [2, 6, 9]}],
        "formulations": ["trust-region", "tikhonov", "eq5-literal"],
        "formulation": {"solver": "clarabel", "iterations": 2}}


def _direct(row):
    """The cross-check rebuilt outside the sweep: the measurements from the documented
    noise seed ``[seed, crc32(noise_key)]`` (docs/sweeps.md), the model, the flat start,
    and the slack angle fixed only without a PMU phasor (as ``estimate`` does)."""
    net = po.load_case(row.case)
    V = po.solve_power_flow(net).V
    pmu = json.loads(row.placement_spec)["pmu"]
    noise_key = json.dumps([row.case, row.placement_spec, repr(row.sigma), row.gross_spec,
                            int(row.seed), False])
    rng = np.random.default_rng([int(row.seed), zlib.crc32(noise_key.encode())])
    ms = po.synthesize(net, V, "scada", pmu=pmu or None, sigma=row.sigma, rng=rng)
    fixed = [] if ms.has_phasor else [net.n_bus + net.slack_index]
    return formulations.crosscheck(po.build_model(net, ms), net.flat_state(),
                                   weights=1 / ms.sigma, iterations=2, solvers=("CLARABEL",),
                                   names=(row.formulation,), fixed=fixed)


def test_rows_equal_direct_crosscheck(tmp_path):
    spec = load_spec(SPEC)
    assert len(spec) == 12 and spec.formulation_solver == "CLARABEL"
    s = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (s.ran, s.errors) == (12, 0)
    df = read_rows(tmp_path).to_pandas()
    assert sorted(df.groupby("formulation").size().items()) == [
        ("eq5-literal", 4), ("tikhonov", 4), ("trust-region", 4)]
    # the deviations are solver-rounding figures (1e-14 .. 1e-8) and two identical direct
    # calls differ by a part of them (formulations.crosscheck is not bit-reproducible: up
    # to 1e-3 of them with one set of wheels, 1.6e-2 of a 2.2e-13 figure with numpy 2.4.6
    # and Clarabel 0.11.1): the row and the direct call must give the same rounding level
    # (within a factor 2), the closed-form step norm pins the data and the formulation to
    # 1e-9
    for row in df.itertuples():
        rep = _direct(row)
        steps = rep.select(row.formulation, "CLARABEL")
        assert len(steps) == 2 and row.formulation_status == json.dumps(
            rep.statuses(row.formulation, "CLARABEL"))
        np.testing.assert_allclose(row.formulation_step_norm,
                                   max(r.step_norm for r in steps), rtol=1e-9)
        for got, want in ((row.formulation_rel_dev, rep.max_rel(row.formulation, "CLARABEL")),
                          (row.formulation_abs_dev, rep.max_abs(row.formulation, "CLARABEL"))):
            assert want < 1e-7 and 0.5 <= got / want <= 2.0, (row.formulation, got, want)
        assert row.formulation_iterations == 2 and row.formulation_error is None
    # the same estimate is repeated per formulation: the report counts it once
    rep = sweep_report(tmp_path, write=False)
    assert list(rep.table.runs) == [2, 2]
    t = rep.formulations.set_index("formulation")
    for name, g in df.groupby("formulation"):
        assert t.loc[name, "max_rel_dev"] == g.formulation_rel_dev.max()
        assert t.loc[name, "runs"] == 4 and t.loc[name, "errors"] == 0
    assert "Formulation cross-checks" in rep.markdown
    # resume: nothing re-run, and adding a formulation runs only the new rows
    again = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (again.ran, again.skipped) == (0, 12)


def test_failing_formulation_is_recorded(tmp_path, monkeypatch):
    from pmuse_opt.sweeps import run as run_module

    def broken(run, net, ms):
        if run.formulation == "tikhonov":
            raise formulations.FormulationError("solver refused")
        return real(run, net, ms)

    real = run_module.formulation_crosscheck
    monkeypatch.setattr(run_module, "formulation_crosscheck", broken)
    spec = SPEC | {"seeds": 1, "placements": [{"name": "scada"}],
                   "formulations": ["tikhonov", "trust-region"],
                   "formulation": {"iterations": 1}}
    s = run_sweep(spec, tmp_path, workers=0, progress=False)
    assert (s.ran, s.errors) == (2, 0)  # the estimates succeeded
    df = read_rows(tmp_path).to_pandas().set_index("formulation")
    assert df.loc["tikhonov", "formulation_status"] == "error"
    assert "solver refused" in df.loc["tikhonov", "formulation_error"]
    assert np.isnan(df.loc["tikhonov", "formulation_rel_dev"])
    assert df.loc["trust-region", "formulation_status"] == '{"optimal": 1}'
    rep = sweep_report(tmp_path, write=False)
    assert rep.formulations.set_index("formulation").loc["tikhonov", "errors"] == 1
    assert "solver refused" in rep.markdown


@pytest.mark.parametrize("change, key", [
    ({"formulations": ["tikhonov", "nope"]}, r"`formulations\[1\]`"),
    ({"formulations": ["shor-sdp"]}, r"`formulations\[0\]`"),
    ({"formulation": {"solver": "NOT-A-SOLVER"}}, "`formulation.solver`"),
    ({"formulation": {"iterations": 1.5}}, "`formulation.iterations`"),
])
def test_invalid_formulation_names_the_key(change, key):
    with pytest.raises(SweepError, match=key):
        load_spec(SPEC | change)


def test_solver_must_support_every_formulation():
    # OSQP takes QPs only: the cone of each formulation decides (the registry's solvers()).
    for name in formulations.names("step"):
        ok = formulations.get(name).solvers()
        for solver in ("CLARABEL", "OSQP", "SCS"):
            spec = SPEC | {"formulations": [name], "formulation": {"solver": solver}}
            if solver in ok:
                assert load_spec(spec).formulation_solver == solver
            else:
                with pytest.raises(SweepError, match=f"`formulation.solver`.*{name}"):
                    load_spec(spec)


def test_example_spec():
    spec = load_spec("examples/experiments/formulations.toml")
    assert spec.cases == ("case14", "case30") and len(spec.seeds) == 3
    assert spec.formulations == ("trust-region", "tikhonov", "eq5-literal")
    assert len(spec) == 18
