"""Fixtures of the study tests: the fixture stimulus folder, the app over SQLite or PostgreSQL, a live server.
The helpers behind them (the folder's writer, the app config, the threaded server) are in study/testing.py,
which the load bench shares.

Only the `postgres` case of a fixture parametrised over both databases carries the `postgres` marker.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from pg_server import skip_unless_reachable

from study import create_app
from study.testing import (
    SYSTEMS_CONDITIONS,
    LiveServer,
    app_config,
    fresh_postgres_database,
    make_app,
    serving,
    write_check_clips,
    write_stimulus_folder,
)

DATABASES = ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]


@pytest.fixture(scope="session")
def stimuli_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real stimulus folder of 15 utterances x (original, predicted, mismatched) with manifest.json."""
    root = tmp_path_factory.mktemp("stimuli")
    write_stimulus_folder(root)
    return root


@pytest.fixture(scope="session")
def systems_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fixture stimulus folder of 15 utterances x the five conditions of the demo's systems set (original,
    predicted, mismatched, rnn, untrained), for the slider and pairwise definitions."""
    root = tmp_path_factory.mktemp("systems")
    write_stimulus_folder(root, study_id="systems", conditions=SYSTEMS_CONDITIONS)
    return root


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """A fresh PostgreSQL database for this test session, dropped at the end; skips when no server answers."""
    skip_unless_reachable()
    with fresh_postgres_database() as url:
        yield url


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
            "TRUNCATE events, ratings, slider_values, attention_responses, trial_slots, trials, "
            "participants, researchers RESTART IDENTITY CASCADE"
        )
        others = "SELECT id FROM studies WHERE study_id <> 'fixture'"
        their_utterances = f"SELECT id FROM utterances WHERE study_pk IN ({others})"
        conn.exec_driver_sql(f"DELETE FROM stimuli WHERE utterance_pk IN ({their_utterances})")
        conn.exec_driver_sql(f"DELETE FROM utterances WHERE study_pk IN ({others})")
        conn.exec_driver_sql("DELETE FROM studies WHERE study_id <> 'fixture'")
        conn.exec_driver_sql("UPDATE studies SET is_active = TRUE")


@pytest.fixture(params=DATABASES)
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


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory, stimuli_dir: Path) -> Iterator[LiveServer]:
    """The app over file SQLite with the fixture stimuli, served on 127.0.0.1."""
    db = tmp_path_factory.mktemp("live") / "study.db"
    with serving(make_app(f"sqlite:///{db}", stimuli_dir), stimuli_dir) as live:
        yield live


@pytest.fixture(scope="session")
def demo_stimuli(tmp_path_factory: pytest.TempPathFactory, stimulus_set) -> Path:
    """A copy of the generator's own stimuli of the demo corpus (tests/conftest.py `stimulus_set`) with the
    spoken-check clips the study definition needs (study.testing.write_check_clips: tones in place of
    `python -m generator spoken-checks`' speech, so that no test of the study needs espeak-ng)."""
    folder = tmp_path_factory.mktemp("demo-stimuli") / "set"
    shutil.copytree(stimulus_set[0], folder)
    write_check_clips(folder)
    return folder


@pytest.fixture(scope="module")
def demo_live_server(tmp_path_factory: pytest.TempPathFactory, demo_stimuli: Path) -> Iterator[LiveServer]:
    """The app with the generator's own stimuli of the demo corpus and the checks' clips."""
    db = tmp_path_factory.mktemp("demo-live") / "study.db"
    with serving(make_app(f"sqlite:///{db}", demo_stimuli), demo_stimuli) as live:
        yield live
