"""How results lie on disk: atomic writes, and a sweep folder's manifest and runs table.

    DIR/sweep.json                             the spec and chunk size (read_manifest, write_manifest)
    DIR/runs.parquet/part-NNNNN.parquet        one part per finished chunk (write_chunk, load_table)

Every file is written through `write_atomic`, so a file is whole or absent (what --resume relies
on). Imports neither JAX nor pandas; the row schema of runs.parquet is in docs/engine.md.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from swingjax.engine.spec import SweepError

if TYPE_CHECKING:
    import pandas as pd

MANIFEST = "sweep.json"   # DIR/sweep.json: the spec and chunk size of the sweep in DIR
TABLE = "runs.parquet"    # DIR/runs.parquet/part-NNNNN.parquet: one row per rollout


def _umask() -> int:
    mask = os.umask(0)  # the only way to read it; set back at once
    os.umask(mask)
    return mask


def write_atomic(path, write) -> None:
    """Write through a temporary file in the same folder, then rename: never a half file.

    The file gets the mode a plain open() would give it (0666 less the umask), not the 0600
    of a temporary file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------- the manifest

def read_manifest(out_dir) -> dict:
    path = Path(out_dir) / MANIFEST
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SweepError(f"{out_dir}: no {MANIFEST}; not a sweep folder") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SweepError(f"{path}: not valid JSON ({getattr(e, 'msg', e)})") from None
    except OSError as e:
        raise SweepError(f"{path}: cannot read ({e.strerror or e})") from None
    if not isinstance(doc, dict):
        raise SweepError(f"{path}: not a sweep manifest (a JSON object)")
    return doc


def write_manifest(out_dir, body: dict) -> None:
    write_atomic(Path(out_dir) / MANIFEST, lambda tmp: Path(tmp).write_text(json.dumps(body, indent=1)))


# ---------------------------------------------------------------- the runs table

def part_path(out_dir, chunk: int) -> Path:
    return Path(out_dir) / TABLE / f"part-{chunk:05d}.parquet"


def done_chunks(out_dir) -> set:
    d = Path(out_dir) / TABLE
    if not d.is_dir():
        return set()
    return {int(p.stem.split("-")[1]) for p in d.glob("part-*.parquet")}


def write_chunk(out_dir, c: int, frame: pd.DataFrame) -> None:
    write_atomic(part_path(out_dir, c), lambda tmp: frame.to_parquet(tmp, index=False))


def load_table(out_dir) -> pd.DataFrame:
    """Every finished chunk of DIR as one table, in rollout order."""
    import pandas as pd
    d = Path(out_dir) / TABLE
    if not d.is_dir() or not any(d.glob("part-*.parquet")):
        raise SweepError(f"{out_dir}: no {TABLE} with finished chunks")
    df = pd.read_parquet(d)
    return df.sort_values("rollout", kind="stable").reset_index(drop=True)


def part_problem(path: Path, rows: int) -> str:
    """Why a finished part cannot be used ('' when it can): unreadable, or not the chunk's rows."""
    import pyarrow.parquet as pq
    try:
        got = pq.read_metadata(path).num_rows
    except Exception as e:  # pyarrow raises ArrowInvalid / OSError for a cut or overwritten file
        return f"is not a readable parquet file ({str(e).splitlines()[0][:80]})"
    return "" if got == rows else f"holds {got} rows, not the chunk's {rows}"


def clear_stale(out_dir) -> None:
    """Remove the temporary files of writes killed mid-way."""
    d = Path(out_dir) / TABLE
    for stale in d.glob(".*.tmp") if d.is_dir() else ():
        stale.unlink(missing_ok=True)


def clear_table(out_dir) -> None:
    """Remove DIR/runs.parquet (a sweep starting over)."""
    shutil.rmtree(Path(out_dir) / TABLE, ignore_errors=True)
