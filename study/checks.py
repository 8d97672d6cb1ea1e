"""The spoken checks of a stimulus folder (checks.json, contracts/checks.py; written by `python -m generator
spoken-checks`): read, hash-verified and matched to the study definition by load-stimuli (study/manifest.py),
stored with the study; at run time, the clip of an in-trial attention check and the sound check's spoken
number, built per participant on the server from the digit clips (the number never reaches the page as text).
"""

from __future__ import annotations

import io
import json
import secrets
import wave
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contracts import CHECKS_NAME, checks_problems, digit_id
from study.definition import StudyDefinition
from study.files import sha256_file

NUMBER_LEAD_S = 0.5  # silence before the first digit, so that a starting audio device clips nothing
NUMBER_GAP_S = 0.45  # between digits: each is heard on its own


@dataclass(frozen=True)
class Clip:
    """One spoken clip of checks.json: 16-bit mono PCM WAV at `path` under the stimulus folder."""

    id: str
    language: str
    kind: str  # "instruction", "rating" or "digit"
    answer: int | None
    path: str
    sr: int
    n_samples: int
    duration_s: float


@dataclass(frozen=True)
class CheckClips:
    """The clips of a loaded study by (id, language)."""

    clips: dict[tuple[str, str], Clip]

    def clip(self, clip_id: str, language: str) -> Clip:
        return self.clips[clip_id, language]

    def digits(self, language: str) -> list[Clip]:
        """digit-0 ... digit-9 in `language`, in order."""
        return [self.clips[digit_id(d), language] for d in range(10)]


def clips_from_json(document: dict[str, Any]) -> CheckClips:
    """The clips of a checks.json document already checked against the contract."""
    return CheckClips(
        {
            (c["id"], c["language"]): Clip(
                id=c["id"],
                language=c["language"],
                kind=c["kind"],
                answer=c["answer"],
                path=c["path"],
                sr=c["sr"],
                n_samples=c["n_samples"],
                duration_s=float(c["duration_s"]),
            )
            for c in document["clips"]
        }
    )


def _wav_problems(path: Path, where: str, clip: dict[str, Any]) -> list[str]:
    try:
        with wave.open(str(path), "rb") as w:
            shape = (w.getnchannels(), w.getsampwidth(), w.getframerate(), w.getnframes())
    except (wave.Error, EOFError) as exc:
        return [f"{where}.path: {clip['path']} is not a PCM WAV file ({exc})"]
    channels, width, sr, n = shape
    if channels != 1 or width != 2:
        return [
            f"{where}.path: {clip['path']} has {channels} channel(s) of {8 * width} bits, expected 1 x 16"
        ]
    if (sr, n) != (clip["sr"], clip["n_samples"]):
        return [
            f"{where}.path: {clip['path']} holds {n} samples at {sr} Hz, checks.json says "
            f"{clip['n_samples']} at {clip['sr']} Hz"
        ]
    return []


def _definition_problems(document: dict[str, Any], definition: StudyDefinition, src: str) -> list[str]:
    """The clips the definition needs, per language: the ten digits, each in-trial check's instruction and
    each check slot's rating clip, asking for the check's answer."""
    by_key = {(c["id"], c["language"]): c for c in document["clips"]}
    problems = []
    for lang in definition.languages:
        missing = [digit_id(d) for d in range(10) if (digit_id(d), lang) not in by_key]
        if missing:
            problems.append(
                f"{src}: clips: the sound check needs the ten digits in {lang!r}; missing {missing}"
            )
    for i, check in enumerate(definition.attention_checks):
        if check.kind == "page":
            continue
        # an in-trial check's voice asks for one answer to every question; a slot's, for one slider value
        kind = "instruction" if check.kind == "trial" else "rating"
        for lang in definition.languages:
            clip = by_key.get((check.clip, lang))
            where = f"{definition.source}: attention_checks[{i}]"
            if clip is None or clip["kind"] != kind:
                problems.append(f"{where}.clip: {src} has no {kind} clip {check.clip!r} in {lang!r}")
            elif clip["answer"] is not None and clip["answer"] != check.answer:
                problems.append(
                    f"{where}.answer: {check.answer}, but clip {check.clip!r} in {lang!r} asks for "
                    f"{clip['answer']} ({clip['text']!r})"
                )
    return problems


def read_checks(folder: Path, definition: StudyDefinition) -> tuple[dict[str, Any] | None, list[str]]:
    """checks.json of a stimulus folder, checked against the contract, the definition and every file's sha256
    and WAV header; returns (the document, []) or (None, one line per problem naming the file and field)."""
    path = folder / CHECKS_NAME
    src = str(path)
    if not path.is_file():
        needs = ["the sound check's spoken digits"]
        if definition.trial_checks:
            needs.append(f"the in-trial checks' clips {[c.clip for c in definition.trial_checks]}")
        if definition.slot_checks:
            needs.append(f"the check slots' clips {[c.clip for c in definition.slot_checks]}")
        return None, [
            f"{src}: no such file: the study definition needs {' and '.join(needs)}; write them with "
            f"`python -m generator spoken-checks -o {folder}`"
        ]
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        return None, [f"{src}:{exc.lineno}: not valid JSON ({exc.msg})"]
    except (OSError, UnicodeDecodeError) as exc:
        return None, [f"{src}: cannot be read ({exc})"]
    problems = checks_problems(document, source=src)
    if problems:
        return None, problems
    problems = _definition_problems(document, definition, src)
    for i, clip in enumerate(document["clips"]):
        where = f"{src}: clips[{i}]"
        file = folder / clip["path"]
        if not file.is_file():
            problems.append(f"{where}.path: file {file} does not exist")
            continue
        digest = sha256_file(file)
        if digest != clip["sha256"]:
            problems.append(
                f"{where}.sha256: {clip['path']} has sha256 {digest}, checks.json says {clip['sha256']}"
            )
            continue
        problems += _wav_problems(file, where, clip)
    return (None if problems else document), problems


def draw_number(n_digits: int) -> str:
    """A sound-check number: `n_digits` digits, the first not 0 (so it reads as a number), from the OS's
    random source: 900 possibilities at 3 digits."""
    return str(1 + secrets.randbelow(9)) + "".join(str(secrets.randbelow(10)) for _ in range(n_digits - 1))


def _pcm(path: Path) -> np.ndarray:
    with wave.open(str(path), "rb") as w:
        return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")


def number_wav(folder: Path, clips: CheckClips, language: str, number: str) -> bytes:
    """The spoken `number`, digit by digit in `language`, as one 16-bit mono WAV (the digits' sample rate)."""
    digits = clips.digits(language)
    sr = digits[0].sr
    gap = np.zeros(round(NUMBER_GAP_S * sr), dtype="<i2")
    parts = [np.zeros(round(NUMBER_LEAD_S * sr), dtype="<i2")]
    for ch in number:
        parts += [_pcm(folder / digits[int(ch)].path), gap]
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(np.concatenate(parts).tobytes())
    return buf.getvalue()
