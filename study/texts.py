"""The study's own texts for participants, per language: welcome, consent (who, contact, purpose, exactly what
is stored, retention), instructions and the end pages. They live in the study definition (`texts`,
docs/study.md); a text the definition leaves out is the default below. Read by study/definition.py, shown by
the templates.
"""

from __future__ import annotations

import string
from dataclasses import dataclass
from typing import Any

# The placeholders a text may use, filled in by the page; any other {name} is refused when a definition loads
PLACEHOLDERS: dict[str, tuple[str, ...]] = {"welcome": ("n_pages", "minutes")}
CONSENT_PARTS = ("researcher", "contact", "purpose", "stored", "retention", "voluntary")
TEXT_KEYS = ("welcome", "instructions", "end", "end_screened_out")

DEFAULT_TEXTS: dict[str, dict[str, str]] = {
    "welcome": {
        "en": "In this study you watch short animations of a speaking figure and rate their gestures. Each "
        "page shows three animations side by side with one voice recording; after listening to the end, you "
        "answer three questions about each animation on a scale from 1 to 7. There are {n_pages} pages; the "
        "study takes about {minutes} minutes.",
        "ja": "この調査では、話している人物の短いアニメーションを見て、そのジェスチャを評価していただきます。"
        "各ページでは三つのアニメーションが一つの音声と一緒に横に並んで表示されます。最後まで聞いた後、"
        "それぞれのアニメーションについて三つの質問に1から7の尺度で答えてください。"
        "全部で{n_pages}ページあり、所要時間は約{minutes}分です。",
    },
    "researcher": {
        "en": "The research team named in this study's listing on the recruitment site.",
        "ja": "募集サイトの本調査の案内に記載されている研究チーム。",
    },
    "contact": {
        "en": "Through the recruitment site's messages (on Prolific: \"Contact researcher\" in the study's "
        "listing).",
        "ja": "募集サイトのメッセージ機能から（Prolific では調査の案内にある「Contact researcher」）。",
    },
    "purpose": {
        "en": "To find out how natural and fitting people find gestures that a computer model generated from "
        "speech, compared with recorded ones.",
        "ja": "音声から計算機モデルが生成したジェスチャが、収録されたジェスチャと比べてどの程度自然で適切に"
        "感じられるかを調べるためです。",
    },
    "stored": {
        "en": "We store: your answers and how long each page took; the playback events of each page (play, "
        "pause, end, the page being hidden) with their times; your browser's user agent (its name, version "
        "and operating system) and window size; the language of the pages; and, if you came from Prolific, "
        "your Prolific ID, study ID and session ID. The answers are stored under a random identifier; the "
        "Prolific IDs are kept apart from them and used only to approve and pay your submission. We do not "
        "record your name or e-mail address. The web server's log records the IP address of each request, "
        "for security.",
        "ja": "記録するのは、回答と各ページに要した時間、各ページの再生に関する操作（再生、一時停止、終了、"
        "ページが隠れたこと）とその時刻、ブラウザのユーザーエージェント（ブラウザ名、バージョン、OS）と"
        "ウィンドウの大きさ、ページの言語、Prolific から参加した場合は Prolific ID・study ID・session ID "
        "です。回答は無作為な識別子のもとで記録し、Prolific の ID は回答とは別に保管して、謝礼の承認と支払い"
        "にのみ使います。氏名やメールアドレスは記録しません。ウェブサーバーのログには、安全のため各アクセスの"
        " IP アドレスが記録されます。",
    },
    "retention": {
        "en": "The Prolific IDs are deleted once your submission has been approved or rejected, and the "
        "server's log after 30 days. The answers, without any ID, are kept for research and may be "
        "published.",
        "ja": "Prolific の ID は謝礼の承認または却下の後に、サーバーのログは30日後に削除します。"
        "ID を含まない回答は研究のために保管し、公開することがあります。",
    },
    "voluntary": {
        "en": "Taking part is voluntary and you may stop at any time by closing the page.",
        "ja": "参加は任意であり、ページを閉じればいつでも中止できます。",
    },
    "instructions": {
        "en": "On each page, press the play button. The voice and the three animations start together. "
        "Listen to the end: the questions unlock when the recording has finished. You may play it again, but "
        "you cannot skip ahead. Then answer the three questions under each animation and continue. Some "
        "recordings ask you for particular answers: please do as the voice says. Your answers are saved as "
        "soon as you continue; if the page closes, open the link again to resume where you were.",
        "ja": "各ページで再生ボタンを押してください。音声と三つのアニメーションが同時に始まります。"
        "最後まで聞くと質問に回答できるようになります。もう一度再生することはできますが、"
        "先へ飛ばすことはできません。各アニメーションの下にある三つの質問に答えてから次へ進んでください。"
        "音声が特定の回答を指示することがあります。その場合は指示どおりに答えてください。"
        "回答は次へ進んだ時点で保存されます。ページが閉じてしまった場合は、"
        "もう一度リンクを開くと続きから再開できます。",
    },
    "end": {
        "en": "All your answers are saved.",
        "ja": "すべての回答が保存されました。",
    },
    "end_screened_out": {
        "en": "Your participation ends here: the study's checks (the sound check or the attention checks) "
        "were not passed. The answers you gave are saved. Thank you for your time.",
        "ja": "調査の確認（音声の確認または注意確認）を通過しなかったため、参加はここで終了となります。"
        "これまでの回答は保存されています。お時間をいただきありがとうございました。",
    },
}


