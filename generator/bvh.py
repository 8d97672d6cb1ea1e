"""BVH motion files in and out: the skeleton (hierarchy) and the motion (frames x channels) as plain arrays.

First stage of the data flow: dataset loading, training targets, inference output and stimuli all pass through
`read_bvh` / `write_bvh`; rotations.py and kinematics.py work on the `Motion` read here.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
CHANNEL_NAMES = POSITION_CHANNELS + ROTATION_CHANNELS
_CANONICAL_CHANNEL = {name.lower(): name for name in CHANNEL_NAMES}
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

# A frame time written to d decimals is taken as 1/fps for a simple rate (integer, NTSC x/1.001, or up to 3
# decimals) only when 1/fps rounds to the written text AND lies this close, relatively: `.0083333` is 1/120 s.
_FRAME_TIME_SNAP_RTOL = 1e-4
# A non-finite or absurd rate is a broken file, not a slow camera.
_MAX_FPS = 100_000.0


class BVHError(ValueError):
    """A BVH file, skeleton or motion that cannot be used; the message names the file and line when known."""


class BVHWarning(UserWarning):
    """Something in a BVH file that was handled explicitly (also recorded in `Motion.notes`)."""


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A BVH hierarchy: J joints in file (depth-first) order; End Sites are not joints.

    names: (J,) joint names; parents: (J,) int64, -1 for a root, always lower than the joint's own index;
    offsets: (J, 3) float64 in file units; channels: per joint, BVH spelling ("Xposition", "Zrotation", ...)
    in file order; end_sites: per joint, the End Site offset (3,) or None. Arrays are stored read-only.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[np.ndarray | None, ...]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        n = len(names)
        if n == 0:
            raise BVHError("skeleton has no joints")
        parents = np.array(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.array(self.offsets, dtype=np.float64)
        if parents.shape != (n,):
            raise BVHError(f"skeleton has {n} names but {parents.size} parents")
        if offsets.shape != (n, 3):
            raise BVHError(f"skeleton has {n} joints but offsets of shape {offsets.shape}, expected ({n}, 3)")
        if not np.isfinite(offsets).all():
            bad = int(np.flatnonzero(~np.isfinite(offsets).all(axis=1))[0])
            raise BVHError(f"joint {names[bad]!r} has a non-finite offset {offsets[bad].tolist()}")
        for name in names:
            # the name must survive a write -> read round trip: one line, no braces, single inner spaces
            if not name or "{" in name or "}" in name or name != " ".join(name.split()):
                raise BVHError(
                    f"joint name {name!r} cannot be written to a BVH file "
                    "(empty, braces, line breaks or stray whitespace)"
                )
        if len(set(names)) != n:
            dup = next(name for name in names if names.count(name) > 1)
            raise BVHError(f"joint name {dup!r} appears {names.count(dup)} times; joint names must be unique")
        bad_parent = np.flatnonzero((parents < -1) | (parents >= np.arange(n)))
        if bad_parent.size:
            j = int(bad_parent[0])
            raise BVHError(
                f"joint {j} ({names[j]!r}) has parent {int(parents[j])}: a parent must precede its child "
                "(depth-first order) or be -1 for a root"
            )
        if parents[0] != -1:
            raise BVHError(f"the first joint {names[0]!r} must be a root (parent -1), got {int(parents[0])}")
        channels = tuple(tuple(str(c) for c in chans) for chans in self.channels)
        if len(channels) != n:
            raise BVHError(f"skeleton has {n} joints but channel lists for {len(channels)}")
        for name, chans in zip(names, channels, strict=True):
            unknown = [c for c in chans if c not in CHANNEL_NAMES]
            if unknown:
                raise BVHError(
                    f"joint {name!r} has unknown channel {unknown[0]!r}; known: {', '.join(CHANNEL_NAMES)}"
                )
            if len(set(chans)) != len(chans):
                raise BVHError(f"joint {name!r} lists a channel twice: {' '.join(chans)}")
        end_sites = tuple(self.end_sites)
        if len(end_sites) != n:
            raise BVHError(f"skeleton has {n} joints but end-site entries for {len(end_sites)}")
        checked_ends: list[np.ndarray | None] = []
        for name, end in zip(names, end_sites, strict=True):
            if end is None:
                checked_ends.append(None)
                continue
            end = np.array(end, dtype=np.float64)
            if end.shape != (3,) or not np.isfinite(end).all():
                raise BVHError(
                    f"joint {name!r} has an End Site offset {end.tolist()}, expected 3 finite numbers"
                )
            checked_ends.append(_readonly(end))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _readonly(parents))
        object.__setattr__(self, "offsets", _readonly(offsets))
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "end_sites", tuple(checked_ends))

    @property
    def n_joints(self) -> int:
        return len(self.names)

    @cached_property
    def n_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    @cached_property
    def channel_start(self) -> np.ndarray:
        """(J,) int64: the column of each joint's first channel in `Motion.values`."""
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        return _readonly(np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64))

    @cached_property
    def channel_labels(self) -> tuple[str, ...]:
        """(C,) "joint channel" labels, one per column of `Motion.values`, for messages and tables."""
        return tuple(
            f"{name} {c}" for name, chans in zip(self.names, self.channels, strict=True) for c in chans
        )

    @cached_property
    def rotation_orders(self) -> tuple[str, ...]:
        """Per joint, the rotation order as uppercase axes in the order its rotation channels appear ("ZXY").

        A joint with fewer than three rotation channels gets its missing axes appended in X, Y, Z order (they
        always hold 0 degrees, so the rotation is the same); a joint without rotation channels gets "XYZ".
        """
        orders = []
        for chans in self.channels:
            axes = "".join(c[0] for c in chans if c in ROTATION_CHANNELS)
            orders.append(axes + "".join(a for a in "XYZ" if a not in axes))
        return tuple(orders)

    def rotation_order(self, j: int) -> str:
        return self.rotation_orders[j]

    @cached_property
    def rotation_columns(self) -> np.ndarray:
        """(J, 3) int64: column of each joint's Euler angle in its own `rotation_order`, -1 if absent."""
        return _readonly(self._columns(ROTATION_CHANNELS, by_order=True))

    @cached_property
    def position_columns(self) -> np.ndarray:
        """(J, 3) int64: column of each joint's X, Y, Z position channel, -1 if absent."""
        return _readonly(self._columns(POSITION_CHANNELS, by_order=False))

    def _columns(self, kinds: tuple[str, ...], *, by_order: bool) -> np.ndarray:
        cols = np.full((self.n_joints, 3), -1, dtype=np.int64)
        for j, chans in enumerate(self.channels):
            start = int(self.channel_start[j])
            for k, c in enumerate(chans):
                if c in kinds:
                    slot = self.rotation_orders[j].index(c[0]) if by_order else _AXIS_INDEX[c[0]]
                    cols[j, slot] = start + k
        return cols

    def has_position(self, j: int) -> bool:
        return bool((self.position_columns[j] >= 0).any())

    def has_rotation(self, j: int) -> bool:
        return bool((self.rotation_columns[j] >= 0).any())

    @cached_property
    def roots(self) -> tuple[int, ...]:
        return tuple(int(j) for j in np.flatnonzero(self.parents == -1))

    @cached_property
    def _index(self) -> dict[str, int]:
        return {name: j for j, name in enumerate(self.names)}

    def joint_index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise BVHError(f"no joint named {name!r} in this skeleton of {self.n_joints} joints") from None

    @cached_property
    def end_site_parents(self) -> np.ndarray:
        """(E,) int64: the joints that carry an End Site, in joint order."""
        return _readonly(np.array([j for j, e in enumerate(self.end_sites) if e is not None], dtype=np.int64))

    def difference(self, other: Skeleton, *, offsets_atol: float = 1e-6) -> str | None:
        """The first way `other` differs from this skeleton (names, parents, channels, offsets), or None."""
        if self.names != other.names:
            if self.n_joints != other.n_joints:
                return f"{self.n_joints} joints vs {other.n_joints}"
            j = next(j for j, (a, b) in enumerate(zip(self.names, other.names, strict=True)) if a != b)
            return f"joint {j} is {self.names[j]!r} vs {other.names[j]!r}"
        if not np.array_equal(self.parents, other.parents):
            j = int(np.flatnonzero(self.parents != other.parents)[0])
            return f"joint {self.names[j]!r} has parent {int(self.parents[j])} vs {int(other.parents[j])}"
        for name, a, b in zip(self.names, self.channels, other.channels, strict=True):
            if a != b:
                return f"joint {name!r} has channels {' '.join(a)} vs {' '.join(b)}"
        gap = np.abs(self.offsets - other.offsets).max(axis=1)
        if (gap > offsets_atol).any():
            j = int(np.argmax(gap))
            return (
                f"joint {self.names[j]!r} has offset {self.offsets[j].tolist()} vs "
                f"{other.offsets[j].tolist()} (differs by {gap[j]:.3g} > {offsets_atol:g})"
            )
        return None


