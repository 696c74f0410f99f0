"""Model vs flight: each real episode and hover simulated as flown, both through the same figures.

MoCap side: every measurable swing episode (`episodes.analyse`) becomes one pump-then-release
rollout with the episode's cable length and release amplitude; the simulated positions go
through `episodes.swing_figures` at the record's rate over the episode's own window.
DataFlash side: every log's hover becomes one hover rollout with the log's throttle scaling
(MOT_THST_EXPO, MOT_SPIN_*) and payload state; throttle, accelerometer and attitude go through
`logfigures` sampled at the log's rates. Each configuration runs once per gain set: `default`
(ArduPilot's defaults, the model every study uses) and `flown` (the PARM set of a log, mapped by
`dataflash.sim_settings`). All rollouts are one batch of one compiled function.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.sim.params import FlightStack, SimParams, with_values
from swingjax.flightdata import FlightDataError, dataflash, episodes, logfigures, mocap

DURATION_S = 45.0          # static rollout length: pump start + pump + a 20 s window, with room
PUMP_START_S = 2.0
PUMP_MAX_S = 20.0          # let go by then whatever the swing (a pump this long is reported)
# The vehicle pumps the swing, as the pilot did; where it has not reached the flown amplitude
# after PUMP_VEHICLE_S a push on the payload takes over: with ArduPilot's default position
# shaping the simulated vehicle cannot pump a 0.2-0.4 m cable past ~30 deg (the real one reached
# 54), while it pumps the 0.7-1 m cables to the flown amplitude in 3-5 s. (Pumping all by the
# push leaves the vehicle a 0.27 m lurch at the release that the flights do not show.)
PUMP_VEHICLE_S = 10.0
PUMP_FORCE_N = 2.0
SETTLE_S = 5.0             # hover rollouts: figures from here on
MOCAP_HZ = 50.0            # simulated positions decimated to the records' rate
IMU_LOG_HZ = 25.0          # simulated accelerometer sampled as the logs sample IMU (~25 Hz)
ATT_LOG_HZ = 10.0          # ... and ATT (~10 Hz)
PAYLOAD_OFF_KG = 0.001     # a "payload-off" hover: a 1 g mass on the cable (the model always has one)
PAYLOAD_ON_RATIO = 1.1     # a log's payload is on if its hover throttle is this far above the
                           # lightest hover flown with the same MOT_THST_EXPO
NOMINAL_PAYLOAD_KG = 0.378  # flightdata README: the MoCap flights' payload, nominal
# A payload-on log swings if the horizontal accelerometer's 0.3-1 Hz band RMS exceeds this: a
# 0.378 kg payload swinging 5 deg under 1.4 kg reads m_L g sin(5 deg) / m_Q = 0.23 m/s^2 (RMS
# 0.16); the payload-off hovers read 0.03-0.12. Noise is compared on hovers that do not swing
# (the simulated hovers do not), attitude tracking on those that do (against swinging episodes).
SWING_BAND_RMS_M_S2 = 0.3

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

    Without an airframe profile the first set is `default` (today's model, ArduPilot's default
    gains); with one (its settings) it is `profile`, the profile as it is (its own flown gains, if
    it has them). `flown` is that base under the log's PARM."""
    sets, notes = ({"profile": dict(airframe)} if airframe else {"default": {}}), []
    airframe = dict(airframe or {})
    if params_log is not None:
        log = dataflash.read_dataflash(params_log, types=("PARM",))
        if not log.params:
            raise FlightDataError(f"{params_log}: no PARM messages (the flown gains are read from them)")
        settings, notes = dataflash.sim_settings(log.params, where=str(params_log))
        sets["flown"] = {**airframe, **settings}
    return sets, notes


def _with(settings: dict, extra: dict, where: str) -> SimParams:
    return with_values(SimParams(), {**settings, **extra}, where=where)


# ---------------------------------------------------------------------------------------------
# MoCap episodes

