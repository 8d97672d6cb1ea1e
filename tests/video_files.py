"""Small real videos for tests, made with ffmpeg at test time (a test pattern with a speech file as its audio
track), and a stimulus folder of them with its manifest (docs/manifest.md, kind `video`). Shared by the
generator's video tests and any test that needs a video stimulus; skips where ffmpeg is absent.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

SR = 16000
# ffmpeg's encoders per container, fast settings: the files are tiny and only need to be valid
ENCODERS = {
    "webm": ["-c:v", "libvpx-vp9", "-deadline", "realtime", "-cpu-used", "8", "-c:a", "libopus"],
    "mp4": ["-c:v", "libx264", "-preset", "ultrafast", "-c:a", "aac", "-movflags", "+faststart"],
}
CODECS = {"webm": ("vp9", "opus"), "mp4": ("h264", "aac")}


def need_ffmpeg() -> str:
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None or shutil.which("ffprobe") is None:
        pytest.skip("ffmpeg is not installed (apt-get install -y ffmpeg, or make system-packages)")
    return ffmpeg


def write_speech(path: Path, duration_s: float, *, seed: int = 0) -> Path:
    """A tone with a syllable-rate envelope as 16-bit mono PCM WAV."""
    rng = np.random.default_rng(seed)
    t_s = np.arange(round(duration_s * SR)) / SR
    signal = 0.3 * (0.5 + 0.5 * np.sin(2 * np.pi * 3 * t_s)) * np.sin(2 * np.pi * rng.uniform(150, 300) * t_s)
    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(path, signal.astype(np.float32), SR, subtype="PCM_16")
    return path


def make_video(
    out: Path, audio: Path, *, n_frames: int, fps: float = 30.0, size: tuple[int, int] = (160, 120),
    container: str = "webm",
) -> Path:  # fmt: skip
    """`n_frames` frames of ffmpeg's test pattern at `fps` and `size`, with `audio` as its audio track."""
    out.parent.mkdir(parents=True, exist_ok=True)
    # the pattern lasts exactly n_frames (a frame limit would stop the audio early too)
    pattern = f"testsrc=size={size[0]}x{size[1]}:rate={fps:g}:duration={n_frames / fps:.6f}"
    command = [
        need_ffmpeg(), "-v", "error", "-y", "-f", "lavfi", "-i", pattern, "-i", str(audio),
        "-map", "0:v", "-map", "1:a", "-pix_fmt", "yuv420p", *ENCODERS[container], "-f", container, str(out),
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"ffmpeg failed on {out}: {done.stderr[-1000:]}")
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


PAIR = (("original", "natural", "webm"), ("other", "system", "mp4"))  # (name, role, container)


def write_video_set(
    root: Path, *, durations_s: tuple[float, ...] = (2.0, 2.5), fps: float = 30.0,
    conditions: tuple[tuple[str, str, str], ...] = PAIR,
) -> dict:  # fmt: skip
    """A stimulus folder of video stimuli: per utterance a WAV and, per (name, role, container) condition, a
    video of round(duration_s * fps) frames with that WAV as its audio; its manifest.json, returned too."""
    utterances, stimuli = [], []
    for u, duration_s in enumerate(durations_s):
        name = f"utt_{u:04d}"
        wav = write_speech(root / "audio" / f"{name}.wav", duration_s, seed=u)
        n_samples = sf.info(wav).frames
        audio = {"path": f"audio/{name}.wav", "sha256": _sha256(wav), "sr": SR, "n_samples": n_samples}
        utterances.append({"utterance": name, "duration_s": n_samples / SR, "audio": audio})
        n_frames = round(duration_s * fps)
        for condition, role, container in conditions:
            rel = f"video/{name}/{condition}.{container}"
            make_video(root / rel, wav, n_frames=n_frames, fps=fps, container=container)
            donor = f"utt_{(u + 1) % len(durations_s):04d}" if role == "mismatched" else None
            video_codec, audio_codec = CODECS[container]
            stimuli.append({
                "id": f"{name}/{condition}", "utterance": name, "condition": condition, "kind": "video",
                "path": rel, "sha256": _sha256(root / rel), "duration_s": n_frames / fps, "fps": fps,
                "n_frames": n_frames, "donor": donor, "container": container, "video_codec": video_codec,
                "audio_codec": audio_codec, "width": 160, "height": 120,
            })  # fmt: skip
    manifest = {
        "schema_version": 2, "study_id": "videos", "created_utc": "2026-12-13T13:00:00Z",
        "generator": {
            "version": "test", "checkpoint_sha256": "0" * 64, "config": {}, "postprocess": "paper", "seed": 0,
            "stimuli": {"study_id": "videos", "n_utterances": len(durations_s), "fps": fps,
                        "target_dbfs": -20.0, "audio_level_dbfs": -20.0},
        },
        "fps": fps,
        "conditions": [{"name": n, "role": r, "origin": {"type": "files"}} for n, r, _ in conditions],
        "utterances": utterances,
        "stimuli": stimuli,
    }  # fmt: skip
    (root / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return manifest
