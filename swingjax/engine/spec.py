"""What a sweep runs: `make_spec(axes, seeds, fixed, ...)` -> a SweepSpec, validated before anything
compiles (no JAX: the command line checks a whole sweep in milliseconds; sweep.py runs it), and the
injection path it simulates (PATHS: applet, fork, shaped, desired), which every report, table and
parameter file names. The paths and the run-time estimate: docs/engine.md.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json

import numpy as np

from swingjax.engine import grid
from swingjax.settings.compose import check_points
from swingjax.settings.names import DURATION_RANGE_S  # noqa: F401  (re-exported)
from swingjax.settings.paths import (  # noqa: F401  (re-exported: the paths' one home is settings)
    DEFAULT_PATH_SETTINGS, PATH_SETTINGS, PATHS, TARGET_PATH, injection_path, path_text, scenario_name,
    with_default_path)
from swingjax.sim.params import PHYSICS_HZ, SimParams, with_values
from swingjax.sim.versions import IMPLS

SCHEMA = 1
# MJX's implementation of every sweep before sweep.json recorded one (issue 27): a manifest without
# "impl" reads as it, and spec_hash leaves it out, so the hashes those sweeps' tuned.toml and .param
# files name still hold.
OLD_IMPL = "jax"


class SweepError(ValueError):
    """A sweep that cannot run as asked (bad spec, manifest mismatch); one line."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    axes: tuple                    # grid.Axis, in the order given
    points: tuple                  # tuple of tuples: (n_points, n_axes) in user units
    seeds: int = 8
    fixed: tuple = ()              # ((dotted, value), ...) applied to every rollout
    duration_s: float = 30.0
    window_s: float = grid.WINDOW_S
    sample: str = "grid"
    impl: str = OLD_IMPL           # MJX's implementation (versions.IMPLS); a part of one never joins the other's

    @property
    def names(self) -> tuple:
        return tuple(a.name for a in self.axes)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_rollouts(self) -> int:
        return self.n_points * self.seeds

    def to_json(self) -> dict:
        """The manifest's spec. A full grid's points follow from its axes and are not written
        (a 1000 x 1000 grid would be 54 MB of JSON); drawn or explicit points are."""
        out = {"schema": SCHEMA, "names": list(self.names),
               "axes": [{"name": a.name, "values": list(a.values), "log": a.log, "spec": a.spec}
                        for a in self.axes],
               "points": [list(p) for p in self.points], "seeds": self.seeds,
               "fixed": [[k, v] for k, v in self.fixed], "duration_s": self.duration_s,
               "window_s": self.window_s, "sample": self.sample, "impl": self.impl}
        if self.sample == "grid":
            del out["points"]
        return out


def make_spec(axes: list, seeds: int = 8, fixed: dict | None = None, duration_s: float = 30.0,
              window_s: float | None = None, sample: str = "grid", n: int = 0, sample_seed: int = 0,
              where: str = "sweep", points=None, impl: str = OLD_IMPL) -> SweepSpec:
    """Validate everything a sweep needs, before any compile. `points` (n, len(axes)) replaces the
    grid with explicit conditions (a study's variants)."""
    if impl not in IMPLS:
        raise SweepError(f"{where}: --impl {impl!r}: expected one of {', '.join(IMPLS)}")
    if seeds < 1:
        raise SweepError(f"{where}: --seeds {seeds}: must be a positive integer")
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise SweepError(f"{where}: parameter {next(x for x in names if names.count(x) > 1)!r} given twice")
    fixed = dict(fixed or {})
    for a in axes:
        for dotted in grid.leaf_values(a.name, a.values):
            if dotted in fixed:
                raise SweepError(f"{where}: {dotted} is both swept ({a.name}) and fixed")
    if fixed.get("scenario.duration_s", duration_s) != duration_s:
        raise SweepError(f"{where}: scenario.duration_s = {fixed['scenario.duration_s']:g} is fixed, but the "
                         f"duration is {duration_s:g} s; give one")
    fixed["scenario.duration_s"] = float(duration_s)
    if sample == "grid" and points is None:
        grid.check_size(axes, where)   # before anything is built
    base = base_params(tuple(fixed.items()), where)
    sc = base.scenario
    if window_s is None:
        window_s = min(grid.WINDOW_S, float(sc.duration_s) - float(sc.control_on_s))
    if not (0.0 < window_s <= float(sc.duration_s) - float(sc.control_on_s) + 1e-9):
        raise SweepError(f"{where}: window {window_s:g} s must fit between control ON "
                         f"({float(sc.control_on_s):g} s) and the end of the run ({float(sc.duration_s):g} s)")
    if points is not None:
        pts, sample = np.asarray(points, dtype=np.float64).reshape(-1, len(axes)), "points"
        check_points(names, pts, fixed, where)
    else:
        pts = grid.full_grid(axes) if sample == "grid" else grid.sampled(axes, sample, n, sample_seed)
    return SweepSpec(tuple(axes), tuple(tuple(float(v) for v in p) for p in pts), int(seeds),
                     tuple(sorted(fixed.items())), float(duration_s), float(window_s), sample, impl)


