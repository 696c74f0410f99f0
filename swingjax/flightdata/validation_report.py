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

from swingjax.flightdata import as_flown, episodes

# What counts as "close" in the gap list: within these of the flight (issue 15 sets per-figure
# targets; this report only sorts the gaps by size).
RATIO_BAND = (2.0 / 3.0, 1.5)
ANGLE_BAND_DEG = 30.0
FILES = ("report.md", "summary.csv", "episodes.csv", "logs.csv", "overlay.png", "ratios.png")
DAMPED_FILES = ("damped.csv", "damped_summary.csv", "tau_kc.png")    # when damped records are given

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
    from swingjax.files import write_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ep, lg, summ = result["episodes"], result["logs"], result["summary"]
    drop = [c for c in ("trace", "sim_trace") if c in ep.columns]
    paths = []
    tables = (("summary.csv", summ), ("episodes.csv", ep.drop(columns=drop)), ("logs.csv", lg))
    dm = result.get("damped")
    if dm is not None and len(dm):
        tables = tuple(t for t in tables if len(t[1])) + (("damped.csv", dm), ("damped_summary.csv", result["damped_summary"]))
    for name, frame in tables:
        p = out_dir / name
        write_atomic(p, lambda tmp, f=frame: f.to_csv(tmp, index=False, float_format="%.6g"))
        paths.append(p)
    if dm is not None and len(dm):
        ds = result["damped_summary"]
        nominal = result["damped_setup"].masses_kg[0]
        plots.tau_vs_kc(pd.DataFrame(result["damped_real"]), ds[ds["figure"] == "tau_cyc_x_s"], out_dir / "tau_kc.png",
                        nominal_kg=nominal, title="damped records: decay time constant of d_rel,x (short-decay fit) "
                                                  "against k_c")
        paths.append(out_dir / "tau_kc.png")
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
    head = [
        "# Model vs flight",
        "",
        f"Generated by `{command}` ({wall_s:.0f} s on {platform.machine()} with {_cpus()} CPU cores{_gpu()}). "
        "Do not edit: rerun the command.",
        "",
    ]
    dm = result.get("damped")
    passive = len(result["episodes"]) or len(result["logs"]) or not (dm is not None and len(dm))
    body = _render_passive(result) if passive else []
    if dm is not None and len(dm):
        body += _render_damped(result)
    return "\n".join(head + body)


def _gpu() -> str:
    try:
        import jax
        dev = jax.devices()[0]
        return "" if dev.platform == "cpu" else f", JAX on {dev.device_kind}"
    except Exception:   # noqa: BLE001 - a report line only
        return ""


def _render_passive(result: dict) -> list[str]:
    lg, summ = result["logs"], result["summary"]
    names = list(result["gain_sets"])
    lines = [
        "Every real episode and hover is simulated as it was flown and both go through the same figure "
        "functions (`flightdata.episodes.swing_figures`, `flightdata.logfigures`); see "
        "`swingjax/flightdata/as_flown.py` for how each is set up. "
        + (f"The airframe is the profile `{result['airframe']}` (`airframes/`): the files its profile names "
           "were its fit set, the others validate it." if result.get("airframe") else
           "Nothing here is fitted to these files: the model's only fitted numbers are the two calibrations "
           "of the README, so every file is validation."),
        "",
        f"- MoCap: {sum(f['episodes'] for f in result['files'])} swing episodes found in "
        f"{len(result['files'])} records, {sum(f['measured'] for f in result['files'])} measured (a decay window "
        f"of at least {episodes.MIN_WINDOW_S:g} s); each simulated with its cable length (marker distance - "
        f"{episodes.HOOK_BELOW_CG_M:g} m hook), the nominal {as_flown.NOMINAL_PAYLOAD_KG:g} kg payload, and pumped "
        f"to the flown release amplitude by the vehicle (the pilot's way), and by a {as_flown.PUMP_FORCE_N:g} N "
        f"push on the payload where the vehicle has not got there after {as_flown.PUMP_VEHICLE_S:g} s "
        "(`sim_pump_s`, `sim_amplitude0_x_deg` in episodes.csv say how it went).",
    ]
    for f in result["files"]:
        if f["note"]:
            lines.append(f"  - {f['file']}: {f['note']}")
    lines += [
        f"- DataFlash: {len(lg) // max(1, len(names))} logs with a hover, each simulated hovering "
        f"{as_flown.DURATION_S - as_flown.SETTLE_S:g} s with the log's MOT_THST_EXPO / MOT_SPIN_* and its payload "
        f"state (on: hover throttle >= {as_flown.PAYLOAD_ON_RATIO:g} x the lightest hover at the same expo; "
        f"off: a {as_flown.PAYLOAD_OFF_KG * 1000:g} g mass). The accelerometer is sampled at "
        f"{as_flown.IMU_LOG_HZ:g} Hz and the attitude at {as_flown.ATT_LOG_HZ:g} Hz, as the logs sample them; "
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
                         "values mapped by `ardupilot.sim_settings`)") for n in names) + ".",
        "",
        f"`model vs flight` is the ratio of the medians (angles: their difference); **gap** marks a ratio outside "
        f"x{RATIO_BAND[0]:.2f}-x{RATIO_BAND[1]:g} or an angle more than {ANGLE_BAND_DEG:g} deg off. Ranges are over "
        "episodes or logs, not seeds: the spread of the flights themselves.",
        "",
    ]
    for n in names if len(summ) else []:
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
    return lines


