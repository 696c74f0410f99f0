"""Parameter validation: bad values are refused with one message naming value and source."""

import pytest

from swingjax.sim.params import CONTROL_HZ, ParamError, SimParams, iter_leaves, validate, with_values


@pytest.mark.parametrize("dotted, value, needle", [
    ("observer.q_w", -1e-4, "observer.q_w = -0.0001"),
    ("observer.q_d", -1.0, "observer.q_d"),
    ("observer.r_meas", 0.0, "observer.r_meas = 0"),
    ("observer.r_meas", -3.0, "observer.r_meas"),
    ("damper.theta_max_rad", 0.0, "damper.theta_max_rad = 0"),
    ("damper.theta_max_rad", -0.2, "damper.theta_max_rad"),
    ("payload.cable_length_m", 0.0, "payload.cable_length_m = 0"),
    ("payload.mass_kg", float("nan"), "not a finite number"),
    ("airframe.mass_kg", -1.0, "airframe.mass_kg"),
])
def test_bad_values_are_refused(dotted, value, needle):
    with pytest.raises(ParamError) as e:
        with_values(SimParams(), {dotted: value}, {dotted: "--flag"})
    msg = str(e.value)
    assert needle in msg and "(--flag)" in msg and "\n" not in msg


def test_w_min_must_be_below_w_max():
    with pytest.raises(ParamError, match="w_min_rad_s .* must be below"):
        with_values(SimParams(), {"observer.w_min_rad_s": 6.0})


def test_unknown_name_is_refused():
    with pytest.raises(ParamError, match="unknown parameter 'observer.q_x'"):
        with_values(SimParams(), {"observer.q_x": 1.0})


def test_defaults_are_valid_and_documented():
    validate(SimParams())
    for group, name, _, meta in iter_leaves(SimParams()):
        assert meta.get("unit") and meta.get("source"), f"{group}.{name} lacks unit/source"


def test_params_import_no_jax_and_become_pytrees_when_jax_loads():
    """The command line checks values before JAX is imported; JAX still sees every leaf after."""
    import subprocess
    import sys
    code = ("import sys; from swingjax.sim.params import SimParams, iter_leaves, with_values; "
            "assert 'jax' not in sys.modules; "
            "p = with_values(SimParams(), {'damper.kc': 0.1}); import jax; "
            "n = len(jax.tree.leaves(p)); assert n == len(list(iter_leaves(p))), n; "
            "print(float(jax.jit(lambda q: q.damper.kc * 2)(p)))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert abs(float(r.stdout) - 0.2) < 1e-6


def test_ranges_are_the_exported_ones():
    """One source of ranges: a Q_W that export refuses is refused by the simulator too."""
    with pytest.raises(ParamError, match="observer.q_w = 1e\\+30"):
        with_values(SimParams(), {"observer.q_w": 1e30})
    with pytest.raises(ParamError, match="observer.r_meas"):
        with_values(SimParams(), {"observer.r_meas": 2000.0})


def test_observer_dt_must_be_the_control_period():
    """The rollout steps the observer at CONTROL_HZ: its default dt_s is that period, and another
    is refused with one message naming the value, the rate and the source."""
    assert SimParams().observer.dt_s == 1.0 / CONTROL_HZ
    with pytest.raises(ParamError) as e:
        with_values(SimParams(), {"observer.dt_s": 0.02}, {"observer.dt_s": "--set"})
    msg = str(e.value)
    assert "observer.dt_s = 0.02 s" in msg and f"1/{CONTROL_HZ} Hz" in msg and "(--set)" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("value, why", [
    (1.4, ""), (50.0, ""),                                      # the upper end is inside
    (0.0, "below the model's range (> 0 kg)"),                  # airframe.mass_kg's lower end is open
    (50.5, "above the model's range (<= 50 kg)"),
    (float("nan"), "not a finite number"),
])
def test_out_of_range_says_why_for_one_value(value, why):
    # The readers of foreign values (a log's PARM, a profile's ArduPilot table) note it, not raise.
    from swingjax.sim.params import field_meta, out_of_range
    assert out_of_range(value, field_meta("airframe", "mass_kg")) == why
