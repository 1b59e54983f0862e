"""A day of your own meter readings as one series: a file in physical units with date-time
stamps and gaps, ``read_series``, ``Estimator.series``, ``plot_series``.

The truth is a power flow of case30 every 15 minutes of a day whose loads follow a daily
profile (generation following the load, the slack taking the rest).  The file holds full
SCADA in MW / MVAr / kV (sigma 1 % of the base MVA, |V| 0.5 % of the base kV) and PMU
voltage phasors at buses 10 and 27 in kV and degrees, one row per reading with an ISO
8601 ``time``; 2 % of the readings are missing at random, and at 13:00 every meter of the
substation of buses 25 and 26 is out (their injections and |V|, the flows metered at
their ends), which leaves bus 26 (a leaf behind 25) unobservable in that snapshot.

    python examples/own_series.py [--seed 0] [--figure day.png]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import dataclass

import numpy as np
import pandas as pd

import pmuse_opt as po

STAMPS = pd.date_range("2016-07-01", periods=96, freq="15min", tz="UTC")
PMU_BUSES = (10, 27)
OUTAGE = pd.Timestamp("2016-07-01T13:00:00Z")
OUTAGE_BUSES = (25, 26)


@dataclass
class DayRun:
    stamps: pd.DatetimeIndex
    missing: np.ndarray        # readings missing per snapshot
    status: np.ndarray         # SeriesResult.status
    error: np.ndarray          # RMS |V - V_true| over the buses per snapshot (NaN: none)
    bound: np.ndarray          # sqrt(trace CRLB / N) of each snapshot's own meters at the truth
    seconds: float             # the series' wall time
    figure: object             # plot_series' Figure
    partial: np.ndarray        # with partial=True: RMS error over the buses estimated (NaN: none)
    unobserved: np.ndarray     # with partial=True: the buses left without an estimate


def _case(scale: float):
    ppc = po.load_case("case30").ppc
    ppc = {k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
           for k, v in ppc.items()}
    ppc["bus"][:, 2:4] *= scale
    ppc["gen"][1:, 1] *= scale
    return po.load_case(ppc)


def _readings(net, V, stamp, rng) -> pd.DataFrame:
    """One time stamp's rows in physical units (noisy)."""
    ms = po.synthesize(net, V, "scada", sigma=0.01, rng=rng)
    fr = ms.to_frame(net)
    p, q = fr["kind"].isin(["p_inj", "p_flow"]), fr["kind"].isin(["q_inj", "q_flow"])
    fr["value"] = fr["value"].astype(float)
    for mask, unit in ((p, "MW"), (q, "MVAr")):
        fr.loc[mask, ["value", "sigma"]] *= net.base_mva
        fr.loc[mask, "unit"] = unit
    vm = fr["kind"] == "vm2"
    kv = net.base_kv[[net.bus_index[int(b)] for b in fr.loc[vm, "bus"]]]
    true_vm = np.abs(V[[net.bus_index[int(b)] for b in fr.loc[vm, "bus"]]])
    fr.loc[vm, "value"] = (true_vm + 0.005 * rng.standard_normal(true_vm.size)) * kv
    fr.loc[vm, "sigma"] = 0.005 * kv
    fr.loc[vm, "kind"], fr.loc[vm, "unit"] = "vm", "kV"
    ph = []
    for b in PMU_BUSES:
        v, kvb = V[net.bus_index[b]], net.base_kv[net.bus_index[b]]
        ph.append(dict(kind="v_phasor", bus=b, value=(abs(v) + 0.002 * rng.standard_normal()) * kvb,
                       angle=np.rad2deg(np.angle(v)) + 0.05 * rng.standard_normal(),
                       sigma=0.002 * kvb, sigma_angle=0.05, unit="kV deg", source="pmu"))
    fr = pd.concat([fr, pd.DataFrame(ph)], ignore_index=True)
    fr["time"] = stamp.isoformat()
    return fr