def _cpus() -> int:
    import os
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


# ---------------------------------------------------------------------------------------------
# The damped records (issue 25)

def _rng(med, lo, hi, fmt="{:.2f}") -> str:
    if med is None or (isinstance(med, float) and math.isnan(med)):
        return "-"
    if isinstance(med, float) and math.isinf(med):
        return "no decay"
    inner = "" if not (np.isfinite(lo) and np.isfinite(hi)) or lo == hi else f" [{fmt.format(lo)}, {fmt.format(hi)}]"
    return fmt.format(med) + inner


def _cmp(row) -> str:
    v = row["sim_vs_real"]
    if not np.isfinite(v):
        return "-"
    return f"{v:+.0f} deg" if row["compare"] == "diff" else f"x{v:.2f}"


def _cell(ds, date, kc, mass, fig, side, fmt="{:.2f}") -> str:
    r = ds[(ds["date"] == date) & (ds["kc"] == kc) & (ds["mass_kg"] == mass) & (ds["figure"] == fig)]
    if not len(r):
        return "-"
    r = r.iloc[0]
    if side == "real":
        out = _rng(r["real_median"], r["real_min"], r["real_max"], fmt)
        return out + (f" ({r['real_refused']} refused)" if r["real_refused"] else "")
    if side == "cmp":
        return _cmp(r)
    out = _rng(r["sim_median"], r["sim_p16"], r["sim_p84"], fmt)
    extra = [f"{r['sim_refused']} refused"] if r["sim_refused"] else []
    extra += [f"{r['sim_not_finite']} no decay"] if r["sim_not_finite"] else []
    extra += [f"{r['sim_failed']} failed"] if r["sim_failed"] else []
    return out + (f" ({', '.join(extra)})" if extra else "")


