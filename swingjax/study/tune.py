"""Pick the damper gain k_c (or the schedule's G*) and the observer noise Q_W for a payload-mass
and cable-length band.

    result = tune.tune(regions.read_table(DIR), mass_band=(0.134, 0.378), margin=0.7)
    result["configuration"] = tune.configuration(DIR)
    tune.write_tuned(DIR, result)                     # DIR/tuned.toml, what `swingjax export --from` reads

Built on regions.py's figures, so a map and a tuned constant never disagree. The band, the
criteria and the fallbacks: docs/engine.md.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from swingjax.study import regions
from swingjax.study.tuned_file import _clean, _py, configuration, to_toml, write_tuned  # noqa: F401  (re-exported)


class TuneError(ValueError):
    """No constant can be picked for the band; the one-line message says which part of the band."""


QW_RATE_MIN = 0.9
QW_ERROR_MAX_PCT = 3.0


def parse_band(text: str, where: str) -> tuple[float, float]:
    """'LO:HI' -> (lo, hi); `where` names the flag or field in the error."""
    parts = str(text).split(":")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise TuneError(f"{where}: expected LO:HI (two numbers), got {text!r}") from None
    return _check_band((lo, hi), where)


def _check_band(band, where: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise TuneError(f"{where}: expected (lo, hi), got {band!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise TuneError(f"{where}: band ({lo:g}, {hi:g}) must be finite")
    if lo > hi:
        raise TuneError(f"{where}: band ({lo:g}, {hi:g}) has lo > hi")
    return lo, hi


def _band_text(column: str, band) -> str:
    return f"{regions.symbol(column)} in [{band[0]:g}, {band[1]:g}] {regions.unit(column)}"


def _band_values(df: pd.DataFrame, column: str, band) -> np.ndarray:
    """The swept values that cover `band` (docs/engine.md), or a TuneError."""
    values = np.unique(df[column].to_numpy(float))
    if band is None:
        return values
    lo, hi = band
    close = lambda a, b: np.isclose(a, b, rtol=1e-9, atol=1e-12)  # noqa: E731
    if (lo < values[0] and not close(lo, values[0])) or (hi > values[-1] and not close(hi, values[-1])):
        held = (f"holds only {regions.label(column, values[0])}" if len(values) == 1 else
                f"covers {values[0]:g}-{values[-1]:g} {regions.unit(column)}")
        raise TuneError(f"{_band_text(column, band)} reaches outside the sweep, which {held}")
    keep = (values >= lo) | close(values, lo)
    keep &= (values <= hi) | close(values, hi)
    below, above = values[values < lo], values[values > hi]
    if not close(values, lo).any() and below.size:
        keep |= values == below.max()
    if not close(values, hi).any() and above.size:
        keep |= values == above.min()
    return values[keep]


def _select(df: pd.DataFrame, column: str, values: np.ndarray) -> pd.DataFrame:
    return df[np.isin(df[column].to_numpy(float), values)]


def _condition(row, columns) -> dict:
    return {c: float(row[c]) for c in columns}


def _scheduled(df: pd.DataFrame, kc_min: float) -> bool:
    """True when every row ran the gain schedule (then G* is tuned); refuses what cannot be tuned."""
    if "kc_mode" not in df.columns or not (df["kc_mode"].to_numpy(float) >= 0.5).any():
        return False
    if not (df["kc_mode"].to_numpy(float) >= 0.5).all():
        raise TuneError("the sweep mixes kc_mode 0 and 1 (fixed and scheduled gains): tune each from its own sweep")
    regions.require_columns(df, ["g_target"], "tuning the scheduled gain")
    fallback = np.unique(df["kc"].to_numpy(float))
    if len(fallback) > 1 or fallback[0] != 0.0 or kc_min != 0.0:
        ran = (f"k_c swept ({', '.join(f'{v:g}' for v in fallback[:6])})" if len(fallback) > 1
               else f"k_c = {fallback[0]:g}, kc_min = {kc_min:g}")
        raise TuneError(f"with kc_mode 1 G* (g_target) is tuned against its passive G* = 0 rows, which are passive "
                        f"only with the fallback k_c and kc_min at 0; the sweep ran {ran}: sweep again with "
                        f"--set kc=0 --param g_target=0:...")
    return True


def tune(df: pd.DataFrame, mass_band=None, length_band=None, margin: float = 0.7, *,
         rate_min: float = QW_RATE_MIN, error_max_pct: float = QW_ERROR_MAX_PCT, kc_min: float = 0.0) -> dict:
    """Pick k_c (or G*, when the sweep ran the gain schedule) and Q_W for the band (criteria in
    docs/engine.md). `kc_min`: the sweep's damper.kc_min (a scheduled gain needs 0).

    Returns {"values": {name: value for each tuned constant}, "kc": {...}, "qw": {...},
    "band": {...}, "source": {...}}; "kc"/"qw" hold `tuned`, the criterion, the worst-case figures
    and where the worst case was found, or `tuned = false` with the reason when the sweep does not
    vary that constant. Raises TuneError when no value is safe, naming the part of the band.
    """
    if not (isinstance(margin, (int, float)) and 0.0 < margin <= 1.0):
        raise TuneError(f"margin must be in (0, 1], got {margin!r}")
    regions.require_columns(df, ["kc", "qw", "mass", "length"], "tuning")
    scheduled = _scheduled(df, kc_min)
    gain = ("g_target", "G*") if scheduled else ("kc", regions.symbol("kc"))
    if scheduled:  # G* takes k_c's place (column "kc") in every figure below
        fallback = float(df["kc"].iloc[0])
        df = df.drop(columns=["kc"]).rename(columns={"g_target": "kc"})
    bands = {"mass": None if mass_band is None else _check_band(mass_band, "mass band"),
             "length": None if length_band is None else _check_band(length_band, "length band")}
    covered = {c: _band_values(df, c, b) for c, b in bands.items()}
    rows = _select(_select(df, "mass", covered["mass"]), "length", covered["length"])
    band_text = ", ".join(_band_text(c, b) for c, b in bands.items() if b is not None) or "the whole sweep"
    swept = regions.swept_columns(df)
    if "kc" not in swept and "qw" not in swept:
        raise TuneError(f"the sweep varies neither {gain[0]} nor qw, nothing to tune "
                        f"(swept: {', '.join(swept) or 'nothing'})")
    try:
        qw = _tune_qw(rows, swept, band_text, rate_min, error_max_pct)
        kc_rows = rows
        if qw["tuned"] and "kc" in swept:
            at_qw = rows[np.isclose(rows["qw"], qw["value"], rtol=1e-12, atol=0)]
            kc_rows = at_qw if (at_qw["kc"] > 0).any() else rows
        kc = _tune_kc(kc_rows, swept, band_text, margin, *gain)
        if qw["tuned"] and kc["tuned"]:
            kc["judged_at_qw"] = qw["value"] if kc_rows is not rows else None
    except regions.RegionError as error:
        raise TuneError(str(error)) from None
    others = [c for c in swept if c not in ("kc", "qw", "mass", "length")]
    band = {"description": band_text,
            "mass_kg": None if bands["mass"] is None else list(bands["mass"]),
            "length_m": None if bands["length"] is None else list(bands["length"]),
            "mass_values_kg": [float(v) for v in covered["mass"]],
            "length_values_m": [float(v) for v in covered["length"]],
            "other_swept": {c: sorted(float(v) for v in rows[c].unique()) for c in others},
            "n_rollouts": int(len(rows))}
    # Order-free fingerprint of the table, so a tuned.toml can be matched to the runs it came from.
    digest = pd.util.hash_pandas_object(df, index=False).to_numpy().sum(dtype=np.uint64)
    source = {"n_rollouts": int(len(df)), "swept": swept,
              "table_digest": f"{int(digest):016x}"}
    values = {name: part["value"] for name, part in ((gain[0], kc), ("qw", qw)) if part["tuned"]}
    if not scheduled:
        return _clean({"values": values, "kc": kc, "qw": qw, "band": band, "source": source})
    source["swept"] = ["g_target" if c == "kc" else c for c in swept]
    if qw.get("judged_on"):
        qw["judged_on"] = qw["judged_on"].replace("k_c = 0", "G* = 0")
    held = {"tuned": False, "held_value": fallback,
            "reason": "kc_mode 1: the schedule sets k_c = G* m_Q / (m_L g); G* is tuned instead ([g_target]), "
                      "k_c is the gain until a payload is detected"}
    return _clean({"values": values, "kc": held, "g_target": kc, "qw": qw, "band": band, "source": source})


def _not_swept(df: pd.DataFrame, column: str, symbol: str | None = None) -> dict:
    held = float(df[column].iloc[0])
    return {"tuned": False, "reason": f"{symbol or regions.symbol(column)} is not swept (every row at {held:g})",
            "held_value": held}


# What usually moves a failed figure (README "Tune for your vehicle"; the studies behind it:
# ekf_rmeas_under_damper, pred_time_under_damper, lean_feedback).
_OBSERVER_HINT = ("let the observer follow a damped swing: R_MEAS 1-4.6 with Q_D 1e-3, Q_DD 1e-2 "
                  "(swingjax track), PRED_TIME 0.3 s, FADE_TH 0.3 N, as studies/tune_payload_band.toml sets them; "
                  "IMU vibration near the swing frequency (sweep vibration) stops any gain from damping")


def _figure(row) -> str:
    """' (tau_on 5.1 s against tau_off 4.0 s, ratio 1.27)': the figure that decided."""
    if row["region"] == "diverged":
        return f" ({row['diverged_frac']:.0%} of the seeds diverged)"
    on, off = row["tau_on_s"], row["tau_off_s"]
    if row["kc"] == 0.0:
        return f" (passive tau {on:.3g} s)"
    if row["region"] == "no decay":
        return f" (tau {on:.3g} s, passive {off:.3g} s: neither decays in the window)"
    return f" (tau {on:.3g} s against {off:.3g} s passive, ratio {row['ratio']:.3g})"


def _what_to_try(row, passive: bool, name: str = "kc") -> str:
    region, kc = row["region"], float(row["kc"])
    if passive and region == "diverged":
        return ("try: the vehicle flips without the damper, so check the airframe and the scenario first "
                "(swingjax simulate --kc 0 --plot)")
    if region == "no decay":
        return ("try: tau has no fit in the evaluation window (no decay, or no swing): a longer --duration and "
                "--window, or a larger kick (--set scenario.kick_force_n=2); look at one run with swingjax simulate --plot")
    if region == "diverged":
        return (f"try: smaller gains (--param {name}=0:{kc / 2:.3g}:5); a diverged seed is a flipped vehicle; "
                f"the lean feedback G = k_c m_L g / m_Q should stay below ~0.4")
    return f"try: smaller gains (--param {name}=0:{kc / 2:.3g}:5) and {_OBSERVER_HINT}"


def _tune_kc(rows: pd.DataFrame, swept, band_text: str, margin: float, name: str = "kc",
             sym: str = "k_c") -> dict:
    """The gain pick; `name`, `sym`: the gain's sweep name and symbol (kc, or g_target under the
    schedule, whose values the "kc" column then holds)."""
    if "kc" not in swept:
        return _not_swept(rows, "kc", sym)
    others = [c for c in swept if c != "kc" and rows[c].nunique() > 1]
    ratios = regions.tau_ratio(rows, by=["kc", *others])
    curve = regions.worst_case(ratios, ["kc"]).sort_values("kc").reset_index(drop=True)
    bound = regions.kc_boundary(ratios).iloc[0]
    largest_safe = bound["largest_safe_kc"]
    if not np.isfinite(largest_safe) or largest_safe == 0.0:
        bad = curve.iloc[0] if not np.isfinite(largest_safe) else curve.iloc[1]
        where = f" at {regions.describe(bad, others)}" if others else ""
        what = (f"the passive runs ({sym} = 0) already " + bad["region"] if not np.isfinite(largest_safe)
                else f"{bad['region']} from {sym} = {bad['kc']:g}")
        raise TuneError(f"no safe {sym} for {band_text}: {what}{where}{_figure(bad)}; "
                        f"{_what_to_try(bad, not np.isfinite(largest_safe), name)}")
    limit = margin * largest_safe
    candidates = curve[(curve["kc"] > 0) & (curve["kc"] <= limit * (1 + 1e-9))]
    if candidates.empty:
        smallest = curve.loc[curve["kc"] > 0, "kc"].min()
        raise TuneError(f"no swept {sym} within the margin for {band_text}: {sym} <= {margin:g} x {largest_safe:g} "
                        f"= {limit:.3g}, smallest swept {sym} > 0 is {smallest:g}; sweep finer {sym} values")
    # A passive swing that does not decay makes every ratio 0: then the shorter decay decides.
    best = candidates.sort_values(["ratio", "tau_on_s", "kc"], kind="stable").iloc[0]
    where = regions.describe(best, others) if others else "every condition"
    if not best["ratio"] < 1.0:
        raise TuneError(f"no {sym} shortens the decay across {band_text}: the best worst-case tau ratio within "
                        f"the margin is {best['ratio']:.3g} ({sym} = {best['kc']:g}, at {where}); "
                        f"{_what_to_try(best, False, name)}")
    return {
        "tuned": True, "value": float(best["kc"]),
        "criterion": (f"smallest worst-case tau_on/tau_off over the band among swept {sym} in "
                      f"(0, margin x largest_safe_kc]; safe = helps or neutral (|ratio - 1| <= "
                      f"{regions.NEUTRAL_BAND:g}) with no diverged seed, for every {sym} from 0 up"),
        "margin": float(margin), "largest_safe_kc": float(largest_safe), "kc_limit": float(limit),
        "limited_by": bound["limited_by"],
        "worst_ratio": float(best["ratio"]), "worst_region": best["region"],
        "worst_tau_on_s": float(best["tau_on_s"]), "worst_tau_off_s": float(best["tau_off_s"]),
        "worst_at": _condition(best, others) if others else None,
        "candidates_kc": [float(v) for v in candidates["kc"]],
        "candidates_worst_ratio": [float(v) for v in candidates["ratio"]],
    }


def _tune_qw(rows: pd.DataFrame, swept, band_text: str, rate_min: float, error_max_pct: float) -> dict:
    if "qw" not in swept:
        return _not_swept(rows, "qw")
    judged = rows
    if "kc" in swept:
        judged = rows[np.isclose(rows["kc"].to_numpy(float), 0.0, atol=regions.KC_ZERO_ATOL)]
        if judged.empty:
            raise TuneError(f"no k_c = 0 rows in {band_text}: Q_W is judged with the damper off")
    others = [c for c in swept if c not in ("kc", "qw") and judged[c].nunique() > 1]
    conv = regions.convergence(judged, by=["qw", *others])
    per_qw = regions.convergence_worst(conv, ["qw"])
    # Where each figure's worst case was found, for the report.
    worst_rate_at = (conv.sort_values("convergence_rate", kind="stable").groupby("qw").head(1)
                     .set_index("qw"))
    ok_rate = per_qw["convergence_rate"] >= rate_min
    ok_error = per_qw["median_abs_error_pct"] <= error_max_pct
    fallback = ""
    if (ok_rate & ok_error).any():
        pick = per_qw[ok_rate & ok_error].sort_values(["median_convergence_time_s", "median_abs_error_pct"],
                                                     kind="stable").iloc[0]
    elif ok_rate.any():
        pick = per_qw[ok_rate].sort_values(["median_abs_error_pct", "median_convergence_time_s"],
                                           kind="stable").iloc[0]
        fallback = (f"no Q_W keeps the worst-case median |error| <= {error_max_pct:g} %; picked the smallest "
                    f"worst-case error among those converging in >= {rate_min:.0%} of seeds")
    else:
        pick = per_qw.sort_values(["convergence_rate", "median_convergence_time_s"],
                                  ascending=[False, True], kind="stable").iloc[0]
        at = worst_rate_at.loc[pick["qw"]]
        where = f", worst at {regions.describe(at, others)}" if others else ""
        if pick["convergence_rate"] < regions.CONVERGED_RATE_MIN:
            raise TuneError(f"no Q_W converges in at least {regions.CONVERGED_RATE_MIN:.0%} of the seeds across "
                            f"{band_text}: best is Q_W = {pick['qw']:g} with {pick['convergence_rate']:.0%}"
                            + (f" ({where[2:]})" if where else ""))
        fallback = (f"no Q_W converges in >= {rate_min:.0%} of seeds everywhere in the band; picked the highest "
                    f"worst-case rate ({pick['convergence_rate']:.0%}{where})")
    at = worst_rate_at.loc[pick["qw"]]
    return {
        "tuned": True, "value": float(pick["qw"]),
        "criterion": (f"among Q_W with worst-case convergence rate >= {rate_min:g} and worst-case median "
                      f"|EKF-FFT error| <= {error_max_pct:g} %, the shortest worst-case median "
                      f"convergence time"),
        "fallback": fallback or None,
        "judged_on": "k_c = 0 rows" if "kc" in swept else "all rows",
        "worst_convergence_rate": float(pick["convergence_rate"]),
        "worst_median_convergence_time_s": float(pick["median_convergence_time_s"]),
        "worst_median_abs_error_pct": float(pick["median_abs_error_pct"]),
        "worst_rate_at": _condition(at, others) if others else None,
        "candidates_qw": [float(v) for v in per_qw["qw"]],
        "candidates_worst_rate": [float(v) for v in per_qw["convergence_rate"]],
        "candidates_worst_time_s": [float(v) for v in per_qw["median_convergence_time_s"]],
        "candidates_worst_error_pct": [float(v) for v in per_qw["median_abs_error_pct"]],
    }
