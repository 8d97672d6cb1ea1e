"""Preparing a server start, cheaply (gunicorn.conf.py's on_starting in the master, or `flask --app study
prepare`): init-db's check (no DDL when the schema is current), and the stimulus folder loaded unless its very
manifest and definition are the active study already (then no file is hashed again). `verify-stimuli` is the
explicit re-check of every file against the sha256 the database recorded when the study was loaded.
"""

from __future__ import annotations

from pathlib import Path

from flask import Flask, current_app
from sqlalchemy import select
from sqlalchemy.exc import SQLAlchemyError

from contracts import CHECKS_NAME, MANIFEST_NAME
from study.active import active_study
from study.db import get_session, init_db
from study.definition import DEFAULT_DEFINITION, load_definition
from study.files import sha256_file, sha256_json
from study.manifest import load_stimuli
from study.models import Stimulus, Study, Utterance


class StartupError(ValueError):
    """A server start that cannot go on: no manifest where the stimuli should be."""


def _already_active(manifest_path: Path) -> Study | None:
    """The active study when it was loaded from this manifest (same sha256) under the same definition."""
    definition_path = current_app.config.get("DEFINITION") or DEFAULT_DEFINITION
    _, raw_definition = load_definition(definition_path)
    row = get_session().scalars(select(Study).where(Study.is_active)).one_or_none()
    if row is None or row.manifest_sha256 != sha256_file(manifest_path):
        return None
    if row.definition_sha256 != sha256_json(raw_definition):
        return None  # load_stimuli says why that cannot be
    return row


def prepare(stimuli_dir: str | Path | None) -> list[str]:
    """init-db, then the stimuli of `stimuli_dir` unless already active; returns what was done, line by line.
    Inside an app context."""
    done = [init_db()]
    if not stimuli_dir:
        done.append("no stimulus folder given: serving whatever study the database holds")
        return done
    manifest = Path(stimuli_dir).resolve() / MANIFEST_NAME
    if not manifest.is_file():
        raise StartupError(f"{manifest}: no such file (make one with python -m generator stimuli)")
    row = _already_active(manifest)
    if row is not None:
        done.append(
            f"study {row.study_id!r} is active, loaded from this manifest: its files were verified when it "
            "was loaded (flask --app study verify-stimuli checks them again)"
        )
    else:
        done.append(load_stimuli(manifest))
    return done


def prepare_app(app: Flask, stimuli_dir: str | Path | None) -> list[str]:
    """`prepare` for a server's master process, which forks its workers after: the database connections it
    opened are closed, so that no worker inherits one. A database it cannot use is a StartupError too."""
    engine = app.extensions["study_db"].engine
    try:
        with app.app_context():
            return prepare(stimuli_dir)
    except SQLAlchemyError as exc:
        cause = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        url = engine.url.render_as_string(hide_password=True)
        raise StartupError(f"{url}: the database cannot be used ({type(exc).__name__}: {cause})") from None
    finally:
        engine.dispose()


def verify_stimuli() -> tuple[str, list[str]]:
    """Every file of the active study (in the folder it is served from) hashed against the sha256 recorded
    at loading: the manifest, its audio and motion, and the spoken checks (checks.json and each of its clips,
    for a study loaded with them); returns (what was checked, the problems)."""
    study = active_study()
    if study is None:
        raise StartupError("no study is loaded: run `flask --app study load-stimuli MANIFEST`")
    session = get_session()
    row = session.get(Study, study.pk)
    entries = [(MANIFEST_NAME, row.manifest_sha256)]
    for utt in session.scalars(select(Utterance).where(Utterance.study_pk == study.pk)):
        entries.append((utt.audio_path, utt.audio_sha256))
    stimuli = session.scalars(select(Stimulus).join(Utterance).where(Utterance.study_pk == study.pk))
    entries += [(s.path, s.sha256) for s in stimuli]
    if row.checks_sha256:
        entries.append((CHECKS_NAME, row.checks_sha256))
        entries += [(c["path"], c["sha256"]) for c in (row.checks or {}).get("clips", [])]
    problems = []
    for relative, expected in entries:
        path = study.stimuli_dir / relative
        try:
            digest = sha256_file(path)
        except FileNotFoundError:
            problems.append(f"{path}: missing (study {study.study_id!r} was loaded with it)")
            continue
        except OSError as exc:
            problems.append(f"{path}: cannot be read ({exc.strerror})")
            continue
        if digest != expected:
            problems.append(f"{path}: sha256 {digest}, loaded with {expected}")
    checked = f"study {study.study_id!r}: {len(entries)} files under {study.stimuli_dir}"
    return checked, problems
