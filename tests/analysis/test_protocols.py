"""Slider and pairwise exports end to end: the data dictionary, bad input per protocol, the report's keys."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from analysis.__main__ import main as analysis_main
from analysis.protocols import DictionaryError, design_from_dict, dictionary_dict, read_dictionary
from analysis.ratings import RatingsError, read_ratings
from analysis.simulate import config_from_dict
from analysis.simulation.pairwise import PairwiseConfig
from analysis.simulation.sliders import SliderConfig

SMALL_SLIDERS = ["--protocol", "sliders", "--participants", "10", "--pages", "4", "--excluded", "1"]
SMALL_PAIRWISE = ["--protocol", "pairwise", "--participants", "8", "--excluded", "1"]


def _simulate(tmp_path: Path, name: str, options: list[str]) -> Path:
    path = tmp_path / name / f"{name}.csv"
    assert analysis_main(["simulate", str(path), *options]) == 0
    return path


@pytest.fixture(scope="module")
def sliders_csv(tmp_path_factory) -> Path:
    return _simulate(tmp_path_factory.mktemp("sliders"), "sl", SMALL_SLIDERS)


@pytest.fixture(scope="module")
def pairwise_csv(tmp_path_factory) -> Path:
    return _simulate(tmp_path_factory.mktemp("pairwise"), "pw", SMALL_PAIRWISE)


def test_simulate_writes_the_dictionary_and_a_config_that_reads_back(sliders_csv, pairwise_csv):
    design = read_dictionary(sliders_csv.with_name("sl.dictionary.json"))
    assert (design.protocol, design.scale.min, design.scale.max) == ("sliders", 0, 100)
    assert design.reference_conditions == ("N",) and len(design.conditions) == 8
    config = config_from_dict(json.loads(sliders_csv.with_suffix(".config.json").read_text()))
    assert config == SliderConfig(n_participants=10, n_pages=4, n_excluded=1)
    config = config_from_dict(json.loads(pairwise_csv.with_suffix(".config.json").read_text()))
    assert config == PairwiseConfig(n_participants=8, n_excluded=1)
    table = pd.read_csv(sliders_csv, dtype=str, keep_default_na=False)
    assert set(table["position"]) == {f"slot{i}" for i in range(1, 9)}
    assert (table.groupby(["participant_id", "trial_index"])["condition"].nunique() == 8).all()


def test_dictionary_round_trip_and_errors(tmp_path):
    values = dictionary_dict(SliderConfig().design())
    assert design_from_dict(values, source="d.json") == replace(SliderConfig().design(), source="d.json")
    for change, message in [
        ({"protocol": "mushra"}, r"d\.json: protocol 'mushra' is not one of side-by-side, sliders, pairwise"),
        ({"scale": {"min": 100, "max": 0}}, r"d\.json: scale min 100 is not below max 0"),
        ({"scale": {"min": 0, "max": True}}, r"d\.json: scale: 'max' is true, not an integer"),
        ({"conditions": []}, r"'conditions' must be a non-empty list"),
        ({"reference_conditions": ["X"]}, r"reference_conditions X are not among the conditions"),
        ({"questions": [{"id": "q"}, {"id": "q"}]}, r"questions name an id twice"),
        ({"version": 2}, r"version 2 is not 1"),
    ]:
        with pytest.raises(DictionaryError, match=message):
            design_from_dict({**values, **change}, source="d.json")
    bad = tmp_path / "x.dictionary.json"
    bad.write_text('{"protocol": "sliders",\n  oops}')
    with pytest.raises(DictionaryError, match=r"x\.dictionary\.json:2: not valid JSON"):
        read_dictionary(bad)


def _bad(path: Path, tmp_path: Path, row: int, column: str, value: str) -> Path:
    table = pd.read_csv(path, dtype=str, keep_default_na=False)
    table.loc[row, column] = value
    out = tmp_path / path.name
    table.to_csv(out, index=False)
    out.with_name(path.stem + ".dictionary.json").write_text(
        path.with_name(path.stem + ".dictionary.json").read_text()
    )
    return out


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("rating", "101", r"sl\.csv:5: rating outside 0\.\.100: '101'"),
        ("rating", "-1", r"sl\.csv:5: rating outside 0\.\.100: '-1'"),
        ("rating", "50.5", r"sl\.csv:5: rating is not an integer: '50\.5'"),
        ("position", "left", r"sl\.csv:5: position 'left' is not one of slot1, slot2, \.\.\. \(slotK\)"),
        ("position", "slot0", r"position 'slot0' is not one of slot1"),
        ("condition", "Z", r"sl\.csv:5: condition 'Z' is not one of N, M, SA"),
        ("other_condition", "SA", r"sl\.csv:5: other_condition is set outside a pairwise export: 'SA'"),
    ],
)
def test_slider_exports_are_checked(sliders_csv, tmp_path, column, value, message):
    with pytest.raises(RatingsError, match=message):
        read_ratings(_bad(sliders_csv, tmp_path, 3, column, value))


def test_a_slider_page_shows_a_condition_once(sliders_csv, tmp_path):
    table = pd.read_csv(sliders_csv, dtype=str, keep_default_na=False)
    table.loc[1, "condition"] = table.loc[0, "condition"]
    out = tmp_path / "sl.csv"
    table.to_csv(out, index=False)
    with pytest.raises(
        RatingsError, match=r"sl\.csv:3: participant sim00 answered .* for condition .* twice"
    ):
        read_ratings(out, design=read_dictionary(sliders_csv.with_name("sl.dictionary.json")))


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("rating", "3", r"pw\.csv:5: rating outside -2\.\.2: '3'"),
        ("other_condition", "", r"pw\.csv:5: other_condition is empty"),
        ("other_condition", "Q", r"pw\.csv:5: other_condition 'Q' is not one of N, SA, SB, SC, SD"),
        ("position", "centre", r"pw\.csv:5: position 'centre' is not one of left, right"),
    ],
)
def test_pairwise_exports_are_checked(pairwise_csv, tmp_path, column, value, message):
    with pytest.raises(RatingsError, match=message):
        read_ratings(_bad(pairwise_csv, tmp_path, 3, column, value))


def test_pairwise_own_condition_twice_and_forced_choice_zero(pairwise_csv, tmp_path):
    table = pd.read_csv(pairwise_csv, dtype=str, keep_default_na=False)
    path = _bad(pairwise_csv, tmp_path, 0, "other_condition", table.loc[0, "condition"])
    with pytest.raises(RatingsError, match=r"pw\.csv:2: other_condition is the row's own condition"):
        read_ratings(path)
    forced = _simulate(
        tmp_path / "sim", "fc", ["--protocol", "pairwise", "--participants", "4", "--forced-choice"]
    )
    assert set(pd.read_csv(forced)["rating"]) == {-1, 1}
    with pytest.raises(RatingsError, match=r"rating 0 \(no preference\) in a forced choice"):
        read_ratings(
            _bad(forced, tmp_path / "x" if (tmp_path / "x").mkdir() is None else tmp_path, 0, "rating", "0")
        )


def test_sliders_report_has_the_documented_keys(sliders_csv, tmp_path):
    out = tmp_path / "report"
    assert analysis_main(["report", str(sliders_csv), "-o", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    design = results["design"]
    assert (design["protocol"], design["alpha"]) == ("sliders", 0.01)
    assert results["input"]["participants_excluded"] == 1 and results["input"]["participants_analysed"] == 9
    q = results["questions"]["human-likeness"]
    assert set(q["conditions"]) == {"N", "M", "SA", "SB", "SC", "SD", "SE", "SF"}
    assert {"n", "median", "median_ci_low", "median_ci_high", "mean", "mean_ci_half"} <= set(
        q["conditions"]["N"]
    )
    assert len(q["pairwise_wilcoxon"]) == 28
    assert {"a", "b", "n_pairs", "W", "p", "p_holm", "significant"} <= set(q["pairwise_wilcoxon"][0])
    assert "N" not in q["ranking"] and len(q["ranking"]) == 7  # the hidden reference is not ranked
    assert q["rm_alternative"]["status"] == "computed" and "not GENEA's" in q["rm_alternative"]["label"]
    md = (out / "report.md").read_text()
    assert "Holm-corrected" in md and "alpha = .010" in md and "![figure](figure.png)" in md
    assert {p.name for p in (out / "tables").iterdir()} >= {"conditions.csv", "pairwise_wilcoxon.csv"}
    assert (out / "figure.png").read_bytes()[:4] == b"\x89PNG"


def test_pairwise_report_has_the_documented_keys(pairwise_csv, tmp_path):
    out = tmp_path / "report"
    assert analysis_main(["report", str(pairwise_csv), "-o", str(out), "--bootstrap", "100"]) == 0
    results = json.loads((out / "results.json").read_text())
    q = results["questions"]["preference"]
    row = q["pairwise_preference"][0]
    assert {"a", "b", "n", "wins", "ties", "losses", "win_rate", "win_ci_low", "win_ci_high", "tie_rate",
            "loss_rate", "p", "p_holm", "significant", "mean_preference"} <= set(row)  # fmt: skip
    assert set(q["strengths"]) == {"N", "SA", "SB", "SC", "SD"}
    assert {"log_strength", "ci_low", "ci_high", "worth", "worth_ci_low", "worth_ci_high"} <= set(
        q["strengths"]["N"]
    )
    assert q["strength_model"]["n_bootstrap"] == 100 and len(q["win_rate_matrix"]) == 5
    md = (out / "report.md").read_text()
    assert "Davidson" in md and "sign test" in md


def test_protocol_option_and_alpha(sliders_csv, tmp_path, capsys):
    bare = tmp_path / "bare.csv"
    bare.write_bytes(sliders_csv.read_bytes())  # no dictionary beside it
    assert analysis_main(["report", str(bare), "-o", str(tmp_path / "r1")]) == 1
    assert "rating outside 1..7" in capsys.readouterr().err  # read as the paper's design without a dictionary
    assert analysis_main(["report", str(bare), "-o", str(tmp_path / "r2"), "--protocol", "sliders",
                          "--alpha", "0.05"]) == 0  # fmt: skip
    results = json.loads((tmp_path / "r2" / "results.json").read_text())
    assert results["design"]["alpha"] == 0.05 and results["design"]["reference_conditions"] == []
    assert results["design"]["conditions"] == sorted(results["design"]["conditions"])  # named by the data
    assert analysis_main(["report", str(bare), "-o", str(tmp_path / "r3"), "--protocol", "sliders",
                          "--alpha", "2"]) == 1  # fmt: skip
    assert "--alpha must be between 0 and 1, got 2.0" in capsys.readouterr().err
