"""pandapower FACTS elements that to_ppc keeps outside the MATPOWER tables, and DC lines,
which it leaves out (runpp adds them as two generators), are refused."""

from __future__ import annotations

import warnings

import pytest

from pmuse_opt.errors import CaseError
from pmuse_opt.interop import from_pandapower

pp = pytest.importorskip("pandapower")


def chain():
    net = pp.create_empty_network()
    b = [pp.create_bus(net, 110) for _ in range(4)]
    pp.create_ext_grid(net, b[0])
    for i in range(3):
        pp.create_line_from_parameters(net, b[i], b[i + 1], 5, 0.1, 0.4, 0, 1)
    pp.create_load(net, b[3], 10, 3)
    return net, b


@pytest.mark.parametrize("kind", ["tcsc", "svc", "dcline"])
def test_facts_element_is_refused_by_name(kind):
    net, b = chain()
    if kind == "tcsc":
        pp.create_tcsc(net, b[1], b[3], x_l_ohm=1, x_cvar_ohm=-10, set_p_to_mw=2,
                       thyristor_firing_angle_degree=150, controllable=False)
    elif kind == "dcline":  # was dropped: runpp's voltages 1.6e-2 p.u. off the Network's
        pp.create_dcline(net, b[1], b[3], p_mw=5, loss_percent=1, loss_mw=0.1,
                         vm_from_pu=1.0, vm_to_pu=1.0)
    else:
        pp.create_svc(net, b[2], x_l_ohm=1, x_cvar_ohm=-10, set_vm_pu=1.0,
                      thyristor_firing_angle_degree=145, controllable=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(CaseError, match=f"{kind} 0 is in service"):
            from_pandapower(net)
        net[kind].in_service = False
        pnet, _ = from_pandapower(net)
    assert pnet.n_bus == 4
