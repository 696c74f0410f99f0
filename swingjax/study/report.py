"""From a study's runs table to summary.csv, the paper's trends as checks, and report.md.

    summary = report.summarize(runs, names)                 # per condition, over seeds
    appears, detail = report.evaluate_check(check, runs, names)
    text = report.markdown(st, summary, checks, report.reference_table(st, summary), command, plots, n)

`screen` is the column selection `swingjax sweep` prints. Which rollouts each statistic is over,
how a row is judged beside the paper, and the check kinds: docs/engine.md.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from swingjax.engine import spec
from swingjax.study.study import RATE_METRICS, STAT_METRICS, Study, StudyError, matches  # noqa: F401

# Statistics of the decay fit: only over rollouts whose swing decayed.
DECAY_METRICS = {"tau_s", "tau_r2"}
# Figures fixed by a condition's parameters: over every rollout, diverged or not.
PARAMETER_FIGURES = {"lean_feedback_gain"}
# Above this share of a condition excluded (diverged, or no decay for tau), a comparison with the
# paper is "not comparable": the median of the rest would describe a selected minority.
EXCLUDED_MAX = 0.25
# Tolerance of a location the paper gives without a sigma (one trial, or no std column); a study's
# [reference] rel_tol replaces it where the paper's own scatter is known to be smaller.
REL_TOL = 0.15
BOOT = 2000          # bootstrap resamples per condition
CONFIDENCE = 0.95
NOT_SIGNIFICANT = "not significant"


def with_derived(df: pd.DataFrame) -> pd.DataFrame:
    """Add figures derived from the runs' columns: the paper's EKF-FFT difference is absolute."""
    if "ekf_fft_diff_pct" in df and "ekf_fft_abs_diff_pct" not in df:
        df = df.assign(ekf_fft_abs_diff_pct=df["ekf_fft_diff_pct"].abs())
    return df


def _diverged(g: pd.DataFrame) -> np.ndarray:
    return g["diverged"].to_numpy(bool) if "diverged" in g else np.zeros(len(g), bool)


def included(g: pd.DataFrame, metric: str) -> np.ndarray:
    """Which rollouts of `g` enter the statistics of `metric` (docs/engine.md)."""
    if metric in PARAMETER_FIGURES:
        return np.ones(len(g), bool)
    keep = ~_diverged(g)
    if metric in DECAY_METRICS and "tau_s" in g:
        keep &= np.isfinite(g["tau_s"].to_numpy(np.float64))
    return keep


_HUGE = 1e300


def _stats_of(v: np.ndarray) -> dict:
    fin = v[np.isfinite(v)]
    # NaN (never converged) counts as +inf; a quantile next to an inf is inf (numpy's
    # interpolation would make it NaN), hence the stand-in.
    never = np.where(np.isnan(v) | np.isposinf(v), _HUGE, np.where(np.isneginf(v), -_HUGE, v))
    q = np.quantile(never, [0.25, 0.5, 0.75]) if v.size else np.full(3, np.nan)
    q = np.where(q >= _HUGE * 1e-10, np.inf, np.where(q <= -_HUGE * 1e-10, -np.inf, q))
    return {"mean": fin.mean() if fin.size else np.nan, "std": fin.std(ddof=1) if fin.size > 1 else np.nan,
            "min": fin.min() if fin.size else np.nan, "max": fin.max() if fin.size else np.nan,
            "median": float(q[1]), "q25": float(q[0]), "q75": float(q[2]), "n": int(v.size)}


def summarize(df: pd.DataFrame, names: list) -> pd.DataFrame:
    df = with_derived(df)
    rows = []
    for key, g in df.groupby(list(names), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(names, key))
        row["n"] = len(g)
        div = _diverged(g)
        row["diverged.n"] = int(div.sum())
        for m in STAT_METRICS:
            if m in g:
                v = g[m].to_numpy(np.float64)[included(g, m)]
                row.update({f"{m}.{k}": s for k, s in _stats_of(v).items()})
        if "tau_s" in g:
            row["tau_s.no_decay"] = int((~div & ~np.isfinite(g["tau_s"].to_numpy(np.float64))).sum())
            if "tau_grew" in g:   # of those, the ones whose swing grew in the window
                row["tau_s.grew"] = int((~div & g["tau_grew"].to_numpy(bool)).sum())
        for m in RATE_METRICS:
            if m in g:
                row[f"{m}.rate"] = float(g[m].mean())
        rows.append(row)
    return pd.DataFrame(rows)


# The sweep command's one-screen answer: these columns of `summarize`, under the names it prints.
SCREEN_COLUMNS = {"n": "n", "tau_s.median": "tau_s", "tau_s.no_decay": "no_decay", "converged.rate": "converged",
                  "convergence_time_s.median": "conv_time_s", "ekf_fft_abs_diff_pct.median": "ekf_err_pct",
                  "drel_rms_m.median": "drel_rms_m", "pivot_damping_1_s.median": "pivot_damping_1_s",
                  "diverged.rate": "diverged"}


def screen(df: pd.DataFrame, names: list) -> pd.DataFrame:
    """Per condition, what `swingjax sweep` prints: a column selection of `summarize`."""
    keys = list(names) or ["point"]
    table = summarize(df, keys)
    shown = {k: v for k, v in SCREEN_COLUMNS.items() if k in table}
    return table[keys + list(shown)].rename(columns=shown)


def excluded(row, metric: str) -> tuple:
    """(count, words) of a summary row's rollouts left out of `metric`'s statistics."""
    if metric in PARAMETER_FIGURES:
        return 0, ""
    div = int(row.get("diverged.n", 0))
    nod = int(row.get("tau_s.no_decay", 0)) if metric in DECAY_METRICS else 0
    words = [w for c, w in ((div, f"{div} diverged"), (nod, f"{nod} no decay")) if c]
    return div + nod, " and ".join(words)


# ------------------------------------------------------------------------------------------
# Checks: per-rollout values, bootstrapped over seeds
# ------------------------------------------------------------------------------------------

def _select(table: pd.DataFrame, where: dict) -> pd.DataFrame:
    m = np.ones(len(table), bool)
    for k, v in (where or {}).items():
        m &= matches(table[k], v)
    return table[m]


def check_values(g: pd.DataFrame, metric: str) -> np.ndarray:
    """One condition's per-rollout values as a check reads them (docs/engine.md)."""
    if metric in RATE_METRICS:
        return g[metric].to_numpy(np.float64)
    v = g[metric].to_numpy(np.float64)
    if metric in ("tau_s", "convergence_time_s"):    # never decayed / never converged
        return np.where(_diverged(g) | np.isnan(v), np.inf, v)
    return v[~np.isnan(v)]