@dataclass(frozen=True, eq=False)
class Motion:
    """Frames of one skeleton: values (F, C) float64, columns in the skeleton's channel order, degrees and
    file units; frame k is at k * frame_time_s. `notes` records what was handled explicitly while reading.
    """

    skeleton: Skeleton
    frame_time_s: float
    values: np.ndarray
    source: str | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, Skeleton):
            raise BVHError(f"skeleton must be a Skeleton, got {type(self.skeleton).__name__}")
        frame_time_s = float(self.frame_time_s)
        if not math.isfinite(frame_time_s) or not 1.0 / _MAX_FPS <= frame_time_s:
            raise BVHError(
                f"frame_time_s must be a positive finite number of seconds, got {self.frame_time_s!r}"
            )
        values = self.values
        # An owned read-only float64 array cannot change under us; anything else is copied.
        owned = isinstance(values, np.ndarray) and values.base is None and not values.flags.writeable
        if not (owned and values.dtype == np.float64 and values.flags.c_contiguous):
            values = np.array(values, dtype=np.float64, order="C")
        c = self.skeleton.n_channels
        if values.ndim != 2 or values.shape[1] != c:
            raise BVHError(
                f"values has shape {values.shape}, expected (F, {c}) for this skeleton's {c} channels"
            )
        if values.shape[0] == 0:
            raise BVHError("a motion needs at least one frame, got 0")
        finite = np.isfinite(values)
        if not finite.all():
            f, k = (int(i[0]) for i in np.nonzero(~finite))
            raise BVHError(
                f"values has {int((~finite).sum())} non-finite entries, the first at frame {f} channel {k} "
                f"({self.skeleton.channel_labels[k]}): {values[f, k]}"
            )
        object.__setattr__(self, "frame_time_s", frame_time_s)
        object.__setattr__(self, "values", _readonly(values))
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))
        if self.source is not None:
            object.__setattr__(self, "source", str(self.source))

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame: (n_frames - 1) * frame_time_s."""
        return (self.n_frames - 1) * self.frame_time_s

    def rotations_deg(self) -> np.ndarray:
        """(F, J, 3): each joint's Euler angles in degrees, in its own `rotation_order`; 0 where absent."""
        cols = self.skeleton.rotation_columns
        padded = np.concatenate([self.values, np.zeros((self.n_frames, 1))], axis=1)  # column -1 reads 0
        return padded[:, cols]

    def positions(self) -> np.ndarray:
        """(F, J, 3): each joint's translation from its parent: position channels where the joint has them
        (missing axes from the offset), else the offset."""
        cols = self.skeleton.position_columns
        gathered = self.values[:, np.maximum(cols, 0)]  # (F, J, 3)
        return np.where(cols >= 0, gathered, self.skeleton.offsets)

    def with_values(
        self, values: np.ndarray, *, frame_time_s: float | None = None, note: str | None = None
    ) -> Motion:
        """A new Motion on the same skeleton with `values` (F', C); source is kept, a note may be appended."""
        notes = self.notes + ((note,) if note else ())
        ft = self.frame_time_s if frame_time_s is None else frame_time_s
        return Motion(self.skeleton, ft, values, source=self.source, notes=notes)

    def with_rotations(
        self,
        euler_deg: np.ndarray,
        *,
        frame_time_s: float | None = None,
        root_positions: np.ndarray | None = None,
    ) -> Motion:
        """A new Motion with F' frames of rotations `euler_deg` (F', J, 3), each joint in its own order.

        The first root's position channels come from `root_positions` (F', 3) if given, else from this
        motion's first frame; every other channel (non-root positions) repeats this motion's first frame.
        Angles for axes a joint has no channel for must be 0 (they cannot be written).
        """
        sk = self.skeleton
        euler = np.asarray(euler_deg, dtype=np.float64)
        if euler.ndim != 3 or euler.shape[1:] != (sk.n_joints, 3) or euler.shape[0] == 0:
            raise BVHError(f"euler_deg has shape {euler.shape}, expected (F, {sk.n_joints}, 3) with F >= 1")
        n = euler.shape[0]
        values = np.repeat(self.values[:1], n, axis=0)
        cols = sk.rotation_columns
        present = cols >= 0
        unwritable = np.abs(np.where(present, 0.0, euler)).max(axis=0)  # (J, 3)
        if (unwritable > 1e-6).any():
            j, a = (int(i[0]) for i in np.nonzero(unwritable > 1e-6))
            raise BVHError(
                f"euler_deg gives joint {sk.names[j]!r} {unwritable[j, a]:.3g} degrees about "
                f"{sk.rotation_orders[j][a]}, but the joint has no {sk.rotation_orders[j][a]}rotation channel"
            )
        values[:, cols[present]] = euler[:, present]
        if root_positions is not None:
            root = sk.roots[0]
            pos = np.asarray(root_positions, dtype=np.float64)
            if pos.shape != (n, 3):
                raise BVHError(f"root_positions has shape {pos.shape}, expected ({n}, 3) to match euler_deg")
            pcols = sk.position_columns[root]
            if not (pcols >= 0).any():
                raise BVHError(
                    f"root_positions given but the root {sk.names[root]!r} has no position channels"
                )
            values[:, pcols[pcols >= 0]] = pos[:, pcols >= 0]
        return self.with_values(values, frame_time_s=frame_time_s)

    def slice_frames(self, start: int, stop: int) -> Motion:
        """Frames start..stop-1 as a new Motion (0 <= start < stop <= n_frames; no clipping)."""
        if not (0 <= start < stop <= self.n_frames):
            raise BVHError(
                f"slice_frames({start}, {stop}) is outside 0 <= start < stop <= {self.n_frames} frames"
                + (f" of {self.source}" if self.source else "")
            )
        return self.with_values(self.values[start:stop])


