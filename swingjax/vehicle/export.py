"""The command line's export: a tuned.toml (or values typed on the command line) -> an ArduPilot
.param file, refused (unless forced) where swingjax cannot vouch for it: another injection path than
the simulated one, a k_c outside what the sweep found safe, a setting other than the simulated one,
or a given k_c past the model's lean-feedback boundary."""

from __future__ import annotations

import hashlib
import math
import os
import tomllib
from pathlib import Path

import numpy as np

from swingjax.engine import grid
from swingjax.engine.spec import TARGET_PATH, path_text
from swingjax.settings import check_members
from swingjax.sim.params import SimParams
from swingjax.study.boundary import LeanBoundary, other_vehicle
from swingjax.vehicle.lean_feedback import lean_feedback_per_kg
from swingjax.vehicle.param_file import write_param_file
from swingjax.vehicle.parameters import BY_KEY, ExportError, defaults, fmt_si, target_values

THRUST_MODEL_KEYS = ("observer.k_scale_kg", "observer.k_offset_kg")


def export_settings(items: list[str]) -> dict:
    """--set NAME=VALUE for export: a sweepable name, group.field, or applet.NAME (vehicle-only rows)
    -> {dotted: SI value}."""
    out, rest = {}, []
    for text in items:
        name, eq, value = text.partition("=")
        if name.strip().startswith("applet."):
            key = name.strip()
            if key not in BY_KEY:
                raise ExportError(f"--set {text}: {key!r} is not an exported setting; applet ones: "
                                  + ", ".join(k for k in BY_KEY if k.startswith("applet.")))
            try:
                out[key] = float(value)
            except ValueError:
                raise ExportError(f"--set {text}: {value!r} is not a number") from None
        else:
            rest.append(text)
    try:
        out.update(grid.fixed_settings(rest))
    except grid.GridError as e:
        raise ExportError(str(e)) from None
    return out


def export(source, out, fmt: str = "missionplanner", target: str = "applet",
           force: bool = False, provenance=(), overrides: dict | None = None,
           payload_mass_kg: float | None = None, boundary: LeanBoundary | None = None) -> dict[str, float]:
    """Write `out` from a tuned TOML file (DIR/tuned.toml: `from_tuned`) or from a dict of SI values
    by dotted key (`given_values`). `overrides` (dotted key: SI value, the CLI's --set) go on top.
    `boundary` (study.boundary.read_boundary) is what given values are checked against, and what the
    header's lean-feedback line compares with; given values need it.

    Both refuse (ExportError) what swingjax cannot vouch for: a target whose injection path the
    sweep did not simulate, a k_c outside what it found safe, a setting other than the one
    simulated; for given values, a k_c whose lean feedback at `payload_mass_kg` is past the
    model's damping boundary. With `force` the file is written anyway, and each such warning
    goes into its header (force also overwrites an existing `out`).
    """
    overrides = dict(overrides or {})
    if isinstance(source, (str, os.PathLike)):
        values, prov, warnings, where, simulated = from_tuned(source, target, overrides)
        boundary, note = _boundary_of_this_vehicle(simulated, boundary)
        prov = prov + note
    else:
        values = {**dict(source), **overrides}
        target_values(values, target, "values")  # ranges first: the lean-feedback check loads JAX
        prov, warnings = given_values(values, target, payload_mass_kg, boundary)
        where = "values"
    if warnings and not force:
        raise ExportError(f"{warnings[0]}; pass --force to write it anyway (with the warning in the header)")
    prov = prov + [f"WARNING (written with --force): {w}" for w in warnings] + list(provenance)
    return write_param_file(values, out, fmt, target, prov, force, where, boundary)


def _boundary_of_this_vehicle(simulated: dict, boundary: LeanBoundary | None) -> tuple[LeanBoundary | None, list]:
    """The boundary, if the lean_feedback study behind it flew the tuned sweep's vehicle (`simulated`:
    the sweep's fixed settings; empty where the tuned.toml does not record them); else None and a
    header line saying whose it was: a boundary is the vehicle's own (its plant and loops)."""
    if boundary is None or not simulated:
        return boundary, []
    differs = other_vehicle(boundary, simulated)
    if differs is None:
        return boundary, []
    return None, [f"no lean-feedback boundary of this vehicle: {boundary.source} was found on another "
                  f"({differs}); run studies/lean_feedback.toml on this one (--airframe) and pass its folder "
                  f"with --lean-feedback"]


