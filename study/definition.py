"""The study as data: the definition file (protocol, conditions, groups, questions, scale, design, attention
and sound checks, texts, timing) read and validated; its parts are study/definition_parts.py's.

`load-stimuli` reads a definition (STUDY_DEFINITION, default study/definitions/paper.json) and stores it with
the study in the database, so every server process runs the same definition as the data it collects. Its
structure is contracts/definition.schema.json's; the rules across fields are below. The completion and
screened-out codes are not here: they are deployment configuration (study/outcomes.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from contracts.validation import schema_problems
from study import protocols as P
from study.definition_parts import (
    SCHEMA_VERSION,
    AttentionCheck,
    DefinitionError,
    Group,
    Question,
    Scale,
    SoundCheck,
    Timing,
    read_check,
    read_groups,
    upgrade_v2,
)
from study.design import DesignError, GroupDesign, group_design
from study.payload import AnswerShape
from study.texts import StudyTexts, TextsError, texts_from_dict

DEFAULT_DEFINITION = Path(__file__).resolve().parent / "definitions" / "paper.json"
SCHEMA_FILE = "definition.schema.json"
SUPPORTED_LANGUAGES = ("ja", "en")
UPGRADED_VERSION = 2  # the paper's protocol before version 3: read, upgraded in memory (upgrade_v2)
CHECK_KINDS = {P.SIDE_BY_SIDE: ("page", "trial"), P.SLIDERS: ("slot",), P.PAIRWISE: ("page",)}
DESIGNS = {P.SIDE_BY_SIDE: ("A", "B", "C", "R"), P.SLIDERS: ("balanced",), P.PAIRWISE: ("balanced",)}
# the parts, importable from here as before
__all__ = [
    "AttentionCheck", "DefinitionError", "Group", "Question", "Scale", "SoundCheck", "StudyDefinition",
    "Timing", "definition_from_dict", "load_definition",
]  # fmt: skip


@dataclass(frozen=True)
class StudyDefinition:
    protocol: str
    title: dict[str, str]
    languages: tuple[str, ...]
    language: str  # "auto" (the browser's Accept-Language among `languages`) or one of `languages`
    default_language: str
    conditions: tuple[str, ...]  # every condition, in the analysis's order
    n_trials: int  # rating pages per participant
    design: str
    groups: tuple[Group, ...]
    scale: Scale
    buttons: dict[str, dict[str, str]]  # "play" / "submit" -> language -> label
    texts: StudyTexts
    figure: str = P.DEFAULT_FIGURE
    reference_conditions: tuple[str, ...] = ()
    attention_checks: tuple[AttentionCheck, ...] = ()
    max_failed_attention_checks: int = 0
    sound_check: SoundCheck = SoundCheck()
    timing: Timing = Timing()
    min_screen_width_px: int = 1024
    min_screen_height_px: int = 600
    reservation_minutes: float = 60.0
    source: str = field(default="<definition>", compare=False)

    def __post_init__(self) -> None:
        problems = _rules(self)
        if problems:
            raise DefinitionError("\n".join(f"{self.source}: {p}" for p in problems))

    @property
    def questions(self) -> tuple[Question, ...]:
        return tuple(q for g in self.groups for q in g.questions)

    @property
    def question_ids(self) -> tuple[str, ...]:
        return tuple(q.id for q in self.questions)

    @property
    def scale_min(self) -> int:
        return self.scale.min

    @property
    def scale_max(self) -> int:
        return self.scale.max

    @property
    def positions(self) -> tuple[str, ...]:
        """The positions of a side-by-side or pairwise page (slider pages have slots of their own size)."""
        if self.protocol == P.SIDE_BY_SIDE:
            return P.side_by_side_positions(len(self.conditions))
        if self.protocol == P.PAIRWISE:
            return P.PAIRWISE_POSITIONS
        return P.slots(max(g.page_size for g in self.groups) + bool(self.slot_checks))

    def design_of(self, group: Group) -> GroupDesign:
        """The counterbalancing of one group (study/design.py): side-by-side arranges all its conditions,
        sliders deal `per_page` of the rotated ones, pairwise ordered pairs."""
        n_items = len(group.conditions) if self.protocol != P.SLIDERS else len(group.rotated)
        return group_design(self.protocol, self.design, n_items, group.per_page, self.n_trials)

    def answer_shape(self, group: Group, positions: tuple[str, ...]) -> AnswerShape:
        """What a page of `group` with these positions (or slots) must be answered with."""
        return AnswerShape(
            protocol=self.protocol,
            positions=positions,
            question_ids=tuple(q.id for q in group.questions),
            scale_min=self.scale.min,
            scale_max=self.scale.max,
            forced_choice=self.scale.forced_choice,
        )

    def group_lists(self) -> list[tuple[Group, int, int]]:
        """(group, its first list id, its number of lists): the lists of all groups are numbered in turn."""
        out, first = [], 0
        for g in self.groups:
            n = self.design_of(g).n_lists
            out.append((g, first, n))
            first += n
        return out

    @property
    def n_lists(self) -> int:
        return sum(n for _, _, n in self.group_lists())

    def list_group(self, list_id: int) -> tuple[Group, int]:
        """The group of a global list id and the list's index within the group."""
        for g, first, n in self.group_lists():
            if first <= list_id < first + n:
                return g, list_id - first
        raise DesignError(f"list {list_id} is not one of the study's {self.n_lists} lists")

    def group(self, group_id: str) -> Group:
        return next(g for g in self.groups if g.id == group_id)

    def group_of_question(self, question_id: str) -> Group:
        return next(g for g in self.groups if question_id in {q.id for q in g.questions})

    def checks_after(self, n_trials_done: int) -> tuple[AttentionCheck, ...]:
        """The page and trial checks due once `n_trials_done` rating pages are answered, in order."""
        return tuple(
            c for c in self.attention_checks if c.kind != "slot" and c.after_n_trials == n_trials_done
        )

    @property
    def trial_checks(self) -> tuple[AttentionCheck, ...]:
        """The in-trial checks in the definition's order: the k-th is trial page n_trials + k."""
        return tuple(c for c in self.attention_checks if c.kind == "trial")

    @property
    def slot_checks(self) -> tuple[AttentionCheck, ...]:
        return tuple(c for c in self.attention_checks if c.kind == "slot")

    def check(self, check_id: str) -> AttentionCheck | None:
        return next((c for c in self.attention_checks if c.id == check_id), None)

    def trial_check_index(self, check_id: str) -> int:
        """The trial_index of an in-trial check's page."""
        return self.n_trials + [c.id for c in self.trial_checks].index(check_id)

    @property
    def n_pages(self) -> int:
        """Trial pages a participant sees: the rating pages and the in-trial checks."""
        return self.n_trials + len(self.trial_checks)


