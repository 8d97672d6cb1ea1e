"""The predicted stimulus (issue 11): the network sees the utterance's audio and nothing else (no appended
silence), and the keyframe rate of the paper's post-processing is a named parameter, recorded in the
manifest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from generator import cli, stimuli
from generator import evaluate as ev
from generator.audio import check_wav, load_wav, n_frames_for_duration
from generator.bvh import read_bvh
from generator.checkpoint import load_checkpoint
from generator.infer import DEFAULT_KEYFRAME_FPS, InferError, generate_motion, predict_for_audio
from generator.rotations import euler_to_matrix_joints, geodesic_angle_deg
from generator.split import load_split
from generator.stimuli import StimuliConfig, StimuliError

FPS = 60.0


@pytest.fixture(scope="module")
def speech(demo_run) -> tuple[np.ndarray, int]:
    corpus, _ = demo_run
    wav = corpus / "speech" / f"{load_split(corpus).test[0]}.wav"
    sr = check_wav(wav).sr
    return load_wav(wav, sr=sr), sr


@pytest.mark.parametrize("postprocess", ["none", "paper", "savgol"])
def test_the_prediction_on_the_audios_frames_is_that_of_the_audio_alone(demo_run, speech, postprocess):
    """Tolerance 1e-9 degrees: the frames the network computes for the audio are exactly generate_motion's for
    the same audio; the display frames after the network's last one (less than one hop) hold its pose."""
    gen = load_checkpoint(demo_run[1])
    audio, sr = speech
    n = n_frames_for_duration(audio.size / sr, FPS)
    motion = predict_for_audio(gen, audio, sr=sr, fps=FPS, n_frames=n, postprocess=postprocess)
    alone = generate_motion(gen, audio, sr=sr, fps=FPS, postprocess=postprocess)
    assert motion.n_frames == n and alone.n_frames <= n
    held = n - alone.n_frames
    assert 1 <= held <= math.ceil(gen.preset.features.hop_s * FPS) + 1  # this utterance ends within a hop
    np.testing.assert_allclose(motion.values[: alone.n_frames], alone.values, rtol=0, atol=1e-9)
    at_network_rate = generate_motion(gen, audio, sr=sr, postprocess=postprocess)
    orders = gen.skeleton.rotation_orders
    last = euler_to_matrix_joints(at_network_rate.rotations_deg()[-1:], orders)
    tail = euler_to_matrix_joints(motion.rotations_deg()[alone.n_frames :], orders)  # after its last frame
    assert geodesic_angle_deg(tail, np.broadcast_to(last, tail.shape)).max(initial=0.0) < 1e-6


def test_asking_for_frames_beyond_the_audio_is_refused(demo_run, speech):
    gen = load_checkpoint(demo_run[1])
    audio, sr = speech
    n = n_frames_for_duration(audio.size / sr, FPS)
    with pytest.raises(InferError, match=rf"{n + 10} frames at 60 fps.*audio of {audio.size / sr:.3f} s"):
        predict_for_audio(gen, audio, sr=sr, fps=FPS, n_frames=n + 10, postprocess="none")


def test_keyframe_rate_is_recorded_in_the_manifest(stimulus_set, demo_run, tmp_path):
    _, manifest = stimulus_set
    assert manifest["generator"]["stimuli"]["keyframe_fps"] == DEFAULT_KEYFRAME_FPS == 10.0
    corpus, checkpoint = demo_run
    cfg = StimuliConfig(study_id="kf", n_utterances=2, keyframe_fps=4.0)
    slow = stimuli.make_stimuli(corpus, checkpoint, tmp_path / "kf", cfg, progress=False)
    assert slow["generator"]["stimuli"]["keyframe_fps"] == 4.0
    out, _ = stimulus_set
    sk = load_checkpoint(checkpoint).skeleton

    def mean_step_deg(path) -> float:  # mean frame-to-frame rotation: fewer keyframes, smoother motion
        m = euler_to_matrix_joints(read_bvh(path).rotations_deg(), sk.rotation_orders)
        return float(geodesic_angle_deg(m[1:], m[:-1]).mean())

    for utt in slow["utterances"]:
        name = utt["utterance"]
        at_4 = mean_step_deg(tmp_path / "kf" / "motion" / name / "predicted.bvh")
        at_10 = mean_step_deg(out / "motion" / name / "predicted.bvh")
        assert at_4 < at_10


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [("keyframe_fps", 0.0, "keyframe_fps must be > 0"), ("keyframe_fps", float("nan"), "keyframe_fps"),
     ("motion_decimals", -1, "motion_decimals"), ("motion_decimals", 2.5, "motion_decimals")],
)  # fmt: skip
def test_stimuli_config_checks_the_new_fields(field, value, message):
    with pytest.raises(StimuliError, match=message):
        StimuliConfig(study_id="x", **{field: value})


def test_the_commands_take_keyframe_fps(demo_run, tmp_path, monkeypatch):
    corpus, checkpoint = demo_run
    seen = {}

    def make_stimuli(dataset, ckpt, out, cfg, *, extras, video, force, progress):
        seen["stimuli"] = cfg
        return {"utterances": [], "conditions": [], "stimuli": [], "fps": 60.0}

    def evaluate(checkpoints, dataset_dir, *, cfg, progress):
        seen["evaluate"] = cfg
        raise StimuliError("stop here")  # an input error: exit status 1, after the options were read

    monkeypatch.setattr(stimuli, "make_stimuli", make_stimuli)
    monkeypatch.setattr(ev, "evaluate", evaluate)
    args = [str(corpus), "--checkpoint", str(checkpoint), "--keyframe-fps", "7.5", "--no-progress"]
    assert cli.main(["stimuli", *args, "-o", str(tmp_path / "s")]) == 0
    assert cli.main(["evaluate", *args, "-o", str(tmp_path / "e")]) == 1
    assert seen["stimuli"].keyframe_fps == 7.5 and seen["evaluate"].keyframe_fps == 7.5
    assert ev.EvalConfig().keyframe_fps == StimuliConfig(study_id="x").keyframe_fps == 10.0
