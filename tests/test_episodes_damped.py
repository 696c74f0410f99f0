"""Episodes of the damped records: released at the event marker (frame-index records) or free at
the first frame (interval records), in flight for the whole record, their k_c carried into the
figures and the per-gain summary; `swingjax episodes` on them; the published records' figures."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mocap_writer
from swingjax.flightdata import episodes
from swingjax.flightdata.mocap import read_mocap

ROOT = Path(__file__).resolve().parents[1]
DAMPED = ROOT.parent / "shared" / "flightdata" / "mocap_damped"
# Airborne throughout, pumped 2-12 s, released at 12 s, tau 3 s, 40 s long (01-14 style).
MARKED = mocap_writer.Flight(duration_s=40.0, releases_s=(12.0,), pump_s=10.0, takeoff_s=-10.0, landing_s=100.0,
                             tau_s=3.0, a0_m=0.55, ratio=0.3, phase_deg=-100.0)
# Free from the first frame, 15 s long (01-13 style).
FREE = mocap_writer.Flight(duration_s=15.0, releases_s=(0.0,), takeoff_s=-10.0, landing_s=100.0, tau_s=4.0,
                           a0_m=0.6)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("damped")
    t, veh, pay = mocap_writer.sample(MARKED, noise_m=3e-4)
    # The marker row after frame 600 (t = 12.00 s), as the real ones sit just after the crest.
    mocap_writer.write(d / "record_marked.csv", mocap_writer.rows_frame_index(veh, pay, markers_after=(600,)))
    t, veh, pay = mocap_writer.sample(FREE, noise_m=3e-4)
    mocap_writer.write(d / "record_free.csv", mocap_writer.rows_intervals(t, veh, pay, jitter_s=0.003))
    mocap_writer.write_manifest(d, {"record_marked.csv": ("2026-01-14", "0.20"),
                                    "record_free.csv": ("2026-01-13", "0.04")})
    return d


@pytest.fixture(scope="module")
def marked(folder):
    return episodes.analyse(read_mocap(folder / "record_marked.csv"))


@pytest.fixture(scope="module")
def free(folder):
    return episodes.analyse(read_mocap(folder / "record_free.csv"))


def test_the_whole_record_is_one_hover(marked):
    (hv,) = marked["hovers"]
    assert hv.hanging and hv.start_s == 0.0 and hv.end_s == pytest.approx(MARKED.duration_s - 0.02)
    assert hv.height_m == pytest.approx(MARKED.hover_y_m, abs=0.01)     # above MoCap's floor


def test_released_at_the_marker_with_its_gain(marked):
    (ep,) = marked["episodes"]
    assert ep["release_s"] == 12.0 and ep["window_s"] == pytest.approx(episodes.WINDOW_S)
    assert "event marker" in ep["note"]
    assert MARKED.releases_s[0] - MARKED.pump_s - 1.0 < ep["pump_start_s"] < MARKED.releases_s[0] - 3.0
    assert ep["kc"] == 0.20 and ep["date"] == "2026-01-14"
    assert marked["time_base"] == "frame_index" and marked["markers_s"] == [12.0] and marked["kc"] == 0.20


def test_short_decay_fit_on_the_marked_release(marked):
    (ep,) = marked["episodes"]
    assert ep["tau_cyc_x_note"] == "" and ep["tau_cyc_note"] == ""
    assert ep["tau_cyc_x_s"] == pytest.approx(MARKED.tau_s, rel=0.03)
    assert ep["tau_cyc_lo_s"] <= ep["tau_cyc_s"] <= ep["tau_cyc_hi_s"]
    assert ep["cycles_fit"] >= 1.0 and ep["n_fit_cyc"] >= 3
    assert ep["freq_cyc_hz"] == pytest.approx(MARKED.freq_hz, rel=0.01)
    # The vehicle over the fit's span and over the whole window: the known 0.3 at -100 deg.
    assert ep["pivot_ratio_fit_x"] == pytest.approx(MARKED.ratio, rel=0.05)
    assert ep["pivot_phase_fit_x_deg"] == pytest.approx(MARKED.phase_deg, abs=3.0)
    assert ep["pivot_ratio_x"] == pytest.approx(MARKED.ratio, rel=0.05)


def test_free_at_the_first_frame(free):
    (ep,) = free["episodes"]
    assert ep["release_s"] < 1.0 / FREE.freq_hz and "free at the record's start" in ep["note"]
    assert ep["window_s"] == pytest.approx(FREE.duration_s - ep["release_s"], abs=0.05)
    assert "window shortened" in ep["note"]
    assert ep["kc"] == 0.04 and free["time_base"] == "intervals"
    assert ep["tau_cyc_x_s"] == pytest.approx(FREE.tau_s, rel=0.05)


def test_summary_by_gain(marked, free):
    rows = marked["episodes"] + free["episodes"]
    by = episodes.summary_by_kc(rows)
    assert [(g["date"], g["kc"], g["episodes"]) for g in by] == [("2026-01-13", 0.04, 1), ("2026-01-14", 0.20, 1)]
    assert by[1]["tau_cyc_x_s"]["median"] == pytest.approx(rows[0]["tau_cyc_x_s"])
    refused = dict(rows[0], file="other.csv", tau_cyc_s=float("nan"))
    two = episodes.summary_by_kc([rows[0], refused])
    assert two[0]["tau_cyc_s"]["n"] == 1 and two[0]["tau_cyc_s"]["refused"] == 1
    assert "2026-01-14  0.20" in episodes.format_kc_summary(by)


def test_a_passive_record_gets_no_gain():
    # The 2026-05/06 records' rows carry no kc, and their records no time_base key.
    fl = mocap_writer.Flight(releases_s=(20.0,), landing_s=44.0, duration_s=50.0)
    rows = [{"file": "a.csv", "tau_s": 3.0, "marker_distance_m": 1.0}]
    assert episodes.summary_by_kc(rows) == []
    assert fl.takeoff_s > 0


def swingjax(*args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.slow
def test_cli_episodes_on_damped_records(folder):
    r = swingjax("episodes", str(folder / "record_marked.csv"), str(folder / "record_free.csv"), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert [g["kc"] for g in doc["by_kc"]] == [0.04, 0.20]
    assert doc["files"][0]["markers_s"] == [12.0]
    text = swingjax("episodes", str(folder / "record_marked.csv"))
    assert text.returncode == 0 and "event marker at 12.00 s; k_c 0.20" in text.stdout
    assert "short-decay fit" in text.stdout and "by damper gain" in text.stdout


def test_cli_refuses_a_bad_manifest_in_one_line(tmp_path):
    t, veh, pay = mocap_writer.sample(FREE)
    mocap_writer.write(tmp_path / "record_x.csv", mocap_writer.rows_intervals(t, veh, pay))
    mocap_writer.write_manifest(tmp_path, {"record_x.csv": ("2026-01-13", "high")})
    r = swingjax("episodes", str(tmp_path / "record_x.csv"))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "MANIFEST.csv" in lines[0] and "'high'" in lines[0]
    assert "Traceback" not in r.stderr


# ---------------------------------------------------------------------------------------------
# The published damped records: what the flights show (docs/flight-data.md, "Damper on")

needs_data = pytest.mark.skipif(not DAMPED.is_dir(), reason=f"{DAMPED} not present")


@pytest.fixture(scope="module")
def flown():
    rows = []
    for p in sorted(DAMPED.glob("record_*.csv")):
        res = episodes.analyse(read_mocap(p))
        assert len(res["episodes"]) == 1, (p.name, res["note"])
        rows += res["episodes"]
    return rows


@needs_data
def test_every_damped_record_is_one_measured_release(flown):
    assert len(flown) == 19
    for r in flown:
        assert "tau_s" in r and np.isfinite(r["kc"])
        assert r["marker_distance_m"] == pytest.approx(1.023, abs=0.005)
        assert 0.46 < r["freq_x_hz"] < 0.53
        if r["date"] == "2026-01-14":
            assert "event marker" in r["note"] and r["window_s"] == pytest.approx(episodes.WINDOW_S)
        else:
            assert "free at the record's start" in r["note"] and 10.0 < r["window_s"] <= 20.01


@needs_data
def test_the_damper_shortens_the_flown_decay(flown):
    jan14 = episodes.summary_by_kc([r for r in flown if r["date"] == "2026-01-14"])
    tau = {g["kc"]: g["tau_cyc_x_s"]["median"] for g in jan14}
    assert set(tau) == {0.0, 0.04, 0.08, 0.20}
    assert tau[0.0] > 5.5 and tau[0.20] < 3.5
    assert tau[0.0] > tau[0.08] and tau[0.04] > tau[0.08] > tau[0.20]
    (g20,) = [g for g in jan14 if g["kc"] == 0.20]
    assert g20["cycles_fit"]["median"] <= 1.5                # the short decay: about one cycle
    # The paper's estimator agrees where its 20 s window is ~10 tau, and the vehicle moves with
    # the swing lagging it by ~100 deg (0.14 of d_rel at k_c 0 in the measure: here less).
    assert g20["tau_s"]["median"] == pytest.approx(2.0, abs=0.3)
    assert -125.0 < g20["pivot_phase_x_deg"]["median"] < -80.0
    assert g20["pivot_ratio_x"]["median"] > 2.0 * [g for g in jan14 if g["kc"] == 0.0][0]["pivot_ratio_x"]["median"]
