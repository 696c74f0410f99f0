"""How results lie on disk: atomic writes, and a sweep folder's manifest and runs table.

    DIR/sweep.json                             the spec, its hash and the chunk size (read_manifest, write_manifest)
    DIR/runs.parquet/part-NNNNN.parquet        one part per finished chunk (write_chunk, load_table)

Every file is written through `write_atomic`, so a file is whole or absent (what --resume relies
on). Provenance: the manifest records the hash of its spec, and every part the hash of the spec it
was computed for, of its own rows and MJX's implementation that computed them, so `verify` /
`load_verified` tell an incomplete, mixed or edited sweep folder from the one the sweep wrote. Imports neither JAX nor pandas at module level;
the row schema of runs.parquet is in docs/engine.md.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from swingjax.files import FileAccessError, write_atomic  # noqa: F401  (re-exported: the sweep's writes)
from swingjax.engine.spec import NO_MIX, SweepError, manifest_impl, spec_from_manifest, spec_hash

if TYPE_CHECKING:
    import pandas as pd

MANIFEST = "sweep.json"   # DIR/sweep.json: the spec and chunk size of the sweep in DIR
TABLE = "runs.parquet"    # DIR/runs.parquet/part-NNNNN.parquet: one row per rollout
HASH_KEY = "spec_sha256"  # the manifest's record of its spec's hash (spec.spec_hash leaves it out)
PART_META = b"swingjax"   # a part's key-value metadata: spec_sha256, content_sha256, chunk, impl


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
        raise FileAccessError(f"{path}: cannot read the sweep manifest ({e.strerror or e})") from None
    if not isinstance(doc, dict):
        raise SweepError(f"{path}: not a sweep manifest (a JSON object)")
    return doc


def write_manifest(out_dir, body: dict) -> None:
    """DIR/sweep.json: `body` with the hash of its spec, so an edit of the file shows."""
    body = {**body, HASH_KEY: spec_hash(body)}
    write_atomic(Path(out_dir) / MANIFEST, lambda tmp: Path(tmp).write_text(json.dumps(body, indent=1)))


# ---------------------------------------------------------------- the runs table

def part_path(out_dir, chunk: int) -> Path:
    return Path(out_dir) / TABLE / f"part-{chunk:05d}.parquet"


def done_chunks(out_dir) -> set:
    d = Path(out_dir) / TABLE
    if not d.is_dir():
        return set()
    return {int(p.stem.split("-")[1]) for p in d.glob("part-*.parquet")}


def content_hash(frame: pd.DataFrame) -> str:
    """A short SHA-256 of a part's rows: its columns, their types and every value."""
    import pandas as pd
    h = hashlib.sha256(json.dumps([[str(c), str(t)] for c, t in frame.dtypes.items()]).encode())
    h.update(pd.util.hash_pandas_object(frame, index=False).to_numpy().tobytes())
    return h.hexdigest()[:16]


def write_chunk(out_dir, c: int, frame: pd.DataFrame, spec_sha256: str | None = None,
                impl: str | None = None) -> None:
    """Part c, carrying the hash of the spec it was computed for (default: DIR/sweep.json's), of its
    rows, and MJX's implementation that computed them (default: DIR/sweep.json's)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    if (spec_sha256 is None or impl is None) and (Path(out_dir) / MANIFEST).exists():
        manifest = read_manifest(out_dir)
        spec_sha256 = spec_sha256 or spec_hash(manifest)
        impl = impl or manifest_impl(manifest)
    table = pa.Table.from_pandas(frame, preserve_index=False)
    meta = {"content_sha256": content_hash(frame), "chunk": int(c)}
    if impl is not None:
        meta["impl"] = impl
    if spec_sha256 is not None:   # a part outside a sweep folder (a test's) has no spec to name
        meta[HASH_KEY] = spec_sha256
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), PART_META: json.dumps(meta).encode()})
    write_atomic(part_path(out_dir, c), lambda tmp: pq.write_table(table, tmp))


def part_provenance(path) -> dict:
    """What a part records of where it came from ({} for a part written without it)."""
    import pyarrow.parquet as pq
    try:
        meta = pq.read_schema(path).metadata or {}
        doc = json.loads(meta.get(PART_META, b"{}"))
    except Exception:  # an unreadable part: part_problem says so
        return {}
    return doc if isinstance(doc, dict) else {}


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


# ---------------------------------------------------------------- provenance

def impl_problem(path: Path, impl: str, where) -> str:
    """Why part `path` cannot join a table of MJX's implementation `impl` (what `where` records; '' when it can)."""
    part = manifest_impl(part_provenance(path))
    if part == impl:
        return ""
    return f"{path} was computed with --impl {part}, but {where} records --impl {impl}; {NO_MIX}"


