"""Flights (k_c 0, ~1.0 m): pivot and total amplitude-decay rates per 5 s window after the release
(metrics.pivot_energy, +-0.06 s Savitzky-Golay at 50 Hz as episodes does (SMOOTH_S)), and the rest (non-pivot
loss: drag, hook) against the window's amplitude. Linear damping: the rest is flat in amplitude;
quadratic drag: it grows in proportion to the amplitude.
    python results/passive_plateau/flight_windows.py > results/passive_plateau/flight_windows.txt"""

import numpy as np
import pandas as pd
from scipy.signal import hilbert

from swingjax.analysis import metrics
from swingjax.flightdata import episodes, mocap
from flights import passive_records   # the records every script here reads

files = passive_records()
WIN = ((0, 5), (5, 10), (10, 15), (15, 20))
rows = []
for path in files:
    rec = mocap.read_mocap(path)
    dt = float(np.median(np.diff(rec.t_s)))
    for r in episodes.analyse(rec)["episodes"]:
        if "freq_x_hz" not in r:
            continue
        i0 = int(round((r["release_s"] - rec.t_s[0]) / dt))
        ok = rec.valid & np.all(np.isfinite(rec.payload), 1) & np.all(np.isfinite(rec.vehicle), 1)
        veh = np.where(ok[:, None], rec.vehicle, 0.0)
        pay = np.where(ok[:, None], rec.payload, 0.0)
        d = pay - veh
        L = float(np.median(np.linalg.norm(d[i0:i0 + int(20 / dt)][ok[i0:i0 + int(20 / dt)]], axis=1)))
        seg = slice(i0, i0 + int(20 / dt))
        env = np.hypot(np.abs(hilbert(d[seg, 0] - d[seg, 0].mean())), np.abs(hilbert(d[seg, 2] - d[seg, 2].mean())))
        for a, b in WIN:
            w = np.zeros(len(rec.t_s), bool)
            w[i0 + int(a / dt):i0 + int(b / dt)] = True
            if w.sum() < int((b - a) / dt) * 0.9:
                continue
            pe = metrics.pivot_energy(rec.vehicle, rec.payload, dt, L, w, valid=ok, down=(0.0, -1.0, 0.0), half_width=3)
            rows.append(dict(file=path.name, release_s=r["release_s"], win=f"{a}-{b}",
                             amp=float(np.median(env[int(a / dt):int(b / dt)])),
                             energy=float(pe["energy_damping_1_s"]), pivot=float(pe["pivot_damping_1_s"])))
df = pd.DataFrame(rows)
df["rest"] = df["energy"] - df["pivot"]
pd.set_option("display.width", 200)
print(df.round(3).to_string(index=False))
df["band"] = pd.cut(df.amp, [0, 0.15, 0.25, 0.35, 0.8])
print("\nby amplitude band (median, n):")
print(df.groupby("band", observed=True)[["amp", "energy", "pivot", "rest"]].agg(["median", "count"]).round(3).to_string())
