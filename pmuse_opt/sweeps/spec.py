"""The experiment specification of a sweep (TOML, read with :mod:`tomllib`).

A spec lists the values of every parameter; the runs are their Cartesian product
``cases x placements x sigmas x gross_errors x seeds x (methods for WLS + the own method
of each robust criterion) x formulations``; with ``formulations`` each estimate run is
repeated once per step formulation (one row per (run, formulation)), and the row also
records ``formulations.crosscheck`` of that formulation on the run's measurements.  The whole
spec is validated before anything runs: an invalid one raises :class:`SweepError` naming
the key, the item and what is allowed.  The validation is whole: besides the types and
ranges of every key, no list may hold a value twice (two placements or gross-error
injections that select the same measurements count as duplicates, since their runs would
repeat each other), the product may hold at most :data:`MAX_RUNS` runs, and every item is
resolved against every case, each case loaded and solved once: the PMU buses exist, a
per-case placement names exactly the sweep's cases, the gross-error rows lie within the
run's measurement set (and an error alone makes no squared magnitude negative) and a random
``count`` within its eligible rows (none of them such a squared magnitude), and every placement
observes every case from the flat start (unless ``[estimate] check_observability = false``).
What is left to the runs is what depends on the noise or the solver (a noise draw that makes
a squared magnitude negative, a solver that fails).  ``docs/sweeps.md`` documents every
key; ``examples/experiments/`` has examples.

Each run has a deterministic id (a hash of every parameter that changes its result), so
a re-run of the same spec skips the runs already recorded, and its noise is drawn from a
seed that depends on the case, placement, sigma, gross-error injection and seed but not
on the method or criterion (every method sees the same noisy values).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from numbers import Integral
from typing import Any, Mapping

import numpy as np

import formulations  # the cross-validation layer (a sweep sits above it)

from ..errors import PmuseError, SweepError
from ..measurements import KINDS, SIGMA_MAX, SIGMA_MIN, SQUARED_KINDS, synthesize
from ..network import available_cases, load_case, solve_power_flow
from ..observability import check_observability
from ..placement import place_pmus
from ..solvers import CRITERIA as SOLVER_CRITERIA

__all__ = ["SweepSpec", "Placement", "GrossError", "Run", "load_spec", "CRITERIA", "METRICS",
           "MAX_RUNS", "MAX_SEED", "case_truth", "pmu_buses"]

#: most runs a spec may hold (the product of its axes); a sweep beyond needs several specs.
MAX_RUNS = 1_000_000
#: largest seed (the ``seed`` column is int64).
MAX_SEED = 2**63 - 1
#: the range of ``sigma`` (p.u.) whose weight ``1/sigma^2`` is a normal double: the one every
#: :class:`~pmuse_opt.MeasurementSet` enforces, so a sigma the spec accepts is one its runs take.
SIGMA_RANGE = (SIGMA_MIN, SIGMA_MAX)

#: criteria of :func:`pmuse_opt.estimate` (``criterion=`` is passed only when not "wls";
#: a robust criterion runs with its own method, ``pmuse_opt.solvers.CRITERIA``).
CRITERIA = ("wls", "lav", "huber")
#: metric groups a run can record (``docs/sweeps.md``).
METRICS = ("success", "iterations", "cost", "error", "crlb", "bad_data", "times")
DEFAULT_METRICS = ("success", "iterations", "cost", "error", "crlb", "times")
_TOP_KEYS = {"name", "cases", "placements", "sigmas", "gross_errors", "seeds", "methods",
             "criteria", "metrics", "zero_injection", "estimate", "bad_data",
             "formulations", "formulation"}
_PLACEMENT_KEYS = {"name", "scada", "pmu"}
_GROSS_KEYS = {"name", "size", "rows", "count", "kinds"}
_BAD_DATA_KEYS = {"alpha", "threshold", "max_removed"}
_ESTIMATE_KEYS = {"max_iter", "tol", "xtol", "x0", "check_observability"}
_FORMULATION_KEYS = {"solver", "iterations"}
#: defaults of the ``[formulation]`` table.
DEFAULT_FORMULATION_SOLVER = "CLARABEL"
DEFAULT_FORMULATION_ITERATIONS = 1


@dataclass(frozen=True)
class Placement:
    """Which measurements: SCADA (full plan) or not, and the PMU buses.

    Attributes
    ----------
    name : str
    scada : bool
    pmu : tuple or dict or str
        ``()`` (none); a tuple of bus ids; ``{"every": k, "start": i}`` (every k-th bus in
        ``net.bus_ids`` order from position i); ``"all"``; ``"optimal"``
        (``pmuse_opt.placement.place_pmus(net)``); or a dict case name -> tuple of ids.
    """

    name: str
    scada: bool = True
    pmu: Any = ()

    def key(self) -> str:
        return json.dumps({"scada": self.scada, "pmu": _jsonable(self.pmu)}, sort_keys=True)


@dataclass(frozen=True)
class GrossError:
    """Gross errors added to the noisy values: ``size`` sigmas on chosen or random rows.

    Attributes
    ----------
    name : str
    size : float
        Multiples of each row's sigma added (0: no gross error).
    rows : tuple of int
        Measurement rows (positions in the synthesised set); or
    count : int
        this many distinct random rows (drawn with the run's noise stream), restricted to
    kinds : tuple of str
        these kinds when given.
    """

    name: str
    size: float = 0.0
    rows: tuple = ()
    count: int = 0
    kinds: tuple = ()

    def key(self) -> str:
        return json.dumps({"size": self.size, "rows": list(self.rows), "count": self.count,
                           "kinds": list(self.kinds)}, sort_keys=True)


@dataclass(frozen=True)
class Run:
    """One run: a point of the Cartesian product, with its deterministic id.

    ``formulation`` is ``""`` when the spec has no ``formulations``; otherwise the step
    formulation cross-checked (``formulations.crosscheck``) with ``formulation_solver``
    for ``formulation_iterations`` steps of Algorithm I after the estimate.
    """

    run_id: str
    sweep: str
    case: str
    placement: Placement
    sigma: float
    gross_error: GrossError
    seed: int
    method: str
    criterion: str
    zero_injection: bool
    metrics: tuple
    estimate_options: tuple = ()
    bad_data_options: tuple = ()
    formulation: str = ""
    formulation_solver: str = DEFAULT_FORMULATION_SOLVER
    formulation_iterations: int = DEFAULT_FORMULATION_ITERATIONS

    def noise_key(self) -> str:
        """What the noisy values depend on (not the method or the criterion)."""
        return json.dumps([self.case, self.placement.key(), repr(self.sigma),
                           self.gross_error.key(), self.seed, self.zero_injection])


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep specification (see the module docstring and ``docs/sweeps.md``)."""

    name: str
    cases: tuple
    placements: tuple
    sigmas: tuple
    gross_errors: tuple
    seeds: tuple
    methods: tuple
    criteria: tuple
    metrics: tuple
    zero_injection: bool
    estimate_options: tuple = ()
    bad_data_options: tuple = ()
    formulations: tuple = ()
    formulation_solver: str = DEFAULT_FORMULATION_SOLVER
    formulation_iterations: int = DEFAULT_FORMULATION_ITERATIONS
    source: str = field(default="", repr=False)

    def runs(self) -> list[Run]:
        """Every run, in a fixed order (case, placement, sigma, gross error, seed, method,
        criterion, formulation)."""
        out = []
        for case in self.cases:
            for pl in self.placements:
                for sigma in self.sigmas:
                    for ge in self.gross_errors:
                        for seed in self.seeds:
                            for crit in self.criteria:
                                for method in self.methods_of(crit):
                                    for form in self.formulations or ("",):
                                        out.append(_make_run(self, case, pl, sigma, ge, seed,
                                                             method, crit, form))
        return out

    def methods_of(self, criterion: str) -> tuple:
        """The methods run for a criterion: ``methods`` for WLS, the criterion's own
        method(s) (``pmuse_opt.solvers.CRITERIA``) for a robust one; a criterion not in
        ``criteria`` is refused with :class:`SweepError`."""
        if not isinstance(criterion, str) or criterion not in self.criteria:
            raise SweepError(f"`criterion` must be one of the spec's criteria "
                             f"{list(self.criteria)}; got {criterion!r}")
        if criterion == "wls":
            return self.methods
        return _robust_methods(criterion)

    def __len__(self) -> int:
        per_seed = sum(len(self.methods_of(c)) for c in self.criteria)
        return (len(self.cases) * len(self.placements) * len(self.sigmas)
                * len(self.gross_errors) * len(self.seeds) * per_seed
                * max(1, len(self.formulations)))


def _robust_methods(criterion: str) -> tuple:
    return tuple(SOLVER_CRITERIA.get(criterion, (criterion,)))


def _make_run(spec, case, pl, sigma, ge, seed, method, crit, form="") -> Run:
    parts = [case, pl.key(), repr(sigma), ge.key(), seed, method, crit,
             spec.zero_injection, list(spec.metrics),
             _jsonable(spec.estimate_options), _jsonable(spec.bad_data_options)]
    if form:  # runs without a formulation keep the ids they had before formulations
        parts.append([form, spec.formulation_solver, spec.formulation_iterations])
    ident = json.dumps(parts)
    rid = hashlib.sha256(ident.encode()).hexdigest()[:20]
    return Run(run_id=rid, sweep=spec.name, case=case, placement=pl, sigma=sigma,
               gross_error=ge, seed=seed, method=method, criterion=crit,
               zero_injection=spec.zero_injection, metrics=spec.metrics,
               estimate_options=spec.estimate_options, bad_data_options=spec.bad_data_options,
               formulation=form, formulation_solver=spec.formulation_solver,
               formulation_iterations=spec.formulation_iterations)


def _jsonable(v):
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in sorted(v.items())}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    return v


