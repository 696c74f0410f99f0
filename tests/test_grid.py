"""Sweep names, range syntax and grids: parsed exactly, refused clearly."""

import numpy as np
import pytest

from swingjax.engine import grid


def test_linear_log_and_list_ranges():
    a = grid.parse_axis("kc=0:0.6:13")
    assert a.values == pytest.approx(tuple(np.linspace(0, 0.6, 13)))
    q = grid.parse_axis("qw=log:1e-4:1e-1:10")
    assert q.log and q.values[0] == pytest.approx(1e-4) and q.values[-1] == pytest.approx(1e-1)
    assert np.allclose(np.diff(np.log10(q.values)), 1.0 / 3.0)
    assert grid.parse_axis("mass=0.134,0.378").values == (0.134, 0.378)


def test_name_alone_sweeps_its_documented_default_range():
    for name, sw in grid.SWEEPABLE.items():
        axis = grid.parse_axis(name)
        assert len(axis.values) >= 2, name
        grid.check_values(name, axis.values, "default")  # every default range is valid


@pytest.mark.parametrize("text, fragment", [
    ("foo", "valid names: "),
    ("kc=0:1", "expected START:STOP:COUNT"),
    ("kc=0:0.6:0", "count '0' must be a positive integer"),
    ("kc=0:0.6:2.5", "count '2.5'"),
    ("qw=log:0:1:3", "positive ends"),
    ("qw=log:1e-3:1e-1", "expected log:START:STOP:COUNT"),
    ("mass=0.1,,0.2", "empty value"),
    ("mass=0.1,abc", "'abc' is not a number"),
    ("length=0,1", "payload.cable_length_m = 0 m must be > 0"),
    ("kc=0.1,0.1", "repeated values"),
    ("w_init=nan,0.5", "not a finite number"),
])
def test_malformed_ranges_are_refused_with_one_line(text, fragment):
    with pytest.raises(grid.GridError) as e:
        grid.parse_axis(text)
    msg = str(e.value)
    assert fragment in msg and "\n" not in msg
    assert text.partition("=")[0] in msg


def test_unknown_name_lists_every_valid_name():
    with pytest.raises(grid.GridError) as e:
        grid.parse_axis("kcc=0,1")
    for name in grid.SWEEPABLE:
        assert name in str(e.value)


def test_full_grid_is_the_product_first_axis_slowest():
    pts = grid.full_grid([grid.parse_axis("kc=0,0.3"), grid.parse_axis("mass=0.1,0.2,0.3")])
    assert pts.shape == (6, 2)
    assert pts[:3, 0].tolist() == [0.0, 0.0, 0.0] and pts[:3, 1].tolist() == [0.1, 0.2, 0.3]


@pytest.mark.parametrize("method", ["random", "sobol"])
def test_sampled_points_stay_in_the_box_and_log_axes_spread_in_decades(method):
    axes = [grid.parse_axis("kc=0:0.6:2"), grid.parse_axis("qw=log:1e-4:1e-1:2")]
    pts = grid.sampled(axes, method, 256, seed=3)
    assert pts.shape == (256, 2)
    assert pts[:, 0].min() >= 0 and pts[:, 0].max() <= 0.6
    assert pts[:, 1].min() >= 1e-4 and pts[:, 1].max() <= 1e-1
    # log-uniform: about a third of the points in each decade
    frac = np.mean(pts[:, 1] < 1e-3)
    assert 0.25 < frac < 0.42
    again = grid.sampled(axes, method, 256, seed=3)
    assert np.array_equal(pts, again)  # reproducible: resume must see the same points


def test_user_units_are_converted_to_the_parameter_leaf():
    assert grid.leaf_values("w_init", [0.5])["observer.w_init_rad_s"] == pytest.approx(2 * np.pi * 0.5)
    tied = grid.leaf_values("vehicle_mass", [2.0])
    assert set(tied) == {"airframe.mass_kg", "observer.mass_kg"}


def test_a_setting_by_name_and_value_is_the_parsed_text_without_the_text():
    """grid.setting(name, value) gives what fixed_settings gives for NAME=VALUE: the leaf in its own
    unit (w_init Hz -> rad/s), tied leaves included (vehicle_mass: the observer's m_Q too)."""
    for name, value in (("w_init", 0.55), ("vehicle_mass", 2.0), ("damper.fade_th_n", 0.3), ("kc", 0.1)):
        assert grid.setting(name, value) == grid.fixed_settings([f"{name}={value!r}"])
    assert grid.setting("w_init", 0.5) == {"observer.w_init_rad_s": 0.5 * 2 * np.pi}
    assert grid.setting("airframe.mass_kg", 2.0) == {"airframe.mass_kg": 2.0, "observer.mass_kg": 2.0}
    with pytest.raises(grid.GridError, match=r"^fixed.x: unknown name 'nope.x'"):
        grid.setting("nope.x", 1.0, where="fixed.x")


def test_named_modes_and_scenarios_are_traced_leaves():
    assert grid.mode_setting("corr_mode", "desired") == ("flight.corr_mode", 2.0)
    assert grid.scenario_settings("zigzag", 6.0) == {"scenario.path": 1.0, "scenario.kick_force_n": 0.0,
                                                     "scenario.zigzag_start_s": 6.0}
    with pytest.raises(grid.GridError, match=r"--scenario 'loop': expected one of hover-kick, zigzag, pump-release"):
        grid.scenario_settings("loop")
    from swingjax.engine.spec import scenario_name
    assert [scenario_name(v) for v in grid.SCENARIOS.values()] == list(grid.SCENARIOS)
