"""The parts of a study definition (study/definition.py): its questions, scale, participant groups,
attention checks, sound check and timing as frozen dataclasses, and how each is read from the definition's
JSON once contracts/definition.schema.json has checked its structure (a version-2 file upgraded first).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

from study import protocols as P

SCHEMA_VERSION = 3
SINGLE_GROUP = "main"  # the id of a side-by-side study's one group


class DefinitionError(ValueError):
    """A study definition that cannot be run; one line per problem, each naming the file and the field."""


@dataclass(frozen=True)
class Question:
    id: str
    text: dict[str, str]  # language -> question text


@dataclass(frozen=True)
class Scale:
    """The answers of the protocol: integers min..max. `labels` per language: one per point (side-by-side),
    the five bands (sliders, P.SLIDER_BANDS) or one per choice in screen order (pairwise)."""

    min: int
    max: int
    labels: dict[str, tuple[str, ...]]
    forced_choice: bool = False  # pairwise without "no preference": 0 is not an answer

    def allows(self, value: int) -> bool:
        return self.min <= value <= self.max and not (self.forced_choice and value == 0)

    def choice_values(self) -> tuple[int, ...]:
        """The values a page of radio buttons offers, in screen order (not the sliders)."""
        if self.forced_choice:
            return P.FORCED_CHOICES
        if (self.min, self.max) == (-2, 2):
            return P.PAIRWISE_CHOICES
        return tuple(range(self.min, self.max + 1))

    def points(self, lang: str) -> list[tuple[int, str]]:
        """(value, label) of each choice in screen order (side-by-side points, pairwise choices)."""
        return list(zip(self.choice_values(), self.labels[lang], strict=True))

    def describe(self, lang: str) -> str:
        if (self.min, self.max) == (P.SLIDER_MIN, P.SLIDER_MAX) and len(self.labels[lang]) == 5:
            return "; ".join(
                f"{lo}-{hi} = {label}"
                for (lo, hi), label in zip(P.SLIDER_BANDS, self.labels[lang], strict=True)
            )
        return "; ".join(f"{value} = {label}" for value, label in self.points(lang))


@dataclass(frozen=True)
class Group:
    """Participants who see the same conditions with the same questions (GENEA 2020 ran human-likeness and
    appropriateness as two such groups). `every_page` conditions are on every page; `per_page` of the others
    on each (a balanced incomplete block when fewer than all)."""

    id: str
    conditions: tuple[str, ...]
    questions: tuple[Question, ...]
    audio: bool = True
    every_page: tuple[str, ...] = ()
    per_page: int = 0

    @property
    def rotated(self) -> tuple[str, ...]:
        return tuple(c for c in self.conditions if c not in self.every_page)

    @property
    def page_size(self) -> int:
        return len(self.every_page) + self.per_page


@dataclass(frozen=True)
class AttentionCheck:
    """An attention check; `answer` is on the scale.

    kind "page": an instructed-answer item on its own page after `after_n_trials` rating pages (`text`).
    kind "trial": a side-by-side page after `after_n_trials` rating pages whose audio is checks.json's clip
    `clip` asking for `answer` to every question, passed when every answer is within `tolerance` of it.
    kind "slot": HEMVIP's: on rating page `on_page` (1-based) one extra slot plays the clip `clip` asking
    for `answer` on its slider, passed within `tolerance`; stored apart from the ratings."""

    id: str
    answer: int
    kind: str = "page"
    after_n_trials: int = 0
    on_page: int = 0
    text: dict[str, str] = field(default_factory=dict)
    clip: str | None = None
    tolerance: int = 0

    def passes(self, answers: list[int]) -> tuple[bool, int]:
        """(passed, the largest distance of an answer from the expected one)."""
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


def upgrade_v2(data: dict[str, Any]) -> dict[str, Any]:
    """A version-2 definition (the paper's protocol, scale as language -> 7 labels) as version 3."""
    out = copy.deepcopy(data)
    out["schema_version"] = SCHEMA_VERSION
    out.setdefault("protocol", P.SIDE_BY_SIDE)
    if isinstance(out.get("scale"), dict) and "labels" not in out["scale"]:
        out["scale"] = {"min": 1, "labels": out["scale"]}
    for check in out.get("attention_checks", []) if isinstance(out.get("attention_checks"), list) else []:
        if isinstance(check, dict):
            check.setdefault("kind", "page")
    return out


def read_question(q: dict[str, Any]) -> Question:
    return Question(id=q["id"], text=dict(q["text"]))


def read_groups(data: dict[str, Any], src: str) -> tuple[Group, ...]:
    protocol = data["protocol"]
    if protocol == P.SIDE_BY_SIDE:
        if "groups" in data:
            raise DefinitionError(
                f"{src}: groups: a side-by-side study has one group: give `questions` instead"
            )
        if "questions" not in data:
            raise DefinitionError(f"{src}: questions: is missing")
        conditions = tuple(data["conditions"])
        return (
            Group(
                SINGLE_GROUP,
                conditions,
                tuple(map(read_question, data["questions"])),
                per_page=len(conditions),
            ),
        )
    if "questions" in data:
        raise DefinitionError(f"{src}: questions: a {protocol} study asks its questions per group (`groups`)")
    if "groups" not in data:
        raise DefinitionError(f"{src}: groups: is missing (a {protocol} study has one or more groups)")
    groups = []
    for i, g in enumerate(data["groups"]):
        if protocol == P.PAIRWISE and ("every_page" in g or "per_page" in g):
            raise DefinitionError(
                f"{src}: groups[{i}]: a pairwise page shows two conditions: no every_page or per_page"
            )
        every = tuple(g.get("every_page", ()))
        rotated = [c for c in g["conditions"] if c not in every]
        per_page = g.get("per_page", len(rotated)) if protocol == P.SLIDERS else 2
        groups.append(
            Group(
                id=g["id"],
                conditions=tuple(g["conditions"]),
                questions=tuple(map(read_question, g["questions"])),
                audio=g.get("audio", True),
                every_page=every,
                per_page=per_page,
            )
        )
    return tuple(groups)


def read_check(c: dict[str, Any]) -> AttentionCheck:
    return AttentionCheck(
        id=c["id"],
        kind=c["kind"],
        answer=c["answer"],
        after_n_trials=c.get("after_n_trials", 0),
        on_page=c.get("on_page", 0),
        text=dict(c.get("text", {})),
        clip=c.get("clip"),
        tolerance=c.get("tolerance", 0),
    )
