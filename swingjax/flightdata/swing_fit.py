"""The vehicle under a swinging payload, from DataFlash logs whose gains are known (identify part "swing").

Each swinging log (s1_*) is flown as it was (its PARM, its cable, its release amplitude); the
candidates hook x inertia run in one batch and the one nearest the logs' attitude tracking is
picked, the free decays reported beside it. What the logs show and how a log is flown:
docs/models.md, "flightdata/swing_fit.py".
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from swingjax.sim.params import GRAVITY_M_S2, SimParams, with_values
from swingjax.flightdata import FlightDataError, as_flown, dataflash, logfigures
from swingjax.settings import ardupilot
from swingjax.flightdata.fit_distance import figure_distance, pick_candidate

HOOK_BELOW_CG_M = (0.0, 0.01, 0.02, 0.035, 0.05)
INERTIA_KGM2 = (0.0045, 0.0063, 0.0089, 0.0126)
# Fit: the attitude tracking, 10 % in gain and 10 deg in phase (about its spread over the logs);
# two figures for the two unknowns. The decay and its frequency are checks, not fitted: the cable
# of these logs is known only through the frequency, and the MoCap episodes validate the rest.
TARGETS = (("pitch_gain", "ratio", 0.1), ("pitch_phase_deg", "diff", 10.0))
CHECKS = (("tau_s", "ratio", 0.3), ("freq_hz", "ratio", 0.03))
WINDOW_S = logfigures.DECAY_WINDOW_S


def real_swings(paths, progress=None, log_rows=None, refuse: bool = True) -> list[dict]:
    """Swinging logs with a free decay and the damper off: gains, decays and attitude tracking.

    `log_rows`: `as_flown.real_logs` of these paths, if already read; `refuse`: no such log is an
    error (the fit needs them) rather than an empty list (validate reports what there is)."""
    say = progress or (lambda s: None)
    rows = []
    for row in (log_rows if log_rows is not None else as_flown.real_logs([Path(p) for p in paths])):
        path = next(Path(p) for p in paths if Path(p).name == row["file"])
        if not row["swinging"]:
            continue
        log = dataflash.read_dataflash(path, types=("PARM", "IMU"))
        if float(log.params.get("OBS_CORR_GAIN", 0.0)) != 0.0:
            say(f"swing: {row['file']}: OBS_CORR_GAIN {log.params['OBS_CORR_GAIN']:g}, the older damper may act; left out")
            continue
        imu = log.imu(0)
        decays = [d for ax in ("AccX", "AccY")
                  for d in logfigures.swing_decays(imu["t_s"].to_numpy(), imu[ax].to_numpy())]
        if not decays:
            say(f"swing: {row['file']}: no free decay of a pumped swing; left out")
            continue
        settings, _ = ardupilot.sim_settings(log.params, where=str(path))
        rows.append({"file": row["file"], "settings": settings, "imu_hz": row["imu_hz"],
                     "tau_s": float(np.median([d["tau_s"] for d in decays])),
                     "freq_hz": float(np.median([d["freq_hz"] for d in decays])),
                     "amplitude_m_s2": float(np.median([d["amplitude_m_s2"] for d in decays])),
                     "decays": len(decays), "pitch_gain": row.get("pitch_gain", np.nan),
                     "pitch_phase_deg": row.get("pitch_phase_deg", np.nan)})
    if not rows and refuse:
        raise FlightDataError(f"{paths[0]}: swing: no log with a free decay of a pumped swing and the damper off; "
                              f"this part needs such logs (the s1_* logs of ../shared/flightdata)")
    return rows


def flight_config(row: dict, base: dict, candidate: dict, mass_kg: float) -> SimParams:
    """One swinging log as flown, on the candidate airframe."""
    settings = {**base, **row["settings"], **candidate}
    p = with_values(SimParams(), settings, where=row["file"])
    length = GRAVITY_M_S2 / (2.0 * math.pi * row["freq_hz"]) ** 2          # CG to payload
    m_q = float(p.airframe.mass_kg)
    theta = math.asin(min(0.95, m_q * row["amplitude_m_s2"] / (mass_kg * GRAVITY_M_S2)))
    ep = {"file": row["file"], "release_s": 0.0, "marker_distance_m": length,
          "amplitude0_x_m": length * math.sin(theta), "window_s": WINDOW_S}
    return as_flown.episode_config(ep, settings, mass_kg)


def simulated_swing(trace: dict, imu_hz: float) -> dict:
    """The log's figures on a simulated flight: the first free decay after the release, the tracking."""
    release = float(trace["release_s"][-1])
    if not (np.isfinite(trace["vehicle_ned"]).all() and np.nanmax(trace["tilt_rad"]) < math.radians(60.0)) \
            or not np.isfinite(release):
        return {"note": "diverged" if np.isfinite(release) else "not released"}
    t = trace["t_s"]
    k = slice(3, None, max(1, int(round(100.0 / imu_hz))))
    decays = logfigures.swing_decays(t[k], trace["accel_frd"][k, 0], start_s=release - 1.0)
    out = {f"pitch_{k2}": v for k2, v in
           ((k.removeprefix("sim_pitch_"), v) for k, v in as_flown.simulated_tracking(trace, release, WINDOW_S).items())}
    if decays:
        out.update(tau_s=decays[0]["tau_s"], freq_hz=decays[0]["freq_hz"])
    else:   # no free decay: the swing was kept up or grew
        out.update(tau_s=float("inf"), freq_hz=float("nan"))
    return out


def candidates() -> list[dict]:
    return [{"airframe.hook_below_cg_m": h, "airframe.ixx_kgm2": i, "airframe.iyy_kgm2": i}
            for h in HOOK_BELOW_CG_M for i in INERTIA_KGM2]


def fit_swing(paths, settings: dict, mass_kg: float, progress=None, rows=None) -> dict:
    """Every candidate x every swinging log in one batch; the candidate nearest the logs."""
    from swingjax.flightdata import simulate
    say = progress or (lambda s: None)
    rows = real_swings(paths, say) if rows is None else rows
    cands = candidates()
    configs = [flight_config(r, settings, c, mass_kg) for c in cands for r in rows]
    say(f"swing: {len(cands)} candidates x {len(rows)} logs = {len(configs)} rollouts of {as_flown.DURATION_S:g} s "
        f"in one batch ...")
    traces = simulate.run(configs, as_flown.DURATION_S)
    sims, dist = [], []
    for c in range(len(cands)):
        outs = [simulated_swing(tr, r["imu_hz"]) for tr, r in zip(traces[c * len(rows):(c + 1) * len(rows)], rows)]
        sims.append(outs)
        per_log = np.array([[figure_distance(r[f], o.get(f, float("nan")), how, tol)
                             for f, how, tol in TARGETS + CHECKS] for r, o in zip(rows, outs)])
        dist.append(np.median(per_log, axis=0))
    dist = np.array(dist)          # (candidates, TARGETS + CHECKS): medians over the logs
    choice = pick_candidate(dist[:, :len(TARGETS)])
    return dict(candidates=cands, rows=rows, sims=sims, distances=dist, choice=choice)
