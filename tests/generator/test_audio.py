"""generator.audio: WAV loading and its errors, the frame-count rule, MFCC shape, context, alignment."""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import librosa
import numpy as np
import pytest
import soundfile as sf

from generator import audio as audio_mod
from generator.audio import (
    AlignmentError,
    AudioError,
    FeatureConfig,
    align,
    check_wav,
    load_wav,
    mfcc,
    n_feature_frames,
    n_frames_for_duration,
    stack_context,
)


def test_feature_config_derives_sizes_from_seconds() -> None:
    cfg = FeatureConfig()
    assert (cfg.hop_length, cfg.win_length, cfg.n_fft, cfg.fps) == (160, 400, 512, 100.0)
    revised = FeatureConfig(hop_s=0.05, context=30)  # the paper's section 8 setting
    assert (revised.hop_length, revised.fps) == (800, 20.0)
    assert FeatureConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"hop_s": 0.0101}, "161.6"),
        ({"window_s": 0.0}, "window_s"),
        ({"sr": 500}, "sr"),
        ({"n_mfcc": 0}, "n_mfcc"),
        ({"n_mels": 10, "n_mfcc": 26}, "n_mels"),
        ({"context": -1}, "context"),
        ({"fmax_hz": 9000.0}, "fmax_hz"),
    ],
)
def test_feature_config_rejects_bad_values(kwargs: dict, message: str) -> None:
    with pytest.raises(AudioError, match=message):
        FeatureConfig(**kwargs)


def test_feature_config_from_dict_rejects_unknown_keys() -> None:
    with pytest.raises(AudioError, match="hop_ms"):
        FeatureConfig.from_dict({"hop_ms": 10})


def test_arctic_frame_count_matches_the_formula(shared_audio_dir: Path) -> None:
    cfg = FeatureConfig()
    audio = load_wav(shared_audio_dir / "arctic_a0009.wav", sr=cfg.sr)
    assert audio.dtype == np.float32 and audio.ndim == 1
    assert audio.size == sf.info(str(shared_audio_dir / "arctic_a0009.wav")).frames == 49520
    features = mfcc(audio, cfg)
    # 1 + 49520 // 160 = 310
    assert features.shape == (310, 26) == (n_feature_frames(audio.size, cfg), cfg.n_mfcc)
    assert features.dtype == np.float32 and np.isfinite(features).all()
    assert n_frames_for_duration(audio.size / cfg.sr, cfg.fps) == 310


def test_48k_file_is_resampled(shared_audio_dir: Path) -> None:
    path = shared_audio_dir / "Front_Center.wav"
    info = sf.info(str(path))
    assert info.samplerate == 48000
    audio = load_wav(path, sr=16000)
    assert abs(audio.size - info.frames / 3) <= 1
    assert 0.01 < float(np.sqrt(np.mean(audio**2))) < 1.0


def test_stereo_is_averaged_and_rate_converted(tmp_path: Path) -> None:
    sr_in = 44100
    t = np.arange(sr_in) / sr_in
    left = 0.5 * np.sin(2 * np.pi * 440 * t)
    stereo = np.stack([left, -left + 0.2], axis=1)  # mean is the constant 0.1
    sf.write(tmp_path / "stereo.wav", stereo, sr_in, subtype="PCM_24")
    audio = load_wav(tmp_path / "stereo.wav", sr=16000)
    assert audio.size == 16000
    np.testing.assert_allclose(audio[200:-200], 0.1, atol=1e-3)


def _mp3_bytes(with_id3: bool) -> bytes:
    frame = b"\xff\xfb\x90\x64" + bytes(413)  # MPEG-1 layer III frame header, 128 kbit/s, 44.1 kHz
    tag = b"ID3\x04\x00\x00\x00\x00\x00\x00" if with_id3 else b""
    return tag + frame * 8


@pytest.mark.parametrize(("with_id3", "what"), [(True, "ID3"), (False, "MP3 frame sync")])
def test_mp3_bytes_named_wav_are_refused(tmp_path: Path, with_id3: bool, what: str) -> None:
    path = tmp_path / "speech.wav"
    path.write_bytes(_mp3_bytes(with_id3))
    with pytest.raises(AudioError, match=rf"speech\.wav: not a RIFF/WAVE file, it looks like .*{what}"):
        load_wav(path, sr=16000)


