"""Airframe profiles (swingjax/settings/airframe.py): the shipped ones load and validate, bad files are refused."""

import math
from pathlib import Path

import pytest

from swingjax.sim import params
from swingjax.study import study
from swingjax.settings import airframe

ROOT = Path(__file__).resolve().parents[1]


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def test_default_profile_is_todays_model_exactly():
    prof = airframe.load("ardupilot-default")
    got, want = prof.params(), params.SimParams()
    for (g, n, v, _), (_, _, w, _) in zip(params.iter_leaves(got), params.iter_leaves(want)):
        assert _same(v, w), f"{g}.{n}: {v!r} != {w!r}"   # to the last bit (NaN = the fitted thrust line)
    # it lists the vehicle, not only what differs: every airframe leaf and the flown gains
    assert {f"airframe.{f}" for f in ("mass_kg", "ixx_kgm2", "rotor_thrust_max_n", "motor_tau_s")} <= set(prof.settings)
    assert prof.ardupilot["ATC_RAT_PIT_P"] == 0.135 and prof.ardupilot["ATC_ACCEL_P_MAX"] == 110000.0
    assert prof.sources["airframe.mass_kg"][0] == "paper" and prof.sources["ATC_INPUT_TC"][0] == "ardupilot"


def test_shipped_profiles_load_with_a_source_for_every_value():
    files = sorted((ROOT / "airframes").glob("*.toml"))
    assert {f.stem for f in files} >= {"ardupilot-default", "umemoto-pixhawk6c"}
    for f in files:
        prof = airframe.load(f)
        params.validate(prof.params(), str(f))
        for dotted in prof.settings:
            if dotted.partition(".")[0] in airframe.PLANT_GROUPS and dotted not in airframe._mapped_leaves():
                assert prof.sources[dotted][0] in airframe.SOURCES, (f, dotted)


def test_identified_profile_differs_where_the_logs_said_so():
    prof = airframe.load("umemoto-pixhawk6c")
    assert prof.sources["airframe.rotor_thrust_max_n"][0] == "fit"
    assert prof.settings["flight.shaping_rate_stage"] == 0.0
    assert prof.settings["sensors.vibration_rms_m_s2"] == 0.0 and prof.settings["sensors.white_x_m_s2"] > 0.0
    assert prof.settings["flight.rate_rp_p"] == prof.ardupilot["ATC_RAT_PIT_P"] == 0.05   # flown, through AP_TABLE


