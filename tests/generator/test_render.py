"""`python -m generator render` (generator/render.py): a demo trial rendered by the participants' player lasts
its audio, has a frame per motion frame and moves; the same inputs give the same bytes; a stimulus folder
becomes its videos and their index; bad inputs are refused, naming the file and the numbers, before any
browser starts and without touching what is already there."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from generator.bvh import write_bvh
from generator.cli import main
from generator.democorpus import DemoConfig, synthesize
from generator.render_page import CHROMIUM, THREE_DIR
from study.testing import write_stimulus_folder

TRIAL_S = 2.0
FPS = DemoConfig().fps  # 60
BACKGROUND_RGB = np.array([0xE4, 0xE4, 0xE2])  # the stage's scene background (static/js/player/stage.js)


def _renderer_or_skip() -> None:
    for path, how in (
        (CHROMIUM, "`make system-packages` installs Debian's chromium"),
        (THREE_DIR / "build" / "three.module.js", "`npm ci` installs three.js"),
    ):
        if not path.exists():
            pytest.skip(f"{path} is absent: {how}")
    if shutil.which("ffmpeg") is None or shutil.which("ffprobe") is None:
        pytest.skip("ffmpeg is absent: `apt-get install ffmpeg` (`make system-packages`)")


@pytest.fixture(scope="module")
def demo_trial(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 2 s trial on the demo corpus's 51-joint skeleton at 60 fps: one speech and three different motions,
    each (n_frames - 1) / fps = 2 s long."""
    root = tmp_path_factory.mktemp("trial")
    files: dict[str, Path] = {}
    for k, position in enumerate(("left", "centre", "right")):
        audio, motion = synthesize(TRIAL_S, cfg=DemoConfig(), rng=np.random.default_rng(k))
        files[position] = root / f"{position}.bvh"
        write_bvh(motion, files[position])
        if k == 0:
            files["speech"] = root / "speech.wav"
            sf.write(files["speech"], audio, DemoConfig().sr, subtype="PCM_16")
    return files


def ffprobe(path: Path) -> dict:
    """Streams (by type) and format of a video, its video frames counted by decoding."""
    out = subprocess.run(
        [
            "ffprobe",
            "-v",
            "error",
            "-count_frames",
            "-of",
            "json",
            "-show_streams",
            "-show_format",
            str(path),
        ],
        capture_output=True,
        check=True,
    ).stdout
    info = json.loads(out)
    return {"streams": {s["codec_type"]: s for s in info["streams"]}, "format": info["format"]}


def decoded_frames(path: Path, width: int, height: int) -> np.ndarray:
    """Every video frame, decoded by ffmpeg and scaled to width x height: (F, height, width, 3) RGB."""
    raw = subprocess.run(
        ["ffmpeg", "-v", "error", "-i", str(path), "-vf", f"scale={width}:{height}", "-f", "rawvideo",
         "-pix_fmt", "rgb24", "-"],
        capture_output=True,
        check=True,
    ).stdout  # fmt: skip
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3).astype(np.int16)


def decoded_audio_s(path: Path) -> float:
    """The audio's length as decoded (Opus's pre-skip and end trim applied), at 48 kHz."""
    pcm = subprocess.run(
        [
            "ffmpeg",
            "-v",
            "error",
            "-i",
            str(path),
            "-map",
            "0:a:0",
            "-f",
            "s16le",
            "-ac",
            "1",
            "-ar",
            "48000",
            "-",
        ],
        capture_output=True,
        check=True,
    ).stdout
    return len(pcm) / 2 / 48000


