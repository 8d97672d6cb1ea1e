"""Video files for the render command (generator/render.py): ffmpeg encodes the PNG frames piped to it and
muxes the speech (MP4: H.264 + AAC; WebM: VP9 + Opus); ffprobe reads back what was written, so that every
video is checked against its audio before it is kept.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from generator.errors import InputError

# Reproducible bytes: no encoder version string or timestamps in the file.
BITEXACT = ["-fflags", "+bitexact", "-flags:v", "+bitexact", "-flags:a", "+bitexact", "-map_metadata", "-1"]


class VideoError(InputError):
    """ffmpeg or ffprobe missing or failing, or a written video that does not match its audio."""


@dataclass(frozen=True)
class VideoFormat:
    """One container with its codecs and ffmpeg's options for them."""

    name: str
    muxer: str
    video: tuple[str, ...]
    audio: tuple[str, ...]
    extra: tuple[str, ...] = ()


FORMATS = {
    "mp4": VideoFormat(
        "mp4",
        "mp4",
        ("-c:v", "libx264", "-preset", "medium", "-crf", "18", "-pix_fmt", "yuv420p"),
        ("-c:a", "aac", "-b:a", "160k"),
        ("-movflags", "+faststart"),
    ),
    "webm": VideoFormat(
        "webm",
        "webm",
        ("-c:v", "libvpx-vp9", "-crf", "30", "-b:v", "0", "-row-mt", "1", "-pix_fmt", "yuv420p"),
        ("-c:a", "libopus", "-b:a", "128k"),
    ),
}


def tool(name: str) -> str:
    """The path of ffmpeg or ffprobe, or a VideoError saying how to install it."""
    path = shutil.which(name)
    if path is None:
        raise VideoError(f"{name} is not installed: `apt-get install ffmpeg` (or `make system-packages`)")
    return path


def frame_rate(fps: float) -> str:
    """fps as the exact-enough fraction ffmpeg takes (60 -> 60/1, 29.97 -> 2997/100)."""
    rate = Fraction(fps).limit_denominator(100_000)
    return f"{rate.numerator}/{rate.denominator}"


class Encoder:
    """An ffmpeg process that takes PNG frames on stdin and writes `out` with the audio of `audio`."""

    def __init__(self, out: Path, audio: Path, fps: float, video_format: VideoFormat) -> None:
        self.out = out
        self._log = tempfile.TemporaryFile()  # ffmpeg's messages; a pipe could fill up and stall it
        command = [
            tool("ffmpeg"), "-hide_banner", "-loglevel", "error", "-y",
            "-f", "image2pipe", "-c:v", "png", "-framerate", frame_rate(fps), "-i", "pipe:0",
            "-i", str(audio), "-map", "0:v:0", "-map", "1:a:0",
            *video_format.video, *video_format.audio, *video_format.extra, *BITEXACT,
            "-f", video_format.muxer, str(out),
        ]  # fmt: skip
        self._process = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=self._log)

    def write(self, png: bytes) -> None:
        try:
            self._process.stdin.write(png)
        except BrokenPipeError:
            self.close()  # raises with ffmpeg's own message

    def close(self) -> None:
        """Wait for ffmpeg to finish the file; VideoError with its messages if it failed."""
        if self._process.stdin is not None and not self._process.stdin.closed:
            try:
                self._process.stdin.close()
            except BrokenPipeError:
                pass
        code = self._process.wait()
        self._log.seek(0)
        messages = self._log.read().decode(errors="replace").strip()
        self._log.close()
        if code != 0:
            raise VideoError(f"{self.out}: ffmpeg failed (exit status {code}): {messages[-2000:]}")

    def kill(self) -> None:
        self._process.kill()
        self._process.wait()
        self._log.close()


@dataclass(frozen=True)
class Probe:
    """What a written video holds, as decoded: container, codecs, size, frame rate, video frames and the
    streams' durations."""

    video_codec: str
    audio_codec: str
    width_px: int
    height_px: int
    n_video_frames: int
    audio_duration_s: float
    container_duration_s: float
    formats: tuple[
        str, ...
    ] = ()  # the demuxer's names for the container: ("matroska", "webm"), ("mov", "mp4", ...)
    fps: float | None = None  # the video stream's average frame rate, None when ffprobe gives none


