"""Running a sweep on Dask: one task per run, rows written to Parquet in chunks.

:func:`run_sweep` validates the spec, skips the runs already recorded in ``out`` (by their
deterministic id), submits the rest to a ``dask.distributed`` cluster (a
``LocalCluster`` sized to the machine by default, or an existing scheduler) and writes
the rows as they arrive, ``chunk_size`` per Parquet file.  :func:`execute_run` is the task:
it never raises (an error becomes the row's ``error``), and each worker process keeps the
case, its power-flow truth, the PMU placement and the bound in caches, so a case is
loaded once per worker and reused across seeds.

:func:`read_rows` reads the chunks back: one row per run id (the latest written, so a run
re-run by ``retry_errors`` replaces its error row), and a chunk that cannot be read
(truncated, not Parquet, columns of another type) is a :class:`SweepError` naming the file
and saying what to do.
"""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import socket
import time
import traceback
import zlib
from dataclasses import dataclass

import numpy as np

import dask
import pyarrow as pa
import pyarrow.parquet as pq
import scipy
from distributed import Client, LocalCluster, as_completed
from tqdm.auto import tqdm

import formulations  # the cross-validation layer (a sweep sits above it)
import pmuse_opt

from ..baddata import identify_bad_data
from ..build import build_model, voltage_to_state
from ..crlb import crlb
from ..errors import SweepError
from ..estimate import estimate
from ..estimator import CONNECT_TIMEOUT_MAX, connect
from ..measurements import measurement_values, synthesize
from .spec import Run, case_truth, load_spec, pmu_buses

__all__ = ["run_sweep", "execute_run", "formulation_crosscheck", "SweepSummary", "ROW_FIELDS",
           "read_rows", "BLAS_ENV", "CONNECT_TIMEOUT"]

#: seconds :func:`run_sweep` waits for a ``scheduler`` to answer (``distributed.Client``'s
#: ``timeout``; its own default is 30 s).
CONNECT_TIMEOUT = 10.0

#: environment of the worker processes: one BLAS thread each (the workers are the
#: parallelism).
BLAS_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: (column, pyarrow type name) of every row, in order.
ROW_FIELDS = (
    ("run_id", "string"), ("sweep", "string"), ("case", "string"), ("placement", "string"),
    ("placement_spec", "string"), ("sigma", "float64"), ("gross_error", "string"),
    ("gross_spec", "string"), ("seed", "int64"), ("method", "string"), ("criterion", "string"),
    ("zero_injection", "bool"), ("n_bus", "int64"), ("n_measurements", "int64"),
    ("n_pmu", "int64"), ("status", "string"), ("error", "string"), ("success", "bool"),
    ("nit", "int64"), ("cost", "float64"), ("max_abs_error", "float64"),
    ("sq_error", "float64"), ("crlb_trace", "float64"), ("crlb_ratio", "float64"),
    ("sq_error_linear", "float64"),
    ("bad_injected", "string"), ("bad_removed", "string"), ("bad_detected", "bool"),
    ("bad_identified", "bool"), ("bad_false", "int64"), ("bad_missed", "int64"),
    ("t_synthesize", "float64"), ("t_estimate", "float64"), ("t_crlb", "float64"),
    ("t_bad_data", "float64"), ("t_run", "float64"), ("worker", "string"),
    ("formulation", "string"), ("formulation_solver", "string"),
    ("formulation_iterations", "int64"), ("formulation_rel_dev", "float64"),
    ("formulation_abs_dev", "float64"), ("formulation_step_norm", "float64"),
    ("formulation_status", "string"),
    ("formulation_error", "string"), ("formulation_seconds", "float64"),
    ("t_formulation", "float64"),
    ("version_pmuse_opt", "string"), ("version_numpy", "string"), ("version_scipy", "string"),
    ("version_dask", "string"), ("version_python", "string"),
)
#: columns that depend on where and when a run ran, not on its parameters.
VOLATILE_FIELDS = ("t_synthesize", "t_estimate", "t_crlb", "t_bad_data", "t_run", "worker",
                   "formulation_seconds", "t_formulation")


# ---------------------------------------------------------------------- the task
@functools.lru_cache(maxsize=None)
def _versions() -> dict:
    return {"version_pmuse_opt": pmuse_opt.__version__, "version_numpy": np.__version__,
            "version_scipy": scipy.__version__, "version_dask": dask.__version__,
            "version_python": platform.python_version()}


