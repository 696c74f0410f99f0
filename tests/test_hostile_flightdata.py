"""Issue 28, flight data: `validate`, `episodes`, `identify` and `replay` on hostile inputs. Every case
is a row of a table: the command (in this process, nothing simulated), the exit code and a fragment
of the one line it prints; after a refusal no file is left in the output. Inputs are synthetic
(tests/mocap_writer.py, tests/dataflash_writer.py) but for the real s2_00000053.BIN."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import dataflash_writer
import mocap_writer
from swingjax.flightdata import FlightDataError, inputs
from swingjax.flightdata.dataflash import read_dataflash
from swingjax.flightdata.mocap import read_mocap
from test_hostile import main


def one_line(code, out, err, expected_code, fragment):
    """One error line, the last on stderr (validate's and identify's progress lines, one per file
    read, may come before it), no traceback."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("swingjax: error: ")]
    assert code == expected_code, err
    assert len(errors) == 1 and lines[-1] == errors[0], err
    assert fragment in errors[0], errors[0]
    assert "Traceback" not in err

S2_53 = Path(__file__).resolve().parents[2] / "shared" / "flightdata" / "dataflash" / "s2_00000053.BIN"
FLIGHT = mocap_writer.Flight(releases_s=(20.0,), landing_s=44.0, duration_s=50.0)


def _flight(hanging=True):
    return mocap_writer.sample(mocap_writer.Flight(**{**FLIGHT.__dict__, "hanging": hanging}), noise_m=0.0005)


def _permuted(rows):
    return [rows[i] for i in np.random.default_rng(3).permutation(len(rows))]


def _records(folder: Path) -> None:
    t, veh, pay = _flight()
    stamped = mocap_writer.rows(t, veh, pay, jitter_ns=2_000_000)
    mocap_writer.write(folder / "good.csv", stamped)
    shutil.copy(folder / "good.csv", folder / "copy.csv")
    mocap_writer.write(folder / "noswing.csv", mocap_writer.rows(*_flight(hanging=False)))
    mocap_writer.write(folder / "reversed.csv", stamped[::-1])
    mocap_writer.write(folder / "shuffled.csv", _permuted(stamped))
    # one frame in every 20 swapped with its successor: more than a reordering network does
    swapped = [r for k in range(0, len(stamped) - 4, 4)
               for r in (stamped[k + 2:k + 4] + stamped[k:k + 2] if k % 80 == 0 else stamped[k:k + 4])]
    mocap_writer.write(folder / "swapped.csv", swapped)
    mocap_writer.write(folder / "shuffled_frame_index.csv", _permuted(mocap_writer.rows_frame_index(veh, pay)))
    mocap_writer.write(folder / "shuffled_intervals.csv", _permuted(mocap_writer.rows_intervals(t, veh, pay)))


def _log(path: Path, hover: bool, cut: int = 0) -> Path:
    """A DataFlash log with PARM, IMU, ATT and CTUN: on the ground throughout, or 20 s of hover at 1 m;
    `cut`: that many bytes removed from its end (a truncated copy)."""
    t = np.arange(0.0, 30.0, 0.1)
    ti = np.arange(0.0, 30.0, 0.04)
    up = (t > 5.0) & (t < 25.0) if hover else np.zeros(t.size, bool)
    acc = np.random.default_rng(0).normal(0.0, 0.1, (ti.size, 3)) + [0.0, 0.0, -9.8]
    w = dataflash_writer
    w.write_log(path, w.formats(), w.by_time(
        w.parm_records({"MOT_THST_EXPO": 0.0}), w.imu_records(ti, acc),
        w.att_records(t, 0 * t, 0 * t, 0 * t, 0 * t),
        w.ctun_records(t, np.where(up, 0.4, 0.0), np.where(up, 1.0, 0.0), np.where(up, 1.0, 0.0))))
    if cut:
        data = path.read_bytes()
        path.write_bytes(data[:-cut])
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("flightdata")
    _records(folder)
    (folder / "recs").mkdir()
    shutil.copy(folder / "noswing.csv", folder / "recs" / "noswing.csv")
    _log(folder / "ground.BIN", hover=False)
    _log(folder / "ground_cut.BIN", hover=False, cut=20)
    _log(folder / "hover.BIN", hover=True)
    return folder


def expand(args, folder, out):
    return [a.format(f=folder, t=out, s2=S2_53) for a in args]


ORDER = "frames out of order: "
NOTHING = "nothing measurable: "

