"""Review of the meter files (read_measurements): malformed CSV rows and misplaced cells.

References: hand computation from the case's base MVA (case30: 100 MVA), the documented
meaning of a blank cell (a blank `unit` is per unit), and the row and line each bad row
is on in the file written here.
"""

from __future__ import annotations

import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError
from pmuse_opt.measurement_files import read_measurements


@pytest.fixture(scope="module")
def case30():
    return po.load_case("case30")


def test_a_short_csv_row_is_refused_not_read_as_per_unit(tmp_path, case30):
    """A data row with a cell left out: pandas fills the missing `unit` with a blank, which
    is per unit, so 18.3 MW was read as 18.3 p.u. (1830 MW) without a word."""
    head = "kind,bus,value,sigma,unit\np_inj,2,21.7,1,MW\n"
    blank = tmp_path / "blank.csv"          # an empty cell: per unit, as documented
    blank.write_text(head + "p_inj,3,0.183,0.01,\n")
    ms = read_measurements(blank, case30)
    assert ms.value.tolist() == [21.7 / 100, 0.183]
    short = tmp_path / "short.csv"
    short.write_text(head + "p_inj,3,18.3,1\n")
    with pytest.raises(MeasurementError, match=r"row 1 of short\.csv \(line 3\) has 4 cells, "
                                               r"the header 5"):
        read_measurements(short, case30)


@pytest.mark.parametrize("body", ["p_inj,2,21.7,1,MW,\np_inj,3,-2.4,1,MW,\n",
                                  "p_inj,2,21.7,1,MW,\np_inj,3,-2.4,1,MW\n"])
def test_a_comma_at_the_end_of_the_data_lines_is_named(tmp_path, body, case30):
    """Data rows with one cell more than the header: pandas takes the first column for an
    index and shifts every cell one column left; the error named a `kind` of '2' (the bus
    column)."""
    path = tmp_path / "m.csv"
    path.write_text("kind,bus,value,sigma,unit\n" + body)
    with pytest.raises(MeasurementError, match=r"row 0 of m\.csv \(line 2\) has 6 cells, the "
                                               r"header 5: a comma at the end"):
        read_measurements(path, case30)


def test_a_bus_meter_with_a_circuit_is_refused(case30):
    """`circuit` belongs to branch meters, as `from_bus`, `side` and `branch` do (those were
    refused on a bus meter, the circuit was dropped)."""
    frame = pd.DataFrame([dict(kind="p_inj", bus=2, circuit=2, value=21.7, sigma=1.0,
                               unit="MW")])
    with pytest.raises(MeasurementError, match=r"row 0 \(p_inj\): a bus meter takes `bus`, "
                                               r"not `circuit`"):
        read_measurements(frame, case30)
    ms = read_measurements(frame.drop(columns=["circuit"]), case30)
    assert ms.value.tolist() == [21.7 / 100]


def test_a_header_ending_in_a_comma_or_a_title_line_is_named_not_the_data_row(tmp_path,
                                                                              case30):
    """The cell count check blamed the data rows: under a header ending in a comma (an
    unnamed 6th column) 'row 0 has 5 cells, the header 6: a cell left out', and under a
    title line ('# meters', one cell) 'row 0 has 5 cells, the header 1: a comma at the end
    of the line?'; before that check both were refused naming the header's cell."""
    body = "p_inj,2,21.7,1,MW\np_inj,3,-2.4,1,MW\n"
    path = tmp_path / "m.csv"
    path.write_text("kind,bus,value,sigma,unit,\n" + body)
    with pytest.raises(MeasurementError, match=r"the header of m\.csv \(line 1\) ends in a "
                                               r"comma .*row 0 \(line 2\) has 5 cells"):
        read_measurements(path, case30)
    path.write_text("# meters\nkind,bus,value,sigma,unit\n" + body)
    with pytest.raises(MeasurementError, match=r"unknown column\(s\) \['# meters'\]"):
        read_measurements(path, case30)


def test_csv_dialects_the_docs_allow_read_the_same_values(tmp_path, case30):
    """A UTF-8 byte-order mark, CRLF line ends, blank lines, quoted names and cells (a
    quoted cell with a line break is one cell, its next row on the line after), blanks after
    the commas: each file reads as 21.7 MW and -2.4 MW on 100 MVA (by hand)."""
    plain = "kind,bus,value,sigma,unit\np_inj,2,21.7,1,MW\np_inj,3,-2.4,1,MW\n"
    texts = {"bom": "\ufeff" + plain, "crlf": plain.replace("\n", "\r\n"),
             "blank": plain.replace("MW\n", "MW\n\n  \n"),
             "quoted": '"kind","bus","value","sigma","unit"\n"p_inj",2,21.7,1,"MW"\n'
                       '"p_inj",3,-2.4,1, "MW"\n',
             "spaces": plain.replace(",", ", ")}
    for name, text in texts.items():
        path = tmp_path / f"{name}.csv"
        path.write_bytes(text.encode("utf-8"))
        ms = read_measurements(path, case30)
        assert ms.value.tolist() == [21.7 / 100, -2.4 / 100], name
    path = tmp_path / "multiline.csv"
    path.write_text('kind,bus,value,sigma,unit\np_inj,2,21.7,1,"M\nW"\np_inj,3,-2.4,1\n')
    with pytest.raises(MeasurementError, match=r"row 1 of multiline\.csv \(line 4\) has 4"):
        read_measurements(path, case30)
