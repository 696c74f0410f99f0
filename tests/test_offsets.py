"""AC_PosControl's NE position/velocity/acceleration offsets (flight.update_offsets).

The Lua applet calls poscontrol:set_posvelaccel_offset(0, 0, g tan(angle)) every 10 ms. The
JAX model is checked against
  * an independent float64 transcription of ArduPilot 4.6's NE_update_offsets and
    shape_pos_vel_accel_xy / shape_vel_accel_xy / shape_accel_xy / sqrt_controller
    (AP_Math/control.cpp), written from the C++ and not from flight.py;
  * limits derived by hand: the jerk-limited rise, the equilibrium of a constant offset, the
    run-away above the shaping accel, the 3 s timeout, and the small-signal transfer function
    A/U = s^2 (1 + K_a c dt) / (s^2 + K_a s + K_a K_v), K_a = jerk/accel, K_v = jerk/(2 accel),
    c dt the mean lead of the integrated velocity target between two script calls;
and in the closed loop: with inject_accel = 0 the rollout is bit-identical to the flight stack
before the offsets were modelled (git commit 1baffcb).
"""

import importlib.util
import math
import subprocess
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from swingjax.sim import flight, rollout
from swingjax.sim.params import DT, FlightStack, SimParams, replace, with_values
from swingjax.sim.filters import lowpass_alpha

SCRIPT_LOOPS = 4  # the applet's 10 ms update: one set_posvelaccel_offset call per 4 loops
N_LOOPS = 8000  # 20 s: every case has the same length, so one compile
FP = FlightStack()
A_MAX, J_MAX, V_MAX = FP.shape_accel_xy_m_s2, FP.shape_jerk_xy_m_s3, FP.shape_vel_xy_m_s
K_A = J_MAX / A_MAX  # shape_vel_accel_xy's velocity gain [1/s]
K_V = 0.5 * J_MAX / A_MAX  # shape_pos_vel_accel_xy's position gain [1/s]
SINE_AMP = 0.5  # m/s^2, ~2.9 deg of lean: a correction of k_c 0.3 on a ~2 N swing force
FREQS_HZ = (0.4, 0.5, 0.7)
WINDOW_S = 10.0  # last 10 s: 4, 5, 7 whole periods; the transient (e^-t) is gone by then


# ---------------------------------------------------------------------------------------------
# Independent reference: ArduPilot 4.6 AP_Math/control.cpp and AC_PosControl, float64 numpy.


def _ap_sqrt_controller(error, p, second_ord_lim, dt):
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error else 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(2.0 * second_ord_lim * (error - linear_dist / 2.0))
        elif error < -linear_dist:
            rate = -math.sqrt(2.0 * second_ord_lim * (-error - linear_dist / 2.0))
        else:
            rate = error * p
    return min(max(rate, -abs(error) / dt), abs(error) / dt)


def _ap_sqrt_controller_2d(error, p, second_ord_lim, dt):
    length = np.linalg.norm(error)
    if not length > 0.0:
        return np.zeros(2)
    return error * (_ap_sqrt_controller(length, p, second_ord_lim, dt) / length)


def _ap_limit_length(v, max_length):
    length = np.linalg.norm(v)
    return v * (max_length / length) if (length > max_length and length > 0.0) else v


def _ap_shape_pos_vel_accel_xy(pos_in, vel_in, accel_in, pos, vel, accel, vel_max, accel_max, jerk_max, dt):
    # shape_pos_vel_accel_xy, limit_total = false
    vel_target = _ap_sqrt_controller_2d(pos_in - pos, 0.5 * jerk_max / accel_max, 0.5 * accel_max, dt)
    if vel_max > 0.0:
        vel_target = _ap_limit_length(vel_target, vel_max)
    vel_target = vel_target + vel_in
    # shape_vel_accel_xy, limit_total_accel = false
    accel_target = _ap_sqrt_controller_2d(vel_target - vel, jerk_max / accel_max, jerk_max, dt)
    if not np.any(vel_target):
        accel_target = _ap_limit_length(accel_target, accel_max)
    else:
        unit = vel_target / np.linalg.norm(vel_target)
        accel_dir = unit @ accel_target
        accel_cross = accel_target - unit * accel_dir
        if accel_dir ** 2 <= accel_cross @ accel_cross:
            accel_target = _ap_limit_length(accel_target, accel_max)
        else:
            accel_cross = _ap_limit_length(accel_cross, accel_max / math.sqrt(2.0))
            accel_max_dir = math.sqrt(max(accel_max ** 2 - accel_cross @ accel_cross, 0.0))
            accel_dir = min(max(accel_dir, -accel_max_dir), accel_max_dir)
            accel_target = accel_cross + unit * accel_dir
    accel_target = accel_target + accel_in
    # shape_accel_xy
    return accel + _ap_limit_length(accel_target - accel, jerk_max * dt)


