"""Median (IQR over seeds) of experiment.py's figures per variant: python summarize.py NAME [NAME...]"""
import sys
from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
COLS = ["amplitude0_x_m", "tau_band_s", "tau_s", "residual_rms_m", "amp_5_10", "amp_20_30", "amp_30_40",
        "energy_5_10", "pivot_5_10", "energy_20_30", "pivot_20_30", "energy_30_40", "ratio_5_10", "phase_5_10",
        "ratio_20_30", "phase_20_30", "vexc_0_5", "phase_0_5", "pivot_phase_x_deg", "target_span_after_m"]


def fmt(v):
    v = v.dropna()
    if len(v) == 0:
        return "-"
    q = np.percentile(v, [25, 50, 75])
    return f"{q[1]:.3g} ({q[0]:.3g}-{q[2]:.3g})" if q[2] - q[0] > 5e-3 * abs(q[1]) else f"{q[1]:.3g}"


for name in sys.argv[1:]:
    d = pd.read_csv(HERE / f"{name}.csv")
    cols = [c for c in COLS if c in d]
    print(f"\n### {name}\n")
    print("| variant | n | " + " | ".join(cols) + " |")
    print("|" + " --- |" * (len(cols) + 2))
    for v, g in d.groupby("variant", sort=False):
        print(f"| {v} | {len(g)} | " + " | ".join(fmt(g[c]) for c in cols) + " |")
