"""``from_power_grid_model`` on a hand-built PGM input (review with own data).

Reference: power-grid-model's own power flow of the same input.  The network has nodes at
110 kV, 10.5 kV and 0.4 kV, a Dyn5 and a Yd11 transformer with taps on either side and
tap-dependent ``uk``/``pk``, a line open at one end, a shunt, loads and a generator, and
stiff sources (``sk`` 1e20 VA: PGM's source impedance is not in the Network).
"""

from __future__ import annotations

import numpy as np
import pytest

import pmuse_opt as po
from pmuse_opt.errors import CaseError

pgm = pytest.importorskip("power_grid_model",
                          reason="power-grid-model is not installed (extra pmuse_opt[pgm])")
from power_grid_model import (ComponentType as CT, DatasetType, LoadGenType,  # noqa: E402
                              PowerGridModel, WindingType as WT, initialize_array)
from power_grid_model.errors import PowerGridError  # noqa: E402

from pmuse_opt.interop.power_grid_model import from_power_grid_model  # noqa: E402


def _arr(comp, n):
    return initialize_array(DatasetType.input, comp, n)


def own_network(*, two_sources):
    node = _arr(CT.node, 7)
    node["id"] = [1, 2, 3, 4, 5, 6, 7]
    node["u_rated"] = [10.5e3, 10.5e3, 0.4e3, 10.5e3, 0.4e3, 10.5e3, 110e3]
    ln = _arr(CT.line, 4)
    ln["id"] = [11, 12, 13, 14]
    ln["from_node"], ln["to_node"] = [1, 2, 4, 6], [2, 4, 6, 1]
    ln["from_status"], ln["to_status"] = 1, [1, 1, 1, 0]
    ln["r1"], ln["x1"] = [0.25, 0.3, 0.2, 0.4], [0.2, 0.25, 0.3, 0.3]
    ln["c1"], ln["tan1"] = [10e-6, 5e-6, 8e-6, 20e-6], [0.0, 0.01, 0.0, 0.02]
    tr = _arr(CT.transformer, 3)
    tr["id"] = [21, 22, 23]
    tr["from_node"], tr["to_node"] = [2, 4, 7], [3, 5, 6]
    tr["from_status"], tr["to_status"] = 1, 1
    tr["u1"], tr["u2"], tr["sn"] = [10.5e3, 10.4e3, 110e3], [0.41e3, 0.4e3, 10.6e3], \
        [630e3, 400e3, 20e6]
    tr["uk"], tr["pk"], tr["i0"], tr["p0"] = [0.06, 0.04, 0.1], [6e3, 4e3, 60e3], 0.0, 0.0
    tr["winding_from"] = [WT.delta, WT.wye, WT.wye_n]
    tr["winding_to"] = [WT.wye_n, WT.delta, WT.wye_n]
    tr["clock"] = [5, 11, 0]
    tr["tap_side"] = [0, 1, 0]
    tr["tap_pos"], tr["tap_nom"] = [-2, 3, 1], 0
    tr["tap_min"], tr["tap_max"] = [-5, 5, -8], [5, -5, 8]
    tr["tap_size"] = [250.0, 10.0, 1500.0]
    tr["uk_min"], tr["uk_max"] = [0.055, 0.038, np.nan], [0.065, 0.043, np.nan]
    tr["pk_min"], tr["pk_max"] = [5e3, 3.5e3, np.nan], [7e3, 4.5e3, np.nan]
    n_src = 2 if two_sources else 1
    src = _arr(CT.source, n_src)
    src["id"], src["node"], src["status"] = [31, 32][:n_src], [1, 7][:n_src], 1
    src["u_ref"], src["u_ref_angle"] = [1.03, 1.01][:n_src], [0.1, 0.05][:n_src]
    src["sk"] = 1e20
    ld = _arr(CT.sym_load, 3)
    ld["id"], ld["node"], ld["status"] = [41, 42, 43], [3, 5, 4], 1
    ld["type"] = LoadGenType.const_power
    ld["p_specified"], ld["q_specified"] = [200e3, 150e3, 1e6], [50e3, 40e3, 300e3]
    sg = _arr(CT.sym_gen, 1)
    sg["id"], sg["node"], sg["status"], sg["type"] = 51, 6, 1, LoadGenType.const_power
    sg["p_specified"], sg["q_specified"] = 300e3, -20e3
    sh = _arr(CT.shunt, 1)
    sh["id"], sh["node"], sh["status"] = 61, 2, 1
    sh["g1"], sh["b1"], sh["g0"], sh["b0"] = 1e-5, -2e-4, 0.0, 0.0
    return {CT.node: node, CT.line: ln, CT.transformer: tr, CT.source: src,
            CT.sym_load: ld, CT.sym_gen: sg, CT.shunt: sh}


