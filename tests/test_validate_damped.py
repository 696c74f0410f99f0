"""The damped records flown as flown (swingjax/flightdata/damped.py): each record's k_c and the
observer preset in its configurations, the batches, the summary and report against k_c, and
`swingjax validate`'s refusals before any compile. One slow test flies a synthetic record."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mocap_writer
from swingjax.flightdata import FlightDataError, damped, validate, validation_report

ROOT = Path(__file__).resolve().parents[1]


def _row(kc=0.2, date="2026-01-14", file="record_a.csv", freq=0.50, **kw):
    return {"file": file, "release_s": 20.0, "window_s": 20.0, "marker_distance_m": 1.023,
            "amplitude0_x_m": 0.45, "kc": kc, "date": date, "freq_x_hz": freq, **kw}


def test_presets_resolve_the_records_swing_frequency():
    rows = [_row(freq=0.49), _row(freq=0.51, file="b.csv"), _row(date="2026-01-13", freq=0.50, file="c.csv")]
    assert damped.swing_frequency(rows) == {"2026-01-13": 0.50, "2026-01-14": pytest.approx(0.50)}
    ekf = damped.model_settings(damped.Setup(observer="ekf-frozen"), 0.489)
    assert ekf["observer.w_init_rad_s"] == pytest.approx(2 * np.pi * 0.489)
    assert ekf["observer.freq_online"] == 0.0 and ekf["observer.kind"] == 0.0 and ekf["flight.corr_mode"] == 1.0
    rls = damped.model_settings(damped.Setup(observer="rls-swing", settings={"observer.rls_lambda": 0.98}), 0.489)
    assert rls["observer.rls_freq_hz"] == 0.489 and rls["observer.rls_lambda"] == 0.98     # explicit wins
    assert damped.model_settings(damped.Setup(), 0.489)["observer.rls_freq_hz"] == 0.6      # as flown


def test_every_record_mass_and_seed_is_one_configuration():
    setup = damped.Setup(masses_kg=(0.378, 0.25), seeds=3)
    jobs = damped.configs([_row(kc=0.2), _row(kc=0.0, file="b.csv")], {}, setup)
    assert len(jobs) == 2 * 2 * 3
    job, p = jobs[0]
    assert job["mass_kg"] == 0.378 and job["seed"] == 0
    assert float(p.damper.kc) == pytest.approx(0.2) and float(p.scenario.control_on_s) == 0.0
    assert float(p.observer.kind) == 1.0 and float(p.observer.rls_freq_hz) == pytest.approx(0.6)
    assert float(p.flight.corr_mode) == 1.0 and float(p.damper.fade_th_n) == 0.0
    assert float(p.scenario.release_amp_m) == pytest.approx(0.45) and float(p.scenario.path) == 2.0
    assert float(jobs[3][1].payload.mass_kg) == pytest.approx(0.25)
    assert float(jobs[-1][1].damper.kc) == 0.0


@pytest.mark.parametrize("setup, needle", [
    (damped.Setup(observer="kalman"), "observer preset 'kalman'"),
    (damped.Setup(seeds=0), "seeds"),
    (damped.Setup(masses_kg=()), "no payload mass"),
])
def test_a_bad_setup_is_refused(setup, needle):
    with pytest.raises(FlightDataError, match=needle):
        setup.check()


def test_a_setting_out_of_range_is_refused_naming_the_record():
    with pytest.raises(FlightDataError, match="record_a.csv"):
        damped.configs([_row()], {}, damped.Setup(settings={"observer.rls_lambda": 2.0}))


def _fake_flown():
    """Two records at k_c 0.2 (one refused by its fit), two seeds each, one diverged."""
    rows = []
    for f, tau, note in (("a.csv", 2.0, ""), ("b.csv", float("nan"), "too few cycles")):
        for seed, (sim_tau, div) in enumerate(((6.0, False), (float("inf"), False) if f == "a.csv" else (5.0, True))):
            rows.append({**_row(file=f), "tau_cyc_x_s": tau, "tau_cyc_x_note": note, "tau_cyc_x_lo_s": 1.5,
                         "tau_cyc_x_hi_s": 3.0, "cycles_fit_x": 1.0, "tau_s": 2.1, "mass_kg": 0.378, "seed": seed,
                         "sim_tau_cyc_x_s": sim_tau, "sim_diverged": div, "pivot_phase_x_deg": -100.0,
                         "sim_pivot_phase_x_deg": 170.0})
    return pd.DataFrame(rows)


def test_summary_counts_refusals_and_divergence():
    s = damped.summary(_fake_flown())
    t = s[s["figure"] == "tau_cyc_x_s"].iloc[0]
    assert t["files"] == 2 and t["real_median"] == 2.0 and t["real_refused"] == 1
    assert t["sim_failed"] == 1 and t["sim_n"] == 3 and t["sim_not_finite"] == 1
    assert t["sim_median"] == 6.0 and t["sim_vs_real"] == 3.0
    ph = s[s["figure"] == "pivot_phase_x_deg"].iloc[0]
    assert ph["sim_vs_real"] == pytest.approx(-90.0)           # wrapped: 170 - (-100) = 270 -> -90


def test_report_has_the_tau_against_kc_table():
    dm = _fake_flown()
    result = {"episodes": pd.DataFrame(), "logs": pd.DataFrame(), "summary": pd.DataFrame(), "files": [],
              "gain_sets": {"profile": {}}, "airframe": "x", "params_log": None, "param_notes": [],
              "damped": dm, "damped_summary": damped.summary(dm), "damped_setup": damped.Setup(),
              "damped_real": dm.drop_duplicates("file").to_dict("records"), "damped_freq_hz": {"2026-01-14": 0.5}}
    text = validation_report.render(result, "swingjax validate X", 1.0)
    assert "## Damper on" in text and "### tau against k_c (nominal 0.378 kg)" in text
    assert "| 2026-01-14 | 0.20 | 2 | 2.00 (1 refused) | 6.00" in text
    assert "## default gains" not in text and "## profile gains" not in text    # no passive part
    assert "2026-01-14 k_c 0.20: 2.00" in validation_report.damped_lines(result)


def swingjax(*args, timeout=120):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("args, needle", [
    (["--observer", "kalman"], "--observer kalman"),
    (["--mass-sweep", "0.25,abc"], "--mass-sweep"),
    (["--mass-sweep", "0.25,900"], "--mass-sweep 900 kg"),
    (["--seeds", "0"], "--seeds 0"),
    (["--set", "observer.rls_lambda"], "expected NAME=VALUE"),
])
def test_cli_refuses_bad_damped_options_in_one_line(tmp_path, args, needle):
    t, veh, pay = mocap_writer.sample(mocap_writer.Flight(duration_s=10.0, takeoff_s=-10.0, landing_s=100.0,
                                                          releases_s=(3.0,)))
    mocap_writer.write(tmp_path / "record_a.csv", mocap_writer.rows_frame_index(veh, pay, markers_after=(150,)))
    r = swingjax("validate", str(tmp_path / "record_a.csv"), "--out", str(tmp_path / "out"), *args)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "out" / "report.md").exists()


@pytest.mark.slow
def test_a_damped_record_is_flown_with_its_gain(tmp_path):
    # A synthetic 01-14 record at k_c 0.1, flown by validate.run with one seed (one compile).
    fl = mocap_writer.Flight(duration_s=40.0, releases_s=(12.0,), pump_s=10.0, takeoff_s=-10.0, landing_s=100.0,
                             tau_s=4.0, a0_m=0.5, freq_hz=0.49)
    t, veh, pay = mocap_writer.sample(fl, noise_m=3e-4)
    mocap_writer.write(tmp_path / "record_a.csv", mocap_writer.rows_frame_index(veh, pay, markers_after=(600,)))
    mocap_writer.write_manifest(tmp_path, {"record_a.csv": ("2026-01-14", "0.10")})
    res = validate.run([tmp_path / "record_a.csv"], [], damped_setup=damped.Setup(seeds=1, batch=1))
    assert len(res["episodes"]) == 0                     # damped records are not passive episodes
    (row,) = res["damped"].to_dict("records")
    assert row["kc"] == 0.1 and row["observer"] == "rls" and not row["sim_diverged"]
    assert row["sim_max_tilt_deg"] > 0.5                 # the damper acted
    for k in ("sim_tau_cyc_x_s", "sim_freq_x_hz", "sim_pivot_ratio_fit_x", "sim_tau_cyc_x_note"):
        assert k in row
    assert row["sim_freq_x_hz"] == pytest.approx(0.47, abs=0.05)
    paths = validation_report.write(res, tmp_path / "out", "swingjax validate test", 1.0)
    assert {p.name for p in paths} == {"report.md", "damped.csv", "damped_summary.csv", "tau_kc.png"}
