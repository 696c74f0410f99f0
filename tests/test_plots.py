"""swingjax/study/plots.py on small synthetic inputs: what each figure draws (its axes, the data of
its lines and markers, labels and titles), read from the Figure it saves, besides the PNG itself."""

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from swingjax.sim.params import SimParams, with_values
from swingjax.study import plots, regions
from test_regions import (CONV_LENGTHS, CONV_SEEDS, DIV0, DIV1, KC, LENGTHS, MASSES, QWS, SHORTEST, convergence_table,
                          damping_table, known_converged_seeds, known_error_pct, known_largest_safe_kc, known_ratio,
                          known_time)

T = np.arange(1, 2001) * 0.01                    # 20 s at 100 Hz
TAU_S, F_HZ, A0_M = 4.0, 0.5, 0.2


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plotting functions save, in order (each still written as a PNG)."""
    figures = []
    save = Figure.savefig

    def recording(self, *args, **kwargs):
        figures.append(self)
        return save(self, *args, **kwargs)
    monkeypatch.setattr(Figure, "savefig", recording)
    return figures


def only(drawn, path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(drawn) == 1
    return drawn[0]


def lines(ax):
    """The labelled lines of an axes by label (unlabelled ones, e.g. axvline, are '_child...')."""
    return {ln.get_label(): ln for ln in ax.get_lines() if not ln.get_label().startswith("_")}


def legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def trace(t=T):
    """A swing decaying with TAU_S at F_HZ from 3 s on (payload - vehicle along North)."""
    swing = np.where(t >= 3.0, A0_M * np.exp(-(t - 3.0) / TAU_S) * np.cos(2 * np.pi * F_HZ * (t - 3.0)), 0.0)
    veh = np.column_stack([0.01 * np.sin(t), 0.02 * t, -np.ones_like(t)])
    pay = veh + np.column_stack([swing, np.zeros_like(t), np.ones_like(t)])
    n = len(t)
    return {"t_s": t, "vehicle_ned": veh, "payload_ned": pay,
            "ekf_freq_hz": np.column_stack([0.6 - 0.1 * (1 - np.exp(-t)), np.full(n, 0.55)]),
            "corr_rad": np.column_stack([0.01 * np.sin(t), 0.02 * np.cos(t)]),
            "euler_rad": np.column_stack([np.zeros(n), 0.03 * np.sin(2 * t), np.zeros(n)]),
            "mass_est_kg": 0.378 * (1 - np.exp(-t / 2)), "payload_kg": np.full(n, 0.378),
            "kc": np.minimum(0.1 + 0.01 * t, 0.25),
            "target_ned": np.column_stack([np.sign(np.sin(t)), 0.1 * t, -np.ones(n)])}


def test_rollout_draws_the_swing_its_envelope_fit_frequencies_and_corrections(drawn, tmp_path):
    tr = trace()
    params = with_values(SimParams(), {"scenario.control_on_s": 3.0, "damper.kc": 0.3})
    plots.rollout(tr, {"tau_s": TAU_S, "fft_freq_hz": F_HZ}, params, tmp_path / "r.png")
    fig = only(drawn, tmp_path / "r.png")
    top, freq, corr = fig.axes
    dx = tr["vehicle_ned"][:, 0] - tr["payload_ned"][:, 0]
    got = lines(top)
    np.testing.assert_array_equal(got["d_rel,x (vehicle - payload)"].get_ydata(), dx)
    # the Hilbert envelope over the 20 s window from control ON follows the true amplitude
    env = got["Hilbert envelope"]
    te, ye = env.get_xdata(), env.get_ydata()
    assert te[0] == pytest.approx(3.0, abs=0.01) and te[-1] < 23.0
    inner = (te > 5.0) & (te < 15.0)
    np.testing.assert_allclose(ye[inner], A0_M * np.exp(-(te[inner] - 3.0) / TAU_S), rtol=0.1, atol=2e-3)
    # the fit: an exponential decaying with the figures' tau
    fit = got[f"fit, tau = {TAU_S:.2f} s"].get_ydata()
    c = np.median(ye[-(len(ye) // 5):])              # the level it decays to: the last fifth
    assert math.log((fit[100] - c) / (fit[500] - c)) == pytest.approx(4.0 / TAU_S, rel=1e-6)
    assert top.get_title() == (f"{regions.label('length', 1.04)}, {regions.label('mass', 0.378)}, "
                               f"{regions.symbol('kc')} = 0.3")
    got = lines(freq)
    np.testing.assert_array_equal(got["EKF frequency, X"].get_ydata(), tr["ekf_freq_hz"][:, 0])
    np.testing.assert_array_equal(got["EKF frequency, Y"].get_ydata(), tr["ekf_freq_hz"][:, 1])
    assert list(got[f"FFT peak {F_HZ:.3f} Hz"].get_ydata()) == [F_HZ, F_HZ]
    got = lines(corr)
    np.testing.assert_allclose(got["pitch correction"].get_ydata(), np.degrees(tr["corr_rad"][:, 1]))
    np.testing.assert_allclose(got["roll correction"].get_ydata(), np.degrees(tr["corr_rad"][:, 0]))
    np.testing.assert_allclose(got["vehicle pitch"].get_ydata(), np.degrees(tr["euler_rad"][:, 1]))
    assert [a.get_ylabel() for a in fig.axes] == ["m", "Hz", "deg"] and corr.get_xlabel() == "time [s]"


def summary_table():
    """metric_vs_x's input: per (kc, mass) the median and quartiles; one condition never decays."""
    rows = []
    for m in (0.378, 0.134):
        for kc in (0.2, 0.0, 0.1):                     # unsorted: the lines are drawn along x
            med = np.inf if (m, kc) == (0.378, 0.2) else 3.0 + 10 * kc + m
            rows.append({"kc": kc, "mass": m, "tau_s.median": med, "tau_s.q25": med - 0.5, "tau_s.q75": med + 0.25})
    return pd.DataFrame(rows)


