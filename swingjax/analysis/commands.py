"""The analysis stage's command: `track`, how closely the observer's steady state follows a swing that
decays (no simulation). Refuses bad input before any JAX import; cli.py only declares the flags."""

from __future__ import annotations

import math
from typing import Optional

from swingjax.console import dumps, echo, fail


def track(*, length: Optional[float], freq_hz: Optional[float], tau: str, rmeas: float, q_d: float, q_dd: float,
          q_c: float, pred_time: float, as_json: bool) -> None:
    """Gain and phase of the estimate per decay time constant, and the fastest decay it can follow."""
    from swingjax.sim.params import ParamError, SimParams, with_values

    default = SimParams()
    if length is not None and freq_hz is not None:
        fail(f"--length {length:g} and --freq-hz {freq_hz:g} both set the swing frequency; give one")
    if length is None:
        length = float(default.payload.cable_length_m)
    flags = {"observer.r_meas": "--rmeas", "observer.q_d": "--q-d", "observer.q_dd": "--q-dd",
             "observer.q_c": "--q-c", "damper.pred_time_s": "--pred-time", "payload.cable_length_m": "--length"}
    try:
        params = with_values(default, {
            "observer.r_meas": rmeas, "observer.q_d": q_d, "observer.q_dd": q_dd, "observer.q_c": q_c,
            "damper.pred_time_s": pred_time, "payload.cable_length_m": length}, where=flags)
    except ParamError as e:
        fail(str(e))
    if freq_hz is not None and not (math.isfinite(freq_hz) and 0.05 <= freq_hz <= 5.0):
        fail(f"--freq-hz {freq_hz:g} must be between 0.05 and 5 Hz")
    taus = []
    for part in tau.split(","):
        try:
            t = float(part)
        except ValueError:
            fail(f"--tau {tau!r}: {part.strip()!r} is not a number")
        if not t > 0.0:
            fail(f"--tau {tau!r}: {part.strip()} s must be > 0 (inf = an undamped swing)")
        taus.append(t)
    from swingjax.analysis import evaluate, tracking
    f = float(evaluate.pendulum_freq_hz(length)) if freq_hz is None else freq_hz
    rows = []
    for t in taus:
        r = tracking.response(params.observer, f, 0.0 if math.isinf(t) else 1.0 / t, pred_time)
        rows.append({"tau_s": t, **r})
    limit = rows[0]["follow_limit_1_s"]
    settle = tracking.settle_time_s(params.observer, 2.0 * math.pi * f)
    if as_json:
        echo(dumps({"freq_hz": f, "follow_limit_1_s": limit, "settle_s": settle, "rows": rows}))
        return
    echo(f"swing {f:.3f} Hz; R_MEAS {rmeas:g}, Q_D {q_d:g}, Q_DD {q_dd:g}, Q_C {q_c:g}, PRED_TIME {pred_time:g} s")
    echo(f"in steady state the estimate follows swings that decay slower than {limit:.3g} 1/s "
         + (f"(tau > {1.0 / limit:.3g} s)" if limit > 0 else "(none that decays)"))
    echo(f"the filter reaches that steady state {settle:.1f} s after a reset (P0 = 10 I)" if math.isfinite(settle)
         else "the filter does not reach that steady state within 10 minutes of a reset: in flight it is a "
              "growing-memory fit of an undamped sinusoid and follows no decay")
    echo("  tau [s]   gain   phase [deg]")
    for r in rows:
        verdict = "" if r["follows"] else "   cannot follow: the estimate outlives the swing"
        echo(f"  {r['tau_s']:7.2f}  {r['gain']:5.2f}   {r['phase_deg']:+7.1f}{verdict}")
