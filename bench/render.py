"""Render cost of `python -m generator render`: seconds of wall time per second of video, on this machine.

    python -m bench.render [--seconds 4] [--size 1280x720] [--figure humanoid] [--out bench/out/render.json]

Synthetic demo-corpus speech and motions (51 joints with fingers, 60 fps) are rendered as one stimulus (one
figure) and as one trial (three figures side by side), each to MP4 (H.264 + AAC) through the command's own
code (generator/render.py: the participants' player in headless Chromium with software WebGL, ffmpeg). Timed:
the whole video (Chromium's start, the page, every frame, encoding and the ffprobe check) and the frames alone
(drawing and reading back, from the first frame to the last). The machine's load average is recorded beside,
since other work on a shared machine slows software rendering down as much as the work itself.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from bench.report import write_report
from generator.bvh import write_bvh
from generator.democorpus import DemoConfig, synthesize
from generator.render import RenderConfig, plan_job, render_job
from generator.render_page import player_browser


class _FrameClock:
    """A stand-in progress bar that notes when the first and the last frames were handed to the encoder."""

    def __init__(self) -> None:
        self.first_s: float | None = None
        self.last_s = 0.0
        self.first_n = 0
        self.n = 0

    def update(self, n: int) -> None:
        now = time.perf_counter()
        if self.first_s is None:
            self.first_s = now
            self.first_n = n
        self.last_s = now
        self.n += n


def _inputs(folder: Path, seconds: float) -> tuple[Path, list[Path]]:
    cfg = DemoConfig()
    motions = []
    for k in range(3):
        audio, motion = synthesize(seconds, cfg=cfg, rng=np.random.default_rng(k))
        motions.append(folder / f"motion_{k}.bvh")
        write_bvh(motion, motions[-1])
        if k == 0:
            speech = folder / "speech.wav"
            sf.write(speech, audio, cfg.sr, subtype="PCM_16")
    return speech, motions


def measure(seconds: float, size: tuple[int, int], figure: str) -> list[dict]:
    rows = []
    config = RenderConfig(*size, figure=figure)
    with tempfile.TemporaryDirectory() as tmp:
        speech, motions = _inputs(Path(tmp), seconds)
        for label, shown in (("stimulus", motions[:1]), ("trial", motions)):
            job = plan_job(speech, shown, Path(tmp) / f"{label}.mp4")
            clock = _FrameClock()
            start = time.perf_counter()
            with player_browser() as browser:
                render_job(browser, job, config, clock)
            total_s = time.perf_counter() - start
            video_s = job.n_frames / job.fps
            # The first batch's time includes compiling the shaders; frames after it are the steady cost.
            steady_frames = clock.n - clock.first_n
            frame_ms = (
                1000 * (clock.last_s - clock.first_s) / steady_frames if steady_frames else float("nan")
            )
            rows.append(
                {
                    "video": label,
                    "figures": len(shown),
                    "size": f"{size[0]}x{size[1]}",
                    "figure": figure,
                    "fps": job.fps,
                    "frames": job.n_frames,
                    "video_s": round(video_s, 3),
                    "wall_s": round(total_s, 2),
                    "wall_s_per_video_s": round(total_s / video_s, 2),
                    "steady_ms_per_frame": round(frame_ms, 1),
                    "load_average_1min": round(os.getloadavg()[0], 2),
                }
            )
    return rows


def _size(text: str) -> tuple[int, int]:
    width, height = text.split("x")
    return int(width), int(height)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="length of the speech (default 4 s)")
    parser.add_argument(
        "--size", type=_size, default=(1280, 720), help="video WIDTHxHEIGHT (default 1280x720)"
    )
    parser.add_argument("--figure", choices=("humanoid", "sticks"), default="humanoid")
    parser.add_argument("--out", type=Path, default=Path("bench/out/render.json"))
    args = parser.parse_args()
    rows = measure(args.seconds, args.size, args.figure)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; software WebGL (SwiftShader)"
    )
    for r in rows:
        print(
            f"{r['video']:<8} {r['figures']} figure(s) {r['size']} {r['figure']}: {r['frames']} frames,"
            f" {r['wall_s']:.1f} s for {r['video_s']:.1f} s of video = {r['wall_s_per_video_s']:.1f} s per"
            f" video-second; {r['steady_ms_per_frame']:.0f} ms per frame (load {r['load_average_1min']})"
        )
    write_report(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
