"""ArduPilot DataFlash logs (.BIN) through pymavlink's DFReader, and their parameters in this model's terms.

`read_dataflash` gives one pandas frame per message type (a `t_s` column from `TimeUS`) and the
PARM set, with DFReader silenced and the log's integrity judged from its message index (a last
message cut off at the end is tolerated and noted). The PARM set in this model's terms is
settings/ardupilot.py's `sim_settings`. Details: docs/models.md, "flightdata/dataflash.py".
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.flightdata import FlightDataError

# Every binary DataFlash log starts with the FMT message that defines FMT (type 128):
# header bytes 0xA3 0x95, then the type id (pymavlink DFReader_binary HEAD1, HEAD2, 0x80).
MAGIC = b"\xa3\x95\x80"
HEADER = MAGIC[:2]   # every message starts with these two bytes
# The time stamp of every modern (ArduPilot >= 3.3) message, in microseconds since boot; t_s is it in s.
TIME_COLUMN = "TimeUS"


@dataclasses.dataclass(frozen=True)
class DataFlashLog:
    path: Path
    messages: dict          # {type: DataFrame}, only types present (and asked for)
    params: dict            # {PARM name: value}, last value in the log wins
    units: dict             # {type: {column: unit}} from the log's FMTU/UNIT messages ("" = none)
    notes: tuple = ()       # what the reader tolerated (a cut-off last message)

    def has(self, type_: str) -> bool:
        return type_ in self.messages and len(self.messages[type_]) > 0

    def frame(self, type_: str) -> pd.DataFrame:
        if not self.has(type_):
            raise FlightDataError(f"{self.path}: no {type_} messages")
        return self.messages[type_]

    def column(self, type_: str, name: str) -> np.ndarray:
        f = self.frame(type_)
        if name not in f.columns:
            raise FlightDataError(f"{self.path}: {type_} has no column {name!r} "
                                  f"(it has {', '.join(map(str, f.columns))})")
        return f[name].to_numpy(dtype=np.float64)

    def imu(self, instance: int = 0) -> pd.DataFrame:
        """IMU rows of one instance (ArduPilot logs each IMU as its own row, column `I`)."""
        return self.instance("IMU", instance)

    def instance(self, type_: str, instance: int = 0) -> pd.DataFrame:
        """Rows of one instance of a multi-instance type (column `I`); a type without it has only 0."""
        f = self.frame(type_)
        if "I" not in f.columns:
            if instance != 0:
                raise FlightDataError(f"{self.path}: {type_} has one instance, not {instance}")
            return f
        rows = f[f["I"] == instance]
        if rows.empty:
            raise FlightDataError(f"{self.path}: no {type_} instance {instance} "
                                  f"(instances: {sorted(int(i) for i in f['I'].unique())})")
        return rows.reset_index(drop=True)

    def rate_hz(self, type_: str, instance: int = 0) -> float:
        """Logging rate: 1 / median interval of `t_s` (per instance for multi-instance types),
        robust to the gaps where logging paused."""
        t = self.instance(type_, instance)["t_s"].to_numpy()
        if t.size < 2:
            raise FlightDataError(f"{self.path}: fewer than two {type_} messages, no rate")
        return float(1.0 / np.median(np.diff(t)))


def _float32_value(v) -> float:
    """PARM values are float32: the shortest decimal that is the same float32 (0.15, not 0.15000000596)."""
    return float(str(np.float32(v)))


@contextlib.contextmanager
def _silenced():
    """Keep DFReader's prints (Python's and its C indexer's fprintf(stderr)) off the terminal."""
    for s in (sys.stdout, sys.stderr):
        s.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
                yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def _check_start(path: Path) -> None:
    if not path.exists():
        raise FlightDataError(f"{path}: no such file")
    if not path.is_file():
        raise FlightDataError(f"{path}: not a file")
    size = path.stat().st_size
    if size == 0:
        raise FlightDataError(f"{path}: empty file")
    with path.open("rb") as fh:
        head = fh.read(4)
    if head[:3] != MAGIC:
        kind = "a text DataFlash log (only binary .BIN logs are read)" if head == b"FMT," else \
            f"not a DataFlash binary log (it starts with bytes {head[:3].hex(' ')}, not the FMT header a3 95 80)"
        raise FlightDataError(f"{path}: {kind}")


def _cut_message(reader, tail: bytes) -> bool:
    """The bytes after the last whole message are the start of one more, cut off by the end of the
    file: its two header bytes (or the first), then a known type shorter than its length (a log
    copied short, or one whose writer stopped; DFReader does not index such a message)."""
    if len(tail) < 3:
        return HEADER.startswith(tail)
    fmt = reader.formats.get(tail[2])
    return tail[:2] == HEADER and fmt is not None and len(tail) < fmt.len