def test_metric_vs_x_draws_one_median_line_per_group_and_marks_what_has_none(drawn, tmp_path):
    summary = summary_table()
    said = plots.metric_vs_x(summary, "kc", "tau_s", "mass", tmp_path / "m.png", ylabel="tau [s]")
    fig = only(drawn, tmp_path / "m.png")
    (ax,) = fig.axes
    got = lines(ax)
    light = got["mass = 0.134"]
    np.testing.assert_array_equal(light.get_xdata(), [0.0, 0.1, 0.2])
    np.testing.assert_allclose(light.get_ydata(), [3.134, 4.134, 5.134])
    heavy = got["mass = 0.378"]                         # the inf median is left out of the line ...
    np.testing.assert_array_equal(heavy.get_xdata(), [0.0, 0.1])
    # ... and marked at the top edge in the line's colour, named under the axis
    top = ax.get_ylim()[1]
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "^"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [0.2] and list(marks[0].get_ydata()) == [top]
    assert marks[0].get_color() == heavy.get_color() != light.get_color()
    assert said["off_axis"] == ["kc = 0.2 (mass = 0.378)"]
    assert ax.get_xlabel().startswith("kc\noff the axis") and "kc = 0.2 (mass = 0.378)" in ax.get_xlabel()
    assert ax.get_ylabel() == "tau [s]" and legend_texts(ax) == ["mass = 0.378", "mass = 0.134"]
    # the interquartile bars: from q25 to q75 at each finite point
    bars = sorted((float(s[0, 0]), float(s[0, 1]), float(s[1, 1])) for c in ax.collections for s in c.get_segments())
    want = sorted((kc, med - 0.5, med + 0.25) for kc, m, med in
                  zip(summary["kc"], summary["mass"], summary["tau_s.median"]) if np.isfinite(med))
    np.testing.assert_allclose(bars, want)


def test_envelopes_one_panel_per_run_titled_with_its_decay(drawn, tmp_path):
    tr = trace()
    runs = [("a", tr, {"tau_s": 2.5}, 3.0, 10.0), ("b", tr, {"tau_s": 1.0, "diverged": True}, 3.0, 10.0),
            ("c", tr, {"tau_s": math.inf}, 3.0, 10.0)]
    plots.envelopes(runs, tmp_path / "e.png")
    fig = only(drawn, tmp_path / "e.png")
    assert [a.get_title() for a in fig.axes] == ["a: tau = 2.50 s", "b: diverged", "c: no decay"]
    dx = tr["vehicle_ned"][:, 0] - tr["payload_ned"][:, 0]
    for ax in fig.axes:
        swing, env = ax.get_lines()[:2]
        np.testing.assert_array_equal(swing.get_ydata(), dx)
        assert env.get_xdata()[0] == pytest.approx(3.0, abs=0.01) and env.get_xdata()[-1] < 13.0
        assert ax.get_ylabel() == "d_rel,x [m]"
    assert fig.axes[-1].get_xlabel() == "time [s]"


