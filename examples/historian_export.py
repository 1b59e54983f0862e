"""A day of a historian's export, cleaned and estimated: ``read_wide``,
``identify_bad_data_series`` with ``partial=True``, the branch flows over the day and the
picture of each bus about its own median.

The truth is a power flow of case118 every 30 minutes of a day whose loads follow a daily
cycle of +-10 % (generation following the load, the slack taking the rest).  The export is
what an archive gives: a meter table (one row per tag: its kind, place, unit and sigma) and
a table of readings with one row per time stamp and one column per tag, in MW / MVAr / kV
(sigma 1 MW / MVAr, |V| 0.5 % of the base kV), 2 % of the cells blank.  At 05:00 one P
injection reads 40 sigma off (a gross error); from 14:00 to 16:00 every meter that sees bus
10 (a generator bus behind bus 9) is out, which leaves bus 10 undetermined.

    python examples/historian_export.py [--seed 0] [--figure day.png]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pandas as pd

import pmuse_opt as po
from pmuse_opt.measurements import measurement_values

STAMPS = pd.date_range("2026-03-01", periods=48, freq="30min", tz="UTC")
BAD_AT, BAD_TAG = 10, "P_INJ_6"          # 05:00: bus 6's P injection 40 sigma off
OUTAGE = (28, 32)                         # 14:00 up to 16:00: the meters that see bus 10
LEAF = 10


@dataclass
class DayRun:
    stamps: pd.DatetimeIndex
    removed: list              # per snapshot, the tags removed as gross errors
    unobserved: np.ndarray     # per snapshot, buses without an estimate
    vm_error: np.ndarray       # per snapshot, max |V - V_true| over the estimated buses
    flow_rms_mw: float         # RMS error of every estimated branch flow (MW), all snapshots
    meter_rms_mw: float        # RMS error of the flow meters themselves (MW)
    figure: object


def _tag(kind, bus, f, t, c, side):
    """An archive's tag name: P_INJ_6, Q_FLOW_42_49_2_FROM (circuit 2 of 42 -> 49)."""
    return (f"{kind.upper()}_{bus}" if bus >= 0 else
            f"{kind.upper()}_{f}_{t}_{c}_{side.upper()}")


def write_export(meters_path, readings_path, seed: int = 0):
    """Write the meter table and the readings table; return the truths and the layout."""
    net = po.load_case("case118")
    rng = np.random.default_rng(seed)
    lay = po.synthesize(net, po.solve_power_flow(net).V, "scada", sigma=0.01, rng=0)
    fr = lay.to_frame(net)
    num = [fr[c].fillna(-1).astype(int).to_numpy() for c in ("bus", "from_bus", "to_bus",
                                                              "circuit")]
    tags = [_tag(k, b, f, t, c, s if isinstance(s, str) else "")
            for k, b, f, t, c, s in zip(fr["kind"], *num, fr["side"])]
    power = lay.kind != "vm2"                   # the rest are |V|^2: given as |V| in kV
    kv = np.array([net.base_kv[net.bus_index[int(b)]] if not p else 1.0
                   for b, p in zip(lay.bus, power)])
    meters = fr.drop(columns=["value", "time"]).assign(name=tags)
    meters["unit"] = np.where(np.isin(lay.kind, ["p_inj", "p_flow"]), "MW",
                              np.where(np.isin(lay.kind, ["q_inj", "q_flow"]), "MVAr", "kV"))
    meters["kind"] = np.where(power, meters["kind"], "vm")
    meters["sigma"] = np.where(power, lay.sigma * net.base_mva, 0.005 * kv)
    sees = np.array([(lay.bus[i] == LEAF) or (lay.branch[i] >= 0 and LEAF in
                                              net.branch[lay.branch[i], :2])
                     or (lay.bus[i] == 9 and lay.kind[i] in ("p_inj", "q_inj"))
                     for i in range(len(lay))])
    base = net.ppc["bus"][:, [2, 3]].copy()
    truths, rows = [], []
    for k, stamp in enumerate(STAMPS):
        V = po.solve_power_flow(net, loads=base * (1.0 + 0.1 * np.sin(2 * np.pi * k / 48))).V
        truths.append(V)
        z = measurement_values(net, V, lay.kind, lay.bus, lay.branch, lay.side)
        cells = np.where(power, z * net.base_mva, np.sqrt(np.abs(z)) * kv)
        cells = cells + meters["sigma"].to_numpy() * rng.standard_normal(len(lay))
        cells[rng.random(len(lay)) < 0.02] = np.nan
        if OUTAGE[0] <= k < OUTAGE[1]:
            cells[sees] = np.nan
        row = dict(zip(tags, cells))
        if k == BAD_AT:
            row[BAD_TAG] += 40 * float(meters.loc[meters["name"] == BAD_TAG, "sigma"].iloc[0])
        rows.append({"time": stamp.isoformat(), **row})
    meters.to_csv(meters_path, index=False)
    pd.DataFrame(rows).to_csv(readings_path, index=False)
    return net, truths, meters


def run(seed: int = 0, figure: str | None = None) -> DayRun:
    """The day written as an export, read, cleaned and estimated."""
    with tempfile.TemporaryDirectory() as tmp:
        mpath, rpath = os.path.join(tmp, "meters.csv"), os.path.join(tmp, "history.csv")
        net, truths, meters = write_export(mpath, rpath, seed)
        s = po.read_wide(mpath, rpath, net)               # layout, values (T, m), sigmas
    est = po.Estimator(net, s.layout)
    out = po.identify_bad_data_series(est, s.values, s.sigma, partial=True)
    V = np.stack(truths)
    vm_error = np.nanmax(np.abs(out.V - V), axis=1)
    flows = out.branch_frame(net, times=s.timestamps)
    true = pd.concat([po.tables.branch_table(net, v) for v in truths], ignore_index=True)
    ok = flows["p_from_mw"].notna() & true["in_service"]
    flow_rms = float(np.sqrt(np.mean((flows["p_from_mw"][ok] - true["p_from_mw"][ok]) ** 2)))
    tags = meters["name"].to_numpy()    # the layout's rows are the meter table's here
    removed = [list(tags[r]) for r in out.removed]
    fig = po.plot_series(out, times=s.timestamps, deviation=True)
    if figure:
        fig.savefig(figure, dpi=120)
    return DayRun(stamps=s.timestamps, removed=removed, unobserved=out.unobserved,
                  vm_error=vm_error, flow_rms_mw=flow_rms,
                  meter_rms_mw=float(net.base_mva * 0.01), figure=fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", default=None, metavar="FILE.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    r = run(args.seed, args.figure)
    for k, rows in enumerate(r.removed):
        if rows:
            print(f"{r.stamps[k]}: removed {', '.join(rows)}")
    part = np.flatnonzero(r.unobserved)
    print(f"partly estimated: {len(part)} snapshots "
          f"({r.stamps[part[0]]} .. {r.stamps[part[-1]]}), bus {LEAF} left out")
    print(f"largest |V| error over the day {np.max(r.vm_error):.2e} p.u.; branch flows RMS "
          f"{r.flow_rms_mw:.3f} MW against the flow meters' own {r.meter_rms_mw:.3f} MW")
    if args.figure:
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
