"""The closed loop: one `lax.scan` over 100 Hz ticks, each running four 400 Hz steps.

  100 Hz: IMU sample -> F_dist -> observer (EKF, or the RLS fit: observer.kind) -> damper
          -> correction held for 4 steps
  400 Hz: IMU filters -> flight stack -> rotor thrust -> drag and excitation -> mjx.step

Time is an integer step count (float32 seconds lose precision over long runs). `simulate` is a
pure function of (params, key): jit it once and vmap it over parameter pytrees whose swept
leaves carry a batch axis; the mjx.Model fields derived from swept values are batched with
them (plant.apply), all others stay shared. No Python loops over rollouts or time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from swingjax.sim._mjx import IMPL

from swingjax.sim import damper, flight, frames, mass_estimate, observer, plant, rls_observer, scenario, sensors
from swingjax.sim.params import (CONTROL_HZ, DT, DT_CTRL, GRAVITY_M_S2, PHYSICS_HZ, SUBSTEPS, SimParams, field_meta,
                                 replace)


def n_ticks(duration_s: float) -> int:
    """Number of 100 Hz samples; duration is static (it sets the scan length)."""
    return int(round(float(duration_s) * CONTROL_HZ))


def _initial_data(model, params: SimParams, hover_thr):
    d = plant.make_data(model)
    qpos = plant.initial_qpos(params.scenario.hover_alt_m)
    actuator = flight.thrust_to_actuator(hover_thr, params.flight)
    thrust = plant.rotor_thrust_n(actuator, params.airframe, params.flight) * jnp.ones(4)
    d = d.replace(qpos=qpos, act=thrust, ctrl=thrust)
    return plant.forward(model, d)


# The navigation estimate the position loop reads may lag the truth (flight.nav_delay_s): a ring
# of the last NAV_SLOTS physics steps' position and velocity, so the delay stays traced.
NAV_DELAY_MAX_S = field_meta("flight", "nav_delay_s")["hi"]
NAV_SLOTS = int(round(NAV_DELAY_MAX_S * PHYSICS_HZ)) + 1


def _nav_now(d):
    return jnp.concatenate([frames.nwu_to_ned(d.qpos[0:3]), frames.nwu_to_ned(d.qvel[0:3])])


def nav_init(d):
    """The ring at the start: every slot holds the initial state."""
    return jnp.tile(_nav_now(d), (NAV_SLOTS, 1))


def nav_step(nav, now, step, delay_s):
    """Store this step's true position and velocity `now` (NED, (6,)) in the ring; return the ring
    and those of delay_s ago (the oldest held, the start's, until the ring has filled)."""
    nav = nav.at[step % NAV_SLOTS].set(now)
    lag = jnp.clip(jnp.round(delay_s * PHYSICS_HZ).astype(jnp.int32), 0, NAV_SLOTS - 1)
    return nav, nav[(step - lag) % NAV_SLOTS]


def _measure(d, imu_accel, imu_gyro, pos_vel_ned) -> flight.Measurement:
    return flight.Measurement(
        pos_ned=pos_vel_ned[:3], vel_ned=pos_vel_ned[3:],
        quat=frames.quat_mujoco_to_ardupilot(d.qpos[3:7]),
        gyro_frd=imu_gyro, accel_frd=imu_accel)


def _point_velocity(d, body):
    """World velocity of a body's centre of mass, from MuJoCo's com-based cvel."""
    root_com = d.subtree_com[plant.VEHICLE]
    ang, lin = d.cvel[body, :3], d.cvel[body, 3:]
    return lin + jnp.cross(ang, d.xipos[body] - root_com)


def _payload_change(step, params: SimParams):
    """(changed, hangs) at physics step `step`: the scenario's payload change (drop or pick-up)
    has happened; a payload hangs from the cable (else the no-payload stand-in does)."""
    mode = jnp.round(params.scenario.payload_change)
    k = jnp.round(params.scenario.payload_change_s * PHYSICS_HZ).astype(jnp.int32)
    changed = (mode > 0.5) & (step >= k)
    return changed, jnp.where(changed, mode != 1.0, mode != 2.0)


def payload_kg(params: SimParams, hangs):
    """The payload body's true mass [kg]: payload.mass_kg while it hangs, else the stand-in."""
    return jnp.where(hangs, params.payload.mass_kg, plant.PAYLOAD_NONE_KG)


def payload_drag(v_pay_nwu, drag_coef, downwash_m_s):
    """Quadratic drag on the payload relative to the air, which moves down (world NWU -z) at
    `downwash_m_s` in the rotors' wake: -c |v_rel| v_rel, v_rel = v - (0, 0, -downwash).
    With downwash 0 this is -c |v| v bit for bit (v - 0 is v)."""
    v_rel = v_pay_nwu - jnp.stack([0.0, 0.0, -downwash_m_s])
    return -drag_coef * jnp.linalg.norm(v_rel) * v_rel


def _external_forces(d, step, params: SimParams, pump_nwu):
    """Quadratic air drag on vehicle and payload, plus the scripted excitation on the payload
    (the kick, and the pump's push when it pumps by force); none on a payload that is not there."""
    a, pl, sc = params.airframe, params.payload, params.scenario
    v_veh = _point_velocity(d, plant.VEHICLE)
    v_pay = _point_velocity(d, plant.PAYLOAD)
    f_veh = -a.drag_coef_ns2_m2 * jnp.linalg.norm(v_veh) * v_veh
    f_pay = payload_drag(v_pay, pl.drag_coef_ns2_m2, pl.downwash_m_s)
    k0 = jnp.round(sc.kick_time_s * PHYSICS_HZ).astype(jnp.int32)
    k1 = k0 + jnp.round(sc.kick_duration_s * PHYSICS_HZ).astype(jnp.int32)
    on = ((step >= k0) & (step < k1)).astype(jnp.float32)
    # Heading from North towards East; world is NWU, so East is -y.
    kick = on * sc.kick_force_n * jnp.stack([jnp.cos(sc.kick_heading_rad), -jnp.sin(sc.kick_heading_rad), 0.0])
    xfrc = jnp.zeros((d.xfrc_applied.shape[0], 6))
    hangs = _payload_change(step, params)[1]
    xfrc = xfrc.at[plant.VEHICLE, :3].set(f_veh).at[plant.PAYLOAD, :3].set(
        jnp.where(hangs, f_pay + kick + pump_nwu, 0.0))
    return xfrc


def _physics_step(carry, substep, model, params: SimParams, command, hover_thr, pump_nwu=0.0):
    d, fs, imu, nav, step, key = carry
    # The applet sets its offset once per 100 Hz tick, i.e. before the first of the four loops.
    command = replace(command, offset_set=(substep == 0).astype(jnp.float32))
    key, k_noise = jax.random.split(key)
    accel_flu = d.sensordata[plant.SENSOR_ACCEL]
    gyro_flu = d.sensordata[plant.SENSOR_GYRO]
    imu, acc, gyr = sensors.imu_step(imu, k_noise, step * DT, frames.flu_to_frd(accel_flu),
                                     frames.flu_to_frd(gyro_flu), params.sensors, PHYSICS_HZ)
    nav, pos_vel = nav_step(nav, _nav_now(d), step, params.flight.nav_delay_s)
    fs, actuator, throttle = flight.step(fs, _measure(d, acc, gyr, pos_vel), command, params.flight, hover_thr, DT)
    thrust = plant.rotor_thrust_n(actuator, params.airframe, params.flight)
    d = d.replace(ctrl=thrust, xfrc_applied=_external_forces(d, step, params, pump_nwu))
    changed, hangs = _payload_change(step, params)
    d = plant.step(plant.with_payload_mass(model, payload_kg(params, hangs), changed), d)
    return (d, fs, imu, nav, step + 1, key), (acc, throttle)


def simulate(params: SimParams, key, duration_s: float = None, outputs: str = "trace", impl: str = IMPL):
    """Run one closed-loop rollout. Returns a dict of 100 Hz traces (NED, FRD, SI units).

    `duration_s` (static) defaults to params.scenario.duration_s, which must then be concrete;
    `impl` (static) is MJX's implementation (sim/_mjx.py).
    """
    duration_s = params.scenario.duration_s if duration_s is None else duration_s
    ticks = n_ticks(duration_s)
    model = plant.apply(plant.base_model(impl), params.airframe, params.payload)
    hover_thr = flight.hover_throttle(params.airframe, params.payload, params.flight)
    # A payload to be picked up hangs at no weight from the start, and the flight stack's hover
    # throttle is the one without it.
    hangs0 = _payload_change(jnp.zeros((), jnp.int32), params)[1]
    model = plant.with_payload_mass(model, plant.PAYLOAD_NONE_KG, ~hangs0)
    empty = replace(params.payload, mass_kg=plant.PAYLOAD_NONE_KG)
    hover_thr = jnp.where(hangs0, hover_thr, flight.hover_throttle(params.airframe, empty, params.flight))
    d0 = _initial_data(model, params, hover_thr)
    k_imu, k_run = jax.random.split(key)
    acc0 = frames.flu_to_frd(d0.sensordata[plant.SENSOR_ACCEL])
    imu0 = sensors.imu_init(k_imu, acc0, jnp.zeros(3), params.sensors, PHYSICS_HZ)
    fs0 = flight.init(frames.nwu_to_ned(d0.qpos[0:3]))
    obs0 = observer.init(params.observer)
    rls0 = rls_observer.init(params.observer)
    dmp0 = damper.init()
    mest0 = mass_estimate.init()
    k_scale, k_offset = sensors.thrust_model(params)
    on_step = jnp.round(params.scenario.control_on_s * PHYSICS_HZ).astype(jnp.int32)
    inject_accel = params.damper.inject_accel
    swing_omega = jnp.sqrt(GRAVITY_M_S2 / (params.payload.cable_length_m + params.airframe.hook_below_cg_m))

    # Both observers run; observer.kind (traced) picks which one the damper and the traces read.
    use_rls = params.observer.kind > 0.5

    def tick(carry, _):
        d, fs, imu, nav, obs, rls, dmp, mest, path, step, key, acc, thr = carry
        rel = frames.nwu_to_ned(d.xpos[plant.PAYLOAD] - d.xpos[plant.VEHICLE])
        rel_vel = frames.nwu_to_ned(_point_velocity(d, plant.PAYLOAD) - _point_velocity(d, plant.VEHICLE))
        path, target, pump_ned = scenario.step(path, step * DT, frames.nwu_to_ned(d.qpos[0:3]), params.scenario,
                                               DT_CTRL, rel, rel_vel, swing_omega)
        # 100 Hz: observer and damper on the latest filtered IMU sample and throttle output.
        f_dist = sensors.disturbance_force(acc, thr, k_scale, k_offset, params.observer)
        obs = observer.step(obs, f_dist[:2], params.observer)
        rls, _ = rls_observer.step(rls, f_dist, params.observer)
        f_est = jnp.where(use_rls, rls_observer.force_estimate(rls, params.observer, params.damper.pred_time_s)[:2],
                          observer.force_estimate(obs, params.damper.pred_time_s))
        amp = jnp.where(use_rls, rls_observer.amplitude(rls)[:2], observer.amplitude(obs))
        f_est = jnp.where(params.damper.measured_force > 0.5, f_dist[:2], f_est)
        enabled = step >= on_step
        # The payload mass from the same throttle and IMU sample, over the observer's swing period.
        q_ap = frames.quat_mujoco_to_ardupilot(d.qpos[3:7])
        omega = jnp.clip(jnp.mean(obs.x[..., observer.W]), params.observer.w_min_rad_s, params.observer.w_max_rad_s)
        omega = jnp.where(use_rls, 2.0 * jnp.pi * rls_observer.freq_hz(params.observer), omega)
        mest = mass_estimate.step(mest, thr, 0.0, acc, q_ap, omega, k_scale, k_offset, params.observer.mass_kg,
                                  params.observer.g_m_s2, params.damper, DT_CTRL)
        dmp = damper.schedule_step(dmp, mest.m_est_kg, mass_estimate.present(mest, params.damper),
                                   *mass_estimate.heavier(mest, params.damper),
                                   mass_estimate.settled(mest, params.damper), params.damper,
                                   params.observer.mass_kg, params.observer.g_m_s2, DT_CTRL)
        dmp, (dphi, dtheta) = damper.step(dmp, f_est, amp, enabled,
                                          params.damper, params.observer.mass_kg, DT_CTRL)
        yaw = frames.quat_to_euler(frames.quat_mujoco_to_ardupilot(d.qpos[3:7]))[2]
        accel_off = damper.accel_offset_ne(dphi, dtheta, yaw, GRAVITY_M_S2)
        command = flight.Command(
            pos_target_ned=target, yaw_target_rad=jnp.zeros(()),
            corr_euler=(1.0 - inject_accel) * jnp.stack([dphi, dtheta]),
            corr_mode=params.flight.corr_mode,
            accel_offset_ne=inject_accel * accel_off)
        body = lambda c, x: _physics_step(c, x, model, params, command, hover_thr, frames.ned_to_nwu(pump_ned))
        (d, fs, imu, nav, step, key), (accs, thrs) = jax.lax.scan(body, (d, fs, imu, nav, step, key),
                                                                   jnp.arange(SUBSTEPS))
        acc, thr = accs[-1], thrs[-1]
        out = _record(d, fs, obs, rls, use_rls, params.observer, f_dist, dphi, dtheta, acc, thr, enabled, outputs)
        out["kc"] = damper.gain(dmp, params.damper)
        out["mass_est_kg"] = mest.m_est_kg
        # Every output mode: a pump-release rollout's figures are measured from the let-go on.
        out["release_s"] = path.release_s
        if outputs == "trace":
            out["payload_kg"] = payload_kg(params, _payload_change(step - 1, params)[1])
            out["target_ned"] = target
        return (d, fs, imu, nav, obs, rls, dmp, mest, path, step, key, acc, thr), out

    nav0 = nav_init(d0)
    carry0 = (d0, fs0, imu0, nav0, obs0, rls0, dmp0, mest0, scenario.init(), jnp.zeros((), jnp.int32), k_run, acc0,
              hover_thr)
    _, trace = jax.lax.scan(tick, carry0, None, length=ticks)
    trace["t_s"] = (jnp.arange(ticks) + 1) * DT_CTRL
    return trace


def _record(d, fs, obs, rls, use_rls, obs_params, f_dist, dphi, dtheta, acc, thr, enabled, outputs):
    # Both from xpos, i.e. from the same kinematics pass, so d_rel has no half-step skew.
    veh = frames.nwu_to_ned(d.xpos[plant.VEHICLE])
    pay = frames.nwu_to_ned(d.xpos[plant.PAYLOAD])
    out = {
        "vehicle_ned": veh,
        "payload_ned": pay,
        # The frequency of the observer in use: the EKF's estimate, or the RLS fit's fixed w.
        "ekf_freq_hz": jnp.where(use_rls, rls_observer.freq_hz(obs_params), observer.freq_hz(obs)),
        "corr_rad": jnp.stack([dphi, dtheta]),
        "tilt_rad": jnp.arccos(jnp.clip(frames.tilt_cos(frames.quat_mujoco_to_ardupilot(d.qpos[3:7])), -1.0, 1.0)),
        "cable_angle_rad": plant.cable_angle(d),
    }
    if outputs == "trace":
        out.update({
            "euler_rad": frames.quat_to_euler(frames.quat_mujoco_to_ardupilot(d.qpos[3:7])),
            "lean_target_rad": fs.roll_pitch_target,
            "throttle": thr,
            "accel_frd": acc,
            "f_dist_n": f_dist,
            "ekf_state": obs.x,
            # The force estimate in use without look-ahead: EKF d + c, or the RLS fit now.
            "ekf_force_n": jnp.where(use_rls, rls_observer.fitted_force(rls, obs_params, 0.0)[:2],
                                     observer.force_estimate(obs, 0.0)),
            "rls_theta": rls.theta,
            "control_on": enabled,
            # The attitude and rate loops as ArduPilot logs them (ATT.Des*, RATE, PIDR/PIDP):
            # the shaped attitude target, the filtered rate target, its error to the filtered
            # gyro, the rate integrator and the filtered derivative (identify reads them).
            "att_target_euler_rad": frames.quat_to_euler(fs.att_target),
            "rate_target_rad_s": fs.rate_target_filt,
            "rate_err_rad_s": fs.rate_err_prev,
            "rate_i": fs.rate_i,
            "rate_d": fs.rate_d_filt,
        })
    return out
