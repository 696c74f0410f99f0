"""Study files: one TOML per experiment (studies/*.toml), `load(path)` -> a Study whose spec the sweep
engine runs. Tables [study], [grid], [fixed], [reference], [report], [[check]], [[variant]]; the
format is in docs/engine.md. Validated before anything compiles; errors name the file, the key and
the reason, in one line.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from swingjax import files
from swingjax.engine import grid
from swingjax.engine.spec import SweepError, SweepSpec, base_params, make_spec
from swingjax.settings import Given, SettingsError, compose
from swingjax.settings.ground import DEFAULT, ground as find_ground
from swingjax.sim.params import ParamError, field_meta

TOP_KEYS = {"study", "grid", "fixed", "reference", "report", "check", "variant"}
STUDY_KEYS = {"name", "title", "paper", "scenario", "seeds", "duration_s", "window_s", "notes", "findings",
              "airframe", "ground"}
REFERENCE_KEYS = {"source", "columns", "rows", "n", "notes", "rel_tol"}
REPORT_KEYS = {"x", "x_plot", "metrics", "representative"}
# Figures that are fixed by a condition's parameters, so a plot can use them as its axis
# (report.x_plot) while the lines still follow report.x.
PLOT_AXIS_FIGURES = {"lean_feedback_gain"}
# The figures a summary has statistics of (report.summarize): the names report.metrics and a
# check's metric may use.
STAT_METRICS = ["tau_s", "tau_r2", "swing_freq_hz", "ekf_freq_hz", "ekf_fft_diff_hz", "ekf_fft_diff_pct",
                "ekf_fft_abs_diff_pct", "convergence_time_s", "drel_rms_m", "drel_max_m", "max_tilt_deg",
                "max_corr_deg", "pivot_damping_1_s", "lean_feedback_gain",
                "mest_settle_s", "mest_final_kg", "kc_peak", "max_corr_after_change_deg"]
RATE_METRICS = ["converged", "diverged"]
CHECK_KINDS = {"argmin_in", "ratio_below", "ratio_above", "not_below", "rate_at_least",
               "rate_below", "increases", "decreases"}


def matches(column, value):
    """Rows whose value equals `value`: strings exactly, numbers to 1e-6 relative (never by an
    absolute tolerance: noise parameters of 1e-11 and 1e-12 are different conditions)."""
    import numpy as np
    if isinstance(value, str):
        return (column.astype(str) == value).to_numpy()
    v = float(value)
    return np.isclose(np.asarray(column, dtype=np.float64), v, rtol=1e-6, atol=0.0 if v != 0.0 else 1e-12)


class StudyError(ValueError):
    """A malformed study file; one line naming the file, the key and the reason."""


@dataclasses.dataclass(frozen=True)
class Study:
    path: Path
    name: str
    title: str
    paper: str
    scenario: str
    spec: SweepSpec
    reference: dict
    report: dict
    checks: tuple
    notes: str = ""
    variants: tuple = ()          # ((name, {swept name: value}), ...)
    findings: str = ""            # what a person concluded from the committed run
    airframe: str = ""            # the airframe profile the rollouts start from ("" = params.py's own)
    findings_airframe: str = ""   # the one the findings were written on (the file's own study.airframe)
    ground: str = DEFAULT         # settings/ground.py's ground beneath the file (study.ground)

    @property
    def group_names(self) -> list:
        """The columns a condition is told by: the grid's names, then `variant` if any."""
        if not self.variants:
            return list(self.spec.names)
        vnames = {k for _, v in self.variants for k in v}
        return [n for n in self.spec.names if n not in vnames] + ["variant"]

    def variant_of(self, df):
        """The variant name of each row of a runs table."""
        import numpy as np
        out = np.full(len(df), "", dtype=object)
        for name, vals in self.variants:
            m = np.ones(len(df), bool)
            for k in {k for _, v in self.variants for k in v}:
                m &= matches(df[k], vals.get(k, self._default(k)))
            out[m & (out == "")] = name
        return out

    def _default(self, name):
        return float(grid.user_value(name, base_params(self.spec.fixed)))


def _err(path, key, reason):
    return StudyError(f"{path}: {key}: {reason}")


