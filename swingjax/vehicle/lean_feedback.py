"""The lean-feedback check of an exported gain: G = k_c m_L g / m_Q per kg of payload on the path a
target flies, against the boundary a lean_feedback study found (study/boundary.py), and the header
lines that say so."""

from __future__ import annotations

import math

from swingjax.engine.spec import PATH_SETTINGS, TARGET_PATH
from swingjax.sim.params import Observer, SimParams, with_values
from swingjax.study.boundary import LeanBoundary

# The g of the schedule's k_c = G* m_Q / (m_L g): the thrust model's (params.Observer.g_m_s2,
# the applet's THRUST_G), which is not exported.
SCHEDULE_G_M_S2 = Observer().g_m_s2


def lean_feedback_per_kg(merged: dict, target: str) -> float:
    """G = k_c m_L g / m_Q per kg of payload on the path `target` flies (evaluate.lean_feedback_gain;
    the fork's injection carries its settled factor at the default attitude loop)."""
    from swingjax.analysis import evaluate  # JAX: only once the values have been checked
    path = PATH_SETTINGS[TARGET_PATH[target]]
    one_kg = with_values(SimParams(), {"damper.kc": merged["damper.kc"], "observer.mass_kg": merged["observer.mass_kg"],
                                       "payload.mass_kg": 1.0, **path}, where="export")
    return float(evaluate.lean_feedback_gain(one_kg))


def schedule_note(merged: dict) -> list[str]:
    """Header line of a scheduled gain: the payload masses over which it holds G*."""
    if merged["damper.kc_mode"] < 0.5:
        return []
    g_star, m_q, g = merged["damper.g_target"], merged["observer.mass_kg"], SCHEDULE_G_M_S2
    lo, hi = merged["damper.kc_min"], merged["damper.kc_max"]
    light = g_star * m_q / (hi * g) if hi > 0 else math.inf
    heavy = (f" to {g_star * m_q / (lo * g):.3g} kg (heavier: k_c = KC_MIN {lo:.3g}, more G)" if lo > 0
             else " up")
    return [f"k_c scheduled (KC_MODE 1): k_c = G* m_Q / (m_L g) holds the lean feedback at G* = {g_star:.3g} for "
            f"payloads from {light:.3g} kg (lighter: k_c = KC_MAX {hi:.3g}, less G){heavy}; m_L is estimated "
            f"from the hover thrust, so THR_SCALE and THR_OFS must fit this vehicle (swingjax identify); "
            f"until a payload is detected k_c = KC"]


def header_note(merged: dict, target: str, boundary: LeanBoundary | None = None) -> list[str]:
    """Header lines: G per kg of payload and, given a boundary, the payload mass up to which this k_c
    stays inside it."""
    if merged["damper.kc"] <= 0.0:
        return schedule_note(merged)
    per_kg = lean_feedback_per_kg(merged, target)
    via = ""
    if target == "obs-fork":
        from swingjax.analysis import evaluate
        amp = float(evaluate.fork_amplification(SimParams().flight))
        via = (f" through the fork's per-loop injection (x{amp:.3g}, (ATC_INPUT_TC - 1/ATC_ANG_PIT_P) x 400 Hz at "
               "the defaults: the vehicle settles against the correction)")
    line = f"lean feedback G = k_c m_L g / m_Q = {per_kg:.3g} per kg of payload{via}"
    if boundary is not None:
        line += (f"; swingjax's model damps up to |G| ~ {boundary.damps_up_to:.2g} and pumps from "
                 f"~{boundary.pumps_from:.2g} on the vehicle of {boundary.source}, i.e. payloads up to "
                 f"{boundary.damps_up_to / abs(per_kg):.3g} kg at this gain")
    return [line + "; check yours before flying"] + schedule_note(merged)
