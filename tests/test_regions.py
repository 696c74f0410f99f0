"""Tests of swingjax.study.regions on synthetic sweep tables whose boundaries are known analytically.

Damping table: tau_off(m) = 3 + 2 m, ratio(k_c, m, L) = 1 - A k_c + B k_c^2 m (L / L_MAX), so at the
longest cable (the worst case over L) the ratio exceeds 1 + neutral above the positive root of
B m k^2 - A k - neutral = 0, and is smallest at k = A / (2 B m). One seed in three diverges above
k_c = DIV0 - DIV1 m. Convergence table: each Q_W converges in all seeds at and above a known
length and in a known fraction below it.
"""

import itertools

import matplotlib.image
import numpy as np
import pandas as pd
import pytest

from swingjax.engine import grid
from swingjax.study import maps, regions

DEFAULTS = {"kc": 0.0, "qw": 0.0005, "length": 1.04, "mass": 0.378, "rmeas": 46.0, "inn_max": 0.7,
            "w_init": 0.6, "theta_max": 0.5, "pred_time": 0.0, "vehicle_mass": 1.4, "vibration": 3.2,
            "thrust_mismatch": 0.0, "input_tc": 0.15, "ang_p": 4.5, "pos_p": 1.0, "vel_p": 2.0}
METRIC_DEFAULTS = {"tau_s": 4.0, "tau_r2": 0.9, "residual_c_m": 0.01, "swing_freq_hz": 0.48,
                   "fft_freq_hz": 0.48, "pendulum_freq_hz": 0.49, "free_vehicle_freq_hz": 0.55,
                   "ekf_freq_hz": 0.48, "ekf_fft_diff_hz": 0.001, "ekf_fft_diff_pct": 0.2,
                   "convergence_time_s": 5.0, "converged": True, "drel_rms_m": 0.05, "drel_max_m": 0.2,
                   "max_tilt_deg": 5.0, "max_cable_angle_deg": 10.0, "max_corr_deg": 1.0, "diverged": False}

A, B = 2.0, 14.0
DIV0, DIV1 = 0.5, 0.3
KC = np.round(np.linspace(0.0, 0.6, 13), 10)
MASSES = (0.134, 0.378, 0.421, 0.471)
LENGTHS = (0.74, 1.04)
SEED_SCATTER = (0.97, 1.00, 1.03)       # symmetric: the median of each condition is exact


def table(grid: dict, metrics, seeds: int) -> pd.DataFrame:
    """Full grid x seeds; `metrics(row, seed)` returns the metric columns that differ from defaults."""
    names = list(grid)
    rows = []
    for point, values in enumerate(itertools.product(*(grid[n] for n in names))):
        for seed in range(seeds):
            row = {"point": point, "seed": seed, **DEFAULTS, **dict(zip(names, values)), **METRIC_DEFAULTS}
            row.update(metrics(row, seed))
            rows.append(row)
    frame = pd.DataFrame(rows)
    frame["extra_float_metric"] = 1.0   # the schema allows unknown float columns; they must be ignored
    return frame.astype({"point": "int64", "seed": "int64", **{c: "float64" for c in DEFAULTS}})


def known_ratio(kc, mass, length):
    return 1.0 - A * kc + B * kc ** 2 * mass * (length / max(LENGTHS))


def damping_metrics(row, seed):
    kc, m, L = row["kc"], row["mass"], row["length"]
    diverged = seed == 0 and kc > DIV0 - DIV1 * m
    tau = (3.0 + 2.0 * m) * known_ratio(kc, m, L) * SEED_SCATTER[seed]
    return {"tau_s": np.nan if diverged else tau, "diverged": diverged}


def damping_table(masses=MASSES, lengths=LENGTHS, kc=KC):
    return table({"kc": kc, "mass": masses, "length": lengths}, damping_metrics, seeds=3)


def known_largest_safe_kc(mass):
    """Largest grid k_c below both the analytic 'hurts' root and the divergence line."""
    hurts = (A + np.sqrt(A ** 2 + 4 * B * mass * regions.NEUTRAL_BAND)) / (2 * B * mass)
    limit = min(hurts, DIV0 - DIV1 * mass)
    assert np.min(np.abs(KC - limit)) > 1e-3, "a grid point sits on the boundary; pick other constants"
    return float(KC[KC < limit].max())


