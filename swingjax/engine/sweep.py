"""The sweep engine: a grid of conditions x seeds as one jit-once, chunked, sharded, resumable batch.

    df = sweep.run(spec.make_spec(axes, seeds=8), "runs/my_sweep")     # resume=True finishes one

Each chunk is one call of jit(vmap(rollout + figures)) over its rollouts; only the scalar figures
leave the device, and store.py writes them as a part of DIR/runs.parquet as each chunk finishes.
Chunk sizes, seeds and sharding: docs/engine.md.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from swingjax.analysis import evaluate
from swingjax.engine import grid, store
from swingjax.engine.spec import (NO_MIX, SweepError, SweepSpec, base_params, differing_key, manifest_impl,
                                  same_spec, spec_hash)
from swingjax.sim import rollout
from swingjax.sim._mjx import IMPL
from swingjax.sim.params import SimParams, replace

# Device memory a rollout needs per simulated second, with a third in hand over XLA's memory
# analysis of compiled chunks (docs/engine.md).
BYTES_PER_ROLLOUT_SECOND = 16_000
BYTES_PER_ROLLOUT_GUESS = 30 * BYTES_PER_ROLLOUT_SECOND
CPU_CHUNK_MAX = 256       # on CPU a bigger chunk is no faster and makes the progress bar coarse
GPU_CHUNK_MAX = 65536
MEMORY_FRACTION = 0.5     # of the free device memory a chunk may use


def rollout_index(spec: SweepSpec) -> tuple[np.ndarray, np.ndarray]:
    r = np.arange(spec.n_rollouts)
    return r // spec.seeds, r % spec.seeds


# ---------------------------------------------------------------- batched parameters

def swept_leaves(spec: SweepSpec) -> tuple:
    out = []
    for a in spec.axes:
        out += list(grid.leaf_values(a.name, a.values))
    return tuple(out)


def batch_params(spec: SweepSpec, rows: np.ndarray) -> SimParams:
    """Parameter pytree for the rollouts `rows`: swept leaves are (len(rows),) float32 arrays."""
    base = base_params(spec.fixed)
    point, _ = rollout_index(spec)
    pts = np.asarray(spec.points, dtype=np.float64).reshape(spec.n_points, len(spec.axes))[point[rows]]
    values = {}
    for j, a in enumerate(spec.axes):
        values.update({k: v.astype(np.float32) for k, v in grid.leaf_values(a.name, pts[:, j]).items()})
    changes: dict = {}
    for dotted, v in values.items():
        group, _, name = dotted.partition(".")
        changes.setdefault(group, {})[name] = v
    for group, kv in changes.items():
        base = replace(base, **{group: replace(getattr(base, group), **kv)})
    return base


def _axes_for(leaves: tuple) -> SimParams:
    axes = jax.tree.map(lambda _: None, SimParams())
    changes: dict = {}
    for dotted in leaves:
        group, _, name = dotted.partition(".")
        changes.setdefault(group, {})[name] = 0
    for group, kv in changes.items():
        axes = replace(axes, **{group: replace(getattr(axes, group), **kv)})
    return axes


def in_axes(spec: SweepSpec) -> SimParams:
    """vmap in_axes: 0 on swept leaves, None elsewhere (MuJoCo Playground style)."""
    return _axes_for(swept_leaves(spec))


def chunk_function(leaves: tuple, duration_s: float, window_s: float, impl: str = IMPL):
    """jit(vmap(rollout -> figures)) for one set of swept leaves. Values, fixed settings and seeds
    are all traced arguments: only the set of swept leaves, the two static lengths and MJX's
    implementation (sim/_mjx.py) key it."""
    return _chunk_function(leaves, float(duration_s), float(window_s), impl)


@functools.lru_cache(maxsize=8)
def _chunk_function(leaves: tuple, duration_s: float, window_s: float, impl: str):
    axes = _axes_for(leaves)

    def one(params, seed):
        trace = rollout.simulate(params, jax.random.PRNGKey(seed), duration_s=duration_s,
                                 outputs="metrics", impl=impl)
        figs = evaluate.figures(trace, params, duration_s, window_s)
        figs.update(evaluate.energy_figures(trace, params, duration_s, window_s))
        figs.update(evaluate.payload_figures(trace, params, duration_s))
        return figs

    return jax.jit(jax.vmap(one, in_axes=(axes, 0)))


# ---------------------------------------------------------------- devices and chunk size

def free_memory_bytes(device) -> int:
    stats = None
    try:
        stats = device.memory_stats()
    except Exception:  # CPU backends may not report
        stats = None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 4 << 30


def auto_chunk_size(n_rollouts: int, devices, bytes_per_rollout: int = BYTES_PER_ROLLOUT_GUESS) -> int:
    """Largest chunk that fits MEMORY_FRACTION of the free memory of every device, a multiple of
    the device count; capped (CPU: progress granularity; GPU: beyond the throughput plateau)."""
    n_dev = len(devices)
    per_dev = min(free_memory_bytes(d) for d in devices) * MEMORY_FRACTION // max(bytes_per_rollout, 1)
    cap = CPU_CHUNK_MAX if devices[0].platform == "cpu" else GPU_CHUNK_MAX
    size = int(min(per_dev * n_dev, cap * n_dev))
    need = -(-n_rollouts // n_dev) * n_dev   # no point in a chunk bigger than the sweep
    size = min(size, need)
    return max(n_dev, size - size % n_dev)


def _sharding(devices):
    if len(devices) == 1:
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("rollout",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("rollout"))


def _place(params: SimParams, seeds: np.ndarray, axes: SimParams, sharding):
    """Swept leaves and seeds split over the devices along the rollout axis; the rest replicated."""
    if sharding is None:
        return params, jnp.asarray(seeds)
    flat, tree = jax.tree.flatten(params)
    flat_axes = jax.tree.flatten(axes, is_leaf=lambda x: x is None)[0]
    placed = [jax.device_put(v, sharding) if ax == 0 else v for v, ax in zip(flat, flat_axes)]
    return jax.tree.unflatten(tree, placed), jax.device_put(jnp.asarray(seeds), sharding)


# ---------------------------------------------------------------- rows of the table

def _rows_frame(spec: SweepSpec, rows: np.ndarray, figs: dict) -> pd.DataFrame:
    point, seed = rollout_index(spec)
    base = base_params(spec.fixed)   # unswept names: one value for every row
    cols = {"rollout": rows.astype(np.int64), "point": point[rows].astype(np.int64),
            "seed": seed[rows].astype(np.int64)}
    pts = np.asarray(spec.points, dtype=np.float64).reshape(spec.n_points, len(spec.axes))[point[rows]]
    for name in grid.SWEEPABLE:
        # Swept names carry the exact values asked for (the device sees them as float32).
        v = pts[:, spec.names.index(name)] if name in spec.names else grid.user_value(name, base)
        cols[name] = np.broadcast_to(v, rows.shape).astype(np.float64)
    for k, v in figs.items():
        v = np.asarray(v)
        cols[k] = v.astype(bool) if v.dtype == bool else v.astype(np.float64)
    return pd.DataFrame(cols)


# ---------------------------------------------------------------- running

@dataclasses.dataclass
class Progress:
    """Rollouts done, rollouts/s and ETA on one stderr line (a new line per update off a tty)."""
    total: int
    done: int = 0
    stream: object = dataclasses.field(default_factory=lambda: sys.stderr)
    started: float = dataclasses.field(default_factory=time.perf_counter)
    computed: int = 0
    first_s: float = 0.0
    first_n: int = 0

    def update(self, n: int, note: str = "") -> None:
        now = time.perf_counter()
        if self.computed == 0:
            # The first chunk carries the compile: the rate is measured from its end on.
            self.first_s, self.first_n, self.started = now - self.started, n, now
            rate = n / max(self.first_s, 1e-9)
        else:
            rate = (self.computed + n - self.first_n) / max(now - self.started, 1e-9)
        self.computed += n
        self.done += n
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        bar_w = 24
        fill = int(bar_w * self.done / max(self.total, 1))
        line = (f"[{'#' * fill}{'.' * (bar_w - fill)}] {self.done}/{self.total} rollouts  "
                f"{rate:.1f} rollouts/s  ETA {_hms(eta)}{('  ' + note) if note else ''}")
        tty = getattr(self.stream, "isatty", lambda: False)()
        self.stream.write(("\r" + line + " " * 4) if tty else line + "\n")
        if tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()

    def say(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()


def _hms(s: float) -> str:
    if not np.isfinite(s):
        return "--:--"
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


def settled(out_dir: Path, spec: SweepSpec, resume: bool, force: bool) -> bool:
    """True when prepare() returns the manifest's chunk size or refuses without sizing a chunk
    (so without a device): a sweep to resume, or one that is there without --force."""
    out_dir = Path(out_dir)
    manifest = (out_dir / store.MANIFEST).exists()
    has_runs = bool(store.done_chunks(out_dir)) if out_dir.is_dir() else False
    if not out_dir.is_dir():
        return out_dir.exists()
    if manifest and (resume or not has_runs):
        old = store.read_manifest(out_dir)
        same = same_spec(old, spec.to_json())
        return (same and has_runs) or (not same and not force)
    return (manifest or (out_dir / store.TABLE).exists()) and not force


def prepare(out_dir: Path, spec: SweepSpec, resume: bool, force: bool, chunk_size: int | None,
            devices) -> int:
    """Create or check DIR/sweep.json; return the chunk size the sweep uses."""
    out_dir = Path(out_dir)
    manifest = out_dir / store.MANIFEST
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"--out {out_dir}: is a file, not a folder")
    has_runs = bool(store.done_chunks(out_dir))
    if manifest.exists() and (resume or not has_runs):
        old = store.read_manifest(out_dir)
        mine = spec.to_json()
        if has_runs and manifest_impl(old) != spec.impl and not force:
            raise SweepError(f"--resume: --out {out_dir} holds a sweep computed with --impl "
                             f"{manifest_impl(old)} (its {store.MANIFEST}), this run asks for --impl {spec.impl}; "
                             f"{NO_MIX}: give --impl {manifest_impl(old)}, another --out, or --force to start over")
        differs = differing_key(old, mine)
        if differs is None and has_runs:
            pinned = int(old["chunk_size"])
            if chunk_size is not None and chunk_size != pinned:
                raise SweepError(f"--chunk {chunk_size}: the sweep in --out {out_dir} runs in chunks of {pinned} "
                                 f"(sweep.json pins them, so the finished table is the one an uninterrupted run "
                                 f"writes); drop --chunk, or pass --force to start over")
            return pinned
        if differs is not None and not force:
            what = "a different sweep" if has_runs else "the manifest (no runs) of a different sweep"
            raise SweepError(f"{'--resume: ' if resume else ''}--out {out_dir} holds {what} ({differs} "
                             f"differs); use another --out or --force to start over")
        # The same spec without runs (a committed study's sweep.json, or a run stopped before its
        # first chunk): computed afresh, in chunks sized for this machine.
    elif manifest.exists() or (out_dir / store.TABLE).exists():
        if not force:
            raise SweepError(f"--out {out_dir} already holds a sweep; pass --resume to finish it "
                             f"or --force to start over")
    store.clear_table(out_dir)
    if manifest.exists() and force:
        manifest.unlink()
    size = chunk_size or auto_chunk_size(spec.n_rollouts, devices,
                                         int(BYTES_PER_ROLLOUT_SECOND * spec.duration_s))
    if size % len(devices):
        raise SweepError(f"--chunk {size}: must be a multiple of the {len(devices)} devices")
    body = dict(spec.to_json(), chunk_size=int(size))
    out_dir.mkdir(parents=True, exist_ok=True)
    store.write_manifest(out_dir, body)
    return int(size)


def launch_chunk(spec: SweepSpec, c: int, size: int, devices=None):
    """Dispatch chunk c (asynchronously); returns (rows kept, device figures)."""
    devices = list(devices or jax.local_devices())
    n = spec.n_rollouts
    fn = chunk_function(swept_leaves(spec), spec.duration_s, spec.window_s, spec.impl)
    rows = np.minimum(np.arange(c * size, (c + 1) * size), n - 1)  # pad by repeating the last rollout
    _, seeds = rollout_index(spec)
    placed, keys = _place(batch_params(spec, rows), seeds[rows].astype(np.uint32), in_axes(spec),
                          _sharding(devices))
    return np.arange(c * size, min((c + 1) * size, n)), fn(placed, keys)


def finish_chunk(spec: SweepSpec, keep: np.ndarray, figs) -> pd.DataFrame:
    """Wait for a launched chunk; its rows as a table (padding dropped)."""
    figs = jax.device_get(figs)
    return _rows_frame(spec, keep, {k: np.asarray(v)[: len(keep)] for k, v in figs.items()})


def compute_chunk(spec: SweepSpec, c: int, size: int, devices=None) -> pd.DataFrame:
    """One chunk start to finish (what a remote worker runs)."""
    return finish_chunk(spec, *launch_chunk(spec, c, size, devices))


def pending_chunks(out_dir: Path, spec: SweepSpec, size: int, progress: Progress) -> list:
    """Clear half-written parts, count what is done, return the chunks still to run."""
    n = spec.n_rollouts
    n_chunks = -(-n // size)
    store.clear_stale(out_dir)
    have = store.done_chunks(out_dir)
    sha = spec_hash(store.read_manifest(out_dir))
    for c in sorted(have):
        why = store.part_problem(store.part_path(out_dir, c), min(size, n - c * size) if c < n_chunks else 0)
        # A whole part of the other implementation is somebody's computed work, not damage: refused, not redone.
        if not why and (mixed := store.impl_problem(store.part_path(out_dir, c), spec.impl, out_dir / store.MANIFEST)):
            raise SweepError(mixed)
        if not why and store.part_provenance(store.part_path(out_dir, c)).get(store.HASH_KEY) != sha:
            why = "was not computed for this sweep (its spec hash differs or is missing)"
        if why:  # parts are written atomically, so this is damage from outside: recompute the chunk
            progress.say(f"{store.part_path(out_dir, c)} {why}; computing that chunk again")
            store.part_path(out_dir, c).unlink()
            have.discard(c)
    progress.total = n
    progress.done = min(n, sum(min(size, n - c * size) for c in have if c < n_chunks))
    if have:
        progress.say(f"resuming: {len(have)} of {n_chunks} chunks already in {out_dir / store.TABLE}")
    return [c for c in range(n_chunks) if c not in have]


def run(spec: SweepSpec, out_dir: Path, resume: bool = False, force: bool = False,
        chunk_size: int | None = None, progress: Progress | None = None,
        devices=None, on_chunk: Callable | None = None) -> pd.DataFrame:
    """Run (or finish) a sweep into DIR; returns the whole table. Finished chunks are on disk at once."""
    out_dir = Path(out_dir)
    devices = list(devices or jax.local_devices())
    size = prepare(out_dir, spec, resume, force, chunk_size, devices)
    progress = progress or Progress(spec.n_rollouts)
    todo = pending_chunks(out_dir, spec, size, progress)
    if todo:
        progress.say(f"{spec.n_rollouts} rollouts ({spec.n_points} conditions x {spec.seeds} seeds) in "
                     f"{-(-spec.n_rollouts // size)} chunks of {size} on {len(devices)} "
                     f"{devices[0].platform} device(s); compiling (CPU: ~20-60 s) ...")
    sha = spec_hash(store.read_manifest(out_dir))
    pending = launch_chunk(spec, todo[0], size, devices) if todo else None
    for i, c in enumerate(todo):
        keep, figs = pending
        # Dispatch the next chunk before waiting on this one: the device never idles on the host.
        pending = launch_chunk(spec, todo[i + 1], size, devices) if i + 1 < len(todo) else None
        store.write_chunk(out_dir, c, finish_chunk(spec, keep, figs), sha, spec.impl)
        progress.update(len(keep))
        if on_chunk is not None:
            on_chunk(c)
    return store.load_table(out_dir)
