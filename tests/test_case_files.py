"""MATPOWER .m files as users write them: comments, MATLAB syntax, and code after the tables.

The reference is pypower's own case9 (``pypower.api.case9``) and its ``makeYbus``: the
file variants below are case9 written out as text, and each must load to that network --
or be refused with a CaseError naming the line, where MATPOWER would run code that the
parser does not.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import pmuse_opt as po

pypower_api = pytest.importorskip("pypower.api")
from pypower.makeYbus import makeYbus  # noqa: E402


def _fmt(v):
    v = float(v)
    return str(int(v)) if v == int(v) else repr(v)


def _case9_text(name="c9", sep="\t"):
    ppc = pypower_api.case9()
    lines = [f"function mpc = {name}", "%% MATPOWER Case Format : Version 2",
             "mpc.version = '2';", "mpc.baseMVA = 100;", ""]
    for t in ("bus", "gen", "branch"):
        lines.append(f"mpc.{t} = [")
        lines += [sep + sep.join(_fmt(v) for v in row) + ";" for row in ppc[t]]
        lines += ["];", ""]
    return "\n".join(lines) + "\n"


def _reference_ybus():
    ppc = pypower_api.case9()  # buses 1..9 in order: external = internal + 1
    bus = ppc["bus"].astype(float)
    branch = ppc["branch"].astype(float)
    bus[:, 0] -= 1
    branch[:, :2] -= 1
    return makeYbus(ppc["baseMVA"], bus, branch)[0].toarray()


def _load(tmp_path, text, name="c9"):
    path = tmp_path / f"{name}.m"
    path.write_text(text)
    return po.load_case(str(path))


def _branch_rows(text):
    lines = text.split("\n")
    start = lines.index("mpc.branch = [") + 1
    return lines, start


def _variants():
    base = _case9_text()
    lines, b = _branch_rows(base)

    def edit(f):
        new = list(lines)
        f(new)
        return "\n".join(new)

    def bracket_comment(L):  # '];' in a trailing comment ended the table (8 branches)
        L[b + 7] += "\t% data from [3];"

    def two_rows(L):
        L[b] = L[b] + " " + L[b + 1].strip()
        del L[b + 1]

    def continuation(L):
        cells = L[b].split("\t")
        L[b] = "\t".join(cells[:6]) + " ... r, x, b and ratings\n\t" + "\t".join(cells[6:])

    def commas(L):
        L[b + 2] = L[b + 2].strip().replace("\t", ", ")

    return {
        "comment lines": base.replace("mpc.branch = [\n", "mpc.branch = [\n% lines\n  %% more\n"),
        "bracket in a comment": edit(bracket_comment),
        "block comment with a row": base.replace(
            "mpc.branch = [\n", "mpc.branch = [\n%{\n\t1\t2\t0\t0.1\t0\t0\t0\t0\t0\t0\t1\t-360\t360;\n%}\n"),
        "two rows on a line": edit(two_rows),
        "continuation": edit(continuation),
        "commas": edit(commas),
        "function [mpc]": base.replace("function mpc = c9", "function [mpc] = c9"),
        "function c9()": base.replace("function mpc = c9", "function mpc = c9()"),
        "crlf": base.replace("\n", "\r\n"),
        # '...' and '%' inside a string are text, not a continuation or a comment (the
        # string's '...' joined the next line: the names' table lost a row)
        "strings with ... and %": base + "\nmpc.bus_name = {\n" + "".join(
            f"\t'Bus {i}{' ... HV' if i == 3 else ' 100%' if i == 4 else ''}';\n"
            for i in range(1, 10)) + "};\n",
        # a transposed table that is not read (MATLAB's ]'), here the generator costs
        "transposed gencost": base + "\nmpc.gencost = [\n\t2\t2\t2\n\t0\t0\t0\n"
                                     "\t0\t0\t0\n\t3\t3\t3\n\t0.11\t0.085\t0.1225\n"
                                     "\t5\t1.2\t1\n\t150\t600\t335\n]';\n",
        # an empty table that is not read ("max() arg is an empty sequence" from the parser)
        "empty dcline": base + "\nmpc.dcline = [];\nmpc.areas = [\n];\n",
        # a byte-order mark (Windows editors write one) before the function line
        "byte-order mark": "\ufeff" + base,
        # a cell array on one line, as MATLAB reads it (the parser took it for one name)
        "one-line bus_name": base + "\nmpc.bus_name = {" + "; ".join(
            f"'Bus {i}'" for i in range(1, 10)) + "};\n",
        "unread column edited": base + "\n[GEN_BUS, PG, QG, QMAX, QMIN, VG, MBASE, GEN_STATUS, "
                                       "PMAX, PMIN] = idx_gen;\nfixed = 0;\nif fixed\n"
                                       "    mpc.gen(:, [PMAX, QMAX]) = 0;\nend\n",
    }


@pytest.mark.parametrize("variant", list(_variants()))
def test_matlab_syntax_loads_the_network_matpower_loads(tmp_path, variant):
    net = _load(tmp_path, _variants()[variant])
    assert net.n_bus == 9 and net.n_branch == 9
    np.testing.assert_array_equal(net.bus_ids, np.arange(1, 10))
    np.testing.assert_allclose(net.Ybus.toarray(), _reference_ybus(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("extra, match", [
    ("mpc.bus(5, 3) = 200;", r"line \d+ .* changes `mpc.bus` after its table: 'mpc.bus\(5, 3\)"),
    ("mpc.branch(end+1, :) = [1 5 0 0.1 0 0 0 0 0 0 1 -360 360];", r"changes `mpc.branch`"),
    ("Vbase = mpc.bus(1, 10) * 1e3; Sbase = mpc.baseMVA * 1e6;\n"
     "mpc.branch(:, [BR_R BR_X]) = mpc.branch(:, [BR_R BR_X]) / (Vbase^2 / Sbase);",
     r"changes `mpc.branch`"),
    ("mpc.baseMVA = 200;", r"assigns `mpc.baseMVA` again \(first on line 4\)"),
    ("mpc = scale_load(2, mpc);", r"assigns `mpc` itself"),
    # writes that do not start their line, or not by a plain field name, were left out
    ("for i = 1:3, mpc.bus(i, 3) = 0; end", r"changes `mpc.bus` after its table"),
    ("if true, mpc.gen(1, 2) = 0; end", r"changes `mpc.gen` after its table"),
    ("x = 1; mpc.branch(2, 4) = 1;", r"changes `mpc.branch` after its table"),
    ("mpc.baseMVA(1) = 10;", r"changes `mpc.baseMVA` after its table"),
    ("mpc.('baseMVA') = 10;", r"assigns a field of `mpc` by a computed name"),
    ("if true, mpc.baseMVA = 10; end", r"assigns `mpc.baseMVA` inside other code"),
    ("[mpc.bus] = deal(zeros(9, 13));", r"assigns `mpc` itself"),
])
def test_code_that_changes_the_tables_is_refused(tmp_path, extra, match):
    with pytest.raises(po.CaseError, match=match):
        _load(tmp_path, _case9_text() + "\n" + extra + "\n")


def test_code_after_a_tables_closing_bracket_is_refused(tmp_path):
    # a write of a read column on the table's closing line: MATPOWER runs it
    text = _case9_text()
    i = text.index("];", text.index("mpc.branch = ["))
    text = text[:i] + "]; mpc.branch(2, 4) = 1;" + text[i + 2:]
    with pytest.raises(po.CaseError, match=r"has code after the closing '\]' of a table"):
        _load(tmp_path, text)


@pytest.mark.parametrize("table", ["bus", "gen", "branch"])
def test_a_short_row_is_named_by_table_line_and_row(tmp_path, table):
    """MATLAB refuses a ragged matrix (vertical dimensions mismatch); the parser's own
    message ("inhomogeneous shape") named no table, line or row."""
    lines = _case9_text().split("\n")
    first = lines.index(f"mpc.{table} = [") + 1
    lines[first + 1] = lines[first + 1].rsplit("\t", 1)[0] + ";"   # row 2 loses its last value
    width = len(pypower_api.case9()[table][0])
    with pytest.raises(po.CaseError, match=rf"line {first + 2} of .*: row 2 of `mpc.{table}` "
                                           rf"has {width - 1} values where its first row has "
                                           rf"{width}"):
        _load(tmp_path, "\n".join(lines))


@pytest.mark.parametrize("table, old, new, entry", [
    ("branch", "\t0.085\t", "\tO.085\t", "O.085"),       # a letter O for a zero
    ("branch", "\t0.085\t", "\t0.0.085\t", "0.0.085"),
    ("gen", "\t-300\t", "\t- 300\t", "-"),               # MATLAB: 300 - 300, one value
    ("bus", "\t1.1\t", "\t1.1*2\t", "1.1*2"),
])
def test_an_entry_that_is_not_a_number_is_named_by_its_line(tmp_path, table, old, new,
                                                             entry):
    """The parser turned such a table into strings, and the message named row 0 column 0
    and its valid entry ('1')."""
    lines = _case9_text().split("\n")
    first = lines.index(f"mpc.{table} = [") + 1
    k = next(k for k in range(first, len(lines)) if old in lines[k])
    lines[k] = lines[k].replace(old, new, 1)
    with pytest.raises(po.CaseError, match=rf"line {k + 1} of .*: row {k - first + 1} of "
                                           rf"`mpc.{table}` has '{re.escape(entry)}', which "
                                           "is not a number"):
        _load(tmp_path, "\n".join(lines))


@pytest.mark.parametrize("table", ["bus", "gen", "branch"])
def test_a_missing_empty_or_cell_table_is_named(tmp_path, table):
    """The parser's messages were "'CaseFrames' object has no attribute 'gen'" and "max()
    arg is an empty sequence"."""
    text = _case9_text()
    i = text.index(f"mpc.{table} = [")
    j = text.index("];", i) + 2
    with pytest.raises(po.CaseError, match=rf"c9\.m' has no `mpc.{table}` table$"):
        _load(tmp_path, text[:i] + text[j:])
    line = text[:i].count("\n") + 1
    with pytest.raises(po.CaseError, match=rf"line {line + 1} of .*: `mpc.{table}` has no rows"):
        _load(tmp_path, text[:i] + f"mpc.{table} = [\n];" + text[j:])
    with pytest.raises(po.CaseError, match=rf"line {line} of .* assigns `mpc.{table}` a cell "
                                           r"array \{\.\.\.\}, not a matrix"):
        _load(tmp_path, text[:i] + f"mpc.{table} = {{" + text[i + len(table) + 8:j - 2] + "};"
              + text[j:])


