"""swingjax/engine/store.py: atomic writes with the user's file mode, a sweep folder's manifest and runs table."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from swingjax.engine import store
from swingjax.engine.spec import SweepError, spec_hash

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_files_get_the_umask_not_the_temp_file_mode(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        store.write_atomic(tmp_path / "a.txt", lambda tmp: Path(tmp).write_text("x"))
        plain = tmp_path / "b.txt"
        plain.write_text("x")   # what open() gives, the reference
    finally:
        os.umask(old)
    got = stat.S_IMODE((tmp_path / "a.txt").stat().st_mode)
    assert got == mode == stat.S_IMODE(plain.stat().st_mode)
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_failed_write_leaves_nothing(tmp_path):
    def broken(tmp):
        Path(tmp).write_text("half")
        raise OSError(28, "No space left on device")
    with pytest.raises(OSError):
        store.write_atomic(tmp_path / "a.txt", broken)
    assert list(tmp_path.iterdir()) == []


def _chunk(rollouts):
    return pd.DataFrame({"rollout": rollouts, "tau_s": [float(r) for r in rollouts]})


def test_the_table_is_its_chunks_in_rollout_order(tmp_path):
    with pytest.raises(SweepError, match="no runs.parquet with finished chunks"):
        store.load_table(tmp_path)
    store.write_chunk(tmp_path, 1, _chunk([2, 3]))      # finished before chunk 0, as on several devices
    store.write_chunk(tmp_path, 0, _chunk([1, 0]))
    assert store.done_chunks(tmp_path) == {0, 1}
    assert store.part_path(tmp_path, 1) == tmp_path / "runs.parquet" / "part-00001.parquet"
    assert store.load_table(tmp_path)["rollout"].tolist() == [0, 1, 2, 3]
    assert store.part_problem(store.part_path(tmp_path, 0), 2) == ""
    assert "holds 2 rows, not the chunk's 3" in store.part_problem(store.part_path(tmp_path, 0), 3)
    cut = store.part_path(tmp_path, 1)
    cut.write_bytes(cut.read_bytes()[:40])
    assert "is not a readable parquet file" in store.part_problem(cut, 2)
    (tmp_path / "runs.parquet" / ".part-00002.parquet.x.tmp").write_text("half")
    store.clear_stale(tmp_path)
    assert not list((tmp_path / "runs.parquet").glob(".*.tmp")) and store.done_chunks(tmp_path) == {0, 1}
    store.clear_table(tmp_path)
    assert store.done_chunks(tmp_path) == set()


def test_manifest_round_trip_and_one_line_errors(tmp_path):
    with pytest.raises(SweepError, match="no sweep.json; not a sweep folder"):
        store.read_manifest(tmp_path)
    store.write_manifest(tmp_path, {"seeds": 2, "chunk_size": 4})
    # The manifest records the hash of its spec (provenance: an edit of sweep.json shows).
    assert store.read_manifest(tmp_path) == {"seeds": 2, "chunk_size": 4, "spec_sha256": spec_hash({"seeds": 2})}
    for text, needle in (("{", "not valid JSON"), ("[1]", "not a sweep manifest")):
        (tmp_path / store.MANIFEST).write_text(text)
        with pytest.raises(SweepError, match=needle) as e:
            store.read_manifest(tmp_path)
        assert "\n" not in str(e.value)
    assert json.loads((tmp_path / store.MANIFEST).read_text()) == [1]


def test_imports_neither_jax_nor_pandas():
    code = "import sys, swingjax.engine.store; print(sorted({'jax', 'mujoco', 'pandas'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
