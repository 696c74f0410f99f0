"""Issue 28: what a careless or hostile user gets. Every case is a row of a table: the command (run
in this process, nothing simulated), the exit code and a fragment of the one line it prints.
Rows that need a file first build it with a named fixture step."""

import json
import math
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import cli
from swingjax.engine import grid, store
from swingjax.engine.spec import make_spec
from swingjax.settings import Given, SettingsError, compose
from test_study import GOOD   # a valid study file's text

ROOT = Path(__file__).resolve().parents[1]


def main(capsys, *args):
    """The command in this process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as e:
        cli.main([str(a) for a in args])
    got = capsys.readouterr()
    return e.value.code, got.out, got.err


def one_line(code, out, err, expected_code, fragment):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == expected_code, err
    assert len(lines) == 1 and lines[0].startswith("swingjax: error: "), err
    assert fragment in lines[0], lines[0]
    assert "Traceback" not in err


# ------------------------------------------------------------------------------------------
# settings: enumerations and switches, combinations, explicit settings, sizes
# ------------------------------------------------------------------------------------------

SETTINGS_CASES = [
    # enumerations and switches take only their members, in every form (their metadata: params.py)
    (["sweep", "--param", "corr_mode=0.5"], "flight.corr_mode = 0.5: an enumeration, it takes only 0 (fork), 1 (shaped) or 2 (desired)"),
    (["sweep", "--param", "kc", "--set", "inject_accel=0.5"], "damper.inject_accel = 0.5: a switch, it takes only 0 (attitude) or 1 (accel)"),
    (["sweep", "--param", "kc", "--set", "freq_online=0.3"], "observer.freq_online = 0.3: a switch"),
    (["sweep", "--param", "kc", "--set", "scenario.path=1.5"], "scenario.path = 1.5: an enumeration, it takes only 0 (hover-kick)"),
    (["sweep", "--param", "kc", "--set", "observer.kind=0.5"], "observer.kind = 0.5: an enumeration"),  # a new field, no edit
    (["sweep", "--param", "kc_mode=0,0.5"], "damper.kc_mode = 0.5"),
    (["export", "--kc", "0.05", "--set", "kc_mode=0.5", "--out", "{t}/x.param"], "damper.kc_mode = 0.5"),
    # a combination refused in one form is refused in all
    (["simulate", "--inject", "accel", "--corr-mode", "fork"], "--corr-mode fork is where an attitude correction enters; it contradicts --inject accel"),
    (["sweep", "--param", "kc", "--inject", "accel", "--corr-mode", "fork"], "it contradicts --inject accel"),
    (["sweep", "--param", "corr_mode=0,1", "--inject", "accel"], "--param corr_mode=0,1 is where an attitude correction enters; it contradicts --inject accel"),
    (["sweep", "--param", "kc", "--set", "inject_accel=1", "--set", "corr_mode=1"], "it contradicts --set inject_accel=1"),
    (["sweep", "--param", "corr_mode=0,1", "--param", "inject_accel=0,1"], "every corr_mode runs the same rollouts again"),
    # an explicit setting is never overridden silently
    (["sweep", "--param", "kc", "--set", "scenario.path=1", "--scenario", "hover-kick"],
     "--scenario hover-kick sets scenario.path = 0, but --set scenario.path=1 sets 1; give one"),
    (["sweep", "--param", "kc", "--set", "scenario.duration_s=60", "--duration", "30"],
     "--duration sets scenario.duration_s = 30, but --set scenario.duration_s=60 sets 60; give one"),
    (["sweep", "--param", "kc", "--set", "rmeas=1", "--set", "rmeas=2"], "--set rmeas=2 sets observer.r_meas = 2, but --set rmeas=1 sets 1"),
    (["sweep", "--param", "kc", "--set", "kc=0.1"], "is both swept (--param kc) and fixed"),
    # the size estimate runs before any allocation
    (["sweep", "--param", "kc=0:0.1:1000000000"], "count 1000000000 is more than the 4194304 points a sweep may hold"),
    (["sweep", "--param", "kc=0:1:10000", "--param", "mass=0.1:0.5:10000"], "10000 kc x 10000 mass is a grid of 100000000 points"),
    (["sweep", "--param", "kc", "--sample", "random", "--n", "99999999999"], "--n 99999999999: more than the 4194304 points"),
    (["sweep", "--param", "kc", "--chunk", "99999999999"], "--chunk 99999999999: more than the 1048576 rollouts"),
    (["bench", "--batch", "99999999999"], "--batch 99999999999: more than the 1048576 rollouts"),
    (["simulate", "--seed", "99999999999999999999"], "--seed 99999999999999999999: must be an integer from 0 to 4294967295"),
    (["simulate", "--seed", "-1"], "--seed -1: must be an integer from 0 to 4294967295"),
    (["simulate", "--duration", "1e9"], "--duration: 1e+09 s must be between 5 and 3600"),
]


@pytest.mark.parametrize("args, fragment", SETTINGS_CASES)
def test_settings_are_refused_in_one_line(capsys, tmp_path, args, fragment):
    one_line(*main(capsys, *[a.format(t=tmp_path) for a in args]), 2, fragment)
    assert not (tmp_path / "x.param").exists()


def test_an_explicit_setting_that_replaces_a_scenario_s_wins_and_says_so():
    c = compose(given=[Given("scenario.kick_force_n", 1.5, "--set scenario.kick_force_n=1.5")],
                scenario=("zigzag", "--scenario zigzag"))
    assert c.fixed["scenario.kick_force_n"] == 1.5 and c.fixed["scenario.path"] == 1.0
    assert c.notes == ("--set scenario.kick_force_n=1.5: scenario.kick_force_n = 1.5 replaces the 0 that "
                       "--scenario zigzag would set",)
    # an explicit scenario.path alone is the scenario it names, with its settings
    c = compose(given=[Given("scenario.path", 2, "--set scenario.path=2")])
    assert c.scenario == "pump-release" and c.fixed["scenario.kick_force_n"] == 0.0
    # an explicit duration alone is the duration
    assert compose(given=[Given("scenario.duration_s", 60, "--set scenario.duration_s=60")]).duration_s == 60.0



STUDY_CASES = [
    (GOOD.replace("kc = [0.0, 0.3]", "corr_mode = [0, 1]") + 'inject = "accel"\n',
     "grid.corr_mode is where an attitude correction enters; it contradicts"),
    (GOOD + 'inject = "accel"\n[[variant]]\nname = "a"\ncorr_mode = 0\n[[variant]]\nname = "b"\ncorr_mode = 1\n',
     "variant.corr_mode is where an attitude correction enters"),
    (GOOD + '[report]\nmetrics = ["tua_s"]\n', "report.metrics: 'tua_s': not a figure of the runs"),
    (GOOD + '"scenario.path" = 1.5\n', "scenario.path = 1.5: an enumeration"),
    (GOOD.replace("[study]", '[study]\nscenario = "hover-kick"') + '"scenario.path" = 1\n', "give one"),
    (GOOD + '"scenario.duration_s" = 60\n', "study.duration_s sets scenario.duration_s = 10, but"),
    (GOOD + "inject_accel = 0.5\n", "damper.inject_accel = 0.5: a switch"),
    (GOOD.replace("kc = [0.0, 0.3]", 'kc = "0:0.1:1000000000"'), "count 1000000000 is more than"),
]


@pytest.mark.parametrize("text, fragment", STUDY_CASES)
def test_study_files_are_refused_alike(capsys, tmp_path, text, fragment):
    path = tmp_path / "t.toml"
    path.write_text(text)
    code, out, err = main(capsys, "run", path, "--out", tmp_path / "out")
    one_line(code, out, err, 2, fragment)
    assert str(path) in err


def test_an_airframe_base_is_looked_up_beside_the_profile(tmp_path, monkeypatch):
    from swingjax.settings import airframe
    folder = tmp_path / "profiles"
    folder.mkdir()
    (folder / "base.toml").write_text('[profile]\nname = "base"\n[airframe]\n'
                                      'mass_kg = { value = 2.0, unit = "kg", source = "estimate" }\n')
    (folder / "child.toml").write_text('[profile]\nname = "child"\nbase = "base"\n')
    (folder / "by_path.toml").write_text('[profile]\nname = "p"\nbase = "base.toml"\n')
    (folder / "lost.toml").write_text('[profile]\nname = "lost"\nbase = "nowhere.toml"\n')
    (folder / "switch.toml").write_text('[profile]\nname = "s"\n[flight]\n'
                                        'shaping_rate_stage = { value = 0.5, unit = "flag", source = "estimate" }\n')
    monkeypatch.chdir(tmp_path)          # not the profiles' folder
    assert airframe.load(folder / "child.toml").settings["airframe.mass_kg"] == 2.0
    assert airframe.load(folder / "by_path.toml").settings["airframe.mass_kg"] == 2.0
    with pytest.raises(airframe.AirframeError) as e:
        airframe.load(folder / "lost.toml")
    assert str(folder / "lost.toml") in str(e.value) and str(folder / "nowhere.toml") in str(e.value)
    with pytest.raises(airframe.AirframeError, match="flight.shaping_rate_stage = 0.5: a switch"):
        airframe.load(folder / "switch.toml")


# ------------------------------------------------------------------------------------------
# provenance: incomplete, mixed and edited sweeps and tuned files
# ------------------------------------------------------------------------------------------

FIXED = {"observer.r_meas": 1.0, "damper.inject_accel": 1.0}


def write_sweep(folder: Path, fixed=FIXED, chunks=1, only=None) -> Path:
    """A sweep folder as `swingjax sweep` writes it, with test_regions' known damping table as its
    runs, in `chunks` chunks of which `only` (default all) are finished."""
    from test_regions import KC, LENGTHS, MASSES, damping_table
    axes = [grid.parse_axis("kc=" + ",".join(repr(float(v)) for v in KC)),
            grid.parse_axis("mass=" + ",".join(map(repr, MASSES))),
            grid.parse_axis("length=" + ",".join(map(repr, LENGTHS)))]
    spec = make_spec(axes, seeds=3, fixed=fixed, duration_s=30.0)
    df = damping_table().reset_index(drop=True)
    size = -(-len(df) // chunks)
    folder.mkdir(parents=True)
    store.write_manifest(folder, dict(spec.to_json(), chunk_size=size))
    for c in range(chunks) if only is None else only:
        store.write_chunk(folder, c, df.iloc[c * size:(c + 1) * size].reset_index(drop=True))
    return folder


def edit_manifest(folder: Path, **changes) -> None:
    doc = json.loads((folder / store.MANIFEST).read_text())
    doc.update(changes)
    (folder / store.MANIFEST).write_text(json.dumps(doc))


def edit_part_keeping_its_metadata(folder: Path) -> None:
    path = store.part_path(folder, 0)
    table = pq.read_table(path)
    df = table.to_pandas()
    df.loc[0, "tau_s"] = 0.1
    import pyarrow as pa
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(table.schema.metadata), path)


def foreign_part(folder: Path, tmp: Path) -> None:
    other = write_sweep(tmp / "other", fixed={**FIXED, "observer.r_meas": 4.6})
    shutil.copy(store.part_path(other, 0), store.part_path(folder, 0))


def unsealed_part(folder: Path) -> None:
    path = store.part_path(folder, 0)
    pq.read_table(path).to_pandas().to_parquet(path, index=False)   # rewritten without its provenance


PROVENANCE_CASES = [
    ("incomplete", lambda f, t: None, dict(chunks=2, only=[0]), "is incomplete: 1 of 2 chunks finished (156 of 312 rollouts)"),
    ("foreign part", foreign_part, {}, "part-00000.parquet comes from another sweep (spec"),
    ("edited manifest", lambda f, t: edit_manifest(f, seeds=-4, duration_s=1e9), {}, "sweep.json was edited after the sweep wrote it"),
    ("edited part", lambda f, t: edit_part_keeping_its_metadata(f), {}, "part-00000.parquet was edited after the sweep wrote it"),
    ("unsealed part", lambda f, t: unsealed_part(f), {}, "part-00000.parquet carries no spec hash"),
    ("stray part", lambda f, t: shutil.copy(store.part_path(f, 0), store.part_path(f, 7)), {}, "part-00007.parquet is not a chunk of this sweep"),
]


@pytest.mark.parametrize("command", ["regions", "tune"])
@pytest.mark.parametrize("name, damage, layout, fragment", PROVENANCE_CASES, ids=[c[0] for c in PROVENANCE_CASES])
def test_regions_and_tune_refuse_runs_that_are_not_the_sweep_s(capsys, tmp_path, command, name, damage, layout, fragment):
    sw = write_sweep(tmp_path / "sw", **layout)
    damage(sw, tmp_path)
    code, out, err = main(capsys, command, sw)
    one_line(code, out, err, 2, fragment)
    assert "pass --force" in err and "passive runs" not in err      # the real cause, not a symptom
    assert not (sw / "tuned.toml").exists() and not (sw / "regions").exists()


def test_force_writes_the_warning_into_every_output(capsys, tmp_path):
    sw = write_sweep(tmp_path / "sw", chunks=2, only=[0, 1])
    edit_part_keeping_its_metadata(sw)
    code, out, err = main(capsys, "regions", sw, "--force")
    assert code == 0, err
    assert "swingjax: warning:" in err and "was edited" in err
    written = [Path(line.split(" ", 1)[1]) for line in out.splitlines() if line.startswith("wrote ")]
    for path in written:
        if path.suffix == ".md":
            assert "WARNING (written with --force)" in path.read_text()
        if path.suffix == ".csv":
            assert "was edited after the sweep wrote it" in path.read_text()
    code, out, err = main(capsys, "tune", sw, "--force", "--mass", "0.134:0.378")
    assert code == 0, err
    tuned = (sw / "tuned.toml").read_text()
    assert "WARNING (tuned with --force)" in tuned
    code, out, err = main(capsys, "export", "--from", sw / "tuned.toml", "--out", tmp_path / "a.param")
    one_line(code, out, err, 2, "WARNING (tuned with --force)")
    code, out, err = main(capsys, "export", "--from", sw / "tuned.toml", "--out", tmp_path / "a.param", "--force")
    assert code == 0, err
    assert "was edited after the sweep wrote it" in (tmp_path / "a.param").read_text()


def edit_value(text):
    return text.replace("\nkc = ", "\nkc = 0.5 #", 1)


TUNED_CASES = [
    ("edited k_c", edit_value, "tuned.toml was edited after swingjax tune wrote it"),
    ("no configuration", lambda t: t[:t.index("[configuration]")] + t[t.index("[provenance]"):], "was edited after swingjax tune wrote it"),
    ("unknown key", lambda t: t + "colour = 1\n", "unknown key provenance.colour"),
    ("unknown table", lambda t: "extra = 1\n" + t, "was edited"),
    ("seeds -4", lambda t: t.replace("seeds = 3", "seeds = -4"), "was edited"),
    ("no seal", lambda t: t[:t.index("\n[provenance]")] + "\n", "carries no content hash"),
]


@pytest.mark.parametrize("name, edit, fragment", TUNED_CASES, ids=[c[0] for c in TUNED_CASES])
def test_export_refuses_a_tuned_file_that_tune_did_not_write(capsys, tmp_path, name, edit, fragment):
    sw = write_sweep(tmp_path / "sw")
    code, out, err = main(capsys, "tune", sw, "--mass", "0.134:0.378")
    assert code == 0, err
    tuned = sw / "tuned.toml"
    tuned.write_text(edit(tuned.read_text()))
    code, out, err = main(capsys, "export", "--from", tuned, "--out", tmp_path / "x.param")
    one_line(code, out, err, 2, fragment)
    assert not (tmp_path / "x.param").exists()


def test_a_tuned_file_names_its_problems_beyond_the_seal(tmp_path, capsys):
    """Under the seal the file is checked too: the picks and the configuration (a hand-sealed edit)."""
    from swingjax.study.tuned_file import read_tuned, seal
    sw = write_sweep(tmp_path / "sw")
    assert main(capsys, "tune", sw, "--mass", "0.134:0.378")[0] == 0
    text = (sw / "tuned.toml").read_text()
    body = text[:text.index("\n[provenance]")] + "\n"
    kc = float(body.split("\nkc = ")[1].split("\n")[0])
    forged = body.replace(f"\nkc = {kc!r}\n", "\nkc = 0.5\n", 1).replace("seeds = 3", "seeds = -4")
    (tmp_path / "f.toml").write_text(seal(forged))
    _, _, problems = read_tuned(tmp_path / "f.toml")
    assert any("values.kc = 0.5 is not the kc tune picked" in p for p in problems), problems
    assert any("beyond the" in p for p in problems) and any("configuration.seeds = -4" in p for p in problems)


def test_resume_refuses_another_chunk_size(capsys, tmp_path):
    sw = write_sweep(tmp_path / "sw", fixed={**FIXED, "scenario.path": 0.0}, chunks=2, only=[0])   # as the flags below compose it
    from test_regions import KC, LENGTHS, MASSES
    args = ["sweep", "--param", "kc=" + ",".join(repr(float(v)) for v in KC), "--param",
            "mass=" + ",".join(map(repr, MASSES)), "--param", "length=" + ",".join(map(repr, LENGTHS)),
            "--seeds", "3", "--set", "rmeas=1", "--inject", "accel", "--ground", "estimated", "--out", sw, "--resume",
            "--chunk", "4"]
    code, out, err = main(capsys, *args)
    assert code == 2 and err.splitlines()[-1].startswith("swingjax: error: --chunk 4: the sweep in --out"), err
    assert "runs in chunks of 156" in err and store.done_chunks(sw) == {0}


# ------------------------------------------------------------------------------------------
# exit codes: 1 when the system refuses a file, 2 when the path is wrong as given
# ------------------------------------------------------------------------------------------

def deny_reading(monkeypatch, target: Path):
    real = Path.read_text

    def read_text(self, *a, **k):
        if Path(self) == target:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self, *a, **k)
    monkeypatch.setattr(Path, "read_text", read_text)


def deny_writing(monkeypatch):
    from swingjax import files

    def refuse(*a, **k):
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(files.tempfile, "TemporaryFile", refuse)


def test_exit_codes_are_the_documented_ones(capsys, tmp_path, monkeypatch):
    study = tmp_path / "s.toml"
    study.write_text(GOOD)
    one_line(*main(capsys, "run", tmp_path / "none.toml"), 2, "no such study file")
    one_line(*main(capsys, "tune", tmp_path / "none"), 2, "no such sweep folder")
    (tmp_path / "x.param").write_text("keep")
    one_line(*main(capsys, "export", "--kc", "0.05", "--out", tmp_path / "x.param"), 2, "exists; pass --force")
    deny_reading(monkeypatch, study)
    one_line(*main(capsys, "run", study), 1, f"{study}: cannot read the study file (Permission denied)")
    monkeypatch.undo()
    deny_writing(monkeypatch)
    one_line(*main(capsys, "sweep", "--param", "kc", "--out", tmp_path / "sw"), 1, "cannot write in")
    one_line(*main(capsys, "export", "--kc", "0.05", "--out", tmp_path / "y.param"), 1, "cannot write in")
    assert (tmp_path / "x.param").read_text() == "keep"


def test_help_and_readme_promise_what_main_does(capsys):
    code, out, _ = main(capsys, "--help")
    text = " ".join(out.split())
    assert "1 the system refused to read or write a file" in text and "2 bad input" in text
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "A file the system refuses to read or write (permission, a read-only or full disk), or an install whose mujoco and mujoco-mjx do not belong together, is exit code 1" in readme
    assert math.isfinite(cli.EXIT_IO) and cli.EXIT_IO == 1 and cli.EXIT_BAD_INPUT == 2 and cli.EXIT_INTERRUPTED == 130


def test_the_composer_imports_no_jax():
    import subprocess
    import sys
    code = ("import sys, swingjax.settings, swingjax.engine.grid, swingjax.engine.spec, swingjax.study.study\n"
            "print('jax' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.stdout.strip() == "False", r.stderr


def test_settings_errors_are_parameter_errors():
    """Every caller that refused a bad value (ParamError) refuses a settings error too."""
    from swingjax.sim.params import ParamError
    assert issubclass(SettingsError, ParamError) and grid.GridError is SettingsError
