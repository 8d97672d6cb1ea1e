"""The export of each protocol from real study data, read by the analysis (slow: each runs the analysis's
report): participants walked through the app, `flask --app study export` writing the CSV with its
X.dictionary.json (contracts/dictionary.schema.json), and `python -m analysis report` picking the protocol
from the dictionary alone and writing its report.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest
from protocolflow import ProtocolWalker, activate, definition_file

from contracts import EXPORT_SPEC, dictionary_problems, export_row_problems
from study.definition import DEFAULT_DEFINITION
from study.testing import SYSTEMS_CONDITIONS, write_stimulus_folder

REPO = DEFAULT_DEFINITION.parents[2]
# what each protocol's analysis writes into results.json (docs/analysis.md)
RESULT_KEYS = {"side-by-side": "rm_anova", "sliders": "pairwise_wilcoxon", "pairwise": "pairwise_preference"}


def _value_for(k: int):
    """Participant k's answers: by condition-independent page keys, different per participant and page."""

    def value(config: dict, key: str) -> int:
        lo, hi = config["scale"]["min"], config["scale"]["max"]
        if config["scale"].get("forced_choice"):
            return 1 if (k + config["trial_index"]) % 2 else -1
        return lo + (7 * k + 3 * config["trial_index"] + sum(map(ord, key))) % (hi - lo + 1)

    return value


def _export(app, out, *args: str) -> tuple[dict, list[dict[str, str]]]:
    result = app.test_cli_runner().invoke(args=["export", "-o", str(out), *args])
    assert result.exit_code == 0, result.output
    dictionary = json.loads(out.with_name(out.stem + ".dictionary.json").read_text(encoding="utf-8"))
    assert dictionary_problems(dictionary, source=f"{out.stem}.dictionary.json") == []
    with out.open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    integers = [c.name for c in EXPORT_SPEC if c.type == "integer"]
    for line, row in enumerate(rows, start=2):
        assert (
            export_row_problems(row | {c: int(row[c]) for c in integers}, source=f"{out.name}:{line}") == []
        )
        assert dictionary["scale"]["min"] <= int(row["rating"]) <= dictionary["scale"]["max"]
        assert (row["other_condition"] != "") == (dictionary["protocol"] == "pairwise")
        assert row["condition"] in dictionary["conditions"]
        assert row["question"] in {q["id"] for q in dictionary["questions"]}
    return dictionary, rows


def _report(out, n_participants: int, protocol: str) -> dict:
    """`python -m analysis report OUT.csv` as a researcher runs it: the protocol from the dictionary alone."""
    report = out.with_name(out.stem + "-report")
    done = subprocess.run(
        [sys.executable, "-m", "analysis", "report", str(out), "-o", str(report)],
        cwd=REPO, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"{protocol} study: {n_participants} participants analysed, 0 excluded" in done.stderr
    assert (report / "report.md").is_file() and (report / "figure.png").is_file()
    return json.loads((report / "results.json").read_text(encoding="utf-8"))


def _four_figures(d: dict) -> None:
    """paper.json with four figures a page (left, centre-left, centre-right, right) on 12 utterances."""
    d.update(conditions=["original", "predicted", "rnn", "untrained"], n_trials=12)


@pytest.mark.slow  # four sessions and the analysis's report in a process of its own: ~15 s
@pytest.mark.parametrize("name", ["paper", "paper-4", "pairwise"])
def test_each_protocols_export_is_read_by_the_analysis_by_its_dictionary(
    sqlite_app, stimuli_dir, systems_dir, tmp_path, name
):
    if name == "paper-4":
        folder = tmp_path / "four"
        write_stimulus_folder(folder, study_id="four", n_utterances=12, conditions=SYSTEMS_CONDITIONS)
        definition = definition_file(tmp_path, "paper", _four_figures)
    else:
        folder = stimuli_dir if name == "paper" else systems_dir
        definition = definition_file(tmp_path, name)
    study = activate(sqlite_app, folder / "manifest.json", definition)
    d = study.definition
    for k in range(4):
        assert ProtocolWalker(sqlite_app).complete(value_for=_value_for(k)) == "/p/end"
    dictionary, rows = _export(sqlite_app, tmp_path / "ratings.csv")
    assert dictionary["protocol"] == d.protocol and dictionary["conditions"] == list(d.conditions)
    assert dictionary["reference_conditions"] == list(d.reference_conditions)
    assert len({r["participant_id"] for r in rows}) == 4
    if name == "paper-4":
        assert {r["position"] for r in rows} == {"left", "centre-left", "centre-right", "right"}
    results = _report(tmp_path / "ratings.csv", 4, d.protocol)
    assert RESULT_KEYS[d.protocol] in json.dumps(results)
    if d.protocol == "side-by-side":
        for question in d.question_ids:
            assert results["questions"][question]["rm_anova"]["k"] == len(d.conditions)


@pytest.mark.slow  # six sessions and two reports: ~30 s
def test_the_genea_groups_are_exported_together_and_each_as_its_own_study(sqlite_app, systems_dir, tmp_path):
    """GENEA 2020 ran human-likeness and appropriateness with different participants and analysed them
    apart: the whole export holds both groups, `export --group` one group, which the analysis reads."""
    study = activate(sqlite_app, systems_dir / "manifest.json", definition_file(tmp_path, "genea-sliders"))
    d = study.definition
    for k in range(6):
        assert ProtocolWalker(sqlite_app).complete(value_for=_value_for(k)) == "/p/end"
    everything, rows = _export(sqlite_app, tmp_path / "all.csv")
    assert [g["id"] for g in everything["groups"]] == ["human-likeness", "appropriateness"]
    assert everything["conditions"] == list(d.conditions) and len({r["participant_id"] for r in rows}) == 6
    # the whole export through the report: each question over the conditions of the group that asks it
    whole = _report(tmp_path / "all.csv", 6, "sliders")["questions"]
    assert sorted(whole) == sorted(g.questions[0].id for g in d.groups)
    for group in d.groups:
        entry = whole[group.questions[0].id]
        assert list(entry["conditions"]) == [c for c in d.conditions if c in group.conditions]
        assert all(row["n"] == 3 * d.n_trials for row in entry["conditions"].values())
        assert {p["a"] for p in entry["pairwise_wilcoxon"]} | {
            p["b"] for p in entry["pairwise_wilcoxon"]
        } == set(group.conditions)
    parts = 0
    for group in d.groups:
        out = tmp_path / f"{group.id}.csv"
        dictionary, rows = _export(sqlite_app, out, "--group", group.id)
        assert dictionary["conditions"] == [c for c in d.conditions if c in group.conditions]
        assert [q["id"] for q in dictionary["questions"]] == [group.questions[0].id]
        assert dictionary["reference_conditions"] == ["original"]
        people = {r["participant_id"] for r in rows}
        parts += len(rows)
        results = _report(out, len(people), "sliders")
        assert RESULT_KEYS["sliders"] in json.dumps(results) and len(people) == 3
    assert parts == len(_export(sqlite_app, tmp_path / "again.csv")[1])
    refused = sqlite_app.test_cli_runner().invoke(
        args=["export", "-o", str(tmp_path / "x.csv"), "--group", "x"]
    )
    assert refused.exit_code == 1 and "group 'x': the study's definition has the groups" in refused.output