#: (Network, true V) of a case: loaded and solved once per worker process (the cache
#: :func:`~pmuse_opt.sweeps.spec.case_truth` that the spec's validation fills).
_case_truth = case_truth


@functools.lru_cache(maxsize=64)
def _pmu_buses(case: str, placement_key: str) -> tuple:
    """The PMU buses of a placement on a case (``"optimal"`` calls ``place_pmus`` once)."""
    net, _ = _case_truth(case)
    return pmu_buses(net, case, json.loads(placement_key)["pmu"])


@functools.lru_cache(maxsize=64)
def _bound(case: str, placement_key: str, scada: bool, sigma: float, zi: bool):
    """The Cramér–Rao bound of a placement at sigma (cached per worker)."""
    net, V = _case_truth(case)
    pmu = _pmu_buses(case, placement_key)
    ms = synthesize(net, V, "scada" if scada else [], pmu=pmu or None, sigma=0.0,
                    record_sigma=sigma, zero_injection=zi)
    return crlb(net, ms, V)


def _noise_rng(run: Run) -> np.random.Generator:
    return np.random.default_rng([run.seed, zlib.crc32(run.noise_key().encode())])


def _base_row(run: Run) -> dict:
    row = dict.fromkeys(name for name, _ in ROW_FIELDS)
    row.update(run_id=run.run_id, sweep=run.sweep, case=run.case, placement=run.placement.name,
               placement_spec=run.placement.key(), sigma=run.sigma,
               gross_error=run.gross_error.name, gross_spec=run.gross_error.key(),
               seed=run.seed, method=run.method, criterion=run.criterion,
               zero_injection=run.zero_injection,
               formulation=run.formulation or None,
               formulation_solver=run.formulation_solver if run.formulation else None,
               formulation_iterations=run.formulation_iterations if run.formulation else None,
               worker=f"{socket.gethostname()}:{os.getpid()}")
    row.update(_versions())
    return row


def _inject(ms, run: Run, rng):
    """Add ``size`` sigmas to the chosen (or random) rows; returns (set, rows)."""
    ge = run.gross_error
    if ge.size == 0 or not (ge.rows or ge.count):
        return ms, ()
    if ge.rows:
        rows = np.asarray(ge.rows, dtype=np.int64)
        if rows.max() >= len(ms):
            raise SweepError(f"gross error {ge.name!r}: row {int(rows.max())} is beyond the "
                             f"{len(ms)} measurements of {run.case}/{run.placement.name}")
    else:
        pool = np.flatnonzero(ms.source != "pseudo")
        if ge.kinds:
            pool = pool[np.isin(ms.kind[pool], ge.kinds)]
        if pool.size < ge.count:
            raise SweepError(f"gross error {ge.name!r}: {ge.count} rows asked, {pool.size} "
                             f"measurements of kinds {list(ge.kinds) or 'any'} available")
        rows = np.sort(rng.choice(pool, size=ge.count, replace=False))
    value = ms.value.copy()
    value[rows] += ge.size * ms.sigma[rows]
    return ms.replace(value=value), tuple(int(r) for r in rows)


def execute_run(run: Run) -> dict:
    """Run one point of a sweep and return its row (never raises: errors are recorded).

    Synthesises the measurements (noise from a seed of the run's noise key), injects the
    gross errors, estimates (``criterion=`` only when not ``"wls"``), and records the
    metrics the spec asks for: ``sq_error = ||x_hat - x||^2``, ``max_abs_error =
    max_k |V_hat_k - V_k|``, ``crlb_ratio = sq_error / tr C`` (its mean over seeds is
    the MSE relative to the bound), ``sq_error_linear = ||delta||^2`` with ``delta`` the
    first-order WLS error of the same Gaussian noise (:meth:`CRLB.linear_error`; a control
    variate: its mean is ``tr C`` exactly), the bad-data outcome of
    ``pmuse_opt.baddata.identify_bad_data``, and the times.

    With a ``run.formulation`` the row also records the cross-check of that step
    formulation (:func:`formulation_crosscheck`): ``formulation_rel_dev = max_k
    ||y_k - y_twin_k|| / ||y_twin_k||`` over the compared iterates (``inf`` if a solve
    failed), ``formulation_abs_dev = max_k max_j |y_kj - y_twin_kj|``,
    ``formulation_step_norm = max_k ||y_twin_k||`` (the scale of the steps), the solver
    statuses (JSON ``{status: count}``) and the median solver time; a failing cross-check
    sets ``formulation_status = "error"`` and ``formulation_error``, and leaves the
    estimate's ``status`` alone.
    """
    if not isinstance(run, Run):  # a bad argument, not a failing run
        raise SweepError(f"`run` must be a pmuse_opt.sweeps.Run (SweepSpec.runs()); got "
                         f"{type(run).__name__}")
    t0 = time.perf_counter()
    row = _base_row(run)
    try:
        _execute(run, row)
        row["status"] = "ok"
    except Exception as exc:  # noqa: BLE001 - a failing run is recorded, never fatal
        row["status"] = "error"
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno})" if tb else ""
        row["error"] = f"{type(exc).__name__}: {exc}{where}"
    row["t_run"] = time.perf_counter() - t0
    return row


