"""Fixtures of the study tests: a small real stimulus folder, the app over SQLite or PostgreSQL, a live
server.

The stimulus folder is written here with numpy text output and soundfile, independent of `generator`, so that
the study tests run alone. Helper E2's browser test uses `stimuli_dir`, `live_server` and `RESEARCHER`.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from werkzeug.serving import make_server

from study import create_app
from study.db import init_db
from study.manifest import load_stimuli

FIXTURE_FPS = 30.0
FIXTURE_SR = 16000
N_UTTERANCES = 15
CONDITIONS = ("original", "predicted", "mismatched")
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
RESEARCHER = ("researcher", "fixture-only-password")
PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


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
    amp_deg[[5, 6, 7, 8]] *= 4.0  # arms gesture visibly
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


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_stimulus_folder(root: Path, *, study_id: str = "fixture", n_utterances: int = N_UTTERANCES) -> Path:
    """Write `n_utterances` x 3 conditions of 2-3 s BVH + WAV and manifest.json; returns the manifest path."""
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
                    "sha256": _sha256(audio),
                    "sr": FIXTURE_SR,
                    "n_samples": n_samples,
                },
            }
        )
        for c, condition in enumerate(CONDITIONS):
            bvh = root / "motion" / name / f"{condition}.bvh"
            _write_bvh(bvh, _motion(n_frames, seed=10 * u + c))
            stimuli.append(
                {
                    "id": f"{name}/{condition}",
                    "utterance": name,
                    "condition": condition,
                    "path": f"motion/{name}/{condition}.bvh",
                    "sha256": _sha256(bvh),
                    "duration_s": duration_s,
                    "fps": FIXTURE_FPS,
                    "n_frames": n_frames,
                    "donor": f"utt_{(u + 1) % n_utterances:04d}" if condition == "mismatched" else None,
                }
            )
    manifest = {
        "schema_version": 1,
        "study_id": study_id,
        "created_utc": "2026-12-13T13:00:00Z",
        "generator": {
            "version": "0.1.0",
            "checkpoint_sha256": "0" * 64,
            "config": {"fixture": True},
            "postprocess": "paper",
            "seed": 0,
        },
        "fps": FIXTURE_FPS,
        "conditions": list(CONDITIONS),
        "utterances": utterances,
        "stimuli": stimuli,
    }
    path = root / "manifest.json"
    path.write_text(json.dumps(manifest, indent=2))
    return path


@pytest.fixture(scope="session")
def stimuli_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real stimulus folder of 15 utterances x (original, predicted, mismatched) with manifest.json."""
    root = tmp_path_factory.mktemp("stimuli")
    write_stimulus_folder(root)
    return root


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A fresh PostgreSQL database for this test session, dropped at the end; skips when no server answers."""
    # imported here: bench/load.py loads this file outside pytest to reuse write_stimulus_folder
    from pg_server import skip_unless_reachable

    skip_unless_reachable()
    import sqlalchemy as sa

    name = f"study_test_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.exec_driver_sql(f'CREATE DATABASE "{name}"')
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()


def app_config(database_url: str, **extra: object) -> dict:
    """The config of every test app: testing mode, a fixed secret key, RESEARCHER's password accepted."""
    return {
        "TESTING": True,
        "DATABASE_URL": database_url,
        "SECRET_KEY": "test-secret-key",
        "STIMULI_DIR": None,
        "RESEARCHER_PASSWORD": RESEARCHER[1],
        **extra,
    }


def make_app(database_url: str, stimuli: Path, **extra: object):
    """An app in testing mode over `database_url`, the stimuli loaded, RESEARCHER's credential accepted.

    The credential comes as the RESEARCHER_PASSWORD config (as from STUDY_RESEARCHER_PASSWORD), which spares
    every test a scrypt hash; tests/study/test_researcher.py covers the stored hash of
    `set-researcher-password`.
    """
    app = create_app(app_config(database_url, **extra))
    with app.app_context():
        init_db(drop=True)
        load_stimuli(stimuli / "manifest.json")
    return app


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory: pytest.TempPathFactory, stimuli_dir: Path) -> Path:
    """A SQLite file with the tables and the fixture stimuli loaded, copied for each test (faster)."""
    path = tmp_path_factory.mktemp("template") / "study.db"
    app = make_app(f"sqlite:///{path}", stimuli_dir)
    app.extensions["study_db"].engine.dispose()  # the last connection closing folds the WAL into the file
    return path


