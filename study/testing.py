"""What the study's tests and the load bench share: a small real stimulus folder with its spoken-check clips
(written with numpy and soundfile, independent of `generator`), the app config and app of the tests with an
advanceable clock, a live server in a thread, a fresh PostgreSQL database, and reading the forms and trial
config out of the pages. Imported by tests/study and bench/, never by the app.
"""

from __future__ import annotations

import io
import json
import re
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from html import unescape
from pathlib import Path

import numpy as np
import soundfile as sf
from flask import Flask
from sqlalchemy import create_engine
from werkzeug.serving import make_server

from contracts import (
    CHECKS_NAME,
    CHECKS_SCHEMA_VERSION,
    MANIFEST_NAME,
    MISMATCHED,
    NATURAL,
    SCHEMA_VERSION,
    SYSTEM,
    digit_id,
    rating_id,
)
from study import create_app
from study.db import init_db
from study.definition import load_definition
from study.files import sha256_file
from study.manifest import load_stimuli
from study.models import utcnow

FIXTURE_FPS = 30.0
FIXTURE_SR = 16000
N_UTTERANCES = 15
CONDITIONS = load_definition()[0].conditions  # the paper definition's, which the fixture study runs under
# the roles of the fixture's condition names (any other name is a system: another model's motion)
ROLES_OF = {"original": NATURAL, "mismatched": MISMATCHED}
# the conditions of the fixture for the other protocols' definitions (genea-sliders.json, pairwise.json)
SYSTEMS_CONDITIONS = ("original", "predicted", "mismatched", "rnn", "untrained")
RATING_CHECKS = (23, 48, 81)  # the HEMVIP check clips "rate this one N" of the fixture's checks.json
# (name, parent index, offset in cm); a small upper-body skeleton of 10 joints
SKELETON: tuple[tuple[str, int, tuple[float, float, float]], ...] = (
    ("Hips", -1, (0.0, 95.0, 0.0)),
    ("Spine", 0, (0.0, 12.0, 0.0)),
    ("Chest", 1, (0.0, 15.0, 0.0)),
    ("Neck", 2, (0.0, 20.0, 0.0)),
    ("Head", 3, (0.0, 10.0, 0.0)),
    ("LeftArm", 2, (16.0, 15.0, 0.0)),
    ("LeftForeArm", 5, (28.0, 0.0, 0.0)),
    ("RightArm", 2, (-16.0, 15.0, 0.0)),
    ("RightForeArm", 7, (-28.0, 0.0, 0.0)),
    ("LeftUpLeg", 0, (9.0, -5.0, 0.0)),
)
ARM_JOINTS = (5, 6, 7, 8)  # gesture visibly: four times the amplitude of the other joints
RESEARCHER = ("researcher", "fixture-only-password")
TEST_SECRET_KEY = "test-secret-key"
# the end page's codes of the test apps (deployment configuration: STUDY_COMPLETION_CODE, ...)
COMPLETION_CODE = "TEST-COMPLETE-7Q2X"
SCREENED_OUT_CODE = "TEST-SCREENED-4K9W"
CHECK_LANGUAGES = ("ja", "en")
CHECK_CLIP_S = (
    2.5  # the fixture's instruction clips (a tone, not speech: the tests read the answer from the id)
)
DIGIT_CLIP_S = 0.4
HIDDEN_RE = re.compile(r'<input type="hidden" name="([^"]+)" value="([^"]*)">')
PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
CSRF_RE = re.compile(r'name="csrf_token"[^>]*value="([^"]+)"')
CONFIG_RE = re.compile(r'<script id="trial-config" type="application/json">(.*?)</script>', re.S)


# ---------------------------------------------------------------- the fixture stimulus folder


def _bvh_hierarchy() -> str:
    children: dict[int, list[int]] = {i: [] for i in range(len(SKELETON))}
    for i, (_, parent, _) in enumerate(SKELETON):
        if parent >= 0:
            children[parent].append(i)
    lines: list[str] = []

    def joint(i: int, depth: int) -> None:
        name, parent, offset = SKELETON[i]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent < 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {offset[0]:.2f} {offset[1]:.2f} {offset[2]:.2f}")
        if parent < 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children[i]:
            joint(c, depth + 1)
        if not children[i]:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0.00 8.00 0.00")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    joint(0, 0)
    return "\n".join(lines)


