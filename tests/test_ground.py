"""settings/ground.py: what a run stands on where nothing says otherwise (nothing simulated here)."""

import math
from pathlib import Path

import pytest

from swingjax.settings import Given
from swingjax.settings.ground import DEFAULT, GROUNDS
from swingjax.sim.params import SimParams
from swingjax.study import commands
from swingjax.study.study import StudyError, load
from swingjax.settings.airframe import settings as profile_settings

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_ground_is_the_identified_profile_with_its_tuning_and_scenario():
    g = GROUNDS[DEFAULT]
    c = commands.compose(swept=[("kc", (0.0, 0.1))])
    profile = profile_settings(g.airframe)
    for dotted, value in profile.items():
        got = c.fixed[dotted]
        assert got == value or (math.isnan(got) and math.isnan(value)), dotted
    for dotted, value in g.observer.items():
        assert c.fixed[dotted] == value and "the ground identified" in c.sources[dotted], dotted
    assert c.scenario == g.scenario == "pump-release" and c.fixed["scenario.path"] == 2.0


def test_explicit_settings_and_the_airframe_flag_stand_above_the_ground():
    c = commands.compose(given=[Given("rmeas", 46.0, "--set rmeas=46")], airframe="ardupilot-default",
                         scenario=("hover-kick", "--scenario hover-kick"), swept=[("kc", (0.0,))])
    assert c.fixed["observer.r_meas"] == 46.0 and c.sources["observer.r_meas"] == "--set rmeas=46"
    assert c.fixed["observer.q_d"] == GROUNDS[DEFAULT].observer["observer.q_d"]   # the rest of the tuning stays
    assert c.fixed["airframe.ixx_kgm2"] == SimParams().airframe.ixx_kgm2 and c.scenario == "hover-kick"
    # A swept leaf of the tuning is the sweep's, not the ground's.
    swept = commands.compose(swept=[("rmeas", (1.0, 10.0))])
    assert "observer.r_meas" not in swept.fixed


def test_the_estimated_ground_is_params_py_own_values():
    c = commands.compose(ground="estimated", swept=[("kc", (0.0,))])
    assert c.scenario == "hover-kick"
    defaults = SimParams()
    assert not any(k.startswith(("airframe.", "sensors.")) for k in c.fixed)   # no profile beneath
    assert all(k not in c.fixed for k in GROUNDS[DEFAULT].observer)
    assert defaults.observer.r_meas == 46.0   # the fork's default, what the estimated ground flies


def test_every_committed_study_names_its_ground(tmp_path):
    for path in sorted((ROOT / "studies").glob("*.toml")):
        st = load(path)
        assert st.ground in GROUNDS, path
        assert st.ground == "identified", f"{path}: every committed study runs on the identified ground"


def test_a_study_ground_that_does_not_exist_is_one_line(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('[study]\nname = "s"\nground = "moon"\n[grid]\nkc = [0.0]\n')
    with pytest.raises(StudyError) as e:
        load(study)
    assert "study.ground 'moon': expected one of identified, estimated" in str(e.value)
    assert "\n" not in str(e.value)


def test_the_command_line_refuses_an_unknown_ground(capsys):
    import cli
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--param", "kc", "--ground", "moon", "--out", "runs/never"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--ground" in err and "moon" in err and "Traceback" not in err


def test_the_committed_studies_still_compose_the_spec_their_results_ran():
    """Every committed results/<study>/sweep.json is the spec its study file composes today, so no
    committed figure is from a study file that has since changed (results/superseded/: history)."""
    import json
    from swingjax.engine.spec import differing_key
    checked = set()
    for manifest_path in sorted((ROOT / "results").glob("**/sweep.json")):
        rel = manifest_path.parent.relative_to(ROOT / "results")
        if rel.parts[0] == "superseded":
            continue
        name = rel.parts[0]   # results/<study>/ or results/<study>/engine/
        study = ROOT / "studies" / f"{name}.toml"
        assert study.exists(), f"results/{rel}: no studies/{name}.toml made it"
        manifest = json.loads(manifest_path.read_text())
        st = load(study)   # the study's own seeds: a committed run with --seeds would not trace to it
        mine = {k: v for k, v in st.spec.to_json().items() if k in manifest and k != "chunk_size"}
        assert differing_key(manifest, mine) is None, (rel, differing_key(manifest, mine))
        checked.add(name)
    studies = {p.stem for p in (ROOT / "studies").glob("*.toml")} - {"smoke"}
    assert checked == studies, f"studies without committed results: {sorted(studies - checked)}"


def test_a_study_file_that_names_no_path_flies_the_applet_as_the_command_line_does(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('[study]\nname = "s"\n[grid]\nkc = [0.0, 0.05]\n')
    fixed = dict(load(study).spec.fixed)
    assert fixed["damper.inject_accel"] == 1.0 == commands.compose(swept=[("kc", (0.0,))]).fixed["damper.inject_accel"]
    study.write_text('[study]\nname = "s"\n[grid]\nkc = [0.0, 0.05]\n[fixed]\ncorr_mode = "shaped"\n')
    fixed = dict(load(study).spec.fixed)
    assert "damper.inject_accel" not in fixed and fixed["flight.corr_mode"] == 1.0
