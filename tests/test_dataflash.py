"""DataFlash reader (swingjax/flightdata/dataflash.py) on logs written here with `struct`."""

import math
import os

import numpy as np
import pytest

import dataflash_writer
from swingjax.sim.params import SimParams, field_meta, with_values
from swingjax.flightdata import FlightDataError
from swingjax.flightdata.dataflash import read_dataflash
from swingjax.settings.ardupilot import AP_PARAMS, sim_settings

T0 = 100.0  # s since boot of the first sample


def _flight(seconds=8.0, jitter_s=0.004, seed=0):
    """IMU x2 at 25 Hz with jittered stamps, ATT and CTUN at 10 Hz, PARM (one set twice), MSG."""
    rng = np.random.default_rng(seed)
    t_imu = T0 + np.arange(0.0, seconds, 0.04) + rng.uniform(-jitter_s, jitter_s, int(round(seconds / 0.04)))
    acc = np.stack([0.1 * np.sin(t_imu), 0.2 * np.cos(t_imu), -9.8 + 0.01 * t_imu], axis=1)
    t_ctl = T0 + np.arange(0.0, seconds, 0.1)
    records = dataflash_writer.by_time(
        dataflash_writer.parm_records({"ATC_INPUT_TC": 0.2, "PSC_POSXY_P": 5.0}, time_us=int(T0 * 1e6) - 10),
        dataflash_writer.parm_records({"ATC_INPUT_TC": 0.15}, time_us=int((T0 + 1) * 1e6)),  # re-set in flight: last wins
        dataflash_writer.imu_records(t_imu, acc, instance=0),
        dataflash_writer.imu_records(t_imu + 0.002, acc + 0.5, instance=1),
        dataflash_writer.att_records(t_ctl, 0.5 * np.ones_like(t_ctl), 0.4 * np.ones_like(t_ctl), -1.0 + 0 * t_ctl, -1.1 + 0 * t_ctl),
        dataflash_writer.ctun_records(t_ctl, 0.45 + 0 * t_ctl, 1.0 + 0 * t_ctl, 1.0 + 0 * t_ctl),
        dataflash_writer.msg_records([T0 + 0.5], ["ArduCopter V4.7.0-dev"]))
    return records, t_imu, acc


@pytest.fixture
def log_file(tmp_path):
    records, t_imu, acc = _flight()
    return dataflash_writer.write_log(tmp_path / "flight.BIN", dataflash_writer.formats(), records), t_imu, acc


def test_read_back_frames_rates_and_params(log_file):
    path, t_imu, acc = log_file
    log = read_dataflash(path, types=["IMU", "CTUN", "ATT"], strict=True)
    assert set(log.messages) == {"IMU", "CTUN", "ATT"} and log.notes == ()
    imu0 = log.imu(0)
    assert len(imu0) == len(t_imu) and len(log.imu(1)) == len(t_imu)
    np.testing.assert_allclose(imu0["t_s"], np.round(t_imu * 1e6) * 1e-6, atol=1e-9)
    np.testing.assert_allclose(imu0[["AccX", "AccY", "AccZ"]], acc, rtol=1e-6, atol=1e-6)  # float32
    np.testing.assert_allclose(log.imu(1)["AccX"], acc[:, 0] + 0.5, atol=1e-6)
    assert log.rate_hz("IMU") == pytest.approx(25.0, rel=0.02)
    assert log.rate_hz("IMU", 1) == pytest.approx(25.0, rel=0.02)
    assert log.rate_hz("CTUN") == pytest.approx(10.0, rel=1e-3)
    np.testing.assert_allclose(log.column("ATT", "DesPitch"), -1.0, atol=1e-6)
    assert log.params == {"ATC_INPUT_TC": 0.15, "PSC_POSXY_P": 5.0}  # float32 0.15 reads as 0.15
    with pytest.raises(FlightDataError, match="no IMU instance 2"):
        log.imu(2)
    with pytest.raises(FlightDataError, match="no MSG messages"):
        log.frame("MSG")  # not asked for


def test_scaled_and_string_formats_round_trip(tmp_path):
    """The writer's format characters are the ones DFReader decodes (scaled ints, strings, modes)."""
    layouts = {"TST": ("QcCeELhHbBMnNZfd", ("TimeUS", "Cd", "CU", "E", "EU", "Lat", "h", "H", "b", "B", "M",
                                             "n", "N", "Z", "f", "d"))}
    values = (123456, -45.67, 300.25, -1234.56, 9876.54, 35.6812345, -123, 65000, -5, 250, 7,
              "abcd", "sixteen-chars-ok", "a longer message", 1.5, math.pi)
    path = dataflash_writer.write_log(tmp_path / "t.BIN", dataflash_writer.formats(layouts), [("TST", values)])
    row = read_dataflash(path, types=["TST"], strict=True).frame("TST").iloc[0]
    for name, v in zip(layouts["TST"][1], values):
        if isinstance(v, str):
            assert row[name] == v
        else:
            assert row[name] == pytest.approx(v, rel=1e-6, abs=1e-6), name
    assert row["t_s"] == pytest.approx(0.123456)


