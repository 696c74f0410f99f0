"""ArduPilot .param files: write (Mission Planner NAME,VALUE or MAVProxy NAME VALUE, a `#` header
saying where the values came from) and read back.

The vehicle stores every parameter as float32, so each value is written as the shortest decimal that
reads back as that float32; `read_param_file` returns exactly the numbers written, and writing what
was read gives the same file.
"""

from __future__ import annotations

import datetime
import re
from pathlib import Path

import swingjax
from swingjax.files import write_atomic
from swingjax.study.boundary import LeanBoundary
from swingjax.vehicle.lean_feedback import header_note
from swingjax.vehicle.parameters import (FORK_GATED_ONLY, PARAMETERS, PREFIX, TABLE_KEY, ExportError,
                                         check_name, defaults, fmt_si, format_value, target_values)

FORMATS = ("missionplanner", "mavproxy")


def render_param_file(values: dict | None, fmt: str = "missionplanner", target: str = "applet",
                      provenance=(), where: str = "values", boundary: LeanBoundary | None = None) -> str:
    """The text of a parameter file (see write_param_file)."""
    return _render(values, fmt, target, provenance, where, boundary)[0]


def _render(values, fmt, target, provenance, where, boundary):
    if fmt not in FORMATS:
        raise ExportError(f"format {fmt!r} must be one of {', '.join(FORMATS)} ({where})")
    rows = target_values(values, target, where)
    sep = "," if fmt == "missionplanner" else " "
    head = [f"swingjax {swingjax.__version__} parameter file, target {target}: "
            + ("swingjax/vehicle/onboard/swing_damper.lua "
               f"(param table key {TABLE_KEY}, prefix {PREFIX})" if target == "applet"
               else "the authors' AP_Observer fork (OBS_ parameters)"),
            f"written {datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M:%S')} UTC; "
            "values rounded to float32 as the vehicle stores them"]
    for item in provenance:
        head.extend(str(item).splitlines() or [""])
    merged = {**defaults(), **{k: float(v) for k, v in (values or {}).items()}}
    head.extend(header_note(merged, target, boundary))
    if target == "obs-fork":
        head.append(f"{', '.join(FORK_GATED_ONLY)}: only in the fork's gated version of AP_Observer, "
                    "which has no fade (it reuses the FADE_ indices); OBS_FADE_*: only in its fade "
                    "version. A vehicle reports the names it does not have.")
        missing: dict[str, list[str]] = {}  # rows the fork lacks, one line per reason
        for row in PARAMETERS:
            if row.fork_name is None and (row.fork_fixed is None or row.fork_note):
                missing.setdefault(row.fork_note, []).append(f"{row.key} = {fmt_si(merged[row.key])}")
            elif row.fork_name is not None and row.fork_note:
                head.append(f"{row.fork_name}: {row.fork_note}")
        head.extend(f"not on the fork: {', '.join(keys)} ({note})" for note, keys in missing.items())
    lines = ["# " + _printable(h) if h else "#" for h in head]
    lines += [f"{name}{sep}{format_value(v)}" for name, v, _ in rows]
    return "\n".join(lines) + "\n", rows



def _printable(text: str) -> str:
    return "".join(c if c.isprintable() else " " for c in text).rstrip()


def write_param_file(values: dict | None, path, fmt: str = "missionplanner",
                     target: str = "applet", provenance=(), force: bool = False,
                     where: str = "values", boundary: LeanBoundary | None = None) -> dict[str, float]:
    """Write an ArduPilot parameter file atomically; returns {name: value written}.

    values: SI values by dotted params.py key (see PARAMETERS); missing keys take the defaults.
    fmt: "missionplanner" (NAME,VALUE) or "mavproxy" (NAME VALUE). target: "applet" (SWNG_*)
    or "obs-fork" (OBS_*). provenance: lines written as `#` comments. An existing file is kept
    unless force.
    """
    path = Path(path)
    text, rows = _render(values, fmt, target, provenance, where, boundary)
    if path.exists() and not force:
        raise ExportError(f"{path} exists; not overwritten without force")
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8", newline="\n"))
    # what a reader gets back: the decimals written (each reads as the float32 exported)
    return {name: float(format_value(v)) for name, v, _ in rows}


_NUMBER_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def read_param_file(path) -> dict[str, float]:
    """Parse a Mission Planner (NAME,VALUE) or MAVProxy (NAME VALUE) file, in file order.

    `#` starts a comment (whole line or after the value, as pymavlink reads it); blank lines
    are skipped. Any other line that is not exactly a valid name and a finite decimal number,
    or a name given twice, is an ExportError naming the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read parameter file {path}: {e}") from None
    out: dict[str, float] = {}
    first_line: dict[str, int] = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{path}:{n}"
        tokens = [t for t in re.split(r"[,\s]+", line) if t]
        if len(tokens) != 2 or line.count(",") > 1:
            raise ExportError(f"line {raw.strip()!r} is not 'NAME,VALUE' or 'NAME VALUE' ({where})")
        name, value = tokens
        check_name(name, where)
        if not _NUMBER_RE.match(value):
            raise ExportError(f"{name} = {value!r} is not a decimal number ({where})")
        if name in out:
            raise ExportError(f"{name} is given twice (lines {first_line[name]} and {n}) ({path})")
        out[name] = float(value)
        first_line[name] = n
    return out


def values_from_file(path, target: str = "applet") -> dict[str, float]:
    """SI values by dotted key from a file written for `target` (the inverse of the export)."""
    by_name = {row.full_name(target): row for row in PARAMETERS if row.full_name(target)}
    out = {}
    for name, v in read_param_file(path).items():
        row = by_name.get(name)
        if row is None:
            continue  # other vehicle parameters in the same file
        scale = row.applet_scale if target == "applet" else row.fork_scale
        offset = 0.0 if target == "applet" else row.fork_offset
        out[row.key] = (v - offset) / scale
    return out