def known_best_kc(mass):
    """The grid point nearest the parabola's vertex A / (2 B m), within the safe range."""
    safe = KC[KC <= known_largest_safe_kc(mass)]
    return float(safe[np.argmin(np.abs(safe - A / (2 * B * mass)))])


# --- convergence ---------------------------------------------------------------------------
QWS = (1e-4, 5e-4, 1e-3, 5e-3, 1e-2)
CONV_LENGTHS = (0.28, 0.40, 0.74, 1.04)
CONV_SEEDS = 8
# Known boundary: the shortest length from which every longer one converges (NaN: none).
# 1e-4 converges at 0.28 but not at 0.40, so the contiguous rule must answer 0.74; 5e-3 at 0.28
# converges in exactly half the seeds, which counts (rate >= 0.5).
SHORTEST = {1e-4: 0.74, 5e-4: 0.40, 1e-3: 0.40, 5e-3: 0.28, 1e-2: np.nan}
SEEDS_CONVERGED = {(1e-4, 0.40): 2, (5e-4, 0.28): 2, (1e-3, 0.28): 1, (5e-3, 0.28): 4}


def known_converged_seeds(qw, length):
    if qw == 1e-2:
        return 3
    return SEEDS_CONVERGED.get((qw, length), CONV_SEEDS)


def known_time(qw, length):
    return 2.0 + 0.002 / qw + length


def known_error_pct(qw):
    return 2000.0 * qw


def convergence_metrics(row, seed):
    converged = seed < known_converged_seeds(row["qw"], row["length"])
    t = known_time(row["qw"], row["length"]) + 0.1 * (seed - 3.5)   # symmetric about known_time
    return {"converged": converged, "convergence_time_s": t if converged else np.nan,
            "ekf_fft_diff_pct": known_error_pct(row["qw"]) * (1 + 0.01 * (seed - 3.5))}


def convergence_table(qws=QWS, lengths=CONV_LENGTHS, **extra):
    return table({"qw": qws, "length": lengths, **extra}, convergence_metrics, seeds=CONV_SEEDS)


# ------------------------------------------------------------------------------------------
# tau ratio and regions
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def damping():
    return damping_table()


def test_labels_take_their_units_from_the_sweep_names():
    assert regions.sweep_names() == tuple(grid.SWEEPABLE)
    assert set(regions.SYMBOLS) | regions.BARE <= set(grid.SWEEPABLE)   # no symbol of a name that is gone
    assert regions.label("kc") == "k_c [rad/(m/s^2)]" and regions.label("mass", 0.378) == "m_L = 0.378 kg"
    assert regions.label("fade_th", 0.3) == "fade_th = 0.3 N"             # no symbol: the name, grid's unit
    assert regions.label("ang_p", 4.5) == "ATC_ANG_P = 4.5" and regions.label("gate_nis") == "gate_nis"
    for name, sweepable in grid.SWEEPABLE.items():
        shown = sweepable.unit not in ("-", "enum", "flag") and name not in regions.BARE
        assert regions.unit(name) == (sweepable.unit if shown else "")


def test_tau_ratio_per_condition_equals_the_known_ratio(damping):
    ratios = regions.tau_ratio(damping)
    assert list(ratios.columns[:3]) == ["kc", "length", "mass"]   # grid.SWEEPABLE's order
    assert len(ratios) == len(KC) * len(MASSES) * len(LENGTHS)
    calm = ratios[ratios["region"] != "diverged"]
    np.testing.assert_allclose(calm["ratio"], known_ratio(calm["kc"], calm["mass"], calm["length"]), rtol=1e-12)
    np.testing.assert_allclose(calm["tau_off_s"], 3.0 + 2.0 * calm["mass"], rtol=1e-12)
    assert (ratios["n_seeds"] == 3).all() and (ratios["n_rollouts"] == 3).all()


def test_regions_follow_the_known_formula(damping):
    ratios = regions.tau_ratio(damping)
    r = known_ratio(ratios["kc"], ratios["mass"], ratios["length"])
    div = ratios["kc"] > DIV0 - DIV1 * ratios["mass"]
    expected = np.where(div, "diverged", np.where(r < 1 - regions.NEUTRAL_BAND, "helps",
                                                  np.where(r > 1 + regions.NEUTRAL_BAND, "hurts", "neutral")))
    np.testing.assert_array_equal(ratios["region"], expected)
    np.testing.assert_allclose(ratios.loc[div, "diverged_frac"], 1 / 3)
    assert {"helps", "neutral", "hurts", "diverged"} <= set(ratios["region"])


