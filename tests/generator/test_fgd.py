"""The Frechet gesture distance (generator/fgd.py): the distance on codes with known answers, the motion
autoencoder seeded, saved and reloaded, and FGD of identical motion ~0 and growing with a shift."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch

from generator import fgd
from generator.democorpus import DemoConfig, synthesize

TINY = fgd.FGDConfig(channels=8, latent=6, epochs=15, clip_frames=16, stride_frames=4)


def test_frechet_distance_of_identical_and_shifted_sets():
    codes = np.random.default_rng(0).normal(size=(200, 5))
    assert fgd.frechet_distance(codes, codes) == pytest.approx(0, abs=1e-9)
    shift = np.array([1.0, -2.0, 0.5, 0.0, 3.0])  # same covariance: the distance is |shift|^2
    for k in (0.5, 1.0, 2.0):
        assert fgd.frechet_distance(codes, codes + k * shift) == pytest.approx(k**2 * shift @ shift)


def test_frechet_distance_of_scaled_sets_and_against_scipy():
    rng = np.random.default_rng(1)
    codes = rng.normal(size=(300, 4)) * [1.0, 2.0, 0.5, 3.0]
    codes -= codes.mean(axis=0)
    trace = np.trace(np.cov(codes, rowvar=False))
    # S_b = s^2 S_a: tr(S_a + s^2 S_a - 2 s S_a) = tr(S_a) (1 - s)^2
    assert fgd.frechet_distance(codes, 3.0 * codes) == pytest.approx(4.0 * trace)
    other = rng.normal(size=(250, 4)) @ rng.normal(size=(4, 4)) + 1.0
    s_a, s_b = np.cov(codes, rowvar=False), np.cov(other, rowvar=False)
    expected = np.sum((codes.mean(0) - other.mean(0)) ** 2) + np.trace(
        s_a + s_b - 2 * scipy.linalg.sqrtm(s_a @ s_b).real
    )
    assert fgd.frechet_distance(codes, other) == pytest.approx(expected, rel=1e-8)


def test_frechet_distance_refuses_what_it_cannot_compare():
    with pytest.raises(fgd.FGDError, match="same K"):
        fgd.frechet_distance(np.zeros((5, 3)), np.zeros((5, 4)))
    with pytest.raises(fgd.FGDError, match="at least 2 codes"):
        fgd.frechet_distance(np.zeros((1, 3)), np.zeros((5, 3)))


def test_clips_start_every_stride():
    feats = np.arange(40.0)[:, None] * [1.0, 10.0]  # (F, D)
    clips = fgd.cut_clips(feats, 16, 4)
    assert clips.shape == (7, 2, 16)  # starts 0, 4, ..., 24
    np.testing.assert_array_equal(clips[2, 1], 10.0 * np.arange(8, 24))
    assert fgd.cut_clips(feats[:10], 16, 4).shape == (0, 2, 16)


@pytest.fixture(scope="module")
def motions():
    rng = np.random.default_rng(3)
    return [synthesize(4.0, cfg=DemoConfig(), rng=rng)[1] for _ in range(4)]


@pytest.fixture(scope="module")
def encoder(motions):
    return fgd.train_encoder(motions, TINY, source="four demo utterances")


def test_fgd_of_identical_motion_is_zero_and_grows_with_a_shift(encoder, motions):
    ref = encoder.codes(encoder.clips(motions))
    assert fgd.frechet_distance(ref, encoder.codes(encoder.clips(motions))) == pytest.approx(0, abs=1e-9)
    column = motions[0].skeleton.rotation_columns[motions[0].skeleton.joint_index("LeftArm"), 0]
    distances = []
    for degrees in (5.0, 15.0, 45.0):  # the left upper arm held further off its recorded angle
        shifted = [m.with_values(m.values + np.eye(m.values.shape[1])[column] * degrees) for m in motions]
        distances.append(fgd.frechet_distance(ref, encoder.codes(encoder.clips(shifted))))
    assert 0 < distances[0] < distances[1] < distances[2]


def test_training_is_seeded_and_recorded(encoder, motions):
    again = fgd.train_encoder(motions, TINY, source="four demo utterances")
    for name, tensor in encoder.model.state_dict().items():
        torch.testing.assert_close(again.model.state_dict()[name], tensor, rtol=0, atol=0)
    assert encoder.training["clips"] == 4 * ((81 - 16) // 4 + 1)  # 4 s at 20 fps: 81 frames each
    assert encoder.training["final_mse"] < 1.0  # better than the mean pose (1.0 on unit-variance features)


def test_a_saved_encoder_reloads_to_the_same_codes(encoder, motions, tmp_path):
    path = tmp_path / "enc.pt"
    fgd.save_encoder(encoder, path)
    loaded = fgd.load_encoder(path)
    assert loaded.cfg == TINY and loaded.joint_names == encoder.joint_names
    assert loaded.training["loaded_from"] == str(path)
    clips = encoder.clips(motions)
    np.testing.assert_array_equal(loaded.codes(clips), encoder.codes(clips))


def test_a_file_that_is_not_an_encoder_and_another_skeleton_are_named(encoder, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not torch")
    with pytest.raises(fgd.FGDError, match=f"{bad}: not an FGD encoder"):
        fgd.load_encoder(bad)
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(fgd.FGDError, match="other.pt: not an FGD encoder"):
        fgd.load_encoder(tmp_path / "other.pt")
    with pytest.raises(fgd.FGDError, match="absent.pt: no such FGD encoder file"):
        fgd.load_encoder(tmp_path / "absent.pt")
    with pytest.raises(fgd.FGDError, match="ref.bvh: the FGD encoder was trained on 51 joints"):
        encoder.check_skeleton(["Hips", "Head"], "ref.bvh")


def test_too_little_motion_to_train_on_is_refused(motions):
    with pytest.raises(fgd.FGDError, match="short: 0 clip"):
        fgd.train_encoder([motions[0].slice_frames(0, 30)], TINY, source="short")
