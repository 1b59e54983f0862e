"""Benchmark: pmuse_opt's estimator against power-grid-model's (C++) state estimators.

The same network and the same noisy values go to ``pmuse_opt.estimate(net, ms,
method="curvilinear")`` and to power-grid-model (PGM; ``calculate_state_estimation`` with
``newton_raphson`` and ``iterative_linear``, error tolerance 1e-8).

Mapping of a MATPOWER case to PGM (:func:`pgm_input`; checked by
``tests/test_vs_power_grid_model.py``: with exact measurements PGM's estimate is the
power-flow truth to 1e-10, base voltages scrambled or not)
------------------------------------------------------------------------------------------
* bus -> ``node`` with ``u_rated`` = BASE_KV (1 kV where BASE_KV = 0); PGM works in per
  unit of ``u_rated`` and 1 MVA, so any base voltage gives the same per-unit network.
* in-service branch -> ``generic_branch``: ``r1, x1`` in ohm and ``b1`` (total line
  charging) in siemens, all on the **to-bus** base voltage (``Z_base = U_to^2 / S_base``;
  PGM puts the ideal transformer ``k e^{j theta}`` at the from side, as MATPOWER does, and
  the series impedance behind it: with the from-bus base case14 with scrambled base
  voltages misses the truth by 0.7 p.u., see the test), ``g1 = 0``, ``k = TAP`` (1 where TAP = 0), ``theta = SHIFT`` in radians.
* bus shunt (GS, BS) -> ``shunt`` (``g1, b1`` in siemens); one ``source`` at the slack.
* every bus gets an unmeasured zero ``sym_load``: a bus without appliances is an exact zero
  injection to PGM, which then ignores its power sensor.
* ``p_inj``/``q_inj`` -> ``sym_power_sensor`` with ``measured_terminal_type = node``, value
  x ``S_base`` (W, var; ``p_sigma = q_sigma = sigma S_base``).  PGM's node sensor is the
  generation-positive injection ``V conj(Ybus V)`` with the shunts inside ``Ybus`` -- the
  same number as ours (exact data reproduce the truth with shunts present).
* ``p_flow``/``q_flow`` -> ``sym_power_sensor`` at ``branch_from``/``branch_to``.
* ``vm2`` -> ``sym_voltage_sensor`` with ``u = sqrt(vm2) u_rated`` and
  ``u_sigma = sigma / (2 sqrt(vm2)) u_rated`` (first-order propagation).
* PMU ``v_re, v_im`` -> one ``sym_voltage_sensor`` with magnitude and ``u_angle_measured``,
  ``u_sigma = sigma u_rated``.  PGM merges all voltage sensors of a bus and drops the angle
  if one of them has none, so the PMU sets below drop ``vm2`` at PMU buses (for both tools).
* PMU ``i_re, i_im`` -> ``sym_current_sensor`` with ``angle_measurement_type =
  global_angle``, ``i = |I| S_base / (sqrt(3) U_side)``, ``i_sigma = sigma I_base``,
  ``i_angle_sigma = sigma / |I|`` (isotropic in the complex plane to first order).
  power-grid-model 1.12 accepts them in both methods.
* PGM fixes the source node's angle to 0 when no phasor is measured: its estimate is turned
  by the case's slack angle (every SCADA value is rotation invariant, so this is exact).

The objectives of the two tools are not identical, so their minimisers differ slightly:
------------------------------------------------------------------------------------------
* |V| sensor: PGM's residual is ``(m - |V|) 2m / sigma``, ours ``(m^2 - |V|^2) / sigma``:
  equal to first order, different at second order.
* PMU voltage phasor: PGM's NR fits magnitude and angle (polar), each with sigma
  ``u_sigma`` in p.u. / rad (verified against scipy in the test); ours fits ``Re V`` and
  ``Im V`` (Cartesian).
* PMU current phasor: PGM's form was not identified here (the column ``GN->own`` is left
  empty for the sets with currents).
* P/Q sensors: the same function and weight (PGM's NR imposes the injections through
  Lagrange multipliers with variance ``sigma^2``, which is the same WLS).
* ``iterative_linear`` linearises the power sensors around the current voltage: another
  objective again.

So "same minimiser" is checked per objective (columns ``GN->pmuse`` and ``GN->own``): one
Gauss-Newton step of *our* objective taken from PGM's estimate must land on our estimate
(the distance is quadratic in the gap, so it is tiny when both are minimisers of nearby
objectives), and one Gauss-Newton step of *PGM's* objective from PGM's estimate measures how
far PGM stopped from the minimiser of its own objective (0 at a minimiser; a wrong stopping
point shows here).  Both steps use the sparse Jacobian of ``pmuse_opt.build_model``.

Timing (one process, BLAS threads pinned to 1): per repeat, in this order, PGM
newton_raphson (``PowerGridModel(input)`` + first ``calculate_state_estimation``), PGM
iterative_linear (the same), ``pmuse_opt.estimate`` (model build, observability check and
solve); medians of ``--repeat`` (>= 5) repeats.  The PGM input arrays are built once
outside the timing (as our MeasurementSet is).  The model build alone
(``pmuse_opt.build_model``) and ``estimate(..., check_observability=False)`` are timed in
the same loop (after the three above).  PGM does not report its iteration
count: ``it`` is the smallest ``max_iterations`` for which it does not raise
``IterationDiverge`` (bisection).

Batch (``--batch T``, after the tables above): a time series of T snapshots of the same
SCADA meters with new noise, PGM's Newton-Raphson as one batch (one ``PowerGridModel``,
``calculate_state_estimation(update_data=...)`` with the sensors' new values,
:func:`pgm_batch_update`, sequential) against ``pmuse_opt.Estimator(...).series`` warm and
flat: ``benchmarks/series.py``, which describes the table.

Run:  .venv/bin/python benchmarks/vs_power_grid_model.py [--quick] [--cases case118 ...]
      [--repeat 5] [--pmu-fraction 0.1] [--sets exact scada scada+pmuV scada+pmuVI]
      [--tolerance 1e-8] [--batch 30] [--batch-only]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import re  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import pmuse_opt as po  # noqa: E402
from _util import format_table, machine_line  # noqa: E402

SIGMA = 0.01
SEED = 2024
TOL = 1e-8
MAX_IT = {"newton_raphson": 100, "iterative_linear": 5000}
DEFAULT_CASES = ("case118", "case2869pegase", "case9241pegase", "case_ACTIVSg10k")
QUICK_CASES = ("case118",)
SETS = ("exact", "scada", "scada+pmuV", "scada+pmuVI")
_BASE_KV, _GS, _BS = 9, 4, 5                  # MATPOWER bus columns
_BR_R, _BR_X, _BR_B, _TAP, _SHIFT = 2, 3, 4, 8, 9  # MATPOWER branch columns


# ---------------------------------------------------------------------- the mapping
@dataclass(frozen=True)
class PgmInput:
    """A PGM input dataset for one network and measurement set.

    Attributes
    ----------
    data : dict
        ``{ComponentType: structured array}``, ready for ``PowerGridModel(data)``.
    u_rated : ndarray
        Rated voltage of each node (V), in ``net.bus_ids`` order (node id = position).
    slack_angle : float
        The case's slack angle (rad); PGM's estimate is turned by it when no phasor is
        measured.
    has_phasor : bool
    """

    data: dict
    u_rated: np.ndarray
    slack_angle: float
    has_phasor: bool


def pgm_input(net, ms, *, base_kv=None, impedance_base: str = "to") -> PgmInput:
    """The PGM dataset of ``net`` with the measurements ``ms`` (see the module docstring).

    ``base_kv`` (kV per bus, ``net.bus_ids`` order) replaces the case's BASE_KV column: the
    per-unit network, and so PGM's estimate, must not depend on it.  ``impedance_base``
    ("to" or "from") is the bus whose base voltage converts a branch's p.u. impedance to
    ohm; only "to" is right ("from" is kept to show it in the tests).
    """
    from power_grid_model import (AngleMeasurementType, ComponentType as CT, DatasetType,
                                  LoadGenType, MeasuredTerminalType as MTT, initialize_array)

    def arr(ctype, n):
        return initialize_array(DatasetType.input, ctype, int(n))

    bus = np.asarray(net.ppc["bus"], dtype=float)
    br = np.asarray(net.ppc["branch"], dtype=float)
    N, S = net.n_bus, net.base_mva * 1e6
    row_of = {int(b): r for r, b in enumerate(bus[:, 0].astype(np.int64))}
    rows_b = np.array([row_of[int(b)] for b in net.bus_ids], dtype=np.int64)
    kv = bus[rows_b, _BASE_KV] if base_kv is None else np.asarray(base_kv, dtype=float)
    u_rated = np.where(kv > 0, kv, 1.0) * 1e3
    ids = iter(range(N, 10**12))

    def take(n):
        return np.fromiter((next(ids) for _ in range(int(n))), dtype=np.int64, count=int(n))

    node = arr(CT.node, N)
    node["id"] = np.arange(N)
    node["u_rated"] = u_rated
    # branches: series impedance and charging on the to-bus base (see the module docstring)
    ins = np.flatnonzero(net.branch_in_service & (net.branch_from >= 0) & (net.branch_to >= 0))
    f, t = net.branch_from[ins], net.branch_to[ins]
    z_base = u_rated[t if impedance_base == "to" else f] ** 2 / S
    gb = arr(CT.generic_branch, ins.size)
    gb["id"] = take(ins.size)
    branch_id = np.full(net.n_branch, -1, dtype=np.int64)
    branch_id[ins] = gb["id"]
    gb["from_node"], gb["to_node"] = f, t
    gb["from_status"], gb["to_status"] = 1, 1
    gb["r1"] = br[ins, _BR_R] * z_base
    gb["x1"] = br[ins, _BR_X] * z_base
    gb["g1"] = 0.0
    gb["b1"] = br[ins, _BR_B] / z_base
    tap = br[ins, _TAP]
    gb["k"] = np.where(tap == 0, 1.0, tap)
    gb["theta"] = np.deg2rad(br[ins, _SHIFT])
    # bus shunts (MW / MVAr at 1 p.u.) -> siemens
    gs, bs = bus[rows_b, _GS], bus[rows_b, _BS]
    k_sh = np.flatnonzero((gs != 0) | (bs != 0))
    sh = arr(CT.shunt, k_sh.size)
    sh["id"] = take(k_sh.size)
    sh["node"], sh["status"] = k_sh, 1
    y_base = S / u_rated[k_sh] ** 2
    sh["g1"] = gs[k_sh] / net.base_mva * y_base
    sh["b1"] = bs[k_sh] / net.base_mva * y_base
    sh["g0"], sh["b0"] = 0.0, 0.0
    src = arr(CT.source, 1)
    src["id"] = take(1)
    src["node"], src["status"], src["u_ref"] = net.slack_index, 1, 1.0
    load = arr(CT.sym_load, N)
    load["id"] = take(N)
    load["node"], load["status"] = np.arange(N), 1
    load["type"] = LoadGenType.const_power
    load["p_specified"], load["q_specified"] = 0.0, 0.0
    # sensors
    kind, val, sig = ms.kind, ms.value, ms.sigma
    pos = np.full(len(ms), -1, dtype=np.int64)
    at_bus = ms.bus >= 0
    pos[at_bus] = net.bus_positions(ms.bus[at_bus])

    def pair(k1, k2):
        a, b = np.flatnonzero(kind == k1), np.flatnonzero(kind == k2)
        if not (np.array_equal(pos[a], pos[b]) and np.array_equal(ms.branch[a], ms.branch[b])
                and np.array_equal(ms.side[a], ms.side[b])):
            raise ValueError(f"{k1} and {k2} must come in pairs at the same places")
        return a, b

    i_re, i_im = pair("v_re", "v_im")
    pmu_pos = pos[i_re]
    i_vm = np.flatnonzero(kind == "vm2")
    if np.isin(pos[i_vm], pmu_pos).any():
        raise ValueError("a bus with a PMU voltage phasor must not also have vm2: PGM would "
                         "merge the two sensors and drop the angle")
    vm = np.sqrt(val[i_vm])
    vs = arr(CT.sym_voltage_sensor, i_vm.size + i_re.size)
    vs["id"] = take(len(vs))
    Vp = val[i_re] + 1j * val[i_im]
    vs["measured_object"] = np.r_[pos[i_vm], pmu_pos]
    vs["u_measured"] = np.r_[vm * u_rated[pos[i_vm]], np.abs(Vp) * u_rated[pmu_pos]]
    vs["u_sigma"] = np.r_[sig[i_vm] / (2 * vm) * u_rated[pos[i_vm]],
                          sig[i_re] * u_rated[pmu_pos]]
    vs["u_angle_measured"][i_vm.size:] = np.angle(Vp)
    ip, iq = pair("p_inj", "q_inj")
    fp, fq = pair("p_flow", "q_flow")
    ps = arr(CT.sym_power_sensor, ip.size + fp.size)
    ps["id"] = take(len(ps))
    ps["measured_object"] = np.r_[pos[ip], branch_id[ms.branch[fp]]]
    ps["measured_terminal_type"] = np.r_[np.full(ip.size, MTT.node),
                                         np.where(ms.side[fp] == "from", MTT.branch_from,
                                                  MTT.branch_to)]
    ps["p_measured"] = np.r_[val[ip], val[fp]] * S
    ps["q_measured"] = np.r_[val[iq], val[fq]] * S
    ps["p_sigma"] = np.r_[sig[ip], sig[fp]] * S
    ps["q_sigma"] = np.r_[sig[iq], sig[fq]] * S
    ps["power_sigma"] = np.sqrt(ps["p_sigma"] ** 2 + ps["q_sigma"] ** 2)
    if (branch_id[ms.branch[fp]] < 0).any():
        raise ValueError("a flow measurement on an out-of-service branch")
    data = {CT.node: node, CT.generic_branch: gb, CT.shunt: sh, CT.source: src,
            CT.sym_load: load, CT.sym_voltage_sensor: vs, CT.sym_power_sensor: ps}
    c_re, c_im = pair("i_re", "i_im")
    if c_re.size:
        I = val[c_re] + 1j * val[c_im]
        frm = ms.side[c_re] == "from"
        rb = ms.branch[c_re]
        i_base = S / (np.sqrt(3) * u_rated[np.where(frm, net.branch_from[rb], net.branch_to[rb])])
        cs = arr(CT.sym_current_sensor, c_re.size)
        cs["id"] = take(c_re.size)
        cs["measured_object"] = branch_id[rb]
        cs["measured_terminal_type"] = np.where(frm, MTT.branch_from, MTT.branch_to)
        cs["angle_measurement_type"] = AngleMeasurementType.global_angle
        cs["i_measured"] = np.abs(I) * i_base
        cs["i_angle_measured"] = np.angle(I)
        cs["i_sigma"] = sig[c_re] * i_base
        cs["i_angle_sigma"] = sig[c_re] / np.maximum(np.abs(I), 1e-12)
        data[CT.sym_current_sensor] = cs
    return PgmInput(data=data, u_rated=u_rated, slack_angle=np.deg2rad(net.slack_angle),
                    has_phasor=bool(ms.has_phasor))


@dataclass(frozen=True)
class PgmResult:
    """One PGM state estimate: complex voltages (p.u., case angle reference) or the error."""

    V: np.ndarray | None
    error: str = ""

    @property
    def success(self) -> bool:
        return self.V is not None


def pgm_estimate(inp: PgmInput, method: str = "newton_raphson", *, tol: float = TOL,
                 max_iterations: int | None = None) -> PgmResult:
    """Construct ``PowerGridModel`` and run its first ``calculate_state_estimation``."""
    from power_grid_model import CalculationMethod, ComponentType, PowerGridModel
    from power_grid_model.errors import PowerGridError

    try:
        model = PowerGridModel(inp.data)
        out = model.calculate_state_estimation(
            calculation_method=getattr(CalculationMethod, method), error_tolerance=tol,
            max_iterations=max_iterations or MAX_IT[method],
            output_component_types={ComponentType.node: ["u_pu", "u_angle"]})
    except PowerGridError as exc:
        msg = str(exc).splitlines()[0]
        dev = re.search(r"after (\d+) iterations! Max deviation: ([-+.\deE]+)", msg)
        return PgmResult(None, f"diverged ({dev[1]} it, max dev {float(dev[2]):.1e})" if dev
                         else f"{type(exc).__name__}: {msg[:60]}")
    nd = out[ComponentType.node]
    V = nd["u_pu"] * np.exp(1j * nd["u_angle"])
    if not inp.has_phasor:
        V = V * np.exp(1j * inp.slack_angle)
    return PgmResult(V)


def pgm_iterations(inp: PgmInput, method: str, *, tol: float = TOL) -> int | None:
    """Smallest ``max_iterations`` for which PGM converges (None if ``MAX_IT`` is not enough)."""
    lo, hi = 0, MAX_IT[method]
    if not pgm_estimate(inp, method, tol=tol, max_iterations=hi).success:
        return None
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if pgm_estimate(inp, method, tol=tol, max_iterations=mid).success:
            hi = mid
        else:
            lo = mid
    return hi


# ---------------------------------------------------------------------- batches
def pgm_batch_update(net, sets):
    """PGM's ``update_data`` (shape (T, n) per sensor type) of the sets' values."""
    from power_grid_model import ComponentType as CT, DatasetType, initialize_array

    inputs = [pgm_input(net, ms).data for ms in sets]
    T = len(sets)
    upd = {}
    for ctype, cols in ((CT.sym_power_sensor, ("p_measured", "q_measured")),
                        (CT.sym_voltage_sensor, ("u_measured", "u_sigma"))):
        n = len(inputs[0][ctype])
        if n == 0:
            continue
        arr = initialize_array(DatasetType.update, ctype, (T, n))
        for t, data in enumerate(inputs):
            arr["id"][t] = data[ctype]["id"]
            for c in cols:
                arr[c][t] = data[ctype][c]
        upd[ctype] = arr
    return inputs[0], upd


def pgm_batch(model, upd, slack_angle, tol: float = TOL):
    """One batch Newton-Raphson estimate of ``model`` (a ``PowerGridModel``) with the
    ``update_data`` ``upd`` (sequential, ``threading=-1``); complex voltages (T, N) in the
    case's frame (no phasor measured: turned by ``slack_angle``, rad)."""
    from power_grid_model import CalculationMethod, ComponentType as CT

    out = model.calculate_state_estimation(
        calculation_method=CalculationMethod.newton_raphson, error_tolerance=tol,
        max_iterations=100, update_data=upd, threading=-1,
        output_component_types={CT.node: ["u_pu", "u_angle"]})
    nd = out[CT.node]
    return nd["u_pu"] * np.exp(1j * (nd["u_angle"] + slack_angle))


