"""MoCap reader: pairing, the uniform time base, dropouts marked (never filled), bad files refused;
frames.ned_to_mocap. Synthetic CSVs only (tests/mocap_writer.py)."""

import numpy as np
import pytest

import mocap_writer
from swingjax.flightdata import FlightDataError
from swingjax.flightdata.mocap import read_mocap

FLIGHT = mocap_writer.Flight(duration_s=20.0, releases_s=(12.0,), takeoff_s=1.0, landing_s=19.0)


def _clean(tmp_path, **kw):
    t, veh, pay = mocap_writer.sample(FLIGHT, noise_m=2e-4)
    path = tmp_path / "rec.csv"
    mocap_writer.write(path, mocap_writer.rows(t, veh, pay, **kw))
    return path, t, veh, pay


@pytest.mark.parametrize("order", [(1, 2), (2, 1)])
def test_pairs_bodies_of_a_frame_despite_receive_jitter(tmp_path, order):
    # Receive times jitter by +-8 ms and the second body's row is up to 16 ms late in a third of
    # the frames (as in the published files): one frame per camera frame, no false gap.
    path, t, veh, pay = _clean(tmp_path, order=order, jitter_ns=8_000_000, second_delay_ns=16_000_000)
    rec = read_mocap(path)
    assert rec.t_s.size == t.size
    assert rec.rate_hz == pytest.approx(mocap_writer.RATE_HZ, rel=2e-3)
    np.testing.assert_allclose(rec.t_s, np.arange(t.size) / rec.rate_hz)
    np.testing.assert_allclose(rec.vehicle, veh, rtol=0, atol=1e-12)   # to round-off through the CSV
    np.testing.assert_allclose(rec.payload, pay, rtol=0, atol=1e-12)   # to round-off through the CSV
    assert rec.valid.all()
    d = rec.dropouts
    assert d.missing_frames == d.lost_payload == d.held_payload == d.non_monotonic == 0
    assert 0.005 < d.jitter_s < 0.02
    np.testing.assert_allclose(rec.vehicle_quat_wxyz[0], [1.0, 0.0, 0.0, 0.0])


