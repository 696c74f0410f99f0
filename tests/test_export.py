"""The vehicle stage: the parameter table, .param files (writer, reader), the applet's generated docs, the export."""

import dataclasses
import json
import math
import re

import numpy as np
import pytest
from pymavlink import mavparm

from swingjax.sim import params
from swingjax.study import boundary
from swingjax.vehicle import applet_docs, export, param_file, parameters
from swingjax.study.tuned_file import seal

# A boundary given by hand, so that these tests do not follow the committed study's numbers.
BOUNDARY = boundary.LeanBoundary(damps_up_to=0.4, pumps_from=0.5, source="test boundary")

# The fork's OBS_ names as DESIGN.md / docs/research-notes.md A.2 list them (independent of the table).
FORK_NAMES = {
    "damper.kc": "OBS_CORR_GAIN", "damper.theta_max_rad": "OBS_MAX_CORR_ANG",
    "damper.pred_time_s": "OBS_PRED_TIME", "observer.q_d": "OBS_EKF_Q_D",
    "observer.q_dd": "OBS_EKF_Q_DD", "observer.q_c": "OBS_EKF_Q_C", "observer.q_w": "OBS_EKF_Q_W",
    "observer.r_meas": "OBS_EKF_R_MEAS", "observer.w_init_rad_s": "OBS_EKF_W_INIT",
    "observer.w_min_rad_s": "OBS_EKF_W_MIN", "observer.w_max_rad_s": "OBS_EKF_W_MAX",
    "observer.inn_max_n": "OBS_EKF_INN_MAX", "damper.fade_th_n": "OBS_FADE_TH",
    "damper.fade_dly_s": "OBS_FADE_DLY", "damper.fade_in_s": "OBS_FADE_IN_T",
    "damper.fade_out_s": "OBS_FADE_OUT_T", "observer.freq_online": "OBS_W_FREEZE",
    # the gated version's extras (research notes A.1b, A.2)
    "observer.gate_energy": "OBS_EKF_EN_GAT", "observer.en_on_n": "OBS_EKF_EN_ON",
    "observer.en_off_n": "OBS_EKF_EN_OFF", "observer.en_tau_s": "OBS_EKF_EN_TAU",
    "observer.f_hold_n": "OBS_EKF_FHOLD", "observer.f_rej_n": "OBS_EKF_FREJ",
    "observer.gate_nis": "OBS_EKF_RB_EN", "observer.nis_max": "OBS_EKF_NIS_MAX",
    "observer.rb_nis": "OBS_EKF_RB_NIS",
}
# The observer's robustness gates: switches and thresholds (swingjax/sim/observer.py, issue 9).
GATE_KEYS = ("observer.gate_energy", "observer.en_on_n", "observer.en_off_n", "observer.en_tau_s",
             "observer.en_fast_hz", "observer.en_slow_hz", "observer.gate_amp", "observer.f_hold_n",
             "observer.f_rej_n", "observer.gate_nis", "observer.nis_max", "observer.rb_nis",
             "observer.gate_nan", "observer.shared_w")
BRIEF_KEYS = ("applet.enable", "damper.kc", "damper.theta_max_rad", "damper.pred_time_s",
              "observer.q_d", "observer.q_dd", "observer.q_c", "observer.q_w", "observer.r_meas",
              "observer.w_init_rad_s", "observer.w_min_rad_s", "observer.w_max_rad_s",
              "observer.inn_max_n", "damper.fade_th_n", "damper.fade_dly_s", "damper.fade_in_s",
              "damper.fade_out_s", "observer.mass_kg", "observer.k_scale_kg", "observer.k_offset_kg")
TUNED = {"damper.kc": 0.3, "observer.q_w": 0.001, "observer.w_init_rad_s": 3.0707,
         "damper.fade_th_n": 0.3, "observer.q_d": 9.5367432e-3}


def _data_lines(text):
    return [line for line in text.splitlines() if line and not line.startswith("#")]


# --- the table --------------------------------------------------------------------------------


def test_table_covers_the_brief_with_unique_names_and_indices():
    keys = [row.key for row in parameters.PARAMETERS]
    assert set(BRIEF_KEYS + GATE_KEYS) <= set(keys) and len(set(keys)) == len(keys)
    indices = sorted(row.index for row in parameters.PARAMETERS)
    assert indices == list(range(1, len(parameters.PARAMETERS) + 1))
    for target in parameters.TARGETS:
        names = [row.full_name(target) for row in parameters.PARAMETERS if row.full_name(target)]
        assert len(set(names)) == len(names)
        for name in names:
            parameters.check_name(name, "table")
    assert {r.key: r.fork_name for r in parameters.PARAMETERS if r.fork_name} == FORK_NAMES