# ---------------------------------------------------------------------------------------------------- reading

_TOKEN = re.compile(r"[{}]|[^\s{}]+")


class _Tokens:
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
class _JointDraft:
    name: str
    parent: int
    line: int
    offset: np.ndarray | None = None
    channels: tuple[str, ...] | None = None
    end_site: np.ndarray | None = None


def _parse_hierarchy(tokens: _Tokens) -> list[_JointDraft]:
    first = tokens.peek()
    if first is None or first[0] != "HIERARCHY":
        line = first[1] if first else 1
        raise tokens.error(
            line, f"a BVH file starts with HIERARCHY, found {first[0] if first else 'nothing'!r}"
        )
    tokens.pos += 1
    joints: list[_JointDraft] = []
    while (item := tokens.peek()) is not None:
        if item[0] != "ROOT":
            raise tokens.error(item[1], f"expected ROOT or MOTION, found {item[0]!r}")
        tokens.pos += 1
        _parse_joint(tokens, joints, parent=-1, line=item[1])
    if not joints:
        raise tokens.error(tokens.last_line, "the hierarchy has no ROOT joint")
    return joints


def _parse_joint(tokens: _Tokens, joints: list[_JointDraft], *, parent: int, line: int) -> None:
    name_parts = tokens.rest_of_line(line)
    if not name_parts:
        raise tokens.error(line, "joint without a name")
    joint = _JointDraft(" ".join(name_parts), parent, line)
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