def test_convergence_draws_each_runs_ekf_frequency_against_its_fft_peak(drawn, tmp_path):
    a, b = trace(), trace()
    b["ekf_freq_hz"] = b["ekf_freq_hz"] + 0.05
    plots.convergence([("online", a, {"fft_freq_hz": 0.5}), ("frozen", b, {})], tmp_path / "c.png")
    (ax,) = only(drawn, tmp_path / "c.png").axes
    got = lines(ax)
    np.testing.assert_array_equal(got["online"].get_ydata(), a["ekf_freq_hz"][:, 0])
    np.testing.assert_array_equal(got["frozen"].get_ydata(), b["ekf_freq_hz"][:, 0])
    peaks = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(peaks) == 1 and list(peaks[0].get_ydata()) == [0.5, 0.5]
    assert peaks[0].get_color() == got["online"].get_color()
    assert legend_texts(ax) == ["online", "frozen"] and ax.get_xlabel() == "time [s]"


def test_mass_gain_draws_estimate_truth_and_gain_with_its_ceiling(drawn, tmp_path):
    tr = trace()
    plots.mass_gain([("drop", tr)], 0.6, tmp_path / "g.png")
    fig = only(drawn, tmp_path / "g.png")
    mass, gain = fig.axes
    est, truth = mass.get_lines()
    np.testing.assert_array_equal(est.get_ydata(), tr["mass_est_kg"])
    np.testing.assert_array_equal(truth.get_ydata(), tr["payload_kg"])
    assert truth.get_linestyle() == "--" and est.get_label() == "drop"
    got = lines(gain)
    np.testing.assert_array_equal(gain.get_lines()[0].get_ydata(), tr["kc"])
    assert list(got["kc_max = 0.6"].get_ydata()) == [0.6, 0.6]
    assert gain.get_ylabel() == f"{regions.symbol('kc')} in use [{regions.unit('kc')}]"
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["drop"]


def test_paths_ne_plots_north_against_east(drawn, tmp_path):
    tr = trace()
    plain = {k: v for k, v in tr.items() if k != "target_ned"}
    plots.paths_ne([("zigzag", tr), ("hover", plain)], tmp_path / "p.png")
    zig, hover = only(drawn, tmp_path / "p.png").axes
    got = lines(zig)
    np.testing.assert_array_equal(got["vehicle"].get_xdata(), tr["vehicle_ned"][:, 1])
    np.testing.assert_array_equal(got["vehicle"].get_ydata(), tr["vehicle_ned"][:, 0])
    np.testing.assert_array_equal(got["payload"].get_ydata(), tr["payload_ned"][:, 0])
    np.testing.assert_array_equal(got["target"].get_xdata(), tr["target_ned"][:, 1])
    assert set(lines(hover)) == {"vehicle", "payload"}                # no target without one
    assert (zig.get_title(), zig.get_xlabel(), zig.get_ylabel()) == ("zigzag", "East [m]", "North [m]")


def test_replay_draws_frequency_and_force_from_take_off(drawn, tmp_path):
    t = np.arange(0, 60, 0.04) + 100.0
    force = np.column_stack([np.sin(t), 0.5 * np.cos(t)])
    force[-10:] = 40.0                                                 # a touch-down spike outside the window
    traces = {"t_s": t, "freq_hz": np.column_stack([np.full(t.size, 0.5), np.full(t.size, 0.52)]),
              "force_n": force, "force_est_n": 0.9 * force}
    figs = {"takeoff_s": 105.0, "window": (120.0, 140.0), "file": "/logs/00000042.BIN", "rate_hz": 25.0,
            "axes": [{"axis": "x", "fft_peak_hz": 0.49}, {"axis": "y", "fft_peak_hz": math.nan}]}
    plots.replay(traces, figs, tmp_path / "rp.png")
    freq, frc = only(drawn, tmp_path / "rp.png").axes
    got = lines(freq)
    np.testing.assert_allclose(got["observer frequency, body x"].get_xdata(), t - 105.0)
    assert list(got["FFT peak x 0.490 Hz"].get_ydata()) == [0.49, 0.49]
    assert not any(k.startswith("FFT peak y") for k in got)           # no peak where the FFT found none
    assert freq.get_title() == "00000042.BIN: observer at 25.0 Hz (shaded: swing window)"
    np.testing.assert_array_equal(lines(frc)["estimate d + c, y"].get_ydata(), 0.9 * force[:, 1])
    # scaled to the swing window, not to the spike
    inside = (t >= 120.0) & (t <= 140.0)
    assert frc.get_ylim() == pytest.approx((-1.2 * np.abs(force[inside]).max(), 1.2 * np.abs(force[inside]).max()))
    assert frc.get_xlabel() == "time from take-off [s]"


