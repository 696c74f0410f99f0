"""The applet's gain schedule (SWNG_KC_MODE 1) in Lua 5.3 against JAX.

The applet and its stand-in bindings are tests/test_applet.py's. The reference is that file's
observer and damper scan with the rollout's schedule in it, in swingjax.sim.rollout's order per step:
observer.step (or predict), mass_estimate.step on the same IMU sample, throttle and attitude with
omega = clip(mean of the two axes' omega), damper.schedule_step (with mass_estimate.heavier and
.settled), damper.step with damper.gain.

Inputs the schedule adds: the attitude quaternion (ahrs:get_quaternion(); nil = no attitude, the
reference gets NaN) and the throttle (motors:get_throttle(); nil or NaN, the reference gets NaN
for both). The throttle's age: the script reads the live throttle at every call, so the one
age it can know is how late the call is beyond its 10 ms schedule (the time it went without a
throttle sample); the reference gets max(gap - 10 ms, 0) as mass_estimate's thr_age_s. In the
rollout the age is 0, which is what the applet sees on schedule.

Traces: a closed-loop rollout with kc_mode 1 (the reference also reproduces the rollout's own
mass estimate and gain), and a synthetic 70 s trace on which every part acts: spool-up below
MEST_THR, a hovering 0.378 kg payload, NaN and nil throttle, a tilt beyond MEST_TILT and one
within it, a climb, a payload picked up (0.6 kg), scheduler gaps beyond and within MEST_STALE,
missing IMU samples and attitude, the payload dropped, a light payload for which the gain sits at
KC_MAX, a heavier one picked up (the gain falls from the period's mass, before the estimate
follows) and part of it dropped (the gain holds until the estimate has settled, then rises).

Tolerance (test_applet's reasoning, extended): the mass sample cancels the vehicle's weight in
the thrust, so its rounding is that of ~(m_L + MASS); we allow TOL_UNITS u32 sqrt(N) (max m_est
+ MASS) for the estimate, propagate it through k_c = G* m_Q / (m_L g) (the rate limiter does not
amplify a difference) and add that k_c's own rounding; the correction's tolerance takes the largest
k_c and the k_c difference. The period count and the detected-payload flag must be equal at every
step (decisions: the applet counts the period in integer milliseconds). Measured (2026-12): the
worst step of every quantity stays below 0.11 of its tolerance (FX, closed loop), the estimate and
the gain below 0.003; G_TGT 1 % larger in the applet alone exceeds the gain's 12x (0.3 %: 3.6x).
The reference's estimate and gain equal the closed-loop rollout's at every step.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import test_applet
from swingjax.sim import damper, flight, mass_estimate, observer, params, sensors

# The closed loop's thrust line is the simulated rotors' own fit (what `swingjax identify` gives a
# user for theirs): with the fork's line the estimate would be off by the vehicles' difference.
FIT = dict(zip(("observer.k_scale_kg", "observer.k_offset_kg"),
               (float(np.float32(v)) for v in sensors.thrust_model(params.SimParams()))))
CLOSED_LOOP = {**test_applet.CLOSED_LOOP, **FIT, "damper.kc_mode": 1.0}
# The synthetic trace's case: a fallback KC above KC_MAX (so its clip shows), KC_MAX low enough
# that the light payload's gain sits on it, a quick rate and filter so the schedule follows each
# payload within the trace.
SYNTH = {"damper.kc": 0.3, "damper.fade_th_n": 0.3, "damper.inject_accel": 1.0, "damper.kc_mode": 1.0,
         "damper.kc_max": 0.15, "damper.kc_min": 0.01, "damper.kc_rate": 0.2, "damper.mest_tau_s": 0.5,
         **test_applet.THRUST}
COLUMNS = test_applet.QUANTITIES + ("ML", "KC")
G = params.Observer().g_m_s2
G_IMU = 9.80665


def _quat(roll, pitch, yaw):
    """ArduPilot's 3-2-1 Euler angles -> (w, x, y, z), float32 (frames.quat_from_euler in numpy)."""
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# the applet