def _check_complete(tokens: _Tokens, joint: _JointDraft) -> None:
    if joint.offset is None:
        raise tokens.error(joint.line, f"joint {joint.name!r} has no OFFSET")
    if joint.channels is None:
        raise tokens.error(joint.line, f"joint {joint.name!r} has no CHANNELS line")


def _parse_channels(tokens: _Tokens, joint: str, line: int) -> tuple[str, ...]:
    count_token, cline = tokens.next(f"the channel count of {joint!r}")
    if not count_token.isdigit():
        raise tokens.error(cline, f"CHANNELS of {joint!r}: {count_token!r} is not a channel count")
    count = int(count_token)
    if count > 6:
        raise tokens.error(cline, f"CHANNELS of {joint!r} declares {count} channels; a joint has at most 6")
    names = []
    for k in range(count):
        item = tokens.peek()
        name = _CANONICAL_CHANNEL.get(item[0].lower()) if item else None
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


_MOTION_LINE = re.compile(rb"^[ \t]*MOTION[ \t]*\r?$", re.MULTILINE)
_FRAMES = re.compile(r"\s*Frames\s*:\s*(\S*)\s*")
_FRAME_TIME = re.compile(r"\s*Frame\s+Time\s*:\s*(\S*)\s*", re.IGNORECASE)
# The hierarchy and the MOTION header lines are looked for in this much of the file first.
_HEAD_BYTES = 1 << 20
# Bodies at least this large go through pandas' C tokenizer first (about 2x numpy's text parsers); smaller
# ones, and any body the fast path does not accept in full, go line by line with exact error locations.
_FAST_PATH_MIN_BYTES = 256 * 1024


