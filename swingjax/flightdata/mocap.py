"""OptiTrack rigid-body CSV -> vehicle and payload trajectories on one uniform time base.

`read_mocap(path)` gives a `MocapRecord` in MoCap's own axes (Motive is right-handed and Y-up:
x the paper's North, y up, z East; `swingjax.sim.frames.ned_to_mocap` brings simulated NED
positions into them). Nothing is interpolated: samples that are not measurements keep their
slot, are marked invalid (`valid_vehicle`, `valid_payload`) and listed in `dropouts`. Three time
bases are read (`MocapRecord.time_base`): "stamps" (receive times in ns, the 2026-05/06 records),
"frame_index" (timestamp -1 on every row, the frame rate assumed, all-zero rigid-body-0 rows are
event markers: the 2026-01-14 damped records) and "intervals" (each row's timestamp is the time
since the previous frame: the 2026-01-13 damped records). The damper gain k_c of a record comes
from the MANIFEST.csv beside it (`kc`, NaN when it has none). The file format, time base and
dropout rules: docs/models.md, "flightdata/mocap.py".
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.flightdata import FlightDataError

COLUMNS = ("timestamp", "rigid_body_id", "pos_x", "pos_y", "pos_z",
           "quat_x", "quat_y", "quat_z", "quat_w")
VEHICLE_ID = 1
PAYLOAD_ID = 2
UP_AXIS = 1          # MoCap y
NORTH_AXIS = 0       # MoCap x, the paper's d_rel,x
EAST_AXIS = 2        # MoCap z
# Intervals above this many frame periods are gaps (missing frames); the published files'
# receive jitter reaches 1.8 periods, one missing frame would read 2.
GAP_FACTOR = 2.5
MARKER_ID = 0                # frame-index records: an all-zero row of this id marks an event
# Frame-index records carry no time base: the rate is assumed, as the authors' MATLAB scripts
# do for the 2026-01-14 records (mocap_damped/README.md).
FRAME_INDEX_RATE_HZ = 50.0
# Interval records: every timestamp is a per-frame interval below this (s); a clock is not.
INTERVAL_MAX_S = 1.0
MANIFEST = "MANIFEST.csv"    # beside the records: columns `file` and (damped records) `k_c`


@dataclass(frozen=True)
class Span:
    """A run of invalid samples: [start_s, end_s] on the record's time base."""
    body: str            # "vehicle", "payload" or "both"
    kind: str            # "lost", "held", "gap", "non_monotonic"
    start_s: float
    end_s: float
    frames: int


@dataclass(frozen=True)
class Dropouts:
    """What was not a measurement, per kind; `spans` says where."""
    lost_vehicle: int = 0          # frames: row missing, zero or NaN
    lost_payload: int = 0
    held_vehicle: int = 0          # frames repeating the previous position bit for bit
    held_payload: int = 0
    missing_frames: int = 0        # inserted for time gaps
    max_gap_s: float = 0.0         # longest frame interval in the file
    non_monotonic: int = 0         # frames stamped earlier than their predecessor
    repeated_frames: int = 0       # exact duplicates (same stamp, same data), dropped
    repeated_stamps: int = 0       # frames with new data but their predecessor's stamp (kept)
    ignored_rows: int = 0          # rows of other rigid bodies
    jitter_s: float = 0.0          # largest |frame interval - period|
    spans: tuple = field(default_factory=tuple)

    def invalid_frames(self) -> int:
        return sum(s.frames for s in self.spans)

    def summary(self) -> str:
        parts = [f"{k.replace('_', ' ')} {v}" for k, v in (
            ("lost_vehicle", self.lost_vehicle), ("lost_payload", self.lost_payload),
            ("held_vehicle", self.held_vehicle), ("held_payload", self.held_payload),
            ("missing_frames", self.missing_frames), ("non_monotonic", self.non_monotonic),
            ("repeated_frames", self.repeated_frames), ("repeated_stamps", self.repeated_stamps),
            ("ignored_rows", self.ignored_rows)) if v]
        longest = max((s.end_s - s.start_s for s in self.spans), default=0.0)
        txt = ", ".join(parts) if parts else "no dropouts"
        return f"{txt}; longest invalid run {longest:.2f} s; stamp jitter {1e3 * self.jitter_s:.1f} ms"


