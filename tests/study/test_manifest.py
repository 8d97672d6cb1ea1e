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
from study.definition import DEFAULT_DEFINITION
from study.files import sha256_file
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
        lambda d: d.update(schema_version=3),
        "schema_version: this app reads versions 1 and 2, got 3",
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


def test_a_definition_may_use_some_of_the_manifests_conditions(sqlite_app, systems_dir, tmp_path):
    """The paper's three conditions run on a set of five (the demo's systems set), and a version-1
    manifest (the paper's three names) still loads, upgraded to version 2 in memory."""
    with sqlite_app.app_context():
        assert "loaded study 'systems'" in load_stimuli(systems_dir / "manifest.json", replace=True)
        v1 = write_stimulus_folder(tmp_path / "v1", study_id="v1")
        data = json.loads(v1.read_text())
        data["schema_version"] = 1
        data["conditions"] = [c["name"] for c in data["conditions"]]
        for s in data["stimuli"]:
            s.pop("kind")
        v1.write_text(json.dumps(data))
        assert "loaded study 'v1'" in load_stimuli(v1, replace=True)
        stored = get_session().scalars(select(Study).where(Study.study_id == "v1")).one()
        assert stored.manifest["schema_version"] == 2 and stored.protocol == "side-by-side"
        assert [c["role"] for c in stored.manifest["conditions"]] == ["natural", "system", "mismatched"]


def _definition(tmp_path: Path, name: str, change) -> Path:
    raw = json.loads((DEFAULT_DEFINITION.parent / f"{name}.json").read_text(encoding="utf-8"))
    change(raw)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(raw))
    return path


FIT_BREAKS = {
    "a condition the manifest lacks": (
        "genea-sliders",
        lambda d: (d["conditions"].append("gan"), d["groups"][1]["conditions"].append("gan")),
        "conditions: the study definition uses ['original', 'mismatched', 'predicted', 'rnn', 'untrained', "
        "'gan']; the manifest has",
    ),
    "a hidden reference that is a system": (
        "genea-sliders",
        lambda d: d.update(reference_conditions=["predicted"]),
        "reference_conditions: 'predicted' is a hidden reference, but the manifest",
    ),
    "more pages than utterances": (
        "pairwise",
        lambda d: (d.update(n_trials=24), d["attention_checks"][0].update(after_n_trials=6)),
        "utterances: the study definition shows n_trials = 24 pages, each a different utterance, the "
        "manifest has 15",
    ),
}


@pytest.mark.parametrize("name, change, message", FIT_BREAKS.values(), ids=FIT_BREAKS.keys())
def test_a_manifest_that_does_not_fit_the_definition_is_refused(
    sqlite_app, systems_dir, tmp_path, name, change, message
):
    path = _definition(tmp_path, name, change)
    with sqlite_app.app_context(), pytest.raises(ManifestError) as info:
        load_stimuli(systems_dir / "manifest.json", definition_path=path, replace=True)
    assert message in str(info.value)


def test_a_side_by_side_page_does_not_mix_motion_and_video(sqlite_app, tmp_path):
    folder = tmp_path / "mixed"
    manifest = write_stimulus_folder(folder, study_id="mixed")
    data = json.loads(manifest.read_text())
    stim = data["stimuli"][1]  # utt_0000/predicted as a video (the study checks its hash, not its codec)
    video = folder / "video" / "utt_0000" / "predicted.webm"
    video.parent.mkdir(parents=True)
    video.write_bytes(b"\x1aE\xdf\xa3 not decoded by the study")
    n_frames = round(stim["duration_s"] * 30)
    stim.update(kind="video", path="video/utt_0000/predicted.webm", sha256=sha256_file(video), fps=30.0,
                n_frames=n_frames, duration_s=n_frames / 30, container="webm", video_codec="vp9",
                audio_codec="opus", width=160, height=120)  # fmt: skip
    manifest.write_text(json.dumps(data))
    with sqlite_app.app_context(), pytest.raises(ManifestError) as info:
        load_stimuli(manifest, replace=True)
    assert "stimuli: a side-by-side page plays all its figures on one clock" in str(info.value)
    assert "['motion', 'video']" in str(info.value)
