"""A tiny writer of ArduPilot DataFlash binary logs (.BIN) with `struct`, for tests and simulated logs.

The layout is the one pymavlink's DFReader reads (pymavlink/DFReader.py, DFReader_binary):
every message is the two header bytes 0xA3 0x95, a one-byte type id, then the fields packed
little-endian without padding. Type 128 is FMT, whose own layout is fixed: Type (B), Length (B,
the whole message including the 3 header bytes), Name (n, 4 chars), Format (N, 16 chars),
Columns (Z, 64 chars, comma separated). A log starts with the FMT of FMT, then the FMT of each
type before its first data message.

Format characters (DFReader.FORMAT_TO_STRUCT): integers b B h H i I q Q, M (uint8 flight mode),
floats f d g (half), strings n N Z (4, 16, 64 bytes, NUL padded), and scaled integers c C
(x100, e.g. centidegrees), e E (x100), L (x1e7, lat/lon). The writer takes the physical value
and applies the scale, as ArduPilot does, so DFReader gives the same value back.
"""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

HEADER = b"\xa3\x95"
FMT_TYPE = 0x80

_STRUCT = {"b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "q": "q", "Q": "Q",
           "M": "B", "f": "f", "d": "d", "g": "e", "n": "4s", "N": "16s", "Z": "64s",
           "c": "h", "C": "H", "e": "i", "E": "I", "L": "i"}
_SCALE = {"c": 100.0, "C": 100.0, "e": 100.0, "E": 100.0, "L": 1e7}


@dataclasses.dataclass(frozen=True)
class MessageFormat:
    type_id: int
    name: str          # at most 4 characters
    format: str        # one character per column (see the module docstring)
    columns: tuple     # column names

    @property
    def struct(self) -> str:
        return "<" + "".join(_STRUCT[c] for c in self.format)

    @property
    def length(self) -> int:
        return 3 + struct.calcsize(self.struct)


FMT = MessageFormat(FMT_TYPE, "FMT", "BBnNZ", ("Type", "Length", "Name", "Format", "Columns"))

# Layouts of the messages this project reads, as ArduCopter 4.7 (the published logs) writes them.
# Type ids are free choices (ArduPilot assigns them per build); the names and layouts matter.
ARDUCOPTER = {
    "PARM": ("QNff", ("TimeUS", "Name", "Value", "Default")),
    "MODE": ("QMBB", ("TimeUS", "Mode", "ModeNum", "Rsn")),
    "MSG": ("QZ", ("TimeUS", "Message")),
    "ARM": ("QBIBB", ("TimeUS", "ArmState", "ArmChecks", "Forced", "Method")),
    "IMU": ("QBffffffIIfBBHH", ("TimeUS", "I", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ",
                                "EG", "EA", "T", "GH", "AH", "GHz", "AHz")),
    "ATT": ("QffffffB", ("TimeUS", "DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw", "AEKF")),
    "CTUN": ("Qffffffefffhh", ("TimeUS", "ThI", "ABst", "ThO", "ThH", "DAlt", "Alt", "BAlt",
                               "DSAlt", "SAlt", "TAlt", "DCRt", "CRt")),
    "PSCN": ("Qfffffffff", ("TimeUS", "DPN", "TPN", "PN", "DVN", "TVN", "VN", "DAN", "TAN", "AN")),
    "PSCE": ("Qfffffffff", ("TimeUS", "DPE", "TPE", "PE", "DVE", "TVE", "VE", "DAE", "TAE", "AE")),
    "PSCD": ("Qfffffffff", ("TimeUS", "DPD", "TPD", "PD", "DVD", "TVD", "VD", "DAD", "TAD", "AD")),
}


def formats(layouts: dict = ARDUCOPTER, first_type_id: int = 129) -> dict:
    """{name: MessageFormat} with consecutive type ids, from {name: (format, columns)}."""
    return {name: MessageFormat(first_type_id + k, name, fmt, tuple(cols))
            for k, (name, (fmt, cols)) in enumerate(layouts.items())}


def _pack(fmt: MessageFormat, values) -> bytes:
    if len(values) != len(fmt.format):
        raise ValueError(f"{fmt.name}: {len(values)} values for {len(fmt.format)} columns")
    out = []
    for c, v in zip(fmt.format, values):
        if c in "nNZ":
            out.append(v.encode("utf-8") if isinstance(v, str) else bytes(v))  # ArduPilot logs UTF-8 (e.g. "ω")
        elif c in _SCALE:
            out.append(int(round(v * _SCALE[c])))
        elif c in "fdg":
            out.append(float(v))
        else:
            out.append(int(v))
    return HEADER + bytes([fmt.type_id]) + struct.pack(fmt.struct, *out)


def fmt_message(fmt: MessageFormat) -> bytes:
    """The FMT message that defines `fmt`."""
    return _pack(FMT, (fmt.type_id, fmt.length, fmt.name, fmt.format, ",".join(fmt.columns)))


def data_message(fmt: MessageFormat, values) -> bytes:
    """One data message: values in column order, physical units (scaled types are scaled here)."""
    return _pack(fmt, tuple(values))


def log_bytes(fmts: dict, records) -> bytes:
    """A whole log: FMT of FMT, the FMT of every format, then `records` = iterable of (name, values)."""
    parts = [fmt_message(FMT)] + [fmt_message(f) for f in fmts.values()]
    parts += [data_message(fmts[name], values) for name, values in records]
    return b"".join(parts)


def write_log(path: Path, fmts: dict, records) -> Path:
    path = Path(path)
    path.write_bytes(log_bytes(fmts, records))
    return path


def parm_records(params: dict, time_us: int = 0):
    """PARM records for {name: value} (Default = NaN, as ArduPilot logs a parameter without one)."""
    return [("PARM", (time_us, name, float(value), float("nan"))) for name, value in params.items()]


# Records of the messages this project reads, from arrays (times in s, ArduPilot's units).

def time_us(t_s) -> list:
    return [int(round(t * 1e6)) for t in t_s]


def imu_records(t_s, acc_frd, gyro_frd=None, instance: int = 0):
    """IMU rows: specific force (n, 3) [m/s^2] and gyro (n, 3) [rad/s], body FRD."""
    gyro_frd = [(0.0, 0.0, 0.0)] * len(t_s) if gyro_frd is None else gyro_frd
    return [("IMU", (us, instance, *g, *a, 0, 0, 40.0, 1, 1, 1000, 1000))
            for us, a, g in zip(time_us(t_s), acc_frd, gyro_frd)]


def att_records(t_s, des_roll_deg, roll_deg, des_pitch_deg, pitch_deg):
    return [("ATT", (us, dr, r, dp, p, 0.0, 0.0, 0))
            for us, dr, r, dp, p in zip(time_us(t_s), des_roll_deg, roll_deg, des_pitch_deg, pitch_deg)]


def ctun_records(t_s, throttle_out, alt_m, alt_target_m):
    return [("CTUN", (us, u, 1.0, u, 0.35, dalt, alt, alt, 0.0, 0.0, alt, 0, 0))
            for us, u, alt, dalt in zip(time_us(t_s), throttle_out, alt_m, alt_target_m)]


def msg_records(t_s, texts):
    return [("MSG", (us, text)) for us, text in zip(time_us(t_s), texts)]


def by_time(*record_lists):
    """Merge record lists into one, ordered by TimeUS (the first field), as a logger writes them."""
    merged = [r for records in record_lists for r in records]
    return sorted(merged, key=lambda r: r[1][0])