def _render_damped(result: dict) -> list[str]:
    from swingjax.flightdata import damped, decay_cycles

    dm, ds, setup = result["damped"], result["damped_summary"], result["damped_setup"]
    real = pd.DataFrame(result["damped_real"])
    nominal = setup.masses_kg[0]
    settings = setup.observer
    freq = result.get("damped_freq_hz", {})
    model = damped.model_settings(setup, next(iter(freq.values()), float("nan"))) if freq else {}
    keys = sorted(ds[["date", "kc"]].drop_duplicates().itertuples(index=False, name=None))
    lines = [
        "## Damper on: the gain sweeps of 2026-01-13 and 2026-01-14",
        "",
        f"{len(real)} damped records (k_c from the MANIFEST.csv beside them), each flown as it was flown: "
        + (f"the airframe `{result['airframe']}`, " if result.get("airframe") else "today's default airframe, ")
        + f"its cable from the marker distance, the file's k_c with the damper on from the start (the January "
        "firmware had no switch), pumped by the vehicle to the flown release amplitude (a "
        f"{as_flown.PUMP_FORCE_N:g} N push on the payload after {as_flown.PUMP_VEHICLE_S:g} s if it is not there), "
        f"payload {', '.join(f'{m:g}' for m in setup.masses_kg)} kg (the first the nominal; the days' mass is not "
        f"known), {setup.seeds} seeds (each rollout its own noise) per record and mass: {len(dm)} rollouts.",
        f"- Observer: `{settings}`, {damped.OBSERVER_TEXT.get(settings, '')}; the settings it flies: "
        + ", ".join(f"`{k}` {v:.6g}" for k, v in sorted(model.items()))
        + (". Records' swing frequency (median f_x per day, where a preset takes it): "
           + ", ".join(f"{d} {f:.3f} Hz" for d, f in freq.items()) if freq else "") + ".",
        "- Figures: the same functions on flight and model (`episodes.swing_figures` over the flight's own "
        "window after the release: the marker on 2026-01-14, the first crest on 2026-01-13, whose records end "
        "while still swinging). `tau_cyc_x_s` is the short-decay fit of d_rel,x "
        f"(`flightdata/decay_cycles.py`: its extrema between {decay_cycles.BAND_M[0]:g} and "
        f"{decay_cycles.BAND_M[1]:g} m, the same band for every record, real or simulated; a number is refused "
        "where the data do not carry it); `tau_cyc_s` the same of the horizontal swing (x and z); `tau_s` the "
        "paper's estimator over the window (it saturates for slow decays: a 20 s window cannot tell 10 s from "
        "40 s). Pivot: the vehicle's x against d_rel,x at the swing frequency over the window, and over the "
        f"short-decay fit's span (`_fit`). The model's window is at least {damped.SIM_WINDOW_S:g} s: the "
        "2026-01-13 records stop 10-20 s after the release while still swinging, the simulated flight need not "
        "(the short-decay fits are matched by their amplitude band).",
        "- Spreads: flights median [min, max] over records; model median [16th, 84th percentile] over records "
        "x seeds. `refused`: fits that refused a number (too few cycles, not exponential); `no decay`: the fit "
        "found none (counted in the median as infinite).",
        "",
        f"### tau against k_c (nominal {nominal:g} kg)",
        "",
        "| date | k_c | records | flights: tau_cyc_x [s] | model | model / flight | flights: tau_cyc (x, z) [s] "
        "| model | flights: tau paper [s] | model |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for date, kc in keys:
        n = int(ds[(ds["date"] == date) & (ds["kc"] == kc)]["files"].iloc[0])
        lines.append(f"| {date} | {kc:.2f} | {n} | {_cell(ds, date, kc, nominal, 'tau_cyc_x_s', 'real')} | "
                     f"{_cell(ds, date, kc, nominal, 'tau_cyc_x_s', 'sim')} | {_cell(ds, date, kc, nominal, 'tau_cyc_x_s', 'cmp')} | "
                     f"{_cell(ds, date, kc, nominal, 'tau_cyc_s', 'real')} | {_cell(ds, date, kc, nominal, 'tau_cyc_s', 'sim')} | "
                     f"{_cell(ds, date, kc, nominal, 'tau_s', 'real')} | {_cell(ds, date, kc, nominal, 'tau_s', 'sim')} |")
    lines += ["", f"### Frequency and the vehicle's motion after the release (nominal {nominal:g} kg)", "",
              "| date | k_c | flights: f_x [Hz] | model | flights: vehicle x / d_rel,x (window) | model | phase [deg] "
              "| model | flights: over the fit's span | model | phase [deg] | model |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for date, kc in keys:
        c = lambda fig, side, fmt="{:.2f}": _cell(ds, date, kc, nominal, fig, side, fmt)  # noqa: E731
        lines.append(f"| {date} | {kc:.2f} | {c('freq_x_hz', 'real', '{:.3f}')} | {c('freq_x_hz', 'sim', '{:.3f}')} | "
                     f"{c('pivot_ratio_x', 'real')} | {c('pivot_ratio_x', 'sim')} | {c('pivot_phase_x_deg', 'real', '{:.0f}')} | "
                     f"{c('pivot_phase_x_deg', 'sim', '{:.0f}')} | {c('pivot_ratio_fit_x', 'real')} | "
                     f"{c('pivot_ratio_fit_x', 'sim')} | {c('pivot_phase_fit_x_deg', 'real', '{:.0f}')} | "
                     f"{c('pivot_phase_fit_x_deg', 'sim', '{:.0f}')} |")
    if len(setup.masses_kg) > 1:
        masses = sorted(setup.masses_kg)
        lines += ["", "### The model's tau_cyc_x [s] over the payload mass (median [16th, 84th percentile])", "",
                  "| date | k_c | flights | " + " | ".join(f"{m:g} kg" for m in masses) + " |",
                  "| --- | --- | --- | " + " | ".join("---" for _ in masses) + " |"]
        for date, kc in keys:
            lines.append(f"| {date} | {kc:.2f} | {_cell(ds, date, kc, nominal, 'tau_cyc_x_s', 'real')} | "
                         + " | ".join(_cell(ds, date, kc, m, "tau_cyc_x_s", "sim") for m in masses) + " |")
    lines += ["", "### Each record (model: nominal mass, median over seeds)", "",
              "| record | date | k_c | A0 [m] | flight: tau_cyc_x [s], 68 % interval, cycles | model | flight: tau paper | "
              "model | model's pump [s] | model's A0 [m] |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    nom = dm[dm["mass_kg"] == nominal]
    for _, r in real.iterrows():
        sims = nom[nom["file"] == r["file"]]
        tau = r["tau_cyc_x_s"]
        fl = (_num(tau) + (f" [{_num(r['tau_cyc_x_lo_s'])}, {_num(r['tau_cyc_x_hi_s'])}], {r['cycles_fit_x']:.1f} cycles"
                           if np.isfinite(tau) else "") + (f" ({r['tau_cyc_x_note']})" if r["tau_cyc_x_note"] else ""))
        med = lambda k: (float(np.median(sims[k][~np.isnan(sims[k])])) if k in sims  # noqa: E731
                         and (~np.isnan(sims[k].to_numpy(float))).any() else float("nan"))
        sim_tau = sims["sim_tau_cyc_x_s"] if "sim_tau_cyc_x_s" in sims else pd.Series(dtype=float)
        notes = sorted({n for n in sims.get("sim_tau_cyc_x_note", pd.Series(dtype=str)).fillna("") if n})
        lines.append(f"| {r['file']} | {r.get('date', '')} | {r['kc']:.2f} | {r['amplitude0_x_m']:.2f} | {fl} | "
                     f"{_num(float(np.median(sim_tau[~np.isnan(sim_tau)])) if (~np.isnan(sim_tau)).any() else float('nan'))}"
                     + (f" ({int(np.isnan(sim_tau).sum())} refused: {notes[0].split(' (')[0]})" if np.isnan(sim_tau).any() and notes else "")
                     + f" | {_num(r['tau_s'])} | {_num(med('sim_tau_s'))} | {_num(med('sim_pump_s'))} | "
                     f"{_num(med('sim_amplitude0_x_m'))} |")
    lines += ["", "## Files (damped)", "",
              "- `damped.csv`: one row per record, mass and seed, flight and model side by side (`sim_` columns); "
              "`damped_summary.csv`: the tables above for every mass; `tau_kc.png`: tau_cyc_x against k_c, "
              "flights and model.", ""]
    return lines


def damped_lines(result: dict) -> str:
    """The terminal's summary of the damped records: tau_cyc_x of flights and model per (date, k_c)."""
    ds, setup = result["damped_summary"], result["damped_setup"]
    nominal = setup.masses_kg[0]
    t = ds[(ds["figure"] == "tau_cyc_x_s") & (ds["mass_kg"] == nominal)]
    out = [f"damped records, tau_cyc_x [s] at {nominal:g} kg (observer {setup.observer}): flights median [min, max] "
           "| model median [16-84 %]"]
    for _, r in t.iterrows():
        out.append(f"  {r['date']} k_c {r['kc']:.2f}: {_rng(r['real_median'], r['real_min'], r['real_max'])} | "
                   f"{_rng(r['sim_median'], r['sim_p16'], r['sim_p84'])} ({_cmp(r)})")
    return "\n".join(out)
