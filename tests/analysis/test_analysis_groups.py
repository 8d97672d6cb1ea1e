"""Exports of several participant groups (the dictionary's `groups`, as GENEA's two slider studies and the
study's genea-sliders.json write them): each question is analysed over the conditions of the group that asks
it, a row outside them is refused, and the groups' own errors. Also a side-by-side export of four figures.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from analysis.__main__ import main as analysis_main
from analysis.protocols import DictionaryError, design_from_dict, dictionary_dict, read_dictionary
from analysis.ratings import RatingsError, read_ratings
from analysis.simulate import write_simulated_export
from analysis.simulation.pairwise import PairwiseConfig
from analysis.simulation.side_by_side import SimulationConfig
from analysis.simulation.sliders import SliderConfig

# two groups of one simulated study: each drops one condition the other shows and asks its own question
GROUPS = {
    "sliders": (SliderConfig(n_participants=10, n_pages=4), "human-likeness", "M", "SF"),
    "pairwise": (PairwiseConfig(n_participants=12), "preference", "SD", "SC"),
}


def _two_groups(tmp_path: Path, protocol: str) -> tuple[Path, dict]:
    """A simulated export split into two groups: participants of the first half (group `a`) never see
    `drop_a` and answer `question`; the others (group `b`) never see `drop_b` and answer `question-b`.
    Returns the CSV and its dictionary (written beside it, with the groups)."""
    config, question, drop_a, drop_b = GROUPS[protocol]
    csv, dictionary, _ = write_simulated_export(config, tmp_path / f"{protocol}.csv")
    table = pd.read_csv(csv, dtype=str, keep_default_na=False)
    people = sorted(set(table["participant_id"]))
    in_b = table["participant_id"].isin(people[len(people) // 2 :])
    shown = table["condition"]
    if protocol == "pairwise":  # a pair is dropped whole when either side is the group's dropped condition
        drop = (shown == drop_a) | (table["other_condition"] == drop_a)
        drop_b_rows = (shown == drop_b) | (table["other_condition"] == drop_b)
    else:
        drop, drop_b_rows = shown == drop_a, shown == drop_b
    table = table[~(drop & ~in_b) & ~(drop_b_rows & in_b)].copy()
    table.loc[in_b, "question"] = f"{question}-b"
    table.to_csv(csv, index=False)
    values = json.loads(dictionary.read_text())
    conditions = values["conditions"]
    values["questions"] = [{"id": question, "text": {}}, {"id": f"{question}-b", "text": {}}]
    values["groups"] = [
        # "audio" is one of the study's keys the analysis does not read
        {"id": gid, "conditions": [c for c in conditions if c != drop], "questions": [q], "audio": gid == "b"}
        for gid, drop, q in (("a", drop_a, question), ("b", drop_b, f"{question}-b"))
    ]
    dictionary.write_text(json.dumps(values))
    return csv, values


@pytest.mark.parametrize("protocol", GROUPS)
def test_each_question_is_analysed_over_the_conditions_of_its_group(tmp_path, protocol):
    csv, values = _two_groups(tmp_path, protocol)
    out = tmp_path / "report"
    fewer = ["--bootstrap", "50"] if protocol == "pairwise" else []
    assert analysis_main(["report", str(csv), "-o", str(out), *fewer]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["design"]["conditions"] == values["conditions"]
    for group in values["groups"]:
        (question,) = group["questions"]
        entry = results["questions"][question]
        k = len(group["conditions"])
        if protocol == "sliders":
            assert list(entry["conditions"]) == group["conditions"]
            assert len(entry["pairwise_wilcoxon"]) == k * (k - 1) // 2
        else:
            assert list(entry["strengths"]) == group["conditions"]
            assert (
                len(entry["pairwise_preference"]) == k * (k - 1) // 2 and len(entry["win_rate_matrix"]) == k
            )
    assert (out / "figure.png").read_bytes()[:4] == b"\x89PNG"


def test_without_its_groups_a_two_group_export_names_the_condition_and_question(tmp_path, capsys):
    csv, values = _two_groups(tmp_path, "sliders")
    without = {k: v for k, v in values.items() if k != "groups"}
    csv.with_name("sliders.dictionary.json").write_text(json.dumps(without))
    assert analysis_main(["report", str(csv), "-o", str(tmp_path / "r")]) == 1
    assert "condition M has no ratings on question human-likeness" in capsys.readouterr().err


@pytest.mark.parametrize(("protocol", "column"), [("sliders", "condition"), ("pairwise", "other_condition")])
def test_a_row_of_a_condition_its_group_did_not_show_is_refused(tmp_path, protocol, column):
    csv, values = _two_groups(tmp_path, protocol)
    table = pd.read_csv(csv, dtype=str, keep_default_na=False)
    row = int((table["question"] == values["groups"][0]["questions"][0]).idxmax())  # group a's first row
    dropped = GROUPS[protocol][2]
    if table.loc[row, "condition" if column == "other_condition" else "other_condition"] == dropped:
        row += 1
    table.loc[row, column] = dropped
    table.to_csv(csv, index=False)
    question = values["groups"][0]["questions"][0]
    with pytest.raises(RatingsError) as refused:
        read_ratings(csv)
    message = str(refused.value)
    assert message.startswith(f"{csv}:{row + 2}: {column} '{dropped}' on question '{question}'")
    assert "which group(s) a ask with the conditions" in message


def test_the_groups_of_a_dictionary_are_checked(tmp_path):
    csv, values = _two_groups(tmp_path, "sliders")
    design = read_dictionary(csv.with_name("sliders.dictionary.json"))
    assert [g.id for g in design.groups] == ["a", "b"]
    assert design.question_conditions("human-likeness") == tuple(values["groups"][0]["conditions"])
    assert design_from_dict(dictionary_dict(design), source="d.json") == replace(design, source="d.json")
    groups = values["groups"]
    for change, message in [
        ({"groups": {"a": 1}}, r"d\.json: 'groups' is \{\"a\": 1\}, not a list"),
        ({"groups": [groups[0], groups[0]]}, r"d\.json: groups name an id twice \(a, a\)"),
        (
            {"groups": [{**groups[0], "conditions": ["N", "X"]}]},
            r"groups\[0\]\.conditions: X not among the study's",
        ),
        (
            {"groups": [{**groups[0], "questions": ["q9"]}]},
            r"groups\[0\]\.questions: q9 not among the study's",
        ),
        ({"groups": [{**groups[0], "questions": []}]}, r"groups\[0\]\.questions must be a non-empty list"),
        (
            {"groups": [{"id": "a", "questions": ["human-likeness"]}]},
            r"d\.json: groups\[0\]: no 'conditions'",
        ),
    ]:
        with pytest.raises(DictionaryError, match=message):
            design_from_dict({**values, **change}, source="d.json")


def test_a_side_by_side_export_of_four_figures_is_analysed(tmp_path):
    config = SimulationConfig(
        n_participants=8,
        n_trials=8,
        conditions=("original", "predicted", "rnn", "untrained"),
        effects=(("Q1", (1.0, 0.5, 0.0, -1.0)), ("Q2", (0.5, 0.0, 0.0, -0.5))),
        n_lists=4,
    )
    csv, _, _ = write_simulated_export(config, tmp_path / "four.csv")
    table = pd.read_csv(csv, dtype=str, keep_default_na=False)
    assert set(table["position"]) == {"left", "centre-left", "centre-right", "right"}
    out = tmp_path / "report"
    assert analysis_main(["report", str(csv), "-o", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["design"]["conditions"] == list(config.conditions)
    assert all(results["questions"][q]["rm_anova"]["k"] == 4 for q in ("Q1", "Q2"))
