"""The documentation pages point at what exists, and a meter file's column errors name the
file (or the DataFrame) the columns came from.

References: the repository's file tree (every script of ``benchmarks/``, every relative link
of the pages) and the name of the file the test writes.
"""

from __future__ import annotations

import pathlib
import re

import pandas as pd
import pytest

import pmuse_opt as po
from pmuse_opt.errors import MeasurementError

ROOT = pathlib.Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "benchmarks" / "BENCHMARKS.md",
         *sorted((ROOT / "docs").glob("*.md"))]


def test_benchmarks_page_lists_every_script():
    """benchmarks/BENCHMARKS.md says it lists the scripts (and docs/performance.md that it
    lists every one): weight_spread.py, which docs/factorization.md cites, was missing."""
    text = (ROOT / "benchmarks" / "BENCHMARKS.md").read_text(encoding="utf-8")
    scripts = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py"))
    missing = [s for s in scripts if f"`{s}`" not in text]
    assert not missing, missing


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_of_the_pages_resolve(page):
    text = page.read_text(encoding="utf-8")
    targets = [t for t in re.findall(r"\]\(([^)\s#]+)", text) if "://" not in t]
    broken = [t for t in targets if not (page.parent / t).exists()]
    assert not broken, broken


def test_column_errors_name_the_file_or_the_dataframe(tmp_path):
    """An unknown or repeated column was reported "in `source`", the argument's name, which
    is also a column of the schema; the error names the file, or the DataFrame."""
    net = po.load_case("case14")
    frame = pd.DataFrame([dict(kind="p_inj", bus=1, value=0.1, sigma=0.01, Unit="pu")])
    with pytest.raises(MeasurementError) as err:
        po.read_measurements(frame, net)
    assert "['Unit'] in the DataFrame" in str(err.value)
    assert "`source`" not in str(err.value)
    path = tmp_path / "my_meters.csv"
    frame.to_csv(path, index=False)
    with pytest.raises(MeasurementError) as err:
        po.read_measurements(path, net)
    assert "['Unit'] in my_meters.csv" in str(err.value)
    path.write_text("kind,bus,value,value,sigma\np_inj,1,0.1,0.1,0.01\n", encoding="utf-8")
    with pytest.raises(MeasurementError) as err:
        po.read_measurements(path, net)
    assert "column `value` appears more than once in my_meters.csv" in str(err.value)
