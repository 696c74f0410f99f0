"""Observer replay on a small synthetic DataFlash log (swingjax/flightdata/replay.py, `swingjax replay`)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dataflash_writer
from swingjax.sim.params import ParamError
from swingjax.flightdata import FlightDataError, dataflash
from swingjax.flightdata import replay

ROOT = Path(__file__).resolve().parents[1]
SWING_HZ = 0.5          # away from W_INIT (0.6 Hz), inside the clamp (0.35-0.91 Hz)
SWING_N = 2.0           # force amplitude on body x when the pump stops at 10 s
SWING_TAU_S = 100.0
RLS_W = 3.581           # rad/s in the MSG lines, as the older observer logged (0.57 Hz)


def write_swing_log(path, seconds=80.0, seed=0):
    """Ground to 5 s, climb to 1 m by 7 s, hover with a decaying swing on body x from 10 s,
    descent from 75 s. IMU at 25 Hz (+-4 ms), CTUN at 10 Hz, the older observer's MSG lines."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 25)
    t_imu = np.arange(n) / 25.0 + rng.uniform(-0.004, 0.004, n)
    after = np.clip(t_imu - 10.0, 0.0, None)
    force_x = np.where(t_imu > 10.0, SWING_N * np.exp(-after / SWING_TAU_S) * np.sin(2 * np.pi * SWING_HZ * after), 0.0)
    acc = np.stack([force_x / replay.FORK_MASS_KG, 0 * t_imu, -9.8 + 0 * t_imu], axis=1) + rng.normal(0, 0.1, (n, 3))
    t_ctl = np.arange(0.0, seconds, 0.1)
    target = np.interp(t_ctl, [0, 5, 7, 75, 77, seconds], [0, 0, 1, 1, 0, 0])
    thr = np.where((t_ctl > 5) & (t_ctl < 77), 0.45, 0.0)
    t_msg = np.arange(1.0, seconds, 1.0)
    records = dataflash_writer.by_time(dataflash_writer.parm_records({"ATC_INPUT_TC": 0.15}), dataflash_writer.imu_records(t_imu, acc),
                        dataflash_writer.ctun_records(t_ctl, thr, target, target),
                        dataflash_writer.msg_records(t_msg, [f"RLS[0]: t={t:.2f}s \u03c9={RLS_W:.3f} sin=0.1 cos=0.2" for t in t_msg]))
    return dataflash_writer.write_log(path, dataflash_writer.formats(), records), t_imu, acc


@pytest.fixture(scope="module")
def swing(tmp_path_factory):
    """One replay (one compile) for the module's tests."""
    path, t_imu, acc = write_swing_log(tmp_path_factory.mktemp("replay") / "swing.BIN")
    return path, t_imu, acc, replay.replay_file(path)


def test_replay_converges_to_the_fft_peak_of_a_decaying_swing(swing):
    figs = swing[3]["figures"]
    x, y = figs["axes"]
    assert figs["rate_hz"] == pytest.approx(25.0, rel=0.01)
    assert x["fft_peak_hz"] == pytest.approx(SWING_HZ, rel=0.01)
    assert x["converged"] and x["convergence_s"] < 40.0
    assert abs(x["final_err_pct"]) < 2.0
    # The estimated amplitude follows the force amplitude left at the window's end.
    end = figs["window"][1] - 10.0
    assert x["amplitude_final_n"] == pytest.approx(SWING_N * math.exp(-end / SWING_TAU_S), rel=0.25)
    assert y["band_rms_n"] < 0.2 * x["band_rms_n"]  # no swing on y
    assert figs["rls"] == {"n": 79, "fixed": True, "median_hz": pytest.approx(RLS_W / (2 * math.pi))}
    assert figs["table"][0]["t_s"] == 0.0 and figs["table"][0]["freq_x_hz"] == pytest.approx(0.6, abs=1e-3)