def test_empty_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.wav"
    path.touch()
    with pytest.raises(AudioError, match=r"empty\.wav: empty file \(0 bytes\)"):
        load_wav(path, sr=16000)


def _wav_header(n_data_bytes: int, *, sr: int = 16000) -> bytes:
    fmt = struct.pack("<HHIIHH", 1, 1, sr, sr * 2, 2, 16)  # PCM, mono, 16-bit
    return (
        b"RIFF"
        + struct.pack("<I", 4 + 8 + len(fmt) + 8 + n_data_bytes)
        + b"WAVE"
        + b"fmt "
        + struct.pack("<I", len(fmt))
        + fmt
        + b"data"
        + struct.pack("<I", n_data_bytes)
    )


def test_zero_sample_wav_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "silent.wav"
    path.write_bytes(_wav_header(0))
    with pytest.raises(AudioError, match=r"silent\.wav: valid WAV header \(16000 Hz, 1 ch\) but 0 samples"):
        load_wav(path, sr=16000)


def test_hand_written_header_with_samples_loads(tmp_path: Path) -> None:
    samples = (np.arange(320) % 50 * 100).astype("<i2")
    path = tmp_path / "ok.wav"
    path.write_bytes(_wav_header(samples.nbytes) + samples.tobytes())
    np.testing.assert_allclose(load_wav(path, sr=16000), samples / 32768.0, atol=1e-6)


def test_garbage_after_riff_magic_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.wav"
    path.write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunkjunkjunk")
    with pytest.raises(AudioError, match=r"broken\.wav: RIFF/WAVE header cannot be parsed"):
        check_wav(path)
    with pytest.raises(AudioError, match=r"missing\.wav: cannot be read"):
        check_wav(tmp_path / "missing.wav")


def test_compressed_wav_codec_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "adpcm.wav"
    sf.write(path, np.zeros(1600), 16000, subtype="IMA_ADPCM")
    with pytest.raises(AudioError, match="IMA_ADPCM"):
        load_wav(path, sr=16000)


def test_frame_rules_agree_for_any_length() -> None:
    cfg = FeatureConfig()
    n = np.arange(0, 20000, 37)
    from_samples = [n_feature_frames(int(k), cfg) for k in n]
    from_duration = [n_frames_for_duration(int(k) / cfg.sr, cfg.fps) for k in n]
    assert from_samples == from_duration
    assert n_feature_frames(159, cfg) == 1 and n_feature_frames(160, cfg) == 2
    # 60 s at 100 fps: 6001 frames, the (F - 1) / fps convention of Motion.duration_s
    assert n_frames_for_duration(60.0, 100.0) == 6001
    with pytest.raises(AudioError):
        n_feature_frames(-1, cfg)


def test_mfcc_frame_count_for_odd_lengths() -> None:
    cfg = FeatureConfig()
    rng = np.random.default_rng(0)
    for n in (1, 159, 160, 161, 4799):
        assert mfcc(rng.standard_normal(n).astype(np.float32) * 0.1, cfg).shape == (
            n_feature_frames(n, cfg),
            26,
        )
    with pytest.raises(AudioError, match="mono"):
        mfcc(np.zeros((2, 100), np.float32), cfg)


