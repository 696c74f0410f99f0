"""The model-vs-flight report: tables (CSV), a Markdown report and two plots from `validate.run`.

Every sentence with a number in the report is generated from the tables, so regenerating the
report is the only way to change what it says.
"""

from __future__ import annotations

import math
import platform
from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.flightdata import episodes, validate

# What counts as "close" in the gap list: within these of the flight (issue 15 sets per-figure
# targets; this report only sorts the gaps by size).
RATIO_BAND = (2.0 / 3.0, 1.5)
ANGLE_BAND_DEG = 30.0
FILES = ("report.md", "summary.csv", "episodes.csv", "logs.csv", "overlay.png", "ratios.png")

_UNITS = {"freq_x_hz": "Hz", "freq_z_hz": "Hz", "amplitude0_x_deg": "deg", "tau_s": "s", "tau_mag_s": "s",
          "pivot_ratio_x": "-", "pivot_phase_x_deg": "deg", "pivot_share": "-", "residual_rms_m": "m",
          "hover_throttle": "-", "pitch_gain": "-", "pitch_phase_deg": "deg", "pitch_coherence": "-",
          "swing_tau_s": "s", "swing_freq_hz": "Hz"}


def _num(v, fmt="{:.3g}"):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "no decay" if v > 0 else "-inf"
    return fmt.format(v)


def _unit(fig: str) -> str:
    return _UNITS.get(fig, "m/s^2" if "rms" in fig else "-")


def _spread(row, side: str) -> str:
    med, lo, hi, n = row[f"{side}_median"], row[f"{side}_min"], row[f"{side}_max"], row[f"{side}_n"]
    if n == 0:
        return "-"
    rng = "" if n == 1 or (lo == hi) else f" [{_num(lo)}, {_num(hi)}]"
    return f"{_num(med)}{rng} (n {n})"


def _verdict(row) -> str:
    v = row["sim_vs_real"]
    if row["compare"] == "diff":
        return "-" if not np.isfinite(v) else f"{v:+.0f} deg" + ("" if abs(v) <= ANGLE_BAND_DEG else " **gap**")
    if not np.isfinite(v):
        return "not comparable" if not np.isnan(v) or row["sim_n"] == 0 else "-"
    return f"x{v:.2f}" + ("" if RATIO_BAND[0] <= v <= RATIO_BAND[1] else " **gap**")