@functools.lru_cache(maxsize=16)
def base_params(fixed: tuple, where: str = "sweep") -> SimParams:
    return with_values(SimParams(), dict(fixed), where=where)


# ---------------------------------------------------------------- injection paths

def spec_paths(spec: SweepSpec) -> list[str]:
    """The injection paths a sweep simulates, in order (several when it sweeps inject_accel,
    corr_mode or varies them by variant)."""
    fixed = dict(spec.fixed)
    names = spec.names
    if "inject_accel" not in names and "corr_mode" not in names:
        return [injection_path(fixed)]
    pts = np.asarray(spec.points, dtype=np.float64).reshape(spec.n_points, len(names))
    out = []
    for p in pts:
        settings = dict(fixed)
        for j, name in enumerate(names):
            settings.update({k: float(v[0]) for k, v in grid.leaf_values(name, [p[j]]).items()})
        path = injection_path(settings)
        if path not in out:
            out.append(path)
    return out


# ---------------------------------------------------------------- identity and size

def spec_from_manifest(manifest: dict, where: str = "sweep.json") -> SweepSpec:
    """The SweepSpec a manifest (DIR/sweep.json) describes."""
    try:
        axes = tuple(grid.Axis(a["name"], tuple(float(v) for v in a["values"]), bool(a.get("log", False)),
                               str(a.get("spec", ""))) for a in manifest["axes"])
        sample = str(manifest.get("sample", "grid"))
        if "points" in manifest:
            pts = manifest["points"]
        elif sample == "grid":
            pts = grid.full_grid(list(axes)).tolist()
        else:
            raise KeyError("points")
        spec = SweepSpec(axes, tuple(tuple(float(v) for v in p) for p in pts), int(manifest["seeds"]),
                         tuple((str(k), float(v)) for k, v in manifest["fixed"]), float(manifest["duration_s"]),
                         float(manifest["window_s"]), sample, manifest_impl(manifest))
    except (KeyError, TypeError, ValueError) as e:
        raise SweepError(f"{where}: not a sweep manifest of this swingjax ({e!r} missing or malformed)") from None
    if spec.impl not in IMPLS:
        raise SweepError(f"{where}: impl {spec.impl!r}: expected one of {', '.join(IMPLS)}")
    return spec


def manifest_impl(manifest: dict) -> str:
    """MJX's implementation a sweep.json (or a part's metadata) records; OLD_IMPL where it predates the key."""
    return manifest.get("impl", OLD_IMPL)


def manifest_value(manifest: dict, key: str):
    """What a manifest records for a spec key, reading a key newer than the manifest as its old value."""
    return manifest_impl(manifest) if key == "impl" else manifest.get(key)


# Why rows of the two implementations never share a table: the figures agree only to 3.4e-5
# (docs/reference.md, issue 27), and a map of mixed rows could not say which one it shows.
NO_MIX = "one table never mixes MJX's implementations"


def differing_key(manifest: dict, spec_json: dict) -> str | None:
    """The first spec key a run's manifest records otherwise (None: the same spec); compared as
    JSON, so a profile's NaN ("fit the curve") equals itself."""
    return next((k for k, v in spec_json.items()
                 if json.dumps(manifest_value(manifest, k), sort_keys=True) != json.dumps(v, sort_keys=True)), None)


def same_spec(manifest: dict, spec_json: dict) -> bool:
    """A run's manifest records this spec."""
    return differing_key(manifest, spec_json) is None


def spec_hash(manifest: dict) -> str:
    """A short SHA-256 of a sweep's spec as its manifest (DIR/sweep.json) holds it, so a tuned.toml
    and a .param file name the exact sweep they came from. Chunking and a grid's written-out
    points (older manifests) do not change it, nor does OLD_IMPL, so a jax sweep hashes as it did
    before sweep.json named the implementation."""
    spec = {k: v for k, v in manifest.items() if k not in ("chunk_size", "spec_sha256")}
    if spec.get("sample") == "grid":
        spec.pop("points", None)
    if spec.get("impl") == OLD_IMPL:
        spec.pop("impl")
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# Closed-loop rollout-steps per second, the lower benchmark figures so that the estimate errs long
# (docs/engine.md, spec.py).
STEPS_PER_S = {"cpu": 1.2e5, "gpu": 1.7e7}
# Larger runs need --yes: an hour of compute is not started by a typo.
CONFIRM_ABOVE_S = 3600.0
# The most rollouts one call may batch (--chunk, bench --batch): 8 GPUs at the 131072 of one H100's
# throughput plateau (DESIGN.md); beyond it nothing runs faster and the batch's arrays alone are
# allocated before any device could refuse them (99999999999 asked for 745 GiB).
BATCH_MAX = 8 * 131072


def estimate_s(n_rollouts: int, duration_s: float, platform: str) -> float:
    """Seconds a sweep of n rollouts of duration_s takes on `platform` ("cpu" or "gpu"; any other
    accelerator counts as a GPU), compile excluded."""
    rate = STEPS_PER_S["cpu" if platform == "cpu" else "gpu"]
    return n_rollouts * duration_s * PHYSICS_HZ / rate


def duration_text(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.0f} days"
