"""The study as data: the definition file (questions, scale, design, checks, completion) read and validated.

`load-stimuli` reads a definition (STUDY_DEFINITION, default study/definitions/paper.json) and stores it with
the study in the database, so every server process runs the same definition as the data it collects.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from study.design import DESIGNS, n_lists

DEFAULT_DEFINITION = Path(__file__).resolve().parent / "definitions" / "paper.json"
SUPPORTED_LANGUAGES = ("ja", "en")
# The rating scale: the one definition the answer validation, the database constraints and the export's data
# dictionary read (a later schema version will let a definition choose its own scale)
SCALE_MIN, SCALE_MAX = 1, 7
SCALE_POINTS = SCALE_MAX - SCALE_MIN + 1
SCHEMA_VERSION = 1
_ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")


class DefinitionError(ValueError):
    """A study definition that cannot be run; the message names the file and the field."""


@dataclass(frozen=True)
class Question:
    id: str
    text: dict[str, str]  # language -> question text


@dataclass(frozen=True)
class AttentionCheck:
    """An instructed-answer item shown on its own page after `after_n_trials` trials; `answer` is on the
    scale (SCALE_MIN..SCALE_MAX)."""

    id: str
    after_n_trials: int
    answer: int
    text: dict[str, str]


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
    attention_checks: tuple[AttentionCheck, ...] = ()
    max_failed_attention_checks: int = 0
    min_screen_width_px: int = 1024
    min_screen_height_px: int = 600
    reservation_minutes: float = 60.0
    completion_code: str = ""
    completion_redirect_url: str | None = None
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
            if not _ID_RE.match(c.id):
                fail(f"attention_checks[{i}].id", f"must be a short identifier, got {c.id!r}")
            if not 1 <= c.after_n_trials <= self.n_trials:
                fail(
                    f"attention_checks[{i}].after_n_trials",
                    f"must be in 1..{self.n_trials}, got {c.after_n_trials}",
                )
            if not self.scale_min <= c.answer <= self.scale_max:
                fail(
                    f"attention_checks[{i}].answer",
                    f"must be in {self.scale_min}..{self.scale_max}, got {c.answer}",
                )
            self._check_languages(f"attention_checks[{i}].text", c.text, fail)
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
        if not self.completion_code and not self.completion_redirect_url:
            fail("completion", "needs a code or a redirect_url")
        url = self.completion_redirect_url
        if url is not None and not url.startswith("https://"):
            fail("completion.redirect_url", f"must be an https:// URL, got {url!r}")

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

    def completion_url(self) -> str | None:
        if self.completion_redirect_url is None:
            return None
        return self.completion_redirect_url.replace("{code}", self.completion_code)

    def checks_after(self, n_trials_done: int) -> tuple[AttentionCheck, ...]:
        return tuple(c for c in self.attention_checks if c.after_n_trials == n_trials_done)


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
        raise DefinitionError(
            f"{src}: schema_version: this app reads version {SCHEMA_VERSION}, got {version}"
        )
    known = {
        "schema_version", "title", "languages", "language", "default_language", "conditions", "n_trials",
        "design", "questions", "scale", "buttons", "attention_checks", "exclusion", "min_screen",
        "reservation_minutes", "completion",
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
    checks = []
    for i, c in enumerate(data.get("attention_checks", [])):
        if not isinstance(c, dict):
            raise DefinitionError(f"{src}: attention_checks[{i}]: expected an object, got {c!r}")
        where = f"attention_checks[{i}]."
        checks.append(
            AttentionCheck(
                id=_get(c, "id", str, src, where),
                after_n_trials=_get(c, "after_n_trials", int, src, where),
                answer=_get(c, "answer", int, src, where),
                text=_texts(_get(c, "text", dict, src, where), src, where + "text"),
            )
        )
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
    completion = _get(data, "completion", dict, src)
    return StudyDefinition(
        title=_texts(_get(data, "title", dict, src), src, "title"),
        languages=tuple(_get(data, "languages", list, src)),
        language=_get(data, "language", str, src),
        default_language=_get(data, "default_language", str, src),
        conditions=tuple(_get(data, "conditions", list, src)),
        n_trials=_get(data, "n_trials", int, src),
        design=_get(data, "design", str, src),
        questions=tuple(questions),
        scale=scale,
        buttons=buttons,
        attention_checks=tuple(checks),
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
        completion_code=str(completion.get("code") or ""),
        completion_redirect_url=completion.get("redirect_url"),
        source=src,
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
