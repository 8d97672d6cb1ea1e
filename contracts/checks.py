"""The spoken-checks contract (checks.json beside manifest.json; docs/study.md): checks.schema.json plus the
rules across fields. Written by `python -m generator spoken-checks`, read by the study's load-stimuli; no file
access here (the study re-verifies every file's sha256 itself).
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from contracts.manifest import DURATION_ATOL_S
from contracts.validation import ContractError, got, schema_problems

SCHEMA_FILE = "checks.schema.json"
CHECKS_NAME = "checks.json"
CHECKS_SCHEMA_VERSION = 1
DIGITS = tuple(range(10))
DIGIT_PREFIX = "digit-"
# a rating clip asks for one value of a slider page's 0-100 scale (HEMVIP-style checks): rate-0 ... rate-100
RATING_PREFIX = "rate-"
RATING_VALUES = range(0, 101)
RESERVED_PREFIXES = {DIGIT_PREFIX: "digit", RATING_PREFIX: "rating"}


def digit_id(digit: int) -> str:
    """The clip id of a spoken digit: digit-0 ... digit-9."""
    return f"{DIGIT_PREFIX}{digit}"


def rating_id(value: int) -> str:
    """The clip id of a rating check asking for `value` on the 0-100 slider: rate-0 ... rate-100."""
    return f"{RATING_PREFIX}{value}"


def checks_problems(document: object, *, source: str = CHECKS_NAME) -> list[str]:
    """Every way a parsed checks.json breaks the contract, one line each naming `source` and the field; []
    when it is well-formed. An unknown schema_version is the only problem reported."""
    if not isinstance(document, dict):
        return [f"{source}: <top>: checks.json must be a JSON object, got {got(document)}"]
    version = document.get("schema_version")
    if "schema_version" in document and (isinstance(version, bool) or version != CHECKS_SCHEMA_VERSION):
        return [f"{source}: schema_version: this app reads version {CHECKS_SCHEMA_VERSION}, got {version!r}"]
    return schema_problems(document, SCHEMA_FILE, source=source) + _cross_field_problems(document, source)


def check_checks(document: object, *, source: str = CHECKS_NAME) -> dict[str, Any]:
    """The document itself when it is well-formed; else ContractError with every problem."""
    problems = checks_problems(document, source=source)
    if problems:
        raise ContractError(problems)
    return document  # type: ignore[return-value]  # a dict: checks_problems checked it


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _cross_field_problems(document: dict[str, Any], source: str) -> list[str]:
    clips = document.get("clips")
    entries = [(i, c) for i, c in enumerate(clips) if isinstance(c, dict)] if isinstance(clips, list) else []
    problems: list[str] = []
    seen: dict[tuple[str, str], int] = {}
    digit_rates: dict[str, dict[int, int]] = {}  # language -> digit -> sr
    for i, clip in entries:
        where = f"{source}: clips[{i}]"
        clip_id, language, kind = clip.get("id"), clip.get("language"), clip.get("kind")
        if isinstance(clip_id, str) and isinstance(language, str):
            if (clip_id, language) in seen:
                problems.append(
                    f"{where}: a second clip {clip_id!r} in {language!r} "
                    f"(the first is clips[{seen[clip_id, language]}])"
                )
            seen.setdefault((clip_id, language), i)
        answer, sr, n_samples = _int(clip.get("answer")), _int(clip.get("sr")), _int(clip.get("n_samples"))
        if kind == "digit" and isinstance(clip_id, str):
            if answer is None or answer not in DIGITS or clip_id != digit_id(answer):
                problems.append(
                    f"{where}: a digit clip has id digit-D and answer D (0..9), got id {clip_id!r} and "
                    f"answer {clip.get('answer')!r}"
                )
            elif isinstance(language, str) and sr:
                digit_rates.setdefault(language, {})[answer] = sr
        if (
            kind == "rating"
            and isinstance(clip_id, str)
            and (answer is None or answer not in RATING_VALUES or clip_id != rating_id(answer))
        ):
            problems.append(
                f"{where}: a rating clip has id rate-N and answer N "
                f"({RATING_VALUES.start}..{RATING_VALUES.stop - 1}), got id {clip_id!r} and answer "
                f"{clip.get('answer')!r}"
            )
        if kind == "instruction" and isinstance(clip_id, str):
            for prefix, owner in RESERVED_PREFIXES.items():
                if clip_id.startswith(prefix):
                    problems.append(
                        f"{where}.id: {clip_id!r}: ids starting with {prefix!r} are the {owner} clips'"
                    )
        duration_s = clip.get("duration_s")
        if (
            isinstance(duration_s, int | float)
            and sr
            and n_samples
            and abs(duration_s - n_samples / sr) > (DURATION_ATOL_S)
        ):
            problems.append(
                f"{where}.duration_s: is {duration_s}, but n_samples / sr = {n_samples} / {sr} = "
                f"{n_samples / sr:.4f}"
            )
    for language, rates in sorted(digit_rates.items()):
        missing = [d for d in DIGITS if d not in rates]
        if missing:
            problems.append(
                f"{source}: clips: the digits in {language!r} lack {[digit_id(d) for d in missing]}"
            )
        if len(set(rates.values())) > 1:
            problems.append(
                f"{source}: clips: the digit clips in {language!r} have different sample rates "
                f"{sorted(set(rates.values()))}; the sound check joins them into one clip"
            )
    paths = [c.get("path") for _, c in entries if isinstance(c.get("path"), str)]
    twice = sorted(p for p, n in Counter(paths).items() if n > 1)
    if twice:
        problems.append(f"{source}: files listed more than once: {twice[:5]}")
    return problems
