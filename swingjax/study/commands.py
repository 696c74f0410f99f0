"""The study stage's commands: `run` (a study file as one sweep and its report), `regions` (region
maps of a sweep) and `tune` (k_c and Q_W for a band). Each refuses bad input before any JAX import,
runs the stage and prints its answer; cli.py only declares the flags."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from swingjax.engine.console import check_out, confirm_size, echo, fail, interrupted, say, verified_runs


def run(*, study_file: Path, seeds: Optional[int], out: Optional[Path], force: bool, resume: bool, no_traces: bool,
        report_only: bool, yes: bool, airframe: Optional[str]) -> None:
    """A study file as one batched sweep: runs.parquet, summary.csv, plots, report.md; prints its checks."""
    from swingjax.engine.spec import SweepError, same_spec, spec_paths
    from swingjax.study.study import StudyError, load as load_study

    if seeds is not None and seeds < 1:
        fail(f"--seeds {seeds}: must be a positive integer")
    if force and resume:
        fail("--force starts over and --resume finishes what is in --out; give one of them")
    if report_only and (force or resume):
        fail("--report-only computes nothing; it excludes --force and --resume")
    try:
        st = load_study(study_file, seeds=seeds, airframe=airframe)
    except StudyError as e:
        fail(str(e))
    dest = out if out is not None else Path("results") / st.name
    check_out(dest, True, "--out", folder=True)
    if report_only:
        from swingjax.engine import store
        if not store.done_chunks(dest):
            fail(f"--report-only: {dest} holds no runs ({store.TABLE} is not committed with a study's results); "
                 f"run 'swingjax run {study_file}' to compute them ({st.spec.n_rollouts} rollouts)")
    elif not resume:
        confirm_size(st.spec.n_rollouts, st.spec.duration_s, yes)
    say(f"study {st.name}: {st.title}; injection path: {', '.join(spec_paths(st.spec))}")
    from swingjax.study import runner
    from swingjax.engine import store
    try:
        if report_only:
            manifest = store.read_manifest(dest)
            if not same_spec(manifest, st.spec.to_json()):
                fail(f"--report-only: {dest} holds runs of a different spec than {study_file}")
            flags = "".join(f" {k} {v}" for k, v in (("--airframe", airframe), ("--seeds", seeds),
                                                      ("--out", out)) if v is not None)
            res = runner.write_report(st, store.load_table(dest), dest, traces=False,
                                      command=f"swingjax run {study_file}{flags} --force; this report rewritten "
                                              f"from those runs with --report-only")
        else:
            res = runner.run(st, dest, force=force, resume=resume, traces=not no_traces)
    except SweepError as e:
        fail(str(e))
    except KeyboardInterrupt:
        interrupted(dest)
    for c, (ok, detail) in res["checks"]:
        mark = "appears" if ok else ("n/a" if ok is None else "DOES NOT APPEAR")
        echo(f"  [{mark}] {c['claim']}: {detail}")
    echo(f"wrote {dest / 'report.md'}, {dest / 'summary.csv'}, " + ", ".join(str(dest / p) for p in res["plots"]))


def regions(*, sweep_dir: Path, force: bool) -> None:
    """Region maps of a sweep: helps / hurts / diverged over k_c, convergence over Q_W x L."""
    from swingjax.study.regions import RegionError, existing_outputs, write as write_maps

    if not sweep_dir.is_dir():
        fail(f"{sweep_dir}: no such sweep folder")
    existing = existing_outputs(sweep_dir)
    if existing and not force:
        fail(f"{existing[0]} exists; pass --force to overwrite the maps in {sweep_dir / 'regions'}")
    df, problems = verified_runs(sweep_dir, force)
    try:
        written = write_maps(sweep_dir, df, force=force, warnings=problems)
    except RegionError as e:
        fail(str(e))
    for p in written:
        echo(f"wrote {p}")


def tune(*, sweep_dir: Path, mass: Optional[str], length: Optional[str], margin: float, out: Optional[Path],
         force: bool) -> None:
    """k_c and Q_W for a payload-mass and cable-length band, written to DIR/tuned.toml."""
    from swingjax.study.regions import RegionError
    from swingjax.study.tune import TuneError, configuration as sweep_configuration, parse_band, tune as pick, write_tuned

    if not (0.0 < margin <= 1.0):
        fail(f"--margin {margin:g}: must be in (0, 1]")
    if not sweep_dir.is_dir():
        fail(f"{sweep_dir}: no such sweep folder")
    dest = out if out is not None else sweep_dir / "tuned.toml"
    check_out(dest, force, "--out" if out is not None else "tuned file")
    from swingjax.engine.spec import SweepError
    try:
        mb = parse_band(mass, "--mass") if mass else None
        lb = parse_band(length, "--length") if length else None
    except TuneError as e:
        fail(str(e))
    df, problems = verified_runs(sweep_dir, force)
    try:
        configuration = sweep_configuration(sweep_dir)
        result = pick(df, mb, lb, margin, kc_min=float(configuration["fixed"].get("damper.kc_min", 0.0)))
        result["configuration"] = configuration
        path = write_tuned(sweep_dir, result, dest, force=force, warnings=problems)
    except (TuneError, RegionError, SweepError) as e:
        fail(str(e))
    for k, v in result["values"].items():
        echo(f"{k} = {v:g}")
    kc = result["kc"]
    if kc.get("tuned"):
        echo(f"k_c is safe up to {kc['largest_safe_kc']:g} everywhere in {result['band']['description']} "
             f"(worst tau ratio at the pick {kc['worst_ratio']:.3g})")
    g_star = result.get("g_target", {})
    if g_star.get("tuned"):
        echo(f"gain scheduled (kc_mode 1): G* is safe up to {g_star['largest_safe_kc']:g} everywhere in "
             f"{result['band']['description']} (worst tau ratio at the pick {g_star['worst_ratio']:.3g})")
    echo(f"injection path: {configuration['injection_path']}")
    echo(f"wrote {path}; next: swingjax export --from {path} --out swing_damper.param")