# ---------------------------------------------------------------------- validation
def load_spec(spec) -> SweepSpec:
    """Read and validate a sweep spec.

    Parameters
    ----------
    spec : str, os.PathLike, dict or SweepSpec
        A TOML file, the parsed dict, or an already validated spec.

    Raises
    ------
    SweepError
        Naming the first invalid key and item (``placements[1].pmu[0]``, ``sigmas[2]``,
        ...), before anything runs: the checks of the module docstring, which load and
        solve every case once.  A ``SweepSpec`` is returned as it is (it was validated
        when it was made by this function).
    """
    if isinstance(spec, SweepSpec):
        return spec
    source = ""
    if isinstance(spec, (str, os.PathLike)):
        path = os.fspath(spec)
        try:
            with open(path, "rb") as fh:
                raw = fh.read()
        except OSError as exc:
            raise SweepError(f"`spec` {path!r} cannot be read: {exc.strerror}") from None
        try:
            data = tomllib.loads(raw.decode())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise SweepError(f"`spec` {path!r} is not valid TOML: {exc}") from None
        source = raw.decode()
    elif isinstance(spec, Mapping):
        data = dict(spec)
    else:
        raise SweepError(f"`spec` must be a TOML path, a dict or a SweepSpec; got "
                         f"{type(spec).__name__}")
    return _validate(data, source)


