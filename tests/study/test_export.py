"""The export contract of docs/export.md pinned: exact columns in order, 135 rows per complete participant
(the in-trial checks' answers are not ratings), the `ratings_export` view, the trials file beside the CSV, and
the CLI commands (init-db, load-stimuli, export, set-researcher-password) via `runner`.
"""

from __future__ import annotations

import base64
import csv
import io
import json
from collections import Counter
from datetime import datetime

import pytest
from sqlalchemy import select, text
from studyflow import LISTEN_MARGIN_S, Walker, answers

from contracts import (
    EXPORT_SPEC,
    TRIALS_COLUMNS,
    TRIALS_SCHEMA_FILE,
    TRIALS_SPEC,
    dictionary_problems,
    export_row_problems,
    row_problems,
)
from study import create_app
from study.db import get_session, study_db
from study.definition import DEFAULT_DEFINITION
from study.export import EXPORT_COLUMNS, export_rows
from study.listening import LISTEN_TOLERANCE_S
from study.models import Participant, Researcher, Stimulus, Trial, TrialSlot
from study.testing import RESEARCHER, write_stimulus_folder

AUTH = {"Authorization": "Basic " + base64.b64encode(":".join(RESEARCHER).encode()).decode()}

CONTRACT_COLUMNS = [
    "participant_id", "list_id", "trial_index", "utterance_id", "position", "condition", "question", "rating",
    "response_time_ms", "submitted_at", "excluded", "other_condition",
]  # fmt: skip


def test_export_columns_are_the_documented_contract():
    assert list(EXPORT_COLUMNS) == CONTRACT_COLUMNS


def test_view_has_exactly_the_export_columns(app):
    with app.app_context(), study_db().engine.connect() as conn:
        result = conn.execute(text("SELECT * FROM ratings_export"))
        assert list(result.keys()) == CONTRACT_COLUMNS


