"""Study files are validated before anything compiles; the smoke study runs and its report tells the truth."""

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swingjax.study import report, runner, study
from swingjax.engine import store

REPO = Path(__file__).resolve().parents[1]
STUDIES = sorted((REPO / "studies").glob("*.toml"))


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_every_shipped_study_file_loads(path):
    st = study.load(path)
    assert st.spec.n_rollouts >= 1 and st.name == path.stem
    for c in st.checks:
        assert c["claim"]


GOOD = """
[study]
name = "t"
seeds = 2
duration_s = 10.0
[grid]
kc = [0.0, 0.3]
[fixed]
freq_mode = "frozen"
"""


@pytest.mark.parametrize("text, key, reason", [
    (GOOD + "bogus = 1\n", "fixed.bogus", "unknown name"),
    (GOOD.replace("seeds = 2", "seeds = 2\ncolour = 1"), "study.colour", "unknown key"),
    (GOOD + "[extra]\n", "extra", "unknown key"),
    (GOOD.replace("seeds = 2", 'seeds = "two"'), "study.seeds", "expected an integer"),
    (GOOD.replace("kc = [0.0, 0.3]", "kc = []"), "grid.kc", "empty list"),
    (GOOD.replace("[grid]\nkc = [0.0, 0.3]", "[grid]"), "grid", "empty grid"),
    (GOOD.replace("kc = [0.0, 0.3]", "length = [1.0, 0.0]"), "cable_length_m", "must be > 0"),
    (GOOD.replace('freq_mode = "frozen"', 'freq_mode = "sometimes"'), "fixed.freq_mode", "expected one of"),
    (GOOD.replace("kc = [0.0, 0.3]", 'kc = ["a"]'), "grid.kc", "a list of numbers"),
    (GOOD + "[[check]]\nkind = \"argmin_in\"\n", "check[0].claim", "missing"),
    ("[study\n", "", "not valid TOML"),
    (GOOD + '[report]\nx = "kc"\nx_plot = "tau_s"\n', "report.x_plot", "expected 'kc' or one of lean_feedback_gain"),
    (GOOD + '[[check]]\nclaim = "c"\nkind = "ratio_above"\ngiven = {kind = "bigger"}\n', "check[0].given.kind",
     "expected one of"),
    (GOOD + '[[check]]\nclaim = "c"\nkind = "ratio_above"\ngiven = {kind = "ratio_below", where = {mass = 1}}\n',
     "check[0].given.where.mass", "not a swept name"),
    (GOOD + '[reference]\ncolumns = ["kc", "tau_s.mean"]\nrows = [[0.0, 1.0]]\nrel_tol = 2\n', "reference.rel_tol",
     "between 0 and 1"),
])
def test_malformed_study_files_are_refused_naming_file_key_and_reason(tmp_path, text, key, reason):
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(study.StudyError) as e:
        study.load(path)
    msg = str(e.value)
    assert str(path) in msg and key in msg and reason in msg, msg
    assert "\n" not in msg


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke")
    st = study.load(REPO / "studies" / "smoke.toml")
    res = runner.run(st, out, command="swingjax run studies/smoke.toml")
    return st, out, res


@pytest.mark.slow
def test_smoke_study_writes_table_summary_plots_and_report(smoke):
    st, out, res = smoke
    df = store.load_table(out)
    assert len(df) == st.spec.n_rollouts
    for name in ["summary.csv", "report.md"] + res["plots"]:
        assert (out / name).is_file(), name
    assert {"paths.png", "envelopes.png", "convergence.png"} <= set(res["plots"])


@pytest.mark.slow
def test_report_numbers_are_the_ones_in_the_parquet_file(smoke):
    st, out, _ = smoke
    df = store.load_table(out)
    text = (out / "report.md").read_text()
    summary = pd.read_csv(out / "summary.csv")
    for (kc, inj), g in df.groupby(["kc", "inject_accel"]):
        rms = g["drel_rms_m"].to_numpy()[~g["diverged"].to_numpy(bool)]   # statistics leave out the diverged
        row = summary[(np.isclose(summary.kc, kc)) & np.isclose(summary.inject_accel, inj)]
        assert row["diverged.n"].iloc[0] == int(g["diverged"].sum())
        if not rms.size:
            continue
        assert row["drel_rms_m.mean"].iloc[0] == pytest.approx(rms.mean(), rel=1e-5)
        # the markdown row of this condition carries the same mean, as printed
        line = next(l for l in text.splitlines()
                    if re.match(rf"\| {report._fmt(kc)} \| {report._fmt(inj)} \| {len(g)} \|", l))
        assert report._fmt(float(rms.mean())) in line
    # the check line states the ratio computed from the same medians
    on = df[(df.kc == 0.3) & (df.inject_accel == 0)]["drel_rms_m"].median()
    off = df[(df.kc == 0.0) & (df.inject_accel == 0)]["drel_rms_m"].median()
    assert f"ratio {on / off:.2f}" in text


def test_checks_evaluate_known_tables():
    # 32 seeds per condition, a small spread around the medians of a U-shaped table
    med = {0.0: 6.0, 0.1: 5.0, 0.2: 2.0, 0.3: 2.5, 0.5: 7.0}
    spread = np.linspace(-0.1, 0.1, 32)
    runs = pd.DataFrame([{"kc": k, "tau_s": m + d, "diverged": False} for k, m in med.items() for d in spread])
    names = ["kc"]
    ok, _ = report.evaluate_check({"kind": "argmin_in", "metric": "tau_s", "x": "kc", "lo": 0.2, "hi": 0.4}, runs, names)
    assert ok is True
    ok, detail = report.evaluate_check({"kind": "ratio_below", "metric": "tau_s", "where": {"kc": 0.3},
                                        "base": {"kc": 0.0}, "value": 0.5}, runs, names)
    assert ok is True and "ratio 0.42" in detail
    ok, _ = report.evaluate_check({"kind": "not_below", "metric": "tau_s", "x": "kc", "x_min": 0.5,
                                   "base": {"kc": 0.0}, "value": 0.8}, runs, names)
    assert ok is True
    ok, _ = report.evaluate_check({"kind": "decreases", "metric": "tau_s", "x": "kc"}, runs[runs.kc <= 0.2], names)
    assert ok is True
    ok, _ = report.evaluate_check({"kind": "argmin_in", "metric": "tau_s", "x": "kc", "lo": 0.4, "hi": 0.6}, runs, names)
    assert ok is False


def test_findings_written_on_another_airframe_are_flagged_as_such(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(GOOD.replace('seeds = 2', 'seeds = 2\nfindings = "k_c 0.3 damps."'))
    own = "\n".join(report.findings_lines(study.load(path)))
    other = "\n".join(report.findings_lines(study.load(path, airframe="umemoto-pixhawk6c")))
    assert "## What this shows" in own and "may not hold" not in own
    assert "## What this shows" not in other and "this run flew `umemoto-pixhawk6c`" in other
    assert "k_c 0.3 damps." in other