def _validate(d: dict, source: str) -> SweepSpec:
    unknown = sorted(set(d) - _TOP_KEYS)
    if unknown:
        raise SweepError(f"unknown key(s) {unknown} in the spec; expected {sorted(_TOP_KEYS)}")
    for key in ("name", "cases", "sigmas", "seeds"):
        if key not in d:
            raise SweepError(f"the spec needs the key `{key}`")
    name = d["name"]
    if not isinstance(name, str) or not name.strip():
        raise SweepError(f"`name` must be a non-empty string; got {name!r}")
    cases = _str_list(d["cases"], "cases")
    known = set(available_cases())
    for i, c in enumerate(cases):
        if c not in known and not (c.endswith(".m") and os.path.isfile(c)):
            raise SweepError(f"`cases[{i}]` = {c!r} is neither a MATPOWER case name "
                             f"(pmuse_opt.available_cases()) nor an existing .m file")
    _no_duplicates([os.path.realpath(c) if c.endswith(".m") else c for c in cases], "cases",
                   shown=cases, what="the case file")
    sigmas = _list(d["sigmas"], "sigmas")
    lo, hi = SIGMA_RANGE
    for i, s in enumerate(sigmas):
        if not _is_number(s) or not (0 < float(s) < math.inf):
            raise SweepError(f"`sigmas[{i}]` must be a positive number (p.u.); got {s!r}")
        if not lo <= float(s) <= hi:
            raise SweepError(f"`sigmas[{i}]` = {s!r}: its weight 1/sigma^2 is outside the "
                             f"floating-point range; expected {lo:.3g} <= sigma <= {hi:.3g} "
                             f"(p.u.)")
    sigmas = tuple(float(s) for s in sigmas)
    _no_duplicates(sigmas, "sigmas", shown=d["sigmas"])
    seeds = _seeds(d["seeds"])
    criteria = _str_list(d.get("criteria", ["wls"]), "criteria")
    for i, c in enumerate(criteria):
        if c not in CRITERIA:
            raise SweepError(f"`criteria[{i}]` must be one of {CRITERIA}; got {c!r}")
    methods = _str_list(d.get("methods", ["curvilinear"]), "methods")
    wls_methods = SOLVER_CRITERIA["wls"]
    for i, m in enumerate(methods):
        if m not in wls_methods:
            raise SweepError(f"`methods[{i}]` must be a WLS method, one of "
                             f"{sorted(wls_methods)} (a robust criterion runs with its own "
                             f"method); got {m!r}")
    if "methods" in d and "wls" not in criteria:
        raise SweepError(f"`methods` lists WLS methods, but `criteria` = {list(criteria)} has "
                         "no 'wls': the methods would never run; add 'wls' or drop `methods`")
    metrics = _str_list(d.get("metrics", list(DEFAULT_METRICS)), "metrics")
    for i, m in enumerate(metrics):
        if m not in METRICS:
            raise SweepError(f"`metrics[{i}]` must be one of {METRICS}; got {m!r}")
    # their order changes nothing a run records: one order (METRICS') for the run ids
    metrics = tuple(m for m in METRICS if m in metrics)
    zi = d.get("zero_injection", False)
    if not isinstance(zi, bool):
        raise SweepError(f"`zero_injection` must be true or false; got {zi!r}")
    placements = _placements(d.get("placements", [{"name": "scada"}]))
    gross = _gross_errors(d.get("gross_errors", [{"name": "none"}]))
    est = _options(d.get("estimate", {}), "estimate", _ESTIMATE_KEYS)
    bad = _options(d.get("bad_data", {}), "bad_data", _BAD_DATA_KEYS)
    for k, v in est:
        if k in ("max_iter",) and not (_is_int(v) and v > 0):
            raise SweepError(f"`estimate.{k}` must be a positive integer; got {v!r}")
        if k in ("tol", "xtol") and not (_is_number(v) and float(v) >= 0):
            raise SweepError(f"`estimate.{k}` must be a number >= 0; got {v!r}")
        if k == "x0" and v != "flat":
            raise SweepError(f"`estimate.x0` must be 'flat' (a sweep has no other start); "
                             f"got {v!r}")
        if k == "check_observability" and not isinstance(v, bool):
            raise SweepError(f"`estimate.check_observability` must be true or false; got {v!r}")
    for k, v in bad:
        if k == "alpha" and not (_is_number(v) and 0 < float(v) < 1):
            raise SweepError(f"`bad_data.alpha` must be a significance level in (0, 1); "
                             f"got {v!r}")
        if k == "threshold" and not (_is_number(v) and float(v) > 0):
            raise SweepError(f"`bad_data.threshold` must be a positive number; got {v!r}")
        if k == "max_removed" and not (_is_int(v) and v >= 0):
            raise SweepError(f"`bad_data.max_removed` must be an integer >= 0; got {v!r}")
    if bad and not ("bad_data" in metrics and "wls" in criteria):
        raise SweepError("the `bad_data` table sets identify_bad_data, which runs only for the "
                         "'wls' criterion with the metric 'bad_data'; this spec has "
                         f"criteria {list(criteria)} and metrics {list(metrics)}")
    forms, solver, iterations = _formulations(d)
    spec = SweepSpec(name=name.strip(), cases=cases, placements=placements, sigmas=sigmas,
                     gross_errors=gross, seeds=seeds, methods=methods, criteria=criteria,
                     metrics=metrics, zero_injection=zi, estimate_options=est,
                     bad_data_options=bad, formulations=forms, formulation_solver=solver,
                     formulation_iterations=iterations, source=source)
    if len(spec) > MAX_RUNS:
        per_seed = len(spec) // len(seeds)
        raise SweepError(f"the spec holds {len(spec)} runs ({len(seeds)} seeds x {per_seed} "
                         f"runs per seed); a sweep has at most {MAX_RUNS}: split it into "
                         "several specs (they can share an --out directory)")
    _check_against_cases(spec)
    return spec


