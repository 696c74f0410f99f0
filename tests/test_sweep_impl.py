"""MJX's implementation of a sweep (issue 27): `sweep` and `run` take --impl (default jax); it goes
into sweep.json and the spec hash, every part records the one that computed it, and a folder
never holds the rows of both: a --resume with the other one, a --report-only of the other one's
runs and a part of the other one are refused in one line naming both values. An older sweep.json
without the key reads as jax and keeps its hash. The fast tests compile nothing (a spy stands in
for the engine, or the refusal comes first); the one slow test runs Warp where warp-lang is."""

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cli
from swingjax.engine import cluster, grid, store, sweep
from swingjax.engine.spec import OLD_IMPL, SweepError, make_spec, same_spec, spec_from_manifest, spec_hash
from swingjax.sim import versions
from test_hostile import main   # the command in this process: (exit code, stdout, stderr)

REPO = Path(__file__).resolve().parents[1]
SMOKE = REPO / "studies" / "smoke.toml"
SWEEP = ["sweep", "--param", "kc=0,0.3", "--seeds", "1", "--duration", "6"]


class Stop(Exception):
    """Raised by a spy once it has seen what reached it."""


def stop(seen):
    """A stand-in for the engine: records its first argument, then stops the command."""
    def spy(first, *args, **kwargs):
        seen.append(first)
        raise Stop
    return spy


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def warp_installed(monkeypatch):
    """warp-lang as installed, as far as versions.require looks (its metadata), without installing it."""
    real = versions.installed
    monkeypatch.setattr(versions, "installed", lambda name: "1.20.0" if name == "warp-lang" else real(name))


@pytest.fixture
def warp_missing(monkeypatch):
    real = versions.installed
    monkeypatch.setattr(versions, "installed", lambda name: None if name == "warp-lang" else real(name))


def spec(impl=OLD_IMPL, seeds=1):
    return make_spec([grid.parse_axis("kc=0,0.3")], seeds=seeds, duration_s=6.0, impl=impl)


def rows(sp) -> pd.DataFrame:
    """A chunk's worth of rows (no figures: provenance reads only the row count and hashes)."""
    return pd.DataFrame({"rollout": np.arange(sp.n_rollouts, dtype=np.int64), "tau_s": np.ones(sp.n_rollouts)})


def finished(folder: Path, sp) -> Path:
    """A sweep folder of `sp` as sweep.run leaves it: sweep.json and its one part."""
    sweep.prepare(folder, sp, resume=False, force=False, chunk_size=sp.n_rollouts, devices=[None])
    store.write_chunk(folder, 0, rows(sp), impl=sp.impl)
    return folder


def old_folder(folder: Path) -> Path:
    """A jax sweep written before sweep.json and its parts named MJX's implementation."""
    sp = spec()
    body = {k: v for k, v in sp.to_json().items() if k != "impl"}
    store.write_manifest(folder, dict(body, chunk_size=sp.n_rollouts))
    bare = folder.parent / f"{folder.name}_part"   # no sweep.json there: the part names no implementation
    store.write_chunk(bare, 0, rows(sp), spec_hash(body))
    store.part_path(folder, 0).parent.mkdir(parents=True)
    store.part_path(bare, 0).rename(store.part_path(folder, 0))
    assert "impl" not in store.part_provenance(store.part_path(folder, 0))
    return folder


# ---------------------------------------------------------------- the flag

@pytest.mark.parametrize("args", [SWEEP, ["run", SMOKE]])
def test_a_bad_impl_is_one_line_exit_2(capsys, args):
    code, out, err = main(capsys, *args, "--impl", "cpp")
    assert code == 2 and out == ""
    assert "'--impl'" in one_line(err) and "'cpp' is not one of 'jax', 'warp'" in err


@pytest.mark.parametrize("args", [SWEEP, ["run", SMOKE]])
def test_a_missing_warp_lang_is_one_line_exit_1_before_anything_runs(capsys, warp_missing, tmp_path, args):
    out_dir = tmp_path / "out"
    code, out, err = main(capsys, *args, "--out", out_dir, "--impl", "warp")
    assert code == 1 and out == "" and not out_dir.exists()
    assert one_line(err).startswith("swingjax: error: --impl warp: MJX's Warp implementation needs warp-lang")


