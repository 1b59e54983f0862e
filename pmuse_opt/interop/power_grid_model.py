r"""power-grid-model (PGM) input data in: ``from_power_grid_model``.

power-grid-model is optional (``pip install pmuse_opt[pgm]``): it is imported inside the
function, and a missing installation raises :class:`~pmuse_opt.errors.CaseError`.  The
input is a *symmetric* PGM input dataset, ``{component: structured array}`` as made by
``power_grid_model.initialize_array(DatasetType.input, component, n)`` (component names as
strings or ``ComponentType``; a columnar ``{attribute: array}`` component is accepted too).
Every component and every row used is checked before anything is built; a bad entry raises
:class:`~pmuse_opt.errors.CaseError` (network components) or
:class:`~pmuse_opt.errors.MeasurementError` (sensors) naming the component, the row and the
id.  Components other than those below (``link``, ``asym_*``, three-winding transformers,
regulators, faults) are refused, as is a component name PGM does not know.

Network (:func:`pmuse_opt.load_case` of a MATPOWER-style dict)
-------------------------------------------------------------
Per unit on ``base_mva`` (default 1 MVA, PGM's own base: then every per-unit number is PGM's)
and, per bus, the node's ``u_rated`` (``BASE_KV = u_rated / 1000``).  With
``y_base = S_base / u_rated^2`` of the branch's **to** node (PGM's convention):

==================  =====================================================================
PGM                 MATPOWER row
==================  =====================================================================
node                bus; bus id = node id + ``max(0, 1 - min node id)`` (node ids 0 or
                    negative are shifted so that the smallest is 1: pmuse's bus ids are
                    positive); VM = 1, VA = 0
line                ``y_s = 1 / (r1 + j x1)``, ``y_sh = 2 pi f c1 (tan1 + j)`` (f =
                    ``system_frequency``, default 50 Hz, as PGM's); both ends must have the
                    same ``u_rated`` (PGM refuses otherwise)
generic_branch      ``y_s = 1 / (r1 + j x1)``, ``y_sh = g1 + j b1``, ratio ``N = k e^{j theta}``
transformer         PGM's model (``transformer.hpp``): the tap moves ``u1`` (``tap_side``
                    from) or ``u2`` by ``tap_direction (tap_pos - tap_nom) tap_size``
                    (``tap_direction = +1`` if ``tap_max > tap_min`` else -1; ``tap_pos``
                    clipped to the tap range, missing -> ``tap_nom``, missing -> 0);
                    ``uk``, ``pk`` interpolated linearly towards ``uk_min/max``,
                    ``pk_min/max``; ``|z| = |uk| u2^2 / sn``, ``R = pk u2^2 / sn^2``,
                    ``X = sign(uk) sqrt(|z|^2 - R^2)``; ``|y_m| = i0 sn / u2^2``,
                    ``G_m = p0 / u2^2``, ``B_m = -sqrt(|y_m|^2 - G_m^2)``; ratio
                    ``N = (u1 / u2) / (u_rated,from / u_rated,to) e^{j clock 30deg}``
==================  =====================================================================

A branch is PGM's pi model: ``Y_tt = y_s + y_sh/2``, ``Y_ff = Y_tt / |N|^2``,
``Y_ft = -y_s / conj(N)``, ``Y_tf = -y_s / N`` -- MATPOWER's, with ``BR_R + j BR_X = 1/y_s``,
``BR_B = Im y_sh``, ``TAP = |N|``, ``SHIFT = angle(N)`` in degrees.  A MATPOWER branch has no
shunt *conductance*: ``Re y_sh`` (``tan1``, ``g1``, ``p0``) goes to the bus shunts of its
ends, ``GS += Re(y_sh) / 2 / |N|^2`` at the from bus and ``Re(y_sh) / 2`` at the to bus.  The
admittance matrix, and so every injection and voltage, is then PGM's exactly; a branch
*flow* or *current* is not (it misses ``Re(y_sh)/2 |V|^2``), so a power or current sensor on
a branch with shunt conductance is refused.  A branch with one end open (PGM's
``from_status`` xor ``to_status``) is PGM's open-ended shunt
``y_sh/2 + 1 / (1/y_s + 2/y_sh)`` at the connected end (over ``|N|^2`` at the from end):
a bus shunt there, and the branch row out of service (``BR_STATUS = 0``); both ends open:
out of service.  Sensors on an out-of-service branch are refused.

Branch rows are, in this order, the ``line`` rows, the ``generic_branch`` rows and the
``transformer`` rows, each in table order: ``MeasurementSet.branch`` indexes that list.

* ``source`` (status 1): its node is a reference bus (type 3) with ``VM = u_ref`` and
  ``VA = u_ref_angle`` (degrees), of the first source at that node; each source is a
  generator row.  Of several source nodes the power flow holds every magnitude and angle (as
  PGM's sources do), the estimate only the slack's (the first source node in node order).
  A node without a path to the first source node (in node order) over branches in service
  at both ends (PGM leaves it at ``u = 0``) is refused, naming its node id.  The source impedance
  (``sk``, ``rx_ratio``) is not represented: it is outside the network the estimator sees
  (the source's injection is a free unknown).
* ``sym_load`` / ``sym_gen`` (status 1): ``PD, QD`` (MW, MVAr) = loads minus generators,
  ``p_specified, q_specified`` (W, var), NaN read as 0.  They do not enter the estimate.
  The ``type`` (``LoadGenType``) is checked but not kept: the Network's loads are constant
  power, so ``solve_power_flow`` differs from PGM's power flow at const_impedance and
  const_current loads (the estimate does not use load models).
  A node without source where they give ``PD = QD = 0`` (NaN powers, as a state-estimation
  input may leave them, or powers that cancel) gets a generator row with ``PG = QG = 0``:
  it is then not a zero-injection bus of the Network (:func:`pmuse_opt.place_pmus`,
  ``synthesize(zero_injection=True)``), as it is not one of PGM's.
* ``shunt`` (status 1): ``GS = g1 u_rated^2 / 1e6``, ``BS = b1 u_rated^2 / 1e6`` (MW, MVAr
  at 1 p.u.), in the admittance matrix as in PGM.

Measurements (per unit on ``base_mva`` and the node's ``u_rated``)
------------------------------------------------------------------
=========================  ================================================================
PGM sensor                 pmuse rows
=========================  ================================================================
sym_voltage_sensor,        ``vm2 = (u_measured / u_rated)^2``, sigma ``2 |u| s``,
angle NaN                  ``s = u_sigma / u_rated`` (first-order propagation of the
                           magnitude error through the square)
sym_voltage_sensor with    ``v_re = |u| cos(a)``, ``v_im = |u| sin(a)``; PGM weighs magnitude
u_angle_measured ``a``     and angle, each with ``s`` (p.u., rad); to first order the
                           Cartesian errors have variances ``s^2 (cos^2 a + |u|^2 sin^2 a)``
                           and ``s^2 (sin^2 a + |u|^2 cos^2 a)`` and a covariance that is
                           dropped here (it vanishes for ``|u| = 1``)
sym_power_sensor, node     ``p_inj``, ``q_inj`` (PGM's node sensor is the generator-positive
                           injection without the shunts, pmuse's too)
sym_power_sensor,          ``p_flow``, ``q_flow`` on the branch row, side ``from`` / ``to``
branch_from / branch_to    (power into the branch at that end)
sym_power_sensor, load /   summed per node to ``p_inj``, ``q_inj``: ``+`` for generator and
generator / source         source, ``-`` for load (PGM's reference directions); sensors on
                           one appliance are merged first (weighted mean
                           ``sum(z/s^2) / sum(1/s^2)``, ``s^-2 = sum s_k^-2``), the node's
                           variance is the sum.  Every in-service load, generator and
                           source at that node must be measured (else the injection is
                           unknown): refused otherwise
sym_current_sensor,        ``i_re``, ``i_im`` of ``I = i e^{j a}`` in units of
global_angle               ``I_base = S_base / (sqrt(3) u_rated)`` of the measured side;
                           variances ``s_i^2 cos^2 a + (|I| s_a)^2 sin^2 a`` and
                           ``s_i^2 sin^2 a + (|I| s_a)^2 cos^2 a`` (covariance dropped)
sym_current_sensor,        ``im2 = (i / I_base)^2``, sigma ``2 |i| s_i`` (first order)
angle NaN
=========================  ================================================================

Power sigmas: ``p_sigma``, ``q_sigma`` when both are given, else ``power_sigma / sqrt(2)``
for each (PGM's ``power_sigma^2 / 2`` variance), divided by ``S_base``.  A sensor whose sigma
is infinite is disabled in PGM and left out here.  Refused: ``shunt`` and three-winding
terminal types, local-angle current sensors (their phasor depends on the estimated voltage
angle), a measured object of the wrong type or out of service, NaN measured values,
non-positive or NaN sigmas, an input current magnitude of 0 without an angle (its ``im2``
sigma would be 0; a scenario's 0 keeps the input's sigma).

PGM takes a node with no in-service load, generator or source as an exact zero injection:
such nodes get ``p_inj = q_inj = 0`` pseudo-measurements (source ``"pseudo"``, sigma
:data:`pmuse_opt.measurements.ZERO_INJECTION_SIGMA`, handled by the estimator as
constraints), after the sensor rows.  Several voltage sensors at one node stay separate
rows (PGM merges them and drops the angle when one of them has none).

Row order: voltage sensors (table order: ``vm2``, or ``v_re`` then ``v_im``), power sensors
on nodes and branches (table order, ``p`` then ``q``), appliance injections (node order),
current sensors (table order), zero injections (node order).

Batch updates
-------------
With ``update_data`` (a PGM batch update dataset: per component a dense array of shape
``(T, n)``, or a sparse ``{"indptr": (T+1,), "data": (k,)}``, row-based or columnar) the
function also returns ``values`` of shape ``(T, len(ms))``: the measured values of each
scenario in the rows of ``ms`` (same conversions; a NaN in the update keeps the input's
value, as PGM does).  Rows of a dense update without ids are taken in input order, as PGM
takes them.  Only sensor components may be updated, only in their measured values: an
update of a sigma, of a status, or that gives an angle to a sensor whose input has none
would change the measurement set and is refused.  ``ms`` keeps the input's values;
``ms.replace(value=values[t])`` is the set of scenario ``t``.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..errors import CaseError, MeasurementError
from ..measurements import ZERO_INJECTION_SIGMA, MeasurementSet

__all__ = ["from_power_grid_model"]

_NETWORK = ("node", "line", "generic_branch", "transformer", "source", "sym_load",
            "sym_gen", "shunt")
_SENSORS = ("sym_voltage_sensor", "sym_power_sensor", "sym_current_sensor")
_BRANCHES = ("line", "generic_branch", "transformer")
_APPLIANCES = ("source", "sym_load", "sym_gen", "shunt")
_NA_INT8 = -128


def _pgm():
    try:
        import power_grid_model as pgm
    except ImportError:
        raise CaseError("from_power_grid_model needs power-grid-model: "
                        "pip install 'pmuse_opt[pgm]'") from None
    return pgm


def _name(c) -> str:
    return str(getattr(c, "value", c))


def _put(err, comp, out, k, v):
    """``out[k] = v`` when every value survives the cast to PGM's dtype exactly."""
    v = np.asarray(v)
    if v.dtype.kind not in "biuf":
        raise err(f"component {comp!r}: attribute {k!r} must be numeric; got dtype {v.dtype}")
    try:
        with np.errstate(invalid="ignore", over="ignore"):
            out[k] = v
    except (TypeError, ValueError) as exc:
        raise err(f"component {comp!r}: attribute {k!r} does not fit PGM's dtype: "
                  f"{exc}") from None
    src = v.astype(float)
    got = np.broadcast_to(out[k], src.shape).astype(float)
    lost = ~((got == src) | (np.isnan(got) & np.isnan(src)))
    if out[k].dtype.kind == "i" and np.isnan(src).any():  # NaN: PGM's integer null
        out[k][np.broadcast_to(np.isnan(src), out[k].shape)] = np.iinfo(out[k].dtype).min
        lost &= ~np.isnan(src)
    if lost.any():
        at = np.unravel_index(int(np.flatnonzero(lost.ravel())[0]), src.shape)
        raise err(f"component {comp!r}: attribute {k!r} = {src[at]!r} (at {tuple(map(int, at))}) "
                  f"is not a value of PGM's dtype {out[k].dtype} (it would become "
                  f"{got[at]!r})")


