"""The damped records' two formats (frame index with an event marker; per-frame intervals), k_c
from the MANIFEST.csv beside a record, their refusals, and the real files in
../shared/flightdata/mocap_damped (skipped where that folder is absent)."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mocap_writer
from swingjax.flightdata import FlightDataError
from swingjax.flightdata.mocap import read_mocap

DAMPED = Path(__file__).resolve().parents[2] / "shared" / "flightdata" / "mocap_damped"
# In flight for the whole record (no take-off or landing), one pump and release at 10 s.
FLIGHT = mocap_writer.Flight(duration_s=30.0, releases_s=(10.0,), takeoff_s=-10.0, landing_s=100.0)


@pytest.fixture(scope="module")
def sampled():
    return mocap_writer.sample(FLIGHT, noise_m=2e-4)


def test_frame_index_record_with_its_marker(tmp_path, sampled):
    t, veh, pay = sampled
    path = tmp_path / "record_fi.csv"
    mocap_writer.write(path, mocap_writer.rows_frame_index(veh, pay, markers_after=(500,)))
    rec = read_mocap(path)
    assert rec.time_base == "frame_index"
    assert rec.rate_hz == 50.0
    np.testing.assert_array_equal(rec.t_s, np.arange(t.size) / 50.0)
    np.testing.assert_allclose(rec.vehicle, veh, rtol=0, atol=1e-12)   # to round-off through the CSV
    np.testing.assert_allclose(rec.payload, pay, rtol=0, atol=1e-12)   # to round-off through the CSV
    assert rec.markers_s == (10.0,)               # 500 frames before it, at 50 Hz
    assert rec.valid.all() and rec.dropouts.ignored_rows == 0
    assert np.isnan(rec.stamp_s).all()            # the file has no time of its own
    assert np.isnan(rec.kc) and rec.manifest == {}


def test_frame_index_rate_is_a_parameter(tmp_path, sampled):
    _, veh, pay = sampled
    path = tmp_path / "record_fi.csv"
    mocap_writer.write(path, mocap_writer.rows_frame_index(veh, pay, markers_after=(500,)))
    rec = read_mocap(path, frame_rate_hz=100.0)
    assert rec.rate_hz == 100.0 and rec.markers_s == (5.0,)


def test_interval_record_is_clocked_by_its_vehicle_rows(tmp_path, sampled):
    t, veh, pay = sampled
    path = tmp_path / "record_iv.csv"
    mocap_writer.write(path, mocap_writer.rows_intervals(t, veh, pay, jitter_s=0.004))
    rec = read_mocap(path)
    assert rec.time_base == "intervals"
    assert rec.t_s.size == t.size
    assert rec.rate_hz == pytest.approx(50.0, rel=1e-3)
    np.testing.assert_allclose(rec.vehicle, veh, rtol=0, atol=1e-12)   # to round-off through the CSV
    np.testing.assert_allclose(rec.payload, pay, rtol=0, atol=1e-12)   # to round-off through the CSV
    assert rec.markers_s == () and rec.valid.all()
    assert rec.dropouts.missing_frames == 0 and 0.001 < rec.dropouts.jitter_s < 0.01
    # stamp_s is the running sum of the vehicle rows' intervals: within the jitter of t.
    assert np.max(np.abs(rec.stamp_s - t)) < 0.0081


def test_interval_gap_and_hold_are_marked(tmp_path, sampled):
    t, veh, pay = sampled
    table = mocap_writer.rows_intervals(t, veh, pay)
    for k in range(300, 320):                      # a tracking hold of the payload
        table[2 * k + 1][2:5] = table[2 * 299 + 1][2:5]
    drop = {2 * k for k in range(600, 603)} | {2 * k + 1 for k in range(600, 603)}
    table[2 * 603][0] = 4 * 0.02                   # three frames lost: the next interval is 4 periods
    path = tmp_path / "record_gap.csv"
    mocap_writer.write(path, [r for i, r in enumerate(table) if i not in drop])
    rec = read_mocap(path)
    assert rec.t_s.size == t.size
    assert rec.dropouts.missing_frames == 3 and rec.dropouts.held_payload == 20
    assert set(np.flatnonzero(~rec.valid_payload)) == set(range(300, 320)) | {600, 601, 602}


def test_kc_comes_from_the_manifest_beside_the_file(tmp_path, sampled):
    _, veh, pay = sampled
    for name in ("record_a.csv", "record_b.csv", "record_c.csv"):
        mocap_writer.write(tmp_path / name, mocap_writer.rows_frame_index(veh, pay, markers_after=(500,)))
    mocap_writer.write_manifest(tmp_path, {"record_a.csv": ("2026-01-14", "0.20"), "record_b.csv": ("2026-01-14", "")})
    a, b, c = (read_mocap(tmp_path / n) for n in ("record_a.csv", "record_b.csv", "record_c.csv"))
    assert a.kc == 0.20 and a.manifest["date"] == "2026-01-14"
    assert np.isnan(b.kc) and b.manifest["file"] == "record_b.csv"     # listed without a gain
    assert np.isnan(c.kc) and c.manifest == {}                           # not listed: unknown


def test_the_published_manifest_without_kc_leaves_it_unknown(tmp_path, sampled):
    # ../shared/flightdata/mocap/MANIFEST.csv names files with their folder and has no k_c.
    t, veh, pay = sampled
    mocap_writer.write(tmp_path / "record_x.csv", mocap_writer.rows(t, veh, pay))
    (tmp_path / "MANIFEST.csv").write_text("file,source,duration_s\nmocap/record_x.csv,somewhere,30.0\n")
    rec = read_mocap(tmp_path / "record_x.csv")
    assert rec.time_base == "stamps" and np.isnan(rec.kc) and rec.manifest["source"] == "somewhere"


def _refused(path) -> str:
    with pytest.raises(FlightDataError) as e:
        read_mocap(path)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("kc, needle", [("abc", "'abc'"), ("-0.1", "'-0.1'"), ("nan", "'nan'")])
def test_a_bad_gain_in_the_manifest_is_refused(tmp_path, sampled, kc, needle):
    _, veh, pay = sampled
    mocap_writer.write(tmp_path / "record_a.csv", mocap_writer.rows_frame_index(veh[:50], pay[:50]))
    mocap_writer.write_manifest(tmp_path, {"record_a.csv": ("2026-01-14", kc)})
    msg = _refused(tmp_path / "record_a.csv")
    assert "MANIFEST.csv" in msg and "record_a.csv" in msg and needle in msg


def test_a_file_listed_twice_with_different_gains_is_refused(tmp_path, sampled):
    _, veh, pay = sampled
    mocap_writer.write(tmp_path / "record_a.csv", mocap_writer.rows_frame_index(veh[:50], pay[:50]))
    (tmp_path / "MANIFEST.csv").write_text("file,k_c\nrecord_a.csv,0.1\nrecord_a.csv,0.2\n")
    assert "2 times" in _refused(tmp_path / "record_a.csv")


def test_mixed_minus_one_stamps_are_refused(tmp_path, sampled):
    _, veh, pay = sampled
    table = mocap_writer.rows_frame_index(veh[:50], pay[:50])
    table[7][0] = 1_780_000_000_000_000_000
    mocap_writer.write(tmp_path / "mixed.csv", table)
    msg = _refused(tmp_path / "mixed.csv")
    assert "mixed.csv" in msg and "timestamp -1" in msg and "data row 8" in msg


def test_a_marker_row_with_data_is_refused(tmp_path, sampled):
    _, veh, pay = sampled
    table = mocap_writer.rows_frame_index(veh[:50], pay[:50], markers_after=(20,))
    i = next(j for j, r in enumerate(table) if r[1] == 0)
    table[i][2] = 0.5
    mocap_writer.write(tmp_path / "marker.csv", table)
    msg = _refused(tmp_path / "marker.csv")
    assert "marker.csv" in msg and f"data row {i + 1}" in msg and "rigid body 0" in msg


def test_a_non_positive_interval_is_refused(tmp_path, sampled):
    t, veh, pay = sampled
    table = mocap_writer.rows_intervals(t[:50], veh[:50], pay[:50])
    table[20][0] = 0.0                              # vehicle row of frame 10
    mocap_writer.write(tmp_path / "iv.csv", table)
    msg = _refused(tmp_path / "iv.csv")
    assert "iv.csv" in msg and "data row 21" in msg and "not positive" in msg


# ---------------------------------------------------------------------------------------------
# The published damped records

needs_data = pytest.mark.skipif(not DAMPED.is_dir(), reason=f"{DAMPED} not present")


@pytest.fixture(scope="module")
def manifest():
    return pd.read_csv(DAMPED / "MANIFEST.csv", dtype=str, keep_default_na=False)


@needs_data
def test_every_damped_record_reads_as_its_manifest_says(manifest):
    for _, m in manifest.iterrows():
        rec = read_mocap(DAMPED / m["file"])
        assert rec.kc == float(m["k_c"])
        frames = int(re.search(r"(\d+) frames per body", m["notes"]).group(1))
        assert rec.t_s.size == frames and rec.dropouts.missing_frames == 0
        if m["date"] == "2026-01-14":
            assert rec.time_base == "frame_index" and rec.rate_hz == 50.0
            after = int(re.search(r"marker row after vehicle frame (\d+)", m["notes"]).group(1))
            assert rec.markers_s == (after / 50.0,)
        else:
            assert rec.time_base == "intervals" and rec.markers_s == ()
            assert rec.rate_hz == pytest.approx(50.0, rel=2e-3)
        # Tracking holds: the manifest's "T s for D s" spans are invalid payload frames.
        holds = re.findall(r"([\d.]+) s for ([\d.]+) s", m["notes"].split("tracking holds")[-1]) \
            if "tracking holds" in m["notes"] else []
        held = sum(round(float(d) * 50) for _, d in holds)
        # The first frame of a hold is the last measurement; the manifest counts it in the span.
        assert abs(rec.dropouts.held_payload - (held - len(holds))) <= len(holds)
        for start, dur in holds:
            k = int(round((float(start) + 0.5 * float(dur)) * rec.rate_hz))
            assert not rec.valid_payload[k]
