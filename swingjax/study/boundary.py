"""The lean-feedback boundary a lean_feedback study found (`read_boundary(DIR)`: DIR/summary.csv of
`swingjax run studies/lean_feedback.toml`), and whether a sweep flew the vehicle it was found on
(DIR/sweep.json): `simulate` quotes it, `export` checks a gain against it. No JAX."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

from swingjax.sim.params import SimParams

# The committed study's results; the CLI reads its boundary from here unless told another folder.
STUDY_DIR = Path(__file__).resolve().parents[2] / "results" / "lean_feedback"
STUDY_DIR_TEXT = "results/lean_feedback"
# The variant that flies what export writes: the EKF through the applet's acceleration offset
# (studies/lean_feedback.toml). The measured-force variant is no bound on the identified vehicle:
# its raw IMU noise reaches the correction unfiltered.
VARIANT = "EKF, applet"


class BoundaryError(ValueError):
    """A lean_feedback study's results that give no boundary; one line naming the file."""


@dataclasses.dataclass(frozen=True)
class LeanBoundary:
    """Where the lean feedback G turns from damping to pumping, as a study found it."""
    damps_up_to: float   # the largest G of a damping condition below every G that pumps
    pumps_from: float    # the smallest G of a condition that no longer does
    source: str          # where it was read (headers and warnings name it)
    vehicle: dict | None = None   # the study's airframe.* and flight.* settings (DIR/sweep.json); None: unknown


def read_boundary(study_dir=None, variant: str = VARIANT) -> LeanBoundary:
    """The boundary in DIR/summary.csv of a lean_feedback study (default: the committed one).

    Per payload mass, the `variant` rows in order of k_c: a condition damps when no seed diverged,
    every seed's swing decayed and its median tau is below that of k_c = 0 at the same mass (a
    passive swing that decayed in no seed counts as never decaying); the first that does not ends
    that mass. `pumps_from` is the smallest G (lean_feedback_gain.mean) of a condition that ends a
    mass, `damps_up_to` the largest G of a damping condition below it: where the masses' boundaries
    overlap in G (a light payload pumping at a G a heavy one still damps at) the boundary is the
    one that holds for every mass of the study."""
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
                 int(r["tau_s.no_decay"]), float(r["tau_s.median"] or "nan"), int(r["n"])))
    except (KeyError, ValueError) as e:
        raise BoundaryError(f"{shown}: not a lean_feedback summary ({e!r} missing or malformed)") from None
    damps, pumps = [], []
    for mass, conds in sorted(by_mass.items()):
        conds.sort()
        kc0, _, diverged0, no_decay0, tau0, _ = conds[0]
        n0 = conds[0][5]
        if no_decay0 == n0 and not diverged0:
            tau0 = math.inf   # the passive swing never decayed: any decay at all is damping
        if kc0 != 0.0 or diverged0 or 0 < no_decay0 < n0 or not tau0 > 0:
            raise BoundaryError(f"{shown}: mass {mass:g}: no k_c = 0 condition of variant {variant!r} that "
                                f"decays in every seed or in none")
        for _, g, diverged, no_decay, tau, _ in conds[1:]:
            if diverged or no_decay or not tau < tau0:
                pumps.append(g)
                break
            damps.append(g)
    below = [g for g in damps if pumps and g < min(pumps)]
    if not below or not pumps:
        raise BoundaryError(f"{shown}: variant {variant!r} has " + (
            "no condition that stops damping" if not pumps else "no condition that damps" if not damps else
            f"no damping condition below G {min(pumps):.3g}, where it first stops damping") + "; no boundary to read")
    return LeanBoundary(max(below), min(pumps), shown, _vehicle(path.parent / "sweep.json"))


# What makes the lean loop's boundary a vehicle's own: its plant and its flight stack, less where
# the damper's correction enters it (the study's route, not the vehicle).
VEHICLE_GROUPS = ("airframe.", "flight.")
NOT_VEHICLE = {"flight.corr_mode"}


def vehicle_settings(fixed: dict) -> dict:
    """The settings of `fixed` ({dotted: value}) that say which vehicle flew."""
    return {k: float(v) for k, v in fixed.items() if k.startswith(VEHICLE_GROUPS) and k not in NOT_VEHICLE}


def _vehicle(manifest: Path) -> dict | None:
    try:
        return vehicle_settings(dict(json.loads(manifest.read_text(encoding="utf-8"))["fixed"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None   # a summary without its sweep.json: the vehicle is unknown, not refused


def other_vehicle(boundary: LeanBoundary, fixed: dict) -> str | None:
    """None if `fixed` (a sweep's settings) flies the vehicle the boundary was found on (or that
    vehicle is unknown), else the first setting that differs, as "key a (there) / b (here)"."""
    if boundary.vehicle is None:
        return None
    defaults = SimParams()
    mine, theirs = vehicle_settings(fixed), boundary.vehicle
    for key in sorted(set(mine) | set(theirs)):
        a = theirs.get(key, _default(defaults, key))
        b = mine.get(key, _default(defaults, key))
        if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12) and not (math.isnan(a) and math.isnan(b)):
            return f"{key} {a:g} there, {b:g} here"
    return None


def _default(params: SimParams, dotted: str) -> float:
    group, leaf = dotted.split(".", 1)
    return float(getattr(getattr(params, group), leaf))