def test_ranges_and_defaults_come_from_params_py():
    """Where params.py gives both bounds and the row does not override them, the exported
    range is params.py's; every default lies inside its range and equals params.py's."""
    for row in parameters.PARAMETERS:
        lo, hi, lo_open = row.range_si("applet")
        d = row.default_si()
        assert (d > lo if lo_open else d >= lo) and d <= hi, row.key
        if row.key.startswith("applet."):
            continue
        group, _, name = row.key.partition(".")
        meta = params.field_meta(group, name)
        if row.lo is None and meta["lo"] is not None:
            assert (lo, lo_open) == (meta["lo"], meta["lo_open"]), row.key
        if row.hi is None:
            assert hi == meta["hi"], row.key
        if row.default is None:
            assert d == getattr(getattr(params.SimParams(), group), name)


def test_fork_ranges_are_the_documented_ones():
    by = {r.fork_name: parameters.target_range(r, "obs-fork") for r in parameters.PARAMETERS if r.fork_name}
    assert by["OBS_CORR_GAIN"][:2] == (0.0, 1.0)
    assert by["OBS_EKF_R_MEAS"][:2] == (1e-4, 1000.0)
    assert by["OBS_PRED_TIME"][:2] == (0.0, 0.5)


def test_unit_conversions():
    rows = {name: v for name, v, _ in parameters.target_values({"observer.w_init_rad_s": 3.0707,
                                                       "observer.freq_online": 0.0})}
    assert rows["SWNG_FRQ_INIT"] == np.float32(3.0707 / (2 * math.pi))  # Hz on the applet
    fork = {name: v for name, v, _ in parameters.target_values({"observer.w_init_rad_s": 3.0707,
                                                       "observer.freq_online": 0.0}, "obs-fork")}
    assert fork["OBS_EKF_W_INIT"] == np.float32(3.0707)              # rad/s on the fork
    assert fork["OBS_W_FREEZE"] == 1.0                                 # = 1 - freq_online


# --- writing ----------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt,sep", [("missionplanner", ","), ("mavproxy", " ")])
@pytest.mark.parametrize("target", parameters.TARGETS)
def test_file_format(tmp_path, fmt, sep, target):
    path = tmp_path / "out.param"
    written = param_file.write_param_file(TUNED, path, fmt, target, provenance=["sweep results/x", "k_c pick"])
    text = path.read_text()
    comments = [line for line in text.splitlines() if line.startswith("#")]
    assert any("sweep results/x" in c for c in comments)
    for line in _data_lines(text):
        name, value = line.split(sep)
        assert re.fullmatch(r"[A-Z][A-Z_0-9]*", name) and len(name) <= 16
        assert float(value) == written[name]
        assert "#" not in line and len(line.split()) == (1 if fmt == "missionplanner" else 2)
    assert list(tmp_path.iterdir()) == [path]  # the temporary file is gone


@pytest.mark.parametrize("fmt", param_file.FORMATS)
def test_round_trip_is_exact(tmp_path, fmt):
    """Random float32 values over many decades: what is read is what was written, its float32
    is the value exported, and writing it again gives the same file."""
    rng = np.random.default_rng(1)
    names = ["observer.q_d", "observer.q_dd", "observer.q_c", "observer.q_w"]
    for trial in range(50):
        values = {k: float(10.0 ** rng.uniform(-13, 0)) for k in names}
        values["damper.kc"] = float(rng.uniform(0, 5))
        values["observer.r_meas"] = float(10.0 ** rng.uniform(-4, 3))
        values["observer.inn_max_n"] = float(rng.uniform(1e-3, 100))
        values["observer.k_offset_kg"] = float(rng.uniform(-100, 100))
        a, b = tmp_path / f"a{trial}.param", tmp_path / f"b{trial}.param"
        written = param_file.write_param_file(values, a, fmt)
        read = param_file.read_param_file(a)
        assert read == written
        for row in parameters.PARAMETERS:
            if row.key in values:
                assert np.float32(read[parameters.PREFIX + row.name]) == np.float32(values[row.key])
        param_file.write_param_file(param_file.values_from_file(a), b, fmt)
        assert _data_lines(a.read_text()) == _data_lines(b.read_text())


def test_mavparm_loads_the_same_values(tmp_path):
    for fmt in param_file.FORMATS:
        for target in parameters.TARGETS:
            path = tmp_path / f"{fmt}-{target}.param"
            written = param_file.write_param_file(TUNED, path, fmt, target, provenance=["a # in a comment"])
            loaded = mavparm.MAVParmDict()
            assert loaded.load(str(path))
            assert dict(loaded) == written


