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
    assert all(len(d.scale.labels[lang]) == 7 for lang in ("ja", "en"))
    assert [(c.id, c.kind, c.after_n_trials) for c in d.attention_checks] == [
        ("AC1", "page", 5), ("TC1", "trial", 8), ("TC2", "trial", 12),
    ]  # fmt: skip
    assert [(c.clip, c.answer, c.tolerance) for c in d.trial_checks] == [
        ("answer-6", 6, 1),
        ("answer-2", 2, 1),
    ]
    assert (d.sound_check.n_digits, d.sound_check.max_attempts) == (3, 3)
    assert raw["schema_version"] == 3 and d.protocol == "side-by-side" and d.figure == "humanoid"
    assert d.positions == ("left", "centre", "right") and (d.scale_min, d.scale_max) == (1, 7)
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
        lambda d: d["scale"]["labels"].update(en=["a"] * 6),
        "scale.labels.en: must hold 7 non-empty labels, got 6",
    ),
    "scale in the old place": (
        lambda d: d["scale"].update(en=["a"] * 7),
        "scale: unknown key(s) ['en'] (this schema has ['forced_choice', 'labels', 'max', 'min'])",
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
        "attention_checks[0].kind: must be one of ['page', 'trial', 'slot'], got 'quiz'",
    ),
    "a slider check on a side-by-side page": (
        lambda d: d["attention_checks"][1].update(kind="slot", on_page=3, after_n_trials=None),
        "attention_checks[1]: unknown key(s) ['after_n_trials']",
    ),
    "trial check without clip": (
        lambda d: d["attention_checks"][1].pop("clip"),
        "attention_checks[1].clip: is missing",
    ),
    "trial check with text": (
        lambda d: d["attention_checks"][1].update(text={"en": "x", "ja": "x"}),
        "attention_checks[1]: unknown key(s) ['text'] (this schema has ['after_n_trials', 'answer', 'clip', "
        "'id', 'kind', 'tolerance'])",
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
        "sound_check.n_digits: must be >= 2, got 1",
    ),
    "sound check attempts": (
        lambda d: d["sound_check"].update(max_attempts=0),
        "sound_check.max_attempts: must be >= 1, got 0",
    ),
    "timing": (
        lambda d: d["timing"].update(per_page_overhead_s=-1),
        "timing.per_page_overhead_s: must be >= 0, got -1",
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
    "conditions": (
        lambda d: d.update(conditions=["a", "b"]),
        "n_trials: must be a positive multiple of 2 (each condition equally often at each of the 2 "
        "positions)",
    ),
    "five figures": (
        lambda d: d.update(conditions=list("abcde")),
        "conditions: a side-by-side page shows 2-4 figures, got 5 conditions",
    ),
    "design A with 4": (
        lambda d: d.update(conditions=list("abcd"), n_trials=16, design="A"),
        "design: A arranges 3 conditions; with 4 use design R",
    ),
    "a condition twice": (
        lambda d: d.update(conditions=["a", "a", "b"]),
        "conditions: lists 'a' more than once",
    ),
    "unknown field": (lambda d: d.update(colour="red"), "<top>: unknown key(s) ['colour']"),
    "unknown rule": (lambda d: d["exclusion"].update(min_rt=3), "exclusion: unknown key(s) ['min_rt']"),
    "unknown protocol": (
        lambda d: d.update(protocol="mushra"),
        "protocol: must be one of ['side-by-side', 'sliders', 'pairwise'], got 'mushra'",
    ),
    "figure": (
        lambda d: d.update(figure="robot"),
        "figure: must be one of ['humanoid', 'sticks'], got 'robot'",
    ),
    "groups on a side-by-side study": (
        lambda d: d.update(groups=[{"id": "g", "conditions": ["a", "b"], "questions": d["questions"]}]),
        "groups: a side-by-side study has one group: give `questions` instead",
    ),
    "reference not a condition": (
        lambda d: d.update(reference_conditions=["natural"]),
        "reference_conditions: ['natural'] are not among the conditions",
    ),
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
        "reservation_minutes: must be >= 1, got 0",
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


# ---------------------------------------------------------------- the other protocols' definitions


def _shipped(name: str) -> dict:
    return json.loads((DEFAULT_DEFINITION.parent / f"{name}.json").read_text(encoding="utf-8"))


def test_the_shipped_genea_definition_holds_both_of_genea_2020s_studies_as_groups():
    d, raw = load_definition(DEFAULT_DEFINITION.parent / "genea-sliders.json")
    assert (d.protocol, d.scale_min, d.scale_max, d.n_trials) == ("sliders", 0, 100, 10)
    assert d.scale.labels["en"] == ("Bad", "Poor", "Fair", "Good", "Excellent")
    human, fit = d.groups
    # human-likeness without audio and without the mismatched anchor; appropriateness with both
    assert (human.id, human.audio, "mismatched" in human.conditions) == ("human-likeness", False, False)
    assert (fit.id, fit.audio, "mismatched" in fit.conditions) == ("appropriateness", True, True)
    assert d.reference_conditions == ("original",) and d.n_lists == 2
    assert [(c.kind, c.on_page, c.clip, c.answer) for c in d.slot_checks] == [
        ("slot", 3, "rate-23", 23), ("slot", 6, "rate-81", 81), ("slot", 9, "rate-48", 48),
    ]  # fmt: skip
    assert d.positions == tuple(f"slot{k}" for k in range(1, 7))  # 5 conditions and a check slot at most
    for lang in ("en", "ja"):
        assert "{n_pages}" in raw["texts"]["welcome"][lang] and "slider" in d.texts.instructions["en"]


def test_the_shipped_pairwise_definition_shows_every_ordered_pair_once():
    d, _ = load_definition(DEFAULT_DEFINITION.parent / "pairwise.json")
    assert (d.protocol, d.scale_min, d.scale_max, d.scale.forced_choice) == ("pairwise", -2, 2, False)
    assert d.scale.points("en")[0] == (2, "Clearly left") and d.scale.points("en")[-1] == (
        -2,
        "Clearly right",
    )
    assert d.n_trials == 12 == len(d.conditions) * (len(d.conditions) - 1) and d.n_lists == 1
    assert d.attention_checks[0].answer == -1 and d.positions == ("left", "right")


def test_a_version_2_definition_is_read_as_the_papers_side_by_side_protocol():
    raw = _raw()
    old = copy.deepcopy({k: v for k, v in raw.items() if k not in ("protocol", "figure")})
    old |= {"schema_version": 2, "scale": raw["scale"]["labels"]}
    for check in old["attention_checks"]:
        check.pop("kind") if check["kind"] == "page" else None
    assert definition_from_dict(old) == definition_from_dict(raw)


OTHER_BREAKS = {
    "slider scale": (
        "genea-sliders",
        lambda d: d["scale"].update(max=10),
        "scale: a slider runs 0..100, got 0..10",
    ),
    "slider bands": (
        "genea-sliders",
        lambda d: d["scale"]["labels"].update(en=["Bad", "Good"]),
        "scale.labels.en: must hold 5 non-empty labels, got 2",
    ),
    "two questions on a slider page": (
        "genea-sliders",
        lambda d: d["groups"][0]["questions"].append({"id": "q2", "text": {"en": "x", "ja": "x"}}),
        "groups[0].questions: a slider page asks one question, got 2",
    ),
    "a condition not in the study": (
        "genea-sliders",
        lambda d: d["groups"][0]["conditions"].append("gan"),
        "groups[0].conditions: ['gan'] are not among the study's conditions",
    ),
    "a condition in no group": (
        "genea-sliders",
        lambda d: d["conditions"].append("gan"),
        "conditions: ['gan'] are in no group",
    ),
    "more per page than there are": (
        "genea-sliders",
        lambda d: d["groups"][0].update(every_page=["original"], per_page=4),
        "groups[0].per_page: must be in 1..3 (the conditions not on every page), got 4",
    ),
    "a check slot after the last page": (
        "genea-sliders",
        lambda d: d["attention_checks"][0].update(on_page=11),
        "attention_checks[0].on_page: must be in 1..10, got 11",
    ),
    "two check slots on a page": (
        "genea-sliders",
        lambda d: d["attention_checks"][1].update(on_page=3),
        "attention_checks: one check slot per page, got on_page [3, 3, 9]",
    ),
    "a check answer off the slider": (
        "genea-sliders",
        lambda d: d["attention_checks"][0].update(answer=101),
        "attention_checks[0].answer: must be in 0..100, got 101",
    ),
    "an in-trial check on a slider page": (
        "genea-sliders",
        lambda d: d["attention_checks"].append(
            {"id": "TC1", "kind": "trial", "after_n_trials": 2, "clip": "answer-2", "answer": 2}
        ),
        "attention_checks[3].kind: the sliders protocol has check kinds ['slot'], got 'trial'",
    ),
    "questions outside the groups": (
        "genea-sliders",
        lambda d: d.update(questions=[{"id": "q", "text": {"en": "x", "ja": "x"}}]),
        "questions: a sliders study asks its questions per group (`groups`)",
    ),
    "a design of the paper": (
        "genea-sliders",
        lambda d: d.update(design="B"),
        "design: the sliders protocol has design(s) ['balanced'], got 'B'",
    ),
    "a pairwise scale of 7": (
        "pairwise",
        lambda d: d["scale"].update(min=1, max=7),
        "scale: a 5-level preference runs -2..2, got 1..7",
    ),
    "a forced choice of 5 labels": (
        "pairwise",
        lambda d: d["scale"].update(forced_choice=True),
        "scale.labels.en: must hold 2 non-empty labels, got 5",
    ),
    "per page on a pairwise page": (
        "pairwise",
        lambda d: d["groups"][0].update(per_page=2),
        "groups[0]: a pairwise page shows two conditions: no every_page or per_page",
    ),
    "thirteen pages of twelve ordered pairs": (
        "pairwise",
        lambda d: (d.update(n_trials=13), d["attention_checks"][0].update(after_n_trials=6)),
        None,
    ),
}


@pytest.mark.parametrize("name, change, message", OTHER_BREAKS.values(), ids=OTHER_BREAKS.keys())
def test_broken_slider_and_pairwise_definitions_are_refused(name, change, message):
    raw = _shipped(name)
    change(raw)
    if message is None:  # balanced after all: 12 ordered pairs over lists of 13 pages
        assert definition_from_dict(raw).n_lists == 12
        return
    with pytest.raises(DefinitionError) as info:
        definition_from_dict(raw, source="my-study.json")
    assert f"my-study.json: {message}" in str(info.value)