@pytest.fixture(scope="session")
def postgres_loaded(postgres_url: str, stimuli_dir: Path) -> str:
    """The session's PostgreSQL database with the tables and the fixture stimuli loaded once."""
    app = make_app(postgres_url, stimuli_dir)
    app.extensions["study_db"].engine.dispose()
    return postgres_url


def reset_postgres(app) -> None:
    """Back to the state of `make_app`: no participants or researchers, only the fixture study, active."""
    engine = app.extensions["study_db"].engine
    with engine.begin() as conn:
        conn.exec_driver_sql(
            "TRUNCATE events, ratings, attention_responses, trial_slots, trials, participants, researchers "
            "RESTART IDENTITY CASCADE"
        )
        others = "SELECT id FROM studies WHERE study_id <> 'fixture'"
        their_utterances = f"SELECT id FROM utterances WHERE study_pk IN ({others})"
        conn.exec_driver_sql(f"DELETE FROM stimuli WHERE utterance_pk IN ({their_utterances})")
        conn.exec_driver_sql(f"DELETE FROM utterances WHERE study_pk IN ({others})")
        conn.exec_driver_sql("DELETE FROM studies WHERE study_id <> 'fixture'")
        conn.exec_driver_sql("UPDATE studies SET is_active = TRUE")


@pytest.fixture(params=["sqlite", "postgres"])
def app(request: pytest.FixtureRequest, tmp_path: Path):
    """The app over a fresh database with the fixture stimuli: file SQLite, and PostgreSQL when reachable."""
    if request.param == "sqlite":
        db = tmp_path / "study.db"
        shutil.copyfile(request.getfixturevalue("sqlite_template"), db)
        url = f"sqlite:///{db}"
    else:
        url = request.getfixturevalue("postgres_loaded")
    app = create_app(app_config(url))
    if request.param == "postgres":
        reset_postgres(app)
    yield app
    app.extensions["study_db"].engine.dispose()


@pytest.fixture
def sqlite_app(tmp_path: Path, sqlite_template: Path):
    """The app over file SQLite only, for tests of validation that happens before any storage."""
    db = tmp_path / "study.db"
    shutil.copyfile(sqlite_template, db)
    app = create_app(app_config(f"sqlite:///{db}"))
    yield app
    app.extensions["study_db"].engine.dispose()


@pytest.fixture
def client(app):
    return app.test_client()


@pytest.fixture
def runner(app):
    return app.test_cli_runner()


@dataclass(frozen=True)
class LiveServer:
    url: str  # e.g. http://127.0.0.1:54321
    app: object  # the Flask app, for reading the database or the export in the test
    stimuli_dir: Path  # the stimulus folder it serves


@contextmanager
def serving(app, stimuli_dir: Path) -> Iterator[LiveServer]:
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


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory, stimuli_dir: Path) -> Iterator[LiveServer]:
    """The app over file SQLite with the fixture stimuli, served on 127.0.0.1."""
    db = tmp_path_factory.mktemp("live") / "study.db"
    with serving(make_app(f"sqlite:///{db}", stimuli_dir), stimuli_dir) as live:
        yield live


@pytest.fixture(scope="module")
def demo_live_server(tmp_path_factory: pytest.TempPathFactory, stimulus_set) -> Iterator[LiveServer]:
    """The app with the generator's own stimuli of the demo corpus (tests/conftest.py `stimulus_set`)."""
    db = tmp_path_factory.mktemp("demo-live") / "study.db"
    with serving(make_app(f"sqlite:///{db}", stimulus_set[0]), stimulus_set[0]) as live:
        yield live


CSRF_RE = re.compile(r'name="csrf_token"[^>]*value="([^"]+)"')


def csrf_from(html: str) -> str:
    """The CSRF token of a rendered form."""
    match = CSRF_RE.search(html)
    assert match, "no csrf_token field in the page"
    return match.group(1)