# ---------------------------------------------------------------------- against the cases
@functools.lru_cache(maxsize=16)
def case_truth(case: str):
    """(Network, true V) of a case, loaded and solved once per process (cached).

    The validation of a spec calls it for every case, and every run takes its truth from
    it, so a run in the validating process reuses the validation's work.
    """
    net = load_case(case)
    return net, solve_power_flow(net).V


def pmu_buses(net, case: str, pmu) -> tuple:
    """The PMU bus ids of a placement's ``pmu`` on a case.

    ``"all"``: ``net.bus_ids``; ``"optimal"``: ``place_pmus(net).buses``; ``{"every": k,
    "start": i}``: ``net.bus_ids[i::k]``; a table case -> ids: the ids of ``case``; a
    sequence: itself.
    """
    ids = [int(b) for b in net.bus_ids]
    if pmu == "all":
        return tuple(ids)
    if pmu == "optimal":
        placed = place_pmus(net)
        return tuple(int(b) for b in getattr(placed, "buses", placed))
    if isinstance(pmu, Mapping) and "every" in pmu:
        return tuple(ids[pmu.get("start", 0)::pmu["every"]])
    if isinstance(pmu, Mapping):
        if case not in pmu:
            raise SweepError(f"the placement gives PMU buses for {sorted(pmu)}, not for {case!r}")
        return tuple(int(b) for b in pmu[case])
    return tuple(int(b) for b in pmu)