def _motion(n_frames: int, *, seed: int) -> np.ndarray:
    """Sinusoidal arm and head movement, different per seed. Returns (n_frames, 6 + 3 * (J - 1)) channels."""
    rng = np.random.default_rng(seed)
    t_s = np.arange(n_frames) / FIXTURE_FPS  # (F,)
    n_joints = len(SKELETON)
    freq_hz = rng.uniform(0.4, 1.6, size=(n_joints, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(n_joints, 3))
    amp_deg = rng.uniform(5.0, 15.0, size=(n_joints, 3))
    amp_deg[list(ARM_JOINTS)] *= 4.0
    rot = amp_deg[None] * np.sin(2 * np.pi * freq_hz[None] * t_s[:, None, None] + phase[None])  # (F, J, 3)
    root_pos = np.stack([2.0 * np.sin(t_s), 95.0 + 0.5 * np.sin(3 * t_s), np.zeros_like(t_s)], axis=1)
    return np.concatenate([root_pos, rot.reshape(n_frames, -1)], axis=1)


def _write_bvh(path: Path, motion: np.ndarray) -> None:
    buf = io.StringIO()
    np.savetxt(buf, motion, fmt="%.4f")
    text = (
        f"HIERARCHY\n{_bvh_hierarchy()}\nMOTION\nFrames: {motion.shape[0]}\n"
        f"Frame Time: {1.0 / FIXTURE_FPS:.6f}\n{buf.getvalue()}"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _write_audio(path: Path, n_samples: int, *, seed: int) -> None:
    """Noise bursts and tones of 16-bit PCM, as long as the motion."""
    rng = np.random.default_rng(1000 + seed)
    t_s = np.arange(n_samples) / FIXTURE_SR
    envelope = 0.5 * (1 + np.sin(2 * np.pi * rng.uniform(1.5, 3.0) * t_s))
    tone = np.sin(2 * np.pi * rng.uniform(150, 300) * t_s)
    signal = 0.3 * envelope * (tone + 0.3 * rng.standard_normal(n_samples))
    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(path, signal.astype(np.float32), FIXTURE_SR, subtype="PCM_16")


def _tone_wav(path: Path, duration_s: float, freq_hz: float) -> dict:
    """A soft tone as 16-bit mono PCM WAV; its checks.json fields."""
    n = round(duration_s * FIXTURE_SR)
    t_s = np.arange(n) / FIXTURE_SR
    ramp = np.minimum(1.0, np.minimum(t_s, duration_s - t_s) / 0.02)
    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(
        path,
        (0.3 * ramp * np.sin(2 * np.pi * freq_hz * t_s)).astype(np.float32),
        FIXTURE_SR,
        subtype="PCM_16",
    )
    return {"sha256": sha256_file(path), "sr": FIXTURE_SR, "n_samples": n, "duration_s": n / FIXTURE_SR}


def write_check_clips(
    root: Path,
    *,
    languages: tuple[str, ...] = CHECK_LANGUAGES,
    answers: tuple[int, ...] = (2, 6),
    ratings: tuple[int, ...] = RATING_CHECKS,
) -> Path:
    """checks.json and its clips under `root` (contracts/checks.py): the ten digits per language, an
    instruction clip `answer-N` per answer and a rating clip `rate-N` per rating and language, as distinct
    tones; returns the checks.json path. The fixture's stand-in for `python -m generator spoken-checks`, which
    speaks them with espeak-ng."""
    clips = []
    for k, lang in enumerate(languages):
        for d in range(10):
            rel = f"checks/{lang}/{digit_id(d)}.wav"
            fields = _tone_wav(root / rel, DIGIT_CLIP_S, 300.0 + 40.0 * d + 10.0 * k)  # each language its own
            clips.append({"id": digit_id(d), "language": lang, "kind": "digit", "answer": d, "text": str(d),
                          "source": "file", "path": rel, **fields})  # fmt: skip
        for answer in answers:
            rel = f"checks/{lang}/answer-{answer}.wav"
            fields = _tone_wav(root / rel, CHECK_CLIP_S, 200.0 + 30.0 * answer)
            clips.append({"id": f"answer-{answer}", "language": lang, "kind": "instruction", "answer": answer,
                          "text": f"answer {answer} to every question", "source": "file", "path": rel,
                          **fields})  # fmt: skip
        for value in ratings:
            rel = f"checks/{lang}/{rating_id(value)}.wav"
            fields = _tone_wav(root / rel, CHECK_CLIP_S, 500.0 + 3.0 * value)
            clips.append({"id": rating_id(value), "language": lang, "kind": "rating", "answer": value,
                          "text": f"rate this one {value}", "source": "file", "path": rel,
                          **fields})  # fmt: skip
    document = {
        "schema_version": CHECKS_SCHEMA_VERSION,
        "created_utc": "2026-12-13T13:00:00Z",
        "generator": {"version": "fixture", "synthesiser": None, "target_dbfs": -20.0},
        "clips": clips,
    }
    path = root / CHECKS_NAME
    path.write_text(json.dumps(document, indent=2))
    return path


def write_stimulus_folder(
    root: Path,
    *,
    study_id: str = "fixture",
    n_utterances: int = N_UTTERANCES,
    conditions: tuple[str, ...] = CONDITIONS,
) -> Path:
    """Write `n_utterances` x `conditions` (the paper's three by default) of 2-3 s BVH + WAV, a manifest.json
    (version 2: each condition with its role, ROLES_OF) that passes the contract and the spoken-check clips
    with their checks.json (write_check_clips); returns the manifest path."""
    utterances, stimuli = [], []
    for u in range(n_utterances):
        name = f"utt_{u:04d}"
        # (n_frames - 1) a multiple of 3 keeps n_samples = duration_s * sr an integer at 30 fps and 16 kHz
        n_frames = 61 + 3 * (u % 11)
        duration_s = (n_frames - 1) / FIXTURE_FPS
        n_samples = round(duration_s * FIXTURE_SR)
        audio = root / "audio" / f"{name}.wav"
        _write_audio(audio, n_samples, seed=u)
        utterances.append(
            {
                "utterance": name,
                "duration_s": duration_s,
                "audio": {
                    "path": f"audio/{name}.wav",
                    "sha256": sha256_file(audio),
                    "sr": FIXTURE_SR,
                    "n_samples": n_samples,
                },
            }
        )
        for c, condition in enumerate(conditions):
            bvh = root / "motion" / name / f"{condition}.bvh"
            _write_bvh(bvh, _motion(n_frames, seed=10 * u + c))
            stimuli.append(
                {
                    "id": f"{name}/{condition}",
                    "kind": "motion",
                    "utterance": name,
                    "condition": condition,
                    "path": f"motion/{name}/{condition}.bvh",
                    "sha256": sha256_file(bvh),
                    "duration_s": duration_s,
                    "fps": FIXTURE_FPS,
                    "n_frames": n_frames,
                    "donor": f"utt_{(u + 1) % n_utterances:04d}"
                    if ROLES_OF.get(condition) == MISMATCHED
                    else None,
                }
            )
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "study_id": study_id,
        "created_utc": "2026-12-13T13:00:00Z",
        "generator": {
            "version": "0.1.0",
            "checkpoint_sha256": "0" * 64,
            "config": {"fixture": True},
            "postprocess": "paper",
            "seed": 0,
            "stimuli": {
                "study_id": study_id,
                "n_utterances": n_utterances,
                "fps": FIXTURE_FPS,
                "target_dbfs": -20.0,
                "audio_level_dbfs": -20.0,
            },
        },
        "fps": FIXTURE_FPS,
        "conditions": [
            {
                "name": c,
                "role": ROLES_OF.get(c, SYSTEM),
                "origin": {"type": "recording" if c in ROLES_OF else "checkpoint"},
            }
            for c in conditions
        ],
        "utterances": utterances,
        "stimuli": stimuli,
    }
    path = root / MANIFEST_NAME
    path.write_text(json.dumps(manifest, indent=2))
    write_check_clips(root)
    return path


# ---------------------------------------------------------------- the app of the tests


class OffsetClock:
    """The app's CLOCK in tests (study/clock.py): the system clock plus an offset the test advances, so that a
    clip's duration can pass between its play and its end without sleeping. Thread-safe."""

    def __init__(self) -> None:
        self._offset = timedelta(0)
        self._lock = threading.Lock()

    def __call__(self) -> datetime:
        with self._lock:
            return utcnow() + self._offset

    def advance(self, seconds: float) -> None:
        with self._lock:
            self._offset += timedelta(seconds=seconds)


def app_config(database_url: str, **extra: object) -> dict:
    """The config of every test app: testing mode, a fixed secret key, RESEARCHER's password accepted, the
    end page's codes, and an OffsetClock of its own (app.config["CLOCK"])."""
    return {
        "TESTING": True,
        "DATABASE_URL": database_url,
        "SECRET_KEY": TEST_SECRET_KEY,
        "STIMULI_DIR": None,
        "RESEARCHER_PASSWORD": RESEARCHER[1],
        "COMPLETION_CODE": COMPLETION_CODE,
        "SCREENED_OUT_CODE": SCREENED_OUT_CODE,
        "CLOCK": OffsetClock(),
        **extra,
    }


def make_app(database_url: str, stimuli: Path, **extra: object) -> Flask:
    """An app in testing mode over `database_url`, the stimuli loaded, RESEARCHER's credential accepted.

    The credential comes as the RESEARCHER_PASSWORD config (as from STUDY_RESEARCHER_PASSWORD), which spares
    every test a scrypt hash; tests/study/test_researcher.py covers the stored hash of
    `set-researcher-password`.
    """
    app = create_app(app_config(database_url, **extra))
    with app.app_context():
        init_db(drop=True)
        load_stimuli(stimuli / MANIFEST_NAME)
    return app


@contextmanager
def fresh_postgres_database(admin_url: str = PG_ADMIN_URL, *, prefix: str = "study_test") -> Iterator[str]:
    """The URL of a new PostgreSQL database made from `admin_url`, dropped (with its connections) after."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    except BaseException:
        admin.dispose()
        raise
    try:
        yield admin_url.rsplit("/", 1)[0] + f"/{name}"
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()


@dataclass(frozen=True)
class LiveServer:
    url: str  # e.g. http://127.0.0.1:54321
    app: Flask  # the Flask app, for reading the database or the export in the test
    stimuli_dir: Path  # the stimulus folder it serves


@contextmanager
def serving(app: Flask, stimuli_dir: Path) -> Iterator[LiveServer]:
    """`app` served on 127.0.0.1:<free port> by werkzeug in a background thread while the block runs."""
    server = make_server("127.0.0.1", 0, app, threaded=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield LiveServer(url=f"http://127.0.0.1:{server.server_port}", app=app, stimuli_dir=stimuli_dir)
    finally:
        server.shutdown()
        thread.join(timeout=5)
        app.extensions["study_db"].engine.dispose()


# ---------------------------------------------------------------- reading the pages


def csrf_from(html: str) -> str:
    """The CSRF token of a rendered form."""
    match = CSRF_RE.search(html)
    if match is None:
        raise AssertionError("no csrf_token field in the page")
    return match.group(1)


def hidden_fields(html: str) -> dict[str, str]:
    """The hidden inputs of a rendered page's forms (csrf_token, consent_id, attempt, ...) by name, with their
    values as a browser sends them (HTML entities decoded)."""
    return {name: unescape(value) for name, value in HIDDEN_RE.findall(html)}


def wav_duration_s(wav_bytes: bytes) -> float:
    """The length of a WAV file's audio, as a page decoding it would find it."""
    info = sf.info(io.BytesIO(wav_bytes))
    return info.frames / info.samplerate


def instructed_answers(
    answer: int, question_ids: tuple[str, ...], positions: tuple[str, ...], *, scale: tuple[int, int] = (1, 7)
) -> dict:
    """The answers an in-trial check's voice asks for: `answer` to every question at every position."""
    if not scale[0] <= answer <= scale[1]:
        raise ValueError(f"answer {answer} is not on the scale {scale[0]}..{scale[1]}")
    return {p: dict.fromkeys(question_ids, answer) for p in positions}


def trial_config_from(html: str) -> dict:
    """The JSON config of a trial page (<script id="trial-config">)."""
    match = CONFIG_RE.search(html)
    if match is None:
        raise AssertionError("the trial page has no trial-config script")
    return json.loads(match.group(1))