def _nominal_frame_time(token: str, frame_time_s: float) -> float:
    """1/fps for the simple rate a written frame time stands for (see _FRAME_TIME_SNAP_RTOL), else as read.

    Integer and NTSC (n/1.001) rates may differ from the text within its written precision; a rate with 1-3
    decimals (23.976) only where the text is that rate to 1e-9, so `0.03` stays 33.33... fps.
    """
    m = re.fullmatch(r"\+?\d*(?:\.(\d*))?", token)
    if m is None:  # scientific notation: no written precision to reason about
        return frame_time_s
    half_unit = 0.5 * 10.0 ** -len(m.group(1) or "") * (1 + 1e-9)
    fps_raw = 1.0 / frame_time_s
    loose = min(half_unit, _FRAME_TIME_SNAP_RTOL * frame_time_s)
    strict = min(half_unit, 1e-9 * frame_time_s)
    candidates = [(round(fps_raw), loose), (round(fps_raw * 1.001) / 1.001, loose)]
    candidates += [(round(fps_raw, d), strict) for d in (1, 2, 3)]
    for fps, tolerance in candidates:
        if fps > 0 and abs(1.0 / fps - frame_time_s) <= tolerance:
            return 1.0 / fps
    return frame_time_s


def _decode(data: bytes, where: str, first_line: int) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = first_line + data.count(b"\n", 0, exc.start)
        raise BVHError(
            f"{where}:{line}: byte {exc.start} of this part is not UTF-8 text ({exc.reason})"
        ) from None


