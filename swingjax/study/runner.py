"""`swingjax run STUDY.toml`: the study's grid through the sweep engine, then its summary, plots
and report.

    runner.run(study.load(Path("studies/gain_damping.toml")))     # results/gain_damping/
    runner.write_report(st, store.load_table(out), out)           # --report-only

The files it writes: docs/engine.md.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from swingjax.engine import grid, simulation, sweep
from swingjax.files import write_atomic
from swingjax.sim.params import SimParams, with_values
from swingjax.study import plots, report
from swingjax.study.study import Study


def condition_params(st: Study, values: dict) -> SimParams:
    changes = dict(st.spec.fixed)
    values = dict(values)
    if "variant" in values:
        values.update(dict(st.variants)[values.pop("variant")])
    for name, v in values.items():
        changes.update({k: float(np.asarray(x)[0]) for k, x in grid.leaf_values(name, [v]).items()})
    return with_values(SimParams(), changes, where=str(st.path))


def _label(values: dict) -> str:
    return ", ".join(f"{k} = {v:g}" if not isinstance(v, str) else f"{k}: {v}" for k, v in values.items())


def run(st: Study, out_dir: Path | None = None, force: bool = False, resume: bool = False,
        command: str | None = None, traces: bool = True, progress: sweep.Progress | None = None) -> dict:
    out = Path(out_dir) if out_dir is not None else Path("results") / st.name
    df = sweep.run(st.spec, out, resume=resume, force=force, progress=progress)
    return write_report(st, df, out, command=command, traces=traces)


def write_report(st: Study, df: pd.DataFrame, out: Path, command: str | None = None,
                 traces: bool = True) -> dict:
    names = st.group_names
    if st.variants:
        df = df.assign(variant=st.variant_of(df))
    df = report.with_derived(df)
    summary = report.summarize(df, names)
    write_atomic(out / "summary.csv", lambda tmp: summary.to_csv(tmp, index=False, float_format="%.6g"))
    checks = [(c, report.evaluate_check(c, df, names)) for c in st.checks]
    ref = report.reference_table(st, summary)
    made = []
    x = st.report["x"]
    group = [n for n in names if n != x] or None
    for m in st.report["metrics"]:
        if f"{m}.mean" not in summary:
            continue
        x_plot = st.report.get("x_plot", x)
        share = 1.0 - summary[f"{m}.n"] / summary["n"]   # diverged, or for tau also no decay
        if x_plot != x:  # a figure fixed by each condition; the lines still follow x
            name = f"{m}_vs_{x_plot}.png"
            plots.metric_vs_x(summary.assign(**{x_plot: summary[f"{x_plot}.median"]}), x_plot, m,
                              group, out / name, None, excluded_share=share,
                              excluded_max=report.EXCLUDED_MAX)
        else:
            name = f"{m}_vs_{x}.png"
            plots.metric_vs_x(summary, x, m, group, out / name, report.paper_points(ref, m, x, group),
                              excluded_share=share, excluded_max=report.EXCLUDED_MAX)
        made.append(name)
    if traces and st.report["representative"]:
        made += _trace_plots(st, out)
    elif st.report["representative"]:
        made += [p for p in ("mass_gain.png", "paths.png", "envelopes.png", "convergence.png") if (out / p).is_file()]
    cmd = command or "swingjax run " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    text = report.markdown(st, summary, checks, ref, cmd, made, len(df))
    write_atomic(out / "report.md", lambda tmp: Path(tmp).write_text(text))
    return {"out": out, "summary": summary, "checks": checks, "reference": ref, "plots": made}


def _trace_plots(st: Study, out: Path) -> list:
    runs, change = [], []
    for values in st.report["representative"]:
        p = condition_params(st, values)
        tr, figs = simulation.run_one(p, seed=0, impl=st.spec.impl)
        runs.append((_label(values) + ", seed 0", tr, figs))
        change.append(float(p.scenario.payload_change) > 0.5)
    on = float(with_values(SimParams(), dict(st.spec.fixed)).scenario.control_on_s)
    made = []
    if any(change):  # a payload dropped or picked up: does the estimate follow, the gain stay down?
        plots.mass_gain([(lab, tr) for lab, tr, _ in runs], float(p.damper.kc_max), out / "mass_gain.png")
        made.append("mass_gain.png")
    if st.scenario == "zigzag":
        plots.paths_ne([(lab, tr) for lab, tr, _ in runs], out / "paths.png")
        made.append("paths.png")
    plots.envelopes([(lab, tr, f, on, st.spec.window_s) for lab, tr, f in runs], out / "envelopes.png")
    plots.convergence(runs, out / "convergence.png")
    return made + ["envelopes.png", "convergence.png"]
