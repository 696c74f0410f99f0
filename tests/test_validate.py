"""Model vs flight: the simulated side reproduces a flight the model flew itself, and the report
says where figures part. One compile for the module (batches of two rollouts)."""

import math

import numpy as np
import pandas as pd
import pytest

import dataflash_writer
import mocap_writer
from swingjax.flightdata import as_flown, episodes, simulate, validate, validation_report

DT_RECORD = 1.0 / as_flown.MOCAP_HZ


def _figures_of(trace):
    """The 'flight' side of a simulated trace: decimated to the record rate like validate does."""
    k = slice(1, None, 2)
    release = float(trace["release_s"][-1])
    return release, episodes.swing_figures(trace["t_s"][k], trace["vehicle_mocap"][k],
                                           trace["payload_mocap"][k], release, 20.0)


@pytest.fixture(scope="module")
def own_flight():
    """A pump-and-release flight of the model itself, then validate's simulation of it."""
    flown = as_flown.episode_config({"file": "own", "release_s": 0.0, "cable_length_m": 0.70,
                                     "amplitude0_x_m": 0.5}, {}, 0.378)
    hover = as_flown.hover_config({"file": "own", "payload_on": False, "thst_expo": 0.0,
                                   "spin_min": 0.15, "spin_max": 0.95}, {})
    first = simulate.run([flight_with_vehicle_pump(flown), hover], as_flown.DURATION_S)
    release, real = _figures_of(first[0])
    row = {"file": "own", "release_s": release, "window_s": 20.0, **real}
    second = simulate.run([as_flown.episode_config(row, {}, 0.378), hover], as_flown.DURATION_S)
    return row, as_flown.simulated_episode(second[0], row), second[1]


def flight_with_vehicle_pump(config):
    from swingjax.sim.params import with_values
    return with_values(config, {"scenario.pump_force_n": 0.0})


@pytest.mark.slow
def test_the_model_validates_against_its_own_flight(own_flight):
    real, sim, _ = own_flight
    assert not sim["sim_diverged"] and "sim_note" not in sim
    # The simulated episode is set up from the flight's figures alone (cable length from the
    # marker distance, release amplitude, window), so the model must meet its own flight.
    assert real["cable_length_m"] == pytest.approx(0.70, abs=0.01)
    assert sim["sim_freq_x_hz"] == pytest.approx(real["freq_x_hz"], rel=0.02)
    assert sim["sim_amplitude0_x_m"] == pytest.approx(real["amplitude0_x_m"], rel=0.15)
    assert sim["sim_tau_s"] == pytest.approx(real["tau_s"], rel=0.15)
    assert sim["sim_pivot_ratio_x"] == pytest.approx(real["pivot_ratio_x"], rel=0.3)
    assert abs(sim["sim_pivot_phase_x_deg"] - real["pivot_phase_x_deg"]) < 20.0
    # The overlay trace: (t - release, d_rel,x, vehicle x), starting before the release.
    tr = sim["sim_trace"]
    assert tr.shape[0] == 3 and tr[0, 0] < 0.0 < tr[0, -1]


@pytest.mark.slow
def test_simulated_hover_figures_are_sampled_as_the_logs_are(own_flight):
    *_, hover = own_flight
    figs = as_flown.simulated_hover(hover)
    assert not figs["sim_diverged"]
    # Hover throttle of a 1.4 kg vehicle (1 g payload) with MOT_THST_EXPO 0: the model's own
    # hover point, T = m g, through its rotor curve (flight.hover_throttle).
    from swingjax.sim import flight
    from swingjax.sim.params import SimParams, with_values
    p = with_values(SimParams(), {"flight.thst_expo": 0.0, "payload.mass_kg": as_flown.PAYLOAD_OFF_KG})
    assert figs["sim_hover_throttle"] == pytest.approx(float(flight.hover_throttle(p.airframe, p.payload, p.flight)),
                                                       rel=0.02)
    for ax in "xyz":
        assert 0.0 < figs[f"sim_band_rms_{ax}"] < figs[f"sim_broadband_rms_{ax}"]


def _summary_inputs():
    ep = pd.DataFrame([{"gains": "default", "file": "a.csv", "release_s": 10.0, "window_s": 20.0,
                        "marker_distance_m": 1.0, "sim_diverged": False, "freq_x_hz": 0.47, "sim_freq_x_hz": 0.52,
                        "tau_s": 6.0, "sim_tau_s": 3.0, "pivot_phase_x_deg": -25.0, "sim_pivot_phase_x_deg": -120.0,
                        **{k: 1.0 for k, _ in validate.EPISODE_FIGURES if k not in ("freq_x_hz", "tau_s", "pivot_phase_x_deg")},
                        **{f"sim_{k}": 1.0 for k, _ in validate.EPISODE_FIGURES if k not in ("freq_x_hz", "tau_s", "pivot_phase_x_deg")}},
                       {"gains": "flown", "file": "a.csv", "release_s": 10.0, "window_s": 20.0,
                        "marker_distance_m": 1.0, "sim_diverged": True, "freq_x_hz": 0.47, "tau_s": 6.0}])
    lg = pd.DataFrame([{"gains": "default", "file": "l.BIN", "state": "payload off", "sim_diverged": False,
                        "hover_throttle": 0.378, "sim_hover_throttle": 0.434}])
    return ep, lg