def _as_table(pgm, comp: str, arr, dataset_type, *, batch: bool, err):
    """A component's data as a structured array of PGM's dtype (row-based)."""
    dt = pgm.power_grid_meta_data[dataset_type][comp].dtype
    if isinstance(arr, Mapping):  # columnar: {attribute: array}
        cols = {str(k): np.asarray(v) for k, v in arr.items()}
        unknown = sorted(set(cols) - set(dt.names))
        if unknown:
            raise err(f"component {comp!r}: unknown attribute {unknown[0]!r}; PGM's "
                      f"{comp} has {list(dt.names)}")
        shapes = {v.shape for v in cols.values()}
        if len(shapes) != 1:
            raise err(f"component {comp!r}: columnar attributes of different shapes {shapes}")
        shape = shapes.pop()
        if len(shape) not in ((1, 2) if batch else (1,)):
            raise err(f"component {comp!r}: expected {'1-D or 2-D' if batch else '1-D'} "
                      f"attributes; got shape {shape}")
        out = pgm.initialize_array(dataset_type, comp, shape)
        for k, v in cols.items():
            _put(err, comp, out, k, v)
        return out
    if not isinstance(arr, np.ndarray) or arr.dtype.names is None:
        raise err(f"component {comp!r} must be a structured numpy array made by "
                  f"power_grid_model.initialize_array (or a columnar dict); got "
                  f"{type(arr).__name__}")
    unknown = [n for n in arr.dtype.names if n not in dt.names]
    if unknown:
        raise err(f"component {comp!r}: unknown attribute {unknown[0]!r}; PGM's {comp} has "
                  f"{list(dt.names)}")
    if arr.dtype != dt:
        out = pgm.initialize_array(dataset_type, comp, arr.shape)
        for n in arr.dtype.names:
            _put(err, comp, out, n, arr[n])
        arr = out
    if arr.ndim != (2 if batch else 1) and not (batch and arr.ndim == 1):
        raise err(f"component {comp!r}: expected a {'2' if batch else '1'}-D array; got "
                  f"shape {arr.shape}")
    return arr


