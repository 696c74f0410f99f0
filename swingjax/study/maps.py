"""The region maps of a sweep written out: DIR/regions/{*.png, boundaries.csv, summary.md, tau_ratio.csv,
convergence.csv} from regions.py's definitions, drawn by plots.py (imported only when maps are drawn).

    maps.write("runs/my_sweep")

Apart from regions.py so that plots.py, which labels and aggregates with regions.py, and the
writer, which calls plots.py, form no import circle.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.engine.spec import SweepError, path_text, spec_from_manifest, spec_paths
from swingjax.engine.store import read_manifest
from swingjax.files import write_atomic
from swingjax.study.regions import (CONVERGED_RATE_MIN, KC_ZERO_ATOL, NEUTRAL_BAND, PAPER_QW, RegionError,
                                    convergence, convergence_worst, kc_boundary, label, length_boundary, read_table,
                                    sweep_names, swept_columns, tau_ratio)


# ------------------------------------------------------------------------------------------
# the writer
# ------------------------------------------------------------------------------------------

def _values_text(values) -> str:
    values = sorted(set(float(v) for v in values))
    if len(values) <= 6:
        return ", ".join(f"{v:g}" for v in values)
    return f"{values[0]:g} ... {values[-1]:g}"


def _seconds(value) -> str:
    return f"{value:.3g} s" if np.isfinite(value) else "never (the median seed does not converge)"


def _gain_excess_finding(bound: pd.DataFrame) -> str:
    safe = bound.sort_values("mass")
    light, heavy = safe.iloc[0], safe.iloc[-1]
    def fmt(v):
        return "none" if not np.isfinite(v) else f"{v:g}"
    lo_v = -np.inf if np.isnan(light["largest_safe_kc"]) else light["largest_safe_kc"]
    hi_v = -np.inf if np.isnan(heavy["largest_safe_kc"]) else heavy["largest_safe_kc"]
    text = (f"largest safe k_c {fmt(light['largest_safe_kc'])} at {label('mass', light['mass'])}, "
            f"{fmt(heavy['largest_safe_kc'])} at {label('mass', heavy['mass'])}")
    if hi_v < lo_v:
        return f"**visible**: the safe k_c range shrinks with payload mass ({text})."
    return f"**not visible**: the safe k_c range does not shrink with payload mass ({text})."


def _short_length_finding(bound: pd.DataFrame, lengths) -> str:
    shortest_swept = min(lengths)
    show = bound[np.isclose(bound["qw"], PAPER_QW)] if np.isclose(bound["qw"], PAPER_QW).any() else bound
    visible, lines = False, []
    for _, row in show.iterrows():
        s = row["shortest_converging_length_m"]
        if np.isnan(s):
            lines.append(f"at Q_W = {row['qw']:g} even the longest L fails")
        elif s > shortest_swept:
            visible = True
            lines.append(f"at Q_W = {row['qw']:g} the EKF converges for L >= {s:g} m, "
                         f"not at L = {row['failing_lengths_m']} m")
        else:
            lines.append(f"at Q_W = {row['qw']:g} every swept L converges")
    word = "**visible**" if visible else "**not visible**"
    return f"{word}: " + "; ".join(lines) + "."


def existing_outputs(run_dir) -> list[Path]:
    """The files of an earlier `write` in DIR/regions (what --force would replace)."""
    out = Path(run_dir) / "regions"
    names = set(OPTIONAL_OUTPUTS) | {"boundaries.csv", "summary.md"}
    return sorted(p for p in out.iterdir() if p.name in names) if out.is_dir() else []


def write(run_dir, df: pd.DataFrame | None = None, force: bool = False, warnings=()) -> list[Path]:
    """Draw the region maps of a sweep and write DIR/regions/{*.png, boundaries.csv, summary.md,
    tau_ratio.csv, convergence.csv}. Returns the paths written (files are replaced atomically).
    Maps already there are kept unless force. `warnings` (why the runs failed a provenance check,
    drawn anyway with --force) go into every file: summary.md's head, a `warning` column of every
    CSV, the foot of every map."""
    from swingjax.study import plots   # matplotlib loads only when maps are drawn
    run_dir = Path(run_dir)
    existing = existing_outputs(run_dir)
    if existing and not force:
        raise RegionError(f"{existing[0]} exists; pass --force to overwrite the maps in {run_dir / 'regions'}")
    if df is None:
        df = read_table(run_dir)
    out = run_dir / "regions"
    swept = swept_columns(df)
    damping = "kc" in swept
    conv_axes = [c for c in ("qw", "length") if c in swept]
    if not damping and not conv_axes:
        raise RegionError(f"nothing to map: the sweep varies {', '.join(swept) or 'nothing'}; region maps "
                          f"need kc (damping) or qw/length (convergence)")
    paths: list[Path] = []
    boundaries: list[pd.DataFrame] = []
    warning = "; ".join(warnings)
    _write_csv = _csv_writer(warning)
    summary = [f"# Region maps of `{run_dir.name}`", "",
               *([f"**WARNING (written with --force): {w}**" for w in warnings] + [""] if warnings else []),
               f"{len(df)} rollouts. Swept: " + "; ".join(
                   f"{label(c)} ({df[c].nunique()} values: {_values_text(df[c])})" for c in swept) + ".",
               "Held fixed: " + (", ".join(label(c, float(df[c].iloc[0])) for c in sweep_names()
                                          if c in df.columns and c not in swept) or "nothing") + ".",
               _path_line(run_dir), "",
               "Figures are medians over the seeds of each condition; on a map, every other swept column "
               "is aggregated by its worst case. Regions: helps (tau ratio < "
               f"{1 - NEUTRAL_BAND:g}), neutral, hurts (> {1 + NEUTRAL_BAND:g}), diverged (any seed "
               "diverged), no decay (neither on nor off decays); safe = helps or neutral.", ""]

    if damping:
        ratios = tau_ratio(df, by=swept)
        paths.append(_write_csv(out / "tau_ratio.csv", ratios))
        summary += ["## Damping: tau_on / tau_off", ""]
        axes = [a for a in ("mass", "length") if a in swept]
        for axis in axes or [None]:
            bound = kc_boundary(ratios, along=axis)
            name = f"kc_{axis}" if axis else "kc"
            if axis:
                paths.append(plots.ratio_heatmap(ratios, axis, bound, out / f"tau_ratio_{name}.png", warning))
            else:
                paths.append(plots.ratio_line(ratios, bound, out / "tau_ratio_kc.png", warning))
            over = bound["aggregated"].iloc[0]
            summary += [("k_c x " + label(axis) if axis else "k_c")
                        + (f" (worst case over {over.replace(',', ', ')}):" if over else ":"), ""]
            for _, row in bound.iterrows():
                where = f" at {label(axis, row[axis])}" if axis else ""
                safe = row["largest_safe_kc"]
                best = (f"; best k_c {row['best_kc']:g} (ratio {row['best_ratio']:.2f})"
                        if np.isfinite(row["best_kc"]) and row["best_kc"] > 0
                        else "; no safe k_c > 0 beats the passive run")
                summary.append(f"- largest safe k_c{where}: {'none' if np.isnan(safe) else f'{safe:g}'} "
                               f"({row['limited_by']}){best}")
            boundaries.append(_boundary_rows(bound, name, axis, "largest_safe_kc"))
            summary.append("")
        finding = (_gain_excess_finding(kc_boundary(ratios, along="mass")) if "mass" in axes
                   else "**not covered**: the sweep does not vary both kc and mass.")
        summary += [f"Paper finding, gain excess at heavy mass: {finding}", ""]

    if conv_axes:
        conv_df = df[np.isclose(df["kc"].to_numpy(float), 0.0, atol=KC_ZERO_ATOL)] if damping else df
        conv = convergence(conv_df, by=["qw", "length"] + [c for c in swept if c not in ("kc", "qw", "length")])
        paths.append(_write_csv(out / "convergence.csv", conv))
        bound = length_boundary(conv, along="qw")
        summary += ["## EKF convergence" + (" (k_c = 0 rows)" if damping else ""), ""]
        if len(conv_axes) == 2:
            paths.append(plots.convergence_map(conv, bound, out / "convergence_qw_length.png", warning))
        else:
            paths.append(plots.convergence_line(conv, conv_axes[0], bound, out / f"convergence_{conv_axes[0]}.png", warning))
        over = bound["aggregated"].iloc[0]
        if over:
            summary += [f"(worst case over {over.replace(',', ', ')})", ""]
        for _, row in convergence_worst(conv, ["qw"]).iterrows():
            b = bound.loc[np.isclose(bound["qw"], row["qw"])].iloc[0]
            s = b["shortest_converging_length_m"]
            where = (f"converges in >= {CONVERGED_RATE_MIN:.0%} of seeds for L >= {s:g} m"
                     + (f", not at L = {b['failing_lengths_m']} m" if b["failing_lengths_m"] else "")
                     if np.isfinite(s) else f"converges in >= {CONVERGED_RATE_MIN:.0%} of seeds at no swept L")
            summary.append(f"- Q_W = {row['qw']:g}: {where}; over all swept L: lowest rate "
                           f"{row['convergence_rate']:.2f}, longest median time "
                           f"{_seconds(row['median_convergence_time_s'])}, largest median |error| "
                           f"{row['median_abs_error_pct']:.3g} %")
        boundaries.append(_boundary_rows(bound, "qw_length", "qw", "shortest_converging_length_m"))
        finding = (_short_length_finding(bound, conv["length"]) if "length" in conv_axes
                   else "**not covered**: the sweep does not vary length.")
        summary += ["", f"Paper finding, non-convergence at short L: {finding}", ""]

    table = pd.concat(boundaries, ignore_index=True)
    paths.append(_write_csv(out / "boundaries.csv", table))
    summary += ["Files: " + ", ".join(f"`{p.name}`" for p in paths) + ", `summary.md`.", ""]
    summary_path = out / "summary.md"
    write_atomic(summary_path, lambda tmp: Path(tmp).write_text("\n".join(summary)))
    # Maps of an earlier, different sweep into the same folder would read as this sweep's: remove them.
    for name in OPTIONAL_OUTPUTS:
        if out / name not in paths:
            (out / name).unlink(missing_ok=True)
    return paths + [summary_path]


def _path_line(run_dir: Path) -> str:
    """Where the correction entered and which of MJX's implementations computed the runs (from
    DIR/sweep.json): a k_c means something else on another path."""
    try:
        sp = spec_from_manifest(read_manifest(run_dir))
    except SweepError:
        return "Injection path: unknown (no readable sweep.json beside the runs)."
    return "Injection path: " + "; ".join(path_text(p) for p in spec_paths(sp)) + f"; MJX implementation: {sp.impl}."


# Files `write` produces only for some sweeps.
OPTIONAL_OUTPUTS = ("tau_ratio.csv", "tau_ratio_kc_mass.png", "tau_ratio_kc_length.png", "tau_ratio_kc.png",
                    "convergence.csv", "convergence_qw_length.png", "convergence_qw.png", "convergence_length.png")


BOUNDARY_COLUMNS = ("map", "axis", "axis_value", "boundary", "boundary_value", "limited_by",
                    "best_kc", "best_ratio", "aggregated")


def _boundary_rows(bound: pd.DataFrame, name: str, axis: str | None, column: str) -> pd.DataFrame:
    if "limited_by" in bound:
        limited_by = bound["limited_by"]
    else:
        limited_by = bound["failing_lengths_m"].map(lambda s: f"fails at L = {s} m" if s else "every L converges")
    rows = pd.DataFrame({
        "map": name, "axis": axis or "", "axis_value": bound[axis] if axis else np.nan,
        "boundary": column, "boundary_value": bound[column], "limited_by": limited_by,
        "best_kc": bound.get("best_kc", np.nan), "best_ratio": bound.get("best_ratio", np.nan),
        "aggregated": bound["aggregated"]})
    return rows[list(BOUNDARY_COLUMNS)]


def _csv_writer(warning: str):
    """A CSV writer that adds a `warning` column (every row) when the maps are drawn with --force."""
    def write_csv(path: Path, frame: pd.DataFrame) -> Path:
        frame = frame.assign(warning=warning) if warning else frame
        write_atomic(path, lambda tmp: frame.to_csv(tmp, index=False))
        return path
    return write_csv
