"""The damped MoCap records flown as they were flown (issue 25): each record's k_c, the observer
as the firmware ran it, pumped to the flown release amplitude, over payload masses and seeds.

A record is damped when its MANIFEST.csv gives its k_c (`mocap.read_mocap`). Each becomes, per
payload mass and seed, one rollout of `as_flown.episode_config` (its cable from the marker
distance, the pump-then-release scenario to the flown amplitude) with `damper.kc` its k_c, the
damper on from the start (the January 2026 firmware had no switch: the correction ran whenever
the observer had a result, during the pilot's pump too; docs/research-notes.md C.1, C.3), and
the observer of a preset (`OBSERVERS`) plus any explicit settings, applied last. The simulated
positions go through `episodes.swing_figures` over the flight's own window, as the flight's did.
Rollouts run in batches of one size (the last one padded) so one compile serves them all.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from swingjax.sim.params import ParamError, with_values
from swingjax.flightdata import FlightDataError, as_flown

SWING = "swing"    # a preset's placeholder: the records' median swing frequency (per date)
# The observer presets. Every one injects after the input shaping, non-accumulating
# (flight.corr_mode 1, "shaped"): where the January firmware put its correction (research notes C.3).
OBSERVERS = {
    # The January firmware: the RLS fit at OBS_DIST_FREQ 0.6 Hz (what it ran at two days later,
    # research notes C.1/C.4), the 2026-01-15 script's lambda 0.99 and PRED_TIME 0, no fade.
    "rls": {"observer.kind": 1.0, "observer.rls_freq_hz": 0.6, "observer.rls_lambda": 0.99,
            "damper.pred_time_s": 0.0, "damper.fade_th_n": 0.0,
            "flight.corr_mode": 1.0, "damper.inject_accel": 0.0},
    # The same fit at the records' own swing frequency (if OBS_DIST_FREQ was set from the cable).
    "rls-swing": {"observer.kind": 1.0, "observer.rls_freq_hz": SWING, "observer.rls_lambda": 0.99,
                  "damper.pred_time_s": 0.0, "damper.fade_th_n": 0.0,
                  "flight.corr_mode": 1.0, "damper.inject_accel": 0.0},
    # The paper's EKF with its frequency frozen at the records' swing frequency (the issue's model
    # row; its fade and the flown Q as the profile or the defaults give them).
    "ekf-frozen": {"observer.kind": 0.0, "observer.freq_online": 0.0, "observer.w_init_rad_s": SWING,
                   "flight.corr_mode": 1.0, "damper.inject_accel": 0.0},
}
OBSERVER_TEXT = {
    "rls": "the January firmware's RLS fit at OBS_DIST_FREQ 0.6 Hz, lambda 0.99, PRED_TIME 0, no fade",
    "rls-swing": "the RLS fit at the records' swing frequency, lambda 0.99, PRED_TIME 0, no fade",
    "ekf-frozen": "the EKF frozen at the records' swing frequency (freq_online 0)",
}
NOMINAL_KG = 0.378
SEEDS = 8
BATCH = 32          # rollouts per compiled batch (a 2-core CPU runs ~30 45-s rollouts in ~45 s)
CONTROL_ON_S = 0.0  # the damper on from the start, as flown
SIM_WINDOW_S = 20.0  # the model's decay window at least (grid.WINDOW_S, the 01-14 records' window)

# Figures compared, flight against model, and how.
FIGURES = (("tau_cyc_x_s", "ratio"), ("tau_cyc_s", "ratio"), ("tau_s", "ratio"), ("freq_x_hz", "ratio"),
           ("amplitude0_x_m", "ratio"), ("pivot_ratio_x", "ratio"), ("pivot_phase_x_deg", "diff"),
           ("pivot_ratio_fit_x", "ratio"), ("pivot_phase_fit_x_deg", "diff"), ("cycles_fit_x", "ratio"))


@dataclass(frozen=True)
class Setup:
    """How the damped records are flown: the observer preset, explicit settings on top (dotted
    names, applied last), the payload masses (the first is the nominal), seeds per record and mass,
    and the batch size."""
    observer: str = "rls"
    settings: dict = field(default_factory=dict)
    masses_kg: tuple = (NOMINAL_KG,)
    seeds: int = SEEDS
    batch: int = BATCH

    def check(self) -> None:
        if self.observer not in OBSERVERS:
            raise FlightDataError(f"observer preset {self.observer!r}: expected one of {', '.join(OBSERVERS)}")
        if not (isinstance(self.seeds, int) and 1 <= self.seeds <= 1000):
            raise FlightDataError(f"seeds {self.seeds!r}: expected 1..1000")
        if not (isinstance(self.batch, int) and 1 <= self.batch <= 100_000):
            raise FlightDataError(f"batch {self.batch!r}: expected 1..100000")
        if not self.masses_kg:
            raise FlightDataError("no payload mass to fly")


def swing_frequency(rows: list[dict]) -> dict:
    """{date: median flown swing frequency [Hz]} of the damped records (freq_x_hz of each)."""
    out = {}
    for date in sorted({r.get("date", "") for r in rows}):
        f = [r["freq_x_hz"] for r in rows if r.get("date", "") == date and np.isfinite(r.get("freq_x_hz", np.nan))]
        out[date] = float(np.median(f)) if f else float("nan")
    return out


def model_settings(setup: Setup, freq_hz: float) -> dict:
    """The preset's settings with SWING resolved at `freq_hz`, then the explicit ones."""
    out = {}
    for k, v in OBSERVERS[setup.observer].items():
        if v == SWING:
            if not np.isfinite(freq_hz):
                raise FlightDataError(f"observer preset {setup.observer}: no swing frequency measured in the records")
            v = 2.0 * math.pi * freq_hz if k.endswith("_rad_s") else freq_hz
        out[k] = float(v)
    out.update({k: float(v) for k, v in setup.settings.items()})
    return out