# ---------------------------------------------------------------------- objectives
def gauss_newton_step(net, ms, V, objective: str = "pmuse", model=None) -> np.ndarray:
    r"""One Gauss-Newton step ``V + dv`` of a WLS objective from the voltages ``V``.

    ``objective="pmuse"``: ``sum ((b_i - h_i(v)) / sigma_i)^2`` of
    :func:`pmuse_opt.build_model` (``h`` quadratic in ``v = [Re V; Im V]``).
    ``objective="pgm"``: the same with PGM's voltage terms: a ``vm2`` row becomes
    ``(sqrt(b) - |V_k|) / (sigma / (2 sqrt(b)))`` and a PMU pair ``v_re, v_im`` becomes
    ``(|V^m| - |V_k|) / sigma`` and ``(arg V^m - arg V_k) / sigma``.  Not defined for
    current phasors (PGM's form is unknown).  ``dv`` minimises
    ``||W (r - J dv)||`` (sparse normal equations, SuperLU); without phasors the step is
    taken in the frame where the slack angle is 0 with ``Im V_slack`` fixed (SCADA values
    do not fix the rotation).
    """
    N = net.n_bus
    phasor = bool(ms.has_phasor)
    rot = 1.0 if phasor else np.exp(-1j * np.deg2rad(net.slack_angle))
    V = np.asarray(V) * rot
    model = po.build_model(net, ms) if model is None else model
    v = np.r_[V.real, V.imag]
    z = np.append(v, 1.0)
    r = (ms.value - model.evaluate(z)) / ms.sigma
    J = sp.csr_matrix(sp.diags(1.0 / ms.sigma) @ model.jacobian(z))
    if objective == "pgm":
        if np.isin(ms.kind, ("i_re", "i_im")).any():
            raise ValueError("PGM's objective for current phasors is not known")
        # J_pgm = T J with T the identity except on PGM's voltage rows (chain rule)
        pos = np.full(len(ms), -1, dtype=np.int64)
        pos[ms.bus >= 0] = net.bus_positions(ms.bus[ms.bus >= 0])
        absV = np.abs(V)
        ti, tj, tv = [np.arange(len(ms))], [np.arange(len(ms))], [np.ones(len(ms))]
        i_vm = np.flatnonzero(ms.kind == "vm2")
        k, m = pos[i_vm], np.sqrt(ms.value[i_vm])
        r[i_vm] = (m - absV[k]) * 2 * m / ms.sigma[i_vm]
        tv[0][i_vm] = m / absV[k]          # d|V|/dv = d|V|^2/dv / (2|V|), weight 2m/sigma
        a, b = np.flatnonzero(ms.kind == "v_re"), np.flatnonzero(ms.kind == "v_im")
        k, s = pos[a], ms.sigma[a]
        Vm = ms.value[a] + 1j * ms.value[b]
        r[a] = (np.abs(Vm) - absV[k]) / s
        r[b] = np.angle(Vm / V[k]) / s
        c, sn = V[k].real / absV[k], V[k].imag / absV[k]
        tv[0][a], tv[0][b] = c, c / absV[k]
        ti += [a, b]
        tj += [b, a]
        tv += [sn, -sn / absV[k]]
        T = sp.csr_matrix((np.concatenate(tv), (np.concatenate(ti), np.concatenate(tj))),
                          shape=(len(ms), len(ms)))
        J = T @ J
    free = np.arange(2 * N) if phasor else np.delete(np.arange(2 * N), N + net.slack_index)
    Jf = J[:, free]
    G = (Jf.T @ Jf).tocsc()
    dv = np.zeros(2 * N)
    dv[free] = spla.splu(G).solve(Jf.T @ r)
    v = v + dv
    return (v[:N] + 1j * v[N:]) / rot