def _expect(path, key, value, types, what):
    if isinstance(value, bool) or not isinstance(value, types):
        raise _err(path, key, f"expected {what}, got {type(value).__name__} {value!r}")
    return value


def _unknown(path, table, got, allowed):
    extra = sorted(set(got) - set(allowed))
    if extra:
        raise _err(path, f"{table}.{extra[0]}" if table else extra[0],
                   f"unknown key (allowed: {', '.join(sorted(allowed))})")


def load(path: Path | str, seeds: int | None = None, airframe: str | None = None) -> Study:
    """`airframe` (a profile name or path) replaces the study's own study.airframe."""
    path = Path(path)
    raw = files.read_toml(path, "study file", StudyError)
    _unknown(path, "", raw, TOP_KEYS)
    st = _expect(path, "study", raw.get("study", {}), dict, "a table")
    _unknown(path, "study", st, STUDY_KEYS)
    name = _expect(path, "study.name", st.get("name", path.stem), str, "a string")
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise _err(path, "study.name", f"{name!r} must be letters, digits, '_' or '-'")
    scenario = None
    if "scenario" in st:
        scenario = (_expect(path, "study.scenario", st["scenario"], str, "a string"), f"{path}: study.scenario")
    n_seeds = seeds if seeds is not None else _expect(path, "study.seeds", st.get("seeds", 32), int, "an integer")
    if n_seeds < 1:
        raise _err(path, "study.seeds", f"{n_seeds} must be a positive integer")
    duration = None
    if "duration_s" in st:
        duration = (float(_expect(path, "study.duration_s", st["duration_s"], (int, float), "a number")),
                    f"{path}: study.duration_s")
    window = st.get("window_s")
    if window is not None:
        window = float(_expect(path, "study.window_s", window, (int, float), "a number"))

    axes = _axes(path, _expect(path, "grid", raw.get("grid", {}), dict, "a table"))
    given, modes = _fixed(path, _expect(path, "fixed", raw.get("fixed", {}), dict, "a table"))
    variants = _variants(path, raw.get("variant", []), axes)
    ground_name = _expect(path, "study.ground", st.get("ground", DEFAULT), str, "a string")
    try:
        base = find_ground(ground_name, f"{path}: study.ground")
    except SettingsError as e:
        raise StudyError(str(e)) from None
    af = airframe if airframe is not None else st.get("airframe", base.airframe)
    profile = None if af is None else _airframe(path, af, given=airframe is not None)
    vnames = sorted({k for _, v in variants for k in v})
    varied = [(k, [v[k] for _, v in variants if k in v]) for k in vnames]
    where = {a.name: f"{path}: grid.{a.name}" for a in axes} | {k: f"{path}: variant.{k}" for k in vnames}
    try:
        composed = compose(given=given, modes=modes, scenario=scenario, duration=duration,
                           swept=[(a.name, a.values) for a in axes], varied=varied, profile=profile,
                           path_rules=False, swept_where=where, ground=(base, f"{path}: study.ground {ground_name}"))
    except SettingsError as e:
        raise StudyError(str(e) if str(path) in str(e) else f"{path}: {e}") from None
    if window is None:
        window = grid.SCENARIO_WINDOW_S.get(composed.scenario)
    fixed = composed.fixed
    points = None
    if variants:
        axes, points = _variant_points(axes, variants, fixed, composed.duration_s)
    try:
        spec = make_spec(axes, seeds=n_seeds, fixed=fixed, duration_s=composed.duration_s, window_s=window,
                         where=str(path), points=points)
    except (SweepError, ParamError, grid.GridError) as e:
        raise StudyError(str(e) if str(path) in str(e) else f"{path}: {e}") from None

    names = list(spec.names) + (["variant"] if variants else [])
    reference = _reference(path, raw.get("reference", {}), names)
    report = _report(path, raw.get("report", {}), names)
    checks = _checks(path, raw.get("check", []), names)
    return Study(path, name, st.get("title", name), st.get("paper", ""), composed.scenario, spec,
                 reference, report, checks, st.get("notes", ""), variants, st.get("findings", ""),
                 "" if af is None else str(af), str(st.get("airframe", base.airframe or "")), ground_name)


