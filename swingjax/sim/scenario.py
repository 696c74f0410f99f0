"""Excitation and trajectories: where the position target is at each 100 Hz tick.

Paths (Scenario.path): 0 hover-and-kick (the swing from a force pulse on the payload,
rollout._external_forces), 1 the paper's III-F zigzag of jumped waypoints, 2 pump-then-release
(the excitation of the authors' MoCap flights). `init()`, then `step(state, t, pos, Scenario,
dt, rel, rel_vel, omega)` per tick. The rules of each path: docs/models.md, "sim/scenario.py".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from swingjax.sim.params import GRAVITY_M_S2, Scenario, pytree_dataclass, replace

RELEASE_SHARE = 0.8     # of release_amp_m the payload must be out at the release


@pytree_dataclass
class PathState:
    vertex: jnp.ndarray        # 0 = not started (hover at the origin), k >= 1 = current vertex
    dwell_s: jnp.ndarray       # time spent within the arrival radius of the current vertex
    release_s: jnp.ndarray     # pump: time the pilot let go (inf while pumping or not pumping)
    hold_ne: jnp.ndarray       # pump: the North-East target held after the release


def init() -> PathState:
    return PathState(vertex=jnp.zeros((), jnp.int32), dwell_s=jnp.zeros(()),
                     release_s=jnp.full((), jnp.inf), hold_ne=jnp.zeros(2))



def vertex_ne(k, sc: Scenario):
    """North-East position of vertex k (k >= 1); the origin for k = 0."""
    north = jnp.where(k % 2 == 1, sc.zigzag_amp_m, -sc.zigzag_amp_m)
    east = (k - 1) * sc.zigzag_east_step_m
    return jnp.where(k >= 1, jnp.stack([north, east]), jnp.zeros(2))


def _pump_target(state: PathState, t_s, pos_ned, rel_ned, rel_vel_ned, sc: Scenario, omega_rad_s):
    """North-East target of the pump and its release latch (rel = payload - vehicle, NED)."""
    pumping = (t_s >= sc.pump_start_s) & ~jnp.isfinite(state.release_s)
    # Swing phase from the North offset and its rate, advanced by pump_phase_rad.
    lead = jnp.cos(sc.pump_phase_rad) * rel_ned[0] - jnp.sin(sc.pump_phase_rad) * rel_vel_ned[0] / omega_rad_s
    by_force = (sc.pump_force_n > 0.0) & (t_s >= sc.pump_start_s + sc.pump_force_after_s)
    drive = jnp.where(by_force, 0.0, sc.pump_amp_m * jnp.sign(lead)) * jnp.array([1.0, 0.0])
    # Let go once the swing's energy reaches the asked North amplitude (a pendulum from the
    # vehicle, exact at any angle: cos(theta_max) = (g r_down - |r'|^2 / 2) / (g l)) and the
    # payload is out near it: where the vehicle's own motion carries part of the relative
    # velocity (short cables) the energy alone overstates the swing.
    length = jnp.linalg.norm(rel_ned)
    cos_max = (GRAVITY_M_S2 * rel_ned[2] - 0.5 * jnp.sum(rel_vel_ned ** 2)) / (GRAVITY_M_S2 * length)
    reach = length * jnp.sqrt(jnp.clip(1.0 - jnp.clip(cos_max, -1.0, 1.0) ** 2, 0.0, 1.0))
    out = (reach >= sc.release_amp_m) & (jnp.abs(rel_ned[0]) >= RELEASE_SHARE * sc.release_amp_m)
    let_go = pumping & (out | (t_s >= sc.pump_start_s + sc.pump_max_s))
    release_s = jnp.where(let_go, t_s, state.release_s)
    hold_ne = jnp.where(let_go, jnp.where(by_force, 0.0, pos_ned[:2]), state.hold_ne)
    target_ne = jnp.where(jnp.isfinite(release_s), hold_ne,
                          jnp.where(t_s >= sc.pump_start_s, drive, jnp.zeros(2)))
    push = pumping & ~let_go & by_force
    force_ned = jnp.where(push, sc.pump_force_n * jnp.sign(rel_vel_ned[0]), 0.0) * jnp.array([1.0, 0.0, 0.0])
    return replace(state, release_s=release_s, hold_ne=hold_ne), target_ne, force_ned


def step(state: PathState, t_s, pos_ned, sc: Scenario, dt, rel_ned=None, rel_vel_ned=None,
         omega_rad_s=1.0):
    """Advance the path one tick; returns (state, position target NED), and with `rel_ned`
    also the pump's force on the payload (NED, zero unless pumping by force).

    `rel_ned`, `rel_vel_ned` (payload minus vehicle) and the swing's angular frequency drive
    the pump; the other paths ignore them.
    """
    zig = (sc.path >= 0.5) & (sc.path < 1.5)
    last = jnp.round(sc.zigzag_reversals).astype(jnp.int32) + 1
    started = (t_s >= sc.zigzag_start_s) & zig
    vertex = jnp.where(started & (state.vertex == 0), 1, state.vertex)
    near = jnp.linalg.norm(pos_ned[:2] - vertex_ne(vertex, sc)) <= sc.arrival_radius_m
    dwell = jnp.where(near & (vertex >= 1), state.dwell_s + dt, 0.0)
    advance = (dwell >= sc.zigzag_dwell_s) & (vertex >= 1) & (vertex < last)
    vertex = jnp.where(advance, vertex + 1, vertex)
    dwell = jnp.where(advance, 0.0, dwell)
    target_ne = vertex_ne(vertex, sc)
    state = replace(state, vertex=vertex, dwell_s=dwell)
    if rel_ned is None:
        return state, jnp.concatenate([target_ne, jnp.stack([-sc.hover_alt_m])])
    pumped, pump_ne, force_ned = _pump_target(state, t_s, pos_ned, rel_ned, rel_vel_ned, sc, omega_rad_s)
    pump = sc.path >= 1.5
    state = jax.tree_util.tree_map(lambda a, b: jnp.where(pump, a, b), pumped, state)
    target_ne = jnp.where(pump, pump_ne, target_ne)
    target = jnp.concatenate([target_ne, jnp.stack([-sc.hover_alt_m])])
    return state, target, jnp.where(pump, force_ned, 0.0)
