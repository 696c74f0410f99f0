"""Model vs flight: each real episode and hover simulated as flown, both through the same figures.

How one flight is flown and measured on both sides is `as_flown`'s; here every configuration runs
once per gain set: `default` (ArduPilot's defaults, the model every study uses) and `flown` (the
PARM set of a log, mapped by `ardupilot.sim_settings`). All rollouts are one batch of one compiled
function; the summary sets real and simulated figures side by side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.flightdata import FlightDataError, as_flown, dataflash, episodes
from swingjax.settings import ardupilot

# Episode figures compared, with how to compare them (ratio of values, or difference of angles).
EPISODE_FIGURES = (("freq_x_hz", "ratio"), ("freq_z_hz", "ratio"), ("amplitude0_x_deg", "ratio"),
                   ("tau_s", "ratio"), ("tau_mag_s", "ratio"), ("pivot_ratio_x", "ratio"),
                   ("pivot_phase_x_deg", "diff"), ("pivot_share", "ratio"), ("residual_rms_m", "ratio"))
LOG_FIGURES = (("hover_throttle", "ratio"), ("band_rms_x", "ratio"), ("band_rms_y", "ratio"),
               ("band_rms_z", "ratio"), ("broadband_rms_x", "ratio"), ("broadband_rms_y", "ratio"),
               ("broadband_rms_z", "ratio"), ("pitch_gain", "ratio"), ("pitch_phase_deg", "diff"),
               ("pitch_coherence", "ratio"), ("swing_tau_s", "ratio"), ("swing_freq_hz", "ratio"))


def gain_sets(params_log: Path | None, airframe: dict | None = None) -> tuple[dict, list[str]]:
    """{name: settings} for the gain sets to simulate, and the notes of the PARM mapping.

    Without an airframe profile the first set is `default` (params.py's estimated model,
    ArduPilot's default gains); with one (its settings) it is `profile`, the profile as it is (its
    own flown gains, if it has them). `flown` is that base under the log's PARM."""
    sets, notes = ({"profile": dict(airframe)} if airframe else {"default": {}}), []
    airframe = dict(airframe or {})
    if params_log is not None:
        log = dataflash.read_dataflash(params_log, types=("PARM",))
        if not log.params:
            raise FlightDataError(f"{params_log}: no PARM messages (the flown gains are read from them)")
        settings, notes = ardupilot.sim_settings(log.params, where=str(params_log))
        sets["flown"] = {**airframe, **settings}
    return sets, notes


def run(mocap_paths: list[Path], log_paths: list[Path], params_log: Path | None = None,
        mass_kg: float = as_flown.NOMINAL_PAYLOAD_KG, progress=None, airframe: dict | None = None,
        airframe_name: str | None = None, damped_setup=None) -> dict:
    """Everything `swingjax validate` reports, as tables (pandas) and notes; `airframe`: the
    settings of an airframe profile, the base of every simulated flight. MoCap records whose
    MANIFEST.csv gives a k_c are damped: they are flown by `damped.fly` under `damped_setup`
    (a `damped.Setup`; its default when None), the others as passive episodes."""
    from swingjax.flightdata import damped, simulate

    say = progress or (lambda s: None)
    sets, param_notes = gain_sets(params_log, airframe)
    ep_rows, files = as_flown.real_episodes(mocap_paths, say)
    damped_rows = [r for r in ep_rows if np.isfinite(r.get("kc", np.nan))]
    ep_rows = [r for r in ep_rows if not np.isfinite(r.get("kc", np.nan))]
    setup = damped_setup or damped.Setup()
    if damped_rows:
        setup.check()
    log_rows = as_flown.real_logs(log_paths, say)
    if not any(f["measured"] for f in files) and not any(r["hover_s"] > 0 for r in log_rows):
        from swingjax.flightdata.inputs import nothing_measurable   # refused before any compile (issue 28)
        raise nothing_measurable("validate", [f"{q}: {f['note'] or 'no measurable swing episode'}"
                                              for q, f in zip(mocap_paths, files)]
                                 + [f"{q}: no hover" for q, r in zip(log_paths, log_rows)],
                                 "a swing episode in a MoCap record or a hover in a DataFlash log")
    jobs = []   # (kind, gain set, real row, config)
    for name, settings in sets.items():
        jobs += [("episode", name, r, as_flown.episode_config(r, settings, mass_kg)) for r in ep_rows]
        jobs += [("hover", name, r, as_flown.hover_config(r, settings)) for r in log_rows if r["hover_s"] > 0]
    # Swinging logs with a free decay fly their own PARM on the plant: one rollout each, shown
    # under every gain set (the log's gains replace the set's).
    from swingjax.flightdata import swing_fit
    swings = swing_fit.real_swings(log_paths, say, log_rows=log_rows, refuse=False) if log_rows else []
    plant = next(iter(sets.values()))
    jobs += [("swing", None, r, swing_fit.flight_config(r, plant, {}, mass_kg)) for r in swings]
    if jobs:
        say(f"simulating {len(jobs)} rollouts of {as_flown.DURATION_S:g} s in one batch "
            f"({len(sets)} gain set(s); the first run compiles, ~30-60 s on CPU) ...")
    traces = simulate.run([j[3] for j in jobs], as_flown.DURATION_S) if jobs else []

    episodes_out, logs_out = [], []
    tracking = {name: [] for name in sets}
    swung = {}
    for (kind, name, real, _), tr in zip(jobs, traces):
        if kind == "swing":
            swung[real["file"]] = (real, swing_fit.simulated_swing(tr, real["imu_hz"]))
        elif kind == "episode":
            sim = as_flown.simulated_episode(tr, real)
            if not sim.get("sim_note"):
                tracking[name].append(as_flown.simulated_tracking(tr, sim["sim_release_s"], real["window_s"]))
            episodes_out.append({"gains": name, **real, **sim})
        else:
            logs_out.append({"gains": name, **real, **as_flown.simulated_hover(tr)})
    # Attitude tracking: the logs' swinging hovers against the simulated swinging episodes.
    for row in logs_out:
        sims = tracking[row["gains"]]
        for key in ("sim_pitch_gain", "sim_pitch_phase_deg", "sim_pitch_coherence", "sim_pitch_rms_error_deg"):
            row[key] = float(np.nanmedian([s[key] for s in sims])) if (sims and row["swinging"]) else np.nan
        if row["swinging"]:   # the simulated hover does not swing: no noise figure to set beside it
            for key in [k for k in row if k.startswith(("sim_band_rms", "sim_broadband_rms"))]:
                row[key] = np.nan
        if row["file"] in swung:   # flown as logged: its own gains, cable and release, like with like
            real, sim = swung[row["file"]]
            row.update(swing_tau_s=real["tau_s"], swing_freq_hz=real["freq_hz"],
                       sim_swing_tau_s=sim.get("tau_s", np.nan), sim_swing_freq_hz=sim.get("freq_hz", np.nan),
                       sim_pitch_gain=sim.get("pitch_gain", np.nan),
                       sim_pitch_phase_deg=sim.get("pitch_phase_deg", np.nan),
                       sim_pitch_coherence=sim.get("pitch_coherence", np.nan),
                       sim_pitch_rms_error_deg=sim.get("pitch_rms_error_deg", np.nan))
    ep = pd.DataFrame(episodes_out)
    lg = pd.DataFrame(logs_out)
    dm = damped.fly(damped_rows, plant, setup, say) if damped_rows else pd.DataFrame()
    return {"episodes": ep, "logs": lg, "files": files, "param_notes": param_notes,
            "gain_sets": sets, "params_log": None if params_log is None else str(params_log),
            "airframe": airframe_name,
            "summary": summary(ep, lg),
            "damped": dm, "damped_summary": damped.summary(dm), "damped_setup": setup,
            "damped_real": damped_rows,
            "damped_freq_hz": damped.swing_frequency(damped_rows) if damped_rows else {}}