def _librosa_mfcc(y: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """librosa's MFCC of the whole signal in one call: what `mfcc` computes in stretches."""
    return librosa.feature.mfcc(
        y=y, sr=cfg.sr, n_mfcc=cfg.n_mfcc, n_fft=cfg.n_fft, hop_length=cfg.hop_length,
        win_length=cfg.win_length, n_mels=cfg.n_mels, fmin=cfg.fmin_hz, fmax=cfg.fmax_hz, center=True,
    ).T  # fmt: skip


@pytest.mark.parametrize(
    "cfg", [FeatureConfig(), FeatureConfig(hop_s=0.05, window_s=0.05)], ids=["10ms", "50ms"]
)
def test_mfcc_in_stretches_equals_librosa_on_the_whole_signal(
    cfg: FeatureConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The features are computed in stretches of at most MFCC_STRETCH_FRAMES frames (memory does not grow with
    the audio): they are librosa's for the whole signal to float32 rounding (BLAS may pick other kernels for
    other shapes, whose last bits differ; 4e-6 seen on values of about 1-100), at every stretch boundary, with
    a quiet part whose decibel floor is set by the loud part's peak (top_db) and any remainder of frames."""
    rng = np.random.default_rng(3)
    loud = np.repeat(rng.uniform(0.05, 1.0, 40), 1000)  # a loudness that changes every 1000 samples
    loud[8000:20000] = 1e-6  # nearly silent: its floor comes from the loudest stretch
    y = (rng.standard_normal(loud.size) * loud).astype(np.float32)
    monkeypatch.setattr(audio_mod, "MFCC_STRETCH_FRAMES", 64)
    for n in (y.size, y.size - 37, 64 * cfg.hop_length, 64 * cfg.hop_length + 1, 130 * cfg.hop_length + 99):
        np.testing.assert_allclose(
            mfcc(y[:n], cfg), _librosa_mfcc(y[:n], cfg), rtol=1e-5, atol=1e-4, err_msg=f"{n} samples"
        )
    monkeypatch.undo()
    long = np.tile(y, 30)[: 45 * cfg.sr]  # 45 s: two stretches of the default size at 10 ms, one at 50 ms
    np.testing.assert_allclose(mfcc(long, cfg), _librosa_mfcc(long, cfg), rtol=1e-5, atol=1e-4)


def test_stack_context_orders_neighbours_and_repeats_edges() -> None:
    features = np.arange(12, dtype=np.float32).reshape(6, 2)  # frame t is [2t, 2t + 1]
    stacked = stack_context(features, 2)
    assert stacked.shape == (6, 10)
    np.testing.assert_array_equal(stacked[3], [2, 3, 4, 5, 6, 7, 8, 9, 10, 11])  # frames 1..5
    np.testing.assert_array_equal(stacked[0], [0, 1, 0, 1, 0, 1, 2, 3, 4, 5])  # frame 0 repeated
    np.testing.assert_array_equal(stacked[5], [6, 7, 8, 9, 10, 11, 10, 11, 10, 11])
    np.testing.assert_array_equal(stack_context(features, 0), features)
    assert stack_context(np.zeros((310, 26), np.float32), 25).shape == (310, 51 * 26)
    with pytest.raises(AudioError):
        stack_context(features[0], 1)


class _FakeMotion:
    """The slice of the Motion interface that align uses, so this test does not depend on the BVH module."""

    def __init__(self, n_frames: int, fps: float = 100.0) -> None:
        self.n_frames, self.fps, self.source = n_frames, fps, "walk.bvh"

    def slice_frames(self, start: int, stop: int) -> _FakeMotion:
        return _FakeMotion(len(range(self.n_frames)[start:stop]), self.fps)


def test_align_trims_within_tolerance_and_logs(caplog: pytest.LogCaptureFixture) -> None:
    features = np.zeros((310, 26), np.float32)
    with caplog.at_level(logging.INFO, logger="generator.audio"):
        cut_features, cut_motion = align(features, _FakeMotion(312))
    assert cut_features.shape[0] == cut_motion.n_frames == 310
    assert "motion trimmed by 2 frames to 310" in caplog.text
    cut_features, cut_motion = align(features, _FakeMotion(309))
    assert cut_features.shape[0] == cut_motion.n_frames == 309


def test_align_refuses_beyond_tolerance() -> None:
    features = np.zeros((310, 26), np.float32)
    with pytest.raises(
        AlignmentError, match=r"walk\.bvh: audio has 310 feature frames \(3\.090 s\), motion has 300"
    ):
        align(features, _FakeMotion(300))
    with pytest.raises(AlignmentError, match="utt_1"):
        align(features, _FakeMotion(320), tolerance_frames=5, source="utt_1")