def _table(rows: pd.DataFrame) -> list[str]:
    out = ["| group | figure | unit | flight: median [min, max] (n) | model: median [min, max] (n) | model vs flight | model rollouts failed |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for _, r in rows.iterrows():
        out.append(f"| {r['group']} | {r['figure']} | {_unit(r['figure'])} | {_spread(r, 'real')} | "
                   f"{_spread(r, 'sim')} | {_verdict(r)} | {r['sim_failed']} |")
    return out


def gaps(summary: pd.DataFrame, gains: str) -> list[str]:
    """The figures outside the bands, largest first: one line each."""
    rows = summary[summary["gains"] == gains]
    found = []
    for _, r in rows.iterrows():
        v = r["sim_vs_real"]
        if r["compare"] == "diff" and np.isfinite(v) and abs(v) > ANGLE_BAND_DEG:
            found.append((abs(v) / ANGLE_BAND_DEG, f"{r['group']}, {r['figure']}: model {v:+.0f} deg from the flight "
                                                    f"({_num(r['sim_median'])} vs {_num(r['real_median'])} deg)"))
        elif r["compare"] == "ratio" and np.isfinite(v) and not (RATIO_BAND[0] <= v <= RATIO_BAND[1]) and v > 0:
            found.append((abs(math.log(v)), f"{r['group']}, {r['figure']}: model x{v:.2f} the flight "
                                             f"({_num(r['sim_median'])} vs {_num(r['real_median'])} {_unit(r['figure'])})"))
        elif r["compare"] == "ratio" and r["sim_n"] and np.isinf(r["sim_median"]):
            found.append((99.0, f"{r['group']}, {r['figure']}: the model's swing does not decay "
                                f"(flight {_num(r['real_median'])} {_unit(r['figure'])})"))
    return [text for _, text in sorted(found, key=lambda x: -x[0])]


def _overlay_rows(ep: pd.DataFrame) -> list[dict]:
    """The first full-window episode of each cable length, with every gain set's simulation."""
    if not len(ep):
        return []
    ep = ep.assign(group=episodes.length_groups(ep["marker_distance_m"].to_numpy()))
    picks = []
    for g, grp in ep.groupby("group"):
        full = grp[grp["window_s"] >= 0.99 * episodes.WINDOW_S]
        first = (full if len(full) else grp).iloc[0]
        same = grp[(grp["file"] == first["file"]) & (grp["release_s"] == first["release_s"])]
        picks += same.to_dict("records")
    return picks


def write(result: dict, out_dir: Path, command: str, wall_s: float) -> list[Path]:
    """Write FILES into out_dir (atomically each); returns their paths."""
    from swingjax.study import plots
    from swingjax.engine.store import write_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ep, lg, summ = result["episodes"], result["logs"], result["summary"]
    drop = [c for c in ("trace", "sim_trace") if c in ep.columns]
    paths = []
    for name, frame in (("summary.csv", summ), ("episodes.csv", ep.drop(columns=drop)), ("logs.csv", lg)):
        p = out_dir / name
        write_atomic(p, lambda tmp, f=frame: f.to_csv(tmp, index=False, float_format="%.6g"))
        paths.append(p)
    overlay = _overlay_rows(ep)
    if overlay:
        plots.flight_overlay(overlay, out_dir / "overlay.png")
        paths.append(out_dir / "overlay.png")
    if len(summ):
        plots.validation_ratios(summ, out_dir / "ratios.png")
        paths.append(out_dir / "ratios.png")
    text = render(result, command, wall_s)
    p = out_dir / "report.md"
    write_atomic(p, lambda tmp: Path(tmp).write_text(text))
    paths.append(p)
    return paths


def render(result: dict, command: str, wall_s: float) -> str:
    lg, summ = result["logs"], result["summary"]
    names = list(result["gain_sets"])
    lines = [
        "# Model vs flight",
        "",
        f"Generated by `{command}` ({wall_s:.0f} s on {platform.machine()} with {_cpus()} CPU cores). "
        "Do not edit: rerun the command.",
        "",
        "Every real episode and hover is simulated as it was flown and both go through the same figure "
        "functions (`flightdata.episodes.swing_figures`, `flightdata.logfigures`); see "
        "`swingjax/flightdata/validate.py` for how each is set up. "
        + (f"The airframe is the profile `{result['airframe']}` (`airframes/`): the files its profile names "
           "were its fit set, the others validate it." if result.get("airframe") else
           "Nothing here is fitted to these files: the model's only fitted numbers are the two calibrations "
           "of the README, so every file is validation."),
        "",
        f"- MoCap: {sum(f['episodes'] for f in result['files'])} swing episodes found in "
        f"{len(result['files'])} records, {sum(f['measured'] for f in result['files'])} measured (a decay window "
        f"of at least {episodes.MIN_WINDOW_S:g} s); each simulated with its cable length (marker distance - "
        f"{episodes.HOOK_BELOW_CG_M:g} m hook), the nominal {validate.NOMINAL_PAYLOAD_KG:g} kg payload, and pumped "
        f"to the flown release amplitude by the vehicle (the pilot's way), and by a {validate.PUMP_FORCE_N:g} N "
        f"push on the payload where the vehicle has not got there after {validate.PUMP_VEHICLE_S:g} s "
        "(`sim_pump_s`, `sim_amplitude0_x_deg` in episodes.csv say how it went).",
    ]
    for f in result["files"]:
        if f["note"]:
            lines.append(f"  - {f['file']}: {f['note']}")
    lines += [
        f"- DataFlash: {len(lg) // max(1, len(names))} logs with a hover, each simulated hovering "
        f"{validate.DURATION_S - validate.SETTLE_S:g} s with the log's MOT_THST_EXPO / MOT_SPIN_* and its payload "
        f"state (on: hover throttle >= {validate.PAYLOAD_ON_RATIO:g} x the lightest hover at the same expo; "
        f"off: a {validate.PAYLOAD_OFF_KG * 1000:g} g mass). The accelerometer is sampled at "
        f"{validate.IMU_LOG_HZ:g} Hz and the attitude at {validate.ATT_LOG_HZ:g} Hz, as the logs sample them; "
        "attitude tracking of the payload-on logs is compared with the simulated swinging episodes. "
        "A swinging log with a free decay and the older damper off (`swing_fit.real_swings`) is flown as "
        "logged instead: its own PARM on the airframe, the cable from its swing frequency, released at the "
        "amplitude its accelerometer shows; its tracking and `swing_tau_s` / `swing_freq_hz` (the decay of "
        "the accelerometer's swing band, `logfigures.swing_decays`) come from that rollout, the same under "
        "every gain set.",
        "- Gain sets: " + "; ".join(
            f"`{n}` " + ("(ArduPilot's defaults, the model every study uses)" if n == "default" else
                         "(the profile's own flown gains)" if n == "profile" else
                         f"(the PARM set of `{Path(result['params_log']).name}`, {len(result['gain_sets'][n])} "
                         "values mapped by `dataflash.sim_settings`)") for n in names) + ".",
        "",
        f"`model vs flight` is the ratio of the medians (angles: their difference); **gap** marks a ratio outside "
        f"x{RATIO_BAND[0]:.2f}-x{RATIO_BAND[1]:g} or an angle more than {ANGLE_BAND_DEG:g} deg off. Ranges are over "
        "episodes or logs, not seeds: the spread of the flights themselves.",
        "",
    ]
    for n in names:
        rows = summ[summ["gains"] == n]
        lines += [f"## {n} gains", ""]
        g = gaps(summ, n)
        if g:
            lines += ["Largest gaps first:", ""] + [f"- {x}" for x in g] + [""]
        for source, title in (("mocap", "Swing episodes (MoCap)"), ("dataflash", "Hovers (DataFlash)")):
            part = rows[rows["source"] == source]
            if len(part):
                lines += [f"### {title}", ""] + _table(part) + [""]
        if n == "flown" and result["param_notes"]:
            lines += ["### How the flown parameters map onto the model", ""]
            lines += [f"- {x}" for x in result["param_notes"]] + [""]
    lines += ["## Files", "", "- `summary.csv`: the tables above; `episodes.csv`, `logs.csv`: one row per "
              "episode or log and gain set, flight and model side by side (`sim_` columns);",
              "- `overlay.png`: one episode per cable length, flight against model; `ratios.png`: model / "
              "flight per figure.", ""]
    return "\n".join(lines)


def _cpus() -> int:
    import os
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
