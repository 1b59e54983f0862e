"""Shor SDP certificate: lower bound, local optimum and gap on noisy measurements.

``run()`` builds the case with SCADA plus PMUs, adds Gaussian noise (sigma p.u.), solves
the Shor relaxation (:class:`formulations.ShorSDP`) and a local method (curvilinear) from
the flat start, and returns the numbers, all in squared units ``||W (b - h)||^2``.
"""

from __future__ import annotations

import numpy as np

import formulations
import pmuse_opt


def run(case: str = "case14", pmu=(1,), sigma: float = 0.01, seed: int = 0,
        solver: str = "CLARABEL") -> dict:
    """Return bound, local optimum, gap, rank and the SDP point's distance to the local one."""
    net = pmuse_opt.load_case(case)
    V = pmuse_opt.solve_power_flow(net).V
    ms = pmuse_opt.synthesize(net, V, "scada", pmu=list(pmu), sigma=sigma, rng=seed)
    model = pmuse_opt.build_model(net, ms)
    cert = formulations.certificate(model, net.flat_state(), weights=1.0 / ms.sigma,
                                    solver=solver)
    return {"case": case, "bound": cert.bound, "local": cert.local, "gap": cert.gap,
            "rel_gap": cert.rel_gap, "rank": cert.rank, "status": cert.sdp.status,
            "sdp_point_objective": cert.sdp.objective_at_x,
            "sdp_point_distance": float(np.max(np.abs(cert.sdp.x - cert.local_result.x))),
            "sdp_seconds": cert.sdp.wall_time}


if __name__ == "__main__":
    for c, p in (("case9", (1,)), ("case14", (1,)), ("case30", (1, 10, 12, 27))):
        r = run(c, p)
        print(f"{c}: SDP bound {r['bound']:.6g} <= local optimum {r['local']:.6g}; gap "
              f"{r['gap']:.3g} (relative {r['rel_gap']:.2e}); rank {r['rank']}; "
              f"SDP point objective {r['sdp_point_objective']:.6g}, "
              f"max |x_sdp - x_local| {r['sdp_point_distance']:.2e} ({r['status']}, "
              f"{r['sdp_seconds']:.2f} s)")
