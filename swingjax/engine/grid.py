"""How a sweep's points are drawn: the range syntax of `--param`, full grids and random / Sobol'
samples. The names themselves (SWEEPABLE, MODES, SCENARIOS, NAME=VALUE settings) are
swingjax/settings/names.py's, re-exported here. Range syntax (one `--param` flag each):

    kc                      the default range of kc
    kc=0:0.6:13             13 values from 0 to 0.6, evenly spaced
    qw=log:1e-4:1e-1:10     10 values from 1e-4 to 1e-1, evenly spaced in log10
    mass=0.134,0.378        exactly these values

Several axes form a full grid (first axis slowest); `sample="random"|"sobol"` draws n points
in the box of the axes' ranges instead (log axes sampled in log10).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from swingjax.settings.members import check_members
from swingjax.settings.names import (  # noqa: F401  (re-exported: the names' one home is settings)
    DURATION_RANGE_S, MODES, SCENARIO_WINDOW_S, SCENARIOS, SWEEPABLE, TWO_PI, WINDOW_S, SettingsError,
    Sweepable, fixed_settings, leaf_values, mode_setting, parse_setting, register, scenario_settings,
    setting, split_setting, user_value, valid_names)
from swingjax.sim.params import ParamError, _validate_leaf, field_meta

# Malformed sweep names and ranges are settings errors like any other (one class to catch).
GridError = SettingsError

# The most points one sweep may hold: a grid's points are Python tuples in the spec (about 100 bytes
# a point and axis), so 4 million take a few hundred MB; more is refused before anything is allocated.
MAX_POINTS = 1 << 22


@dataclasses.dataclass(frozen=True)
class Axis:
    name: str
    values: tuple          # user units
    log: bool = False      # sampled in log10 by random/sobol
    spec: str = ""         # the text it came from

    @property
    def lo(self) -> float:
        return min(self.values)

    @property
    def hi(self) -> float:
        return max(self.values)


def _number(text: str, name: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise GridError(f"{where} {name}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise GridError(f"{where} {name}: {text!r} is not a finite number")
    return v


def _count(text: str, name: str, where: str) -> int:
    if not re.fullmatch(r"\d+", text.strip()) or int(text) < 1:
        raise GridError(f"{where} {name}: count {text!r} must be a positive integer")
    if int(text) > MAX_POINTS:   # refused before np.linspace allocates it
        raise GridError(f"{where} {name}: count {int(text)} is more than the {MAX_POINTS} points a sweep may hold")
    return int(text)


def parse_values(name: str, text: str, where: str) -> tuple[tuple, bool]:
    """Range text -> (values, log)."""
    text = text.strip()
    parts = text.split(":")
    if parts[0] == "log":
        if len(parts) != 4:
            raise GridError(f"{where} {name}={text}: expected log:START:STOP:COUNT")
        a, b = (_number(p, name, where) for p in parts[1:3])
        n = _count(parts[3], name, where)
        if a <= 0 or b <= 0:
            raise GridError(f"{where} {name}={text}: log range needs positive ends")
        return tuple(float(v) for v in np.logspace(math.log10(a), math.log10(b), n)), True
    if len(parts) == 3:
        a, b = (_number(p, name, where) for p in parts[:2])
        n = _count(parts[2], name, where)
        return tuple(float(v) for v in np.linspace(a, b, n)), False
    if len(parts) == 1:
        items = [s for s in text.split(",")]
        if any(not s.strip() for s in items):
            raise GridError(f"{where} {name}={text}: empty value in the list")
        return tuple(_number(s, name, where) for s in items), False
    raise GridError(f"{where} {name}={text}: expected START:STOP:COUNT, log:START:STOP:COUNT or V1,V2,...")


def parse_axis(text: str, where: str = "--param") -> Axis:
    """`NAME` or `NAME=RANGE` -> Axis, values checked against the parameter's valid range."""
    name, eq, rng = text.partition("=")
    name = name.strip()
    if name not in SWEEPABLE:
        raise GridError(f"{where} {text}: unknown name {name!r}; valid names: {valid_names()}")
    sw = SWEEPABLE[name]
    values, log = parse_values(name, rng if eq else sw.default, where)
    if len(set(values)) != len(values):
        raise GridError(f"{where} {text}: repeated values")
    check_values(name, values, f"{where} {text}")
    return Axis(name, values, log, text)


def check_values(name: str, values, where: str) -> None:
    """Refuse values outside the parameter's documented range, before anything compiles."""
    sw = SWEEPABLE[name]
    for dotted in (sw.dotted,) + sw.also:
        group, _, leaf = dotted.partition(".")
        leaf_values_ = np.asarray(values, dtype=np.float64) * sw.scale
        try:
            _validate_leaf(group, leaf, leaf_values_, field_meta(group, leaf), where)
        except ParamError as e:
            raise GridError(str(e)) from None
        check_members(dotted, leaf_values_, where)


def grid_size(axes: list[Axis]) -> int:
    """The number of points of the full grid of `axes`, computed without building it."""
    return math.prod(len(a.values) for a in axes)


def check_size(axes: list[Axis], where: str = "--param") -> None:
    """Refuse a grid of more than MAX_POINTS points, naming its count, before it is built."""
    n = grid_size(axes)
    if n > MAX_POINTS:
        counts = " x ".join(f"{len(a.values)} {a.name}" for a in axes)
        raise GridError(f"{where}: {counts} is a grid of {n} points, more than the {MAX_POINTS} a sweep may hold")


def full_grid(axes: list[Axis]) -> np.ndarray:
    """(n_points, n_axes) in user units; the first axis varies slowest."""
    check_size(axes)
    if not axes:
        return np.zeros((1, 0))
    mesh = np.meshgrid(*[np.asarray(a.values, dtype=np.float64) for a in axes], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


SAMPLES = ("grid", "random", "sobol")   # a full grid, or n points drawn by sampled()


def sampled(axes: list[Axis], method: str, n: int, seed: int = 0) -> np.ndarray:
    """n points drawn in the axes' box (uniform, or Sobol' low-discrepancy), log axes in log10."""
    if not axes:
        raise GridError("--sample needs at least one --param to sample")
    if n < 1:
        raise GridError(f"--n {n}: must be a positive integer")
    if n > MAX_POINTS:
        raise GridError(f"--n {n}: more than the {MAX_POINTS} points a sweep may hold")
    d = len(axes)
    if method == "random":
        u = np.random.default_rng(seed).random((n, d))
    elif method == "sobol":
        from scipy.stats import qmc
        u = qmc.Sobol(d, scramble=True, seed=seed).random(n)
    else:
        raise GridError(f"--sample {method!r}: expected {', '.join(SAMPLES[:-1])} or {SAMPLES[-1]}")
    cols = []
    for j, a in enumerate(axes):
        if a.lo == a.hi:
            raise GridError(f"--param {a.spec}: sampling needs a range with two different ends")
        if a.log:
            cols.append(10.0 ** (math.log10(a.lo) + u[:, j] * (math.log10(a.hi) - math.log10(a.lo))))
        else:
            cols.append(a.lo + u[:, j] * (a.hi - a.lo))
    return np.stack(cols, axis=1)
