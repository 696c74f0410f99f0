"""`swingjax bench`: closed-loop rollout-steps per second against the serial baseline and raw mjx.step.

    print(bench.format_report(bench.run([1, 64], kind="cpu")))

What each number times: docs/engine.md; the measured numbers: docs/reference.md.
"""

from __future__ import annotations

import platform
import resource
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from swingjax.engine import devices, sweep
from swingjax.sim import flight, plant, rollout
from swingjax.sim._mjx import IMPL, mjx
from swingjax.sim.params import SUBSTEPS, Scenario, SimParams, replace, with_values


# bench's refusals are the device choice's, shared with identify and validate (devices.py).
BenchError = devices.DeviceError
pick_devices = devices.pick


def _timed(fn, repeats: int) -> list:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t)
    return out


def closed_loop(batch: int, duration_s: float, repeats: int, device, impl: str = IMPL) -> dict:
    leaves = ("damper.kc",)
    window = min(20.0, duration_s - float(Scenario().control_on_s))
    fn = sweep.chunk_function(leaves, float(duration_s), float(window), impl)
    base = with_values(SimParams(), {"scenario.duration_s": duration_s})
    kc = np.linspace(0.0, 0.3, batch, dtype=np.float32)
    params = replace(base, damper=replace(base.damper, kc=kc))
    params, seeds = jax.device_put((params, jnp.arange(batch, dtype=jnp.uint32)), device)
    t = time.perf_counter()
    compiled = fn.lower(params, seeds).compile()
    compile_s = time.perf_counter() - t
    mem = compiled.memory_analysis()
    jax.block_until_ready(compiled(params, seeds))  # warm
    times = _timed(lambda: compiled(params, seeds), repeats)
    steps = batch * rollout.n_ticks(duration_s) * SUBSTEPS
    return {"steps_per_s": steps / statistics.median(times), "median_s": statistics.median(times),
            "times_s": times, "compile_s": compile_s,
            "temp_bytes": int(getattr(mem, "temp_size_in_bytes", 0) or 0)}


def physics(batch: int, n_steps: int, repeats: int, device, impl: str = IMPL) -> dict:
    p = SimParams()
    model = plant.apply(plant.base_model(impl), p.airframe, p.payload)
    hover = flight.hover_throttle(p.airframe, p.payload, p.flight)
    thrust = plant.rotor_thrust_n(flight.thrust_to_actuator(hover, p.flight), p.airframe, p.flight)

    # The data is made inside the vmap, as the closed loop makes it: Warp's mjx.Data keeps some
    # fields once for the whole batch, so a Data copied along a batch axis is not one of its.
    def one(tilt):
        d = plant.make_data(model).replace(qpos=plant.initial_qpos(1.0), act=thrust * jnp.ones(4),
                                           ctrl=thrust * jnp.ones(4))
        d = d.replace(qvel=d.qvel.at[3].set(tilt))
        return jax.lax.scan(lambda d, _: (mjx.step(model, d), None), d, None, length=n_steps)[0].qpos

    fn = jax.jit(jax.vmap(one))
    # A tiny per-rollout tilt so the batch is not one rollout copied.
    tilts = jax.device_put(jnp.linspace(0.0, 0.01, batch), device)
    t = time.perf_counter()
    compiled = fn.lower(tilts).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(compiled(tilts))
    times = _timed(lambda: compiled(tilts), repeats)
    return {"steps_per_s": batch * n_steps / statistics.median(times), "median_s": statistics.median(times),
            "times_s": times, "compile_s": compile_s}


def serial(n_rollouts: int, duration_s: float, repeats: int) -> dict:
    from swingjax.engine import baseline
    p = with_values(SimParams(), {"scenario.duration_s": duration_s, "damper.kc": 0.3})
    runs = [baseline.steps_per_second(p, n_rollouts, duration_s) for _ in range(repeats)]
    rates = [r["steps_per_s"] for r in runs]
    return {"steps_per_s": statistics.median(rates), "rates": rates, "n_rollouts": n_rollouts}