def _id_range(ids) -> str:
    ids = sorted(int(b) for b in ids)
    if ids == list(range(ids[0], ids[-1] + 1)):
        return f"{ids[0]}..{ids[-1]}"
    head = ", ".join(str(b) for b in ids[:8])
    return f"{len(ids)} ids {head}{', ...' if len(ids) > 8 else ''} (range {ids[0]}..{ids[-1]})"


def _check_against_cases(spec: SweepSpec) -> None:
    """Resolve every placement and gross error on every case (SweepError naming the item)."""
    truths = {}
    for i, c in enumerate(spec.cases):
        try:
            truths[c] = case_truth(c)
        except PmuseError as exc:
            raise SweepError(f"`cases[{i}]` = {c!r} cannot be the truth of a run (loaded and "
                             f"solved by pmuse_opt.solve_power_flow): {exc}") from None
    resolved, sets = {}, {}
    observe = dict(spec.estimate_options).get("check_observability", True)
    for j, pl in enumerate(spec.placements):
        key = f"placements[{j}]"
        if isinstance(pl.pmu, Mapping) and "every" not in pl.pmu:
            extra = sorted(set(pl.pmu) - set(spec.cases))
            if extra:
                raise SweepError(f"`{key}.pmu` gives PMU buses for {extra}, which are not "
                                 f"among the `cases` {list(spec.cases)}")
            missing = [c for c in spec.cases if c not in pl.pmu]
            if missing:
                raise SweepError(f"`{key}.pmu` gives no PMU buses for the case(s) {missing}; "
                                 f"a table needs every case of `cases` {list(spec.cases)} "
                                 "(an empty list for none)")
        for c in spec.cases:
            net, V = truths[c]
            ids = [int(b) for b in net.bus_ids]
            if isinstance(pl.pmu, Mapping) and "every" in pl.pmu and pl.pmu["start"] >= len(ids):
                raise SweepError(f"`{key}.pmu.start` = {pl.pmu['start']} is beyond the "
                                 f"{len(ids)} buses of {c!r} (positions 0..{len(ids) - 1})")
            try:
                buses = pmu_buses(net, c, pl.pmu)
            except PmuseError as exc:
                raise SweepError(f"`{key}.pmu` = {pl.pmu!r} cannot be placed on {c!r}: "
                                 f"{exc}") from None
            known = set(ids)
            for k, b in enumerate(buses):
                if b not in known:
                    item = (f"{key}.pmu.{c}[{k}]" if isinstance(pl.pmu, Mapping)
                            else f"{key}.pmu[{k}]")
                    raise SweepError(f"`{item}` = {b} is not a bus of {c!r} (its bus ids: "
                                     f"{_id_range(ids)})")
            if not pl.scada and not buses:
                raise SweepError(f"`{key}` selects no measurement on {c!r} (scada = false and "
                                 "no PMU bus)")
            try:
                ms = synthesize(net, V, "scada" if pl.scada else [], pmu=buses or None,
                                sigma=0.0, zero_injection=spec.zero_injection)
                rep = (check_observability(net, ms, x0="flat", reference="auto", weak_std=None)
                       if observe else None)
            except PmuseError as exc:
                raise SweepError(f"`{key}` ({pl.name!r}) gives no measurement set on {c!r}: "
                                 f"{exc}") from None
            sets[c, j] = ms
            if rep is not None and not rep.observable:
                bus = [int(x) for x in rep.unobservable_buses]
                raise SweepError(
                    f"`{key}` ({pl.name!r}) does not observe {c!r} from the flat start "
                    f"(pmuse_opt.check_observability: rank deficiency {rep.deficiency}, "
                    f"unobservable bus(es) {', '.join(map(str, bus[:10]))}"
                    f"{' ...' if len(bus) > 10 else ''}): every run of it would fail; add "
                    "PMU buses or SCADA, or set estimate.check_observability = false to "
                    "record those runs anyway")
            resolved.setdefault(j, []).append((c, frozenset(buses)))
        same = [i for i in range(j) if spec.placements[i].scada == pl.scada
                and resolved[i] == resolved[j]]
        if same:
            i = same[0]
            raise SweepError(f"`{key}` ({pl.name!r}) selects the same measurements as "
                             f"`placements[{i}]` ({spec.placements[i].name!r}) on every case "
                             f"(scada = {str(pl.scada).lower()}, the same PMU buses): its runs "
                             "would repeat those; remove one")
    for g, ge in enumerate(spec.gross_errors):
        key = f"gross_errors[{g}]"
        for (c, j), ms in sets.items():
            zi = ", zero injections" if spec.zero_injection else ""
            where = (f"the {len(ms)} measurements of {c!r} with `placements[{j}]` "
                     f"({spec.placements[j].name!r}{zi})")
            for k, r in enumerate(ge.rows):
                if r >= len(ms):
                    raise SweepError(f"`{key}.rows[{k}]` = {r} is beyond {where}: rows "
                                     f"0..{len(ms) - 1}")
            for k, r in enumerate(ge.rows):
                # a squared magnitude the error alone makes negative (with the noise's mean,
                # zero): most runs of it would fail
                if ms.kind[r] in SQUARED_KINDS and ms.value[r] + ge.size * max(spec.sigmas) < 0:
                    raise SweepError(f"`{key}.rows[{k}]` = {r} is {ms.describe(r)} of {where}, "
                                     f"{ms.value[r]:.6g}: size {ge.size:g} x sigma "
                                     f"{max(spec.sigmas):g} makes that squared magnitude "
                                     f"negative, which no run takes")
            pseudo = [int(r) for r in np.flatnonzero(ms.source == "pseudo")]
            hit = sorted(set(ge.rows) & set(pseudo))
            if hit:
                raise SweepError(f"`{key}.rows` holds row {hit[0]}, a zero-injection "
                                 f"pseudo-measurement of {where}; a gross error goes on a "
                                 "metered row")
            if ge.count:
                pool = (ms.source != "pseudo")
                if ge.kinds:
                    pool &= np.isin(ms.kind, ge.kinds)
                if int(pool.sum()) < ge.count:
                    raise SweepError(f"`{key}.count` = {ge.count} rows asked, but {where} "
                                     f"have {int(pool.sum())} metered rows of kinds "
                                     f"{list(ge.kinds) or 'any'}")
                # as for `rows`: a squared magnitude the error alone makes negative fails
                # every run that draws it
                neg = np.flatnonzero(pool & np.isin(ms.kind, SQUARED_KINDS)
                                     & (ms.value + ge.size * max(spec.sigmas) < 0))
                if neg.size:
                    r = int(neg[0])
                    raise SweepError(f"`{key}.count` draws among {where} rows such as {r}, "
                                     f"{ms.describe(r)}, {ms.value[r]:.6g}: size {ge.size:g} "
                                     f"x sigma {max(spec.sigmas):g} makes that squared "
                                     "magnitude negative, which no run takes; restrict "
                                     "`kinds` or lower |size|")


