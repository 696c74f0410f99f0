"""The vehicle stage's command: `export`, an ArduPilot .param file for the onboard applet (or the
authors' OBS_ fork). Refuses bad input before writing anything; cli.py only declares the flags."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

from swingjax.study.commands import lean_boundary
from swingjax.engine.console import check_out, echo, fail


def export(*, out: Path, from_: Optional[Path], kc: Optional[float], qw: Optional[float], set_: list,
           payload_mass: Optional[float], fmt: str, target: str, force: bool, lean_feedback: Optional[Path]) -> None:
    """Write the .param file from a tuned.toml or from --kc/--qw; say how many parameters it holds."""
    from swingjax.vehicle.export import ExportError, export as write_export, export_settings

    if from_ is not None and (kc is not None or qw is not None):
        fail("--from and --kc/--qw exclude each other (change a tuned value with --set NAME=VALUE)")
    if from_ is not None and payload_mass is not None:
        fail("--payload-mass goes with --kc; a tuned.toml has its own payload band")
    if payload_mass is not None and not (math.isfinite(payload_mass) and payload_mass > 0):
        fail(f"--payload-mass {payload_mass:g} kg must be > 0")
    try:
        overrides = export_settings(set_)
    except ExportError as e:
        fail(str(e))
    if from_ is None and kc is None and "damper.kc" not in overrides:
        fail("give --from DIR/tuned.toml (written by swingjax tune) or --kc K; without either the file "
             "would switch the damper off (KC 0; --kc 0 says so)")
    if from_ is not None and not from_.is_file():
        fail(f"--from {from_}: no such file" if not from_.exists() else f"--from {from_}: not a file")
    check_out(out, force, "--out")
    boundary = lean_boundary(lean_feedback)
    try:
        if from_ is not None:
            source = from_
        else:
            source = {}
            if kc is not None:
                source["damper.kc"] = kc
            if qw is not None:
                source["observer.q_w"] = qw
        written = write_export(source, out, fmt=fmt, target=target, force=force, overrides=overrides,
                               payload_mass_kg=payload_mass, boundary=boundary,
                               provenance=[f"swingjax export ({'from ' + str(from_) if from_ else 'values'})"])
    except (ExportError, ValueError) as e:
        fail(str(e))
    echo(f"wrote {out} ({len(written)} parameters, {target} names)")
