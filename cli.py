"""swingjax command line: thin; parses flags, calls the package, prints, sets exit codes."""

from __future__ import annotations

import sys
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from swingjax.engine import devices, grid   # the device kinds; the sweep names, modes and scenarios (no JAX)
from swingjax.sim import versions              # MJX's implementations (stdlib only)
from swingjax.study.commands import SAMPLE_N   # the stages' commands: cli.py only declares the flags
from swingjax.engine.spec import SweepSpec
from swingjax.settings import ground as _ground   # the grounds a run stands on (no JAX)
from swingjax.settings.ground import tuning_default as _tuning
from swingjax.settings.names import default_value as _default, mode_default as _mode_default, unit as _unit  # no JAX
from swingjax.study.flags import (AIRFRAME_HELP, CORR_MODE_HELP, DEVICE_HELP, GROUND_HELP, IMPL_HELP,  # shared help
                                  INJECT_HELP, LEAN_FEEDBACK_HELP, SCENARIO_HELP, WINDOW_HELP)
from swingjax.vehicle import param_file, parameters   # formats, targets (no JAX)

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


def _choice(name: str, values) -> type:
    """A command-line choice of names the package defines (members spelt with _ for -)."""
    return Enum(name, [(v.replace("-", "_"), v) for v in values], type=str)


FreqMode = _choice("FreqMode", grid.MODES["freq_mode"][1])
Inject = _choice("Inject", grid.MODES["inject"][1])
CorrMode = _choice("CorrMode", grid.MODES["corr_mode"][1])
Scenario = _choice("Scenario", grid.SCENARIOS)
Sample = _choice("Sample", grid.SAMPLES)
ParamFormat = _choice("ParamFormat", param_file.FORMATS)
Target = _choice("Target", parameters.TARGETS)
Device = _choice("Device", devices.KINDS)
Impl = _choice("Impl", versions.IMPLS)
Ground = _choice("Ground", _ground.GROUNDS)


def _call(stage: str, command: str, flags: dict) -> None:
    """Run swingjax/<stage>/commands.py's command with the parsed flags (choices as their words);
    imported here so that --help and the stages' refusals stay clear of JAX."""
    import importlib
    run = getattr(importlib.import_module(f"swingjax.{stage}.commands"), command)
    run(**{k: v.value if isinstance(v, Enum) else v for k, v in flags.items()})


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
    kick: Optional[float] = typer.Option(None, help=f"excitation force pulse on the payload "
                                         f"[{_unit('scenario.kick_force_n')}] (default: the scenario's; "
                                         f"hover-kick {_default('scenario.kick_force_n'):g})"),
    scenario: Optional[Scenario] = typer.Option(None, help=SCENARIO_HELP),
    ground: Optional[Ground] = typer.Option(None, help=GROUND_HELP),
    vibration: float = typer.Option(None, help=f"vibration level [{_unit('vibration')} RMS]; default calibrated "
                                    f"({_default('vibration'):g})"),
    seed: int = typer.Option(0, help="random seed (noise, tone phases)"),
    out: Optional[Path] = typer.Option(None, help="write the 100 Hz trace to this .parquet"),
    plot: Optional[Path] = typer.Option(None, help="write a plot of the run to this .png"),
    force: bool = typer.Option(False, help="overwrite existing output files"),
    as_json: bool = typer.Option(False, "--json", help="print the figures as one JSON object"),
    lean_feedback: Optional[Path] = typer.Option(None, help=LEAN_FEEDBACK_HELP),
    impl: Impl = typer.Option(Impl(versions.DEFAULT_IMPL), help=IMPL_HELP),
):
    """Simulate one rollout (the ground's scenario: a pumped swing let go); print swing frequency,
    decay and EKF figures.

    The correction enters as the Lua applet's acceleration offset unless --inject attitude or
    --corr-mode choose the fork's (or another) attitude injection."""
    _call("study", "simulate", locals())


@app.command()
def track(
    length: Optional[float] = typer.Option(None, help=f"cable length L [{_unit('length')}] (default "
                                           f"{_default('length'):g}); sets the swing frequency sqrt(g/L)/2pi"),
    freq_hz: Optional[float] = typer.Option(None, help="swing frequency [Hz] instead of the one of --length"),
    tau: str = typer.Option("inf,4,2,1.6,1", help="decay time constants of the swing to check [s], comma separated"),
    rmeas: float = typer.Option(_tuning("rmeas"), help=f"observer measurement noise R_MEAS [{_unit('rmeas')}]"),
    q_d: float = typer.Option(_tuning("q_d"), help=f"observer process noise Q_D [{_unit('q_d')}]"),
    q_dd: float = typer.Option(_tuning("q_dd"), help=f"observer process noise Q_DD [{_unit('q_dd')}]"),
    q_c: float = typer.Option(_default("q_c"), help=f"observer process noise Q_C [{_unit('q_c')}]"),
    pred_time: float = typer.Option(_default("pred_time"), help=f"damper PRED_TIME [{_unit('pred_time')}] "
                                    "(force d + PRED_TIME d_dot + c)"),
    as_json: bool = typer.Option(False, "--json", help="print the rows as JSON"),
):
    """How closely the observer's estimate follows a swing that decays (no simulation: its
    steady state, frequency frozen at the swing's own): gain and phase per decay time constant,
    and the fastest decay it can follow. Defaults: the default ground's tuning."""
    _call("analysis", "track", locals())