def _airframe(path, name, given) -> tuple[dict, str]:
    """(the profile's settings, where) for the composer, which lays them beneath the study's own."""
    from swingjax.settings import airframe
    key = "--airframe" if given else "study.airframe"
    if not isinstance(name, str) or not name:
        raise _err(path, key, f"expected a profile name or path, got {name!r}")
    ref = Path(name)
    if not given and (ref.suffix or len(ref.parts) > 1) and not ref.is_absolute():
        ref = path.parent / ref
    try:
        profile = airframe.load(ref)
    except airframe.AirframeError as e:
        raise _err(path, key, str(e)) from None
    return profile.settings, f"{path}: {key} {name}"


def _variants(path, items, axes) -> tuple:
    _expect(path, "variant", items, list, "an array of tables ([[variant]])")
    out, seen = [], set()
    gridded = {a.name for a in axes}
    for i, v in enumerate(items):
        key = f"variant[{i}]"
        _expect(path, key, v, dict, "a table")
        name = _expect(path, f"{key}.name", v.get("name"), str, "a string")
        if name in seen:
            raise _err(path, f"{key}.name", f"{name!r} given twice")
        seen.add(name)
        vals = {}
        for k, x in v.items():
            if k == "name":
                continue
            if k not in grid.SWEEPABLE:
                raise _err(path, f"{key}.{k}", f"unknown name; valid names: {grid.valid_names()}")
            if k in gridded:
                raise _err(path, f"{key}.{k}", "also in [grid]")
            _expect(path, f"{key}.{k}", x, (int, float), "a number")
            try:
                grid.check_values(k, [float(x)], f"{path}: {key}.{k}")
            except grid.GridError as e:
                raise StudyError(str(e)) from None
            vals[k] = float(x)
        out.append((name, vals))
    return tuple(out)


def _variant_points(axes, variants, fixed, duration):
    """Grid points x variants as explicit points; a variant's unset names keep the base value."""
    vnames = sorted({k for _, v in variants for k in v})
    base = base_params(tuple(sorted({**fixed, "scenario.duration_s": float(duration)}.items())))
    default = {k: float(grid.user_value(k, base)) for k in vnames}
    rows = []
    for p in grid.full_grid(axes):
        for _, vals in variants:
            rows.append(list(p) + [vals.get(k, default[k]) for k in vnames])
    vaxes = [grid.Axis(k, tuple(sorted({vals.get(k, default[k]) for _, vals in variants})), False, "variants")
             for k in vnames]
    return list(axes) + vaxes, rows


def _axes(path, table) -> list:
    if not table:
        raise _err(path, "grid", "empty grid: give at least one swept name")
    axes = []
    for name, value in table.items():
        key = f"grid.{name}"
        if name not in grid.SWEEPABLE:
            raise _err(path, key, f"unknown name; valid names: {grid.valid_names()}")
        if isinstance(value, str):
            text = value
        elif isinstance(value, list):
            if not value:
                raise _err(path, key, "empty list of values")
            for v in value:
                _expect(path, key, v, (int, float), "a list of numbers")
            text = ",".join(repr(float(v)) for v in value)
        else:
            raise _err(path, key, f"expected a list of numbers or a range string, got {value!r}")
        try:
            axes.append(grid.parse_axis(f"{name}={text}", where=f"{path}: grid"))
        except grid.GridError as e:
            raise StudyError(str(e)) from None
    return axes


def _fixed(path, table) -> tuple[list, list]:
    """[fixed] -> (Given settings, (mode, choice, where) modes) for the composer, which checks the values."""
    given, modes = [], []
    for name, value in table.items():
        key = f"fixed.{name}"
        if name in grid.MODES:
            choices = grid.MODES[name][1]
            if value not in choices:
                raise _err(path, key, f"{value!r}: expected one of {', '.join(choices)}")
            modes.append((name, value, f"{path}: {key}"))
            continue
        _expect(path, key, value, (int, float), "a number")
        if name not in grid.SWEEPABLE:
            group, _, leaf = name.partition(".")
            try:
                field_meta(group, leaf)
            except (KeyError, AttributeError):
                raise _err(path, key, f"unknown name; use a swept name ({grid.valid_names()}), a mode "
                           f"({', '.join(grid.MODES)}) or group.field") from None
        given.append(Given(name, float(value), f"{path}: {key}"))
    return given, modes