def test_rejects_a_17_character_name(tmp_path, monkeypatch):
    with pytest.raises(parameters.ExportError, match="17 characters"):
        parameters.check_name("SWNG_ABCDEFGHIJK", "test")  # 16: fine ...
        parameters.check_name("SWNG_ABCDEFGHIJKL", "test")  # ... 17: not
    long_row = dataclasses.replace(parameters.BY_KEY["damper.kc"], name="KC_TOO_LONG_")  # SWNG_ + 12
    monkeypatch.setattr(parameters, "PARAMETERS", tuple(long_row if r.key == "damper.kc" else r
                                               for r in parameters.PARAMETERS))
    with pytest.raises(parameters.ExportError, match="'SWNG_KC_TOO_LONG_' has 17 characters"):
        param_file.write_param_file({}, tmp_path / "x.param")
    assert not (tmp_path / "x.param").exists()


@pytest.mark.parametrize("values,target,message", [
    ({"damper.kc": 5.5}, "applet", r"SWNG_KC = 5.5 is outside its range \[0, 5\]"),
    ({"damper.kc": 2.0}, "obs-fork", r"OBS_CORR_GAIN = 2 is outside its range \[0, 1\]"),
    ({"damper.theta_max_rad": 0.0}, "applet", r"SWNG_ANG_MAX = 0 is outside its range \(0, 1\] rad"),
    ({"observer.w_max_rad_s": 30.0}, "applet",
     r"SWNG_FRQ_MAX = 4\.7746\d* is outside its range \[0.1, 3\] Hz"),
    ({"observer.r_meas": 2000.0}, "obs-fork", r"OBS_EKF_R_MEAS = 2000 is outside"),
    ({"damper.pred_time_s": -0.1}, "obs-fork", r"OBS_PRED_TIME = -0.1 is outside its range \[0, 0.5\] s"),
    ({"applet.rc_enable_fn": 299}, "applet", r"SWNG_RC_EN = 299 must be one of 0, 300"),
    ({"observer.w_min_rad_s": 6.0}, "applet", r"w_min_rad_s = 6 must be below"),
    ({"damper.kc": float("nan")}, "applet", r"not a finite number"),
    ({"payload.cable_length_m": 1.0}, "applet", r"'payload.cable_length_m' is not an exported parameter"),
    ({"observer.mass_kg": 1.6}, "obs-fork", r"observer.mass_kg = 1.6 cannot be exported to the obs-fork"),
])
def test_rejects_bad_values(tmp_path, values, target, message):
    with pytest.raises(parameters.ExportError, match=message) as err:
        param_file.write_param_file(values, tmp_path / "x.param", target=target)
    assert isinstance(err.value, params.ParamError) and "\n" not in str(err.value)
    assert not (tmp_path / "x.param").exists()


def test_obs_fork_lists_what_it_cannot_take(tmp_path):
    path = tmp_path / "fork.param"
    param_file.write_param_file({"observer.amp_freeze_n": 0.05}, path, target="obs-fork")
    comments = "\n".join(line for line in path.read_text().splitlines() if line.startswith("#"))
    assert "observer.amp_freeze_n = 0.05" in comments and "no amplitude freeze" in comments
    assert "OBS_" in path.read_text() and "SWNG_" not in "\n".join(_data_lines(path.read_text()))


def test_gates_exported_with_params_py_ranges_and_0_1_switches(tmp_path):
    """Every gate switch and threshold is an applet parameter with the range, default and unit
    of params.py; a switch takes 0 or 1 only; the values reach the file as given."""
    for key in GATE_KEYS:
        row = parameters.BY_KEY[key]
        meta = params.field_meta(*key.split("."))
        assert len(parameters.PREFIX + row.name) <= 16
        assert row.range_si() == (meta["lo"], meta["hi"], bool(meta.get("lo_open"))), key
        if meta["unit"] == "flag":
            assert row.values == ((0, "Off"), (1, "On")) and row.default_si() == 0.0, key
        elif meta["unit"] in ("N", "s", "Hz"):
            assert parameters.target_unit(row, "applet") == meta["unit"], key
    values = {"observer.gate_energy": 1.0, "observer.en_on_n": 0.3, "observer.en_fast_hz": 1.2,
              "observer.gate_nis": 1.0, "observer.rb_nis": 2.5, "observer.shared_w": 1.0}
    written = param_file.write_param_file(values, tmp_path / "g.param")
    by_name = {parameters.PREFIX + parameters.BY_KEY[k].name: v for k, v in values.items()}
    assert {n: written[n] for n in by_name} == by_name
    assert param_file.values_from_file(tmp_path / "g.param")["observer.en_fast_hz"] == pytest.approx(1.2)
    with pytest.raises(parameters.ExportError, match=r"SWNG_EN_GATE = 0.5 must be one of 0, 1"):
        param_file.write_param_file({"observer.gate_energy": 0.5}, tmp_path / "h.param")
    with pytest.raises(parameters.ExportError, match=r"SWNG_F_REJ = 60 is outside its range \[0, 50\] N"):
        param_file.write_param_file({"observer.f_rej_n": 60.0}, tmp_path / "h.param")


