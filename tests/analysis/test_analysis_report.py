"""analysis/report.py end to end on a simulated export, and the APA formatting it prints."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from sqlalchemy import create_engine, text

from analysis import stats
from analysis.document import fmt_p, p_clause, to_markdown
from analysis.ratings import read_ratings
from analysis.render import oneway_sentence, report_blocks, rm_sentence
from analysis.report import main
from analysis.results import analyse
from analysis.simulation.side_by_side import SimulationConfig, simulate_study

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def export_csv(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("export") / "ratings.csv"
    simulate_study(SimulationConfig(n_participants=22, n_excluded=2, seed=0)).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def report_dir(export_csv, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report") / "report"
    assert main([str(export_csv), "--out", str(out)]) == 0
    return out


def test_every_output_is_written(report_dir):
    for name in ("report.md", "report.html", "figure.png", "figure.svg", "results.json"):
        assert (report_dir / name).stat().st_size > 0, name
    assert (report_dir / "figure.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in (report_dir / "figure.svg").read_text()
    tables = {p.stem for p in (report_dir / "tables").glob("*.csv")}
    assert {"descriptives", "rm_anova", "pairwise_t", "friedman", "wilcoxon", "paper_oneway_anova",
            "paper_pairwise_t", "all_ratings_anova", "all_ratings_pairwise_t"} <= tables  # fmt: skip
    rm = pd.read_csv(report_dir / "tables" / "rm_anova.csv")
    assert list(rm["question"]) == ["Q1", "Q2", "Q3"]


def test_results_json_has_the_documented_keys_and_the_library_numbers(report_dir, export_csv):
    results = json.loads((report_dir / "results.json").read_text())
    assert results["input"]["participants_analysed"] == 20
    assert results["input"]["participants_excluded"] == 2
    assert results["input"]["rows_excluded"] == 2 * 15 * 3 * 3
    assert set(results["questions"]) == {"Q1", "Q2", "Q3"}
    q1 = results["questions"]["Q1"]
    assert {"descriptives", "rm_anova", "pairwise_t", "friedman", "wilcoxon", "all_ratings_anova"} <= set(q1)
    assert (
        "oneway_anova" not in q1
    )  # the all-ratings ANOVA is never filed under a name that suggests the paper
    rm = q1["rm_anova"]
    assert {"F", "df1", "df2", "p", "eps_gg", "p_gg", "ng2", "mauchly_W", "mauchly_p"} <= set(rm)
    assert (rm["df1"], rm["df2"]) == (2, 38)
    every = q1["all_ratings_anova"]
    assert every["df2"] == 897 and "independent observation" in every["design"]
    assert "not the paper's analysis" in every["design"]
    # the paper's analysis: one-way ANOVA on the 20 x 3 participant means, pooled-SD t-tests on them
    paper = q1["paper_oneway_anova"]
    assert set(paper) == {"F", "df1", "df2", "p", "eta2", "n"}
    assert (paper["df1"], paper["df2"], paper["n"]) == (2, 57, 20)
    assert [set(r) for r in q1["paper_pairwise_t"]] == [{"a", "b", "t", "df", "p", "p_bonf"}] * 3
    assert all(r["df"] == 57 and r["p_bonf"] == min(3 * r["p"], 1.0) for r in q1["paper_pairwise_t"])
    # one-way SS_condition / SS_total of the means is generalised eta squared of the RM ANOVA
    assert paper["eta2"] == pytest.approx(rm["ng2"], rel=1e-9)
    for row in q1["pairwise_t"]:
        assert {"a", "b", "t", "df", "p", "p_bonf", "dz"} <= set(row)
    assert [(r["a"], r["b"]) for r in q1["pairwise_t"]] == [
        ("original", "predicted"),
        ("original", "mismatched"),
        ("predicted", "mismatched"),
    ]
    data = read_ratings(export_csv).data
    direct = stats.rm_anova(data[data["question"] == "Q1"]).iloc[0]
    assert rm["F"] == pytest.approx(direct["F"], rel=1e-12)
    assert rm["p_gg"] == pytest.approx(direct["p_gg"], rel=1e-12)


def test_report_states_design_exclusions_tests_and_software(report_dir):
    md = (report_dir / "report.md").read_text()
    results = json.loads((report_dir / "results.json").read_text())
    rm = results["questions"]["Q1"]["rm_anova"]
    assert f"F(2, 38) = {rm['F']:.2f}, p < .001" in md
    ow = results["questions"]["Q1"]["all_ratings_anova"]
    assert f"F(2, 897) = {ow['F']:.2f}" in md
    paper = results["questions"]["Q1"]["paper_oneway_anova"]
    assert f"Q1: F(2, 57) = {paper['F']:.2f}" in md and "the paper reported F(2, 19) = 31.440" in md
    assert "The paper printed F(2, 19) for its 20 participants" in md
    assert "no standard ANOVA of that design gives df2 = 19" in md
    assert "(2, 38)" in md and "(2, 57)" in md and "lower-bound correction (1, 19)" in md
    assert md.index("Primary analysis") < md.index("The paper's analysis (section 6.2), secondary")
    assert "2 participants excluded by the study's rules (sim20, sim21), 270 of 2970 rows dropped" in md
    assert "n = 20" in md
    assert "within subjects" in md and "not the paper's analysis; comparison only" in md
    assert "Greenhouse-Geisser" in md and "Mauchly W" in md
    assert "![figure](figure.png)" in md
    assert "within-subject CI (Cousineau-Morey)" in md
    for package in ("pandas", "scipy", "pingouin", "statsmodels"):
        assert f"- {package} " in md
    html = (report_dir / "report.html").read_text()
    assert html.count("<table>") == md.count("\n|---")
    assert f"F(2, 38) = {rm['F']:.2f}, p &lt; .001" in html
    assert "<img src='figure.png'" in html


def test_bad_input_exits_1_with_the_line(export_csv, tmp_path, capsys):
    bad = pd.read_csv(export_csv, dtype=str, keep_default_na=False)
    bad.loc[40, "rating"] = "9"
    path = tmp_path / "bad.csv"
    bad.to_csv(path, index=False)
    assert main([str(path), "-o", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "bad.csv:42: rating outside 1..7: '9'" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_runs_as_a_script_from_the_database(export_csv, tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    engine = create_engine(url)
    pd.read_csv(export_csv).to_sql("answers", engine, index=False)
    with engine.begin() as conn:
        conn.execute(text("CREATE VIEW ratings_export AS SELECT * FROM answers"))
    engine.dispose()
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "analysis/report.py", "--db", url, "--out", str(out), "--engine", "numpy"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "20 participants analysed, 2 excluded (270 rows)" in done.stderr
    assert "\r" not in done.stderr  # no progress bar when stderr is not a terminal
    assert json.loads((out / "results.json").read_text())["design"]["engine"] == "numpy"


def test_ordinal_model_in_the_report(tmp_path):
    config = SimulationConfig(n_participants=8, n_trials=6, seed=3, effects=(("Q1", (0.0, -1.0, -0.5)),))
    path = tmp_path / "r.csv"
    simulate_study(config).to_csv(path, index=False)
    results = analyse(read_ratings(path), ordinal=True)
    md = to_markdown(report_blocks(results))
    assert "cumulative-link (proportional-odds logit) model" in md
    assert "Wald \u03c7\u00b2(2) = " in md


def test_apa_formatting():
    assert [fmt_p(p) for p in (0.0004, 0.0123, 0.05, 0.9996)] == ["< .001", ".012", ".050", "> .999"]
    assert p_clause(0.0004) == "p < .001" and p_clause(0.2, "p_bonf") == "p_bonf = .200"
    row = pd.Series({"F": 31.4398, "df1": 2, "df2": 38, "p": 1e-8, "ng2": 0.45, "k": 3, "eps_gg": 0.9,
                     "p_gg": 2e-8, "mauchly_W": 0.95, "mauchly_p": 0.62})  # fmt: skip
    assert rm_sentence(row).startswith("F(2, 38) = 31.44, p < .001, \u03b7\u00b2G = .45; Greenhouse-Geisser")
    assert "F(1.80, 34.20), p < .001; Mauchly W = .95, p = .620" in rm_sentence(row)
    assert oneway_sentence(pd.Series({"F": 4.846, "df1": 2, "df2": 27, "p": 0.0159, "eta2": 0.264})) == (
        "F(2, 27) = 4.85, p = .016, \u03b7\u00b2 = .26"
    )
