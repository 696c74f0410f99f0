"""The onboard applet swingjax/vehicle/onboard/swing_damper.lua in a real Lua 5.3 (lupa.lua53), against JAX.

Stand-ins for the ArduPilot bindings are in tests/lua_bindings.lua. The reference is the JAX
observer and damper (swingjax.sim.observer.step / predict, swingjax.sim.damper.step, accel_offset_ne)
scanned over the same inputs the applet reads; a first test shows that this scan reproduces the
closed-loop rollout's own observer state and correction bit for bit, so "the JAX side" below is
the simulator.

Inputs per 100 Hz step j: the IMU specific force and throttle the rollout's tick j used (the
previous tick's last sample; for j = 0 the initial state's, recorded only as F_dist = m a), the
yaw at the start of tick j and the control-on flag (driven into the applet as its RC switch).

Dropouts (trace 2), as they reach a script on the vehicle:
  * stale IMU: ins:get_accel(0) keeps returning the last sample (a stalled sensor; 0.3 s) -
    just data, both sides process the repeated value;
  * missing IMU: ins:get_accel(0) returns nil (0.1 s) - the applet predicts only; the JAX side
    runs observer.predict without update (its input there is NaN, which must not leak);
  * scheduler gaps: the script is called late (40 ms, 70 ms) or early (5 ms) - the applet
    measures dt from millis() and clamps it to [1, 50] ms as the fork does; the JAX side runs
    that step with Observer.dt_s = dt and the damper's dt = dt.
plus single-sample spikes of 20-40 m/s^2 on the accelerometer (clipped innovations).

Gates (trace 3, `gate_trace`): the observer's robustness gates (energy gate, amplitude
hold/reject, NIS gate, NaN guard, shared frequency; swingjax/sim/observer.py), each alone, all
together, with other thresholds and the flight-script Q, on a synthetic 30 s trace where each of
them acts (quiet start and end, a two-axis swing, spikes, an axis stuck beyond the clip, a zero
dropout, a NaN burst, missing samples, scheduler gaps), and all of them on traces 1 and 2. Every
case checks three things: parity of the outputs as below; the gates' decisions that the JAX
state shows (energy gate closed, amplitude hold, amplitude reject, omega held: status bits of
the applet's log SX, SY) equal at every step; and that each gate switched on changes the JAX
outputs by many tolerances against the same case with that gate off (it acts on the trace), while
the applet's status bits show it acting. A non-finite IMU sample reaches the EKF only with the
NaN guard on; without it the applet treats it as missing, and so does the reference.

Instruction budget. ArduPilot stops a script whose call runs more than SCR_VM_I_COUNT (10000)
Lua VM instructions. Every call in these tests runs under that limit (counting the stand-ins'
instructions too, so stricter than the vehicle), and one test measures the applet's own count.

Tolerance. Lua numbers are float64 here (on the vehicle ArduPilot builds Lua with LUA_32BITS,
i.e. float32 like JAX), JAX is float32. Rounding differences enter every step at the unit
roundoff u = 2^-24 of the values involved; the filter is stable, but omega and (with
Q_C ~ 0) c integrate their innovations without forgetting, so the differences add up like a
random walk: ~ u sqrt(N) max|x| after N steps. We allow 30 of those units for the force,
omega and fade gain, and propagate that through angle = clip(k_c/m F gain) and
accel = g tan(angle) for the correction and the offset. Measured (2026-12): the worst step of
every quantity stays below 0.29 of its tolerance (FY, closed-loop trace), and below 0.38 when
the same applet runs in a Lua 5.3.6 built with LUA_32BITS; a 0.1 % change of R_MEAS in the
applet alone exceeds it 13x (test_tolerance_catches_a_small_difference), the fork's
explicit-Euler Jacobian 2700x, a fade that flips one tick early 140x. Discrete decisions (fade
timer against FADE_DLY) are made exactly in the applet (integer milliseconds), so they cannot
flip on rounding.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import lupa.lua53 as lua53
import numpy as np
import pytest

from swingjax.sim import damper, observer, params, sensors
from swingjax.vehicle import applet_docs, param_file, parameters

ROOT = Path(__file__).resolve().parents[1]
BINDINGS = (ROOT / "tests" / "lua_bindings.lua").read_text()
APPLET = applet_docs.APPLET_PATH.read_text()
U32 = 2.0 ** -24      # float32 unit roundoff
TOL_UNITS = 30.0      # allowed |Lua - JAX| in units of u32 sqrt(N) max|JAX| (module docstring)
SWITCH_FN = 300       # RCx_OPTION Scripting1, the applet's RC_EN in these tests
HIGH, LOW = 2, 0
LOITER, ALT_HOLD, RTL = 5, 2, 6
# The thrust line the applet takes as THR_SCALE / THR_OFS (the fork's); only F_z depends on it.
THRUST = {"observer.k_scale_kg": 6.3157, "observer.k_offset_kg": -0.9995}
CLOSED_LOOP = {"damper.kc": 0.2, "damper.fade_th_n": 0.3, "damper.inject_accel": 1.0,
               "scenario.control_on_s": 5.0, "scenario.duration_s": 15.0, **THRUST}
QUANTITIES = ("FX", "FY", "WX", "WY", "GX", "GY", "CR", "CP", "AN", "AE")
# Status bits of the applet's log SX, SY (swing_damper.lua): what the gates did with a sample.
ENERGY_HOLD, AMP_HOLD, AMP_REJECT, NIS_INFLATED, NIS_REJECT, LEFT_OUT, NAN_RESET, OMEGA_HELD = (
    1, 2, 4, 8, 16, 32, 64, 128)
# The bits the JAX state shows too (compared step by step).
JAX_BITS = ENERGY_HOLD | AMP_HOLD | AMP_REJECT | OMEGA_HELD
GATES = ("observer.gate_energy", "observer.gate_amp", "observer.gate_nis", "observer.gate_nan",
         "observer.shared_w")
ALL_GATES = {g: 1.0 for g in GATES}
# The bits by which the applet's log shows that a gate acted.
GATE_BITS = {"observer.gate_energy": (ENERGY_HOLD,), "observer.gate_amp": (AMP_HOLD, AMP_REJECT),
             "observer.gate_nis": (NIS_INFLATED, NIS_REJECT), "observer.gate_nan": (NAN_RESET,),
             "observer.shared_w": (LEFT_OUT,)}
VM_I_COUNT = 10000    # ArduPilot SCR_VM_I_COUNT default: instructions per script call
APPLET_CHUNK = "=swing_damper.lua"


# ---------------------------------------------------------------------------------------------
# the applet in Lua


class Applet:
    """swing_damper.lua loaded into a fresh Lua 5.3 with the stand-in bindings."""

    def __init__(self, preset: dict):
        self.lua = lua53.LuaRuntime(unpack_returned_tuples=True)
        g = self.lua.globals()
        g.load(BINDINGS, "=lua_bindings.lua")()
        self.sim = g.sim
        for name, value in preset.items():
            self.sim.preset[name] = float(value)
        self.sim.aux[SWITCH_FN] = LOW
        self._run, self._count = g.sim_run, g.sim_count
        self.fn, self.delay = g.load(APPLET, APPLET_CHUNK)()
        self.instructions = None  # the applet's own VM instructions in the last counted tick

    def tick(self, dt_ms=None, accel=(0.0, 0.0, -9.80665), throttle=0.35, yaw=0.0, switch=None,
             count=False):
        """Advance the clock (by the delay the script asked for unless dt_ms), set inputs, run
        (under the VM instruction budget; count: also count the applet's instructions)."""
        s = self.sim
        s.now_ms = s.now_ms + (self.delay if dt_ms is None else int(dt_ms))
        s.accel = None if accel is None else self.lua.table(*[float(a) for a in accel])
        s.throttle, s.yaw = float(throttle), float(yaw)
        if switch is not None:
            s.aux[SWITCH_FN] = switch
        if count:
            self.fn, self.delay, self.instructions = self._count(self.fn, APPLET_CHUNK)
        else:
            self.fn, self.delay = self._run(self.fn)

    def log(self) -> dict:
        rec = self.sim.log["SWNG"]
        return {} if rec is None else dict(rec)

    def offset(self):
        off = self.sim.offset
        return None if off is None else (off.accel[1], off.accel[2], off.accel[3])

    def param(self, name):
        return self.sim.params[name]

    def set_param(self, name, value):
        self.sim.params[name] = float(value)

    def texts(self) -> list:
        return [(t[1], t[2], t[3]) for t in self.sim.texts.values()]


def applet_for(values: dict) -> Applet:
    """An applet whose parameter storage holds the exported applet values (SI in, SWNG_ out)."""
    exported = {k: v for k, v in values.items() if k in parameters.BY_KEY}
    preset = {name: v for name, v, _ in parameters.target_values({"applet.rc_enable_fn": SWITCH_FN, **exported})}
    return Applet(preset)


def run_applet(values: dict, inputs: dict, count_at=()) -> dict:
    """The applet over `inputs`: "table" (N, len(QUANTITIES)) of its log and offset at every
    step, "status" (N, 2) its status bits SX, SY, "instructions" {step: the applet's own VM
    instructions} at the steps in count_at."""
    app = applet_for(values)
    n = len(inputs["dt_ms"])
    table, status, counted = np.empty((n, len(QUANTITIES))), np.empty((n, 2), np.int64), {}
    count_at = set(count_at)
    for k in range(n):
        accel = inputs["accel"][k] if inputs["valid"][k] else None
        app.tick(inputs["dt_ms"][k], accel, inputs["throttle"][k], inputs["yaw"][k],
                 HIGH if inputs["enabled"][k] else LOW, count=k in count_at)
        if k in count_at:
            counted[k] = app.instructions
        log, off = app.log(), app.offset()
        an, ae = (off[0], off[1]) if off is not None else (0.0, 0.0)
        table[k] = [log[q] for q in QUANTITIES[:8]] + [an, ae]
        status[k] = [log["SX"], log["SY"]]
    assert not [t for t in app.texts() if t[1] <= 3], app.texts()  # no error on the way
    return dict(table=table, status=status, instructions=counted)


# ---------------------------------------------------------------------------------------------
# the JAX reference


def _reference(inputs, p: params.SimParams):
    k_scale, k_offset = p.observer.k_scale_kg, p.observer.k_offset_kg
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    on = lambda flag: f32(flag) >= 0.5

    def body(carry, u):
        obs, dmp = carry
        acc, thr, yaw, enabled, valid, dt = u
        po = params.replace(p.observer, dt_s=dt)
        f = sensors.disturbance_force(acc, thr, k_scale, k_offset, po)
        stepped = observer.step(obs, f[:2], po)
        predicted = observer.predict(obs, po)
        obs = jax.tree_util.tree_map(lambda a, b: jnp.where(valid, a, b), stepped, predicted)
        force = observer.force_estimate(obs, p.damper.pred_time_s)
        dmp, (dphi, dtheta) = damper.step(dmp, force, observer.amplitude(obs), enabled, p.damper,
                                          p.observer.mass_kg, dt)
        acc_ne = damper.accel_offset_ne(dphi, dtheta, yaw, params.GRAVITY_M_S2)
        innov = f[:2] - (obs.x[:, 0] + obs.x[:, 2])
        # the gates' decisions as the state shows them (observer.step), as the applet's bits
        abs_z, f_hold = jnp.abs(f[:2]), f32(po.f_hold_n)
        f_rej = jnp.maximum(f32(po.f_rej_n), f_hold + observer._REJECT_ABOVE_HOLD_N)
        gated = jnp.where(on(po.gate_energy) & (stepped.gate.trusted < 0.5), ENERGY_HOLD, 0) \
            + jnp.where(on(po.gate_amp) & (abs_z <= f_hold), AMP_HOLD, 0) \
            + jnp.where(on(po.gate_amp) & (abs_z >= f_rej), AMP_REJECT, 0)
        bits = jnp.where(valid, gated, 0) + jnp.where(obs.hold >= 0.5, OMEGA_HELD, 0)
        return (obs, dmp), dict(x=obs.x, force=force, gain=dmp.fade_gain,
                                corr=jnp.stack([dphi, dtheta]), acc_ne=acc_ne, innov=innov,
                                bits=bits)

    return jax.lax.scan(body, (observer.init(p.observer), damper.init()), inputs)[1]


def ekf_inputs(inputs: dict, p: params.SimParams):
    """(usable, accel for the EKF, dt) as the applet hands them over: every sample it gets, except
    a non-finite one while the NaN guard is off (then, like a missing one, it leaves the prediction
    only); dt measured from millis() and clamped to [1, 50] ms."""
    finite = np.isfinite(inputs["accel"]).all(axis=1)
    usable = inputs["valid"] & (finite | (p.observer.gate_nan >= 0.5))
    acc = np.where(usable[:, None], inputs["accel"], np.nan).astype(np.float32)
    dt = (np.clip(inputs["dt_ms"], 1, 50) / 1000.0).astype(np.float32)
    return usable, acc, dt


@pytest.fixture(scope="module")
def reference():
    run = jax.jit(_reference)

    def ref(values: dict, inputs: dict) -> dict:
        p = params.with_values(params.SimParams(), values)
        usable, acc, dt = ekf_inputs(inputs, p)
        xs = tuple(jnp.asarray(a) for a in (acc, inputs["throttle"], inputs["yaw"],
                                            inputs["enabled"].astype(np.float32),
                                            usable, dt))
        out = jax.tree_util.tree_map(np.asarray, run(xs, p))
        out["table"] = np.column_stack([out["force"], out["x"][:, :, 3], out["gain"], out["corr"],
                                        out["acc_ne"]])
        return out
    return ref


@pytest.fixture(scope="module")
def closed_loop(compiled_rollout):
    """A 15 s closed-loop rollout with the accel injection, and the inputs of each of its ticks."""
    p = params.with_values(params.SimParams(), CLOSED_LOOP)
    out = compiled_rollout([p], jax.random.PRNGKey(3), float(p.scenario.duration_s))
    trace = {k: v[0] for k, v in out.items()}
    m = np.float32(p.observer.mass_kg)
    acc0 = np.array([trace["f_dist_n"][0, 0] / m, trace["f_dist_n"][0, 1] / m, trace["accel_frd"][0, 2]])
    n = len(trace["t_s"])
    inputs = dict(
        accel=np.vstack([acc0, trace["accel_frd"][:-1]]).astype(np.float32),
        throttle=np.append(trace["throttle"][0], trace["throttle"][:-1]).astype(np.float32),
        yaw=np.append(0.0, trace["euler_rad"][:-1, 2]).astype(np.float32),  # level start
        enabled=trace["control_on"].astype(bool),
        valid=np.ones(n, bool), dt_ms=np.full(n, 10))
    return trace, inputs


def tolerances(ref_table: np.ndarray, values: dict) -> np.ndarray:
    """Allowed |Lua - JAX| per quantity (module docstring): TOL_UNITS u32 sqrt(N) max|JAX| for
    the estimator outputs (force, omega, fade gain), propagated through the correction,
    angle = clip(k_c/m F gain) and accel = g tan(angle), for the angles and the offset (their
    own maxima would understate it where the clip caps them)."""
    p = params.with_values(params.SimParams(), values)
    base = TOL_UNITS * U32 * np.sqrt(len(ref_table))
    t_fx, t_fy, t_wx, t_wy, t_gx, t_gy = base * np.abs(ref_table[:, :6]).max(axis=0)
    f_max = np.abs(ref_table[:, :2]).max(axis=0)
    s = float(p.damper.kc) / float(p.observer.mass_kg)
    t_cr = s * (t_fy + f_max[1] * t_gy)
    t_cp = s * (t_fx + f_max[0] * t_gx)
    t_acc = params.GRAVITY_M_S2 * (1.0 + np.tan(float(p.damper.theta_max_rad)) ** 2) * (t_cr + t_cp)
    return np.array([t_fx, t_fy, t_wx, t_wy, t_gx, t_gy, t_cr, t_cp, t_acc, t_acc])


def mismatch(lua: np.ndarray, ref_table: np.ndarray, values: dict) -> dict:
    """Per quantity: max |Lua - JAX| over all steps / its tolerance (<= 1 passes)."""
    ratio = np.abs(lua - ref_table).max(axis=0) / np.maximum(tolerances(ref_table, values), 1e-30)
    return dict(zip(QUANTITIES, ratio))


def assert_parity(lua, ref_table, values):
    assert np.all(np.isfinite(lua))
    ratio = mismatch(lua, ref_table, values)
    worst = max(ratio, key=ratio.get)
    assert ratio[worst] <= 1.0, f"{worst}: {ratio[worst]:.2f} x its tolerance ({ratio})"


# ---------------------------------------------------------------------------------------------
# tests


def test_applet_is_lua_5_3():
    lua = lua53.LuaRuntime()
    assert lua.eval("_VERSION") == "Lua 5.3"
    code = "\n".join(line.split("--", 1)[0] for line in APPLET.splitlines())
    for token in ("<const>", "<close>"):
        assert token not in code
    assert lua.eval("load")(APPLET) is not None  # compiles


@pytest.mark.slow
def test_reference_scan_is_the_rollouts_observer(closed_loop, reference):
    """The JAX reference over the recorded inputs reproduces the rollout's EKF state, force and
    correction exactly: the applet is compared with the simulator itself."""
    trace, inputs = closed_loop
    ref = reference(CLOSED_LOOP, inputs)
    np.testing.assert_array_equal(ref["x"], trace["ekf_state"])
    np.testing.assert_array_equal(ref["corr"], trace["corr_rad"])
    np.testing.assert_array_equal(ref["force"], trace["ekf_force_n"])  # PRED_TIME = 0 here


@pytest.mark.slow
def test_parity_closed_loop(closed_loop, reference):
    _, inputs = closed_loop
    ref = reference(CLOSED_LOOP, inputs)
    assert np.abs(ref["corr"]).max() > 0.02  # the correction is really on (rad)
    assert_parity(run_applet(CLOSED_LOOP, inputs)["table"], ref["table"], CLOSED_LOOP)


def _spikes_and_dropouts(inputs):
    rng = np.random.default_rng(7)
    out = {k: v.copy() for k, v in inputs.items()}
    steps = rng.choice(np.arange(100, 1450), 10, replace=False)
    for k in steps:
        out["accel"][k, rng.integers(0, 2)] += rng.choice([-1.0, 1.0]) * rng.uniform(20.0, 40.0)
    out["accel"][600:630] = out["accel"][599]   # stale IMU
    out["valid"][900:910] = False               # no IMU sample
    out["dt_ms"][[1100, 1200, 1300]] = [40, 70, 5]  # scheduler late, very late, early
    return out, steps


@pytest.mark.slow
def test_parity_with_spikes_and_dropouts(closed_loop, reference):
    _, inputs = closed_loop
    spiked, steps = _spikes_and_dropouts(inputs)
    ref = reference(CLOSED_LOOP, spiked)
    inn_max = params.Observer().inn_max_n
    assert (np.abs(ref["innov"][steps]).max(axis=1) > 10 * inn_max).all()  # spikes were clipped
    assert np.all(np.isfinite(ref["x"][900:910]))  # predict-only steps
    assert_parity(run_applet(CLOSED_LOOP, spiked)["table"], ref["table"], CLOSED_LOOP)


@pytest.mark.slow
def test_parity_frozen_frequency_clip_lookahead_and_fade(closed_loop, reference):
    _, inputs = closed_loop
    values = {**CLOSED_LOOP, "observer.freq_online": 0.0, "observer.w_init_rad_s": 3.3,
              "damper.kc": 3.0, "damper.theta_max_rad": 0.05, "damper.pred_time_s": 0.1,
              "damper.fade_th_n": 0.3}
    ref = reference(values, inputs)
    assert np.all(ref["x"][:, :, 3] == np.float32(3.3))       # frozen
    assert np.isclose(np.abs(ref["corr"]), 0.05).mean() > 0.05  # the clip is hit
    assert ref["gain"].min() < 0.1                              # and the fade works
    assert_parity(run_applet(values, inputs)["table"], ref["table"], values)


@pytest.mark.slow
def test_tolerance_catches_a_small_difference(closed_loop, reference):
    """R_MEAS 0.1 % larger in the applet only: the comparison must fail, and clearly."""
    _, inputs = closed_loop
    ref = reference(CLOSED_LOOP, inputs)
    lua = run_applet({**CLOSED_LOOP, "observer.r_meas": 46.0 * 1.001}, inputs)["table"]
    assert max(mismatch(lua, ref["table"], CLOSED_LOOP).values()) > 5.0


# --- the observer's robustness gates ---------------------------------------------------------

# Gate cases on the composite trace: the damper as in the closed loop, a 1 s EMA so the energy
# gate closes within the quiet end (with the fork's 4 s it takes ~19 s after a 3 N swing).
GATE_BASE = {"damper.kc": 0.2, "damper.fade_th_n": 0.3, "observer.en_tau_s": 1.0, **THRUST}
# Every threshold of the gates away from its default. F_REJ 45 N: the amplitude gate rejects the
# 60 N spike and leaves the others to the NIS gate.
OTHER_THRESHOLDS = {"observer.en_on_n": 0.3, "observer.en_off_n": 0.25, "observer.en_tau_s": 0.7,
                    "observer.en_fast_hz": 1.0, "observer.en_slow_hz": 0.3, "observer.f_hold_n": 0.2,
                    "observer.f_rej_n": 45.0, "observer.nis_max": 3.0, "observer.rb_nis": 2.0}
# The authors' flight-script Q (research notes A.2): d and c track instead of integrating.
FLIGHT_Q = {"observer.q_d": 9.5367432e-3, "observer.q_dd": 2.3841858e-3, "observer.q_c": 4.7683716e-3}
# name: (values, gates that cannot act there, and why)
GATE_CASES = {
    **{g.split(".")[1]: ({**GATE_BASE, g: 1.0}, ()) for g in GATES},
    # F_REJ 50 N (its upper limit): the NIS gate gets the 15-40 N spikes
    "all": ({**GATE_BASE, **ALL_GATES, "observer.f_rej_n": 50.0}, ()),
    # at the fork's F_REJ 5 N the amplitude gate takes every spike before the NIS gate could (with
    # R = 46 N^2 an innovation needs more than 13.6 N for NIS > NIS_MAX = 4)
    "all_fork_thresholds": ({**GATE_BASE, **ALL_GATES}, ("observer.gate_nis",)),
    "all_other_thresholds": ({**GATE_BASE, **ALL_GATES, **OTHER_THRESHOLDS, **FLIGHT_Q,
                              "damper.pred_time_s": 0.05}, ()),
    # a frozen omega is never updated, so there is nothing to share
    "all_frozen_frequency": ({**GATE_BASE, **ALL_GATES, "observer.f_rej_n": 50.0,
                              "observer.freq_online": 0.0, "observer.w_init_rad_s": 3.3},
                             ("observer.shared_w",)),
}
ACTS = 10.0  # a gate acts on a trace when it moves some output by more than this many tolerances


def gate_trace():
    """(inputs, events) of 30 s at 100 Hz on which each gate acts; events: the steps where
    something happens (for the instruction counts). Forces [N] before division by the mass:
      0-3 s    quiet: 0.3 N bias, 0.05 N noise (the energy gate starts closed and stays so)
      3-20 s   swing: X 3 N at 0.55 Hz, Y 1.5 N at 0.7 Hz, 0.3 N noise (gate opens; amplitude
               holds at the zero crossings; shared frequency from two different ones)
      7.5 s    a +60 N spike on X (rejected by the amplitude gate at any F_REJ)
      8, 9 s   spikes +40 N on X, -30 N on Y (rejected by the amplitude gate at the fork's F_REJ
               5 N, else by the NIS gate); 10 s +15.5 N on X, 10.5 s -15.5 N on Y (NIS between
               NIS_MAX and its reject level: R inflated)
      11-12 s  X stuck at +6 N (beyond the clip: left out of the shared frequency; rejected)
      13-14 s  X reads exactly 0 (amplitude hold)
      15-15.3 s X is NaN (NaN guard; without it: missing samples)
      16-16.1 s no IMU sample at all;  17, 18, 19 s the script runs 40, 70 and 5 ms after the last
      20-30 s  quiet again (the energy gate closes)
    The correction is on from 5 s; the yaw turns slowly (the offset's rotation).
    """
    n, dt = 3000, 0.01
    rng = np.random.default_rng(11)
    t = np.arange(n) * dt
    z = 0.3 + rng.normal(0.0, 0.05, (n, 2))
    swing = (t >= 3.0) & (t < 20.0)
    z[swing, 0] += 3.0 * np.sin(2 * np.pi * 0.55 * t[swing]) + rng.normal(0.0, 0.3, swing.sum())
    z[swing, 1] += 1.5 * np.sin(2 * np.pi * 0.7 * t[swing] + 1.0) + rng.normal(0.0, 0.3, swing.sum())
    z[750, 0] += 60.0
    z[800, 0] += 40.0
    z[900, 1] -= 30.0
    z[1000, 0] += 15.5
    z[1050, 1] -= 15.5
    z[1100:1200, 0] = 6.0
    z[1300:1400, 0] = 0.0
    z[1500:1530, 0] = np.nan
    mass = np.float32(params.Observer().mass_kg)
    accel = np.column_stack([z / mass, np.full(n, -9.80665)]).astype(np.float32)
    valid = np.ones(n, bool)
    valid[1600:1610] = False
    dt_ms = np.full(n, 10)
    dt_ms[[1700, 1800, 1900]] = [40, 70, 5]
    inputs = dict(accel=accel, throttle=np.full(n, 0.35, np.float32),
                  yaw=(0.3 * np.sin(2 * np.pi * t / 30.0)).astype(np.float32),
                  enabled=t >= 5.0, valid=valid, dt_ms=dt_ms)
    events = [0, 1, 2, 300, 499, 500, 501, 750, 800, 900, 1000, 1050, 1100, 1300, 1500, 1501,
              1530, 1600, 1610, 1700, 1800, 1900, 2000]
    return inputs, events


@pytest.fixture(scope="module")
def gates_trace():
    return gate_trace()


def assert_gates_act(case: dict, inputs: dict, ref: dict, lua: dict, reference, shadowed=()):
    """Each gate switched on in `case` (except the shadowed ones) changes the JAX outputs on this
    trace by more than ACTS tolerances against the same case with that gate off, and the
    applet's bits show it acting."""
    for gate in GATES:
        if case.get(gate, 0.0) < 0.5 or gate in shadowed:
            continue
        without = reference({**case, gate: 0.0}, inputs)
        effect = max(mismatch(without["table"], ref["table"], case).values())
        assert effect > ACTS, f"{gate} does not act on this trace ({effect:.1f} tolerances)"
        for bit in GATE_BITS[gate]:
            assert (lua["status"] & bit).any(), f"{gate}: status bit {bit} never set"


@pytest.mark.parametrize("name", GATE_CASES)
def test_parity_gates(name, gates_trace, reference):
    case, shadowed = GATE_CASES[name]
    inputs, _ = gates_trace
    ref = reference(case, inputs)
    lua = run_applet(case, inputs)
    assert_parity(lua["table"], ref["table"], case)
    np.testing.assert_array_equal(lua["status"] & JAX_BITS, ref["bits"])
    assert_gates_act(case, inputs, ref, lua, reference, shadowed)
    if case.get("observer.gate_nan", 0.0) >= 0.5:  # the NaN burst restarted X only
        assert (lua["status"][1500:1530, 0] & NAN_RESET).all()
        assert not (lua["status"][:, 1] & NAN_RESET).any()


@pytest.mark.slow
def test_parity_all_gates_closed_loop_with_spikes_dropouts_and_nan(closed_loop, reference):
    """Traces 1 and 2 with every gate on, plus a NaN burst on the real accelerometer data."""
    _, inputs = closed_loop
    spiked, _ = _spikes_and_dropouts(inputs)
    spiked["accel"][1000:1020, 1] = np.nan
    for trace in (inputs, spiked):
        case = {**CLOSED_LOOP, **ALL_GATES}
        ref = reference(case, trace)
        lua = run_applet(case, trace)
        assert_parity(lua["table"], ref["table"], case)
        np.testing.assert_array_equal(lua["status"] & JAX_BITS, ref["bits"])
        assert (lua["status"] & AMP_HOLD).any()   # real data crosses zero
    assert (lua["status"] & AMP_REJECT).any() and (lua["status"][1000:1020, 1] & NAN_RESET).all()


def test_gates_off_is_the_ungated_applet(gates_trace):
    """All switches 0 but every threshold moved: the same outputs as the defaults, bit for bit
    (the thresholds are read, never used), and no gate bit is ever set."""
    inputs, _ = gates_trace
    plain = run_applet(GATE_BASE, inputs)
    moved = run_applet({**GATE_BASE, **OTHER_THRESHOLDS}, inputs)
    np.testing.assert_array_equal(plain["table"], moved["table"])
    assert not (plain["status"] & ~OMEGA_HELD).any()


def test_tolerance_catches_a_gate_threshold_change(gates_trace, reference):
    """EN_OFF 2 % higher or the band's upper edge 0.1 % higher in the applet only: the energy
    gate closes earlier in the quiet end, and the comparison fails clearly (measured: 118 and
    890 tolerances)."""
    inputs, _ = gates_trace
    case = GATE_CASES["gate_energy"][0]
    ref = reference(case, inputs)
    for key, factor in (("observer.en_off_n", 1.02), ("observer.en_fast_hz", 1.001)):
        changed = {**case, key: getattr(params.Observer(), key.split(".")[1]) * factor}
        lua = run_applet(changed, inputs)
        assert max(mismatch(lua["table"], ref["table"], case).values()) > 20.0, key
        assert ((lua["status"] ^ ref["bits"]) & ENERGY_HOLD).any(), key


def test_every_call_stays_within_the_instruction_budget(gates_trace):
    """ArduPilot stops a script whose call runs more than SCR_VM_I_COUNT = 10000 VM
    instructions (lua_scripts::hook). The applet's own count with every gate on, at the steps
    where something happens (first step, correction on, spikes, NaN burst with its warning,
    missing samples with theirs, scheduler gaps) and every 100th step."""
    inputs, events = gates_trace
    steps = sorted(set(events) | set(range(0, len(inputs["dt_ms"]), 100)))
    counts = run_applet(GATE_CASES["all"][0], inputs, count_at=steps)["instructions"]
    worst = max(counts.values())
    # measured 2026-12: worst 3.6e3 (the NaN-guard step with its warning), median 3.5e3; the
    # ungated applet took 8.2e3 a step before its EKF used the structure of F and K H; with the
    # mass estimate and gain schedule (issue 18, run in either KC_MODE) worst 4.0e3, median 4.0e3
    assert worst < 0.6 * VM_I_COUNT, (worst, max(counts, key=counts.get))
    assert min(counts.values()) > 1000  # the count is real


# --- behaviour on the vehicle -----------------------------------------------------------------


def _swinging(app: Applet, n: int, freq_hz=0.45, **kw):
    """n ticks of a forward swing reading of 3 m/s^2 (4.2 N at 1.4 kg)."""
    for _ in range(n):
        t = app.sim.now_ms / 1000.0
        app.tick(accel=(3.0 * np.sin(2 * np.pi * freq_hz * t), 0.0, -9.80665), **kw)


def _offset_calls(app):
    return app.sim.offset_calls


def test_clears_offset_when_disabled_or_not_allowed():
    app = applet_for({"damper.kc": 0.3, "damper.fade_th_n": 0.0})
    _swinging(app, 300, switch=HIGH)
    assert app.offset() is not None and app.delay == 10
    cases = [  # (what turns it off, how to turn it back on)
        (lambda: app.set_param("SWNG_ENABLE", 0), lambda: app.set_param("SWNG_ENABLE", 1)),
        (lambda: app.sim.aux.__setitem__(SWITCH_FN, LOW), lambda: app.sim.aux.__setitem__(SWITCH_FN, HIGH)),
        (lambda: setattr(app.sim, "armed", False), lambda: setattr(app.sim, "armed", True)),
        (lambda: setattr(app.sim, "flying", False), lambda: setattr(app.sim, "flying", True)),
        (lambda: setattr(app.sim, "mode", ALT_HOLD), lambda: setattr(app.sim, "mode", LOITER)),
        (lambda: setattr(app.sim, "mode", RTL), lambda: setattr(app.sim, "mode", LOITER)),  # failsafe
        (lambda: setattr(app.sim, "rc_valid", False), lambda: setattr(app.sim, "rc_valid", True)),
        (lambda: app.set_param("SWNG_KC", 0), lambda: app.set_param("SWNG_KC", 0.3)),
    ]
    for off, on in cases:
        off()
        before = _offset_calls(app)
        _swinging(app, 50)
        assert app.offset() is None              # the last call was a zero offset ...
        assert _offset_calls(app) == before + 1  # ... made once, not every step
        on()
        _swinging(app, 300)
        assert app.offset() is not None
    texts = [t[2] for t in app.texts()]
    assert any("correction off (disabled)" in t for t in texts)
    assert any("correction off (switch off)" in t for t in texts)


def test_error_clears_offset_and_reschedules():
    app = applet_for({"damper.kc": 0.3, "damper.fade_th_n": 0.0})
    _swinging(app, 300, switch=HIGH)
    assert app.offset() is not None
    app.sim.fail["ins:get_accel"] = True
    _swinging(app, 3)
    assert app.offset() is None and app.delay == 1000
    errors = [t for t in app.texts() if t[1] == 3]  # MAV_SEVERITY.ERROR
    assert len(errors) == 3 and "stand-in failure" in errors[0][2]  # one per retry (1 s apart)
    app.sim.fail["ins:get_accel"] = False
    _swinging(app, 300)
    assert app.offset() is not None and app.delay == 10


def test_reset_by_parameter_and_by_switch():
    w_init = 2 * np.pi * float(np.float32(3.7699 / (2 * np.pi)))
    app = applet_for({"applet.rc_reset_fn": 301})
    app.sim.aux[301] = LOW
    _swinging(app, 1000, switch=HIGH)
    assert abs(app.log()["WX"] - w_init) > 0.1  # it has moved from 0.6 Hz towards 0.45 Hz
    app.set_param("SWNG_RESET", 1)
    _swinging(app, 1)
    assert app.param("SWNG_RESET") == 0.0
    assert app.log()["WX"] == pytest.approx(w_init, abs=1e-12)  # first step holds omega
    _swinging(app, 1000)
    app.sim.aux[301] = HIGH  # rising edge
    _swinging(app, 1)
    assert app.log()["WX"] == pytest.approx(w_init, abs=1e-12)
    _swinging(app, 500)  # held high: no further resets
    assert abs(app.log()["WX"] - w_init) > 1e-3


def test_bad_parameters_inject_nothing():
    app = applet_for({"damper.kc": 0.3, "damper.fade_th_n": 0.0})
    _swinging(app, 300, switch=HIGH)
    assert app.offset() is not None
    app.set_param("SWNG_FRQ_MIN", 1.0)  # above FRQ_MAX 0.91 Hz
    _swinging(app, 200)
    assert app.offset() is None
    app.set_param("SWNG_FRQ_MIN", 0.35)
    app.set_param("SWNG_KC", 7.0)  # outside 0..5
    _swinging(app, 200)
    assert app.offset() is None
    warnings = [t[2] for t in app.texts() if t[1] == 4]
    assert any("FRQ_MIN must be below" in w for w in warnings)
    assert any("SWNG_KC = 7" in w for w in warnings)
    assert len(warnings) <= 2 + 4 + 2  # rate-limited to one a second per kind (4 s of bad values)


def test_missing_samples_warned_at_most_every_5_s():
    app = applet_for({})
    for _ in range(1000):  # 10 s without IMU
        app.tick(accel=None)
    missing = [t for t in app.texts() if "IMU samples missing" in t[2]]
    assert 2 <= len(missing) <= 3
    assert not [t for t in app.texts() if t[1] <= 3]  # predicting only is not an error
    assert np.isfinite(app.log()["WX"])


def test_exported_file_loads_into_the_applet(tmp_path):
    values = {"damper.kc": 0.25, "observer.q_w": 0.001, "observer.w_init_rad_s": 3.0707}
    path = tmp_path / "swing.param"
    param_file.write_param_file(values, path, provenance=["test"])
    app = Applet(param_file.read_param_file(path))
    table = app.sim.tables[parameters.TABLE_KEY]
    assert table.prefix == parameters.PREFIX and table.n == len(parameters.PARAMETERS)
    for name, value in param_file.read_param_file(path).items():
        assert app.param(name) == float(np.float32(value))
    assert app.param("SWNG_FRQ_INIT") == pytest.approx(3.0707 / (2 * np.pi), rel=1e-7)