def _reference(path, table, names) -> dict:
    if not table:
        return {}
    _expect(path, "reference", table, dict, "a table")
    _unknown(path, "reference", table, REFERENCE_KEYS)
    cols = _expect(path, "reference.columns", table.get("columns", []), list, "a list of column names")
    rows = _expect(path, "reference.rows", table.get("rows", []), list, "a list of rows")
    for i, row in enumerate(rows):
        _expect(path, f"reference.rows[{i}]", row, list, "a list")
        if len(row) != len(cols):
            raise _err(path, f"reference.rows[{i}]", f"{len(row)} values for {len(cols)} columns")
    if "rel_tol" in table:
        tol = _expect(path, "reference.rel_tol", table["rel_tol"], (int, float), "a number")
        if not 0.0 < tol < 1.0:
            raise _err(path, "reference.rel_tol", f"{tol!r} must lie between 0 and 1")
    for c in cols:
        if c in names:
            continue
        metric, _, stat = c.partition(".")
        if stat not in {"mean", "std", "min", "max", "median", "rate"}:
            raise _err(path, "reference.columns", f"{c!r}: expected a swept name or metric.stat")
    return dict(table)


def _report(path, table, names) -> dict:
    _expect(path, "report", table, dict, "a table")
    _unknown(path, "report", table, REPORT_KEYS)
    x = table.get("x", names[0])
    if x not in names:
        raise _err(path, "report.x", f"{x!r} is not swept (swept: {', '.join(names)})")
    x_plot = table.get("x_plot", x)
    if x_plot != x and x_plot not in PLOT_AXIS_FIGURES:
        raise _err(path, "report.x_plot", f"{x_plot!r}: expected {x!r} or one of {', '.join(sorted(PLOT_AXIS_FIGURES))}")
    metrics = table.get("metrics", ["tau_s"])
    _expect(path, "report.metrics", metrics, list, "a list of metric names")
    for m in metrics:
        if m not in STAT_METRICS + RATE_METRICS:
            raise _err(path, "report.metrics", f"{m!r}: not a figure of the runs (figures: "
                                               f"{', '.join(STAT_METRICS + RATE_METRICS)})")
    reps = table.get("representative", [])
    _expect(path, "report.representative", reps, list, "a list of inline tables")
    for i, r in enumerate(reps):
        _expect(path, f"report.representative[{i}]", r, dict, "an inline table")
        for k in r:
            if k not in names:
                raise _err(path, f"report.representative[{i}].{k}", "not a swept name")
    return {"x": x, "x_plot": x_plot, "metrics": list(metrics), "representative": list(reps)}


def _checks(path, items, names) -> tuple:
    _expect(path, "check", items, list, "an array of tables ([[check]])")
    out = []
    for i, c in enumerate(items):
        key = f"check[{i}]"
        _expect(path, key, c, dict, "a table")
        kind = c.get("kind")
        if kind not in CHECK_KINDS:
            raise _err(path, f"{key}.kind", f"{kind!r}: expected one of {', '.join(sorted(CHECK_KINDS))}")
        if "claim" not in c:
            raise _err(path, f"{key}.claim", "missing: say in words what the paper claims")
        for k in ("where", "base"):
            for name in c.get(k, {}):
                if name not in names:
                    raise _err(path, f"{key}.{k}.{name}", "not a swept name")
        if "given" in c:  # a premise: another check that must appear for this one to mean anything
            g = _expect(path, f"{key}.given", c["given"], dict, "an inline table (a check)")
            if g.get("kind") not in CHECK_KINDS:
                raise _err(path, f"{key}.given.kind", f"{g.get('kind')!r}: expected one of {', '.join(sorted(CHECK_KINDS))}")
            for k in ("where", "base"):
                for name in g.get(k, {}):
                    if name not in names:
                        raise _err(path, f"{key}.given.{k}.{name}", "not a swept name")
        out.append(dict(c))
    return tuple(out)
