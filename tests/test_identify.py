"""Airframe identification (swingjax/flightdata/identify.py): a round trip through the simulator's own
logs (simulate with known values, write DataFlash logs at the real rates, identify, compare), the noise
fit against an independent filter reference, and the refusals."""

import math
import sys

import numpy as np
import pytest
from scipy import signal

import dataflash_writer
from swingjax.sim.params import Airframe, SimParams, with_values
from swingjax.flightdata import FlightDataError
from swingjax.flightdata import fit_distance, identify

T_MAX_N, EXPO, SPIN_MIN = 10.5, 0.35, 0.05   # the "unknown" airframe
DURATION_S = 30.0
FORMATS = dataflash_writer.formats({**dataflash_writer.ARDUCOPTER, "VIBE": ("QBfffI", ("TimeUS", "IMU", "VibeX", "VibeY", "VibeZ", "Clip"))})


def _log(path, trace, params, pscn, t0=50.0):
    """A DataFlash log of a simulated trace as ArduCopter logs it: IMU 25 Hz, CTUN (and PSCN/PSCE) 10 Hz."""
    t = trace["t_s"]
    imu = slice(3, None, 4)
    ctl = slice(9, None, 10)
    g = 9.80665
    lean = trace["lean_target_rad"][ctl]               # the position controller's demand -> TAN
    shaped = trace["att_target_euler_rad"][ctl]        # the shaped target -> AN (as 4.7 logs it)
    tan_n, an_n = -g * np.tan(lean[:, 1]), -g * np.tan(shaped[:, 1])
    tan_e, an_e = g * np.tan(lean[:, 0]), g * np.tan(shaped[:, 0])
    alt = -trace["vehicle_ned"][ctl, 2]
    tc = t0 + t[ctl]
    records = dataflash_writer.by_time(
        dataflash_writer.parm_records(params, time_us=int(t0 * 1e6) - 100),
        dataflash_writer.imu_records(t0 + t[imu], trace["accel_frd"][imu]),
        dataflash_writer.ctun_records(tc, trace["throttle"][ctl], alt, np.full_like(alt, 1.0)),
        [("PSCN", (us, 0, 0, 0, 0, 0, 0, 0, a, b)) for us, a, b in zip(dataflash_writer.time_us(tc), tan_n, an_n) if pscn],
        [("PSCE", (us, 0, 0, 0, 0, 0, 0, 0, a, b)) for us, a, b in zip(dataflash_writer.time_us(tc), tan_e, an_e) if pscn],
        [("VIBE", (us, 0, 1.0, 2.0, 3.0, 0)) for us in dataflash_writer.time_us(tc)])
    return dataflash_writer.write_log(path, FORMATS, records)


@pytest.fixture(scope="module")
def flights(tmp_path_factory, compiled_rollout):
    """Four simulated flights of one airframe in one batch: two quiet hovers (payload off at
    MOT_THST_EXPO 0.65, payload on at 0), and two zigzags (broadband lean targets, as the real
    hovers' disturbances give) with each input shaping; only these log PSCN/PSCE."""
    base = {"airframe.rotor_thrust_max_n": T_MAX_N, "airframe.true_thrust_expo": EXPO,
            "flight.spin_min": SPIN_MIN, "sensors.vibration_rms_m_s2": 0.0,
            "scenario.duration_s": DURATION_S, "scenario.control_on_s": DURATION_S - 1.0,
            "payload.cable_length_m": 1.0}
    zigzag = {"scenario.path": 1.0, "scenario.zigzag_start_s": 2.0, "scenario.zigzag_amp_m": 0.3,
              "scenario.zigzag_east_step_m": 0.2, "scenario.zigzag_reversals": 8.0, "scenario.kick_force_n": 0.0,
              "payload.mass_kg": 0.378, "flight.thst_expo": 0.0}
    runs = [({"payload.mass_kg": 0.001, "flight.thst_expo": 0.65, "scenario.kick_force_n": 0.0}, 0.65),
            ({"payload.mass_kg": 0.378, "flight.thst_expo": 0.0, "scenario.kick_force_n": 0.0}, 0.0),
            ({**zigzag, "flight.shaping_rate_stage": 0.0}, 0.0),
            ({**zigzag, "flight.shaping_rate_stage": 1.0}, 0.0)]
    import jax
    configs = [with_values(SimParams(), {**base, **extra}) for extra, _ in runs]
    out = compiled_rollout(configs, jax.random.split(jax.random.PRNGKey(0), len(configs)), DURATION_S)
    traces = [{k: v[i] for k, v in out.items()} for i in range(len(configs))]
    folder = tmp_path_factory.mktemp("logs")
    paths = []
    for i, (tr, (_, expo)) in enumerate(zip(traces, runs)):
        params = {"MOT_THST_EXPO": expo, "MOT_SPIN_MIN": SPIN_MIN, "MOT_SPIN_MAX": 0.95,
                  "ATC_INPUT_TC": 0.15, "ATC_RAT_PIT_P": 0.135}
        paths.append(_log(folder / f"f{i}.BIN", tr, params, pscn=i >= 2))
    return paths


