"""The sweep engine: chunked, resumable, sharded runs give one table; values never recompile."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swingjax.engine import grid, store, sweep
from swingjax.engine.spec import SweepError, make_spec

# Short rollouts keep this file fast; every run below shares one compiled chunk function.
FIXED = {"scenario.control_on_s": 3.0}
DURATION_S, WINDOW_S, CHUNK = 10.0, 7.0, 2
REPO = Path(__file__).resolve().parents[1]


def spec(values="0,0.3,0.6", seeds=2):
    return make_spec([grid.parse_axis(f"kc={values}")], seeds=seeds, fixed=FIXED,
                           duration_s=DURATION_S, window_s=WINDOW_S)


class Interrupt(Exception):
    pass


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run: the table every other way of running must reproduce."""
    out = tmp_path_factory.mktemp("ref")
    df = sweep.run(spec(), out, chunk_size=CHUNK)
    return out, df


@pytest.mark.slow
def test_table_has_one_row_per_rollout_with_conditions_and_metrics(reference):
    out, df = reference
    s = spec()
    assert len(df) == s.n_rollouts == 6
    assert df["rollout"].tolist() == list(range(6))
    assert df["kc"].tolist() == [0.0, 0.0, 0.3, 0.3, 0.6, 0.6]
    assert df["seed"].tolist() == [0, 1] * 3
    for col in list(grid.SWEEPABLE) + ["tau_s", "converged", "diverged", "pivot_damping_1_s"]:
        assert col in df.columns, col
    assert np.allclose(df["length"], 1.04) and np.allclose(df["w_init"], 0.6, atol=1e-4)
    assert np.isfinite(df["swing_freq_hz"]).all()
    manifest = json.loads((out / store.MANIFEST).read_text())
    assert manifest["chunk_size"] == CHUNK and manifest["seeds"] == 2


@pytest.mark.slow
def test_common_random_numbers_kc0_rows_of_a_seed_are_identical_across_runs(reference, tmp_path):
    _, df = reference
    # kc = 0 at seed 0 is the same rollout whichever other points share the sweep.
    alone = sweep.run(spec("0,0.6"), tmp_path, chunk_size=CHUNK)
    a = alone[alone.kc == 0].reset_index(drop=True)
    b = df[df.kc == 0].reset_index(drop=True)
    pd.testing.assert_series_equal(a["tau_s"], b["tau_s"])


@pytest.mark.slow
def test_resume_after_an_interruption_gives_the_identical_table(reference, tmp_path):
    _, ref = reference

    def stop_after_first(chunk):
        raise Interrupt()

    with pytest.raises(Interrupt):
        sweep.run(spec(), tmp_path, chunk_size=CHUNK, on_chunk=stop_after_first)
    assert store.done_chunks(tmp_path) == {0}
    # a write killed by kill -9 leaves a temp file: it must be ignored and cleared
    stale = tmp_path / store.TABLE / ".part-00001.parquet.abc.tmp"
    stale.write_bytes(b"half a file")
    computed = []
    df = sweep.run(spec(), tmp_path, resume=True, on_chunk=computed.append)
    assert computed == [1, 2]          # nothing recomputed
    assert not stale.exists()
    pd.testing.assert_frame_equal(df, ref)


@pytest.mark.slow
def test_existing_sweep_needs_resume_or_force_and_resume_checks_the_spec(reference):
    out, _ = reference
    with pytest.raises(SweepError, match="--resume"):
        sweep.run(spec(), out, chunk_size=CHUNK)
    with pytest.raises(SweepError, match="different sweep"):
        sweep.run(spec("0,0.2"), out, resume=True)


@pytest.mark.slow
def test_changing_values_or_seeds_never_recompiles(reference, tmp_path):
    fn = sweep.chunk_function(sweep.swept_leaves(spec()), DURATION_S, WINDOW_S)
    before = fn._cache_size()
    sweep.run(spec("0.1,0.2", seeds=1), tmp_path, chunk_size=CHUNK)
    assert fn._cache_size() == before == 1


@pytest.mark.slow
def test_sharded_over_two_cpu_devices_gives_the_same_metrics(reference, tmp_path):
    """Each device runs the reference's per-call batch (XLA's numerics depend on the batch
    shape, and a closed loop amplifies last-bit differences), so the rows must match exactly."""
    _, ref = reference
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        import jax
        assert len(jax.devices()) == 2, jax.devices()
        from swingjax.engine import grid, spec, sweep
        s = spec.make_spec([grid.parse_axis("kc=0,0.3,0.6")], seeds=2, fixed={FIXED!r},
                            duration_s={DURATION_S}, window_s={WINDOW_S})
        sweep.run(s, {str(tmp_path)!r}, chunk_size={2 * CHUNK})
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "on 2 cpu device(s)" in proc.stderr
    df = store.load_table(tmp_path)
    numeric = [c for c in ref.columns if ref[c].dtype.kind == "f"]
    np.testing.assert_allclose(df[numeric].to_numpy(), ref[numeric].to_numpy(), rtol=1e-6, atol=1e-7)
    assert (df["diverged"] == ref["diverged"]).all() and (df["converged"] == ref["converged"]).all()


def test_auto_chunk_size_is_a_multiple_of_the_devices_and_fits_memory():
    class Dev:
        platform = "gpu"

        def memory_stats(self):
            return {"bytes_limit": 8 << 30, "bytes_in_use": 0}

    size = sweep.auto_chunk_size(100_000, [Dev(), Dev()], bytes_per_rollout=1_000_000)
    assert size % 2 == 0
    assert size // 2 * 1_000_000 <= 0.5 * (8 << 30)
    assert sweep.auto_chunk_size(5, [Dev(), Dev()]) == 6   # never bigger than the sweep needs


def test_a_manifest_without_runs_is_computed_again_and_only_for_its_own_spec(tmp_path):
    """A committed study folder holds sweep.json (and the report) but no runs: a fresh clone must
    recompute it, not refuse it; a manifest of another spec still needs --force."""
    mine = spec()
    (tmp_path / store.MANIFEST).write_text(json.dumps(dict(mine.to_json(), chunk_size=256)))
    assert not sweep.settled(tmp_path, mine, resume=False, force=False)      # needs a device to size chunks
    assert sweep.prepare(tmp_path, mine, resume=False, force=False, chunk_size=CHUNK, devices=[None]) == CHUNK
    assert json.loads((tmp_path / store.MANIFEST).read_text())["chunk_size"] == CHUNK
    other = spec(seeds=3)
    assert sweep.settled(tmp_path, other, resume=False, force=False)
    with pytest.raises(SweepError, match=r"manifest \(no runs\) of a different sweep \(seeds differs\)"):
        sweep.prepare(tmp_path, other, resume=False, force=False, chunk_size=CHUNK, devices=[None])
    assert sweep.prepare(tmp_path, other, resume=False, force=True, chunk_size=CHUNK, devices=[None]) == CHUNK
    # A grid's points are not written, and older manifests that wrote them still match.
    assert "points" not in mine.to_json()
    (tmp_path / store.MANIFEST).write_text(json.dumps(dict(mine.to_json(), chunk_size=7,
                                                           points=[list(p) for p in mine.points])))
    (tmp_path / store.TABLE).mkdir(exist_ok=True)
    store.part_path(tmp_path, 0).write_bytes(b"")             # a finished chunk, by its name
    assert sweep.settled(tmp_path, mine, resume=True, force=False)
    assert sweep.prepare(tmp_path, mine, resume=True, force=False, chunk_size=None, devices=[None]) == 7