def test_ardupilot_params_go_through_the_one_mapping(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text('[ardupilot]\nsource = "log"\n[ardupilot.params]\nATC_ACCEL_P_MAX = 72000\nPSC_VELXY_IMAX = 500\n'
                 'ATC_RAT_RLL_P = 0.03\nATC_RAT_PIT_P = 0.05\n')
    prof = airframe.load(f)
    assert prof.settings["flight.accel_rp_max_rad_s2"] == math.radians(720.0)
    assert prof.settings["flight.vel_imax_m_s2"] == pytest.approx(5.0)
    assert prof.settings["flight.rate_rp_p"] == 0.05
    assert any("ATC_RAT_RLL_P" in n for n in prof.notes)       # roll differs from pitch: reported


def test_vehicle_mass_carries_to_the_observer(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('[airframe]\nmass_kg = { value = 2.0, unit = "kg", source = "estimate" }\n')
    p = airframe.load(f).params()
    assert p.airframe.mass_kg == 2.0 and p.observer.mass_kg == 2.0


@pytest.mark.parametrize("text, key, why", [
    ('[airframe]\nmass_kg = { value = -1.0, unit = "kg", source = "fit" }', "airframe.mass_kg", "must be >"),
    ('[airframe]\nmass_kg = { value = 1.0, unit = "g", source = "fit" }', "airframe.mass_kg.unit", "'kg'"),
    ('[airframe]\nmass_kg = { value = 1.0, unit = "kg", source = "guess" }', "airframe.mass_kg.source", "expected one of"),
    ('[airframe]\nmass_kg = { value = 1.0, unit = "kg" }', "airframe.mass_kg", "missing 'source'"),
    ('[airframe]\nmass_kg = { value = "heavy", unit = "kg", source = "fit" }', "airframe.mass_kg.value", "a number"),
    ('[airframe]\nwings = { value = 2.0, unit = "-", source = "fit" }', "airframe.wings", "unknown leaf"),
    ('[flight]\nrate_rp_p = { value = 0.1, unit = "1/(rad/s)", source = "fit" }', "flight.rate_rp_p", "ATC_RAT_PIT_P"),
    ('[observer]\nq_w = { value = 0.1, unit = "rad^2/s^2", source = "fit" }', "observer.q_w", "tuning"),
    ('[damper]\nkc = 0.3', "damper", "unknown table"),
    ('[ardupilot.params]\nATC_RAT_PTI_P = 0.1', "ardupilot.params.ATC_RAT_PTI_P", "AP_TABLE"),
    ('[ardupilot.params]\nATC_INPUT_TC = 5.0', "ardupilot.params.ATC_INPUT_TC", "above the model's range"),
    ('[ardupilot.params]\natc = 5.0', "ardupilot.params.atc", "not an ArduPilot parameter name"),
    ('[ardupilot.params]\nMOT_SPIN_MIN = 0.5\nMOT_SPIN_MAX = 0.5', "MOT_SPIN_MIN", "below MOT_SPIN_MAX"),
    ('[profile]\nname = 3', "profile.name", "a string"),
    ('[airframe\n', "", "not valid TOML"),
])
def test_bad_profiles_are_refused_in_one_line(tmp_path, text, key, why):
    f = tmp_path / "bad.toml"
    f.write_text(text + "\n")
    with pytest.raises(airframe.AirframeError) as e:
        airframe.load(f)
    msg = str(e.value)
    assert msg.startswith(str(f)) and key in msg and why in msg and "\n" not in msg


def test_missing_and_unknown_names():
    with pytest.raises(airframe.AirframeError, match="no such airframe profile.*ardupilot-default"):
        airframe.load("no-such-vehicle")
    with pytest.raises(airframe.AirframeError, match="no such airframe profile"):
        airframe.load("missing/file.toml")


def test_dumps_round_trips():
    leaves, ap = airframe.default_leaves()
    text = airframe.dumps("x", "a title", leaves, ap, ("log", 'a "quoted" note'), notes="n")
    import tomllib
    raw = tomllib.loads(text)
    assert raw["ardupilot"]["note"] == 'a "quoted" note' and math.isnan(raw["observer"]["k_scale_kg"]["value"])


def test_beneath_keeps_the_experiment_on_top():
    s = airframe.beneath({"airframe.mass_kg": 2.0, "payload.cable_length_m": 0.5, "damper.kc": 0.1},
                  {"damper.kc": 0.3}, ["length"])
    assert s == {"airframe.mass_kg": 2.0, "damper.kc": 0.3}
    s = airframe.beneath({"airframe.mass_kg": 2.0, "observer.mass_kg": 2.0}, {}, ["vehicle_mass"])
    assert s == {}   # a swept vehicle mass sweeps the observer's too


def test_study_airframe_key(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[study]\nname = "s"\nairframe = "umemoto-pixhawk6c"\nseeds = 1\n'
                 '[grid]\nlength = [0.5, 1.0]\n[fixed]\nkc = 0.2\n')
    st = study.load(f)
    fixed = dict(st.spec.fixed)
    assert st.airframe == "umemoto-pixhawk6c"
    assert fixed["flight.rate_rp_p"] == 0.05 and fixed["damper.kc"] == 0.2
    assert "payload.cable_length_m" not in fixed                        # swept: the grid's
    plain = dict(study.load(f, airframe="ardupilot-default").spec.fixed)   # the command line's wins
    assert plain["flight.rate_rp_p"] == 0.135
    (tmp_path / "bad.toml").write_text('[airframe]\nmass_kg = 1\n')
    f.write_text(f.read_text().replace('"umemoto-pixhawk6c"', '"bad.toml"'))
    with pytest.raises(study.StudyError, match=r"study.airframe: .*bad.toml: airframe.mass_kg: expected a table"):
        study.load(f)


def test_a_profile_starts_from_its_base(tmp_path):
    """`profile.base`: the base's plant and flown parameters, replaced only where the child says."""
    base = tmp_path / "base.toml"
    base.write_text('[profile]\nname = "base"\n[airframe]\n'
                    'ixx_kgm2 = { value = 0.01, unit = "kg m^2", source = "fit" }\n'
                    'motor_tau_s = { value = 0.03, unit = "s", source = "fit" }\n'
                    '[ardupilot]\nsource = "log"\n[ardupilot.params]\nPSC_VELXY_P = 3.0\nPSC_VELXY_D = 0.5\n')
    child = tmp_path / "child.toml"
    child.write_text(f'[profile]\nname = "child"\nbase = "{base}"\n[airframe]\n'
                     'motor_tau_s = { value = 0.05, unit = "s", source = "estimate" }\n'
                     '[ardupilot]\nsource = "fork"\n[ardupilot.params]\nPSC_VELXY_P = 6.0\n')
    prof = airframe.load(child)
    assert prof.settings["airframe.ixx_kgm2"] == 0.01 and prof.settings["airframe.motor_tau_s"] == 0.05
    assert prof.settings["flight.vel_p"] == 6.0 and prof.settings["flight.vel_d"] == 0.5
    assert prof.sources["PSC_VELXY_P"][0] == "fork" and prof.sources["PSC_VELXY_D"][0] == "log"
    assert prof.sources["airframe.ixx_kgm2"][0] == "fit" and prof.sources["airframe.motor_tau_s"][0] == "estimate"
    base.write_text(f'[profile]\nname = "base"\nbase = "{child}"\n')
    with pytest.raises(airframe.AirframeError, match="cycle"):
        airframe.load(child)