REFUSALS = [
    # nothing measurable: one line naming each input and why, nothing written
    (["episodes", "{f}/noswing.csv", "--plot", "{t}/png"], NOTHING + "{f}/noswing.csv: no swing episode"),
    (["validate", "{f}/noswing.csv", "--out", "{t}/v"], NOTHING + "{f}/noswing.csv: no swing episode"),
    (["validate", "{f}/ground.BIN", "--out", "{t}/v"], NOTHING + "{f}/ground.BIN: no hover"),
    (["validate", "{f}/noswing.csv", "{f}/ground.BIN", "--out", "{t}/v"], "ground.BIN: no hover; validate needs"),
    (["replay", "{f}/ground.BIN", "--plot", "{t}/r.png"], "{f}/ground.BIN: nothing measurable: no airborne hover"),
    (["identify", "{f}/ground.BIN", "--out", "{t}/a.toml"], "{f}/ground.BIN: no hover of 5 s or more"),
    # truncated logs: read as the published ones are (a cut-off last message is a note), refused
    # when nothing is left to measure, naming the file
    (["validate", "{f}/ground_cut.BIN", "--out", "{t}/v"], NOTHING + "{f}/ground_cut.BIN: no hover"),
    (["replay", "{f}/ground_cut.BIN"], "{f}/ground_cut.BIN: nothing measurable"),
    (["identify", "{f}/ground_cut.BIN", "--out", "{t}/a.toml"], "{f}/ground_cut.BIN: no hover"),
    # identify: what a later part measures is checked before any part simulates
    (["identify", "{f}/hover.BIN", "--fit", "thrust,swing", "--out", "{t}/a.toml"], "swing: no log with a free decay"),
    (["identify", "{f}/hover.BIN", "--mocap", "{f}/noswing.csv", "--out", "{t}/a.toml"],
     "{f}/noswing.csv: no measurable swing episode"),
    # the same ordering checks in every reader and every command
    (["episodes", "{f}/reversed.csv"], "{f}/reversed.csv: " + ORDER + "the vehicle's timestamps never increase"),
    (["episodes", "{f}/shuffled.csv"], "{f}/shuffled.csv: " + ORDER),
    (["episodes", "{f}/swapped.csv"], "{f}/swapped.csv: " + ORDER),
    (["episodes", "{f}/shuffled_frame_index.csv"], "{f}/shuffled_frame_index.csv: " + ORDER),
    (["episodes", "{f}/shuffled_intervals.csv"], "{f}/shuffled_intervals.csv: " + ORDER),
    (["validate", "{f}/shuffled.csv", "--out", "{t}/v"], "{f}/shuffled.csv: " + ORDER),
    (["validate", "{f}/reversed.csv", "--out", "{t}/v"], "{f}/reversed.csv: " + ORDER),
    (["identify", "{f}/hover.BIN", "--mocap", "{f}/shuffled.csv", "--out", "{t}/a.toml"], "{f}/shuffled.csv: " + ORDER),
]


def _left(out: Path) -> list:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*"))


@pytest.mark.parametrize("args, fragment", REFUSALS, ids=[" ".join(a[:2]).replace("{f}/", "") for a, _ in REFUSALS])
def test_flight_data_refusals_are_one_line_and_leave_nothing(capsys, tmp_path, files, args, fragment):
    code, out, err = main(capsys, *expand(args, files, tmp_path))
    one_line(code, out, err, 2, fragment.format(f=files))
    assert _left(tmp_path) == []          # no partial report, PNG, profile or staging folder


@pytest.mark.skipif(not S2_53.is_file(), reason="needs ../shared/flightdata")
def test_a_real_log_without_a_hover_is_refused_before_any_compile(capsys, tmp_path, monkeypatch):
    from swingjax.flightdata import simulate

    def no_compile(*a, **k):
        raise AssertionError("simulated")
    monkeypatch.setattr(simulate, "run", no_compile)
    code, out, err = main(capsys, "validate", S2_53, "--out", tmp_path / "v")
    one_line(code, out, err, 2, f"{NOTHING}{S2_53}: no hover; validate needs a swing episode")
    assert _left(tmp_path) == []


# Duplicates count once, in every command, with a note naming both (not a refusal: a folder and a
# file in it, or a copy, is what a glob gives).
DUPLICATES = [
    (["validate", "{f}/noswing.csv", "{f}/noswing.csv", "--out", "{t}/v"], "{f}/noswing.csv: given twice"),
    (["validate", "{f}/recs", "{f}/noswing.csv", "--out", "{t}/v"], "{f}/noswing.csv: the same bytes as {f}/recs/noswing.csv"),
    (["validate", "{f}/ground.BIN", "{f}/ground.BIN", "--out", "{t}/v"], "{f}/ground.BIN: given twice; this log is counted once"),
    (["episodes", "{f}/noswing.csv", "{f}/recs/noswing.csv"], "{f}/recs/noswing.csv: the same bytes as {f}/noswing.csv"),
]


@pytest.mark.parametrize("args, note", DUPLICATES, ids=[str(i) for i in range(len(DUPLICATES))])
def test_duplicates_are_counted_once_and_said_so(capsys, tmp_path, files, args, note):
    code, out, err = main(capsys, *expand(args, files, tmp_path))
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and lines[0].startswith("note: " + note.format(f=files)) and lines[0].endswith("counted once"), err
    assert lines[-1].startswith("swingjax: error: nothing measurable: ") and sum("counted once" in ln for ln in lines) == 1, err
    assert lines[-1].count("noswing.csv") + lines[-1].count("ground.BIN") == 1, lines[-1]   # listed once
    assert sum(ln.endswith(("measured", "throttle nan")) for ln in lines) == (args[0] == "validate"), err  # read once
    assert _left(tmp_path) == []