def _fail_rows(err, comp, table, bad, what):
    if np.any(bad):
        r = int(np.flatnonzero(bad)[0])
        raise err(f"component {comp!r} row {r} (id {int(table['id'][r])}): {what(r)}")


def _check_status(err, comp, t, field):
    s = t[field]
    _fail_rows(err, comp, t, ~np.isin(s, (0, 1)),
               lambda r: f"`{field}` must be 0 or 1; got {int(s[r])}")


def _finite(err, comp, t, field, *, positive=False, nonneg=False, allow_nan=False):
    v = t[field].astype(float)
    bad = ~np.isfinite(v) if not allow_nan else np.isinf(v)
    _fail_rows(err, comp, t, bad, lambda r: f"`{field}` must be finite; got {v[r]}")
    if positive:
        _fail_rows(err, comp, t, v <= 0, lambda r: f"`{field}` must be > 0; got {v[r]}")
    if nonneg:
        _fail_rows(err, comp, t, v < 0, lambda r: f"`{field}` must be >= 0; got {v[r]}")
    return v


# ---------------------------------------------------------------------- entry point
def from_power_grid_model(input_data, *, update_data=None, base_mva: float = 1.0,
                          system_frequency: float = 50.0):
    r"""A :class:`~pmuse_opt.network.Network` and a
    :class:`~pmuse_opt.measurements.MeasurementSet` from a power-grid-model input dataset.

    See the module docstring for the mapping (per unit, branch model, sensor conversions,
    zero injections, row order).

    Parameters
    ----------
    input_data : dict
        Symmetric PGM input dataset ``{component: structured array}`` (``node``, ``line``,
        ``generic_branch``, ``transformer``, ``source``, ``sym_load``, ``sym_gen``,
        ``shunt``, ``sym_voltage_sensor``, ``sym_power_sensor``, ``sym_current_sensor``).
    update_data : dict, optional
        PGM batch update dataset of the sensors (dense ``(T, n)`` arrays or sparse
        ``{"indptr", "data"}``).  When given, the measured values of each scenario are
        returned as well.
    base_mva : float
        Power base of the per-unit system (default 1 MVA, PGM's).
    system_frequency : float
        Hz, for the line capacitances ``c1`` (PGM's default 50).

    Returns
    -------
    (Network, MeasurementSet) or (Network, MeasurementSet, ndarray)
        ``values`` of shape ``(T, len(ms))``: row ``t`` holds the per-unit values of
        scenario ``t`` in the rows of ``ms``.

    Raises
    ------
    CaseError
        power-grid-model missing; an invalid or unsupported network component or row.
    MeasurementError
        An invalid or unsupported sensor row or update.
    """
    pgm = _pgm()
    from power_grid_model import DatasetType

    if isinstance(base_mva, bool) or not isinstance(base_mva, (int, float, np.integer,
                                                               np.floating)) \
            or not (math.isfinite(base_mva) and base_mva > 0):
        raise CaseError(f"`base_mva` must be a positive finite number; got {base_mva!r}")
    if isinstance(system_frequency, bool) or not isinstance(
            system_frequency, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(system_frequency) and system_frequency > 0):
        raise CaseError(f"`system_frequency` must be a positive finite number (Hz); got "
                        f"{system_frequency!r}")
    if not isinstance(input_data, Mapping):
        raise CaseError(f"`input_data` must be a PGM input dataset (a dict of component -> "
                        f"array); got {type(input_data).__name__}")
    known = set(pgm.power_grid_meta_data[DatasetType.input])
    data: dict[str, np.ndarray] = {}
    for c, arr in input_data.items():
        comp = _name(c)
        if comp not in known:
            raise CaseError(f"`input_data`: {comp!r} is not a power-grid-model component")
        if comp not in _NETWORK + _SENSORS:
            raise CaseError(f"`input_data`: component {comp!r} is not supported by "
                            f"from_power_grid_model (supported: {_NETWORK + _SENSORS})")
        err = MeasurementError if comp in _SENSORS else CaseError
        data[comp] = _as_table(pgm, comp, arr, DatasetType.input, batch=False, err=err)
    if data.get("node") is None or data["node"].size == 0:
        raise CaseError("`input_data` has no `node` rows")
    s_base = float(base_mva) * 1e6
    ids = _check_ids(data)
    net_parts = _network(pgm, data, ids, s_base, float(system_frequency))
    rows = _sensor_rows(pgm, data, ids, net_parts, s_base)
    from ..network import load_case

    net = load_case(net_parts["ppc"])
    ms = MeasurementSet(kind=rows["kind"], bus=rows["bus"], branch=rows["branch"],
                        side=rows["side"], value=rows["value"], sigma=rows["sigma"],
                        t=np.full(rows["kind"].size, np.nan), source=rows["source"])
    if update_data is None:
        return net, ms
    values = _batch_values(pgm, data, ids, net_parts, s_base, update_data, rows)
    return net, ms, values


# ---------------------------------------------------------------------- ids
def _check_ids(data):
    """Component of every id; ids unique across components (PGM's rule)."""
    where: dict[int, tuple[str, int]] = {}
    for comp, t in data.items():
        err = MeasurementError if comp in _SENSORS else CaseError
        idv = t["id"]
        _fail_rows(err, comp, t, idv == np.iinfo(np.int32).min,
                   lambda r: "`id` is missing")
        for r, i in enumerate(idv.tolist()):
            if i in where:
                c0, r0 = where[i]
                raise err(f"component {comp!r} row {r}: id {i} is already used by "
                          f"component {c0!r} row {r0} (PGM ids are unique across components)")
            where[i] = (comp, r)
    return where


