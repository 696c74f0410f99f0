"""Issue 25 items 4-5: the RLS-era damper as flown on 2026-01-14, and which part decides.

Every rollout is a pump-then-release flight of the identified vehicle (profile
umemoto-pixhawk6c-ekf-script), the damper on from take-off (the RLS-era firmware had no switch),
and its traces go through the flights' own figure function, episodes.swing_figures, at the
records' 50 Hz over the 20 s after the simulated release (as flightdata/validate.py does).
The sweep engine's tau (evaluate.figures: metrics.decay_fit of d_rel,x over the 20 s after
control ON) is computed on the same traces for comparison (`tau_engine_s`).

    python results/damped_mechanism/experiment.py PART [--seeds 16]

PART: flights | baseline | variants | gains | script | ekf (or several). Seed s uses jax.random.PRNGKey(s) at every
condition (same noise at every condition). Rows go to results/damped_mechanism/<part>.csv.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
RECORDS = Path(__file__).resolve().parents[3] / "shared" / "flightdata" / "mocap_damped"   # ../shared beside the checkout
PROFILE = "umemoto-pixhawk6c-ekf-script"
DURATION_S = 45.0
CHUNK = 32
MARKER_M = 1.023            # median marker-to-marker distance of the 01-14 files (MANIFEST)
# Median flown release amplitude (episodes' amplitude0_x_m of the 01-14 records) per k_c.
RELEASE_M = {0.0: 0.60, 0.04: 0.66, 0.08: 0.50, 0.20: 0.39}

# As flown (docs/research-notes.md C): RLS fit (kind 1), lambda 0.99 (2026-01-15 script),
# DIST_FREQ 0.6 Hz (2026-01-15 telemetry), PRED_TIME 0 (script), no input filter, FORCE_THRESHOLD
# 0.2 N, no fade, the non-accumulating Euler injection after shaping (corr_mode 1), damper on
# throughout; the pump as validate flies it (vehicle pumps, a 2 N push after 10 s).
AS_FLOWN = {
    "observer.kind": 1.0, "observer.rls_lambda": 0.99, "observer.rls_freq_hz": 0.6,
    "observer.rls_cov_init": 100.0, "observer.rls_filt_cutoff_hz": 0.0, "observer.rls_force_th_n": 0.2,
    "damper.pred_time_s": 0.0, "damper.fade_th_n": 0.0, "damper.inject_accel": 0.0,
    "flight.corr_mode": 1.0,
    "payload.cable_length_m": MARKER_M, "payload.mass_kg": 0.378,
    "scenario.path": 2.0, "scenario.kick_force_n": 0.0, "scenario.duration_s": DURATION_S,
    "scenario.pump_start_s": 2.0, "scenario.pump_max_s": 20.0, "scenario.pump_force_n": 2.0,
    "scenario.pump_force_after_s": 10.0, "scenario.control_on_s": 0.0,
}
# The paper's EKF with the observer settings with which this model damps (studies/
# tune_payload_band.toml: R_MEAS 1, Q_D 1e-3, Q_DD 1e-2, FADE_TH 0.3 N), frequency frozen at the
# simulated swing's 0.489 Hz, through the same (shaped) path.
EKF = {"observer.kind": 0.0, "observer.r_meas": 1.0, "observer.q_d": 1e-3, "observer.q_dd": 1e-2,
       "damper.fade_th_n": 0.3, "observer.freq_online": 0.0,
       "observer.w_init_rad_s": 2 * np.pi * 0.489}
KC4 = (0.0, 0.04, 0.08, 0.20)
VARIANTS = {   # name: (overrides of AS_FLOWN, k_c values)
    "lambda 0.98": ({"observer.rls_lambda": 0.98}, (0.08, 0.20)),
    "lambda 0.988": ({"observer.rls_lambda": 0.988}, (0.20,)),
    "freq 0.579": ({"observer.rls_freq_hz": 0.579}, (0.20,)),
    "freq 0.489": ({"observer.rls_freq_hz": 0.489}, (0.08, 0.20)),
    "pred 0.01": ({"damper.pred_time_s": 0.01}, (0.20,)),
    "desired": ({"flight.corr_mode": 2.0}, (0.20,)),
    "fork": ({"flight.corr_mode": 0.0}, (0.20,)),
    "applet": ({"damper.inject_accel": 1.0}, (0.20,)),
    "RLS-script PSC (VELXY_P 4, D 1.2)": ({"flight.vel_p": 4.0, "flight.vel_d": 1.2}, (0.0, 0.20)),
    "ArduPilot PSC (POSXY_P 1, VELXY 2/1/0.5)": ({"flight.pos_p": 1.0, "flight.vel_p": 2.0, "flight.vel_i": 1.0,
                                                 "flight.vel_d": 0.5}, (0.0, 0.20)),
    "mass 0.25": ({"payload.mass_kg": 0.25}, (0.0, 0.20)),
    "mass 0.47": ({"payload.mass_kg": 0.47}, (0.0, 0.20)),
    "release 0.66": ({"scenario.release_amp_m": 0.66}, (0.20,)),
}
# The position loop's gains between the profile's (5 / 6, 2.5, 1.0) and ArduPilot's defaults
# (1 / 2, 1, 0.5): which of them puts the passive and the damped vehicle where the flights are.
GAINS = {f"PSC {pp:g} / {vp:g}, {vi:g}, {vd:g}": {"flight.pos_p": pp, "flight.vel_p": vp, "flight.vel_i": vi,
                                                 "flight.vel_d": vd}
         for pp, vp, vi, vd in ((2.0, 4.0, 2.5, 1.2), (1.0, 4.0, 2.5, 1.2), (5.0, 2.0, 1.0, 0.5), (2.0, 2.0, 1.0, 0.5))}
# The gains of the RLS-era parameter script of 2026-01-15 (POSXY_P 5, VELXY_P 4, I 2.5, D 1.2: the
# nearest in time to the sweeps) with the as-flown observer, and its two strongest observer knobs.
RLS_PSC = {"flight.vel_p": 4.0, "flight.vel_i": 2.5, "flight.vel_d": 1.2}
SCRIPT = {"RLS-script PSC, as flown": (RLS_PSC, KC4),
          "RLS-script PSC, lambda 0.98": ({**RLS_PSC, "observer.rls_lambda": 0.98}, (0.20,)),
          "RLS-script PSC, freq 0.489": ({**RLS_PSC, "observer.rls_freq_hz": 0.489}, (0.20,))}
EKF_VARIANTS = {"EKF shaped": ({**EKF}, (0.0, 0.1, 0.2, 0.3))}

FIG = ("release_s", "amplitude0_x_m", "freq_x_hz", "tau_s", "tau_mag_s", "tau_cyc_s", "tau_cyc_lo_s",
       "tau_cyc_hi_s", "tau_cyc_x_s", "cycles_fit", "tau_cyc_note", "pivot_ratio_x", "pivot_phase_x_deg",
       "pivot_ratio_fit_x", "pivot_phase_fit_x_deg", "pivot_damping_1_s", "residual_rms_m")


def band_fit(t, vehicle, payload, release_s, freq_hz, window_s=20.0) -> dict:
    """decay_cycles.cycle_decay of the horizontal swing over the window after the release, as
    swing_figures calls it, with its decay rate kept where it refuses a tau (few cycles): tau_band_s
    = 1 / rate, tau_band_lo/hi_s from rate -+ its standard error (flights and model alike)."""
    from swingjax.flightdata import decay_cycles
    from swingjax.flightdata.mocap import EAST_AXIS, NORTH_AXIS
    dt = float(np.median(np.diff(t)))
    i0 = int(round((release_s - t[0]) / dt))
    sl = slice(i0, i0 + int(round(window_s / dt)))
    d = payload - vehicle
    ok = np.all(np.isfinite(d[sl]), axis=1)
    c = decay_cycles.cycle_decay(t[sl] - t[i0], d[sl, NORTH_AXIS], ok, freq_hz, z=d[sl, EAST_AXIS])
    r, se = c["rate_1_s"], c["rate_se_1_s"]
    if not np.isfinite(r):      # refused before a rate: too few extrema in the band (a quick decay)
        return {"tau_band_s": float("nan"), "tau_band_lo_s": float("nan"), "tau_band_hi_s": float("nan"),
                "band_n": c["n"], "band_t0_s": c["t0_s"], "band_t1_s": c["t1_s"], "band_amp0_m": c["amp0_m"],
                "band_amp1_m": c["amp1_m"], "band_note": c["note"]}
    return {"tau_band_s": 1 / r if r > 0 else float("inf"), "tau_band_lo_s": 1 / (r + se) if r + se > 0 else float("inf"),
            "tau_band_hi_s": 1 / (r - se) if r - se > 0 else float("inf"), "band_n": c["n"],
            "band_t0_s": c["t0_s"], "band_t1_s": c["t1_s"], "band_amp0_m": c["amp0_m"], "band_amp1_m": c["amp1_m"]}


def conditions(part: str):
    """[(variant, k_c, settings)] of one part."""
    out = []
    if part == "baseline":
        out += [("as flown", kc, {}) for kc in KC4]
    elif part == "variants":
        out += [(name, kc, ov) for name, (ov, kcs) in VARIANTS.items() for kc in kcs]
    elif part == "gains":
        out += [(name, kc, ov) for name, ov in GAINS.items() for kc in (0.0, 0.08, 0.20)]
    elif part == "script":
        out += [(name, kc, ov) for name, (ov, kcs) in SCRIPT.items() for kc in kcs]
    elif part == "ekf":
        out += [(name, kc, ov) for name, (ov, kcs) in EKF_VARIANTS.items() for kc in kcs]
    return out


def flights() -> pd.DataFrame:
    from swingjax.flightdata import episodes, mocap
    man = pd.read_csv(RECORDS / "MANIFEST.csv")
    rows = []
    for f, kc in zip(man.file, man.k_c):
        if not f.startswith("record_20260114"):
            continue
        rec = mocap.read_mocap(RECORDS / f)
        res = episodes.analyse(rec)
        for r in res["episodes"]:
            if "freq_x_hz" in r:
                veh = np.where(rec.valid[:, None], rec.vehicle, np.nan) if hasattr(rec, "valid") else rec.vehicle
                band = band_fit(rec.t_s, veh, rec.payload, r["release_s"], r["freq_x_hz"])
                rows.append({"variant": "flight", "kc": float(kc), "file": f, **{k: r.get(k) for k in FIG}, **band})
    return pd.DataFrame(rows)


def simulate(conds, seeds: int) -> pd.DataFrame:
    import jax
    from swingjax.analysis import metrics
    from swingjax.flightdata import episodes
    from swingjax.flightdata import simulate as fsim
    from swingjax.sim import frames
    from swingjax.sim.params import SimParams, with_values
    from swingjax.vehicle.airframe import settings as profile_settings

    base = profile_settings(PROFILE)
    jobs = []
    for name, kc, ov in conds:
        s = {**base, **AS_FLOWN, "scenario.release_amp_m": RELEASE_M[min(RELEASE_M, key=lambda k: abs(k - kc))],
             **ov, "damper.kc": kc}
        p = with_values(SimParams(), s, where=f"{name} k_c {kc}")
        jobs += [(name, kc, seed, p) for seed in range(seeds)]
    run = fsim._batched(DURATION_S)
    rows, t0 = [], time.time()
    for c0 in range(0, len(jobs), CHUNK):
        chunk = jobs[c0:c0 + CHUNK]
        padded = chunk + [chunk[-1]] * (CHUNK - len(chunk))    # one batch shape: one compile
        keys = jax.numpy.stack([jax.random.PRNGKey(j[2]) for j in padded])
        out = {k: np.asarray(v) for k, v in run(fsim.stack([j[3] for j in padded]), keys).items()}
        for i, (name, kc, seed, p) in enumerate(chunk):
            tr = {k: v[i] for k, v in out.items()}
            row = {"variant": name, "kc": kc, "seed": seed}
            tilt, cable = tr["tilt_rad"], tr["cable_angle_rad"]
            dx = tr["payload_ned"][:, 0] - tr["vehicle_ned"][:, 0]
            row["diverged"] = bool(~np.all(np.isfinite(dx)) | (np.max(tilt) > float(p.flight.angle_max_rad)
                                   + np.deg2rad(5.0)) | (np.max(cable) > np.deg2rad(60.0)))
            n_win = 2000
            on = int(round(float(p.scenario.control_on_s) / 0.01))
            row["tau_engine_s"] = float(metrics.decay_fit(np.nan_to_num(dx), 0.01, on, n_win)["tau_s"])
            rel = float(tr["release_s"][-1])
            row["release_s"] = rel
            try:
                sl = slice(1, None, 2)     # 100 Hz -> the records' 50 Hz
                fig = episodes.swing_figures(tr["t_s"][sl], np.asarray(frames.ned_to_mocap(tr["vehicle_ned"][sl])),
                                             np.asarray(frames.ned_to_mocap(tr["payload_ned"][sl])),
                                             round(rel / 0.02) * 0.02, hook_m=float(p.airframe.hook_below_cg_m))
                row.update({k: fig[k] for k in FIG})
                row.update(band_fit(tr["t_s"][sl], np.asarray(frames.ned_to_mocap(tr["vehicle_ned"][sl])),
                                    np.asarray(frames.ned_to_mocap(tr["payload_ned"][sl])),
                                    round(rel / 0.02) * 0.02, fig["freq_x_hz"]))
            except (ValueError, FloatingPointError) as e:
                row["tau_cyc_note"] = f"no figures: {e}"
            rows.append(row)
        done = c0 + len(chunk)
        print(f"  {done}/{len(jobs)} rollouts, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    return pd.DataFrame(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("parts", nargs="+", choices=("flights", "baseline", "variants", "gains", "script", "ekf"))
    ap.add_argument("--seeds", type=int, default=16)
    a = ap.parse_args()
    for part in a.parts:
        df = flights() if part == "flights" else simulate(conditions(part), a.seeds)
        tmp = HERE / f".{part}.csv.tmp"
        df.to_csv(tmp, index=False)
        tmp.replace(HERE / f"{part}.csv")
        print(f"{part}: {len(df)} rows -> {HERE / (part + '.csv')}", file=sys.stderr)


if __name__ == "__main__":
    main()
