"""The flight-data stage's commands: `validate` (model vs flight), `identify` (an airframe profile
from logs), `episodes` (MoCap swing episodes) and `replay` (the observer on a log's accelerometer).
Each refuses bad input before any JAX import, runs the stage and prints its answer; cli.py only
declares the flags. Identify writes its profile with settings/airframe.py (imported lazily)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Optional

from swingjax.console import dumps, echo, fail, note, say
from swingjax.engine.console import check_out
from swingjax.sim.params import field_meta


def csv_records(folder: Path) -> list:
    """A folder's MoCap records: its *.csv but MANIFEST.csv."""
    return sorted(q for q in folder.glob("*.csv") if q.name != "MANIFEST.csv")


def bin_logs(folder: Path) -> list:
    return sorted(q for q in folder.iterdir() if q.suffix.lower() == ".bin")


KINDS = {"csv": ("record", "a MoCap .csv record", csv_records), "bin": ("log", "a DataFlash .BIN log", bin_logs)}


def flight_files(given: list, kinds: tuple, flag: str = "") -> dict:
    """{kind: paths} of the MoCap records ("csv") and DataFlash logs ("bin") that `given` names or
    its folders hold, each once (a duplicate is said); a missing path, a file of another kind or
    nothing at all is a one-line refusal naming `flag` and the path."""
    from swingjax.flightdata.inputs import distinct
    where = f"{flag} " if flag else ""
    found = {k: [] for k in kinds}
    for p in given:
        if p.is_dir():
            for k in kinds:
                found[k] += KINDS[k][2](p)
        elif not p.is_file():
            fail(f"{where}{p}: no such file or folder")
        elif p.suffix.lower().lstrip(".") in kinds:
            found[p.suffix.lower().lstrip(".")].append(p)
        else:
            fail(f"{where}{p}: expected {' or '.join(KINDS[k][1] for k in kinds)}")
    if given and not any(found.values()):
        fail(f"{where}{given[0]}: no {' or '.join(KINDS[k][1].split(' ', 1)[1] for k in kinds)} in it")
    for k in kinds:
        found[k], notes = distinct(found[k], KINDS[k][0])
        for n in notes:
            note(n)
    return found


def payload_ok(mass_kg: float) -> bool:
    """Inside params.py's range of payload.mass_kg (open below)."""
    meta = field_meta("payload", "mass_kg")
    return math.isfinite(mass_kg) and meta["lo"] < mass_kg <= meta["hi"]


def payload_range() -> str:
    meta = field_meta("payload", "mass_kg")
    return f"({meta['lo']:g}, {meta['hi']:g}]"


def episodes(*, records: list, window: float, plot: Optional[Path], force: bool, as_json: bool) -> None:
    """Per pump-and-release of each MoCap record the simulator's figures, then summaries by length and k_c."""
    from swingjax.flightdata import FlightDataError

    if not (math.isfinite(window) and 5.0 <= window <= 120.0):
        fail(f"--window {window:g} s must be between 5 and 120")
    check_out(plot, True, "--plot", folder=True)
    from swingjax.flightdata.episodes import (analyse, format_file, format_kc_summary, format_summary,
                                              summary_by_kc, summary_by_length, to_jsonable)
    from swingjax.flightdata.mocap import read_mocap
    from swingjax.flightdata.inputs import distinct, nothing_measurable, staged

    records, notes = distinct(records, "record")
    for n in notes:
        note(n)
    results, recs = [], []
    try:
        for path in records:
            rec = read_mocap(path)
            recs.append(rec)
            results.append(analyse(rec, window_s=window))
    except FlightDataError as e:
        fail(str(e))
    rows = [r for res in results for r in res["episodes"] if "tau_s" in r]
    if not rows:
        fail(str(nothing_measurable("episodes", [f"{q}: {res['note'] or 'no measurable swing episode'}"
                                                 for q, res in zip(records, results)], "a pumped and released swing")))
    summary = summary_by_length(rows, window_s=window)
    by_kc = summary_by_kc(rows)
    written = []
    if plot is not None:
        jobs = [(rec, res, r, plot / f"{Path(r['file']).stem}_release_{r['release_s']:.0f}s.png")
                for rec, res in zip(recs, results) for r in res["episodes"] if "tau_s" in r]
        existing = [str(p) for *_, p in jobs if p.exists()]
        if existing and not force:
            fail(f"--plot {existing[0]} exists; pass --force to overwrite it")
        from swingjax.study import plots
        with staged(plot) as tmp:   # every PNG, or none
            for rec, res, r, p in jobs:
                hv = res["hovers"][r["hover"]]
                s, e = int(round(hv.start_s * rec.rate_hz)), int(round(hv.end_s * rec.rate_hz)) + 1
                plots.swing_episode(rec.t_s[s:e], rec.vehicle[s:e], rec.payload[s:e], r, tmp / p.name,
                                    valid=rec.valid[s:e], pump_start_s=r["pump_start_s"], title=r["file"])
                written.append(p)
    if as_json:
        echo(dumps(to_jsonable({"files": results, "summary": summary, "by_kc": by_kc})))
    else:
        for res in results:
            echo(format_file(res))
            echo("")
        echo(format_summary(summary))
        if by_kc:
            echo(format_kc_summary(by_kc))
        for p in written:
            echo(f"wrote {p}")


