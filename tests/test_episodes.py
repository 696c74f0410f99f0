"""Swing episodes and figures on synthetic records with a known swing (tests/mocap_writer.py):
the finder (two pump-and-decay cycles; none without a hanging payload or without a pump), the
figures against the known frequency, decay, amplitude and pivot motion, and `swingjax episodes`."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mocap_writer
from swingjax.analysis import metrics
from swingjax.flightdata import episodes
from swingjax.flightdata.mocap import read_mocap
from swingjax.sim.params import GRAVITY_M_S2

ROOT = Path(__file__).resolve().parents[1]
FLIGHT = mocap_writer.Flight()          # 1 m, 0.5 Hz, tau 3 s, A0 0.6 m, vehicle 0.12 at -30 deg, releases 20, 50 s
NOISE_M = 3e-4                # OptiTrack marker noise is ~0.1-0.3 mm


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    t, veh, pay = mocap_writer.sample(FLIGHT, noise_m=NOISE_M)
    path = tmp_path_factory.mktemp("mocap") / "swing.csv"
    mocap_writer.write(path, mocap_writer.rows(t, veh, pay, jitter_ns=5_000_000, second_delay_ns=12_000_000))
    return read_mocap(path)


@pytest.fixture(scope="module")
def analysed(record):
    return episodes.analyse(record)


def test_hover_is_found_between_climb_and_descent(record):
    (hv,) = episodes.hover_segments(record)
    assert hv.hanging
    assert FLIGHT.takeoff_s < hv.start_s < FLIGHT.takeoff_s + 3.0
    assert FLIGHT.landing_s < hv.end_s < FLIGHT.landing_s + 3.0
    assert hv.height_m == pytest.approx(FLIGHT.hover_y_m - mocap_writer.GROUND_Y_M, abs=0.01)
    assert hv.marker_distance_m == pytest.approx(FLIGHT.length_m, abs=0.005)


def test_two_pump_and_decay_cycles(analysed):
    eps = analysed["episodes"]
    assert [round(e["release_s"]) for e in eps] == [round(r) for r in FLIGHT.releases_s]
    period = 1.0 / FLIGHT.freq_hz
    for e, tr in zip(eps, FLIGHT.releases_s):
        assert abs(e["release_s"] - tr) < 0.1 * period          # the crest at the release
        assert e["window_s"] == pytest.approx(episodes.WINDOW_S, abs=0.05)
        assert tr - FLIGHT.pump_s - period < e["pump_start_s"] < tr - 0.5 * FLIGHT.pump_s
    # The first decay ends where the second pump starts.
    assert eps[0]["end_s"] == pytest.approx(eps[1]["pump_start_s"])
    assert analysed["note"] == ""


def test_figures_match_the_known_swing(record, analysed):
    ep = analysed["episodes"][0]
    assert ep["marker_distance_m"] == pytest.approx(FLIGHT.length_m, abs=0.003)
    assert ep["cable_length_m"] == pytest.approx(FLIGHT.length_m - episodes.HOOK_BELOW_CG_M, abs=0.003)
    assert ep["freq_x_hz"] == pytest.approx(FLIGHT.freq_hz, rel=0.01)
    assert ep["freq_z_hz"] == pytest.approx(FLIGHT.freq_hz, rel=0.01)
    assert ep["amplitude0_x_m"] == pytest.approx(FLIGHT.a0_m, abs=0.005)
    assert ep["amplitude0_x_deg"] == pytest.approx(np.degrees(np.arcsin(FLIGHT.a0_m / FLIGHT.length_m)), abs=0.5)
    assert ep["amplitude0_m"] == pytest.approx(FLIGHT.a0_m, abs=0.01)   # z is a quarter period behind
    # tau: decay_fit itself on the same 20 s of d_rel,x, and near the true 3 s (a 20 s window
    # is 6.7 tau: the paper's C bias is a few per cent there).
    i0 = int(round(ep["release_s"] * record.rate_hz))
    n = int(round(episodes.WINDOW_S * record.rate_hz))
    dx = record.payload[:, 0] - record.vehicle[:, 0]
    own = metrics.decay_fit(dx[i0:i0 + n], 1.0 / record.rate_hz, 0, n)
    assert ep["tau_s"] == pytest.approx(float(own["tau_s"]), rel=1e-4)
    assert ep["tau_r2"] == pytest.approx(float(own["r2"]), abs=1e-4)
    assert ep["tau_s"] == pytest.approx(FLIGHT.tau_s, rel=0.1)
    assert ep["tau_mag_s"] == pytest.approx(FLIGHT.tau_s, rel=0.1)
    # Pivot: the vehicle moves `ratio` of d_rel,x at `phase_deg` (d_rel = payload - vehicle).
    assert ep["pivot_ratio_x"] == pytest.approx(FLIGHT.ratio, rel=0.03)
    assert ep["pivot_phase_x_deg"] == pytest.approx(FLIGHT.phase_deg, abs=2.0)
    assert ep["pivot_ratio_z"] == pytest.approx(FLIGHT.ratio, rel=0.1)
    assert ep["pivot_phase_z_deg"] == pytest.approx(FLIGHT.phase_deg, abs=6.0)
    # Residual: the swing left in the window's final 20 % (A0 e^(-16/3) ~ 3 mm plus noise).
    t_tail = ep["release_s"] + np.arange(int(0.8 * n), n) / record.rate_hz
    a_tail, _ = FLIGHT.amplitude(t_tail)
    assert ep["residual_rms_m"] == pytest.approx(np.sqrt(np.mean(a_tail ** 2 * (1 + FLIGHT.z_share ** 2) / 2)),
                                                 abs=2e-3)
    assert ep["valid_fraction"] == 1.0 and ep["dropout_s"] == 0.0


def test_pivot_energy_against_exact_derivatives():
    # The pivot's damping computed from the analytic positions' own derivatives (h = 1 ms) over
    # the same samples: the 50 Hz Savitzky-Golay derivatives of noisy markers must agree. The
    # window starts 1 s after the release (mid-swing, as a simulated release may), away from
    # the synthetic envelope's kink at the release, where the vehicle's velocity jumps.
    t, veh, pay = mocap_writer.sample(FLIGHT, noise_m=NOISE_M)
    start = FLIGHT.releases_s[0] + 1.0
    figs = episodes.swing_figures(t, veh, pay, start, episodes.WINDOW_S)
    i0 = int(round(start * mocap_writer.RATE_HZ))
    tw = t[i0:i0 + int(round(episodes.WINDOW_S * mocap_writer.RATE_HZ))]
    r_dot, a_veh, r = FLIGHT.derivatives(tw)
    power = -np.sum(a_veh * r_dot, axis=1)
    energy = 0.5 * np.sum(r_dot ** 2, axis=1) + GRAVITY_M_S2 * (FLIGHT.length_m + r[:, 1])
    exact = -power.sum() / (2 * energy.sum())
    assert exact > 0.05                          # phase -30 deg: the vehicle takes energy out
    assert figs["pivot_damping_1_s"] == pytest.approx(exact, rel=0.03)
    share = power[1:-1].sum() / np.sum(energy[2:] - energy[:-2]) * 2 * (tw[1] - tw[0])
    assert figs["pivot_share"] == pytest.approx(share, rel=0.04)
    # Released mid-swing: the same swing, so the same frequency and pivot figures.
    assert figs["freq_x_hz"] == pytest.approx(FLIGHT.freq_hz, rel=0.01)
    assert figs["pivot_ratio_x"] == pytest.approx(FLIGHT.ratio, rel=0.03)


def test_free_vehicle_is_in_anti_phase(tmp_path):
    # Momentum conservation: x_vehicle = -m_L / (m_Q + m_L) d_rel,x, phase 180 deg.
    mu = 0.378 / (1.4 + 0.378)
    fl = mocap_writer.Flight(ratio=mu, phase_deg=180.0, releases_s=(20.0,), landing_s=44.0, duration_s=50.0)
    t, veh, pay = mocap_writer.sample(fl, noise_m=NOISE_M)
    figs = episodes.swing_figures(t, veh, pay, 20.0, episodes.WINDOW_S)
    assert figs["pivot_ratio_x"] == pytest.approx(mu, rel=0.02)
    assert abs(abs(figs["pivot_phase_x_deg"]) - 180.0) < 2.0


def test_dropouts_are_masked_not_filled(tmp_path):
    # Held payload frames in the decay window: the figures leave them out (valid mask), and
    # the same held values passed as measurements would bias the fit.
    t, veh, pay = mocap_writer.sample(FLIGHT, noise_m=NOISE_M)
    held = (t > 22.0) & (t < 22.6)
    pay_held = pay.copy()
    pay_held[held] = pay[np.flatnonzero(held)[0] - 1]
    valid = ~held
    clean = episodes.swing_figures(t, veh, pay, 20.0)
    masked = episodes.swing_figures(t, veh, pay_held, 20.0, valid=valid)
    assert masked["dropout_s"] == pytest.approx(held.sum() / mocap_writer.RATE_HZ)
    assert masked["freq_x_hz"] == pytest.approx(clean["freq_x_hz"], rel=0.01)
    assert masked["pivot_ratio_x"] == pytest.approx(clean["pivot_ratio_x"], rel=0.03)
    assert masked["tau_s"] == pytest.approx(FLIGHT.tau_s, rel=0.15)
    nan_pay = np.where(valid[:, None], pay, np.nan)
    assert episodes.swing_figures(t, veh, nan_pay, 20.0)["tau_s"] == pytest.approx(masked["tau_s"], rel=1e-5)


def _record(tmp_path, flight, name):
    t, veh, pay = mocap_writer.sample(flight, noise_m=NOISE_M)
    path = tmp_path / name
    mocap_writer.write(path, mocap_writer.rows(t, veh, pay))
    return read_mocap(path)


def test_no_episode_when_the_payload_does_not_hang(tmp_path):
    # Like record_20260531_161735: the payload lies on the floor while the vehicle moves.
    res = episodes.analyse(_record(tmp_path, mocap_writer.Flight(hanging=False), "floor.csv"))
    assert res["episodes"] == [] and "does not hang" in res["note"]


def test_no_episode_without_a_pump(tmp_path):
    # A hanging payload that never swings beyond a few degrees (steps, no pump).
    fl = mocap_writer.Flight(a0_m=0.08, pump_a_m=0.05)
    res = episodes.analyse(_record(tmp_path, fl, "small.csv"))
    assert res["episodes"] == [] and "no pumped swing" in res["note"]


def test_summary_by_cable_length():
    rows = [dict(file="a", marker_distance_m=1.00, cable_length_m=0.95, window_s=20.0, tau_s=5.0),
            dict(file="b", marker_distance_m=1.01, cable_length_m=0.96, window_s=20.0, tau_s=np.inf),
            dict(file="b", marker_distance_m=1.00, cable_length_m=0.95, window_s=20.0, tau_s=7.0),
            dict(file="c", marker_distance_m=0.256, cable_length_m=0.206, window_s=12.0, tau_s=2.0)]
    out = episodes.summary_by_length(rows)
    assert [g["episodes"] for g in out] == [1, 3]
    short, long_ = out
    assert short["all_shortened"] and short["tau_s"]["median"] == 2.0
    assert long_["files"] == 2 and long_["tau_s"]["median"] == 7.0       # inf counts in the median
    assert long_["tau_s"]["max"] == 7.0 and long_["tau_s"]["not_finite"] == 1


def swingjax(*args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.slow
def test_cli_episodes_json_and_plot(record, tmp_path):
    out = tmp_path / "plots"
    r = swingjax("episodes", str(record.path), "--json", "--plot", str(out))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    (f,) = doc["files"]
    assert len(f["episodes"]) == 2
    assert f["episodes"][0]["freq_x_hz"] == pytest.approx(FLIGHT.freq_hz, rel=0.01)
    assert doc["summary"][0]["episodes"] == 2
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 2 and all(p.stat().st_size > 10_000 for p in pngs)
    again = swingjax("episodes", str(record.path), "--plot", str(out))
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize("name, text", [("missing.csv", None), ("empty.csv", ""),
                                        ("bad.csv", "a,b\n1,2\n")])
def test_cli_episodes_bad_input_is_one_line_exit_2(tmp_path, name, text):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    needle = name
    r = swingjax("episodes", str(path))
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("swingjax: error:")
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_cli_episodes_bad_window(record):
    r = swingjax("episodes", str(record.path), "--window", "1")
    assert r.returncode == 2 and "--window" in r.stderr and "Traceback" not in r.stderr