def peak_memory_bytes(device) -> dict:
    out = {"host_peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    try:
        stats = device.memory_stats() or {}
    except Exception:
        stats = {}
    if "peak_bytes_in_use" in stats:
        out["device_peak_bytes"] = int(stats["peak_bytes_in_use"])
    return out


def run(batches: list, kind: str = "cpu", duration_s: float = 10.0, repeats: int = 3,
        serial_rollouts: int = 2, progress=print, impl: str = IMPL) -> dict:
    device = pick_devices(kind)[0]
    progress(f"device: {device.device_kind} ({device.platform}), MJX implementation {impl}; rollouts of "
             f"{duration_s:g} s = {rollout.n_ticks(duration_s) * SUBSTEPS} steps")
    progress(f"serial baseline: classic mj_step + numpy stack, {serial_rollouts} rollouts x {repeats} ...")
    ser = serial(serial_rollouts, duration_s, repeats)
    rows = []
    for b in batches:
        progress(f"batch {b}: closed loop (compile + {repeats} runs) ...")
        cl = closed_loop(b, duration_s, repeats, device, impl)
        progress(f"batch {b}: raw mjx.step ...")
        ph = physics(b, rollout.n_ticks(duration_s) * SUBSTEPS, repeats, device, impl)
        rows.append({"batch": b, "closed_loop_steps_per_s": cl["steps_per_s"],
                     "physics_steps_per_s": ph["steps_per_s"],
                     "serial_steps_per_s": ser["steps_per_s"],
                     "ratio": cl["steps_per_s"] / ser["steps_per_s"],
                     "physics_fraction": cl["steps_per_s"] / ph["steps_per_s"],
                     "closed_loop_compile_s": cl["compile_s"], "physics_compile_s": ph["compile_s"],
                     "closed_loop_times_s": cl["times_s"], "physics_times_s": ph["times_s"],
                     "chunk_temp_bytes": cl["temp_bytes"]})
    best = max(rows, key=lambda r: r["closed_loop_steps_per_s"])
    return {"device": device.device_kind, "platform": device.platform, "host": platform.node(),
            "cpu_count": _cpu_count(), "jax": jax.__version__, "impl": impl, "duration_s": duration_s,
            "repeats": repeats, "serial": ser, "batches": rows,
            "best_batch": best["batch"], "closed_loop_steps_per_s": best["closed_loop_steps_per_s"],
            "ratio": best["ratio"], "physics_fraction": best["physics_fraction"],
            **peak_memory_bytes(device)}


def _cpu_count() -> int:
    import os
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def format_report(r: dict) -> str:
    # "impl" is absent from measurements written before issue 27: those ran MJX's JAX implementation.
    lines = [f"device {r['device']} ({r['platform']}), {r['cpu_count']} CPU cores, jax {r['jax']}, "
             f"MJX {r.get('impl', 'jax')}; "
             f"{r['duration_s']:g} s rollouts, medians of {r['repeats']}",
             f"serial baseline (mj_step + numpy, one rollout after another): "
             f"{r['serial']['steps_per_s']:.3g} steps/s",
             f"{'batch':>7} {'closed loop':>12} {'raw mjx.step':>13} {'ratio':>7} {'physics frac':>13} "
             f"{'compile':>8} {'chunk temp':>11}"]
    for row in r["batches"]:
        lines.append(f"{row['batch']:>7} {row['closed_loop_steps_per_s']:>12.3g} "
                     f"{row['physics_steps_per_s']:>13.3g} {row['ratio']:>7.1f} "
                     f"{row['physics_fraction']:>13.2f} {row['closed_loop_compile_s']:>7.1f}s "
                     f"{row['chunk_temp_bytes'] / 2**20:>9.1f}MB")
    mem = f"host peak RSS {r['host_peak_rss_bytes'] / 2**20:.0f} MB"
    if "device_peak_bytes" in r:
        mem += f", device peak {r['device_peak_bytes'] / 2**30:.2f} GB"
    lines.append(f"best: batch {r['best_batch']}, {r['closed_loop_steps_per_s']:.3g} steps/s, "
                 f"{r['ratio']:.1f}x serial, {100 * r['physics_fraction']:.0f} % of raw mjx.step; {mem}")
    return "\n".join(lines)