def run_applet(values: dict, inputs: dict) -> dict:
    """The applet over `inputs` (test_applet's, plus quat, quat_valid, thr_nil): "table" (N,
    len(COLUMNS)) of its logs and offset, "periods" and "present" from its SWNM log."""
    app = test_applet.applet_for(values)
    s, lua = app.sim, app.lua
    n = len(inputs["dt_ms"])
    table, periods, present = np.empty((n, len(COLUMNS))), np.empty(n), np.empty(n)
    for k in range(n):
        s.now_ms = s.now_ms + int(inputs["dt_ms"][k])
        s.accel = lua.table(*[float(a) for a in inputs["accel"][k]]) if inputs["valid"][k] else None
        s.throttle = None if inputs["thr_nil"][k] else float(inputs["throttle"][k])
        s.quat = lua.table(*[float(q) for q in inputs["quat"][k]]) if inputs["quat_valid"][k] else None
        s.yaw = float(inputs["yaw"][k])
        s.aux[test_applet.SWITCH_FN] = test_applet.HIGH if inputs["enabled"][k] else test_applet.LOW
        app.fn, app.delay = app._run(app.fn)
        log, sched, off = app.log(), dict(s.log["SWNM"]), app.offset()
        an, ae = (off[0], off[1]) if off is not None else (0.0, 0.0)
        table[k] = [log[q] for q in test_applet.QUANTITIES[:8]] + [an, ae, sched["ML"], sched["KC"]]
        periods[k], present[k] = sched["NP"], sched["MP"]
    assert not [t for t in app.texts() if t[1] <= 3], app.texts()
    return dict(table=table, periods=periods, present=present)


# ---------------------------------------------------------------------------------------------
# the JAX reference


def _reference(inputs, p: params.SimParams):
    k_scale, k_offset = p.observer.k_scale_kg, p.observer.k_offset_kg
    m_q, g = p.observer.mass_kg, p.observer.g_m_s2

    def body(carry, u):
        obs, dmp, mest = carry
        acc_ekf, acc, thr, quat, yaw, enabled, usable, dt, age = u
        po = params.replace(p.observer, dt_s=dt)
        f = sensors.disturbance_force(acc_ekf, thr, k_scale, k_offset, po)
        stepped, predicted = observer.step(obs, f[:2], po), observer.predict(obs, po)
        obs = jax.tree_util.tree_map(lambda a, b: jnp.where(usable, a, b), stepped, predicted)
        omega = jnp.clip(jnp.mean(obs.x[..., observer.W]), po.w_min_rad_s, po.w_max_rad_s)
        mest = mass_estimate.step(mest, thr, age, acc, quat, omega, k_scale, k_offset, m_q, g, p.damper, dt)
        present = mass_estimate.present(mest, p.damper)
        dmp = damper.schedule_step(dmp, mest.m_est_kg, present, *mass_estimate.heavier(mest, p.damper),
                                   mass_estimate.settled(mest, p.damper), p.damper, m_q, g, dt)
        force = observer.force_estimate(obs, p.damper.pred_time_s)
        dmp, (dphi, dtheta) = damper.step(dmp, force, observer.amplitude(obs), enabled, p.damper, m_q, dt)
        acc_ne = damper.accel_offset_ne(dphi, dtheta, yaw, params.GRAVITY_M_S2)
        return (obs, dmp, mest), dict(x=obs.x, force=force, gain=dmp.fade_gain, corr=jnp.stack([dphi, dtheta]),
                                      acc_ne=acc_ne, m_est=mest.m_est_kg, kc=damper.gain(dmp, p.damper),
                                      periods=mest.periods, present=present)

    init = (observer.init(p.observer), damper.init(), mass_estimate.init())
    return jax.lax.scan(body, init, inputs)[1]


@pytest.fixture(scope="module")
def reference():
    run = jax.jit(_reference)

    def ref(values: dict, inputs: dict) -> dict:
        p = params.with_values(params.SimParams(), values)
        usable, acc_ekf, dt = test_applet.ekf_inputs(inputs, p)
        nan = np.float32(np.nan)
        acc = np.where(inputs["valid"][:, None], inputs["accel"], nan).astype(np.float32)
        thr = np.where(inputs["thr_nil"], nan, inputs["throttle"]).astype(np.float32)
        quat = np.where(inputs["quat_valid"][:, None], inputs["quat"], nan).astype(np.float32)
        age = (np.maximum(inputs["dt_ms"] - 10, 0) / 1000.0).astype(np.float32)
        age[0] = 0.0  # the applet's first step has no previous one
        xs = tuple(jnp.asarray(a) for a in (acc_ekf, acc, thr, quat, inputs["yaw"],
                                            inputs["enabled"].astype(np.float32), usable, dt, age))
        out = jax.tree_util.tree_map(np.asarray, run(xs, p))
        out["table"] = np.column_stack([out["force"], out["x"][:, :, 3], out["gain"], out["corr"],
                                        out["acc_ne"], out["m_est"], out["kc"]])
        return out
    return ref