def _integrity(reader, path: Path, strict: bool) -> list[str]:
    """Judge the log from DFReader's index: bytes outside every message mean corruption."""
    offs, lens, names = [], [], []
    for t in range(256):
        if reader.counts[t] and t in reader.formats:
            o = np.asarray(reader.offsets[t], dtype=np.int64)
            offs.append(o)
            lens.append(np.full(o.size, reader.formats[t].len, dtype=np.int64))
            names.append(np.full(o.size, t, dtype=np.int64))
    if not offs:
        if reader.data_len < reader.formats[0x80].len:
            raise FlightDataError(f"{path}: truncated inside its message definitions (FMT) at byte {reader.data_len}")
        raise FlightDataError(f"{path}: no DataFlash messages could be read")
    o, n, ty = np.concatenate(offs), np.concatenate(lens), np.concatenate(names)
    order = np.argsort(o, kind="stable")
    o, n, ty = o[order], n[order], ty[order]
    size = reader.data_len
    notes = []
    cut = o + n > size
    if cut.any():
        k = int(np.argmax(cut))
        if k != o.size - 1:
            raise FlightDataError(f"{path}: corrupt: a {reader.formats[int(ty[k])].name} message at byte "
                                  f"{int(o[k])} runs past the end of the file while others follow it")
        name = reader.formats[int(ty[k])].name
        if name == "FMT":
            raise FlightDataError(f"{path}: truncated inside its message definitions (FMT) at byte {size}")
        what = (f"the last message ({name} at byte {int(o[k])}, {int(n[k])} bytes) is cut off "
                f"{int(o[k] + n[k] - size)} bytes short at the end of the file")
        if strict:
            raise FlightDataError(f"{path}: truncated: {what}")
        notes.append(f"{what}; it is ignored")
        o, n = o[:k], n[:k]
    if o.size == 0:
        raise FlightDataError(f"{path}: truncated: not one complete message")
    gaps = o[1:] - (o[:-1] + n[:-1])
    if o[0] > 0 or (gaps != 0).any():
        k = int(np.argmax(gaps != 0)) if (gaps != 0).any() else -1
        at = 0 if o[0] > 0 else int(o[k] + n[k])
        bad = int(o[0]) if o[0] > 0 else int(gaps[k])
        raise FlightDataError(f"{path}: corrupt: {abs(bad)} bytes at byte {at} are not DataFlash messages "
                              f"({int(np.abs(gaps).sum()) + int(o[0])} such bytes in all)")
    end = int(o[-1] + n[-1])
    if end < size and not cut.any():
        with path.open("rb") as fh:
            fh.seek(end)
            tail = fh.read()
        if _cut_message(reader, tail):  # a further message cut off: its header, or its start
            what = "the header of a further message" if len(tail) < 3 else \
                f"a further {reader.formats[tail[2]].name} message"
            if strict:
                raise FlightDataError(f"{path}: truncated: the file ends {len(tail)} bytes into {what} at byte {end}")
            notes.append(f"the file ends {len(tail)} bytes into {what} (at byte {end}); it is ignored")
        elif tail.strip(b"\x00") and tail.strip(b"\xff"):
            raise FlightDataError(f"{path}: corrupt: {size - end} bytes after byte {end} are not DataFlash messages")
        else:
            notes.append(f"{size - end} bytes of padding after the last message")
    return notes


def read_dataflash(path, types=None, require=(), strict: bool = False) -> DataFlashLog:
    """Read a binary DataFlash log through pymavlink's DFReader.

    types: message types to build frames of (None = every type in the log; asking only for
    what is needed is much faster: DFReader then skips the others by its index).
    require: types ("IMU") or columns ("CTUN.ThO") that must be present; a missing one is a
    FlightDataError naming the file and all that is missing. PARM is always read for `params`.
    strict: also refuse a log whose last message is cut off (e.g. one this project wrote).
    """
    from pymavlink import DFReader

    path = Path(path)
    _check_start(path)
    try:
        with _silenced():
            reader = DFReader.DFReader_binary(str(path))
    except Exception as e:  # DFReader raises bare Exceptions (e.g. an unknown format character)
        raise FlightDataError(f"{path}: DFReader cannot parse it: {e}") from None
    try:
        notes = _integrity(reader, path, strict)
        present = {reader.formats[t].name for t in range(256) if reader.counts[t] and t in reader.formats}
        wanted = set(present) if types is None else set(types) | {r.partition(".")[0] for r in require}
        wanted.discard("FMT")
        read = sorted((wanted | {"PARM"}) & present)
        rows = {name: [] for name in read}
        columns = {}
        with _silenced():
            while True:
                m = reader.recv_match(type=read, strict=True)
                if m is None:
                    break
                name = m.get_type()
                cols = columns.setdefault(name, list(m.fmt.columns))
                rows[name].append([getattr(m, c) for c in cols])
        params = {k: _float32_value(v) for k, v in reader.params.items()}
        units = {}
        for t in range(256):
            fmt = reader.formats.get(t)
            if fmt is not None and fmt.name in columns and fmt.units is not None:
                units[fmt.name] = dict(zip(fmt.columns, fmt.units))
    except FlightDataError:
        raise
    except Exception as e:
        raise FlightDataError(f"{path}: DFReader cannot parse it: {type(e).__name__}: {e}") from None
    finally:
        with contextlib.suppress(Exception):
            reader.close()
    messages = {}
    for name, r in rows.items():
        if name not in wanted or not r:
            continue
        frame = pd.DataFrame.from_records(r, columns=columns[name])
        if TIME_COLUMN in frame.columns:
            frame.insert(0, "t_s", frame[TIME_COLUMN].to_numpy(dtype=np.float64) * 1e-6)
        messages[name] = frame
    log = DataFlashLog(path=path, messages=messages, params=params, units=units, notes=tuple(notes))
    missing = []
    for req in require:
        type_, _, col = req.partition(".")
        if not log.has(type_):
            missing.append(f"no {type_} messages")
        elif col and col not in log.messages[type_].columns:
            missing.append(f"no {type_}.{col} column")
    if missing:
        raise FlightDataError(f"{path}: " + ", ".join(dict.fromkeys(missing)))
    return log
