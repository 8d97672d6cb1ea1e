"""The HIERARCHY section of a BVH file: a recursive-descent parse of its tokens into joint drafts, with
file:line errors. generator/bvh/reader.py builds the Skeleton from the drafts and reads the MOTION section.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from generator.bvh.skeleton import CANONICAL_CHANNEL, CHANNEL_NAMES, BVHError

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


class Tokens:
    """The hierarchy's tokens with their line numbers, for a recursive-descent parse with file:line errors."""

    def __init__(self, lines: list[str], where: str) -> None:
        self.items = [(m.group(), i + 1) for i, line in enumerate(lines) for m in _TOKEN.finditer(line)]
        self.pos = 0
        self.where = where
        self.last_line = len(lines)

    def error(self, line: int, message: str) -> BVHError:
        return BVHError(f"{self.where}:{line}: {message}")

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str) -> tuple[str, int]:
        item = self.peek()
        if item is None:
            raise self.error(
                self.last_line, f"the hierarchy ends here, where {what} was expected (unbalanced braces?)"
            )
        self.pos += 1
        return item

    def expect(self, token: str, context: str) -> int:
        got, line = self.next(repr(token))
        if got != token:
            raise self.error(line, f"expected {token!r} {context}, found {got!r}")
        return line

    def rest_of_line(self, line: int) -> list[str]:
        out = []
        while (item := self.peek()) is not None and item[1] == line and item[0] not in "{}":
            out.append(item[0])
            self.pos += 1
        return out

    def number(self, context: str) -> float:
        token, line = self.next(f"a number {context}")
        try:
            value = float(token)
        except ValueError:
            raise self.error(line, f"{context}: {token!r} is not a number") from None
        if not math.isfinite(value):
            raise self.error(line, f"{context}: {token!r} is not finite")
        return value


@dataclass
class JointDraft:
    name: str
    parent: int
    line: int
    offset: np.ndarray | None = None
    channels: tuple[str, ...] | None = None
    end_site: np.ndarray | None = None


def parse_hierarchy(tokens: Tokens) -> list[JointDraft]:
    first = tokens.peek()
    if first is None or first[0] != "HIERARCHY":
        line = first[1] if first else 1
        raise tokens.error(
            line, f"a BVH file starts with HIERARCHY, found {first[0] if first else 'nothing'!r}"
        )
    tokens.pos += 1
    joints: list[JointDraft] = []
    while (item := tokens.peek()) is not None:
        if item[0] != "ROOT":
            raise tokens.error(item[1], f"expected ROOT or MOTION, found {item[0]!r}")
        tokens.pos += 1
        _parse_joint(tokens, joints, parent=-1, line=item[1])
    if not joints:
        raise tokens.error(tokens.last_line, "the hierarchy has no ROOT joint")
    return joints


def _parse_joint(tokens: Tokens, joints: list[JointDraft], *, parent: int, line: int) -> None:
    name_parts = tokens.rest_of_line(line)
    if not name_parts:
        raise tokens.error(line, "joint without a name")
    joint = JointDraft(" ".join(name_parts), parent, line)
    twin = next((d for d in joints if d.name == joint.name), None)
    if twin is not None:
        raise tokens.error(
            line, f"joint name {joint.name!r} was already used at line {twin.line}; names must be unique"
        )
    index = len(joints)
    joints.append(joint)
    tokens.expect("{", f"after joint {joint.name!r}")
    while True:
        token, tline = tokens.next(f"'}}' closing joint {joint.name!r} (opened at line {line})")
        if token == "}":
            break
        if token == "OFFSET":
            if joint.offset is not None:
                raise tokens.error(tline, f"joint {joint.name!r} has a second OFFSET")
            joint.offset = np.array([tokens.number(f"OFFSET of {joint.name!r}") for _ in range(3)])
        elif token == "CHANNELS":
            if joint.channels is not None:
                raise tokens.error(tline, f"joint {joint.name!r} has a second CHANNELS line")
            joint.channels = _parse_channels(tokens, joint.name, tline)
        elif token in ("JOINT", "ROOT"):
            if token == "ROOT":
                raise tokens.error(tline, f"ROOT inside joint {joint.name!r}; nested joints are JOINT")
            _check_complete(tokens, joint)
            _parse_joint(tokens, joints, parent=index, line=tline)
        elif token.lower() == "end":
            site, sline = tokens.next("'Site' after 'End'")
            if site.lower() != "site":
                raise tokens.error(sline, f"expected 'End Site', found 'End {site}'")
            if joint.end_site is not None:
                raise tokens.error(tline, f"joint {joint.name!r} has a second End Site")
            tokens.expect("{", "after End Site")
            tokens.expect("OFFSET", f"in the End Site of {joint.name!r}")
            joint.end_site = np.array([tokens.number(f"End Site OFFSET of {joint.name!r}") for _ in range(3)])
            tokens.expect("}", f"closing the End Site of {joint.name!r}")
        else:
            raise tokens.error(tline, f"unexpected {token!r} in joint {joint.name!r}")
    _check_complete(tokens, joint)


def _check_complete(tokens: Tokens, joint: JointDraft) -> None:
    if joint.offset is None:
        raise tokens.error(joint.line, f"joint {joint.name!r} has no OFFSET")
    if joint.channels is None:
        raise tokens.error(joint.line, f"joint {joint.name!r} has no CHANNELS line")


def _parse_channels(tokens: Tokens, joint: str, line: int) -> tuple[str, ...]:
    count_token, cline = tokens.next(f"the channel count of {joint!r}")
    if not count_token.isdigit():
        raise tokens.error(cline, f"CHANNELS of {joint!r}: {count_token!r} is not a channel count")
    count = int(count_token)
    if count > 6:
        raise tokens.error(cline, f"CHANNELS of {joint!r} declares {count} channels; a joint has at most 6")
    names = []
    for k in range(count):
        item = tokens.peek()
        name = CANONICAL_CHANNEL.get(item[0].lower()) if item else None
        if item is None or name is None:
            found = f"{item[0]!r}" if item else "the end of the file"
            raise tokens.error(
                item[1] if item else line,
                f"CHANNELS of {joint!r} declares {count} channels but channel {k + 1} is {found}; "
                f"known channels: {', '.join(CHANNEL_NAMES)}",
            )
        tokens.pos += 1
        if name in names:
            raise tokens.error(item[1], f"CHANNELS of {joint!r} lists {name} twice")
        names.append(name)
    return tuple(names)