def _ref(err, comp, t, field, ids, allowed):
    """Rows of ``t[field]`` as (component, row) of the referenced object."""
    out_c, out_r = [], []
    for r, i in enumerate(t[field].tolist()):
        hit = ids.get(i)
        if hit is None or hit[0] not in allowed:
            got = "no component" if hit is None else f"a {hit[0]}"
            raise err(f"component {comp!r} row {r} (id {int(t['id'][r])}): `{field}` = {i} "
                      f"must be the id of a {' or '.join(allowed)}; it is {got}")
        out_c.append(hit[0])
        out_r.append(hit[1])
    return out_c, np.array(out_r, dtype=np.int64)


# ---------------------------------------------------------------------- network
def _network(pgm, data, ids, s_base, freq):
    node = data["node"]
    u = _finite(CaseError, "node", node, "u_rated", positive=True)
    n = node.size
    shift = max(0, 1 - int(node["id"].min()))
    bus_id = node["id"].astype(np.int64) + shift
    gs, bs = np.zeros(n), np.zeros(n)
    pd_, qd_ = np.zeros(n), np.zeros(n)
    rows_br = []          # (f, t, y_s, y_sh, N, status, comp, row)
    branch_index = {}     # (comp, row) -> branch row
    g_shunt = []          # branch rows with shunt conductance
    for comp in _BRANCHES:
        t = data.get(comp)
        if t is None or t.size == 0:
            continue
        for fld in ("from_status", "to_status"):
            _check_status(CaseError, comp, t, fld)
        _, f = _ref(CaseError, comp, t, "from_node", ids, ("node",))
        _, to = _ref(CaseError, comp, t, "to_node", ids, ("node",))
        _fail_rows(CaseError, comp, t, f == to,
                   lambda r: "`from_node` and `to_node` are the same node")
        y_s, y_sh, N = _branch_params(comp, t, u[f], u[to], s_base, freq)
        for r in range(t.size):
            k = len(rows_br)
            branch_index[(comp, r)] = k
            rows_br.append((f[r], to[r], y_s[r], y_sh[r], N[r],
                            int(t["from_status"][r]), int(t["to_status"][r])))
    br = np.zeros((max(len(rows_br), 1), 13))
    in_service = np.zeros(len(rows_br), dtype=bool)
    for k, (f, to, ys, ysh, N, sf, st) in enumerate(rows_br):
        z = 1.0 / ys
        a = abs(N)
        br[k, :11] = [bus_id[f], bus_id[to], z.real, z.imag, ysh.imag, 0, 0, 0, a,
                      math.degrees(np.angle(N)), 0]
        if sf and st:
            br[k, 10] = 1
            in_service[k] = True
            if ysh.real != 0:
                gs[f] += ysh.real / 2 / a ** 2
                gs[to] += ysh.real / 2
                g_shunt.append(k)
        elif sf or st:
            sh = 0j if abs(ysh) < 1e-14 else 0.5 * ysh + 1.0 / (1.0 / ys + 2.0 / ysh)
            if sf:
                gs[f] += (sh / a ** 2).real
                bs[f] += (sh / a ** 2).imag
            else:
                gs[to] += sh.real
                bs[to] += sh.imag
    if not rows_br:  # a single node: MATPOWER needs a branch table; an out-of-service row
        br[0, :11] = [bus_id[0], bus_id[0], 0, 1, 0, 0, 0, 0, 1, 0, 0]
    # appliances
    bus_type = np.ones(n)
    vm, va = np.ones(n), np.zeros(n)
    gen = []
    connected = np.zeros(n, dtype=bool)    # an in-service load, generator or source
    appl_node = {}
    for comp in _APPLIANCES:
        t = data.get(comp)
        if t is None or t.size == 0:
            continue
        _check_status(CaseError, comp, t, "status")
        _, nd = _ref(CaseError, comp, t, "node", ids, ("node",))
        on = t["status"] == 1
        appl_node[comp] = nd
        if comp == "source":
            uref = t["u_ref"].astype(float)
            _fail_rows(CaseError, comp, t, on & ~(np.isfinite(uref) & (uref > 0)),
                       lambda r: f"`u_ref` must be positive and finite; got {uref[r]}")
            ang = np.where(np.isnan(t["u_ref_angle"]), 0.0, t["u_ref_angle"].astype(float))
            _fail_rows(CaseError, comp, t, ~np.isfinite(ang),
                       lambda r: f"`u_ref_angle` must be finite; got {ang[r]}")
            for r in np.flatnonzero(on):
                b = nd[r]
                if bus_type[b] != 3:  # PGM's source holds magnitude and angle
                    bus_type[b] = 3
                    vm[b], va[b] = uref[r], math.degrees(ang[r])
                gen.append([bus_id[b], 0, 0, 0, 0, uref[r], s_base / 1e6, 1, 0, 0])
            connected[nd[on]] = True
        elif comp in ("sym_load", "sym_gen"):
            sign = 1.0 if comp == "sym_load" else -1.0
            _fail_rows(CaseError, comp, t, ~np.isin(t["type"], (0, 1, 2)),
                       lambda r: f"`type` must be a LoadGenType (0 const_power, 1 "
                                 f"const_impedance, 2 const_current); got {int(t['type'][r])}")
            for fld in ("p_specified", "q_specified"):
                v = t[fld].astype(float)
                _fail_rows(CaseError, comp, t, np.isinf(v),
                           lambda r: f"`{fld}` must be finite or NaN; got {v[r]}")
            p = np.where(np.isnan(t["p_specified"]), 0.0, t["p_specified"]) * on
            q = np.where(np.isnan(t["q_specified"]), 0.0, t["q_specified"]) * on
            np.add.at(pd_, nd, sign * p / 1e6)
            np.add.at(qd_, nd, sign * q / 1e6)
            connected[nd[on]] = True
        else:  # shunt
            g = _finite(CaseError, comp, t, "g1")
            b = _finite(CaseError, comp, t, "b1")
            y_base = s_base / u[nd] ** 2
            np.add.at(gs, nd, on * g / y_base)
            np.add.at(bs, nd, on * b / y_base)
    if not (bus_type == 3).any():
        raise CaseError("`input_data` has no in-service `source`: the reference bus of the "
                        "network is PGM's source")
    # every node must be tied to the reference source (load_case refuses a bus that is not,
    # but names it by its bus id, the node id shifted, and by MATPOWER's remedies)
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    tied = [(b[0], b[1]) for b in rows_br if b[5] and b[6]]
    ends = np.array(tied, dtype=np.int64).reshape(-1, 2)
    _, comp = connected_components(sp.coo_matrix((np.ones(len(tied)), (ends[:, 0], ends[:, 1])),
                                                 shape=(n, n)), directed=False)
    ref = int(np.flatnonzero(bus_type == 3)[0])
    cut = np.flatnonzero(comp != comp[ref])
    if cut.size:
        nid = node["id"]
        raise CaseError(f"`input_data`: node id {int(nid[cut[0]])} (row {int(cut[0])})"
                        + (f" and {cut.size - 1} other node(s)" if cut.size > 1 else "")
                        + (" has" if cut.size == 1 else " have")
                        + f" no path to the reference source's node id {int(nid[ref])} "
                        "over branches in service at both ends (power-grid-model leaves such "
                        "a node at u = 0, or solves it from a source of its own); a pmuse "
                        "Network is the reference's island: leave those nodes out or put a "
                        "branch to them in service")
    mva = s_base / 1e6
    bus = np.zeros((n, 13))
    bus[:, 0] = bus_id
    bus[:, 1] = bus_type
    bus[:, 2], bus[:, 3] = pd_, qd_
    bus[:, 4], bus[:, 5] = gs * mva, bs * mva
    bus[:, 6] = 1
    bus[:, 7], bus[:, 8] = vm, va
    bus[:, 9] = u / 1e3
    bus[:, 10] = 1
    bus[:, 11], bus[:, 12] = 2.0, 0.0
    # an in-service load or generator makes its node's injection unknown even where its
    # powers are not given (NaN, read as 0) or cancel: a generator row with PG = QG = 0 keeps
    # such a node out of Network.zero_injection_buses (place_pmus, synthesize), as PGM keeps
    # it out of its zero injections
    sourced = {int(g[0]) for g in gen}
    for k in np.flatnonzero(connected & (pd_ == 0) & (qd_ == 0)):
        if int(bus_id[k]) not in sourced:
            gen.append([bus_id[k], 0, 0, 0, 0, 1.0, s_base / 1e6, 1, 0, 0])
    gen_t = np.zeros((len(gen), 21))
    gen_t[:, :10] = np.array(gen)
    ppc = {"name": "power_grid_model", "baseMVA": mva, "bus": bus, "gen": gen_t, "branch": br}
    return {"ppc": ppc, "u": u, "bus_id": bus_id, "branch_index": branch_index,
            "branches": rows_br, "in_service": in_service, "g_shunt": set(g_shunt),
            "connected": connected, "appl_node": appl_node}