def tolerances(ref: dict, values: dict) -> np.ndarray:
    """Allowed |Lua - JAX| per column of COLUMNS (module docstring)."""
    p = params.with_values(params.SimParams(), values)
    table, m_q = ref["table"], float(p.observer.mass_kg)
    base = test_applet.TOL_UNITS * test_applet.U32 * np.sqrt(len(table))
    t_fx, t_fy, t_wx, t_wy, t_gx, t_gy = base * np.abs(table[:, :6]).max(axis=0)
    t_ml = base * (np.abs(ref["m_est"]).max() + m_q)
    # |d k_c / d m_L| = k_c / m_L where the schedule's target is inside its clip (0 on the clip)
    d = p.damper
    m = np.maximum(ref["m_est"][ref["present"] > 0.5], 1e-3)
    target = float(d.g_target) * m_q / (m * float(p.observer.g_m_s2))
    inside = (target > float(d.kc_min)) & (target < float(d.kc_max))
    per_kg = (target[inside] / m[inside]).max() if inside.any() else 0.0
    kc_max = np.abs(ref["kc"]).max()
    t_kc = base * kc_max + per_kg * t_ml
    f_max = np.abs(table[:, :2]).max(axis=0)
    t_cr = (kc_max * (t_fy + f_max[1] * t_gy) + f_max[1] * t_kc) / m_q
    t_cp = (kc_max * (t_fx + f_max[0] * t_gx) + f_max[0] * t_kc) / m_q
    t_acc = params.GRAVITY_M_S2 * (1.0 + np.tan(float(p.damper.theta_max_rad)) ** 2) * (t_cr + t_cp)
    return np.array([t_fx, t_fy, t_wx, t_wy, t_gx, t_gy, t_cr, t_cp, t_acc, t_acc, t_ml, t_kc])


def mismatch(lua: dict, ref: dict, values: dict) -> dict:
    ratio = np.abs(lua["table"] - ref["table"]).max(axis=0) / np.maximum(tolerances(ref, values), 1e-30)
    return dict(zip(COLUMNS, ratio))


def assert_parity(lua: dict, ref: dict, values: dict):
    assert np.all(np.isfinite(lua["table"]))
    ratio = mismatch(lua, ref, values)
    worst = max(ratio, key=ratio.get)
    assert ratio[worst] <= 1.0, f"{worst}: {ratio[worst]:.2f} x its tolerance ({ratio})"
    np.testing.assert_array_equal(lua["periods"], ref["periods"])
    np.testing.assert_array_equal(lua["present"], ref["present"].astype(float))


# ---------------------------------------------------------------------------------------------
# traces


@pytest.fixture(scope="module")
def closed_loop(compiled_rollout):
    """A 15 s closed-loop rollout with the schedule on, and the inputs of each of its ticks."""
    p = params.with_values(params.SimParams(), CLOSED_LOOP)
    out = compiled_rollout([p], jax.random.PRNGKey(3), float(p.scenario.duration_s))
    trace = {k: v[0] for k, v in out.items()}
    m = np.float32(p.observer.mass_kg)
    # tick 0 ran on the initial state's IMU sample at the hover throttle: recorded only in F_dist
    thr0 = np.float32(flight.hover_throttle(p.airframe, p.payload, p.flight))
    thrust0 = (np.float32(FIT["observer.k_scale_kg"]) * thr0 + np.float32(FIT["observer.k_offset_kg"])) \
        * np.float32(p.observer.g_m_s2)
    acc0 = trace["f_dist_n"][0] / m - np.array([0.0, 0.0, thrust0 / m])
    euler = np.vstack([np.zeros(3), trace["euler_rad"][:-1]])   # the attitude at the start of each tick
    n = len(trace["t_s"])
    inputs = dict(
        accel=np.vstack([acc0, trace["accel_frd"][:-1]]).astype(np.float32),
        throttle=np.append(thr0, trace["throttle"][:-1]).astype(np.float32),
        yaw=euler[:, 2].astype(np.float32), quat=_quat(euler[:, 0], euler[:, 1], euler[:, 2]),
        enabled=trace["control_on"].astype(bool), valid=np.ones(n, bool), dt_ms=np.full(n, 10),
        thr_nil=np.zeros(n, bool), quat_valid=np.ones(n, bool))
    return trace, inputs


