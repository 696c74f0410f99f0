"""DIR/tuned.toml: written by hand (the standard library has no TOML writer), read with tomllib.

    write_tuned(DIR, result, warnings=...)     # tune's result, sealed with the hash of its own content
    doc, problems = read_tuned(path)           # what export reads; problems: why it is not as tune wrote it

The file's last table, [provenance], holds the SHA-256 of everything above it, so a hand edit (a
k_c changed, [configuration] deleted, a key added) shows; [configuration] holds the spec hash of
the sweep it was tuned from (configuration.spec_sha256). Warnings of a tune run with --force (runs
that failed their provenance check) are kept in [source] warnings and travel into the .param file.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from pathlib import Path

import numpy as np

import swingjax
from swingjax.files import OutputError
from swingjax.engine.spec import scenario_name, spec_from_manifest, spec_hash, spec_paths
from swingjax.engine.store import MANIFEST, read_manifest
from swingjax.files import write_atomic

PROVENANCE = "provenance"
TOP_KEYS = {"values", "kc", "g_target", "qw", "band", "source", "configuration", PROVENANCE}
PROVENANCE_KEYS = {"content_sha256", "note"}


def _py(value):
    """numpy scalars -> Python scalars, for the dict and the TOML."""
    if isinstance(value, np.generic):
        return value.item()
    return value


def _clean(obj):
    """Drop None (TOML has no null), turn tuples into lists and numpy scalars into Python ones."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return _py(obj)


# ------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_value(value) -> str:
    value = _py(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to TOML")


def _toml_table(prefix: str, table: dict, lines: list[str]) -> None:
    scalars = {k: v for k, v in table.items() if not isinstance(v, dict) and v is not None}
    if prefix and (scalars or not any(isinstance(v, dict) for v in table.values())):
        lines += ["", f"[{prefix}]"]
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in scalars.items()]
    for key, sub in table.items():
        if isinstance(sub, dict):
            _toml_table(f"{prefix}.{_toml_key(key)}" if prefix else _toml_key(key), sub, lines)


def to_toml(result: dict) -> str:
    lines = ["# swingjax tune: constants picked from a sweep for a payload-mass / cable-length band.",
             "# [values] holds the tuned constants; the other tables say how and from what."]
    _toml_table("", _clean(result), lines)
    return "\n".join(lines) + "\n"


def write_tuned(run_dir, result: dict, path=None, force: bool = False, warnings=()) -> Path:
    """Write the tuned constants (default DIR/tuned.toml) atomically, sealed (`seal`); the sweep's
    folder is recorded as source.run_dir, `warnings` (a tune forced past a provenance check) as
    source.warnings. An existing file is kept unless force."""
    run_dir = Path(run_dir)
    source = {**result.get("source", {}), "run_dir": str(run_dir.resolve())}
    if warnings:
        source["warnings"] = [f"WARNING (tuned with --force): {w}" for w in warnings]
    result = {**result, "source": source}
    path = Path(path) if path is not None else run_dir / "tuned.toml"
    if path.exists() and not force:
        raise OutputError(f"{path} exists; pass --force to overwrite it")
    text = seal(to_toml(result))
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return path


def _content_hash(body: str) -> str:
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:16]


def seal(text: str) -> str:
    """`text` with a last [provenance] table holding the hash of everything above it."""
    body = text if text.endswith("\n") else text + "\n"
    return (body + f"\n[{PROVENANCE}]\n" + f'content_sha256 = "{_content_hash(body)}"\n'
            + 'note = "the SHA-256 of everything above [provenance]: swingjax export refuses the file once it is edited"\n')


