"""What a simulated participant of the load bench hears (bench/load_participant.py): the sound check's spoken
number and an in-trial check's instruction, recognised against the clips of the stimulus folder's checks.json
(the files the server speaks from), so the bench passes the checks through the audio, as a participant does.
"""

from __future__ import annotations

import hashlib
import io
import json
import wave
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.load_config import LoadError
from contracts import CHECKS_NAME
from study.definition import StudyDefinition


def _pcm(data: bytes, where: str) -> tuple[np.ndarray, int]:
    """The samples (n,) and sample rate of 16-bit mono PCM WAV bytes."""
    try:
        with wave.open(io.BytesIO(data)) as w:
            if (w.getnchannels(), w.getsampwidth()) != (1, 2):
                raise LoadError(f"{where}: {w.getnchannels()} channel(s) of {8 * w.getsampwidth()} bits")
            return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2"), w.getframerate()
    except (wave.Error, EOFError) as exc:
        raise LoadError(f"{where}: not a PCM WAV file ({exc})") from None


@dataclass(frozen=True)
class SpokenDigit:
    digit: str
    pcm: np.ndarray  # (n,) int16
    lead: int  # samples before the first non-zero one


@dataclass(frozen=True)
class Hearing:
    """The digit clips of every language, and each in-trial check clip's sha256 with the answer the
    definition expects for it."""

    digits: tuple[SpokenDigit, ...]
    instructed: dict[str, int]  # sha256 of an instruction clip -> the answer to give

    @classmethod
    def of_folder(cls, folder: Path, definition: StudyDefinition) -> Hearing:
        """From `folder`/checks.json (already verified by the server's load-stimuli)."""
        path = folder / CHECKS_NAME
        clips = json.loads(path.read_text(encoding="utf-8"))["clips"]
        answers = {c.clip: c.answer for c in definition.trial_checks}
        digits = []
        for clip in clips:
            if clip["kind"] == "digit":
                pcm, _ = _pcm((folder / clip["path"]).read_bytes(), f"{path}: {clip['path']}")
                loud = np.flatnonzero(pcm)
                if loud.size == 0:
                    raise LoadError(f"{path}: {clip['path']} is silent: no digit can be heard in it")
                digits.append(SpokenDigit(str(clip["answer"]), pcm, int(loud[0])))
        instructed = {c["sha256"]: answers[c["id"]] for c in clips if c["id"] in answers}
        return cls(tuple(digits), instructed)

    def number(self, wav: bytes) -> str:
        """The digits spoken in a sound-check WAV: the server joins the digit clips, as stored, with silence
        between them, so each digit is the clip whose samples appear where the sound resumes."""
        pcm, sr = _pcm(wav, "GET /p/sound-check.wav")
        heard, pos = [], 0
        while (loud := np.flatnonzero(pcm[pos:])).size:
            onset = pos + int(loud[0])
            for d in self.digits:
                start = onset - d.lead
                if start >= pos and np.array_equal(pcm[start : start + d.pcm.size], d.pcm):
                    heard.append(d.digit)
                    pos = start + d.pcm.size
                    break
            else:
                raise LoadError(f"the sound check's audio at {onset / sr:.3f} s is none of the digit clips")
        return "".join(heard)

    def instructed_answer(self, audio: bytes) -> int | None:
        """The answer an in-trial check's voice asks for; None for any other audio (an utterance)."""
        return self.instructed.get(hashlib.sha256(audio).hexdigest())
