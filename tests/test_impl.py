"""MJX's implementation (issue 27): "jax" reaches mjx by default from every caller that builds
rollouts, "warp" only where it is passed; `bench --impl` refuses a bad value (exit 2) and a
missing warp-lang (exit 1) in one line. Nothing here compiles a rollout: the spies stop the
trace at the first call into the plant."""

import jax
import numpy as np
import pytest

from swingjax.engine import bench, sweep
from swingjax.sim import plant, rollout, versions
from swingjax.sim._mjx import IMPL, mjx
from swingjax.sim.params import SimParams, replace
from test_hostile import main   # the command in this process: (exit code, stdout, stderr)


class Stop(Exception):
    """Raised by a spy once it has seen what it was looking for."""


def spy_base_model(monkeypatch):
    seen = []

    def base_model(impl=IMPL):
        seen.append(impl)
        raise Stop

    monkeypatch.setattr(plant, "base_model", base_model)
    return seen


def test_the_default_is_jax_and_one_of_the_implementations():
    assert IMPL == "jax" and IMPL in versions.IMPLS and set(versions.IMPLS) == {"jax", "warp"}


def test_put_model_gets_the_implementation_asked_for(monkeypatch):
    seen = []
    monkeypatch.setattr(plant.mjx, "put_model", lambda m, impl: seen.append(impl) or "model")
    assert plant._base_model.__wrapped__("jax") == "model"   # uncached: the session's model stays
    assert plant._base_model.__wrapped__("warp") == "model"
    assert seen == ["jax", "warp"]


def test_the_cached_model_is_jax_s_and_one_per_implementation():
    assert plant.base_model() is plant.base_model("jax")
    assert plant.base_model().impl == mjx.Impl.JAX and not plant.is_warp(plant.base_model())


def test_make_data_of_a_jax_model_is_mjx_s_of_that_model(monkeypatch):
    seen = []
    monkeypatch.setattr(plant.mjx, "make_data", lambda *a, **k: seen.append((a, k)) or "data")
    model = plant.base_model()
    assert plant.make_data(model) == "data"
    assert seen == [((model,), {})]


class WarpModel:
    impl = mjx.Impl.WARP


def test_a_warp_model_allocates_from_the_mj_model_and_steps_with_mjx_step(monkeypatch):
    made, stepped = [], []
    monkeypatch.setattr(plant.mjx, "make_data", lambda *a, **k: made.append((a, k)) or "data")
    monkeypatch.setattr(plant.mjx, "step", lambda m, d: stepped.append((m, d)) or "next")
    monkeypatch.setattr(plant.mjx, "forward", lambda m, d: "forwarded")
    monkeypatch.setattr(plant.mjx, "euler", lambda m, d: pytest.fail("Warp has no euler of its own"))
    monkeypatch.setattr(plant.mjx, "sensor_acc", lambda m, d: pytest.fail("Warp's forward computes the sensors"))
    model = WarpModel()
    assert plant.make_data(model) == "data" and made == [((plant.mj_model(),), {"impl": mjx.Impl.WARP})]
    assert plant.step(model, "d") == "next" and stepped == [(model, "d")]
    assert plant.forward(model, "d") == "forwarded"


def test_the_rollout_builds_the_default_implementation(monkeypatch):
    seen = spy_base_model(monkeypatch)
    with pytest.raises(Stop):
        rollout.simulate(SimParams(), jax.random.PRNGKey(0), duration_s=0.1)
    assert seen == ["jax"]


@pytest.mark.parametrize("impl", [None, "jax", "warp"])
def test_the_sweep_s_chunk_function_passes_the_implementation_to_the_rollout(monkeypatch, impl):
    seen = spy_base_model(monkeypatch)
    # A duration no other test compiles, so the cached chunk function is this test's own.
    args = (("damper.kc",), 6.125, 1.0) + (() if impl is None else (impl,))
    fn = sweep.chunk_function(*args)
    assert fn is sweep.chunk_function(("damper.kc",), 6.125, 1.0, impl or "jax")   # one cache entry
    with pytest.raises(Stop):
        p = SimParams()
        fn(replace(p, damper=replace(p.damper, kc=np.zeros(2, np.float32))), np.arange(2, dtype=np.uint32))
    assert seen == [impl or "jax"]


