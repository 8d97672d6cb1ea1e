"""The study as data: the definition file (questions, scale, design, attention and sound checks, texts,
timing) read and validated.

`load-stimuli` reads a definition (STUDY_DEFINITION, default study/definitions/paper.json) and stores it with
the study in the database, so every server process runs the same definition as the data it collects. The
completion and screened-out codes are not here: they are deployment configuration (study/outcomes.py).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from study.design import DESIGNS, n_lists
from study.texts import StudyTexts, TextsError, texts_from_dict

DEFAULT_DEFINITION = Path(__file__).resolve().parent / "definitions" / "paper.json"
SUPPORTED_LANGUAGES = ("ja", "en")
# The rating scale: the one definition the answer validation, the database constraints and the export's data
# dictionary read (a later schema version will let a definition choose its own scale)
SCALE_MIN, SCALE_MAX = 1, 7
SCALE_POINTS = SCALE_MAX - SCALE_MIN + 1
SCHEMA_VERSION = 2
CHECK_KINDS = ("page", "trial")
SOUND_CHECK_DIGITS = (2, 6)  # the sound check's number has this many digits at least / at most
_ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
_CLIP_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,31}$")  # checks.schema.json's clip id


class DefinitionError(ValueError):
    """A study definition that cannot be run; the message names the file and the field."""


@dataclass(frozen=True)
class Question:
    id: str
    text: dict[str, str]  # language -> question text


@dataclass(frozen=True)
class AttentionCheck:
    """An attention check after `after_n_trials` rating trials; `answer` is on the scale.

    kind "page": an instructed-answer item on its own page (`text` per language). kind "trial": a trial page
    whose audio is the spoken clip `clip` of the stimulus folder's checks.json asking for `answer` to every
    question; passed when every one of its answers is within `tolerance` points of `answer`."""

    id: str
    after_n_trials: int
    answer: int
    kind: str = "page"
    text: dict[str, str] = field(default_factory=dict)
    clip: str | None = None
    tolerance: int = 0

    def passes(self, answers: list[int]) -> tuple[bool, int]:
        """(passed, the largest distance of an answer from the expected one) for a trial check's answers."""
        deviation = max(abs(a - self.answer) for a in answers)
        return deviation <= self.tolerance, deviation


@dataclass(frozen=True)
class SoundCheck:
    """A spoken number of `n_digits` digits drawn per participant; `max_attempts` wrong answers screen out."""

    n_digits: int = 3
    max_attempts: int = 3


@dataclass(frozen=True)
class Timing:
    """What the welcome page announces: every clip's length plus this much per page and once per study."""

    per_page_overhead_s: float = 60.0
    fixed_overhead_s: float = 180.0

    def minutes(self, total_audio_s: float, n_pages: int) -> int:
        return max(
            1, math.ceil((total_audio_s + n_pages * self.per_page_overhead_s + self.fixed_overhead_s) / 60)
        )