@dataclass(frozen=True)
class MocapRecord:
    """One MoCap record in MoCap axes (x, y = up, z), uniform time base t_s = k / rate_hz.

    vehicle, payload: (n, 3) marker-centroid positions [m], NaN where invalid.
    vehicle_quat_wxyz: (n, 4) the vehicle rigid body's attitude (w, x, y, z), body to MoCap.
    stamp_s: (n,) the file's own timestamps from the first frame [s], NaN for inserted frames
             (intervals: their running sum; frame_index: NaN, the file has none).
    time_base: "stamps", "frame_index" or "intervals" (module docstring).
    markers_s: times of the file's event-marker rows on t_s (frame_index records: the release),
             each at the first frame after the marker row.
    kc: the damper gain k_c [rad/(m/s^2)] from the MANIFEST.csv beside the file; NaN if unknown.
    manifest: the file's MANIFEST.csv row (column -> text), {} if none.
    """
    path: Path
    t_s: np.ndarray
    vehicle: np.ndarray
    payload: np.ndarray
    vehicle_quat_wxyz: np.ndarray
    valid_vehicle: np.ndarray
    valid_payload: np.ndarray
    stamp_s: np.ndarray
    rate_hz: float
    dropouts: Dropouts
    time_base: str = "stamps"
    markers_s: tuple = ()
    kc: float = float("nan")
    manifest: dict = field(default_factory=dict)

    @property
    def valid(self) -> np.ndarray:
        """Frames where both bodies were measured."""
        return self.valid_vehicle & self.valid_payload

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


TIMESTAMP_F = "_timestamp_float"


def _bad(path: Path, what: str) -> FlightDataError:
    return FlightDataError(f"{path}: {what}")


def _parse(path: Path) -> pd.DataFrame:
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise _bad(path, f"cannot read ({e.strerror or e})") from None
    if not raw.strip():
        raise _bad(path, "empty file")
    lines = raw.splitlines()
    header = [h.strip() for h in lines[0].decode("utf-8", "replace").split(",")]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise _bad(path, f"not an OptiTrack rigid-body CSV: missing column(s) {', '.join(missing)}")
    n_fields = len(header)
    counts = np.fromiter((ln.count(b",") + 1 for ln in lines[1:] if ln.strip()), int)
    if counts.size == 0:
        raise _bad(path, "no data rows (header only)")
    short = np.flatnonzero(counts != n_fields)
    if short.size:
        i = int(short[0])
        kind = "truncated" if i == counts.size - 1 else "malformed"
        raise _bad(path, f"{kind}: data row {i + 1} has {counts[i]} of {n_fields} fields")
    df = pd.read_csv(io.BytesIO(raw), dtype=str, keep_default_na=False, skip_blank_lines=True)
    out = {}
    for c in COLUMNS:
        col = df[c].str.strip()
        num = pd.to_numeric(col, errors="coerce")
        # Empty fields and NaN are how a lost marker may be written; any other text is not data.
        bad = num.isna() & ~col.str.lower().isin(("", "nan"))
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise _bad(path, f"data row {i + 1}, column {c}: {col.iloc[i]!r} is not a number")
        if c in ("timestamp", "rigid_body_id"):
            if num.isna().any():
                i = int(np.flatnonzero(num.isna().to_numpy())[0])
                raise _bad(path, f"data row {i + 1}: {c} is empty")
            if c == "timestamp" and col.str.fullmatch(r"-?\d+").all():
                # Integer text parsed as int64: a float64 loses the nanoseconds of an epoch
                # stamp (~1.8e18 > 2^53).
                out[c] = col.astype(np.int64).to_numpy()
            else:
                out[c] = num.to_numpy().astype(np.int64)
            if c == "timestamp":
                out[TIMESTAMP_F] = num.to_numpy(dtype=float)   # an interval record's seconds
        else:
            out[c] = num.to_numpy(dtype=float)
    return pd.DataFrame(out)