def reference_offsets(accel_cmd, set_flags, dt=DT, timeout_ms=3000.0):
    """NE_update_offsets per loop after an optional set_posvelaccel_offset(0, 0, accel).

    Returns (n, 6, 2): offset target pos/vel/accel and actual pos/vel/accel after each loop."""
    tp, tv, ta = np.zeros(2), np.zeros(2), np.zeros(2)
    p, v, a = np.zeros(2), np.zeros(2), np.zeros(2)
    set_ms, out = 0.0, np.zeros((len(accel_cmd), 6, 2))
    for k in range(len(accel_cmd)):
        now_ms = k * dt * 1000.0
        if set_flags[k]:
            tp, tv, ta, set_ms = np.zeros(2), np.zeros(2), np.asarray(accel_cmd[k], float), now_ms
        if now_ms - set_ms > timeout_ms + 1e-6:
            tp, tv, ta = np.zeros(2), np.zeros(2), np.zeros(2)
        tp, tv = tp + tv * dt + ta * 0.5 * dt * dt, tv + ta * dt  # update_pos_vel_accel_xy
        p, v = p + v * dt + a * 0.5 * dt * dt, v + a * dt
        a = _ap_shape_pos_vel_accel_xy(tp, tv, ta, p, v, a, V_MAX, A_MAX, J_MAX, dt)
        out[k] = (tp, tv, ta, p, v, a)
    return out


# ---------------------------------------------------------------------------------------------
# The JAX side: flight.update_offsets scanned over the loops, all cases in one vmapped compile.


def _jax_offsets(accel_cmd, set_flags, fp):
    def loop(o, x):
        accel, flag = x
        command = flight.Command(pos_target_ned=jnp.zeros(3), yaw_target_rad=jnp.zeros(()),
                                 corr_euler=jnp.zeros(2), corr_mode=jnp.zeros(()),
                                 accel_offset_ne=accel, offset_set=flag)
        o = flight.update_offsets(o, command, fp, DT)
        return o, jnp.stack([o.target_pos, o.target_vel, o.target_acc, o.pos, o.vel, o.acc])
    return jax.lax.scan(loop, flight.offsets_init(), (accel_cmd, set_flags))[1]


def _held_sine(f_hz, amp, every=SCRIPT_LOOPS):
    """What the applet sends: a sine evaluated at each call and held until the next."""
    k_call = (np.arange(N_LOOPS) // every) * every
    return amp * np.sin(2.0 * np.pi * f_hz * k_call * DT)


def _case(accel_n, accel_e=None, flags=None):
    accel_e = np.zeros(N_LOOPS) if accel_e is None else accel_e
    flags = (np.arange(N_LOOPS) % SCRIPT_LOOPS == 0) if flags is None else flags
    return np.stack([accel_n, accel_e], -1), flags


def _once_then_silent():
    flags = np.zeros(N_LOOPS, bool)
    flags[0] = True
    return flags


CASES = {
    **{f"sine_{f}hz": _case(_held_sine(f, SINE_AMP)) for f in FREQS_HZ},
    **{f"sine_{f}hz_every_loop": _case(_held_sine(f, SINE_AMP, every=1), flags=np.ones(N_LOOPS, bool))
       for f in FREQS_HZ},
    # 2 m/s^2 at 0.5 Hz changes at 2 pi f A = 6.3 m/s^3 > the 5 m/s^3 jerk limit
    "sine_0.5hz_large": _case(_held_sine(0.5, 2.0)),
    "step_1": _case(np.ones(N_LOOPS)),
    "step_1_every_loop": _case(np.ones(N_LOOPS), flags=np.ones(N_LOOPS, bool)),
    "step_above_accel_limit": _case(np.full(N_LOOPS, 3.0)),
    # both axes at once: the vector norms of the 2-D shaper matter, and the correction
    # exceeds the accel limit with a cross-track part (~1400 loops of the corner rule)
    "diagonal": _case(_held_sine(0.5, 2.2), np.where(np.arange(N_LOOPS) * DT < 6.0, -2.0, 0.8)),
    "set_once": _case(np.full(N_LOOPS, 0.2), flags=_once_then_silent()),
}
NAMES = list(CASES)


@pytest.fixture(scope="module")
def runs():
    accel = jnp.asarray(np.stack([CASES[n][0] for n in NAMES]), jnp.float32)
    flags = jnp.asarray(np.stack([CASES[n][1] for n in NAMES]), jnp.float32)
    fp = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), FP)
    out = jax.jit(jax.vmap(_jax_offsets, in_axes=(0, 0, None)))(accel, flags, fp)
    out = np.asarray(out, np.float64)
    return {n: (out[i], reference_offsets(*CASES[n])) for i, n in enumerate(NAMES)}


