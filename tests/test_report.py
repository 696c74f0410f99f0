"""Verdicts, statistics and trend checks of swingjax.study.report on synthetic runs tables, one test per
way a report used to claim more than its numbers (issue 16), and the plot's off-axis notes."""

import numpy as np
import pandas as pd
import pytest

from swingjax.study import plots, report

RNG = np.random.default_rng(16)


def runs(conditions: dict, n: int = 32) -> pd.DataFrame:
    """A runs table: {kc: dict(tau=array or callable, diverged=count, no_decay=count, ...)}."""
    rows = []
    for kc, spec in conditions.items():
        tau = np.asarray(spec["tau"], float) if "tau" in spec else np.full(n, 4.0)
        tau = np.resize(tau, n).copy()
        div = np.zeros(n, bool)
        div[:spec.get("diverged", 0)] = True
        nod = spec.get("no_decay", 0)
        tau[spec.get("diverged", 0):spec.get("diverged", 0) + nod] = np.inf
        for s in range(n):
            rows.append({"kc": kc, "seed": s, "tau_s": tau[s], "tau_r2": 0.9 if np.isfinite(tau[s]) else 0.1,
                         "diverged": bool(div[s]), "converged": bool(spec.get("converged", np.ones(n, bool))[s]),
                         "drel_rms_m": float(np.resize(spec.get("rms", [0.1]), n)[s]),
                         "convergence_time_s": float(np.resize(spec.get("conv", [5.0]), n)[s]),
                         "lean_feedback_gain": 0.8 * kc})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------------------------------
# summary: diverged and non-decaying rollouts out of the statistics, counted
# ------------------------------------------------------------------------------------------

def test_diverged_and_non_decaying_rollouts_are_left_out_of_tau_and_counted():
    # 97 % diverged (the online fork row): the mean of the finite values was 3.04 s and "agreed"
    tau = np.concatenate([[3.0], RNG.uniform(0.5, 9.0, 31)])   # diverged rollouts' fits read anything
    df = runs({0.0: {"tau": RNG.normal(4.0, 0.1, 32)},
               0.3: {"tau": tau[::-1], "diverged": 31},
               0.5: {"tau": RNG.normal(6.0, 0.5, 32), "diverged": 2, "no_decay": 3}})
    df.loc[df.kc == 0.3, "tau_s"] = np.r_[np.full(31, 0.82), 3.0]   # the fit of a +-1 m oscillation
    s = report.summarize(df, ["kc"]).set_index("kc")
    assert s.loc[0.3, "diverged.n"] == 31 and s.loc[0.3, "tau_s.n"] == 1
    assert s.loc[0.3, "tau_s.median"] == 3.0 and s.loc[0.3, "tau_s.mean"] == 3.0
    assert s.loc[0.5, "tau_s.no_decay"] == 3 and s.loc[0.5, "tau_s.n"] == 27
    assert s.loc[0.5, "tau_r2.n"] == 27 and s.loc[0.5, "tau_r2.median"] == 0.9   # r2 of the fit, likewise
    keep = df[(df.kc == 0.5) & ~df.diverged & np.isfinite(df.tau_s)]["tau_s"]
    assert s.loc[0.5, "tau_s.median"] == pytest.approx(keep.median())
    assert s.loc[0.5, "tau_s.std"] == pytest.approx(keep.std())
    # other measured figures leave out the diverged only; a parameter figure leaves out nothing
    assert s.loc[0.5, "drel_rms_m.n"] == 30 and s.loc[0.3, "lean_feedback_gain.n"] == 32


def test_the_sweep_screen_is_columns_of_the_summary():
    df = runs({0.0: {"tau": [4.0]}, 0.3: {"tau": [5.0, 6.0, 7.0, 8.0], "diverged": 2, "no_decay": 1}}, n=4)
    df["pivot_damping_1_s"] = 0.2
    df["ekf_fft_diff_pct"] = np.tile([-3.0, 1.0, 2.0, -1.5], 2)
    full = report.summarize(df, ["kc"])
    shown = report.screen(df, ["kc"])
    assert list(shown.columns) == ["kc", "n", "tau_s", "no_decay", "converged", "conv_time_s", "ekf_err_pct",
                                   "drel_rms_m", "pivot_damping_1_s", "diverged"]
    for column, name in report.SCREEN_COLUMNS.items():
        np.testing.assert_array_equal(shown[name], full[column])
    row = shown.set_index("kc").loc[0.3]
    # two seeds diverged and one did not decay: tau is the one left, |EKF-FFT| over the two that flew
    assert row["n"] == 4 and row["diverged"] == 0.5 and row["no_decay"] == 1 and row["tau_s"] == 8.0
    assert row["ekf_err_pct"] == pytest.approx(1.75)


