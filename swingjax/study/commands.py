"""The study stage's commands: `simulate` (one rollout), `sweep` (a grid x seeds, resumable), `run` (a
study file as one sweep and its report), `regions` (region maps of a sweep) and `tune` (k_c and Q_W
for a band). Each takes the parsed flags (mode flags as their words, None = not given), refuses bad
input before any JAX import (console.fail), composes the settings (settings/, the --airframe profile
beneath), runs the engine and prints its answer; cli.py only declares the flags. The profile
(settings/airframe.py) and the lean-feedback boundary (study/boundary.py) are read lazily, where a
flag names them."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from swingjax.engine import grid
from swingjax.sim.versions import DEFAULT_IMPL   # stdlib only
from swingjax.engine.console import (check_out, check_seed, confirm_size, dumps, echo, fail, interrupted, modes,
                                     note, say, verified_runs)


SAMPLE_N = 64   # points --sample random|sobol draws without --n


def airframe_settings(airframe: str) -> dict:
    """The settings of an --airframe profile (a .toml file or a shipped name)."""
    from swingjax.settings.airframe import AirframeError, settings
    try:
        return settings(airframe)
    except AirframeError as e:
        fail(f"--airframe {e}")


def compose(airframe: Optional[str] = None, ground: Optional[str] = None, **kwargs):
    """settings.compose on the --ground (default: settings/ground.py's), with the --airframe profile,
    else the ground's, beneath; notes go to stderr."""
    from swingjax.settings import SettingsError, compose as compose_settings
    from swingjax.settings.ground import DEFAULT, ground as find_ground
    try:
        base = find_ground(ground, "--ground")
    except SettingsError as e:
        fail(str(e))
    base_name = DEFAULT if ground is None else ground
    if airframe is not None:
        name, where = airframe, f"--airframe {airframe}"
    else:
        name, where = base.airframe, f"the ground {base_name}'s airframe ({base.airframe})"
    profile = None if name is None else (airframe_settings(name), where)
    composed = compose_settings(profile=profile, ground=(base, f"the ground {base_name}"), **kwargs)
    for n in composed.notes:
        note(n)
    return composed


def lean_boundary(folder: Optional[Path]):
    """The |G| up to which the model damps, from a lean_feedback study's folder (default the committed one)."""
    from swingjax.study.boundary import BoundaryError, read_boundary
    try:
        return read_boundary(folder)
    except BoundaryError as e:
        fail(f"--lean-feedback {e}" if folder is not None else str(e))


def simulate(*, length: float, mass, vehicle_mass, airframe, duration: float, kc: float, qw: float, w_init_hz,
             freq_mode: str, inject, corr_mode, control_on: float, kick, scenario, ground, vibration, seed: int,
             out: Optional[Path], plot: Optional[Path], force: bool, as_json: bool, lean_feedback,
             impl: str = DEFAULT_IMPL) -> None:
    """One rollout on the ground's scenario (or --scenario): its swing frequency, decay and EKF figures."""
    from swingjax.engine.spec import injection_path, path_text
    from swingjax.settings import Given, SettingsError, check

    check_out(out, force, "--out", suffix=".parquet")
    check_out(plot, force, "--plot", suffix=".png")
    check_seed(seed)
    from swingjax.engine.console import check_impl
    check_impl(impl)
    boundary = lean_boundary(lean_feedback)
    flags = [("length", length, "--length"), ("mass", mass, "--mass"), ("vehicle_mass", vehicle_mass, "--vehicle-mass"),
             ("scenario.control_on_s", control_on, "--control-on"), ("scenario.kick_force_n", kick, "--kick"),
             ("kc", kc, "--kc"), ("qw", qw, "--qw"), ("w_init", w_init_hz, "--w-init-hz"),
             ("vibration", vibration, "--vibration")]
    try:
        composed = compose(given=[Given(*f) for f in flags if f[1] is not None], duration=(duration, "--duration"),
                           modes=modes(freq_mode=freq_mode, inject=inject, corr_mode=corr_mode), airframe=airframe,
                           scenario=None if scenario is None else (scenario, f"--scenario {scenario}"), ground=ground)
        if not (0.0 <= control_on < composed.duration_s):
            fail(f"--control-on {control_on:g} s must lie inside the run (0..{duration:g})")
        params = check(composed.fixed, composed.sources)
    except SettingsError as e:
        fail(str(e))
    path = injection_path(composed.fixed)
    if not as_json:
        say(f"simulating {duration:g} s: L = {length:g} m, m_L = {float(params.payload.mass_kg):g} kg, k_c = {kc:g} "
            f"on the {path} path (a first run compiles, ~20-60 s on a CPU; later ones load "
            f"it from the compile cache) ...")
    from swingjax.engine import simulation
    trace, figures = simulation.run_one(params, seed, impl)
    if out is not None:
        simulation.write_trace(trace, out)
    if plot is not None:
        from swingjax.study import plots
        plots.rollout(trace, figures, params, plot)
    if as_json:
        echo(dumps({**figures, "injection_path": path, "impl": impl}))
    else:
        echo(f"injection path                     {path_text(path)}")
        echo(f"MJX implementation                 {impl}")
        echo(simulation.format_figures(figures, boundary.damps_up_to, boundary.source))
        for path in (out, plot):
            if path is not None:
                echo(f"wrote {path}")


def sweep(*, param: list, seeds: int, scenario, out: Path, resume: bool, force: bool, sample: str, n, duration,
          window, freq_mode, inject, corr_mode, set_: list, chunk, cluster, workers, cpus_per_task, gpus_per_task,
          as_json: bool, yes: bool, airframe, ground, impl: str = DEFAULT_IMPL) -> None:
    """A grid x seeds as one batched jit-once run, resumable; prints the per-condition summary."""
    from swingjax.engine.spec import make_spec, path_text, spec_paths
    from swingjax.settings import Given

    if not param:
        fail(f"--param: give at least one parameter to sweep; valid names: {grid.valid_names()}")
    if chunk is not None and chunk < 1:
        fail(f"--chunk {chunk}: must be a positive integer")
    from swingjax.engine.spec import BATCH_MAX
    if chunk is not None and chunk > BATCH_MAX:
        fail(f"--chunk {chunk}: more than the {BATCH_MAX} rollouts one call may batch")
    if force and resume:
        fail("--force starts over and --resume finishes what is in --out; give one of them")
    if n is not None and sample == "grid":
        fail(f"--n {n} draws points for --sample random|sobol; a grid runs every point (--sample grid)")
    if cluster is None and (workers is not None or cpus_per_task is not None or gpus_per_task is not None):
        fail("--workers, --cpus-per-task and --gpus-per-task need --cluster ray[://ADDRESS]")
    from swingjax.engine.console import check_impl
    check_impl(impl)
    check_out(out, True, "--out", folder=True)
    try:
        axes = [grid.parse_axis(t) for t in param]
        composed = compose(
            given=[Given(*grid.split_setting(t), f"--set {t}") for t in set_],
            modes=modes(freq_mode=freq_mode, inject=inject, corr_mode=corr_mode),
            scenario=None if scenario is None else (scenario, f"--scenario {scenario}"),
            duration=None if duration is None else (duration, "--duration"),
            swept=[(a.name, a.values) for a in axes], swept_where={a.name: f"--param {a.spec}" for a in axes},
            airframe=airframe, ground=ground)
        if window is None:
            window = grid.SCENARIO_WINDOW_S.get(composed.scenario)
        spec = make_spec(axes, seeds=seeds, fixed=composed.fixed, duration_s=composed.duration_s, window_s=window,
                         sample=sample, n=SAMPLE_N if n is None else n, where="sweep", impl=impl)
    except ValueError as e:
        fail(str(e))
    paths = spec_paths(spec)
    if cluster is None and not resume:
        confirm_size(spec.n_rollouts, spec.duration_s, yes)
    from swingjax.engine import store
    from swingjax.engine.sweep import SweepError, run as run_sweep
    from swingjax.study.report import screen
    say(f"injection path: {'; '.join(path_text(p) for p in paths)}")
    try:
        if cluster is None:
            df = run_sweep(spec, out, resume=resume, force=force, chunk_size=chunk)
        else:
            from swingjax.engine.cluster import parse_cluster, run_ray
            df = run_ray(spec, out, resume=resume, force=force, chunk_size=chunk,
                         address=parse_cluster(cluster), num_workers=workers,
                         cpus_per_task=cpus_per_task, gpus_per_task=gpus_per_task)
    except SweepError as e:
        fail(str(e))
    except KeyboardInterrupt:
        interrupted(out)
    table = screen(df, list(spec.names))
    if as_json:
        for row in table.to_dict(orient="records"):
            echo(dumps({**row, **({"injection_path": paths[0]} if len(paths) == 1 else {})}))
    else:
        import pandas as pd
        echo(f"injection path: {', '.join(paths)}")
        with pd.option_context("display.max_rows", 60, "display.width", 160):
            echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        echo(f"wrote {out / store.TABLE} ({len(df)} rollouts); maps: swingjax regions {out}; "
             f"constants: swingjax tune {out}")


def run(*, study_file: Path, seeds: Optional[int], out: Optional[Path], force: bool, resume: bool, no_traces: bool,
        report_only: bool, yes: bool, airframe: Optional[str], impl: str = DEFAULT_IMPL) -> None:
    """A study file as one batched sweep: runs.parquet, summary.csv, plots, report.md; prints its checks."""
    from swingjax.engine.spec import NO_MIX, SweepError, manifest_impl, same_spec, spec_paths
    from swingjax.study.study import StudyError, load as load_study

    if seeds is not None and seeds < 1:
        fail(f"--seeds {seeds}: must be a positive integer")
    if force and resume:
        fail("--force starts over and --resume finishes what is in --out; give one of them")
    if report_only and (force or resume):
        fail("--report-only computes nothing; it excludes --force and --resume")
    from swingjax.engine.console import check_impl
    check_impl(impl)
    try:
        st = load_study(study_file, seeds=seeds, airframe=airframe)
    except StudyError as e:
        fail(str(e))
    import dataclasses
    st = dataclasses.replace(st, spec=dataclasses.replace(st.spec, impl=impl))   # the command's, as --seeds is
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
            if manifest_impl(manifest) != st.spec.impl:
                fail(f"--report-only: {dest} holds runs computed with --impl {manifest_impl(manifest)}, this run "
                     f"asks for --impl {st.spec.impl}; {NO_MIX}")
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
    from swingjax.study.maps import existing_outputs, write as write_maps
    from swingjax.study.regions import RegionError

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
