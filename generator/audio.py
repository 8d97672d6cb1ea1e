"""Speech audio -> MFCC feature frames: WAV loading, the one frame-count rule, context stacking, alignment.

First step of the generator's data flow: `dataset.load_examples` turns each WAV into (T, n_mfcc) frames here
and aligns them with the motion resampled to the same frame rate.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from generator.bvh import Motion
from generator.errors import InputError

log = logging.getLogger(__name__)

# Most feature frames per stretch of `mfcc` (41 s at 100 fps): its STFT buffers are (n_fft / 2 + 1, stretch)
MFCC_STRETCH_FRAMES = 4096

# soundfile subtypes that are plain PCM or IEEE float samples inside a RIFF/WAVE container
_PCM_SUBTYPES = frozenset({"PCM_U8", "PCM_S8", "PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"})


class AudioError(InputError):
    """A WAV file that cannot be used as speech input, or a feature configuration that makes no sense."""


class AlignmentError(InputError):
    """Audio features and motion of one recording whose lengths differ by more than the stated tolerance."""


def _exact_samples(seconds: float, sr: int, what: str) -> int:
    n = seconds * sr
    rounded = round(n)
    if rounded < 1 or abs(n - rounded) > 1e-6 * max(1.0, abs(n)):
        raise AudioError(
            f"{what} = {seconds} s is {n} samples at sr = {sr} Hz, which is not a whole number >= 1"
        )
    return rounded


@dataclass(frozen=True)
class FeatureConfig:
    """How speech becomes model input: MFCC frames every `hop_s` seconds with `context` frames either side.

    The defaults are the paper's (25 ms window, 10 ms hop, so 100 frames per second; 25 frames of context
    either side). The paper does not say how many coefficients it used; 26 is what DeepSpeech's public
    implementation, which the paper's network follows, feeds its network, so it is the default here.
    Derived sizes (`hop_length`, `win_length`, `n_fft`, `fps`) are computed from the seconds and `sr` and
    must come out as whole samples.
    """

    sr: int = 16000
    n_mfcc: int = 26
    window_s: float = 0.025
    hop_s: float = 0.010
    context: int = 25  # frames either side, so 2 * context + 1 frames per model input step
    n_mels: int = 40
    fmin_hz: float = 0.0
    fmax_hz: float | None = None  # None: sr / 2

    def __post_init__(self) -> None:
        if not isinstance(self.sr, int) or self.sr < 1000:
            raise AudioError(f"FeatureConfig.sr = {self.sr!r}: expected an integer sample rate >= 1000 Hz")
        if not isinstance(self.n_mfcc, int) or self.n_mfcc < 1:
            raise AudioError(f"FeatureConfig.n_mfcc = {self.n_mfcc!r}: expected an integer >= 1")
        if not isinstance(self.n_mels, int) or self.n_mels < self.n_mfcc:
            raise AudioError(
                f"FeatureConfig.n_mels = {self.n_mels!r} must be an integer >= n_mfcc = {self.n_mfcc}"
            )
        if not isinstance(self.context, int) or self.context < 0:
            raise AudioError(f"FeatureConfig.context = {self.context!r}: expected an integer >= 0")
        # computing the derived sizes validates that the seconds are whole samples
        _ = self.hop_length, self.win_length
        top = self.sr / 2 if self.fmax_hz is None else self.fmax_hz
        if not 0 <= self.fmin_hz < top <= self.sr / 2:
            raise AudioError(
                f"FeatureConfig: need 0 <= fmin_hz ({self.fmin_hz}) < fmax_hz ({top}) "
                f"<= sr / 2 ({self.sr / 2:g})"
            )

    @property
    def hop_length(self) -> int:
        """Samples between the starts of consecutive feature frames."""
        return _exact_samples(self.hop_s, self.sr, "FeatureConfig.hop_s")

    @property
    def win_length(self) -> int:
        """Samples in one analysis window."""
        return _exact_samples(self.window_s, self.sr, "FeatureConfig.window_s")

    @property
    def n_fft(self) -> int:
        """FFT size: the next power of two >= win_length."""
        return 1 << (self.win_length - 1).bit_length()

    @property
    def fps(self) -> float:
        """Feature frames per second; the motion is resampled to this rate."""
        return self.sr / self.hop_length

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise AudioError(f"FeatureConfig.from_dict: unknown keys {unknown}; known are {sorted(known)}")
        return cls(**data)


def _sniff(head: bytes) -> str:
    """Say what a file that is not RIFF/WAVE looks like, from its first bytes."""
    if head.startswith(b"ID3"):
        return "an MP3 file (ID3 tag)"
    if len(head) >= 2 and head[0] == 0xFF and (head[1] & 0xE0) == 0xE0:
        return "MPEG audio (an MP3 frame sync at byte 0)"
    for magic, what in (
        (b"fLaC", "a FLAC file"),
        (b"OggS", "an Ogg file"),
        (b"FORM", "an AIFF file"),
        (b"\x1aE\xdf\xa3", "a Matroska/WebM file"),
        (b"#!AMR", "an AMR file"),
    ):
        if head.startswith(magic):
            return what
    if len(head) >= 8 and head[4:8] == b"ftyp":
        return "an MP4/M4A file"
    if head.lstrip().startswith((b"HIERARCHY", b"<", b"{")):
        return "a text file"
    return f"unknown bytes {head[:8]!r}"


@dataclass(frozen=True)
class WavInfo:
    """What a WAV header says: sample rate, channels, samples per channel, soundfile's subtype ("PCM_16")."""

    path: Path
    sr: int
    channels: int
    n_samples: int
    subtype: str

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sr


