"""A real flight as flown, both sides: the figures of each real swing episode (MoCap) and hover
(DataFlash), the rollout that flies the same flight in the model, and the same figures on its trace.

MoCap side: every measurable swing episode (`episodes.analyse`) becomes one pump-then-release
rollout with the episode's cable length and release amplitude; the simulated positions go
through `episodes.swing_figures` at the record's rate over the episode's own window.
DataFlash side: every log's hover becomes one hover rollout with the log's throttle scaling
(MOT_THST_EXPO, MOT_SPIN_*) and payload state; throttle, accelerometer and attitude go through
`logfigures` sampled at the log's rates.

`validate` (model vs flight), `damped` (the damped records), `swing_fit` and `identify` (fits on
flights as flown) all fly flights this way; it lives below them so none of them imports another
to borrow it (issue 26: no import circles).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from swingjax.sim.params import FlightStack, SimParams, with_values
from swingjax.flightdata import dataflash, episodes, logfigures, mocap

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
