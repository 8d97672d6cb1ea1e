"""Reading BVH files: the header (see hierarchy.py) and the MOTION section's frames into a Motion.

First stage of the data flow: dataset loading, evaluation and the stimulus checks read every motion here.
Large bodies go through pandas' C tokenizer; anything irregular falls back to a line parser with file:line
errors.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import warnings
from typing import BinaryIO, Literal

import numpy as np

from generator.bvh.hierarchy import Tokens, parse_hierarchy
from generator.bvh.motion import MAX_FPS, Motion
from generator.bvh.skeleton import BVHError, Skeleton, readonly

# A frame time written to d decimals is taken as 1/fps for a simple rate (integer, NTSC x/1.001, or up to 3
# decimals) only when 1/fps rounds to the written text AND lies this close, relatively: `.0083333` is 1/120 s.
_FRAME_TIME_SNAP_RTOL = 1e-4


class BVHWarning(UserWarning):
    """Something in a BVH file that was handled explicitly (also recorded in `Motion.notes`)."""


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
    # pandas is imported here: it takes a while to import and only large bodies use it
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
    drafts = parse_hierarchy(Tokens(header_lines, where))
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
    if not math.isfinite(frame_time_s) or frame_time_s <= 0 or frame_time_s < 1.0 / MAX_FPS:
        raise BVHError(
            f"{where}:{time_line}: Frame Time must be a positive number of seconds "
            f"(at most {MAX_FPS:g} fps), found {time_token!r}"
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
    return Motion(skeleton, nominal, readonly(values), source=where, notes=tuple(notes))
