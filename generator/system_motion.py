"""Another system's motion as a condition of the study's stimuli (`python -m generator stimuli --system
NAME=DIR`): one BVH per utterance, checked against the training skeleton, re-expressed in its channels,
resampled to the set's frame rate and fitted to its audio by the rules of docs/manifest.md.
generator/stimuli.py then writes it like every other condition (generator/stimulus_files.py).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from generator.audio import n_frames_for_duration
from generator.bvh import OFFSET_ATOL, ROTATION_CHANNELS, Motion, Skeleton, read_bvh
from generator.errors import InputError
from generator.rotations import euler_to_matrix_joints, matrix_to_euler_joints, resample_motion
from generator.systems import bvh_files, skeleton_mismatch

log = logging.getLogger(__name__)

MAX_LISTED = 5  # files named in one message


class SystemMotionError(InputError):
    """A system's folder or file that cannot be a condition of the stimuli: missing, on another skeleton,
    too short or much too long for its audio."""


@dataclass(frozen=True)
class FittedMotion:
    """A system's file made to fit its utterance: the motion at the display rate with exactly the frames the
    audio needs, what it lost at its end and how long its last pose was held."""

    motion: Motion
    cut_s: float
    held_s: float


def on_skeleton(motion: Motion, skeleton: Skeleton, *, source: str) -> Motion:
    """`motion` in `skeleton`'s channels: the same joints, parents and offsets (checked before), perhaps
    other rotation orders or position channels. A joint with three rotation channels in `skeleton` gets its
    rotation re-expressed in their order; one with fewer must have exactly those rotation channels in the
    file. Position channels take the joint's translation (its offset where the file has no position
    channel)."""
    src = motion.skeleton
    if src.channels == skeleton.channels:
        return Motion(skeleton, motion.frame_time_s, motion.values, source=motion.source)
    values = np.zeros((motion.n_frames, skeleton.n_channels))
    euler = motion.rotations_deg()  # (F, J, 3), each joint in the file's order
    cols = skeleton.rotation_columns
    full = [j for j in range(skeleton.n_joints) if (cols[j] >= 0).all()]
    if full:
        matrices = euler_to_matrix_joints(euler[:, full], [src.rotation_order(j) for j in full])
        values[:, cols[full]] = matrix_to_euler_joints(matrices, [skeleton.rotation_order(j) for j in full])
    for j in (j for j in range(skeleton.n_joints) if j not in full):
        wanted = [c for c in skeleton.channels[j] if c in ROTATION_CHANNELS]
        found = [c for c in src.channels[j] if c in ROTATION_CHANNELS]
        if sorted(wanted) != sorted(found):
            raise SystemMotionError(
                f"{source}: joint {skeleton.names[j]!r} has the rotation channels {found or 'none'}, the "
                f"training skeleton {wanted or 'none'}: a joint with fewer than three must have exactly its "
                "channels"
            )
        start, src_start = int(skeleton.channel_start[j]), int(src.channel_start[j])
        for c in wanted:
            values[:, start + skeleton.channels[j].index(c)] = motion.values[
                :, src_start + src.channels[j].index(c)
            ]
    positions = motion.positions()  # (F, J, 3): position channels, else the offset
    pcols = skeleton.position_columns
    present = pcols >= 0
    values[:, pcols[present]] = positions[:, present]
    return Motion(skeleton, motion.frame_time_s, values, source=motion.source)


def fit_to_audio(
    motion: Motion, *, fps: float, n_frames: int, audio_s: float, max_cut_s: float, source: str
) -> FittedMotion:
    """The motion at `fps` with exactly `n_frames` frames for audio of `audio_s` seconds.

    At its own rate it must have at least floor(audio_s * its_fps) + 1 frames (its last frame within one of
    its frames of the audio's end; shorter is refused) and at most max_cut_s more (longer is refused: it was
    likely made for other audio). It is resampled by slerp to `fps`, then cut at its end or, for the display
    frames after its last frame, its last pose held, as for our own prediction.
    """
    own_fps = motion.fps
    need_own = n_frames_for_duration(audio_s, own_fps)
    lasts = f"{motion.n_frames} frames at {own_fps:g} fps ({motion.duration_s:.3f} s)"
    if motion.n_frames < need_own:
        raise SystemMotionError(
            f"{source}: {lasts} for audio of {audio_s:.3f} s: too short; at {own_fps:g} fps the motion "
            f"needs at least {need_own} frames (floor(duration_s * fps) + 1: its last frame no more than one "
            "frame before the audio ends)"
        )
    excess_s = (motion.n_frames - need_own) / own_fps
    if excess_s > max_cut_s + 1e-9:
        raise SystemMotionError(
            f"{source}: {lasts} for audio of {audio_s:.3f} s: {excess_s:.3f} s longer than the {need_own} "
            f"frames it needs, more than max_system_cut_s = {max_cut_s:g} s (made for other audio?)"
        )
    shown = resample_motion(motion, fps) if abs(own_fps - fps) > 1e-9 * fps else motion
    if shown.n_frames >= n_frames:
        cut_s = (shown.n_frames - n_frames) / fps
        return FittedMotion(shown.slice_frames(0, n_frames), cut_s=cut_s, held_s=0.0)
    held = n_frames - shown.n_frames
    values = np.concatenate([shown.values, np.repeat(shown.values[-1:], held, axis=0)])
    return FittedMotion(shown.with_values(values), cut_s=0.0, held_s=held / fps)


def load_system_motion(
    name: str,
    folder: Path,
    utterances: Sequence[str],
    *,
    skeleton: Skeleton,
    skeleton_source: str,
    fps: float,
    n_frames: Mapping[str, int],
    audio_s: Mapping[str, float],
    max_cut_s: float,
) -> tuple[dict[str, Motion], dict[str, Any]]:
    """UTT -> the system's motion for every utterance, fitted (on `skeleton`'s channels, at `fps`, n_frames
    long), and the condition's origin for the manifest. Every file is read and checked before any is used;
    the first problem raises SystemMotionError naming the file."""
    folder = Path(folder)
    listing = bvh_files(folder, f"--system {name}'s", SystemMotionError)
    missing = [u for u in utterances if u not in listing]
    if missing:
        shown = ", ".join(str(folder / f"{u}.bvh") for u in missing[:MAX_LISTED])
        more = f" and {len(missing) - MAX_LISTED} more" if len(missing) > MAX_LISTED else ""
        raise SystemMotionError(
            f"--system {name}={folder}: {len(missing)} of the set's {len(utterances)} utterances have no "
            f"file: {shown}{more} (one UTT.bvh per held-out utterance)"
        )
    ignored = len(listing) - len(utterances)
    motions, fitted = {}, {}
    for utt in utterances:
        path = listing[utt]
        motion = read_bvh(path)  # names the file and line of anything malformed, NaN included
        if diff := skeleton_mismatch(skeleton, motion.skeleton, offsets_atol=OFFSET_ATOL):
            raise SystemMotionError(f"{path}: not on the training skeleton ({skeleton_source}): {diff}")
        fitted[utt] = fit_to_audio(
            on_skeleton(motion, skeleton, source=str(path)),
            fps=fps,
            n_frames=n_frames[utt],
            audio_s=audio_s[utt],
            max_cut_s=max_cut_s,
            source=str(path),
        )
        motions[utt] = motion
    rates = sorted({round(m.fps, 6) for m in motions.values()})
    origin = {
        "type": "files",
        "source": str(folder.resolve()),
        "fps": rates[0] if len(rates) == 1 else rates,
        "max_cut_s": round(max(f.cut_s for f in fitted.values()), 6),
        "max_held_s": round(max(f.held_s for f in fitted.values()), 6),
    }
    resampled = ", ".join(f"{r:g}" for r in rates if abs(r - fps) > 1e-6 * fps)
    log.info(
        "system %r: %d files from %s%s; cut at their end by up to %.3f s, last pose held for up to %.3f s%s",
        name, len(utterances), folder,
        f", resampled by slerp from {resampled} to {fps:g} fps" if resampled else "",
        origin["max_cut_s"], origin["max_held_s"],
        f"; {ignored} other .bvh file(s) there not used" if ignored else "",
    )  # fmt: skip
    return {utt: f.motion for utt, f in fitted.items()}, origin
