"""The `pmuse` command line."""

import subprocess
import sys

import pytest

from pmuse_opt.cli import main


def test_estimate_prints_table_and_summary(capsys):
    rc = main(["estimate", "case14", "--pmu", "1,6", "--sigma", "0", "--rows", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "method      curvilinear" in out and "... 11 more buses" in out
    err = float(out.split("max |dV|")[1].split()[0])
    assert err < 1e-8   # exact data: the estimate is the power-flow state


def test_bad_case_is_a_clean_error(capsys):
    assert main(["estimate", "case31"]) == 2
    assert "no case named 'case31'" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["estimate", "crosscheck", "reproduce"])
def test_every_command_has_help(cmd):
    proc = subprocess.run([sys.executable, "-m", "pmuse_opt.cli", cmd, "--help"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "usage: pmuse " + cmd in proc.stdout


def test_crosscheck_table(capsys):
    assert main(["crosscheck", "case14", "--pmu", "1", "--iterations", "2"]) == 0
    out = capsys.readouterr().out
    assert "trust-region" in out and "eq5-literal" in out
    rows = [line.split() for line in out.splitlines() if line.startswith("tikhonov")]
    assert {r[1] for r in rows} >= {"CLARABEL", "OSQP"}
    # columns: formulation, solver, max abs dev, max rel dev: the QP matches (8) closely
    assert all(float(r[3]) < 1e-8 for r in rows if r[1] in ("CLARABEL", "OSQP"))