def test_validation_ratios_put_each_figure_on_its_row(drawn, tmp_path):
    summary = pd.DataFrame({"compare": ["ratio", "ratio", "ratio", "difference"],
                            "gains": ["default"] * 4, "group": ["L 0.70", "L 0.70", "L 1.00", "L 1.00"],
                            "figure": ["tau_s", "freq_hz", "tau_s", "phase_deg"],
                            "sim_vs_real": [1.2, 100.0, math.nan, 5.0]})
    plots.validation_ratios(summary, tmp_path / "v.png")
    (ax,) = only(drawn, tmp_path / "v.png").axes
    finite, off = ax.collections[:2]
    np.testing.assert_allclose(finite.get_offsets(), [[1.2, 0.0], [50.0, 1.0]])     # clipped at 50
    np.testing.assert_allclose(off.get_offsets(), [[50.0, 2.0]])                     # not finite: at the edge
    assert [t.get_text() for t in ax.get_yticklabels()] == ["L 0.70: tau_s", "L 0.70: freq_hz", "L 1.00: tau_s"]
    assert ax.get_xscale() == "log" and ax.get_title() == "default gains"


def test_flight_overlay_one_column_per_cable_with_flight_and_model(drawn, tmp_path):
    t = np.linspace(0, 10, 101)
    real = np.vstack([t, np.cos(t), 0.1 * np.cos(t)])
    sim = np.vstack([t, 0.9 * np.cos(t), 0.1 * np.sin(t)])
    rows = [{"group": "short", "trace": real, "file": "record_20260531_161735.csv", "marker_distance_m": 0.7,
             "gains": "default", "sim_trace": sim},
            {"group": "short", "trace": real, "file": "record_20260531_161735.csv", "marker_distance_m": 0.7,
             "gains": "flown", "sim_trace": None},
            {"group": "long", "trace": real, "file": "record_20260531_164515.csv", "marker_distance_m": 1.0,
             "gains": "profile", "sim_trace": sim}]
    plots.flight_overlay(rows, tmp_path / "o.png")
    fig = only(drawn, tmp_path / "o.png")
    assert len(fig.axes) == 4                                   # 2 rows x the 2 groups ("long", "short")
    long_d, short_d = fig.axes[0], fig.axes[1]
    assert (long_d.get_title(), short_d.get_title()) == ("L 1.00 m (marker)", "L 0.70 m (marker)")
    got = lines(short_d)
    assert set(got) == {"flight (20260531_161735)", "model, default gains"}        # no line without a sim
    np.testing.assert_array_equal(got["model, default gains"].get_ydata(), sim[1])
    np.testing.assert_array_equal(lines(fig.axes[3])["flight (20260531_161735)"].get_ydata(), real[2])
    assert fig.axes[0].get_ylabel() == "d_rel,x = payload - vehicle [m]"


# --- region maps (maps.write draws them) -------------------------------------------------

def test_ratio_heatmap_shades_the_worst_case_ratio_and_draws_the_safe_boundary(drawn, tmp_path):
    ratios = regions.tau_ratio(damping_table(), by=["kc", "mass", "length"])
    bound = regions.kc_boundary(ratios, along="mass")
    plots.ratio_heatmap(ratios, "mass", bound, tmp_path / "h.png")
    ax = only(drawn, tmp_path / "h.png").axes[0]
    shade = np.asarray(ax.get_images()[0].get_array())          # rows: masses, columns: k_c
    assert shade.shape == (len(MASSES), len(KC))
    for j, m in enumerate(MASSES):
        for i, kc in enumerate(KC):
            if kc > DIV0 - DIV1 * m:              # a seed diverged: left out of the colour scale
                assert np.isnan(shade[j, i]), (m, kc)
            else:                                 # log2 of the worst case over L (the longest cable)
                want = np.clip(np.log2(known_ratio(kc, m, max(LENGTHS))), -2, 2)
                assert shade[j, i] == pytest.approx(want, abs=1e-9), (m, kc)
    # the boundary: one vertical step right of the largest safe k_c of each mass
    steps = [ln for ln in ax.get_lines() if ln.get_color() == "#ffb000"]
    assert sorted((ln.get_ydata()[0] + 0.5, ln.get_xdata()[0]) for ln in steps) == \
        [(j, list(KC).index(known_largest_safe_kc(m)) + 0.5) for j, m in enumerate(MASSES)]
    assert [t.get_text() for t in ax.get_yticklabels()] == [f"{m:.3g}" for m in MASSES]
    assert ax.get_xlabel() == regions.label("kc") and ax.get_ylabel() == regions.label("mass")
    assert ax.get_title() == f"tau ratio over k_c and {regions.label('mass')}\nworst case over length"