def test_obs_fork_gets_the_gated_version_names_and_notes(tmp_path):
    """Thresholds and the energy/NIS switches under the fork's gated-version names; the switches
    the fork lacks (amplitude gate, NaN guard, shared frequency) in # lines with their values;
    the fork's hard-coded energy band refuses other edges; the file says which names only the
    gated version has."""
    path = tmp_path / "fork.param"
    values = {"observer.gate_energy": 1.0, "observer.en_off_n": 0.12, "observer.gate_amp": 1.0,
              "observer.f_hold_n": 0.2, "observer.gate_nis": 1.0, "observer.shared_w": 1.0}
    written = param_file.write_param_file(values, path, target="obs-fork")
    assert written["OBS_EKF_EN_GAT"] == 1.0 and written["OBS_EKF_EN_OFF"] == np.float32(0.12)
    assert written["OBS_EKF_FHOLD"] == np.float32(0.2) and written["OBS_EKF_RB_EN"] == 1.0
    comments = "\n".join(line for line in path.read_text().splitlines() if line.startswith("#"))
    assert "observer.gate_amp = 1 (the fork always applies its amplitude hold" in comments
    assert "observer.shared_w = 1 (the fork estimates the frequency of each axis on its own)" in comments
    assert "observer.gate_nan = 0 (the fork always applies its NaN guard)" in comments
    assert "OBS_EKF_RB_EN: 0 also turns the fork's innovation clip off" in comments
    gated = [r.fork_name for r in parameters.PARAMETERS if r.key in GATE_KEYS and r.fork_name]
    assert sorted(gated) == sorted(parameters.FORK_GATED_ONLY)
    assert all(name in comments for name in parameters.FORK_GATED_ONLY) and "only in the fork's gated" in comments
    for key in ("observer.en_fast_hz", "observer.en_slow_hz"):
        with pytest.raises(parameters.ExportError, match=f"{key} = 0.5 cannot be exported to the obs-fork"):
            param_file.write_param_file({key: 0.5}, tmp_path / "x.param", target="obs-fork")
    assert not (tmp_path / "x.param").exists()


def test_keeps_an_existing_file_unless_forced(tmp_path):
    path = tmp_path / "x.param"
    path.write_text("KEEP 1\n")
    with pytest.raises(parameters.ExportError, match="exists"):
        param_file.write_param_file({}, path)
    assert path.read_text() == "KEEP 1\n"
    param_file.write_param_file({}, path, force=True)
    assert "SWNG_KC" in path.read_text()


def test_export_from_tuned_toml(tmp_path):
    toml = tmp_path / "tuned.toml"
    # seal: the file as tune writes it (with the hash of its content), less [configuration]
    toml.write_text(seal('[values]\nkc = 0.25\nqw = 0.002\nw_init = 0.5\n\n[band]\ndescription = "L 0.7-1.5 m"\n'
                         '\n[source]\nrun_dir = "/runs/a"\ntable_digest = "00ff"\n'))
    out = tmp_path / "out.param"
    # Without the [configuration] of a current `swingjax tune` the sweep's settings are unknown.
    with pytest.raises(parameters.ExportError, match=r"no \[configuration\] table .*pass --force"):
        export.export(toml, out, fmt="mavproxy")
    assert not out.exists()
    written = export.export(toml, out, fmt="mavproxy", force=True)
    assert written["SWNG_KC"] == 0.25 and written["SWNG_Q_W"] == 0.002
    assert written["SWNG_FRQ_INIT"] == 0.5  # w_init in Hz -> rad/s -> Hz
    text = out.read_text()
    assert "tuned.toml (sha256" in text and "L 0.7-1.5 m" in text and "table_digest = 00ff" in text
    assert "# WARNING (written with --force):" in text
    bad = tmp_path / "bad.toml"
    bad.write_text("[values]\nlength = 1.0\n")
    with pytest.raises(parameters.ExportError, match="'length' is not an exported parameter"):
        export.export(bad, tmp_path / "o2.param")
    bad.write_text("[band]\nx = 1\n")
    with pytest.raises(parameters.ExportError, match=r"no \[values\] table"):
        export.export(bad, tmp_path / "o3.param")


# --- reading ----------------------------------------------------------------------------------


def test_reader_takes_both_formats_and_comments(tmp_path):
    path = tmp_path / "in.param"
    path.write_text("# header\n\nSWNG_KC,0.3\nSWNG_Q_W 5e-4\n  OBS_EKF_R_MEAS\t46   # trailing\n"
                    "SWNG_PRED_T, -0.05\n")
    assert param_file.read_param_file(path) == {"SWNG_KC": 0.3, "SWNG_Q_W": 5e-4, "OBS_EKF_R_MEAS": 46.0,
                                       "SWNG_PRED_T": -0.05}


