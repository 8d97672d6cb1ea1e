"""The participant-facing texts come from the study definition (study/texts.py): welcome, consent (who runs
it, contact, purpose, exactly what is stored, retention, that it is voluntary), instructions and both end
pages, in each language; the welcome page announces a duration computed from the clips' lengths and the
definition's stated overhead per page, not a fixed number.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from markupsafe import escape
from studyflow import Walker

from contracts import CHECKS_NAME, MANIFEST_NAME
from study.definition import DEFAULT_DEFINITION
from study.testing import make_app

TEXTS = {
    "welcome": {
        "en": "EN welcome: {n_pages} pages, about {minutes} min.",
        "ja": "JA ようこそ {n_pages} / {minutes}",
    },
    "consent": {
        "researcher": {"en": "Dr. Ada Example, Example University", "ja": "例 大学 エイダ博士"},
        "contact": {"en": "ada@example.org", "ja": "ada@example.org（日本語可）"},
        "purpose": {"en": "EN purpose text", "ja": "JA 目的"},
        "stored": {"en": "EN stored: Prolific ID, user agent, window size", "ja": "JA 記録: Prolific ID"},
        "retention": {"en": "EN kept 2 years", "ja": "JA 2年間"},
        "voluntary": {"en": "EN voluntary", "ja": "JA 任意"},
    },
    "instructions": {"en": "EN do as told", "ja": "JA 指示"},
    "end": {"en": "EN all saved", "ja": "JA 保存済み"},
    "end_screened_out": {"en": "EN ends here", "ja": "JA ここまで"},
}


@pytest.fixture(scope="module")
def texts_app(tmp_path_factory, stimuli_dir):
    raw = json.loads(DEFAULT_DEFINITION.read_text(encoding="utf-8"))
    raw["texts"] = TEXTS
    raw["timing"] = {"per_page_overhead_s": 45, "fixed_overhead_s": 120}
    path = tmp_path_factory.mktemp("texts") / "definition.json"
    path.write_text(json.dumps(raw, ensure_ascii=False), encoding="utf-8")
    app = make_app(f"sqlite:///{path.parent / 'study.db'}", stimuli_dir, DEFINITION=str(path))
    yield app
    app.extensions["study_db"].engine.dispose()


def _minutes(stimuli_dir: Path, lang: str, per_page_s: float, fixed_s: float) -> int:
    manifest = json.loads((stimuli_dir / MANIFEST_NAME).read_text())
    checks = json.loads((stimuli_dir / CHECKS_NAME).read_text())
    speech_s = sum(u["duration_s"] for u in manifest["utterances"])
    clips = {(c["id"], c["language"]): c["duration_s"] for c in checks["clips"]}
    checks_s = clips["answer-6", lang] + clips["answer-2", lang]  # TC1 and TC2 of paper.json
    return math.ceil((speech_s + checks_s + 17 * per_page_s + fixed_s) / 60)


@pytest.mark.parametrize("lang", ["en", "ja"])
def test_every_text_is_the_definitions(texts_app, stimuli_dir, lang):
    w = Walker(texts_app)
    entry = w.client.get("/", headers={"Accept-Language": lang}).text
    minutes = _minutes(stimuli_dir, lang, 45, 120)
    assert escape(TEXTS["welcome"][lang].format(n_pages=17, minutes=minutes)) in entry
    for part, texts in TEXTS["consent"].items():
        assert f'id="consent-{part}">{escape(texts[lang])}<' in entry, part
    w.client.environ_base["HTTP_ACCEPT_LANGUAGE"] = lang
    w.start()
    assert escape(TEXTS["instructions"][lang]) in w.client.get("/p/instructions").text
    assert w.complete() == "/p/end"
    end = w.client.get("/p/end").text
    assert escape(TEXTS["end"][lang]) in end and escape(TEXTS["end_screened_out"][lang]) not in end
    out = Walker(texts_app)
    out.client.environ_base["HTTP_ACCEPT_LANGUAGE"] = lang
    assert out.complete(checks={"AC1": 7}) == "/p/end"
    assert escape(TEXTS["end_screened_out"][lang]) in out.client.get("/p/end").text


def test_the_paper_definitions_welcome_announces_the_computed_duration(app, stimuli_dir):
    entry = app.test_client().get("/", headers={"Accept-Language": "en"}).text
    minutes = _minutes(stimuli_dir, "en", 60, 180)  # paper.json's timing
    assert f"There are 17 pages; the study takes about {minutes} minutes." in entry
    for shown in ("Prolific ID", "user agent", "window size", "gesturelab team", "Contact researcher"):
        assert shown in entry, shown
