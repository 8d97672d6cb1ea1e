"""The study's command line (study/cli.py): every command's --help, and for each one a failing call that exits
with the convention's status (1 for bad input, 2 for a usage error) and a one-line message naming the problem.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from study import create_app
from study.cli import EXIT_INPUT_ERROR, EXIT_USAGE_ERROR
from study.testing import app_config

HELP = {
    "init-db": ["--drop"],
    "load-stimuli": ["MANIFEST", "--definition", "--replace"],
    "export": ["-o, --out"],
    "set-researcher-password": ["--username"],
}


def test_the_convention_is_exit_1_for_input_and_2_for_usage():
    assert (EXIT_INPUT_ERROR, EXIT_USAGE_ERROR) == (1, 2)


@pytest.mark.parametrize("command", HELP)
def test_every_command_has_help_listing_its_options(sqlite_app, command):
    result = sqlite_app.test_cli_runner().invoke(args=[command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage: " in result.output and command in result.output
    for option in HELP[command]:
        assert option in result.output, (command, option)


def _errors(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.strip()]


def test_init_db_names_the_database_it_cannot_open(tmp_path):
    url = f"sqlite:///{tmp_path / 'no-such-folder' / 'study.db'}"
    app = create_app(app_config(url))
    result = app.test_cli_runner().invoke(args=["init-db"])
    assert result.exit_code == EXIT_INPUT_ERROR, result.output
    assert _errors(result.output) == [
        f"Error: {url}: the database cannot be used (OperationalError: unable to open database file)"
    ]
    assert "Traceback" not in result.output
    app.extensions["study_db"].engine.dispose()


def test_load_stimuli_names_every_broken_field_of_the_manifest(sqlite_app, stimuli_dir, tmp_path):
    folder = tmp_path / "stim"
    shutil.copytree(stimuli_dir, folder)
    manifest = folder / "manifest.json"
    data = json.loads(manifest.read_text())
    data["fps"] = "fast"
    data["stimuli"][4]["sha256"] = "abc"
    manifest.write_text(json.dumps(data))
    result = sqlite_app.test_cli_runner().invoke(args=["load-stimuli", str(manifest)])
    assert result.exit_code == EXIT_INPUT_ERROR
    assert _errors(result.output) == [
        f"Error: {manifest}: fps: expected int or float, got str 'fast'",
        f"{manifest}: stimuli[4].sha256: must be 64 lowercase hex digits, got 'abc'",
    ]


def test_load_stimuli_names_a_missing_definition(sqlite_app, stimuli_dir, tmp_path):
    missing = tmp_path / "none.json"
    result = sqlite_app.test_cli_runner().invoke(
        args=["load-stimuli", str(stimuli_dir / "manifest.json"), "--definition", str(missing)]
    )
    assert result.exit_code == EXIT_INPUT_ERROR
    assert _errors(result.output) == [f"Error: {missing}: no such definition file"]


def test_export_names_the_file_it_cannot_write(sqlite_app, tmp_path):
    out = tmp_path / "no-such-folder" / "ratings.csv"
    result = sqlite_app.test_cli_runner().invoke(args=["export", "-o", str(out)])
    assert result.exit_code == EXIT_INPUT_ERROR
    assert _errors(result.output) == [f"Error: {out}: cannot write the export (No such file or directory)"]


def test_export_without_an_output_file_is_a_usage_error(sqlite_app, tmp_path):
    runner = sqlite_app.test_cli_runner()
    result = runner.invoke(args=["export"])
    assert result.exit_code == EXIT_USAGE_ERROR
    assert "no output file: give it as -o FILE" in result.output
    out = tmp_path / "out"
    out.mkdir()
    both = runner.invoke(args=["export", str(out / "a.csv"), "-o", str(out / "b.csv")])
    assert both.exit_code == EXIT_USAGE_ERROR and "two output files given" in both.output
    assert not any(out.iterdir())


def test_export_writes_with_o_and_with_the_older_positional_form(sqlite_app, tmp_path):
    runner = sqlite_app.test_cli_runner()
    for args, out in (
        (["-o", str(tmp_path / "new.csv")], "new.csv"),
        ([str(tmp_path / "old.csv")], "old.csv"),
    ):
        result = runner.invoke(args=["export", *args])
        assert result.exit_code == 0, result.output
        assert (tmp_path / out).read_text().startswith("participant_id,list_id,")
        assert (tmp_path / out.replace(".csv", ".dictionary.md")).is_file()


def test_export_never_leaves_a_partial_file_where_a_good_one_was(sqlite_app, tmp_path, monkeypatch):
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "ratings.csv"
    out.write_text("the previous export\n")
    monkeypatch.setattr("study.files.os.replace", _fail_replace)
    result = sqlite_app.test_cli_runner().invoke(args=["export", "-o", str(out)])
    assert result.exit_code == EXIT_INPUT_ERROR
    assert _errors(result.output) == [f"Error: {out}: cannot write the export (No space left on device)"]
    assert out.read_text() == "the previous export\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["ratings.csv"]  # no temporary file left behind


def _fail_replace(src, dst):
    raise OSError(28, "No space left on device")


def test_set_researcher_password_names_what_is_wrong(sqlite_app):
    result = sqlite_app.test_cli_runner().invoke(args=["set-researcher-password"], input="short\nshort\n")
    assert result.exit_code == EXIT_INPUT_ERROR
    assert _errors(result.output)[-1] == "Error: password: must be at least 12 characters, got 5"


def test_an_unknown_option_is_a_usage_error(sqlite_app):
    result = sqlite_app.test_cli_runner().invoke(args=["init-db", "--colour"])
    assert result.exit_code == EXIT_USAGE_ERROR and "No such option '--colour'" in result.output


def test_a_path_that_is_a_folder_is_named(sqlite_app, tmp_path: Path):
    result = sqlite_app.test_cli_runner().invoke(args=["load-stimuli", str(tmp_path)])
    assert result.exit_code == EXIT_USAGE_ERROR and str(tmp_path) in result.output
