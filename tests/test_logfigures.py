"""Log figures (swingjax/flightdata/logfigures.py) against analytic references."""

import math

import numpy as np
import pytest

from swingjax.flightdata import logfigures


def _irregular_times(rate_hz, seconds, jitter_s, seed):
    rng = np.random.default_rng(seed)
    n = int(round(seconds * rate_hz))
    return np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n)


def test_accel_noise_recovers_band_and_broadband_rms_of_sine_plus_white_noise():
    """25 Hz, +-4 ms jitter. x: a 0.6 Hz sine (in band) + white noise; y: noise only; z: noise +
    a 2 Hz sine (out of band). White noise of variance s^2 sampled at fs has the one-sided PSD
    2 s^2 / fs, so its 0.3-1 Hz power is 2 s^2 0.7 / fs; a sine of amplitude A adds A^2 / 2."""
    fs, sigma, amp = 25.0, 0.3, 0.2
    t = _irregular_times(fs, 400.0, 0.004, seed=1)
    noise = np.random.default_rng(2).normal(0.0, sigma, (t.size, 3))
    acc = noise + np.stack([amp * np.sin(2 * np.pi * 0.6 * t), 0 * t, amp * np.sin(2 * np.pi * 2.0 * t)], axis=1)
    acc[:, 2] += -9.8
    r = logfigures.accel_noise(t, acc, band_hz=(0.3, 1.0))
    white_band = 2.0 * sigma ** 2 * 0.7 / fs
    expected_band = np.sqrt([amp ** 2 / 2 + white_band, white_band, white_band])
    np.testing.assert_allclose(r["band_rms_m_s2"], expected_band, rtol=0.08)
    expected_broad = np.sqrt([sigma ** 2 + amp ** 2 / 2, sigma ** 2, sigma ** 2 + amp ** 2 / 2])
    np.testing.assert_allclose(r["broadband_rms_m_s2"], expected_broad, rtol=0.03)
    assert r["fs_hz"] == pytest.approx(fs, rel=0.01)


def test_accel_noise_over_windows_ignores_what_lies_outside():
    fs = 25.0
    t = _irregular_times(fs, 300.0, 0.004, seed=3)
    acc = np.random.default_rng(4).normal(0.0, 0.1, (t.size, 3))
    acc[t > 150.0] += 5.0 * np.sin(2 * np.pi * 0.5 * t[t > 150.0])[:, None]  # a swing after 150 s
    quiet = logfigures.accel_noise(t, acc, windows=[(10.0, 70.0), (80.0, 140.0)])
    assert quiet["duration_s"] == pytest.approx(120.0, rel=0.02)
    np.testing.assert_allclose(quiet["band_rms_m_s2"], math.sqrt(2 * 0.01 * 0.7 / fs), rtol=0.12)
    np.testing.assert_allclose(quiet["broadband_rms_m_s2"], 0.1, rtol=0.05)


def test_attitude_tracking_recovers_a_first_order_lag():
    """Target: three sines (the largest on a Welch bin, 9 / 12.8 s = 0.703 Hz); attitude: their
    exact steady-state response through 1 / (1 + j w tau), sampled at 10 Hz with jitter."""
    tau = 0.15
    t = _irregular_times(10.0, 300.0, 0.005, seed=5)
    freqs, amps = np.array([0.4, 9 / 12.8, 1.1]), np.radians([0.8, 2.0, 0.5])
    h = 1.0 / (1.0 + 1j * 2 * np.pi * freqs * tau)
    des = sum(a * np.sin(2 * np.pi * f * t) for f, a in zip(freqs, amps))
    act = sum(a * abs(g) * np.sin(2 * np.pi * f * t + np.angle(g)) for f, a, g in zip(freqs, amps, h))
    r = logfigures.attitude_tracking(t, des, act)
    assert r["freq_hz"] == pytest.approx(freqs[1], abs=1e-3)
    assert r["gain"] == pytest.approx(abs(h[1]), rel=0.02)
    assert r["phase_deg"] == pytest.approx(math.degrees(np.angle(h[1])), abs=1.0)
    assert r["tau_s"] == pytest.approx(tau, rel=0.03)
    assert r["lag_s"] == pytest.approx(-np.angle(h[1]) / (2 * np.pi * freqs[1]), rel=0.03)
    assert r["coherence"] > 0.98
    rms_err = math.sqrt(sum((abs(1 - g) * a) ** 2 / 2 for a, g in zip(amps, h)))
    assert r["rms_error_rad"] == pytest.approx(rms_err, rel=0.02)