@dataclass(frozen=True)
class StudyDefinition:
    title: dict[str, str]
    languages: tuple[str, ...]
    language: str  # "auto" (the browser's Accept-Language among `languages`) or one of `languages`
    default_language: str
    conditions: tuple[str, ...]
    n_trials: int
    design: str
    questions: tuple[Question, ...]
    scale: dict[str, tuple[str, ...]]  # language -> SCALE_POINTS labels, the first = strongly disagree
    buttons: dict[str, dict[str, str]]  # "play" / "submit" -> language -> label
    texts: StudyTexts
    attention_checks: tuple[AttentionCheck, ...] = ()
    max_failed_attention_checks: int = 0
    sound_check: SoundCheck = SoundCheck()
    timing: Timing = Timing()
    min_screen_width_px: int = 1024
    min_screen_height_px: int = 600
    reservation_minutes: float = 60.0
    source: str = field(default="<definition>", compare=False)

    def __post_init__(self) -> None:
        src = self.source

        def fail(field_name: str, message: str) -> None:
            raise DefinitionError(f"{src}: {field_name}: {message}")

        if not self.languages or any(lang not in SUPPORTED_LANGUAGES for lang in self.languages):
            fail(
                "languages",
                f"must be a non-empty subset of {list(SUPPORTED_LANGUAGES)}, got {list(self.languages)}",
            )
        if self.language != "auto" and self.language not in self.languages:
            fail("language", f"must be 'auto' or one of {list(self.languages)}, got {self.language!r}")
        if self.default_language not in self.languages:
            fail("default_language", f"must be one of {list(self.languages)}, got {self.default_language!r}")
        if len(self.conditions) != 3 or len(set(self.conditions)) != 3:
            fail(
                "conditions",
                f"must name 3 distinct conditions (one per position), got {list(self.conditions)}",
            )
        if self.design not in DESIGNS:
            fail("design", f"must be one of {list(DESIGNS)}, got {self.design!r}")
        if self.n_trials < 3 or self.n_trials % 3:
            fail("n_trials", f"must be a positive multiple of 3 (balanced positions), got {self.n_trials}")
        n_lists(self.design, self.n_trials)  # raises for a design that cannot balance this many trials
        if not self.questions:
            fail("questions", "at least one question is needed")
        ids = [q.id for q in self.questions]
        if len(set(ids)) != len(ids):
            fail("questions", f"question ids must be unique, got {ids}")
        for i, q in enumerate(self.questions):
            if not _ID_RE.match(q.id):
                fail(f"questions[{i}].id", f"must be a short identifier, got {q.id!r}")
            self._check_languages(f"questions[{i}].text", q.text, fail)
        self._check_languages("title", self.title, fail)
        for lang in self.languages:
            labels = self.scale.get(lang)
            if labels is None or len(labels) != SCALE_POINTS or not all(labels):
                n = None if labels is None else len(labels)
                fail(f"scale.{lang}", f"must hold {SCALE_POINTS} non-empty labels, got {n}")
        for name in ("play", "submit"):
            if name not in self.buttons:
                fail(f"buttons.{name}", "is missing")
            self._check_languages(f"buttons.{name}", self.buttons[name], fail)
        check_ids = [c.id for c in self.attention_checks]
        if len(set(check_ids)) != len(check_ids):
            fail("attention_checks", f"ids must be unique, got {check_ids}")
        for i, c in enumerate(self.attention_checks):
            self._check_attention_check(i, c, fail)
        if not 0 <= self.max_failed_attention_checks:
            fail(
                "exclusion.max_failed_attention_checks",
                f"must be >= 0, got {self.max_failed_attention_checks}",
            )
        if self.min_screen_width_px < 1 or self.min_screen_height_px < 1:
            fail(
                "min_screen",
                f"must be positive, got {self.min_screen_width_px} x {self.min_screen_height_px}",
            )
        if not 1 <= self.reservation_minutes <= 24 * 60:
            fail("reservation_minutes", f"must be in 1..1440, got {self.reservation_minutes}")
        lo, hi = SOUND_CHECK_DIGITS
        if not lo <= self.sound_check.n_digits <= hi:
            fail("sound_check.n_digits", f"must be in {lo}..{hi}, got {self.sound_check.n_digits}")
        if not 1 <= self.sound_check.max_attempts <= 10:
            fail("sound_check.max_attempts", f"must be in 1..10, got {self.sound_check.max_attempts}")
        if not 0 <= self.timing.per_page_overhead_s <= 600:
            fail("timing.per_page_overhead_s", f"must be in 0..600, got {self.timing.per_page_overhead_s}")
        if not 0 <= self.timing.fixed_overhead_s <= 3600:
            fail("timing.fixed_overhead_s", f"must be in 0..3600, got {self.timing.fixed_overhead_s}")

    def _check_attention_check(self, i: int, c: AttentionCheck, fail) -> None:
        where = f"attention_checks[{i}]"
        if not _ID_RE.match(c.id):
            fail(f"{where}.id", f"must be a short identifier, got {c.id!r}")
        if c.kind not in CHECK_KINDS:
            fail(f"{where}.kind", f"must be one of {list(CHECK_KINDS)}, got {c.kind!r}")
        if not 1 <= c.after_n_trials <= self.n_trials:
            fail(f"{where}.after_n_trials", f"must be in 1..{self.n_trials}, got {c.after_n_trials}")
        if not self.scale_min <= c.answer <= self.scale_max:
            fail(f"{where}.answer", f"must be in {self.scale_min}..{self.scale_max}, got {c.answer}")
        if c.kind == "page":
            self._check_languages(f"{where}.text", c.text, fail)
            if c.clip is not None:
                fail(f"{where}.clip", "only an in-trial check (kind 'trial') plays a clip")
        else:
            if not c.clip or not _CLIP_RE.match(c.clip):
                fail(f"{where}.clip", f"must name a clip of checks.json (e.g. 'answer-2'), got {c.clip!r}")
            span = self.scale_max - self.scale_min
            if not 0 <= c.tolerance < span:
                fail(f"{where}.tolerance", f"must be in 0..{span - 1} points, got {c.tolerance}")

    def _check_languages(self, field_name: str, texts: dict[str, str], fail) -> None:
        missing = [lang for lang in self.languages if not texts.get(lang)]
        if missing:
            fail(field_name, f"has no text for language(s) {missing}")

    @property
    def scale_min(self) -> int:
        return SCALE_MIN

    @property
    def scale_max(self) -> int:
        return SCALE_MAX

    @property
    def question_ids(self) -> tuple[str, ...]:
        return tuple(q.id for q in self.questions)

    @property
    def n_lists(self) -> int:
        return n_lists(self.design, self.n_trials)

    def checks_after(self, n_trials_done: int) -> tuple[AttentionCheck, ...]:
        """The checks due once `n_trials_done` rating trials are answered, in the definition's order."""
        return tuple(c for c in self.attention_checks if c.after_n_trials == n_trials_done)

    @property
    def trial_checks(self) -> tuple[AttentionCheck, ...]:
        """The in-trial checks in the definition's order: the k-th is trial page n_trials + k."""
        return tuple(c for c in self.attention_checks if c.kind == "trial")

    def check(self, check_id: str) -> AttentionCheck | None:
        return next((c for c in self.attention_checks if c.id == check_id), None)

    def trial_check_index(self, check_id: str) -> int:
        """The trial_index of an in-trial check's page."""
        return self.n_trials + [c.id for c in self.trial_checks].index(check_id)

    @property
    def n_pages(self) -> int:
        """Trial pages a participant sees: the rating trials and the in-trial checks."""
        return self.n_trials + len(self.trial_checks)


