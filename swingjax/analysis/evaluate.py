"""From one rollout's 100 Hz traces to the scalar figures of the paper (on device, vmappable).

Windows: the decay time constant tau and the RMS/max swing are measured over a window of
static length `window_s` that starts at the scenario's "control ON" time (the paper measures
every gain, 0 included, from control ON); on the pump-release path at the let-go where that
comes later (before it the pilot drives the swing; a window the run ends inside is fitted on
what the run holds), and a swing never let go has no tau (NaN). The swing frequency is the FFT
peak of d_rel,x from the end of the excitation to the end of the run; the EKF convergence time
is measured from the start of the run (the EKF runs from t = 0, as onboard) against that peak.
"""

from __future__ import annotations

import jax.numpy as jnp

from swingjax.sim import flight, plant, rollout
from swingjax.analysis import metrics
from swingjax.sim.params import DT_CTRL, FlightStack, GRAVITY_M_S2, PHYSICS_HZ, SimParams

SWING_DIVERGED_RAD = jnp.deg2rad(60.0)
FINAL_ERROR_S = 2.0  # the EKF's final frequency error is the mean over the last 2 s


def pendulum_freq_hz(length_m):
    return jnp.sqrt(GRAVITY_M_S2 / length_m) / (2.0 * jnp.pi)


def coupled_freq_hz(length_m, hook_m, m_vehicle, m_payload):
    """Swing frequency of a free vehicle (no position hold): pivot moves with the vehicle.

    With the vehicle free to translate, the pendulum frequency rises by sqrt(1 + m_L / m_Q);
    the fixed-pivot value sqrt(g / l) is the other bound (a perfectly stiff position hold).
    """
    return pendulum_freq_hz(length_m + hook_m) * jnp.sqrt(1.0 + m_payload / m_vehicle)


def fork_amplification(flight_params: FlightStack):
    """Settled vehicle attitude per unit of the fork's per-loop correction, rate feed-forward on.

    The fork multiplies the correction c into the attitude target every 400 Hz loop (dt). The
    input shaping pulls the target back at rate error / ATC_INPUT_TC, so the *target* settles
    ATC_INPUT_TC / dt times c ahead of the demand, and the shaper's rate feed-forward settles
    at -c / dt. With the vehicle at rest, the angle P (ATC_ANG_PIT_P) must cancel that
    feed-forward: the vehicle sits 1 / (ATC_ANG_PIT_P dt) times c behind the target, i.e. at
    (ATC_INPUT_TC - 1 / ATC_ANG_PIT_P) / dt times c (tests/test_flight.py): negative (a lean
    against the correction) whenever ATC_INPUT_TC < 1 / ATC_ANG_PIT_P, as at the defaults.
    A static factor: at the swing frequency the same path has another gain and phase.
    """
    tc = jnp.maximum(flight_params.input_tc_s, flight.INPUT_TC_MIN_S)
    return (tc - 1.0 / flight_params.ang_p) * PHYSICS_HZ


def lean_feedback_gain(params: SimParams):
    """Gain of the positive feedback the damper closes through the vehicle's own lean.

    The accelerometer measures the cable's pull in the body frame (DESIGN, physics notes), so
    when the vehicle leans towards the payload by l faster than the payload can follow, the
    reading grows by m_L g l, and the damper answers with k_c m_L g l / m_Q more lean the same
    way: a loop of gain G = k_c m_L g / m_Q (m_Q the damper's configured vehicle mass) around
    the attitude loop. (In a steady acceleration the payload trails by the lean angle and the
    reading returns to zero, so the loop acts above the swing frequency, not statically.) The
    lag it adds to the correction at the swing frequency grows with G and with the attitude
    loop's own lag; tests/test_rollout.py checks the body-frame reading, studies/lean_feedback
    finds the boundary. Through the fork's per-loop injection (corr_mode fork, attitude
    injection) G carries `fork_amplification`, signed: the lean the vehicle settles at per unit
    of correction. A parameter figure, not a measurement: it says where a rollout sits.
    """
    fork = jnp.asarray((jnp.asarray(params.flight.corr_mode) == flight.CORR_FORK)
                       & (jnp.asarray(params.damper.inject_accel) < 0.5), jnp.float32)
    amplification = 1.0 + fork * (fork_amplification(params.flight) - 1.0)
    return (params.damper.kc * params.payload.mass_kg * GRAVITY_M_S2 / params.observer.mass_kg) * amplification