@pytest.mark.parametrize("line,message", [
    ("SWNG_KC,0.3,extra", "is not 'NAME,VALUE'"),
    ("SWNG_KC 0.3 9", "is not 'NAME,VALUE'"),
    ("SWNG_KC", "is not 'NAME,VALUE'"),
    ("swng_kc,0.3", "must match"),
    ("SWNG_ABCDEFGHIJKL,1", "17 characters"),
    ("SWNG_KC,abc", "is not a decimal number"),
    ("SWNG_KC,nan", "is not a decimal number"),
    ("SWNG_KC,0x10", "is not a decimal number"),
    ("1,SWNG_KC", "must match"),
])
def test_reader_refuses_malformed_lines(tmp_path, line, message):
    path = tmp_path / "in.param"
    path.write_text(f"# ok\nSWNG_Q_W,0.001\n{line}\n")
    with pytest.raises(parameters.ExportError, match=re.escape(message)) as err:
        param_file.read_param_file(path)
    assert f"{path}:3" in str(err.value)


def test_reader_refuses_duplicates_and_missing_files(tmp_path):
    path = tmp_path / "in.param"
    path.write_text("SWNG_KC,0.3\nSWNG_Q_W,1\nSWNG_KC,0.4\n")
    with pytest.raises(parameters.ExportError, match=r"SWNG_KC is given twice \(lines 1 and 3\)"):
        param_file.read_param_file(path)
    with pytest.raises(parameters.ExportError, match="cannot read parameter file"):
        param_file.read_param_file(tmp_path / "missing.param")


# --- the applet's generated parameter section ---------------------------------------------------


def test_applet_parameter_section_is_in_sync():
    """If this fails: python -c 'from swingjax.vehicle import applet_docs; applet_docs.sync_applet_docs()'."""
    assert applet_docs.applet_docs_in_sync()


def test_generated_docs_have_every_parameter(tmp_path):
    docs = applet_docs.generate_param_docs()
    pattern = r"// @Param: (\w+)\n(.*?)--\]\]\nP\.(\w+) = bind_add_param\(\"(\w+)\", (\d+), ([^,]+),"
    blocks = re.findall(pattern, docs, flags=re.S)
    assert len(blocks) == len(parameters.PARAMETERS)
    rows = sorted(parameters.PARAMETERS, key=lambda r: r.index)
    for (full, body, var, name, idx, default), row in zip(blocks, rows):
        assert full == parameters.PREFIX + row.name == parameters.PREFIX + var == parameters.PREFIX + name and int(idx) == row.index
        assert "@DisplayName:" in body and "@Description:" in body and "@User:" in body
        assert ("@Values:" in body) if row.values else ("@Range:" in body)
        assert np.float32(default) == np.float32(row.to_target(row.default_si(), "applet"))
    assert f"add_table(PARAM_TABLE_KEY, PARAM_TABLE_PREFIX, {len(parameters.PARAMETERS)})" in docs
    # sync rewrites a stale copy and leaves the rest of the file alone
    stale = tmp_path / "applet.lua"
    stale.write_text(f"-- head\n{applet_docs.DOCS_BEGIN}\nold\n{applet_docs.DOCS_END}\n-- tail\n")
    assert applet_docs.sync_applet_docs(stale) and applet_docs.applet_docs_in_sync(stale)
    assert stale.read_text().startswith("-- head\n") and stale.read_text().endswith("-- tail\n")
    assert not applet_docs.sync_applet_docs(stale)


def test_the_header_says_up_to_which_payload_the_gain_stays_inside_the_simulated_boundary():
    # G = k_c m_L g / m_Q: k_c 0.1 on a 1.4 kg vehicle is 0.70 per kg, so G 0.4 at 0.571 kg;
    # the fork's per-loop injection settles the vehicle at (0.15 - 1/4.5) x 400 = -28.9 times it:
    # -20.2 per kg, |G| 0.4 at 0.0198 kg.
    text = param_file.render_param_file({"damper.kc": 0.1, "observer.mass_kg": 1.4}, boundary=BOUNDARY)
    assert "0.7 per kg" in text and "up to 0.571 kg" in text
    assert "damps up to |G| ~ 0.4 and pumps from ~0.5 on the vehicle of test boundary" in text
    fork = param_file.render_param_file({"damper.kc": 0.1, "observer.mass_kg": 1.4}, target="obs-fork",
                                        boundary=BOUNDARY)
    assert "-20.2 per kg" in fork and "x-28.9" in fork and "up to 0.0198 kg" in fork
    assert "lean feedback" not in param_file.render_param_file({"damper.kc": 0.0}, boundary=BOUNDARY)
    # without a boundary the header gives G per kg alone
    bare = param_file.render_param_file({"damper.kc": 0.1, "observer.mass_kg": 1.4})
    assert "0.7 per kg of payload; check yours before flying" in bare and "damps up to" not in bare