@app.command()
def sweep(
    param: list[str] = typer.Option([], "--param", help="NAME, NAME=START:STOP:COUNT, NAME=log:START:STOP:COUNT "
                                    "or NAME=V1,V2,...; several form a full grid"),
    seeds: int = typer.Option(SweepSpec.seeds, help="random seeds per condition (noise, tone phases)"),
    scenario: Optional[Scenario] = typer.Option(None, help=SCENARIO_HELP),
    ground: Optional[Ground] = typer.Option(None, help=GROUND_HELP),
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
    impl: Impl = typer.Option(Impl(versions.DEFAULT_IMPL), help=IMPL_HELP + "; sweep.json records it, so --resume must give the same"),
):
    """Sweep parameters over a grid x seeds as one batched jit-once run; resumable.

    The correction enters as the Lua applet's acceleration offset unless --inject, --corr-mode,
    --set or a swept inject_accel / corr_mode choose another path."""
    _call("study", "sweep", locals())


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
    impl: Impl = typer.Option(Impl(versions.DEFAULT_IMPL), help=IMPL_HELP + "; sweep.json records it, so --resume must give the same"),
):
    """Run a study file as one batched sweep; write runs.parquet, summary.csv, plots and report.md.

    A committed study's folder (results/<study>: sweep.json and the report, no runs) is computed
    again from scratch and its report rewritten."""
    _call("study", "run", locals())


@app.command()
def regions(
    sweep_dir: Path = typer.Argument(..., help="a sweep folder (holds runs.parquet)"),
    force: bool = typer.Option(False, help="overwrite the maps already in DIR/regions, and draw runs that fail "
                               "their provenance check (incomplete, mixed or edited; the warning goes into every file)"),
):
    """Turn a sweep into region maps: helps / hurts / diverged over k_c, convergence over Q_W x L."""
    _call("study", "regions", locals())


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
    _call("study", "tune", locals())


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
    _call("vehicle", "export", locals())


@app.command()
def bench(
    batch: str = typer.Option("64,256", help="comma-separated batch sizes (rollouts per call)"),
    device: Device = typer.Option(Device.cpu, help="where the batched runs go"),
    impl: Impl = typer.Option(Impl(versions.DEFAULT_IMPL), help=IMPL_HELP),
    duration: float = typer.Option(10.0, help="simulated time per rollout [s]"),
    repeats: int = typer.Option(3, help="timed runs per measurement (medians are reported)"),
    serial_rollouts: int = typer.Option(2, help="rollouts per timing of the serial baseline"),
    as_json: bool = typer.Option(False, "--json", help="print the measurements as one JSON object"),
):
    """Closed-loop rollout-steps/s against the serial mj_step baseline and raw batched mjx.step."""
    _call("engine", "bench", locals())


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
    _call("flightdata", "replay", locals())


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
    _call("flightdata", "episodes", locals())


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
    device: Optional[Device] = typer.Option(None, help=DEVICE_HELP),
):
    """Model vs flight: simulate each real swing episode and hover as it was flown and compare the
    same figures side by side (swing frequency, tau, pivot ratio and phase, hover throttle,
    accelerometer noise in the swing band, attitude tracking). Damped records (k_c in their
    MANIFEST.csv) fly their k_c with the observer as flown, over seeds and payload masses."""
    _call("flightdata", "validate", locals())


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
    device: Optional[Device] = typer.Option(None, help=DEVICE_HELP),
):
    """Identify an airframe from flight logs: thrust curve from hovers with and without payload,
    input shaping and rate-loop bounds from the flown gains, accelerometer noise from hovers
    without a swing; print the fit quality per figure and write an airframe profile."""
    _call("flightdata", "identify", locals())


def _version(value: bool) -> None:
    if value:
        import swingjax
        typer.echo(f"swingjax {swingjax.__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                       help="print the version and exit")) -> None:
    """swingjax: batched MuJoCo-MJX studies of an EKF payload-swing damper."""


def main(argv: Optional[list] = None) -> None:
    """Entry point: bad input is one line on stderr and exit code 2, an I/O failure one line and
    exit code 1, Ctrl-C exit code 130; never a traceback for any of them."""
    try:  # typer >= 0.2x vendors click as typer._click; older ones use click itself
        from typer._click import exceptions as click_exc
    except ImportError:
        from click import exceptions as click_exc
    from swingjax.console import BadInput, Interrupted, leave
    from swingjax.engine import compile_cache
    from swingjax.files import OutputError

    compile_cache.configure()
    hard = argv is None   # the real command (not a test calling main in-process): leave() may skip the teardown
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        if SIMULATES.intersection(args[:1]) and not {"--help", "-h"}.intersection(args):
            versions.check()   # before a progress line says a compile is coming
        code = app(args=argv, standalone_mode=False)
    except click_exc.UsageError as e:
        hint = f" (see 'swingjax {e.ctx.info_name} --help')" if e.ctx is not None and e.ctx.parent else ""
        typer.echo(f"swingjax: error: {e.format_message()}{hint}", err=True)
        leave(EXIT_BAD_INPUT, hard)
    except typer.Exit as e:
        leave(e.exit_code, hard)
    except Interrupted as e:   # Ctrl-C in a sweep, after its finished chunks were counted
        typer.echo(str(e), err=True)
        leave(EXIT_INTERRUPTED, hard)
    except (BadInput, OutputError, versions.VersionMismatch) as e:   # a mismatched install is to mend, not bad input
        typer.echo(f"swingjax: error: {e}", err=True)
        leave(EXIT_IO if isinstance(e, versions.VersionMismatch) else EXIT_BAD_INPUT, hard)
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        typer.echo(f"swingjax: error: {where}{e.strerror or e}", err=True)
        leave(EXIT_IO, hard)
    except (KeyboardInterrupt, getattr(click_exc, "Abort", KeyboardInterrupt)):
        typer.echo("swingjax: interrupted", err=True)
        leave(EXIT_INTERRUPTED, hard)
    leave(code if isinstance(code, int) else 0, hard)


if __name__ == "__main__":
    main()