@pytest.mark.slow
def test_thrust_curve_round_trip(flights):
    hovers = identify.read_hovers(flights[:2])
    assert [h.payload_on for h in hovers] == [False, True]
    assert hovers[0].expo == 0.65 and hovers[0].command > hovers[0].throttle  # the expo's linearisation undone
    th = identify.fit_thrust(hovers, 1.4, 0.378)
    assert th["rotor_thrust_max_n"] == pytest.approx(T_MAX_N, rel=0.01)
    assert th["true_thrust_expo"] == pytest.approx(EXPO, abs=0.02)
    imp = th["implied_payload_kg"]          # a steeper curve needs a heavier payload for the same hovers
    assert imp[0.0] < 0.378 < imp[0.65] < imp[1.0]
    assert hovers[0].vibe.tolist() == [1.0, 2.0, 3.0]


@pytest.mark.slow
def test_shaping_order_round_trip(flights):
    assert identify.shaping_figure([flights[2]], 0.15)["order"] == "first"
    second = identify.shaping_figure([flights[3]], 0.15)
    assert second["order"] == "second" and second["phase_rms_deg"]["second"] < 0.5 * second["phase_rms_deg"]["first"]


@pytest.mark.slow
def test_identify_writes_a_profile_that_loads(flights, tmp_path):
    from swingjax.settings import airframe
    res = identify.identify(flights[:3], airframe.load("ardupilot-default"), parts=("thrust", "shaping"))
    text = identify.profile_text(res, "sim", "round trip", airframe.load("ardupilot-default"))
    (tmp_path / "sim.toml").write_text(text)
    prof = airframe.load(tmp_path / "sim.toml")
    assert prof.settings["airframe.rotor_thrust_max_n"] == pytest.approx(T_MAX_N, rel=0.01)
    assert prof.settings["flight.shaping_rate_stage"] == 0.0
    assert prof.settings["flight.spin_min"] == SPIN_MIN             # the flown PARM, through AP_TABLE
    assert prof.settings["airframe.ixx_kgm2"] == Airframe().ixx_kgm2  # not asked: the base's


def test_sensor_chain_against_an_independent_filter():
    """White noise through INS_ACCEL_FILTER at 400 Hz, sampled at 25 Hz: its RMS is the filter's
    impulse-response energy (scipy's Butterworth by the bilinear transform, LowPassFilter2p)."""
    figs = identify.sensor_chain_figures({"sensors.vibration_rms_m_s2": 0.0, "sensors.white_x_m_s2": 1.0,
                                    "sensors.lowfreq_y_m_s2": 1.0, "sensors.tone_z_m_s2": 1.0}, 25.0, 400.0)
    b, a = signal.butter(2, 20.0 / 200.0)
    h = signal.lfilter(b, a, np.r_[1.0, np.zeros(4000)])
    assert figs["broadband"][0] == pytest.approx(math.sqrt(np.sum(h ** 2)), rel=0.03)
    assert figs["broadband"][1] == pytest.approx(1.0, rel=0.08)       # a 1 Hz process passes the 20 Hz filter
    # tones at 85 and 170 Hz: RMS sqrt(1.25) x level before, |H(85)| and |H(170)| after the filter
    _, hf = signal.freqz(b, a, worN=[85.0, 170.0], fs=400.0)
    want = math.sqrt(np.abs(hf[0]) ** 2 + 0.25 * np.abs(hf[1]) ** 2)
    assert figs["broadband"][2] == pytest.approx(want, rel=0.03)
    assert figs["band"][1] > 5 * figs["band"][0]                     # the low-pass part is where the swing is


