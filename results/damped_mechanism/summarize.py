"""Tables of results/damped_mechanism/*.csv (written by experiment.py): per variant and k_c the
median and interquartile range over seeds of the flights' figures, and the flights beside them.

    python results/damped_mechanism/summarize.py > results/damped_mechanism/tables.md
"""

from pathlib import Path

import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
FLIGHT_ISSUE = {0.0: 7.6, 0.04: 7.0, 0.08: 4.4, 0.2: 2.0}   # issue 25's independent measurement


def q(x, fmt="{:.1f}"):
    x = np.asarray(x, float)
    if x.size == 0:
        return "-"
    lo, med, hi = np.nanpercentile(np.where(np.isnan(x), np.inf, x), [25, 50, 75])
    f = lambda v: "inf" if not np.isfinite(v) else fmt.format(v)
    return f"{f(med)} ({f(lo)}-{f(hi)})"


def table(df: pd.DataFrame, flights: pd.DataFrame) -> str:
    cols = ["variant", "k_c", "n", "div", "few", "tau_band [s] med (IQR)", "x flight", "tau_s (paper fit) [s]",
            "tau engine [s]", "resid [m]", "ratio_x", "phase_x [deg]", "ratio_fit", "phase_fit [deg]"]
    out = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    fl = flights.groupby("kc")["tau_band_s"].median()
    for kc, g in flights.groupby("kc"):
        out.append(f"| flights 2026-01-14 | {kc:g} | {len(g)} files | - | 0 | {q(g.tau_band_s)} | 1 | {q(g.tau_s)} | - | "
                   f"{q(g.residual_rms_m, '{:.3f}')} | {q(g.pivot_ratio_x, '{:.2f}')} | {q(g.pivot_phase_x_deg, '{:.0f}')} | "
                   f"{q(g.pivot_ratio_fit_x, '{:.2f}')} | {q(g.pivot_phase_fit_x_deg, '{:.0f}')} |")
    for (v, kc), g in df.groupby(["variant", "kc"], sort=False):
        ok = g[~g.diverged]
        few = ok.band_n < 3          # decay_cycles refused before a rate: under 3 extrema in the band
        band = ok.tau_band_s[~few]
        med = np.nanmedian(np.where(np.isnan(band), np.inf, band)) if len(band) else np.nan
        rel = med / fl[kc] if kc in fl.index else np.nan
        out.append(f"| {v} | {kc:g} | {len(g)} | {int(g.diverged.sum())} | {int(few.sum())} | {q(band)} | "
                   f"{'-' if np.isnan(rel) else f'{rel:.2f}'} | {q(ok.tau_s)} | {q(ok.tau_engine_s)} | "
                   f"{q(ok.residual_rms_m, '{:.3f}')} | {q(ok.pivot_ratio_x, '{:.2f}')} | {q(ok.pivot_phase_x_deg, '{:.0f}')} | "
                   f"{q(ok.pivot_ratio_fit_x, '{:.2f}')} | {q(ok.pivot_phase_fit_x_deg, '{:.0f}')} |")
    return "\n".join(out)


def main():
    flights = pd.read_csv(HERE / "flights.csv")
    parts = [pd.read_csv(p) for p in (HERE / f"{n}.csv" for n in ("baseline", "variants", "gains", "script", "ekf")) if p.exists()]
    df = pd.concat(parts, ignore_index=True)
    print("Medians over seeds (interquartile range); tau_band: decay_cycles' rate of the horizontal swing between "
          "0.40 and 0.12 m after the release, 1/rate (refusals kept); 'x flight': model / flight median tau_band; "
          "div: rollouts that diverged (left out of the figures); few: rollouts whose swing crossed the band in under 3 extrema (too quick for a band fit; left out of tau_band, see tau_s).\n")
    print(table(df, flights))
    print("\nIssue 25's independent flight figures: " + ", ".join(f"k_c {k:g}: {v} s" for k, v in FLIGHT_ISSUE.items()))


if __name__ == "__main__":
    main()