def test_bench_passes_the_implementation_to_both_measurements(monkeypatch):
    seen = []
    monkeypatch.setattr(bench, "serial", lambda *a: {"steps_per_s": 1.0, "rates": [1.0], "n_rollouts": 1})
    monkeypatch.setattr(bench, "closed_loop", lambda b, d, r, dev, impl: seen.append(("closed", impl)) or
                        {"steps_per_s": 2.0, "times_s": [1.0], "compile_s": 1.0, "temp_bytes": 1})
    monkeypatch.setattr(bench, "physics", lambda b, n, r, dev, impl: seen.append(("raw", impl)) or
                        {"steps_per_s": 4.0, "times_s": [1.0], "compile_s": 1.0})
    r = bench.run([1], "cpu", 6.0, 1, 1, progress=lambda s: None)
    assert r["impl"] == "jax" and seen == [("closed", "jax"), ("raw", "jax")]
    seen.clear()
    r = bench.run([1], "cpu", 6.0, 1, 1, progress=lambda s: None, impl="warp")
    assert r["impl"] == "warp" and seen == [("closed", "warp"), ("raw", "warp")]
    assert ", MJX warp; " in bench.format_report(r).splitlines()[0]


def test_a_bad_implementation_is_one_line_exit_2(capsys):
    code, out, err = main(capsys, "bench", "--impl", "cpp")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "'--impl'" in err and "'cpp' is not one of 'jax', 'warp'" in err


def test_the_command_refuses_an_implementation_it_does_not_know():
    from swingjax.console import BadInput
    from swingjax.engine import commands
    with pytest.raises(BadInput, match=r"--impl 'cpp': expected one of jax, warp"):
        commands.bench(batch="1", device="cpu", duration=6.0, repeats=1, serial_rollouts=1, as_json=False,
                       impl="cpp")


def test_a_missing_warp_lang_is_one_line_naming_the_package_and_the_install_exit_1(capsys, monkeypatch):
    real = versions.installed
    monkeypatch.setattr(versions, "installed", lambda name: None if name == "warp-lang" else real(name))
    code, out, err = main(capsys, "bench", "--impl", "warp", "--batch", "1")
    assert code == 1 and out == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith("swingjax: error: --impl warp: MJX's Warp implementation needs warp-lang, which is not "
                          "installed; install it with: pip install 'mujoco-mjx[warp]==")
    assert f"mujoco-mjx[warp]=={real('mujoco-mjx')}'" in err


def test_warp_lang_is_asked_for_only_by_warp(monkeypatch):
    monkeypatch.setattr(versions, "installed", lambda name: None)
    versions.require("jax")
    with pytest.raises(versions.MissingPackage, match="needs warp-lang"):
        versions.require("warp")


@pytest.mark.slow
def test_warp_and_jax_give_the_same_figures_where_warp_lang_is_installed():
    """Issue 27's agreement (1e-3 relative) on the same rollouts; skipped without warp-lang
    (the lock files leave it out; on the CPU the largest difference measured was 3.4e-5)."""
    pytest.importorskip("warp")
    p = SimParams()
    params = replace(p, damper=replace(p.damper, kc=np.array([0.0, 0.2], np.float32)))
    seeds = np.arange(2, dtype=np.uint32)
    jax_figs, warp_figs = (sweep.chunk_function(("damper.kc",), 6.0, 1.0, impl)(params, seeds)
                           for impl in ("jax", "warp"))
    for name, a in jax_figs.items():
        a, b = np.asarray(a, np.float64), np.asarray(warp_figs[name], np.float64)
        assert (np.isfinite(a) == np.isfinite(b)).all(), name
        ok = np.isfinite(a)
        scale = np.max(np.abs(a[ok]), initial=0.0)
        assert np.max(np.abs(a[ok] - b[ok]), initial=0.0) <= 1e-3 * scale, name