def test_expression_base_is_refused(tmp_path):
    with pytest.raises(po.CaseError, match=r"line 4 .* `mpc.baseMVA` an expression"):
        _load(tmp_path, _case9_text().replace("mpc.baseMVA = 100;", "mpc.baseMVA = 50/3;"))


@pytest.mark.parametrize("name, line", [("case33bw", 122), ("case69", 209), ("case15nbr", 77)])
def test_shipped_cases_that_convert_units_in_code_are_refused(name, line):
    # they give R, X in ohms and loads in kW and convert them in MATLAB after the tables;
    # read literally, case33bw's power flow did not converge (MATPOWER's: min |V| 0.9131)
    with pytest.raises(po.CaseError, match=rf"line {line} of .*{name}\.m' changes `mpc\."):
        po.load_case(name)


def test_an_isolated_bus_may_have_vm_zero_and_basemva_may_be_a_loadmat_array():
    # type-4 buses are dropped, so their VM is not read (pypower accepts 0 there); and
    # scipy.io.loadmat gives baseMVA as array([[100.]])
    ppc = pypower_api.case9()
    ppc["bus"] = np.vstack([ppc["bus"], [10, 4, 0, 0, 0, 0, 1, 0.0, 0, 345, 1, 1.1, 0.9]])
    ppc["baseMVA"] = np.array([[100.0]])
    net = po.load_case(ppc)
    assert net.n_bus == 9 and net.base_mva == 100.0
    np.testing.assert_allclose(net.Ybus.toarray(), _reference_ybus(), rtol=0, atol=1e-12)


