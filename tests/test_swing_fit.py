"""The swinging logs' figures (logfigures.swing_decays) and how swing_fit flies a log (numpy, no rollout)."""

import math

import numpy as np
import pytest

import dataflash_writer
from swingjax.flightdata import FlightDataError, logfigures, swing_fit


def _logged(t_end=80.0, hz=25.0, seed=0):
    """Irregular ~25 Hz samples, as the logs' IMU."""
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(0.8, 1.2, int(t_end * hz)) / hz)


def _pumped_then_free(t, tau, f, a0=1.5, release=30.0, seed=1):
    grow = np.clip(t / release, 0.0, 1.0) * a0
    env = np.where(t < release, grow, a0 * np.exp(-(t - release) / tau))
    return env * np.sin(2 * np.pi * f * t) + np.random.default_rng(seed).normal(0.0, 0.03, t.size)


@pytest.mark.parametrize("tau", [2.5, 4.0])
def test_a_free_decay_is_found_with_its_tau_and_frequency(tau):
    # Longer taus read short by the paper's method (its residual C comes from the window's last
    # 20 %, where a 6 s decay is still at 7 %): the same on logs and simulations, so not tested here.
    t = _logged()
    (d,) = logfigures.swing_decays(t, _pumped_then_free(t, tau, 0.54))
    assert d["tau_s"] == pytest.approx(tau, rel=0.12)
    assert d["freq_hz"] == pytest.approx(0.54, rel=0.03)
    assert 29.0 < d["start_s"] < 31.5 and d["amplitude_m_s2"] == pytest.approx(1.5, rel=0.15)


def test_a_kept_up_or_repumped_swing_is_not_a_decay():
    t = _logged()
    kept = 1.5 * np.sin(2 * np.pi * 0.54 * t)
    assert logfigures.swing_decays(t, kept) == []
    # let go, then pumped again 8 s later: the window is not a free decay
    x = _pumped_then_free(t, 3.0, 0.54) + np.where(t > 38.0, 1.4 * np.sin(2 * np.pi * 0.54 * t), 0.0)
    assert all(d["start_s"] > 38.0 for d in logfigures.swing_decays(t, x))
    assert logfigures.swing_decays(t, 0.3 * np.sin(2 * np.pi * 0.54 * t)) == []   # below DECAY_MIN_M_S2


def test_a_log_is_flown_with_its_cable_from_the_frequency_and_its_release_from_the_accelerometer():
    row = {"file": "s1.BIN", "settings": {"flight.pos_p": 5.0}, "freq_hz": 0.54, "amplitude_m_s2": 1.5}
    for hook in (0.0, 0.03):
        p = swing_fit.flight_config(row, {}, {"airframe.hook_below_cg_m": hook}, 0.378)
        cg_to_payload = 9.80665 / (2 * math.pi * 0.54) ** 2
        assert float(p.payload.cable_length_m) == pytest.approx(cg_to_payload - hook, rel=1e-6)
        theta = math.asin(1.4 * 1.5 / (0.378 * 9.80665))
        assert float(p.scenario.release_amp_m) == pytest.approx(cg_to_payload * math.sin(theta), rel=1e-6)
        assert float(p.flight.pos_p) == 5.0 and float(p.scenario.path) == 2.0


def test_logs_without_a_free_swing_are_refused(tmp_path):
    t_ctl = np.arange(0.0, 60.0, 0.1)
    target = np.interp(t_ctl, [0, 5, 7, 50, 52, 60], [0, 0, 1, 1, 0, 0])
    thr = np.where((t_ctl > 5) & (t_ctl < 52), 0.38, 0.0)
    t_imu = np.arange(0.0, 60.0, 0.04)
    acc = np.tile([0.0, 0.0, -9.8], (t_imu.size, 1)) + np.random.default_rng(3).normal(0, 0.05, (t_imu.size, 3))
    log = dataflash_writer.write_log(tmp_path / "hover.BIN", dataflash_writer.formats(), dataflash_writer.by_time(
        dataflash_writer.parm_records({"MOT_THST_EXPO": 0.0}), dataflash_writer.imu_records(t_imu, acc), dataflash_writer.ctun_records(t_ctl, thr, target, target),
        dataflash_writer.att_records(t_ctl, 0 * t_ctl, 0 * t_ctl, 0 * t_ctl, 0 * t_ctl)))
    with pytest.raises(FlightDataError, match="no log with a free decay"):
        swing_fit.real_swings([log])