def _compare(real, sim, how: str) -> float:
    if how == "diff":   # angles: the difference wrapped into [-180, 180) deg
        return float((sim - real + 180.0) % 360.0 - 180.0)
    return float(sim / real) if real not in (0.0,) and np.isfinite(real) else float("nan")


def _spread(x) -> dict:
    x = np.asarray(x, float)
    fin = x[np.isfinite(x)]
    return {"median": float(np.median(x[~np.isnan(x)])) if (~np.isnan(x)).any() else float("nan"),
            "min": float(fin.min()) if fin.size else float("nan"),
            "max": float(fin.max()) if fin.size else float("nan"), "n": int((~np.isnan(x)).sum()),
            "not_finite": int((~np.isnan(x)).sum() - fin.size)}


def summary(ep: pd.DataFrame, lg: pd.DataFrame) -> pd.DataFrame:
    """One row per (gain set, group, figure): real and simulated median [min-max] and their comparison.

    Episodes group by cable length (`episodes.length_groups`), logs by payload state (off, on
    and hanging, on and swinging). A
    simulated rollout that diverged or never released counts in `sim_failed`, not in the figures.
    """
    rows = []
    if len(ep):
        labels = episodes.length_groups(ep["marker_distance_m"].to_numpy())
        ep = ep.assign(group=labels)
        for (name, g), grp in ep.groupby(["gains", "group"], sort=True):
            ok = grp[~grp["sim_diverged"] & grp["sim_note"].isna()] if "sim_note" in grp else grp[~grp["sim_diverged"]]
            label = f"L {grp['marker_distance_m'].median():.2f} m (marker)"
            for fig, how in EPISODE_FIGURES:
                rows.append(_summary_row(name, "mocap", label, fig, how, grp[fig],
                                         ok[f"sim_{fig}"] if f"sim_{fig}" in ok else [], len(grp) - len(ok)))
    if len(lg):
        for (name, label), grp in lg.groupby(["gains", "state"], sort=True):
            ok = grp[~grp["sim_diverged"]]
            for fig, how in LOG_FIGURES:
                if fig not in grp or f"sim_{fig}" not in grp:
                    continue
                rows.append(_summary_row(name, "dataflash", label, fig, how, grp[fig], ok[f"sim_{fig}"],
                                         len(grp) - len(ok)))
    return pd.DataFrame(rows)


def _summary_row(gains, source, group, fig, how, real, sim, failed) -> dict:
    r, s = _spread(real), _spread(sim)
    return {"gains": gains, "source": source, "group": group, "figure": fig,
            "real_median": r["median"], "real_min": r["min"], "real_max": r["max"], "real_n": r["n"],
            "sim_median": s["median"], "sim_min": s["min"], "sim_max": s["max"], "sim_n": s["n"],
            "sim_failed": int(failed), "compare": how,
            "sim_vs_real": _compare(r["median"], s["median"], how)}
