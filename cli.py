"""swingjax command line: thin; parses flags, calls the package, prints, sets exit codes."""

from __future__ import annotations

import math
import os
import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from swingjax.engine import grid          # the sweep names, modes and scenarios (no JAX)
from swingjax.engine.spec import SweepSpec
from swingjax.sim.params import SimParams, field_meta   # every default (no JAX)

# rich_markup_mode=None: plain help text; rich markup would eat the units ("[m]", "[kg]", "[s]").
app = typer.Typer(add_completion=False, no_args_is_help=False, pretty_exceptions_enable=False,
                  rich_markup_mode=None,
                  help="Parameter studies of an EKF payload-swing damper for ArduPilot multirotors. "
                       "Compiled simulations are kept in ~/.cache/swingjax/jax (JAX's persistent "
                       "compilation cache): SWINGJAX_COMPILE_CACHE=DIR moves it, SWINGJAX_COMPILE_CACHE=off "
                       "switches it off. Exit codes: 0 done, 1 the system refused to read or write a file "
                       "(permission, a full disk), 2 bad input (a path wrong as given included: no such "
                       "file, an output that exists without --force), 130 interrupted.")

EXIT_BAD_INPUT = 2   # bad input: a flag, a file's content, an output that would be overwritten
EXIT_IO = 1          # the system refused: a file that cannot be read or written, a full disk
EXIT_INTERRUPTED = 130
# Commands that load the simulator: their install is checked before they start (sim/versions.py).
SIMULATES = {"simulate", "sweep", "run", "validate", "identify", "bench"}


DEFAULT = SimParams()


def _choice(name: str, values) -> type:
    """A command-line choice of names the package defines (members spelt with _ for -)."""
    return Enum(name, [(v.replace("-", "_"), v) for v in values], type=str)


FreqMode = _choice("FreqMode", grid.MODES["freq_mode"][1])
Inject = _choice("Inject", grid.MODES["inject"][1])
CorrMode = _choice("CorrMode", grid.MODES["corr_mode"][1])
Scenario = _choice("Scenario", grid.SCENARIOS)
Sample = _choice("Sample", grid.SAMPLES)


def _default(name: str) -> float:
    """SimParams()' value of a sweep name (in the unit the user types) or a dotted leaf."""
    if name in grid.SWEEPABLE:
        return float(grid.user_value(name, DEFAULT))
    group, _, leaf = name.partition(".")
    return float(getattr(getattr(DEFAULT, group), leaf))


def _unit(name: str) -> str:
    """The unit of a sweep name (grid.SWEEPABLE) or a dotted leaf (params.py)."""
    return grid.SWEEPABLE[name].unit if name in grid.SWEEPABLE else field_meta(*name.split("."))["unit"]


def _mode_default(mode: str) -> str:
    """The named mode SimParams() runs (freq_mode: online)."""
    dotted, choices = grid.MODES[mode]
    return next(c for c, v in choices.items() if v == _default(dotted))


