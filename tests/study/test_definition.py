"""The study definition: paper.json replicates the paper (questions exactly as in SPEC.md section 4), and a
broken definition is refused with an error naming the file and the field.
"""

from __future__ import annotations

import copy
import json

import pytest

from study.definition import DEFAULT_DEFINITION, DefinitionError, definition_from_dict, load_definition

PAPER_QUESTIONS_JA = {
    "Q1": "ジェスチャは自然だと思いますか？",
    "Q2": "ジェスチャのタイミングは発話に対して適切だと思いますか？",
    "Q3": "ジェスチャは実際の発話の内容に対して適切だと思いますか？",
}


def test_paper_definition_replicates_the_paper():
    d, raw = load_definition()
    assert {q.id: q.text["ja"] for q in d.questions} == PAPER_QUESTIONS_JA
    assert all(q.text["en"] for q in d.questions)
    assert d.conditions == ("original", "predicted", "mismatched")
    assert d.n_trials == 15 and d.design == "B" and d.n_lists == 6
    assert all(len(d.scale[lang]) == 7 for lang in ("ja", "en"))
    assert [c.after_n_trials for c in d.attention_checks] == [5, 10]
    assert raw["schema_version"] == 1


def _raw() -> dict:
    return json.loads(DEFAULT_DEFINITION.read_text(encoding="utf-8"))


BREAKS = {
    "design": (lambda d: d.update(design="D"), "design: must be one of ['A', 'B', 'C'], got 'D'"),
    "n_trials": (lambda d: d.update(n_trials=14), "n_trials: must be a positive multiple of 3"),
    "n_trials type": (lambda d: d.update(n_trials="15"), "n_trials: expected int, got str '15'"),
    "scale length": (
        lambda d: d["scale"].update(en=["a"] * 6),
        "scale.en: must hold 7 non-empty labels, got 6",
    ),
    "question text": (lambda d: d["questions"][1]["text"].pop("en"), "questions[1].text: has no text for"),
    "duplicate question": (
        lambda d: d["questions"][2].update(id="Q1"),
        "questions: question ids must be unique",
    ),
    "language": (
        lambda d: d.update(language="fr"),
        "language: must be 'auto' or one of ['ja', 'en'], got 'fr'",
    ),
    "check answer": (
        lambda d: d["attention_checks"][0].update(answer=8),
        "attention_checks[0].answer: must be in 1..7",
    ),
    "check position": (
        lambda d: d["attention_checks"][1].update(after_n_trials=16),
        "attention_checks[1].after_n_trials: must be in 1..15, got 16",
    ),
    "conditions": (lambda d: d.update(conditions=["a", "b"]), "conditions: must name 3 distinct conditions"),
    "unknown field": (lambda d: d.update(colour="red"), "unknown field(s) ['colour']"),
    "unknown rule": (lambda d: d["exclusion"].update(min_rt=3), "exclusion: unknown rule(s) ['min_rt']"),
    "redirect": (
        lambda d: d["completion"].update(redirect_url="http://x"),
        "completion.redirect_url: must be an https:// URL",
    ),
    "no completion": (lambda d: d.update(completion={"code": "", "redirect_url": None}), "completion: needs"),
    "reservation": (
        lambda d: d.update(reservation_minutes=0),
        "reservation_minutes: must be in 1..1440, got 0",
    ),
}


@pytest.mark.parametrize("change, message", BREAKS.values(), ids=BREAKS.keys())
def test_broken_definition_is_refused_naming_the_field(change, message):
    raw = copy.deepcopy(_raw())
    change(raw)
    with pytest.raises(DefinitionError) as info:
        definition_from_dict(raw, source="my-study.json")
    assert str(info.value).startswith("my-study.json: ") and message in str(info.value)


def test_unreadable_definition_files(tmp_path):
    with pytest.raises(DefinitionError, match="no such definition file"):
        load_definition(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{\n"design": B\n}')
    with pytest.raises(DefinitionError, match=r"bad.json:2: not valid JSON"):
        load_definition(bad)


def test_design_c_and_redirect_url_are_accepted():
    raw = _raw()
    raw["design"] = "C"
    raw["completion"] = {
        "code": "C0DE",
        "redirect_url": "https://app.prolific.com/submissions/complete?cc={code}",
    }
    d = definition_from_dict(raw)
    assert d.n_lists == 30
    assert d.completion_url() == "https://app.prolific.com/submissions/complete?cc=C0DE"
