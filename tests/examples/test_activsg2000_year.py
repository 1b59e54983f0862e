"""examples/activsg2000_year.py: the year's change table, the hourly truth and two days
estimated as one series against it."""

import os
import re

import numpy as np
import pytest

import pmuse_opt as po
from examples import activsg2000_year as ay
from pmuse_opt.errors import CaseError

DAYS = 2  # 48 hours: the test's share of the year (the benchmark and __main__ run all)


@pytest.fixture(scope="module")
def net():
    return po.load_case(ay.CASE)


@pytest.fixture(scope="module")
def loads(net):
    return ay.read_area_loads(net=net)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("activsg2000_cache"))


@pytest.fixture(scope="module")
def year(net, loads, cache):
    return ay.run(days=DAYS, cache_dir=cache, net=net, loads=loads)


# ------------------------------------------------------------------ the change table
def test_table_has_the_hours_of_2016_and_the_areas_of_the_bus_table(loads):
    from matpowercaseframes import CaseFrames

    # independent facts: 2016 is a leap year (366 days); the case's bus table read by
    # another MATPOWER reader (matpowercaseframes) has 8 areas
    assert loads.hours == 8784 == 366 * 24
    bus = CaseFrames(os.path.join(os.path.dirname(ay.scenario_path()),
                                  "case_ACTIVSg2000.m")).bus
    areas = np.unique(bus["BUS_AREA"].to_numpy().astype(int))
    assert areas.size == 8
    np.testing.assert_array_equal(loads.areas, areas)
    assert loads.mw.shape == (8784, 8)


def test_table_values_against_the_file_text(loads):
    # a second reading of the text: every line mentioning CT_TAREALOAD, its last number
    with open(ay.scenario_path()) as fh:
        rows = [ln.split() for ln in fh if "CT_TAREALOAD" in ln and not ln.lstrip().startswith("%")]
    assert len(rows) == 8784 * 8
    hour = np.array([int(r[0]) for r in rows])
    area = np.array([int(r[3]) for r in rows])
    mw = np.array([float(r[6].rstrip(";")) for r in rows])
    np.testing.assert_array_equal(loads.mw[hour - 1, area - 1], mw)
    # the file's first rows (hour 1) as printed
    np.testing.assert_allclose(loads.mw[0], [946.9, 806.8, 940.1, 3318.7, 10047.2, 5441.9,
                                             8258.4, 1467.9])