def test_summary_compares_medians_and_counts_failed_rollouts():
    s = validate.summary(*_summary_inputs())
    row = lambda g, f: s[(s["gains"] == g) & (s["figure"] == f)].iloc[0]
    assert row("default", "freq_x_hz")["sim_vs_real"] == pytest.approx(0.52 / 0.47)
    assert row("default", "pivot_phase_x_deg")["sim_vs_real"] == pytest.approx(-95.0)
    assert row("default", "hover_throttle")["sim_vs_real"] == pytest.approx(0.434 / 0.378)
    # The flown rollout diverged: counted, and no model figure comes from it.
    assert row("flown", "tau_s")["sim_failed"] == 1 and row("flown", "tau_s")["sim_n"] == 0
    assert math.isnan(row("flown", "tau_s")["sim_vs_real"])


def test_gaps_list_what_is_outside_the_bands_largest_first():
    s = validate.summary(*_summary_inputs())
    g = validation_report.gaps(s, "default")
    assert len(g) == 2            # tau x0.5 and the pivot phase 95 deg off; 0.52/0.47 and 0.434/0.378 are inside
    assert "pivot_phase_x_deg" in g[0] and "tau_s" in g[1]
    text = validation_report.render({"episodes": _summary_inputs()[0], "logs": _summary_inputs()[1],
                                     "summary": s, "files": [{"file": "a.csv", "episodes": 1, "measured": 1, "note": ""}],
                                     "gain_sets": {"default": {}, "flown": {"flight.pos_p": 5.0}},
                                     "params_log": "x.BIN", "param_notes": ["X = 1: not represented"]},
                                    "swingjax validate a.csv", 1.0)
    assert "**gap**" in text and "X = 1: not represented" in text and "| payload off | hover_throttle |" in text


@pytest.mark.slow
def test_validate_end_to_end_on_written_files(tmp_path, own_flight):
    flight = mocap_writer.Flight(length_m=0.75, freq_hz=0.55, tau_s=3.0, a0_m=0.5, releases_s=(20.0,), landing_s=50.0,
                      duration_s=56.0)
    t, veh, pay = mocap_writer.sample(flight)
    csv = tmp_path / "record_test.csv"
    mocap_writer.write(csv, mocap_writer.rows(t, veh, pay))
    t_ctl = np.arange(0.0, 60.0, 0.1)
    target = np.interp(t_ctl, [0, 5, 7, 50, 52, 60], [0, 0, 1, 1, 0, 0])
    thr = np.where((t_ctl > 5) & (t_ctl < 52), 0.38, 0.0)
    t_imu = np.arange(0.0, 60.0, 0.04)
    acc = np.tile([0.0, 0.0, -9.8], (t_imu.size, 1)) + np.random.default_rng(3).normal(0, 0.05, (t_imu.size, 3))
    att = 0.5 * np.sin(2 * np.pi * 0.6 * t_ctl)
    log = dataflash_writer.write_log(tmp_path / "log.BIN", dataflash_writer.formats(), dataflash_writer.by_time(
        dataflash_writer.parm_records({"MOT_THST_EXPO": 0.0}), dataflash_writer.imu_records(t_imu, acc), dataflash_writer.ctun_records(t_ctl, thr, target, target),
        dataflash_writer.att_records(t_ctl, 0 * att, 0 * att, att, att)))
    result = validate.run([csv], [log])
    (ep,) = result["episodes"].to_dict("records")
    assert ep["freq_x_hz"] == pytest.approx(0.55, rel=0.01) and np.isfinite(ep["sim_freq_x_hz"])
    (lg,) = result["logs"].to_dict("records")
    assert lg["state"] == "payload off" and lg["sim_hover_throttle"] > 0.0
    written = validation_report.write(result, tmp_path / "out", "swingjax validate test", 1.0)
    assert {p.name for p in written} == set(validation_report.FILES)
    assert "## default gains" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.parametrize("args, needle", [
    (["missing.csv"], "missing.csv"),
    (["notes.txt"], "notes.txt"),
    (["record.csv", "--mass", "0"], "--mass"),
    (["record.csv", "--params-from", "gone.BIN"], "gone.BIN"),
    (["record.csv", "--out", "taken"], "--force"),
])
def test_cli_validate_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "record.csv").write_text(mocap_writer.HEADER + "\n")
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "report.md").write_text("an earlier report")
    cli = Path(__file__).resolve().parents[1] / "cli.py"
    r = subprocess.run([sys.executable, str(cli), "validate", *args], capture_output=True, text=True,
                       cwd=tmp_path, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("swingjax: error:")
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert (tmp_path / "taken" / "report.md").read_text() == "an earlier report"
