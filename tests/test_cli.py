"""The command line: bad input is one line and exit code 2 (an I/O failure exit 1); a real run prints
the figures; sweep -> tune -> export carries the whole configuration; Ctrl-C leaves a resumable sweep."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import cli
from swingjax.engine import grid
from swingjax.engine.spec import PATH_SETTINGS, differing_key, make_spec, same_spec, spec_from_manifest, spec_hash
from swingjax.engine import store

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


def test_sweep_default_out_is_git_ignored_not_the_committed_results():
    import inspect
    default = Path(inspect.signature(cli.sweep).parameters["out"].default.default)
    top = default.parts[0]
    assert top != "results"
    assert f"/{top}/" in (ROOT / ".gitignore").read_text().split()


@pytest.mark.slow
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


# --- the journey's failures, one line each (in-process where no subprocess is needed) -----------


def main(capsys, *args):
    """The command in this process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as e:
        cli.main([str(a) for a in args])
    got = capsys.readouterr()
    return e.value.code, got.out, got.err


def synthetic_sweep(folder: Path, fixed: dict) -> Path:
    """A sweep folder as `swingjax sweep` leaves it (sweep.json, runs.parquet), with the known
    damping table of test_regions instead of simulated runs."""
    from test_regions import KC, LENGTHS, MASSES, damping_table
    axes = [grid.parse_axis("kc=" + ",".join(repr(float(v)) for v in KC)),
            grid.parse_axis("mass=" + ",".join(map(repr, MASSES))),
            grid.parse_axis("length=" + ",".join(map(repr, LENGTHS)))]
    spec = make_spec(axes, seeds=3, fixed=fixed, duration_s=30.0)
    folder.mkdir(parents=True)
    store.write_manifest(folder, dict(spec.to_json(), chunk_size=len(damping_table())))
    store.write_chunk(folder, 0, damping_table())   # carries the manifest's spec hash, as a sweep's part does
    return folder


@pytest.fixture
def place(tmp_path):
    """Files the bad inputs point at."""
    (tmp_path / "a_file").write_text("keep")
    (tmp_path / "latin1.toml").write_bytes("[study]\nname = 'caf\xe9'\n".encode("latin-1"))
    (tmp_path / "a_folder").mkdir()
    (tmp_path / "empty_results").mkdir()
    (tmp_path / "empty_results" / "sweep.json").write_text("{}")
    sw = tmp_path / "sw"
    sw.mkdir()
    (sw / "tuned.toml").write_text("# edited by hand\n")
    (sw / "regions").mkdir()
    (sw / "regions" / "summary.md").write_text("edited by hand")
    return tmp_path


@pytest.mark.parametrize("args, needle", [
    (["simulate", "--plot", "{t}/a_file/x.png"], "--plot {t}/a_file/x.png: {t}/a_file is a file"),
    (["simulate", "--out", "{t}/a_folder"], "expected a .parquet file name"),
    (["simulate", "--out", "{t}/a_file.parquet/x.parquet", "--plot", "{t}/a_file/x.png"], "--plot"),
    (["simulate", "--qw", "1e30"], "observer.q_w = 1e+30"),     # the range export refuses too
    (["export", "--kc", "0.05", "--qw", "1e30", "--out", "{t}/x.param"], "SWNG_Q_W = 1e+30 is outside"),
    (["simulate", "--inject", "accel", "--corr-mode", "fork"], "contradicts --inject accel"),
    (["sweep", "--param", "kc", "--out", "{t}/a_file"], "--out {t}/a_file: is a file, not a folder"),
    (["sweep", "--param", "kc", "--force", "--resume"], "give one of them"),
    (["sweep", "--param", "kc", "--n", "5"], "--n 5 draws points"),
    (["sweep", "--param", "kc", "--seeds", "100000000"], "pass --yes"),
    (["sweep", "--param", "kc=0:0.6:1000", "--param", "mass=0.1:0.6:1000"], "pass --yes"),
    (["run", "{t}/latin1.toml"], "not UTF-8"),
    (["run", "{t}/a_folder"], "is a folder, not a study file"),
    (["run", "studies/gain_damping.toml", "--out", "{t}/empty_results", "--report-only"], "not committed"),
    (["tune", "{t}/sw"], "tuned.toml exists; pass --force"),
    (["regions", "{t}/sw"], "summary.md exists; pass --force"),
    (["export", "--out", "{t}/x.param"], "give --from DIR/tuned.toml"),
    (["export", "--kc", "5", "--out", "{t}/x.param"], "lean feedback G = 13.2"),
    (["export", "--from", "{t}/a_folder", "--out", "{t}/x.param"], "not a file"),
    (["export", "--kc", "0.05", "--lean-feedback", "{t}/a_folder", "--out", "{t}/x.param"],
     "--lean-feedback {t}/a_folder/summary.csv: no such file"),
    (["simulate", "--lean-feedback", "{t}/a_folder"], "--lean-feedback {t}/a_folder/summary.csv: no such file"),
    (["track", "--length", "1", "--freq-hz", "0.5"], "both set the swing frequency"),
])
def test_bad_input_battery(capsys, place, args, needle):
    t = str(place)
    code, out, err = main(capsys, *[a.format(t=t) for a in args])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and out == "", err
    assert lines[0].startswith("swingjax: error: ") and needle.format(t=t) in lines[0]
    assert (place / "a_file").read_text() == "keep" and not (place / "x.param").exists()