def _header_line(
    raw: bytes, pos: int, line_no: int, pattern: re.Pattern[str], what: str, where: str, complete: bool
) -> tuple[str, int, int]:
    """The value in the first non-blank line from byte `pos` (line `line_no`), which must match `pattern`.

    Returns (value, its line number, byte position after that line)."""
    while True:
        if pos >= len(raw):
            raise BVHError(f"{where}:{line_no}: file ends before the {what!r} line of the MOTION section")
        end = raw.find(b"\n", pos)
        if end < 0 and not complete:
            raise BVHError(f"{where}:{line_no}: the {what!r} line is cut off by the end of the bytes read")
        end = len(raw) if end < 0 else end
        line = _decode(raw[pos:end], where, line_no)
        if line.strip():
            m = pattern.fullmatch(line)
            if m is None:
                raise BVHError(f"{where}:{line_no}: expected {what!r} after MOTION, found {line.strip()!r}")
            return m.group(1), line_no, end + 1
        pos, line_no = end + 1, line_no + 1


def _parse_frames_fast(body: bytes | BinaryIO, n_channels: int) -> np.ndarray | None:
    """(F, C) values if every non-blank line is exactly C single-space-separated finite numbers, else None.

    `body` is the bytes after the "Frame Time:" line, or a file positioned there (pandas then reads the file
    itself, sparing a copy of it in Python).

    pandas parses floats exactly (correctly rounded, as float() does); any irregularity (tabs, runs of
    spaces, a short or long row, a non-number) makes it fail and the caller falls back to `_parse_frames`.
    """
    import csv
    import io

    import pandas as pd

    def attempt(data: bytes | BinaryIO) -> np.ndarray | None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # No dtype or names: pandas' own number inference is its fastest path; the checks below
                # then reject anything that did not come out as numbers in exactly C columns.
                frame = pd.read_csv(
                    io.BytesIO(data) if isinstance(data, bytes) else data, sep=" ", header=None,
                    engine="c", na_filter=False, quoting=csv.QUOTE_NONE, skip_blank_lines=True,
                )  # fmt: skip
        except ValueError:  # pandas' ParserError and EmptyDataError are ValueErrors
            return None
        if frame.shape[1] != n_channels or any(dtype.kind not in "fi" for dtype in frame.dtypes):
            return None
        values = np.ascontiguousarray(frame.to_numpy(dtype=np.float64))  # pandas gives column-major
        return values if np.isfinite(values).all() else None

    start = None if isinstance(body, bytes) else body.tell()
    values = attempt(body)
    if values is None and start is not None:
        body.seek(start)
        body = body.read()
    if values is None:
        first = re.search(rb"\S[^\n]*", body)
        # Many exporters end every row with a space: strip the rows once and try again.
        if first is not None and first.group().rstrip(b"\r") != first.group().strip():
            values = attempt(b"\n".join(line.strip() for line in body.split(b"\n")))
    return values


