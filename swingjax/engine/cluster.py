"""Sweeps on Ray: the sweep engine's chunks computed by a pool of Ray actors, one per GPU or CPU set.

    df = cluster.run_ray(spec, out_dir, address=cluster.parse_cluster("ray://HOST:10001"))

The table, manifest and --resume are those of sweep.run (the driver writes every chunk through
store.py); the driver/actor split and the retries: docs/engine.md. Ray is an optional extra
(`pip install 'swingjax[cluster]'`), imported only when called.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import os
from pathlib import Path
from typing import Callable

import pandas as pd

import swingjax
from swingjax.engine import store, sweep
from swingjax.engine.spec import SweepError, SweepSpec

MISSING_RAY = "Ray is not installed: pip install 'swingjax[cluster]'"
# One chunk computing and one queued per actor: the device never waits for the driver's round trip,
# and a lost actor loses at most two chunks.
IN_FLIGHT_PER_WORKER = 2
MAX_ATTEMPTS = 3
# Test hook: a path; the first worker to start a chunk creates the file and dies (os._exit), as a
# worker killed mid-chunk would. Unset in normal use.
CRASH_ONCE_ENV = "SWINGJAX_CLUSTER_CRASH_ONCE"


class ClusterError(SweepError):
    """A Ray sweep that cannot run as asked (Ray missing, bad address or worker options); one line."""


def import_ray():
    try:
        import ray
    except ImportError:
        raise ClusterError(MISSING_RAY) from None
    return ray


def parse_cluster(text: str, where: str = "--cluster") -> str | None:
    """`ray` -> None (a local Ray instance, or the cluster in $RAY_ADDRESS, e.g. under `ray job
    submit`); `ray://HOST:10001` -> itself (Ray Client); `ray:ADDRESS` -> ADDRESS (`auto`,
    `HOST:6379`: a driver on a cluster node)."""
    if text == "ray":
        return None
    if text.startswith("ray://"):
        if len(text) > len("ray://"):
            return text
    elif text.startswith("ray:") and len(text) > len("ray:"):
        return text[len("ray:"):]
    raise ClusterError(f"{where} {text!r}: expected ray, ray://HOST:PORT or ray:ADDRESS (e.g. ray:auto)")


@dataclasses.dataclass(frozen=True)
class TaskDevice:
    """The device one actor computes on, measured there; what sweep.auto_chunk_size reads."""
    platform: str
    free_bytes: int

    def memory_stats(self) -> dict:
        return {"bytes_limit": self.free_bytes, "bytes_in_use": 0}


def _crash_if_asked() -> None:
    marker = os.environ.get(CRASH_ONCE_ENV)
    if not marker:
        return
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))  # exactly one worker claims it
    except FileExistsError:
        return
    os._exit(1)


class ChunkWorker:
    """One Ray actor: one device, and one compiled chunk function reused for every chunk it gets."""

    def probe(self) -> TaskDevice:
        import jax
        device = jax.local_devices()[0]
        return TaskDevice(device.platform, int(sweep.free_memory_bytes(device)))

    def compute(self, spec: SweepSpec, c: int, size: int) -> pd.DataFrame:
        _crash_if_asked()
        from swingjax.sim import versions
        # The driver checked its own install; a worker's image may lack warp-lang: one line, not a trace.
        versions.require(spec.impl, "a Ray worker's --impl")
        import jax
        # One device per task, whatever XLA_FLAGS the worker inherited: the chunk's numerics are
        # those of a one-device local run with the same chunk size.
        return sweep.compute_chunk(spec, c, size, jax.local_devices()[:1])


def _check_options(chunk_size, num_workers, cpus_per_task, gpus_per_task) -> None:
    if chunk_size is not None and (int(chunk_size) != chunk_size or chunk_size < 1):
        raise ClusterError(f"--chunk {chunk_size}: must be a positive integer")
    if num_workers is not None and (int(num_workers) != num_workers or num_workers < 1):
        raise ClusterError(f"--workers {num_workers}: must be a positive integer")
    if cpus_per_task is not None and not cpus_per_task > 0:
        raise ClusterError(f"--cpus-per-task {cpus_per_task}: must be positive")
    if gpus_per_task is not None and gpus_per_task not in (0, 1):
        raise ClusterError(f"--gpus-per-task {gpus_per_task}: must be 0 (CPU workers) or 1 "
                           f"(one GPU per worker; a chunk is sized to one device)")


def _connect(ray, address, num_workers, cpus_per_task) -> bool:
    """ray.init unless the caller already did; True when this call must shut Ray down again."""
    if ray.is_initialized():
        return False
    # The workers import the driver's swingjax, so the table never depends on what the cluster's
    # image has installed (jax, mujoco-mjx and the rest must be there). Ray uploads a local folder
    # only for the whole job, i.e. here.
    job_env = {"py_modules": [str(Path(swingjax.__file__).parent)]}
    quiet = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING,
                 runtime_env=job_env)
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        quiet.pop("include_dashboard")  # a setting of the cluster, not of a driver that connects
        try:
            ray.init(address=address, **quiet)
        except ConnectionError as e:  # no cluster there, client port closed, timeout
            raise ClusterError(f"cannot connect to Ray at {address}: {_first_line(e)}") from None
    else:
        # A local instance as big as asked, so `num_workers` actors fit whatever the core count.
        per = cpus_per_task or 1
        ray.init(num_cpus=None if num_workers is None else num_workers * per, **quiet)
    return True


class _Pool:
    """Slot i holds one actor; a dead actor's slot gets a fresh one (generation + 1)."""

    def __init__(self, actor_class):
        self.actor_class = actor_class
        self.actors: list = []
        self.generation: list = []

    def start(self) -> int:
        self.actors.append(self.actor_class.remote())
        self.generation.append(0)
        return len(self.actors) - 1

    def replace(self, ray, slot: int) -> None:
        _kill(ray, self.actors[slot])
        self.actors[slot] = self.actor_class.remote()
        self.generation[slot] += 1

    def stop(self, ray) -> None:
        for a in self.actors:
            _kill(ray, a)


