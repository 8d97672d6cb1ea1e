"""The study protocols the analysis knows, and the export's data dictionary (X.dictionary.json) naming one.

analysis.ratings validates an export against its Design; analysis/report.py picks the analysis by it.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from analysis.errors import AnalysisError

SIDE_BY_SIDE, SLIDERS, PAIRWISE = "side-by-side", "sliders", "pairwise"
PROTOCOLS = (SIDE_BY_SIDE, SLIDERS, PAIRWISE)
DICTIONARY_SUFFIX = ".dictionary.json"
DICTIONARY_VERSION = 1
# the column that names the condition shown on the other side in a pairwise row (empty elsewhere)
OTHER_CONDITION = "other_condition"
# a side-by-side page of 2, 3 or 4 figures, screen order (the study writes these, docs/export.md)
SIDE_BY_SIDE_LAYOUTS = {
    2: ("left", "right"),
    3: ("left", "centre", "right"),
    4: ("left", "centre-left", "centre-right", "right"),
}
SIDE_BY_SIDE_POSITIONS = ("left", "centre-left", "centre", "centre-right", "right")
PAIRWISE_POSITIONS = ("left", "right")
_SLOT = re.compile(r"slot([1-9][0-9]*)")
MAX_SLOTS = 13  # the study's most slots on a slider page: 12 conditions and a HEMVIP check slot
# GENEA's alpha for slider studies; the conventional .05 elsewhere
DEFAULT_ALPHA = {SIDE_BY_SIDE: 0.05, SLIDERS: 0.01, PAIRWISE: 0.05}


class DictionaryError(AnalysisError):
    """The data dictionary (X.dictionary.json) is not what docs/analysis.md describes."""


@dataclass(frozen=True)
class Scale:
    """The rating scale: integers min..max; forced_choice (pairwise only) also forbids 0, "no preference"."""

    min: int
    max: int
    forced_choice: bool = False

    def __post_init__(self) -> None:
        if self.min >= self.max:
            raise DictionaryError(f"scale min {self.min} is not below max {self.max}")

    def describe(self) -> str:
        text = f"{self.min}..{self.max}"
        return f"{text} without 0 (forced choice)" if self.forced_choice else text


DEFAULT_SCALES = {SIDE_BY_SIDE: Scale(1, 7), SLIDERS: Scale(0, 100), PAIRWISE: Scale(-2, 2)}


@dataclass(frozen=True)
class Question:
    """A question id and its text by language code (empty when the export came without a dictionary)."""

    id: str
    text: tuple[tuple[str, str], ...] = ()

    def text_in(self, language: str = "en") -> str:
        return dict(self.text).get(language, "")


@dataclass(frozen=True)
class Group:
    """A participant group of the study (the dictionary's `groups`; GENEA asked human-likeness and
    appropriateness of different participants): the conditions it showed and the questions it asked."""

    id: str
    conditions: tuple[str, ...]
    questions: tuple[str, ...]


@dataclass(frozen=True)
class Design:
    """What the analysis knows about the study beyond the export's rows.

    conditions: the study's conditions in analysis order, or None to take them from the data (sliders,
    pairwise) or the paper's three (side-by-side). questions: empty to take them from the data.
    reference_conditions: hidden references (e.g. natural motion), analysed but not ranked.
    groups: the participant groups; a question asked by groups is analysed over their conditions only.
    source: where it came from (a dictionary file, --protocol, or the default).
    """

    protocol: str = SIDE_BY_SIDE
    scale: Scale = field(default_factory=lambda: DEFAULT_SCALES[SIDE_BY_SIDE])
    conditions: tuple[str, ...] | None = None
    questions: tuple[Question, ...] = ()
    reference_conditions: tuple[str, ...] = ()
    groups: tuple[Group, ...] = ()
    source: str = "default (side-by-side, no data dictionary)"

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise DictionaryError(f"protocol {self.protocol!r} is not one of {', '.join(PROTOCOLS)}")
        if self.scale.forced_choice and self.protocol != PAIRWISE:
            raise DictionaryError(f"forced_choice applies to the pairwise protocol, not {self.protocol}")
        if self.conditions is not None:
            if len(set(self.conditions)) != len(self.conditions):
                raise DictionaryError(f"conditions {', '.join(self.conditions)} name a condition twice")
            unknown = [c for c in self.reference_conditions if c not in self.conditions]
            if unknown:
                raise DictionaryError(
                    f"reference_conditions {', '.join(unknown)} are not among the conditions "
                    f"{', '.join(self.conditions)}"
                )

    def question_conditions(self, question: str) -> tuple[str, ...] | None:
        """The conditions shown by the groups that ask `question` (in the groups' order), or None when no
        group asks it: then every condition of the study."""
        asking = [g for g in self.groups if question in g.questions]
        if not asking:
            return None
        return tuple(dict.fromkeys(c for g in asking for c in g.conditions))

    def groups_asking(self, question: str) -> tuple[str, ...]:
        return tuple(g.id for g in self.groups if question in g.questions)

    def question_text(self, question: str, language: str = "en") -> str:
        for q in self.questions:
            if q.id == question:
                return q.text_in(language)
        return ""


def for_protocol(protocol: str) -> Design:
    """The design of an export without a dictionary whose protocol the user named (--protocol)."""
    if protocol not in PROTOCOLS:
        raise DictionaryError(f"protocol {protocol!r} is not one of {', '.join(PROTOCOLS)}")
    return Design(protocol=protocol, scale=DEFAULT_SCALES[protocol], source=f"--protocol {protocol}")


def positions_valid(protocol: str, positions: list[str]) -> list[bool]:
    """Whether each distinct position text is one this protocol writes (slot1..slotK for sliders)."""
    if protocol == SLIDERS:
        return [_SLOT.fullmatch(p) is not None for p in positions]
    allowed = PAIRWISE_POSITIONS if protocol == PAIRWISE else SIDE_BY_SIDE_POSITIONS
    return [p in allowed for p in positions]


def position_order_sql(column: str = "position") -> str:
    """An SQL expression ordering positions as the export does: left ... right, then slot1, slot2, ...
    (slot2 before slot10)."""
    order = (*SIDE_BY_SIDE_POSITIONS, *(f"slot{k}" for k in range(1, MAX_SLOTS + 1)))
    cases = " ".join(f"WHEN '{p}' THEN {i}" for i, p in enumerate(order))
    return f"CASE {column} {cases} ELSE {len(order)} END"


def positions_text(protocol: str) -> str:
    if protocol == SLIDERS:
        return "slot1, slot2, ... (slotK)"
    return ", ".join(PAIRWISE_POSITIONS if protocol == PAIRWISE else SIDE_BY_SIDE_POSITIONS)


def dictionary_path(csv_path: Path) -> Path:
    """X.dictionary.json beside X.csv."""
    return csv_path.with_name(csv_path.stem + DICTIONARY_SUFFIX)


def _need(values: dict, key: str, kind: type | tuple[type, ...], source: str) -> object:
    if key not in values:
        raise DictionaryError(f"{source}: no {key!r}")
    value = values[key]
    # bool is an int in Python: a scale bound of `true` is not a number
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise DictionaryError(f"{source}: {key!r} is {json.dumps(value)}, not {_kind_name(kind)}")
    return value


def _kind_name(kind: type | tuple[type, ...]) -> str:
    names = {int: "an integer", str: "a string", list: "a list", dict: "an object", bool: "true or false"}
    return names.get(kind, str(kind)) if isinstance(kind, type) else "of the right type"


def design_from_dict(values: object, *, source: str) -> Design:
    """Check a parsed dictionary (docs/analysis.md, "What the analysis reads from the export")."""
    if not isinstance(values, dict):
        raise DictionaryError(f"{source}: the dictionary is {type(values).__name__}, not a JSON object")
    version = values.get("version", DICTIONARY_VERSION)
    if version != DICTIONARY_VERSION:
        raise DictionaryError(f"{source}: version {version!r} is not {DICTIONARY_VERSION}")
    protocol = _need(values, "protocol", str, source)
    if protocol not in PROTOCOLS:
        raise DictionaryError(f"{source}: protocol {protocol!r} is not one of {', '.join(PROTOCOLS)}")
    scale_values = _need(values, "scale", dict, source)
    low = _need(scale_values, "min", int, f"{source}: scale")
    high = _need(scale_values, "max", int, f"{source}: scale")
    try:
        scale = Scale(min=low, max=high, forced_choice=bool(scale_values.get("forced_choice", False)))
    except DictionaryError as exc:
        raise DictionaryError(f"{source}: {exc}") from None
    conditions = _need(values, "conditions", list, source)
    if not conditions or not all(isinstance(c, str) and c for c in conditions):
        raise DictionaryError(f"{source}: 'conditions' must be a non-empty list of names, got {conditions}")
    questions = []
    for i, q in enumerate(_need(values, "questions", list, source)):
        where = f"{source}: questions[{i}]"
        if not isinstance(q, dict):
            raise DictionaryError(f"{where} is {json.dumps(q)}, not an object")
        text = q.get("text", {})
        if not isinstance(text, dict) or not all(isinstance(v, str) for v in text.values()):
            raise DictionaryError(f"{where}.text must map language codes to texts, got {json.dumps(text)}")
        questions.append(Question(id=_need(q, "id", str, where), text=tuple(sorted(text.items()))))
    ids = [q.id for q in questions]
    if len(set(ids)) != len(ids):
        raise DictionaryError(f"{source}: questions name an id twice ({', '.join(ids)})")
    references = values.get("reference_conditions", [])
    if not isinstance(references, list) or not all(isinstance(c, str) for c in references):
        raise DictionaryError(f"{source}: 'reference_conditions' must be a list of names, got {references}")
    groups = _groups(values.get("groups", []), conditions, ids, source)
    try:
        return Design(
            protocol=protocol,
            scale=scale,
            conditions=tuple(conditions),
            questions=tuple(questions),
            reference_conditions=tuple(references),
            groups=groups,
            source=source,
        )
    except DictionaryError as exc:
        raise DictionaryError(f"{source}: {exc}") from None


def _groups(values: object, conditions: list[str], question_ids: list[str], source: str) -> tuple[Group, ...]:
    """The dictionary's `groups` (optional): each an id, conditions among the study's, question ids among
    its questions (other keys, e.g. the study's `audio`, ignored)."""
    if not isinstance(values, list):
        raise DictionaryError(f"{source}: 'groups' is {json.dumps(values)}, not a list")
    groups = []
    for i, g in enumerate(values):
        where = f"{source}: groups[{i}]"
        if not isinstance(g, dict):
            raise DictionaryError(f"{where} is {json.dumps(g)}, not an object")
        group_id = _need(g, "id", str, where)
        names = {}
        for key, known in (("conditions", conditions), ("questions", question_ids)):
            listed = _need(g, key, list, where)
            if not listed or not all(isinstance(n, str) for n in listed):
                raise DictionaryError(
                    f"{where}.{key} must be a non-empty list of names, got {json.dumps(listed)}"
                )
            unknown = [n for n in listed if n not in known]
            if unknown:
                raise DictionaryError(
                    f"{where}.{key}: {', '.join(unknown)} not among the study's {key} ({', '.join(known)})"
                )
            names[key] = tuple(listed)
        groups.append(Group(id=group_id, **names))
    ids = [g.id for g in groups]
    if len(set(ids)) != len(ids):
        raise DictionaryError(f"{source}: groups name an id twice ({', '.join(ids)})")
    return tuple(groups)


def read_dictionary(path: Path) -> Design:
    """Read and check X.dictionary.json."""
    try:
        values = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DictionaryError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    return design_from_dict(values, source=str(path))


def dictionary_dict(design: Design) -> dict:
    """The JSON form of a design, as the export (and analysis.simulate) writes it beside the CSV."""
    groups = [
        {"id": g.id, "conditions": list(g.conditions), "questions": list(g.questions)} for g in design.groups
    ]
    return {
        "version": DICTIONARY_VERSION,
        "protocol": design.protocol,
        "scale": {
            "min": design.scale.min,
            "max": design.scale.max,
            "forced_choice": design.scale.forced_choice,
        },
        "conditions": list(design.conditions or ()),
        "questions": [{"id": q.id, "text": dict(q.text)} for q in design.questions],
        "reference_conditions": list(design.reference_conditions),
    } | ({"groups": groups} if groups else {})