@pytest.mark.parametrize("impl", [None, "jax", "warp"])
def test_sweep_s_impl_reaches_the_engine_s_spec(capsys, monkeypatch, warp_installed, tmp_path, impl):
    seen = []
    monkeypatch.setattr(sweep, "run", stop(seen))
    with pytest.raises(Stop):
        cli.main([*SWEEP, "--out", str(tmp_path / "out"), *(() if impl is None else ("--impl", impl))])
    assert [sp.impl for sp in seen] == [impl or "jax"]
    assert seen[0].to_json()["impl"] == (impl or "jax")


@pytest.mark.parametrize("impl", [None, "warp"])
def test_run_s_impl_reaches_the_study_s_spec(capsys, monkeypatch, warp_installed, tmp_path, impl):
    from swingjax.study import runner
    seen = []
    monkeypatch.setattr(runner, "run", stop(seen))
    with pytest.raises(Stop):
        cli.main(["run", str(SMOKE), "--out", str(tmp_path / "out"), *(() if impl is None else ("--impl", impl))])
    assert [st.spec.impl for st in seen] == [impl or "jax"]


def test_the_command_refuses_an_impl_it_does_not_know_for_callers_past_the_cli():
    from swingjax.console import BadInput
    from swingjax.engine.console import check_impl
    with pytest.raises(BadInput, match=r"--impl 'cpp': expected one of jax, warp"):
        check_impl("cpp")
    with pytest.raises(SweepError, match=r"sweep: --impl 'cpp': expected one of jax, warp"):
        spec("cpp")


# ---------------------------------------------------------------- sweep.json, the hash, the parts

def test_the_impl_goes_into_sweep_json_its_hash_and_every_part(tmp_path):
    jax_dir, warp_dir = finished(tmp_path / "jax", spec()), finished(tmp_path / "warp", spec("warp"))
    jax_m, warp_m = store.read_manifest(jax_dir), store.read_manifest(warp_dir)
    assert jax_m["impl"] == "jax" and warp_m["impl"] == "warp"
    assert spec_hash(jax_m) != spec_hash(warp_m) and warp_m[store.HASH_KEY] == spec_hash(warp_m)
    assert spec_from_manifest(warp_m).impl == "warp"
    for folder, impl in ((jax_dir, "jax"), (warp_dir, "warp")):
        prov = store.part_provenance(store.part_path(folder, 0))
        assert prov["impl"] == impl and prov[store.HASH_KEY] == spec_hash(store.read_manifest(folder))
        assert store.verify(folder)[1] == []
    # The default is the manifest's, for callers that name none (the Ray driver did not, before).
    store.write_chunk(warp_dir, 0, rows(spec("warp")))
    assert store.part_provenance(store.part_path(warp_dir, 0))["impl"] == "warp"


def test_a_jax_sweep_hashes_as_it_did_before_sweep_json_named_the_impl():
    body = spec().to_json()
    assert spec_hash(body) == spec_hash({k: v for k, v in body.items() if k != "impl"})


def test_an_old_sweep_json_without_impl_reads_as_jax(tmp_path):
    folder = old_folder(tmp_path / "old")
    manifest = store.read_manifest(folder)
    assert "impl" not in manifest and spec_from_manifest(manifest).impl == "jax"
    assert store.verify(folder)[1] == []                              # its recorded hash still holds
    assert same_spec(manifest, spec().to_json()) and not same_spec(manifest, spec("warp").to_json())
    assert sweep.settled(folder, spec(), resume=True, force=False)
    assert sweep.prepare(folder, spec(), resume=True, force=False, chunk_size=None, devices=[None]) == 2
    assert sweep.pending_chunks(folder, spec(), 2, sweep.Progress(2, stream=io.StringIO())) == []
    from swingjax.study import maps, tuned_file
    assert maps._path_line(folder).endswith("; MJX implementation: jax.")
    assert tuned_file.configuration(folder)["impl"] == "jax"


def test_regions_and_tune_read_the_impl_of_a_warp_sweep(tmp_path):
    from swingjax.study import maps, tuned_file
    folder = finished(tmp_path / "warp", spec("warp"))
    assert maps._path_line(folder).endswith("; MJX implementation: warp.")
    conf = tuned_file.configuration(folder)
    assert conf["impl"] == "warp" and conf["spec_sha256"] == spec_hash(store.read_manifest(folder))


# ---------------------------------------------------------------- never both in one folder