def _statistic(metric):
    return np.mean if metric in RATE_METRICS else np.median


def _boot(v: np.ndarray, metric: str, rng) -> np.ndarray:
    """BOOT resampled statistics (median, or mean for a rate) of one condition's values."""
    if v.size == 0:
        return np.full(BOOT, np.nan)
    idx = rng.integers(0, v.size, (BOOT, v.size))
    return _statistic(metric)(v[idx], axis=1)


def _interval(samples: np.ndarray) -> tuple:
    a = (1.0 - CONFIDENCE) / 2.0
    s = samples[~np.isnan(samples)]
    if s.size < 0.9 * samples.size:   # mostly undefined (inf / inf)
        return np.nan, np.nan
    s = np.sort(s)                    # order statistics: no interpolation across inf
    return float(s[int(np.floor(a * (s.size - 1)))]), float(s[int(np.ceil((1.0 - a) * (s.size - 1)))])


def _ratio(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((a == 0) & (b == 0), np.nan, np.asarray(a, np.float64) / np.asarray(b, np.float64))


def _spread(*values) -> float:
    """Robust seed-to-seed spread (pooled IQR / 1.349) of finite values."""
    iqr = [np.subtract(*np.quantile(v[np.isfinite(v)], [0.75, 0.25])) for v in values
           if np.isfinite(v).sum() > 1]
    return float(np.mean(iqr)) / 1.349 if iqr else np.nan


def _one(runs, names, where, what) -> pd.DataFrame:
    sel = _select(runs, where)
    n_cond = len(sel.groupby(list(names))) if len(sel) else 0
    if n_cond != 1:
        raise StudyError(f"check: {what} {where} selects {n_cond} conditions, expected 1")
    return sel


def _counted(g, metric) -> str:
    div = int(_diverged(g).sum())
    if metric == "tau_s":
        nod = int((~_diverged(g) & ~np.isfinite(g["tau_s"].to_numpy(np.float64))).sum())
        return f" [{div} diverged, {nod} no decay of {len(g)}: counted as never decaying]" if div + nod else ""
    return f" [{div} of {len(g)} diverged]" if div else ""


def _judge(point_ok: bool, interval_ok: bool, detail: str) -> tuple:
    if not point_ok:
        return False, detail
    if not interval_ok:
        return False, f"{NOT_SIGNIFICANT}: {detail}"
    return True, detail


def _fmt_ci(lo, hi):
    return "undefined" if np.isnan(lo) and np.isnan(hi) else f"{_short(lo)}..{_short(hi)}"


def _short(v):
    return ("inf" if v > 0 else "-inf") if np.isinf(v) else ("n/a" if np.isnan(v) else f"{v:.3g}")


def evaluate_check(c: dict, runs: pd.DataFrame, names: list) -> tuple:
    """-> (appears: bool | None, detail: str); a 'not significant' detail starts so (False)."""
    runs = with_derived(runs)
    rng = np.random.default_rng(0)
    kind, metric = c["kind"], c.get("metric", "tau_s")
    x = c.get("x")
    stat = "rate" if metric in RATE_METRICS else "median"
    try:
        if metric not in runs:
            raise KeyError(metric)
        given = ""
        if c.get("given"):
            ok_g, detail_g = evaluate_check({"metric": metric, **c["given"]}, runs, names)
            if ok_g is not True:
                return (None if ok_g is None else False), f"vacuous: its premise does not hold ({detail_g})"
            given = f"; premise: {detail_g}"
        if kind in ("argmin_in", "increases", "decreases"):
            sel = _select(runs, c.get("where")).sort_values(x)
            groups = list(sel.groupby(x, sort=True))
            if len(groups) < 2:
                raise StudyError(f"check: {c.get('where')} selects {len(groups)} values of {x}")
            xs = np.array([float(k) for k, _ in groups])
            vals = [check_values(g, metric) for _, g in groups]
            point = np.array([_statistic(metric)(v) if v.size else np.nan for v in vals])
            boots = np.stack([_boot(v, metric, rng) for v in vals], axis=1)    # (BOOT, n_x)
            if kind == "argmin_in":
                i = int(np.nanargmin(np.where(np.isnan(point), np.inf, point)))
                at = xs[i]
                inside = (xs >= c["lo"]) & (xs <= c["hi"])
                share = float(np.mean(inside[np.argmin(np.where(np.isnan(boots), np.inf, boots), axis=1)]))
                detail = (f"smallest {stat} {metric} {point[i]:.3g} at {x} = {at:g}; in [{c['lo']:g}, {c['hi']:g}] "
                          f"in {share:.0%} of seed resamples")
                return _judge(bool(inside[i]), share >= CONFIDENCE, detail + given)
            rho = _spearman(xs, point)
            rhos = np.array([_spearman(xs, b) for b in boots])
            lo, hi = _interval(rhos)
            want = 1.0 if kind == "increases" else -1.0
            detail = (f"Spearman rho of {stat} {metric} along {x}: {rho:+.2f} "
                      f"({CONFIDENCE:.0%} interval over seeds {_fmt_ci(lo, hi)})")
            return _judge(bool(want * rho > 0.5), bool(np.isfinite(lo) and (lo > 0 if want > 0 else hi < 0)),
                          detail + given)
        if kind in ("ratio_below", "ratio_above"):
            ga = _one(runs, names, c["where"], "where")
            gb = _one(runs, names, c["base"], "base")
            va, vb = check_values(ga, metric), check_values(gb, metric)
            a, b = _statistic(metric)(va), _statistic(metric)(vb)
            r = float(_ratio(a, b))
            if np.isnan(r):
                return None, f"{stat} {metric} is {a:.3g} in both: the ratio is undefined{_counted(ga, metric)}"
            lo, hi = _interval(_ratio(_boot(va, metric, rng), _boot(vb, metric, rng)))
            below = kind == "ratio_below"
            spread = _spread(va, vb)
            effect = f"; difference {a - b:+.3g} = {(a - b) / spread:+.2f} seed spreads" \
                if np.isfinite(a - b) and np.isfinite(spread) and spread > 0 else ""
            detail = (f"{stat} {metric} {a:.3g} vs {b:.3g}: ratio {r:.2f} ({CONFIDENCE:.0%} interval over seeds "
                      f"{_fmt_ci(lo, hi)}; claim {'<' if below else '>'} {c['value']}){effect}"
                      f"{_counted(ga, metric)}")
            point_ok = r < c["value"] if below else r > c["value"]
            interval_ok = (hi < c["value"]) if below else (lo > c["value"])
            return _judge(point_ok, bool(interval_ok), detail + given)
        if kind == "not_below":
            gb = _one(runs, names, c["base"], "base")
            vb = check_values(gb, metric)
            b, bb = _statistic(metric)(vb), _boot(vb, metric, rng)
            sel = _select(runs, c.get("where"))
            sel = sel[sel[x] >= c["x_min"] - 1e-12]
            parts, point_ok, interval_ok = [], True, True
            for xv, g in sel.groupby(x, sort=True):
                va = check_values(g, metric)
                r = float(_ratio(_statistic(metric)(va), b))
                lo, _ = _interval(_ratio(_boot(va, metric, rng), bb))
                point_ok &= bool(r >= c["value"])
                interval_ok &= bool(np.isfinite(lo) and lo >= c["value"]) or bool(np.isposinf(r))
                parts.append(f"{r:.2f} (from {lo:.2f})" if np.isfinite(lo) else f"{r:.2f}")
            if not parts:
                raise StudyError(f"check: no condition with {x} >= {c['x_min']:g}")
            detail = (f"{x} >= {c['x_min']:g}: {stat} {metric} / base = " + ", ".join(parts)
                      + f" (claim >= {c['value']}; lower ends of {CONFIDENCE:.0%} intervals over seeds)")
            return _judge(point_ok, interval_ok, detail + given)
        if kind in ("rate_at_least", "rate_below"):
            g = _one(runs, names, c["where"], "where")
            v = check_values(g, metric)
            r = float(np.mean(v))
            lo, hi = _interval(_boot(v, metric, rng))
            least = kind == "rate_at_least"
            detail = (f"{metric} rate {r:.2f} of {v.size} ({CONFIDENCE:.0%} interval over seeds {_fmt_ci(lo, hi)}; "
                      f"claim {'>=' if least else '<'} {c['value']})")
            return _judge(r >= c["value"] if least else r < c["value"],
                          bool(lo >= c["value"] if least else hi < c["value"]), detail + given)
    except (KeyError, ValueError, StudyError) as e:
        return None, f"could not be evaluated ({e})"
    return None, "unknown kind"


def _spearman(x, y) -> float:
    y = np.asarray(y, np.float64)
    if np.isnan(y).any():
        return np.nan
    # ties (inf, inf) share a rank, as pandas' Spearman does
    return float(pd.Series(x).corr(pd.Series(y).rank(), method="spearman"))


# ------------------------------------------------------------------------------------------
# Beside the paper
# ------------------------------------------------------------------------------------------

def _sigma_interval(s: float, n: int) -> tuple:
    """95 % chi-square interval of a normal sigma whose sample std from n trials is s."""
    from scipy.stats import chi2
    dof = n - 1
    return s * math.sqrt(dof / chi2.ppf(0.975, dof)), s * math.sqrt(dof / chi2.ppf(0.025, dof))


def verdict(quantity: str, paper: float, paper_sigma: float, paper_n: int, ours: float, ours_lo: float,
            ours_hi: float, n: int, n_excluded: int, excluded_words: str, rel_tol: float = REL_TOL) -> str:
    """The verdict of one row beside the paper (docs/engine.md): location rows compare the
    paper's value +- sigma with our median and interquartile range, spread rows std with std."""
    stat = quantity.partition(".")[2]
    note = f" ({n_excluded} of {n}: {excluded_words})" if n_excluded else ""
    if n and n_excluded / n > EXCLUDED_MAX:
        return f"**not comparable**{note}"
    if stat in ("min", "max"):
        return "not judged (extremes grow with the number of trials)" + note
    if paper is None or np.isnan(paper) or np.isnan(ours):
        return "n/a" + note
    if np.isinf(paper) or np.isinf(ours):
        same = np.isinf(paper) and np.isinf(ours) and np.sign(paper) == np.sign(ours)
        return ("agrees (both inf)" if same else f"**differs** ({'paper' if np.isinf(paper) else 'ours'} inf)") + note
    rel = (ours - paper) / abs(paper) if paper else np.inf
    if stat == "std":
        if paper_n < 2:
            return "n/a (one trial)" + note
        lo, hi = _sigma_interval(paper, paper_n)
        ok = lo <= ours <= hi
    else:
        sigma = paper_sigma if np.isfinite(paper_sigma) else rel_tol * abs(paper)
        ok = (ours_lo <= paper <= ours_hi) or abs(ours - paper) <= sigma
    return (f"agrees ({rel:+.0%})" if ok else f"**differs** ({rel:+.0%})") + note


def reference_table(st: Study, summary: pd.DataFrame) -> pd.DataFrame | None:
    """The paper's rows beside this project's numbers for the same conditions, with verdicts."""
    ref = st.reference
    if not ref:
        return None
    cols = ref["columns"]
    cond = [c for c in cols if c in st.group_names]
    paper_n = int(ref.get("n", 1))
    rel_tol = float(ref.get("rel_tol", REL_TOL))
    out = []
    for row in ref["rows"]:
        rec = dict(zip(cols, row))
        sel = _select(summary, {c: rec[c] for c in cond})
        one = sel.iloc[0] if len(sel) == 1 else None
        for c in cols:
            if c in cond:
                continue
            metric, _, stat = c.partition(".")
            paper = np.nan if rec[c] is None else float(rec[c])
            sd = rec.get(f"{metric}.std")
            sigma = float(sd) if stat in ("mean", "median") and sd is not None else np.nan
            got = lambda s: float(one[f"{metric}.{s}"]) if one is not None and f"{metric}.{s}" in one else np.nan
            # like with like: a location against our median, a spread against our std
            ours = {"mean": got("median"), "median": got("median"), "rate": got("rate")}.get(stat, got(stat))
            lo, hi = (got("q25"), got("q75")) if stat in ("mean", "median") else (np.nan, np.nan)
            n = int(one["n"]) if one is not None else 0
            k, words = excluded(one, metric) if one is not None else (0, "")
            out.append({**{kk: rec[kk] for kk in cond}, "quantity": c, "paper": paper, "paper_sigma": sigma,
                        "swingjax": ours, "swingjax_lo": lo, "swingjax_hi": hi, "n": n, "excluded": k,
                        "verdict": verdict(c, paper, sigma, paper_n, ours, lo, hi, n, k, words, rel_tol)})
    return pd.DataFrame(out)


def paper_points(ref: pd.DataFrame | None, metric: str, x: str, group) -> pd.DataFrame | None:
    """The paper's location rows of `metric` for a plot against x: x, mean, std and the group
    columns they carry."""
    if ref is None or not len(ref) or x not in ref:
        return None
    r = ref[ref["quantity"].isin([f"{metric}.mean", f"{metric}.median"])]
    if not len(r):
        return None
    keep = [g for g in (group or []) if g in r]
    return pd.DataFrame({"x": r[x].to_numpy(float), "mean": r["paper"].to_numpy(float),
                         "std": r["paper_sigma"].to_numpy(float), **{g: r[g].to_numpy() for g in keep}})


# ------------------------------------------------------------------------------------------
# report.md
# ------------------------------------------------------------------------------------------

def _fmt(v):
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "inf" if v > 0 else ("n/a" if np.isnan(v) else "-inf")
        return f"{v:.4g}"
    return str(v)


def _paper_cell(r) -> str:
    s = _fmt(r["paper"])
    return s + (f" ± {_fmt(r['paper_sigma'])}" if np.isfinite(r["paper_sigma"]) else "")


def _ours_cell(r) -> str:
    stat = r["quantity"].partition(".")[2]
    s = _fmt(r["swingjax"])
    if stat in ("mean", "median"):
        s = f"median {s} [{_fmt(r['swingjax_lo'])}, {_fmt(r['swingjax_hi'])}]"
    return s


def mark(ok, detail: str) -> str:
    if ok is None:
        return "could not be evaluated"
    if ok:
        return "appears"
    return f"**{NOT_SIGNIFICANT}**" if detail.startswith(NOT_SIGNIFICANT) else "**does not appear**"


def findings_lines(st: Study) -> list[str]:
    """The study file's findings; flagged when this run flew another airframe than they were written on."""
    if not st.findings:
        return []
    if st.airframe != st.findings_airframe:
        return ["## What the study file says", "",
                f"(Written by a person after reading the committed run on "
                f"{st.findings_airframe or 'the default airframe'}; this run flew `{st.airframe or 'the default'}`, "
                "so it may not hold here: the tables below are this run's.)", "", st.findings.strip(), ""]
    return ["## What this shows", "", "(Written by a person after reading the committed run; the "
            "tables below are generated.)", "", st.findings.strip(), ""]


def markdown(st: Study, summary: pd.DataFrame, checks: list, ref: pd.DataFrame | None,
             command: str, plots: list, n_rows: int) -> str:
    sp = st.spec
    lines = [f"# {st.title}", "",
             f"Study `{st.name}` ({st.path.name}); paper: {st.paper or '-'}. "
             f"{n_rows} rollouts: {sp.n_points} conditions x {sp.seeds} seeds, {sp.duration_s:g} s each, "
             f"evaluation window {sp.window_s:g} s after "
             f"{'the let-go (or control ON, if later)' if st.scenario == 'pump-release' else 'control ON'}; "
             f"ground {st.ground}; airframe {st.airframe or 'params.py'}; scenario {st.scenario}; injection "
             f"path{'s' if len(spec.spec_paths(sp)) > 1 else ''}: {', '.join(spec.path_text(p) for p in spec.spec_paths(sp))}; "
             f"MJX implementation: {sp.impl}.", "",
             f"Made by: `{command}`", ""]
    if st.notes:
        lines += [st.notes.strip(), ""]
    lines += findings_lines(st)
    lines += ["## This project's results (per condition, over seeds)", "",
              "Statistics leave out diverged rollouts (`diverged.n`), and those of tau also the rollouts "
              "whose swing did not decay (`tau_s.no_decay`); `M.n` is the number a metric M is over.", ""]
    show = list(st.group_names) + ["n"]
    show += [c for c in ("diverged.n", "tau_s.no_decay") if c in summary]
    for m in st.report["metrics"]:
        show += [c for c in (f"{m}.n", f"{m}.mean", f"{m}.std", f"{m}.median", f"{m}.rate") if c in summary
                 and not (c == f"{m}.n" and (summary[c] == summary["n"]).all())]
    show += [c for c in ("converged.rate", "pivot_damping_1_s.median") if c in summary and c not in show]
    lines.append("| " + " | ".join(show) + " |")
    lines.append("|" + "---|" * len(show))
    for _, r in summary.iterrows():
        lines.append("| " + " | ".join(_fmt(r[c]) for c in show) + " |")
    lines.append("")
    if ref is not None and len(ref):
        lines += [f"## Beside the paper ({st.reference.get('source', 'reference')}, "
                  f"n = {st.reference.get('n', '?')} trials there)", ""]
        cond = [c for c in ref.columns if c in st.group_names]
        hdr = cond + ["quantity", "paper", "swingjax", "verdict"]
        lines.append("| " + " | ".join(hdr) + " |")
        lines.append("|" + "---|" * len(hdr))
        for _, r in ref.iterrows():
            lines.append("| " + " | ".join([_fmt(r[c]) for c in cond] + [
                r["quantity"], _paper_cell(r), _ours_cell(r), r["verdict"]]) + " |")
        tol = float(st.reference.get("rel_tol", REL_TOL))
        lines += ["", f"Like against like. A paper's mean or median (± its sigma where the paper gives one, "
                  f"else ± {tol:.0%}) against this project's median [interquartile range over seeds]: "
                  "'agrees' when the paper's value lies in that range or the median within the paper's "
                  "± sigma. A paper's std against this project's std: 'agrees' inside the 95 % interval of a "
                  "sigma estimated from the paper's n trials. Min and max are not judged. A row with more "
                  f"than {EXCLUDED_MAX:.0%} of its rollouts diverged (or, for tau, not decaying) is not "
                  "comparable; fewer are said in the verdict.", ""]
        if st.reference.get("notes"):
            lines += [st.reference["notes"].strip(), ""]
    if checks:
        lines += ["## The paper's trends", "",
                  f"Each trend is read on the per-rollout values and bootstrapped over seeds ({BOOT} resamples):"
                  f" it appears when the {CONFIDENCE:.0%} interval clears the claim, and is not significant "
                  "when only the estimate does. Effect sizes are in seed spreads (interquartile range / 1.349).",
                  ""]
        for c, (ok, detail) in checks:
            said = detail[len(NOT_SIGNIFICANT) + 2:] if ok is False and detail.startswith(NOT_SIGNIFICANT) else detail
            lines.append(f"- {c['claim']}: {mark(ok, detail)} — {said}.")
        lines.append("")
    if plots:
        lines += ["## Plots", ""] + [f"![{p}]({p})" for p in plots] + [""]
    return "\n".join(lines)