def _branch_params(comp, t, u_f, u_t, s_base, freq):
    """Per-unit series admittance, shunt admittance (to-side base) and ratio N per row."""
    y_base = s_base / u_t ** 2
    if comp == "line":
        r1, x1 = (_finite(CaseError, comp, t, f) for f in ("r1", "x1"))
        c1, tan1 = (_finite(CaseError, comp, t, f) for f in ("c1", "tan1"))
        _fail_rows(CaseError, comp, t, np.abs(u_f - u_t) > 1e-8 * np.maximum(u_f, u_t),
                   lambda r: f"a line connects nodes of different u_rated ({u_f[r]} V, "
                             f"{u_t[r]} V); use a transformer or generic_branch")
        _fail_rows(CaseError, comp, t, (r1 == 0) & (x1 == 0), lambda r: "r1 = x1 = 0")
        y_s = 1.0 / (r1 + 1j * x1) / y_base
        y_sh = 2 * np.pi * freq * c1 * (tan1 + 1j) / y_base
        return y_s, y_sh, np.ones(t.size, dtype=complex)
    if comp == "generic_branch":
        r1, x1, g1, b1 = (_finite(CaseError, comp, t, f) for f in ("r1", "x1", "g1", "b1"))
        k = _finite(CaseError, comp, t, "k", allow_nan=True)
        theta = _finite(CaseError, comp, t, "theta", allow_nan=True)
        k = np.where(np.isnan(k), 1.0, k)
        theta = np.where(np.isnan(theta), 0.0, np.fmod(theta, 2 * np.pi))
        _fail_rows(CaseError, comp, t, k <= 0, lambda r: f"`k` must be > 0; got {k[r]}")
        _fail_rows(CaseError, comp, t, (r1 == 0) & (x1 == 0), lambda r: "r1 = x1 = 0")
        y_s = 1.0 / (r1 + 1j * x1) / y_base
        y_sh = (g1 + 1j * b1) / y_base
        return y_s, y_sh, k * np.exp(1j * theta)
    # transformer
    u1, u2, sn = (_finite(CaseError, comp, t, f, positive=True) for f in ("u1", "u2", "sn"))
    uk = _finite(CaseError, comp, t, "uk")
    pk, i0, p0 = (_finite(CaseError, comp, t, f, nonneg=True) for f in ("pk", "i0", "p0"))
    _fail_rows(CaseError, comp, t, ~((uk > 0) & (uk < 1)),
               lambda r: f"`uk` must be in (0, 1); got {uk[r]}")
    _fail_rows(CaseError, comp, t, uk < pk / sn,
               lambda r: f"`uk` = {uk[r]} must be >= pk / sn = {pk[r] / sn[r]}")
    _fail_rows(CaseError, comp, t, ~((i0 >= p0 / sn) & (i0 < 1)),
               lambda r: f"`i0` = {i0[r]} must be >= p0 / sn and < 1")
    _fail_rows(CaseError, comp, t, ~np.isin(t["tap_side"], (0, 1)),
               lambda r: f"`tap_side` must be a BranchSide (0 from, 1 to); got "
                         f"{int(t['tap_side'][r])}")
    for fld in ("tap_min", "tap_max"):
        _fail_rows(CaseError, comp, t, t[fld] == _NA_INT8, lambda r, f=fld: f"`{f}` is missing")
    tap_size = _finite(CaseError, comp, t, "tap_size", nonneg=True)
    clock = t["clock"].astype(int)
    _fail_rows(CaseError, comp, t, (clock < 0) | (clock > 12),
               lambda r: f"`clock` must be 0..12; got {clock[r]}")
    for fld in ("winding_from", "winding_to"):
        _fail_rows(CaseError, comp, t, ~np.isin(t[fld], (0, 1, 2, 3, 4)),
                   lambda r, f=fld: f"`{f}` must be a WindingType (0 wye, 1 wye_n, 2 delta, "
                                    f"3 zigzag, 4 zigzag_n); got {int(t[f][r])}")
    wf, wt = t["winding_from"].astype(int), t["winding_to"].astype(int)
    wye_f, wye_t = np.isin(wf, (0, 1)), np.isin(wt, (0, 1))
    _fail_rows(CaseError, comp, t, (clock % 2 == 0) != (wye_f == wye_t),
               lambda r: f"`clock` {clock[r]} does not fit the windings ({wf[r]}, {wt[r]})")
    tmin, tmax = t["tap_min"].astype(float), t["tap_max"].astype(float)
    tnom = np.where(t["tap_nom"] == _NA_INT8, 0, t["tap_nom"]).astype(float)
    tpos = np.where(t["tap_pos"] == _NA_INT8, tnom, t["tap_pos"]).astype(float)
    tpos = np.clip(tpos, np.minimum(tmin, tmax), np.maximum(tmin, tmax))
    direction = np.where(tmax > tmin, 1.0, -1.0)
    step = direction * (tpos - tnom) * tap_size
    from_side = t["tap_side"] == 0
    uu1 = np.where(from_side, u1 + step, u1)
    uu2 = np.where(from_side, u2, u2 + step)
    _fail_rows(CaseError, comp, t, (uu1 <= 0) | (uu2 <= 0),
               lambda r: "the tap position makes a winding voltage <= 0")

    def adjust(x, xmin_f, xmax_f):
        xmin = np.where(np.isnan(t[xmin_f]), x, t[xmin_f])
        xmax = np.where(np.isnan(t[xmax_f]), x, t[xmax_f])
        upper = (tpos <= np.maximum(tnom, tmax)) & (tpos >= np.minimum(tnom, tmax))
        with np.errstate(divide="ignore", invalid="ignore"):
            inc_max = np.where(tmax == tnom, 0.0, (xmax - x) / (tmax - tnom))
            inc_min = np.where(tmin == tnom, 0.0, (xmin - x) / (tmin - tnom))
        return x + (tpos - tnom) * np.where(upper, inc_max, inc_min)

    uk_a = adjust(uk, "uk_min", "uk_max")
    pk_a = adjust(pk, "pk_min", "pk_max")
    z_abs = np.abs(uk_a) * uu2 ** 2 / sn
    z_re = pk_a * uu2 ** 2 / sn ** 2
    z_im = np.sign(np.where(uk_a >= 0, 1.0, -1.0)) * np.sqrt(np.maximum(z_abs ** 2 - z_re ** 2, 0))
    y_s = 1.0 / (z_re + 1j * z_im) / y_base
    y_abs = i0 * sn / uu2 ** 2
    g_m = p0 / uu2 ** 2
    b_m = -np.sqrt(np.maximum(y_abs ** 2 - g_m ** 2, 0))
    y_sh = (g_m + 1j * b_m) / y_base
    k = (uu1 / uu2) / (u_f / u_t)
    return y_s, y_sh, k * np.exp(1j * np.deg2rad(30.0 * (clock % 12)))