def _read_tuned(path: Path) -> tuple[dict, bytes, list]:
    """(document, bytes, provenance problems) of a tuned.toml (study.tuned_file.read_tuned)."""
    from swingjax.study.tuned_file import read_tuned
    try:
        doc, raw, problems = read_tuned(path)
    except IsADirectoryError:
        raise ExportError(f"--from {path}: is a folder; give DIR/tuned.toml") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ExportError(f"cannot read tuned values from {path}: {e}") from None
    if not isinstance(doc.get("values"), dict) or not doc["values"]:
        raise ExportError(f"{path} has no [values] table of tuned constants")
    return doc, raw, problems


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-12)


def _numbers(table, what: str, where: str) -> dict:
    if not isinstance(table, dict):
        raise ExportError(f"{what} is not a table ({where})")
    for k, v in table.items():
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) if not isinstance(v, list) else \
            all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok:
            raise ExportError(f"{what}.{k} = {v!r} is not a number ({where})")
    return table


def _table(doc: dict, key: str) -> dict:
    return doc[key] if isinstance(doc.get(key), dict) else {}


def _num(table: dict, key: str) -> str:
    """A tuned.toml figure as the header prints it ("?" where the file lacks it)."""
    value = table.get(key, "?")
    return f"{value:.4g}" if isinstance(value, (int, float)) else str(value)


def _gain_line(part: dict, sym: str, what: str, safe_means: str) -> str:
    """The header line of a tuned gain (k_c or G*): the pick, its safe region and margin."""
    return (f"{sym} {_num(part, 'value')}{what}: safe{safe_means} up to {sym} {_num(part, 'largest_safe_kc')} "
            f"everywhere in the band; picked within {_num(part, 'margin')} x that = {_num(part, 'kc_limit')}; "
            f"worst tau ratio {_num(part, 'worst_ratio')}")