def test_quantiles_next_to_never_are_never_not_nan():
    df = runs({0.0: {"conv": [2.0, 3.0, np.nan, np.nan]}}, n=4)
    s = report.summarize(df, ["kc"]).iloc[0]
    assert s["convergence_time_s.median"] == np.inf and s["convergence_time_s.q75"] == np.inf
    assert s["convergence_time_s.q25"] == pytest.approx(2.75)


# ------------------------------------------------------------------------------------------
# verdicts beside the paper
# ------------------------------------------------------------------------------------------

V = dict(paper_n=3, n=32, n_excluded=0, excluded_words="")


def test_a_location_agrees_only_within_the_papers_sigma_or_with_the_paper_inside_our_iqr():
    # the paper's value inside the min..max range over seeds (the old rule) is not enough
    v = report.verdict("tau_s.mean", 2.23, 0.24, ours=7.8, ours_lo=5.0, ours_hi=12.0, **V)
    assert v.startswith("**differs**") and "+250%" in v
    assert report.verdict("tau_s.mean", 2.23, 0.24, ours=2.4, ours_lo=2.3, ours_hi=2.5, **V).startswith("agrees")
    assert report.verdict("tau_s.mean", 2.23, 0.24, ours=3.0, ours_lo=2.0, ours_hi=4.0, **V).startswith("agrees")
    # no sigma in the paper: its tolerance
    assert report.verdict("tau_r2.mean", 0.78, np.nan, ours=0.85, ours_lo=0.84, ours_hi=0.86, **V).startswith("agrees")
    assert report.verdict("tau_r2.mean", 0.78, np.nan, ours=0.99, ours_lo=0.99, ours_hi=0.99, **V).startswith("**differs")
    assert report.verdict("tau_r2.mean", 0.78, np.nan, ours=0.99, ours_lo=0.99, ours_hi=0.99, rel_tol=0.3,
                          **V).startswith("agrees")


def test_a_spread_is_compared_with_our_spread_inside_its_n_trial_interval():
    # std 0.24 from 3 trials: the sigma lies in [0.125, 1.51] (chi-square, 95 %)
    assert report.verdict("tau_s.std", 0.24, np.nan, ours=1.4, ours_lo=np.nan, ours_hi=np.nan, **V).startswith("agrees")
    assert report.verdict("tau_s.std", 0.24, np.nan, ours=1.6, ours_lo=np.nan, ours_hi=np.nan, **V).startswith("**diff")
    assert report.verdict("tau_s.std", 0.24, np.nan, ours=0.13, ours_lo=np.nan, ours_hi=np.nan, **V).startswith("agree")
    assert report.verdict("tau_s.std", 0.24, np.nan, ours=0.12, ours_lo=np.nan, ours_hi=np.nan, **V).startswith("**dif")
    assert report.verdict("tau_s.max", 2.51, np.nan, ours=54.0, ours_lo=np.nan, ours_hi=np.nan, **V).startswith("not judged")


def test_rows_with_excluded_rollouts_say_how_many_and_above_the_limit_are_not_comparable():
    kw = dict(paper_n=3, n=32)
    ok = report.verdict("tau_s.mean", 4.0, 0.5, ours=4.1, ours_lo=4.0, ours_hi=4.2, n_excluded=8,
                        excluded_words="5 diverged and 3 no decay", **kw)
    assert ok.startswith("agrees") and "(8 of 32: 5 diverged and 3 no decay)" in ok
    # 44 % diverged (the zigzag fork row): not comparable, whatever the numbers say
    bad = report.verdict("drel_rms_m.mean", 0.2262, 0.0138, ours=0.226, ours_lo=0.2, ours_hi=0.25, n_excluded=14,
                         excluded_words="14 diverged", **kw)
    assert bad.startswith("**not comparable**") and "14 of 32" in bad
    assert "not comparable" in report.verdict("tau_s.mean", 4.0, 0.5, ours=4.1, ours_lo=4.0, ours_hi=4.2,
                                              n_excluded=9, excluded_words="9 diverged", **kw)
    assert report.verdict("convergence_time_s.median", np.inf, np.nan, ours=np.inf, ours_lo=5.0, ours_hi=np.inf,
                          **V).startswith("agrees (both inf)")
    assert report.verdict("convergence_time_s.median", 2.16, np.nan, ours=np.inf, ours_lo=5.0, ours_hi=np.inf,
                          **V).startswith("**differs**")