def test_export_checks_against_the_boundary_of_the_study_it_is_pointed_at(capsys, tmp_path):
    """--kc 0.05 at 0.378 kg is G 0.13: inside the committed study's boundary, past one at 0.1; the
    header and the refusal name the summary they read."""
    from swingjax.study.boundary import VARIANT, read_boundary
    study = tmp_path / "lf"
    study.mkdir()
    (study / "summary.csv").write_text(
        "mass,kc,variant,n,diverged.n,tau_s.median,tau_s.no_decay,lean_feedback_gain.mean\n"
        f'0.2,0,"{VARIANT}",8,0,5,0,0\n0.2,0.1,"{VARIANT}",8,0,4,0,0.1\n0.2,0.2,"{VARIANT}",8,8,,0,0.2\n')
    committed = read_boundary()
    code, out, err = main(capsys, "export", "--kc", "0.05", "--out", tmp_path / "a.param")
    assert code == 0, err
    assert (f"damps up to |G| ~ {committed.damps_up_to:.2g} and pumps from ~{committed.pumps_from:.2g} on the "
            "vehicle of results/lean_feedback/summary.csv") in (tmp_path / "a.param").read_text()
    code, out, err = main(capsys, "export", "--kc", "0.05", "--lean-feedback", study, "--out", tmp_path / "b.param")
    assert code == 2 and f"past the |G| ~ 0.1 up to which swingjax's model damps ({study / 'summary.csv'};" in err
    code, out, err = main(capsys, "export", "--kc", "0.05", "--lean-feedback", study, "--out", tmp_path / "b.param",
                          "--force")
    assert code == 0 and f"pumps from ~0.2 on the vehicle of {study / 'summary.csv'}" in (tmp_path / "b.param").read_text()


