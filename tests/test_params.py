"""Parameter validation: bad values are refused with one message naming value and source."""

import pytest

from swingjax import params as P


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
    with pytest.raises(P.ParamError) as e:
        P.with_values(P.SimParams(), {dotted: value}, {dotted: "--flag"})
    msg = str(e.value)
    assert needle in msg and "(--flag)" in msg and "\n" not in msg


def test_w_min_must_be_below_w_max():
    with pytest.raises(P.ParamError, match="w_min_rad_s .* must be below"):
        P.with_values(P.SimParams(), {"observer.w_min_rad_s": 6.0})


def test_unknown_name_is_refused():
    with pytest.raises(P.ParamError, match="unknown parameter 'observer.q_x'"):
        P.with_values(P.SimParams(), {"observer.q_x": 1.0})


def test_defaults_are_valid_and_documented():
    P.validate(P.SimParams())
    for group, name, _, meta in P.iter_leaves(P.SimParams()):
        assert meta.get("unit") and meta.get("source"), f"{group}.{name} lacks unit/source"