def _gain_phase(y, u, f_hz):
    """Fundamental of y relative to u over the last WINDOW_S: (gain, phase in deg, + = lead)."""
    t = np.arange(N_LOOPS) * DT
    m = t >= t[-1] + DT - WINDOW_S
    e = np.exp(-2j * np.pi * f_hz * t[m])
    h = np.sum(y[m] * e) / np.sum(u[m] * e)
    return abs(h), math.degrees(np.angle(h))


def _analytic(f_hz, loops_per_call):
    # Between two calls the velocity target grows by accel dt each loop: on average it leads
    # by c dt accel with c = (n + 1) / 2, which the shaper adds to its velocity correction.
    s = 2j * np.pi * f_hz
    c = 0.5 * (loops_per_call + 1)
    h = s * s * (1.0 + K_A * c * DT) / (s * s + K_A * s + K_A * K_V)
    return abs(h), math.degrees(np.angle(h))


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_matches_the_independent_reference(runs, name):
    got, ref = runs[name]
    scale = np.maximum(np.max(np.abs(ref), axis=0), 1.0)  # per quantity and axis
    # float32 against float64 over 8000 loops, relative to each quantity's largest value:
    # 2e-5 in the linear cases (measured <= 1e-6); 1e-4 where the corner rule and the jerk
    # limit switch every few loops (measured 3e-5); the run-away offset sums 8000 float32
    # position steps up to ~100 m (ulp 8e-6 m), hence 2e-4 there (measured 8e-5; ArduPilot
    # keeps positions in double where postype_t is double).
    tol = {"step_above_accel_limit": 2e-4, "diagonal": 1e-4}.get(name, 2e-5)
    err = np.max(np.abs(got - ref), axis=0) / scale
    assert np.all(err < tol), (name, err)


def test_the_reference_is_not_trivial(runs):
    """Every case moves the actual offset well away from zero, and the cases differ."""
    for name in NAMES:
        _, ref = runs[name]
        assert np.max(np.abs(ref[:, 5])) > 0.1, name
    assert np.max(np.abs(runs["step_1"][1][:, 3] - runs["step_1_every_loop"][1][:, 3])) > 1e-3


def test_step_rises_at_the_jerk_limit_and_settles_at_a_position_offset(runs):
    """A constant accel offset (pos = vel = 0) is no lasting acceleration: the actual accel
    rises at the jerk limit, then the shaper brings it back to zero at a fixed position offset
    where its velocity correction cancels the feed-forward:
      K_a (K_v (p_t - p) + v_t) + a_0 = 0  ->  p = a_0 / (K_a K_v) + mean(v_t) / K_v + mean(p_t)
    with the integrated targets v_t = j a_0 dt, p_t = a_0 (j dt)^2 / 2 in loop j of a call.
    With one call per 4 loops the velocity target drops by 3 a_0 dt at each call, which
    asks for a step of K_a 3 a_0 dt = 0.015 m/s^2 > jerk dt: the jerk limit clips it once per
    call, which the formula ignores (0.07 % here)."""
    a0 = 1.0
    for name, n, rtol in (("step_1", SCRIPT_LOOPS, 1e-3), ("step_1_every_loop", 1, 1e-5)):
        got, _ = runs[name]
        pos, vel, acc = got[:, 3, 0], got[:, 4, 0], got[:, 5, 0]
        rise = np.arange(1, 41) * J_MAX * DT  # the first 0.1 s: the correction is still small
        np.testing.assert_allclose(acc[:40], rise, rtol=1e-5)
        assert np.max(np.abs(np.diff(acc))) <= J_MAX * DT * (1 + 1e-5)
        assert np.max(acc) < a0  # the correction cuts in before the command is reached
        j = np.arange(1, n + 1)
        p_ss = a0 / (K_A * K_V) + np.mean(j * a0 * DT) / K_V + np.mean(0.5 * a0 * (j * DT) ** 2)
        assert abs(pos[-1] - p_ss) < rtol * p_ss, (name, pos[-1], p_ss)
        # At rest on average over a call. Not below 1e-5 m/s: a float32 position of 0.5 m
        # (ulp 6e-8 m) no longer moves by steps v dt < 3e-8 m, so v keeps a residue.
        last_call = slice(N_LOOPS - SCRIPT_LOOPS, N_LOOPS)
        assert abs(np.mean(vel[last_call])) < 2e-5 and abs(np.mean(acc[last_call])) < 1e-4
        assert np.all(got[:, 4:, 1] == 0.0)  # nothing leaks into East


