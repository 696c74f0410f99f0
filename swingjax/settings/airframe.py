"""Airframe profiles: one TOML file per vehicle, everything vehicle-specific, each value with its source.
`load(name_or_path)` -> a Profile whose `settings` go under a run's own (`beneath`); a bare name is a
shipped profile of airframes/ (or ./airframes). The format, the ArduPilot parameter mapping and the
shipped profiles: docs/airframes.md.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

from swingjax import files
from swingjax.settings import ardupilot
from swingjax.settings.compose import check
from swingjax.sim.params import FlightStack, ParamError, SimParams, field_meta, out_of_range, with_values

SOURCES = ("log", "fit", "estimate", "paper", "fork", "ardupilot", "calibrated")
PLANT_GROUPS = ("airframe", "payload", "sensors", "observer", "flight")
# The observer's constants that describe the vehicle (its EKF tuning is not the vehicle's).
OBSERVER_LEAVES = ("mass_kg", "k_scale_kg", "k_offset_kg", "g_m_s2")
TOP_KEYS = {"profile", "ardupilot", *PLANT_GROUPS}
PROFILE_KEYS = {"name", "title", "notes", "base"}
LEAF_KEYS = {"value", "unit", "source", "note"}
AP_NAME = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")   # ArduPilot: at most 16 characters
SHIPPED_DIR = Path(__file__).resolve().parents[2] / "airframes"


class AirframeError(ValueError):
    """A malformed airframe profile; one line naming the file, the key and the reason."""


@dataclasses.dataclass(frozen=True)
class Profile:
    path: Path
    name: str
    title: str
    settings: dict        # {dotted SimParams leaf: value}, ready for params.with_values
    sources: dict         # {dotted leaf or PARM name: (source, note)}
    ardupilot: dict       # {PARM name: value as given}
    notes: tuple = ()     # what the PARM mapping reported (unrepresented values, roll != pitch)
    text: str = ""        # the profile's notes
    plant: dict = dataclasses.field(default_factory=dict)   # the plant tables' leaves alone (a child's base)

    def params(self, base: SimParams | None = None) -> SimParams:
        return with_values(base or SimParams(), self.settings, where=str(self.path))


def _err(path, key, reason) -> AirframeError:
    return AirframeError(f"{path}: {key}: {reason}")


def shipped() -> list[str]:
    """The names of the shipped profiles (airframes/*.toml)."""
    return sorted(q.stem for q in SHIPPED_DIR.glob("*.toml")) if SHIPPED_DIR.is_dir() else []


def resolve(name_or_path) -> Path:
    """A path as given, or a shipped profile's name (no folder, no suffix) -> its file."""
    p = Path(name_or_path)
    if p.suffix or len(p.parts) > 1 or p.exists():
        return p
    for folder in (SHIPPED_DIR, Path.cwd() / "airframes"):
        if (folder / f"{p.name}.toml").is_file():
            return folder / f"{p.name}.toml"
    raise AirframeError(f"{name_or_path}: no such airframe profile (shipped: {', '.join(shipped()) or 'none found'})")


def load(name_or_path, _children: tuple = ()) -> Profile:
    """Read and validate a profile; any bad value is an AirframeError naming file and key."""
    path = resolve(name_or_path)
    if path.resolve() in _children:
        raise _err(path, "profile.base", "profiles name each other as base (a cycle)")
    raw = files.read_toml(path, "airframe profile", AirframeError)
    extra = sorted(set(raw) - TOP_KEYS)
    if extra:
        raise _err(path, extra[0], f"unknown table (allowed: {', '.join(sorted(TOP_KEYS))})")
    head = _table(path, "profile", raw.get("profile", {}))
    bad = sorted(set(head) - PROFILE_KEYS)
    if bad:
        raise _err(path, f"profile.{bad[0]}", f"unknown key (allowed: {', '.join(sorted(PROFILE_KEYS))})")
    for k in head:
        _string(path, f"profile.{k}", head[k])
    base = _base(path, head["base"], _children + (path.resolve(),)) if "base" in head else None
    settings, sources = _plant(path, raw)
    ap_settings, ap_values, ap_sources, notes = _ardupilot(path, raw.get("ardupilot"),
                                                           base.ardupilot if base else {})
    if base is not None:
        settings = {**base.plant, **settings}
        sources = {**{k: v for k, v in base.sources.items() if k in base.plant}, **sources}
        ap_sources = {**{k: base.sources[k] for k in ap_values if k not in ap_sources}, **ap_sources}
    plant = dict(settings)
    if "airframe.mass_kg" in settings and "observer.mass_kg" not in settings:
        settings["observer.mass_kg"] = settings["airframe.mass_kg"]
        sources["observer.mass_kg"] = ("estimate", "the vehicle's mass (airframe.mass_kg)")
    merged = {**ap_settings, **settings}
    try:
        check(merged, str(path))   # ranges, and switches and enumerations only at their members
    except ParamError as e:
        raise AirframeError(f"{path}: {e}") from None
    sources.update(ap_sources)
    return Profile(path=path, name=head.get("name", path.stem), title=head.get("title", ""),
                   settings=merged, sources=sources, ardupilot=ap_values, notes=tuple(notes),
                   text=head.get("notes", ""), plant=plant)


def _base(path: Path, ref: str, children: tuple) -> Profile:
    """A profile's `base`, looked up from the profile's own folder (a relative path, or a bare name
    as <folder>/<name>.toml), then among the shipped profiles; an error names both files."""
    given = Path(ref)
    if given.suffix or len(given.parts) > 1:
        where = given if given.is_absolute() else path.parent / given
    elif (path.parent / f"{ref}.toml").is_file():
        where = path.parent / f"{ref}.toml"
    else:
        try:
            where = resolve(ref)
        except AirframeError:
            raise _err(path, "profile.base", f"{ref!r}: no such airframe profile (looked for "
                                             f"{path.parent / (ref + '.toml')} and the shipped ones: "
                                             f"{', '.join(shipped()) or 'none'})") from None
    if not where.exists():
        raise _err(path, "profile.base", f"{ref!r}: no such airframe profile ({where})")
    try:
        return load(where, children)
    except AirframeError as e:
        if str(e).startswith(f"{path}:"):   # the cycle, found in this file
            raise
        raise _err(path, f"profile.base {ref!r}", str(e)) from None


def write_profile(path, text: str) -> Profile:
    """Write a profile's TOML text atomically; returns it loaded back (what was written must load)."""
    from swingjax.files import write_atomic
    write_atomic(Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return load(path)


def settings(name_or_path) -> dict:
    """The profile as {dotted leaf: value}: the base every rollout of a study starts from."""
    return load(name_or_path).settings


def _table(path, key, value) -> dict:
    if not isinstance(value, dict):
        raise _err(path, key, f"expected a table, got {type(value).__name__}")
    return value


def _string(path, key, value) -> str:
    if not isinstance(value, str):
        raise _err(path, key, f"expected a string, got {type(value).__name__} {value!r}")
    return value


def _number(path, key, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(path, key, f"expected a number, got {type(value).__name__} {value!r}")
    return float(value)


def _source(path, key, value) -> str:
    _string(path, key, value)
    if value not in SOURCES:
        raise _err(path, key, f"{value!r}: expected one of {', '.join(SOURCES)}")
    return value


def _mapped_leaves() -> dict:
    """{dotted leaf: the ArduPilot name that sets it} for every leaf AP_TABLE maps."""
    out = {}
    for p in ardupilot.AP_TABLE:
        if p.dotted is not None and p.same_as is None:
            out.setdefault(p.dotted, p.name)
    return out


def _plant(path, raw) -> tuple[dict, dict]:
    mapped = _mapped_leaves()
    settings, sources = {}, {}
    defaults = SimParams()
    for group in PLANT_GROUPS:
        table = _table(path, group, raw.get(group, {}))
        names = {f.name for f in dataclasses.fields(getattr(defaults, group))}
        for name, leaf in table.items():
            key, dotted = f"{group}.{name}", f"{group}.{name}"
            if name not in names:
                raise _err(path, key, f"unknown leaf of {group} (see swingjax/sim/params.py)")
            if group == "observer" and name not in OBSERVER_LEAVES:
                raise _err(path, key, f"the observer's tuning is not the vehicle's; a profile sets only "
                                      f"{', '.join('observer.' + n for n in OBSERVER_LEAVES)}")
            if dotted in mapped:
                raise _err(path, key, f"set by the ArduPilot parameter {mapped[dotted]}: give it in "
                                      f"[ardupilot.params] (one mapping, ardupilot.AP_TABLE)")
            leaf = _table(path, key, leaf)
            bad = sorted(set(leaf) - LEAF_KEYS)
            if bad:
                raise _err(path, f"{key}.{bad[0]}", f"unknown key (allowed: {', '.join(sorted(LEAF_KEYS))})")
            for need in ("value", "unit", "source"):
                if need not in leaf:
                    raise _err(path, key, f"missing {need!r} (a leaf is {{ value, unit, source, note }})")
            value = _number(path, f"{key}.value", leaf["value"])
            unit = _string(path, f"{key}.unit", leaf["unit"])
            meta = field_meta(group, name)
            if unit != meta["unit"]:
                raise _err(path, f"{key}.unit", f"{unit!r}: this leaf is in {meta['unit']!r}")
            src = _source(path, f"{key}.source", leaf["source"])
            note = _string(path, f"{key}.note", leaf.get("note", ""))
            try:
                with_values(SimParams(), {dotted: value}, where=str(path))
            except ParamError as e:
                raise AirframeError(f"{path}: {key}: {e}") from None
            settings[dotted] = value
            sources[dotted] = (src, note)
    return settings, sources


def _ardupilot(path, table, inherited: dict) -> tuple[dict, dict, dict, list]:
    """The flown parameters (a base's, replaced by this file's) through the one mapping."""
    if table is None:
        table = {"params": {}}
    table = _table(path, "ardupilot", table)
    bad = sorted(set(table) - {"source", "note", "params"})
    if bad:
        raise _err(path, f"ardupilot.{bad[0]}", "unknown key (allowed: note, params, source)")
    src = _source(path, "ardupilot.source", table.get("source", "ardupilot"))
    note = _string(path, "ardupilot.note", table.get("note", ""))
    params = _table(path, "ardupilot.params", table.get("params", {}))
    values = {}
    for name, v in params.items():
        key = f"ardupilot.params.{name}"
        if not AP_NAME.match(name):
            raise _err(path, key, "not an ArduPilot parameter name (A-Z, 0-9, _; at most 16 characters)")
        if name not in ardupilot.AP_PARAMS:
            raise _err(path, key, "not in ardupilot.AP_TABLE, the parameters this model knows (a typo?)")
        value = _number(path, key, v)
        p = ardupilot.AP_PARAMS[name]
        if p.dotted is not None and not (p.zero_off and value == 0.0):
            group, _, leaf = p.dotted.partition(".")
            why = out_of_range(ardupilot.to_model(p, value), field_meta(group, leaf))
            if why:
                raise _err(path, key, f"{value:g} {p.unit} -> {p.dotted} = {ardupilot.to_model(p, value):g} is {why}")
        values[name] = value
    own = set(values)
    values = {**inherited, **values}
    if not values:
        return {}, {}, {}, []
    lo, hi = values.get("MOT_SPIN_MIN", FlightStack().spin_min), values.get("MOT_SPIN_MAX", FlightStack().spin_max)
    if lo >= hi:
        raise _err(path, "ardupilot.params.MOT_SPIN_MIN", f"{lo:g} must be below MOT_SPIN_MAX {hi:g}")
    try:
        mapped, notes = ardupilot.sim_settings(values, where=str(path))
    except ParamError as e:
        raise AirframeError(f"{path}: ardupilot.params: {e}") from None
    return mapped, values, {name: (src, note) for name in own}, notes


# ---------------------------------------------------------------------------------------------
# Writing (identify writes its result through this; ardupilot-default.toml was written with it)

def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    v = float(v)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(v)


def dumps(name: str, title: str, leaves: dict, ardupilot: dict | None = None,
          ardupilot_source: tuple = ("ardupilot", ""), notes: str = "") -> str:
    """Profile text. leaves: {dotted: (value, source, note)}; ardupilot: {PARM name: value}."""
    out = ["[profile]", f"name = {_toml_value(name)}", f"title = {_toml_value(title)}"]
    if notes:
        out.append(f"notes = {_toml_value(notes)}")
    for group in PLANT_GROUPS:
        rows = [(d.partition(".")[2], v) for d, v in leaves.items() if d.partition(".")[0] == group]
        if not rows:
            continue
        out += ["", f"[{group}]"]
        for leaf, (value, source, note) in rows:
            unit = field_meta(group, leaf)["unit"]
            out.append(f"{leaf} = {{ value = {_toml_value(value)}, unit = {_toml_value(unit)}, "
                       f"source = {_toml_value(source)}, note = {_toml_value(note)} }}")
    if ardupilot:
        out += ["", "[ardupilot]", f"source = {_toml_value(ardupilot_source[0])}",
                f"note = {_toml_value(ardupilot_source[1])}", "", "[ardupilot.params]"]
        out += [f"{k} = {_toml_value(v)}" for k, v in ardupilot.items()]
    return "\n".join(out) + "\n"


def default_leaves() -> tuple[dict, dict]:
    """Today's model as profile leaves and ArduPilot parameters (ardupilot-default.toml)."""
    kinds = {"[paper]": "paper", "[est]": "estimate", "[AP]": "ardupilot", "[cal]": "calibrated", "[fork]": "fork"}
    mapped = _mapped_leaves()
    d = SimParams()
    leaves = {}
    for group in PLANT_GROUPS:
        for f in dataclasses.fields(getattr(d, group)):
            dotted = f"{group}.{f.name}"
            if dotted in mapped or (group == "observer" and f.name not in OBSERVER_LEAVES):
                continue
            if (group == "flight" and f.name != "shaping_rate_stage") or dotted == "payload.cable_length_m":
                continue  # the damper's correction point and the cable are a study's, not the vehicle's
            src = f.metadata["source"]
            kind = next((k for pre, k in kinds.items() if src.startswith(pre)), "estimate")
            leaves[dotted] = (getattr(getattr(d, group), f.name), kind, src)
    ap = {}
    for p in ardupilot.AP_TABLE:
        if p.dotted is None or p.same_as is not None:
            continue
        group, _, leaf = p.dotted.partition(".")
        value = getattr(getattr(d, group), leaf)
        back = math.degrees(value) * 100.0 if p.scale == ardupilot._CDEG else value / p.scale
        ap[p.name] = float(f"{back:.6g}")
    return leaves, ap


def beneath(profile_settings: dict, given: dict, swept_names=()) -> dict:
    """A profile's settings under `given` (which win), less every leaf the named sweeps vary:
    the profile is the vehicle, a sweep or a flag the experiment."""
    from swingjax.settings.names import leaf_values
    swept = set()
    for name in swept_names:
        swept |= set(leaf_values(name, [1.0]))
    return {**{k: v for k, v in profile_settings.items() if k not in swept}, **given}
