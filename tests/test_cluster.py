"""Sweeps on Ray: the table of a Ray run equals the local engine's, a dead worker's chunk is rerun,
and without Ray the call fails with the install hint."""

import builtins
import io
import json
import os
from pathlib import Path

import pandas as pd
import pytest

from swingjax.engine import cluster, grid, store, sweep
from swingjax.engine.spec import SweepError, make_spec

# The small sweep of tests/test_sweep.py: 3 conditions x 2 seeds, 10 s rollouts, chunks of 2.
FIXED = {"scenario.control_on_s": 3.0}
DURATION_S, WINDOW_S, CHUNK = 10.0, 7.0, 2
WORKERS = 2  # the machine has 2 cores shared by several people
# ray.init starts its processes by fork+exec from a process where JAX runs: harmless here.
pytestmark = pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")


def spec():
    return make_spec([grid.parse_axis("kc=0,0.3,0.6")], seeds=2, fixed=FIXED,
                           duration_s=DURATION_S, window_s=WINDOW_S)


class Interrupt(Exception):
    pass


def quiet_progress():
    return sweep.Progress(0, stream=io.StringIO())


# ---------------------------------------------------------------- without Ray

def test_missing_ray_gives_the_one_line_install_hint(monkeypatch, tmp_path):
    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray" or name.startswith("ray."):
            raise ModuleNotFoundError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ValueError) as err:
        cluster.run_ray(spec(), tmp_path / "out", chunk_size=CHUNK)
    assert isinstance(err.value, SweepError)     # the CLI's exit code 2, no traceback
    assert str(err.value) == "Ray is not installed: pip install 'swingjax[cluster]'"
    assert not (tmp_path / "out").exists()             # refused before anything is written


@pytest.mark.parametrize("kwargs, flag", [
    ({"num_workers": 0}, "--workers 0"),
    ({"cpus_per_task": -1}, "--cpus-per-task -1"),
    ({"gpus_per_task": 0.5}, "--gpus-per-task 0.5"),
    ({"chunk_size": 0}, "--chunk 0"),
])
def test_bad_worker_options_are_refused_naming_the_flag(tmp_path, kwargs, flag):
    with pytest.raises(cluster.ClusterError, match=flag):
        cluster.run_ray(spec(), tmp_path, **kwargs)


def test_cluster_flag_parses_local_client_and_direct_addresses():
    assert cluster.parse_cluster("ray") is None
    assert cluster.parse_cluster("ray://head:10001") == "ray://head:10001"
    assert cluster.parse_cluster("ray:auto") == "auto"
    assert cluster.parse_cluster("ray:10.0.0.5:6379") == "10.0.0.5:6379"
    for bad in ["dask", "ray:", "ray://", "rayauto"]:
        with pytest.raises(cluster.ClusterError, match="--cluster"):
            cluster.parse_cluster(bad)


def test_an_address_without_a_cluster_fails_in_one_line(tmp_path):
    pytest.importorskip("ray")
    if Path("/tmp/ray/ray_current_cluster").exists() or os.environ.get("RAY_ADDRESS"):
        pytest.skip("a Ray cluster runs on this machine; `auto` would join it")
    with pytest.raises(cluster.ClusterError, match="cannot connect to Ray at auto"):
        cluster.run_ray(spec(), tmp_path / "out", chunk_size=CHUNK, address="auto")
    assert not (tmp_path / "out").exists()   # the same command can simply be run again


# ---------------------------------------------------------------- on a local Ray instance

@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The local engine's uninterrupted run: the table every Ray run must reproduce exactly."""
    out = tmp_path_factory.mktemp("local")
    return out, sweep.run(spec(), out, chunk_size=CHUNK, progress=quiet_progress())


@pytest.fixture(scope="module")
def ray_env(tmp_path_factory):
    """Ray installed, and one persistent compilation cache that the workers of every test share
    (local Ray workers inherit the driver's environment): only the first test's workers compile."""
    pytest.importorskip("ray")
    old = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path_factory.mktemp("jax-cache"))
    yield
    if old is None:
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    else:
        os.environ["JAX_COMPILATION_CACHE_DIR"] = old


def no_cluster(*args, **kwargs):
    raise AssertionError("Ray was started although nothing needed it")


@pytest.mark.slow
def test_finished_or_refused_sweeps_never_start_ray(ray_env, reference, monkeypatch):
    out, ref = reference
    monkeypatch.setattr(cluster, "_connect", no_cluster)
    with pytest.raises(SweepError, match="--resume"):
        cluster.run_ray(spec(), out, num_workers=WORKERS)
    df = cluster.run_ray(spec(), out, resume=True, progress=quiet_progress())
    pd.testing.assert_frame_equal(df, ref)


@pytest.mark.slow
def test_two_ray_workers_write_the_local_engines_table(ray_env, reference, tmp_path):
    _, ref = reference
    progress = quiet_progress()
    written = []
    df = cluster.run_ray(spec(), tmp_path, chunk_size=CHUNK, num_workers=WORKERS, cpus_per_task=1,
                         progress=progress, on_chunk=written.append)
    pd.testing.assert_frame_equal(df, ref)
    assert sorted(written) == [0, 1, 2]                 # every chunk once
    assert store.done_chunks(tmp_path) == {0, 1, 2}
    assert json.loads((tmp_path / store.MANIFEST).read_text())["chunk_size"] == CHUNK
    log = progress.stream.getvalue()
    assert f"on {WORKERS} Ray worker(s), 1 CPU each" in log and "6/6 rollouts" in log
    assert not os.environ.get(cluster.CRASH_ONCE_ENV)


@pytest.mark.slow
def test_resume_on_ray_with_a_worker_killed_mid_chunk_still_gives_the_exact_table(
        ray_env, reference, tmp_path, monkeypatch):
    _, ref = reference

    def stop_after_first(chunk):
        raise Interrupt()

    # An interrupted local run keeps chunk 0; Ray finishes the same folder.
    with pytest.raises(Interrupt):
        sweep.run(spec(), tmp_path, chunk_size=CHUNK, on_chunk=stop_after_first, progress=quiet_progress())
    marker = tmp_path.parent / f"{tmp_path.name}-crashed"
    monkeypatch.setenv(cluster.CRASH_ONCE_ENV, str(marker))  # the first worker to start a chunk dies
    progress = quiet_progress()
    computed = []
    df = cluster.run_ray(spec(), tmp_path, resume=True, num_workers=WORKERS, cpus_per_task=1,
                         progress=progress, on_chunk=computed.append)
    assert marker.exists()                              # a worker did die
    log = progress.stream.getvalue()
    assert "resuming: 1 of 3 chunks" in log
    assert "lost; chunk" in log and "goes back in the queue" in log
    assert sorted(computed) == [1, 2]                   # chunk 0 not recomputed, each other one once
    pd.testing.assert_frame_equal(df, ref)
    assert not df["rollout"].duplicated().any() and len(df) == spec().n_rollouts