def _get(data: dict[str, Any], key: str, kind: type | tuple[type, ...], src: str, where: str = "") -> Any:
    name = f"{where}{key}"
    if key not in data:
        raise DefinitionError(f"{src}: {name}: is missing")
    value = data[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float, (int, float))):
        raise DefinitionError(
            f"{src}: {name}: expected {_kind_name(kind)}, got {type(value).__name__} {value!r}"
        )
    return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    if isinstance(kind, tuple):
        return " or ".join(k.__name__ for k in kind)
    return kind.__name__


def _texts(value: Any, src: str, name: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise DefinitionError(f"{src}: {name}: expected an object of language -> text, got {value!r}")
    return dict(value)


def definition_from_dict(data: dict[str, Any], *, source: str = "<definition>") -> StudyDefinition:
    """Build and validate a definition from its JSON object; errors name `source` and the field."""
    src = source
    if not isinstance(data, dict):
        raise DefinitionError(f"{src}: the definition must be a JSON object")
    version = _get(data, "schema_version", int, src)
    if version != SCHEMA_VERSION:
        hint = (
            " (version 1 kept the completion code in the definition: remove `completion`, set the codes in "
            "STUDY_COMPLETION_CODE / STUDY_SCREENED_OUT_CODE, docs/study.md)"
            if version == 1
            else ""
        )
        raise DefinitionError(
            f"{src}: schema_version: this app reads version {SCHEMA_VERSION}, got {version}{hint}"
        )
    if "completion" in data:
        raise DefinitionError(
            f"{src}: completion: the completion and screened-out codes come from the deployment "
            "(STUDY_COMPLETION_CODE, STUDY_COMPLETION_URL, STUDY_SCREENED_OUT_CODE, STUDY_SCREENED_OUT_URL), "
            "never from the definition, which is in the repository"
        )
    known = {
        "schema_version", "title", "languages", "language", "default_language", "conditions", "n_trials",
        "design", "questions", "scale", "buttons", "attention_checks", "exclusion", "min_screen",
        "reservation_minutes", "sound_check", "timing", "texts",
    }  # fmt: skip
    unknown = sorted(set(data) - known)
    if unknown:
        raise DefinitionError(f"{src}: unknown field(s) {unknown}")
    questions = []
    for i, q in enumerate(_get(data, "questions", list, src)):
        if not isinstance(q, dict):
            raise DefinitionError(f"{src}: questions[{i}]: expected an object, got {q!r}")
        where = f"questions[{i}]."
        questions.append(
            Question(
                id=_get(q, "id", str, src, where),
                text=_texts(_get(q, "text", dict, src, where), src, where + "text"),
            )
        )
    checks = [_attention_check(i, c, src) for i, c in enumerate(_list(data, "attention_checks", src))]
    scale_raw = _get(data, "scale", dict, src)
    scale = {}
    for lang, labels in scale_raw.items():
        if not isinstance(labels, list) or not all(isinstance(x, str) for x in labels):
            raise DefinitionError(
                f"{src}: scale.{lang}: expected a list of {SCALE_POINTS} labels, got {labels!r}"
            )
        scale[lang] = tuple(labels)
    buttons_raw = _get(data, "buttons", dict, src)
    buttons = {k: _texts(v, src, f"buttons.{k}") for k, v in buttons_raw.items()}
    exclusion = data.get("exclusion", {})
    unknown_exclusion = sorted(set(exclusion) - {"max_failed_attention_checks"})
    if unknown_exclusion:
        raise DefinitionError(f"{src}: exclusion: unknown rule(s) {unknown_exclusion}")
    screen = data.get("min_screen", {})
    languages = tuple(_get(data, "languages", list, src))
    try:
        texts = texts_from_dict(data.get("texts"), languages, source=src)
    except TextsError as exc:
        raise DefinitionError(str(exc)) from None
    return StudyDefinition(
        title=_texts(_get(data, "title", dict, src), src, "title"),
        languages=languages,
        language=_get(data, "language", str, src),
        default_language=_get(data, "default_language", str, src),
        conditions=tuple(_get(data, "conditions", list, src)),
        n_trials=_get(data, "n_trials", int, src),
        design=_get(data, "design", str, src),
        questions=tuple(questions),
        scale=scale,
        buttons=buttons,
        texts=texts,
        attention_checks=tuple(checks),
        sound_check=_sound_check(data, src),
        timing=_timing(data, src),
        max_failed_attention_checks=_get(exclusion, "max_failed_attention_checks", int, src, "exclusion.")
        if "max_failed_attention_checks" in exclusion
        else 0,
        min_screen_width_px=_get(screen, "width_px", int, src, "min_screen.")
        if "width_px" in screen
        else 1024,
        min_screen_height_px=_get(screen, "height_px", int, src, "min_screen.")
        if "height_px" in screen
        else 600,
        reservation_minutes=float(_get(data, "reservation_minutes", (int, float), src))
        if "reservation_minutes" in data
        else 60.0,
        source=src,
    )


def _list(data: dict[str, Any], key: str, src: str) -> list:
    return _get(data, key, list, src) if key in data else []


def _optional(data: dict[str, Any], key: str, kind, default, src: str, where: str):
    return _get(data, key, kind, src, where) if key in data else default


def _attention_check(i: int, c: Any, src: str) -> AttentionCheck:
    where = f"attention_checks[{i}]."
    if not isinstance(c, dict):
        raise DefinitionError(f"{src}: attention_checks[{i}]: expected an object, got {c!r}")
    kind = _optional(c, "kind", str, "page", src, where)
    allowed = {"id", "kind", "after_n_trials", "answer"} | (
        {"text"} if kind == "page" else {"clip", "tolerance"}
    )
    unknown = sorted(set(c) - allowed)
    if unknown:
        raise DefinitionError(f"{src}: attention_checks[{i}]: unknown field(s) {unknown} for kind {kind!r}")
    return AttentionCheck(
        id=_get(c, "id", str, src, where),
        kind=kind,
        after_n_trials=_get(c, "after_n_trials", int, src, where),
        answer=_get(c, "answer", int, src, where),
        text=_texts(_get(c, "text", dict, src, where), src, where + "text") if kind == "page" else {},
        clip=_get(c, "clip", str, src, where) if kind == "trial" else None,
        tolerance=_optional(c, "tolerance", int, 0, src, where),
    )


def _sound_check(data: dict[str, Any], src: str) -> SoundCheck:
    raw = _optional(data, "sound_check", dict, {}, src, "")
    unknown = sorted(set(raw) - {"n_digits", "max_attempts"})
    if unknown:
        raise DefinitionError(f"{src}: sound_check: unknown field(s) {unknown}")
    return SoundCheck(
        n_digits=_optional(raw, "n_digits", int, SoundCheck.n_digits, src, "sound_check."),
        max_attempts=_optional(raw, "max_attempts", int, SoundCheck.max_attempts, src, "sound_check."),
    )


def _timing(data: dict[str, Any], src: str) -> Timing:
    raw = _optional(data, "timing", dict, {}, src, "")
    unknown = sorted(set(raw) - {"per_page_overhead_s", "fixed_overhead_s"})
    if unknown:
        raise DefinitionError(f"{src}: timing: unknown field(s) {unknown}")
    number = (int, float)
    return Timing(
        per_page_overhead_s=float(
            _optional(raw, "per_page_overhead_s", number, Timing.per_page_overhead_s, src, "timing.")
        ),
        fixed_overhead_s=float(
            _optional(raw, "fixed_overhead_s", number, Timing.fixed_overhead_s, src, "timing.")
        ),
    )


def load_definition(path: str | Path = DEFAULT_DEFINITION) -> tuple[StudyDefinition, dict[str, Any]]:
    """Read a definition file; returns the validated definition and its raw JSON (stored with the study)."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DefinitionError(f"{path}: no such definition file") from None
    except json.JSONDecodeError as exc:
        raise DefinitionError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except UnicodeDecodeError as exc:
        raise DefinitionError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise DefinitionError(f"{path}: cannot be read ({exc.strerror})") from None
    return definition_from_dict(raw, source=str(path)), raw
