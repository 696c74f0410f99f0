"""The one composer: airframe profile + scenario + modes + explicit settings (+ the names a sweep
varies) -> the fixed settings of every rollout, validated, each with the source it came from.

    c = compose(given=[Given("kc", 0.1, "--kc")], modes=[("inject", "accel", "--inject accel")],
                scenario=("zigzag", "--scenario zigzag"), duration=(30.0, "--duration"),
                swept=[("mass", (0.2, 0.3))], profile=(airframe_settings, "--airframe mine"))
    c.fixed, c.duration_s, c.scenario, c.notes

`simulate`, `sweep` and study files (`run`) all come through here, so a value or a combination is
refused or honoured alike wherever it is typed. The rules:

- every value is in its params.py range, and a switch or an enumeration takes only its members;
- an explicit setting (a flag, --set, a study file's key) is never replaced: two explicit values
  of one leaf that differ are refused, naming both; an explicit value that replaces what a
  scenario or flag only implies (zigzag's kick of 0 N) wins, and the notes say so;
- the injection path is one choice: an acceleration injection (inject_accel 1) with a corr_mode
  given (fixed or swept) is refused in every form, and so is a grid that runs the same
  acceleration-injection rollout once per corr_mode;
- the airframe profile lies beneath everything else, less what is swept, and the ground
  (ground.py: the observer's tuning, the scenario when none is named) beneath the profile.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

import swingjax.settings.names as names   # not through the package face, which imports this file (issue 26)
from swingjax.settings.ground import DEFAULT, GROUNDS, Ground
from swingjax.settings.members import check_all_members
from swingjax.settings.names import SettingsError
from swingjax.settings.paths import PATH_SETTINGS
from swingjax.sim.params import ParamError, SimParams, with_values

INJECT, CORR = "damper.inject_accel", "flight.corr_mode"
DURATION, PATH, CONTROL_ON = "scenario.duration_s", "scenario.path", "scenario.control_on_s"


@dataclasses.dataclass(frozen=True)
class Given:
    """One explicit setting: a sweepable name (in the user's unit) or a dotted leaf, and its source."""
    name: str
    value: float
    where: str


@dataclasses.dataclass(frozen=True)
class Composed:
    fixed: dict          # {dotted: value} for every rollout, scenario.duration_s included
    duration_s: float
    scenario: str        # names.SCENARIOS' name of the scenario the settings select
    sources: dict        # {dotted: where it came from}
    notes: tuple = ()    # what an explicit setting replaced, to be said once


def _fmt(v: float) -> str:
    return f"{v:g}"


class _Layers:
    """Explicit settings (never replaced) above implied ones (a scenario's, a flag's consequences)."""

    def __init__(self):
        self.explicit, self.implied, self.sources, self.implied_by, self.notes = {}, {}, {}, {}, []

    def put(self, dotted: str, value: float, where: str) -> None:
        if dotted in self.explicit:
            if self.explicit[dotted] != value:
                raise SettingsError(f"{where} sets {dotted} = {_fmt(value)}, but {self.sources[dotted]} sets "
                                    f"{_fmt(self.explicit[dotted])}; give one")
            return
        self.explicit[dotted] = value
        self.sources[dotted] = where

    def imply(self, dotted: str, value: float, where: str) -> None:
        self.implied[dotted] = value
        self.implied_by[dotted] = where
        self.sources.setdefault(dotted, where)

    def merged(self) -> dict:
        for dotted, value in self.implied.items():
            if dotted in self.explicit and self.explicit[dotted] != value:
                self.notes.append(f"{self.sources[dotted]}: {dotted} = {_fmt(self.explicit[dotted])} replaces the "
                                  f"{_fmt(value)} that {self.implied_by[dotted]} would set")
        return {**self.implied, **self.explicit}


def _mode(layers: _Layers, mode: str, choice: str, where: str, path_rules: bool) -> None:
    if mode not in names.MODES:
        raise SettingsError(f"{where}: unknown mode {mode!r}; expected one of {', '.join(names.MODES)}")
    dotted, choices = names.MODES[mode]
    if choice not in choices:
        raise SettingsError(f"{where}: {choice!r}: expected one of {', '.join(choices)}")
    layers.put(dotted, choices[choice], where)
    if not path_rules:
        return
    # The command line's path words: --inject attitude is the fork's path unless a corr_mode says
    # otherwise; --corr-mode is an attitude injection.
    if mode == "inject" and choice == "attitude":
        layers.imply(CORR, PATH_SETTINGS["fork"][CORR], where)
    if mode == "corr_mode":
        layers.imply(INJECT, 0.0, where)


def _scenario(layers: _Layers, scenario, control_on_s: float, base: Ground) -> str:
    if scenario is not None:
        name, where = scenario
        if name not in names.SCENARIOS:
            raise SettingsError(f"{where}: {name!r}: expected one of {', '.join(names.SCENARIOS)}")
        layers.put(PATH, names.SCENARIOS[name][PATH], where)
    elif PATH in layers.explicit:
        by_path = {v[PATH]: k for k, v in names.SCENARIOS.items()}
        name, where = by_path[layers.explicit[PATH]], layers.sources[PATH]
    else:
        name, where = base.scenario, f"the ground's scenario ({base.scenario})"
    for dotted, value in names.scenario_settings(name, control_on_s, where).items():
        if dotted != PATH:
            layers.imply(dotted, value, where)
        elif PATH not in layers.explicit:
            layers.imply(dotted, value, where)
    return name


def _duration(layers: _Layers, duration) -> float:
    if duration is not None:
        seconds, where = duration
        layers.put(DURATION, float(seconds), where)
    seconds = float(layers.explicit.get(DURATION, SimParams().scenario.duration_s))
    lo, hi = names.DURATION_RANGE_S
    if not (math.isfinite(seconds) and lo <= seconds <= hi):
        where = layers.sources.get(DURATION, "the default duration")
        raise SettingsError(f"{where}: {_fmt(seconds)} s must be between {lo:g} and {hi:g}")
    layers.explicit[DURATION] = seconds
    return seconds


def _swept_leaves(swept) -> dict:
    """{dotted: (name, values)} of the swept names."""
    out = {}
    for name, values in swept:
        for dotted in names.leaf_values(name, [1.0]):
            out[dotted] = (name, tuple(float(v) for v in values))
    return out


def _check_path(layers: _Layers, swept: dict, swept_where: dict, grid_names: set) -> None:
    """One injection path per rollout: an acceleration injection has no corr_mode to choose."""
    corr_where = layers.sources.get(CORR) if CORR in layers.explicit else swept_where.get("corr_mode")
    if layers.explicit.get(INJECT) == 1.0 and corr_where is not None:
        raise SettingsError(f"{corr_where} is where an attitude correction enters; it contradicts "
                            f"{layers.sources[INJECT]} (the acceleration injection has no corr_mode)")
    if not {"inject_accel", "corr_mode"} <= grid_names:
        return   # explicit points (a study's variants) are checked point by point: check_points
    if 1.0 in swept[INJECT][1] and len(set(swept[CORR][1])) > 1:
        raise SettingsError(f"{swept_where['corr_mode']} with {swept_where['inject_accel']}: at inject_accel 1 "
                            f"the correction does not enter the attitude loop, so every corr_mode runs the "
                            f"same rollouts again; sweep corr_mode at inject_accel 0 only")


def check_points(axis_names, points, fixed: dict, where: str) -> None:
    """Explicit points (a study's variants): no two that differ only in corr_mode at inject_accel 1."""
    axis_names = list(axis_names)
    if "corr_mode" not in axis_names:
        return
    pts = np.asarray(points, dtype=np.float64).reshape(-1, len(axis_names))
    j_corr = axis_names.index("corr_mode")
    accel = (pts[:, axis_names.index("inject_accel")] == 1.0 if "inject_accel" in axis_names
             else np.full(len(pts), fixed.get(INJECT, SimParams().damper.inject_accel) == 1.0))
    seen = {}
    for p in pts[accel]:
        key = tuple(np.delete(p, j_corr))
        if key in seen and seen[key] != p[j_corr]:
            raise SettingsError(f"{where}: two conditions differ only in corr_mode ({_fmt(seen[key])}, "
                                f"{_fmt(p[j_corr])}) at inject_accel 1, where the correction does not enter "
                                f"the attitude loop: the same rollouts would run twice")
        seen[key] = p[j_corr]


def compose(given=(), modes=(), scenario=None, duration=None, swept=(), profile=None,
            path_rules: bool = True, swept_where: dict | None = None, varied=(),
            ground: tuple[Ground, str] | None = None) -> Composed:
    """The fixed settings of a run (module docstring). `given`: Given items; `modes`: (mode, choice,
    where) with mode in names.MODES; `scenario`: (name, where) or None (the one an explicit
    scenario.path names, else the ground's); `duration`: (seconds, where) or None (an explicit
    scenario.duration_s, or params.py's); `swept`: (name, values) of every swept name; `profile`:
    ({dotted: value}, where) of an airframe profile. `path_rules`: the command line's path words
    (--inject attitude implies the fork's corr_mode; --corr-mode an attitude injection); study files
    set only what they name. Where nothing names a path, command or study file, it is the applet's.
    `swept_where`: {name: source}.
    `varied`: (name, values) set per condition by explicit points (a study's variants) instead of
    a grid; like `swept` but for the grid's path rule (check_points checks those points).
    `ground`: (Ground, where), the default ground if None; its airframe is the caller's to load
    (as `profile`), its observer tuning and scenario are laid here."""
    base, base_where = ground if ground is not None else (GROUNDS[DEFAULT], f"the ground {DEFAULT}")
    layers = _Layers()
    grid_names = {n for n, _ in swept}
    swept = [(n, tuple(v)) for n, v in list(swept) + list(varied)]
    swept_where = {n: (swept_where or {}).get(n, f"the swept {n}") for n, _ in swept}
    for mode, choice, where in modes:
        _mode(layers, mode, choice, where, path_rules)
    for g in given:
        try:
            value = float(g.value)
        except (TypeError, ValueError):
            raise SettingsError(f"{g.where}: {g.value!r} is not a number") from None
        for dotted, v in names.setting(g.name, value, g.where).items():
            layers.put(dotted, v, g.where)
    duration_s = _duration(layers, duration)
    control_on = layers.explicit.get(CONTROL_ON)
    scenario_name = _scenario(layers, scenario, control_on, base)
    swept_leaves = _swept_leaves(swept)
    for dotted, (name, _) in swept_leaves.items():
        if dotted in layers.explicit:
            raise SettingsError(f"{layers.sources[dotted]}: {dotted} is both swept ({swept_where[name]}) and fixed")
    if not ({INJECT, CORR} & (set(layers.explicit) | set(layers.implied) | set(swept_leaves))):
        for dotted, value in PATH_SETTINGS["applet"].items():
            layers.imply(dotted, value, "the default injection path (applet)")
    _check_path(layers, swept_leaves, swept_where, grid_names)
    fixed = layers.merged()
    for dotted in swept_leaves:
        fixed.pop(dotted, None)   # an implied value of a swept leaf (never an explicit one: refused above)
    sources = dict(layers.sources)
    if profile is not None:
        settings, where = profile
        beneath = {k: v for k, v in settings.items() if k not in swept_leaves and k not in fixed}
        sources.update({k: where for k in beneath})
        fixed = {**beneath, **fixed}
    tuning = {k: v for k, v in base.observer.items() if k not in swept_leaves and k not in fixed}
    sources.update({k: base_where for k in tuning})
    fixed = {**tuning, **fixed}
    check(fixed, sources)
    return Composed(fixed, duration_s, scenario_name, sources, tuple(layers.notes))


def check(settings: dict, where) -> SimParams:
    """Every value in its params.py range, the checks across fields, and every switch and
    enumeration one of its members; `where` a string or {dotted: source}. Returns the parameters."""
    try:
        params = with_values(SimParams(), settings, where=where)
    except SettingsError:
        raise
    except ParamError as e:
        raise SettingsError(str(e)) from None
    check_all_members(settings, where)
    return params
