"""The grounds: what a run stands on where nothing above it says otherwise -- an airframe profile,
the observer's tuning and the scenario. Every command and study file composes on one of them
(compose.py lays the ground beneath the profile and everything explicit), so a default changes
in one edit here. Why each value: docs/findings.md and the flight validation reports."""

from __future__ import annotations

import dataclasses

from swingjax.settings.words import SettingsError


@dataclasses.dataclass(frozen=True)
class Ground:
    title: str
    airframe: str | None   # a shipped profile (airframes/), None = params.py's own values
    observer: dict         # {dotted: value} of the observer's and damper's tuning
    scenario: str          # words.SCENARIOS' name


GROUNDS = {
    # The profile whose passive swing meets the MoCap flights at 1.0 m (frequency within 1 %, the
    # paper's tau within 2 %: results/flight_validation_umemoto_ekf_script); the EKF tuned so its
    # estimate follows a damped swing (R_MEAS 1, Q_D 1e-3, Q_DD 1e-2: studies ekf_rmeas_under_damper,
    # pred_time_under_damper) with the authors' flown FADE_TH 0.3 N; excited as the flights were.
    "identified": Ground(
        title="the identified Pixhawk 6C quad (umemoto-pixhawk6c-ekf-script), the EKF as it damps, pump-release",
        airframe="umemoto-pixhawk6c-ekf-script",
        observer={"observer.r_meas": 1.0, "observer.q_d": 1e-3, "observer.q_dd": 1e-2, "damper.fade_th_n": 0.3},
        scenario="pump-release"),
    # The ground before 2026-12-24, refuted by the flights: the estimated airframe with ArduPilot's
    # default gains and params.py's observer, a kick on the payload. Studies run on it name it.
    "estimated": Ground(
        title="the estimated 450-class quad with ArduPilot's default gains, params.py's observer, hover-kick "
              "(refuted by the flights)",
        airframe=None, observer={}, scenario="hover-kick"),
}
DEFAULT = "identified"


def ground(name: str | None, where: str = "study.ground") -> Ground:
    """The ground of a name (None: the default)."""
    if name is None:
        return GROUNDS[DEFAULT]
    if name not in GROUNDS:
        raise SettingsError(f"{where} {name!r}: expected one of {', '.join(GROUNDS)}")
    return GROUNDS[name]


def tuning_default(name: str) -> float:
    """A sweep name's value on the default ground, in the unit the user types: its tuning where the
    ground sets it, else params.py's (the defaults of commands that compose nothing, e.g. track)."""
    from swingjax.settings.names import SWEEPABLE, default_value
    dotted = SWEEPABLE[name].dotted
    if dotted in GROUNDS[DEFAULT].observer:
        return GROUNDS[DEFAULT].observer[dotted] / SWEEPABLE[name].scale
    return default_value(name)