def _excerpt(tmp_path, lines, name="s.m"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return str(p)


@pytest.fixture(scope="module")
def text():
    with open(ay.scenario_path()) as fh:
        return fh.read().splitlines()


def _small(text, hours=3):
    """The file's header and its first ``hours`` hours, closed."""
    start = next(k for k, s in enumerate(text) if s.startswith("chgtab = ["))
    return text[:start + 1] + text[start + 1:start + 1 + 8 * hours] + ["];"]


def test_a_row_cut_from_the_year_is_refused(text, tmp_path, net):
    start = next(k for k, s in enumerate(text) if s.startswith("chgtab = ["))
    cut = text[:start + 1 + 100] + text[start + 2 + 100:]  # hour 13, area 5 removed
    with pytest.raises(CaseError, match=r"hour 13 has no row for area 5"):
        ay.read_area_loads(_excerpt(tmp_path, cut), net=net)


@pytest.mark.parametrize("damage, message", [
    (lambda L: L[:-1], r"not closed by '\];'"),                         # truncated file
    (lambda L: L[:-2] + [L[-2][:L[-2].rindex("\t")]] + L[-1:],           # half a row
     r"line \d+: a row of the change table must end with ';'"),
    (lambda L: L[:-2] + [L[-2].replace("CT_REP", "CT_REL")] + L[-1:],    # another change
     r"field 6 must be CT_REP .* got 'CT_REL'"),
    (lambda L: L[:-2] + [re.sub(r"[0-9.]+;$", "1e999;", L[-2])] + L[-1:],  # not finite
     r"must be a finite number of MW"),
    (lambda L: L[:-2] + [L[-2].replace("CT_REP\t", "CT_REP\tpi*")] + L[-1:],  # an expression
     r"field 7 must be a decimal number; got 'pi\*"),
    (lambda L: L[:-2] + [re.sub(r"CT_TAREALOAD\t8", "CT_TAREALOAD\t9", L[-2])] + L[-1:],
     r"area 9 .* is not an area of case_ACTIVSg2000's bus table"),
    (lambda L: [s for s in L if not s.startswith("chgtab")], r"no line 'chgtab = \['"),
])
def test_damaged_tables_raise_case_error(text, tmp_path, net, damage, message):
    small = _small(text)
    assert ay.read_area_loads(_excerpt(tmp_path, small), net=net, hours=3).hours == 3
    with pytest.raises(CaseError, match=message):
        ay.read_area_loads(_excerpt(tmp_path, damage(small)), net=net, hours=None)


def test_a_table_of_the_wrong_length_and_bad_arguments(text, tmp_path, net):
    path = _excerpt(tmp_path, _small(text))
    with pytest.raises(CaseError, match=r"expected 8784 hours .* the table has 3"):
        ay.read_area_loads(path, net=net)
    with pytest.raises(CaseError, match=r"`path` .* cannot be read"):
        ay.read_area_loads(str(tmp_path / "missing.m"), net=net)
    with pytest.raises(CaseError, match=r"`hours` must be a positive integer"):
        ay.read_area_loads(path, net=net, hours=0)


# ------------------------------------------------------------------ one hour's point
def test_hour_injections_follow_the_rule(net, loads):
    bus, gen = net.ppc["bus"], net.ppc["gen"]
    h = int(loads.total_mw.argmin())  # the lightest hour of the year
    pd_qd, pg = ay.hour_injections(net, loads, h)
    for k, a in enumerate(loads.areas):
        np.testing.assert_allclose(pd_qd[bus[:, 6] == a, 0].sum(), loads.mw[h, k], rtol=1e-12)
    np.testing.assert_array_equal(pd_qd[:, 1], bus[:, 3])  # CT_LOAD_ALL_P: real only
    on = gen[:, 7] > 0
    ratio = loads.mw[h].sum() / bus[:, 2].sum()
    np.testing.assert_allclose(pg[on], gen[on, 1] * ratio, rtol=1e-12)
    pf_rule = ay.hour_injections(net, loads, h, reactive="power-factor")[0]
    np.testing.assert_allclose(pf_rule[:, 1] * bus[:, 2], pf_rule[:, 0] * bus[:, 3],
                               rtol=1e-12, atol=1e-9)  # Qd/Pd of the case at every bus
    with pytest.raises(CaseError, match=r"`hour` must be an integer in \[0, 8784\)"):
        ay.hour_injections(net, loads, 8784)


def test_truth_balances_the_hours_loads(net, loads, cache, year):
    """``S = V conj(Ybus V)`` of the truth against the hour's loads and generation:
    ``-(Pd + jQd)`` at the buses without an in-service generator, ``Pg - Pd`` at the
    generator buses other than the slack (the power-flow tolerance is 1e-10 p.u.)."""
    bus, gen = net.ppc["bus"], net.ppc["gen"]
    on = gen[:, 7] > 0
    pos = net.bus_positions(bus[:, 0].astype(int))
    gpos = net.bus_positions(gen[on, 0].astype(int))
    load_only = np.setdiff1d(pos, gpos)
    pv = np.setdiff1d(gpos, [net.slack_index])
    for h in (0, 13, 47):
        pd_qd, pg = ay.hour_injections(net, loads, h)
        V = year.V_true[h]
        S = V * np.conj(net.Ybus @ V)
        Sd = np.zeros(net.n_bus, dtype=complex)
        Sd[pos] = (pd_qd[:, 0] + 1j * pd_qd[:, 1]) / net.base_mva
        Pg = np.bincount(gpos, weights=pg[on], minlength=net.n_bus) / net.base_mva
        np.testing.assert_allclose(S[load_only], -Sd[load_only], atol=1e-8)
        np.testing.assert_allclose(S[pv].real, Pg[pv] - Sd[pv].real, atol=1e-8)


def test_truths_come_from_the_cache_the_second_time(net, loads, cache, year):
    again = ay.truths(net, loads, np.arange(24, 48), cache_dir=cache)
    assert again.cache_hits == 1 and again.computed_seconds == 0.0
    np.testing.assert_array_equal(again.V, year.V_true[24:48])  # the bytes stored


def test_hour_values_draw_what_synthesize_draws(net, year):
    layout = po.synthesize(net, year.V_true[0], "scada", pmu=year.pmus, sigma=ay.SIGMA, rng=1)
    got = ay.hour_values(net, layout, year.V_true[5], ay._rng(0, 5))
    ref = po.synthesize(net, year.V_true[5], "scada", pmu=year.pmus, sigma=ay.SIGMA,
                        rng=ay._rng(0, 5))
    np.testing.assert_allclose(got, ref.value, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ the estimates
def test_every_hour_is_estimated_with_success(year):
    assert year.hours.size == 24 * DAYS and year.skipped.size == 0
    assert year.all_success
    assert year.time[0] == np.datetime64("2016-01-01T00") and year.time[-1] == np.datetime64(
        "2016-01-02T23")
    assert year.pmus.size == 512  # Xu-Abur without zero injections (HiGHS: optimal)


def test_estimates_against_the_truth_within_the_crlb(net, year):
    """Errors normalised by the Cramér–Rao bound at the first hour's truth (its standard
    deviations change by < 2 % over these hours): none beyond 6 (over 96 000 magnitude
    and angle errors, a Gaussian exceeds 6 with probability 2e-9 each), and the mean of
    the hourly mean squares is 1 within 5 standard errors of that mean (an efficient
    estimator; a biased or inconsistent one gives more)."""
    layout = po.synthesize(net, year.V_true[0], "scada", pmu=year.pmus, sigma=ay.SIGMA, rng=0)
    bound = po.crlb(net, layout, year.V_true[0])
    zm = (np.abs(year.series.V) - np.abs(year.V_true)) / np.sqrt(bound.magnitude_variance)
    za = np.angle(year.series.V / year.V_true) / np.sqrt(bound.angle_variance)
    for z in (zm, za):
        assert np.abs(z).max() < 6
        ms = np.mean(z**2, axis=1)  # one value per hour (independent noise per hour)
        se = ms.std(ddof=1) / np.sqrt(ms.size)
        assert abs(ms.mean() - 1) < 5 * se


def test_the_errors_reported_are_those_of_the_estimates(year):
    dvm = np.abs(np.abs(year.series.V) - np.abs(year.V_true))
    np.testing.assert_allclose(year.vm_max, dvm.max(axis=1), rtol=1e-12)
    dva = np.abs(np.angle(year.series.V * np.conj(year.V_true), deg=True))
    np.testing.assert_allclose(year.va_rms_deg, np.sqrt((dva**2).mean(axis=1)), rtol=1e-9)


def test_plot_writes_a_png(year, tmp_path):
    out = ay.plot_year(year, str(tmp_path / "year.png"))
    assert (tmp_path / "year.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.endswith("year.png")


@pytest.mark.parametrize("kw, message", [
    (dict(hours=3, days=1), r"give `hours` or `days`, not both"),
    (dict(days=0), r"`days` must be between 1 and 366"),
    (dict(hours=slice(10, 5)), r"`hours` selects no hour"),
    (dict(hours=[5, 3]), r"`hours` must be increasing"),
    (dict(hours=True), r"`hours` must be None, an integer"),
    (dict(seed=-1), r"`seed` must be a non-negative integer"),
    (dict(reactive="pf"), r"`reactive` must be one of"),
])
def test_run_refuses_bad_arguments(kw, message, loads, net):
    with pytest.raises(CaseError, match=message):
        ay.run(**kw, loads=loads, net=net)


def test_truths_refuse_bad_hours_and_a_file_as_cache(net, loads, tmp_path):
    with pytest.raises(CaseError, match=r"`hours` must lie in \[0, 8784\)"):
        ay.truths(net, loads, [8784], cache_dir=str(tmp_path))
    with pytest.raises(CaseError, match=r"`hours` must be a non-empty 1-D array"):
        ay.truths(net, loads, [0.5], cache_dir=str(tmp_path))
    (tmp_path / "file").write_text("")
    with pytest.raises(CaseError, match=r"`cache_dir` .* cannot be created"):
        ay.truths(net, loads, [0], cache_dir=str(tmp_path / "file"))
