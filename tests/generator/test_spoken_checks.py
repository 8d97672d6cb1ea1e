"""`python -m generator spoken-checks` (generator/spoken_checks.py): espeak-ng's clips of the ten digits, of
the instructed answers and of the slider values to give ("please rate this one N") in Japanese and English,
or the researcher's recordings, written as 16-bit mono WAV at one loudness with a checks.json that passes the
contract and that the study's load-stimuli accepts.
Skipped, with the reason, where espeak-ng is not installed (`make system-packages` installs it).
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from contracts import CHECKS_NAME, checks_problems
from generator.loudness import active_level_dbfs
from generator.spoken_checks import (
    SpokenChecksConfig,
    SpokenChecksError,
    number_words,
    parse_clip_option,
    write_spoken_checks,
)
from study.active import active_study
from study.checks import number_wav
from study.testing import make_app, write_stimulus_folder

REPO = Path(__file__).resolve().parents[2]
needs_espeak = pytest.mark.skipif(
    shutil.which("espeak-ng") is None, reason="espeak-ng is not installed (apt-get install -y espeak-ng)"
)


@pytest.fixture(scope="module")
def spoken(tmp_path_factory) -> tuple[Path, dict]:
    if shutil.which("espeak-ng") is None:
        pytest.skip("espeak-ng is not installed (apt-get install -y espeak-ng)")
    folder = tmp_path_factory.mktemp("spoken")
    return folder, write_spoken_checks(folder, SpokenChecksConfig())


@needs_espeak
def test_every_clip_is_spoken_in_both_languages_at_one_loudness(spoken):
    folder, doc = spoken
    assert checks_problems(doc) == [] and json.loads((folder / CHECKS_NAME).read_text()) == doc
    keys = {(c["id"], c["language"]) for c in doc["clips"]}
    assert keys == {(f"digit-{d}", lang) for d in range(10) for lang in ("ja", "en")} | {
        (f"answer-{n}", lang) for n in (2, 6) for lang in ("ja", "en")
    } | {(f"rate-{n}", lang) for n in (23, 48, 81) for lang in ("ja", "en")}
    assert doc["generator"]["synthesiser"].startswith("eSpeak NG")
    cfg = SpokenChecksConfig()
    for clip in doc["clips"]:
        info = sf.info(folder / clip["path"])
        assert (info.channels, info.subtype, info.frames) == (1, "PCM_16", clip["n_samples"]), clip["path"]
        audio, sr = sf.read(folder / clip["path"])
        level = active_level_dbfs(audio, sr=sr, cfg=cfg)
        assert abs(level - doc["generator"]["target_dbfs"]) < 0.1, clip["path"]
        assert clip["source"] == "espeak-ng"
    by_key = {(c["id"], c["language"]): c for c in doc["clips"]}
    assert by_key["answer-2", "en"]["text"] == "For this clip, please answer two to every question."
    assert (
        by_key["answer-6", "ja"]["text"] == "このクリップでは、すべてのしつもんに、ろくとこたえてください。"
    )
    assert by_key["answer-6", "en"]["answer"] == 6 and by_key["digit-7", "ja"]["text"] == "なな"
    rate = by_key["rate-48", "en"]
    assert (rate["kind"], rate["answer"]) == ("rating", 48)
    assert rate["text"] == "Attention check. Please rate this one forty-eight."
    assert (
        by_key["rate-23", "ja"]["text"]
        == "ちゅういかくにんです。これは、にじゅうさん、とひょうかしてください。"
    )
    # a sentence is longer than a word; no clip is empty
    assert by_key["answer-2", "en"]["duration_s"] > 2 * by_key["digit-2", "en"]["duration_s"] > 0


@needs_espeak
def test_the_study_loads_the_spoken_checks_and_speaks_a_number(tmp_path):
    folder = tmp_path / "stimuli"
    write_stimulus_folder(folder)
    shutil.rmtree(folder / "checks")
    doc = write_spoken_checks(folder, SpokenChecksConfig())
    app = make_app(f"sqlite:///{tmp_path / 'study.db'}", folder)  # load-stimuli verifies every clip
    with app.app_context():
        study = active_study()
        wav = number_wav(folder, study.checks, "ja", "407")
    audio, sr = sf.read(io.BytesIO(wav))
    said = {("digit-4", "ja"), ("digit-0", "ja"), ("digit-7", "ja")}
    spoken_s = sum(c["duration_s"] for c in doc["clips"] if (c["id"], c["language"]) in said)
    assert sr == 22050 and len(audio) / sr > spoken_s
    app.extensions["study_db"].engine.dispose()


def test_a_recording_replaces_the_synthesised_clip(tmp_path, monkeypatch):
    sr = 16000
    recordings = []
    for clip_id in [f"digit-{d}" for d in range(10)] + ["answer-3", "rate-48"]:
        path = tmp_path / f"{clip_id}.wav"
        t_s = np.arange(sr // 2) / sr
        sf.write(path, np.stack([np.sin(2 * np.pi * 300 * t_s)] * 2, axis=1) * 0.1, sr)  # stereo: averaged
        recordings.append(parse_clip_option(f"{clip_id}:en:{path}"))
    monkeypatch.setattr(shutil, "which", lambda name: None)  # no espeak-ng needed when every clip is recorded
    folder = tmp_path / "folder"
    folder.mkdir()
    doc = write_spoken_checks(
        folder, SpokenChecksConfig(languages=("en",), answers=(), ratings=()), recordings
    )
    assert {c["source"] for c in doc["clips"]} == {"file"} and doc["generator"]["synthesiser"] is None
    answer3 = next(c for c in doc["clips"] if c["id"] == "answer-3")
    assert (answer3["kind"], answer3["answer"], answer3["sr"]) == ("instruction", 3, sr)
    assert sf.info(folder / answer3["path"]).channels == 1
    rate48 = next(c for c in doc["clips"] if c["id"] == "rate-48")
    assert (rate48["kind"], rate48["answer"], rate48["source"]) == ("rating", 48, "file")


def test_numbers_are_spoken_as_words():
    said = {n: (number_words(n, "en"), number_words(n, "ja")) for n in (0, 10, 13, 20, 23, 48, 81, 99, 100)}
    assert said == {
        0: ("zero", "ぜろ"), 10: ("ten", "じゅう"), 13: ("thirteen", "じゅうさん"),
        20: ("twenty", "にじゅう"), 23: ("twenty-three", "にじゅうさん"),
        48: ("forty-eight", "よんじゅうはち"), 81: ("eighty-one", "はちじゅういち"),
        99: ("ninety-nine", "きゅうじゅうきゅう"), 100: ("one hundred", "ひゃく"),
    }  # fmt: skip
    with pytest.raises(ValueError, match="0..100, got 101"):
        number_words(101, "en")


def test_bad_options_and_a_missing_synthesiser_are_named(tmp_path, monkeypatch):
    with pytest.raises(SpokenChecksError, match="expected ID:LANG:FILE"):
        parse_clip_option("answer-3.wav")
    with pytest.raises(SpokenChecksError, match="language must be one of \\['ja', 'en'\\], got 'fr'"):
        parse_clip_option(f"answer-3:fr:{tmp_path}")
    with pytest.raises(SpokenChecksError, match="no such file"):
        parse_clip_option(f"answer-3:en:{tmp_path / 'missing.wav'}")
    with pytest.raises(SpokenChecksError, match="a digit clip's id is digit-0 ... digit-9"):
        (tmp_path / "x.wav").write_bytes(b"")
        parse_clip_option(f"digit-12:en:{tmp_path / 'x.wav'}")
    with pytest.raises(SpokenChecksError, match="--answers: must be on the scale 1..7, got \\[8\\]"):
        SpokenChecksConfig(answers=(8,))
    with pytest.raises(
        SpokenChecksError, match="--ratings: must be on the slider scale 0..100, got \\[101\\]"
    ):
        SpokenChecksConfig(ratings=(101,))
    with pytest.raises(SpokenChecksError, match="a rating clip's id is rate-0 ... rate-100"):
        parse_clip_option(f"rate-07:en:{tmp_path / 'x.wav'}")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(SpokenChecksError, match="espeak-ng is not installed \\(Debian: apt-get install"):
        write_spoken_checks(tmp_path, SpokenChecksConfig())


def test_the_command_line(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "generator", "spoken-checks", "-o", str(tmp_path / "nowhere")],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert done.returncode == 1 and f"error: {tmp_path / 'nowhere'}: no such stimulus folder" in done.stderr
    assert (
        "spoken-checks"
        in subprocess.run(
            [sys.executable, "-m", "generator", "--help"], capture_output=True, text=True, cwd=REPO
        ).stdout
    )