def configs(rows: list[dict], base: dict, setup: Setup) -> list[tuple[dict, object]]:
    """(job, SimParams) per record, mass and seed: job = {row, mass_kg, seed, settings}."""
    freq = swing_frequency(rows)
    jobs = []
    for r in rows:
        extra = model_settings(setup, freq[r.get("date", "")])
        for m in setup.masses_kg:
            p = as_flown.episode_config(r, base, m)
            try:
                p = with_values(p, {"damper.kc": float(r["kc"]), "scenario.control_on_s": CONTROL_ON_S, **extra},
                                where=f"{r['file']} flown damped")
            except ParamError as e:
                raise FlightDataError(str(e)) from None
            for s in range(setup.seeds):
                jobs.append(({"row": r, "mass_kg": float(m), "seed": s, "settings": extra}, p))
    return jobs


def run_batches(params: list, duration_s: float, batch: int, progress=None, seed: int = 0) -> list[dict]:
    """simulate.run over `params` in batches of exactly `batch` (the last padded with its own
    first configuration and dropped), one compile for all; every rollout its own noise key."""
    import jax
    from swingjax.flightdata import simulate

    say = progress or (lambda s: None)
    keys = jax.random.split(jax.random.PRNGKey(seed), max(1, len(params)))
    b = max(1, min(batch, len(params)))
    out = []
    t0 = time.perf_counter()
    for i in range(0, len(params), b):
        part, kp = params[i:i + b], keys[i:i + b]
        pad = b - len(part)
        traces = simulate.run(part + [part[0]] * pad, duration_s, keys=jax.numpy.concatenate([kp, kp[:1].repeat(pad, 0)])
                              if pad else kp)
        out += traces[:len(part)]
        dt = time.perf_counter() - t0
        done = i + len(part)
        say(f"  {done}/{len(params)} rollouts, {dt:.0f} s"
            + (f", ETA {dt / done * (len(params) - done):.0f} s" if done < len(params) else ""))
    return out


def fly(rows: list[dict], base: dict, setup: Setup, progress=None) -> pd.DataFrame:
    """Every damped record flown: one row per record, mass and seed, flight and model side by side
    (`sim_` columns, as validate's episodes table)."""
    setup.check()
    jobs = configs(rows, base, setup)
    say = progress or (lambda s: None)
    say(f"damped records: {len(rows)} releases x {len(setup.masses_kg)} mass(es) x {setup.seeds} seeds = "
        f"{len(jobs)} rollouts of {as_flown.DURATION_S:g} s in batches of {min(setup.batch, len(jobs))} "
        f"(observer {setup.observer}; the first batch compiles)")
    traces = run_batches([p for _, p in jobs], as_flown.DURATION_S, setup.batch, say)
    out = []
    for (job, _), tr in zip(jobs, traces):
        real = {k: v for k, v in job["row"].items() if k != "trace"}
        # The model's window is at least WINDOW_S: a record ends where the recording stopped (the
        # 01-13 ones while still swinging, 10-20 s after the release), the simulated flight need not.
        # The fits are matched by the amplitude band, not by the window.
        sim = as_flown.simulated_episode(tr, {**job["row"], "window_s": max(float(job["row"]["window_s"]), SIM_WINDOW_S)})
        sim.pop("sim_trace", None)
        out.append({**real, "mass_kg": job["mass_kg"], "seed": job["seed"], "observer": setup.observer, **sim})
    return pd.DataFrame(out)


def _spread(x) -> dict:
    x = np.asarray(x, float)
    num = x[~np.isnan(x)]
    fin = x[np.isfinite(x)]
    return {"median": float(np.median(num)) if num.size else float("nan"),
            "lo": float(np.percentile(fin, 16)) if fin.size else float("nan"),
            "hi": float(np.percentile(fin, 84)) if fin.size else float("nan"),
            "min": float(fin.min()) if fin.size else float("nan"),
            "max": float(fin.max()) if fin.size else float("nan"),
            "n": int(x.size), "refused": int(x.size - num.size), "not_finite": int(num.size - fin.size)}


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (date, k_c, mass, figure): the flights' median [min, max] over records and the
    model's median [16th, 84th percentile] over records x seeds, refusals counted, not taken."""
    rows = []
    if not len(df):
        return pd.DataFrame(rows)
    for (date, kc, mass), g in df.groupby(["date", "kc", "mass_kg"], sort=True):
        real = g.drop_duplicates("file")
        ok = g[~g["sim_diverged"].astype(bool)]
        for fig, how in FIGURES:
            r = _spread(real[fig]) if fig in real else _spread([])
            s = _spread(ok[f"sim_{fig}"]) if f"sim_{fig}" in ok else _spread([])
            if how == "diff":
                cmp = float((s["median"] - r["median"] + 180.0) % 360.0 - 180.0)
            else:
                cmp = float(s["median"] / r["median"]) if r["median"] not in (0.0,) and np.isfinite(r["median"]) \
                    and np.isfinite(s["median"]) else float("nan")
            rows.append({"date": date, "kc": float(kc), "mass_kg": float(mass), "figure": fig, "compare": how,
                         "files": int(len(real)), "real_median": r["median"], "real_min": r["min"],
                         "real_max": r["max"], "real_refused": r["refused"],
                         "sim_median": s["median"], "sim_p16": s["lo"], "sim_p84": s["hi"], "sim_n": s["n"],
                         "sim_refused": s["refused"], "sim_not_finite": s["not_finite"],
                         "sim_failed": int(len(g) - len(ok)), "sim_vs_real": cmp})
    return pd.DataFrame(rows)