def _audio_seconds(path: Path, stream: dict) -> float:
    """The audio stream's length: as the container states it (MP4's edit list trims AAC's padding), else by
    decoding it all (WebM's Opus, whose pre-skip and end trim the decoder applies)."""
    if "duration" in stream:
        return float(stream["duration"])
    sample_rate = int(stream["sample_rate"])
    decoded = subprocess.run(
        [tool("ffmpeg"), "-v", "error", "-i", str(path), "-map", "0:a:0", "-f", "s16le", "-ac", "1", "-"],
        capture_output=True,
        check=False,
    )
    if decoded.returncode != 0:
        raise VideoError(
            f"{path}: its audio does not decode: {decoded.stderr.decode(errors='replace')[-500:]}"
        )
    return len(decoded.stdout) / 2 / sample_rate


def probe(path: Path) -> Probe:
    """Decode `path`'s video stream (counting its frames) and read its audio's length."""
    result = subprocess.run(
        [
            tool("ffprobe"), "-v", "error", "-count_frames", "-of", "json",
            "-show_entries",
            "stream=codec_type,codec_name,width,height,nb_read_frames,duration,sample_rate,avg_frame_rate"
            ":format=duration,format_name",
            str(path),
        ],
        capture_output=True,
        check=False,
    )  # fmt: skip
    if result.returncode != 0:
        raise VideoError(f"{path}: ffprobe cannot read it: {result.stderr.decode(errors='replace')[-500:]}")
    info = json.loads(result.stdout)
    streams = {s["codec_type"]: s for s in info.get("streams", [])}
    if "video" not in streams or "audio" not in streams:
        raise VideoError(f"{path}: expected a video and an audio stream, found {sorted(streams)}")
    video, audio = streams["video"], streams["audio"]
    return Probe(
        video_codec=video["codec_name"],
        audio_codec=audio["codec_name"],
        width_px=int(video["width"]),
        height_px=int(video["height"]),
        n_video_frames=int(video["nb_read_frames"]),
        audio_duration_s=_audio_seconds(path, audio),
        container_duration_s=float(info["format"]["duration"]),
        formats=tuple(info["format"].get("format_name", "").split(",")),
        fps=_rate(video.get("avg_frame_rate")),
    )


def _rate(text: str | None) -> float | None:
    """ffprobe's "60/1" as 60.0; None for "0/0" or nothing."""
    try:
        rate = Fraction(text) if text else None
    except (ValueError, ZeroDivisionError):
        return None
    return float(rate) if rate else None


def video_mismatches(
    found: Probe, *, n_frames: int, fps: float, audio_duration_s: float, size: tuple[int, int]
) -> list[str]:
    """How a probed video differs from what it must be: exactly `n_frames` frames of `size`, and its video,
    its audio and the whole file each lasting the speech within one frame; [] when it does not."""
    frame_s = 1.0 / fps
    problems = []
    if found.n_video_frames != n_frames:
        problems.append(f"{found.n_video_frames} video frames, expected {n_frames} at {fps:g} fps")
    if (found.width_px, found.height_px) != size:
        problems.append(f"frames of {found.width_px}x{found.height_px}, expected {size[0]}x{size[1]}")
    for what, seconds in (
        ("the video", found.n_video_frames * frame_s),
        ("its audio", found.audio_duration_s),
        ("the file", found.container_duration_s),
    ):
        if abs(seconds - audio_duration_s) > frame_s + 1e-6:
            problems.append(
                f"{what} lasts {seconds:.4f} s, the speech {audio_duration_s:.4f} s (more than one frame,"
                f" {frame_s:.4f} s, apart)"
            )
    return problems


def check_video(
    path: Path, *, n_frames: int, fps: float, audio_duration_s: float, size: tuple[int, int]
) -> Probe:
    """The written video must hold exactly `n_frames` frames of `size`, and its audio and the whole file must
    last as long as the speech within one frame; VideoError naming the numbers otherwise."""
    found = probe(path)
    problems = video_mismatches(
        found, n_frames=n_frames, fps=fps, audio_duration_s=audio_duration_s, size=size
    )
    if problems:
        raise VideoError(f"{path}: " + "; ".join(problems))
    return found
