"""The applet's parameter section, generated from the parameter table: the `@Param` blocks and
`param:add_param` bindings of swingjax/vehicle/onboard/swing_damper.lua, kept between marker
comments. `sync_applet_docs()` rewrites them; a test checks they are in sync."""

from __future__ import annotations

from pathlib import Path

from swingjax.files import write_atomic
from swingjax.vehicle.parameters import PARAMETERS, PREFIX, TABLE_KEY, ExportError, as_float32, format_value, target_range, target_unit

APPLET_PATH = Path(__file__).resolve().parent / "onboard" / "swing_damper.lua"
DOCS_BEGIN = "-- BEGIN GENERATED PARAMETERS (swingjax.vehicle.applet_docs.sync_applet_docs; do not edit by hand)"
DOCS_END = "-- END GENERATED PARAMETERS"


def generate_param_docs() -> str:
    """The applet's parameter section: the table, `@Param` blocks and `add_param` bindings.

    Each binding passes the documented range to the applet, which refuses to inject anything
    while a parameter is outside it.
    """
    n = len(PARAMETERS)
    lines = [
        DOCS_BEGIN,
        f"local PARAM_TABLE_KEY = {TABLE_KEY}",
        f'local PARAM_TABLE_PREFIX = "{PREFIX}"',
        f'assert(param:add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, {n}), "could not add param table")',
        "",
        "-- P.NAME: the Parameter object; P_RANGE.NAME: {lo, hi, lo_open} of its documented range",
        "local P = {}",
        "local P_RANGE = {}",
        "local function bind_add_param(name, idx, default_value, lo, hi, lo_open)",
        "    assert(param:add_param(PARAM_TABLE_KEY, idx, name, default_value),",
        "           string.format(\"could not add param %s\", PARAM_TABLE_PREFIX .. name))",
        "    P_RANGE[name] = {lo, hi, lo_open}",
        "    return Parameter(PARAM_TABLE_PREFIX .. name)",
        "end",
    ]
    for row in sorted(PARAMETERS, key=lambda r: r.index):
        lo, hi, lo_open = target_range(row, "applet")
        meta = row.meta()
        unit_text = target_unit(row, "applet")
        desc = row.description
        if not row.applet_units and unit_text:
            desc += f" Unit: {unit_text}."
        desc += f" Default from {meta.get('source')}." if meta.get("source") else ""
        lines += ["", "--[[", f"  // @Param: {PREFIX}{row.name}",
                  f"  // @DisplayName: {row.display}",
                  f"  // @Description: {desc}"]
        if row.values is not None:
            lines.append("  // @Values: " + ",".join(f"{v}:{label}" for v, label in row.values))
        else:
            lines.append(f"  // @Range: {format_value(lo)} {format_value(hi)}")
        if row.applet_units:
            lines.append(f"  // @Units: {row.applet_units}")
        lines += [f"  // @User: {row.user}", "--]]"]
        default = as_float32(row.to_target(row.default_si(), "applet"))
        lines.append(f'P.{row.name} = bind_add_param("{row.name}", {row.index}, '
                     f'{format_value(default)}, {format_value(lo)}, {format_value(hi)}, '
                     f'{"true" if lo_open else "false"})')
    lines.append(DOCS_END)
    return "\n".join(lines) + "\n"


def _split_applet(text: str, path: Path) -> tuple[str, str, str]:
    begin = text.find(DOCS_BEGIN)
    end = text.find(DOCS_END)
    if begin < 0 or end < begin:
        raise ExportError(f"{path} has no generated-parameter markers ({DOCS_BEGIN!r} ... {DOCS_END!r})")
    end_of_block = text.index("\n", end) + 1
    return text[:begin], text[begin:end_of_block], text[end_of_block:]


def applet_docs_in_sync(path=APPLET_PATH) -> bool:
    path = Path(path)
    _, block, _ = _split_applet(path.read_text(encoding="utf-8"), path)
    return block == generate_param_docs()


def sync_applet_docs(path=APPLET_PATH) -> bool:
    """Rewrite the generated parameter section of the applet; True if the file changed."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    head, block, tail = _split_applet(text, path)
    new = head + generate_param_docs() + tail
    if new == text:
        return False
    write_atomic(path, lambda tmp: Path(tmp).write_text(new, encoding="utf-8", newline="\n"))
    return True
