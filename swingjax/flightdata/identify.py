"""Identify an airframe from DataFlash logs: fit what the hovers determine, refuse what they cannot.

Parts (each a function; `identify` runs those asked for on top of a base profile, `profile_text`
writes the result): thrust (the rotor curve from hovers with and without the payload), shaping
(ATC_INPUT_TC's order from PSCN.TAN -> AN), noise (the accelerometer's shaped-noise levels),
rate (the inertia x motor-lag candidates that fly every logged gain set) and swing
(`swing_fit`). How each part reads the logs: docs/models.md, "flightdata/identify.py".
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from swingjax.sim.params import FlightStack, GRAVITY_M_S2, PHYSICS_HZ, Payload, SimParams, with_values
from swingjax.flightdata import FlightDataError, dataflash, logfigures
from swingjax.flightdata.as_flown import PAYLOAD_OFF_KG, PAYLOAD_ON_RATIO   # one rule for logs and records
from swingjax.settings.ardupilot import AP_PARAMS, AP_TABLE, sim_settings
from swingjax.flightdata.fit_distance import figure_distance, pick_candidate

LOG_TYPES = ("PARM", "CTUN", "IMU", "VIBE")
BANDS_HZ = {"band": (0.3, 1.0), "mid": (1.5, 4.0)}     # swing band (issue 15's target) and one above it
FIGURES = ("band", "mid", "broadband")
AXES = "xyz"
SHAPING_BAND_HZ = (0.3, 1.0)
SHAPING_MIN_COHERENCE = 0.9
NOISE_HOVER_S = 60.0         # simulated hover per seed for the noise fit and its check
NOISE_SEEDS = 2
NOISE_ITERATIONS = 3         # fit-and-fly rounds at most
NOISE_TOLERANCE = 0.1        # stop once every simulated figure is within 10 % of the logs'
SETTLE_S = 5.0
RATE_HOVER_S = 20.0          # each stability rollout: two 0.3 m position steps from 2 s, then hold
RATE_WINDOW_S = 8.0          # judged over its last this many seconds
# RMS of the tilt about its mean there. The position loop's limit cycle with the flown gains
# tilts 10-30 deg; a swinging payload forces ~1-2 deg; the real hovers wobble ~1 deg.
TILT_WOBBLE_MAX_DEG = 4.0
INERTIA_FACTORS = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4)
MOTOR_TAU_S = (0.02, 0.04, 0.06)
PARTS = ("thrust", "shaping", "noise", "rate", "swing")


@dataclasses.dataclass(frozen=True)
class Hover:
    """One log's hover, in the model's terms."""
    file: str
    params: dict
    segments: list
    throttle: float          # median CTUN.ThO over the hover segments
    command: float           # thrust_curve_inverse(throttle, expo): r at MOT_BAT_VOLT_MAX
    expo: float
    spin: tuple              # (MOT_SPIN_MIN, MOT_SPIN_MAX)
    noise: dict              # {figure: (3,) m/s^2} of IMU instance 0 in the hovers
    imu_hz: float
    vibe: np.ndarray         # (3,) median VIBE of IMU 0 (raw accel RMS above ~5 Hz), NaN if not logged
    payload_on: bool = False


def _command(throttle, expo) -> float:
    from swingjax.sim import flight
    return float(flight.thrust_curve_inverse(np.float32(throttle), np.float32(expo)))


def read_hovers(paths, progress=None) -> list[Hover]:
    """Hover figures of each log; a log without a hover is refused (it determines nothing)."""
    out = []
    for path in paths:
        log = dataflash.read_dataflash(path, types=LOG_TYPES, require=("CTUN.ThO", "CTUN.Alt", "IMU.AccX"))
        segments = logfigures.log_hover_segments(log)
        if not segments:
            raise FlightDataError(f"{log.path}: no hover of {logfigures.MIN_HOVER_S:g} s or more "
                                  f"(CTUN: throttle up, {logfigures.MIN_HEIGHT_M:g} m above ground, altitude target still)")
        c = log.frame("CTUN")
        thr = logfigures.hover_throttle(c["t_s"], c["ThO"], segments)
        d = FlightStack()
        expo = float(log.params.get("MOT_THST_EXPO", d.thst_expo))
        spin = (float(log.params.get("MOT_SPIN_MIN", d.spin_min)), float(log.params.get("MOT_SPIN_MAX", d.spin_max)))
        imu = log.imu(0)
        noise = {}
        for fig, band in BANDS_HZ.items():
            noise[fig] = logfigures.accel_noise(imu["t_s"], imu[["AccX", "AccY", "AccZ"]], band_hz=band,
                                                windows=segments)["band_rms_m_s2"]
        noise["broadband"] = logfigures.accel_noise(imu["t_s"], imu[["AccX", "AccY", "AccZ"]],
                                                    windows=segments)["broadband_rms_m_s2"]
        vibe = np.full(3, np.nan)
        if log.has("VIBE"):
            v = log.frame("VIBE")
            v = v[(v["IMU"] == 0) & logfigures.in_windows(v["t_s"], segments)] if "IMU" in v.columns else v
            if len(v):
                vibe = np.median(v[["VibeX", "VibeY", "VibeZ"]].to_numpy(dtype=np.float64), axis=0)
        out.append(Hover(file=log.path.name, params=dict(log.params), segments=segments, throttle=thr,
                         command=_command(thr, expo), expo=expo, spin=spin, noise=noise,
                         imu_hz=log.rate_hz("IMU"), vibe=vibe, payload_on=False))
        if progress:
            progress(f"{log.path.name}: hover {sum(b - a for a, b in segments):.0f} s, ThO {thr:.3f} "
                     f"(MOT_THST_EXPO {expo:g}: command {out[-1].command:.3f})")
    lightest = min(h.command for h in out)
    return [dataclasses.replace(h, payload_on=bool(h.command >= PAYLOAD_ON_RATIO * lightest)) for h in out]


# ---------------------------------------------------------------------------------------------
# Thrust curve

def fit_thrust(hovers: list[Hover], vehicle_kg: float, payload_kg: float) -> dict:
    """T_max [N per rotor] and the curve's expo e from the median command without and with payload.

    T(r_off) = m_Q g / 4, T(r_on) = (m_Q + m_L) g / 4 with T(r) = T_max ((1 - e) r + e r^2):
    the ratio fixes e (linear in it), then T_max. Refused unless both payload states hovered,
    every log flew the same MOT_SPIN_MIN/MAX (the model's r is relative to them) and e lands in
    [0, 1] (outside, the masses given do not fit the hovers).
    """
    from swingjax.sim import plant
    off = [h for h in hovers if not h.payload_on]
    on = [h for h in hovers if h.payload_on]
    if not on or not off:
        state = "with the payload" if on else "without a payload"
        raise FlightDataError(f"{hovers[0].file}: thrust curve: every log hovers {state}; the curve's shape needs "
                              f"hovers of two weights (payload on and off)")
    spins = {h.spin for h in hovers}
    if len(spins) > 1:
        raise FlightDataError(f"{hovers[0].file}: thrust curve: the logs flew different MOT_SPIN_MIN/MAX "
                              f"({', '.join(f'{a:g}/{b:g}' for a, b in sorted(spins))}); the model's curve is "
                              f"relative to one pair: identify logs of one setting")
    r0 = float(np.median([h.command for h in off]))
    r1 = float(np.median([h.command for h in on]))
    ratio = (vehicle_kg + payload_kg) / vehicle_kg
    raw = _expo_from(r0, r1, ratio)
    g = GRAVITY_M_S2
    # How well two weights determine it: e against the payload mass and the spread of the commands.
    spread = max(np.ptp([h.command for h in off]), np.ptp([h.command for h in on]), 1e-3)
    sens = {f"payload {payload_kg + dm:.3f} kg": _expo_from(r0, r1, (vehicle_kg + payload_kg + dm) / vehicle_kg)
            for dm in (-0.02, 0.02)}
    sens[f"command on {r1 + spread:.3f}"] = _expo_from(r0, r1 + spread, ratio)
    sens[f"command on {r1 - spread:.3f}"] = _expo_from(r0, r1 - spread, ratio)
    uncertainty = max(abs(v - raw) for v in sens.values())
    expo = min(max(raw, 0.0), 1.0)   # the model's range; a value past it within the uncertainty is the bound
    if abs(expo - raw) > uncertainty or not math.isfinite(raw):
        raise FlightDataError(f"{hovers[0].file}: thrust curve: hover commands {r0:.3f} (off) and {r1:.3f} (on) "
                              f"with {vehicle_kg:g} + {payload_kg:g} kg need a curve expo {raw:.2f}, outside [0, 1] "
                              f"by more than its uncertainty {uncertainty:.2f}; the masses given do not fit these hovers")
    weights = np.array([vehicle_kg, vehicle_kg + payload_kg]) * g / 4.0
    shape = np.array([float(plant.thrust_curve(r, expo)) for r in (r0, r1)])
    t_max = float(np.sum(weights * shape) / np.sum(shape * shape))   # exact at both when expo == raw
    implied = {e: vehicle_kg * (float(plant.thrust_curve(r1, e)) / float(plant.thrust_curve(r0, e)) - 1.0)
               for e in (0.0, 0.65, 1.0)}
    expos = sorted({h.expo for h in hovers})
    by_expo = {e: float(np.median([h.command for h in off if h.expo == e])) for e in expos
               if any(h.expo == e for h in off)}
    return dict(rotor_thrust_max_n=t_max, true_thrust_expo=expo, expo_unbounded=raw, expo_uncertainty=uncertainty,
                command_off=r0, command_on=r1,
                n_off=len(off), n_on=len(on), spread=spread, sensitivity=sens, implied_payload_kg=implied,
                command_off_by_expo=by_expo, vehicle_kg=vehicle_kg, payload_kg=payload_kg,
                spin=next(iter(spins)), files_off=[h.file for h in off], files_on=[h.file for h in on])


def _expo_from(r0, r1, ratio) -> float:
    """e such that T(r1) / T(r0) = ratio for T ~ r - e (r - r^2)."""
    den = (r1 - r1 * r1) - ratio * (r0 - r0 * r0)
    return float((r1 - ratio * r0) / den) if den != 0.0 else float("nan")


# ---------------------------------------------------------------------------------------------
# Input shaping (first or second order), from the position controller's own log

def shaping_figure(paths, input_tc_s: float) -> dict:
    """TAN -> AN (and TAE -> AE) against 1 / (1 + TC s) and 1 / (1 + TC s + TC^2 s^2)."""
    rows = []
    for path in paths:
        log = dataflash.read_dataflash(path, types=("CTUN", "PSCN", "PSCE"))
        if not (log.has("PSCN") and log.has("PSCE")):
            continue
        segments = logfigures.log_hover_segments(log)
        for m, ax in (("PSCN", "N"), ("PSCE", "E")):
            f = log.frame(m)
            for k, (freq, h, coh) in enumerate(_transfers(f["t_s"].to_numpy(), f[f"TA{ax}"].to_numpy(),
                                                          f[f"A{ax}"].to_numpy(), segments, SHAPING_BAND_HZ)):
                if coh >= SHAPING_MIN_COHERENCE:
                    rows.append((freq, h))
    if not rows:
        raise FlightDataError(f"{paths[0]}: shaping: no PSCN/PSCE target and shaped acceleration with coherence "
                              f">= {SHAPING_MIN_COHERENCE:g} at {SHAPING_BAND_HZ[0]:g}-{SHAPING_BAND_HZ[1]:g} Hz")
    f = np.array([r[0] for r in rows])
    h = np.array([r[1] for r in rows])
    s = 2j * np.pi * f
    first = 1.0 / (1.0 + input_tc_s * s)
    second = 1.0 / (1.0 + input_tc_s * s + (input_tc_s * s) ** 2)
    err = {name: float(np.degrees(np.sqrt(np.mean(np.angle(h / model) ** 2))))
           for name, model in (("first", first), ("second", second))}
    gain_err = {name: float(np.sqrt(np.mean((np.abs(h) / np.abs(model) - 1.0) ** 2)))
                for name, model in (("first", first), ("second", second))}
    return dict(n=len(rows), phase_rms_deg=err, gain_rms=gain_err, order=min(err, key=err.get),
                input_tc_s=input_tc_s, band_hz=SHAPING_BAND_HZ)


def _transfers(t, x, y, windows, band, segment_s=12.8):
    """[(f, H = Pxy / Pxx, coherence)] at every Welch bin inside band (uniform grid at the median dt)."""
    from scipy import signal
    dt = float(np.median(np.diff(t)))
    nper = int(round(segment_s / dt))
    sxx = syy = sxy = 0.0
    n = 0
    for a, b in windows:
        k = (t >= a) & (t <= b)
        if k.sum() < nper:
            continue
        grid = np.arange(t[k][0], t[k][-1], dt)
        if grid.size < nper:
            continue
        xs, ys = np.interp(grid, t[k], x[k]), np.interp(grid, t[k], y[k])
        kw = dict(fs=1.0 / dt, nperseg=nper, noverlap=nper // 2, window="hann", detrend="constant")
        f, pxx = signal.welch(xs, **kw)
        _, pyy = signal.welch(ys, **kw)
        _, pxy = signal.csd(xs, ys, **kw)
        sxx, syy, sxy, n = sxx + pxx, syy + pyy, sxy + pxy, n + 1
    if n == 0:
        return []
    inside = (f >= band[0]) & (f <= band[1]) & (sxx > 0) & (syy > 0)
    return [(float(f[i]), complex(sxy[i] / sxx[i]), float(abs(sxy[i]) ** 2 / (sxx[i] * syy[i])))
            for i in np.flatnonzero(inside)]


# ---------------------------------------------------------------------------------------------
# Accelerometer noise

NOISE_PARTS = ("white", "tone", "lowfreq")


def _leaf(part: str, axis: str) -> str:
    return f"sensors.{part}_{axis}_m_s2"


def _noise_off() -> dict:
    return {"sensors.vibration_rms_m_s2": 0.0, **{_leaf(p, a): 0.0 for p in NOISE_PARTS for a in AXES}}


def sensor_chain_figures(sensor_values: dict, log_hz: float, duration_s: float, seed: int = 0) -> dict:
    """{figure: (3,)} of the sensor chain alone (noise through INS_ACCEL_FILTER at 400 Hz, sampled
    at log_hz), through the same estimator as the logs: what a noise part adds per unit level."""
    import jax
    import jax.numpy as jnp
    from swingjax.sim import sensors

    sn = with_values(SimParams(), sensor_values, where="identify noise").sensors
    step_hz = PHYSICS_HZ
    every = max(1, int(round(step_hz / log_hz)))
    n = int(duration_s * step_hz) // every * every

    @jax.jit
    def run(sn, key):
        k0, k1 = jax.random.split(key)
        s0 = sensors.imu_init(k0, jnp.zeros(3), jnp.zeros(3), sn, step_hz)

        def body(carry, i):
            s, key = carry
            key, k = jax.random.split(key)
            s, acc, _ = sensors.imu_step(s, k, i / step_hz, jnp.zeros(3), jnp.zeros(3), sn, step_hz)
            return (s, key), acc

        _, acc = jax.lax.scan(body, (s0, k1), jnp.arange(n))
        return acc[every - 1::every]

    acc = np.asarray(run(sn, jax.random.PRNGKey(seed)), dtype=np.float64)
    t = np.arange(acc.shape[0]) * every / step_hz
    return _noise_figures(t, acc, None)


def _noise_figures(t, acc, windows) -> dict:
    out = {fig: logfigures.accel_noise(t, acc, band_hz=band, windows=windows)["band_rms_m_s2"]
           for fig, band in BANDS_HZ.items()}
    out["broadband"] = logfigures.accel_noise(t, acc, windows=windows)["broadband_rms_m_s2"]
    return out


def real_noise(hovers: list[Hover]) -> dict:
    """Median over the payload-off logs of each figure per axis."""
    off = [h for h in hovers if not h.payload_on]
    if not off:
        raise FlightDataError(f"{hovers[0].file}: noise: no hover without the payload; the accelerometer's own noise "
                              f"needs a hover with nothing swinging")
    return {fig: np.median([h.noise[fig] for h in off], axis=0) for fig in FIGURES}, [h.file for h in off]


def fit_noise(target: dict, motion: dict, unit: dict) -> dict:
    """Levels {part: (3,)} so that motion^2 + sum level^2 unit^2 fits target^2 per axis (NNLS on the
    variances; every figure weighted by its own target, so each counts alike)."""
    from scipy.optimize import nnls
    levels = {p: np.zeros(3) for p in NOISE_PARTS}
    for i in range(3):
        a = np.array([[unit[p][fig][i] ** 2 / target[fig][i] ** 2 for p in NOISE_PARTS] for fig in FIGURES])
        b = np.array([(target[fig][i] ** 2 - motion[fig][i] ** 2) / target[fig][i] ** 2 for fig in FIGURES])
        x, _ = nnls(a, b)
        for p, v in zip(NOISE_PARTS, x):
            levels[p][i] = math.sqrt(v)
    return levels


def noise_settings(levels: dict) -> dict:
    out = {"sensors.vibration_rms_m_s2": 0.0}
    for p in NOISE_PARTS:
        for i, a in enumerate(AXES):
            out[_leaf(p, a)] = float(levels[p][i])
    return out


def simulated_hover_noise(settings: dict, log_hz: float, seeds: int = NOISE_SEEDS) -> dict:
    """{figure: (3,)} of simulated payload-off hovers (the airframe flying its own gains), sampled
    as the log samples IMU; median over seeds."""
    from swingjax.flightdata import simulate
    configs = [hover_params(settings, payload_on=False, duration_s=NOISE_HOVER_S)] * seeds
    traces = simulate.run(configs, NOISE_HOVER_S, seed=0)
    figs = []
    every = max(1, int(round(100.0 / log_hz)))
    for tr in traces:
        t = tr["t_s"]
        k = slice(every - 1, None, every)
        figs.append(_noise_figures(t[k], tr["accel_frd"][k], [(SETTLE_S, float(t[-1]))]))
    return {fig: np.median([f[fig] for f in figs], axis=0) for fig in FIGURES}


# ---------------------------------------------------------------------------------------------
# Rate loop: what the flown gain sets prove

CABLE_M = 1.0


def hover_params(settings: dict, payload_on: bool, duration_s: float, payload_kg: float | None = None,
                 extra: dict | None = None, steps: bool = False) -> SimParams:
    """A hover of the airframe (1 m cable); with `steps`, the target jumps 0.3 m North and back
    (the zigzag path with one reversal) from 2 s on, so that any unstable mode shows."""
    mass = (payload_kg or settings.get("payload.mass_kg", Payload().mass_kg)) if payload_on else PAYLOAD_OFF_KG
    path = {"scenario.path": 1.0, "scenario.zigzag_start_s": 2.0, "scenario.zigzag_amp_m": 0.3,
            "scenario.zigzag_east_step_m": 0.0, "scenario.zigzag_reversals": 1.0} if steps else {"scenario.path": 0.0}
    return with_values(SimParams(), {
        **settings, "payload.mass_kg": mass, "payload.cable_length_m": CABLE_M, **path,
        "scenario.kick_force_n": 0.0, "scenario.duration_s": duration_s,
        "scenario.control_on_s": duration_s - 1.0, **(extra or {})}, where="identify hover")


def gain_sets(hovers: list[Hover]) -> list[tuple[list, dict, bool]]:
    """Distinct (files, flight settings, payload on) flown in the logs."""
    out = {}
    for h in hovers:
        s, _ = sim_settings(h.params, where=h.file)
        flight_only = {k: v for k, v in s.items() if k.startswith("flight.") or k.startswith("sensors.")}
        key = (tuple(sorted(flight_only.items())), h.payload_on)
        out.setdefault(key, ([], flight_only, h.payload_on))[0].append(h.file)
    return list(out.values())


def stable(trace) -> tuple[bool, float]:
    """(stable, tilt wobble [deg]) over the last RATE_WINDOW_S of a hover rollout."""
    t = trace["t_s"]
    tilt = np.degrees(trace["tilt_rad"][t >= t[-1] - RATE_WINDOW_S])
    if not (np.isfinite(tilt).all() and np.isfinite(trace["vehicle_ned"]).all()):
        return False, float("inf")
    wobble = float(np.std(tilt))
    return wobble <= TILT_WOBBLE_MAX_DEG, wobble


def rate_candidates(base: SimParams) -> list[dict]:
    a = base.airframe
    return [{"airframe.ixx_kgm2": float(a.ixx_kgm2) * f, "airframe.iyy_kgm2": float(a.iyy_kgm2) * f,
             "airframe.motor_tau_s": tau} for f in INERTIA_FACTORS for tau in MOTOR_TAU_S]


def fit_rate(settings: dict, hovers: list[Hover], payload_kg: float, progress=None) -> dict:
    """Which candidate inertias x motor lags fly every gain set the logs flew (one batch)."""
    from swingjax.flightdata import simulate
    base = with_values(SimParams(), settings, where="identify base")
    cands = rate_candidates(base)
    sets = gain_sets(hovers)
    jobs = [(c, s) for c in range(len(cands)) for s in range(len(sets))]
    configs = [hover_params({**settings, **sets[s][1]}, sets[s][2], RATE_HOVER_S, payload_kg, cands[c], steps=True)
               for c, s in jobs]
    if progress:
        progress(f"rate: {len(cands)} candidates x {len(sets)} flown gain sets = {len(configs)} hovers of "
                 f"{RATE_HOVER_S:g} s in one batch ...")
    traces = simulate.run(configs, RATE_HOVER_S)
    ok = np.ones(len(cands), bool)
    wobble = np.zeros((len(cands), len(sets)))
    for (c, s), tr in zip(jobs, traces):
        good, w = stable(tr)
        ok[c] &= good
        wobble[c, s] = w
    b = base.airframe
    dist = [abs(math.log(c["airframe.ixx_kgm2"] / float(b.ixx_kgm2))) + abs(math.log(c["airframe.motor_tau_s"]
                                                                                    / float(b.motor_tau_s)))
            for c in cands]
    base_ok = any(d == 0.0 and o for d, o in zip(dist, ok))
    if not ok.any():
        raise FlightDataError(f"{hovers[0].file}: rate: none of {len(cands)} candidate inertias "
                              f"({min(INERTIA_FACTORS):g}-{max(INERTIA_FACTORS):g} x {float(b.ixx_kgm2):g} kg m^2) "
                              f"x motor lags ({min(MOTOR_TAU_S):g}-{max(MOTOR_TAU_S):g} s) flies every flown gain "
                              f"set stably; the model cannot fly these logs' gains")
    choice = int(np.argmin([d if o else np.inf for d, o in zip(dist, ok)]))
    return dict(candidates=cands, sets=sets, stable=ok, wobble=wobble, choice=choice, base_stable=base_ok)


# ---------------------------------------------------------------------------------------------
# All parts

@dataclasses.dataclass
class Result:
    leaves: dict             # {dotted: (value, source, note)} for the profile
    ardupilot: dict          # {PARM name: value}
    ardupilot_note: str
    lines: list              # fit quality, per figure, for the terminal
    parts: dict              # the raw results of each part


def identify(log_paths, base_profile=None, params_from=None, payload_kg: float | None = None,
             parts=PARTS, progress=None, mocap_paths=()) -> Result:
    """Fit `parts` from the logs on top of `base_profile` (an airframe.Profile or None = params.py's estimated model);
    with `mocap_paths`, then the roll/pitch inertia and motor lag from their swing episodes (`fit_mocap`)."""
    say = progress or (lambda s: None)
    log_paths = [Path(p) for p in log_paths]
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise FlightDataError(f"--fit {unknown[0]!r}: expected some of {', '.join(PARTS)}")
    hovers = read_hovers(log_paths, say)
    # What the later parts measure is read now, so that a log or record without it is refused
    # before any part simulates (issue 28).
    swing_rows = None
    if "swing" in parts:
        from swingjax.flightdata import swing_fit
        swing_rows = swing_fit.real_swings(log_paths, say)
    mocap_rows = mocap_fit_rows([Path(p) for p in mocap_paths], say) if mocap_paths else None
    base = dict(base_profile.settings) if base_profile is not None else {}
    base_params = with_values(SimParams(), base, where="base profile")
    vehicle_kg = float(base_params.airframe.mass_kg)
    payload_kg = float(base_params.payload.mass_kg) if payload_kg is None else float(payload_kg)
    source_log = Path(params_from) if params_from is not None else log_paths[0]
    flown = next((h for h in hovers if h.file == source_log.name), None)
    flown_params = flown.params if flown is not None else dataflash.read_dataflash(source_log, types=("PARM",)).params
    ardupilot = {k: float(v) for k, v in flown_params.items() if k in AP_PARAMS}
    ap_settings, _ = sim_settings(ardupilot, where=str(source_log))
    settings = {**base, **ap_settings}
    leaves, lines, results = {}, [], {}
    lines.append(f"logs: {len(hovers)}; payload off: {', '.join(h.file for h in hovers if not h.payload_on) or '-'}; "
                 f"payload on: {', '.join(h.file for h in hovers if h.payload_on) or '-'}")

    if "thrust" in parts:
        th = fit_thrust(hovers, vehicle_kg, payload_kg)
        results["thrust"] = th
        note = (f"hover command {th['command_off']:.3f} without ({th['n_off']} logs) and {th['command_on']:.3f} with "
                f"the payload ({th['n_on']} logs), {vehicle_kg:g} + {payload_kg:g} kg")
        leaves["airframe.rotor_thrust_max_n"] = (th["rotor_thrust_max_n"], "fit", note + "; per rotor at MOT_BAT_VOLT_MAX")
        leaves["airframe.true_thrust_expo"] = (th["true_thrust_expo"], "fit", note + f"; +- {th['expo_uncertainty']:.2f} "
                                               f"for +-0.02 kg of payload or the commands' spread (fit {th['expo_unbounded']:.3f})")
        settings.update({"airframe.rotor_thrust_max_n": th["rotor_thrust_max_n"],
                         "airframe.true_thrust_expo": th["true_thrust_expo"]})
        sens = ", ".join(f"{k}: e {v:.2f}" for k, v in th["sensitivity"].items())
        implied = ", ".join(f"e {e:g}: {m:.3f} kg" for e, m in th["implied_payload_kg"].items())
        by_expo = ", ".join(f"MOT_THST_EXPO {e:g}: {r:.3f}" for e, r in th["command_off_by_expo"].items())
        bounded = ("" if th["true_thrust_expo"] == th["expo_unbounded"] else
                   f"; the two hovers alone give {th['expo_unbounded']:.3f}, past the model's [0, 1] by less than "
                   f"their uncertainty, so the bound")
        lines += [f"thrust: T_max {th['rotor_thrust_max_n']:.2f} N per rotor, curve expo {th['true_thrust_expo']:.3f} "
                  f"+- {th['expo_uncertainty']:.2f} (hover commands {th['command_off']:.3f} / {th['command_on']:.3f}; "
                  f"spread of the commands {th['spread']:.3f}{bounded})",
                  f"  payload-off command by expo ({by_expo}): the expo is ArduPilot's linearisation, the rotors "
                  f"do not change with it",
                  f"  how well two weights fix the expo: {sens}",
                  f"  the payload each expo implies: {implied}"]

    if "shaping" in parts:
        sh = shaping_figure(log_paths, float(with_values(SimParams(), settings).flight.input_tc_s))
        results["shaping"] = sh
        stage = 0.0 if sh["order"] == "first" else 1.0
        note = (f"PSCN/PSCE TAN -> AN at {sh['n']} frequencies in {sh['band_hz'][0]:g}-{sh['band_hz'][1]:g} Hz: phase "
                f"error {sh['phase_rms_deg']['first']:.1f} deg RMS to 1/(1 + TC s), "
                f"{sh['phase_rms_deg']['second']:.1f} deg to the second order")
        leaves["flight.shaping_rate_stage"] = (stage, "log", note)
        settings["flight.shaping_rate_stage"] = stage
        lines.append(f"shaping: {sh['order']} order ({note}; gain error {sh['gain_rms']['first']:.1%} / "
                     f"{sh['gain_rms']['second']:.1%})")

    if "rate" in parts:
        rt = fit_rate(settings, hovers, payload_kg, say)
        results["rate"] = rt
        c = rt["candidates"][rt["choice"]]
        ok = [cc for cc, o in zip(rt["candidates"], rt["stable"]) if o]
        i_rng = (min(x["airframe.ixx_kgm2"] for x in ok), max(x["airframe.ixx_kgm2"] for x in ok))
        tau_rng = (min(x["airframe.motor_tau_s"] for x in ok), max(x["airframe.motor_tau_s"] for x in ok))
        kept = "the base values fly them" if rt["base_stable"] else "the stable candidate nearest the base"
        note = (f"{int(rt['stable'].sum())} of {len(rt['candidates'])} candidates fly all {len(rt['sets'])} flown gain "
                f"sets (Ixx {i_rng[0]:.4g}-{i_rng[1]:.4g} kg m^2, motor lag {tau_rng[0]:g}-{tau_rng[1]:g} s "
                f"among them); {kept}; a bound, not a fit")
        src = "estimate" if rt["base_stable"] else "fit"
        for k in ("airframe.ixx_kgm2", "airframe.iyy_kgm2", "airframe.motor_tau_s"):
            leaves[k] = (c[k], src, note)
        settings.update(c)
        lines.append(f"rate: {note}")
        for (files, _, on), w in zip(rt["sets"], rt["wobble"][rt["choice"]]):
            lines.append(f"  gain set of {', '.join(files)} (payload {'on' if on else 'off'}): tilt wobble "
                         f"{w:.2f} deg (limit {TILT_WOBBLE_MAX_DEG:g})")

    if "noise" in parts:
        target, files = real_noise(hovers)
        log_hz = float(np.median([h.imu_hz for h in hovers]))
        say(f"noise: the sensor chain's parts at {log_hz:.1f} Hz, a noise-free hover, the fit, a check ...")
        unit = {}
        for p in NOISE_PARTS:
            vals = {**_noise_off(), **{_leaf(p, a): 1.0 for a in AXES}}
            unit[p] = sensor_chain_figures(vals, log_hz, 600.0, seed=1)
        quiet = {**settings, **_noise_off()}
        motion = simulated_hover_noise(quiet, log_hz)
        # The vehicle answers its own noise (the altitude loop flies on the accelerometer, which
        # lowers the z band): fit, fly, and fit again against the targets scaled by what the
        # closed loop kept, until the flown figures are within NOISE_TOLERANCE.
        asked = dict(target)
        for _ in range(NOISE_ITERATIONS):
            levels = fit_noise(asked, motion, unit)
            check = simulated_hover_noise({**settings, **noise_settings(levels)}, log_hz)
            worst = max(float(np.max(np.abs(np.log(check[f] / target[f])))) for f in FIGURES)
            if worst < math.log(1.0 + NOISE_TOLERANCE):
                break
            asked = {f: asked[f] * target[f] / check[f] for f in FIGURES}
        settings.update(noise_settings(levels))
        results["noise"] = dict(target=target, motion=motion, unit=unit, levels=levels, check=check, files=files)
        note = f"fit: swing band, 1.5-4 Hz and broadband RMS per axis of the payload-off hovers ({len(files)} logs)"
        for k, v in noise_settings(levels).items():
            leaves[k] = (v, "fit" if k != "sensors.vibration_rms_m_s2" else "log",
                         note if k != "sensors.vibration_rms_m_s2" else "replaced by the measured noise below")
        lines.append(f"noise ({', '.join(files)}), sim / log per axis x y z:")
        for fig in FIGURES:
            r = check[fig] / target[fig]
            lines.append(f"  {fig:9s} log {' '.join(f'{v:.3f}' for v in target[fig])} m/s^2, sim "
                         f"{' '.join(f'{v:.3f}' for v in check[fig])}, ratio {' '.join(f'{v:.2f}' for v in r)}")
        raw = np.sqrt(levels["white"] ** 2 + 1.25 * levels["tone"] ** 2)
        vibe = np.nanmedian([h.vibe for h in hovers if not h.payload_on], axis=0)
        lines.append(f"  raw vibration (white + tones at {float(with_values(SimParams(), settings).sensors.rotor_freq_hz):g} Hz) "
                     f"{' '.join(f'{v:.2f}' for v in raw)} m/s^2 RMS; the logs' VIBE (raw, above ~5 Hz) "
                     f"{' '.join(f'{v:.2f}' for v in vibe)}: where they differ, the logged broadband comes from "
                     f"below the rotor frequency, which the tones stand in for")

    if "swing" in parts:
        from swingjax.flightdata import swing_fit
        sw = swing_fit.fit_swing(log_paths, settings, payload_kg, say, rows=swing_rows)
        results["swing"] = sw
        c, d = sw["candidates"][sw["choice"]], sw["distances"][sw["choice"]]
        names = [f for f, _, _ in swing_fit.TARGETS + swing_fit.CHECKS]
        note = (f"fit: attitude tracking (ATT.DesPitch -> Pitch, 0.3-1.5 Hz) of the swinging logs "
                f"{', '.join(r['file'] for r in sw['rows'])} under their own gains; best of {len(sw['candidates'])} "
                f"hook x inertia candidates, distance in units of the targets: "
                + ", ".join(f"{n} {v:.2f}" for n, v in zip(names, d)) + " (tau, freq: checks, not fitted)")
        for k, v in c.items():
            leaves[k] = (v, "fit", note)
        settings.update(c)
        lines.append(f"swing: {len(sw['candidates'])} candidates x {len(sw['rows'])} logs; the logs: "
                     + "; ".join(f"{r['file']} pitch {r['pitch_gain']:.2f} at {r['pitch_phase_deg']:+.0f} deg, "
                                 f"tau {r['tau_s']:.2f} s at {r['freq_hz']:.3f} Hz" for r in sw["rows"]))
        order = np.argsort(np.sqrt(np.mean(np.square(sw["distances"][:, :len(swing_fit.TARGETS)]), axis=1)))
        for i in order[:8]:
            cc = sw["candidates"][i]
            sims = sw["sims"][i]
            lines.append(f" {'*' if i == sw['choice'] else ' '} hook {cc['airframe.hook_below_cg_m']:g} m, Ixx "
                         f"{cc['airframe.ixx_kgm2']:.4f} kg m^2: " + ", ".join(f"{n} {v:.2f}" for n, v in
                                                                              zip(names, sw["distances"][i]))
                         + "; tau per log " + " ".join(f"{o.get('tau_s', float('nan')):.2f}" for o in sims) + " s")

    if mocap_paths:
        mc = fit_mocap([Path(p) for p in mocap_paths], settings, payload_kg, say, rows=mocap_rows)
        results["mocap"] = mc
        c = mc["candidates"][mc["choice"]]
        d = mc["distances"][mc["choice"]]
        figs = ", ".join(f"{f} {d[i]:.2f}" for i, (f, _, _) in enumerate(MOCAP_TARGETS))
        note = (f"fit: MoCap {MOCAP_FIT_CABLE_M:g} m episodes ({len(mc['rows'])} in {len(mc['files'])} records; best "
                f"of {len(mc['candidates'])} candidates, distance in units of issue 15's targets: {figs})")
        for k, v in c.items():
            leaves[k] = (v, "fit", note)
        settings.update(c)
        lines.append(f"mocap: {len(mc['candidates'])} candidates x {len(mc['rows'])} episodes of the "
                     f"{MOCAP_FIT_CABLE_M:g} m cable ({', '.join(mc['files'])}); real medians "
                     + ", ".join(f"{f} {mc['real'][f]:.3g}" for f, _, _ in MOCAP_TARGETS))
        order = np.argsort(np.sqrt(np.mean(np.square(mc["distances"]), axis=1)))
        for i in order:
            cc, s = mc["candidates"][i], mc["sims"][i]
            mark = "*" if i == mc["choice"] else " "
            lines.append(f" {mark} Ixx {cc['airframe.ixx_kgm2']:.4f} kg m^2, motor lag {cc['airframe.motor_tau_s']:g} s: "
                         + ", ".join(f"{f} {s[f]:.3g} ({mc['distances'][i][k]:.2f})"
                                     for k, (f, _, _) in enumerate(MOCAP_TARGETS))
                         + (f"; {mc['failed'][i]} failed" if mc["failed"][i] else ""))
        met = bool(np.all(d <= 1.0))
        lines.append(f"  the best {'meets' if met else 'misses'} the targets at {MOCAP_FIT_CABLE_M:g} m"
                     + ("" if met else f" (figures past 1: {', '.join(f for k, (f, _, _) in enumerate(MOCAP_TARGETS) if d[k] > 1.0)})"))

    leaves.setdefault("airframe.mass_kg", (vehicle_kg, *base_profile.sources.get("airframe.mass_kg", ("estimate", "")))
                      if base_profile is not None else (vehicle_kg, "paper", "Table 2: approximately 1.4 kg"))
    leaves.setdefault("payload.mass_kg", (payload_kg, "paper", "the payload of the payload-on logs (nominal)"))
    note = f"PARM of {source_log.name}"
    return Result(leaves=leaves, ardupilot=ardupilot, ardupilot_note=note, lines=lines, parts=results)


def profile_text(result: Result, name: str, title: str, base_profile=None, notes: str = "") -> str:
    """The identified profile: the base profile's leaves, those identified replacing them."""
    from swingjax.settings.airframe import PLANT_GROUPS, dumps
    leaves = {}
    if base_profile is not None:
        for dotted, value in base_profile.settings.items():
            if dotted in base_profile.sources and dotted.partition(".")[0] in PLANT_GROUPS:
                if any(p.dotted == dotted for p in AP_TABLE):
                    continue
                leaves[dotted] = (value, *base_profile.sources[dotted])
    leaves.update(result.leaves)
    return dumps(name, title, leaves, result.ardupilot, ("log", result.ardupilot_note), notes)


# ---------------------------------------------------------------------------------------------
# MoCap: the plant parameters the logs leave open, from the swing episodes as flown

MOCAP_FIT_CABLE_M = 1.0      # fit on the episodes of this cable (the others are left for validation)
MOCAP_INERTIA_KGM2 = (0.0045, 0.0063, 0.0089, 0.0126, 0.0178)   # the rate part's stable range (0.0045-0.0126)
MOCAP_MOTOR_TAU_S = (0.02, 0.04, 0.06)                           # and one step past it
# Figures and how far the model may be from the flights' median: issue 15's targets at 1.0 m
# (tau 20 %, pivot ratio 50 %, phase 30 deg, frequency 3 %). A figure's distance is its error in
# units of its target, so a candidate within every target has every distance <= 1.
MOCAP_TARGETS = (("tau_s", "ratio", 0.2), ("pivot_ratio_x", "ratio", 0.5),
                 ("pivot_phase_x_deg", "diff", 30.0), ("freq_x_hz", "ratio", 0.03))


def score_candidates(real: dict, sims: list[dict], targets=MOCAP_TARGETS) -> np.ndarray:
    """(candidates, figures) distances of each candidate's medians to the real medians."""
    return np.array([[figure_distance(real[f], s.get(f, float("nan")), how, tol) for f, how, tol in targets]
                     for s in sims])


def _median(values) -> float:
    x = np.asarray(values, float)
    x = x[~np.isnan(x)]              # inf (no decay) counts, NaN (no figure) does not
    return float(np.median(x)) if x.size else float("nan")


def mocap_fit_rows(paths, progress=None) -> list[dict]:
    """The measured episodes of the fit cable; a record without a measurable episode is refused."""
    from swingjax.flightdata import as_flown, episodes
    rows = []
    for path in paths:
        r, files = as_flown.real_episodes([Path(path)], progress)
        if not r:
            raise FlightDataError(f"{path}: no measurable swing episode ({files[0]['note'] or 'none found'}); "
                                  f"the MoCap fit needs released swings")
        rows += r
    labels = episodes.length_groups(np.array([r["marker_distance_m"] for r in rows]))
    groups = {g: float(np.median([r["marker_distance_m"] for r, l in zip(rows, labels) if l == g])) for g in set(labels)}
    fit = min(groups, key=lambda g: abs(groups[g] - MOCAP_FIT_CABLE_M))
    if abs(groups[fit] - MOCAP_FIT_CABLE_M) > 0.1 * MOCAP_FIT_CABLE_M:
        raise FlightDataError(f"{paths[0]}: mocap: no episode of the {MOCAP_FIT_CABLE_M:g} m cable (the nearest: "
                              f"{groups[fit]:.2f} m marker distance)")
    return [r for r, l in zip(rows, labels) if l == fit]


def mocap_candidates() -> list[dict]:
    return [{"airframe.ixx_kgm2": i, "airframe.iyy_kgm2": i, "airframe.motor_tau_s": tau}
            for i in MOCAP_INERTIA_KGM2 for tau in MOCAP_MOTOR_TAU_S]


def fit_mocap(paths, settings: dict, mass_kg: float, progress=None, rows=None) -> dict:
    """Every candidate x every fit episode, simulated as flown in one batch; the candidate nearest
    the flights' medians of MOCAP_TARGETS."""
    from swingjax.flightdata import as_flown, simulate
    say = progress or (lambda s: None)
    rows = mocap_fit_rows(paths, say) if rows is None else rows
    cands = mocap_candidates()
    configs = [as_flown.episode_config(r, {**settings, **c}, mass_kg) for c in cands for r in rows]
    say(f"mocap: {len(cands)} candidates x {len(rows)} episodes = {len(configs)} rollouts of "
        f"{as_flown.DURATION_S:g} s in one batch ...")
    traces = simulate.run(configs, as_flown.DURATION_S)
    real = {f: _median([r[f] for r in rows]) for f, _, _ in MOCAP_TARGETS}
    sims, failed = [], []
    for c in range(len(cands)):
        outs = [as_flown.simulated_episode(tr, r) for tr, r in zip(traces[c * len(rows):(c + 1) * len(rows)], rows)]
        ok = [o for o in outs if not o.get("sim_note")]
        failed.append(len(outs) - len(ok))
        sims.append({f: (_median([o[f"sim_{f}"] for o in ok]) if ok else float("nan")) for f, _, _ in MOCAP_TARGETS})
    dist = score_candidates(real, sims)
    dist[np.array(failed) > len(rows) // 2] = np.inf   # most episodes diverged: not a model of these flights
    choice = pick_candidate(dist)
    return dict(candidates=cands, rows=rows, real=real, sims=sims, failed=failed, distances=dist, choice=choice,
                files=sorted({r["file"] for r in rows}))
