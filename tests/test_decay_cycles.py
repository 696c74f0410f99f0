"""The short-decay fit (swingjax/flightdata/decay_cycles.py) on synthetic swings of 1-6 cycles:
tau and its interval, the cycles it reports, and the numbers it refuses."""

import numpy as np
import pytest

from swingjax.flightdata import decay_cycles

DT = 0.02
F_HZ = 0.49


def swing(tau_s, a0=0.6, duration_s=20.0, offset=0.03, noise=0.0, phase=0.3, seed=0, amp=None):
    t = np.arange(int(duration_s / DT)) * DT
    a = a0 * np.exp(-t / tau_s) if amp is None else amp(t)
    x = offset + a * np.cos(2 * np.pi * F_HZ * t + phase)
    return t, x + noise * np.random.default_rng(seed).standard_normal(t.size)


@pytest.mark.parametrize("tau_s", [2.0, 3.0, 7.0, 14.0])
def test_tau_of_clean_decays_few_cycles_or_many(tau_s):
    # An offset and a start mid-swing: the centre of the extrema is found, not assumed.
    t, x = swing(tau_s, duration_s=max(20.0, 4 * tau_s))
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert out["note"] == ""
    assert out["tau_s"] == pytest.approx(tau_s, rel=0.01)
    assert out["tau_lo_s"] <= out["tau_s"] <= out["tau_hi_s"]
    assert out["freq_hz"] == pytest.approx(F_HZ, rel=0.01)
    # The run spans the band: from <= 0.40 m down to >= 0.12 m, ln(0.40 / 0.12) tau long.
    a_hi, a_lo = decay_cycles.BAND_M
    assert a_lo <= out["amp1_m"] < out["amp0_m"] <= a_hi
    span = tau_s * np.log(a_hi / a_lo)
    assert out["cycles"] == pytest.approx(span * F_HZ, abs=0.8)     # whole half cycles
    assert out["n"] == pytest.approx(2 * out["cycles"] + 1, abs=0.1)
    assert out["end_ratio"] == pytest.approx(1.0, abs=0.01)


def test_the_interval_covers_the_truth_under_hover_noise():
    # The hover's own disturbances: a 2 cm swing near the swing's frequency, its phase wandering
    # (coherent over a cycle: the residuals of three extrema do not show it, the floor does).
    # Over 40 draws the 68 % interval holds the true tau in about two thirds of them or more.
    tau = 2.0
    hits, n = 0, 40
    for seed in range(n):
        rng = np.random.default_rng(seed)
        t = np.arange(1000) * DT
        ph = np.cumsum(rng.normal(0, 0.05, t.size))
        x = 0.6 * np.exp(-t / tau) * np.cos(2 * np.pi * F_HZ * t) + 0.02 * np.cos(2 * np.pi * F_HZ * 1.05 * t + ph)
        out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
        if out["note"] == "":
            hits += out["tau_lo_s"] <= tau <= out["tau_hi_s"]
    assert hits >= 0.55 * n


def test_too_few_cycles_is_refused_not_guessed():
    # tau 1.5 s: 0.40 -> 0.12 m in 1.8 s, under one cycle.
    t, x = swing(1.5)
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert np.isnan(out["tau_s"]) and out["note"].startswith("too few cycles")
    assert out["cycles"] < decay_cycles.MIN_CYCLES


def test_a_steady_swing_is_no_decay():
    t, x = swing(1.0, amp=lambda t: np.full_like(t, 0.3), noise=0.005)
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert out["tau_s"] == np.inf and out["note"].startswith("no decay")


def test_a_growing_swing_grew():
    t, x = swing(1.0, amp=lambda t: 0.15 * np.exp(t / 12.0))
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert out["tau_s"] == np.inf and out["note"].startswith("grew")


def test_a_swing_that_stays_above_the_band_does_not_decay():
    t, x = swing(1.0, amp=lambda t: 0.6 - 0.005 * t)
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert out["tau_s"] == np.inf and "stays above" in out["note"]


def test_a_decay_that_stalls_is_not_made_exponential():
    # Falls from 0.4 m to 0.2 m in two cycles, then holds there: a line through those extrema
    # would be a decay the swing does not have after its first cycles.
    t, x = swing(1.0, amp=lambda t: 0.2 + 0.3 * np.exp(-t / 2.0), noise=0.002)
    out = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    assert np.isnan(out["tau_s"]) and out["note"].startswith("not exponential")


def test_a_swing_held_then_dropped_out_of_the_band_is_no_decay():
    # Four extrema at 0.38-0.35 m, then the swing is gone (a push, not a decay): the line through
    # the band's extrema takes under MIN_FALL off; it is not given the drop it never saw.
    t = np.arange(1000) * DT
    peaks = np.array([0.5, 0.38, 0.37, 0.36, 0.35, 0.02, 0.01])
    tp = 1.0 + 0.5 / F_HZ * np.arange(peaks.size)
    amp = np.interp(t, tp, peaks)
    out = decay_cycles.cycle_decay(t, amp * np.cos(2 * np.pi * F_HZ * (t - 1.0)), freq_hz=F_HZ)
    assert out["n"] == 4 and out["tau_s"] == np.inf and out["note"].startswith("no decay")


def test_unmeasured_samples_drop_their_extrema_only():
    t, x = swing(6.0)
    ok = np.ones(t.size, bool)
    hole = (t > 7.9) & (t < 8.6)                     # hides the extremum at ~8.2 s
    ok[hole] = False
    full = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    holed = decay_cycles.cycle_decay(t, np.where(ok, x, np.nan), valid=ok, freq_hz=F_HZ)
    assert holed["n"] == full["n"] - 1
    assert holed["tau_s"] == pytest.approx(6.0, rel=0.01)
    assert holed["cycles"] == pytest.approx(full["cycles"])   # the run goes on across the hole


def test_the_horizontal_fit_follows_the_swing_into_z():
    # The plane precesses: x gives its amplitude to z while the whole swing decays at 6 s.
    t = np.arange(1000) * DT
    a = 0.6 * np.exp(-t / 6.0)
    turn = np.pi / 2 * t / 20.0
    ph = 2 * np.pi * F_HZ * t
    x, z = a * np.cos(turn) * np.cos(ph), a * np.sin(turn) * np.cos(ph)
    x_only = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ)
    both = decay_cycles.cycle_decay(t, x, freq_hz=F_HZ, z=z)
    assert both["tau_s"] == pytest.approx(6.0, rel=0.05)
    assert x_only["tau_s"] < 0.85 * both["tau_s"]