def test_require_names_file_and_every_missing_item(log_file):
    path = log_file[0]
    with pytest.raises(FlightDataError) as e:
        read_dataflash(path, types=["IMU"], require=("IMU.AccX", "PSCN", "CTUN.ThX", "RATE"))
    msg = str(e.value)
    assert str(path) in msg and "no PSCN messages" in msg and "no CTUN.ThX column" in msg and "no RATE" in msg
    assert "\n" not in msg


def _one_line_error(path, **kw):
    with pytest.raises(FlightDataError) as e:
        read_dataflash(path, **kw)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg
    return msg


def test_malformed_files_are_refused_with_one_line(tmp_path, capfd):
    good = dataflash_writer.log_bytes(dataflash_writer.formats(), _flight()[0])
    first_data = good.index(b"\xa3\x95\x81")  # after the FMT block (type 129 = first data format)
    cases = {
        "empty": (b"", "empty file"),
        "garbage": (os.urandom(4000), "not a DataFlash binary log"),
        "text": (b"FMT, 128, 89, FMT, BBnNZ, Type,Length,Name,Format,Columns\n", "text DataFlash log"),
        "header_only": (good[:3], "truncated inside its message definitions"),
        "cut_in_fmt": (good[:first_data - 40], "truncated inside its message definitions"),
        "corrupt_middle": (good[:5000] + os.urandom(300).replace(b"\xa3", b"\x00") + good[5000:], "corrupt"),
        "unknown_format_char": (dataflash_writer.fmt_message(dataflash_writer.FMT) + dataflash_writer._pack(dataflash_writer.FMT, (129, 11, "BAD", "Qy", "TimeUS,X"))
                                + good[dataflash_writer.FMT.length:], "DFReader cannot parse it"),
    }
    for name, (data, needle) in cases.items():
        path = tmp_path / f"{name}.BIN"
        path.write_bytes(data)
        assert needle in _one_line_error(path, types=["IMU"]), name
    assert "no such file" in _one_line_error(tmp_path / "absent.BIN")
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # DFReader's own prints (bad headers, skipped bytes) are silenced


def test_cut_off_last_message_is_a_note_unless_strict(tmp_path):
    """Every published log ends inside its last message (whole 4 KiB logger blocks): read it,
    say so; strict=True (a log this project wrote must be complete) refuses it."""
    good = dataflash_writer.log_bytes(dataflash_writer.formats(), _flight()[0])
    whole = read_dataflash(dataflash_writer.write_log(tmp_path / "whole.BIN", dataflash_writer.formats(), _flight()[0]), types=["IMU"])
    path = tmp_path / "cut.BIN"
    path.write_bytes(good[:-20])  # the last record is a 54-byte IMU row
    log = read_dataflash(path, types=["IMU"])
    assert len(log.frame("IMU")) == len(whole.frame("IMU")) - 1
    assert len(log.notes) == 1 and "cut off" in log.notes[0]
    assert "truncated" in _one_line_error(path, types=["IMU"], strict=True)
    path.write_bytes(good + b"\xa3\x95")  # cut inside the next message's header
    assert "header" in read_dataflash(path, types=["IMU"]).notes[0]
    # Truncation that loses a required type is refused as missing.
    ctun = b"\xa3\x95" + bytes([dataflash_writer.formats()["CTUN"].type_id])
    first_ctun = good.index(ctun, good.index(b"\xa3\x95\x81"))  # the first CTUN row, after the FMT block
    path.write_bytes(good[:first_ctun + 10])
    assert "no CTUN messages" in _one_line_error(path, require=("CTUN",))