def _pgm_voltages(data):
    nd = PowerGridModel(data).calculate_power_flow(error_tolerance=1e-12)[CT.node]
    return nd["u_pu"] * np.exp(1j * nd["u_angle"])


@pytest.mark.parametrize("two_sources", [False, True])
def test_power_flow_of_the_network_is_pgms(two_sources):
    """A second source holds its angle in PGM; it was a PV bus with P = 0 (0.057 p.u. off
    PGM's power flow at the 110 kV node of the second source)."""
    data = own_network(two_sources=two_sources)
    # a voltage sensor (the measurement set is not used here)
    vs = _arr(CT.sym_voltage_sensor, 1)
    vs["id"], vs["measured_object"], vs["u_sigma"], vs["u_measured"] = 99, 1, 10.0, 10.5e3
    data[CT.sym_voltage_sensor] = vs
    net, _ = from_power_grid_model(data)
    V = po.solve_power_flow(net, tol=1e-12).V[net.bus_positions(data[CT.node]["id"])]
    np.testing.assert_allclose(V, _pgm_voltages(data), rtol=0, atol=1e-9)


def test_load_and_winding_types_are_checked():
    """PGM refuses these rows; the importer accepted a load ``type`` 7 and named a winding
    type 9 only through a clock error."""
    data = own_network(two_sources=False)
    data[CT.sym_load]["type"][1] = 7
    with pytest.raises(PowerGridError):
        PowerGridModel(data).calculate_power_flow()
    with pytest.raises(CaseError, match=r"'sym_load' row 1 \(id 42\): `type` must be a "
                                        r"LoadGenType.*got 7"):
        from_power_grid_model(data)
    data = own_network(two_sources=False)
    data[CT.transformer]["winding_from"][2] = 9
    with pytest.raises(PowerGridError):
        PowerGridModel(data).calculate_power_flow()
    with pytest.raises(CaseError, match=r"'transformer' row 2 \(id 23\): `winding_from` must "
                                        r"be a WindingType.*got 9"):
        from_power_grid_model(data)


def test_a_zero_current_magnitude_is_refused_by_its_sensor():
    """A magnitude-only current sensor reading 0 A: the ``im2`` row's sigma ``2 |i| s`` is 0.
    It was refused as "measurement 1 (im2): field `sigma` ...", a row the user never wrote;
    the sensor is named now.  In a batch scenario the input's sigma is kept: 0 A is a value
    there, ``i^2 = 0`` in the scenario's row."""
    from power_grid_model import AngleMeasurementType, MeasuredTerminalType as MTT
    from pmuse_opt.errors import MeasurementError

    data = own_network(two_sources=False)
    vs = _arr(CT.sym_voltage_sensor, 1)
    vs["id"], vs["measured_object"], vs["u_sigma"], vs["u_measured"] = 99, 1, 10.0, 10.5e3
    cs = _arr(CT.sym_current_sensor, 1)
    cs["id"], cs["measured_object"], cs["measured_terminal_type"] = 98, 11, MTT.branch_from
    cs["angle_measurement_type"] = AngleMeasurementType.global_angle
    cs["i_measured"], cs["i_sigma"] = 0.0, 1.0
    data[CT.sym_voltage_sensor], data[CT.sym_current_sensor] = vs, cs
    with pytest.raises(MeasurementError, match=r"'sym_current_sensor' row 0 \(id 98\): "
                                               r"`i_measured` is 0 without an angle"):
        from_power_grid_model(data)
    cs["i_measured"] = 20.0
    upd = initialize_array(DatasetType.update, CT.sym_current_sensor, (2, 1))
    upd["id"], upd["i_measured"] = 98, [[0.0], [10.0]]
    net, ms, values = from_power_grid_model(data, update_data={CT.sym_current_sensor: upd})
    row = np.flatnonzero(ms.kind == "im2")
    i_base = 1e6 / (np.sqrt(3) * 10.5e3)                 # S_base 1 MVA, 10.5 kV from node
    np.testing.assert_allclose(values[:, row].ravel(), [0.0, (10.0 / i_base) ** 2], rtol=1e-12)
    np.testing.assert_allclose(ms.sigma[row], 2 * (20.0 / i_base) * (1.0 / i_base), rtol=1e-12)