def from_tuned(path, target: str, overrides: dict) -> tuple[dict, list, list, str, dict]:
    """(SI values, header lines, warnings, where, the sweep's fixed settings) for a tuned.toml: its
    tuned constants on top of every fixed setting of the sweep that is a vehicle parameter, so the
    file holds exactly the configuration that was simulated; the rest of the configuration, the
    spec's hash and the safe region go into the header."""
    path = Path(path)
    where = str(path)
    doc, raw, problems = _read_tuned(path)
    tuned = tuned_values(doc["values"], where)
    conf = doc.get("configuration")
    warnings: list[str] = list(problems)
    prov = [f"tuned constants from {path} (sha256 {hashlib.sha256(raw).hexdigest()[:16]})"]
    if isinstance(conf, dict):
        fixed = {str(k): float(v) for k, v in _numbers(conf.get("fixed", {}), "configuration.fixed", where).items()}
        swept = _numbers(conf.get("swept", {}), "configuration.swept", where)
        paths = [str(p) for p in conf.get("paths", [])]
        prov.append(f"sweep {conf.get('spec_sha256', '?')} (spec sha256) in "
                    f"{doc.get('source', {}).get('run_dir', '?')}: {conf.get('n_rollouts', '?')} rollouts, "
                    f"scenario {conf.get('scenario', '?')}, {conf.get('duration_s', '?')} s, window "
                    f"{conf.get('window_s', '?')} s, {conf.get('seeds', '?')} seeds, swingjax "
                    f"{conf.get('swingjax_version', '?')}")
    else:
        warnings.append(f"{path} has no [configuration] table (written by an older swingjax tune), so the "
                        f"settings the sweep ran with are unknown and every untuned parameter is a default; "
                        f"run swingjax tune again")
        fixed, swept, paths = {}, {}, []
    flown = TARGET_PATH[target]
    if paths:
        prov.append("injection path simulated: " + "; ".join(path_text(p) for p in paths)
                    + f"; this file's target ({target}) flies {flown}")
        if flown not in paths:
            other = next((t for t, p in TARGET_PATH.items() if p in paths), None)
            warnings.append(f"target {target} flies the {flown} path, but the sweep simulated "
                            f"{', '.join(paths)}; a k_c means something else on another path (the fork's "
                            f"per-loop injection acts about 29 times as strongly, against the correction at rest)"
                            + (f": export with --target {other}" if other else
                               f": sweep with the {flown} path ({'--inject accel' if flown == 'applet' else '--inject attitude --corr-mode fork'})"))
    band = _table(doc, "band")
    if band.get("description"):
        prov.append(f"band: {band['description']}")
    src = doc.get("source", {})
    if isinstance(src, dict):
        prov += [f"source.{k} = {v}" for k, v in src.items() if not isinstance(v, dict)]
    kc_part, gt_part, qw_part = (_table(doc, key) for key in ("kc", "g_target", "qw"))
    if kc_part.get("tuned"):
        prov.append(_gain_line(kc_part, "k_c", "", " (helps or neutral, no diverged seed)"))
    if gt_part.get("tuned"):
        prov.append(_gain_line(gt_part, "G*", " (g_target, gain scheduled: KC_MODE 1)", ""))
    if qw_part.get("tuned"):
        prov.append(f"Q_W {_num(qw_part, 'value')}: worst convergence rate "
                    f"{_num(qw_part, 'worst_convergence_rate')}, worst median time "
                    f"{_num(qw_part, 'worst_median_convergence_time_s')} s (judged on {qw_part.get('judged_on', '?')})")
    # What the sweep simulated, by dotted key: fixed settings, and each swept name's values.
    swept_dotted: dict[str, tuple[str, list]] = {}
    for name, vals in swept.items():
        if name in grid.SWEEPABLE:
            for dotted, arr in grid.leaf_values(name, vals).items():
                swept_dotted[dotted] = (name, [float(x) for x in np.ravel(arr)])
    # NaN thrust-model constants mean "the simulated airframe's own fitted thrust line"
    # (sensors.thrust_model), which has no number a file could carry: the vehicle needs its own.
    fitted = sorted(k for k in THRUST_MODEL_KEYS if k in fixed and math.isnan(fixed[k]))
    if fitted:
        prov.append(f"simulated with the airframe's own fitted thrust line ({', '.join(fitted)} = nan); "
                    f"this file carries the defaults: set THR_SCALE / THR_OFS from your vehicle's thrust test")
    values = {k: v for k, v in fixed.items() if k in BY_KEY and k not in fitted}
    values.update(tuned)
    for dotted, (name, options) in swept_dotted.items():
        if dotted in BY_KEY and dotted not in tuned and dotted not in overrides:
            raise ExportError(f"{name} was swept ({', '.join(f'{v / grid.SWEEPABLE[name].scale:g}' for v in options)}) "
                              f"and is not a tuned constant: choose one of those with --set {name}=VALUE ({where})")
    sim_only = {k: v for k, v in fixed.items() if k not in BY_KEY}
    if sim_only:
        prov.append("simulated with (not vehicle parameters): "
                    + ", ".join(f"{k} = {fmt_si(v)}" for k, v in sim_only.items()))
    if swept:
        prov.append("swept: " + "; ".join(f"{k} = {', '.join(f'{x:g}' for x in v)}" for k, v in swept.items()))
    defaults_si = defaults()
    base = SimParams()
    for dotted, v in overrides.items():
        if dotted.startswith("applet."):
            prov.append(f"set on export: {dotted} = {fmt_si(v)} (a vehicle-only setting)")
        elif (dotted, True) in (("damper.kc", bool(kc_part.get("tuned"))),
                                ("damper.g_target", bool(gt_part.get("tuned")))):
            part, sym = (kc_part, "k_c") if dotted == "damper.kc" else (gt_part, "G*")
            safe = float(part.get("largest_safe_kc", 0.0))
            if not (0.0 <= v <= safe * (1 + 1e-9)):
                warnings.append(f"{sym} = {v:g} (--set) is outside the region the sweep found safe for "
                                f"{band.get('description', 'the band')}: 0 <= {sym} <= {safe:g}")
            elif v > float(part.get("kc_limit", safe)) * (1 + 1e-9):
                prov.append(f"set on export: {sym} = {v:g}, inside the safe region but beyond the "
                            f"{_num(part, 'margin')} margin ({sym} <= {_num(part, 'kc_limit')})")
        elif dotted in swept_dotted:
            name, options = swept_dotted[dotted]
            if not any(_close(v, o) for o in options):
                warnings.append(f"--set {name}: {v / grid.SWEEPABLE[name].scale:g} is not one of the swept values "
                                f"({', '.join(f'{o / grid.SWEEPABLE[name].scale:g}' for o in options)})")
        else:
            group, _, leaf = dotted.partition(".")
            simulated = fixed.get(dotted, defaults_si.get(dotted, getattr(getattr(base, group, None), leaf, math.nan)))
            if not _close(float(v), float(simulated)):
                warnings.append(f"--set {dotted} = {fmt_si(v)} differs from the {fmt_si(float(simulated))} the "
                                f"sweep simulated")
        if dotted.startswith("applet.") or dotted in BY_KEY:
            values[dotted] = float(v)
        else:
            raise ExportError(f"{dotted!r} is not an exported parameter (--set); exported: {', '.join(BY_KEY)}")
        if not dotted.startswith("applet."):
            prov.append(f"set on export: {dotted} = {fmt_si(v)}")
    return values, prov, warnings, where, fixed


