"""Video stimuli (issue 13; docs/manifest.md, kind `video`): check-stimuli reads every video with ffprobe and
names what differs from its manifest entry (container, codecs, frame rate, size, decoded frames, the video's,
its audio track's and the file's length against the utterance's audio), on small WebM and MP4 files made
with ffmpeg at test time (tests/video_files.py); and `stimuli --video` renders a set through the
participants' player (browser, slow).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from video_files import make_video, need_ffmpeg, write_speech, write_video_set

from contracts import MANIFEST_NAME
from generator.cli import main
from generator.files import sha256_file
from generator.manifest import check_stimuli
from generator.render import RenderConfig
from generator.stimuli import StimuliConfig, make_stimuli


@pytest.fixture(scope="module")
def video_set(tmp_path_factory) -> tuple[Path, dict]:
    need_ffmpeg()
    root = tmp_path_factory.mktemp("videos") / "set"
    return root, write_video_set(root)


def _copy(video_set, tmp_path: Path) -> tuple[Path, dict]:
    folder, manifest = video_set
    shutil.copytree(folder, tmp_path / "set")
    return tmp_path / "set", json.loads(json.dumps(manifest))


def _save(folder: Path, manifest: dict) -> Path:
    (folder / MANIFEST_NAME).write_text(json.dumps(manifest))
    return folder


def test_webm_and_mp4_stimuli_pass_check_stimuli(video_set, capsys):
    folder, manifest = video_set
    assert {(s["container"], s["video_codec"], s["audio_codec"]) for s in manifest["stimuli"]} == {
        ("webm", "vp9", "opus"), ("mp4", "h264", "aac"),
    }  # fmt: skip
    assert check_stimuli(folder) == []
    assert main(["check-stimuli", str(folder)]) == 0
    assert "all 6 files match the manifest" in capsys.readouterr().out


def test_a_listed_frame_count_or_size_that_differs_is_named(video_set, tmp_path):
    folder, manifest = _copy(video_set, tmp_path)
    first, second = manifest["stimuli"][0], manifest["stimuli"][1]
    first |= {"n_frames": 61, "duration_s": 61 / 30}  # still within a frame of the audio: the contract holds
    second |= {"width": 320}
    problems = check_stimuli(_save(folder, manifest))
    assert problems == [
        f"{folder / first['path']}: 60 video frames, expected 61 at 30 fps",
        f"{folder / second['path']}: frames of 160x120, expected 320x120",
    ]


def test_container_and_codecs_are_each_named(video_set, tmp_path):
    folder, manifest = _copy(video_set, tmp_path)
    webm = manifest["stimuli"][0]
    (folder / webm["path"]).rename(folder / webm["path"].replace(".webm", ".mp4"))
    webm |= {"path": webm["path"].replace(".webm", ".mp4"), "container": "mp4", "video_codec": "h264",
             "audio_codec": "aac"}  # fmt: skip
    problems = check_stimuli(_save(folder, manifest))
    path = folder / webm["path"]
    assert problems == [
        f"{path}: a matroska,webm file, the manifest says mp4",
        f"{path}: vp9 + opus, the manifest says h264 + aac",
    ]


def test_a_video_whose_audio_track_is_not_its_utterances_length_is_named(video_set, tmp_path):
    folder, manifest = _copy(video_set, tmp_path)
    stim = manifest["stimuli"][0]  # utt_0000: 2.0 s of speech, 60 frames
    short = write_speech(tmp_path / "short.wav", 1.5)
    make_video(folder / stim["path"], short, n_frames=60, container="webm")
    stim["sha256"] = sha256_file(folder / stim["path"])
    problems = check_stimuli(_save(folder, manifest))
    assert problems == [
        f"{folder / stim['path']}: its audio lasts 1.5000 s, the speech 2.0000 s (more than one frame, "
        "0.0333 s, apart)"
    ]


def test_a_video_at_another_frame_rate_is_named(video_set, tmp_path):
    folder, manifest = _copy(video_set, tmp_path)
    stim = manifest["stimuli"][0]
    make_video(folder / stim["path"], folder / "audio" / "utt_0000.wav", n_frames=50, fps=25.0)
    stim |= {"sha256": sha256_file(folder / stim["path"]), "fps": 25.0, "n_frames": 50, "duration_s": 2.0}
    assert check_stimuli(_save(folder, manifest)) == []  # a video's rate is its own
    stim |= {"fps": 30.0, "n_frames": 60}  # listed as what it is not
    problems = check_stimuli(_save(folder, manifest))
    assert problems[:2] == [
        f"{folder / stim['path']}: 25 fps in the file, the manifest says 30",
        f"{folder / stim['path']}: 50 video frames, expected 60 at 30 fps",
    ]


def test_a_file_that_is_no_video_and_a_changed_video_are_named(video_set, tmp_path):
    folder, manifest = _copy(video_set, tmp_path)
    broken, changed = manifest["stimuli"][0], manifest["stimuli"][1]
    (folder / broken["path"]).write_bytes(b"not a video")
    broken["sha256"] = sha256_file(folder / broken["path"])
    data = bytearray((folder / changed["path"]).read_bytes())
    data[len(data) // 2] ^= 1
    (folder / changed["path"]).write_bytes(bytes(data))
    problems = check_stimuli(_save(folder, manifest))
    assert problems[0].startswith(f"{folder / broken['path']}: ffprobe cannot read it")
    assert any(p.startswith(f"{folder / changed['path']}: sha256 is ") for p in problems)


# ------------------------------------------------------------------ rendered by the participants' player


@pytest.mark.browser
@pytest.mark.slow  # three videos of one utterance, drawn frame by frame in software WebGL
def test_stimuli_video_renders_every_stimulus_with_its_audio(demo_run, tmp_path):
    if shutil.which("chromium") is None:
        pytest.skip("Debian's chromium is not installed (make system-packages)")
    need_ffmpeg()
    corpus, checkpoint = demo_run
    video = RenderConfig(160, 90, figure="sticks", video_format="mp4")
    out = tmp_path / "videos"
    manifest = make_stimuli(corpus, checkpoint, out, StimuliConfig(study_id="v", n_utterances=1), video=video,
                            progress=False)  # fmt: skip
    assert check_stimuli(out) == []
    assert {s["kind"] for s in manifest["stimuli"]} == {"video"} and len(manifest["stimuli"]) == 3
    (utterance,) = manifest["utterances"]
    for stim in manifest["stimuli"]:
        assert stim["path"] == f"video/{utterance['utterance']}/{stim['condition']}.mp4"
        assert (stim["width"], stim["height"], stim["video_codec"], stim["audio_codec"]) == (
            160,
            90,
            "h264",
            "aac",
        )
        assert stim["n_frames"] == round(utterance["duration_s"] * stim["fps"])
    assert not (out / "motion").exists()  # the motion files are not part of a video set
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == sorted(
        [MANIFEST_NAME, utterance["audio"]["path"], *(s["path"] for s in manifest["stimuli"])]
    )