def test_pooled_by_columns_use_the_kc0_rows_of_the_same_values(damping):
    # by = [kc, mass]: the two lengths enter the same medians, on and off alike.
    pooled = regions.tau_ratio(damping[damping["kc"] <= 0.2], by=["kc", "mass"])
    assert len(pooled) == 5 * len(MASSES)
    row = pooled[(pooled["kc"] == 0.1) & (pooled["mass"] == 0.378)].iloc[0]
    taus = [(3 + 2 * 0.378) * known_ratio(0.1, 0.378, L) * s for L in LENGTHS for s in SEED_SCATTER]
    assert row["tau_on_s"] == pytest.approx(np.median(taus), rel=1e-12)
    assert row["tau_off_s"] == pytest.approx(3 + 2 * 0.378, rel=1e-12)
    assert row["n_rollouts"] == 6


def test_infinite_tau_is_no_decay_not_a_number():
    def metrics(row, seed):
        kc, m = row["kc"], row["mass"]
        off_decays = m < 0.3                       # the light payload decays passively, the heavy one not
        if kc == 0:
            return {"tau_s": 4.0 if off_decays else np.inf}
        if kc == 0.1:
            return {"tau_s": 3.0}                  # decays with the damper in both cases
        return {"tau_s": np.inf}                   # k_c = 0.2: no decay in either case
    df = table({"kc": (0.0, 0.1, 0.2), "mass": (0.2, 0.4)}, metrics, seeds=3)
    ratios = regions.tau_ratio(df).set_index(["kc", "mass"])
    assert ratios.loc[(0.1, 0.2), "region"] == "helps"
    assert ratios.loc[(0.1, 0.4), "ratio"] == 0.0 and ratios.loc[(0.1, 0.4), "region"] == "helps"
    assert ratios.loc[(0.2, 0.2), "ratio"] == np.inf and ratios.loc[(0.2, 0.2), "region"] == "hurts"
    assert np.isnan(ratios.loc[(0.2, 0.4), "ratio"]) and ratios.loc[(0.2, 0.4), "region"] == "no decay"
    assert ratios.loc[(0.0, 0.4), "ratio"] == 1.0 and ratios.loc[(0.0, 0.4), "region"] == "neutral"
    bound = regions.kc_boundary(regions.tau_ratio(df), along="mass").set_index("mass")
    assert bound.loc[0.4, "largest_safe_kc"] == 0.1 and bound.loc[0.4, "first_unsafe_region"] == "no decay"


# ------------------------------------------------------------------------------------------
# k_c boundary
# ------------------------------------------------------------------------------------------

def test_kc_boundary_per_mass_is_the_known_one(damping):
    bound = regions.kc_boundary(regions.tau_ratio(damping), along="mass").set_index("mass")
    for m in MASSES:
        assert bound.loc[m, "largest_safe_kc"] == pytest.approx(known_largest_safe_kc(m)), m
        assert bound.loc[m, "best_kc"] == pytest.approx(known_best_kc(m)), m
        assert bound.loc[m, "best_ratio"] == pytest.approx(known_ratio(known_best_kc(m), m, max(LENGTHS)))
        assert bound.loc[m, "aggregated"] == "length"
    # The heavy payload is limited by the 'hurts' root, the light one by divergence.
    assert bound.loc[0.471, "first_unsafe_region"] == "hurts"
    assert "at L = 1.04 m" in bound.loc[0.471, "limited_by"]
    assert bound.loc[0.134, "first_unsafe_region"] == "diverged"
    # The paper's finding in this synthetic world: heavier payload, smaller safe k_c.
    assert known_largest_safe_kc(0.471) < known_largest_safe_kc(0.134)


def test_kc_boundary_takes_the_worst_length():
    # At the short cable alone the boundary lies further out than at the worst (long) cable.
    df = damping_table()
    short = regions.kc_boundary(regions.tau_ratio(df[df["length"] == 0.74]), along="mass").set_index("mass")
    both = regions.kc_boundary(regions.tau_ratio(df), along="mass").set_index("mass")
    assert short.loc[0.471, "largest_safe_kc"] > both.loc[0.471, "largest_safe_kc"]