def test_replay_input_is_the_forks_disturbance_force(swing):
    """Horizontal: m_Q f_IMU; vertical: m_Q f_z + (6.3157 u - 0.9995) g (the fork's thrust model)."""
    path, t_imu, acc, _ = swing
    t_imu = np.round(t_imu * 1e6) * 1e-6  # as logged (TimeUS)
    inp = replay.log_inputs(dataflash.read_dataflash(path, types=["IMU", "CTUN"]))
    t = inp["t_s"]
    np.testing.assert_allclose(np.diff(t), np.median(np.diff(t_imu)), rtol=1e-9)
    fx = replay.FORK_MASS_KG * np.interp(t, t_imu, acc[:, 0])
    np.testing.assert_allclose(inp["force_n"][:, 0], fx, atol=1e-4)
    hover = (t > 10) & (t < 70)
    fz = replay.FORK_MASS_KG * np.interp(t, t_imu, acc[:, 2]) + (6.3157 * 0.45 - 0.9995) * 9.7985
    np.testing.assert_allclose(inp["force_n"][hover, 2], fz[hover], atol=1e-3)


def test_fork_constants_are_the_exported_ones():
    from swingjax.vehicle import parameters
    assert (replay.FORK_MASS_KG, replay.FORK_THRUST_SCALE_KG, replay.FORK_THRUST_OFFSET_KG) == \
        (parameters.FORK_MASS_KG, parameters.FORK_THRUST_SCALE_KG, parameters.FORK_THRUST_OFFSET_KG)


def test_observer_settings_names_units_and_refusals():
    s = replay.observer_settings(["q_w=0.002", "observer.r_meas=4.6", "w_init=0.5", "rmeas=5"])
    assert s == {"observer.q_w": 0.002, "observer.r_meas": 5.0, "observer.w_init_rad_s": pytest.approx(math.pi)}
    for text, needle in (("bogus=1", "unknown observer setting"), ("kc=0.3", "not an observer setting"),
                         ("dt_s=0.01", "set by replay"), ("q_w=-1", "--set q_w=-1"), ("q_w", "NAME=VALUE"),
                         ("q_w=x", "not a number")):
        with pytest.raises(ParamError, match=needle):
            replay.observer_settings([text])


def test_replay_of_a_log_without_hover_says_so(tmp_path):
    t = np.arange(0, 20, 0.04)
    imu = dataflash_writer.imu_records(t, np.tile([0.0, 0.0, -9.8], (t.size, 1)))
    records = dataflash_writer.by_time(imu, dataflash_writer.ctun_records(t[::3], 0 * t[::3], 0 * t[::3], 0 * t[::3]))
    out = replay.replay_file(dataflash_writer.write_log(tmp_path / "ground.BIN", dataflash_writer.formats(), records))
    assert out["figures"]["window"] is None and "no airborne hover" in replay.format_replay(out["figures"])
    with pytest.raises(FlightDataError, match="no CTUN"):
        replay.replay_file(dataflash_writer.write_log(tmp_path / "imu_only.BIN", dataflash_writer.formats(), imu))


@pytest.mark.slow
def test_cli_replay_success_and_bad_input(tmp_path):
    path = write_swing_log(tmp_path / "swing.BIN", seconds=60.0)[0]
    png = tmp_path / "replay.png"
    r = subprocess.run([sys.executable, str(ROOT / "cli.py"), "replay", str(path), "--json", "--plot", str(png)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    figs = json.loads(r.stdout)
    assert figs["axes"][0]["converged"] and png.stat().st_size > 10_000
    bad = tmp_path / "cut.BIN"
    bad.write_bytes(path.read_bytes()[:300])
    for args, needle in (([str(bad)], "cut.BIN"), ([str(path), "--set", "bogus=1"], "bogus")):
        r = subprocess.run([sys.executable, str(ROOT / "cli.py"), "replay", *args], capture_output=True,
                           text=True, timeout=120, cwd=ROOT)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
        assert "Traceback" not in r.stderr and r.stdout == ""