# ---------------------------------------------------------------- the rules across fields


def _missing_languages(definition: StudyDefinition, texts: dict[str, str]) -> list[str]:
    return [lang for lang in definition.languages if not texts.get(lang)]


def _rules(d: StudyDefinition) -> list[str]:
    problems: list[str] = []
    langs = list(d.languages)
    if not d.languages or any(lang not in SUPPORTED_LANGUAGES for lang in d.languages):
        problems.append(f"languages: must be a non-empty subset of {list(SUPPORTED_LANGUAGES)}, got {langs}")
    if d.language != "auto" and d.language not in d.languages:
        problems.append(f"language: must be 'auto' or one of {langs}, got {d.language!r}")
    if d.default_language not in d.languages:
        problems.append(f"default_language: must be one of {langs}, got {d.default_language!r}")
    for name, texts in (("title", d.title), *((f"buttons.{k}", v) for k, v in d.buttons.items())):
        if _missing_languages(d, texts):
            problems.append(f"{name}: has no text for language(s) {_missing_languages(d, texts)}")
    unknown_refs = [c for c in d.reference_conditions if c not in d.conditions]
    if unknown_refs:
        problems.append(
            f"reference_conditions: {unknown_refs} are not among the conditions {list(d.conditions)}"
        )
    if d.design not in DESIGNS[d.protocol]:
        problems.append(
            f"design: the {d.protocol} protocol has design(s) {list(DESIGNS[d.protocol])}, got {d.design!r}"
        )
    problems += _group_rules(d)
    problems += _scale_rules(d)
    problems += _check_rules(d)
    if problems:
        return problems
    try:
        for g in d.groups:
            d.design_of(g)  # builds (once, cached) and counts the group's lists
    except DesignError as exc:
        problems.append(f"design: {exc}")
    return problems


def _repeated(rule: str, values: list, *, got: str = "got") -> list[str]:
    """[the problem] when `values` hold a value twice, else []."""
    return [f"{rule}, {got} {values}"] if len(set(values)) != len(values) else []