@pytest.mark.parametrize("folder_of, asked", [(lambda p: finished(p, spec()), "warp"),
                                               (old_folder, "warp"),
                                               (lambda p: finished(p, spec("warp")), "jax")])
def test_a_resume_with_another_impl_is_refused_naming_both(tmp_path, folder_of, asked):
    folder = folder_of(tmp_path / "sw")
    had = "warp" if asked == "jax" else "jax"
    assert sweep.settled(folder, spec(asked), resume=True, force=False)   # refused without a device or Ray
    with pytest.raises(SweepError) as e:
        sweep.prepare(folder, spec(asked), resume=True, force=False, chunk_size=None, devices=[None])
    assert f"computed with --impl {had} " in str(e.value) and f"asks for --impl {asked};" in str(e.value)
    assert store.done_chunks(folder) == {0}                               # nothing was thrown away
    # --force starts over with the implementation asked for.
    sweep.prepare(folder, spec(asked), resume=False, force=True, chunk_size=2, devices=[None])
    assert store.read_manifest(folder)["impl"] == asked and not store.done_chunks(folder)


def test_the_command_line_refuses_that_resume_in_one_line_exit_2(capsys, warp_installed, tmp_path):
    folder = finished(tmp_path / "sw", spec())
    code, out, err = main(capsys, *SWEEP, "--out", folder, "--impl", "warp", "--resume")
    line = one_line(err[err.index("swingjax: error"):])
    assert code == 2 and "--impl jax" in line and "--impl warp" in line, err


def test_report_only_of_the_other_impl_s_runs_is_refused_naming_both(capsys, warp_installed, tmp_path):
    folder = finished(tmp_path / "sw", spec())
    code, out, err = main(capsys, "run", SMOKE, "--out", folder, "--report-only", "--impl", "warp")
    line = one_line(err[err.index("swingjax: error"):])
    assert code == 2 and "--report-only" in line and "--impl jax" in line and "--impl warp" in line, err


def test_a_folder_mixing_parts_of_both_is_refused_naming_both(tmp_path):
    sp = spec(seeds=2)   # 4 rollouts in 2 chunks of 2
    folder = tmp_path / "mixed"
    sweep.prepare(folder, sp, resume=False, force=False, chunk_size=2, devices=[None])
    store.write_chunk(folder, 0, rows(spec()))
    store.write_chunk(folder, 1, rows(spec()), spec_hash(spec("warp").to_json()), "warp")   # copied in from a warp sweep
    _, problems = store.verify(folder)
    assert len(problems) == 1 and "part-00001.parquet was computed with --impl warp" in problems[0]
    assert "sweep.json records --impl jax" in problems[0]
    with pytest.raises(SweepError, match=r"part-00001.parquet was computed with --impl warp, but .*--impl jax"):
        sweep.pending_chunks(folder, sp, 2, sweep.Progress(4, stream=io.StringIO()))
    assert store.done_chunks(folder) == {0, 1}                            # refused, not recomputed


def test_a_ray_worker_without_warp_lang_says_so_in_one_line(warp_missing):
    with pytest.raises(versions.MissingPackage, match=r"^a Ray worker's --impl warp: .*needs warp-lang"):
        cluster.ChunkWorker().compute(spec("warp"), 0, 2)


# ---------------------------------------------------------------- Warp itself

@pytest.mark.slow
def test_a_warp_sweep_runs_and_records_warp_where_warp_lang_is_installed(tmp_path):
    """Skipped without warp-lang (the lock files leave it out; PYTHONPATH=/tmp/warpsite has it here)."""
    pytest.importorskip("warp")
    sp = make_spec([grid.parse_axis("kc=0.2")], seeds=1, duration_s=6.0, window_s=1.0, impl="warp")
    df = sweep.run(sp, tmp_path, progress=sweep.Progress(1, stream=io.StringIO()))
    assert len(df) == 1 and "tau_s" in df
    assert json.loads((tmp_path / store.MANIFEST).read_text())["impl"] == "warp"
    assert store.part_provenance(store.part_path(tmp_path, 0))["impl"] == "warp"
    with pytest.raises(SweepError, match="--impl warp .*asks for --impl jax"):
        sweep.run(make_spec(sp.axes, seeds=1, duration_s=6.0, window_s=1.0), tmp_path, resume=True)