def test_a_constant_accel_above_the_shaping_limit_runs_away(runs):
    """The correction is limited to shape_accel_xy: an offset of 3 m/s^2 against 2.5 keeps
    accelerating the offset path at 0.5 m/s^2 for as long as the script holds it."""
    got, _ = runs["step_above_accel_limit"]
    tail = slice(N_LOOPS - 400, N_LOOPS)
    np.testing.assert_allclose(got[tail, 5, 0], 3.0 - A_MAX, atol=1e-4)
    speed_gain = got[-1, 4, 0] - got[N_LOOPS - 400, 4, 0]
    assert abs(speed_gain - (3.0 - A_MAX) * 399 * DT) < 1e-3
    assert got[-1, 3, 0] > 50.0  # metres of position offset after 20 s


def test_offset_targets_integrate_between_calls_and_time_out_after_3_s(runs):
    got, _ = runs["set_once"]
    k = np.arange(N_LOOPS)
    live = k <= round(flight.OFFSET_TARGET_TIMEOUT_S / DT)  # 3000 ms after the call: 1200 loops
    t = (k + 1) * DT  # the targets are integrated once in the loop of the call already
    np.testing.assert_allclose(got[live, 1, 0], 0.2 * t[live], rtol=1e-5)
    np.testing.assert_allclose(got[live, 0, 0], 0.5 * 0.2 * t[live] ** 2, rtol=1e-4)
    assert np.all(got[live, 2, 0] == np.float32(0.2))
    assert np.all(got[~live, :3] == 0.0)
    # the actual offset follows the moving target, then is shaped back to zero
    assert got[1200, 3, 0] > 0.3
    assert abs(got[-1, 3, 0]) < 1e-3 and abs(got[-1, 5, 0]) < 1e-3


@pytest.mark.parametrize("f_hz", FREQS_HZ)
def test_sine_gain_and_phase(runs, f_hz):
    """Actual against commanded accel offset at the swing frequencies: close to unity gain
    with a phase LEAD (the high-pass of a path that must return to zero offset)."""
    for name, n in ((f"sine_{f_hz}hz", SCRIPT_LOOPS), (f"sine_{f_hz}hz_every_loop", 1)):
        got, ref = runs[name]
        u = CASES[name][0][:, 0]
        gain, phase = _gain_phase(got[:, 5, 0], u, f_hz)
        gain_ref, phase_ref = _gain_phase(ref[:, 5, 0], u, f_hz)
        gain_an, phase_an = _analytic(f_hz, n)
        print(f"{name}: gain {gain:.4f} phase {phase:+.2f} deg (reference {gain_ref:.4f} "
              f"{phase_ref:+.2f}, analytic {gain_an:.4f} {phase_an:+.2f})")
        assert abs(gain - gain_ref) < 1e-4 and abs(phase - phase_ref) < 0.01
        # the analytic form is continuous-time; the loop's own steps add < 0.5 % and 0.2 deg
        assert abs(gain / gain_an - 1.0) < 0.015 and abs(phase - phase_an) < 0.6
        assert phase > 20.0


def test_a_large_sine_is_jerk_limited_and_loses_its_lead(runs):
    got, ref = runs["sine_0.5hz_large"]
    u = CASES["sine_0.5hz_large"][0][:, 0]
    gain, phase = _gain_phase(got[:, 5, 0], u, 0.5)
    _, phase_small = _gain_phase(runs["sine_0.5hz"][0][:, 5, 0], CASES["sine_0.5hz"][0][:, 0], 0.5)
    print(f"0.5 Hz, 2 m/s^2: gain {gain:.4f} phase {phase:+.2f} deg (0.5 m/s^2: {phase_small:+.2f})")
    assert np.max(np.abs(np.diff(got[:, 5, 0]))) <= J_MAX * DT * (1 + 1e-5)
    assert phase < phase_small - 10.0


