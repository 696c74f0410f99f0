"""`--device cpu|gpu` of identify and validate (issue 27): bench's choice of device
(engine/devices.py), refused in one line with exit code 2 where JAX sees no such device (the
tests run on the CPU: conftest); without it, JAX's default device as before. Nothing here
reads a log or compiles a rollout: the device is chosen after the inputs' cheap checks and
before the stage runs, and the spies stop the stage at its first line."""

import jax
import pytest

from swingjax.engine import bench, devices
from swingjax.flightdata import FlightDataError
from test_hostile import main   # the command in this process: (exit code, stdout, stderr)


@pytest.fixture
def identify_args(tmp_path):
    log = tmp_path / "hover.BIN"
    log.write_bytes(b"not read before the device is chosen")
    return ["identify", log, "--out", tmp_path / "ident.toml"]


@pytest.fixture
def validate_args(tmp_path):
    record = tmp_path / "swing.csv"
    record.write_text("not read before the device is chosen\n")
    return ["validate", record, "--out", tmp_path / "validation"]


def spy(monkeypatch, module: str, name: str):
    """Replace the stage's entry point by one that notes JAX's default device and stops."""
    import importlib
    seen = []

    def stage(*args, **kwargs):
        seen.append(jax.config.jax_default_device)
        raise FlightDataError("stopped by the test")

    monkeypatch.setattr(importlib.import_module(module), name, stage)
    return seen


STAGES = {"identify": ("swingjax.flightdata.identify", "identify"),
          "validate": ("swingjax.flightdata.validate", "run")}


@pytest.mark.parametrize("command", ["identify", "validate"])
def test_a_gpu_jax_does_not_see_is_one_line_exit_2(capsys, monkeypatch, request, command):
    seen = spy(monkeypatch, *STAGES[command])
    args = request.getfixturevalue(f"{command}_args")
    code, out, err = main(capsys, *args, "--device", "gpu")
    assert code == 2 and out == "" and seen == []
    assert err == "swingjax: error: --device gpu: JAX sees no GPU here (backends: cpu)\n"


@pytest.mark.parametrize("command", ["identify", "validate"])
def test_a_kind_that_is_no_choice_is_one_line_exit_2(capsys, request, command):
    code, out, err = main(capsys, *request.getfixturevalue(f"{command}_args"), "--device", "tpu")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "'--device'" in err and "'tpu' is not one of 'cpu', 'gpu'" in err


@pytest.mark.parametrize("command", ["identify", "validate"])
@pytest.mark.parametrize("flag, expected", [((), None), (("--device", "cpu"), "cpu")])
def test_the_stage_runs_on_the_device_chosen(capsys, monkeypatch, request, command, flag, expected):
    seen = spy(monkeypatch, *STAGES[command])
    code, _, err = main(capsys, *request.getfixturevalue(f"{command}_args"), *flag)
    assert code == 2 and err.endswith("stopped by the test\n"), err   # the spy's stop, after the choice
    (device,) = seen
    if expected is None:
        assert device is None                      # JAX's default device, as before --device
    else:
        assert device.platform == expected
    assert jax.config.jax_default_device is None   # the choice ends with the stage


@pytest.mark.parametrize("command", ["identify", "validate", "bench"])
def test_help_names_the_device_choice(capsys, command):
    code, out, _ = main(capsys, command, "--help")
    assert code == 0 and "--device <cpu|gpu>" in out


def test_bench_chooses_with_the_same_function():
    assert bench.pick_devices is devices.pick and bench.BenchError is devices.DeviceError
    assert devices.pick("cpu")[0].platform == "cpu"
    with pytest.raises(devices.DeviceError, match=r"^--device gpu: JAX sees no GPU here \(backends: cpu\)$"):
        devices.on("gpu")