def test_a_failed_factorization_in_the_power_flow_is_a_power_flow_error(monkeypatch):
    # SuperLU's RuntimeError (seen on case8387pegase with a thousandth of its loads)
    import pypower.runpf

    def fail(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(pypower.runpf, "runpf", fail)
    with pytest.raises(po.PowerFlowError, match="could not be factorized"):
        po.solve_power_flow(po.load_case("case9"))


def test_two_islands_without_pmus_say_why_they_are_unobservable():
    # two copies of case9 side by side, each with its own reference bus: the power flow
    # solves both, but SCADA fixes one angle only; the error says the network is islands
    a, b = pypower_api.case9(), pypower_api.case9()
    for key in ("bus", "gen", "branch"):
        b[key] = b[key].copy()
    b["bus"][:, 0] += 100
    b["gen"][:, 0] += 100
    b["branch"][:, :2] += 100
    ppc = {"baseMVA": 100.0, **{k: np.vstack([a[k], b[k]]) for k in ("bus", "gen", "branch")}}
    net = po.load_case(ppc)
    pf = po.solve_power_flow(net)
    ms = po.synthesize(net, pf.V, "scada")
    with pytest.raises(po.NotObservableError, match="the network is 2 islands, 0 of them "
                                                    "with a PMU voltage phasor"):
        po.estimate(net, ms)
    both = po.synthesize(net, pf.V, "scada", pmu=[1, 101])
    np.testing.assert_allclose(po.estimate(net, both).V, pf.V, rtol=0, atol=1e-8)