# --- the gain schedule (issue 18) ---------------------------------------------------------------

SCHEDULE_TUNED = """[values]
g_target = 0.3

[g_target]
tuned = true
value = 0.3
margin = 0.7
largest_safe_kc = 0.45
kc_limit = 0.315
worst_ratio = 0.62

[configuration]
paths = ["applet"]
spec_sha256 = "abc"

[configuration.fixed]
"damper.kc_mode" = 1.0
"damper.kc" = 0.0
"damper.inject_accel" = 1.0

[configuration.swept]
g_target = [0.0, 0.15, 0.3, 0.45, 0.6]
mass = [0.2, 0.4]
"""


def test_schedule_rows_are_applet_parameters_with_params_py_ranges(tmp_path):
    keys = ("damper.kc_mode", "damper.g_target", "damper.kc_min", "damper.kc_max", "damper.kc_rate",
            "damper.mest_tau_s", "damper.mest_thr_min", "damper.mest_tilt_max_rad", "damper.mest_acc_max_m_s2",
            "damper.mest_lift_kg", "damper.mest_stale_s", "damper.mest_settle_kg", "damper.mest_settle_rel",
            "damper.mest_settle_n")
    for key in keys:
        row = parameters.BY_KEY[key]
        meta = params.field_meta(*key.split("."))
        assert row.index > 40 and len(parameters.PREFIX + row.name) <= 16 and row.fork_name is None, key
        assert row.range_si() == (meta["lo"], meta["hi"], bool(meta.get("lo_open"))), key
        assert row.default_si() == getattr(params.Damper(), key.split(".")[1]), key
    assert parameters.BY_KEY["damper.kc_mode"].values == ((0, "Fixed KC"), (1, "Scheduled from payload mass"))
    with pytest.raises(parameters.ExportError, match=r"damper.kc_min = 0.3 must not exceed damper.kc_max = 0.2"):
        param_file.write_param_file({"damper.kc_min": 0.3, "damper.kc_max": 0.2}, tmp_path / "x.param")


def test_export_of_a_tuned_g_target(tmp_path):
    """A tuned.toml from a scheduled sweep: the applet file carries KC_MODE 1, the tuned G_TGT and
    says what the schedule holds; the fork cannot run a schedule and refuses it in one line."""
    toml = tmp_path / "tuned.toml"
    toml.write_text(seal(SCHEDULE_TUNED))
    out = tmp_path / "applet.param"
    written = export.export(toml, out)
    assert written["SWNG_KC_MODE"] == 1.0 and written["SWNG_G_TGT"] == np.float32(0.3)
    assert written["SWNG_KC"] == 0.0 and written["SWNG_KC_MAX"] == np.float32(0.6)
    text = out.read_text()
    assert "G* 0.3 (g_target, gain scheduled: KC_MODE 1): safe up to G* 0.45" in text
    assert "k_c scheduled (KC_MODE 1)" in text and "THR_SCALE and THR_OFS must fit this vehicle" in text
    # --set G* beyond what the sweep found safe: refused unless forced, as for k_c
    with pytest.raises(parameters.ExportError, match=r"G\* = 0.5 \(--set\) is outside the region the sweep found safe"):
        export.export(toml, tmp_path / "b.param", overrides={"damper.g_target": 0.5})
    # the fork: a one-line refusal, for a file that says kc_mode 1 and for a typed kc_mode 1
    with pytest.raises(parameters.ExportError, match=r"^damper.kc_mode = 1 cannot be exported to the obs-fork target: "
                                            r"the fork has no gain schedule"):
        param_file.write_param_file({"damper.kc_mode": 1.0}, tmp_path / "f.param", target="obs-fork")
    fork = tmp_path / "fork.param"
    param_file.write_param_file({"damper.kc": 0.1}, fork, target="obs-fork")
    comments = [line for line in fork.read_text().splitlines() if line.startswith("#")]
    assert sum("no gain schedule" in line for line in comments) == 1
    assert any(line.startswith("# not on the fork: damper.kc_mode = 0, damper.g_target = 0.34") for line in comments)


def test_given_g_target_past_the_boundary_is_refused(tmp_path):
    with pytest.raises(parameters.ExportError, match=r"G\* = 0.6 \(g_target, KC_MODE 1\) is past the \|G\| ~ 0.4 "
                                                     r"up to which swingjax's model damps \(test boundary\)"):
        export.export({"damper.kc": 0.0, "damper.kc_mode": 1.0, "damper.g_target": 0.6}, tmp_path / "x.param",
                      boundary=BOUNDARY)
    written = export.export({"damper.kc": 0.0, "damper.kc_mode": 1.0, "damper.g_target": 0.34}, tmp_path / "y.param",
                            boundary=BOUNDARY)
    assert written["SWNG_KC_MODE"] == 1.0