def real_episodes(paths: list[Path], progress=None) -> tuple[list[dict], list[dict]]:
    """(measurable episodes with their figures, per-file notes) of MoCap records."""
    rows, files = [], []
    for path in paths:
        rec = mocap.read_mocap(path)
        res = episodes.analyse(rec)
        measured = [r for r in res["episodes"] if "freq_x_hz" in r]
        for r in measured:
            r["trace"] = _drel_x(rec.t_s, rec.vehicle, rec.payload, r["release_s"], r["window_s"])
        files.append({"file": res["file"], "episodes": len(res["episodes"]), "measured": len(measured),
                      "note": res["note"]})
        rows += measured
        if progress:
            progress(f"{res['file']}: {len(measured)} episode(s) measured")
    return rows, files


def _drel_x(t, vehicle, payload, release_s, window_s, before_s=5.0):
    """(t - release, d_rel,x, vehicle x) around one episode, for the overlay plots."""
    m = (t >= release_s - before_s) & (t <= release_s + window_s)
    ax = mocap.NORTH_AXIS
    return np.stack([t[m] - release_s, payload[m, ax] - vehicle[m, ax], vehicle[m, ax] - np.nanmedian(vehicle[m, ax])])


def episode_config(row: dict, settings: dict, mass_kg: float) -> SimParams:
    """The episode as flown; the cable is the marker distance less the airframe's own hook below
    the CG (the vehicle's markers sit about its CG), so the CG-to-payload length is the flight's."""
    where = f"{row['file']} episode at {row['release_s']:.1f} s"
    hook = float(_with(settings, {}, where).airframe.hook_below_cg_m)
    cable = float(row["marker_distance_m"]) - hook if "marker_distance_m" in row else float(row["cable_length_m"])
    return _with(settings, {
        "payload.cable_length_m": cable, "payload.mass_kg": mass_kg,
        "scenario.path": 2.0, "scenario.kick_force_n": 0.0, "scenario.duration_s": DURATION_S,
        "scenario.pump_start_s": PUMP_START_S, "scenario.pump_max_s": PUMP_MAX_S,
        "scenario.pump_force_n": PUMP_FORCE_N, "scenario.pump_force_after_s": PUMP_VEHICLE_S,
        "scenario.release_amp_m": float(row["amplitude0_x_m"]),
        "scenario.control_on_s": DURATION_S - 1.0}, where)


def simulated_episode(trace: dict, row: dict) -> dict:
    """The same figures on a simulated episode, over the real episode's window length."""
    release = float(trace["release_s"][-1])
    k = slice(1, None, int(round(100.0 / MOCAP_HZ)))     # 100 Hz ticks -> the record's 50 Hz
    t, veh, pay = trace["t_s"][k], trace["vehicle_mocap"][k], trace["payload_mocap"][k]
    finite = np.isfinite(veh).all() and np.isfinite(pay).all()
    out = {"sim_release_s": release, "sim_pump_s": release - PUMP_START_S,
           "sim_max_tilt_deg": float(np.degrees(np.nanmax(trace["tilt_rad"]))),
           "sim_diverged": bool(not finite or np.nanmax(trace["tilt_rad"]) > math.radians(60.0))}
    if out["sim_diverged"] or not np.isfinite(release) or release + row["window_s"] > t[-1]:
        out["sim_note"] = ("diverged" if out["sim_diverged"] else "not released in time")
        return out
    figs = episodes.swing_figures(t, veh, pay, release, float(row["window_s"]))
    out.update({f"sim_{k}": v for k, v in figs.items()})
    out["sim_trace"] = _drel_x(t, veh, pay, release, float(row["window_s"]))
    return out


# ---------------------------------------------------------------------------------------------
# DataFlash hovers