def _frame_order(ids: np.ndarray, stamps: np.ndarray) -> tuple[int, int]:
    """(first, second) body of a frame: the transition with the smaller median interval."""
    d = np.diff(stamps)
    med = {}
    for a, b in ((VEHICLE_ID, PAYLOAD_ID), (PAYLOAD_ID, VEHICLE_ID)):
        sel = (ids[:-1] == a) & (ids[1:] == b)
        med[(a, b)] = np.median(d[sel]) if sel.any() else np.inf
    return min(med, key=med.get)


def _frames(df: pd.DataFrame, period_ns: float) -> np.ndarray:
    """Frame index of every row: a frame holds at most one row of each body, in file order."""
    ids = df["rigid_body_id"].to_numpy()
    stamps = df["timestamp"].to_numpy()
    first, second = _frame_order(ids, stamps)
    frame = np.empty(ids.size, int)
    k = -1
    prev_id, prev_stamp = None, None
    for i, (b, s) in enumerate(zip(ids, stamps)):
        # The second body joins the frame of the first body just before it: its row comes up
        # to ~0.8 period later in the published files, never a full period.
        joins = b == second and prev_id == first and s - prev_stamp < period_ns
        if not joins:
            k += 1
        frame[i] = k
        prev_id, prev_stamp = b, s
    return frame


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of a boolean array."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    return list(zip(edges[::2], edges[1::2]))


# ----------------------------------------------------------------------------------------------
# Time bases without receive stamps: brought onto integer ns stamps, then read as any record

def _time_base(path: Path, df: pd.DataFrame, frame_rate_hz: float):
    """(df with ns stamps, time base, frames before each marker row).

    "stamps" leaves the frame untouched. "frame_index" (timestamp -1 on every vehicle and payload
    row): a frame is a run of rows without a repeated body, stamped k / frame_rate_hz; all-zero
    rows of rigid body 0 are markers, removed. "intervals" (every timestamp in [0, INTERVAL_MAX_S)
    and not a clock): the body with the longer median interval is the frame clock (its interval is
    the time since its previous row; the first row's, before the record, is dropped), another
    body's row is stamped its interval after the clock body's row before it."""
    ids = df["rigid_body_id"].to_numpy()
    st = df["timestamp"].to_numpy()
    sf = df[TIMESTAMP_F].to_numpy()
    body = (ids == VEHICLE_ID) | (ids == PAYLOAD_ID)
    minus = body & (st == -1) & (sf == -1.0)
    if minus.any() and not minus[body].all():
        rows = np.flatnonzero(body)
        i = int(rows[np.flatnonzero(minus[rows] != minus[rows[0]])[0]])
        raise _bad(path, f"timestamp -1 on {int(minus.sum())} of {int(body.sum())} vehicle/payload rows "
                         f"(data row {i + 1} differs): neither a clock nor a frame-index record")
    if minus.any():
        return _frame_index(path, df, frame_rate_hz)
    fb = sf[body]
    not_int = np.any(fb != np.round(fb))
    if not_int and np.all(np.isfinite(fb)) and fb.min() >= 0.0 and fb.max() < INTERVAL_MAX_S:
        clock = np.all(np.diff(sf[ids == VEHICLE_ID]) >= 0) and np.all(np.diff(sf[ids == PAYLOAD_ID]) >= 0)
        if not clock:
            return _intervals(path, df)
    return df, "stamps", ()