# ---------------------------------------------------------------------- sensors
def _sensor_rows(pgm, data, ids, parts, s_base, *, values_only=False):
    """The measurement rows of the sensors of ``data`` (see the module docstring);
    ``values_only``: for a batch scenario, whose sigmas are the input's."""
    from power_grid_model import AngleMeasurementType as AMT
    from power_grid_model import MeasuredTerminalType as MTT

    E = MeasurementError
    u, bus_id = parts["u"], parts["bus_id"]
    fr = np.array([b[0] for b in parts["branches"]], dtype=np.int64)
    to = np.array([b[1] for b in parts["branches"]], dtype=np.int64)
    kind, bus, branch, side, value, sigma, source = [], [], [], [], [], [], []

    def add(k, b, brn, sd, v, s, src="scada"):
        kind.append(k)
        bus.append(b)
        branch.append(brn)
        side.append(sd)
        value.append(v)
        sigma.append(s)
        source.append(src)

    def branch_row(comp, t, r, tc):
        """The pmuse branch row and side of a branch terminal, checked."""
        c, rr = tc
        k = parts["branch_index"][(c, rr)]
        if not parts["in_service"][k]:
            raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): the measured "
                    f"{c} (id {int(t['measured_object'][r])}) is not in service at both ends")
        if k in parts["g_shunt"]:
            raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): the measured "
                    f"{c} (id {int(t['measured_object'][r])}) has a shunt conductance, "
                    f"which a MATPOWER branch cannot carry (it is moved to the bus "
                    f"shunts, so the branch's flow is not PGM's)")
        return k

    # voltage sensors
    t = data.get("sym_voltage_sensor")
    if t is not None and t.size:
        comp = "sym_voltage_sensor"
        _, nd = _ref(E, comp, t, "measured_object", ids, ("node",))
        s_v = t["u_sigma"].astype(float)
        _fail_rows(E, comp, t, ~(s_v > 0), lambda r: f"`u_sigma` must be positive; got {s_v[r]}")
        um = t["u_measured"].astype(float)
        _fail_rows(E, comp, t, ~(np.isfinite(um) & (um > 0)),
                   lambda r: f"`u_measured` must be positive and finite; got {um[r]}")
        ang = t["u_angle_measured"].astype(float)
        _fail_rows(E, comp, t, np.isinf(ang), lambda r: f"`u_angle_measured` is {ang[r]}")
        for r in range(t.size):
            if np.isinf(s_v[r]):
                continue
            b, m, s = bus_id[nd[r]], um[r] / u[nd[r]], s_v[r] / u[nd[r]]
            if np.isnan(ang[r]):
                add("vm2", b, -1, "", m * m, 2 * m * s)
            else:
                c, sn_ = math.cos(ang[r]), math.sin(ang[r])
                add("v_re", b, -1, "", m * c, s * math.sqrt(c * c + m * m * sn_ * sn_), "pmu")
                add("v_im", b, -1, "", m * sn_, s * math.sqrt(sn_ * sn_ + m * m * c * c), "pmu")
    # power sensors
    appl: dict[tuple[str, int], list] = {}
    t = data.get("sym_power_sensor")
    if t is not None and t.size:
        comp = "sym_power_sensor"
        term = t["measured_terminal_type"].astype(int)
        allowed = {int(MTT.node): ("node",), int(MTT.branch_from): _BRANCHES,
                   int(MTT.branch_to): _BRANCHES, int(MTT.load): ("sym_load",),
                   int(MTT.generator): ("sym_gen",), int(MTT.source): ("source",)}
        _fail_rows(E, comp, t, ~np.isin(term, list(allowed)),
                   lambda r: f"`measured_terminal_type` {_term_name(MTT, term[r])} is not "
                             f"supported (node, branch_from, branch_to, load, generator, "
                             f"source)")
        pm, qm = t["p_measured"].astype(float), t["q_measured"].astype(float)
        for fld, v in (("p_measured", pm), ("q_measured", qm)):
            _fail_rows(E, comp, t, ~np.isfinite(v), lambda r, f=fld, v=v: f"`{f}` must be "
                                                                          f"finite; got {v[r]}")
        sp, sq, sa = (t[f].astype(float) for f in ("p_sigma", "q_sigma", "power_sigma"))
        both = ~np.isnan(sp) & ~np.isnan(sq)
        _fail_rows(E, comp, t, np.isnan(sp) != np.isnan(sq),
                   lambda r: "give both `p_sigma` and `q_sigma` or neither (PGM: undefined)")
        _fail_rows(E, comp, t, both & ~((sp > 0) & (sq > 0)),
                   lambda r: f"`p_sigma`, `q_sigma` must be positive; got {sp[r]}, {sq[r]}")
        _fail_rows(E, comp, t, ~both & ~(sa > 0),
                   lambda r: f"`power_sigma` must be positive (p_sigma, q_sigma not given); "
                             f"got {sa[r]}")
        s_p = np.where(both, sp, sa / math.sqrt(2)) / s_base
        s_q = np.where(both, sq, sa / math.sqrt(2)) / s_base
        off = np.isinf(s_p) | np.isinf(s_q)
        for r in range(t.size):
            hit = ids.get(int(t["measured_object"][r]))
            ok = allowed.get(int(term[r]))
            if hit is None or hit[0] not in ok:
                raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): "
                        f"`measured_object` = {int(t['measured_object'][r])} must be a "
                        f"{' or '.join(ok)} for terminal type {_term_name(MTT, term[r])}; it "
                        f"is {'no component' if hit is None else 'a ' + hit[0]}")
            if off[r]:
                continue
            p, q = pm[r] / s_base, qm[r] / s_base
            if term[r] == MTT.node:
                b = bus_id[hit[1]]
                add("p_inj", b, -1, "", p, s_p[r])
                add("q_inj", b, -1, "", q, s_q[r])
            elif term[r] in (MTT.branch_from, MTT.branch_to):
                k = branch_row(comp, t, r, hit)
                sd = "from" if term[r] == MTT.branch_from else "to"
                add("p_flow", -1, k, sd, p, s_p[r])
                add("q_flow", -1, k, sd, q, s_q[r])
            else:
                ap = data[hit[0]]
                if ap["status"][hit[1]] != 1:
                    raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): the measured "
                            f"{hit[0]} (id {int(t['measured_object'][r])}) is out of service")
                appl.setdefault(hit, []).append((p, q, s_p[r], s_q[r]))
    # appliance sensors -> node injections
    if appl:
        per_node: dict[int, list] = {}
        for (c, rr), lst in appl.items():
            w_p = sum(1 / x[2] ** 2 for x in lst)
            w_q = sum(1 / x[3] ** 2 for x in lst)
            p = sum(x[0] / x[2] ** 2 for x in lst) / w_p
            q = sum(x[1] / x[3] ** 2 for x in lst) / w_q
            sign = -1.0 if c == "sym_load" else 1.0
            nd = int(parts["appl_node"][c][rr])
            per_node.setdefault(nd, []).append((sign * p, sign * q, 1 / w_p, 1 / w_q))
        for nd in sorted(per_node):
            for c in ("source", "sym_load", "sym_gen"):
                if c not in parts["appl_node"]:
                    continue
                tt = data[c]
                for rr in np.flatnonzero((parts["appl_node"][c] == nd) & (tt["status"] == 1)):
                    if (c, int(rr)) not in appl:
                        raise E(f"component 'sym_power_sensor': node id "
                                f"{int(data['node']['id'][nd])} has appliance sensors but its "
                                f"{c} row {int(rr)} (id {int(tt['id'][rr])}) is not measured: "
                                f"the node's injection is not known (measure it, or use one "
                                f"sensor with measured_terminal_type node)")
            lst = per_node[nd]
            b = bus_id[nd]
            add("p_inj", b, -1, "", sum(x[0] for x in lst), math.sqrt(sum(x[2] for x in lst)))
            add("q_inj", b, -1, "", sum(x[1] for x in lst), math.sqrt(sum(x[3] for x in lst)))
    # current sensors
    t = data.get("sym_current_sensor")
    if t is not None and t.size:
        comp = "sym_current_sensor"
        term = t["measured_terminal_type"].astype(int)
        _fail_rows(E, comp, t, ~np.isin(term, (int(MTT.branch_from), int(MTT.branch_to))),
                   lambda r: f"`measured_terminal_type` {_term_name(MTT, term[r])} is not "
                             f"supported (branch_from, branch_to)")
        amt = t["angle_measurement_type"].astype(int)
        _fail_rows(E, comp, t, amt == int(AMT.local_angle),
                   lambda r: "local_angle current sensors are not supported (the phasor "
                             "depends on the estimated voltage angle); use global_angle")
        _fail_rows(E, comp, t, amt != int(AMT.global_angle),
                   lambda r: f"`angle_measurement_type` must be an AngleMeasurementType; got "
                             f"{amt[r]}")
        im = t["i_measured"].astype(float)
        _fail_rows(E, comp, t, ~(np.isfinite(im) & (im >= 0)),
                   lambda r: f"`i_measured` must be finite and >= 0; got {im[r]}")
        ia = t["i_angle_measured"].astype(float)
        _fail_rows(E, comp, t, np.isinf(ia), lambda r: f"`i_angle_measured` is {ia[r]}")
        si = t["i_sigma"].astype(float)
        _fail_rows(E, comp, t, ~(si > 0), lambda r: f"`i_sigma` must be positive; got {si[r]}")
        sa = t["i_angle_sigma"].astype(float)
        _fail_rows(E, comp, t, ~np.isnan(ia) & ~(sa > 0),
                   lambda r: f"`i_angle_sigma` must be positive; got {sa[r]}")
        for r in range(t.size):
            hit = ids.get(int(t["measured_object"][r]))
            if hit is None or hit[0] not in _BRANCHES:
                raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): "
                        f"`measured_object` = {int(t['measured_object'][r])} must be a "
                        f"{' or '.join(_BRANCHES)}; it is "
                        f"{'no component' if hit is None else 'a ' + hit[0]}")
            k = branch_row(comp, t, r, hit)
            if np.isinf(si[r]) or (not np.isnan(ia[r]) and np.isinf(sa[r])):
                continue
            frm = term[r] == MTT.branch_from
            ub = u[fr[k] if frm else to[k]]
            i_base = s_base / (math.sqrt(3) * ub)
            m, s = im[r] / i_base, si[r] / i_base
            sd = "from" if frm else "to"
            if np.isnan(ia[r]):
                if m == 0 and not values_only:
                    raise E(f"component {comp!r} row {r} (id {int(t['id'][r])}): "
                            f"`i_measured` is 0 without an angle: the first-order sigma "
                            f"2 |i| s of the squared magnitude is 0 (give an angle, or leave "
                            f"the sensor out)")
                add("im2", -1, k, sd, m * m, 2 * m * s)
            else:
                c, sn_ = math.cos(ia[r]), math.sin(ia[r])
                sr = math.sqrt((s * c) ** 2 + (m * sa[r] * sn_) ** 2)
                si_ = math.sqrt((s * sn_) ** 2 + (m * sa[r] * c) ** 2)
                add("i_re", -1, k, sd, m * c, sr, "pmu")
                add("i_im", -1, k, sd, m * sn_, si_, "pmu")
    # zero injections
    for nd in np.flatnonzero(~parts["connected"]):
        add("p_inj", bus_id[nd], -1, "", 0.0, ZERO_INJECTION_SIGMA, "pseudo")
        add("q_inj", bus_id[nd], -1, "", 0.0, ZERO_INJECTION_SIGMA, "pseudo")
    if not kind:
        raise MeasurementError("`input_data` has no sensor rows (and every node has an "
                               "appliance): nothing to estimate from")
    return {"kind": np.array(kind, dtype=object), "bus": np.array(bus, dtype=np.int64),
            "branch": np.array(branch, dtype=np.int64), "side": np.array(side, dtype=object),
            "value": np.array(value, dtype=float), "sigma": np.array(sigma, dtype=float),
            "source": np.array(source, dtype=object)}


