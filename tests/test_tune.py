"""Tests of swingjax.study.tune on the synthetic sweeps of test_regions (known ratios, known convergence)."""

import tomllib

import numpy as np
import pytest

from swingjax.study.tune import TuneError, parse_band, to_toml, tune, write_tuned
from test_regions import (CONV_LENGTHS, KC, LENGTHS, convergence_table, damping_metrics, damping_table,
                          known_error_pct,
                          known_largest_safe_kc, known_ratio, known_time, table)


def expected_kc(masses, margin):
    """From the formula: the safe limit over the band, the margin, then the smallest worst ratio."""
    limit = margin * min(known_largest_safe_kc(m) for m in masses)
    grid = KC[(KC > 0) & (KC <= limit + 1e-12)]
    worst = [max(known_ratio(k, m, max(LENGTHS)) for m in masses) for k in grid]
    return float(grid[int(np.argmin(worst))]), float(min(worst))


@pytest.fixture(scope="module")
def damping():
    return damping_table()


# ------------------------------------------------------------------------------------------
# k_c
# ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("band, masses, margin", [
    ((0.471, 0.471), (0.471,), 0.7),                      # a grid value: the band is that mass alone
    ((0.40, 0.45), (0.378, 0.421, 0.471), 0.7),           # between grid values: the neighbours count
    ((0.134, 0.471), (0.134, 0.378, 0.421, 0.471), 0.4),  # a tight margin binds the pick
])
def test_tune_finds_the_known_kc(damping, band, masses, margin):
    result = tune(damping, mass_band=band, margin=margin)
    kc, worst = expected_kc(masses, margin)
    assert result["values"]["kc"] == pytest.approx(kc)
    assert result["kc"]["worst_ratio"] == pytest.approx(worst)
    assert result["kc"]["largest_safe_kc"] == pytest.approx(min(known_largest_safe_kc(m) for m in masses))
    assert result["kc"]["kc_limit"] == pytest.approx(margin * result["kc"]["largest_safe_kc"])
    assert result["kc"]["worst_at"]["length"] == max(LENGTHS)        # the longer cable is the worse one
    assert result["band"]["mass_values_kg"] == list(masses)
    assert result["band"]["length_values_m"] == list(LENGTHS)
    assert result["band"]["n_rollouts"] == len(KC) * len(masses) * len(LENGTHS) * 3
    assert result["qw"]["tuned"] is False and "qw" not in result["values"]


def test_margin_binds_below_the_unconstrained_optimum(damping):
    free = tune(damping, mass_band=(0.134, 0.134), margin=1.0)["values"]["kc"]
    tight = tune(damping, mass_band=(0.134, 0.134), margin=0.5)["values"]["kc"]
    assert tight < free and tight <= 0.5 * known_largest_safe_kc(0.134)


def heavy_hurts_table():
    """ratio = 1 + 8 k_c (m - 0.4): helps below m = 0.4, hurts from k_c = 0.1 at 0.471 kg and 0.6 kg."""
    def metrics(row, seed):
        return {"tau_s": 4.0 * (1 + 8 * row["kc"] * (row["mass"] - 0.4))}
    return table({"kc": (0.0, 0.1, 0.2, 0.3), "mass": (0.134, 0.378, 0.471, 0.6)}, metrics, seeds=2)


def test_tune_refuses_an_all_unsafe_band_naming_the_part():
    df = heavy_hurts_table()
    with pytest.raises(TuneError, match=r"^no safe k_c for m_L in \[0.45, 0.6\] kg: hurts from "
                                          r"k_c = 0.1 at m_L = 0.6 kg \(tau 4.64 s against 4 s passive, "
                                          r"ratio 1.16\); try: smaller gains \(--param kc=0:0.05:5\) and "
                                          r"let the observer follow.*R_MEAS 1-4.6"):
        tune(df, mass_band=(0.45, 0.6))
    light = tune(df, mass_band=(0.134, 0.378))     # the same sweep is fine for light payloads
    assert light["values"]["kc"] == 0.2 and light["kc"]["worst_at"] == {"mass": 0.378}