class TextsError(ValueError):
    """A `texts` entry of a study definition that cannot be shown; the message names the field."""


@dataclass(frozen=True)
class StudyTexts:
    """Every participant-facing text of the study, language -> text (the definition's or the default)."""

    welcome: dict[str, str]
    consent: dict[str, dict[str, str]]  # part (CONSENT_PARTS) -> language -> text
    instructions: dict[str, str]
    end: dict[str, str]
    end_screened_out: dict[str, str]

    def welcome_text(self, lang: str, *, n_pages: int, minutes: int) -> str:
        return self.welcome[lang].format(n_pages=n_pages, minutes=minutes)


def _placeholders(text: str) -> list[str]:
    return [name for _, name, _, _ in string.Formatter().parse(text) if name is not None]


def _one(raw: Any, key: str, where: str, languages: tuple[str, ...], src: str) -> dict[str, str]:
    """One text per language: the definition's (every language present and non-empty) or the default."""
    if raw is None:
        return {lang: DEFAULT_TEXTS[key][lang] for lang in languages}
    if not isinstance(raw, dict) or not all(isinstance(v, str) for v in raw.values()):
        raise TextsError(f"{src}: {where}: expected an object of language -> text, got {raw!r}")
    missing = [lang for lang in languages if not raw.get(lang, "").strip()]
    if missing:
        raise TextsError(f"{src}: {where}: has no text for language(s) {missing}")
    allowed = PLACEHOLDERS.get(key, ())
    for lang in languages:
        try:
            names = _placeholders(raw[lang])
        except ValueError as exc:
            raise TextsError(f"{src}: {where}.{lang}: a stray brace ({exc}); write {{{{ and }}}}") from None
        unknown = [n for n in names if n not in allowed]
        if unknown:
            raise TextsError(
                f"{src}: {where}.{lang}: unknown placeholder(s) {unknown}; this text may use {list(allowed)}"
            )
    return {lang: raw[lang] for lang in languages}


def texts_from_dict(raw: Any, languages: tuple[str, ...], *, source: str) -> StudyTexts:
    """The `texts` object of a definition (absent: every default), checked; errors name the field."""
    raw = {} if raw is None else raw
    if not isinstance(raw, dict):
        raise TextsError(f"{source}: texts: expected an object, got {raw!r}")
    unknown = sorted(set(raw) - {*TEXT_KEYS, "consent"})
    if unknown:
        raise TextsError(f"{source}: texts: unknown text(s) {unknown}; known: {[*TEXT_KEYS, 'consent']}")
    consent_raw = raw.get("consent", {})
    if not isinstance(consent_raw, dict):
        raise TextsError(f"{source}: texts.consent: expected an object of part -> texts, got {consent_raw!r}")
    unknown_parts = sorted(set(consent_raw) - set(CONSENT_PARTS))
    if unknown_parts:
        raise TextsError(
            f"{source}: texts.consent: unknown part(s) {unknown_parts}; known: {list(CONSENT_PARTS)}"
        )
    return StudyTexts(
        welcome=_one(raw.get("welcome"), "welcome", "texts.welcome", languages, source),
        consent={
            part: _one(consent_raw.get(part), part, f"texts.consent.{part}", languages, source)
            for part in CONSENT_PARTS
        },
        instructions=_one(raw.get("instructions"), "instructions", "texts.instructions", languages, source),
        end=_one(raw.get("end"), "end", "texts.end", languages, source),
        end_screened_out=_one(
            raw.get("end_screened_out"), "end_screened_out", "texts.end_screened_out", languages, source
        ),
    )