def test_ratio_line_draws_the_ratio_over_kc_and_the_largest_safe_gain(drawn, tmp_path):
    df = damping_table(masses=(0.471,), lengths=(1.04,))
    ratios = regions.tau_ratio(df, by=["kc"])
    bound = regions.kc_boundary(ratios)
    plots.ratio_line(ratios, bound, tmp_path / "l.png")
    (ax,) = only(drawn, tmp_path / "l.png").axes
    got = lines(ax)
    ratio = got["tau_on / tau_off (values > 4 drawn at 4)"]
    np.testing.assert_allclose(ratio.get_xdata(), KC)
    # where no seed diverged the ratio is the known one; diverged points are crossed
    ok = KC <= DIV0 - DIV1 * 0.471
    np.testing.assert_allclose(ratio.get_ydata()[ok], known_ratio(KC[ok], 0.471, 1.04), rtol=1e-9)
    np.testing.assert_allclose(got["diverged"].get_xdata(), KC[~ok])
    safe = known_largest_safe_kc(0.471)
    assert list(got[f"largest safe k_c = {safe:g}"].get_xdata()) == [safe, safe]
    assert ax.get_xlabel() == regions.label("kc") and ax.get_ylabel() == "tau_on / tau_off"


def test_convergence_map_panels_are_rate_time_and_error_over_qw_and_length(drawn, tmp_path):
    conv = regions.convergence(convergence_table())
    bound = regions.length_boundary(conv, along="qw")
    plots.convergence_map(conv, bound, tmp_path / "cm.png")
    fig = only(drawn, tmp_path / "cm.png")
    panels = [ax for ax in fig.axes if ax.get_images()]          # the colour bars have their own axes
    assert [ax.get_title() for ax in panels] == ["convergence rate", "median convergence time [s] (grey: never)",
                                                  "median |EKF - FFT| [%] (log colour)"]
    rate, time, err = (np.asarray(ax.get_images()[0].get_array()) for ax in panels)
    for (j, length), (i, qw) in itertools.product(enumerate(CONV_LENGTHS), enumerate(QWS)):
        n = known_converged_seeds(qw, length)
        assert rate[j, i] == pytest.approx(n / CONV_SEEDS)
        if n == CONV_SEEDS:
            assert time[j, i] == pytest.approx(known_time(qw, length))
        elif n < CONV_SEEDS / 2:
            assert np.isnan(time[j, i])                              # never: grey
        assert err[j, i] == pytest.approx(np.log10(known_error_pct(qw)))
    # orange: under the shortest length from which every longer one converges (above the map: none)
    for ax in panels:
        marks = sorted((ln.get_xdata()[0] + 0.5, ln.get_ydata()[0] + 0.5) for ln in ax.get_lines()
                       if ln.get_color() == "#ffb000")
        want = sorted((i, CONV_LENGTHS.index(SHORTEST[qw]) if np.isfinite(SHORTEST[qw]) else len(CONV_LENGTHS))
                      for i, qw in enumerate(QWS))
        assert marks == want
        assert ax.get_xlabel() == regions.label("qw") and ax.get_ylabel() == regions.label("length")
    assert fig._suptitle.get_text().startswith("EKF convergence over Q_W and L")


