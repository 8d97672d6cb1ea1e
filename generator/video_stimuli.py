"""Video stimuli (`python -m generator stimuli ... --video mp4|webm`, docs/manifest.md): each staged motion
file of a set rendered by the participants' own player (generator/render.py) with its utterance's speech as
its audio track, and listed in the manifest as kind `video` in the motion file's place.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from contracts import VIDEO_CODECS
from generator.files import sha256_file
from generator.render import RenderConfig, plan_job, render_jobs

VIDEO_FOLDER = "video"


def render_video_stimuli(
    staging: Path,
    motion_rel: Mapping[tuple[str, str], str],
    audio_rel: Mapping[str, str],
    config: RenderConfig,
    *,
    progress: bool = True,
) -> dict[tuple[str, str], dict[str, Any]]:
    """Render every (utterance, condition) motion file under `staging` to VIDEO_FOLDER/UTT/COND.EXT with the
    utterance's audio; returns each one's manifest fields (kind, path, sha256, duration_s, fps, n_frames and
    the five video keys); the motion files stay for the caller to remove."""
    ext = config.video_format
    jobs, rel = [], {}
    for (utt, cond), bvh in motion_rel.items():
        rel[utt, cond] = f"{VIDEO_FOLDER}/{utt}/{cond}.{ext}"
        label = {"utterance": utt, "conditions": [cond]}
        jobs.append(plan_job(staging / audio_rel[utt], [staging / bvh], staging / rel[utt, cond], label))
    entries = render_jobs(jobs, config, progress=progress)
    video_codec, audio_codec = VIDEO_CODECS[ext]
    fields = {}
    for key, entry in zip(motion_rel, entries, strict=True):
        n_frames, fps = entry["n_frames"], entry["fps"]
        fields[key] = {
            "kind": "video",
            "path": rel[key],
            "sha256": sha256_file(staging / rel[key]),
            "duration_s": n_frames / fps,
            "fps": fps,
            "n_frames": n_frames,
            "container": ext,
            "video_codec": video_codec,
            "audio_codec": audio_codec,
            "width": config.width_px,
            "height": config.height_px,
        }
    return fields