def write_day(path, seed: int = 0, every: int = 1) -> list:
    """Write the day's file (every ``every``-th time stamp); returns the true voltages of
    each time stamp."""
    rng = np.random.default_rng(seed)
    net = _case(1.0)
    stamps = STAMPS[::every]
    hours = (stamps.hour + stamps.minute / 60.0).to_numpy()
    profile = 0.85 + 0.2 * np.sin(np.pi * (hours - 7.0) / 12.0) ** 2 * (hours > 7) * (hours < 19)
    truths, rows = [], []
    for stamp, scale in zip(stamps, profile):
        V = po.solve_power_flow(_case(scale)).V
        truths.append(V)
        fr = _readings(net, V, stamp, rng)
        keep = rng.random(len(fr)) >= 0.02
        if stamp == OUTAGE:  # the substation of buses 25 and 26: every meter there
            num = lambda col: fr[col].fillna(-1).astype(int).to_numpy()  # noqa: E731
            end = np.where(fr["side"].to_numpy() == "from", num("from_bus"), num("to_bus"))
            where = np.where(num("bus") >= 0, num("bus"), end)
            keep &= ~np.isin(where, OUTAGE_BUSES)
        rows.append(fr[keep])
    pd.concat(rows, ignore_index=True).to_csv(path, index=False)
    return truths


def run(seed: int = 0, figure: str | None = None, every: int = 1) -> DayRun:
    """The day (every ``every``-th 15-minute stamp; 4: hourly) written, read and estimated."""
    net = _case(1.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "day.csv")
        truths = write_day(path, seed, every)
        s = po.read_series(path, net)                    # the layout, values, sigmas, times
    est = po.Estimator(net, s.layout)
    out = est.series(s.values, s.sigma)                  # warm starts, NaN: missing
    V = np.stack(truths)
    error = np.sqrt(np.mean(np.abs(out.V - V) ** 2, axis=1))
    bound = np.full(len(out), np.nan)
    for k in range(len(out)):
        if out.success[k]:
            keep = ~np.isnan(s.values[k])
            own = s.layout.subset(keep).replace(value=s.values[k][keep], sigma=s.sigma[k][keep])
            bound[k] = np.sqrt(po.crlb(net, own, V[k]).trace / net.n_bus)
    # partial=True: the snapshot of the outage estimated at the buses its readings determine
    part = est.series(s.values, s.sigma, partial=True)
    partial = np.sqrt(np.nanmean(np.abs(part.V - V) ** 2, axis=1))
    fig = po.plot_series(out, times=s.timestamps, buses=[1, 8, 19, 25, 26, 30])
    if figure:
        fig.savefig(figure, dpi=120)
    return DayRun(stamps=s.timestamps, missing=out.missing, status=out.status, error=error,
                  bound=bound, seconds=float(np.sum(out.seconds)), figure=fig,
                  partial=partial, unobserved=part.unobserved)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--figure", default=None, metavar="FILE.png")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    r = run(args.seed, args.figure)
    ok = np.isfinite(r.error)
    print(f"{len(r.stamps)} snapshots, {int(r.missing.sum())} readings missing, "
          f"{int(np.sum(r.status == -5))} not observable without them "
          f"({', '.join(str(t) for t in r.stamps[r.status == -5])})")
    print(f"RMS error per bus: median {np.median(r.error[ok]):.2e} p.u., its CRLB "
          f"{np.median(r.bound[ok]):.2e}; mean square ratio "
          f"{np.mean(r.error[ok] ** 2) / np.mean(r.bound[ok] ** 2):.2f}; "
          f"{1e3 * r.seconds / len(r.stamps):.1f} ms per snapshot")
    for k in np.flatnonzero(r.status == -5):
        print(f"with partial=True, {r.stamps[k]}: {r.unobserved[k]} bus(es) left without an "
              f"estimate, RMS error {r.partial[k]:.2e} p.u. over the others")
    if args.figure:
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
