"""`python -m generator spoken-checks -o FOLDER`: the spoken clips of the study's checks, written into a
stimulus folder with their checks.json (contracts/checks.py), which the study's load-stimuli hash-verifies:
per language, the ten digits the sound check's number is built from, for each instructed answer N a clip
asking "for this clip, please answer N to every question" (the in-trial attention checks of the 1-7 items),
and for each slider value N a clip asking "please rate this one N" (HEMVIP-style checks of a slider page).
Synthesised offline with espeak-ng, or taken from the researcher's own recordings (--clip). Every clip is
16-bit mono PCM WAV at one loudness (generator/loudness.py).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import soundfile as sf

from contracts import CHECKS_NAME, CHECKS_SCHEMA_VERSION, RATING_PREFIX, check_checks, digit_id, rating_id
from contracts.validation import ContractError
from generator import __version__
from generator.errors import InputError
from generator.files import atomic_path, sha256_file, write_text_atomic
from generator.loudness import normalise_loudness

LANGUAGES = ("ja", "en")
VOICES = {"ja": "ja", "en": "en-us"}  # espeak-ng voices
SCALE = range(1, 8)  # the paper's rating scale (study/definition.py SCALE_MIN..SCALE_MAX)
SLIDER = range(0, 101)  # a slider page's scale (HEMVIP, docs/study.md), which a rating clip asks a value of
# What the clips say. espeak-ng 1.51 reads Japanese kana but names each kanji as a "Chinese letter", so the
# Japanese texts are in kana. (espeak-ng's -q would also silence the -w file: it is not used.)
INSTRUCTION_TEXT = {
    "en": "For this clip, please answer {n} to every question.",
    "ja": "このクリップでは、すべてのしつもんに、{n}とこたえてください。",
}
NUMBER_WORDS = {
    "en": ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"),
    "ja": ("ぜろ", "いち", "に", "さん", "よん", "ご", "ろく", "なな", "はち", "きゅう"),
}
RATING_TEXT = {
    "en": "Attention check. Please rate this one {n}.",
    "ja": "ちゅういかくにんです。これは、{n}、とひょうかしてください。",
}
_EN_TEENS = ("ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen",
             "nineteen")  # fmt: skip
_EN_TENS = ("", "", "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety")
CHECKS_FOLDER = "checks"
ESPEAK_TIMEOUT_S = 60


def number_words(n: int, language: str) -> str:
    """0..100 as words, English or Japanese in kana (espeak-ng reads kana, not kanji): 48 -> "forty-eight",
    "よんじゅうはち"."""
    if not 0 <= n <= 100:
        raise ValueError(f"number_words covers 0..100, got {n}")
    if n < 10:
        return NUMBER_WORDS[language][n]
    tens, ones = divmod(n, 10)
    if language == "ja":
        if n == 100:
            return "ひゃく"
        lead = "" if tens == 1 else NUMBER_WORDS["ja"][tens]
        return f"{lead}じゅう{NUMBER_WORDS['ja'][ones] if ones else ''}"
    if n == 100:
        return "one hundred"
    if tens == 1:
        return _EN_TEENS[ones]
    return _EN_TENS[tens] + (f"-{NUMBER_WORDS['en'][ones]}" if ones else "")


class SpokenChecksError(InputError):
    """A clip that cannot be made: espeak-ng missing or failing, a bad --clip, silent audio."""


@dataclass(frozen=True)
class SpokenChecksConfig:
    """Which clips, and the loudness settings of generator/loudness.py (the stimuli's defaults)."""

    languages: tuple[str, ...] = LANGUAGES
    answers: tuple[int, ...] = (2, 6)
    # slider values the rating clips ask for: away from the five bands' edges (20, 40, ...), one per band
    ratings: tuple[int, ...] = (23, 48, 81)
    speed_wpm: int = 140  # espeak-ng's words per minute: slower than its 175 default, for clarity
    target_dbfs: float = -20.0
    peak_ceiling_dbfs: float = -1.0
    silence_gate_db: float = 40.0
    silence_floor_dbfs: float = -70.0
    loudness_frame_s: float = 0.05

    def __post_init__(self) -> None:
        unknown = [lang for lang in self.languages if lang not in LANGUAGES]
        if unknown or not self.languages:
            raise SpokenChecksError(
                f"--languages: must be some of {list(LANGUAGES)}, got {list(self.languages)}"
            )
        bad = [a for a in self.answers if a not in SCALE]
        if bad:
            raise SpokenChecksError(
                f"--answers: must be on the scale {SCALE.start}..{SCALE.stop - 1}, got {bad}"
            )
        bad = [r for r in self.ratings if r not in SLIDER]
        if bad:
            raise SpokenChecksError(
                f"--ratings: must be on the slider scale {SLIDER.start}..{SLIDER.stop - 1}, got {bad}"
            )


@dataclass(frozen=True)
class ClipSpec:
    """One clip to write: synthesised from `text`, or read from `file`."""

    id: str
    language: str
    kind: str  # "instruction", "rating" or "digit"
    answer: int | None
    text: str | None
    file: Path | None = None


def espeak_version() -> str:
    """The synthesiser as checks.json records it, e.g. "eSpeak NG 1.51"; SpokenChecksError when missing."""
    exe = shutil.which("espeak-ng")
    if exe is None:
        raise SpokenChecksError(
            "espeak-ng is not installed (Debian: apt-get install -y espeak-ng); or give every clip as a "
            "recording with --clip ID:LANG:FILE"
        )
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=ESPEAK_TIMEOUT_S)
    words = out.stdout.split()
    return (
        f"eSpeak NG {words[words.index('text-to-speech:') + 1]}"
        if "text-to-speech:" in words
        else "espeak-ng"
    )