def test_episodes_counts_a_copy_once(capsys, tmp_path, files):
    code, out, err = main(capsys, "episodes", files / "good.csv", files / "copy.csv", files / "good.csv", "--json")
    assert code == 0, err
    assert err.count("counted once") == 2 and f"{files}/copy.csv: the same bytes as {files}/good.csv" in err
    doc = json.loads(out)
    assert len(doc["files"]) == 1 and doc["summary"][0]["episodes"] == 1


def test_the_order_check_takes_the_published_jitter_and_a_stray_frame(tmp_path):
    """A record as published (receive jitter, the second body late) and one with a single frame
    stamped out of order are read; the frame is invalid, not refused."""
    t, veh, pay = _flight()
    rows = mocap_writer.rows(t, veh, pay, jitter_ns=3_000_000, second_delay_ns=16_000_000)
    rows[400:402], rows[402:404] = rows[402:404], rows[400:402]
    mocap_writer.write(tmp_path / "r.csv", rows)
    rec = read_mocap(tmp_path / "r.csv")
    assert rec.dropouts.non_monotonic == 1


def test_check_frame_order_names_what_it_found():
    n = 1000
    pos = np.zeros((n, 3)) + [0.0, 1.0, 0.0]
    pos[:, 0] = np.linspace(0.0, 1.0, n)
    ok = np.zeros(n, bool)
    inputs.check_frame_order("r.csv", ok, pos, pos, 0.02)
    late = ok.copy()
    late[::50] = True
    with pytest.raises(FlightDataError, match=r"r.csv: frames out of order: 20 of 1000 frames are stamped earlier"):
        inputs.check_frame_order("r.csv", late, pos, pos, 0.02)
    jumpy = pos.copy()
    jumpy[::40, 0] += 5.0
    with pytest.raises(FlightDataError, match=r"frame-to-frame steps move a marker faster than 25 m/s"):
        inputs.check_frame_order("r.csv", ok, jumpy, pos, 0.02)


def test_a_log_cut_after_a_message_header_is_truncated_not_corrupt(tmp_path, files):
    """A log copied short may end inside a message's header or just after it; it reads like a
    published log (a note), and strict=True refuses it as truncated, naming the file."""
    whole = (files / "hover.BIN").read_bytes()
    log = read_dataflash(files / "hover.BIN")
    # offsets of the messages: cut 3 bytes into the last CTUN message (its header only)
    ctun = log.messages["CTUN"]
    assert len(ctun) > 10
    last = whole.rfind(b"\xa3\x95" + bytes([dataflash_writer.formats()["CTUN"].type_id]))
    for keep in (1, 2, 3, 5):
        p = tmp_path / f"cut{keep}.BIN"
        p.write_bytes(whole[:last + keep])
        got = read_dataflash(p, types=("CTUN",))
        assert any("bytes into " in n or "cut off" in n for n in got.notes), got.notes
        with pytest.raises(FlightDataError, match=rf"{p}: truncated"):
            read_dataflash(p, types=("CTUN",), strict=True)


def test_staged_outputs_are_all_or_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with inputs.staged(out) as tmp:
            (tmp / "report.md").write_text("half")
            raise RuntimeError("a plot failed")
    assert _left(tmp_path) == ["out", "out/keep.txt"]
    with inputs.staged(out) as tmp:
        (tmp / "report.md").write_text("whole")
    assert (out / "report.md").read_text() == "whole" and _left(tmp_path) == ["out", "out/keep.txt", "out/report.md"]


@pytest.mark.parametrize("command, fragment", [
    (["validate", "{missing}"], "{missing}: no such file or folder"),
    (["validate", "{empty}"], "{empty}: no MoCap .csv record or DataFlash .BIN log in it"),
    (["validate", "{txt}"], "{txt}: expected a MoCap .csv record or a DataFlash .BIN log"),
    (["identify", "{txt}", "--out", "{out}"], "{txt}: expected a DataFlash .BIN log"),
    (["identify", "{empty}", "--out", "{out}"], "{empty}: no DataFlash .BIN log in it"),
    (["identify", str(S2_53), "--mocap", "{txt}", "--out", "{out}"],
     "--mocap {txt}: expected a MoCap .csv record"),
])
def test_the_files_a_flight_command_is_given(capsys, tmp_path, command, fragment):
    """flightdata.commands.flight_files: what validate and identify (and --mocap) read, one line each."""
    names = {"missing": tmp_path / "nope.csv", "empty": tmp_path / "empty", "txt": tmp_path / "x.txt",
             "out": tmp_path / "p.toml"}
    names["empty"].mkdir()
    names["txt"].write_text("x")
    args = [a.format(**names) for a in command]
    one_line(*main(capsys, *args), 2, fragment.format(**names))
    assert not names["out"].exists()