def test_convergence_line_marks_never_converged_and_the_shortest_converging_length(drawn, tmp_path):
    qw = 1e-4                    # converges at 0.28 m, in 2 of 8 seeds at 0.40 m, always from 0.74 m
    conv = regions.convergence(convergence_table(qws=(qw,)), by=["qw", "length"])
    bound = regions.length_boundary(conv)
    plots.convergence_line(conv, "length", bound, tmp_path / "cl.png")
    rate, time, err = only(drawn, tmp_path / "cl.png").axes
    curve = rate.get_lines()[0]
    np.testing.assert_allclose(curve.get_xdata(), CONV_LENGTHS)
    np.testing.assert_allclose(curve.get_ydata(), [known_converged_seeds(qw, L) / CONV_SEEDS for L in CONV_LENGTHS])
    assert list(lines(rate)[f"shortest converging L = {SHORTEST[qw]:g} m"].get_xdata()) == [SHORTEST[qw]] * 2
    times = time.get_lines()[0].get_ydata()
    assert np.isnan(times[1]) and times[[0, 2, 3]] == pytest.approx([known_time(qw, L) for L in (0.28, 0.74, 1.04)])
    never = lines(time)["never converged (drawn at the top)"]
    assert list(never.get_xdata()) == [0.40] and never.get_ydata()[0] == pytest.approx(1.1 * np.nanmax(times))
    np.testing.assert_allclose(err.get_lines()[0].get_ydata(), known_error_pct(qw))
    assert [a.get_title() for a in (rate, time, err)] == ["convergence rate", "median convergence time [s]",
                                                          "median |EKF - FFT| [%]"]
    assert rate.get_xlabel() == regions.label("length")


def test_swing_episode_draws_the_window_with_envelopes_fits_and_the_vehicles_share(drawn, tmp_path):
    t = np.arange(0.0, 40.0, 0.02)                                     # MoCap at 50 Hz
    rel, win, tau = 10.0, 20.0, 5.0
    after = np.clip(t - rel, 0.0, None)
    dx = 0.3 * np.exp(-after / tau) * np.cos(2 * np.pi * 0.5 * after)
    veh = np.column_stack([-0.1 * dx + 0.05, np.zeros_like(t), np.full_like(t, 1.5)])
    pay = veh + np.column_stack([dx, np.zeros_like(t), np.full_like(t, -1.0)])
    valid = np.ones(t.size, bool)
    valid[1000:1010] = False                                           # a dropout 10 s after the release
    figs = {"release_s": rel, "window_s": win, "offset_x_m": 0.0, "offset_z_m": -1.0, "tau_s": tau,
            "residual_c_m": 0.01, "fit_amplitude_m": 0.3, "tau_r2": 0.99, "marker_distance_m": 1.0,
            "freq_x_hz": 0.5, "amplitude0_x_m": 0.3, "amplitude0_x_deg": 17.0, "tau_mag_s": math.inf,
            "residual_c_mag_m": 0.0, "fit_amplitude_mag_m": 0.0, "pivot_ratio_x": -0.1,
            "pivot_phase_x_deg": 180.0, "pivot_share": 0.3}
    plots.swing_episode(t, veh, pay, figs, tmp_path / "s.png", valid=valid, title="run 3")
    top, vertical, vehicle = only(drawn, tmp_path / "s.png").axes
    got = lines(top)
    shown = (t >= rel - 15.0) & (t <= rel + win + 2.0)
    np.testing.assert_allclose(got["d_rel,x (payload - vehicle)"].get_ydata(), np.where(valid, dx, np.nan)[shown],
                               atol=1e-12)
    env = got["Hilbert envelope"].get_ydata()
    tw = t[(t >= rel) & (t < rel + win)] - rel
    assert np.all(np.isnan(env[(tw >= 10.0) & (tw < 10.2)]))            # not drawn where not measured
    middle = (tw > 3.0) & (tw < 8.0)
    np.testing.assert_allclose(env[middle], 0.3 * np.exp(-tw[middle] / tau), rtol=0.05)
    fit = got[f"fit: tau {tau:.2f} s, r2 0.99, C 0.010 m"].get_ydata()
    np.testing.assert_allclose(fit, 0.01 + 0.3 * np.exp(-tw / tau))
    assert top.get_title() == "run 3  L marker 1.000 m, f_x 0.500 Hz, A0 0.30 m (17 deg)"
    assert not any(k.startswith("fit: tau_mag") for k in lines(vertical))     # no decay of the magnitude: no fit
    np.testing.assert_allclose(lines(vertical)["d_rel,z"].get_ydata(), np.where(valid, 0.0, np.nan)[shown], atol=1e-12)
    got = lines(vehicle)
    np.testing.assert_allclose(got["vehicle x - its window median"].get_ydata(),
                               (veh[:, 0] - np.median(veh[(t >= rel) & (t < rel + win), 0]))[shown])
    share = got["-0.100 x d_rel,x (vehicle at 180 deg; pivot share of the decay 0.30)"]
    np.testing.assert_allclose(share.get_ydata(), -0.1 * np.where(valid, dx, np.nan)[shown], atol=1e-12)
    assert vehicle.get_xlabel() == "time [s]"