def test_tune_refuses_bands_outside_the_sweep(damping):
    with pytest.raises(TuneError, match=r"m_L in \[0.1, 0.5\] kg reaches outside the sweep, which covers "
                                          r"0.134-0.471 kg"):
        tune(damping, mass_band=(0.1, 0.5))
    with pytest.raises(TuneError, match="lo > hi"):
        tune(damping, length_band=(1.0, 0.8))
    with pytest.raises(TuneError, match="margin"):
        tune(damping, margin=1.5)


def test_tune_refuses_when_nothing_helps_or_the_margin_is_too_tight():
    def metrics(row, seed):
        return {"tau_s": 4.0}                            # the damper changes nothing
    flat = table({"kc": (0.0, 0.1, 0.2)}, metrics, seeds=2)
    with pytest.raises(TuneError, match="no k_c shortens the decay across the whole sweep"):
        tune(flat)
    with pytest.raises(TuneError, match="sweep finer k_c"):
        tune(flat, margin=0.3)


def test_tune_refuses_a_diverging_passive_run():
    def metrics(row, seed):
        return {"diverged": row["mass"] > 0.4 and seed == 1}
    df = table({"kc": (0.0, 0.1), "mass": (0.3, 0.5)}, metrics, seeds=2)
    with pytest.raises(TuneError, match=r"passive runs \(k_c = 0\) already diverged at m_L = 0.5 kg"):
        tune(df)


def test_tune_refuses_a_sweep_without_kc_zero(damping):
    with pytest.raises(TuneError, match="no k_c = 0 rows"):
        tune(damping[damping["kc"] > 0])


# ------------------------------------------------------------------------------------------
# Q_W
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def conv():
    return convergence_table()


def test_tune_finds_the_known_qw(conv):
    # L >= 0.74 m: Q_W <= 5e-3 converge everywhere; errors 0.2, 1, 2, 10 %; the fastest within 3 % is 1e-3.
    result = tune(conv, length_band=(0.74, 1.04))
    assert result["values"] == {"qw": 1e-3}
    q = result["qw"]
    assert q["worst_median_convergence_time_s"] == pytest.approx(known_time(1e-3, 1.04))
    assert q["worst_median_abs_error_pct"] == pytest.approx(known_error_pct(1e-3))
    assert q["worst_convergence_rate"] == 1.0 and "fallback" not in q
    assert result["kc"]["tuned"] is False


def test_tune_qw_falls_back_clearly(conv):
    strict = tune(conv, length_band=(0.74, 1.04), error_max_pct=0.1)
    assert strict["values"]["qw"] == 1e-4 and "smallest worst-case error" in strict["qw"]["fallback"]
    # Down to 0.28 m no Q_W converges in 90 % everywhere; 5e-3 still does in half the seeds.
    short = tune(conv, length_band=(0.28, 1.04))
    assert short["values"]["qw"] == 5e-3 and "highest worst-case rate (50%" in short["qw"]["fallback"]
    assert short["band"]["length_values_m"] == list(CONV_LENGTHS)


def test_tune_refuses_when_no_qw_converges(conv):
    bad = conv[conv["qw"].isin([1e-3, 1e-2])]
    with pytest.raises(TuneError, match=r"no Q_W converges in at least 50% of the seeds across "
                                          r"L in \[0.28, 0.28\] m: best is Q_W = 0.01 with 38%"):
        tune(bad, length_band=(0.28, 0.28))


def test_kc_is_judged_at_the_picked_qw():
    # At Q_W = 1e-3 (the faster observer, picked) the damper helps; at 5e-4 it hurts. Judged over
    # both, no k_c would be safe.
    def metrics(row, seed):
        sign = -1.0 if row["qw"] == 1e-3 else 1.0
        return {"tau_s": 4.0 * (1 + sign * row["kc"]), "convergence_time_s": 0.005 / row["qw"]}
    df = table({"kc": (0.0, 0.1, 0.2, 0.3), "qw": (5e-4, 1e-3)}, metrics, seeds=2)
    result = tune(df)
    assert result["values"] == {"kc": 0.2, "qw": 1e-3}
    assert result["kc"]["judged_at_qw"] == 1e-3 and result["qw"]["judged_on"] == "k_c = 0 rows"


# ------------------------------------------------------------------------------------------
# tuned.toml
# ------------------------------------------------------------------------------------------