def _problem_of_part(path: Path, rows: int, sha: str, frame=None, impl: str | None = None, where="") -> str:
    why = part_problem(path, rows)
    if why:
        return f"{path} {why}"
    if impl is not None and (why := impl_problem(path, impl, where)):
        return why   # before the hash: the hashes differ too, but this names what differs
    prov = part_provenance(path)
    if HASH_KEY not in prov:
        return f"{path} carries no spec hash (written by hand or by a swingjax before provenance); it cannot be traced to this sweep"
    if prov[HASH_KEY] != sha:
        return f"{path} comes from another sweep (spec {prov[HASH_KEY]}; this folder's sweep.json is spec {sha})"
    if frame is not None and content_hash(frame) != prov.get("content_sha256"):
        return f"{path} was edited after the sweep wrote it (its rows hash to {content_hash(frame)}, it records {prov.get('content_sha256')})"
    return ""


def verify(out_dir, frames: dict | None = None) -> tuple[dict, list]:
    """(manifest, problems) of a sweep folder: one line per reason its runs are not the sweep's
    complete, unedited output (an edited sweep.json, missing chunks, a part of another sweep or
    edited). `frames` {chunk: rows read} also checks the parts' rows against their hashes."""
    out_dir = Path(out_dir)
    manifest = read_manifest(out_dir)
    where = out_dir / MANIFEST
    problems = []
    recorded = manifest.get(HASH_KEY)
    sha = spec_hash(manifest)
    if recorded is None:
        problems.append(f"{where} carries no spec hash (written by a swingjax before provenance, or by hand)")
    elif recorded != sha:
        problems.append(f"{where} was edited after the sweep wrote it (its spec hashes to {sha}, it records {recorded})")
    try:
        spec = spec_from_manifest(manifest, str(where))
        size = int(manifest["chunk_size"])
        if spec.seeds < 1 or size < 1:
            raise SweepError(f"{where}: seeds {spec.seeds} and chunk_size {size} must be positive")
    except (SweepError, KeyError, TypeError, ValueError) as e:
        return manifest, problems + [str(e) if isinstance(e, SweepError) else f"{where}: no chunk_size"]
    n = spec.n_rollouts
    n_chunks = -(-n // size)
    have = done_chunks(out_dir)
    extra = sorted(c for c in have if c >= n_chunks)
    if extra:
        problems.append(f"{part_path(out_dir, extra[0])} is not a chunk of this sweep (it has {n_chunks} chunks)")
    done = [c for c in sorted(have) if c < n_chunks]
    for c in done:
        rows = min(size, n - c * size)
        why = _problem_of_part(part_path(out_dir, c), rows, recorded or sha, (frames or {}).get(c),
                               spec.impl, where)
        if why:
            problems.append(why)
    if len(done) < n_chunks:
        problems.append(f"{out_dir} is incomplete: {len(done)} of {n_chunks} chunks finished "
                        f"({sum(min(size, n - c * size) for c in done)} of {n} rollouts); finish it with --resume")
    return manifest, problems


def load_verified(out_dir) -> tuple[pd.DataFrame, list]:
    """(every finished chunk as one table in rollout order, verify's problems), each part read once."""
    import pandas as pd
    out_dir = Path(out_dir)
    frames = {}
    for c in sorted(done_chunks(out_dir)):
        try:
            frames[c] = pd.read_parquet(part_path(out_dir, c))
        except PermissionError as e:
            raise FileAccessError(f"{part_path(out_dir, c)}: cannot read ({e.strerror or e})") from None
        except Exception:  # a damaged part: verify says so (part_problem)
            continue
    _, problems = verify(out_dir, frames)
    if not frames:
        raise SweepError(f"{out_dir}: no {TABLE} with finished chunks")
    df = pd.concat(list(frames.values()), ignore_index=True)
    if "rollout" in df.columns:
        df = df.sort_values("rollout", kind="stable").reset_index(drop=True)
    return df, problems
