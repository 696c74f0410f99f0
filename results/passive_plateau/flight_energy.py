"""Pivot share of the flights' decay: episodes.analyse's pivot_damping_1_s / energy_damping_1_s
(metrics.pivot_energy over the 20 s after each release) for the k_c 0 records of ~1.0 m.
    python results/passive_plateau/flight_energy.py > results/passive_plateau/flight_energy.txt"""

import numpy as np

from swingjax.flightdata import episodes, mocap
from flights import passive_records   # the records every script here reads

files = passive_records()
keys = ("release_s", "amplitude0_x_m", "freq_x_hz", "tau_s", "tau_cyc_s", "pivot_ratio_x", "pivot_phase_x_deg",
        "pivot_damping_1_s", "energy_damping_1_s", "pivot_share", "residual_rms_m")
print("file | " + " | ".join(keys))
for path in files:
    rec = mocap.read_mocap(path)
    for r in episodes.analyse(rec)["episodes"]:
        if "freq_x_hz" in r:
            print(path.name + " | " + " | ".join(f"{r.get(k, np.nan):.3g}" for k in keys))