def fail(message: str) -> None:
    typer.echo(f"swingjax: error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


def _check_out(path: Optional[Path], force: bool, what: str, suffix: Optional[str] = None,
               folder: bool = False) -> None:
    """Refuse an output that cannot be written, or exists without --force, before any compute."""
    from swingjax.engine.files import OutputError, check_writable
    if path is None:
        return
    try:
        check_writable(path, what, force=force, folder=folder, suffix=suffix)
    except OutputError as e:
        fail(str(e))


def _json(value) -> str:
    """Standard JSON (NaN and infinities as null)."""
    from swingjax.engine.files import dumps
    return dumps(value)


INJECT_HELP = ("where the correction enters: accel = the Lua applet's acceleration offset (the default; "
               "what --target applet flies), attitude = the attitude target (see --corr-mode)")
CORR_MODE_HELP = ("attitude injection (implies --inject attitude): fork = multiplied into the target every "
                  "400 Hz loop, the authors' fork (what --target obs-fork flies); shaped = after input shaping; "
                  "desired = before input shaping")


def _modes(**flags) -> list:
    """(mode, choice, flag text) of the mode flags given (grid.MODES' words)."""
    return [(mode, v.value, f"--{mode.replace('_', '-')} {v.value}") for mode, v in flags.items() if v is not None]


def _compose(airframe: Optional[str] = None, **kwargs):
    """settings.compose with the --airframe profile beneath; notes go to stderr."""
    from swingjax.settings import compose
    profile = None if airframe is None else (_airframe_settings(airframe), f"--airframe {airframe}")
    composed = compose(profile=profile, **kwargs)
    for note in composed.notes:
        typer.echo(f"note: {note}", err=True)
    return composed


SEED_MAX = 2 ** 32 - 1   # the seed of a rollout is a uint32 (sweep.py, jax.random.PRNGKey)


def _check_seed(seed: int) -> None:
    if not 0 <= seed <= SEED_MAX:
        fail(f"--seed {seed}: must be an integer from 0 to {SEED_MAX}")


def _confirm_size(n_rollouts: int, duration_s: float, yes: bool) -> None:
    """Refuse a run estimated at over spec.CONFIRM_ABOVE_S unless --yes; say how long it would take."""
    from swingjax.engine import spec
    import jax  # the arguments are checked; the estimate needs the device kind
    devices = jax.local_devices()
    platform = devices[0].platform
    seconds = spec.estimate_s(n_rollouts, duration_s, platform) / len(devices)
    if seconds > spec.CONFIRM_ABOVE_S and not yes:
        fail(f"{n_rollouts} rollouts of {duration_s:g} s take about {spec.duration_text(seconds)} on "
             f"{len(devices)} {platform} device(s) (estimated at {spec.STEPS_PER_S['cpu' if platform == 'cpu' else 'gpu']:.2g} "
             f"rollout-steps/s each, compile excluded), more than the {spec.duration_text(spec.CONFIRM_ABOVE_S)} "
             f"a run may take without --yes; pass --yes to run it")
    if seconds > 60:
        typer.echo(f"estimated run time: about {spec.duration_text(seconds)} on {len(devices)} {platform} "
                   f"device(s), compile excluded", err=True)


LEAN_FEEDBACK_HELP = ("a lean_feedback study's results folder (its summary.csv: swingjax run "
                      "studies/lean_feedback.toml) that gives the |G| up to which the model damps; "
                      "default the committed results/lean_feedback")


def _lean_boundary(folder: Optional[Path]):
    from swingjax.vehicle.lean_feedback import BoundaryError, read_boundary
    try:
        return read_boundary(folder)
    except BoundaryError as e:
        fail(f"--lean-feedback {e}" if folder is not None else str(e))


def _airframe_help() -> str:
    from swingjax.vehicle.airframe import shipped
    return f"airframe profile: a .toml file or a shipped name (airframes/: {', '.join(shipped())}); default today's model"


AIRFRAME_HELP = _airframe_help()


@app.command()
def simulate(
    length: float = typer.Option(_default("length"), help=f"cable length L [{_unit('length')}]"),
    mass: Optional[float] = typer.Option(None, help=f"payload mass m_L [{_unit('mass')}] (default: the airframe's, "
                                         f"{_default('mass'):g})"),
    vehicle_mass: Optional[float] = typer.Option(None, help=f"vehicle mass m_Q [{_unit('vehicle_mass')}] (default: "
                                                 f"the airframe's, {_default('vehicle_mass'):g})"),
    airframe: Optional[str] = typer.Option(None, help=AIRFRAME_HELP),
    duration: float = typer.Option(_default("scenario.duration_s"),
                                   help=f"simulated time [{_unit('scenario.duration_s')}]"),
    kc: float = typer.Option(_default("kc"), help=f"damper gain k_c [{_unit('kc')}]: correction angle per m/s^2 of "
                             "estimated swing acceleration; 0 = passive"),
    qw: float = typer.Option(_default("qw"), help=f"observer process noise Q_W of omega [{_unit('qw')} per step]"),
    w_init_hz: Optional[float] = typer.Option(None, help=f"initial (or frozen) EKF frequency [{_unit('w_init')}] "
                                              f"(default W_INIT, {_default('observer.w_init_rad_s'):g} rad/s = "
                                              f"{_default('w_init'):.3g} Hz)"),
    freq_mode: FreqMode = typer.Option(FreqMode(_mode_default("freq_mode")), help="EKF frequency estimated or frozen"),
    inject: Optional[Inject] = typer.Option(None, help=INJECT_HELP),
    corr_mode: Optional[CorrMode] = typer.Option(None, help=CORR_MODE_HELP),
    control_on: float = typer.Option(_default("scenario.control_on_s"),
                                     help=f"time the correction is switched on [{_unit('scenario.control_on_s')}]"),
    kick: float = typer.Option(_default("scenario.kick_force_n"),
                               help=f"excitation force pulse on the payload [{_unit('scenario.kick_force_n')}]"),
    vibration: float = typer.Option(None, help=f"vibration level [{_unit('vibration')} RMS]; default calibrated "
                                    f"({_default('vibration'):g})"),
    seed: int = typer.Option(0, help="random seed (noise, tone phases)"),
    out: Optional[Path] = typer.Option(None, help="write the 100 Hz trace to this .parquet"),
    plot: Optional[Path] = typer.Option(None, help="write a plot of the run to this .png"),
    force: bool = typer.Option(False, help="overwrite existing output files"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as one JSON object"),
    lean_feedback: Optional[Path] = typer.Option(None, help=LEAN_FEEDBACK_HELP),
):
    """Simulate one hover-and-kick rollout; print swing frequency, decay and EKF figures.

    The correction enters as the Lua applet's acceleration offset unless --inject attitude or
    --corr-mode choose the fork's (or another) attitude injection."""
    from swingjax.engine.spec import injection_path, path_text
    from swingjax.settings import Given, SettingsError, check

    _check_out(out, force, "--out", suffix=".parquet")
    _check_out(plot, force, "--plot", suffix=".png")
    _check_seed(seed)
    boundary = _lean_boundary(lean_feedback)
    flags = [("length", length, "--length"), ("mass", mass, "--mass"), ("vehicle_mass", vehicle_mass, "--vehicle-mass"),
             ("scenario.control_on_s", control_on, "--control-on"), ("scenario.kick_force_n", kick, "--kick"),
             ("kc", kc, "--kc"), ("qw", qw, "--qw"), ("w_init", w_init_hz, "--w-init-hz"),
             ("vibration", vibration, "--vibration")]
    try:
        composed = _compose(given=[Given(*f) for f in flags if f[1] is not None], duration=(duration, "--duration"),
                            modes=_modes(freq_mode=freq_mode, inject=inject, corr_mode=corr_mode), airframe=airframe)
        if not (0.0 <= control_on < composed.duration_s):
            fail(f"--control-on {control_on:g} s must lie inside the run (0..{duration:g})")
        params = check(composed.fixed, composed.sources)
    except SettingsError as e:
        fail(str(e))
    path = injection_path(composed.fixed)
    if not as_json:
        typer.echo(f"simulating {duration:g} s: L = {length:g} m, m_L = {float(params.payload.mass_kg):g} kg, k_c = {kc:g} "
                   f"on the {path} path (a first run compiles, ~20-60 s on a CPU; later ones load "
                   f"it from the compile cache) ...", err=True)
    from swingjax.engine import simulation
    trace, figures = simulation.run_one(params, seed)
    if out is not None:
        simulation.write_trace(trace, out)
    if plot is not None:
        from swingjax.study import plots
        plots.rollout(trace, figures, params, plot)
    if as_json:
        typer.echo(_json({**figures, "injection_path": path}))
    else:
        typer.echo(f"injection path                     {path_text(path)}")
        typer.echo(simulation.format_figures(figures, boundary.damps_up_to, boundary.source))
        for path in (out, plot):
            if path is not None:
                typer.echo(f"wrote {path}")


@app.command()
def track(
    length: Optional[float] = typer.Option(None, help=f"cable length L [{_unit('length')}] (default "
                                           f"{_default('length'):g}); sets the swing frequency sqrt(g/L)/2pi"),
    freq_hz: Optional[float] = typer.Option(None, help="swing frequency [Hz] instead of the one of --length"),
    tau: str = typer.Option("inf,4,2,1.6,1", help="decay time constants of the swing to check [s], comma separated"),
    rmeas: float = typer.Option(_default("rmeas"), help=f"observer measurement noise R_MEAS [{_unit('rmeas')}]"),
    q_d: float = typer.Option(_default("q_d"), help=f"observer process noise Q_D [{_unit('q_d')}]"),
    q_dd: float = typer.Option(_default("q_dd"), help=f"observer process noise Q_DD [{_unit('q_dd')}]"),
    q_c: float = typer.Option(_default("q_c"), help=f"observer process noise Q_C [{_unit('q_c')}]"),
    pred_time: float = typer.Option(_default("pred_time"), help=f"damper PRED_TIME [{_unit('pred_time')}] "
                                    "(force d + PRED_TIME d_dot + c)"),
    as_json: bool = typer.Option(False, "--json", help="print the rows as JSON"),
):
    """How closely the observer's estimate follows a swing that decays (no simulation: its
    steady state, frequency frozen at the swing's own): gain and phase per decay time constant,
    and the fastest decay it can follow."""
    from swingjax.sim.params import ParamError, with_values

    if length is not None and freq_hz is not None:
        fail(f"--length {length:g} and --freq-hz {freq_hz:g} both set the swing frequency; give one")
    if length is None:
        length = _default("length")
    flags = {"observer.r_meas": "--rmeas", "observer.q_d": "--q-d", "observer.q_dd": "--q-dd",
             "observer.q_c": "--q-c", "damper.pred_time_s": "--pred-time", "payload.cable_length_m": "--length"}
    try:
        params = with_values(DEFAULT, {
            "observer.r_meas": rmeas, "observer.q_d": q_d, "observer.q_dd": q_dd, "observer.q_c": q_c,
            "damper.pred_time_s": pred_time, "payload.cable_length_m": length}, where=flags)
    except ParamError as e:
        fail(str(e))
    if freq_hz is not None and not (math.isfinite(freq_hz) and 0.05 <= freq_hz <= 5.0):
        fail(f"--freq-hz {freq_hz:g} must be between 0.05 and 5 Hz")
    taus = []
    for part in tau.split(","):
        try:
            t = float(part)
        except ValueError:
            fail(f"--tau {tau!r}: {part.strip()!r} is not a number")
        if not t > 0.0:
            fail(f"--tau {tau!r}: {part.strip()} s must be > 0 (inf = an undamped swing)")
        taus.append(t)
    from swingjax.analysis import evaluate, tracking
    f = float(evaluate.pendulum_freq_hz(length)) if freq_hz is None else freq_hz
    rows = []
    for t in taus:
        r = tracking.response(params.observer, f, 0.0 if math.isinf(t) else 1.0 / t, pred_time)
        rows.append({"tau_s": t, **r})
    limit = rows[0]["follow_limit_1_s"]
    settle = tracking.settle_time_s(params.observer, 2.0 * math.pi * f)
    if as_json:
        typer.echo(_json({"freq_hz": f, "follow_limit_1_s": limit, "settle_s": settle, "rows": rows}))
        return
    typer.echo(f"swing {f:.3f} Hz; R_MEAS {rmeas:g}, Q_D {q_d:g}, Q_DD {q_dd:g}, Q_C {q_c:g}, PRED_TIME {pred_time:g} s")
    typer.echo(f"in steady state the estimate follows swings that decay slower than {limit:.3g} 1/s "
               + (f"(tau > {1.0 / limit:.3g} s)" if limit > 0 else "(none that decays)"))
    typer.echo(f"the filter reaches that steady state {settle:.1f} s after a reset (P0 = 10 I)" if math.isfinite(settle)
               else "the filter does not reach that steady state within 10 minutes of a reset: in flight it is a "
                    "growing-memory fit of an undamped sinusoid and follows no decay")
    typer.echo("  tau [s]   gain   phase [deg]")
    for r in rows:
        verdict = "" if r["follows"] else "   cannot follow: the estimate outlives the swing"
        typer.echo(f"  {r['tau_s']:7.2f}  {r['gain']:5.2f}   {r['phase_deg']:+7.1f}{verdict}")


SAMPLE_N = 64   # points --sample random|sobol draws without --n

WINDOW_HELP = (f"evaluation window after control ON [s]; default {grid.WINDOW_S:g} ("
               + ", ".join(f"{k} {v:g}" for k, v in grid.SCENARIO_WINDOW_S.items()) + ") or what the run leaves")


@app.command()
def sweep(
    param: list[str] = typer.Option([], "--param", help="NAME, NAME=START:STOP:COUNT, NAME=log:START:STOP:COUNT "
                                    "or NAME=V1,V2,...; several form a full grid"),
    seeds: int = typer.Option(SweepSpec.seeds, help="random seeds per condition (noise, tone phases)"),
    scenario: Optional[Scenario] = typer.Option(None, help="hover-kick (the default), the paper's zigzag path, or "
                                                "pump-release (the motion-capture flights' pumped swing)"),
    out: Path = typer.Option(Path("runs/sweep"), help="output folder (runs.parquet dataset, sweep.json); "
                                                      "runs/ is git-ignored, results/ is the studies'"),
    resume: bool = typer.Option(False, help="finish an interrupted sweep in --out without recomputing"),
    force: bool = typer.Option(False, help="start over, discarding a sweep already in --out"),
    sample: Sample = typer.Option(Sample(grid.SAMPLES[0]), help="full grid, or draw --n points at random / by Sobol'"),
    n: Optional[int] = typer.Option(None, help=f"points to draw with --sample random|sobol (default {SAMPLE_N})"),
    duration: Optional[float] = typer.Option(None, help=f"simulated time per rollout [{_unit('scenario.duration_s')}] "
                                             f"(default {_default('scenario.duration_s'):g})"),
    window: Optional[float] = typer.Option(None, help=WINDOW_HELP),
    freq_mode: Optional[FreqMode] = typer.Option(None, help="EKF frequency estimated or frozen"),
    inject: Optional[Inject] = typer.Option(None, help=INJECT_HELP),
    corr_mode: Optional[CorrMode] = typer.Option(None, help=CORR_MODE_HELP),
    set_: list[str] = typer.Option([], "--set", help="fixed NAME=VALUE for every rollout (a sweepable "
                                   "name or group.field, e.g. damper.fade_th_n=0.3)"),
    chunk: Optional[int] = typer.Option(None, help="rollouts per chunk; default from the free device memory"),
    cluster: Optional[str] = typer.Option(None, help="run the chunks on Ray: ray (local instance, or "
                                          "$RAY_ADDRESS), ray://HOST:10001 (Ray Client) or ray:ADDRESS"),
    workers: Optional[int] = typer.Option(None, help="Ray workers (default: the cluster's GPUs, or CPUs / "
                                          "--cpus-per-task)"),
    cpus_per_task: Optional[float] = typer.Option(None, help="CPUs per Ray worker (default 1)"),
    gpus_per_task: Optional[int] = typer.Option(None, help="1: one GPU per Ray worker (default where the "
                                                "cluster has GPUs); 0: CPU workers"),
    as_json: bool = typer.Option(False, "--json", help="print the per-condition summary as JSON lines"),
    yes: bool = typer.Option(False, "--yes", help="run even when the estimate is over an hour"),
    airframe: Optional[str] = typer.Option(None, help=AIRFRAME_HELP + "; --set and the swept names win"),
):
    """Sweep parameters over a grid x seeds as one batched jit-once run; resumable.

    The correction enters as the Lua applet's acceleration offset unless --inject, --corr-mode,
    --set or a swept inject_accel / corr_mode choose another path."""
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
    if n is not None and sample == Sample.grid:
        fail(f"--n {n} draws points for --sample random|sobol; a grid runs every point (--sample grid)")
    if cluster is None and (workers is not None or cpus_per_task is not None or gpus_per_task is not None):
        fail("--workers, --cpus-per-task and --gpus-per-task need --cluster ray[://ADDRESS]")
    _check_out(out, True, "--out", folder=True)
    try:
        axes = [grid.parse_axis(t) for t in param]
        composed = _compose(
            given=[Given(*grid.split_setting(t), f"--set {t}") for t in set_],
            modes=_modes(freq_mode=freq_mode, inject=inject, corr_mode=corr_mode),
            scenario=None if scenario is None else (scenario.value, f"--scenario {scenario.value}"),
            duration=None if duration is None else (duration, "--duration"),
            swept=[(a.name, a.values) for a in axes], swept_where={a.name: f"--param {a.spec}" for a in axes},
            airframe=airframe)
        if window is None:
            window = grid.SCENARIO_WINDOW_S.get(composed.scenario)
        spec = make_spec(axes, seeds=seeds, fixed=composed.fixed, duration_s=composed.duration_s, window_s=window,
                         sample=sample.value, n=SAMPLE_N if n is None else n, where="sweep")
    except ValueError as e:
        fail(str(e))
    paths = spec_paths(spec)
    if cluster is None and not resume:
        _confirm_size(spec.n_rollouts, spec.duration_s, yes)
    from swingjax.engine import store
    from swingjax.engine.sweep import SweepError, run as run_sweep
    from swingjax.study.report import screen
    typer.echo(f"injection path: {'; '.join(path_text(p) for p in paths)}", err=True)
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
        _interrupted(out)
    table = screen(df, list(spec.names))
    if as_json:
        for row in table.to_dict(orient="records"):
            typer.echo(_json({**row, **({"injection_path": paths[0]} if len(paths) == 1 else {})}))
    else:
        import pandas as pd
        typer.echo(f"injection path: {', '.join(paths)}")
        with pd.option_context("display.max_rows", 60, "display.width", 160):
            typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
        typer.echo(f"wrote {out / store.TABLE} ({len(df)} rollouts); maps: swingjax regions {out}; "
                   f"constants: swingjax tune {out}")


@app.command("run")
def run_study(
    study_file: Path = typer.Argument(..., help="a study file, e.g. studies/gain_damping.toml"),
    seeds: Optional[int] = typer.Option(None, help="seeds per condition (default: the study's)"),
    out: Optional[Path] = typer.Option(None, help="output folder (default results/<study name>)"),
    force: bool = typer.Option(False, help="start over, discarding results already in --out"),
    resume: bool = typer.Option(False, help="finish an interrupted run without recomputing"),
    no_traces: bool = typer.Option(False, "--no-traces", help="skip the representative-trace plots"),
    report_only: bool = typer.Option(False, "--report-only", help="rewrite summary and report.md from "
                                     "the runs already in --out (same study spec), computing nothing"),
    yes: bool = typer.Option(False, "--yes", help="run even when the estimate is over an hour"),
    airframe: Optional[str] = typer.Option(None, help=AIRFRAME_HELP + "; replaces the study's [study] airframe"),
):
    """Run a study file as one batched sweep; write runs.parquet, summary.csv, plots and report.md.

    A committed study's folder (results/<study>: sweep.json and the report, no runs) is computed
    again from scratch and its report rewritten."""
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
    _check_out(dest, True, "--out", folder=True)
    if report_only:
        from swingjax.engine import store
        if not store.done_chunks(dest):
            fail(f"--report-only: {dest} holds no runs ({store.TABLE} is not committed with a study's results); "
                 f"run 'swingjax run {study_file}' to compute them ({st.spec.n_rollouts} rollouts)")
    elif not resume:
        _confirm_size(st.spec.n_rollouts, st.spec.duration_s, yes)
    typer.echo(f"study {st.name}: {st.title}; injection path: {', '.join(spec_paths(st.spec))}", err=True)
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
        _interrupted(dest)
    for c, (ok, detail) in res["checks"]:
        mark = "appears" if ok else ("n/a" if ok is None else "DOES NOT APPEAR")
        typer.echo(f"  [{mark}] {c['claim']}: {detail}")
    typer.echo(f"wrote {dest / 'report.md'}, {dest / 'summary.csv'}, " + ", ".join(str(dest / p) for p in res["plots"]))


@app.command()
def regions(
    sweep_dir: Path = typer.Argument(..., help="a sweep folder (holds runs.parquet)"),
    force: bool = typer.Option(False, help="overwrite the maps already in DIR/regions, and draw runs that fail "
                               "their provenance check (incomplete, mixed or edited; the warning goes into every file)"),
):
    """Turn a sweep into region maps: helps / hurts / diverged over k_c, convergence over Q_W x L."""
    from swingjax.study.regions import RegionError, existing_outputs, write as write_maps

    if not sweep_dir.is_dir():
        fail(f"{sweep_dir}: no such sweep folder")
    existing = existing_outputs(sweep_dir)
    if existing and not force:
        fail(f"{existing[0]} exists; pass --force to overwrite the maps in {sweep_dir / 'regions'}")
    df, problems = _verified_runs(sweep_dir, force)
    try:
        written = write_maps(sweep_dir, df, force=force, warnings=problems)
    except RegionError as e:
        fail(str(e))
    for p in written:
        typer.echo(f"wrote {p}")


def _verified_runs(sweep_dir: Path, force: bool):
    """(the runs table, provenance problems) of a sweep folder; a problem is refused unless --force,
    which says each one and writes it into every output."""
    from swingjax.engine import store
    from swingjax.engine.spec import SweepError
    try:
        df, problems = store.load_verified(sweep_dir)
    except SweepError as e:
        fail(str(e))
    if problems and not force:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        fail(f"{problems[0]}{more}; pass --force to use these runs anyway (the warning goes into every output)")
    for p in problems:
        typer.echo(f"swingjax: warning: {p}", err=True)
    return df, problems


@app.command()
def tune(
    sweep_dir: Path = typer.Argument(..., help="a sweep folder (holds runs.parquet and sweep.json)"),
    mass: Optional[str] = typer.Option(None, help=f"payload-mass band LO:HI [{_unit('mass')}]"),
    length: Optional[str] = typer.Option(None, help=f"cable-length band LO:HI [{_unit('length')}]"),
    margin: float = typer.Option(0.7, help="k_c at most this fraction of the largest k_c safe everywhere "
                                 "in the band [-]"),
    out: Optional[Path] = typer.Option(None, help="the file to write (default DIR/tuned.toml)"),
    force: bool = typer.Option(False, help="overwrite an existing --out, and tune from runs that fail their "
                               "provenance check (incomplete, mixed or edited; the warning goes into the file)"),
):
    """Pick k_c and Q_W for a payload-mass and cable-length band; write DIR/tuned.toml with the
    sweep's whole configuration (what swingjax export writes)."""
    from swingjax.study.regions import RegionError
    from swingjax.study.tune import TuneError, configuration as sweep_configuration, parse_band, tune as pick, write_tuned

    if not (0.0 < margin <= 1.0):
        fail(f"--margin {margin:g}: must be in (0, 1]")
    if not sweep_dir.is_dir():
        fail(f"{sweep_dir}: no such sweep folder")
    dest = out if out is not None else sweep_dir / "tuned.toml"
    _check_out(dest, force, "--out" if out is not None else "tuned file")
    from swingjax.engine.spec import SweepError
    try:
        mb = parse_band(mass, "--mass") if mass else None
        lb = parse_band(length, "--length") if length else None
    except TuneError as e:
        fail(str(e))
    df, problems = _verified_runs(sweep_dir, force)
    try:
        configuration = sweep_configuration(sweep_dir)
        result = pick(df, mb, lb, margin, kc_min=float(configuration["fixed"].get("damper.kc_min", 0.0)))
        result["configuration"] = configuration
        path = write_tuned(sweep_dir, result, dest, force=force, warnings=problems)
    except (TuneError, RegionError, SweepError) as e:
        fail(str(e))
    for k, v in result["values"].items():
        typer.echo(f"{k} = {v:g}")
    kc = result["kc"]
    if kc.get("tuned"):
        typer.echo(f"k_c is safe up to {kc['largest_safe_kc']:g} everywhere in {result['band']['description']} "
                   f"(worst tau ratio at the pick {kc['worst_ratio']:.3g})")
    g_star = result.get("g_target", {})
    if g_star.get("tuned"):
        typer.echo(f"gain scheduled (kc_mode 1): G* is safe up to {g_star['largest_safe_kc']:g} everywhere in "
                   f"{result['band']['description']} (worst tau ratio at the pick {g_star['worst_ratio']:.3g})")
    typer.echo(f"injection path: {configuration['injection_path']}")
    typer.echo(f"wrote {path}; next: swingjax export --from {path} --out swing_damper.param")


def _export_choices():
    from swingjax.vehicle.param_file import FORMATS
    from swingjax.vehicle.parameters import TARGETS
    return _choice("ParamFormat", FORMATS), _choice("Target", TARGETS)


ParamFormat, Target = _export_choices()


@app.command()
def export(
    out: Path = typer.Option(..., help="the .param file to write"),
    from_: Optional[Path] = typer.Option(None, "--from", help="a tuned.toml written by swingjax tune"),
    kc: Optional[float] = typer.Option(None, help=f"damper gain k_c [{_unit('kc')}] without a sweep (instead of --from)"),
    qw: Optional[float] = typer.Option(None, help=f"EKF Q_W [{_unit('qw')} per step] (instead of --from)"),
    set_: list[str] = typer.Option([], "--set", help="NAME=VALUE on top (a sweepable name, group.field, or "
                                   "applet.rc_enable_fn and the other vehicle-only settings); with --from, a "
                                   "value other than the simulated one needs --force"),
    payload_mass: Optional[float] = typer.Option(None, help=f"payload mass [{_unit('mass')}] the lean-feedback check of "
                                                 f"--kc uses (default {_default('mass'):g})"),
    fmt: ParamFormat = typer.Option(ParamFormat.missionplanner, "--format", help="NAME,VALUE or NAME VALUE"),
    target: Target = typer.Option(Target.applet, help="applet: the Lua applet's SWNG_ names (acceleration-offset "
                                  "path); obs-fork: the fork's OBS_ names (per-loop attitude path)"),
    force: bool = typer.Option(False, help="overwrite an existing file, and write despite a refused check "
                               "(the warning goes into the header)"),
    lean_feedback: Optional[Path] = typer.Option(None, help=LEAN_FEEDBACK_HELP),
):
    """Write an ArduPilot .param file for the onboard applet (or the authors' OBS_ fork).

    From a tuned.toml: every setting the sweep ran with that the vehicle has a parameter for, the
    tuned constants on top; refused (unless --force) when the target flies another injection path
    than the one simulated, or when a --set moves k_c out of the safe region or changes a simulated
    setting. From --kc: refused (unless --force) past the model's lean-feedback boundary."""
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
    _check_out(out, force, "--out")
    boundary = _lean_boundary(lean_feedback)
    try:
        if from_ is not None:
            source = from_
        else:
            source = {}
            if kc is not None:
                source["damper.kc"] = kc
            if qw is not None:
                source["observer.q_w"] = qw
        written = write_export(source, out, fmt=fmt.value, target=target.value, force=force, overrides=overrides,
                               payload_mass_kg=payload_mass, boundary=boundary,
                               provenance=[f"swingjax export ({'from ' + str(from_) if from_ else 'values'})"])
    except (ExportError, ValueError) as e:
        fail(str(e))
    typer.echo(f"wrote {out} ({len(written)} parameters, {target.value} names)")


class Device(str, Enum):
    cpu = "cpu"
    gpu = "gpu"


@app.command()
def bench(
    batch: str = typer.Option("64,256", help="comma-separated batch sizes (rollouts per call)"),
    device: Device = typer.Option(Device.cpu, help="where the batched runs go"),
    duration: float = typer.Option(10.0, help="simulated time per rollout [s]"),
    repeats: int = typer.Option(3, help="timed runs per measurement (medians are reported)"),
    serial_rollouts: int = typer.Option(2, help="rollouts per timing of the serial baseline"),
    as_json: bool = typer.Option(False, "--json", help="print the measurements as one JSON object"),
):
    """Closed-loop rollout-steps/s against the serial mj_step baseline and raw batched mjx.step."""
    from swingjax.engine.bench import BenchError, format_report, run as run_bench

    try:
        batches = [int(b) for b in batch.split(",")]
    except ValueError:
        fail(f"--batch {batch!r}: expected comma-separated positive integers")
    if not batches or min(batches) < 1:
        fail(f"--batch {batch!r}: expected comma-separated positive integers")
    from swingjax.engine.spec import BATCH_MAX
    if max(batches) > BATCH_MAX:
        fail(f"--batch {max(batches)}: more than the {BATCH_MAX} rollouts one call may batch")
    if not (math.isfinite(duration) and 6.0 <= duration <= 600.0):
        fail(f"--duration {duration:g} s must be between 6 and 600 (control ON is at 5 s)")
    if repeats < 1 or serial_rollouts < 1:
        fail("--repeats and --serial-rollouts must be positive")
    say = (lambda m: typer.echo(m, err=True))
    try:
        result = run_bench(batches, device.value, duration, repeats, serial_rollouts, progress=say)
    except BenchError as e:
        fail(str(e))
    if as_json:
        typer.echo(_json(result))
    else:
        typer.echo(format_report(result))


@app.command()
def replay(
    log: Path = typer.Argument(..., help="an ArduPilot DataFlash log (.BIN)"),
    set_: list[str] = typer.Option([], "--set", help="observer setting NAME=VALUE (q_w, r_meas, observer.q_d, "
                                   "or a sweep name: qw, rmeas, w_init [Hz], ...); default the authors' values"),
    every: float = typer.Option(5.0, help="step of the printed frequency table [s]"),
    plot: Optional[Path] = typer.Option(None, help="write the frequency and force traces to this .png"),
    force: bool = typer.Option(False, help="overwrite an existing --plot file"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as one JSON object"),
):
    """Run this project's observer on a flight log's own accelerometer (at the log's IMU rate);
    print its frequency over time beside the FFT peak of the measured force, and its convergence."""
    from swingjax.sim.params import ParamError
    from swingjax.flightdata import FlightDataError

    _check_out(plot, force, "--plot", suffix=".png")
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
        typer.echo(_json(figs))
    else:
        for note in figs.get("notes", []):
            typer.echo(f"note: {note}", err=True)
        typer.echo(format_replay(figs))
        if plot is not None:
            typer.echo(f"wrote {plot}")


@app.command()
def episodes(
    records: list[Path] = typer.Argument(..., help="OptiTrack MoCap CSV records (rigid bodies 1 vehicle, 2 payload)"),
    window: float = typer.Option(grid.WINDOW_S, help="decay window after each release [s] (the simulator's tau window)"),
    plot: Optional[Path] = typer.Option(None, help="write one PNG per episode into this folder"),
    force: bool = typer.Option(False, help="overwrite existing PNGs in --plot"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as one JSON object"),
):
    """Swing episodes of motion-capture records: per pump-and-release, the simulator's figures
    (cable length, frequency, amplitude, tau, pivot ratio and share, residual), then a summary
    by cable length."""
    from swingjax.flightdata import FlightDataError

    if not (math.isfinite(window) and 5.0 <= window <= 120.0):
        fail(f"--window {window:g} s must be between 5 and 120")
    _check_out(plot, True, "--plot", folder=True)
    from swingjax.flightdata.episodes import (analyse, format_file, format_kc_summary, format_summary,
                                              summary_by_kc, summary_by_length, to_jsonable)
    from swingjax.flightdata.mocap import read_mocap
    from swingjax.flightdata.inputs import distinct, nothing_measurable, staged

    records, notes = distinct(records, "record")
    for note in notes:
        typer.echo(f"note: {note}", err=True)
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
        typer.echo(_json(to_jsonable({"files": results, "summary": summary, "by_kc": by_kc})))
    else:
        for res in results:
            typer.echo(format_file(res))
            typer.echo("")
        typer.echo(format_summary(summary))
        if by_kc:
            typer.echo(format_kc_summary(by_kc))
        for p in written:
            typer.echo(f"wrote {p}")


def _csv_records(folder: Path) -> list:
    """A folder's MoCap records: its *.csv but MANIFEST.csv."""
    return sorted(q for q in folder.glob("*.csv") if q.name != "MANIFEST.csv")


def _bin_logs(folder: Path) -> list:
    return sorted(q for q in folder.iterdir() if q.suffix.lower() == ".bin")


def _payload_ok(mass_kg: float) -> bool:
    """Inside params.py's range of payload.mass_kg (open below)."""
    meta = field_meta("payload", "mass_kg")
    return math.isfinite(mass_kg) and meta["lo"] < mass_kg <= meta["hi"]


def _payload_range() -> str:
    meta = field_meta("payload", "mass_kg")
    return f"({meta['lo']:g}, {meta['hi']:g}]"


@app.command()
def validate(
    records: list[Path] = typer.Argument(..., help="MoCap .csv records and DataFlash .BIN logs, or folders of them "
                                         "(a folder's *.csv but MANIFEST.csv, and its *.BIN)"),
    params_from: Optional[Path] = typer.Option(None, help="also simulate with the gains flown in this log's PARM"),
    mass: float = typer.Option(_default("mass"), help=f"payload mass of the MoCap flights [{_unit('mass')}] "
                               "(not recorded; the paper's)"),
    out: Path = typer.Option(Path("validation"), help="folder for report.md, CSV tables and plots"),
    force: bool = typer.Option(False, help="overwrite an existing report in --out"),
    as_json: bool = typer.Option(False, "--json", help="print the summary table as JSON records"),
    airframe: Optional[str] = typer.Option(None, help=AIRFRAME_HELP + "; the base of every simulated flight"),
    observer: str = typer.Option("rls", help="damped records (a k_c in their MANIFEST.csv): the observer preset "
                                 "they fly (rls, rls-swing, ekf-frozen; swingjax/flightdata/damped.py)"),
    set_: list[str] = typer.Option([], "--set", help="damped records: NAME=VALUE on top of the observer preset"),
    seeds: int = typer.Option(8, help="damped records: rollouts per record and payload mass, each its own noise"),
    mass_sweep: str = typer.Option("", help="damped records: more payload masses [kg], comma separated "
                                   "(e.g. 0.25,0.31,0.43,0.47), beside --mass"),
    batch: int = typer.Option(32, help="damped records: rollouts per compiled batch"),
):
    """Model vs flight: simulate each real swing episode and hover as it was flown and compare the
    same figures side by side (swing frequency, tau, pivot ratio and phase, hover throttle,
    accelerometer noise in the swing band, attitude tracking). Damped records (k_c in their
    MANIFEST.csv) fly their k_c with the observer as flown, over seeds and payload masses."""
    import time

    mocap, dataflash = [], []
    for p in records:
        if p.is_dir():
            mocap += _csv_records(p)
            dataflash += _bin_logs(p)
        elif not p.is_file():
            fail(f"{p}: no such file or folder")
        elif p.suffix.lower() == ".csv":
            mocap.append(p)
        elif p.suffix.lower() == ".bin":
            dataflash.append(p)
        else:
            fail(f"{p}: expected a MoCap .csv record or a DataFlash .BIN log")
    if not mocap and not dataflash:
        fail(f"{records[0]}: no .csv record or .BIN log in it")
    from swingjax.flightdata.inputs import distinct, moved, staged
    mocap, notes = distinct(mocap, "record")
    dataflash, more = distinct(dataflash, "log")
    for note in notes + more:
        typer.echo(f"note: {note}", err=True)
    if params_from is not None and not params_from.is_file():
        fail(f"--params-from {params_from}: no such file")
    if not _payload_ok(mass):
        fail(f"--mass {mass:g} kg must be in {_payload_range()}")
    _check_out(out, True, "--out", folder=True)
    from swingjax.flightdata import damped as damped_flights
    from swingjax.settings import SettingsError
    from swingjax.settings.names import fixed_settings

    try:
        sweep = tuple(float(x) for x in mass_sweep.split(",") if x.strip())
    except ValueError:
        fail(f"--mass-sweep {mass_sweep}: expected masses in kg, comma separated")
    for m in sweep:
        if not _payload_ok(m):
            fail(f"--mass-sweep {m:g} kg must be in {_payload_range()}")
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

    say = (lambda s: None) if as_json else (lambda s: typer.echo(s, err=True))
    t0 = time.perf_counter()
    try:
        result = run_validation(list(mocap), list(dataflash), params_log=params_from, mass_kg=mass, progress=say,
                       airframe=None if airframe is None else _airframe_settings(airframe), airframe_name=airframe,
                       damped_setup=setup)
    except (FlightDataError, ParamError) as e:
        fail(str(e))
    command = "swingjax validate " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "swingjax validate"
    with staged(out) as tmp:   # every file of the report, or none (issue 28)
        written = moved(validation_report.write(result, tmp, command, time.perf_counter() - t0), tmp, out)
    if as_json:
        typer.echo(_json(result["summary"].to_dict("records") + result["damped_summary"].to_dict("records")))
        return
    for name in result["gain_sets"] if len(result["summary"]) else []:
        gaps = validation_report.gaps(result["summary"], name)
        band = validation_report.RATIO_BAND
        typer.echo(f"{name} gains: {len(gaps)} figure(s) outside x{band[0]:.2f}-x{band[1]:g} "
                   f"(angles {validation_report.ANGLE_BAND_DEG:g} deg) of the flights" + (":" if gaps else ""))
        for g in gaps:
            typer.echo(f"  {g}")
    if len(result["damped_summary"]):
        typer.echo(validation_report.damped_lines(result))
    for p in written:
        typer.echo(f"wrote {p}")


def _interrupted(folder: Path) -> None:
    """Ctrl-C in a sweep: say what is kept and how to finish; exit 130."""
    from swingjax.engine import store
    kept = len(store.done_chunks(folder))
    typer.echo(f"swingjax: interrupted; {kept} finished chunks kept in {folder / store.TABLE}; "
               f"rerun with --resume to finish", err=True)
    raise typer.Exit(EXIT_INTERRUPTED)


def _version(value: bool) -> None:
    if value:
        import swingjax
        typer.echo(f"swingjax {swingjax.__version__}")
        raise typer.Exit(0)


def _airframe_settings(airframe: str) -> dict:
    from swingjax.vehicle.airframe import AirframeError, settings
    try:
        return settings(airframe)
    except AirframeError as e:
        fail(f"--airframe {e}")


@app.command()
def identify(
    logs: list[Path] = typer.Argument(..., help="DataFlash .BIN logs with hovers, payload on and off (or folders of them)"),
    out: Path = typer.Option(..., help="write the identified airframe profile to this .toml"),
    base: str = typer.Option("ardupilot-default", help="profile the fit starts from and keeps where the logs say nothing"),
    params_from: Optional[Path] = typer.Option(None, help="log whose PARM the profile takes as flown (default the "
                                               "first log)"),
    payload_kg: Optional[float] = typer.Option(None, help="mass of the payload in the payload-on logs [kg] "
                                               "(default: the base profile's)"),
    fit: str = typer.Option("thrust,shaping,rate,noise", help="what to fit, comma separated: thrust, shaping, "
                            "rate, noise, swing (hook and inertia from the attitude tracking of swinging logs "
                            "with the damper off)"),
    mocap: list[Path] = typer.Option([], "--mocap", help="MoCap records (or folders of them): fit roll/pitch "
                                     "inertia [kg m^2] and motor lag [s] to their 1.0 m swing episodes"),
    name: Optional[str] = typer.Option(None, help="profile name (default the --out file's stem)"),
    force: bool = typer.Option(False, help="overwrite --out"),
):
    """Identify an airframe from flight logs: thrust curve from hovers with and without payload,
    input shaping and rate-loop bounds from the flown gains, accelerometer noise from hovers
    without a swing; print the fit quality per figure and write an airframe profile."""
    _check_out(out, force, "--out", suffix=".toml")
    mocap_paths = []
    for p in mocap:
        if p.is_dir():
            mocap_paths += _csv_records(p)
        elif not p.is_file():
            fail(f"--mocap {p}: no such file or folder")
        else:
            mocap_paths.append(p)
    if mocap and not mocap_paths:
        fail(f"--mocap {mocap[0]}: no MoCap .csv record in it")
    if payload_kg is not None and not _payload_ok(payload_kg):
        fail(f"--payload-kg {payload_kg:g} must be in {_payload_range()}")
    paths = []
    for p in logs:
        if p.is_dir():
            paths += _bin_logs(p)
        elif not p.is_file():
            fail(f"{p}: no such file or folder")
        elif p.suffix.lower() != ".bin":
            fail(f"{p}: expected a DataFlash .BIN log")
        else:
            paths.append(p)
    if not paths:
        fail(f"{logs[0]}: no .BIN log in it")
    from swingjax.flightdata.inputs import distinct
    paths, notes = distinct(paths, "log")
    mocap_paths, more = distinct(mocap_paths, "record")
    for note in notes + more:
        typer.echo(f"note: {note}", err=True)
    if params_from is not None and not params_from.is_file():
        fail(f"--params-from {params_from}: no such file")
    parts = [s.strip() for s in fit.split(",") if s.strip()]
    from swingjax.vehicle.airframe import AirframeError, load as load_profile, write_profile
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
    say = lambda s: typer.echo(s, err=True)  # noqa: E731
    try:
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
        typer.echo(line)
    typer.echo(f"wrote {out}")


@app.callback()
def _root(version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                       help="print the version and exit")) -> None:
    """swingjax: batched MuJoCo-MJX studies of an EKF payload-swing damper."""


def _exit(code: int, hard: bool) -> None:
    if code == EXIT_INTERRUPTED and hard:
        # After Ctrl-C, XLA's threads may still run a dispatched chunk; an interpreter teardown
        # under them can crash (BLAS "Bad memory unallocation"). Every finished chunk is on disk
        # (written atomically), so leave without the teardown.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def main(argv: Optional[list] = None) -> None:
    """Entry point: bad input is one line on stderr and exit code 2, an I/O failure one line and
    exit code 1, Ctrl-C exit code 130; never a traceback for any of them."""
    try:  # typer >= 0.2x vendors click as typer._click; older ones use click itself
        from typer._click import exceptions as click_exc
    except ImportError:
        from click import exceptions as click_exc
    from swingjax.engine import compile_cache
    from swingjax.engine.files import OutputError
    from swingjax.sim import versions
    from swingjax.sim.versions import VersionMismatch

    compile_cache.configure()
    hard = argv is None   # the real command (not a test calling main in-process)
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        if SIMULATES.intersection(args[:1]) and not {"--help", "-h"}.intersection(args):
            versions.check()   # before a progress line says a compile is coming
        code = app(args=argv, standalone_mode=False)
    except click_exc.UsageError as e:
        hint = f" (see 'swingjax {e.ctx.info_name} --help')" if e.ctx is not None and e.ctx.parent else ""
        typer.echo(f"swingjax: error: {e.format_message()}{hint}", err=True)
        _exit(EXIT_BAD_INPUT, hard)
    except typer.Exit as e:
        _exit(e.exit_code, hard)
    except OutputError as e:
        typer.echo(f"swingjax: error: {e}", err=True)
        _exit(EXIT_BAD_INPUT, hard)
    except VersionMismatch as e:   # an install to mend, not bad input
        typer.echo(f"swingjax: error: {e}", err=True)
        _exit(EXIT_IO, hard)
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        typer.echo(f"swingjax: error: {where}{e.strerror or e}", err=True)
        _exit(EXIT_IO, hard)
    except (KeyboardInterrupt, getattr(click_exc, "Abort", KeyboardInterrupt)):
        typer.echo("swingjax: interrupted", err=True)
        _exit(EXIT_INTERRUPTED, hard)
    _exit(code if isinstance(code, int) else 0, hard)


if __name__ == "__main__":
    main()