def given_values(values: dict, target: str, payload_mass_kg: float | None,
                 boundary: LeanBoundary) -> tuple[list, list]:
    """(header lines, warnings) for values typed on the command line: nothing simulated them, so the
    one check is the lean feedback of k_c at the payload mass against the model's boundary."""
    if boundary is None:
        raise TypeError("given values are checked against a lean-feedback boundary: pass boundary=read_boundary()")
    prov = ["values given on the command line, not tuned by a sweep: nothing here simulated them"]
    up_to = boundary.damps_up_to
    merged = {**defaults(), **{k: float(v) for k, v in values.items() if k in BY_KEY}}
    kc = merged["damper.kc"]
    warnings = []
    if kc > 0.0 and math.isfinite(kc):
        m = float(SimParams().payload.mass_kg if payload_mass_kg is None else payload_mass_kg)
        g = lean_feedback_per_kg(merged, target) * m
        if abs(g) > up_to:
            warnings.append(f"k_c = {kc:g} with a {m:g} kg payload{' (the default; give yours with --payload-mass)' if payload_mass_kg is None else ''} "
                            f"is a lean feedback G = {g:.3g} on the {TARGET_PATH[target]} path, past the "
                            f"|G| ~ {up_to:.2g} up to which swingjax's model damps ({boundary.source}; far past it "
                            f"the simulated vehicle flips); tune k_c with swingjax sweep and swingjax tune")
    if merged["damper.kc_mode"] >= 0.5 and merged["damper.g_target"] > up_to:
        warnings.append(f"G* = {merged['damper.g_target']:g} (g_target, KC_MODE 1) is past the |G| ~ "
                        f"{up_to:.2g} up to which swingjax's model damps ({boundary.source}); tune it with "
                        f"swingjax sweep --set kc_mode=1 --param g_target and swingjax tune")
    return prov, warnings


def tuned_values(raw: dict, where: str) -> dict[str, float]:
    """{sweep name (swingjax.engine.grid) or dotted key: value} -> {exported dotted key: SI value}."""
    out = {}
    for key, value in raw.items():
        if isinstance(value, dict):  # a dotted key written as a TOML sub-table
            out.update(tuned_values({f"{key}.{k}": v for k, v in value.items()}, where))
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ExportError(f"{key} = {value!r} is not a number ({where})")
        if key in BY_KEY:
            check_members(key, float(value), f"{where}: values.{key}")
            out[key] = float(value)
            continue
        sweep = grid.SWEEPABLE.get(key)
        targets = [k for k in ((sweep.dotted, *sweep.also) if sweep else ()) if k in BY_KEY]
        if not targets:
            raise ExportError(f"{key!r} is not an exported parameter ({where}); exported: "
                              f"{', '.join(BY_KEY)}")
        for dotted in targets:
            check_members(dotted, float(value) * sweep.scale, f"{where}: values.{key}")
            out[dotted] = float(value) * sweep.scale
    return out