def test_other_sweepable_columns_are_aggregated_not_pooled():
    # fade_th is sweepable (grid.SWEEPABLE) though not in the table contract's list: at 1.0 N the
    # correction fades out (ratio 1); the worst case over it must be reported, and named.
    df = damping_table(lengths=(1.04,))
    faded = df.assign(fade_th=1.0, tau_s=3.0 + 2.0 * df["mass"], diverged=False)
    both = pd.concat([df.assign(fade_th=0.3), faded], ignore_index=True)
    assert "fade_th" in regions.swept_columns(both)
    bound = regions.kc_boundary(regions.tau_ratio(both), along="mass").set_index("mass")
    assert (bound["aggregated"] == "fade_th").all()
    assert bound.loc[0.471, "largest_safe_kc"] == pytest.approx(known_largest_safe_kc(0.471))
    assert (bound["best_ratio"] == 1.0).all()           # faded everywhere: nothing helps in the worst case


def test_kc_boundary_needs_every_kc_below_it_safe():
    def metrics(row, seed):                       # hurts at 0.1 only, helps again above
        return {"tau_s": {0.0: 4.0, 0.1: 5.0}.get(row["kc"], 2.0)}
    df = table({"kc": (0.0, 0.1, 0.2, 0.3)}, metrics, seeds=2)
    bound = regions.kc_boundary(regions.tau_ratio(df))
    assert bound["largest_safe_kc"].iloc[0] == 0.0
    assert bound["first_unsafe_kc"].iloc[0] == 0.1 and bound["first_unsafe_region"].iloc[0] == "hurts"


def test_missing_kc_zero_is_refused(damping):
    with pytest.raises(regions.RegionError, match="no k_c = 0 rows"):
        regions.tau_ratio(damping[damping["kc"] > 0])


def test_condition_without_passive_twin_is_refused(damping):
    lonely = damping[~((damping["kc"] == 0) & (damping["mass"] == 0.421))]
    with pytest.raises(regions.RegionError, match="m_L = 0.421 kg"):
        regions.tau_ratio(lonely)


def test_missing_column_is_refused(damping):
    with pytest.raises(regions.RegionError, match="'tau_s'"):
        regions.tau_ratio(damping.drop(columns=["tau_s"]))
    with pytest.raises(regions.RegionError, match="'converged'"):
        regions.convergence(damping.drop(columns=["converged"]))


# ------------------------------------------------------------------------------------------
# convergence
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def conv_df():
    return convergence_table()


def test_convergence_figures_are_the_known_ones(conv_df):
    conv = regions.convergence(conv_df).set_index(["qw", "length"])
    for qw, L in itertools.product(QWS, CONV_LENGTHS):
        n = known_converged_seeds(qw, L)
        assert conv.loc[(qw, L), "convergence_rate"] == pytest.approx(n / CONV_SEEDS)
        expected_time = known_time(qw, L) if n == CONV_SEEDS else (np.inf if n < CONV_SEEDS / 2 else None)
        if expected_time is not None:
            assert conv.loc[(qw, L), "median_convergence_time_s"] == pytest.approx(expected_time)
        assert conv.loc[(qw, L), "median_abs_error_pct"] == pytest.approx(known_error_pct(qw))


def test_convergence_boundary_is_the_known_one(conv_df):
    bound = regions.length_boundary(regions.convergence(conv_df)).set_index("qw")
    for qw, shortest in SHORTEST.items():
        got = bound.loc[qw, "shortest_converging_length_m"]
        assert (np.isnan(got) and np.isnan(shortest)) or got == shortest, qw
    assert bound.loc[1e-4, "failing_lengths_m"] == "0.4"
    assert bound.loc[1e-2, "failing_lengths_m"] == "0.28,0.4,0.74,1.04"


def test_diverged_rollout_counts_as_not_converged(conv_df):
    df = conv_df.copy()
    df.loc[(df["qw"] == 1e-3) & (df["length"] == 1.04) & (df["seed"] < 5), "diverged"] = True
    conv = regions.convergence(df).set_index(["qw", "length"])
    assert conv.loc[(1e-3, 1.04), "convergence_rate"] == pytest.approx(3 / 8)
    assert np.isnan(regions.length_boundary(regions.convergence(df)).set_index("qw").loc[1e-3, "shortest_converging_length_m"])