def check_wav(path: str | Path) -> WavInfo:
    """Check that `path` is a RIFF/WAVE file with PCM or float samples and at least one sample.

    Raises AudioError naming the file for an empty file, a file that is something else inside (MP3 bytes
    named .wav, FLAC, ...), a compressed WAV codec, a header that cannot be parsed, or zero samples.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(12)
    except OSError as exc:
        raise AudioError(f"{path}: cannot be read: {exc.strerror or exc}") from exc
    if not head:
        raise AudioError(f"{path}: empty file (0 bytes), expected a RIFF/WAVE file")
    if head[:4] not in (b"RIFF", b"RF64") or head[8:12] != b"WAVE":
        raise AudioError(f"{path}: not a RIFF/WAVE file, it looks like {_sniff(head)}")
    try:
        info = sf.info(str(path))
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise AudioError(f"{path}: RIFF/WAVE header cannot be parsed: {exc}") from exc
    if info.subtype not in _PCM_SUBTYPES:
        raise AudioError(
            f"{path}: WAV with {info.subtype} samples, expected PCM or float: "
            f"{', '.join(sorted(_PCM_SUBTYPES))}"
        )
    if info.frames == 0:
        raise AudioError(f"{path}: valid WAV header ({info.samplerate} Hz, {info.channels} ch) but 0 samples")
    return WavInfo(path, int(info.samplerate), int(info.channels), int(info.frames), str(info.subtype))


def load_wav(path: str | Path, *, sr: int) -> np.ndarray:
    """Read a WAV file as float32 mono at `sr` Hz, shape (n_samples,).

    Stereo and multi-channel files are averaged to mono; other rates are resampled (soxr, high quality).
    Raises AudioError naming the file for anything `check_wav` refuses or a read that fails.
    """
    info = check_wav(path)
    try:
        data, file_sr = sf.read(str(path), dtype="float32", always_2d=True)  # (N, channels)
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise AudioError(f"{path}: samples cannot be read: {exc}") from exc
    if data.shape[0] == 0:
        raise AudioError(f"{path}: header declares {info.n_samples} samples but none could be read")
    audio = data.mean(axis=1, dtype=np.float32) if data.shape[1] > 1 else data[:, 0]
    if file_sr != sr:
        audio = resample(audio, orig_sr=file_sr, sr=sr)
    return np.ascontiguousarray(audio, dtype=np.float32)


def resample(audio: np.ndarray, *, orig_sr: int, sr: int) -> np.ndarray:
    """Mono audio (n_samples,) from orig_sr to sr Hz (soxr, high quality)."""
    # librosa is imported where it is used: it takes seconds to import, and checking WAV files (dataset-info,
    # check-stimuli) needs none of it
    import librosa

    return librosa.resample(audio, orig_sr=orig_sr, target_sr=sr, res_type="soxr_hq")


def n_feature_frames(n_samples: int, cfg: FeatureConfig) -> int:
    """How many feature frames audio of `n_samples` samples has: 1 + n_samples // hop_length.

    Frames are centred (librosa's center=True): frame t covers the window centred on sample t * hop_length,
    for t = 0 .. n_samples // hop_length. This is the one definition used everywhere in the project.
    """
    if n_samples < 0:
        raise AudioError(f"n_samples = {n_samples} is negative")
    return 1 + n_samples // cfg.hop_length


def n_frames_for_duration(duration_s: float, fps: float) -> int:
    """Frames of a sequence lasting `duration_s` at `fps`, where duration is (n_frames - 1) / fps.

    floor(duration_s * fps + 1e-9) + 1: the convention of Motion.duration_s and of resample_motion, so audio
    of n samples (duration n / sr) and its features agree: n_frames_for_duration(n / sr, cfg.fps) equals
    n_feature_frames(n, cfg).
    """
    if duration_s < 0 or fps <= 0:
        raise AudioError(f"need duration_s >= 0 and fps > 0, got duration_s = {duration_s}, fps = {fps}")
    return math.floor(duration_s * fps + 1e-9) + 1


def mfcc(audio: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """MFCC frames of mono audio at cfg.sr: (n_samples,) -> (T, n_mfcc) float32, T = n_feature_frames.

    librosa.feature.mfcc(y=audio, center=True, ...) to float32 rounding, computed in stretches of
    MFCC_STRETCH_FRAMES frames so that memory does not grow with the audio beyond the (n_mels, T) mel
    spectrogram: each stretch's mel power spectrogram from its own samples (n_fft / 2 either side, zeros
    beyond the audio as librosa's centring pads), then decibels and the DCT over the whole, since the
    decibel floor (top_db) is relative to the whole spectrogram's peak.
    """
    import librosa  # where it is used, as in resample()

    if audio.ndim != 1:
        raise AudioError(f"mfcc expects mono audio of shape (n_samples,), got shape {audio.shape}")
    if audio.size == 0:
        raise AudioError("mfcc: audio has 0 samples")
    y = np.asarray(audio, dtype=np.float32)
    n_frames, hop, n_fft = n_feature_frames(y.size, cfg), cfg.hop_length, cfg.n_fft
    mel = np.empty((cfg.n_mels, n_frames), dtype=np.float32)
    # stretches of equal size: BLAS computes a product only a few frames wide with another kernel, whose
    # last bits differ from those of the whole spectrogram's product
    size = math.ceil(n_frames / math.ceil(n_frames / MFCC_STRETCH_FRAMES))
    for start in range(0, n_frames, size):
        stop = min(n_frames, start + size)
        # frame t covers samples t * hop - n_fft / 2 .. t * hop + n_fft / 2 (centred)
        lo, hi = start * hop - n_fft // 2, (stop - 1) * hop - n_fft // 2 + n_fft
        piece = np.zeros(hi - lo, dtype=np.float32)
        a, b = max(lo, 0), min(hi, y.size)
        piece[a - lo : b - lo] = y[a:b]
        mel[:, start:stop] = librosa.feature.melspectrogram(
            y=piece, sr=cfg.sr, n_fft=n_fft, hop_length=hop, win_length=cfg.win_length, n_mels=cfg.n_mels,
            fmin=cfg.fmin_hz, fmax=cfg.fmax_hz, center=False,
        )  # fmt: skip
    coeffs = librosa.feature.mfcc(S=librosa.power_to_db(mel), n_mfcc=cfg.n_mfcc)  # (n_mfcc, T)
    # librosa is channel-major; transposed once, here
    return np.ascontiguousarray(coeffs.T, dtype=np.float32)


def stack_context(features: np.ndarray, context: int) -> np.ndarray:
    """Give each frame its neighbours: (T, D) -> (T, (2 * context + 1) * D).

    Row t is frames t - context .. t + context concatenated in time order (oldest first). Near the ends the
    missing neighbours repeat the first or last frame, so every row has the same width and T is unchanged.
    """
    if features.ndim != 2:
        raise AudioError(f"stack_context expects (T, D) features, got shape {features.shape}")
    if context < 0:
        raise AudioError(f"context = {context} must be >= 0")
    if features.shape[0] == 0:
        raise AudioError("stack_context: 0 frames")
    padded = np.pad(features, ((context, context), (0, 0)), mode="edge")  # (T + 2C, D)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * context + 1, axis=0)  # (T, D, 2C+1)
    return windows.transpose(0, 2, 1).reshape(features.shape[0], -1)


def align(
    features: np.ndarray,
    motion: Motion,
    *,
    tolerance_frames: int = 2,
    fps: float | None = None,
    source: str | Path | None = None,
) -> tuple[np.ndarray, Motion]:
    """Cut features (T, D) and a motion already resampled to the feature rate to their common length.

    Lengths may differ by up to `tolerance_frames` frames (default 2, i.e. 20 ms at 100 fps: the rounding of
    the two files' ends); the trim is logged. A larger difference raises AlignmentError naming both lengths
    in frames and seconds and `source` (default: the motion's source file). Given `fps` (the feature rate),
    a motion at another rate is refused as not resampled.
    """
    name = source if source is not None else (motion.source or "<recording>")
    if fps is not None and abs(motion.fps - fps) > 1e-6 * fps:
        raise AlignmentError(
            f"{name}: motion is at {motion.fps:g} fps, the features at {fps:g}: resample first"
        )
    n_feat, n_mot = int(features.shape[0]), motion.n_frames
    if n_feat == n_mot:
        return features, motion
    fps = motion.fps
    if abs(n_feat - n_mot) > tolerance_frames:
        raise AlignmentError(
            f"{name}: audio has {n_feat} feature frames ({(n_feat - 1) / fps:.3f} s), motion has {n_mot} "
            f"frames ({(n_mot - 1) / fps:.3f} s) at {fps:g} fps, a difference of {abs(n_feat - n_mot)} "
            f"frames, more than the tolerance of {tolerance_frames}"
        )
    n = min(n_feat, n_mot)
    longer = "audio features" if n_feat > n_mot else "motion"
    log.info(
        "%s: %s trimmed by %d frames to %d (tolerance %d)",
        name,
        longer,
        abs(n_feat - n_mot),
        n,
        tolerance_frames,
    )
    return features[:n], motion.slice_frames(0, n) if n_mot > n else motion