def test_the_reference_table_compares_like_with_like():
    class St:   # the few attributes reference_table reads
        group_names = ["kc"]
        reference = {"columns": ["kc", "tau_s.mean", "tau_s.std", "tau_r2.mean"], "n": 3,
                     "rows": [[0.0, 4.0, 0.3, 0.8], [0.3, 2.23, 0.24, 0.55]]}
    df = runs({0.0: {"tau": RNG.normal(4.0, 0.2, 32)}, 0.3: {"tau": RNG.uniform(0.4, 54.0, 32), "diverged": 20}})
    ref = report.reference_table(St, report.summarize(df, ["kc"])).set_index(["kc", "quantity"])
    s = report.summarize(df, ["kc"]).set_index("kc")
    assert ref.loc[(0.0, "tau_s.mean"), "swingjax"] == pytest.approx(s.loc[0.0, "tau_s.median"])   # median
    assert ref.loc[(0.0, "tau_s.std"), "swingjax"] == pytest.approx(s.loc[0.0, "tau_s.std"])          # std
    assert ref.loc[(0.0, "tau_s.mean"), "paper_sigma"] == 0.3
    assert ref.loc[(0.0, "tau_s.mean"), "verdict"].startswith("agrees")
    assert all(v.startswith("**not comparable**") for v in ref.loc[0.3, "verdict"])


# ------------------------------------------------------------------------------------------
# trend checks: per rollout, bootstrapped over seeds
# ------------------------------------------------------------------------------------------

def check(c, df):
    return report.evaluate_check(c, df, ["kc"])


def test_a_ratio_inside_the_seed_spread_is_not_significant():
    # two convergence times, 20 of 32 seeds converged, whose medians differ by 12 % (the Q_W 0.001
    # vs 0.0005 check: 9.66 s vs 11.1 s, 62-66 % converged)
    a = np.r_[np.linspace(3.0, 9.0, 20), np.full(12, np.nan)]
    b = np.r_[np.linspace(3.4, 10.2, 20), np.full(12, np.nan)]
    df = runs({1.0: {"conv": a}, 0.0: {"conv": b}})
    c = {"kind": "ratio_below", "metric": "convergence_time_s", "where": {"kc": 1.0}, "base": {"kc": 0.0},
         "value": 1.0}
    ok, detail = check(c, df)
    assert ok is False and detail.startswith(report.NOT_SIGNIFICANT) and "seed spreads" in detail
    assert report.mark(ok, detail) == "**not significant**"
    # a clear effect appears; the wrong way round does not appear
    df = runs({1.0: {"conv": RNG.normal(3.0, 0.3, 32)}, 0.0: {"conv": RNG.normal(8.0, 0.5, 32)}})
    ok, detail = check(c, df)
    assert ok is True and "ratio 0.3" in detail
    ok, detail = check({**c, "where": {"kc": 0.0}, "base": {"kc": 1.0}}, df)
    assert ok is False and not detail.startswith(report.NOT_SIGNIFICANT)


def test_diverged_rollouts_count_as_never_decaying_in_a_check():
    # small finite taus of the few seeds that did not diverge must not make k_c 0.3 look good
    df = runs({0.0: {"tau": RNG.normal(4.0, 0.1, 32)}, 0.3: {"tau": RNG.normal(1.0, 0.1, 32), "diverged": 20}})
    ok, detail = check({"kind": "ratio_below", "metric": "tau_s", "where": {"kc": 0.3}, "base": {"kc": 0.0},
                        "value": 1.0}, df)
    assert ok is False and "ratio inf" in detail and "20 diverged" in detail


def test_a_reversal_needs_the_benefit_it_reverses():
    # every k_c hurts: "hurts at the heavy mass" alone passes, with its premise it is vacuous
    hurts = runs({0.0: {"tau": RNG.normal(4.0, 0.1, 32)}, 0.3: {"tau": RNG.normal(6.0, 0.3, 32)},
                  0.6: {"tau": RNG.normal(8.0, 0.3, 32)}})
    reversal = {"kind": "ratio_above", "metric": "tau_s", "where": {"kc": 0.6}, "base": {"kc": 0.0}, "value": 1.0}
    premise = {"kind": "ratio_below", "where": {"kc": 0.3}, "base": {"kc": 0.0}, "value": 1.0}
    assert check(reversal, hurts)[0] is True
    ok, detail = check({**reversal, "given": premise}, hurts)
    assert ok is False and detail.startswith("vacuous")
    u = runs({0.0: {"tau": RNG.normal(4.0, 0.1, 32)}, 0.3: {"tau": RNG.normal(2.0, 0.2, 32)},
              0.6: {"tau": RNG.normal(8.0, 0.3, 32)}})
    ok, detail = check({**reversal, "given": premise}, u)
    assert ok is True and "premise" in detail
    # the same premise tells a U-shape's right arm from "every gain hurts" (not_below)
    arm = {"kind": "not_below", "metric": "tau_s", "x": "kc", "x_min": 0.5, "base": {"kc": 0.0}, "value": 0.8,
           "given": premise}
    assert check(arm, u)[0] is True and check(arm, hurts)[0] is False


