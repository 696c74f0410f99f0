"""Region maps of a sweep: where the damper helps, hurts or diverges, and where the EKF converges.

    ratios = regions.tau_ratio(df)                    # per condition: tau_on / tau_off, region
    bound = regions.kc_boundary(ratios, along="mass")  # largest safe and best k_c per mass
    maps.write("runs/my_sweep")                       # DIR/regions/: maps, boundaries.csv, summary.md

Pure functions of the runs table (store.py's schema); maps.py writes them and has plots.py draw
them (so plots.py, which labels with these definitions, and this module import no circle); tune.py
builds on the same definitions. The definitions: docs/engine.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.engine import grid
from swingjax.engine.store import TABLE


class RegionError(ValueError):
    """The sweep table lacks a column or a value the region maps need; one line says which."""


# How the paper and ArduPilot write a sweep name, where that is not the name itself; the units
# are grid.SWEEPABLE's.
SYMBOLS = {"kc": "k_c", "qw": "Q_W", "length": "L", "mass": "m_L", "rmeas": "R_MEAS", "inn_max": "INN_MAX",
           "w_init": "W_INIT", "pred_time": "PRED_TIME", "vehicle_mass": "m_Q", "thrust_mismatch": "thrust mismatch",
           "input_tc": "ATC_INPUT_TC", "ang_p": "ATC_ANG_P", "pos_p": "PSC_POSXY_P", "vel_p": "PSC_VELXY_P"}
# Written without their unit, as ArduPilot's parameter list gives its controller gains and the
# paper R_MEAS.
BARE = {"rmeas", "ang_p", "pos_p", "vel_p"}
_NO_UNIT = ("-", "enum", "flag")

NEUTRAL_BAND = 0.05           # a tau ratio within 5 % of 1 is inside a median's seed scatter
DIVERGED_FRACTION_MAX = 0.0   # one flipped vehicle is not something to fly
CONVERGED_RATE_MIN = 0.5      # a Q_W converges at a length when half its seeds do
KC_ZERO_ATOL = 1e-12          # k_c values written by the sweep are exact; this only absorbs -0.0
REGIONS = ("helps", "neutral", "hurts", "no decay", "diverged")   # in order of severity
SAFE_REGIONS = ("helps", "neutral")
PAPER_QW = 0.0005             # the paper's Q_W of the variable-length experiment (Table 5)

_SEVERITY = {name: i for i, name in enumerate(REGIONS)}


# ------------------------------------------------------------------------------------------
# table access
# ------------------------------------------------------------------------------------------

def read_table(run_dir) -> pd.DataFrame:
    path = Path(run_dir) / TABLE
    if not path.exists():
        raise RegionError(f"no sweep table at {path} (run `swingjax sweep --out {run_dir}` first)")
    try:
        return pd.read_parquet(path)
    except (OSError, ValueError) as error:
        raise RegionError(f"cannot read the sweep table {path}: {error}") from None


def sweep_names() -> tuple[str, ...]:
    """Every name the sweep engine can sweep, in grid.SWEEPABLE's order (each a column of the runs
    table): a swept column missing here would be pooled silently instead of aggregated by its worst case."""
    return tuple(grid.SWEEPABLE)


def swept_columns(df: pd.DataFrame) -> list[str]:
    """Sweep columns holding more than one distinct value, in sweep_names() order."""
    return [c for c in sweep_names() if c in df.columns and df[c].nunique(dropna=False) > 1]


def symbol(name: str) -> str:
    return SYMBOLS.get(name, name)


def unit(name: str) -> str:
    """The unit a map prints for a sweep name: grid.SWEEPABLE's, '' for none (and for BARE names)."""
    sweepable = grid.SWEEPABLE.get(name)
    text = sweepable.unit if sweepable is not None and name not in BARE else ""
    return "" if text in _NO_UNIT else text


def label(name: str, value=None) -> str:
    """'m_L [kg]', or with a value 'm_L = 0.378 kg'."""
    text, u = symbol(name), unit(name)
    if value is None:
        return f"{text} [{u}]" if u else text
    return f"{text} = {value:g}" + (f" {u}" if u else "")


def require_columns(df: pd.DataFrame, columns, purpose: str) -> None:
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise RegionError(f"sweep table lacks column(s) {', '.join(map(repr, missing))} needed for {purpose}")
    if len(df) == 0:
        raise RegionError(f"sweep table has no rows; {purpose} needs some")


def _condition_columns(df: pd.DataFrame, by, first: str | None) -> list[str]:
    """`by` (default: every swept column) with `first` in front when given."""
    cols = list(swept_columns(df) if by is None else by)
    if first is not None:
        cols = [first] + [c for c in cols if c != first]
    return cols


def describe(row, columns) -> str:
    """'m_L = 0.471 kg, L = 1.04 m' for the given columns of one condition."""
    return ", ".join(label(c, float(row[c])) for c in columns)


def _no_decay_as_inf(values: pd.Series) -> np.ndarray:
    v = values.to_numpy(dtype=float)
    return np.where(np.isnan(v), np.inf, v)