def test_dropouts_are_marked_invalid_and_reported(tmp_path):
    t, veh, pay = mocap_writer.sample(FLIGHT, noise_m=2e-4)
    table = mocap_writer.rows(t, veh, pay)           # rows 2k (vehicle), 2k+1 (payload) of frame k
    hold = range(300, 310)                 # payload held: its row repeats frame 299's position
    for k in hold:
        table[2 * k + 1][2:5] = table[2 * 299 + 1][2:5]
    for k in (400, 401, 402):              # payload zeros (untracked)
        table[2 * k + 1][2:5] = [0.0, 0.0, 0.0]
    table[2 * 450 + 1][2:5] = ["", "", ""]  # empty fields
    table[2 * 451][2:5] = ["NaN", "NaN", "NaN"]     # vehicle NaN
    dup = list(table[2 * 600]), list(table[2 * 600 + 1])   # frame 600 written twice
    back = 700                             # frame 700 stamped 30 ms early (before frame 699)
    table[2 * back][0] -= 30_000_000
    table[2 * back + 1][0] -= 30_000_000
    missing_payload_row = 2 * 500 + 1      # payload row of frame 500 missing
    gap = range(800, 805)                  # five frames missing entirely
    drop = {missing_payload_row} | {2 * k for k in gap} | {2 * k + 1 for k in gap}
    out = []
    for i, r in enumerate(table):
        if i in drop:
            continue
        out.append(r)
        if i == 2 * 600 + 1:
            out.extend([dup[0], dup[1]])
    path = tmp_path / "drop.csv"
    mocap_writer.write(path, out)

    rec = read_mocap(path)
    assert rec.t_s.size == t.size           # the duplicate is dropped, the gap's frames inserted
    d = rec.dropouts
    assert d.repeated_frames == 1
    assert d.missing_frames == len(gap)
    assert d.held_payload == len(hold)
    assert d.lost_payload == 3 + 1 + 1      # zeros, empty fields, the missing row
    assert d.lost_vehicle == 1
    assert d.non_monotonic == 1
    bad_payload = set(hold) | {400, 401, 402, 450, 500, back} | set(gap)
    assert set(np.flatnonzero(~rec.valid_payload)) == bad_payload
    assert set(np.flatnonzero(~rec.valid_vehicle)) == {451, back} | set(gap)
    assert np.isnan(rec.payload[~rec.valid_payload]).all()
    # Nothing else was touched: every valid sample is the written one.
    ok = rec.valid_payload
    # To round-off: how the last digit of a float survives the CSV differs between numpy releases.
    np.testing.assert_allclose(rec.payload[ok], pay[ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rec.vehicle[rec.valid_vehicle], veh[rec.valid_vehicle], rtol=0, atol=1e-12)
    kinds = {(s.body, s.kind) for s in d.spans}
    assert {("payload", "held"), ("payload", "lost"), ("vehicle", "lost"), ("both", "gap"),
            ("both", "non_monotonic")} <= kinds
    gap_span = [s for s in d.spans if s.kind == "gap"][0]
    assert gap_span.frames == len(gap)
    assert gap_span.start_s == pytest.approx(800 / rec.rate_hz)
    assert "held payload 10" in d.summary()


def _write_text(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("name, text, needle", [
    ("empty.csv", "", "empty"),
    ("header.csv", mocap_writer.HEADER + "\n", "no data rows"),
    ("cols.csv", "time,id,x,y,z\n1,1,0,0,0\n", "missing column"),
    ("trunc.csv", mocap_writer.HEADER + "\n1000,1,0.1,0.2,0.3,0,0,0,1\n1000,2,0.1,0.2", "truncated"),
    ("text.csv", mocap_writer.HEADER + "\n1000,1,0.1,abc,0.3,0,0,0,1\n1000,2,0.1,0.2,0.3,0,0,0,1\n", "not a number"),
    ("nopayload.csv", mocap_writer.HEADER + "\n" + "".join(f"{1000 + 20_000_000 * k},1,0.1,0.2,0.3,0,0,0,1\n"
                                                 for k in range(10)), "rigid body 2"),
])
def test_bad_files_are_refused_with_one_line_naming_the_file(tmp_path, name, text, needle):
    path = _write_text(tmp_path, name, text)
    with pytest.raises(FlightDataError) as e:
        read_mocap(path)
    msg = str(e.value)
    assert name in msg and needle in msg and "\n" not in msg


def test_missing_file_is_a_flight_data_error(tmp_path):
    with pytest.raises(FlightDataError, match="nothere.csv"):
        read_mocap(tmp_path / "nothere.csv")


def test_ned_to_mocap_axes_and_handedness():
    from swingjax.sim.frames import ned_to_mocap

    n, e, d = np.eye(3)
    np.testing.assert_array_equal(ned_to_mocap(n), [1.0, 0.0, 0.0])    # North -> x
    np.testing.assert_array_equal(ned_to_mocap(d), [0.0, -1.0, 0.0])   # Down -> -y (y is up)
    np.testing.assert_array_equal(ned_to_mocap(e), [0.0, 0.0, 1.0])    # East -> z
    # A proper rotation (right-handed to right-handed): x cross y = z in MoCap axes.
    m = np.stack([ned_to_mocap(v) for v in (n, e, d)], axis=1)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(np.cross(ned_to_mocap(n), -ned_to_mocap(d)), ned_to_mocap(e))
    # Batched and JAX input keep their kind; a payload 1 m below is 1 m lower in y.
    import jax.numpy as jnp
    p = jnp.asarray([[0.2, -0.1, 1.5], [0.0, 0.0, 0.5]], jnp.float32)
    out = ned_to_mocap(p)
    assert isinstance(out, type(p)) and out.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(out[0] - out[1]), [0.2, -1.0, -0.1])