def real_logs(paths: list[Path], progress=None) -> list[dict]:
    rows = []
    for path in paths:
        log = dataflash.read_dataflash(path, types=("PARM", "CTUN", "IMU", "ATT", "PSCN"),
                                       require=("CTUN.ThO", "IMU.AccX", "ATT.DesPitch"))
        f = logfigures.log_figures(log)
        row = {"file": f["file"], "hover_s": f["hover_s"], "hover_throttle": f["hover_throttle"],
               "imu_hz": f["rates"].get("IMU_hz", np.nan), "att_hz": f["rates"].get("ATT_hz", np.nan),
               "thst_expo": float(log.params.get("MOT_THST_EXPO", FlightStack().thst_expo)),
               "spin_min": float(log.params.get("MOT_SPIN_MIN", FlightStack().spin_min)),
               "spin_max": float(log.params.get("MOT_SPIN_MAX", FlightStack().spin_max))}
        row.update(_log_noise_figures(f))
        rows.append(row)
        if progress:
            progress(f"{row['file']}: hover {row['hover_s']:.0f} s, throttle {row['hover_throttle']:.3f}")
    expo_min = {}
    for r in rows:
        if r["hover_s"] > 0:
            expo_min[r["thst_expo"]] = min(expo_min.get(r["thst_expo"], np.inf), r["hover_throttle"])
    for r in rows:
        r["payload_on"] = bool(r["hover_s"] > 0 and r["hover_throttle"] >= PAYLOAD_ON_RATIO * expo_min[r["thst_expo"]])
        band = max(r.get("band_rms_x", 0.0), r.get("band_rms_y", 0.0))
        r["swinging"] = bool(r["payload_on"] and band > SWING_BAND_RMS_M_S2)
        r["state"] = ("payload on, swinging" if r["swinging"] else
                      "payload on, hanging" if r["payload_on"] else "payload off")
    return rows


def _log_noise_figures(f: dict) -> dict:
    out = {}
    if "accel_noise" in f:
        for i, ax in enumerate("xyz"):
            out[f"band_rms_{ax}"] = float(f["accel_noise"]["band_rms_m_s2"][i])
            out[f"broadband_rms_{ax}"] = float(f["accel_noise"]["broadband_rms_m_s2"][i])
    if "pitch_tracking" in f:
        tr = f["pitch_tracking"]
        out.update(pitch_gain=tr["band_gain"], pitch_phase_deg=tr["band_phase_deg"],
                   pitch_coherence=tr["coherence"], pitch_rms_error_deg=math.degrees(tr["rms_error_rad"]))
    return out


def hover_config(row: dict, settings: dict) -> SimParams:
    mass = NOMINAL_PAYLOAD_KG if row["payload_on"] else PAYLOAD_OFF_KG
    return _with(settings, {
        "flight.thst_expo": row["thst_expo"], "flight.spin_min": row["spin_min"],
        "flight.spin_max": row["spin_max"], "payload.mass_kg": mass, "payload.cable_length_m": 1.0,
        "scenario.kick_force_n": 0.0, "scenario.duration_s": DURATION_S,
        "scenario.control_on_s": DURATION_S - 1.0}, f"{row['file']} hover")


def simulated_hover(trace: dict) -> dict:
    t = trace["t_s"]
    if not (np.isfinite(trace["vehicle_ned"]).all() and np.nanmax(trace["tilt_rad"]) < math.radians(60.0)):
        return {"sim_diverged": True, "sim_note": "diverged"}
    window = [(SETTLE_S, float(t[-1]))]
    hover = t >= SETTLE_S
    out = {"sim_diverged": False, "sim_hover_throttle": float(np.median(trace["throttle"][hover]))}
    k = slice(3, None, int(round(100.0 / IMU_LOG_HZ)))
    noise = logfigures.accel_noise(t[k], trace["accel_frd"][k], windows=window)
    for i, ax in enumerate("xyz"):
        out[f"sim_band_rms_{ax}"] = float(noise["band_rms_m_s2"][i])
        out[f"sim_broadband_rms_{ax}"] = float(noise["broadband_rms_m_s2"][i])
    return out


