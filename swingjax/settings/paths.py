"""Where the damper's correction enters the flight stack (the injection path: applet, fork, shaped,
desired) and which scenario dotted settings select. Every report, table and parameter file names
the path, because a k_c tuned on one path means something else on another (docs/engine.md)."""

from __future__ import annotations

import swingjax.settings.names as names   # not through the package face, which imports this file (issue 26)
from swingjax.sim.params import SimParams

PATHS = {
    "applet": "acceleration offset through the position controller (the Lua applet)",
    "fork": "attitude target, multiplied in every 400 Hz loop before input shaping (the authors' fork)",
    "shaped": "attitude target, added once after input shaping",
    "desired": "attitude target, added to the euler target before input shaping",
}
# The settings that select each path (params.py's leaves).
PATH_SETTINGS = {
    "applet": {"damper.inject_accel": 1.0},
    "fork": {"damper.inject_accel": 0.0, "flight.corr_mode": 0.0},
    "shaped": {"damper.inject_accel": 0.0, "flight.corr_mode": 1.0},
    "desired": {"damper.inject_accel": 0.0, "flight.corr_mode": 2.0},
}
# The path each export target flies.
TARGET_PATH = {"applet": "applet", "obs-fork": "fork"}
# The command line's default: the path the default export target (the applet) flies.
DEFAULT_PATH_SETTINGS = PATH_SETTINGS["applet"]
_CORR_NAMES = {0.0: "fork", 1.0: "shaped", 2.0: "desired"}


def injection_path(settings: dict) -> str:
    """The path name of a configuration given by dotted settings (params.py's defaults for the
    rest: the fork's attitude injection)."""
    base = SimParams()
    accel = float(settings.get("damper.inject_accel", base.damper.inject_accel))
    if accel >= 0.5:
        return "applet"
    corr = float(settings.get("flight.corr_mode", base.flight.corr_mode))
    return _CORR_NAMES.get(corr, f"corr_mode {corr:g}")


def path_text(name: str) -> str:
    """'applet (acceleration offset ...)' for reports and headers."""
    return f"{name} ({PATHS[name]})" if name in PATHS else name


def with_default_path(fixed: dict, swept: tuple = ()) -> dict:
    """The command line's fixed settings with the default path (the applet's) where neither the
    flags, --set nor the swept names chose one."""
    chosen = {"damper.inject_accel", "flight.corr_mode"} & set(fixed)
    if chosen or {"inject_accel", "corr_mode"} & set(swept):
        return dict(fixed)
    return {**fixed, **DEFAULT_PATH_SETTINGS}


def scenario_name(settings: dict) -> str:
    """The scenario (names.SCENARIOS) that dotted settings select."""
    path = float(settings.get("scenario.path", SimParams().scenario.path))
    by_path = {float(v["scenario.path"]): k for k, v in names.SCENARIOS.items()}
    return by_path.get(path, f"scenario.path {path:g}")