def _group_rules(d: StudyDefinition) -> list[str]:
    problems = _repeated("questions: question ids must be unique", [q.id for q in d.questions])
    for gi, g in enumerate(d.groups):
        where = "" if d.protocol == P.SIDE_BY_SIDE else f"groups[{gi}]."
        for qi, q in enumerate(g.questions):
            if _missing_languages(d, q.text):
                problems.append(
                    f"{where}questions[{qi}].text: has no text for language(s) "
                    f"{_missing_languages(d, q.text)}"
                )
        unknown = [c for c in g.conditions if c not in d.conditions]
        if unknown:
            problems.append(
                f"{where}conditions: {unknown} are not among the study's conditions {list(d.conditions)}"
            )
        stray = [c for c in g.every_page if c not in g.conditions]
        if stray:
            problems.append(
                f"{where}every_page: {stray} are not among the group's conditions {list(g.conditions)}"
            )
        if d.protocol == P.SLIDERS:
            if len(g.questions) != 1:
                problems.append(f"{where}questions: a slider page asks one question, got {len(g.questions)}")
            if not 1 <= g.per_page <= len(g.rotated):
                problems.append(
                    f"{where}per_page: must be in 1..{len(g.rotated)} (the conditions not on every page), "
                    f"got {g.per_page}"
                )
            elif not 2 <= g.page_size <= P.MAX_SLIDER_CONDITIONS:
                problems.append(
                    f"{where}per_page: a page shows every_page + per_page = {g.page_size} conditions, "
                    f"must be 2..{P.MAX_SLIDER_CONDITIONS}"
                )
    if d.protocol == P.SIDE_BY_SIDE:
        k = len(d.conditions)
        if k not in P.SIDE_BY_SIDE_POSITIONS:
            problems.append(f"conditions: a side-by-side page shows 2-4 figures, got {k} conditions")
        elif d.n_trials % k:
            problems.append(
                f"n_trials: must be a positive multiple of {k} (each condition equally often at each of "
                f"the {k} positions), got {d.n_trials}"
            )
        elif d.design in ("A", "B", "C") and k != 3:
            problems.append(f"design: {d.design} arranges 3 conditions; with {k} use design R")
    else:
        used = {c for g in d.groups for c in g.conditions}
        unused = [c for c in d.conditions if c not in used]
        if unused:
            problems.append(f"conditions: {unused} are in no group")
        problems += _repeated("groups: ids must be unique", [g.id for g in d.groups])
    return problems


def _scale_rules(d: StudyDefinition) -> list[str]:
    s = d.scale
    problems = []
    if d.protocol == P.SIDE_BY_SIDE:
        n_points = s.max - s.min + 1
        if s.forced_choice:
            problems.append("scale.forced_choice: only a pairwise scale can be a forced choice")
        if not P.MIN_POINTS <= n_points <= P.MAX_POINTS:
            problems.append(
                f"scale: {s.min}..{s.max} has {n_points} points, must be {P.MIN_POINTS}..{P.MAX_POINTS}"
            )
        n_labels = n_points
    elif d.protocol == P.SLIDERS:
        if (s.min, s.max) != (P.SLIDER_MIN, P.SLIDER_MAX) or s.forced_choice:
            problems.append(f"scale: a slider runs {P.SLIDER_MIN}..{P.SLIDER_MAX}, got {s.min}..{s.max}")
        n_labels = len(P.SLIDER_BANDS)
    else:
        expected = (-1, 1) if s.forced_choice else (-2, 2)
        if (s.min, s.max) != expected:
            kind = "a forced choice" if s.forced_choice else "a 5-level preference"
            problems.append(f"scale: {kind} runs {expected[0]}..{expected[1]}, got {s.min}..{s.max}")
        n_labels = 2 if s.forced_choice else 5
    for lang in d.languages:
        labels = s.labels.get(lang)
        if labels is None or len(labels) != n_labels:
            n = None if labels is None else len(labels)
            problems.append(f"scale.labels.{lang}: must hold {n_labels} non-empty labels, got {n}")
    return problems


def _check_rules(d: StudyDefinition) -> list[str]:
    problems = _repeated("attention_checks: ids must be unique", [c.id for c in d.attention_checks])
    span = d.scale.max - d.scale.min
    pages = [c.on_page for c in d.slot_checks]
    problems += _repeated("attention_checks: one check slot per page", pages, got="got on_page")
    for i, c in enumerate(d.attention_checks):
        where = f"attention_checks[{i}]"
        if c.kind not in CHECK_KINDS[d.protocol]:
            problems.append(
                f"{where}.kind: the {d.protocol} protocol has check kinds "
                f"{list(CHECK_KINDS[d.protocol])}, got {c.kind!r}"
            )
            continue
        if c.kind == "slot":
            if not 1 <= c.on_page <= d.n_trials:
                problems.append(f"{where}.on_page: must be in 1..{d.n_trials}, got {c.on_page}")
        elif not 1 <= c.after_n_trials <= d.n_trials:
            problems.append(f"{where}.after_n_trials: must be in 1..{d.n_trials}, got {c.after_n_trials}")
        if not d.scale.allows(c.answer):
            problems.append(f"{where}.answer: must be in {d.scale.min}..{d.scale.max}, got {c.answer}")
        if c.kind == "page" and _missing_languages(d, c.text):
            problems.append(f"{where}.text: has no text for language(s) {_missing_languages(d, c.text)}")
        if c.kind != "page" and not 0 <= c.tolerance < span:
            problems.append(f"{where}.tolerance: must be in 0..{span - 1} points, got {c.tolerance}")
    return problems