def _parse_frames(body: str, first_line: int, n_channels: int, where: str) -> np.ndarray:
    """(F, C) values of the non-blank lines of `body` (line `first_line` on), exactly C numbers per line."""
    lines = body.split("\n")
    rows = [i for i, line in enumerate(lines) if line.strip()]
    values = np.empty((len(rows), n_channels))
    for r, i in enumerate(rows):
        try:
            row = np.fromstring(lines[i], sep=" ")
        except ValueError:
            tokens = lines[i].split()
            k = next(k for k, t in enumerate(tokens) if not _is_float(t))
            raise BVHError(
                f"{where}:{first_line + i}: frame {r} value {k + 1} is {tokens[k]!r}, not a number"
            ) from None
        if row.size != n_channels:
            raise BVHError(
                f"{where}:{first_line + i}: frame {r} has {row.size} values, "
                f"the header declares {n_channels} channels"
            )
        values[r] = row
    finite = np.isfinite(values)
    if not finite.all():
        r, k = (int(i[0]) for i in np.nonzero(~finite))
        raise BVHError(
            f"{where}:{first_line + rows[r]}: frame {r} value {k + 1} is {values[r, k]}, not a finite number"
        )
    return values


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _parse_header(
    raw: bytes, where: str, *, complete: bool
) -> tuple[Skeleton, int, int, str, int, float, int]:
    """The hierarchy and the two MOTION header lines of a file's bytes (LF or CRLF line ends); `raw` may be
    the file's start only (complete=False), then a header line must end with a line break to count.

    Returns (skeleton, declared frames, its line, frame time text, its line, frame time, byte offset of the
    first frame line)."""
    motion = _MOTION_LINE.search(raw)
    if motion is None:
        last_line = raw.count(b"\n") + 1
        raise BVHError(
            f"{where}:{last_line}: no MOTION line: the file has a hierarchy only or is not a BVH file"
        )
    header_lines = _decode(raw[: motion.start()], where, 1).replace("\r", "").split("\n")
    motion_line = len(header_lines)
    drafts = _parse_hierarchy(_Tokens(header_lines, where))
    skeleton = Skeleton(
        names=tuple(d.name for d in drafts),
        parents=np.array([d.parent for d in drafts], dtype=np.int64),
        offsets=np.stack([d.offset for d in drafts]),
        channels=tuple(d.channels for d in drafts),
        end_sites=tuple(d.end_site for d in drafts),
    )
    if skeleton.n_channels == 0:
        raise BVHError(f"{where}:{drafts[0].line}: the hierarchy declares no channels at all")
    frames_token, frames_line, pos = _header_line(
        raw, motion.end() + 1, motion_line + 1, _FRAMES, "Frames:", where, complete
    )
    if not frames_token.isdigit():
        raise BVHError(
            f"{where}:{frames_line}: 'Frames:' needs a whole number of frames, found {frames_token!r}"
        )
    time_token, time_line, pos = _header_line(
        raw, pos, frames_line + 1, _FRAME_TIME, "Frame Time:", where, complete
    )
    try:
        frame_time_s = float(time_token)
    except ValueError:
        raise BVHError(f"{where}:{time_line}: Frame Time {time_token!r} is not a number") from None
    if not math.isfinite(frame_time_s) or frame_time_s <= 0 or frame_time_s < 1.0 / _MAX_FPS:
        raise BVHError(
            f"{where}:{time_line}: Frame Time must be a positive number of seconds "
            f"(at most {_MAX_FPS:g} fps), found {time_token!r}"
        )
    return skeleton, int(frames_token), frames_line, time_token, time_line, frame_time_s, pos


def read_bvh(path: str | os.PathLike[str], *, frame_count: Literal["warn", "error"] = "warn") -> Motion:
    """Read a BVH file into a Motion (values in file units and degrees).

    Accepts CRLF/LF/CR/mixed line ends, tabs, blank lines, any per-joint channel order, position channels on
    any joint, names with spaces or ':'. A header frame count that disagrees with the rows: "warn" uses the
    rows present, records a note naming both numbers and emits a BVHWarning; "error" raises BVHError. A frame
    time written to a few decimals that stands for a simple rate (`.0083333`) is taken as exactly 1/fps, with
    a note. Anything malformed raises BVHError("path:line: what, with the numbers").
    """
    if frame_count not in ("warn", "error"):
        raise BVHError(f"frame_count must be 'warn' or 'error', got {frame_count!r}")
    where = str(path)
    try:
        with open(path, "rb") as f:
            return _read_open_bvh(f, where, frame_count)
    except OSError as exc:
        raise BVHError(f"{where}: cannot read: {exc.strerror or exc}") from exc


def _has_lone_cr(data: bytes) -> bool:
    return b"\r" in data and data.count(b"\r") != data.count(b"\r\n")


