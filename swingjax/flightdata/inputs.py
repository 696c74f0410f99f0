"""The input set of the flight-data commands (`episodes`, `validate`, `identify`, `replay`), checked
before anything is measured or simulated, and their outputs written only once all succeeded.

- `distinct`: the same record or log given twice (the same path twice, a file and its folder, or the
  same bytes under two names) is counted once, with a note naming both.
- `check_frame_order`: one frame-order check for every MoCap time base (receive stamps, frame
  index, intervals), called by `mocap.read_mocap` on its frames: a record whose frames are not in
  the order they were taken (reversed, shuffled) is refused in one line; a few frames stamped out
  of order stay what they were, invalid frames of a valid record.
- `nothing_measurable`: the one line that refuses an input set with nothing to measure.
- `staged`: a multi-file output written into a hidden folder beside --out, moved into --out
  only when every file was written (nothing partial is left when a step fails).
Imports no JAX.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from swingjax.flightdata import FlightDataError

# Frames stamped earlier than a frame before them: a network may reorder a frame now and then
# (marked invalid, never filled); more than this share of a record's frames is not a recording
# in the order it was taken (a shuffled file: about all of them; the published records: none).
MAX_OUT_OF_ORDER_SHARE = 0.01
# A body's marker moving faster than this between two consecutive frames is a jump; a swinging
# 1 m cable at 55 deg moves the payload at ~3 m/s, the vehicle far slower. The same share of
# jumps as above refuses the record: frames out of order whatever the time base (a frame-index or
# an interval record has no clock to check, its positions do).
MAX_SPEED_M_S = 25.0
ORDER_HINT = "a reversed or shuffled file? MoCap rows are read in the order they were written"


def out_of_order(path, what: str) -> FlightDataError:
    """The one refusal of a MoCap record whose frames are out of order, whatever found it."""
    return FlightDataError(f"{path}: frames out of order: {what} ({ORDER_HINT})")


def check_frame_order(path, non_monotonic: np.ndarray, vehicle: np.ndarray, payload: np.ndarray,
                      period_s: float) -> None:
    """Refuse a record whose frames are not in the order they were taken.

    non_monotonic: (n,) frames stamped earlier than a frame before them; vehicle, payload: (n, 3)
    positions per frame in file order [m], NaN or all zero where lost; period_s: the frame period."""
    n = int(non_monotonic.size)
    if n < 2:
        return
    k = int(np.count_nonzero(non_monotonic))
    if k > MAX_OUT_OF_ORDER_SHARE * n:
        raise out_of_order(path, f"{k} of {n} frames are stamped earlier than a frame before them")
    steps, jumps = 0, 0
    for p in (vehicle, payload):
        p = np.asarray(p, float)
        ok = np.all(np.isfinite(p), axis=1) & ~np.all(p == 0.0, axis=1)
        both = ok[1:] & ok[:-1]
        d = np.linalg.norm(np.diff(p, axis=0), axis=1)[both]
        steps += int(d.size)
        jumps += int(np.count_nonzero(d > MAX_SPEED_M_S * period_s))
    if steps and jumps > MAX_OUT_OF_ORDER_SHARE * steps:
        raise out_of_order(path, f"{jumps} of {steps} frame-to-frame steps move a marker faster than "
                                 f"{MAX_SPEED_M_S:g} m/s")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def distinct(paths, what: str = "record") -> tuple[list[Path], list[str]]:
    """(paths with every file once, in the order given; one note per path dropped). Two paths are
    the same file when they resolve to one file or hold the same bytes; a path that cannot be read
    is kept (its reader names the problem)."""
    kept, notes, seen = [], [], {}
    for p in map(Path, paths):
        try:
            key = _digest(p)
        except OSError:
            kept.append(p)
            continue
        first = seen.get(key)
        if first is None:
            seen[key] = p
            kept.append(p)
        elif Path(os.path.abspath(first)) == Path(os.path.abspath(p)):
            notes.append(f"{p}: given twice; this {what} is counted once")
        else:
            notes.append(f"{p}: the same bytes as {first}; this {what} is counted once")
    return kept, notes


def _list(items: list[str], at_most: int = 3) -> str:
    shown = "; ".join(items[:at_most])
    return shown + (f"; and {len(items) - at_most} more" if len(items) > at_most else "")


def nothing_measurable(command: str, why: list[str], measures: str) -> FlightDataError:
    """`command`: nothing to measure in any input; `why`: 'FILE: reason' per input (the first three
    shown); `measures`: what the command needs."""
    return FlightDataError(f"nothing measurable: {_list(why)}; {command} needs {measures}")


@contextlib.contextmanager
def staged(out_dir):
    """Yield a hidden folder beside `out_dir` to write the outputs into; on success move each file
    into `out_dir` (created if missing; each move a rename), on any failure remove the folder and
    leave `out_dir` as it was."""
    out_dir = Path(out_dir)
    parent = out_dir.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", suffix=".partial", dir=parent))
    try:
        yield tmp
        out_dir.mkdir(parents=True, exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, out_dir / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def moved(paths, staging: Path, out_dir: Path) -> list[Path]:
    """The paths written under `staging`, as they lie in `out_dir` after `staged` moved them."""
    return [Path(out_dir) / Path(p).relative_to(staging) for p in paths]