def test_arguments_are_checked_before_jax_loads():
    bad = [["simulate", "--length", "-1"], ["simulate", "--qw", "1e30"], ["sweep", "--param", "kc=0:1:x"],
           ["sweep", "--param", "kc", "--set", "damper.fade_th_n=-1"], ["run", "studies/nope.toml"],
           ["export", "--kc", "0.05", "--qw", "2", "--out", "/tmp/x.param"], ["tune", "/nonexistent"]]
    code = ("import sys, cli\n"
            f"for argv in {bad!r}:\n"
            "    try:\n        cli.main(argv)\n    except SystemExit as e:\n        assert e.code == 2, (argv, e.code)\n"
            "assert 'jax' not in sys.modules, 'JAX was imported'\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("swingjax: error:")]) == len(bad)


def test_an_io_failure_is_one_line_and_exit_1(capsys, tmp_path, monkeypatch):
    from swingjax.vehicle import param_file

    def full_disk(path, write):
        raise OSError(28, "No space left on device", str(path))
    monkeypatch.setattr(param_file, "write_atomic", full_disk)
    code, out, err = main(capsys, "export", "--kc", "0.05", "--out", tmp_path / "x.param")
    assert code == 1 and err.strip() == f"swingjax: error: {tmp_path / 'x.param'}: No space left on device"


def test_help_keeps_the_units_and_version(capsys):
    code, out, _ = main(capsys, "simulate", "--help")
    assert code == 0
    for unit in ("[m]", "[kg]", "[s]", "[N]", "[rad/(m/s^2)]", "[Hz]"):
        assert unit in out, unit
    code, out, _ = main(capsys, "--version")
    import swingjax
    assert code == 0 and out.strip() == f"swingjax {swingjax.__version__}"


def test_track_json_is_standard(capsys):
    # tau = inf, and the fork's default tuning, whose steady state is never reached (settle_s inf)
    code, out, _ = main(capsys, "track", "--json", "--rmeas", "46", "--q-d", "9.5367432e-12", "--q-dd", "2.3841858e-11")
    assert code == 0
    doc = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert doc["rows"][0]["tau_s"] is None and doc["settle_s"] is None


def test_a_big_grid_writes_a_small_manifest():
    axes = [grid.parse_axis("kc=0:0.6:1000"), grid.parse_axis("mass=0.1:0.6:1000")]
    spec = make_spec(axes, seeds=1)
    assert spec.n_points == 10 ** 6 and len(json.dumps(spec.to_json())) < 100_000
    small = make_spec([grid.parse_axis("kc=0:0.6:7"), grid.parse_axis("mass=0.1,0.3")], seeds=2)
    assert spec_from_manifest(small.to_json()) == small     # the points follow from the axes


# --- tuned.toml -> .param on a synthetic sweep (the refusals; the real chain is below) ----------

TUNED_FIXED = {"observer.r_meas": 1.0, "observer.q_d": 1e-3, "observer.q_dd": 1e-2, "damper.fade_th_n": 0.3,
               "sensors.vibration_rms_m_s2": 1.0, **PATH_SETTINGS["applet"]}


def test_export_refuses_what_the_sweep_did_not_simulate(capsys, tmp_path):
    sw = synthetic_sweep(tmp_path / "sw", TUNED_FIXED)
    code, out, err = main(capsys, "tune", sw, "--mass", "0.134:0.378")
    assert code == 0, err
    tuned = sw / "tuned.toml"
    doc = tomllib_load(tuned)
    assert doc["configuration"]["paths"] == ["applet"] and doc["configuration"]["fixed"]["observer.r_meas"] == 1.0
    safe = doc["kc"]["largest_safe_kc"]
    param = tmp_path / "x.param"
    for args, needle in [(["--target", "obs-fork"], "target obs-fork flies the fork path, but the sweep simulated applet"),
                         (["--set", f"kc={safe * 1.5!r}"], "outside the region the sweep found safe"),
                         (["--set", "rmeas=46"], "differs from the 1 the sweep simulated"),
                         (["--set", "vibration=2"], "not an exported parameter")]:
        code, out, err = main(capsys, "export", "--from", tuned, "--out", param, *args)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
        assert not param.exists()
    code, out, err = main(capsys, "export", "--from", tuned, "--out", param, "--target", "obs-fork", "--force")
    assert code == 0, err
    text = param.read_text()
    assert "# WARNING (written with --force): target obs-fork flies the fork path" in text
    assert "OBS_EKF_R_MEAS,1\n" in text and "OBS_FADE_TH,0.3\n" in text


def test_tune_and_export_a_scheduled_sweep(capsys, tmp_path):
    """kc_mode 1 in every row: tune picks G* (g_target) with the k_c criteria, export writes it with
    KC_MODE 1 for the applet; the fork has no schedule and refuses it, even with --force."""
    from test_regions import KC, LENGTHS, MASSES, damping_metrics, table
    fixed = {**TUNED_FIXED, "damper.kc_mode": 1.0, "damper.kc": 0.0}
    axes = [grid.parse_axis("g_target=" + ",".join(repr(float(v)) for v in KC)),
            grid.parse_axis("mass=" + ",".join(map(repr, MASSES))),
            grid.parse_axis("length=" + ",".join(map(repr, LENGTHS)))]
    spec = make_spec(axes, seeds=3, fixed=fixed, duration_s=30.0)
    df = table({"g_target": tuple(KC), "mass": MASSES, "length": LENGTHS, "kc_mode": (1.0,)},
               lambda row, seed: damping_metrics({**row, "kc": row["g_target"]}, seed), seeds=3)
    sw = tmp_path / "sw"
    sw.mkdir()
    store.write_manifest(sw, dict(spec.to_json(), chunk_size=len(df)))
    store.write_chunk(sw, 0, df)
    code, out, err = main(capsys, "tune", sw, "--mass", "0.134:0.378")
    assert code == 0, err
    tuned = tomllib_load(sw / "tuned.toml")
    g_star = tuned["values"]["g_target"]
    assert "kc" not in tuned["values"] and f"g_target = {g_star:g}" in out and "G* is safe up to" in out
    param = tmp_path / "x.param"
    code, out, err = main(capsys, "export", "--from", sw / "tuned.toml", "--out", param)
    assert code == 0, err
    text = param.read_text()
    assert "SWNG_KC_MODE,1\n" in text and f"SWNG_G_TGT,{E_format(g_star)}\n" in text and "SWNG_KC,0\n" in text
    code, out, err = main(capsys, "export", "--from", sw / "tuned.toml", "--out", tmp_path / "f.param",
                          "--target", "obs-fork", "--force")
    assert code == 2 and "the fork has no gain schedule" in err and len(err.strip().splitlines()) == 1, err


def E_format(value):
    from swingjax.vehicle.parameters import format_value
    return format_value(value)


def tomllib_load(path):
    import tomllib
    return tomllib.loads(Path(path).read_text())


# --- the real chain: sweep -> tune -> export; Ctrl-C and resume ------------------------------------

# One compiled function for both tests (swept leaves, duration, window and chunk size alike), shared
# through the session's compile cache (conftest).
CHAIN_SET = ["--set", "rmeas=1", "--set", "q_d=1e-3", "--set", "q_dd=1e-2", "--set", "fade_th=0.3",
             "--set", "mass=0.3", "--set", "vibration=1", "--set", "pred_time=0.1"]
CHAIN = ["--duration", "15", "--window", "10", "--chunk", "1", *CHAIN_SET]


@pytest.mark.slow
def test_sweep_tune_export_round_trips_every_fixed_setting(tmp_path):
    from pymavlink import mavparm
    from swingjax.vehicle.parameters import PARAMETERS
    sw = tmp_path / "sw"
    r = swingjax("sweep", "--param", "kc=0,0.02,0.04", "--seeds", "2", "--out", str(sw), *CHAIN, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "injection path: applet" in r.stdout
    r = swingjax("tune", str(sw), "--margin", "1")
    assert r.returncode == 0, r.stderr
    param = tmp_path / "swing.param"
    r = swingjax("export", "--from", str(sw / "tuned.toml"), "--out", str(param))
    assert r.returncode == 0, r.stderr
    manifest = json.loads((sw / "sweep.json").read_text())
    fixed = dict(manifest["fixed"])
    loaded = mavparm.MAVParmDict()
    assert loaded.load(str(param), use_excludes=False)
    by_key = {row.key: row for row in PARAMETERS}
    exported = [k for k in fixed if k in by_key]
    assert {"observer.r_meas", "observer.q_d", "observer.q_dd", "damper.fade_th_n", "damper.pred_time_s"} <= set(exported)
    for key in exported:        # every fixed setting the vehicle has a parameter for, as simulated
        if math.isnan(fixed[key]):
            continue   # the thrust line "fitted to the plant's true curve": the vehicle keeps its own
        row = by_key[key]
        assert math.isclose(loaded[row.full_name("applet")], row.to_target(fixed[key], "applet"), rel_tol=1e-6), key
    tuned = tomllib_load(sw / "tuned.toml")
    assert math.isclose(loaded["SWNG_KC"], tuned["values"]["kc"], rel_tol=1e-6)
    text = param.read_text()
    assert spec_hash(manifest) in text and "injection path simulated: applet" in text
    assert "sensors.vibration_rms_m_s2 = 1" in text          # simulated, not a vehicle parameter
    r = swingjax("export", "--from", str(sw / "tuned.toml"), "--out", str(tmp_path / "fork.param"),
                 "--target", "obs-fork")
    assert r.returncode == 2 and "flies the fork path" in r.stderr


@pytest.mark.slow
def test_ctrl_c_exits_cleanly_and_the_sweep_resumes(tmp_path):
    sw = tmp_path / "sw"
    argv = [sys.executable, str(ROOT / "cli.py"), "sweep", "--param", "kc=0:0.04:12", "--seeds", "1",
            "--out", str(sw), *CHAIN]
    # A shell's background job runs with SIGINT ignored, which a child inherits; a handler is not
    # inherited (exec resets it), so with one in place here the child starts with the default.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        p = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    deadline = time.time() + 500
    while not list((sw / store.TABLE).glob("part-*.parquet")) and p.poll() is None and time.time() < deadline:
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted" in err and "--resume" in err
    for crash in ("Traceback", "Segmentation", "BLAS", "core dumped"):
        assert crash not in err
    parts = sorted((sw / store.TABLE).glob("part-*.parquet"))
    assert 1 <= len(parts) < 12
    parts[0].write_bytes(parts[0].read_bytes()[:100])       # a damaged part is computed again
    r = swingjax("sweep", "--param", "kc=0:0.04:12", "--seeds", "1", "--out", str(sw), "--resume", *CHAIN,
                 timeout=600)
    assert r.returncode == 0, r.stderr
    assert "computing that chunk again" in r.stderr
    import pandas as pd
    df = pd.read_parquet(sw / store.TABLE)
    assert sorted(df["rollout"]) == list(range(12))
    assert stat_mode(parts[0]) == 0o666 & ~current_umask()


def stat_mode(path):
    import stat
    return stat.S_IMODE(Path(path).stat().st_mode)


def current_umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_report_only_matches_a_spec_whose_profile_has_nan():
    """umemoto-pixhawk6c's thrust line is NaN ("fit the true curve"); its runs must match their own spec."""
    spec = {"fixed": [["observer.k_scale_kg", float("nan")], ["airframe.ixx_kgm2", 0.0045]], "seeds": 8}
    manifest = json.loads(json.dumps(spec))
    assert same_spec(manifest, spec)
    assert not same_spec({**manifest, "seeds": 2}, spec)
    assert not same_spec({**manifest, "fixed": [["observer.k_scale_kg", 1.0], ["airframe.ixx_kgm2", 0.0045]]}, spec)
    # The resume check (sweep.prepare) names the differing key with the same comparison.
    assert differing_key(manifest, spec) is None and differing_key({**manifest, "seeds": 2}, spec) == "seeds"