def test_export_csv_holds_135_rows_per_complete_participant(app, runner, tmp_path):
    done = [Walker(app), Walker(app)]
    for w in done:
        w.complete(rating=6)
    partial = Walker(app)
    partial.start()
    partial.pass_sound_check()
    assert partial.submit(0, {"answers": answers(2), "response_time_ms": 3000}).status_code == 200
    out = tmp_path / "ratings.csv"
    result = runner.invoke(args=["export", str(out)])
    assert result.exit_code == 0, result.output
    assert "wrote 279 rows" in result.output
    with out.open(encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == CONTRACT_COLUMNS
        rows = list(reader)
    per_participant = Counter(r["participant_id"] for r in rows)
    complete_ids = {w.public_id() for w in done}
    assert {pid: n for pid, n in per_participant.items() if pid in complete_ids} == {
        pid: 135 for pid in complete_ids
    }
    assert per_participant[partial.public_id()] == 9
    integers = [c.name for c in EXPORT_SPEC if c.type == "integer"]
    for line, r in enumerate(rows, start=2):
        typed = r | {c: int(r[c]) for c in integers}
        assert export_row_problems(typed, source=f"ratings.csv:{line}") == []
        assert r["position"] in {"left", "centre", "right"}
        assert r["condition"] in {"original", "predicted", "mismatched"}
        assert r["question"] in {"Q1", "Q2", "Q3"} and 1 <= int(r["rating"]) <= 7
        assert r["submitted_at"].endswith("Z") and datetime.fromisoformat(r["submitted_at"])
        assert r["excluded"] == ("false" if r["participant_id"] in complete_ids else "true")
    # each complete participant rated each condition 45 times (15 trials x 3 questions)
    for pid in complete_ids:
        mine = [r for r in rows if r["participant_id"] == pid]
        assert Counter(r["condition"] for r in mine) == {"original": 45, "predicted": 45, "mismatched": 45}
        assert sorted({int(r["trial_index"]) for r in mine}) == list(range(15))
    assert all(r["other_condition"] == "" for r in rows)  # pairwise rows only name one
    dictionary = (tmp_path / "ratings.dictionary.md").read_text()
    assert "| participant_id | string |" in dictionary and "ジェスチャは自然だと思いますか？" in dictionary
    # the analysis's dictionary beside it names the paper's protocol, scale and questions
    design = json.loads((tmp_path / "ratings.dictionary.json").read_text())
    assert dictionary_problems(design, source="ratings.dictionary.json") == []
    assert (design["protocol"], design["scale"], design["conditions"]) == (
        "side-by-side", {"min": 1, "max": 7}, ["original", "predicted", "mismatched"],
    )  # fmt: skip
    assert [q["id"] for q in design["questions"]] == ["Q1", "Q2", "Q3"] and design[
        "reference_conditions"
    ] == []


def test_export_condition_is_what_was_shown_at_that_position(app):
    w = Walker(app)
    w.complete()
    with app.app_context():
        s = get_session()
        shown = {
            (trial_index, position): condition
            for trial_index, position, condition in s.execute(
                select(Trial.trial_index, TrialSlot.position, Stimulus.condition)
                .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
                .join(Stimulus, Stimulus.id == TrialSlot.stimulus_pk)
                .join(Participant)
                .where(Participant.public_id == w.public_id(), Trial.check_id.is_(None))
            )
        }
        exported = {(r["trial_index"], r["position"]): r["condition"] for r in export_rows()}
    assert exported == shown and len(shown) == 45


def test_cli_init_db_load_stimuli_and_password(tmp_path, stimuli_dir, monkeypatch):
    app = create_app({"TESTING": True, "DATABASE_URL": f"sqlite:///{tmp_path / 'cli.db'}"})
    runner = app.test_cli_runner()
    assert runner.invoke(args=["init-db"]).exit_code == 0
    manifest = stimuli_dir / "manifest.json"
    first = runner.invoke(args=["load-stimuli", str(manifest)])
    assert first.exit_code == 0 and "all sha256 verified" in first.output
    again = runner.invoke(args=["load-stimuli", str(manifest)])
    assert again.exit_code == 0 and "nothing changed" in again.output
    other = write_stimulus_folder(tmp_path / "other", study_id="other")
    refused = runner.invoke(args=["load-stimuli", str(other)])
    assert refused.exit_code == 1 and "refusing to load 'other'" in refused.output
    missing = runner.invoke(args=["load-stimuli", str(tmp_path / "nope.json")])
    assert missing.exit_code == 1 and "no such manifest file" in missing.output
    monkeypatch.setenv("STUDY_RESEARCHER_PASSWORD", "from the environment")
    stored = runner.invoke(args=["set-researcher-password", "--username", "lab"])
    assert stored.exit_code == 0, stored.output
    monkeypatch.delenv("STUDY_RESEARCHER_PASSWORD")
    prompted = runner.invoke(args=["set-researcher-password"], input="typed password 1\ntyped password 1\n")
    assert prompted.exit_code == 0, prompted.output
    short = runner.invoke(args=["set-researcher-password"], input="short\nshort\n")
    assert short.exit_code == 1 and "at least 12 characters" in short.output
    with app.app_context():
        users = {r.username: r.password_hash for r in get_session().scalars(select(Researcher))}
    assert set(users) == {"lab", "researcher"}
    assert all("from the environment" not in h and h.startswith("scrypt:") for h in users.values())
    out = tmp_path / "empty.csv"
    assert runner.invoke(args=["export", str(out)]).exit_code == 0
    assert out.read_text().strip() == ",".join(CONTRACT_COLUMNS)
    app.extensions["study_db"].engine.dispose()


def test_definition_from_environment_is_validated(tmp_path, stimuli_dir, monkeypatch):
    bad = json.loads(DEFAULT_DEFINITION.read_text())
    bad["design"] = "Z"
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    monkeypatch.setenv("STUDY_DEFINITION", str(path))
    app = create_app({"TESTING": True, "DATABASE_URL": f"sqlite:///{tmp_path / 'd.db'}"})
    runner = app.test_cli_runner()
    runner.invoke(args=["init-db"])
    result = runner.invoke(args=["load-stimuli", str(stimuli_dir / "manifest.json")])
    assert result.exit_code == 1 and f"{path}: design: must be one of [" in result.output
    assert "got 'Z'" in result.output
    app.extensions["study_db"].engine.dispose()


def _typed(row: dict[str, str]) -> dict[str, object]:
    """A trials-file row with its numbers as numbers and empty fields as None, for the contract's check."""
    kinds = {c.name: c.type for c in TRIALS_SPEC}
    out: dict[str, object] = {}
    for name, value in row.items():
        if value == "":
            out[name] = None
        elif kinds[name] == "integer":
            out[name] = int(value)
        elif kinds[name] == "number":
            out[name] = float(value)
        else:
            out[name] = value
    return out


def test_the_trials_file_holds_the_playback_behind_each_page(app, runner, tmp_path):
    done = Walker(app)
    done.complete()
    playing = Walker(app)
    playing.start()
    playing.pass_sound_check()  # trial 0 played to the end, not answered
    out = tmp_path / "ratings.csv"
    result = runner.invoke(args=["export", "-o", str(out)])
    assert result.exit_code == 0 and "ratings.trials.csv" in result.output, result.output
    with (tmp_path / "ratings.trials.csv").open(encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == TRIALS_COLUMNS
        rows = list(reader)
    for line, row in enumerate(rows, start=2):
        assert row_problems(_typed(row), TRIALS_SCHEMA_FILE, source=f"ratings.trials.csv:{line}") == []
    mine = [r for r in rows if r["participant_id"] == done.public_id()]
    assert [int(r["trial_index"]) for r in mine] == list(range(17))
    assert [r["check_id"] for r in mine[15:]] == ["TC1", "TC2"] and not any(r["check_id"] for r in mine[:15])
    assert not any(r["position"] for r in rows)  # one playback per side-by-side page: no slot
    by_index = {int(r["trial_index"]): r for r in mine}
    assert by_index[15]["utterance_id"] == by_index[7]["utterance_id"]  # TC1 shows trial 7's figures
    for r in mine:
        duration_s = float(r["audio_duration_s"])
        assert (r["n_plays"], r["n_pauses"], r["n_hidden"], r["n_load_errors"]) == ("1", "0", "0", "0")
        assert r["first_play_at"] < r["first_end_at"] <= r["submitted_at"]
        assert float(r["complete_play_s"]) >= duration_s - LISTEN_TOLERANCE_S
        assert float(r["listened_s"]) == pytest.approx(duration_s + LISTEN_MARGIN_S, abs=1e-3)
        assert r["response_time_ms"] == "2500"
    assert float(by_index[15]["audio_duration_s"]) == 2.5  # the check's clip, not the utterance's audio
    theirs = [r for r in rows if r["participant_id"] == playing.public_id()]
    assert len(theirs) == 17 and theirs[0]["n_plays"] == "1" and theirs[0]["first_end_at"]
    assert theirs[0]["submitted_at"] == "" and theirs[0]["response_time_ms"] == ""
    assert all(r["n_plays"] == "0" and r["first_play_at"] == "" for r in theirs[1:])
    # the same file from the researcher page
    download = app.test_client().get("/researcher/trials.csv", headers=AUTH)
    assert download.status_code == 200 and list(csv.DictReader(io.StringIO(download.text))) == rows
