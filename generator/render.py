"""`python -m generator render`: videos of stimuli as participants see them, rendered offline frame by frame.

The last step of the generator's data flow, beside the study: a stimulus (speech + one BVH), a trial (speech +
three BVHs side by side, left to right) or a whole stimulus folder (its manifest.json) becomes MP4 (H.264 +
AAC) or WebM (VP9 + Opus). Frames are drawn by the participants' own player (render_page.py), one per motion
frame at its fps, each at its exact time, so a video is the same on any machine; ffmpeg muxes the speech and
every video is checked against it (video.py) before it is moved into place. docs/render.md has the details.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from contracts import MANIFEST_NAME, upgrade_manifest
from generator.audio import check_wav
from generator.bvh import read_bvh
from generator.manifest import FPS_REL_TOL, check_stimuli, within_one_frame
from generator.progress import progress_bar
from generator.render_page import FIGURES, PlayerBrowser, RenderError, player_browser
from generator.video import FORMATS, Encoder, VideoError, check_video, tool

log = logging.getLogger(__name__)

FRAMES_PER_CALL = 8  # frames drawn per round trip to the page (a few MB of PNG at most)
INDEX_NAME = "videos.json"


@dataclass(frozen=True)
class RenderConfig:
    """How every video of one run looks: frame size, figure and container."""

    width_px: int = 1280
    height_px: int = 720
    figure: str = "humanoid"
    video_format: str = "mp4"

    def __post_init__(self) -> None:
        if self.figure not in FIGURES:
            raise RenderError(f"figure {self.figure!r}: the player draws {' or '.join(FIGURES)}")
        if self.video_format not in FORMATS:
            raise RenderError(f"format {self.video_format!r}: one of {', '.join(FORMATS)}")
        for name, value in (("width", self.width_px), ("height", self.height_px)):
            # yuv420p, which every player plays, needs even sizes
            if not (16 <= value <= 4096 and value % 2 == 0):
                raise RenderError(f"video {name} {value} px: must be even and within 16..4096")


@dataclass(frozen=True)
class VideoJob:
    """One video to make: the speech, the motions (1, or 3 from left to right) and where it goes."""

    audio: Path
    motions: tuple[Path, ...]
    out: Path
    fps: float
    n_frames: int  # video frames: round(duration * fps), so the video lasts the speech within half a frame
    audio_duration_s: float
    label: dict  # for the index: utterance, conditions (folder mode), or the files


def plan_job(audio: Path, motions: Sequence[Path], out: Path, label: dict | None = None) -> VideoJob:
    """Check the inputs of one video (speech readable; motions readable, at one fps, each lasting its audio
    within one frame) and work out its frames; RenderError naming the file and the numbers otherwise."""
    if len(motions) not in (1, 3):
        raise RenderError(
            f"a video shows 1 motion (a stimulus) or 3 (a trial, left to right), got {len(motions)}"
        )
    wav = check_wav(audio)
    duration_s = wav.duration_s
    fps = None
    for path in motions:
        motion = read_bvh(path)
        n_frames = motion.values.shape[0]
        this_fps = 1.0 / motion.frame_time_s
        if fps is None:
            fps = this_fps
        elif abs(this_fps - fps) > FPS_REL_TOL * fps:
            raise RenderError(
                f"{path}: {this_fps:g} fps, but {motions[0]} has {fps:g}: a video has one frame rate"
            )
        if not within_one_frame(n_frames, this_fps, duration_s):
            raise RenderError(
                f"{path}: {n_frames} frames at {this_fps:g} fps last {(n_frames - 1) / this_fps:.3f} s,"
                f" the speech {audio} {duration_s:.3f} s: more than one frame ({1 / this_fps:.4f} s) apart"
            )
    n_video_frames = max(1, round(duration_s * fps))
    default_label = {"audio": str(audio), "motions": [str(p) for p in motions]}
    return VideoJob(
        Path(audio),
        tuple(Path(p) for p in motions),
        Path(out),
        fps,
        n_video_frames,
        duration_s,
        label or default_label,
    )


def _partial_path(out: Path) -> Path:
    return out.with_name(f".{out.name}.partial")


def render_job(browser: PlayerBrowser, job: VideoJob, config: RenderConfig, bar=None) -> dict:
    """Render one video: every frame k shows the motions at k / fps; the file is checked, then moved to
    `job.out`. Returns its index entry."""
    job.out.parent.mkdir(parents=True, exist_ok=True)
    partial = _partial_path(job.out)
    size = (config.width_px, config.height_px)
    with browser.open(job.motions, width_px=size[0], height_px=size[1], figure=config.figure) as (
        page,
        shown,
    ):
        encoder = Encoder(partial, job.audio, job.fps, FORMATS[config.video_format])
        try:
            for start in range(0, job.n_frames, FRAMES_PER_CALL):
                ks = range(start, min(start + FRAMES_PER_CALL, job.n_frames))
                for png in page.frames([k / job.fps for k in ks]):
                    encoder.write(png)
                if bar is not None:
                    bar.update(len(ks))
            encoder.close()
        except BaseException:
            encoder.kill()
            partial.unlink(missing_ok=True)
            raise
    try:
        check_video(
            partial, n_frames=job.n_frames, fps=job.fps, audio_duration_s=job.audio_duration_s, size=size
        )
    except VideoError:
        partial.unlink(missing_ok=True)
        raise
    os.replace(partial, job.out)
    log.info("%s: %d frames at %g fps, %.2f s", job.out, job.n_frames, job.fps, job.n_frames / job.fps)
    return {
        **job.label,
        "path": str(job.out),
        "n_frames": job.n_frames,
        "fps": job.fps,
        "duration_s": round(job.n_frames / job.fps, 6),
        "figures": len(shown),
    }


def render_jobs(
    jobs: Sequence[VideoJob], config: RenderConfig, *, force: bool = False, progress: bool = True
) -> list[dict]:
    """Render every job with one browser; refuses to overwrite an existing video unless `force`."""
    existing = [str(job.out) for job in jobs if job.out.exists()]
    if existing and not force:
        more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
        raise RenderError(f"{', '.join(existing[:3])}{more}: already there (--force replaces)")
    for name in ("ffmpeg", "ffprobe"):
        tool(name)  # before Chromium starts, so a missing ffmpeg costs nothing
    entries = []
    with player_browser() as browser:
        bar = progress_bar(
            itertools.repeat(None, 0), enabled=progress, total=sum(j.n_frames for j in jobs), unit="frame"
        )
        try:
            for job in jobs:
                entries.append(render_job(browser, job, config, bar))
        finally:
            bar.close()
    return entries


def parse_arrangement(text: str, conditions: Sequence[str]) -> list[tuple[str, ...]]:
    """`all` (every order of the conditions) or `A,B,C` (left, centre, right)."""
    if text == "all":
        return list(itertools.permutations(conditions))
    order = tuple(name.strip() for name in text.split(","))
    if sorted(order) != sorted(conditions):
        raise RenderError(
            f"--arrangement {text!r}: must name each of {', '.join(conditions)} once, or be 'all'"
        )
    return [order]


def folder_jobs(
    folder: Path, out: Path, *, per: str, arrangements: Iterable[str], ext: str
) -> list[VideoJob]:
    """The videos of a stimulus folder: per stimulus `OUT/stimuli/UTT/CONDITION.EXT`, per trial arrangement
    `OUT/trials/UTT/LEFT-CENTRE-RIGHT.EXT`. The folder is re-verified against its manifest first."""
    problems = check_stimuli(folder)
    if problems:
        more = f" (and {len(problems) - 1} more: `python -m generator check-stimuli {folder}`)"
        raise RenderError(
            f"{folder} is not a usable stimulus folder: {problems[0]}{more if len(problems) > 1 else ''}"
        )
    manifest = upgrade_manifest(json.loads((folder / MANIFEST_NAME).read_text(encoding="utf-8")))
    conditions = tuple(c["name"] for c in manifest["conditions"])
    videos = [s["path"] for s in manifest["stimuli"] if s["kind"] != "motion"]
    if videos:
        raise RenderError(f"{folder}: {len(videos)} of its stimuli are videos already, e.g. {videos[0]}")
    audio = {u["utterance"]: folder / u["audio"]["path"] for u in manifest["utterances"]}
    motion = {(s["utterance"], s["condition"]): folder / s["path"] for s in manifest["stimuli"]}
    orders = [order for text in arrangements for order in parse_arrangement(text, conditions)] or [conditions]
    jobs = []
    for utterance in sorted(audio):
        if per in ("stimulus", "both"):
            for condition in conditions:
                jobs.append(
                    plan_job(
                        audio[utterance],
                        [motion[utterance, condition]],
                        out / "stimuli" / utterance / f"{condition}.{ext}",
                        {"utterance": utterance, "conditions": [condition]},
                    )
                )
        if per in ("trial", "both"):
            for order in dict.fromkeys(orders):
                jobs.append(
                    plan_job(
                        audio[utterance],
                        [motion[utterance, c] for c in order],
                        out / "trials" / utterance / f"{'-'.join(order)}.{ext}",
                        {"utterance": utterance, "conditions": list(order)},
                    )
                )
    return jobs


_SIZE_RE = re.compile(r"^(\d+)x(\d+)$")


def _size(text: str) -> tuple[int, int]:
    match = _SIZE_RE.match(text)
    if match is None:
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1280x720")
    return int(match[1]), int(match[2])


def add_render_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "inputs",
        type=Path,
        nargs="+",
        help="SPEECH.wav MOTION.bvh [CENTRE.bvh RIGHT.bvh] (a stimulus, or a trial left to right),"
        " or a stimulus folder with its manifest.json",
    )
    parser.add_argument(
        "-o",
        "--out",
        type=Path,
        required=True,
        help="the video (.mp4 or .webm), or for a folder the folder of videos",
    )
    parser.add_argument(
        "--size", type=_size, default=(1280, 720), help="video frame WIDTHxHEIGHT (default 1280x720)"
    )
    parser.add_argument("--figure", choices=FIGURES, default="humanoid", help="how the characters are drawn")
    parser.add_argument(
        "--format", choices=sorted(FORMATS), default="mp4", help="folder mode's container (default mp4)"
    )
    parser.add_argument(
        "--per",
        choices=("stimulus", "trial", "both"),
        default="both",
        help="folder mode: a video per stimulus, per trial, or both (default)",
    )
    parser.add_argument(
        "--arrangement",
        action="append",
        default=[],
        help="folder mode: a trial's conditions left to right, e.g. original,predicted,mismatched,"
        " or 'all' for every order; repeatable (default: the manifest's order)",
    )
    parser.add_argument("--force", action="store_true", help="replace videos that are already there")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _write_index(out: Path, config: RenderConfig, entries: list[dict]) -> Path:
    """OUT/videos.json: every video of the folder, with what it shows; entries of earlier runs are kept."""
    index = out / INDEX_NAME
    kept = []
    if index.is_file():
        paths = {e["path"] for e in entries}
        kept = [
            e
            for e in json.loads(index.read_text(encoding="utf-8")).get("videos", [])
            if e["path"] not in paths
        ]
    size = [config.width_px, config.height_px]
    index.write_text(
        json.dumps({"size": size, "figure": config.figure, "videos": kept + entries}, indent=2) + "\n"
    )
    return index


def run_render(args: argparse.Namespace) -> int:
    first = args.inputs[0]
    folder_mode = len(args.inputs) == 1 and first.is_dir()
    if folder_mode:
        config = RenderConfig(*args.size, figure=args.figure, video_format=args.format)
        jobs = folder_jobs(
            first, args.out, per=args.per, arrangements=args.arrangement, ext=config.video_format
        )
    else:
        if first.suffix.lower() != ".wav" or len(args.inputs) not in (2, 4):
            given = " ".join(str(p) for p in args.inputs)
            raise RenderError(
                f"render takes SPEECH.wav and 1 or 3 BVH files, or one stimulus folder; got {given}"
            )
        ext = args.out.suffix.lower().lstrip(".")
        if ext not in FORMATS:
            raise RenderError(
                f"{args.out}: the video's name must end in {' or '.join('.' + f for f in FORMATS)}"
            )
        config = RenderConfig(*args.size, figure=args.figure, video_format=ext)
        jobs = [plan_job(first, args.inputs[1:], args.out)]
    entries = render_jobs(jobs, config, force=args.force, progress=not args.no_progress)
    if folder_mode:
        index = _write_index(args.out, config, entries)
        seconds = sum(e["duration_s"] for e in entries)
        print(f"{index}: {len(entries)} videos, {seconds:.1f} s of video")
    return 0