# ------------------------------------------------------------------------------------------
# the writer
# ------------------------------------------------------------------------------------------

def _assert_png(path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.image.imread(path).shape[0] > 100


def test_write_damping_maps(tmp_path, damping):
    paths = maps.write(tmp_path, damping)
    names = {p.name for p in paths}
    assert {"tau_ratio_kc_mass.png", "tau_ratio_kc_length.png", "boundaries.csv", "summary.md",
            "tau_ratio.csv", "convergence_length.png"} <= names
    for p in paths:
        assert p.parent == tmp_path / "regions" and p.exists()
    _assert_png(tmp_path / "regions" / "tau_ratio_kc_mass.png")
    assert not list((tmp_path / "regions").glob("*.tmp"))
    bounds = pd.read_csv(tmp_path / "regions" / "boundaries.csv")
    kc_mass = bounds[bounds["map"] == "kc_mass"].set_index("axis_value")
    for m in MASSES:
        assert kc_mass.loc[m, "boundary_value"] == pytest.approx(known_largest_safe_kc(m))
    summary = (tmp_path / "regions" / "summary.md").read_text()
    assert f"largest safe k_c at m_L = 0.471 kg: {known_largest_safe_kc(0.471):g}" in summary
    assert "gain excess at heavy mass: **visible**" in summary
    assert "worst case" in summary and str(len(damping)) in summary


def test_write_convergence_map_reads_the_table_from_disk(tmp_path, conv_df):
    conv_df.to_parquet(tmp_path / "runs.parquet", index=False)
    paths = maps.write(tmp_path)
    assert "convergence_qw_length.png" in {p.name for p in paths}
    _assert_png(tmp_path / "regions" / "convergence_qw_length.png")
    bounds = pd.read_csv(tmp_path / "regions" / "boundaries.csv").set_index("axis_value")
    assert bounds.loc[5e-4, "boundary_value"] == 0.40
    summary = (tmp_path / "regions" / "summary.md").read_text()
    assert "non-convergence at short L: **visible**" in summary
    assert "L >= 0.4 m, not at L = 0.28 m" in summary


def test_write_one_dimensional_sweeps_draw_lines(tmp_path):
    maps.write(tmp_path, damping_table())                 # an earlier 2-D sweep into the same folder
    df = damping_table(masses=(0.471,), lengths=(1.04,))
    summary_md = tmp_path / "regions" / "summary.md"
    summary_md.write_text("edited by hand")
    with pytest.raises(regions.RegionError, match="exists; pass --force"):   # the rule of every output
        maps.write(tmp_path, df)
    assert summary_md.read_text() == "edited by hand"
    names = {p.name for p in maps.write(tmp_path, df, force=True)}
    assert "tau_ratio_kc.png" in names and not any("kc_mass" in n for n in names)
    assert sorted(p.name for p in (tmp_path / "regions").iterdir()) == sorted(names)   # stale maps removed
    _assert_png(tmp_path / "regions" / "tau_ratio_kc.png")
    summary = (tmp_path / "regions" / "summary.md").read_text()
    assert f"largest safe k_c: {known_largest_safe_kc(0.471):g}" in summary
    assert "gain excess at heavy mass: **not covered**" in summary


def test_write_not_visible_when_the_mass_does_not_matter(tmp_path):
    df = damping_table(masses=(0.378, 0.471), lengths=(1.04,))
    df["tau_s"] = np.where(df["kc"] == 0, 4.0, 3.0)     # helps everywhere, independent of mass
    df["diverged"] = False
    maps.write(tmp_path, df)
    assert "gain excess at heavy mass: **not visible**" in (tmp_path / "regions" / "summary.md").read_text()


def test_write_refuses_a_sweep_with_nothing_to_map(tmp_path):
    df = table({"vibration": (2.0, 3.0)}, lambda row, seed: {}, seeds=2)
    with pytest.raises(regions.RegionError, match="nothing to map"):
        maps.write(tmp_path, df)
    with pytest.raises(regions.RegionError, match="no sweep table"):
        maps.write(tmp_path / "missing")
