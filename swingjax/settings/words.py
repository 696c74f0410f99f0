"""The words a user types for the named modes and scenarios, and the error of a setting that cannot
be honoured: what names.py (the sweep names, NAME=VALUE settings) and members.py (switches and
enumerations, spelt with these words) both read, so neither imports the other's reader."""

from __future__ import annotations

from swingjax.sim.params import ParamError


class SettingsError(ParamError):
    """A setting that cannot be honoured as given; the message names the value and where it came from."""


# Named modes -> the traced leaf and its value (a study file's and the command line's words).
MODES = {
    "freq_mode": ("observer.freq_online", {"online": 1.0, "frozen": 0.0}),
    "inject": ("damper.inject_accel", {"attitude": 0.0, "accel": 1.0}),
    "corr_mode": ("flight.corr_mode", {"fork": 0.0, "shaped": 1.0, "desired": 2.0}),
}


SCENARIOS = {
    # The paper's hover experiments: a kick on the payload at 1 s, control ON at 5 s.
    "hover-kick": {"scenario.path": 0.0},
    # III-F: the triangular-wave path from control ON on, no kick; the paper's 8 s window.
    "zigzag": {"scenario.path": 1.0, "scenario.kick_force_n": 0.0},
    # The MoCap flights' excitation: the vehicle pumps the swing up to release_amp_m, then holds.
    "pump-release": {"scenario.path": 2.0, "scenario.kick_force_n": 0.0},
}