def synthesise(text: str, language: str, cfg: SpokenChecksConfig) -> tuple[np.ndarray, int]:
    """`text` spoken by espeak-ng's voice for `language`: (mono float audio, sample rate)."""
    exe = shutil.which("espeak-ng")
    if exe is None:
        espeak_version()  # raises the message that says what to install
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "clip.wav"
        cmd = [exe, "-v", VOICES[language], "-s", str(cfg.speed_wpm), "-w", str(wav), text]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=ESPEAK_TIMEOUT_S)
        if done.returncode != 0 or not wav.is_file():
            raise SpokenChecksError(f"espeak-ng failed on {text!r} ({language}): {done.stderr.strip()[:300]}")
        audio, sr = sf.read(wav, dtype="float64", always_2d=True)
    return audio.mean(axis=1), sr


def read_recording(path: Path) -> tuple[np.ndarray, int]:
    """A researcher's recording as mono float audio (channels averaged) and its sample rate."""
    try:
        audio, sr = sf.read(path, dtype="float64", always_2d=True)
    except (sf.LibsndfileError, RuntimeError) as exc:
        raise SpokenChecksError(f"{path}: not an audio file soundfile can read ({exc})") from None
    if audio.shape[0] == 0:
        raise SpokenChecksError(f"{path}: holds no samples")
    return audio.mean(axis=1), sr


def clip_specs(cfg: SpokenChecksConfig, recordings: list[ClipSpec]) -> list[ClipSpec]:
    """Every clip of the folder: the digits and instruction clips per language, a recording replacing the
    synthesised clip of the same id and language."""
    specs = {}
    for lang in cfg.languages:
        for d in range(10):
            specs[digit_id(d), lang] = ClipSpec(digit_id(d), lang, "digit", d, NUMBER_WORDS[lang][d])
        for n in cfg.answers:
            text = INSTRUCTION_TEXT[lang].format(n=NUMBER_WORDS[lang][n])
            specs[f"answer-{n}", lang] = ClipSpec(f"answer-{n}", lang, "instruction", n, text)
        for n in cfg.ratings:
            text = RATING_TEXT[lang].format(n=number_words(n, lang))
            specs[rating_id(n), lang] = ClipSpec(rating_id(n), lang, "rating", n, text)
    for rec in recordings:
        specs[rec.id, rec.language] = rec
    return list(specs.values())


def parse_clip_option(value: str) -> ClipSpec:
    """--clip ID:LANG:FILE: a digit clip digit-D, a rating clip rate-N (asks for N on the slider), or an
    instruction clip (answer-N asks for N; another id's answer is unknown to checks.json, and the study
    definition states it)."""
    parts = value.split(":", 2)
    if len(parts) != 3 or not all(parts):
        raise SpokenChecksError(f"--clip {value!r}: expected ID:LANG:FILE, e.g. answer-3:en:my-answer-3.wav")
    clip_id, lang, file = parts
    if lang not in LANGUAGES:
        raise SpokenChecksError(f"--clip {value!r}: language must be one of {list(LANGUAGES)}, got {lang!r}")
    path = Path(file)
    if not path.is_file():
        raise SpokenChecksError(f"--clip {value!r}: no such file {path}")
    if clip_id.startswith("digit-"):
        digit = clip_id.removeprefix("digit-")
        if not (digit.isdecimal() and len(digit) == 1):
            raise SpokenChecksError(f"--clip {value!r}: a digit clip's id is digit-0 ... digit-9")
        return ClipSpec(clip_id, lang, "digit", int(digit), None, path)
    if clip_id.startswith(RATING_PREFIX):
        number = clip_id.removeprefix(RATING_PREFIX)
        if not (number.isdecimal() and int(number) in SLIDER and str(int(number)) == number):
            raise SpokenChecksError(f"--clip {value!r}: a rating clip's id is rate-0 ... rate-100")
        return ClipSpec(clip_id, lang, "rating", int(number), None, path)
    answer = None
    if clip_id.startswith("answer-") and clip_id.removeprefix("answer-").isdecimal():
        answer = int(clip_id.removeprefix("answer-"))
    return ClipSpec(clip_id, lang, "instruction", answer, None, path)