def test_argmin_and_trends_need_more_than_noise():
    u = runs({k: {"tau": RNG.normal(m, 0.2, 32)} for k, m in ((0.0, 6.0), (0.1, 5.0), (0.2, 2.0), (0.3, 2.6),
                                                               (0.5, 7.0))})
    ok, detail = check({"kind": "argmin_in", "metric": "tau_s", "x": "kc", "lo": 0.2, "hi": 0.4}, u)
    assert ok is True and "at kc = 0.2" in detail
    assert check({"kind": "argmin_in", "metric": "tau_s", "x": "kc", "lo": 0.4, "hi": 0.6}, u)[0] is False
    # the same seed spread everywhere, k_c 0.2 lower by a twentieth of it: the smallest median, but
    # not where the minimum lies in most resamples
    v = np.linspace(2.0, 6.0, 32)
    flat = runs({k: {"tau": v - (0.2 if k == 0.2 else 0.0)} for k in (0.0, 0.1, 0.2, 0.3, 0.5)})
    ok, detail = check({"kind": "argmin_in", "metric": "tau_s", "x": "kc", "lo": 0.15, "hi": 0.25}, flat)
    assert ok is False and detail.startswith(report.NOT_SIGNIFICANT)
    rising = runs({k: {"rms": RNG.normal(0.1 + k, 0.02, 32)} for k in (0.0, 0.1, 0.2, 0.3)})
    ok, detail = check({"kind": "increases", "metric": "drel_rms_m", "x": "kc"}, rising)
    assert ok is True and "+1.00" in detail
    assert check({"kind": "decreases", "metric": "drel_rms_m", "x": "kc"}, rising)[0] is False


def test_a_rate_check_carries_its_binomial_uncertainty():
    # 20 of 32 converged: 0.62, but a binomial 95 % interval reaches below 0.5
    df = runs({0.0: {"converged": np.arange(32) < 20}, 0.1: {"converged": np.arange(32) < 31}})
    ok, detail = check({"kind": "rate_at_least", "metric": "converged", "where": {"kc": 0.0}, "value": 0.5}, df)
    assert ok is False and detail.startswith(report.NOT_SIGNIFICANT) and "of 32" in detail
    assert check({"kind": "rate_at_least", "metric": "converged", "where": {"kc": 0.1}, "value": 0.5}, df)[0]


# ------------------------------------------------------------------------------------------
# the plot says what is off its axis and carries the paper's points per group
# ------------------------------------------------------------------------------------------

def test_the_plot_names_what_is_off_its_axis_and_draws_every_paper_group(tmp_path):
    df = runs({0.0: {"tau": RNG.normal(4.0, 0.1, 32)}, 0.3: {"tau": RNG.normal(3.0, 0.1, 32), "no_decay": 20}})
    df = pd.concat([df.assign(mass=0.134), df.assign(mass=0.471, tau_s=np.where(df.kc == 0.3, np.inf, df.tau_s))])
    s = report.summarize(df, ["mass", "kc"])
    ref = pd.DataFrame({"x": [0.134, 0.134, 0.471, 0.471], "mean": [2.9, 1.7, 4.0, 6.5],
                        "std": [0.9, 0.8, 0.5, 0.6], "kc": [0.0, 0.3, 0.0, 0.3]})
    said = plots.metric_vs_x(s, "mass", "tau_s", ["kc"], tmp_path / "p.png", ref,
                             excluded_share=1.0 - s["tau_s.n"] / s["n"], excluded_max=report.EXCLUDED_MAX)
    assert (tmp_path / "p.png").is_file()
    assert said["paper_series"] == 2                                    # both k_c, not none
    assert said["off_axis"] == ["mass = 0.471 (kc = 0.3)"]               # named, not dropped
    assert any("hollow" in n for n in said["notes"])
    assert any("every rollout diverged (or, for tau, did not decay): mass = 0.471 (kc = 0.3)" in n
               for n in said["notes"])
    # a median that is inf (never converged) is named with its value
    said = plots.metric_vs_x(report.summarize(runs({0.0: {"conv": [np.nan]}, 0.1: {"conv": [3.0]}}), ["kc"]), "kc",
                             "convergence_time_s", None, tmp_path / "q.png")
    assert said["off_axis"] == ["kc = 0"] and "inf: kc = 0" in said["notes"][0]