# ---------------------------------------------------------------- reading a file


def _version_problems(data: dict[str, Any], src: str) -> list[str]:
    version = data.get("schema_version")
    if "completion" in data:
        return [
            f"{src}: completion: the completion and screened-out codes come from the deployment "
            "(STUDY_COMPLETION_CODE, STUDY_COMPLETION_URL, STUDY_SCREENED_OUT_CODE, STUDY_SCREENED_OUT_URL), "
            "never from the definition, which is in the repository"
        ]
    if version in (SCHEMA_VERSION, UPGRADED_VERSION) and not isinstance(version, bool):
        return []
    hint = (
        " (version 1 kept the completion code in the definition: remove `completion`, set the codes in "
        "STUDY_COMPLETION_CODE / STUDY_SCREENED_OUT_CODE, docs/study.md)"
        if version == 1
        else ""
    )
    return [
        f"{src}: schema_version: this app reads versions {UPGRADED_VERSION} and {SCHEMA_VERSION}, "
        f"got {version!r}{hint}"
    ]


def definition_from_dict(data: Any, *, source: str = "<definition>") -> StudyDefinition:
    """Build and validate a definition from its JSON object; errors name `source` and the field (every
    structural problem at once, then the rules across fields)."""
    src = source
    if not isinstance(data, dict):
        raise DefinitionError(f"{src}: the definition must be a JSON object")
    problems = _version_problems(data, src)
    if problems:
        raise DefinitionError("\n".join(problems))
    if data["schema_version"] == UPGRADED_VERSION:
        data = upgrade_v2(data)
    problems = schema_problems(data, SCHEMA_FILE, source=src)
    if problems:
        raise DefinitionError("\n".join(problems))
    languages = tuple(data["languages"])
    try:
        texts = texts_from_dict(data.get("texts"), languages, source=src)
    except TextsError as exc:
        raise DefinitionError(str(exc)) from None
    groups = read_groups(data, src)
    scale = data["scale"]
    labels = {lang: tuple(v) for lang, v in scale["labels"].items()}
    default_max = {P.SIDE_BY_SIDE: scale.get("min", 1) + len(next(iter(labels.values()), ())) - 1,
                   P.SLIDERS: P.SLIDER_MAX, P.PAIRWISE: 1 if scale.get("forced_choice") else 2}  # fmt: skip
    default_min = {P.SIDE_BY_SIDE: 1, P.SLIDERS: P.SLIDER_MIN, P.PAIRWISE: default_max[P.PAIRWISE] * -1}
    protocol = data["protocol"]
    exclusion, screen = data.get("exclusion", {}), data.get("min_screen", {})
    return StudyDefinition(
        protocol=protocol,
        figure=data.get("figure", P.DEFAULT_FIGURE),
        title=dict(data["title"]),
        languages=languages,
        language=data["language"],
        default_language=data["default_language"],
        conditions=tuple(data["conditions"]),
        reference_conditions=tuple(data.get("reference_conditions", ())),
        n_trials=data["n_trials"],
        design=data.get("design", DESIGNS[protocol][-1]),
        groups=groups,
        scale=Scale(
            min=scale.get("min", default_min[protocol]),
            max=scale.get("max", default_max[protocol]),
            labels=labels,
            forced_choice=scale.get("forced_choice", False),
        ),
        buttons={k: dict(v) for k, v in data["buttons"].items()},
        texts=texts,
        attention_checks=tuple(read_check(c) for c in data.get("attention_checks", ())),
        max_failed_attention_checks=exclusion.get("max_failed_attention_checks", 0),
        sound_check=SoundCheck(**data.get("sound_check", {})),
        timing=Timing(**{k: float(v) for k, v in data.get("timing", {}).items()}),
        min_screen_width_px=screen.get("width_px", 1024),
        min_screen_height_px=screen.get("height_px", 600),
        reservation_minutes=float(data.get("reservation_minutes", 60.0)),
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
