"""`swingjax bench` (swingjax/engine/bench.py): one tiny run through the command line, its JSON keys
and whether its rates and ratios agree with their own parts; the report's layout and the
refusals without running anything."""

import contextlib
import io
import json
import math
import statistics

import pytest

import cli
from swingjax.engine import bench
from swingjax.sim.params import PHYSICS_HZ

DURATION_S, REPEATS = 6.0, 2   # the shortest run the command accepts (control ON at 5 s)
TOP = {"device", "platform", "host", "cpu_count", "jax", "impl", "duration_s", "repeats", "serial", "batches",
       "best_batch", "closed_loop_steps_per_s", "ratio", "physics_fraction", "host_peak_rss_bytes"}
ROW = {"batch", "closed_loop_steps_per_s", "physics_steps_per_s", "serial_steps_per_s", "ratio",
       "physics_fraction", "closed_loop_compile_s", "physics_compile_s", "closed_loop_times_s",
       "physics_times_s", "chunk_temp_bytes"}


def main(capsys, *args):
    """The command in this process: (exit code, stdout, stderr)."""
    with pytest.raises(SystemExit) as e:
        cli.main([str(a) for a in args])
    got = capsys.readouterr()
    return e.value.code, got.out, got.err


def positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.fixture(scope="module")
def measured():
    """`swingjax bench --json` in this process: batch 1, 6 s rollouts, two timed repeats, one
    serial rollout; (the JSON, the progress lines). It compiles the sweep engine's chunk
    function: bench times that one, not the tests' shared rollout."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), pytest.raises(SystemExit) as e:
        cli.main(["bench", "--batch", "1", "--duration", str(DURATION_S), "--repeats", str(REPEATS),
                  "--serial-rollouts", "1", "--json"])
    assert e.value.code in (0, None), err.getvalue()
    return json.loads(out.getvalue()), err.getvalue().splitlines()


@pytest.mark.slow
def test_json_has_the_documented_keys_and_sane_rates(measured):
    r, progress = measured
    assert set(r) - {"device_peak_bytes"} == TOP      # the device peak only where the device reports it
    assert r["platform"] == "cpu" and r["duration_s"] == DURATION_S and r["repeats"] == REPEATS
    assert r["impl"] == "jax"                         # MJX's implementation unless --impl says otherwise
    assert positive(r["cpu_count"]) and positive(r["host_peak_rss_bytes"])
    (row,) = r["batches"]
    assert set(row) == ROW and row["batch"] == 1 == r["best_batch"]
    steps = round(DURATION_S * PHYSICS_HZ)         # batch 1: one rollout's 400 Hz physics steps
    for kind in ("closed_loop", "physics"):
        times = row[f"{kind}_times_s"]
        assert len(times) == REPEATS and all(positive(t) for t in times)
        assert positive(row[f"{kind}_compile_s"])
        # steps per second: the batch's 400 Hz steps over the median of the timed runs
        assert row[f"{kind}_steps_per_s"] == pytest.approx(steps / statistics.median(times), rel=1e-9)
    ser = r["serial"]
    assert ser["n_rollouts"] == 1 and len(ser["rates"]) == REPEATS and all(positive(x) for x in ser["rates"])
    assert ser["steps_per_s"] == pytest.approx(statistics.median(ser["rates"]), rel=1e-12)
    assert row["serial_steps_per_s"] == ser["steps_per_s"]
    # the ratios are their parts' quotients, at the top level those of the best batch
    assert row["ratio"] == pytest.approx(row["closed_loop_steps_per_s"] / ser["steps_per_s"], rel=1e-12)
    assert row["physics_fraction"] == pytest.approx(row["closed_loop_steps_per_s"] / row["physics_steps_per_s"],
                                                    rel=1e-12)
    assert (r["closed_loop_steps_per_s"], r["ratio"], r["physics_fraction"]) == \
        (row["closed_loop_steps_per_s"], row["ratio"], row["physics_fraction"])
    # the closed loop runs mjx.step and more, so it is the slower (0.4-0.8 of raw mjx.step in
    # docs/reference.md); the bound leaves room for a loaded machine, not for a swapped quotient
    assert 0.0 < row["physics_fraction"] < 1.5
    assert positive(row["chunk_temp_bytes"])
    assert progress[0].startswith("device: ") and f"= {steps} steps" in progress[0]
    assert "MJX implementation jax" in progress[0]


@pytest.mark.slow
def test_report_reads_the_measurement(measured):
    r, _ = measured
    text = bench.format_report(r)
    row = r["batches"][0]
    assert f"{r['duration_s']:g} s rollouts, medians of {r['repeats']}" in text
    assert f"{r['serial']['steps_per_s']:.3g} steps/s" in text
    assert f"best: batch 1, {row['closed_loop_steps_per_s']:.3g} steps/s, {row['ratio']:.1f}x serial" in text


def test_report_layout_on_a_known_measurement():
    row = {"batch": 64, "closed_loop_steps_per_s": 1.25e5, "physics_steps_per_s": 5.0e5,
           "serial_steps_per_s": 2.5e3, "ratio": 50.0, "physics_fraction": 0.25,
           "closed_loop_compile_s": 31.0, "physics_compile_s": 4.0, "closed_loop_times_s": [1.0],
           "physics_times_s": [0.5], "chunk_temp_bytes": 3 * 2 ** 20}
    r = {"device": "cpu", "platform": "cpu", "host": "h", "cpu_count": 2, "jax": "0.0", "duration_s": 10.0,
         "repeats": 3, "serial": {"steps_per_s": 2.5e3, "rates": [2.5e3], "n_rollouts": 2}, "batches": [row],
         "best_batch": 64, "closed_loop_steps_per_s": 1.25e5, "ratio": 50.0, "physics_fraction": 0.25,
         "host_peak_rss_bytes": 512 * 2 ** 20}
    lines = bench.format_report(r).splitlines()
    # a measurement without "impl" (written before issue 27) ran MJX's JAX implementation
    assert lines[0] == "device cpu (cpu), 2 CPU cores, jax 0.0, MJX jax; 10 s rollouts, medians of 3"
    assert lines[1].endswith(": 2.5e+03 steps/s")
    assert lines[2].split() == ["batch", "closed", "loop", "raw", "mjx.step", "ratio", "physics", "frac",
                                "compile", "chunk", "temp"]
    assert lines[3].split() == ["64", "1.25e+05", "5e+05", "50.0", "0.25", "31.0s", "3.0MB"]
    assert lines[4] == "best: batch 64, 1.25e+05 steps/s, 50.0x serial, 25 % of raw mjx.step; host peak RSS 512 MB"
    r["device_peak_bytes"] = 2 ** 30
    assert bench.format_report(r).endswith("host peak RSS 512 MB, device peak 1.00 GB")
    r["impl"] = "warp"
    assert bench.format_report(r).startswith("device cpu (cpu), 2 CPU cores, jax 0.0, MJX warp; ")


@pytest.mark.parametrize("args, needle", [
    (["--batch", "0"], "--batch '0'"), (["--batch", "4,x"], "--batch '4,x'"), (["--batch", ""], "--batch ''"),
    (["--duration", "5"], "--duration 5 s"), (["--duration", "nan"], "--duration nan"),
    (["--repeats", "0"], "--repeats"), (["--serial-rollouts", "0"], "--serial-rollouts"),
    (["--device", "gpu"], "--device gpu: JAX sees no GPU here")])   # the tests run on the CPU (conftest)
def test_bad_input_is_one_line_exit_2(capsys, args, needle):
    code, out, err = main(capsys, "bench", *args)
    assert code == 2 and out == ""
    assert needle in err and len(err.strip().splitlines()) == 1, err


def test_a_device_jax_does_not_see_is_refused():
    with pytest.raises(bench.BenchError, match=r"--device tpu: JAX sees no TPU here \(backends: cpu\)"):
        bench.pick_devices("tpu")