def _execute(run: Run, row: dict) -> None:
    net, V = _case_truth(run.case)
    key = run.placement.key()
    pmu = _pmu_buses(run.case, key)
    row.update(n_bus=net.n_bus, n_pmu=len(pmu))
    rng = _noise_rng(run)
    t = time.perf_counter()
    ms = synthesize(net, V, "scada" if run.placement.scada else [], pmu=pmu or None,
                    sigma=run.sigma, rng=rng, zero_injection=run.zero_injection)
    clean_values = ms.value
    ms, bad_rows = _inject(ms, run, rng)
    row["t_synthesize"] = time.perf_counter() - t
    row["n_measurements"] = len(ms)
    options = dict(run.estimate_options)
    if run.criterion != "wls":
        options["criterion"] = run.criterion
    t = time.perf_counter()
    res = estimate(net, ms, method=run.method, **options)
    row["t_estimate"] = time.perf_counter() - t
    metrics = set(run.metrics)
    if "success" in metrics:
        row["success"] = bool(res.success)
    if "iterations" in metrics:
        row["nit"] = int(res.nit)
    if "cost" in metrics:
        row["cost"] = float(res.cost)
    sq = float(np.sum((res.x - voltage_to_state(V)) ** 2))
    if "error" in metrics:
        row["max_abs_error"] = float(np.max(np.abs(res.V - V)))
        row["sq_error"] = sq
    if "crlb" in metrics:
        t = time.perf_counter()
        bound = _bound(run.case, key, run.placement.scada, run.sigma, run.zero_injection)
        noise = clean_values - measurement_values(net, V, ms.kind, ms.bus, ms.branch, ms.side)
        delta = bound.linear_error(noise)
        row["t_crlb"] = time.perf_counter() - t
        row["crlb_trace"] = bound.trace
        row["crlb_ratio"] = sq / bound.trace
        row["sq_error_linear"] = float(delta @ delta)
    if "bad_data" in metrics and run.criterion != "wls":
        # a robust estimate reports the rows it rejects (residual above its threshold)
        removed, identified = set(int(r) for r in res.info.get("rejected", ())), True
        _record_bad_data(row, removed, set(bad_rows), identified)
    elif "bad_data" in metrics:
        t = time.perf_counter()
        # the spec's [estimate] options hold for the identification's estimates too
        rep = identify_bad_data(net, ms, method=run.method, **dict(run.estimate_options),
                                **dict(run.bad_data_options))
        row["t_bad_data"] = time.perf_counter() - t
        _record_bad_data(row, set(int(r) for r in rep.bad), set(bad_rows), bool(rep.identified))
    if run.formulation:
        t = time.perf_counter()
        try:
            _record_formulation(row, run, formulation_crosscheck(run, net, ms))
        except Exception as exc:  # noqa: BLE001 - a failing formulation is recorded
            row["formulation_status"] = "error"
            row["formulation_error"] = f"{type(exc).__name__}: {exc}"
        row["t_formulation"] = time.perf_counter() - t


