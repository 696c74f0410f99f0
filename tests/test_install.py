"""The install: mujoco and mujoco-mjx must share a minor release, MJX's implementation is named,
and a mismatched install is one line and exit code 1 before anything is traced."""

import subprocess
import sys
from pathlib import Path

import pytest

from swingjax.sim import versions

ROOT = Path(__file__).resolve().parents[1]


def test_the_installed_pair_belongs_together():
    versions.check()   # raises on this very environment if the lock let them drift apart


@pytest.mark.parametrize("core, accelerated", [("4.2.0", "3.17.0"), ("4.1.2", "4.2.0"), ("3.17.0", "4.2.1")])
def test_another_minor_release_is_one_line_naming_both_and_the_fix(core, accelerated):
    with pytest.raises(versions.VersionMismatch) as err:
        versions.check(core, accelerated)
    message = str(err.value)
    assert "\n" not in message
    assert f"mujoco {core} " in message and f"mujoco-mjx {accelerated} " in message
    assert "pip install -r requirements/py311.txt -e ." in message


def test_patch_releases_and_release_candidates_of_one_minor_belong_together():
    versions.check("4.2.0", "4.2.3")
    versions.check("4.2.0rc1", "4.2.0")
    assert versions.minor("10.12.1") == (10, 12)


def test_a_missing_mjx_is_named(monkeypatch):
    monkeypatch.setattr(versions, "installed", lambda name: "4.2.0" if name == "mujoco-core" else None)
    with pytest.raises(versions.VersionMismatch, match="mujoco-mjx not installed"):
        versions.check()


def test_the_simulator_names_mjx_s_implementation():
    from mujoco.mjx._src import types

    from swingjax.sim import plant
    from swingjax.sim._mjx import IMPL

    assert IMPL == "jax"
    assert plant.base_model().impl == types.Impl.JAX


def test_a_mismatched_install_stops_the_command_in_one_line_with_exit_code_1(tmp_path):
    # A distribution record of an older MJX ahead of site-packages on the path: what an install
    # that let the two drift apart looks like to importlib.metadata.
    info = tmp_path / "mujoco_mjx-3.17.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mujoco-mjx\nVersion: 3.17.0\n")
    r = subprocess.run([sys.executable, str(ROOT / "cli.py"), "simulate", "--duration", "6"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env={**__import__("os").environ, "PYTHONPATH": str(tmp_path), "SWINGJAX_COMPILE_CACHE": "off"})
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("swingjax: error: mujoco 4.2") and "mujoco-mjx 3.17.0" in lines[0]
    assert "Traceback" not in r.stderr and r.stdout == ""