def window_open_s(trace: dict, params: SimParams):
    """When the evaluation window opens [s]: control ON, or the let-go of a pumped swing if later
    (inf for a pumped swing never let go)."""
    sc = params.scenario
    pumped = sc.path >= 1.5
    release = trace["release_s"][-1] if "release_s" in trace else jnp.inf
    return jnp.where(pumped, jnp.maximum(sc.control_on_s, release), sc.control_on_s)


def _open_tick(opens):
    """The 100 Hz sample at which the window opens (0 for a pumped swing never let go)."""
    return jnp.round(jnp.where(jnp.isfinite(opens), opens, 0.0) / DT_CTRL).astype(jnp.int32)


def figures(trace: dict, params: SimParams, duration_s: float, window_s: float = 20.0) -> dict:
    """Scalar figures of one rollout. `duration_s` and `window_s` are static."""
    n = rollout.n_ticks(duration_s)
    n_win = min(rollout.n_ticks(window_s), n)
    sc = params.scenario
    rel = metrics.relative_displacement(trace["vehicle_ned"], trace["payload_ned"])
    dx, norm = rel["dx_m"], rel["norm_m"]

    opens = window_open_s(trace, params)
    k_open = _open_tick(opens)
    start_on = jnp.clip(k_open, 0, n - n_win)
    # A pumped swing is fitted from its let-go on, also where the run ends inside the window: the
    # samples past the end are left out (a let-go at 5.5 s in a 15 s run is not "no decay").
    # Every other window lies inside the run, where the mask leaves every sample in.
    pumped = sc.path >= 1.5
    decay = metrics.decay_fit(jnp.concatenate([dx, jnp.zeros(n_win, dx.dtype)]), DT_CTRL,
                              jnp.where(pumped, jnp.clip(k_open, 0, n), start_on), n_win,
                              valid=jnp.arange(n + n_win) < n)
    decay["tau_s"] = jnp.where(pumped & ~jnp.isfinite(opens), jnp.nan, decay["tau_s"])   # never let go
    swing = metrics.rms_max(norm, start_on, n_win)

    # FFT of the free swing: from the end of the kick on, the rest of the run zeroed.
    kick_end = jnp.round((sc.kick_time_s + sc.kick_duration_s) / DT_CTRL).astype(jnp.int32)
    after = jnp.arange(n) >= kick_end
    dx_after = jnp.where(after, dx - jnp.sum(jnp.where(after, dx, 0.0)) / jnp.maximum(jnp.sum(after), 1), 0.0)
    fft_hz = metrics.fft_peak_hz(dx_after, DT_CTRL, 0.2, 2.0, pad_to=8 * n)

    ekf_x = trace["ekf_freq_hz"][:, 0]
    conv = metrics.convergence_time(ekf_x, fft_hz, DT_CTRL)
    n_last = rollout.n_ticks(FINAL_ERROR_S)
    final = metrics.final_freq_error(ekf_x, fft_hz, n_last)

    finite = jnp.all(jnp.isfinite(dx)) & jnp.all(jnp.isfinite(ekf_x))
    tilt = trace["tilt_rad"]
    cable = trace["cable_angle_rad"]
    diverged = (~finite | (jnp.max(tilt) > params.flight.angle_max_rad + jnp.deg2rad(5.0))
                | (jnp.max(cable) > SWING_DIVERGED_RAD))
    L = params.payload.cable_length_m
    return {
        "swing_freq_hz": fft_hz,
        "fft_freq_hz": fft_hz,
        "pendulum_freq_hz": pendulum_freq_hz(L),
        "free_vehicle_freq_hz": coupled_freq_hz(L, params.airframe.hook_below_cg_m,
                                                params.airframe.mass_kg, params.payload.mass_kg),
        "window_open_s": opens,
        "tau_s": decay["tau_s"],
        "tau_r2": decay["r2"],
        "tau_end_to_start": decay["end_to_start"],
        "tau_grew": decay["grew"],
        "residual_c_m": decay["residual_c"],
        "ekf_freq_hz": final["mean_hz"],
        "ekf_fft_diff_hz": final["err_hz"],
        "ekf_fft_diff_pct": final["err_pct"],
        "convergence_time_s": conv,
        "converged": jnp.isfinite(conv),
        "drel_rms_m": swing["rms"],
        "drel_max_m": swing["max"],
        "max_tilt_deg": jnp.rad2deg(jnp.max(tilt)),
        "max_cable_angle_deg": jnp.rad2deg(jnp.max(cable)),
        "max_corr_deg": jnp.rad2deg(jnp.max(jnp.abs(trace["corr_rad"]))),
        "lean_feedback_gain": lean_feedback_gain(params),
        "diverged": diverged,
    }