def _frame_index(path: Path, df: pd.DataFrame, rate_hz: float):
    ids = df["rigid_body_id"].to_numpy()
    cols = [c for c in COLUMNS if c != "rigid_body_id"]
    zero = np.all(df[cols].to_numpy(dtype=float) == 0.0, axis=1)
    m0 = ids == MARKER_ID
    odd = np.flatnonzero(m0 & ~zero)
    if odd.size:
        raise _bad(path, f"data row {odd[0] + 1}: rigid body {MARKER_ID} with data in a frame-index record "
                         "(its marker rows are all zeros)")
    period_ns = 1e9 / rate_hz
    stamp = np.zeros(ids.size, np.int64)
    markers = []
    k, seen = -1, set()
    for i, b in enumerate(ids):
        if b == MARKER_ID:
            markers.append(k + 1)          # frames before the marker row
            continue
        if b in (VEHICLE_ID, PAYLOAD_ID):
            if k < 0 or b in seen:
                k += 1
                seen = set()
            seen.add(b)
        stamp[i] = int(round(max(k, 0) * period_ns))
    out = df.loc[~m0].copy()
    out["timestamp"] = stamp[~m0]
    return out.reset_index(drop=True), "frame_index", tuple(markers)


def _intervals(path: Path, df: pd.DataFrame):
    ids = df["rigid_body_id"].to_numpy()
    sf = df[TIMESTAMP_F].to_numpy()
    med = {b: float(np.median(sf[ids == b])) for b in (VEHICLE_ID, PAYLOAD_ID)}
    clock_id = max(med, key=med.get)
    rows = np.flatnonzero(ids == clock_id)
    bad = rows[1:][~(sf[rows[1:]] > 0.0)]
    if bad.size:
        raise _bad(path, f"data row {bad[0] + 1}: frame interval {sf[bad[0]]:g} s of rigid body {clock_id} "
                         "is not positive (an interval record's timestamp is the time since the previous frame)")
    clock = 0.0
    started = False
    stamp = np.zeros(ids.size, np.int64)
    for i, (b, dt) in enumerate(zip(ids, sf)):
        if b == clock_id:
            clock = clock + dt if started else 0.0
            started = True
            stamp[i] = int(round(clock * 1e9))
        else:
            stamp[i] = int(round((clock + (dt if started else 0.0)) * 1e9))
    out = df.copy()
    out["timestamp"] = stamp
    return out, "intervals", ()


