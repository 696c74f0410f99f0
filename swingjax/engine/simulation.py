"""Single rollouts for people: run, summarise, write the trace. (Sweeps live in sweep.py.)"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import numpy as np
import pandas as pd

from swingjax.analysis import evaluate
from swingjax.files import write_atomic
from swingjax.engine.grid import WINDOW_S
from swingjax.sim import rollout
from swingjax.sim._mjx import IMPL
from swingjax.sim.params import SimParams


@functools.lru_cache(maxsize=8)
def _compiled(duration_s: float, window_s: float, impl: str = IMPL):
    """One jitted function per (duration, window, MJX implementation): every parameter value is traced."""
    def run(params, key):
        trace = rollout.simulate(params, key, duration_s=duration_s, impl=impl)
        return trace, evaluate.figures(trace, params, duration_s, window_s)
    return jax.jit(run)


def evaluation_window_s(params: SimParams) -> float:
    """The paper's window after control ON (grid.WINDOW_S), shortened to what the run has left."""
    sc = params.scenario
    return float(min(WINDOW_S, float(sc.duration_s) - float(sc.control_on_s)))


def run_one(params: SimParams, seed: int = 0, impl: str = IMPL):
    """Simulate one rollout; returns (trace as numpy arrays, figures as Python scalars)."""
    duration = float(params.scenario.duration_s)
    fn = _compiled(duration, evaluation_window_s(params), impl)
    trace, figs = fn(params, jax.random.PRNGKey(seed))
    trace = {k: np.asarray(v) for k, v in trace.items()}
    figs = {k: _py(v) for k, v in figs.items()}
    return trace, figs


def _py(v):
    v = np.asarray(v)
    if v.dtype == bool:
        return bool(v)
    f = float(v)
    # JSON has no NaN/inf: "no decay" (tau = inf) and "not converged" (NaN) both print as null.
    return f if np.isfinite(f) else None


def trace_frame(trace: dict) -> pd.DataFrame:
    """Flatten a trace dict of (T, ...) arrays into one column per component."""
    cols = {}
    for name, arr in trace.items():
        arr = np.asarray(arr)
        if arr.ndim == 1:
            cols[name] = arr
        else:
            flat = arr.reshape(arr.shape[0], -1)
            for j in range(flat.shape[1]):
                cols[f"{name}_{j}"] = flat[:, j]
    return pd.DataFrame(cols)


def write_trace(trace: dict, path: Path) -> None:
    frame = trace_frame(trace)
    write_atomic(path, lambda tmp: frame.to_parquet(tmp, index=False))


def format_figures(f: dict, lean_damps_up_to: float, lean_source: str) -> str:
    """The figures as a table; the lean feedback gain beside the |G| up to which a lean_feedback
    study found the model damping (`lean_source` says where that was read)."""
    def num(key, fmt="{:.4f}", unit=""):
        v = f.get(key)
        return "n/a" if v is None else (fmt.format(v) + unit)
    conv = "not converged" if f["convergence_time_s"] is None else f"{f['convergence_time_s']:.2f} s"
    lines = [
        f"swing frequency (FFT of d_rel,x)   {num('swing_freq_hz', unit=' Hz')}",
        f"simple pendulum sqrt(g/L)/2pi      {num('pendulum_freq_hz', unit=' Hz')}",
        f"free-vehicle bound                 {num('free_vehicle_freq_hz', unit=' Hz')}",
        f"evaluation window opens at         {num('window_open_s', '{:.2f}', ' s')}  (control ON, or the let-go "
        f"of a pumped swing)",
        f"decay time constant tau            "
        f"{num('tau_s', '{:.2f}', ' s') if f['tau_s'] is not None else 'n/a (no decay in the window)'}"
        f"  (R^2 {num('tau_r2', '{:.2f}')})",
        f"EKF frequency (last 2 s)           {num('ekf_freq_hz', unit=' Hz')}  "
        f"(EKF-FFT {num('ekf_fft_diff_hz', '{:+.4f}', ' Hz')}, {num('ekf_fft_diff_pct', '{:+.2f}', ' %')})",
        f"EKF convergence time (+-5 %, 2 s)  {conv}",
        f"|d_rel| RMS / max in window        {num('drel_rms_m', unit=' m')} / {num('drel_max_m', unit=' m')}",
        f"max tilt / cable angle / corr.     {num('max_tilt_deg', '{:.1f}', ' deg')} / "
        f"{num('max_cable_angle_deg', '{:.1f}', ' deg')} / {num('max_corr_deg', '{:.1f}', ' deg')}",
        f"lean feedback gain k_c m_L g / m_Q {num('lean_feedback_gain', '{:.2f}')}  (feedback through the own lean; "
        f"this model damps up to ~{lean_damps_up_to:.2g}, {lean_source})",
        f"diverged                           {'YES' if f['diverged'] else 'no'}",
    ]
    return "\n".join(lines)