def write_spoken_checks(
    folder: Path, cfg: SpokenChecksConfig, recordings: list[ClipSpec] | None = None
) -> dict:
    """Write every clip under FOLDER/checks/LANG/ID.wav and FOLDER/checks.json (checked against the contract
    first); returns the checks.json document. Existing clips and checks.json are replaced."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SpokenChecksError(f"{folder}: no such stimulus folder")
    specs = clip_specs(cfg, recordings or [])
    synthesiser = espeak_version() if any(s.file is None for s in specs) else None
    audio, rates = {}, {}
    for s in specs:
        key = f"{s.language}/{s.id}"
        audio[key], rates[key] = read_recording(s.file) if s.file else synthesise(s.text, s.language, cfg)
    digit_rates = {(s.language, rates[f"{s.language}/{s.id}"]) for s in specs if s.kind == "digit"}
    if len({lang for lang, _ in digit_rates}) != len(digit_rates):
        raise SpokenChecksError(
            f"the digit clips of one language must share a sample rate (the sound check joins them): got "
            f"{sorted(digit_rates)}"
        )
    levelled, level_dbfs = normalise_loudness(audio, sr=rates, cfg=cfg)
    clips = []
    for s in specs:
        key = f"{s.language}/{s.id}"
        rel = f"{CHECKS_FOLDER}/{s.language}/{s.id}.wav"
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            sf.write(tmp, levelled[key].astype(np.float32), rates[key], subtype="PCM_16", format="WAV")
        info = sf.info(path)
        clips.append(
            {
                "id": s.id,
                "language": s.language,
                "kind": s.kind,
                "answer": s.answer,
                "text": s.text,
                "source": "file" if s.file else "espeak-ng",
                "path": rel,
                "sha256": sha256_file(path),
                "sr": info.samplerate,
                "n_samples": info.frames,
                "duration_s": round(info.frames / info.samplerate, 6),
            }
        )
    document = {
        "schema_version": CHECKS_SCHEMA_VERSION,
        "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "generator": {
            "version": __version__,
            "synthesiser": synthesiser,
            "target_dbfs": round(level_dbfs, 3),
        },
        "clips": clips,
    }
    try:
        check_checks(document, source=str(folder / CHECKS_NAME))
    except ContractError as exc:
        raise SpokenChecksError(str(exc)) from None
    write_text_atomic(folder / CHECKS_NAME, json.dumps(document, indent=2, ensure_ascii=False) + "\n")
    return document


def add_spoken_checks_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        required=True,
        help="the stimulus folder to write checks.json and checks/ into (beside its manifest.json)",
    )
    parser.add_argument("--languages", nargs="+", default=list(LANGUAGES), help="ja and/or en (default both)")
    parser.add_argument(
        "--answers",
        nargs="+",
        type=int,
        default=[2, 6],
        help="an instruction clip answer-N per answer N on the 1..7 scale (default 2 6, as paper.json uses)",
    )
    parser.add_argument(
        "--ratings",
        nargs="*",
        type=int,
        default=list(SpokenChecksConfig.ratings),
        help="a rating clip rate-N per slider value N on 0..100 (default 23 48 81; none with no values)",
    )
    parser.add_argument(
        "--clip",
        action="append",
        default=[],
        metavar="ID:LANG:FILE",
        help="a recording of your own instead of synthesis (repeatable): e.g. answer-3:en:answer3.wav, "
        "digit-7:ja:seven.wav, rate-48:en:rate48.wav; an instruction clip answer-N asks for N",
    )


def run_spoken_checks(args: argparse.Namespace) -> int:
    cfg = SpokenChecksConfig(
        languages=tuple(args.languages), answers=tuple(args.answers), ratings=tuple(args.ratings)
    )
    recordings = [parse_clip_option(value) for value in args.clip]
    document = write_spoken_checks(args.out, cfg, recordings)
    n_files = sum(c["source"] == "file" for c in document["clips"])
    print(
        f"{args.out / CHECKS_NAME}: {len(document['clips'])} clips ({n_files} from recordings) in "
        f"{', '.join(cfg.languages)} at {document['generator']['target_dbfs']} dBFS"
    )
    return 0