# ------------------------------------------------------------------------------------------
# damping: tau ratio, regions, safe k_c
# ------------------------------------------------------------------------------------------

def classify(ratio, diverged_frac, neutral: float = NEUTRAL_BAND) -> np.ndarray:
    """Region names (docs/engine.md) for arrays of ratios and diverged fractions."""
    ratio = np.asarray(ratio, dtype=float)
    div = np.asarray(diverged_frac, dtype=float) > DIVERGED_FRACTION_MAX
    return np.select([div, np.isnan(ratio), ratio < 1.0 - neutral, ratio > 1.0 + neutral],
                     ["diverged", "no decay", "helps", "hurts"], "neutral")


def tau_ratio(df: pd.DataFrame, by=None, neutral: float = NEUTRAL_BAND) -> pd.DataFrame:
    """Per condition (unique values of the `by` columns; "kc" is always one of them): the tau ratio.

    `by` defaults to every swept column, which gives the table contract's per-condition ratio;
    rows of columns left out of `by` are pooled into the same medians. Returns one row per
    condition with the `by` columns, tau_on_s, tau_off_s, ratio, diverged_frac, n_rollouts,
    n_seeds, region.
    """
    by = _condition_columns(df, by, first="kc")
    require_columns(df, [*by, "tau_s", "diverged"], "the tau ratio")
    rest = by[1:]
    kc = df["kc"].to_numpy(dtype=float)
    off = np.isclose(kc, 0.0, rtol=0.0, atol=KC_ZERO_ATOL)
    if not off.any():
        values = ", ".join(f"{v:g}" for v in np.unique(kc)[:8])
        raise RegionError(f"sweep table has no k_c = 0 rows, the passive reference of the tau ratio "
                          f"(k_c values: {values}); sweep kc from 0")
    work = df[by].copy()
    work["kc"] = np.where(off, 0.0, kc)
    work["tau"] = _no_decay_as_inf(df["tau_s"])
    work["div"] = df["diverged"].to_numpy(dtype=float)
    work["seed"] = df["seed"].to_numpy() if "seed" in df.columns else 0
    cond = (work.groupby(by, sort=True)
            .agg(tau_on_s=("tau", "median"), diverged_frac=("div", "mean"),
                 n_rollouts=("tau", "size"), n_seeds=("seed", "nunique"))
            .reset_index())
    passive = cond.loc[cond["kc"] == 0.0, [*rest, "tau_on_s"]].rename(columns={"tau_on_s": "tau_off_s"})
    if rest:
        cond = cond.merge(passive, on=rest, how="left", validate="many_to_one")
    else:
        cond["tau_off_s"] = float(passive["tau_off_s"].iloc[0])
    orphan = cond["tau_off_s"].isna()
    if orphan.any():
        where = describe(cond.loc[orphan].iloc[0], rest)
        raise RegionError(f"no k_c = 0 rows share {where}: that condition has no passive reference "
                          f"({int(orphan.sum())} condition(s) lack one; a random/sobol sample has no "
                          f"passive twins, sweep kc on a grid)")
    on, off_tau = cond["tau_on_s"].to_numpy(), cond["tau_off_s"].to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = on / off_tau            # finite/inf = 0, inf/finite = inf, inf/inf = NaN
    ratio = np.where(cond["kc"].to_numpy() == 0.0, 1.0, ratio)
    cond["ratio"] = ratio
    cond["region"] = classify(ratio, cond["diverged_frac"], neutral)
    return cond[[*by, "tau_on_s", "tau_off_s", "ratio", "diverged_frac", "n_rollouts", "n_seeds", "region"]]


def worst_case(ratios: pd.DataFrame, keep) -> pd.DataFrame:
    """One row per unique `keep` values: the condition of highest severity, then highest ratio.

    The other condition columns of the returned row say where the worst case was found; a column
    `aggregated` lists the columns that were aggregated over.
    """
    keep = list(keep)
    others = [c for c in ratios.columns if c not in keep and c in sweep_names()]
    key = ratios.assign(_sev=ratios["region"].map(_SEVERITY),
                        _r=np.where(np.isnan(ratios["ratio"]), np.inf, ratios["ratio"]))
    worst = (key.sort_values(["_sev", "_r"], ascending=False, kind="stable")
             .groupby(keep, sort=True).head(1)
             .sort_values(keep).drop(columns=["_sev", "_r"]).reset_index(drop=True))
    worst["aggregated"] = ",".join(others)
    return worst