def test_sim_settings_maps_converts_and_reports():
    log_params = {
        "ATC_INPUT_TC": 0.15, "ATC_ANG_PIT_P": 4.5, "ATC_ANG_RLL_P": 4.5,
        "ATC_ACCEL_P_MAX": 110000.0, "ATC_ACCEL_Y_MAX": 0.0,  # 0 = no limit in ArduPilot
        "ATC_RAT_PIT_P": 0.05, "ATC_RAT_RLL_P": 0.04,          # roll differs: pitch is used
        "ATC_RAT_PIT_FF": 0.0,                                  # what the model assumes: no note
        "ANGLE_MAX": 3000.0, "PSC_VELXY_IMAX": 1000.0, "WPNAV_ACCEL": 250.0,
        "PSC_POSXY_P": 60.0,                                    # above the model's range
        "LOIT_ACC_MAX": 50.0,                                   # Loiter's position-correction accel
        "MOT_THST_HOVER": 0.223, "OBS_DIST_FREQ": 0.57,         # not represented
        "ATC_SLEW_YAW": 6000.0, "BATT_CAPACITY": 5000.0, "SERIAL1_BAUD": 57.0,
    }
    settings, notes = sim_settings(log_params, "test.BIN")
    assert settings["flight.accel_rp_max_rad_s2"] == pytest.approx(math.radians(1100.0))  # cdeg/s^2 -> rad/s^2
    assert settings["flight.angle_max_rad"] == pytest.approx(math.radians(30.0))          # cdeg -> rad
    assert settings["flight.vel_imax_m_s2"] == pytest.approx(10.0)                        # cm/s^2 -> m/s^2
    assert settings["flight.shape_accel_xy_m_s2"] == pytest.approx(2.5)
    assert settings["flight.rate_rp_p"] == 0.05 and settings["flight.input_tc_s"] == 0.15
    assert "flight.pos_p" not in settings
    assert settings["flight.pos_corr_accel_m_s2"] == pytest.approx(0.5)                   # cm/s^2 -> m/s^2
    text = "\n".join(notes)

    def note(name):
        hits = [n for n in notes if n.startswith(name)]
        assert len(hits) == 1, (name, notes)
        return hits[0]

    assert "above the model's range" in note("PSC_POSXY_P = 60") and "flight.pos_p" in note("PSC_POSXY_P")
    assert "ATC_RAT_PIT_P" in note("ATC_RAT_RLL_P = 0.04")
    assert "disables" in note("ATC_ACCEL_Y_MAX = 0") and "flight.accel_y_max_rad_s2" not in settings
    assert "not represented" in note("MOT_THST_HOVER = 0.223")
    assert "RLS" in note("OBS_DIST_FREQ = 0.57 Hz")
    assert "ATC_RAT_PIT_FF" not in text and "ATC_ANG_RLL_P" not in text
    assert "ATC_SLEW_YAW" in note("ATC_*")
    assert note("2 other parameters")
    with_values(SimParams(), settings)  # the contract
    # Every mapped leaf exists in the model and its scale turns ArduPilot's unit into the model's.
    for p in AP_PARAMS.values():
        if p.dotted is not None:
            group, _, leaf = p.dotted.partition(".")
            assert field_meta(group, leaf) is not None


def test_sim_settings_of_arducopter_defaults_reproduce_the_model_defaults():
    """ArduCopter's own defaults (DESIGN.md) must land on the model's defaults, which cite them."""
    defaults = {"ATC_INPUT_TC": 0.15, "ATC_ANG_PIT_P": 4.5, "ATC_RAT_PIT_P": 0.135, "ATC_RAT_PIT_I": 0.135,
                "ATC_RAT_PIT_D": 0.0036, "ATC_RAT_PIT_IMAX": 0.5, "ATC_RAT_PIT_FLTD": 20.0,
                "ATC_ACCEL_P_MAX": 110000.0, "ATC_ACCEL_Y_MAX": 27000.0, "ATC_RAT_YAW_P": 0.18,
                "ATC_RAT_YAW_I": 0.018, "PSC_POSXY_P": 1.0, "PSC_VELXY_P": 2.0, "PSC_VELXY_I": 1.0,
                "PSC_VELXY_D": 0.5, "PSC_VELXY_IMAX": 1000.0, "PSC_POSZ_P": 1.0, "PSC_VELZ_P": 5.0,
                "PSC_ACCZ_P": 0.5, "PSC_ACCZ_I": 1.0, "PSC_ACCZ_IMAX": 800.0, "MOT_THST_EXPO": 0.65,
                "MOT_SPIN_MIN": 0.15, "MOT_SPIN_MAX": 0.95, "INS_ACCEL_FILTER": 20.0, "INS_GYRO_FILTER": 20.0,
                "ANGLE_MAX": 3000.0, "WPNAV_ACCEL": 250.0, "WPNAV_SPEED": 500.0, "PSC_JERK_XY": 5.0}
    settings, notes = sim_settings(defaults, "defaults")
    assert notes == []
    base = SimParams()
    for dotted, v in settings.items():
        group, _, leaf = dotted.partition(".")
        assert v == pytest.approx(float(getattr(getattr(base, group), leaf)), rel=1e-6), dotted
