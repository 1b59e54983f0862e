r"""The report of a sweep: a summary table and comparison plots.

Groups the recorded rows by case, placement, gross error, sigma, method and criterion.
Per group: runs, errors, success rate, mean iterations, the Monte Carlo mean squared error
of the successful runs ``MSE = mean ||x_hat - x||^2``, the Cramér–Rao trace ``tr C`` and
their ratio ``MSE / tr C`` (1 for an efficient estimator) with its standard error
``std(||x_hat - x||^2) / (sqrt(n) tr C)``; the same ratio with the control variate
``||delta||^2`` (first-order error of the same noise, mean ``tr C`` exactly):
``1 + mean(||x_hat - x||^2 - ||delta||^2) / tr C``, whose standard error is far smaller
because only the nonlinear remainder varies (meaningless for a gross-error group:
``delta`` holds the Gaussian noise only); the median estimate time and, when
recorded, the bad-data identification rate.  Plots (matplotlib, Agg): RMSE against sigma with
``sqrt(tr C)`` per case and placement, one line per method/criterion; mean iterations (of
the successful runs) and success rate (of the runs without an error) per method and case,
over every group.

A sweep with ``formulations`` has one row per (run, formulation) whose estimate columns
repeat; the summary above counts each estimate once (the rows are de-duplicated on the
group keys and the seed), and a second table gives, per case, formulation and solver, the
cross-checks run and failed, the max over runs of ``formulation_rel_dev`` (``max_k ||y_k -
y_twin_k|| / ||y_twin_k||``) and of ``formulation_abs_dev``, the solver statuses and the
median solver time.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from ..errors import SweepError
from .run import read_rows

__all__ = ["SweepReport", "sweep_report", "GROUP_KEYS", "FORMULATION_KEYS"]

GROUP_KEYS = ("case", "placement", "gross_error", "sigma", "method", "criterion")
#: the groups of the formulation table.
FORMULATION_KEYS = ("case", "formulation", "formulation_solver")


@dataclass(frozen=True)
class SweepReport:
    """Result of :func:`sweep_report`.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per group (:data:`GROUP_KEYS`) with ``runs``, ``errors``, ``success_rate``,
        ``mean_nit``, ``mse``, ``crlb_trace``, ``mse_ratio``, ``ratio_se``, ``cv_ratio``,
        ``cv_se``,
        ``median_t_estimate`` and ``bad_identified_rate``.
    markdown : str
        The table as markdown (written to ``report.md``).
    errors : pandas.DataFrame
        The distinct error messages with their counts.
    formulations : pandas.DataFrame or None
        One row per :data:`FORMULATION_KEYS` group with ``runs``, ``errors``,
        ``max_rel_dev``, ``max_abs_dev``, ``statuses`` and ``median_seconds`` (None when
        the sweep cross-checked no formulation).
    files : tuple of str
        Files written.
    """

    table: object = field(repr=False)
    markdown: str = field(repr=False)
    errors: object = field(repr=False)
    files: tuple
    formulations: object = field(default=None, repr=False)


def _summary(df):
    rows = []
    for key, g in df.groupby(list(GROUP_KEYS), sort=True, dropna=False):
        ok = g[g.status == "ok"]
        # `success` is recorded only with the metric "success": without it, every ok run
        # counts (an unrecorded success is not a failure)
        recorded = ok.success.notna().any()
        good = ok[ok.success.eq(True)] if recorded else ok
        sq = good.sq_error.dropna().to_numpy(float)
        tr = good.crlb_trace.dropna()
        trace = float(tr.iloc[0]) if len(tr) else np.nan
        mse = float(sq.mean()) if sq.size else np.nan
        se = float(sq.std(ddof=1) / np.sqrt(sq.size) / trace) if sq.size > 1 else np.nan
        lin = good[["sq_error", "sq_error_linear"]].dropna()
        d = (lin.sq_error - lin.sq_error_linear).to_numpy(float)
        cv = 1.0 + d.mean() / trace if d.size else np.nan
        cv_se = float(d.std(ddof=1) / np.sqrt(d.size) / trace) if d.size > 1 else np.nan
        bad = ok.bad_identified.dropna()
        rows.append(dict(zip(GROUP_KEYS, key)) | {
            "runs": len(g), "errors": int((g.status != "ok").sum()),
            "success_rate": (float(ok.success.eq(True).mean()) if len(ok) and recorded
                             else np.nan),
            "mean_nit": float(good.nit.mean()) if len(good) else np.nan,
            "mse": mse, "crlb_trace": trace, "mse_ratio": mse / trace,
            "ratio_se": se, "cv_ratio": cv, "cv_se": cv_se,
            "median_t_estimate": float(ok.t_estimate.median()) if len(ok) else np.nan,
            "bad_identified_rate": float(bad.astype(bool).mean()) if len(bad) else np.nan})
    return pd.DataFrame(rows)


#: columns that define a group's runs beyond its name (GROUP_KEYS holds the names only).
_DEFINITION_KEYS = ("placement_spec", "gross_spec", "zero_injection")


def _check_one_definition(df) -> None:
    """SweepError if a group mixes runs of different definitions (specs that share ``out``
    with the same placement or gross-error name but another definition, another
    ``zero_injection``, or other options or metrics, which repeat a seed): the summary
    would average them as one sample (and take the bound of one of them)."""
    for key, g in df.groupby(list(GROUP_KEYS), sort=True, dropna=False):
        label = ", ".join(f"{k}={v!r}" for k, v in zip(GROUP_KEYS, key))
        for col in _DEFINITION_KEYS:
            vals = g[col].dropna().unique()
            if len(vals) > 1:
                raise SweepError(f"the rows of the group ({label}) have {len(vals)} different "
                                 f"`{col}` values {sorted(map(str, vals))[:3]}: the sweeps "
                                 "recorded in this `out` define it differently; give each "
                                 "spec its own --out")
        dup = g.duplicated(subset=["seed", "formulation"], keep=False)
        if dup.any():
            first = g[dup].iloc[0]
            form = g.formulation.fillna("")
            times = int((g.seed.eq(first.seed) & form.eq(form[g[dup].index[0]])).sum())
            seed = int(first.seed)
            raise SweepError(f"the group ({label}) holds seed {seed} {times} times "
                             "(runs with other estimate options, bad-data options or "
                             "metrics recorded in the same `out`): its rows are not one Monte "
                             "Carlo sample; give each spec its own --out")


def _formulation_summary(df):
    """The formulation table (module docstring); None without formulation rows."""
    f = df[df.formulation.notna()]
    if f.empty:
        return None
    rows = []
    for key, g in f.groupby(list(FORMULATION_KEYS), sort=True):
        done = g[g.status.eq("ok") & g.formulation_status.ne("error")
                 & g.formulation_status.notna()]
        counts: dict = {}
        for st in done.formulation_status:
            for k, v in json.loads(st).items():
                counts[k] = counts.get(k, 0) + v
        sec = done.formulation_seconds.dropna()
        rows.append(dict(zip(FORMULATION_KEYS, key)) | {
            "runs": len(g), "errors": len(g) - len(done),
            "max_rel_dev": float(done.formulation_rel_dev.max()) if len(done) else np.nan,
            "max_abs_dev": float(done.formulation_abs_dev.max()) if len(done) else np.nan,
            "statuses": ", ".join(f"{k} x{v}" for k, v in sorted(counts.items())),
            "median_seconds": float(sec.median()) if len(sec) else np.nan})
    return pd.DataFrame(rows)


def _formulation_markdown(table) -> str:
    head = ["case", "formulation", "solver", "runs", "errors", "max rel dev", "max abs dev",
            "statuses", "median solver t (ms)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    f = lambda v, fmt: "–" if np.isnan(v) else format(v, fmt)  # noqa: E731
    for r in table.itertuples(index=False):
        lines.append("| " + " | ".join([
            r.case, r.formulation, r.formulation_solver, str(r.runs), str(r.errors),
            f(r.max_rel_dev, ".2e"), f(r.max_abs_dev, ".2e"), r.statuses or "–",
            f(r.median_seconds * 1e3, ".2f")]) + " |")
    lines.append("\nrel dev = max over iterates of ||y - y_twin|| / ||y_twin|| (the formulation's "
                 "step against its closed-form twin), max over the runs; errors: runs whose "
                 "estimate or cross-check failed")
    return "\n".join(lines)


def _markdown(table) -> str:
    head = ["case", "placement", "gross error", "sigma", "method", "criterion", "runs",
            "errors", "success", "mean it", "MSE", "CRLB trace", "MSE / CRLB",
            "MSE / CRLB (control variate)", "median t (ms)", "bad data identified"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    f = lambda v, fmt: "–" if v is None or (isinstance(v, float) and np.isnan(v)) \
        else format(v, fmt)  # noqa: E731
    for r in table.itertuples(index=False):
        ratio = ("–" if np.isnan(r.mse_ratio) else
                 f"{r.mse_ratio:.3f}" + ("" if np.isnan(r.ratio_se) else f" ± {r.ratio_se:.3f}"))
        cv = ("–" if np.isnan(r.cv_ratio) else
              f"{r.cv_ratio:.4f}" + ("" if np.isnan(r.cv_se) else f" ± {r.cv_se:.4f}"))
        lines.append("| " + " | ".join([
            r.case, r.placement, r.gross_error, f"{r.sigma:g}", r.method, r.criterion,
            str(r.runs), str(r.errors), f(r.success_rate, ".0%"), f(r.mean_nit, ".1f"),
            f(r.mse, ".3e"), f(r.crlb_trace, ".3e"), ratio, cv,
            f(r.median_t_estimate * 1e3, ".1f"), f(r.bad_identified_rate, ".0%")]) + " |")
    return "\n".join(lines)


def _per_case_method(table):
    """Mean iterations of the successful runs and success rate of the runs that did not
    raise, per case, method and criterion, over every group of ``table`` (a group's
    ``mean_nit`` weighted by its successful runs, its ``success_rate`` by its runs without
    an error); NaN where nothing was recorded."""
    nit, succ = {}, {}
    for key, g in table.groupby(["case", "method", "criterion"], sort=True):
        done = (g.runs - g.errors).to_numpy(float)
        rate = g.success_rate.to_numpy(float)
        good = done * np.where(np.isnan(rate), 1.0, rate)
        w = good * np.isfinite(g.mean_nit.to_numpy(float))
        nit[key] = (float(np.sum(w * g.mean_nit.fillna(0).to_numpy(float)) / w.sum())
                    if w.sum() > 0 else np.nan)
        d = done * ~np.isnan(rate)
        succ[key] = float(np.sum(d * np.nan_to_num(rate)) / d.sum()) if d.sum() > 0 else np.nan
    return pd.Series(nit), pd.Series(succ)


def _plots(table, out: str, every=None) -> list[str]:
    """The two figures: ``error_vs_sigma.png`` from ``table`` (groups with a finite MSE),
    ``iterations_success.png`` from ``every`` group (default ``table``)."""
    files = []
    t = table
    panels = list(t.groupby(["case", "placement", "gross_error"], sort=True))
    fig = Figure(figsize=(4.2 * len(panels), 3.9))
    axes = fig.subplots(1, len(panels), squeeze=False)
    combos = sorted(set(zip(t.method, t.criterion)))
    colour = {c: f"C{i % 10}" for i, c in enumerate(combos)}
    marker = {c: "osd^v<>"[i % 7] for i, c in enumerate(combos)}
    for ax, ((case, pl, ge), g) in zip(axes[0], panels):
        for (method, crit), h in g.groupby(["method", "criterion"], sort=True):
            h = h.sort_values("sigma")
            ax.loglog(h.sigma, np.sqrt(h.mse), "-", marker=marker[method, crit], ms=4,
                      mfc="none", color=colour[method, crit], label=f"{method} / {crit}")
        b = g.drop_duplicates("sigma").sort_values("sigma")
        # a tick at each sigma: a sweep of one sigma draws no dashed segment
        ax.loglog(b.sigma, np.sqrt(b.crlb_trace), "k--", lw=1, marker="_", ms=10,
                  label="sqrt(CRLB trace)")
        ax.set(title=f"{case}, {pl}" + ("" if ge == "none" else f", {ge}"),
               xlabel="sigma (p.u.)", ylabel="RMSE ||x_hat - x|| (p.u.)")
        ax.grid(True, which="both", lw=0.3)
    handles, labels = {}, {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center",
               ncol=min(len(handles), 6), fontsize=8)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    path = os.path.join(out, "error_vs_sigma.png")
    fig.savefig(path, dpi=120)
    files.append(path)

    agg, succ = _per_case_method(table if every is None else every)
    labels = [f"{c}\n{m}/{k}" for c, m, k in agg.index]
    fig = Figure(figsize=(max(6, 1.1 * len(labels) * 2), 3.6))
    a1, a2 = fig.subplots(1, 2)
    pos = np.arange(len(labels))
    a1.bar(pos, agg.to_numpy())
    a1.set(title="mean iterations (successful runs)", xticks=pos)
    a1.set_xticklabels(labels, fontsize=7)
    a2.bar(pos, 100 * succ.to_numpy())
    a2.set(title="success rate (%)", xticks=pos, ylim=(0, 105))
    a2.set_xticklabels(labels, fontsize=7)
    fig.tight_layout()
    path = os.path.join(out, "iterations_success.png")
    fig.savefig(path, dpi=120)
    files.append(path)
    return files


def sweep_report(out, *, write: bool = True, plots: bool = True) -> SweepReport:
    """Summarise the sweep recorded in ``out`` (module docstring).

    Parameters
    ----------
    out : path
        The directory of :func:`~pmuse_opt.sweeps.run.run_sweep`.
    write : bool
        Write ``out/report.md`` (and the plots).
    plots : bool
        Also write ``error_vs_sigma.png`` and ``iterations_success.png``.

    Raises
    ------
    SweepError
        If ``out`` holds no recorded rows, or ``write``/``plots`` is not True or False.
    """
    for name, flag in (("write", write), ("plots", plots)):
        if not isinstance(flag, (bool, np.bool_)):
            raise SweepError(f"`{name}` must be True or False; got {flag!r:.60}")
    if not isinstance(out, (str, os.PathLike)) or not os.path.isdir(out):
        raise SweepError(f"`out` must be the directory of a sweep; got {out!r}")
    out = os.fspath(out)
    df = read_rows(out).to_pandas()
    if df.empty:
        raise SweepError(f"`out` {out!r} holds no recorded runs (runs/part-*.parquet)")
    _check_one_definition(df)
    forms = _formulation_summary(df)
    # one estimate per (group, seed): a formulation sweep repeats it per formulation
    runs = df.drop_duplicates(subset=list(GROUP_KEYS) + ["seed"]) if forms is not None else df
    table = _summary(runs)
    errs = (runs[runs.status != "ok"].groupby("error").size().rename("count").reset_index()
            .sort_values("count", ascending=False))
    md = _markdown(table)
    if forms is not None:
        md += "\n\nFormulation cross-checks:\n\n" + _formulation_markdown(forms)
        ferr = df[df.formulation_status.eq("error")].groupby("formulation_error").size()
        if len(ferr):
            md += "\n\nFormulation errors:\n\n" + "\n".join(
                f"- {c} x {e}" for e, c in ferr.sort_values(ascending=False).items())
    if len(errs):
        md += "\n\nErrors:\n\n" + "\n".join(f"- {c} x {e}" for e, c in
                                             zip(errs.error, errs["count"]))
    files = []
    if write:
        path = os.path.join(out, "report.md")
        with open(path, "w") as fh:
            fh.write(md + "\n")
        files.append(path)
        ok = table[np.isfinite(table.mse.to_numpy(float))]
        if plots and len(ok):
            files += _plots(ok, out, table)
    return SweepReport(table=table, markdown=md, errors=errs, files=tuple(files),
                       formulations=forms)