# --- the lean-feedback boundary, read from a lean_feedback study's summary -------------------------

SUMMARY_HEAD = "mass,kc,variant,n,diverged.n,tau_s.median,tau_s.no_decay,lean_feedback_gain.mean\n"


def write_summary(folder, rows):
    folder.mkdir(parents=True, exist_ok=True)
    import csv
    import io
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows(rows)   # a variant's name may hold a comma
    (folder / "summary.csv").write_text(SUMMARY_HEAD + text.getvalue())
    return folder


def test_the_boundary_is_the_last_gain_that_damps_before_the_first_that_does_not(tmp_path):
    """Per mass, in order of k_c: a condition damps when no seed diverged, every swing decayed and
    its median tau is below k_c = 0's; the first that does not ends the mass (a damping point past
    it does not count); another variant's rows are not read."""
    V = boundary.VARIANT
    folder = write_summary(tmp_path / "lf", [
        (0.1, 0.0, V, 8, 0, 6.0, 0, 0.0),
        (0.1, 0.2, V, 8, 0, 4.0, 0, 0.15),
        (0.1, 0.4, V, 8, 0, 3.0, 0, 0.30),
        (0.1, 0.6, V, 8, 0, 6.5, 0, 0.45),    # slower than passive: ends 0.1 kg
        (0.1, 0.8, V, 8, 0, 2.0, 0, 0.60),    # damps again, past the end: not counted
        (0.3, 0.0, V, 8, 0, 4.0, 0, 0.0),
        (0.3, 0.2, V, 8, 0, 2.0, 0, 0.35),
        (0.3, 0.4, V, 8, 1, 1.0, 0, 0.70),    # one diverged seed: ends 0.3 kg
        (0.3, 0.2, "measured", 8, 0, 1.0, 0, 0.90),
    ])
    b = boundary.read_boundary(folder)
    assert (b.damps_up_to, b.pumps_from) == (0.35, 0.45) and b.source == str(folder / "summary.csv")
    # a swing that did not decay, or a median tau missing, does not damp
    folder = write_summary(tmp_path / "nd", [(0.2, 0.0, V, 8, 0, 5.0, 0, 0.0),
                                             (0.2, 0.1, V, 8, 0, 4.0, 0, 0.2),
                                             (0.2, 0.2, V, 8, 0, "", 8, 0.4)])
    assert boundary.read_boundary(folder) == boundary.LeanBoundary(0.2, 0.4, str(folder / "summary.csv"))


def test_where_the_masses_overlap_in_g_the_boundary_is_the_one_every_mass_keeps(tmp_path):
    """A light payload may pump at a G a heavy one still damps at (on the identified vehicle: 0.134
    kg pumps from G 0.28, 0.471 kg damps at 0.33): damps_up_to is then the largest damping G below
    the smallest pumping one, so the check holds for every mass the study flew."""
    V = boundary.VARIANT
    folder = write_summary(tmp_path / "overlap", [(0.1, 0.0, V, 8, 0, 6.0, 0, 0.0), (0.1, 0.2, V, 8, 0, 4.0, 0, 0.19),
                                                  (0.1, 0.3, V, 8, 3, "", 0, 0.28),
                                                  (0.5, 0.0, V, 8, 0, 6.0, 0, 0.0), (0.5, 0.1, V, 8, 0, 3.0, 0, 0.33),
                                                  (0.5, 0.2, V, 8, 8, "", 0, 0.66)])
    b = boundary.read_boundary(folder)
    assert (b.damps_up_to, b.pumps_from) == (0.19, 0.28)
    folder = write_summary(tmp_path / "none", [(0.1, 0.0, V, 8, 0, 6.0, 0, 0.0), (0.1, 0.3, V, 8, 3, "", 0, 0.28),
                                               (0.5, 0.0, V, 8, 0, 6.0, 0, 0.0), (0.5, 0.1, V, 8, 0, 3.0, 0, 0.33),
                                               (0.5, 0.2, V, 8, 8, "", 0, 0.66)])
    with pytest.raises(boundary.BoundaryError, match="no damping condition below G 0.28"):
        boundary.read_boundary(folder)