# ---------------------------------------------------------------------------------------------
# Closed loop: without the accel injection nothing changed.

BEFORE_OFFSETS = "1baffcb"  # the last commit whose flight.py added the accel offset directly


def _flight_before_offsets():
    root = Path(__file__).resolve().parents[1]
    try:
        src = subprocess.run(["git", "show", f"{BEFORE_OFFSETS}:swingjax/flight.py"], cwd=root,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"git history with commit {BEFORE_OFFSETS} not available")
    # Its imports in today's layout (swingjax/ was flat then).
    for module in ("frames", "params"):
        src = src.replace(f"from swingjax import {module}", f"from swingjax.sim import {module}")
    src = src.replace("from swingjax.params import", "from swingjax.sim.params import")
    spec = importlib.util.spec_from_loader("swingjax_flight_before_offsets", loader=None)
    old = importlib.util.module_from_spec(spec)
    exec(compile(src, f"{BEFORE_OFFSETS}:swingjax/sim/flight.py", "exec"), old.__dict__)
    # The rollout passes the new set_posvelaccel_offset fields; the old Command lacks them, so
    # the old module gets a Command that carries them (and ignores them, as the old code did).
    import dataclasses
    from swingjax.sim.params import pytree_dataclass

    @pytree_dataclass
    class Command(old.Command):
        pos_offset_ne: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.zeros(2))
        vel_offset_ne: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.zeros(2))
        offset_set: jnp.ndarray = dataclasses.field(default_factory=lambda: jnp.ones(()))

    old.Command = Command
    return old


@pytest.mark.slow
def test_without_accel_injection_the_rollout_is_bit_identical(monkeypatch, compiled_rollout):
    base = {"sensors.vibration_rms_m_s2": 1.0, "scenario.control_on_s": 1.0,
            "scenario.kick_time_s": 0.2, "damper.fade_th_n": 0.3, "damper.kc": 0.3,
            "flight.corr_mode": 1.0}
    cases = [with_values(SimParams(), {**base, "damper.inject_accel": v}) for v in (0.0, 1.0)]
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    new = compiled_rollout(cases, keys, 4.0)
    monkeypatch.setattr(rollout, "flight", _flight_before_offsets())
    old = compiled_rollout.fresh()(cases, keys, 4.0)   # the same shapes, traced with the patched module
    for k in new:
        np.testing.assert_array_equal(new[k][0], old[k][0], err_msg=k)
    # ... while with the injection the shaped offsets change the flight
    assert np.max(np.abs(new["corr_rad"][1])) > 1e-3
    moved = np.max(np.abs(new["vehicle_ned"][1] - old["vehicle_ned"][1]))
    assert moved > 1e-3, moved


@pytest.mark.parametrize("err_m", [0.005, 0.05, 0.3])
def test_position_p_is_a_sqrt_controller_limited_by_the_modes_correction_accel(err_m):
    """Loiter's LOIT_ACC_MAX (0.5 m/s^2 in the authors' logs) softens PSC_POSXY_P 5 beyond 2 cm."""
    fp = replace(FP, pos_p=5.0, pos_corr_accel_m_s2=0.5, shape_accel_xy_m_s2=5.0)
    s = flight.init(jnp.array([err_m, 0.0, -1.0]))   # the shaped target sits at the target
    m = flight.Measurement(pos_ned=jnp.array([0.0, 0.0, -1.0]), vel_ned=jnp.zeros(3),
                           quat=jnp.array([1.0, 0.0, 0.0, 0.0]), gyro_frd=jnp.zeros(3), accel_frd=jnp.zeros(3))
    c = flight.Command(pos_target_ned=jnp.array([err_m, 0.0, -1.0]), yaw_target_rad=jnp.zeros(()),
                       corr_euler=jnp.zeros(2), corr_mode=jnp.zeros(()), accel_offset_ne=jnp.zeros(2))
    _, (_, _, _, err_f, _, _, _) = flight._position_xy(s, m, c, fp, DT)
    vel_target = float(err_f[0]) / float(lowpass_alpha(fp.vel_filt_e_hz, DT))
    expected = _ap_sqrt_controller(err_m, 5.0, 0.5, DT)
    assert vel_target == pytest.approx(expected, rel=1e-4)
    if err_m > 0.5 / 25.0:   # beyond the linear region the law is softer than the linear P
        assert vel_target < 0.85 * 5.0 * err_m