@pytest.mark.browser
@pytest.mark.slow  # 120 frames of three figures in software WebGL: tens of seconds on two cores
def test_a_rendered_demo_trial_lasts_its_audio_and_shows_three_moving_figures(
    demo_trial, tmp_path: Path
) -> None:
    _renderer_or_skip()
    out = tmp_path / "trial.mp4"
    argv = [str(demo_trial[k]) for k in ("speech", "left", "centre", "right")]
    assert main(["render", *argv, "-o", str(out), "--size", "960x180", "--no-progress"]) == 0
    info = ffprobe(out)
    video, audio = info["streams"]["video"], info["streams"]["audio"]
    assert (video["codec_name"], audio["codec_name"]) == ("h264", "aac")
    assert (video["width"], video["height"]) == (960, 180)
    n_expected = round(TRIAL_S * FPS)  # one video frame per motion frame interval: 120
    assert int(video["nb_read_frames"]) == n_expected
    frame_s = 1 / FPS
    for what, seconds in (("video", video["duration"]), ("audio", audio["duration"])):
        assert abs(float(seconds) - TRIAL_S) <= frame_s, (
            f"the {what} lasts {seconds} s, the speech {TRIAL_S} s"
        )
    frames = decoded_frames(out, 480, 90)  # (120, 90, 480, 3)
    assert frames.shape[0] == n_expected
    thirds = np.array_split(np.arange(frames.shape[2]), 3)
    figure = np.abs(frames - BACKGROUND_RGB).max(axis=3) > 80  # (F, H, W): the slate figure on light grey
    for k, columns in enumerate(thirds):
        counts = figure[:, :, columns].sum(axis=(1, 2))
        assert counts.min() > 150, f"figure {k}: only {counts.min()} figure pixels in some frame"
        # Each figure moves: its pixels change over the trial, and from most frames to the next.
        changed = np.abs(frames[0, :, columns] - frames[n_expected // 2, :, columns]).max(axis=2) > 40
        assert changed.sum() > 100, f"figure {k} barely changed between 0 s and 1 s: {changed.sum()} pixels"
        steps = np.abs(np.diff(frames[:, :, columns], axis=0)).max(axis=(1, 2, 3))  # (F - 1,)
        assert (steps > 20).mean() > 0.5, (
            f"figure {k}: {np.mean(steps > 20):.0%} of frames differ from the last"
        )


@pytest.mark.browser
@pytest.mark.slow  # two renders of a 2 s stimulus
def test_the_same_stimulus_renders_to_the_same_webm_bytes(demo_trial, tmp_path: Path) -> None:
    _renderer_or_skip()
    outs = [tmp_path / "a.webm", tmp_path / "b.webm"]
    for out in outs:
        argv = [str(demo_trial["speech"]), str(demo_trial["centre"]), "-o", str(out)]
        assert main(["render", *argv, "--size", "160x120", "--no-progress"]) == 0
    assert outs[0].read_bytes() == outs[1].read_bytes()
    info = ffprobe(outs[0])
    assert (info["streams"]["video"]["codec_name"], info["streams"]["audio"]["codec_name"]) == ("vp9", "opus")
    assert int(info["streams"]["video"]["nb_read_frames"]) == round(TRIAL_S * FPS)
    assert abs(decoded_audio_s(outs[0]) - TRIAL_S) <= 1 / FPS


@pytest.mark.browser
@pytest.mark.slow  # two trials and one stimulus of a stimulus folder
def test_a_stimulus_folder_becomes_its_videos_and_their_index(tmp_path: Path) -> None:
    _renderer_or_skip()
    folder = tmp_path / "stimuli"
    write_stimulus_folder(folder, n_utterances=2)
    manifest = json.loads((folder / "manifest.json").read_text())
    out = tmp_path / "videos"
    args = ["render", str(folder), "-o", str(out), "--size", "192x108", "--no-progress", "--per", "trial"]
    assert main([*args, "--arrangement", "predicted,mismatched,original"]) == 0
    index = json.loads((out / "videos.json").read_text())
    utterances = sorted(u["utterance"] for u in manifest["utterances"])
    trial_paths = [out / "trials" / u / "predicted-mismatched-original.mp4" for u in utterances]
    assert [Path(v["path"]) for v in index["videos"]] == trial_paths
    for entry, utterance in zip(index["videos"], manifest["utterances"], strict=True):
        assert entry["conditions"] == ["predicted", "mismatched", "original"]
        assert entry["figures"] == 3
        n_frames = round(utterance["duration_s"] * manifest["fps"])
        assert int(ffprobe(Path(entry["path"]))["streams"]["video"]["nb_read_frames"]) == n_frames
    # A later run adds the stimuli's videos; the index keeps the trials it listed.
    assert main(["render", str(folder), "-o", str(out), "--size", "192x108", "--no-progress",
                 "--per", "stimulus", "--format", "webm"]) == 0  # fmt: skip
    index = json.loads((out / "videos.json").read_text())
    stimulus_paths = [
        out / "stimuli" / u / f"{c}.webm"
        for u in utterances
        for c in (x["name"] for x in manifest["conditions"])
    ]
    assert sorted(Path(v["path"]) for v in index["videos"]) == sorted(trial_paths + stimulus_paths)
    assert all(path.is_file() for path in trial_paths + stimulus_paths)


# ---------------------------------------------------------------------------------------------------------
# Bad input: refused before a browser starts, in one line naming the file and the numbers.


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(["render", *argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


def test_missing_speech_is_named(demo_trial, tmp_path: Path, capsys) -> None:
    absent = tmp_path / "absent.wav"
    err = _fails([str(absent), str(demo_trial["left"]), "-o", str(tmp_path / "x.mp4")], capsys)
    assert f"{absent}: cannot be read" in err
    assert not (tmp_path / "x.mp4").exists()


def test_a_motion_of_another_length_is_refused_with_both_durations(
    demo_trial, tmp_path: Path, capsys
) -> None:
    _, motion = synthesize(3.0, cfg=DemoConfig(), rng=np.random.default_rng(7))
    longer = tmp_path / "longer.bvh"
    write_bvh(motion, longer)
    argv = [str(demo_trial["speech"]), str(demo_trial["left"]), str(longer), str(demo_trial["right"])]
    err = _fails([*argv, "-o", str(tmp_path / "x.mp4")], capsys)
    assert f"{longer}: 181 frames at 60 fps last 3.000 s, the speech {demo_trial['speech']} 2.000 s" in err


def test_motions_at_different_frame_rates_are_refused(demo_trial, tmp_path: Path, capsys) -> None:
    _, motion = synthesize(TRIAL_S, cfg=DemoConfig(fps=30), rng=np.random.default_rng(8))
    slow = tmp_path / "slow.bvh"
    write_bvh(motion, slow)
    argv = [str(demo_trial["speech"]), str(demo_trial["left"]), str(slow), str(demo_trial["right"])]
    err = _fails([*argv, "-o", str(tmp_path / "x.mp4")], capsys)
    assert f"{slow}: 30 fps, but {demo_trial['left']} has 60" in err


@pytest.mark.parametrize(
    ("inputs", "options", "message"),
    [
        (("left", "centre"), [], "render takes SPEECH.wav and 1 or 3 BVH files, or one stimulus folder"),
        (("left",), ["--size", "321x180"], "video width 321 px: must be even"),
        (("left",), ["-o", "{tmp}/clip.avi"], "clip.avi: the video's name must end in .mp4 or .webm"),
    ],
)
def test_a_call_that_can_make_no_video_is_refused(
    demo_trial, tmp_path, capsys, inputs, options, message
) -> None:
    options = [option.replace("{tmp}", str(tmp_path)) for option in options]
    if "-o" not in options:
        options += ["-o", str(tmp_path / "x.mp4")]
    argv = [str(demo_trial["speech"]), *(str(demo_trial[k]) for k in inputs), *options]
    assert message in _fails(argv, capsys)
    assert list(tmp_path.iterdir()) == []


def test_an_existing_video_is_kept_without_force(demo_trial, tmp_path: Path, capsys) -> None:
    out = tmp_path / "done.mp4"
    out.write_bytes(b"an earlier video")
    err = _fails([str(demo_trial["speech"]), str(demo_trial["left"]), "-o", str(out)], capsys)
    assert f"{out}: already there (--force replaces)" in err
    assert out.read_bytes() == b"an earlier video"


def test_a_folder_without_manifest_or_with_a_bad_arrangement_is_refused(tmp_path: Path, capsys) -> None:
    err = _fails([str(tmp_path), "-o", str(tmp_path / "videos")], capsys)
    assert f"{tmp_path} is not a usable stimulus folder: {tmp_path / 'manifest.json'}: missing" in err
    folder = tmp_path / "stimuli"
    write_stimulus_folder(folder, n_utterances=2)
    err = _fails([str(folder), "-o", str(tmp_path / "videos"), "--arrangement", "original,predicted"], capsys)
    assert "--arrangement 'original,predicted': must name each of original, predicted, mismatched once" in err
    assert not (tmp_path / "videos").exists()
