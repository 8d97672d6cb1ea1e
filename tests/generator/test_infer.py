"""Inference (generator/infer.py): checkpoints of 3- and 6-channel skeletons -> BVH files read_bvh reads back;
silence, 0.1 s and any sample rate; post-processing; the generate command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
import torch
from scipy.signal import savgol_filter

from generator import cli, infer
from generator.audio import FeatureConfig, mfcc
from generator.bvh import Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import CheckpointError, load_checkpoint
from generator.infer import (
    DEFAULT_KEYFRAME_FPS,
    DEFAULT_SAVGOL_WINDOW_S,
    InferError,
    generate_motion,
    keyframe_indices,
    predict,
    slerp_keyframes,
)
from generator.model import ModelConfig
from generator.presets import LEG_JOINTS_PATTERN, Preset, TargetConfig, TrainConfig
from generator.rotations import (
    euler_to_matrix_joints,
    geodesic_angle_deg,
    matrix_to_quat,
    matrix_to_sixd,
    quat_continuity,
    quat_normalize,
    quat_to_matrix,
    sixd_to_matrix,
)
from generator.split import SplitConfig
from generator.targets import decode_euler, decode_matrices, matrices_to_euler
from generator.train import train

SR = 16000
FPS_BVH = 60.0
NAMES = ("Hips", "Spine", "Neck", "RightArm", "RightForeArm", "LeftUpLeg", "LeftLeg")
PARENTS = (-1, 0, 1, 1, 3, 0, 5)
OFFSETS = ((0, 90, 0), (0, 10, 0), (0, 30, 0), (-15, 25, 0), (-28, 0, 0), (9, -5, 0), (0, -42, 0))


def _skeleton(six_channels_everywhere: bool) -> Skeleton:
    pos = ("Xposition", "Yposition", "Zposition")
    rot = ("Zrotation", "Xrotation", "Yrotation")
    other = ("Yrotation", "Xrotation", "Zrotation")  # a second rotation order in one file
    channels = tuple(
        (pos + rot) if j == 0 or six_channels_everywhere else (other if j % 2 else rot)
        for j in range(len(NAMES))
    )
    ends = tuple(
        np.array([0.0, 5.0, 0.0]) if name in ("Neck", "RightForeArm", "LeftLeg") else None for name in NAMES
    )
    return Skeleton(NAMES, np.array(PARENTS), np.array(OFFSETS, dtype=float), channels, ends)


def write_tiny_dataset(root: Path, *, six_channels_everywhere: bool, n: int = 6, seed: int = 0) -> Path:
    """n utterances of 1-1.6 s: tone bursts whose loudness drives the arm; paper layout (speech/, motion/)."""
    rng = np.random.default_rng(seed)
    sk = _skeleton(six_channels_everywhere)
    (root / "speech").mkdir(parents=True)
    (root / "motion").mkdir()
    for i in range(n):
        duration_s = 1.0 + 0.1 * i
        t = np.arange(int(duration_s * SR)) / SR
        envelope = 0.5 + 0.5 * np.sin(2 * np.pi * (1.5 + 0.2 * i) * t)
        wav = (0.3 * envelope * np.sin(2 * np.pi * 220 * t) + 0.01 * rng.standard_normal(t.size)).astype(
            np.float32
        )
        sf.write(root / "speech" / f"utt{i:02d}.wav", wav, SR)
        n_frames = int(round(duration_s * FPS_BVH)) + 1
        tm = np.arange(n_frames) / FPS_BVH
        env_m = 0.5 + 0.5 * np.sin(2 * np.pi * (1.5 + 0.2 * i) * tm)
        euler = rng.normal(0, 1.0, (n_frames, len(NAMES), 3))
        euler[:, 3, 0] += 60 * env_m  # arm raise follows loudness
        euler[:, 4, 1] += 40 * env_m
        euler[:, 0, 0] += 175 + 10 * env_m  # the root crosses +-180: a wrap in the file
        euler[:, 0, 0] = (euler[:, 0, 0] + 180) % 360 - 180
        values = np.zeros((n_frames, sk.n_channels))
        template = Motion(sk, 1 / FPS_BVH, values[:1])
        motion = template.with_rotations(euler, root_positions=np.tile([1.0, 90.0, 2.0], (n_frames, 1)))
        if six_channels_everywhere:  # non-root position channels repeat the offsets, as exporters write them
            vals = motion.values.copy()
            for j in range(1, sk.n_joints):
                cols = sk.position_columns[j]
                vals[:, cols] = sk.offsets[j]
            motion = motion.with_values(vals)
        write_bvh(motion, root / "motion" / f"utt{i:02d}.bvh")
    return root


def tiny_preset(**target) -> Preset:
    return Preset(
        "tiny",
        features=FeatureConfig(hop_s=0.02, window_s=0.025, context=3),
        model=ModelConfig(hidden_units=16),
        train=TrainConfig(epochs=1, batch_size=2),
        target=TargetConfig(**target),
        split=SplitConfig(n_test=1, val_fraction=0.2, seed=0),
    )


@pytest.fixture(scope="module", params=[False, True], ids=["3-channel", "6-channel"])
def checkpoint(request, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("tiny")
    data = write_tiny_dataset(root / "data", six_channels_everywhere=request.param)
    result = train(data, tiny_preset(), root / "run", seed=0, progress=False)
    return result.best_path


def _speech(duration_s: float, sr: int = SR) -> np.ndarray:
    t = np.arange(int(round(duration_s * sr))) / sr
    return (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 2 * t))).astype(np.float32)


@pytest.mark.parametrize("postprocess", ["paper", "savgol", "none"])
def test_generated_bvh_reads_back(checkpoint: Path, tmp_path: Path, postprocess: str) -> None:
    gen = load_checkpoint(checkpoint)
    motion = generate_motion(gen, _speech(1.5), sr=SR, postprocess=postprocess)
    assert motion.fps == pytest.approx(gen.fps)
    assert motion.n_frames == 1 + int(1.5 * SR) // gen.preset.features.hop_length
    path = tmp_path / "out.bvh"
    write_bvh(motion, path)
    back = read_bvh(path, frame_count="error")
    assert back.skeleton.names == gen.skeleton.names
    assert back.skeleton.channels == gen.skeleton.channels
    assert back.n_frames == motion.n_frames
    np.testing.assert_allclose(back.values, motion.values, atol=1e-5)
    # not predicted: the root position and the non-root position channels hold the template pose
    template = gen.template.values[0]
    pos_cols = gen.skeleton.position_columns[gen.skeleton.position_columns >= 0]
    np.testing.assert_allclose(
        back.values[:, pos_cols],
        np.broadcast_to(template[pos_cols], (back.n_frames, pos_cols.size)),
        atol=1e-5,
    )


def test_postprocess_smooths(checkpoint: Path) -> None:
    gen = load_checkpoint(checkpoint)
    audio = _speech(2.0)
    jerk = {}
    for pp in ("none", "paper", "savgol"):
        m = euler_to_matrix_joints(
            generate_motion(gen, audio, sr=SR, postprocess=pp).rotations_deg(), gen.skeleton.rotation_orders
        )
        jerk[pp] = geodesic_angle_deg(m[1:], m[:-1]).mean()  # mean frame-to-frame rotation
    assert jerk["paper"] < jerk["none"] and jerk["savgol"] < jerk["none"]


def test_silence_short_audio_and_other_rates(checkpoint: Path) -> None:
    gen = load_checkpoint(checkpoint)
    silence = generate_motion(gen, np.zeros(SR, dtype=np.float32), sr=SR)
    assert np.isfinite(silence.values).all() and silence.n_frames == 1 + SR // gen.preset.features.hop_length
    short = generate_motion(gen, _speech(0.1), sr=SR)
    assert np.isfinite(short.values).all() and short.n_frames == 1 + 1600 // gen.preset.features.hop_length
    at_44k = generate_motion(gen, _speech(1.0, 44100), sr=44100)
    at_16k = generate_motion(gen, _speech(1.0), sr=SR)
    assert at_44k.n_frames == at_16k.n_frames
    stereo = generate_motion(gen, np.stack([_speech(1.0)] * 2, axis=1), sr=SR, postprocess="none")
    np.testing.assert_allclose(
        stereo.values, generate_motion(gen, _speech(1.0), sr=SR, postprocess="none").values, atol=1e-6
    )
    at_60 = generate_motion(gen, _speech(1.0), sr=SR, fps=60.0)
    assert at_60.fps == pytest.approx(60.0) and at_60.n_frames == 61


def test_bad_audio_and_options(checkpoint: Path) -> None:
    gen = load_checkpoint(checkpoint)
    with pytest.raises(InferError, match="0 samples"):
        generate_motion(gen, np.zeros(0, dtype=np.float32), sr=SR)
    with pytest.raises(InferError, match="non-finite"):
        generate_motion(gen, np.full(1000, np.nan, dtype=np.float32), sr=SR)
    with pytest.raises(InferError, match="shape"):
        generate_motion(gen, np.zeros((2, 3, 4), dtype=np.float32), sr=SR)
    with pytest.raises(InferError, match="postprocess"):
        generate_motion(gen, _speech(0.5), sr=SR, postprocess="blur")  # type: ignore[arg-type]
    with pytest.raises(InferError, match="fps"):
        generate_motion(gen, _speech(0.5), sr=SR, fps=0.0)


def test_bad_checkpoint_files(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt"):
        load_checkpoint(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="not a generator checkpoint"):
        load_checkpoint(other)


def test_generate_command(checkpoint: Path, tmp_path: Path) -> None:
    wav = tmp_path / "speech.wav"
    sf.write(wav, _speech(1.2, 22050), 22050)
    out = tmp_path / "out" / "gesture.bvh"
    argv = ["generate", str(wav), "--checkpoint", str(checkpoint), "-o", str(out), "--fps", "30"]
    assert cli.main([*argv, "--postprocess", "savgol"]) == 0
    motion = read_bvh(out, frame_count="error")
    assert motion.fps == pytest.approx(30.0) and motion.n_frames == 1 + int(1.2 * 30 + 1e-9)


def test_excluded_leg_joints_hold_the_template(tmp_path: Path) -> None:
    data = write_tiny_dataset(tmp_path / "data", six_channels_everywhere=False)
    result = train(data, tiny_preset(exclude_joints=LEG_JOINTS_PATTERN), tmp_path / "run", progress=False)
    ckpt = torch.load(result.best_path, weights_only=True)
    assert ckpt["excluded_joints"] == ["LeftUpLeg", "LeftLeg"]
    assert "LeftLeg" not in ckpt["predicted_joints"] and "RightArm" in ckpt["predicted_joints"]
    gen = load_checkpoint(result.best_path)
    motion = generate_motion(gen, _speech(1.0), sr=SR)
    legs = [gen.skeleton.joint_index(n) for n in ("LeftUpLeg", "LeftLeg")]
    np.testing.assert_allclose(
        motion.rotations_deg()[:, legs],
        np.broadcast_to(gen.template.rotations_deg()[:, legs], (motion.n_frames, 2, 3)),
        atol=1e-9,
    )


def test_keyframes_and_slerp_between_them() -> None:
    assert keyframe_indices(101, 100.0, 10.0).tolist() == list(range(0, 101, 10))
    assert keyframe_indices(105, 100.0, 10.0).tolist()[-3:] == [90, 100, 104]  # the last frame is kept too
    assert keyframe_indices(3, 20.0, 10.0).tolist() == [0, 2]
    assert keyframe_indices(7, 10.0, 30.0).tolist() == list(range(7))
    with pytest.raises(InferError, match="keyframe_fps"):
        keyframe_indices(10, 100.0, 0.0)
    rng = np.random.default_rng(0)
    keys = np.array([0, 10, 14])
    q = quat_normalize(rng.normal(size=(3, 2, 4)))
    filled = slerp_keyframes(q, keys, 15)
    m = quat_to_matrix(filled)
    np.testing.assert_allclose(geodesic_angle_deg(m[keys], quat_to_matrix(q)), 0, atol=1e-6)
    half = geodesic_angle_deg(m[5], m[0])
    np.testing.assert_allclose(half, geodesic_angle_deg(m[5], m[10]), atol=1e-6)  # midpoint of the arc
    assert slerp_keyframes(q[:1], keys[:1], 4).shape == (4, 2, 4)


def test_paper_postprocess_passes_through_the_keyframes(checkpoint: Path) -> None:
    gen = load_checkpoint(checkpoint)
    audio = _speech(1.3)
    raw = generate_motion(gen, audio, sr=SR, postprocess="none")
    smooth = generate_motion(gen, audio, sr=SR, postprocess="paper", keyframe_fps=10.0)
    keys = keyframe_indices(raw.n_frames, gen.fps, 10.0)
    orders = gen.skeleton.rotation_orders
    m_raw = euler_to_matrix_joints(raw.rotations_deg()[keys], orders)
    m_smooth = euler_to_matrix_joints(smooth.rotations_deg()[keys], orders)
    assert geodesic_angle_deg(m_raw, m_smooth).max() < 1e-4


def test_generate_command_reports_bad_input(checkpoint: Path, tmp_path: Path, capsys) -> None:
    not_wav = tmp_path / "speech.wav"
    not_wav.write_bytes(b"ID3\x03\x00 not really audio")
    out = tmp_path / "x.bvh"
    assert cli.main(["generate", str(not_wav), "--checkpoint", str(checkpoint), "-o", str(out)]) == 1
    assert "speech.wav" in capsys.readouterr().err and not out.exists()
    assert (
        cli.main(["generate", str(not_wav), "--checkpoint", str(tmp_path / "none.pt"), "-o", str(out)]) == 1
    )
    assert "none.pt: no such checkpoint" in capsys.readouterr().err


def _whole_sequence_motion(gen, audio: np.ndarray, postprocess: str) -> Motion:
    """The post-processing over all frames at once (as generate_motion computed it before it worked in
    stretches): the reference its stretches must reproduce exactly."""
    cfg = gen.preset.features
    y = predict(gen, mfcc(audio, cfg))
    T, orders, rep, joints = len(y), gen.orders, gen.preset.target.representation, list(gen.joints)
    euler = np.repeat(gen.template.rotations_deg(), T, axis=0)
    if postprocess == "none":
        euler[:, joints] = decode_euler(y, orders, rep)
    elif postprocess == "paper":
        keys = keyframe_indices(T, cfg.fps, DEFAULT_KEYFRAME_FPS)
        q = quat_continuity(matrix_to_quat(decode_matrices(y[keys], orders, rep)), axis=0)
        euler[:, joints] = matrices_to_euler(quat_to_matrix(slerp_keyframes(q, keys, T)), orders)
    else:
        window = min(2 * int(round(DEFAULT_SAVGOL_WINDOW_S * cfg.fps / 2)) + 1, T if T % 2 else T - 1)
        six = savgol_filter(matrix_to_sixd(decode_matrices(y, orders, rep)), window, 2, axis=0, mode="interp")
        euler[:, joints] = matrices_to_euler(sixd_to_matrix(six), orders)
    return gen.template.with_rotations(euler, frame_time_s=1.0 / cfg.fps)


@pytest.mark.parametrize("postprocess", ["paper", "savgol", "none"])
def test_postprocessing_in_stretches_equals_the_whole_sequence(
    checkpoint: Path, monkeypatch: pytest.MonkeyPatch, postprocess: str
) -> None:
    """Slerp, matrices, Euler angles and their unwrapping run in stretches of POST_STRETCH_FRAMES into one
    preallocated array, so that memory does not grow with the audio: the values are exactly those of the
    whole sequence at once, for stretches shorter than the smoothing window too."""
    gen = load_checkpoint(checkpoint)
    audio = _speech(3.1)
    whole = _whole_sequence_motion(gen, audio, postprocess)
    assert whole.n_frames == 156
    for stretch in (1, 7, 50, infer.POST_STRETCH_FRAMES):
        monkeypatch.setattr(infer, "POST_STRETCH_FRAMES", stretch)
        motion = generate_motion(gen, audio, sr=SR, postprocess=postprocess)
        np.testing.assert_array_equal(motion.values, whole.values, err_msg=f"stretches of {stretch} frames")


def test_predicting_chosen_frames_gives_those_rows_of_the_whole_output(checkpoint: Path) -> None:
    """generate's paper post-processing asks the network for its keyframes only (the output layer is per
    frame): the rows are those of the whole output, in stretches shorter than the frames asked for too."""
    gen = load_checkpoint(checkpoint)
    features = mfcc(_speech(3.1), gen.preset.features)
    whole = predict(gen, features)
    keys = keyframe_indices(len(features), gen.fps, DEFAULT_KEYFRAME_FPS)
    np.testing.assert_array_equal(predict(gen, features, frames=keys), whole[keys])
    np.testing.assert_array_equal(predict(gen, features, frames=np.array([], dtype=int)), whole[:0])
    for bad in ([3, 3], [5, 2], [-1, 4], [0, len(features)], [[0, 1]]):
        with pytest.raises(infer.InferError, match=f"increasing indices into the {len(features)} frames"):
            predict(gen, features, frames=np.array(bad))


def test_a_network_output_that_overflows_is_an_error_naming_its_first_frame(
    checkpoint: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A plain-ReLU LSTM can overflow over long audio (docs/model.md): inference says from which frame and
    second on, instead of writing NaN angles or failing later on the motion's values."""
    gen = load_checkpoint(checkpoint)
    features = mfcc(_speech(2.0), gen.preset.features)
    recurrent = gen.model.recurrent_layer

    def overflowing(h, lengths):
        r = recurrent(h, lengths).clone()
        r[:, 40:] = float("inf")
        return r

    monkeypatch.setattr(gen.model, "recurrent_layer", overflowing)
    expected = f"not finite from frame 40 \\({40 / gen.fps:.2f} s of {len(features) / gen.fps:.2f} s\\) on"
    with pytest.raises(infer.InferError, match=expected):
        predict(gen, features)
    with pytest.raises(infer.InferError, match="not finite from frame 40 "):
        generate_motion(gen, _speech(2.0), sr=SR, postprocess="paper")  # keyframes only: 40 is one