def simulated_tracking(trace: dict, release_s: float, window_s: float) -> dict:
    """Pitch tracking of a simulated swinging hover, sampled as ATT is: the shaped attitude
    target (what ATT.DesPitch logs) against the pitch."""
    t = trace["t_s"]
    k = slice(9, None, int(round(100.0 / ATT_LOG_HZ)))
    tr = logfigures.attitude_tracking(t[k], trace["att_target_euler_rad"][k, 1], trace["euler_rad"][k, 1],
                                      windows=[(release_s, release_s + window_s)])
    return {"sim_pitch_gain": tr["band_gain"], "sim_pitch_phase_deg": tr["band_phase_deg"],
            "sim_pitch_coherence": tr["coherence"], "sim_pitch_rms_error_deg": math.degrees(tr["rms_error_rad"])}


# ---------------------------------------------------------------------------------------------
# Both

def run(mocap_paths: list[Path], log_paths: list[Path], params_log: Path | None = None,
        mass_kg: float = NOMINAL_PAYLOAD_KG, progress=None, airframe: dict | None = None,
        airframe_name: str | None = None, damped_setup=None) -> dict:
    """Everything `swingjax validate` reports, as tables (pandas) and notes; `airframe`: the
    settings of an airframe profile, the base of every simulated flight. MoCap records whose
    MANIFEST.csv gives a k_c are damped: they are flown by `damped.fly` under `damped_setup`
    (a `damped.Setup`; its default when None), the others as passive episodes."""
    from swingjax.flightdata import damped, simulate

    say = progress or (lambda s: None)
    sets, param_notes = gain_sets(params_log, airframe)
    ep_rows, files = real_episodes(mocap_paths, say)
    damped_rows = [r for r in ep_rows if np.isfinite(r.get("kc", np.nan))]
    ep_rows = [r for r in ep_rows if not np.isfinite(r.get("kc", np.nan))]
    setup = damped_setup or damped.Setup()
    if damped_rows:
        setup.check()
    log_rows = real_logs(log_paths, say)
    if not any(f["measured"] for f in files) and not any(r["hover_s"] > 0 for r in log_rows):
        from swingjax.flightdata.inputs import nothing_measurable   # refused before any compile (issue 28)
        raise nothing_measurable("validate", [f"{q}: {f['note'] or 'no measurable swing episode'}"
                                              for q, f in zip(mocap_paths, files)]
                                 + [f"{q}: no hover" for q, r in zip(log_paths, log_rows)],
                                 "a swing episode in a MoCap record or a hover in a DataFlash log")
    jobs = []   # (kind, gain set, real row, config)
    for name, settings in sets.items():
        jobs += [("episode", name, r, episode_config(r, settings, mass_kg)) for r in ep_rows]
        jobs += [("hover", name, r, hover_config(r, settings)) for r in log_rows if r["hover_s"] > 0]
    # Swinging logs with a free decay fly their own PARM on the plant: one rollout each, shown
    # under every gain set (the log's gains replace the set's).
    from swingjax.flightdata import swing_fit
    swings = swing_fit.real_swings(log_paths, say, log_rows=log_rows, refuse=False) if log_rows else []
    plant = next(iter(sets.values()))
    jobs += [("swing", None, r, swing_fit.flight_config(r, plant, {}, mass_kg)) for r in swings]
    if jobs:
        say(f"simulating {len(jobs)} rollouts of {DURATION_S:g} s in one batch "
            f"({len(sets)} gain set(s); the first run compiles, ~30-60 s on CPU) ...")
    traces = simulate.run([j[3] for j in jobs], DURATION_S) if jobs else []

    episodes_out, logs_out = [], []
    tracking = {name: [] for name in sets}
    swung = {}
    for (kind, name, real, _), tr in zip(jobs, traces):
        if kind == "swing":
            swung[real["file"]] = (real, swing_fit.simulated_swing(tr, real["imu_hz"]))
        elif kind == "episode":
            sim = simulated_episode(tr, real)
            if not sim.get("sim_note"):
                tracking[name].append(simulated_tracking(tr, sim["sim_release_s"], real["window_s"]))
            episodes_out.append({"gains": name, **real, **sim})
        else:
            logs_out.append({"gains": name, **real, **simulated_hover(tr)})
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