def _formulations(d: dict) -> tuple:
    """``formulations`` (step formulations of ``formulations.names("step")``) and the
    ``[formulation]`` table (``solver`` among every listed formulation's ``solvers()``,
    ``iterations`` >= 1); returns (names, solver, iterations)."""
    if "formulations" not in d:
        if "formulation" in d:
            raise SweepError("the `formulation` table sets the cross-check of the "
                             "`formulations`; the spec has no `formulations` key")
        return (), DEFAULT_FORMULATION_SOLVER, DEFAULT_FORMULATION_ITERATIONS
    forms = _str_list(d["formulations"], "formulations")
    steps = formulations.names("step")
    for i, f in enumerate(forms):
        if f not in steps:
            raise SweepError(f"`formulations[{i}]` must be a step formulation, one of "
                             f"{list(steps)} (formulations.names('step')); got {f!r}")
    opts = dict(_options(d.get("formulation", {}), "formulation", _FORMULATION_KEYS))
    solver = opts.get("solver", DEFAULT_FORMULATION_SOLVER)
    if not isinstance(solver, str) or not solver:
        raise SweepError(f"`formulation.solver` must be a solver name such as 'CLARABEL'; "
                         f"got {solver!r}")
    solver = solver.upper()
    for f in forms:
        ok = formulations.get(f).solvers()
        if solver not in ok:
            raise SweepError(f"`formulation.solver` = {solver!r} cannot solve the formulation "
                             f"{f!r}; its solvers: {list(ok)}")
    iterations = opts.get("iterations", DEFAULT_FORMULATION_ITERATIONS)
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise SweepError(f"`formulation.iterations` must be a positive integer; got "
                         f"{iterations!r}")
    return forms, solver, iterations


def _is_number(v) -> bool:
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # an int beyond the doubles (10**400)
        return False


def _is_int(v) -> bool:
    return isinstance(v, Integral) and not isinstance(v, (bool, np.bool_))


