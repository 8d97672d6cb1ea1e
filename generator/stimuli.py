"""The study's stimuli (issues 4 and 13): for held-out utterances, loudness-normalised speech and the motion
of every condition (original, predicted and mismatched, plus our other checkpoints, our untrained network
and other systems' files), with manifest.json (docs/manifest.md), the contract `study load-stimuli` reads.
`python -m generator stimuli DATA --checkpoint CKPT -o DIR` writes a folder: generator/donors.py chooses the
utterances and donors, generator/loudness.py sets the level, generator/infer.py predicts,
generator/stimulus_conditions.py and system_motion.py make the extra conditions, generator/stimulus_files.py
writes every condition one way, generator/video_stimuli.py renders videos (--video), and
generator/manifest.py verifies the result before it replaces anything.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from contracts import MANIFEST_NAME, MISMATCHED, NATURAL, SCHEMA_VERSION, SYSTEM
from generator import __version__
from generator.audio import check_wav, load_wav, n_frames_for_duration
from generator.bvh import OFFSET_ATOL, Motion, Skeleton, read_bvh, write_bvh
from generator.checkpoint import GestureGenerator, check_fits, load_checkpoint
from generator.dataset import find_recordings
from generator.donors import choose_donors, select_utterances
from generator.files import replace_folder, sha256_file
from generator.infer import DEFAULT_KEYFRAME_FPS, POSTPROCESS
from generator.loudness import normalise_loudness
from generator.manifest import FPS_REL_TOL, check_stimuli, within_one_frame
from generator.progress import progress_bar
from generator.render import RenderConfig
from generator.render_page import FIGURES
from generator.rotations import resample_motion
from generator.split import load_split
from generator.stimulus_conditions import (
    AppendExtra,
    Condition,
    ExtraCondition,
    Prediction,
    check_names,
    condition_entry,
    extra_conditions,
)
from generator.stimulus_files import fixed_channels, uniform_motion, value_width
from generator.stimulus_folder import StimuliError, files_to_replace
from generator.video import FORMATS
from generator.video_stimuli import render_video_stimuli

log = logging.getLogger(__name__)

__all__ = ["ExtraCondition", "StimuliConfig", "StimuliError", "make_stimuli"]


@dataclass(frozen=True)
class StimuliConfig:
    """How a stimulus set is chosen and written; saved in the manifest (generator.stimuli). The loudness
    settings (target_dbfs ... loudness_frame_s) are those generator/loudness.py describes."""

    study_id: str
    n_utterances: int = 15
    seed: int = 0
    fps: float | None = None  # display fps of every motion file; None: the recorded fps of the dataset
    postprocess: str = "paper"
    # keyframes per second of the "paper" post-processing; our choice, the paper gives none (infer.py)
    keyframe_fps: float = DEFAULT_KEYFRAME_FPS
    motion_decimals: int = 4  # of every value in every motion file (generator/stimulus_files.py)
    target_dbfs: float = -20.0
    peak_ceiling_dbfs: float = -1.0
    silence_gate_db: float = 40.0
    silence_floor_dbfs: float = -70.0
    loudness_frame_s: float = 0.05
    # a recording may outlast its audio by this much (file ends rounded differently); it is cut at its end
    max_original_trim_s: float = 0.05
    # another system's file may outlast what its audio needs by this much; it is cut at its end (longer:
    # refused, likely made for other audio). generator/system_motion.py has the rules
    max_system_cut_s: float = 0.1
    # seeded randomness among donors whose length gaps differ by less than this
    donor_jitter_s: float = 0.25

    def __post_init__(self) -> None:
        if (
            not self.study_id
            or any(c in self.study_id for c in "/\\\n")
            or self.study_id.strip() != self.study_id
        ):
            raise StimuliError(
                f"study_id {self.study_id!r}: needs a non-empty name without slashes or padding"
            )
        if not isinstance(self.n_utterances, int) or self.n_utterances < 1:
            raise StimuliError(f"n_utterances must be an integer >= 1, got {self.n_utterances!r}")
        if self.fps is not None and not 0 < self.fps <= 1000:
            raise StimuliError(f"fps must be in (0, 1000], got {self.fps}")
        if self.postprocess not in POSTPROCESS:
            raise StimuliError(f"postprocess must be one of {POSTPROCESS}, got {self.postprocess!r}")
        if not (math.isfinite(self.keyframe_fps) and self.keyframe_fps > 0):
            raise StimuliError(f"keyframe_fps must be > 0 keyframes per second, got {self.keyframe_fps}")
        if not isinstance(self.motion_decimals, int) or not 0 <= self.motion_decimals <= 9:
            raise StimuliError(
                f"motion_decimals must be an integer from 0 to 9, got {self.motion_decimals!r}"
            )
        if not self.peak_ceiling_dbfs <= 0:
            raise StimuliError(f"peak_ceiling_dbfs must be <= 0 dBFS, got {self.peak_ceiling_dbfs}")
        if not self.target_dbfs < self.peak_ceiling_dbfs:
            raise StimuliError(
                f"target_dbfs ({self.target_dbfs}) must be below peak_ceiling_dbfs ({self.peak_ceiling_dbfs})"
            )
        if not self.silence_gate_db > 0 or not self.silence_floor_dbfs < self.target_dbfs:
            raise StimuliError(
                f"need silence_gate_db > 0 (got {self.silence_gate_db}) and silence_floor_dbfs below the "
                f"target"
                f"(got {self.silence_floor_dbfs} vs {self.target_dbfs})"
            )
        if not 0 < self.loudness_frame_s <= 1:
            raise StimuliError(f"loudness_frame_s must be in (0, 1] s, got {self.loudness_frame_s}")
        if self.max_original_trim_s < 0 or self.donor_jitter_s < 0 or self.max_system_cut_s < 0:
            raise StimuliError(
                f"max_original_trim_s ({self.max_original_trim_s}), max_system_cut_s "
                f"({self.max_system_cut_s}) and donor_jitter_s ({self.donor_jitter_s}) must be >= 0"
            )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _display_fps(motions: Mapping[str, Motion], requested: float | None, dataset_dir: Path) -> float:
    if requested is not None:
        return float(requested)
    rates = sorted({round(m.fps, 6) for m in motions.values()})
    if len(rates) != 1:
        raise StimuliError(
            f"{dataset_dir}: the held-out recordings have several frame rates {rates}; choose --fps"
        )
    return float(rates[0])


def _cut_original(motion: Motion, n_frames: int, *, cfg: StimuliConfig, source: Path) -> Motion:
    """The recording at the display fps, cut at its end to its audio's n_frames when it is a little longer."""
    excess = motion.n_frames - n_frames
    if excess <= 0:
        return motion
    fps = motion.fps
    if excess / fps > cfg.max_original_trim_s + 1e-9:
        raise StimuliError(
            f"{source}: the motion is {excess} frames ({excess / fps:.3f} s) longer than its audio "
            f"({(n_frames - 1) / fps:.3f} s), more than max_original_trim_s = {cfg.max_original_trim_s} s"
        )
    log.info("%s: cut %d frames at its end to its audio's %d frames", source, excess, n_frames)
    return motion.slice_frames(0, n_frames)