def _read_open_bvh(f: BinaryIO, where: str, frame_count: str) -> Motion:
    raw = f.read(_HEAD_BYTES)
    whole = len(raw) < _HEAD_BYTES
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    raw = raw[bom:]
    header = None
    if not whole and not _has_lone_cr(raw):
        try:
            header = _parse_header(raw, where, complete=False)
        except BVHError:
            header = None  # perhaps only cut off by the head's end: decided on the whole file below
    if header is None:
        if not whole:
            raw += f.read()
            whole = True
        if _has_lone_cr(raw):
            # Lone CRs (old Mac line ends) would hide line breaks from the byte-level searches.
            raw = raw.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        header = _parse_header(raw, where, complete=True)
    skeleton, declared, frames_line, time_token, time_line, frame_time_s, pos = header

    values = None
    if not whole:  # a large file: pandas reads the frames from the file itself
        f.seek(bom + pos)
        values = _parse_frames_fast(f, skeleton.n_channels)
    if values is None:
        body = raw[pos:]
        if not whole:
            f.seek(bom + len(raw))
            body += f.read()
        elif len(body) >= _FAST_PATH_MIN_BYTES:
            values = _parse_frames_fast(body, skeleton.n_channels)
        if values is None:
            text = _decode(body, where, time_line + 1).replace("\r\n", "\n").replace("\r", "\n")
            values = _parse_frames(text, time_line + 1, skeleton.n_channels, where)
    notes: list[str] = []
    if values.shape[0] != declared:
        message = (
            f"{where}:{frames_line}: header declares {declared} frames, the file has {values.shape[0]} rows"
        )
        if frame_count == "error" or values.shape[0] == 0:
            raise BVHError(message)
        note = f"{message}; using the {values.shape[0]} rows present"
        notes.append(note)
        warnings.warn(note, BVHWarning, stacklevel=3)
    nominal = _nominal_frame_time(time_token, frame_time_s)
    if nominal != frame_time_s:
        notes.append(
            f"{where}:{time_line}: Frame Time {time_token} taken as 1/{1.0 / nominal:.6g} s "
            f"= {nominal!r} s (within the written precision)"
        )
    return Motion(skeleton, nominal, _readonly(values), source=where, notes=tuple(notes))


# ---------------------------------------------------------------------------------------------------- writing


def _num(x: float) -> str:
    """Shortest exact decimal, no exponent (some readers reject '1e-05')."""
    return np.format_float_positional(float(x), trim="-")


def write_bvh(motion: Motion, path: str | os.PathLike[str], *, precision: int = 6) -> None:
    """Write `motion` as a BVH file (LF line ends, tab indents); values with `precision` decimals, offsets and
    frame time exactly. The file is written beside its destination and moved into place when complete."""
    if not isinstance(precision, int) or not 0 <= precision <= 17:
        raise BVHError(f"precision must be an int from 0 to 17 decimals, got {precision!r}")
    sk = motion.skeleton
    children: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j, p in enumerate(sk.parents):
        if p >= 0:
            children[int(p)].append(j)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        out.append(f"{pad}{'ROOT' if sk.parents[j] < 0 else 'JOINT'} {sk.names[j]}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET {' '.join(_num(v) for v in sk.offsets[j])}")
        out.append(f"{pad}\tCHANNELS {len(sk.channels[j])}{''.join(' ' + c for c in sk.channels[j])}")
        for child in children[j]:
            emit(child, depth + 1)
        end = sk.end_sites[j]
        if end is not None:
            out.extend(
                [
                    f"{pad}\tEnd Site",
                    pad + "\t{",
                    f"{pad}\t\tOFFSET {' '.join(_num(v) for v in end)}",
                    pad + "\t}",
                ]
            )
        out.append(pad + "}")

    for root in sk.roots:
        emit(root, 0)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {_num(motion.frame_time_s)}"]
    row_format = " ".join([f"%.{precision}f"] * sk.n_channels)
    # One C-level formatting pass over all frames: far faster than a Python loop per row.
    body = "\n".join([row_format] * motion.n_frames) % tuple(motion.values.ravel().tolist())
    target = Path(path)
    partial = target.with_name(target.name + ".partial")
    try:
        with open(partial, "w", encoding="utf-8", newline="\n") as f:
            f.write("\n".join(out))
            f.write("\n")
            f.write(body)
            f.write("\n")
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise BVHError(f"{target}: cannot write: {exc.strerror or exc}") from exc