def schedule_trace():
    """70 s at 100 Hz on which every part of the schedule acts (module docstring). The payload's
    mass m(t) sets the throttle through the thrust line; the swing is a 0.5 Hz horizontal force.
      0-2 s    throttle 0.1 (spool-up)        2-20 s  0.378 kg; 10 s NaN throttle, 11 s none
      12-14 s  25 deg roll (beyond MEST_TILT)  14-17 s 10 deg (within)   17-20 s climb at 1 m/s^2
      20-30 s  0.6 kg (picked up); 26 s the script runs 70 ms then 40 ms late; 27 s no IMU, 28 s
               no attitude
      30-40 s  0.02 kg (dropped: below MEST_LIFT)   40-50 s 0.2 kg (its gain is above KC_MAX)
      50-60.5 s 0.5 kg (picked up)                 60.5-70 s 0.35 kg (dropped to a lighter one)"""
    n, dt = 7000, 0.01
    rng = np.random.default_rng(5)
    t = np.arange(n) * dt
    m_l = np.select([t < 20.0, t < 30.0, t < 40.0, t < 50.0, t < 60.5], [0.378, 0.6, 0.02, 0.2, 0.5], 0.35)
    roll = np.where((t >= 12.0) & (t < 14.0), np.radians(25.0), 0.0)
    roll = np.where((t >= 14.0) & (t < 17.0), np.radians(10.0), roll)
    pitch = 0.05 * np.sin(2 * np.pi * 0.5 * t)
    yaw = 0.3 * np.sin(2 * np.pi * t / 50.0)
    a_up = np.where((t >= 17.0) & (t < 20.0), 1.0, 0.0)          # a climb
    quat = _quat(roll, pitch, yaw)
    # specific force: the vehicle's weight (tilted into the body frame), the climb, the swing
    down = np.column_stack([-np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)])
    swing_n = np.column_stack([3.0 * np.sin(2 * np.pi * 0.5 * t), 1.0 * np.sin(2 * np.pi * 0.5 * t + 1.0)])
    accel = -(G_IMU + a_up)[:, None] * down
    accel[:, :2] += swing_n / np.float32(params.Observer().mass_kg)
    accel[:, 2] += rng.normal(0.0, 0.05, n) + 0.2 * np.cos(2 * np.pi * 1.0 * t)  # noise, the swing's 2 omega
    # thrust along body -z holding the vehicle and the payload: (K u + K0) g cos(tilt) = (m_Q + m_L)(g + a)
    k_scale, k_off = test_applet.THRUST["observer.k_scale_kg"], test_applet.THRUST["observer.k_offset_kg"]
    thrust_kg = (params.Observer().mass_kg * (G_IMU + a_up) + m_l * (G + a_up)) / G / down[:, 2]
    throttle = (thrust_kg - k_off) / k_scale + rng.normal(0.0, 0.002, n)
    throttle[t < 2.0] = 0.1                                         # spool-up: below MEST_THR
    throttle[1000] = np.nan                                         # a NaN throttle
    thr_nil = np.zeros(n, bool)
    thr_nil[1100:1105] = True                                       # no throttle
    valid = np.ones(n, bool)
    valid[2700:2710] = False                                        # no IMU sample
    quat_valid = np.ones(n, bool)
    quat_valid[2800:2805] = False                                   # no attitude
    dt_ms = np.full(n, 10)
    dt_ms[[2600, 2650]] = [70, 40]                                  # late beyond MEST_STALE, within it
    return dict(accel=accel.astype(np.float32), throttle=throttle.astype(np.float32),
                yaw=yaw.astype(np.float32), quat=quat, enabled=t >= 3.0, valid=valid, dt_ms=dt_ms,
                thr_nil=thr_nil, quat_valid=quat_valid)


@pytest.fixture(scope="module")
def synth():
    return schedule_trace()


# ---------------------------------------------------------------------------------------------
# tests


@pytest.mark.slow
def test_reference_follows_the_rollouts_schedule(closed_loop, reference):
    """The reference over the recorded inputs gives the rollout's own mass estimate and gain (the
    attitude is rebuilt from the recorded Euler angles, so to its rounding, not bit for bit)."""
    trace, inputs = closed_loop
    ref = reference(CLOSED_LOOP, inputs)
    np.testing.assert_array_equal(ref["x"], trace["ekf_state"])
    np.testing.assert_allclose(ref["m_est"], trace["mass_est_kg"], rtol=0, atol=1e-4)
    np.testing.assert_allclose(ref["kc"], trace["kc"], rtol=0, atol=1e-4)
    # the schedule acts: a payload is estimated and the gain leaves the fallback k_c
    assert ref["present"][-1] and abs(ref["kc"][-1] - CLOSED_LOOP["damper.kc"]) > 0.02


@pytest.mark.slow
def test_parity_closed_loop_scheduled(closed_loop, reference):
    _, inputs = closed_loop
    ref = reference(CLOSED_LOOP, inputs)
    assert np.abs(ref["corr"]).max() > 0.02
    assert_parity(run_applet(CLOSED_LOOP, inputs), ref, CLOSED_LOOP)