def formulation_crosscheck(run: Run, net, ms):
    """``formulations.crosscheck`` of the run's formulation on its measurements ``ms``.

    Builds ``model = pmuse_opt.build_model(net, ms)`` and, from the flat start
    ``x0 = net.flat_state()`` with weights ``1/sigma`` and the coordinates
    :func:`pmuse_opt.estimate` fixes (``v_im`` of the slack bus, index ``N + s``, when
    no PMU phasor fixes the rotation), runs ``run.formulation_iterations`` steps of
    Algorithm I and compares the formulation solved by ``run.formulation_solver`` with
    its closed-form twin at each iterate.

    Returns
    -------
    formulations.CrosscheckReport
    """


    model = build_model(net, ms)
    fixed = () if ms.has_phasor else (net.n_bus + net.slack_index,)
    return formulations.crosscheck(model, net.flat_state(), weights=1.0 / ms.sigma,
                                   iterations=run.formulation_iterations,
                                   solvers=(run.formulation_solver,),
                                   names=(run.formulation,), fixed=fixed)


def _record_formulation(row: dict, run: Run, report) -> None:
    name, solver = run.formulation, run.formulation_solver
    rows = report.select(name, solver)
    if not rows:
        raise SweepError(f"the cross-check of {name!r} with {solver} produced no solve")
    times = [r.solve_time for r in rows if np.isfinite(r.solve_time)]
    row.update(formulation_rel_dev=report.max_rel(name, solver),
               formulation_abs_dev=report.max_abs(name, solver),
               formulation_step_norm=float(max(r.step_norm for r in rows)),
               formulation_status=json.dumps(report.statuses(name, solver), sort_keys=True),
               formulation_seconds=float(np.median(times)) if times else float("nan"))


def _record_bad_data(row: dict, removed: set, injected: set, identified: bool) -> None:
    row.update(bad_injected=json.dumps(sorted(injected)), bad_removed=json.dumps(sorted(removed)),
               bad_detected=bool(removed) or not identified,
               bad_identified=removed == injected and identified,
               bad_false=len(removed - injected), bad_missed=len(injected - removed))


# ---------------------------------------------------------------------- storage
def _schema():

    types = {"string": pa.string(), "float64": pa.float64(), "int64": pa.int64(),
             "bool": pa.bool_()}
    return pa.schema([(name, types[t]) for name, t in ROW_FIELDS])


def _parts(out: str) -> list[str]:
    d = os.path.join(out, "runs")
    if not os.path.isdir(d):
        return []
    names = [f for f in os.listdir(d) if f.startswith("part-") and f.endswith(".parquet")]
    return [os.path.join(d, f) for f in sorted(names, key=_chunk_order)]


def _chunk_order(name: str) -> tuple:
    """Chunks in the order of their numbers (``part-100000`` after ``part-99999``)."""
    stem = name[len("part-"):-len(".parquet")]
    return (0, int(stem), name) if stem.isdigit() else (1, 0, name)


def _next_index(out: str) -> int:
    """One past the highest chunk number in ``out/runs`` (0 if none): a new chunk never
    overwrites one, even after a chunk was deleted."""
    numbers = []
    for p in _parts(out):
        stem = os.path.basename(p)[len("part-"):-len(".parquet")]
        if stem.isdigit():
            numbers.append(int(stem))
    return max(numbers) + 1 if numbers else 0