def replay(*, log: Path, set_: list, every: float, plot: Optional[Path], force: bool, as_json: bool) -> None:
    """This project's observer on a log's own accelerometer: its frequency over time and convergence."""
    from swingjax.sim.params import ParamError
    from swingjax.flightdata import FlightDataError

    check_out(plot, force, "--plot", suffix=".png")
    if not (math.isfinite(every) and every > 0.0):
        fail(f"--every {every:g} s must be > 0")
    try:
        from swingjax.flightdata.replay import format_replay, observer_settings, replay_file
        settings = observer_settings(set_)
        out = replay_file(log, settings, every_s=every)
    except (FlightDataError, ParamError) as e:
        fail(str(e))
    figs = out["figures"]
    if figs["window"] is None:   # nothing to set the observer against: a refusal, no --plot (issue 28)
        fail(f"{log}: nothing measurable: no airborne hover in this log (CTUN); replay needs one")
    if plot is not None:
        from swingjax.study import plots
        plots.replay(out["traces"], figs, plot)
    if as_json:
        echo(dumps(figs))
    else:
        for n in figs.get("notes", []):
            note(n)
        echo(format_replay(figs))
        if plot is not None:
            echo(f"wrote {plot}")


def on_device(kind: Optional[str]):
    """The context a command's rollouts run in: `--device` (engine/devices.py, as bench chooses),
    refused in one line where JAX sees no such device; None keeps JAX's default device."""
    from swingjax.engine import devices
    try:
        return devices.on(kind)
    except devices.DeviceError as e:
        fail(str(e))


