"""Why the passive swing of the identified vehicle stalls at ~0.19 m (issue: passive plateau).

Every rollout: profile umemoto-pixhawk6c-ekf-script, k_c 0, cable 1.023 m, 0.378 kg, 45 s;
pump-then-release as results/damped_mechanism flies it (release 0.60 m) unless the variant
says otherwise (hover-kick: path 0, a force pulse on the payload at 2 s). Seed s uses
jax.random.PRNGKey(s). Per rollout and per time window after the release (or kick end):
the horizontal swing amplitude (Hilbert envelope of |d_rel|, NE), the pivot power's share of
the decay (metrics.pivot_energy, 100 Hz truth, central differences), the energy decay rate,
and the vehicle's x against d_rel,x at the swing (least squares on d_rel,x's analytic signal:
ratio and phase, phase < 0 = vehicle lags); plus the flights' figures (band decay 0.40-0.12 m,
paper tau_s) through damped_mechanism's band_fit / episodes.swing_figures.

    python results/passive_plateau/experiment.py VARIANT [VARIANT ...] --seeds 8 --out NAME
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
spec = importlib.util.spec_from_file_location("dm", HERE.parent / "damped_mechanism" / "experiment.py")
dm = importlib.util.module_from_spec(spec)
spec.loader.exec_module(dm)

DURATION_S = 45.0
NOISE_OFF = {f"sensors.{k}_{a}_m_s2": 0.0 for k in ("white", "tone", "lowfreq") for a in "xyz"}
NOISE_OFF["sensors.vibration_rms_m_s2"] = 0.0
KICK = {"scenario.path": 0.0, "scenario.kick_time_s": 2.0, "scenario.kick_duration_s": 0.4}
WINDOWS = ((0, 5), (5, 10), (10, 15), (15, 20), (20, 30), (30, 40))
VARIANTS = {
    "baseline": {},
    "ideal sensors": NOISE_OFF,
    "kick 2.4 N": {**KICK, "scenario.kick_force_n": 2.4},
    "kick 2.4 N ideal": {**KICK, "scenario.kick_force_n": 2.4, **NOISE_OFF},
    "kick 0.5 N": {**KICK, "scenario.kick_force_n": 0.5},
    "kick 0.5 N ideal": {**KICK, "scenario.kick_force_n": 0.5, **NOISE_OFF},
    "no drag": {"payload.drag_coef_ns2_m2": 0.0, "airframe.drag_coef_ns2_m2": 0.0},
    "payload drag x10": {"payload.drag_coef_ns2_m2": 0.024},
    "linear pos P (corr accel 100)": {"flight.pos_corr_accel_m_s2": 100.0},
    "corr accel 2.5 (WPNAV)": {"flight.pos_corr_accel_m_s2": 2.5},
    "vel I 0": {"flight.vel_i": 0.0},
    "kick 2.4 N linear pos P": {**KICK, "scenario.kick_force_n": 2.4, "flight.pos_corr_accel_m_s2": 100.0},
}
# Rotor-wake drag (payload.downwash_m_s, momentum-theory v_h ~ 6 m/s) on the README's cables;
# release amplitude 0.6 m scaled with the cable (0.6 L / 1.023).
for _L in (1.023, 0.72, 0.39, 0.26):
    for _w in (0.0, 6.0):
        VARIANTS[f"L {_L:g} downwash {_w:g}"] = {"payload.cable_length_m": _L, "payload.downwash_m_s": _w,
                                                "scenario.release_amp_m": round(0.6 * _L / 1.023, 3)}
KEEP = ("t_s", "vehicle_ned", "payload_ned", "target_ned", "release_s", "tilt_rad", "cable_angle_rad")


def batched(duration_s):
    import functools
    import jax
    from swingjax.sim import rollout

    @functools.lru_cache(maxsize=1)
    def make():
        def one(params, key):
            tr = rollout.simulate(params, key, duration_s=duration_s)
            return {k: tr[k] for k in KEEP}
        return jax.jit(jax.vmap(one))
    return make()


def analytic(x):
    from scipy.signal import hilbert
    return hilbert(x - np.mean(x))


def window_rows(tr, t0, omega, length_m):
    from swingjax.analysis import metrics
    t = tr["t_s"]
    dt = 0.01
    veh, pay = tr["vehicle_ned"], tr["payload_ned"]
    d = pay - veh
    i0 = int(round(t0 / dt))
    seg = slice(i0, None)
    ax = analytic(d[seg, 0])
    ay = analytic(d[seg, 1])
    env = np.sqrt(np.abs(ax) ** 2 + np.abs(ay) ** 2)
    rows = {}
    for a, b in WINDOWS:
        ia, ib = int(a / dt), int(b / dt)
        if i0 + ib > len(t):
            continue
        w = np.zeros(len(t), bool)
        w[i0 + ia:i0 + ib] = True
        pe = metrics.pivot_energy(veh, pay, dt, length_m, w)
        A = np.stack([ax.real[ia:ib], ax.imag[ia:ib]], 1)
        vx = veh[i0 + ia:i0 + ib, 0] - veh[i0 + ia:i0 + ib, 0].mean()
        coef, *_ = np.linalg.lstsq(A, vx, rcond=None)
        # vehicle = c0 Re + c1 Im; Im of the analytic signal lags Re by 90 deg: phase = -atan2(c1, c0)
        ratio = float(np.hypot(*coef))
        phase = float(np.degrees(np.arctan2(-coef[1], coef[0])))
        rows[f"amp_{a}_{b}"] = float(np.median(env[ia:ib]))
        rows[f"pivot_{a}_{b}"] = float(pe["pivot_damping_1_s"])
        rows[f"energy_{a}_{b}"] = float(pe["energy_damping_1_s"])
        rows[f"ratio_{a}_{b}"] = ratio
        rows[f"phase_{a}_{b}"] = phase
        # vehicle excursion (peak |x - mean|) and the position error the sqrt controller sees
        rows[f"vexc_{a}_{b}"] = float(np.percentile(np.abs(vx), 95))
    rows["amp_end"] = float(np.median(env[-300:]))
    # target after the start point: does anything move it?
    tg = tr["target_ned"][i0:, :2]
    rows["target_span_after_m"] = float(np.max(np.ptp(tg, axis=0)))
    return rows


def simulate(names, seeds, extra=None):
    import jax
    from swingjax.flightdata import episodes
    from swingjax.sim import frames
    from swingjax.sim.params import SimParams, with_values
    from swingjax.vehicle.airframe import settings as profile_settings

    base = profile_settings(dm.PROFILE)
    jobs = []
    for spec_ in names:
        name, _, n = spec_.partition(":")
        ov = VARIANTS[name] if extra is None else extra[name]
        s = {**base, **dm.AS_FLOWN, "scenario.release_amp_m": 0.60, **ov, "damper.kc": 0.0}
        p = with_values(SimParams(), s, where=name)
        jobs += [(name, seed, p) for seed in range(int(n) if n else seeds)]
    run = batched(DURATION_S)
    chunk_n = len(jobs)
    rows, t0 = [], time.time()
    keys = jax.numpy.stack([jax.random.PRNGKey(j[1]) for j in jobs])
    from swingjax.flightdata import simulate as fsim
    out = {k: np.asarray(v) for k, v in run(fsim.stack([j[2] for j in jobs]), keys).items()}
    print(f"  {chunk_n} rollouts, {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
    for i, (name, seed, p) in enumerate(jobs):
        tr = {k: v[i] for k, v in out.items()}
        length_m = float(p.payload.cable_length_m + p.airframe.hook_below_cg_m)
        omega = np.sqrt(9.80665 / length_m)
        rel = float(tr["release_s"][-1])
        start = rel if np.isfinite(rel) else float(p.scenario.kick_time_s + p.scenario.kick_duration_s)
        row = {"variant": name, "seed": seed, "start_s": start}
        row.update(window_rows(tr, start, omega, length_m))
        sl = slice(1, None, 2)
        vm = np.asarray(frames.ned_to_mocap(tr["vehicle_ned"][sl]))
        pm = np.asarray(frames.ned_to_mocap(tr["payload_ned"][sl]))
        s0 = round(start / 0.02) * 0.02
        try:
            fig = episodes.swing_figures(tr["t_s"][sl], vm, pm, s0, hook_m=float(p.airframe.hook_below_cg_m))
            row.update({k: fig[k] for k in ("amplitude0_x_m", "freq_x_hz", "tau_s", "residual_rms_m",
                                            "pivot_ratio_x", "pivot_phase_x_deg", "pivot_damping_1_s")})
            row.update(dm.band_fit(tr["t_s"][sl], vm, pm, s0, fig["freq_x_hz"]))
        except (ValueError, FloatingPointError) as e:
            row["note"] = str(e)
        rows.append(row)
    return pd.DataFrame(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    names = list(VARIANTS) if a.variants == ["all"] else a.variants
    df = simulate(names, a.seeds)
    df.to_csv(HERE / f"{a.out}.csv", index=False)
    print(f"{len(df)} rows -> {HERE / (a.out + '.csv')}", file=sys.stderr)


if __name__ == "__main__":
    main()