def test_write_tuned_round_trips_through_tomllib(tmp_path, damping):
    result = tune(damping, mass_band=(0.40, 0.45), length_band=(0.74, 1.04))
    path = write_tuned(tmp_path, result)
    assert path == tmp_path / "tuned.toml"
    back = tomllib.loads(path.read_text())
    assert back["source"].pop("run_dir") == str(tmp_path.resolve())
    assert set(back.pop("provenance")) == {"content_sha256", "note"}   # the seal (tuned_file.seal)
    assert back == result
    assert back["values"]["kc"] == result["kc"]["value"]
    assert not list(tmp_path.glob("*.tmp"))


def test_toml_strings_and_special_floats_survive():
    data = {"a": {"text": 'quote " backslash \\ newline \n tab \t', "big": float("inf"), "n": 3,
                  "flag": True, "list": [1.5e-05, -2.0], "nested": {"key with space": "x"}}}
    assert tomllib.loads(to_toml(data)) == data


def test_parse_band():
    assert parse_band("0.42:0.47", "--mass") == (0.42, 0.47)
    with pytest.raises(TuneError, match="--mass: expected LO:HI"):
        parse_band("0.42-0.47", "--mass")
    with pytest.raises(TuneError, match="--length: band"):
        parse_band("1:nan", "--length")


# ------------------------------------------------------------------------------------------
# G* under the gain schedule (kc_mode 1)
# ------------------------------------------------------------------------------------------

def scheduled_table(kc=0.0, kc_mode=(1.0,)):
    """The damping table with G* (g_target) in k_c's place, every row scheduled: the known ratios
    of test_regions as functions of G*."""
    def metrics(row, seed):
        return damping_metrics({**row, "kc": row["g_target"]}, seed)
    return table({"g_target": tuple(KC), "mass": (0.134, 0.378, 0.421, 0.471), "length": LENGTHS,
                  "kc_mode": kc_mode, "kc": (kc,)}, metrics, seeds=3)


def test_scheduled_sweep_tunes_g_target_with_the_kc_criteria(damping):
    band = (0.40, 0.45)
    result = tune(scheduled_table(), mass_band=band)
    same = tune(damping, mass_band=band)       # the same figures with k_c in G*'s place
    assert result["values"] == {"g_target": same["values"]["kc"]}
    g_star = result["g_target"]
    assert g_star["largest_safe_kc"] == same["kc"]["largest_safe_kc"] and g_star["tuned"]
    assert g_star["worst_ratio"] == pytest.approx(same["kc"]["worst_ratio"])
    assert "G*" in g_star["criterion"]
    assert result["kc"]["tuned"] is False and "G* is tuned instead" in result["kc"]["reason"]
    assert "g_target" in result["source"]["swept"] and "kc" not in result["source"]["swept"]
    # what export reads back: the sweep name g_target maps to the applet's SWNG_G_TGT
    from swingjax.vehicle import export
    back = tomllib.loads(to_toml(result))
    assert export.tuned_values(back["values"], "tuned.toml") == {"damper.g_target": result["values"]["g_target"]}


def test_scheduled_sweep_refusals():
    with pytest.raises(TuneError, match=r"passive only with the fallback k_c and kc_min at 0; the sweep ran "
                                          r"k_c = 0.128, kc_min = 0: sweep again with --set kc=0"):
        tune(scheduled_table(kc=0.128))
    with pytest.raises(TuneError, match=r"kc_min = 0.02"):
        tune(scheduled_table(), kc_min=0.02)
    with pytest.raises(TuneError, match="mixes kc_mode 0 and 1"):
        tune(scheduled_table(kc_mode=(0.0, 1.0)))


def test_a_passive_swing_that_does_not_decay_picks_the_shortest_decay_not_the_smallest_kc():
    """tau_off = inf makes every ratio 0 (on the identified vehicle the kicked swing barely decays):
    the tie goes to the shorter tau_on, so the pick is the strongest safe gain within the margin."""
    def metrics(row, seed):
        return {"tau_s": float("inf") if row["kc"] == 0 else 8.0 - 20.0 * row["kc"]}
    df = table({"kc": (0.0, 0.02, 0.04, 0.06, 0.08), "mass": (0.2, 0.3)}, metrics, seeds=2)
    result = tune(df, margin=0.7)
    assert result["kc"]["worst_ratio"] == 0.0 and result["kc"]["largest_safe_kc"] == pytest.approx(0.08)
    assert result["values"]["kc"] == pytest.approx(0.04)          # <= 0.7 x 0.08, the shortest tau_on