def energy_figures(trace: dict, params: SimParams, duration_s: float, window_s: float = 20.0) -> dict:
    """How the vehicle's own motion feeds or drains the swing, over the evaluation window.

    In the frame of the pivot (the vehicle), the swing energy E = 1/2 m_L |r'|^2 + m_L g (L - r_z)
    (r = payload - vehicle, NED) changes only by the pseudo-force of the pivot's acceleration,
    P = -m_L a_pivot . r', and by drag (the rigid cable does no work there). A correction whose
    net phase leads dissipates (P < 0 on average), one that lags pumps. Reported:
      pivot_damping_1_s   -sum(P) / (2 sum(E)): the part of the envelope's decay rate 1/tau that
                          the vehicle's motion supplies (> 0 damps, < 0 pumps);
      pivot_work_per_cycle  the pivot's work per swing period, as a fraction of the mean energy.
    Positions are truth at 100 Hz; derivatives are central differences (the swing is < 2 Hz).
    The computation is `metrics.pivot_energy`, the one the flight records' episodes use.
    """
    n = rollout.n_ticks(duration_s)
    n_win = min(rollout.n_ticks(window_s), n)
    L = params.payload.cable_length_m + params.airframe.hook_below_cg_m
    start = jnp.clip(_open_tick(window_open_s(trace, params)), 1, n - n_win)
    idx = jnp.arange(n)
    window = (idx >= start) & (idx < start + n_win - 1)
    e = metrics.pivot_energy(trace["vehicle_ned"], trace["payload_ned"], DT_CTRL, L, window,
                             down=(0.0, 0.0, 1.0), half_width=1, gravity_m_s2=GRAVITY_M_S2)
    freq = pendulum_freq_hz(L)
    return {
        "pivot_damping_1_s": e["pivot_damping_1_s"],
        "pivot_work_per_cycle": -2.0 * e["pivot_damping_1_s"] / freq,
    }


MASS_FOLLOW_TOL = 0.1  # the estimate follows once within 10 % of the payload's mass of the new mass


def payload_figures(trace: dict, params: SimParams, duration_s: float) -> dict:
    """How the mass estimate and the scheduled gain follow a payload dropped or picked up in
    flight (scenario.payload_change). `duration_s` is static.

      mest_settle_s          from the change until mass_est_kg stays within MASS_FOLLOW_TOL of
                             payload.mass_kg around the new true mass (NaN: no change, or never)
      mest_final_kg          the estimate at the end of the run
      kc_peak                the largest k_c in use over the run (kc_mode 0: kc itself)
      max_corr_after_change_deg  the largest correction angle after the change (NaN: no change)
    """
    n = rollout.n_ticks(duration_s)
    sc, m = params.scenario, params.payload.mass_kg
    idx = jnp.arange(n)
    mode = jnp.round(sc.payload_change)
    change = mode > 0.5
    k_change = jnp.round(sc.payload_change_s / DT_CTRL).astype(jnp.int32)
    after = change & (idx + 1 > k_change)  # samples recorded after the change's physics step
    m_new = jnp.where(mode == 1.0, plant.PAYLOAD_NONE_KG, m)
    est = trace["mass_est_kg"]
    off = after & ~(jnp.abs(est - m_new) <= MASS_FOLLOW_TOL * m)
    first = jnp.min(jnp.where(after, idx, n))
    settle = jnp.maximum(jnp.max(jnp.where(off, idx, -1)) + 1, first)
    settle_s = jnp.where(change & (settle < n), (settle + 1) * DT_CTRL - sc.payload_change_s, jnp.nan)
    corr = jnp.max(jnp.abs(trace["corr_rad"]), axis=-1)
    return {
        "mest_settle_s": settle_s,
        "mest_final_kg": est[-1],
        "kc_peak": jnp.max(trace["kc"]),
        "max_corr_after_change_deg": jnp.where(change, jnp.rad2deg(jnp.max(jnp.where(after, corr, 0.0))), jnp.nan),
    }
