"""From a study's runs table to summary.csv, the paper's trends as checks, and report.md.

Statistics per condition are over seeds. tau is +inf where the envelope did not decay in the
window; mean/std/min/max of tau are over the finite values and `tau_s.no_decay` counts the
others; checks use medians (robust to those). A convergence time is NaN when the EKF did not
converge; `convergence_time_s.median` counts those as never (inf), as the calibration does.

Check kinds ([[check]] in a study file; `where`/`base` select conditions by swept values):
  argmin_in     the x of the smallest median `metric` lies in [lo, hi]
  ratio_below   median(metric | where) / median(metric | base) < value   (ratio_above: > value)
  not_below     for every condition with x >= x_min: median(metric) / median(metric | base) >= value
  rate_at_least the fraction of rows (where) with `metric` true is >= value   (rate_below: < value)
  increases     median(metric) rises along x (Spearman rho > 0.5); decreases: rho < -0.5
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from swingjax import study as S

STAT_METRICS = ["tau_s", "tau_r2", "swing_freq_hz", "ekf_freq_hz", "ekf_fft_diff_hz", "ekf_fft_diff_pct",
                "convergence_time_s", "drel_rms_m", "drel_max_m", "max_tilt_deg", "max_corr_deg",
                "pivot_damping_1_s", "lean_feedback_gain"]
RATE_METRICS = ["converged", "diverged"]


def _stats(x: pd.Series) -> dict:
    with np.errstate(invalid="ignore"):  # quantiles of columns holding inf (no decay)
        return _stats_of(x.to_numpy(dtype=np.float64))


def _stats_of(v: np.ndarray) -> dict:
    fin = v[np.isfinite(v)]
    return {"mean": fin.mean() if fin.size else np.nan, "std": fin.std(ddof=1) if fin.size > 1 else np.nan,
            "min": fin.min() if fin.size else np.nan, "max": fin.max() if fin.size else np.nan,
            "median": float(np.median(np.where(np.isnan(v), np.inf, v))) if v.size else np.nan,
            "q25": float(np.quantile(np.where(np.isnan(v), np.inf, v), 0.25)) if v.size else np.nan,
            "q75": float(np.quantile(np.where(np.isnan(v), np.inf, v), 0.75)) if v.size else np.nan}


def summarize(df: pd.DataFrame, names: list) -> pd.DataFrame:
    rows = []
    for key, g in df.groupby(list(names), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(names, key))
        row["n"] = len(g)
        for m in STAT_METRICS:
            if m in g:
                row.update({f"{m}.{k}": v for k, v in _stats(g[m]).items()})
        row["tau_s.no_decay"] = int((~np.isfinite(g["tau_s"].to_numpy(np.float64))).sum())
        for m in RATE_METRICS:
            row[f"{m}.rate"] = float(g[m].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def _select(summary: pd.DataFrame, where: dict) -> pd.DataFrame:
    m = np.ones(len(summary), bool)
    for k, v in (where or {}).items():
        m &= S.matches(summary[k], v)
    return summary[m]


def _one(summary, where, col, what):
    sel = _select(summary, where)
    if len(sel) != 1:
        raise S.StudyError(f"check: {what} {where} selects {len(sel)} conditions, expected 1")
    return float(sel[col].iloc[0])


def evaluate_check(c: dict, summary: pd.DataFrame) -> tuple:
    """-> (appears: bool | None, detail: str)."""
    kind, metric = c["kind"], c.get("metric", "tau_s")
    x = c.get("x")
    col = f"{metric}.rate" if kind.startswith("rate") or metric in RATE_METRICS else f"{metric}.median"
    try:
        if kind == "argmin_in":
            sel = _select(summary, c.get("where")).sort_values(x)
            i = int(np.argmin(sel[col].to_numpy(np.float64)))
            at = float(sel[x].iloc[i])
            return c["lo"] <= at <= c["hi"], f"smallest median {metric} {sel[col].iloc[i]:.3g} at {x} = {at:g}"
        if kind in ("ratio_below", "ratio_above"):
            a, b = _one(summary, c["where"], col, "where"), _one(summary, c["base"], col, "base")
            if b == 0 and a == 0:
                return None, f"median {metric} is 0 in both: the ratio is undefined"
            r = a / b if b else math.inf
            ok = r < c["value"] if kind == "ratio_below" else r > c["value"]
            return ok, f"median {metric} {a:.3g} vs {b:.3g}: ratio {r:.2f} (claim {'<' if kind == 'ratio_below' else '>'} {c['value']})"
        if kind == "not_below":
            b = _one(summary, c["base"], col, "base")
            sel = _select(summary, c.get("where"))
            sel = sel[sel[x] >= c["x_min"]]
            ratios = sel[col].to_numpy(np.float64) / b
            return bool((ratios >= c["value"]).all()), (
                f"{x} >= {c['x_min']:g}: median {metric} / base = "
                + ", ".join(f"{r:.2f}" for r in ratios) + f" (claim >= {c['value']})")
        if kind in ("rate_at_least", "rate_below"):
            r = _one(summary, c["where"], col, "where")
            ok = r >= c["value"] if kind == "rate_at_least" else r < c["value"]
            return ok, f"{metric} rate {r:.2f} (claim {'>=' if kind == 'rate_at_least' else '<'} {c['value']})"
        if kind in ("increases", "decreases"):
            sel = _select(summary, c.get("where")).sort_values(x)
            y = sel[col].to_numpy(np.float64)
            y = np.where(np.isfinite(y), y, np.nanmax(np.where(np.isfinite(y), y, np.nan)) * 10 if np.isfinite(y).any() else 0)
            rho = pd.Series(sel[x].to_numpy()).corr(pd.Series(y), method="spearman")
            ok = rho > 0.5 if kind == "increases" else rho < -0.5
            return bool(ok), f"Spearman rho of median {metric} along {x}: {rho:+.2f}"
    except (KeyError, ValueError, S.StudyError) as e:
        return None, f"could not evaluate ({e})"
    return None, "unknown kind"


def reference_table(st: S.Study, summary: pd.DataFrame) -> pd.DataFrame | None:
    """The paper's rows beside this project's numbers for the same conditions."""
    ref = st.reference
    if not ref:
        return None
    cols = ref["columns"]
    cond = [c for c in cols if c in st.group_names]
    out = []
    for row in ref["rows"]:
        rec = dict(zip(cols, row))
        sel = _select(summary, {c: rec[c] for c in cond})
        for c in cols:
            if c in cond:
                continue
            ours = float(sel[c].iloc[0]) if len(sel) == 1 and c in sel else np.nan
            paper = rec[c]
            out.append({**{k: rec[k] for k in cond}, "quantity": c,
                        "paper": np.nan if paper is None else float(paper), "swingjax": ours,
                        "ours_range": _range(sel, c)})
    return pd.DataFrame(out)


def _range(sel, col):
    metric, _, stat = col.partition(".")
    if len(sel) != 1 or f"{metric}.min" not in sel:
        return ""
    return f"{sel[f'{metric}.min'].iloc[0]:.3g}..{sel[f'{metric}.max'].iloc[0]:.3g}"


def _verdict(paper, ours, rng):
    if not (np.isfinite(paper) and np.isfinite(ours)):
        return "n/a"
    rel = (ours - paper) / abs(paper) if paper else np.inf
    inside = False
    if rng:
        lo, hi = (float(v) for v in rng.split(".."))
        inside = lo <= paper <= hi
    if abs(rel) <= 0.15 or inside:
        return f"agrees ({rel:+.0%})"
    return f"**differs** ({rel:+.0%})"


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "inf" if v > 0 else ("n/a" if np.isnan(v) else "-inf")
        return f"{v:.4g}"
    return str(v)


def markdown(st: S.Study, summary: pd.DataFrame, checks: list, ref: pd.DataFrame | None,
             command: str, plots: list, n_rows: int) -> str:
    sp = st.spec
    lines = [f"# {st.title}", "",
             f"Study `{st.name}` ({st.path.name}); paper: {st.paper or '-'}. "
             f"{n_rows} rollouts: {sp.n_points} conditions x {sp.seeds} seeds, {sp.duration_s:g} s each, "
             f"evaluation window {sp.window_s:g} s after control ON; scenario {st.scenario}.", "",
             f"Made by: `{command}`", ""]
    if st.notes:
        lines += [st.notes.strip(), ""]
    if st.findings:
        lines += ["## What this shows", "", "(Written by a person after reading the committed run; the "
                  "tables below are generated.)", "", st.findings.strip(), ""]
    lines += ["## This project's results (per condition, over seeds)", ""]
    show = list(st.group_names) + ["n"]
    for m in st.report["metrics"]:
        show += [c for c in (f"{m}.mean", f"{m}.std", f"{m}.median", f"{m}.rate") if c in summary]
    show += [c for c in ("tau_s.no_decay", "converged.rate", "diverged.rate", "pivot_damping_1_s.median")
             if c in summary and c not in show]
    lines.append("| " + " | ".join(show) + " |")
    lines.append("|" + "---|" * len(show))
    for _, r in summary.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]) for c in show) + " |")
    lines.append("")
    if ref is not None and len(ref):
        lines += [f"## Beside the paper ({st.reference.get('source', 'reference')}, "
                  f"n = {st.reference.get('n', '?')} trials there)", ""]
        cond = [c for c in ref.columns if c in st.group_names]
        hdr = cond + ["quantity", "paper", "swingjax", "swingjax seed range", "verdict"]
        lines.append("| " + " | ".join(hdr) + " |")
        lines.append("|" + "---|" * len(hdr))
        for _, r in ref.iterrows():
            lines.append("| " + " | ".join([_fmt(r[c]) for c in cond] + [
                r["quantity"], _fmt(r["paper"]), _fmt(r["swingjax"]), r["ours_range"],
                _verdict(r["paper"], r["swingjax"], r["ours_range"])]) + " |")
        lines += ["", "A verdict 'agrees' means within 15 % of the paper's value or the paper's value inside "
                  "this project's seed range; the paper has n = 3 trials or fewer per condition.", ""]
        if st.reference.get("notes"):
            lines += [st.reference["notes"].strip(), ""]
    if checks:
        lines += ["## The paper's trends", ""]
        for c, (ok, detail) in checks:
            mark = "appears" if ok else ("could not be evaluated" if ok is None else "**does not appear**")
            lines.append(f"- {c['claim']}: {mark} — {detail}.")
        lines.append("")
    if plots:
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(lines)