def manifest_entry(path) -> dict:
    """The row of `path` in the MANIFEST.csv beside it (matched on the file name; column -> text),
    {} when there is no manifest or no row. A manifest that is not CSV, or that lists the file
    twice with different contents, is refused."""
    path = Path(path)
    m = path.parent / MANIFEST
    if path.name == MANIFEST or not m.is_file():
        return {}
    try:
        table = pd.read_csv(m, dtype=str, keep_default_na=False)
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise _bad(m, f"cannot read the manifest ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    if "file" not in table.columns:
        return {}
    names = table["file"].map(lambda x: Path(x.strip()).name)
    hits = table[names == path.name]
    if hits.empty:
        return {}
    if len(hits.drop_duplicates()) > 1:
        raise _bad(m, f"lists {path.name} {len(hits)} times with different entries")
    return {k: str(v).strip() for k, v in hits.iloc[0].to_dict().items()}


def manifest_kc(path, entry: dict) -> float:
    """k_c of a manifest entry (`k_c` column), NaN if it has none; refused if not a gain."""
    text = entry.get("k_c", "")
    if text == "":
        return float("nan")
    try:
        kc = float(text)
    except ValueError:
        kc = float("nan")
    if not (np.isfinite(kc) and kc >= 0.0):
        raise _bad(Path(path).parent / MANIFEST, f"k_c of {Path(path).name} is {text!r}: expected a gain >= 0")
    return kc


def read_mocap(path, gap_factor: float = GAP_FACTOR, frame_rate_hz: float = FRAME_INDEX_RATE_HZ) -> MocapRecord:
    """Read an OptiTrack rigid-body CSV; refuse a bad file with one line (FlightDataError).
    `frame_rate_hz`: the rate of a frame-index record (it has no time base of its own)."""
    path = Path(path)
    df = _parse(path)
    entry = manifest_entry(path)
    kc = manifest_kc(path, entry)
    df, time_base, marker_frames = _time_base(path, df, frame_rate_hz)
    ids = df["rigid_body_id"].to_numpy()
    for bid, name in ((VEHICLE_ID, "vehicle"), (PAYLOAD_ID, "payload")):
        if not (ids == bid).any():
            raise _bad(path, f"no rows of rigid body {bid} ({name})")
    ignored = int(np.sum((ids != VEHICLE_ID) & (ids != PAYLOAD_ID)))
    df = df[(ids == VEHICLE_ID) | (ids == PAYLOAD_ID)].reset_index(drop=True)
    if len(df) < 4:
        raise _bad(path, f"only {len(df)} vehicle/payload rows")

    st = df["timestamp"].to_numpy()
    is_veh = df["rigid_body_id"].to_numpy() == VEHICLE_ID
    d_veh = np.diff(st[is_veh]).astype(float)
    d_veh = d_veh[d_veh > 0]
    if d_veh.size == 0:
        from swingjax.flightdata.inputs import out_of_order
        raise out_of_order(path, "the vehicle's timestamps never increase")
    frame = _frames(df, float(np.median(d_veh)))
    n_f = int(frame[-1]) + 1
    pos = {b: np.full((n_f, 3), np.nan) for b in (VEHICLE_ID, PAYLOAD_ID)}
    p_all = df[["pos_x", "pos_y", "pos_z"]].to_numpy()
    for b, sel in ((VEHICLE_ID, is_veh), (PAYLOAD_ID, ~is_veh)):
        pos[b][frame[sel]] = p_all[sel]
    quat = np.full((n_f, 4), np.nan)
    quat[frame[is_veh]] = df[["quat_w", "quat_x", "quat_y", "quat_z"]].to_numpy()[is_veh]
    # Frame time: its earliest row (the other body's may arrive later).
    stamp = np.full(n_f, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(stamp, frame, st)

    # Exact duplicate frames (same stamp, same data) are one frame written twice.
    same_data = np.zeros(n_f, bool)
    same_data[1:] = ((stamp[1:] == stamp[:-1])
                     & np.all(np.nan_to_num(pos[VEHICLE_ID][1:], nan=1e300)
                              == np.nan_to_num(pos[VEHICLE_ID][:-1], nan=1e300), axis=1)
                     & np.all(np.nan_to_num(pos[PAYLOAD_ID][1:], nan=1e300)
                              == np.nan_to_num(pos[PAYLOAD_ID][:-1], nan=1e300), axis=1))
    keep = ~same_data
    repeated = int(same_data.sum())
    stamp, quat = stamp[keep], quat[keep]
    for b in pos:
        pos[b] = pos[b][keep]
    n_f = stamp.size
    if n_f < 4:
        raise _bad(path, f"only {n_f} frames")

    d_ns = np.diff(stamp).astype(float)
    forward = d_ns[d_ns > 0]
    if forward.size == 0:
        raise _bad(path, "timestamps never increase")
    period_ns = float(np.median(forward))
    non_mono = np.zeros(n_f, bool)
    non_mono[1:] = d_ns < 0
    # A frame stamped earlier than the last good one: its time is unknown.
    running = np.maximum.accumulate(stamp)
    non_mono[1:] |= stamp[1:] < running[:-1]
    # One frame-order check for every time base (issue 28): a reversed or shuffled record is refused.
    from swingjax.flightdata.inputs import check_frame_order
    check_frame_order(path, non_mono, pos[VEHICLE_ID], pos[PAYLOAD_ID], period_ns * 1e-9)

    # Slots on the uniform grid: gaps above gap_factor periods insert missing frames.
    steps = np.ones(n_f, int)
    steps[0] = 0
    big = d_ns > gap_factor * period_ns
    steps[1:][big] = np.rint(d_ns[big] / period_ns).astype(int)
    slot = np.cumsum(steps)
    n = int(slot[-1]) + 1
    # The rate over the whole record (the median interval, used above for gaps, is off by
    # up to ~0.2 % when the receive jitter is large; the span is not).
    span_ns = float(np.max(stamp) - stamp[0])
    rate_hz = (n - 1) * 1e9 / span_ns if span_ns > 0 else 1e9 / period_ns
    inserted = np.ones(n, bool)
    inserted[slot] = False

    def place(a, fill=np.nan):
        out = np.full((n,) + a.shape[1:], fill, dtype=float)
        out[slot] = a
        return out

    t0 = stamp[0]
    stamp_s = place((stamp - t0).astype(float) * 1e-9)
    quat_g = place(quat)
    valid, counts, spans = {}, {}, []
    t = np.arange(n) / rate_hz
    for b, name in ((VEHICLE_ID, "vehicle"), (PAYLOAD_ID, "payload")):
        p = pos[b]
        lost = np.any(~np.isfinite(p), axis=1) | np.all(p == 0.0, axis=1)
        held = np.zeros(n_f, bool)
        held[1:] = np.all(p[1:] == p[:-1], axis=1) & ~lost[1:]
        counts[f"lost_{name}"] = int(lost.sum())
        counts[f"held_{name}"] = int(held.sum())
        bad = place((lost | held | non_mono).astype(float), 1.0) > 0.5
        g = place(p)
        g[bad] = np.nan
        pos[b] = g
        valid[name] = ~bad
        for kind, m in (("lost", lost), ("held", held)):
            for a, z in true_runs(place(m.astype(float), 0.0) > 0.5):
                spans.append(Span(name, kind, float(t[a]), float(t[z - 1]), int(z - a)))
    for kind, m in (("gap", inserted), ("non_monotonic", place(non_mono.astype(float), 0.0) > 0.5)):
        for a, z in true_runs(m):
            spans.append(Span("both", kind, float(t[a]), float(t[z - 1]), int(z - a)))
    spans.sort(key=lambda s: s.start_s)
    quat_g[~valid["vehicle"]] = np.nan
    normal = forward[forward <= gap_factor * period_ns]
    dropouts = Dropouts(
        lost_vehicle=counts["lost_vehicle"], lost_payload=counts["lost_payload"],
        held_vehicle=counts["held_vehicle"], held_payload=counts["held_payload"],
        missing_frames=int(inserted.sum()), max_gap_s=float(d_ns.max() * 1e-9),
        non_monotonic=int(non_mono.sum()), repeated_frames=repeated,
        repeated_stamps=int(np.sum(d_ns == 0)), ignored_rows=ignored,
        jitter_s=float(np.max(np.abs(normal - period_ns)) * 1e-9) if normal.size else 0.0,
        spans=tuple(spans))
    if time_base == "frame_index":
        stamp_s = np.full(n, np.nan)        # the file has no time of its own
    # A marker row sits between frames: its time is the next frame's slot (frames before it / rate).
    markers_s = tuple(float(slot[min(f, n_f - 1)] / rate_hz) if f < n_f else float(n / rate_hz)
                      for f in marker_frames)
    return MocapRecord(path=path, t_s=t, vehicle=pos[VEHICLE_ID], payload=pos[PAYLOAD_ID],
                       vehicle_quat_wxyz=quat_g, valid_vehicle=valid["vehicle"],
                       valid_payload=valid["payload"], stamp_s=stamp_s, rate_hz=rate_hz,
                       dropouts=dropouts, time_base=time_base, markers_s=markers_s, kc=kc,
                       manifest=entry)
