"""The study's command line, `flask --app study COMMAND`: init-db, load-stimuli, export,
set-researcher-password, and for deployments prepare and verify-stimuli.

One convention for all of them: inputs are arguments, a file a command writes is `-o/--out FILE`. A problem
with the input (a file, a field, the database) ends the command with exit status 1 and `Error: ...` on stderr,
one line per problem naming the file or field, never a traceback; a usage error (an unknown option, a missing
argument) exits with status 2 (click's own).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path

import click
from flask.cli import with_appcontext
from sqlalchemy.exc import SQLAlchemyError

from study.active import active_study
from study.auth import DEFAULT_USERNAME, AuthError, set_researcher_password
from study.db import DatabaseError, init_db, study_db, write_transaction
from study.definition import DefinitionError
from study.export import ExportError, export_csv
from study.manifest import ManifestError, load_stimuli
from study.models import utcnow
from study.recruitment import forget_recruitment_ids, write_recruitment
from study.schema_version import SchemaVersionError
from study.startup import StartupError, prepare, verify_stimuli

EXIT_INPUT_ERROR = click.ClickException.exit_code  # 1
EXIT_USAGE_ERROR = click.UsageError.exit_code  # 2
INPUT_ERRORS = (
    ManifestError, DefinitionError, ExportError, AuthError, DatabaseError, SchemaVersionError, StartupError,
)  # fmt: skip


def _database_message(exc: SQLAlchemyError) -> str:
    url = study_db().engine.url.render_as_string(hide_password=True)
    cause = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
    return f"{url}: the database cannot be used ({type(exc).__name__}: {cause})"


def reported(command: Callable) -> Callable:
    """Turn the input errors of a command into click's one-line `Error: ...` and exit status 1."""

    @functools.wraps(command)
    def wrapped(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except INPUT_ERRORS as exc:
            raise click.ClickException(str(exc)) from None
        except SQLAlchemyError as exc:
            raise click.ClickException(_database_message(exc)) from None

    return wrapped


@click.command("init-db")
@click.option("--drop", is_flag=True, help="drop all tables first (destroys every answer stored)")
@with_appcontext
@reported
def init_db_command(drop: bool) -> None:
    """Create the study tables and the ratings_export view; nothing on a current database (no DDL); a database
    of another schema version is refused with what to do."""
    if drop:
        click.confirm("This deletes every stored answer. Continue?", abort=True)
    click.echo(init_db(drop=drop))


@click.command("load-stimuli")
@click.argument("manifest", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--definition",
    "definition_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="study definition JSON (default STUDY_DEFINITION or study/definitions/paper.json)",
)
@click.option("--replace", is_flag=True, help="make this study the active one although another is loaded")
@with_appcontext
@reported
def load_stimuli_command(manifest: Path, definition_path: Path | None, replace: bool) -> None:
    """Validate MANIFEST (the contract, the definition, every sha256) and load its study."""
    click.echo(load_stimuli(manifest, definition_path=definition_path, replace=replace))


@click.command("export")
@click.argument(
    "legacy_out", metavar="[OUT]", required=False, type=click.Path(dir_okay=False, path_type=Path)
)
@click.option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="the CSV to write; OUT.dictionary.json, OUT.dictionary.md and OUT.trials.csv are written beside it",
)
@click.option(
    "--group",
    default=None,
    help="only the participants of this group of the definition (e.g. human-likeness), as its own study",
)
@with_appcontext
@reported
def export_command(legacy_out: Path | None, out: Path | None, group: str | None) -> None:
    """Write the ratings of the active study to a CSV (-o FILE), its data dictionaries (JSON for the analysis,
    Markdown for people) and the trials file (the playback behind each trial page) beside it."""
    if legacy_out is not None and out is not None and legacy_out != out:
        raise click.UsageError(f"two output files given ({legacy_out} and -o {out}): give one, as -o FILE")
    target = out or legacy_out
    if target is None:
        raise click.UsageError("no output file: give it as -o FILE (e.g. -o ratings.csv)")
    n, dict_path, trials_path = export_csv(target, group)
    click.echo(
        f"wrote {n} rows to {target}, the data dictionary to {dict_path} and the trials to {trials_path}"
    )


@click.command("set-researcher-password")
@click.option("--username", default=DEFAULT_USERNAME, show_default=True)
@with_appcontext
@reported
def set_researcher_password_command(username: str) -> None:
    """Store the researcher's password (from STUDY_RESEARCHER_PASSWORD, else asked for twice)."""
    password = os.environ.get("STUDY_RESEARCHER_PASSWORD") or click.prompt(
        "password", hide_input=True, confirmation_prompt=True
    )
    set_researcher_password(username, password)
    click.echo(f"stored a salted hash of the password of {username!r}")


# ---------------------------------------------------------------- deployment: a cheap start, a check


@click.command("prepare")
@click.option(
    "--stimuli",
    "stimuli_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=lambda: os.environ.get("STUDY_STIMULI_DIR") or None,
    help="stimulus folder with manifest.json (default STUDY_STIMULI_DIR); loaded unless already active",
)
@with_appcontext
@reported
def prepare_command(stimuli_dir: Path | None) -> None:
    """What a server start needs: init-db, and the stimuli unless this manifest is the active study already
    (then no file is hashed: verify-stimuli does that)."""
    for line in prepare(stimuli_dir):
        click.echo(line)


@click.command("verify-stimuli")
@with_appcontext
@reported
def verify_stimuli_command() -> None:
    """Hash every file of the active study against the sha256 recorded when it was loaded."""
    checked, problems = verify_stimuli()
    if problems:
        raise click.ClickException(f"{checked}: {len(problems)} problem(s)\n" + "\n".join(problems))
    click.echo(f"{checked}: every sha256 as loaded")


COMMANDS = (
    init_db_command, load_stimuli_command, export_command, set_researcher_password_command, prepare_command,
    verify_stimuli_command,
)  # fmt: skip


# ---------------------------------------------------------------- recruitment (study/recruitment.py)


@click.command("export-recruitment")
@click.option(
    "-o",
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="the recruitment CSV; OUT.approve.txt, OUT.screened_out.txt and OUT.approve.json beside it",
)
@with_appcontext
@reported
def export_recruitment_command(out: Path) -> None:
    """Write the recruitment ids and outcome of every participant (kept apart from the ratings) and the
    decision files for Prolific's bulk approval."""
    study = active_study()
    if study is None:
        raise ExportError("no study is loaded: run `flask --app study load-stimuli MANIFEST` first")
    session = study_db().sessionmaker()
    try:
        paths = write_recruitment(out, study, session, utcnow())
    finally:
        session.close()
    click.echo("wrote " + ", ".join(str(p) for p in paths))


@click.command("forget-recruitment-ids")
@click.option("--yes", is_flag=True, help="do not ask for confirmation")
@with_appcontext
@reported
def forget_recruitment_ids_command(yes: bool) -> None:
    """Delete the recruitment ids (PROLIFIC_PID, STUDY_ID, SESSION_ID) of everyone no longer taking part, once
    the submissions are approved or rejected (export-recruitment first if you need them)."""
    study = active_study()
    if study is None:
        raise ExportError("no study is loaded: nothing to forget")
    if not yes:
        click.confirm(
            "The recruitment ids of every finished participant are deleted for good. Continue?", abort=True
        )
    with write_transaction() as session:
        n = forget_recruitment_ids(session, study)
    click.echo(f"deleted the recruitment ids of {n} participant(s) of study {study.study_id!r}")


COMMANDS = (*COMMANDS, export_recruitment_command, forget_recruitment_ids_command)