def _term_name(MTT, v) -> str:
    try:
        return f"{MTT(int(v)).name} ({int(v)})"
    except ValueError:
        return str(int(v))


# ---------------------------------------------------------------------- batches
_VALUE_FIELDS = {"sym_voltage_sensor": ("u_measured", "u_angle_measured"),
                 "sym_power_sensor": ("p_measured", "q_measured"),
                 "sym_current_sensor": ("i_measured", "i_angle_measured")}
_SIGMA_FIELDS = {"sym_voltage_sensor": ("u_sigma",),
                 "sym_power_sensor": ("power_sigma", "p_sigma", "q_sigma"),
                 "sym_current_sensor": ("i_sigma", "i_angle_sigma")}


def _scenarios(pgm, comp, upd):
    """(T, list of per-scenario structured arrays) of one component's batch update."""
    from power_grid_model import DatasetType

    E = MeasurementError
    if isinstance(upd, Mapping) and "indptr" in upd:
        if "data" not in upd:
            raise E(f"`update_data` component {comp!r}: a sparse update needs `indptr` and "
                    f"`data`")
        indptr = np.asarray(upd["indptr"])
        dat = _as_table(pgm, comp, upd["data"], DatasetType.update, batch=True, err=E)
        if dat.ndim != 1:
            raise E(f"`update_data` component {comp!r}: sparse `data` must be 1-D; got "
                    f"shape {dat.shape}")
        if indptr.ndim != 1 or indptr.size < 2 or indptr.dtype.kind not in "iu" \
                or indptr[0] != 0 or indptr[-1] != dat.size or np.any(np.diff(indptr) < 0):
            raise E(f"`update_data` component {comp!r}: `indptr` must be a non-decreasing "
                    f"integer array from 0 to len(data) = {dat.size}")
        return indptr.size - 1, [dat[indptr[i]:indptr[i + 1]] for i in range(indptr.size - 1)]
    dat = _as_table(pgm, comp, upd, DatasetType.update, batch=True, err=E)
    if dat.ndim == 1:
        dat = dat[None, :]
    return dat.shape[0], [dat[i] for i in range(dat.shape[0])]