def _no_duplicates(items, key: str, *, shown=None, what: str = "the value") -> None:
    """SweepError naming the first value of ``items`` listed twice (``shown``: as written)."""
    shown = list(items) if shown is None else list(shown)
    first = {}
    for i, x in enumerate(items):
        if x in first:
            j = first[x]
            raise SweepError(f"`{key}` lists {what} {shown[i]!r} twice (`{key}[{j}]` = "
                             f"{shown[j]!r} and `{key}[{i}]` = {shown[i]!r}); every value "
                             "must appear once (a repeated value would repeat its runs)")
        first[x] = i


def _list(v, key: str) -> list:
    if not isinstance(v, list) or not v:
        raise SweepError(f"`{key}` must be a non-empty list; got {v!r}")
    return v


def _str_list(v, key: str) -> tuple:
    items = _list(v, key)
    for i, s in enumerate(items):
        if not isinstance(s, str) or not s:
            raise SweepError(f"`{key}[{i}]` must be a non-empty string; got {s!r}")
    _no_duplicates(items, key)
    return tuple(items)


def _int_ids(v, key: str) -> tuple:
    if not isinstance(v, list):
        raise SweepError(f"`{key}` must be a list of bus ids; got {v!r}")
    for i, b in enumerate(v):
        if not _is_int(b):
            raise SweepError(f"`{key}[{i}]` must be an integer bus id; got {b!r}")
    _no_duplicates([int(b) for b in v], key, what="the bus")
    return tuple(int(b) for b in v)


def _seed_count(x, key: str) -> int:
    if not _is_int(x) or x < 1:
        raise SweepError(f"`{key}` must be an integer count >= 1; got {x!r}")
    if x > MAX_RUNS:
        raise SweepError(f"`{key}` = {x} seeds: a sweep has at most {MAX_RUNS} runs; split it "
                         "into specs with `seeds = {start = ..., count = ...}`")
    return int(x)


def _seeds(v) -> tuple:
    """``seeds``: a count (seeds 0..count-1), a table ``{start, count}`` or a list."""
    if isinstance(v, float):
        raise SweepError(f"`seeds` must be an integer count (seeds = 200), a list of integers "
                         f"or a table {{start = 100, count = 50}}; got the float {v!r}")
    if _is_int(v):
        return tuple(range(_seed_count(v, "seeds")))
    if isinstance(v, Mapping):
        bad = sorted(set(v) - {"start", "count"})
        if bad or "count" not in v:
            raise SweepError(f"`seeds` as a table needs `count` (and optionally `start`); got "
                             f"keys {sorted(v)}")
        start, count = v.get("start", 0), v["count"]
        if not _is_int(start) or start < 0:
            raise SweepError(f"`seeds.start` must be an integer >= 0; got {start!r}")
        count = _seed_count(count, "seeds.count")
        if start + count - 1 > MAX_SEED:
            raise SweepError(f"`seeds` = {{start = {start}, count = {count}}} reaches seed "
                             f"{start + count - 1}; seeds are at most {MAX_SEED} (int64)")
        return tuple(range(int(start), int(start) + count))
    if not isinstance(v, list):
        raise SweepError(f"`seeds` must be an integer count (seeds = 200), a list of integers "
                         f"or a table {{start = 100, count = 50}}; got {v!r}")
    items = _list(v, "seeds")
    if len(items) > MAX_RUNS:
        raise SweepError(f"`seeds` lists {len(items)} seeds: a sweep has at most {MAX_RUNS} runs")
    for i, s in enumerate(items):
        if not _is_int(s) or not 0 <= s <= MAX_SEED:
            raise SweepError(f"`seeds[{i}]` must be an integer in 0..{MAX_SEED}; got {s!r}")
    _no_duplicates([int(s) for s in items], "seeds", what="the seed")
    return tuple(int(s) for s in items)


def _named_table(t, key: str, allowed, names: set) -> str:
    """Check a ``[[...]]`` table: a table, known keys, a non-empty ``name`` used once."""
    if not isinstance(t, Mapping):
        raise SweepError(f"`{key}` must be a table; got {t!r}")
    bad = sorted(set(t) - allowed)
    if bad:
        raise SweepError(f"`{key}` has unknown key(s) {bad}; expected {sorted(allowed)}")
    name = t.get("name")
    if not isinstance(name, str) or not name:
        raise SweepError(f"`{key}.name` must be a non-empty string; got {name!r}")
    if name in names:
        raise SweepError(f"`{key}.name` {name!r} is used twice")
    names.add(name)
    return name


