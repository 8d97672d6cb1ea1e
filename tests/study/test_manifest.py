"""`load-stimuli`: the manifest schema and every sha256 checked with errors naming file and field; loading is
idempotent, and a different study is refused on a database that runs one unless --replace.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from sqlalchemy import func, select

from study.db import get_session
from study.manifest import ManifestError, load_stimuli
from study.models import Stimulus, Study
from study.testing import write_stimulus_folder


@pytest.fixture
def folder(tmp_path: Path, stimuli_dir: Path) -> Path:
    """A private copy of the fixture stimuli that a test may break."""
    dest = tmp_path / "stim"
    shutil.copytree(stimuli_dir, dest)
    return dest


def _edit(folder: Path, change) -> Path:
    path = folder / "manifest.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    return path


BREAKS = {
    "schema version": (
        lambda d: d.update(schema_version=2),
        "schema_version: this app reads version 1, got 2",
    ),
    "missing study id": (lambda d: d.pop("study_id"), "study_id: is missing"),
    "fps not a number": (lambda d: d.update(fps="60"), "fps: expected int or float, got str '60'"),
    "unknown condition": (
        lambda d: d["stimuli"][0].update(condition="baseline"),
        "stimuli[0].condition: 'baseline' is not one of",
    ),
    "bad sha256": (lambda d: d["stimuli"][4].update(sha256="a" * 64), "stimuli[4].sha256: motion/"),
    "short sha256": (
        lambda d: d["utterances"][1]["audio"].update(sha256="abc"),
        "utterances[1].audio.sha256",
    ),
    "path escapes": (
        lambda d: d["stimuli"][0].update(path="../../etc/passwd"),
        "stimuli[0].path: must be a relative",
    ),
    "missing file": (lambda d: d["stimuli"][2].update(path="motion/none.bvh"), "stimuli[2].path: file"),
    "donor is itself": (lambda d: d["stimuli"][2].update(donor="utt_0000"), "stimuli[2].donor: a mismatched"),
    "donor on original": (
        lambda d: d["stimuli"][0].update(donor="utt_0003"),
        "stimuli[0].donor: only mismatched",
    ),
    "duration off": (lambda d: d["stimuli"][0].update(duration_s=9.0), "stimuli[0].duration_s: is 9.0"),
    "too few utterances": (
        lambda d: d["utterances"].pop(),
        "utterances: the study definition has n_trials = 15",
    ),
    "stimulus missing": (lambda d: d["stimuli"].pop(1), "stimuli: no stimulus for ['utt_0000/predicted']"),
    "n_frames a bool": (lambda d: d["stimuli"][0].update(n_frames=True), "stimuli[0].n_frames: expected int"),
}


@pytest.mark.parametrize("change, message", BREAKS.values(), ids=BREAKS.keys())
def test_broken_manifest_is_refused_naming_file_and_field(sqlite_app, folder, change, message):
    path = _edit(folder, change)
    with sqlite_app.app_context():
        before = get_session().scalar(select(func.count()).select_from(Stimulus))
        with pytest.raises(ManifestError) as info:
            load_stimuli(path)
        assert str(path) in str(info.value) and message in str(info.value)
        assert get_session().scalar(select(func.count()).select_from(Stimulus)) == before


def test_not_json_names_the_line(sqlite_app, folder):
    path = folder / "manifest.json"
    path.write_text('{\n  "schema_version": 1,\n  oops\n}')
    with sqlite_app.app_context(), pytest.raises(ManifestError, match=r"manifest.json:3: not valid JSON"):
        load_stimuli(path)


def test_loading_the_same_manifest_again_changes_nothing(app, stimuli_dir):
    with app.app_context():
        message = load_stimuli(stimuli_dir / "manifest.json")
        assert "nothing changed" in message
        assert get_session().scalar(select(func.count()).select_from(Stimulus)) == 45
        assert get_session().scalar(select(func.count()).select_from(Study)) == 1


def test_another_study_needs_replace_and_keeps_the_old_one(app, tmp_path):
    other = write_stimulus_folder(tmp_path / "other", study_id="second")
    with app.app_context():
        with pytest.raises(
            ManifestError, match="the database runs study 'fixture'; refusing to load 'second'"
        ):
            load_stimuli(other)
        assert "loaded study 'second'" in load_stimuli(other, replace=True)
        s = get_session()
        assert s.scalars(select(Study.study_id).where(Study.is_active)).all() == ["second"]
        assert s.scalar(select(func.count()).select_from(Study)) == 2


def test_changed_files_under_the_same_study_id_are_refused(app, folder):
    # a different manifest (here: another created_utc) claiming the loaded study's id
    path = _edit(folder, lambda d: d.update(created_utc="2027-01-01T00:00:00Z"))
    with app.app_context(), pytest.raises(ManifestError, match="already loaded from a different manifest"):
        load_stimuli(path)