def test_a_passive_swing_that_never_decays_makes_any_decay_damping(tmp_path):
    """A light payload's passive swing may not decay in the window at all (16 of 16 at 0.134 kg on
    the identified ground): then a gain whose swing decays in every seed damps; a passive swing that
    decays in some seeds only has no tau to compare against, and is refused in one line."""
    V = boundary.VARIANT
    folder = write_summary(tmp_path / "never", [(0.1, 0.0, V, 8, 0, "", 8, 0.0),
                                                (0.1, 0.2, V, 8, 0, 9.0, 0, 0.2),
                                                (0.1, 0.4, V, 8, 0, 3.0, 2, 0.4)])
    b = boundary.read_boundary(folder)
    assert (b.damps_up_to, b.pumps_from) == (0.2, 0.4)
    folder = write_summary(tmp_path / "some", [(0.1, 0.0, V, 8, 0, 9.0, 3, 0.0), (0.1, 0.2, V, 8, 0, 5.0, 0, 0.2)])
    with pytest.raises(boundary.BoundaryError, match=r"mass 0.1: no k_c = 0 condition .* decays in every seed or in none"):
        boundary.read_boundary(folder)


def test_export_quotes_a_boundary_only_for_the_vehicle_it_was_found_on(tmp_path):
    """The boundary is the vehicle's own (its plant and loops, sweep.json beside the summary): a
    tuned sweep of another vehicle gets a header line that says so instead of its figures."""
    V = boundary.VARIANT
    study = write_summary(tmp_path / "lf", [(0.3, 0.0, V, 8, 0, 4.0, 0, 0.0), (0.3, 0.1, V, 8, 0, 3.0, 0, 0.2),
                                            (0.3, 0.2, V, 8, 8, "", 0, 0.4)])
    (study / "sweep.json").write_text(json.dumps({"fixed": [["flight.vel_p", 6.0], ["damper.kc", 0.0]]}))
    found = boundary.read_boundary(study)
    assert found.vehicle == {"flight.vel_p": 6.0}
    toml = tmp_path / "tuned.toml"
    for vel_p, quoted in ((6.0, True), (2.5, False)):
        toml.write_text(seal(SCHEDULE_TUNED.replace('"damper.inject_accel" = 1.0\n',
                                                    f'"damper.inject_accel" = 1.0\n"flight.vel_p" = {vel_p}\n')))
        text = (tmp_path / f"{vel_p}.param")
        export.export(toml, text, boundary=found)
        head = text.read_text()
        assert ("no lean-feedback boundary of this vehicle" not in head) == quoted, vel_p
        if not quoted:
            assert f"{study / 'summary.csv'} was found on another (flight.vel_p 6 there, 2.5 here)" in head


def test_a_summary_without_a_boundary_is_one_line(tmp_path):
    with pytest.raises(boundary.BoundaryError, match=r"summary.csv: no such file"):
        boundary.read_boundary(tmp_path / "missing")
    folder = write_summary(tmp_path / "all", [(0.2, 0.0, boundary.VARIANT, 8, 0, 5.0, 0, 0.0),
                                              (0.2, 0.1, boundary.VARIANT, 8, 0, 4.0, 0, 0.2)])
    with pytest.raises(boundary.BoundaryError, match="no condition that stops damping"):
        boundary.read_boundary(folder)
    (folder / "summary.csv").write_text(f'mass,kc,variant\n0.2,0,"{boundary.VARIANT}"\n')
    with pytest.raises(boundary.BoundaryError, match="not a lean_feedback summary") as err:
        boundary.read_boundary(folder)
    assert "\n" not in str(err.value)


def test_the_committed_study_gives_the_identified_vehicles_boundary():
    """results/lean_feedback gives a boundary of the vehicle the default ground flies."""
    from swingjax.settings.ground import GROUNDS, DEFAULT
    from swingjax.settings.airframe import settings
    b = boundary.read_boundary()
    assert 0.0 < b.damps_up_to and 0.0 < b.pumps_from and b.source == "results/lean_feedback/summary.csv"
    assert boundary.other_vehicle(b, settings(GROUNDS[DEFAULT].airframe)) is None


def test_a_sweep_on_the_fitted_thrust_line_exports_the_default_thrust_model(tmp_path):
    """An airframe profile's NaN thrust model means "the simulated airframe's own fit": the file
    keeps THR_SCALE / THR_OFS at their defaults and says so, instead of refusing NaN."""
    toml = tmp_path / "tuned.toml"
    toml.write_text(seal(SCHEDULE_TUNED.replace('"damper.kc" = 0.0\n', '"damper.kc" = 0.0\n'
                                                '"observer.k_scale_kg" = nan\n"observer.k_offset_kg" = nan\n')))
    written = export.export(toml, tmp_path / "applet.param")
    assert written["SWNG_THR_SCALE"] == np.float32(parameters.FORK_THRUST_SCALE_KG)
    assert written["SWNG_THR_OFS"] == np.float32(parameters.FORK_THRUST_OFFSET_KG)
    assert "own fitted thrust line (observer.k_offset_kg, observer.k_scale_kg = nan)" in \
        (tmp_path / "applet.param").read_text()