def test_attitude_tracking_coherence_says_when_it_means_nothing():
    t = _irregular_times(10.0, 300.0, 0.005, seed=6)
    rng = np.random.default_rng(7)
    r = logfigures.attitude_tracking(t, np.radians(2) * np.sin(2 * np.pi * 0.7 * t) + 0.001 * rng.normal(size=t.size),
                             0.02 * rng.normal(size=t.size))
    assert r["coherence"] < 0.2


def _flight(dt=0.1):
    """Ground 10 s; a 0.2 m hop for 4 s (payload still on the ground); climb to 1 m at 0.33 m/s;
    hover 60 s (throttle 0.45 +- a swing's wobble); descent at 0.33 m/s; ground."""
    t = np.arange(0.0, 110.0, dt)
    target = np.interp(t, [0, 10, 10.6, 14.6, 17, 77, 80, 110], [0, 0, 0.2, 0.2, 1.0, 1.0, 0.0, 0.0])
    thr = np.where((t > 10) & (t < 80), 0.45 + 0.03 * np.sin(2 * np.pi * 0.55 * t), 0.0)
    thr[(t > 10) & (t < 15)] = 0.38
    alt = target + 0.02 * np.sin(2 * np.pi * 0.55 * t) * (thr > 0)
    return t, thr, alt, target


def test_hover_segment_excludes_take_off_the_hop_and_landing():
    t, thr, alt, target = _flight()
    segs = logfigures.hover_segments(t, thr, alt, target)
    assert len(segs) == 1
    start, stop = segs[0]
    # The climb ends at 17 s (the first steady sample is one later), plus 2 s to settle; the
    # descent begins at 77 s, minus 1 s.
    assert start == pytest.approx(17.0 + 0.1 + logfigures.SETTLE_S, abs=0.11)
    assert stop == pytest.approx(77.0 - 0.1 - logfigures.END_TRIM_S, abs=0.11)
    assert logfigures.hover_throttle(t, thr, segs) == pytest.approx(0.45, abs=0.002)
    assert math.isnan(logfigures.hover_throttle(t, thr, []))  # no hover


def test_hover_segments_of_a_simulated_trace_without_ground():
    t = np.arange(0.0, 30.0, 0.01)
    segs = logfigures.hover_segments(t, 0.35 + 0 * t, 1.0 + 0 * t, 1.0 + 0 * t)
    assert segs == [(pytest.approx(logfigures.SETTLE_S), pytest.approx(t[-1] - logfigures.END_TRIM_S))]


def test_log_figures_of_a_written_log(tmp_path):
    import dataflash_writer
    from swingjax.flightdata.dataflash import read_dataflash

    t, thr, alt, target = _flight()
    t_imu = np.arange(0.0, 110.0, 0.04)
    acc = np.tile([0.0, 0.0, -9.8], (t_imu.size, 1)) + np.random.default_rng(8).normal(0, 0.2, (t_imu.size, 3))
    pitch_t = 2.0 * np.sin(2 * np.pi * 0.7 * t)
    records = dataflash_writer.by_time(dataflash_writer.parm_records({"ATC_INPUT_TC": 0.15, "MOT_THST_HOVER": 0.35}),
                        dataflash_writer.imu_records(t_imu, acc), dataflash_writer.ctun_records(t, thr, alt, target),
                        dataflash_writer.att_records(t, 0 * t, 0 * t, pitch_t, pitch_t))
    log = read_dataflash(dataflash_writer.write_log(tmp_path / "f.BIN", dataflash_writer.formats(), records), types=["IMU", "ATT", "CTUN"])
    g = logfigures.log_figures(log)
    assert g["rates"]["IMU_hz"] == pytest.approx(25.0) and g["rates"]["CTUN_hz"] == pytest.approx(10.0)
    assert g["hover_throttle"] == pytest.approx(0.45, abs=0.002) and len(g["hover_segments"]) == 1
    assert g["flown"] == {"ATC_INPUT_TC": 0.15, "MOT_THST_HOVER": 0.35}
    np.testing.assert_allclose(g["accel_noise"]["broadband_rms_m_s2"], 0.2, rtol=0.1)
    assert g["pitch_tracking"]["gain"] == pytest.approx(1.0, abs=1e-3) and g["pitch_tracking"]["rms_error_rad"] < 1e-6