def _check_written_motion(
    motion: Motion, where: str, *, fps: float, duration_s: float, skeleton: Skeleton
) -> None:
    if abs(motion.fps - fps) > FPS_REL_TOL * fps:
        raise StimuliError(f"{where}: motion at {motion.fps:g} fps, the display rate is {fps:g}")
    if diff := skeleton.difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
        raise StimuliError(f"{where}: skeleton differs from the recorded one: {diff}")
    if not within_one_frame(motion.n_frames, fps, duration_s):
        raise StimuliError(
            f"{where}: {motion.n_frames} frames ({motion.duration_s:.4f} s) at {fps:g} fps, but the audio "
            f"lasts {duration_s:.4f} s: more than one frame apart"
        )


def _write_wav(path: Path, audio: np.ndarray, sr: int) -> None:

    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(str(path), audio, sr, subtype="PCM_16", format="WAV")


def make_stimuli(
    dataset_dir: str | Path,
    checkpoint: str | Path,
    out_dir: str | Path,
    cfg: StimuliConfig,
    *,
    extras: Sequence[ExtraCondition] = (),
    video: RenderConfig | None = None,
    force: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Write the stimulus set of `cfg` into out_dir and return its manifest (also out_dir/manifest.json).

    For each of cfg.n_utterances held-out (split.json test) utterances: audio/NAME.wav (16-bit PCM, mono, its
    recorded rate, loudness-normalised) and motion/NAME/CONDITION.bvh at one display fps for original,
    predicted, mismatched and each of `extras` (in their order), every condition written one way
    (generator/stimulus_files.py: one header, number format and line length, the root's translation and the
    constant channels at the template pose). Predictions are made from the recorded (not the normalised)
    audio, as in training. With `video`, each motion file is rendered to video/NAME/CONDITION.EXT with its
    audio and listed in its place. Everything is written to a staging folder beside out_dir and verified
    with check_stimuli before it replaces anything.
    """
    dataset_dir, checkpoint, out_dir = Path(dataset_dir), Path(checkpoint), Path(out_dir)
    check_names(extras)
    old_files = files_to_replace(out_dir, cfg.study_id, force=force)
    split = load_split(dataset_dir)
    recordings = {r.name: r for r in find_recordings(dataset_dir)}
    selected = select_utterances(
        split.test, cfg.n_utterances, seed=cfg.seed, source=str(dataset_dir / "split.json")
    )
    others = [n for n in split.test if n not in selected]

    gen = load_checkpoint(checkpoint)
    checkpoint_sha256 = sha256_file(checkpoint)
    # the checkpoint's metadata as train.py records it (config.json holds the same), less the loss history
    config = json.loads(json.dumps({k: v for k, v in gen.info.items() if k != "history"}))
    recorded = {name: read_bvh(recordings[name].bvh_path) for name in [*selected, *others, *split.val]}
    reference = recordings[selected[0]].bvh_path

    def fit(g: GestureGenerator) -> None:
        check_fits(g, skeleton=recorded[selected[0]].skeleton, test=split.test, held_out=selected,
                   reference=reference)  # fmt: skip

    fit(gen)
    for name, motion in recorded.items():
        if diff := recorded[selected[0]].skeleton.difference(motion.skeleton, offsets_atol=OFFSET_ATOL):
            raise StimuliError(f"{recordings[name].bvh_path}: skeleton differs from {selected[0]}'s: {diff}")
    fps = _display_fps({n: recorded[n] for n in selected}, cfg.fps, dataset_dir)
    display = {name: resample_motion(m, fps) for name, m in recorded.items()}  # name -> Motion at fps

    raw_audio, sr = {}, {}
    for name in selected:
        sr[name] = check_wav(recordings[name].wav_path).sr
        raw_audio[name] = load_wav(recordings[name].wav_path, sr=sr[name])  # (n_samples,) at its own rate
    need = {name: n_frames_for_duration(raw_audio[name].size / sr[name], fps) for name in selected}
    pools = [{n: display[n].n_frames for n in names} for names in (selected, others, split.val)]
    donors = choose_donors(need, pools, fps=fps, seed=cfg.seed, jitter_s=cfg.donor_jitter_s)
    audio, level_dbfs = normalise_loudness(raw_audio, sr=sr, cfg=cfg)

    predict = Prediction(raw_audio, sr, need, fps, postprocess=cfg.postprocess, keyframe_fps=cfg.keyframe_fps)
    conditions = [
        Condition("original", NATURAL, {"type": "recording"}, lambda name: _cut_original(
            display[name], need[name], cfg=cfg, source=recordings[name].bvh_path)),
        Condition("predicted", SYSTEM, {"type": "checkpoint", "checkpoint_sha256": checkpoint_sha256,
                                        "preset": gen.preset.name, "postprocess": cfg.postprocess},
                  predict.by(gen)),
        # the donor's recording, its frames deleted from its END
        Condition("mismatched", MISMATCHED, {"type": "recording"},
                  lambda name: display[donors[name]].slice_frames(0, need[name])),
        *extra_conditions(extras, gen, checkpoint_sha256, predict, fit=fit, seed=cfg.seed,
                          selected=selected, reference=reference, max_system_cut_s=cfg.max_system_cut_s),
    ]  # fmt: skip

    # every condition written one way (generator/stimulus_files.py): only the motion differs
    fixed, template = fixed_channels(gen), gen.template.values[0]
    motions: dict[str, dict[str, Motion]] = {}
    for name in progress_bar(selected, enabled=progress, desc="stimuli", unit="utt"):
        motions[name] = {}
        for cond in conditions:
            motion = cond.motion_for(name)
            _check_written_motion(motion, f"{name}/{cond.name}", fps=fps,
                                  duration_s=raw_audio[name].size / sr[name],
                                  skeleton=display[name].skeleton)  # fmt: skip
            motions[name][cond.name] = uniform_motion(
                motion, skeleton=gen.skeleton, fps=fps, fixed=fixed, template_values=template,
                decimals=cfg.motion_decimals,
            )  # fmt: skip
    width = value_width([m for by_cond in motions.values() for m in by_cond.values()], cfg.motion_decimals)

    # staged beside out_dir, on its file system, so that installing it is a rename
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        utterances, entries, motion_rel = [], {}, {}
        for name in selected:
            wav_rel = f"audio/{name}.wav"
            _write_wav(staging / wav_rel, audio[name], sr[name])
            utterances.append({
                "utterance": name,
                "duration_s": raw_audio[name].size / sr[name],
                "audio": {"path": wav_rel, "sha256": sha256_file(staging / wav_rel), "sr": sr[name],
                          "n_samples": int(raw_audio[name].size)},
            })  # fmt: skip
            for cond in conditions:
                rel = motion_rel[name, cond.name] = f"motion/{name}/{cond.name}.bvh"
                (staging / rel).parent.mkdir(parents=True, exist_ok=True)
                write_bvh(motions[name][cond.name], staging / rel, precision=cfg.motion_decimals, width=width)
                n = motions[name][cond.name].n_frames
                entries[name, cond.name] = {
                    "kind": "motion", "path": rel, "sha256": sha256_file(staging / rel),
                    "duration_s": (n - 1) / fps, "fps": fps, "n_frames": n,
                }  # fmt: skip
        if video is not None:
            entries = render_video_stimuli(
                staging,
                motion_rel,
                {u["utterance"]: u["audio"]["path"] for u in utterances},
                video,
                progress=progress,
            )
            shutil.rmtree(staging / "motion")
        stimuli = [
            {"id": f"{name}/{cond.name}", "utterance": name, "condition": cond.name,
             **entries[name, cond.name], "donor": donors[name] if cond.role == MISMATCHED else None}
            for name in selected for cond in conditions
        ]  # fmt: skip
        manifest = {
            "schema_version": SCHEMA_VERSION,
            "study_id": cfg.study_id,
            "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "generator": {
                "version": __version__,
                "checkpoint_sha256": checkpoint_sha256,
                "config": config,
                "postprocess": cfg.postprocess,
                "seed": cfg.seed,
                "stimuli": cfg.to_dict() | {"fps": fps, "audio_level_dbfs": round(level_dbfs, 3)},
            },
            "fps": fps,
            "conditions": [condition_entry(c.name, c.role, c.origin) for c in conditions],
            "utterances": utterances,
            "stimuli": stimuli,
        }
        (staging / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        problems = check_stimuli(staging)
        if problems:
            raise StimuliError("the written stimuli do not verify:\n" + "\n".join(problems))
        replace_folder(staging, out_dir)
        if old_files:
            log.warning("replaced study %r in %s: deleted the %d files of the previous run", cfg.study_id,
                        out_dir, len(old_files))  # fmt: skip
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    log.info("%s: %d utterances x %d conditions (%s) at %g fps, audio at %.2f dBFS", out_dir, len(selected),
             len(conditions), ", ".join(c.name for c in conditions), fps, level_dbfs)  # fmt: skip
    return manifest


# ------------------------------------------------------------------------------------------------------ CLI


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.partition("x")
    if not (sep and width.isdecimal() and height.isdecimal()):
        raise argparse.ArgumentTypeError(f"{text!r}: expected WIDTHxHEIGHT in pixels, e.g. 1280x720")
    return int(width), int(height)


def add_stimuli_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dataset", type=Path, help="dataset folder with its split.json")
    parser.add_argument(
        "--checkpoint", type=Path, required=True, help="trained checkpoint (runs/NAME/final.pt or best.pt)"
    )
    parser.add_argument(
        "-o", "--out", type=Path, required=True, help="stimulus folder to write (new or empty)"
    )
    parser.add_argument(
        "--n", type=int, default=15, help="held-out utterances to use (default 15, the paper's)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the utterance and donor choice")
    parser.add_argument(
        "--fps", type=float, default=None, help="display frame rate (default: the recorded one)"
    )
    parser.add_argument("--postprocess", choices=POSTPROCESS, default="paper",
                        help="predicted motion post-processing (default: paper)")  # fmt: skip
    parser.add_argument("--keyframe-fps", type=float, default=DEFAULT_KEYFRAME_FPS,
                        help="keyframes per second of --postprocess paper (default %(default)s, our choice: "
                        "the paper gives none)")  # fmt: skip
    parser.add_argument(
        "--study-id", default=None, help="name of the stimulus set (default: the dataset folder's)"
    )
    parser.add_argument("--target-dbfs", type=float, default=StimuliConfig.target_dbfs,
                        help="RMS level of the non-silent audio (default %(default)s dBFS)")  # fmt: skip
    extra = parser.add_argument_group(
        "extra conditions", "system conditions after original, predicted and mismatched, in the order given "
        "(docs/manifest.md)"
    )  # fmt: skip
    extra.add_argument("--extra", action=AppendExtra, source="checkpoint", dest="extras", default=[],
                       metavar="NAME=CKPT", help="another checkpoint's prediction (it must fit the dataset "
                       "as --checkpoint does)")  # fmt: skip
    extra.add_argument("--untrained", action=AppendExtra, source="untrained", dest="extras", metavar="NAME",
                       help="--checkpoint's network with fresh weights (seeded by --seed)")  # fmt: skip
    extra.add_argument("--system", action=AppendExtra, source="files", dest="extras", metavar="NAME=DIR",
                       help="another system's motion: DIR/UTT.bvh per held-out utterance")  # fmt: skip
    extra.add_argument("--max-system-cut-s", type=float, default=StimuliConfig.max_system_cut_s,
                       help="how much longer than its audio needs a --system file may be; it is cut at its "
                       "end (default %(default)s s)")  # fmt: skip
    videos = parser.add_argument_group(
        "video stimuli", "render every stimulus with its audio (docs/render.md)"
    )
    videos.add_argument("--video", choices=sorted(FORMATS), default=None,
                        help="videos (mp4: H.264 + AAC, webm: VP9 + Opus), not motion files")  # fmt: skip
    videos.add_argument(
        "--video-size", type=_size, default=(1280, 720), help="WIDTHxHEIGHT (default 1280x720)"
    )
    videos.add_argument("--figure", choices=FIGURES, default="humanoid", help="how the figure is drawn")
    parser.add_argument("--force", action="store_true", help="replace a folder holding the SAME study id")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run_stimuli(args: argparse.Namespace) -> int:
    cfg = StimuliConfig(
        study_id=args.study_id or args.dataset.resolve().name,
        n_utterances=args.n,
        seed=args.seed,
        fps=args.fps,
        postprocess=args.postprocess,
        keyframe_fps=args.keyframe_fps,
        target_dbfs=args.target_dbfs,
        max_system_cut_s=args.max_system_cut_s,
    )
    video = None
    if args.video is not None:
        video = RenderConfig(*args.video_size, figure=args.figure, video_format=args.video)
    manifest = make_stimuli(
        args.dataset, args.checkpoint, args.out, cfg, extras=args.extras, video=video, force=args.force,
        progress=not args.no_progress,
    )  # fmt: skip
    kind = "video" if video else "motion"
    print(f"{args.out / MANIFEST_NAME}: study {cfg.study_id!r}, {len(manifest['utterances'])} utterances x "
          f"{len(manifest['conditions'])} conditions, {len(manifest['stimuli'])} {kind} files at "
          f"{manifest['fps']:g} fps")  # fmt: skip
    return 0