def _read_chunk(path: str, schema):
    """One chunk cast to ``schema`` (columns added since it was written are nulls)."""
    try:
        t = pq.read_table(path)
        for name in schema.names:  # chunks written before a column was added
            if name not in t.column_names:
                t = t.append_column(name, pa.nulls(t.num_rows, schema.field(name).type))
        return t.select(schema.names).cast(schema)
    except (pa.ArrowException, OSError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        if len(msg) > 300:
            msg = msg[:300] + " ..."
        raise SweepError(
            f"the chunk {path!r} cannot be read as a sweep's rows ({type(exc).__name__}: "
            f"{msg}); it is damaged (e.g. truncated by an interrupted copy) or not written by "
            "`pmuse sweep`. Delete it and run `pmuse sweep` again with the same spec and "
            "--out (the spec is kept in OUT/spec.json): the runs it held are recomputed into a "
            "new chunk") from None


def read_rows(out: str):
    """The recorded rows of the sweep in ``out`` as a pyarrow Table (empty if none).

    One row per ``run_id``: where a run was recorded more than once (a run re-run by
    ``retry_errors``), the row of the highest-numbered chunk, i.e. the latest, is kept.

    Raises
    ------
    SweepError
        ``out`` not a path (or a file, not a directory), or naming a chunk
        ``out/runs/part-NNNNN.parquet`` that cannot be read, with what to do.
    """
    if not isinstance(out, (str, os.PathLike)) or not os.fspath(out):
        raise SweepError(f"`out` must be the directory of a sweep; got {out!r}")
    if os.path.exists(out) and not os.path.isdir(out):
        raise SweepError(f"`out` {os.fspath(out)!r} is a file, not the directory of a sweep")
    parts = _parts(out)
    schema = _schema()
    if not parts:
        return schema.empty_table()
    table = pa.concat_tables([_read_chunk(p, schema) for p in parts])
    ids = table.column("run_id").to_pylist()
    last = {rid: i for i, rid in enumerate(ids)}
    if len(last) < len(ids):
        table = table.take(pa.array(sorted(last.values()), type=pa.int64()))
    return table


def _write_chunk(out: str, rows: list[dict], index: int) -> str:

    d = os.path.join(out, "runs")
    os.makedirs(d, exist_ok=True)
    table = pa.Table.from_pylist(rows, schema=_schema())
    path = os.path.join(d, f"part-{index:05d}.parquet")
    tmp = path + ".tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, path)  # a chunk is either complete or absent
    return path


# ---------------------------------------------------------------------- the runner
@dataclass(frozen=True)
class SweepSummary:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : str
    total : int
        Runs in the spec.
    skipped : int
        Already recorded in ``out`` (not run again).
    ran : int
    errors : int
        Runs of this call that recorded an error.
    files : tuple of str
        Parquet chunks written by this call.
    seconds : float
        Wall time of the runs (cluster start-up excluded).
    workers : int
        Dask workers used (0: in this process).
    """

    out: str
    total: int
    skipped: int
    ran: int
    errors: int
    files: tuple
    seconds: float
    workers: int


def run_sweep(spec, out, *, workers=None, scheduler=None, client=None, chunk_size: int = 500,
              progress: bool = True, retry_errors: bool = False,
              connect_timeout: float = CONNECT_TIMEOUT) -> SweepSummary:
    """Run every run of ``spec`` not yet recorded in ``out`` and write the rows.

    Parameters
    ----------
    spec : path, dict or SweepSpec
        See :func:`~pmuse_opt.sweeps.spec.load_spec`; validated before anything runs.
    out : path
        Output directory (created): rows in ``out/runs/part-NNNNN.parquet``, the spec in
        ``out/spec.json``.
    workers : int, optional
        Size of the ``dask.distributed.LocalCluster`` (processes, one thread each, BLAS
        threads pinned to 1); default ``os.cpu_count()``; ``0`` runs in this process
        without Dask.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); the runs are submitted
        to it unchanged.  Excludes ``workers``.  Checked before anything runs: a scheduler
        that does not answer within ``connect_timeout`` seconds is a :class:`SweepError`
        naming the address.
    client : distributed.Client, optional
        An existing client (for tests and notebooks).
    chunk_size : int
        Rows per Parquet file.
    progress : bool
        A tqdm progress bar.
    retry_errors : bool
        Also re-run the runs whose recorded row is an error.
    connect_timeout : float
        Seconds to wait for ``scheduler`` (default :data:`CONNECT_TIMEOUT`).

    Returns
    -------
    SweepSummary

    Raises
    ------
    SweepError
        For an invalid spec or argument, an unreachable scheduler, or a recorded chunk that
        cannot be read; all before any run starts (the arguments, flags included, before
        the spec, whose validation loads every case and solves its power flow).
    """
    # the arguments first: load_spec loads every case and solves its power flow
    if sum(x is not None for x in (workers, scheduler, client)) > 1:
        raise SweepError("give at most one of `workers`, `scheduler` and `client`")
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool)
                                or workers < 0):
        raise SweepError(f"`workers` must be an integer >= 0; got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler):
        raise SweepError(f"`scheduler` must be an address such as 'tcp://127.0.0.1:8786'; "
                         f"got {scheduler!r}")
    if not isinstance(chunk_size, int) or isinstance(chunk_size, bool) or chunk_size < 1:
        raise SweepError(f"`chunk_size` must be a positive integer; got {chunk_size!r}")
    if (isinstance(connect_timeout, bool) or not isinstance(connect_timeout, (int, float))
            or not (0 < connect_timeout <= CONNECT_TIMEOUT_MAX)):
        raise SweepError(f"`connect_timeout` must be a positive number of seconds, at most "
                         f"{CONNECT_TIMEOUT_MAX:g} (a day); got {connect_timeout!r}")
    for name, flag in (("progress", progress), ("retry_errors", retry_errors)):
        if not isinstance(flag, (bool, np.bool_)):
            raise SweepError(f"`{name}` must be True or False; got {flag!r}")
    if client is not None:
        if not isinstance(client, Client):
            raise SweepError(f"`client` must be a distributed.Client; got "
                             f"{type(client).__name__}")
        if client.status != "running":  # a closed one raised a bare KeyError: 'workers'
            raise SweepError(f"`client` is a distributed.Client that is not running (status "
                             f"{client.status!r}: closed, or its `with` block has ended); "
                             f"pass an open client")
    if not isinstance(out, (str, os.PathLike)):
        raise SweepError(f"`out` must be a directory path; got {out!r}")
    spec = load_spec(spec)
    out = os.fspath(out)
    try:
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, ".write-test"), "w"):
            pass
        os.remove(os.path.join(out, ".write-test"))
    except OSError as exc:
        raise SweepError(f"`out` {out!r} is not a writable directory: {exc.strerror}") from None
    runs = spec.runs()
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):  # a SweepSpec made by hand, not by load_spec
        raise SweepError(f"the spec {spec.name!r} repeats runs ({len(ids) - len(set(ids))} "
                         "duplicate run ids): make it with load_spec, which refuses duplicates")
    done = read_rows(out)
    if retry_errors:
        keep = [s == "ok" for s in done.column("status").to_pylist()]
        done_ids = {r for r, k in zip(done.column("run_id").to_pylist(), keep) if k}
    else:
        done_ids = set(done.column("run_id").to_pylist())
    todo = [r for r in runs if r.run_id not in done_ids]
    with open(os.path.join(out, "spec.json"), "w") as fh:
        json.dump({"name": spec.name, "toml": spec.source, "runs": len(runs)}, fh, indent=1)
    next_index = _next_index(out)
    if not todo:
        return SweepSummary(out=out, total=len(runs), skipped=len(runs), ran=0, errors=0,
                            files=(), seconds=0.0, workers=0)
    own = None
    if client is None and workers != 0:

        if scheduler is not None:
            client = own = _connect(scheduler, connect_timeout)
        else:
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   env=dict(BLAS_ENV), dashboard_address=None)
            client = own = Client(cluster)
    try:
        return _drive(todo, client, out, len(runs), next_index, chunk_size, progress)
    finally:
        if own is not None:
            cluster = own.cluster
            own.close()
            if cluster is not None and scheduler is None:
                cluster.close()


def _connect(scheduler: str, timeout: float):
    """``distributed.Client(scheduler, timeout=timeout)``, or SweepError naming the address."""
    return connect(scheduler, timeout, SweepError, "the timeout (--connect-timeout)")


def _drive(todo, client, out, total, next_index, chunk_size, progress) -> SweepSummary:

    t0 = time.perf_counter()
    buffer, files, errors = [], [], 0
    bar = tqdm(total=len(todo), disable=not progress, desc="sweep", unit="run")

    def take(row):
        nonlocal errors
        errors += row["status"] != "ok"
        buffer.append(row)
        bar.update(1)
        if len(buffer) >= chunk_size:
            files.append(_write_chunk(out, buffer, next_index + len(files)))
            buffer.clear()

    try:
        if client is None:
            n_workers = 0
            for run in todo:
                take(execute_run(run))
        else:

            n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
            by_key = {}
            futures = client.map(execute_run, todo, key=[f"pmuse-run-{r.run_id}" for r in todo],
                                 pure=False)
            for fut, run in zip(futures, todo):
                by_key[fut.key] = run
            for fut in as_completed(futures):
                if fut.status == "finished":
                    row = fut.result()
                else:  # the task itself failed (e.g. its worker died): record it
                    run = by_key[fut.key]
                    row = _base_row(run)
                    exc = fut.exception()
                    row.update(status="error", error=f"{type(exc).__name__}: {exc} (task failed)",
                               worker="")
                take(row)
                fut.release()
    finally:
        if buffer:
            files.append(_write_chunk(out, buffer, next_index + len(files)))
        bar.close()
    return SweepSummary(out=out, total=total, skipped=total - len(todo), ran=len(todo),
                        errors=errors, files=tuple(files), seconds=time.perf_counter() - t0,
                        workers=n_workers)