def kc_boundary(ratios: pd.DataFrame, along: str | None = None) -> pd.DataFrame:
    """Largest safe k_c and best k_c per value of `along` (worst case over the other columns).

    `ratios` is a `tau_ratio` table; `along=None` gives one row for the whole table. Columns:
    `along` (when given), largest_safe_kc (NaN when k_c = 0 itself is not safe), best_kc,
    best_ratio, first_unsafe_kc (NaN when the sweep never leaves the safe region),
    first_unsafe_region, limited_by (one line of words), aggregated.
    """
    keep = ["kc"] + ([along] if along else [])
    require_columns(ratios, [*keep, "ratio", "region"], "the k_c boundary")
    cells = worst_case(ratios, keep)
    others = [c for c in cells.columns if c in sweep_names() and c not in keep
              and ratios[c].nunique() > 1]
    rows = []
    groups = cells.groupby(along, sort=True) if along else [(None, cells)]
    for value, curve in groups:
        curve = curve.sort_values("kc").reset_index(drop=True)
        safe = curve["region"].isin(SAFE_REGIONS).to_numpy()
        n_safe = len(safe) if safe.all() else int(np.argmin(safe))
        prefix = curve.iloc[:n_safe]
        row = {} if along is None else {along: float(value)}
        row["largest_safe_kc"] = float(prefix["kc"].iloc[-1]) if n_safe else np.nan
        if n_safe:
            best = prefix.sort_values(["ratio", "kc"], kind="stable").iloc[0]
            row["best_kc"], row["best_ratio"] = float(best["kc"]), float(best["ratio"])
        else:
            row["best_kc"], row["best_ratio"] = np.nan, np.nan
        if n_safe < len(curve):
            bad = curve.iloc[n_safe]
            row["first_unsafe_kc"], row["first_unsafe_region"] = float(bad["kc"]), bad["region"]
            where = f" at {describe(bad, others)}" if others else ""
            row["limited_by"] = f"{bad['region']} from k_c = {bad['kc']:g}{where}"
        else:
            row["first_unsafe_kc"], row["first_unsafe_region"] = np.nan, ""
            row["limited_by"] = f"no boundary inside the sweep: safe up to its largest k_c, {curve['kc'].max():g}"
        row["aggregated"] = ",".join(others)
        rows.append(row)
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------------------
# convergence
# ------------------------------------------------------------------------------------------

def convergence(df: pd.DataFrame, by=None) -> pd.DataFrame:
    """Per condition (default: every swept column): convergence_rate, median_convergence_time_s,
    median_abs_error_pct, n_rollouts, n_seeds (definitions in docs/engine.md)."""
    by = _condition_columns(df, by, first=None)
    require_columns(df, [*by, "converged", "convergence_time_s", "ekf_fft_diff_pct"], "the convergence map")
    converged = df["converged"].to_numpy(dtype=bool)
    if "diverged" in df.columns:
        converged = converged & ~df["diverged"].to_numpy(dtype=bool)
    time = np.where(converged, _no_decay_as_inf(df["convergence_time_s"]), np.inf)
    work = df[by].copy() if by else pd.DataFrame(index=df.index)
    work["_all"] = 0
    work["conv"] = converged.astype(float)
    work["time"] = time
    work["err"] = np.abs(_no_decay_as_inf(df["ekf_fft_diff_pct"]))
    work["seed"] = df["seed"].to_numpy() if "seed" in df.columns else 0
    out = (work.groupby(by or ["_all"], sort=True)
           .agg(convergence_rate=("conv", "mean"), median_convergence_time_s=("time", "median"),
                median_abs_error_pct=("err", "median"), n_rollouts=("conv", "size"),
                n_seeds=("seed", "nunique"))
           .reset_index())
    return out.drop(columns=["_all"], errors="ignore")


def convergence_worst(conv: pd.DataFrame, keep) -> pd.DataFrame:
    """Worst case per `keep` cell: lowest rate, longest median time, largest median error."""
    keep = list(keep)
    return (conv.groupby(keep, sort=True)
            .agg(convergence_rate=("convergence_rate", "min"),
                 median_convergence_time_s=("median_convergence_time_s", "max"),
                 median_abs_error_pct=("median_abs_error_pct", "max"),
                 n_conditions=("convergence_rate", "size"))
            .reset_index())


def length_boundary(conv: pd.DataFrame, along: str = "qw",
                    rate_min: float = CONVERGED_RATE_MIN) -> pd.DataFrame:
    """Per value of `along`: the shortest length from which every longer swept length converges.

    Columns: `along`, shortest_converging_length_m (NaN when the longest length fails too),
    failing_lengths_m (comma-separated lengths below rate_min), rate_at_boundary, aggregated.
    """
    require_columns(conv, [along, "length", "convergence_rate"], "the convergence boundary")
    cells = convergence_worst(conv, [along, "length"])
    others = [c for c in conv.columns if c in sweep_names() and c not in (along, "length")
              and conv[c].nunique() > 1]
    rows = []
    for value, curve in cells.groupby(along, sort=True):
        curve = curve.sort_values("length", ascending=False).reset_index(drop=True)
        ok = (curve["convergence_rate"] >= rate_min).to_numpy()
        n_ok = len(ok) if ok.all() else int(np.argmin(ok))
        failing = curve.loc[~ok, "length"].sort_values()
        rows.append({along: float(value),
                     "shortest_converging_length_m": float(curve["length"].iloc[n_ok - 1]) if n_ok else np.nan,
                     "failing_lengths_m": ",".join(f"{v:g}" for v in failing),
                     "rate_at_boundary": float(curve["convergence_rate"].iloc[n_ok - 1]) if n_ok else np.nan,
                     "aggregated": ",".join(others)})
    return pd.DataFrame(rows)