def read_tuned(path) -> tuple[dict, bytes, list]:
    """(the document, its bytes, problems): one line for every way it is not what swingjax tune
    wrote (no or a wrong content hash, unknown keys, [values] that are not the picks, a recorded
    warning, a configuration that no sweep runs). Raises ValueError when it is no TOML at all."""
    path = Path(path)
    raw = path.read_bytes()
    text = raw.decode("utf-8")
    doc = tomllib.loads(text)
    problems = []
    marker = f"\n[{PROVENANCE}]\n"
    recorded = doc.get(PROVENANCE, {}).get("content_sha256") if isinstance(doc.get(PROVENANCE), dict) else None
    if recorded is None or marker not in text:
        problems.append(f"{path} carries no content hash (written by hand or by a swingjax tune before "
                        f"provenance); run swingjax tune again")
    else:
        got = _content_hash(text[: text.rindex(marker)])
        if got != recorded:
            problems.append(f"{path} was edited after swingjax tune wrote it (its content hashes to {got}, "
                            f"it records {recorded}); run swingjax tune again")
    extra = sorted(set(doc) - TOP_KEYS)
    if extra:
        problems.append(f"{path}: unknown table or key {extra[0]!r} (a tuned.toml has {', '.join(sorted(TOP_KEYS))})")
    if isinstance(doc.get(PROVENANCE), dict) and set(doc[PROVENANCE]) - PROVENANCE_KEYS:
        problems.append(f"{path}: unknown key provenance.{sorted(set(doc[PROVENANCE]) - PROVENANCE_KEYS)[0]}")
    problems += _picks(path, doc) + _configuration(path, doc.get("configuration"))
    src = doc.get("source") if isinstance(doc.get("source"), dict) else {}
    problems += [f"{path}: {w}" for w in src.get("warnings", []) if isinstance(w, str)]
    return doc, raw, problems


def _picks(path, doc) -> list:
    """[values] must be the constants the [kc] / [g_target] / [qw] tables say were picked."""
    values = doc.get("values") if isinstance(doc.get("values"), dict) else {}
    out = []
    for name in ("kc", "g_target", "qw"):
        part = doc.get(name) if isinstance(doc.get(name), dict) else {}
        if name not in values or not part.get("tuned"):
            continue
        v, picked = values[name], part.get("value")
        if not isinstance(v, (int, float)) or not isinstance(picked, (int, float)) or v != picked:
            out.append(f"{path}: values.{name} = {v!r} is not the {name} tune picked ({name}.value = {picked!r})")
        safe = part.get("largest_safe_kc")
        if name != "qw" and isinstance(v, (int, float)) and isinstance(safe, (int, float)) and v > safe:
            out.append(f"{path}: values.{name} = {v:g} is beyond the {safe:g} the sweep found safe")
    return out


def _configuration(path, conf) -> list:
    """A [configuration] that no sweep runs (seeds -4, a duration of 1e9 s, a switch at 0.5)."""
    if not isinstance(conf, dict):
        return []
    from swingjax.settings import SettingsError, check
    from swingjax.settings.names import DURATION_RANGE_S
    out = []
    seeds = conf.get("seeds")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        out.append(f"{path}: configuration.seeds = {seeds!r} is not a positive number of seeds")
    duration = conf.get("duration_s")
    lo, hi = DURATION_RANGE_S
    if duration is not None and not (isinstance(duration, (int, float)) and lo <= duration <= hi):
        out.append(f"{path}: configuration.duration_s = {duration!r} is not between {lo:g} and {hi:g} s")
    fixed = conf.get("fixed", {})
    if isinstance(fixed, dict) and all(isinstance(v, (int, float)) for v in fixed.values()):
        try:
            check({k: float(v) for k, v in fixed.items()}, f"{path}: configuration.fixed")
        except (SettingsError, ValueError) as e:
            out.append(str(e))
    return out


_SPEC_KEYS = {"schema", "names", "axes", "points", "seeds", "fixed", "duration_s", "window_s", "sample",
              "impl", "chunk_size"}


def configuration(run_dir) -> dict:
    """Everything the sweep in DIR ran with, from DIR/sweep.json, for tuned.toml's [configuration]
    table: what `export` writes (every fixed setting it has a parameter for) and checks (the
    injection path), and what it names in the file's header (the rest, the spec's hash)."""
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    spec = spec_from_manifest(manifest, str(run_dir / MANIFEST))
    fixed = dict(spec.fixed)
    paths = spec_paths(spec)
    out = {"swingjax_version": swingjax.__version__,
           "spec_sha256": spec_hash(manifest),
           "injection_path": paths[0] if len(paths) == 1 else ", ".join(paths),
           "paths": paths,
           "scenario": scenario_name(fixed),
           "duration_s": spec.duration_s, "window_s": spec.window_s, "seeds": spec.seeds,
           "sample": spec.sample, "impl": spec.impl, "n_rollouts": spec.n_rollouts,
           "defaults": "every setting not in [configuration.fixed] or swept: params.py's default",
           "fixed": {k: v for k, v in sorted(fixed.items())},
           "swept": {a.name: list(a.values) for a in spec.axes}}
    # Anything else the manifest records (an airframe profile, say) travels as it is.
    for key, value in manifest.items():
        if key not in _SPEC_KEYS and key not in out and isinstance(value, (str, int, float, list, dict)):
            out[key] = value
    return out