def _kill(ray, actor) -> None:
    try:
        ray.kill(actor, no_restart=True)
    except Exception:  # already dead or the connection is gone: nothing left to stop
        pass


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


def run_ray(spec: SweepSpec, out_dir: Path, resume: bool = False, force: bool = False,
            chunk_size: int | None = None, address: str | None = None,
            progress: sweep.Progress | None = None, num_workers: int | None = None,
            cpus_per_task: float | None = None, gpus_per_task: int | None = None,
            on_chunk: Callable | None = None) -> pd.DataFrame:
    """Run (or finish) a sweep into DIR on Ray; returns the whole table, equal to `sweep.run`'s.

    address: None starts a local Ray instance (or joins $RAY_ADDRESS); "ray://HOST:10001" connects
    through Ray Client, "auto" or "HOST:6379" as a driver on a cluster node. A Ray already
    initialised by the caller is used as it is (and left running); its workers must then import
    swingjax themselves (installed there, or py_modules in the caller's runtime_env).

    Devices per task: gpus_per_task 1 (the default where the cluster has GPUs) gives each actor one
    GPU and 1 CPU (or cpus_per_task); gpus_per_task 0 (the default without GPUs) gives each actor
    cpus_per_task CPUs (default 1) and JAX's CPU backend. num_workers defaults to the cluster's GPUs
    (or CPUs / cpus_per_task) and is never more than the chunks left to run, since each actor
    compiles once (tens of seconds on a CPU).

    Chunk size: the manifest's when resuming; else chunk_size; else `sweep.auto_chunk_size` for ONE
    device as the first actor measures it on its node (free GPU memory, up to 65536 rollouts; a CPU
    worker: 256). The chunk runs on that one device, so the size need not divide by anything.
    """
    _check_options(chunk_size, num_workers, cpus_per_task, gpus_per_task)
    ray = import_ray()
    out_dir = Path(out_dir)
    progress = progress or sweep.Progress(spec.n_rollouts)
    size = todo = None
    if sweep.settled(out_dir, spec, resume, force):
        # Refusals and resumes need no cluster; a fresh start writes sweep.json only once Ray is up.
        size = sweep.prepare(out_dir, spec, resume, force, chunk_size, [None])  # one device per task
        todo = sweep.pending_chunks(out_dir, spec, size, progress)
        if not todo:
            return store.load_table(out_dir)
    started = _connect(ray, address, num_workers, cpus_per_task)
    pool = None
    try:
        resources = ray.cluster_resources()
        if gpus_per_task is None:
            gpus_per_task = 1 if resources.get("GPU", 0) >= 1 else 0
        cpus = cpus_per_task or 1
        if gpus_per_task and resources.get("GPU", 0) < 1:
            progress.say("the Ray cluster has no GPU now; waiting for one (an autoscaler may add it)")
        env = {"JAX_PLATFORMS": "cuda" if gpus_per_task else "cpu"}
        actor_class = ray.remote(ChunkWorker).options(
            num_cpus=cpus, num_gpus=gpus_per_task, max_restarts=0, max_task_retries=0,
            runtime_env={"env_vars": env})  # merged into the job's (py_modules, see _connect)
        pool = _Pool(actor_class)
        pool.start()
        if size is None:
            device = _wait_ready(ray, pool.actors[0]) if chunk_size is None else None
            size = sweep.prepare(out_dir, spec, resume, force, chunk_size, [device])
            todo = sweep.pending_chunks(out_dir, spec, size, progress)
        n_workers = num_workers or (int(resources.get("GPU", 0)) if gpus_per_task
                                    else int(resources.get("CPU", 1) // cpus))
        n_workers = max(1, min(n_workers, len(todo)))
        while len(pool.actors) < n_workers:
            pool.start()
        per_task = "1 GPU" if gpus_per_task else f"{cpus:g} CPU"
        progress.say(f"{spec.n_rollouts} rollouts ({spec.n_points} conditions x {spec.seeds} seeds) in "
                     f"{-(-spec.n_rollouts // size)} chunks of {size} on {n_workers} Ray worker(s), "
                     f"{per_task} each; every worker compiles once (CPU: ~20-60 s) ...")
        _drive(ray, pool, spec, out_dir, size, todo, progress, on_chunk)
    finally:
        if pool is not None:
            pool.stop(ray)
        if started:
            ray.shutdown()
    return store.load_table(out_dir)


def _wait_ready(ray, actor) -> TaskDevice:
    try:
        return ray.get(actor.probe.remote())
    except ray.exceptions.RayError as e:
        raise ClusterError(f"a Ray worker could not start: {_first_line(e)}") from e


def _lost_errors(ray) -> tuple:
    x = ray.exceptions
    return (x.RayActorError, x.WorkerCrashedError, x.NodeDiedError, x.OutOfMemoryError, x.ObjectLostError)


def _drive(ray, pool: _Pool, spec, out_dir: Path, size: int, todo: list, progress, on_chunk) -> None:
    """Feed chunks to ready actors, write results as they arrive, requeue the chunks of dead actors."""
    lost_errors = _lost_errors(ray)
    queue = collections.deque(todo)
    inflight: dict = {}              # ObjectRef -> (slot, generation, chunk; None for the readiness probe)
    load = [0] * len(pool.actors)    # chunks in flight on each slot's current actor
    ready: set = set()
    attempts: collections.Counter = collections.Counter()
    failed_starts = 0
    written: set = set()

    def probe(slot):
        inflight[pool.actors[slot].probe.remote()] = (slot, pool.generation[slot], None)

    def feed_ready():
        # One chunk per ready actor first, then the second: idle actors never wait behind busy ones.
        for depth in range(1, IN_FLIGHT_PER_WORKER + 1):
            for slot in sorted(ready):
                if queue and load[slot] < depth:
                    c = queue.popleft()
                    inflight[pool.actors[slot].compute.remote(spec, c, size)] = (slot, pool.generation[slot], c)
                    load[slot] += 1

    for slot in range(len(pool.actors)):
        probe(slot)
    # Not `while inflight`: an actor the cluster cannot place yet keeps its readiness probe pending.
    while len(written) < len(todo):
        (ref,), _ = ray.wait(list(inflight), num_returns=1)
        slot, generation, c = inflight.pop(ref)
        current = generation == pool.generation[slot]
        try:
            result = ray.get(ref)
        except lost_errors as e:
            if c is None:
                failed_starts += 1
                if failed_starts >= MAX_ATTEMPTS:
                    raise ClusterError(f"Ray workers keep failing to start: {_first_line(e)}") from e
            else:
                attempts[c] += 1
                if attempts[c] >= MAX_ATTEMPTS:
                    raise ClusterError(f"chunk {c} lost its Ray worker {attempts[c]} times; last: "
                                       f"{_first_line(e)}") from e
                queue.appendleft(c)
            if current:  # the first news of this actor's death: its other chunks fail too, later
                what = "could not start" if c is None else f"lost; chunk {c} goes back in the queue"
                progress.say(f"Ray worker {slot} {what} ({_first_line(e)}); a fresh worker takes its place")
                ready.discard(slot)
                load[slot] = 0
                pool.replace(ray, slot)
                probe(slot)
            feed_ready()
            continue
        except ray.exceptions.RayTaskError as e:
            # The sweep code itself raised (a bug, a bad value): retrying would fail the same way.
            raise (e.cause if isinstance(e.cause, Exception) else e) from e
        if c is None:
            if current:
                ready.add(slot)
        else:
            if current:
                load[slot] -= 1
            if c not in written:   # a chunk is written once, whichever attempt brought it
                store.write_chunk(out_dir, c, result, impl=spec.impl)
                written.add(c)
                progress.update(len(result))
                if on_chunk is not None:
                    on_chunk(c)
        feed_ready()
