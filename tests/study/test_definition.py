"""The study definition: paper.json replicates the paper (questions exactly as in SPEC.md section 4) and holds
no completion code, a broken definition (its checks, sound check, timing and texts too) is refused with an
error naming the file and the field, and the texts and the announced duration come from the definition.
"""

from __future__ import annotations

import copy
import json

import pytest

from study.definition import (
    DEFAULT_DEFINITION,
    DefinitionError,
    Timing,
    definition_from_dict,
    load_definition,
)
from study.texts import DEFAULT_TEXTS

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
    assert d.n_trials == 15  # the design and its lists: tests/study/test_design.py
    assert all(len(d.scale[lang]) == 7 for lang in ("ja", "en"))
    assert [(c.id, c.kind, c.after_n_trials) for c in d.attention_checks] == [
        ("AC1", "page", 5), ("TC1", "trial", 8), ("TC2", "trial", 12),
    ]  # fmt: skip
    assert [(c.clip, c.answer, c.tolerance) for c in d.trial_checks] == [
        ("answer-6", 6, 1),
        ("answer-2", 2, 1),
    ]
    assert (d.sound_check.n_digits, d.sound_check.max_attempts) == (3, 3)
    assert raw["schema_version"] == 2
    # the codes are deployment configuration: nothing in the repository's definition names one
    assert "completion" not in raw and "GESTURE-BILSTM" not in DEFAULT_DEFINITION.read_text(encoding="utf-8")
    for part in ("researcher", "contact", "purpose", "stored", "retention"):
        assert d.texts.consent[part]["en"] and d.texts.consent[part]["ja"]
    for lang, words in {
        "en": ("Prolific ID", "user agent", "window size"),
        "ja": ("Prolific ID", "ユーザーエージェント", "ウィンドウ"),
    }.items():
        assert all(w in d.texts.consent["stored"][lang] for w in words), lang


def _raw() -> dict:
    return json.loads(DEFAULT_DEFINITION.read_text(encoding="utf-8"))


BREAKS = {
    "design": (lambda d: d.update(design="D"), "design: must be one of ["),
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
    "check kind": (
        lambda d: d["attention_checks"][0].update(kind="quiz"),
        "attention_checks[0]: unknown field",
    ),
    "trial check without clip": (
        lambda d: d["attention_checks"][1].pop("clip"),
        "attention_checks[1].clip: is missing",
    ),
    "trial check with text": (
        lambda d: d["attention_checks"][1].update(text={"en": "x", "ja": "x"}),
        "attention_checks[1]: unknown field(s) ['text'] for kind 'trial'",
    ),
    "tolerance": (
        lambda d: d["attention_checks"][2].update(tolerance=6),
        "attention_checks[2].tolerance: must be in 0..5 points, got 6",
    ),
    "duplicate check id": (
        lambda d: d["attention_checks"][2].update(id="TC1"),
        "attention_checks: ids must be unique, got ['AC1', 'TC1', 'TC1']",
    ),
    "sound check digits": (
        lambda d: d["sound_check"].update(n_digits=1),
        "sound_check.n_digits: must be in 2..6, got 1",
    ),
    "sound check attempts": (
        lambda d: d["sound_check"].update(max_attempts=0),
        "sound_check.max_attempts: must be in 1..10, got 0",
    ),
    "timing": (
        lambda d: d["timing"].update(per_page_overhead_s=-1),
        "timing.per_page_overhead_s: must be in 0..600, got -1",
    ),
    "texts language": (
        lambda d: d["texts"]["consent"]["stored"].pop("ja"),
        "texts.consent.stored: has no text for language(s) ['ja']",
    ),
    "texts unknown part": (
        lambda d: d["texts"]["consent"].update(payment={"en": "x", "ja": "x"}),
        "texts.consent: unknown part(s) ['payment']",
    ),
    "texts placeholder": (
        lambda d: d["texts"].update(welcome={"en": "{n_trials} pages", "ja": "{n_pages}"}),
        "texts.welcome.en: unknown placeholder(s) ['n_trials']; this text may use ['n_pages', 'minutes']",
    ),
    "conditions": (lambda d: d.update(conditions=["a", "b"]), "conditions: must name 3 distinct conditions"),
    "unknown field": (lambda d: d.update(colour="red"), "unknown field(s) ['colour']"),
    "unknown rule": (lambda d: d["exclusion"].update(min_rt=3), "exclusion: unknown rule(s) ['min_rt']"),
    "a completion code": (
        lambda d: d.update(completion={"code": "C0DE"}),
        "completion: the completion and screened-out codes come from the deployment (STUDY_COMPLETION_CODE",
    ),
    "schema version 1": (
        lambda d: d.update(schema_version=1),
        "remove `completion`, set the codes in STUDY_",
    ),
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


def test_design_c_and_a_definition_without_optional_parts_are_accepted():
    raw = _raw()
    raw["design"] = "C"
    for key in ("texts", "sound_check", "timing", "attention_checks"):
        raw.pop(key)
    d = definition_from_dict(raw)
    assert d.n_lists == 30 and d.n_pages == 15 and d.attention_checks == ()
    # a definition without texts shows the app's defaults, in each of its languages
    assert (
        d.texts.welcome == DEFAULT_TEXTS["welcome"] and d.texts.consent["stored"] == DEFAULT_TEXTS["stored"]
    )
    assert (d.sound_check.n_digits, d.sound_check.max_attempts) == (3, 3)


def test_the_announced_duration_is_the_clips_plus_the_stated_overhead():
    timing = Timing(per_page_overhead_s=60, fixed_overhead_s=180)
    # 17 pages of 3 s clips: 51 s + 17 x 60 s + 180 s = 1251 s -> 21 minutes (rounded up)
    assert timing.minutes(51.0, 17) == 21
    assert timing.minutes(51.0 + 60, 17) == 22  # a minute more of audio, a minute more announced
    assert Timing(per_page_overhead_s=0, fixed_overhead_s=0).minutes(1.0, 1) == 1