def test_parity_synthetic_trace(synth, reference):
    ref = reference(SYNTH, synth)
    periods, m_est, kc = ref["periods"], ref["m_est"], ref["kc"]
    at = lambda s: int(round(s * 100))  # noqa: E731
    # what the trace is for: every gate and event acts on the JAX side
    assert periods[at(2.0)] == 0                                      # spool-up: nothing accepted
    assert abs(m_est[at(9.9)] - 0.378) < 0.02                         # the hovering payload
    assert periods[at(14.0) - 1] == periods[at(12.0)]                 # the tilt gate holds
    assert periods[at(17.0)] > periods[at(14.0)]                      # a 10 deg tilt passes
    assert periods[at(20.0)] <= periods[at(17.0)] + 1                 # the climb is rejected
    assert abs(m_est[at(29.9)] - 0.6) < 0.025                         # picked up: followed
    assert not ref["present"][at(39.9)]                               # dropped: no payload
    assert kc.max() <= np.float32(SYNTH["damper.kc_max"]) and kc[at(49.9)] == np.float32(SYNTH["damper.kc_max"])
    p = params.with_values(params.SimParams(), SYNTH)
    target = lambda m: float(p.damper.g_target * p.observer.mass_kg / (m * p.observer.g_m_s2))  # noqa: E731
    # 0.5 kg picked up: the gain falls from the first period's mass, below the lagging estimate's target
    assert m_est[at(53.0)] < 0.9 * 0.5 and kc[at(53.0)] < 0.95 * target(m_est[at(53.0)])
    # part dropped (0.35 kg): the gain holds while the estimate walks down, then rises to its target
    assert (kc[at(60.5):at(66.0)] == kc[at(60.5)]).all() and m_est[at(64.0)] > 0.38
    assert kc[at(69.9)] == pytest.approx(target(m_est[at(69.9)]), rel=1e-4) and kc[at(69.9)] > kc[at(60.5)] + 0.03
    assert np.abs(np.diff(kc)).max() <= SYNTH["damper.kc_rate"] * 0.05 * (1 + 1e-5)  # rate limited (a 50 ms step)
    assert np.abs(ref["corr"]).max() > 0.02
    assert_parity(run_applet(SYNTH, synth), ref, SYNTH)


def test_gain_never_exceeds_kc_max_in_the_applet(synth):
    """The applet's k_c in use stays within [KC_MIN, KC_MAX] at every step: with the fallback KC
    above KC_MAX, a light payload asking for more, and a payload dropped (fallback again)."""
    lua = run_applet(SYNTH, synth)
    kc = lua["table"][:, COLUMNS.index("KC")]
    kc_max = np.float32(SYNTH["damper.kc_max"])
    assert kc.max() <= kc_max and np.isclose(kc.max(), kc_max)
    assert kc.min() >= np.float32(SYNTH["damper.kc_min"])
    # and the correction never uses more: |angle| <= KC_MAX |F| / MASS
    force = np.abs(lua["table"][:, [1, 0]])
    angles = np.abs(lua["table"][:, [6, 7]])
    assert (angles <= kc_max * force / params.Observer().mass_kg * (1 + 1e-6) + 1e-12).all()


def test_tolerance_catches_a_small_g_target_change(synth, reference):
    """G_TGT 1 % larger in the applet only: the comparison fails clearly on the gain."""
    ref = reference(SYNTH, synth)
    lua = run_applet({**SYNTH, "damper.g_target": 0.34 * 1.01}, synth)
    ratio = mismatch(lua, ref, SYNTH)
    assert ratio["KC"] > 5.0, ratio


def test_fixed_mode_ignores_the_schedule(synth):
    """KC_MODE 0 with every schedule setting moved: the same outputs as the defaults, bit for bit
    (the estimate still runs and is logged, the gain is KC)."""
    schedule = ("damper.kc_mode", "damper.kc_max", "damper.kc_min", "damper.kc_rate", "damper.mest_tau_s")
    plain = run_applet({k: v for k, v in SYNTH.items() if k not in schedule}, synth)
    moved = run_applet({**SYNTH, "damper.kc_mode": 0.0, "damper.g_target": 0.8, "damper.mest_lift_kg": 0.3,
                        "damper.mest_thr_min": 0.3, "damper.mest_settle_n": 5.0}, synth)
    np.testing.assert_array_equal(plain["table"][:, :10], moved["table"][:, :10])
    assert (moved["table"][:, COLUMNS.index("KC")] == np.float32(SYNTH["damper.kc"])).all()
    assert moved["periods"][-1] > 5   # the estimate ran