@pytest.mark.slow
def test_noise_fit_recovers_known_levels():
    unit = {p: identify.sensor_chain_figures({**identify._noise_off(), **{identify._leaf(p, a): 1.0 for a in "xyz"}}, 25.0, 200.0)
            for p in identify.NOISE_PARTS}
    levels = {"white": np.array([0.3, 0.0, 0.5]), "tone": np.array([4.0, 8.0, 0.0]),
              "lowfreq": np.array([0.05, 0.1, 0.2])}
    motion = {f: np.array([0.01, 0.0, 0.02]) for f in identify.FIGURES}
    target = {f: np.sqrt(motion[f] ** 2 + sum(levels[p] ** 2 * unit[p][f] ** 2 for p in identify.NOISE_PARTS))
              for f in identify.FIGURES}
    got = identify.fit_noise(target, motion, unit)
    for p in identify.NOISE_PARTS:
        np.testing.assert_allclose(got[p], levels[p], atol=1e-6)


def test_stability_judge():
    t = np.arange(2000) * 0.01
    calm = {"t_s": t, "tilt_rad": np.radians(1.0 + 0.1 * np.sin(t)), "vehicle_ned": np.zeros((t.size, 3))}
    cycle = {**calm, "tilt_rad": np.radians(15.0 * np.abs(np.sin(2.0 * np.pi * 0.8 * t)))}
    gone = {**calm, "vehicle_ned": np.full((t.size, 3), np.nan)}
    assert identify.stable(calm)[0] and not identify.stable(cycle)[0] and not identify.stable(gone)[0]


def _quiet_log(path, throttle=0.4):
    t = 10.0 + np.arange(0.0, 15.0, 0.1)
    ti = 10.0 + np.arange(0.0, 15.0, 0.04)
    acc = np.random.default_rng(0).normal(0.0, 0.1, (ti.size, 3)) + [0.0, 0.0, -9.8]
    return dataflash_writer.write_log(path, dataflash_writer.formats(), dataflash_writer.by_time(
        dataflash_writer.parm_records({"MOT_THST_EXPO": 0.0}), dataflash_writer.imu_records(ti, acc),
        dataflash_writer.ctun_records(t, np.full(t.size, throttle), np.full(t.size, 1.0), np.full(t.size, 1.0))))


def test_refusals(tmp_path):
    one = identify.read_hovers([_quiet_log(tmp_path / "a.BIN")])
    with pytest.raises(FlightDataError, match="every log hovers without a payload"):
        identify.fit_thrust(one, 1.4, 0.378)
    two = identify.read_hovers([_quiet_log(tmp_path / "a.BIN"), _quiet_log(tmp_path / "b.BIN", 0.7)])
    with pytest.raises(FlightDataError, match=r"outside \[0, 1\]"):   # 0.4 -> 0.7 cannot lift only 0.378 kg more
        identify.fit_thrust(two, 1.4, 0.378)
    with pytest.raises(FlightDataError, match="shaping: no PSCN"):
        identify.shaping_figure([tmp_path / "a.BIN"], 0.15)
    short = tmp_path / "short.BIN"
    dataflash_writer.write_log(short, dataflash_writer.formats(), dataflash_writer.ctun_records(np.arange(0, 3, 0.1), np.full(30, 0.4), np.ones(30), np.ones(30))
                + dataflash_writer.imu_records(np.arange(0, 3, 0.04), np.zeros((75, 3))))
    with pytest.raises(FlightDataError, match="no hover"):
        identify.read_hovers([short])