def _placements(v) -> tuple:
    items = _list(v, "placements")
    out, names = [], set()
    for i, p in enumerate(items):
        key = f"placements[{i}]"
        name = _named_table(p, key, _PLACEMENT_KEYS, names)
        scada = p.get("scada", True)
        if not isinstance(scada, bool):
            raise SweepError(f"`{key}.scada` must be true or false; got {scada!r}")
        pmu = p.get("pmu", [])
        if isinstance(pmu, str):
            if pmu not in ("all", "optimal"):
                raise SweepError(f"`{key}.pmu` as a string must be 'all' or 'optimal'; got "
                                 f"{pmu!r}")
        elif isinstance(pmu, list):
            pmu = _int_ids(pmu, f"{key}.pmu")
        elif isinstance(pmu, Mapping) and "every" in pmu:
            bad = sorted(set(pmu) - {"every", "start"})
            if bad:
                raise SweepError(f"`{key}.pmu` has unknown key(s) {bad}; expected 'every' "
                                 "and optionally 'start'")
            for k, lo in (("every", 1), ("start", 0)):
                x = pmu.get(k, 0 if k == "start" else None)
                if not _is_int(x) or x < lo:
                    raise SweepError(f"`{key}.pmu.{k}` must be an integer >= {lo}; got {x!r}")
            pmu = {"every": int(pmu["every"]), "start": int(pmu.get("start", 0))}
        elif isinstance(pmu, Mapping):
            pmu = {str(c): _int_ids(ids, f"{key}.pmu.{c}") for c, ids in sorted(pmu.items())}
        else:
            raise SweepError(f"`{key}.pmu` must be a list of bus ids, {{every = k}}, 'all', "
                             f"'optimal' or a table case -> ids; got {pmu!r}")
        if not scada and pmu in ((), {}):
            raise SweepError(f"`{key}` selects no measurement (scada = false and no PMU)")
        out.append(Placement(name=name, scada=scada, pmu=pmu))
    return tuple(out)


def _gross_errors(v) -> tuple:
    items = _list(v, "gross_errors")
    out, names, defs = [], set(), {}
    for i, g in enumerate(items):
        key = f"gross_errors[{i}]"
        name = _named_table(g, key, _GROSS_KEYS, names)
        size = g.get("size", 0.0)
        if not _is_number(size):
            raise SweepError(f"`{key}.size` must be a number of sigmas; got {size!r}")
        rows = g.get("rows", [])
        if not isinstance(rows, list) or any(not _is_int(r) or r < 0 for r in rows):
            raise SweepError(f"`{key}.rows` must be a list of measurement rows >= 0; got {rows!r}")
        rows = [int(r) for r in rows]
        _no_duplicates(rows, f"{key}.rows", what="the row")
        count = g.get("count", 0)
        if not _is_int(count) or count < 0:
            raise SweepError(f"`{key}.count` must be an integer >= 0; got {count!r}")
        if rows and count:
            raise SweepError(f"`{key}` has both `rows` and `count`; give one")
        kinds = g.get("kinds", [])
        if not isinstance(kinds, list) or any(k not in KINDS for k in kinds):
            raise SweepError(f"`{key}.kinds` must be a list of kinds from {KINDS}; got {kinds!r}")
        _no_duplicates(kinds, f"{key}.kinds", what="the kind")
        if kinds and not count:
            raise SweepError(f"`{key}.kinds` restricts the random rows: it needs `count`")
        if float(size) != 0 and not (rows or count):
            raise SweepError(f"`{key}` has a size but no `rows` or `count`")
        if float(size) == 0 and (rows or count):
            raise SweepError(f"`{key}` has `rows` or `count` but size 0: it would inject "
                             "nothing (the same runs as no gross error); give a `size`")
        ge = GrossError(name=name, size=float(size), rows=tuple(rows), count=int(count),
                        kinds=tuple(kinds))
        # rows and kinds are sets: in another order they inject the same errors
        same = (ge.size, frozenset(ge.rows), ge.count, frozenset(ge.kinds))
        if same in defs:
            j = defs[same]
            raise SweepError(f"`{key}` ({name!r}) has the same definition as "
                             f"`gross_errors[{j}]` ({out[j].name!r}): its runs would repeat "
                             "those; remove one")
        defs[same] = i
        out.append(ge)
    return tuple(out)


def _options(v, key: str, allowed: set) -> tuple:
    if not isinstance(v, Mapping):
        raise SweepError(f"`{key}` must be a table; got {v!r}")
    bad = sorted(set(v) - allowed)
    if bad:
        raise SweepError(f"`{key}` has unknown key(s) {bad}; expected {sorted(allowed)}")
    return tuple(sorted(v.items()))
