"""The command line: bad input is one line and exit code 2; a real run prints the figures."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def swingjax(*args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("args, needle", [
    (["simulate", "--length", "-1"], "--length"),
    (["simulate", "--length", "0"], "--length"),
    (["simulate", "--mass", "0"], "--mass"),
    (["simulate", "--mass", "nan"], "--mass"),
    (["simulate", "--vehicle-mass", "-2"], "--vehicle-mass"),
    (["simulate", "--kc", "inf"], "--kc"),
    (["simulate", "--duration", "1"], "--duration"),
    (["simulate", "--bogus", "3"], "--bogus"),
    (["simulate", "--freq-mode", "sometimes"], "sometimes"),
    (["track", "--rmeas", "-1"], "--rmeas"),
    (["track", "--tau", "2,x"], "--tau"),
    (["track", "--tau", "0"], "--tau"),
    (["track", "--freq-hz", "50"], "--freq-hz"),
])
def test_bad_input_is_one_line_exit_2(args, needle):
    r = swingjax(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_existing_output_needs_force(tmp_path):
    out = tmp_path / "trace.parquet"
    out.write_text("keep me")
    r = swingjax("simulate", "--out", str(out))
    assert r.returncode == 2 and "--force" in r.stderr
    assert out.read_text() == "keep me"


def test_simulate_json(tmp_path):
    out = tmp_path / "trace.parquet"
    r = swingjax("simulate", "--duration", "12", "--control-on", "3", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    figs = json.loads(r.stdout)
    for key in ("swing_freq_hz", "pendulum_freq_hz", "tau_s", "ekf_freq_hz", "fft_freq_hz",
                "convergence_time_s", "diverged"):
        assert key in figs
    assert abs(figs["pendulum_freq_hz"] - 0.48872) < 1e-4
    assert 0.45 < figs["swing_freq_hz"] < 0.56
    import pandas as pd
    frame = pd.read_parquet(out)
    assert len(frame) == 1200 and "vehicle_ned_0" in frame.columns


def test_track_tells_whether_the_estimate_follows_a_damped_swing():
    r = swingjax("track", "--rmeas", "4.6", "--q-d", "1e-3", "--q-dd", "1e-2", "--tau", "inf,1.6,0.5", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    undamped, damped, fast = out["rows"]
    assert abs(undamped["gain"] - 1.0) < 1e-3 and damped["follows"] and not fast["follows"]
    assert 0.5 < out["follow_limit_1_s"] < 2.0 and 0 < out["settle_s"] < 60
