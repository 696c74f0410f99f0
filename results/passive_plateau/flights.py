"""The k_c 0 flights of 2026-01-13/14 and the 2026-05/06 records of a ~1.0 m marker distance through the same windowed figures as experiment.py:
per window after the release, the horizontal swing amplitude (Hilbert envelope), the vehicle's
x against d_rel,x (ratio, phase; < 0 lags) and its quadrature part ratio * sin(-phase), and
the amplitude's decay rate between windows. MoCap axes: North = axis 0, East = axis 2.

    python results/passive_plateau/flights.py > results/passive_plateau/flights.txt
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.signal import hilbert

from swingjax.flightdata import episodes, mocap
from swingjax.flightdata.decay_cycles import bridge_gaps

DATA = Path(__file__).resolve().parents[3] / "shared" / "flightdata"   # ../shared beside the checkout
RECORDS, EARLY = DATA / "mocap_damped", DATA / "mocap"
WINDOWS = ((0, 5), (5, 10), (10, 15), (15, 20))


def passive_records() -> list:
    """The k_c 0 records of 2026-01-13/14, then the 2026-05/06 ones (damper off) of a ~1.0 m marker distance."""
    import pandas as pd
    man = pd.read_csv(RECORDS / "MANIFEST.csv")
    early = pd.read_csv(EARLY / "MANIFEST.csv")
    files = [RECORDS / f for f, kc in zip(man.file, man.k_c) if kc == 0.0]
    return files + [EARLY.parent / f for f, m in zip(early.file, early.marker_distance_m_median_airborne)
                    if 0.95 <= m <= 1.1]


def main():
    files = passive_records()
    print("file | window [s] | amp [m] | ratio | phase [deg] | quadrature | decay rate to next [1/s]")
    for path in files:
        f = path.name
        rec = mocap.read_mocap(path)
        res = episodes.analyse(rec)
        dt = float(np.median(np.diff(rec.t_s)))
        for r in res["episodes"]:
            if "freq_x_hz" not in r:
                continue
            i0 = int(round((r["release_s"] - rec.t_s[0]) / dt))
            n = int(round(20.0 / dt))
            sl = slice(i0, min(i0 + n, len(rec.t_s)))
            ok = rec.valid[sl] & np.all(np.isfinite(rec.payload[sl]), 1) & np.all(np.isfinite(rec.vehicle[sl]), 1)
            if ok.mean() < 0.9:
                continue
            veh = np.stack([bridge_gaps(rec.vehicle[sl, k], ok) for k in range(3)], 1)
            pay = np.stack([bridge_gaps(rec.payload[sl, k], ok) for k in range(3)], 1)
            d = pay - veh
            ax = hilbert(d[:, 0] - d[:, 0].mean())
            az = hilbert(d[:, 2] - d[:, 2].mean())
            env = np.sqrt(np.abs(ax) ** 2 + np.abs(az) ** 2)
            prev = None
            for a, b in WINDOWS:
                ia, ib = int(a / dt), int(b / dt)
                if ib > len(env):
                    continue
                A = np.stack([ax.real[ia:ib], ax.imag[ia:ib]], 1)
                vx = veh[ia:ib, 0] - veh[ia:ib, 0].mean()
                c, *_ = np.linalg.lstsq(A, vx, rcond=None)
                ratio, phase = np.hypot(*c), np.degrees(np.arctan2(-c[1], c[0]))
                amp = float(np.median(env[ia:ib]))
                rate = "" if prev is None else f"{np.log(prev / amp) / 5.0:.3f}"
                prev = amp
                print(f"{f} | {a}-{b} | {amp:.3f} | {ratio:.3f} | {phase:.0f} | {ratio * np.sin(np.radians(-phase)):.3f} | {rate}")


if __name__ == "__main__":
    main()