@pytest.mark.slow
def test_round_trip_recovers_the_hook_from_logs_the_simulator_writes(tmp_path, monkeypatch):
    """Simulate a pumped swing with a known hook and a payload-off hover, log them as ArduCopter
    does (IMU 25 Hz, ATT and CTUN 10 Hz, PARM), fit: the known hook wins among three."""
    from swingjax.settings import airframe
    from swingjax.flightdata import as_flown, simulate
    from swingjax.settings import ardupilot
    base = airframe.settings("umemoto-pixhawk6c")
    parm = {"MOT_THST_EXPO": 0.0, "PSC_POSXY_P": 1.0, "PSC_VELXY_P": 2.0, "PSC_VELXY_D": 0.5, "LOIT_ACC_MAX": 50.0}
    settings, _ = ardupilot.sim_settings(parm, where="test")
    true = {"airframe.hook_below_cg_m": 0.02, "airframe.ixx_kgm2": 0.0063, "airframe.iyy_kgm2": 0.0063}
    row = {"file": "swing.BIN", "settings": settings, "freq_hz": 0.54, "amplitude_m_s2": 1.5}
    swing = swing_fit.flight_config(row, base, true, 0.378)
    hover = as_flown.hover_config({"file": "hover.BIN", "payload_on": False, "thst_expo": 0.0, "spin_min": 0.02,
                                   "spin_max": 0.95}, {**base, **settings, **true})
    traces = simulate.run([swing, hover], as_flown.DURATION_S)
    paths = []
    for name, tr in zip(("swing.BIN", "hover.BIN"), traces):
        t0 = 100.0
        t = tr["t_s"]
        imu, ctl = slice(3, None, 4), slice(9, None, 10)
        alt = -tr["vehicle_ned"][ctl, 2]
        deg = np.degrees
        paths.append(dataflash_writer.write_log(tmp_path / name, dataflash_writer.formats(), dataflash_writer.by_time(
            dataflash_writer.parm_records(parm, time_us=int(t0 * 1e6) - 100),
            dataflash_writer.imu_records(t0 + t[imu], tr["accel_frd"][imu]),
            dataflash_writer.ctun_records(t0 + t[ctl], tr["throttle"][ctl], alt, np.full_like(alt, 1.0)),
            dataflash_writer.att_records(t0 + t[ctl], deg(tr["att_target_euler_rad"][ctl, 0]), deg(tr["euler_rad"][ctl, 0]),
                          deg(tr["att_target_euler_rad"][ctl, 1]), deg(tr["euler_rad"][ctl, 1])))))
    monkeypatch.setattr(swing_fit, "HOOK_BELOW_CG_M", (0.0, 0.02, 0.05))
    monkeypatch.setattr(swing_fit, "INERTIA_KGM2", (0.0063,))
    fit = swing_fit.fit_swing(paths, base, 0.378)
    (real,) = fit["rows"]
    assert real["file"] == "swing.BIN" and real["decays"] >= 1
    assert fit["candidates"][fit["choice"]]["airframe.hook_below_cg_m"] == 0.02
    d = fit["distances"][:, :len(swing_fit.TARGETS)]
    assert np.sqrt(np.mean(d[fit["choice"]] ** 2)) < 0.5 * np.sort(np.sqrt(np.mean(d ** 2, axis=1)))[1]