def _batch_values(pgm, data, ids, parts, s_base, update_data, rows):
    from power_grid_model import DatasetType

    E = MeasurementError
    if not isinstance(update_data, Mapping) or not update_data:
        raise E(f"`update_data` must be a non-empty PGM batch update dataset (a dict of "
                f"component -> arrays); got {type(update_data).__name__}")
    known = set(pgm.power_grid_meta_data[DatasetType.update])
    scen: dict[str, list] = {}
    T = None
    for c, upd in update_data.items():
        comp = _name(c)
        if comp not in known:
            raise E(f"`update_data`: {comp!r} is not a power-grid-model component")
        if comp not in _SENSORS:
            raise E(f"`update_data`: component {comp!r} cannot be updated here (only the "
                    f"measured values of {_SENSORS}); a change of the network would change "
                    f"the Network")
        if comp not in data or data[comp].size == 0:
            raise E(f"`update_data`: component {comp!r} is not in `input_data`")
        n_t, lst = _scenarios(pgm, comp, upd)
        if T is not None and n_t != T:
            raise E(f"`update_data`: component {comp!r} has {n_t} scenarios, another "
                    f"component {T}")
        T = n_t
        scen[comp] = lst
    if T == 0:
        raise E("`update_data` has no scenario")
    base = {c: data[c] for c in data}
    pos_of = {c: {int(i): r for r, i in enumerate(data[c]["id"].tolist())} for c in scen}
    out = np.empty((T, rows["kind"].size))
    for s in range(T):
        d = dict(base)
        for comp, lst in scen.items():
            u = lst[s]
            tab = data[comp].copy()
            idv = u["id"]
            na_id = idv == np.iinfo(np.int32).min
            if na_id.all():
                if u.size != tab.size:
                    raise E(f"`update_data` component {comp!r} scenario {s}: rows without ids "
                            f"must update all {tab.size} rows in input order; got {u.size}")
                pos = np.arange(tab.size)
            elif na_id.any():
                raise E(f"`update_data` component {comp!r} scenario {s} row "
                        f"{int(np.flatnonzero(na_id)[0])}: `id` is missing")
            else:
                pos = np.empty(u.size, dtype=np.int64)
                seen: dict[int, int] = {}
                for j, i in enumerate(idv.tolist()):
                    if i not in pos_of[comp]:
                        raise E(f"`update_data` component {comp!r} scenario {s} row {j}: id "
                                f"{i} is not a {comp} of `input_data`")
                    if i in seen:
                        raise E(f"`update_data` component {comp!r} scenario {s} row {j}: id "
                                f"{i} is updated by row {seen[i]} too (one row per id)")
                    seen[i] = j
                    pos[j] = pos_of[comp][i]
            for f in _SIGMA_FIELDS[comp]:
                v = u[f].astype(float)
                old = tab[f][pos].astype(float)
                bad = ~np.isnan(v) & ~((v == old) | (np.isnan(v) & np.isnan(old)))
                if bad.any():
                    j = int(np.flatnonzero(bad)[0])
                    raise E(f"`update_data` component {comp!r} scenario {s} row {j} (id "
                            f"{int(tab['id'][pos[j]])}): `{f}` changes ({old[j]} -> {v[j]}); "
                            f"only measured values may change (the sigmas are the set's)")
            for f in _VALUE_FIELDS[comp]:
                v = u[f].astype(float)
                if f.endswith("angle_measured"):
                    bad = ~np.isnan(v) & np.isnan(tab[f][pos].astype(float))
                    if bad.any():
                        j = int(np.flatnonzero(bad)[0])
                        raise E(f"`update_data` component {comp!r} scenario {s} row {j} (id "
                                f"{int(tab['id'][pos[j]])}): `{f}` is given but the input "
                                f"sensor has none (it would change the measurement kinds)")
                keep = np.isnan(v)
                tab[f][pos[~keep]] = v[~keep]
            d[comp] = tab
        try:
            r = _sensor_rows(pgm, d, ids, parts, s_base, values_only=True)
        except MeasurementError as exc:
            raise MeasurementError(f"`update_data` scenario {s}: {exc}") from None
        out[s] = r["value"]
    return out