def test_cli_refuses_in_one_line(tmp_path, capsys):
    import cli
    log = _quiet_log(tmp_path / "a.BIN")
    for args, needle in ((["identify", str(log), "--out", str(tmp_path / "x.toml"), "--fit", "thrust"],
                          "every log hovers without a payload"),
                         (["identify", str(log), "--out", str(tmp_path / "x.toml"), "--fit", "wings"], "--fit"),
                         (["identify", str(log), "--out", str(tmp_path / "x.txt")], "--out"),
                         (["identify", str(log), "--out", str(tmp_path / "x.toml"), "--mocap",
                           str(tmp_path / "none.csv")], "--mocap"),
                         (["identify", str(tmp_path / "none.BIN"), "--out", str(tmp_path / "x.toml")], "no such file"),
                         (["identify", str(log), "--out", str(tmp_path / "x.toml"), "--base", "nope"], "--base")):
        with pytest.raises(SystemExit) as e:
            cli.main(args)
        got = capsys.readouterr()
        err = [ln for ln in got.err.splitlines() if ln.startswith("swingjax: error:")]
        assert e.value.code == 2 and len(err) == 1 and needle in err[0], (args, got.err)
        assert "Traceback" not in got.err and got.out == ""
    assert not (tmp_path / "x.toml").exists()
    sys.modules.pop("cli", None)


def test_mocap_distance_in_units_of_the_targets():
    # Exactly at a target is distance 1 for every figure; no decay against a decaying flight is
    # the fixed penalty; a ratio of a non-positive value cannot be scored.
    real = {"tau_s": 6.0, "pivot_ratio_x": 0.1, "pivot_phase_x_deg": -25.0, "freq_x_hz": 0.5}
    at = {"tau_s": 6.0 * 1.2, "pivot_ratio_x": 0.1 / 1.5, "pivot_phase_x_deg": -25.0 + 30.0, "freq_x_hz": 0.5 * 1.03}
    np.testing.assert_allclose(identify.score_candidates(real, [at]), [[1.0, 1.0, 1.0, 1.0]], rtol=1e-12)
    # Angles wrap: 170 against -170 deg is 20 deg apart.
    assert fit_distance.figure_distance(-170.0, 170.0, "diff", 30.0) == pytest.approx(20.0 / 30.0)
    assert fit_distance.figure_distance(6.0, math.inf, "ratio", 0.2) == fit_distance.NO_DECAY_DISTANCE
    assert fit_distance.figure_distance(0.1, -0.1, "ratio", 0.5) == math.inf
    assert fit_distance.figure_distance(0.1, math.nan, "ratio", 0.5) == math.inf


def test_mocap_pick_on_a_synthetic_table():
    # Figures made from a known "true" candidate plus offsets that grow with the distance from it
    # on the grid: the pick is the true one, whatever the order of the table.
    real = {"tau_s": 6.0, "pivot_ratio_x": 0.1, "pivot_phase_x_deg": -25.0, "freq_x_hz": 0.5}
    cands = identify.mocap_candidates()
    true = 4
    sims = []
    for k in range(len(cands)):
        off = abs(k - true)
        sims.append({"tau_s": 6.0 * (1.0 + 0.1 * off), "pivot_ratio_x": 0.1 * (1.0 + 0.2 * off),
                     "pivot_phase_x_deg": -25.0 + 15.0 * off, "freq_x_hz": 0.5})
    assert fit_distance.pick_candidate(identify.score_candidates(real, sims)) == true
    perm = np.random.default_rng(0).permutation(len(sims))
    assert perm[fit_distance.pick_candidate(identify.score_candidates(real, [sims[i] for i in perm]))] == true
    # A candidate that lost a figure (inf) is never picked over a finite one, however close the rest.
    sims[true] = {**sims[true], "pivot_ratio_x": math.nan}
    assert fit_distance.pick_candidate(identify.score_candidates(real, sims)) != true
    with pytest.raises(FlightDataError, match="every candidate"):
        fit_distance.pick_candidate(np.full((3, 4), np.inf))


def test_mocap_refuses_a_record_without_episodes(tmp_path):
    import mocap_writer
    flight = mocap_writer.Flight(duration_s=30.0, releases_s=(), takeoff_s=1.0, landing_s=29.0)
    t, veh, pay = mocap_writer.sample(flight, noise_m=2e-4)
    path = tmp_path / "hover.csv"
    mocap_writer.write(path, mocap_writer.rows(t, veh, pay))
    with pytest.raises(FlightDataError, match=r"hover\.csv: no measurable swing episode"):
        identify.mocap_fit_rows([path])