# ---------------------------------------------------------------------- data
def measurement_set(net, V_true, which: str, *, pmu_fraction: float, seed: int = SEED):
    """The measurement set ``which`` (see ``SETS``) of the true state ``V_true``."""
    if which == "exact":
        return po.synthesize(net, V_true, "scada", sigma=0.0, record_sigma=SIGMA)
    if which == "scada":
        return po.synthesize(net, V_true, "scada", sigma=SIGMA, rng=seed)
    rng = np.random.default_rng(seed)
    n_pmu = max(1, int(round(pmu_fraction * net.n_bus)))
    pmu = np.sort(rng.choice(net.bus_ids, n_pmu, replace=False))
    ms = po.synthesize(net, V_true, "scada", pmu=pmu, sigma=SIGMA, rng=seed)
    drop = (ms.kind == "vm2") & np.isin(ms.bus, pmu)   # PGM would drop the PMU angle
    if which == "scada+pmuV":
        drop |= np.isin(ms.kind, ("i_re", "i_im"))
    return ms.subset(~drop)


def _timed(fn):
    gc.collect()
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _fmt_t(s):
    return "-" if s is None else (f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s")


def _fmt_e(x):
    return "-" if x is None or not np.isfinite(x) else f"{x:.1e}"


# ---------------------------------------------------------------------- one case
def bench_case(case: str, sets, repeat: int, pmu_fraction: float, tol: float = TOL):
    net = po.load_case(case)
    V_true = po.solve_power_flow(net).V
    rows = []
    for which in sets:
        ms = measurement_set(net, V_true, which, pmu_fraction=pmu_fraction)
        inp = pgm_input(net, ms)
        timed = which != "exact"
        t = {"newton_raphson": [], "iterative_linear": [], "pmuse": [], "build": [],
             "no_obs": []}
        res = {}
        for _ in range(repeat if timed else 1):
            for meth in ("newton_raphson", "iterative_linear"):
                res[meth], dt = _timed(lambda: pgm_estimate(inp, meth, tol=tol))
                t[meth].append(dt)
            res["pmuse"], dt = _timed(lambda: po.estimate(net, ms, method="curvilinear"))
            t["pmuse"].append(dt)
            model, dt = _timed(lambda: po.build_model(net, ms))
            t["build"].append(dt)
            if timed:
                _, dt = _timed(lambda: po.estimate(net, ms, method="curvilinear",
                                                   check_observability=False))
                t["no_obs"].append(dt)
        med = {k: (statistics.median(v) if timed else None) for k, v in t.items()}
        Vp = res["pmuse"].V
        head = [case, which, str(net.n_bus), str(len(ms))]
        for meth in ("newton_raphson", "iterative_linear"):
            r = res[meth]
            it = pgm_iterations(inp, meth, tol=tol)
            if r.success:
                gn_pm = np.abs(gauss_newton_step(net, ms, r.V, "pmuse", model) - Vp).max()
                own = (np.abs(gauss_newton_step(net, ms, r.V, "pgm", model) - r.V).max()
                       if which != "scada+pmuVI" else None)
                dv, dvp = np.abs(r.V - V_true).max(), np.abs(r.V - Vp).max()
            else:
                gn_pm = own = dv = dvp = None
            rows.append(head + [f"PGM {meth}", "yes" if r.success else r.error,
                                "-" if it is None else str(it), _fmt_t(med[meth]), "",
                                _fmt_e(dv), _fmt_e(dvp), _fmt_e(gn_pm), _fmt_e(own)])
            head = ["", "", "", ""]
        rp = res["pmuse"]
        ratio = ", ".join(f"{med['pmuse'] / med[m]:.2f}x {short}" + ("" if res[m].success
                                                                     else " (failed)")
                          for m, short in (("newton_raphson", "NR"), ("iterative_linear", "IL"))
                          ) if timed else ""
        own = np.abs(gauss_newton_step(net, ms, Vp, "pmuse", model) - Vp).max()
        rows.append(head + ["pmuse curvilinear", "yes" if rp.success else "no", str(rp.nit),
                            _fmt_t(med["pmuse"]) + (f" (build {_fmt_t(med['build'])}, "
                                                    f"no obs. check {_fmt_t(med['no_obs'])})"
                                                    if timed else ""),
                            ratio, _fmt_e(np.abs(Vp - V_true).max()), "0", _fmt_e(own),
                            _fmt_e(own)])
    return rows


HEADER = ("case", "set", "N", "m", "tool", "converged", "it", "time (median)", "pmuse / PGM",
          "max|dV| truth", "max|dV| vs pmuse", "GN->pmuse", "GN->own")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=None)
    ap.add_argument("--quick", action="store_true", help="case118 only")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--pmu-fraction", type=float, default=0.1,
                    help="share of buses with a PMU in the PMU sets (seeded choice)")
    ap.add_argument("--sets", nargs="+", default=list(SETS), choices=SETS)
    ap.add_argument("--tolerance", type=float, default=TOL,
                    help="PGM's error_tolerance (p.u. voltage change between iterations)")
    ap.add_argument("--batch", type=int, default=0,
                    help="also the batch comparison with this many snapshots (series.py)")
    ap.add_argument("--batch-only", action="store_true",
                    help="only the batch comparison (default 30 snapshots)")
    a = ap.parse_args(argv)
    import importlib.metadata

    cases = list(a.cases or (QUICK_CASES if a.quick else DEFAULT_CASES))
    load0 = os.getloadavg()
    print(machine_line() + f", power-grid-model {importlib.metadata.version('power-grid-model')}"
          f", pmuse_opt {po.__version__}; sigma {SIGMA} p.u., seed {SEED}, PGM tolerance "
          f"{a.tolerance:g}, "
          f"PMUs at {a.pmu_fraction:.1%} of the buses; load average at start "
          f"{load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f}\n", flush=True)
    rows = []
    for c in ([] if a.batch_only else cases):
        new = bench_case(c, a.sets, a.repeat, a.pmu_fraction, a.tolerance)
        print(format_table(HEADER, new), "\n", flush=True)
        rows += new
    load1 = os.getloadavg()
    if rows:
        print(format_table(HEADER, rows))
        print(f"\nload average at the end {load1[0]:.1f} / {load1[1]:.1f} / {load1[2]:.1f}; "
              f"times: medians of {a.repeat}, construction + first call for PGM, "
              f"estimate() with the model build for pmuse.")
    T = a.batch or (30 if a.batch_only else 0)
    if T:
        import series

        batch = []
        for c in (a.cases or (QUICK_CASES if a.quick else series.DEFAULT_CASES)):
            new, _ = series.bench_case(c, T, min(a.repeat, 3), 1)
            batch += new
        print(f"\nbatch: {T} snapshots of full SCADA with new noise "
              f"(benchmarks/series.py)\n" + format_table(series.HEADER, batch))


if __name__ == "__main__":
    main()
