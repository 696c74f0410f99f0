"""Enumerations and switches take only their members. Which leaves they are comes from params.py's
field metadata (unit "flag": 0 or 1; unit "enum": the integers from its lo to its hi), so a field
added there is checked without an edit here; the members' words come from the named modes and
scenarios (words.MODES, words.SCENARIOS)."""

from __future__ import annotations

import numpy as np

from swingjax.settings.words import MODES, SCENARIOS, SettingsError
from swingjax.sim.params import field_meta


def members(dotted: str) -> tuple | None:
    """The values a flag or enumeration leaf takes (None: a number of a range)."""
    group, _, leaf = dotted.partition(".")
    try:
        meta = field_meta(group, leaf)
    except (KeyError, AttributeError):
        return None
    unit = meta.get("unit")
    if unit == "flag":
        return (0.0, 1.0)
    if unit == "enum" and meta.get("lo") is not None and meta.get("hi") is not None:
        return tuple(float(v) for v in range(int(np.ceil(meta["lo"])), int(np.floor(meta["hi"])) + 1))
    return None


def member_words(dotted: str) -> dict:
    """{value: word} of a leaf a named mode or the scenarios set (corr_mode 0 -> fork), else {}."""
    for mode, (leaf, choices) in MODES.items():
        if leaf == dotted:
            return {v: w for w, v in choices.items()}
    if dotted == "scenario.path":
        return {float(v["scenario.path"]): name for name, v in SCENARIOS.items()}
    return {}


def members_text(dotted: str) -> str:
    """'0 (fork), 1 (shaped) or 2 (desired)'."""
    words = member_words(dotted)
    items = [f"{v:g}" + (f" ({words[v]})" if v in words else "") for v in members(dotted) or ()]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def check_members(dotted: str, values, where: str) -> None:
    """Refuse a value of a flag or enumeration leaf that is not one of its members (0.5 of a switch
    would run half of each and be reported as one)."""
    allowed = members(dotted)
    if allowed is None:
        return
    arr = np.ravel(np.asarray(values, dtype=np.float64))
    bad = arr[~np.isin(arr, allowed)]
    if bad.size:
        group, _, leaf = dotted.partition(".")
        kind = "a switch" if field_meta(group, leaf)["unit"] == "flag" else "an enumeration"
        raise SettingsError(f"{where}: {dotted} = {bad[0]:g}: {kind}, it takes only {members_text(dotted)}")


def check_all_members(settings: dict, where) -> None:
    """check_members for every {dotted: value}; `where` a string or {dotted: source}."""
    for dotted, value in settings.items():
        check_members(dotted, value, where.get(dotted, "parameters") if isinstance(where, dict) else where)