def validate(*, records: list, params_from: Optional[Path], mass: float, out: Path, force: bool, as_json: bool,
             airframe: Optional[str], observer: str, set_: list, seeds: int, mass_sweep: str, batch: int,
             device: Optional[str] = None) -> None:
    """Model vs flight: each real swing episode and hover simulated as flown, the figures side by side."""
    import time

    from swingjax.study.commands import airframe_settings

    files = flight_files(records, ("csv", "bin"))
    mocap, dataflash = files["csv"], files["bin"]
    from swingjax.flightdata.inputs import moved, staged
    if params_from is not None and not params_from.is_file():
        fail(f"--params-from {params_from}: no such file")
    if not payload_ok(mass):
        fail(f"--mass {mass:g} kg must be in {payload_range()}")
    check_out(out, True, "--out", folder=True)
    from swingjax.flightdata import damped as damped_flights
    from swingjax.settings import SettingsError
    from swingjax.settings.names import fixed_settings

    try:
        sweep = tuple(float(x) for x in mass_sweep.split(",") if x.strip())
    except ValueError:
        fail(f"--mass-sweep {mass_sweep}: expected masses in kg, comma separated")
    for m in sweep:
        if not payload_ok(m):
            fail(f"--mass-sweep {m:g} kg must be in {payload_range()}")
    if observer not in damped_flights.OBSERVERS:
        fail(f"--observer {observer}: expected one of {', '.join(damped_flights.OBSERVERS)}")
    if not 1 <= seeds <= 1000:
        fail(f"--seeds {seeds}: expected 1 to 1000")
    if not 1 <= batch <= 100_000:
        fail(f"--batch {batch}: expected 1 to 100000")
    try:
        extra = fixed_settings(set_)
    except SettingsError as e:
        fail(str(e))
    setup = damped_flights.Setup(observer=observer, settings=extra, masses_kg=(mass, *sweep), seeds=seeds, batch=batch)
    from swingjax.flightdata import validation_report

    existing = [out / f for f in validation_report.FILES + validation_report.DAMPED_FILES if (out / f).exists()]
    if existing and not force:
        fail(f"--out {existing[0]} exists; pass --force to overwrite it")
    from swingjax.sim.params import ParamError
    from swingjax.flightdata import FlightDataError
    from swingjax.flightdata.validate import run as run_validation

    progress = (lambda s: None) if as_json else say
    where = on_device(device)
    t0 = time.perf_counter()
    try:
        with where:
            result = run_validation(list(mocap), list(dataflash), params_log=params_from, mass_kg=mass,
                                    progress=progress, airframe=None if airframe is None else airframe_settings(airframe),
                                    airframe_name=airframe, damped_setup=setup)
    except (FlightDataError, ParamError) as e:
        fail(str(e))
    command = "swingjax validate " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "swingjax validate"
    with staged(out) as tmp:   # every file of the report, or none (issue 28)
        written = moved(validation_report.write(result, tmp, command, time.perf_counter() - t0), tmp, out)
    if as_json:
        echo(dumps(result["summary"].to_dict("records") + result["damped_summary"].to_dict("records")))
        return
    for name in result["gain_sets"] if len(result["summary"]) else []:
        gaps = validation_report.gaps(result["summary"], name)
        band = validation_report.RATIO_BAND
        echo(f"{name} gains: {len(gaps)} figure(s) outside x{band[0]:.2f}-x{band[1]:g} "
             f"(angles {validation_report.ANGLE_BAND_DEG:g} deg) of the flights" + (":" if gaps else ""))
        for g in gaps:
            echo(f"  {g}")
    if len(result["damped_summary"]):
        echo(validation_report.damped_lines(result))
    for p in written:
        echo(f"wrote {p}")


def identify(*, logs: list, out: Path, base: str, params_from: Optional[Path], payload_kg: Optional[float], fit: str,
             mocap: list, name: Optional[str], force: bool, device: Optional[str] = None) -> None:
    """An airframe profile from flight logs; prints the fit quality per figure."""
    check_out(out, force, "--out", suffix=".toml")
    mocap_paths = flight_files(mocap, ("csv",), "--mocap")["csv"]
    if payload_kg is not None and not payload_ok(payload_kg):
        fail(f"--payload-kg {payload_kg:g} must be in {payload_range()}")
    paths = flight_files(logs, ("bin",))["bin"]
    if params_from is not None and not params_from.is_file():
        fail(f"--params-from {params_from}: no such file")
    parts = [s.strip() for s in fit.split(",") if s.strip()]
    from swingjax.settings.airframe import AirframeError, load as load_profile, write_profile
    from swingjax.sim.params import ParamError
    from swingjax.flightdata import FlightDataError
    from swingjax.flightdata.identify import PARTS, identify as identify_airframe, profile_text
    bad = [s for s in parts if s not in PARTS]
    if bad or not parts:
        fail(f"--fit {fit!r}: expected some of {', '.join(PARTS)}")
    try:
        base_profile = load_profile(base)
    except AirframeError as e:
        fail(f"--base {e}")
    where = on_device(device)
    try:
        with where:
            result = identify_airframe(paths, base_profile, params_from=params_from, payload_kg=payload_kg,
                                       parts=parts, progress=say, mocap_paths=mocap_paths)
    except (FlightDataError, ParamError) as e:
        fail(str(e))
    title = f"identified by swingjax identify from {len(paths)} logs ({', '.join(parts)})"
    text = profile_text(result, name or out.stem, title, base_profile,
                        notes=f"swingjax identify {' '.join(str(p) for p in logs)} --fit {','.join(parts)}"
                        + "".join(f" --mocap {p}" for p in mocap))
    write_profile(out, text)
    for line in result.lines:
        echo(line)
    echo(f"wrote {out}")
