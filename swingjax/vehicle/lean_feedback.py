"""The lean-feedback check of an exported gain: G = k_c m_L g / m_Q per kg of payload on the path a
target flies, against the boundary a lean_feedback study found (`read_boundary(DIR)`: DIR/summary.csv
of `swingjax run studies/lean_feedback.toml`), and the header lines that say so."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

from swingjax.engine.spec import PATH_SETTINGS, TARGET_PATH
from swingjax.sim.params import Observer, SimParams, with_values

# The committed study's results; the CLI reads its boundary from here unless told another folder.
STUDY_DIR = Path(__file__).resolve().parents[2] / "results" / "lean_feedback"
STUDY_DIR_TEXT = "results/lean_feedback"
# The variant whose damper is fed the measured force, so that the estimate does not limit: the
# boundary of the lean loop itself (studies/lean_feedback.toml).
VARIANT = "measured"
# The g of the schedule's k_c = G* m_Q / (m_L g): the thrust model's (params.Observer.g_m_s2,
# the applet's THRUST_G), which is not exported.
SCHEDULE_G_M_S2 = Observer().g_m_s2


class BoundaryError(ValueError):
    """A lean_feedback study's results that give no boundary; one line naming the file."""


@dataclasses.dataclass(frozen=True)
class LeanBoundary:
    """Where the lean feedback G turns from damping to pumping, as a study found it."""
    damps_up_to: float   # the largest G of a condition that still damps
    pumps_from: float    # the smallest G of a condition that no longer does
    source: str          # where it was read (headers and warnings name it)


def read_boundary(study_dir=None, variant: str = VARIANT) -> LeanBoundary:
    """The boundary in DIR/summary.csv of a lean_feedback study (default: the committed one).

    Per payload mass, the `variant` rows in order of k_c: a condition damps when no seed diverged,
    every seed's swing decayed and its median tau is below that of k_c = 0 at the same mass; the
    first that does not ends that mass. `damps_up_to` is the largest G (lean_feedback_gain.mean)
    of a damping condition, `pumps_from` the smallest G of a condition that ends a mass."""
    path = (STUDY_DIR if study_dir is None else Path(study_dir)) / "summary.csv"
    shown = f"{STUDY_DIR_TEXT}/summary.csv" if study_dir is None else str(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = [r for r in csv.DictReader(f) if r.get("variant") == variant]
    except FileNotFoundError:
        raise BoundaryError(f"{shown}: no such file; give a lean_feedback study's results folder "
                            "(swingjax run studies/lean_feedback.toml writes one)") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise BoundaryError(f"{shown}: cannot read ({e})") from None
    by_mass: dict[float, list] = {}
    try:
        for r in rows:
            by_mass.setdefault(float(r["mass"]), []).append(
                (float(r["kc"]), float(r["lean_feedback_gain.mean"]), int(r["diverged.n"]),
                 int(r["tau_s.no_decay"]), float(r["tau_s.median"] or "nan")))
    except (KeyError, ValueError) as e:
        raise BoundaryError(f"{shown}: not a lean_feedback summary ({e!r} missing or malformed)") from None
    damps, pumps = [], []
    for mass, conds in sorted(by_mass.items()):
        conds.sort()
        kc0, _, diverged0, no_decay0, tau0 = conds[0]
        if kc0 != 0.0 or diverged0 or no_decay0 or not math.isfinite(tau0):
            raise BoundaryError(f"{shown}: mass {mass:g}: no decaying k_c = 0 condition of variant {variant!r}")
        for _, g, diverged, no_decay, tau in conds[1:]:
            if diverged or no_decay or not tau < tau0:
                pumps.append(g)
                break
            damps.append(g)
    if not damps or not pumps:
        raise BoundaryError(f"{shown}: variant {variant!r} has " + ("no condition that damps" if not damps else
                            "no condition that stops damping") + "; no boundary to read")
    return LeanBoundary(max(damps), min(pumps), shown)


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
        line += (f"; swingjax's model damps up to |G| ~ {boundary.damps_up_to:.2g} with ArduPilot's default attitude "
                 f"loop and pumps from ~{boundary.pumps_from:.2g} ({boundary.source}), i.e. payloads up to "
                 f"{boundary.damps_up_to / abs(per_kg):.3g} kg at this gain")
    return [line + "; check yours before flying"] + schedule_note(merged)
