"""The engine's command: `bench`, closed-loop rollout-steps/s against the serial baseline. It takes
the parsed flags, refuses bad input before any JAX import (console.fail), runs the benchmark and
prints its answer; cli.py only declares the flags. (`simulate` and `sweep` compose settings from an
airframe profile and print a study's screen table: study/commands.py.)
"""

from __future__ import annotations

import math

from swingjax.sim.versions import DEFAULT_IMPL   # stdlib only
from swingjax.engine.console import check_impl, dumps, echo, fail, say


def bench(*, batch: str, device: str, duration: float, repeats: int, serial_rollouts: int, as_json: bool,
          impl: str = DEFAULT_IMPL) -> None:
    """Closed-loop rollout-steps/s against the serial mj_step baseline and raw batched mjx.step."""
    check_impl(impl)
    try:
        batches = [int(b) for b in batch.split(",")]
    except ValueError:
        fail(f"--batch {batch!r}: expected comma-separated positive integers")
    if not batches or min(batches) < 1:
        fail(f"--batch {batch!r}: expected comma-separated positive integers")
    from swingjax.engine.spec import BATCH_MAX
    if max(batches) > BATCH_MAX:
        fail(f"--batch {max(batches)}: more than the {BATCH_MAX} rollouts one call may batch")
    if not (math.isfinite(duration) and 6.0 <= duration <= 600.0):
        fail(f"--duration {duration:g} s must be between 6 and 600 (control ON is at 5 s)")
    if repeats < 1 or serial_rollouts < 1:
        fail("--repeats and --serial-rollouts must be positive")
    from swingjax.engine.bench import BenchError, format_report, run as run_bench   # JAX: the flags are checked
    try:
        result = run_bench(batches, device, duration, repeats, serial_rollouts, progress=say, impl=impl)
    except BenchError as e:
        fail(str(e))
    if as_json:
        echo(dumps(result))
    else:
        echo(format_report(result))
